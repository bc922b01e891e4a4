"""Speed of Stable-Baselines3's SAC (the paper's baseline, SB3 defaults) against N env copies and
``gradient_steps``, on the same batched env as PPO, in one run.

SB3's SAC does ``gradient_steps`` gradient steps (batch 256) per step of the vector env, i.e. per N
transitions; with the defaults (N = 1, gradient_steps = 1) nearly all the time goes into the one
gradient step per transition. More copies per gradient step changes what is learned (fewer updates per
transition: the replay ratio falls as 1/N); the defaults stay the paper's baseline and the flags that
set the others are ``curiofly train --algo sac --num-envs N --sac.gradient-steps G``.

    .venv/bin/python benchmarks/sac_scaling.py --task hover --json
    .venv/bin/python benchmarks/sac_scaling.py --grid 1:1,16:1,16:4,64:1 --steps 4096 --json

Each row: env-steps/s and gradient-steps/s of ``model.learn`` over ``--steps`` env steps after the
defaults' 100 learning-start steps and a short warm-up; the last line (with --json) holds every row.
"""

from __future__ import annotations

import argparse
import json
import time

import torch
from stable_baselines3 import SAC

from curiofly.algos.sac_config import SACConfig
from curiofly.algos.sb3_vec_env import SB3VecEnv
from curiofly.envs import make_env


def bench_sac(task: str, num_envs: int, gradient_steps: int, steps: int, seed: int = 0,
              compile: bool = False) -> dict[str, float | int]:  # fmt: skip
    """Time ``steps`` env steps of SB3 SAC training (learning already started)."""
    env = make_env(task, num_envs=num_envs, seed=seed, compile=compile)  # type: ignore[arg-type]
    vec = SB3VecEnv(env)
    kwargs = SACConfig(gradient_steps=gradient_steps).sb3_kwargs()
    model = SAC("MlpPolicy", vec, seed=seed, device="cpu", verbose=0, **kwargs)
    start = max(kwargs["learning_starts"], 0) + 8 * num_envs  # past learning_starts, a few updates warm
    model.learn(total_timesteps=start)
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=False)
    elapsed = time.perf_counter() - t0
    vector_steps = -(-steps // num_envs)
    return {
        "num_envs": num_envs,
        "gradient_steps": gradient_steps,
        "env_steps_per_s": vector_steps * num_envs / elapsed,
        "gradient_steps_per_s": vector_steps * gradient_steps / elapsed,
        "replay_ratio": gradient_steps / num_envs,
    }


def main(argv: list[str] | None = None) -> int:
    """Run the grid; print a table and, with --json, one JSON list on the last line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", choices=("l2fc", "hover"), default="hover")
    parser.add_argument(
        "--grid",
        default="1:1,4:1,16:1,64:1,16:4,16:16",
        help="NUM_ENVS:GRADIENT_STEPS pairs, comma-separated (1:1: SB3's defaults)",
    )
    parser.add_argument("--steps", type=int, default=2048, help="timed env steps per setting")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (0: torch's default)")
    parser.add_argument("--env-compile", action="store_true", help="torch.compile the env's step")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.set_flush_denormal(True)
    rows = []
    print("| N | gradient_steps | replay ratio | env-steps/s | gradient-steps/s |")
    print("|---|---|---|---|---|")
    for item in args.grid.split(","):
        n, g = (int(x) for x in item.split(":"))
        r = bench_sac(args.task, n, g, args.steps, compile=args.env_compile)
        rows.append(r)
        print(f"| {n} | {g} | {r['replay_ratio']:.3g} | {r['env_steps_per_s']:,.0f} | "
              f"{r['gradient_steps_per_s']:,.0f} |", flush=True)  # fmt: skip
    if args.json:
        print(json.dumps(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
