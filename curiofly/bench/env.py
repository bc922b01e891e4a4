"""``curiofly bench env``: env-steps/s of the full task env step with random actions.

Times `BatchedQuadEnv.step` end to end -- action checks, motor layer, physics, obstacles, reward,
observation, automatic resets, the visitation grid and the periodic spawn-pool refills -- and reports the
median over repeats (wall clock, and per CPU-second of the process). With ``--compile`` (default) the
first step compiles the core (tens of seconds on CPU), which is excluded from the timing and reported
separately. On a machine that other work keeps busy, ``--threads 1`` gives steadier numbers: OpenMP's
barriers stall whenever a thread is descheduled.

``--single`` times the single Gymnasium env instead, as most RL libraries drive it:
``gymnasium.make("curiofly/L2FC-v0")`` (its wrappers included) stepped with random actions and reset
whenever an episode ends. ``--no-fast`` forces its batched path (the torch step at N = 1).

    curiofly bench env --task l2fc --num-envs 4096 --json
    curiofly bench env --single --threads 1 --json
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import torch

from curiofly.bench.machine import machine_info
from curiofly.cli_parser import OneLineErrorParser

__all__ = ["bench_env", "bench_single", "main"]

DEFAULT_NUM_ENVS = (1, 64, 1024, 4096, 16384)


def bench_env(
    task: str, num_envs: int, steps: int, device: str, compile: bool, repeats: int = 5, seed: int = 0
) -> dict[str, float | int | str | bool]:
    """Time ``steps`` env steps ``repeats`` times after a warm-up; return the figures as a dict."""
    from curiofly.envs import make_env

    env = make_env(task, num_envs, device=device, seed=seed, compile=compile)  # type: ignore[arg-type]
    gen = torch.Generator(device=env.device).manual_seed(seed)
    env.reset(seed=seed)
    # Pre-drawn actions: the policy's cost is not the env's.
    actions = torch.rand(16, num_envs, 4, generator=gen, device=env.device, dtype=env.dtype) * 2 - 1

    def sync() -> None:
        if env.device.type == "cuda":
            torch.cuda.synchronize(env.device)

    t0 = time.perf_counter()
    env.step(actions[0])
    sync()
    first_step_s = time.perf_counter() - t0
    warmup = max(env.pool_size + 1, min(50, steps))
    for i in range(warmup):
        env.step(actions[i % 16])
    sync()
    rates, cpu_rates = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        for i in range(steps):
            env.step(actions[i % 16])
        sync()
        rates.append(num_envs * steps / (time.perf_counter() - t0))
        cpu_rates.append(num_envs * steps / max(time.process_time() - c0, 1e-9))
    return {
        "env_steps_per_s": statistics.median(rates),
        "num_envs": num_envs,
        "task": task,
        "device": str(env.device),
        "compiled": env.compiled,
        "steps": steps,
        "repeats": repeats,
        "min_env_steps_per_s": min(rates),
        "max_env_steps_per_s": max(rates),
        # Per CPU-second of this process: with one thread, a figure a busy machine disturbs much less.
        "env_steps_per_cpu_s": statistics.median(cpu_rates),
        "first_step_s": first_step_s,
        "threads": torch.get_num_threads(),
        **machine_info(),
    }


def bench_single(
    task: str, steps: int, repeats: int = 5, seed: int = 0, fast: bool | None = None
) -> dict[str, float | int | str | bool]:
    """Time ``steps`` steps of ``gymnasium.make`` 's single env ``repeats`` times, resetting at every episode
    end (random actions, pre-drawn); return the figures as a dict."""
    import gymnasium

    import curiofly.envs  # noqa: F401  (registers the ids)

    env_id = {"l2fc": "curiofly/L2FC-v0", "hover": "curiofly/Hover-v0"}[task]
    env = gymnasium.make(env_id, fast=fast)
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(1024)]  # the policy's cost is not the env's
    t0 = time.perf_counter()
    env.reset(seed=seed)
    env.step(actions[0])  # the fast path's kernel loads from numba's cache (or compiles) here
    first_step_s = time.perf_counter() - t0
    episodes = 0

    def run(n: int) -> None:
        nonlocal episodes
        for i in range(n):
            _, _, terminated, truncated, _ = env.step(actions[i % 1024])
            if terminated or truncated:
                env.reset()
                episodes += 1

    run(min(steps, 1000))  # warm-up
    episodes = 0
    rates, cpu_rates = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        run(steps)
        rates.append(steps / (time.perf_counter() - t0))
        cpu_rates.append(steps / max(time.process_time() - c0, 1e-9))
    return {
        "env_steps_per_s": statistics.median(rates),
        "num_envs": 1,
        "task": task,
        "env_id": env_id,
        "path": "fast" if getattr(env.unwrapped, "fast", False) else "batched",
        "steps": steps,
        "repeats": repeats,
        "episodes": episodes,
        "min_env_steps_per_s": min(rates),
        "max_env_steps_per_s": max(rates),
        "env_steps_per_cpu_s": statistics.median(cpu_rates),
        "first_step_s": first_step_s,
        "threads": torch.get_num_threads(),
        **machine_info(),
    }


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv``, run the benchmark for each N, print a table (and JSON on the last line)."""
    parser = OneLineErrorParser(prog="curiofly bench env", description=__doc__.splitlines()[0])
    parser.add_argument("--task", choices=("l2fc", "hover"), default="l2fc")
    sizes_text = ", ".join(map(str, DEFAULT_NUM_ENVS))
    parser.add_argument(
        "--num-envs", type=int, nargs="+", default=None, help=f"copies (default: {sizes_text})"
    )
    parser.add_argument("--steps", type=int, default=200, help="timed steps per repeat (--single: 20000)")
    parser.add_argument("--repeats", type=int, default=5, help="timed repeats (the median is reported)")
    parser.add_argument("--device", default="cpu")
    compile_help = "torch.compile the step core (the first step compiles: tens of seconds on CPU)"
    parser.add_argument("--compile", action=argparse.BooleanOptionalAction, default=True, help=compile_help)
    threads_help = "torch intra-op threads (default: torch's; 1 is steadier on a busy machine)"
    parser.add_argument("--threads", type=int, default=None, help=threads_help)
    parser.add_argument("--json", action="store_true", help="print one JSON object on the last line")
    single_help = "time the single Gymnasium env (gymnasium.make, random actions and resets) instead"
    parser.add_argument("--single", action="store_true", help=single_help)
    fast_help = "with --single: its fast path (default: where it can run) or, --no-fast, the batched one"
    parser.add_argument("--fast", action=argparse.BooleanOptionalAction, default=None, help=fast_help)
    args = parser.parse_or_status(argv)
    if isinstance(args, int):
        return args
    if args.threads is not None:
        if args.threads < 1:
            parser.error("--threads must be >= 1")
        torch.set_num_threads(args.threads)
    if args.steps < 1 or args.repeats < 1:
        parser.error("--steps and --repeats must be >= 1")
    if args.single:
        if args.num_envs not in (None, [1]):
            parser.error("--single steps one env: leave out --num-envs")
        steps = args.steps if args.steps != parser.get_default("steps") else 20000
        r = bench_single(args.task, steps, args.repeats, fast=args.fast)
        print(f"single env {r['env_id']} path={r['path']} threads={r['threads']} (random actions, resets)")
        header = f"{'env-steps/s':>14} {'min':>12} {'max':>12} {'per CPU-s':>12} {'episodes':>9}"
        print(f"{header} {'first step s':>13}")
        rates = (r["env_steps_per_s"], r["min_env_steps_per_s"], r["max_env_steps_per_s"])
        print(
            f"{rates[0]:>14,.0f} {rates[1]:>12,.0f} {rates[2]:>12,.0f} {r['env_steps_per_cpu_s']:>12,.0f} "
            f"{r['episodes']:>9} {r['first_step_s']:>13.2f}"
        )
        if args.json:
            print(json.dumps(r))
        return 0
    sizes = args.num_envs or list(DEFAULT_NUM_ENVS)
    if any(n < 1 for n in sizes):
        parser.error("--num-envs must be >= 1")

    results = []
    print(f"task={args.task} device={args.device} compile={args.compile} threads={torch.get_num_threads()}")
    if args.compile:
        print("(the first step of each N compiles the step core: expect tens of seconds per N on CPU)")
    header = (
        f"{'num_envs':>9} {'env-steps/s':>14} {'min':>12} {'max':>12} {'per CPU-s':>12} {'first step s':>13}"
    )
    print(f"{header} {'compiled':>9}")
    for n in sizes:
        r = bench_env(args.task, n, args.steps, args.device, args.compile, args.repeats)
        results.append(r)
        print(
            f"{n:>9} {r['env_steps_per_s']:>14,.0f} {r['min_env_steps_per_s']:>12,.0f} "
            f"{r['max_env_steps_per_s']:>12,.0f} {r['env_steps_per_cpu_s']:>12,.0f} "
            f"{r['first_step_s']:>13.2f} {r['compiled']!s:>9}",
            flush=True,
        )
    if args.json:
        out: dict[str, object] = dict(results[-1])
        if len(results) > 1:
            out["results"] = results
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
