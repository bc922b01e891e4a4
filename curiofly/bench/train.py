"""``curiofly bench train``: end-to-end env-steps/s of training (rollout + update), paper hyperparameters.

Times whole `Trainer` iterations -- N * T env steps with the policy, the value pass, GAE and 15 epochs
of minibatch-512 Adam over the rollout -- after warm-up iterations (the first one includes the env's
torch.compile). Also reports where the time goes and the update's achieved GFLOP/s against the
analytic FLOP count of the three (or two) 28 -> 256 -> (266) -> 256 networks.

With ``--algo ppo-icm`` / ``ppo-hcm`` the window holds a whole number of the module's training periods
(``train_every`` PPO updates) and starts and ends at the same phase of the schedule (just after an
update that started a training), so a background training in flight at its end stands for the one in
flight at its start: the figure is the steady-state end-to-end rate with curiosity training included.
A random policy's episodes are far shorter than HCM's 2n-step window, so by default the bench lets
HCM's segments cross episode ends: every step is then a centre and pays for its bonus, the cost late
in training when episodes are long (``--within-episodes`` times the run's own setting instead).

    curiofly bench train --algo ppo --json
    curiofly bench train --algo ppo-hcm --json   # the paper's PPO+HCM (issue bar: 1500 env-steps/s)
    curiofly bench train --heads 2               # the two-head update alone, r_int = 0

The Stable-Baselines3 comparison on the same env is ``benchmarks/sb3_ppo_compare.py``.
"""

from __future__ import annotations

import dataclasses
import json
import time
from typing import Any, Literal

import torch

from curiofly.bench.machine import machine_info
from curiofly.cli_parser import OneLineErrorParser
from curiofly.curiosity.base import CuriosityBlock, CuriosityModule

__all__ = ["TrainBench", "ZeroCuriosity", "bench_train", "main", "matmul_peaks", "update_flops"]


class ZeroCuriosity(CuriosityModule):
    """r_int = 0, no training: gives the trainer its second value head at no curiosity cost."""

    def intrinsic_reward(self, block: CuriosityBlock) -> torch.Tensor:
        return torch.zeros_like(block.rewards)

    def observe(self, block: CuriosityBlock) -> None:
        return None

    def update(self, ppo_update: int) -> dict[str, float]:
        return {}

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        return None


def update_flops(samples: int, epochs: int, heads: int, obs_dim: int = 38, split: int = 28, hidden: int = 256,
                 act_dim: int = 4) -> float:  # fmt: skip
    """FLOPs of the PPO update's matmuls: forward, input gradients (not of layer 1) and weight gradients."""
    first, second = 2 * split * hidden, 2 * (hidden + obs_dim - split) * hidden
    per_net = lambda out: 2 * first + 3 * second + 3 * 2 * hidden * out  # noqa: E731
    return float(samples * epochs * (per_net(act_dim) + heads * per_net(1)))


def matmul_peaks(device: str = "cpu", size: int = 1024, seconds: float = 0.3) -> dict[str, float]:
    """GFLOP/s of a large square matmul in float32 and (where native) bfloat16 on this device and thread
    setting: the peak the update's figure is compared against. Median of 5 timings."""
    from curiofly.nets.precision import bf16_matmul_supported

    out: dict[str, float] = {}
    dtypes = [torch.float32] + ([torch.bfloat16] if bf16_matmul_supported(device) else [])
    for dtype in dtypes:
        a = torch.randn(size, size, device=device).to(dtype)
        b = torch.randn(size, size, device=device).to(dtype)
        a @ b  # warm-up (oneDNN builds its kernel)
        t0 = time.perf_counter()
        reps = 0
        while time.perf_counter() - t0 < seconds / 5 or reps < 2:
            a @ b
            reps += 1
        rates = []
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(reps):
                a @ b
            if device != "cpu" and torch.cuda.is_available():
                torch.cuda.synchronize()
            rates.append(2 * size**3 * reps / (time.perf_counter() - t0) / 1e9)
        out[str(dtype).removeprefix("torch.")] = sorted(rates)[2]
    return out


def bench_train(iterations: int = 3, measure_peaks: bool = True, **settings: Any) -> dict[str, Any]:
    """Time ``iterations`` training iterations of a `TrainBench` built from ``settings`` (its arguments,
    warm-up included); return the figures as a dict (`TrainBench.measure`)."""
    return TrainBench(**settings).measure(iterations, measure_peaks=measure_peaks)


class TrainBench:
    """A warmed-up `Trainer` on the paper's configuration whose iterations can be timed window by window.

    `bench_train` times one window; a side-by-side comparison (``benchmarks/sb3_ppo_compare.py
    --rounds``) alternates windows of this and another library's trainer, so that a host whose speed
    drifts slows both alike. The paper preset's PPO config for ``algo`` on ``task``, with N =
    ``num_envs`` copies of T = ``steps_per_env`` steps, ``heads`` value heads (2 without curiosity: a
    zero r_int), ``matmul_dtype``, and ``epochs`` / ``minibatch_size`` where given; ``warmup`` untimed
    iterations first (rounded up so that a curiosity module's training period starts each window).
    ``background`` ('off' | 'exact' | 'overlap'; None: the config's default) sets HCM's background
    training; ``within_episodes`` keeps HCM's segments inside episodes (the module docstring).
    """

    def __init__(
        self,
        algo: Literal["ppo", "ppo-icm", "ppo-hcm"] = "ppo",
        task: Literal["l2fc", "hover"] = "l2fc",
        num_envs: int = 16,
        steps_per_env: int = 1024,
        warmup: int = 1,
        heads: int = 1,
        threads: int = 1,
        update_threads: int = 0,
        curiosity_threads: int = 0,
        env_compile: Literal["on", "off", "auto"] = "on",
        device: str = "cpu",
        seed: int = 0,
        matmul_dtype: Literal["auto", "float32", "bfloat16"] = "auto",
        within_episodes: bool = False,
        background: Literal["off", "exact", "overlap"] | None = None,
        epochs: int | None = None,
        minibatch_size: int | None = None,
        compile_update: bool = False,
        keep_heap: bool = True,
    ) -> None:
        from curiofly.curiosity.config import HCMConfig
        from curiofly.runtime import configure_process
        from curiofly.train.config import PPOAlgo
        from curiofly.train.presets import preset_config
        from curiofly.train.trainer import Trainer

        base = preset_config("paper", algo, task)
        p = base.algo
        assert isinstance(p, PPOAlgo)
        curiosity_config = p.curiosity
        if isinstance(curiosity_config, HCMConfig):
            curiosity_config = dataclasses.replace(
                curiosity_config, cross_episodes=curiosity_config.cross_episodes or not within_episodes
            )
            if background is not None:
                curiosity_config = dataclasses.replace(curiosity_config, background_training=background)
        ppo_algo = dataclasses.replace(
            p,
            curiosity=curiosity_config,
            steps_per_env=steps_per_env,
            net=dataclasses.replace(p.net, matmul_dtype=matmul_dtype),
            ppo=dataclasses.replace(
                p.ppo,
                epochs=p.ppo.epochs if epochs is None else epochs,
                minibatch_size=p.ppo.minibatch_size if minibatch_size is None else minibatch_size,
                compile_update=compile_update,
            ),
        )
        cfg = dataclasses.replace(
            base,
            algo=ppo_algo,
            num_envs=num_envs,
            threads=threads,
            update_threads=update_threads,
            curiosity_threads=curiosity_threads,
            env_compile=env_compile,
            device=device,
            seed=seed,
            keep_heap=keep_heap,
        )
        self.cfg, self.algo, self.ppo_algo = cfg, algo, ppo_algo
        self.background = (
            curiosity_config.background_training if isinstance(curiosity_config, HCMConfig) else None
        )
        configure_process(cfg.threads, cfg.flush_denormal, cfg.device, heap=cfg.keep_heap)
        curiosity = (lambda env: ZeroCuriosity()) if curiosity_config is None and heads == 2 else None  # noqa: E731
        self.heads = 1 if curiosity is None and curiosity_config is None else 2
        self.period = 1 if curiosity_config is None else curiosity_config.train_every
        if self.period > 1:  # windows start just after an update that trains: warm-up of 1 + k x period
            warmup = 1 + -(-max(warmup - 1, 0) // self.period) * self.period
        self.trainer = Trainer(cfg, curiosity=curiosity)
        t0 = time.perf_counter()
        for _ in range(warmup):
            self.trainer.iterate()
        self.warmup_s = time.perf_counter() - t0

    def measure(self, iterations: int, measure_peaks: bool = True) -> dict[str, Any]:
        """Time ``iterations`` more iterations (rounded up to whole curiosity training periods); with
        ``measure_peaks`` also the float32 / bfloat16 matmul peaks (`matmul_peaks`) right after."""
        cfg, ppo_algo, trainer = self.cfg, self.ppo_algo, self.trainer
        if cfg.threads > 0:  # another library's window in between may have set its own
            torch.set_num_threads(cfg.threads)
        iterations = -(-iterations // self.period) * self.period
        rollout = update = curious = 0.0
        trainings, centres = 0.0, []
        faults = _page_faults()
        t0 = time.perf_counter()
        for _ in range(iterations):
            m = trainer.iterate()
            rollout += m["time/rollout_s"]
            update += m["time/update_s"]
            curious += m["time/curiosity_s"]
            trainings += m.get("curiosity/trained", 0.0)
            if "curiosity/centre_fraction" in m:
                centres.append(m["curiosity/centre_fraction"])
        total = time.perf_counter() - t0
        faults = _page_faults() - faults
        if trainer.curiosity is not None:
            trainer.curiosity.wait()
        rollout_size = cfg.num_envs * ppo_algo.steps_per_env
        steps = iterations * rollout_size
        net = ppo_algo.net
        flops = update_flops(
            rollout_size, ppo_algo.ppo.epochs, self.heads, hidden=net.hidden, split=net.split
        )
        mm_dtype = trainer.model.policy.matmul_dtype or torch.float32
        peaks = matmul_peaks(cfg.device) if measure_peaks else {}
        return {
            "env_steps_per_s": steps / total,
            "algo": self.algo,
            "task": cfg.task_name,
            "heads": self.heads,
            "num_envs": cfg.num_envs,
            "steps_per_env": ppo_algo.steps_per_env,
            "rollout_size": rollout_size,
            "epochs": ppo_algo.ppo.epochs,
            "minibatch_size": ppo_algo.ppo.minibatch_size,
            "iterations": iterations,
            "rollout_s_per_iter": rollout / iterations,
            "update_s_per_iter": update / iterations,
            "curiosity_s_per_iter": curious / iterations,
            "curiosity_trainings": trainings,
            "centre_fraction": sum(centres) / len(centres) if centres else None,
            "background_training": self.background,
            "rollout_env_steps_per_s": steps / rollout,
            "update_gflop_per_iter": flops / 1e9,
            "update_gflop_per_s": flops * iterations / update / 1e9,
            "warmup_s": self.warmup_s,
            "page_faults_per_iter": faults / iterations,
            "keep_heap": cfg.keep_heap,
            "env_compiled": bool(getattr(trainer.env, "compiled", False)),
            "threads": torch.get_num_threads(),
            "update_threads": trainer.ppo.update_threads,
            "curiosity_threads": getattr(trainer.curiosity, "train_threads", None),
            "device": cfg.device,
            "matmul_dtype": str(mm_dtype).removeprefix("torch."),
            "compile_update": ppo_algo.ppo.compile_update,
            # The update's rate is counted against the peak of its second-layer dtype (90 % of its FLOPs).
            "update_peak_gflop_per_s": peaks.get(str(mm_dtype).removeprefix("torch.")),
            "peak_float32_gflop_per_s": peaks.get("float32"),
            "peak_bfloat16_gflop_per_s": peaks.get("bfloat16"),
            **machine_info(),
        }


def _page_faults() -> int:
    """Minor and major page faults of this process so far (all threads); 0 where unknown."""
    try:
        import resource
    except ImportError:  # Windows
        return 0
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_minflt + usage.ru_majflt


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv``, run the benchmark, print a summary (and JSON on the last line with --json)."""
    parser = OneLineErrorParser(prog="curiofly bench train", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--algo",
        choices=("ppo", "ppo-icm", "ppo-hcm"),
        default="ppo",
        help="plain PPO, or two-head PPO with ICM / the paper's HCM (paper configuration)",
    )
    parser.add_argument("--task", choices=("l2fc", "hover"), default="l2fc")
    parser.add_argument("--num-envs", type=int, default=16, help="N parallel copies")
    parser.add_argument("--steps-per-env", type=int, default=1024, help="T; N * T = rollout (paper: 16384)")
    parser.add_argument("--iterations", type=int, default=3, help="timed iterations")
    parser.add_argument("--warmup", type=int, default=1, help="untimed iterations first (env compile)")
    parser.add_argument(
        "--heads", type=int, choices=(1, 2), default=1, help="value heads (2: as PPO+curiosity)"
    )
    parser.add_argument("--threads", type=int, default=1, help="torch threads (0: torch's default)")
    parser.add_argument("--update-threads", type=int, choices=(0, 1, 2), default=0,
                        help="threads of the PPO update: 2 runs the policy's and the value heads' steps "
                        "side by side (0: TrainConfig's auto rule)")  # fmt: skip
    parser.add_argument("--curiosity-threads", type=int, choices=(0, 1, 2), default=0,
                        help="threads of HCM's training: 2 runs sub-modules A and B side by side "
                        "(0: TrainConfig's auto rule)")  # fmt: skip
    parser.add_argument("--env-compile", choices=("on", "off", "auto"), default="on")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--matmul-dtype", choices=("auto", "float32", "bfloat16"), default="auto",
                        help="dtype of the networks' second-layer matmuls (auto: bfloat16 where AMX / "
                        "AVX512-BF16 runs it natively; float32 forces the paper's precision)")  # fmt: skip
    parser.add_argument("--compile-update", action="store_true",
                        help="torch.compile the fused PPO minibatch step")  # fmt: skip
    parser.add_argument(
        "--within-episodes",
        action="store_true",
        help="HCM: keep the run's rule that segments stay within episodes (with a random "
        "policy almost no step is then a centre)",
    )
    parser.add_argument(
        "--background",
        choices=("off", "exact", "overlap", "config"),
        default="config",
        help="HCM's background training (config: the HCMConfig default, 'overlap')",
    )
    parser.add_argument("--no-keep-heap", dest="keep_heap", action="store_false",
                        help="let glibc hand freed memory back to the kernel (its default; TrainConfig."
                        "keep_heap), so that large tensors fault fresh pages in")  # fmt: skip
    parser.add_argument("--json", action="store_true", help="print one JSON object on the last line")
    args = parser.parse_or_status(argv)
    if isinstance(args, int):
        return args
    if args.iterations < 1 or args.warmup < 0 or args.num_envs < 1 or args.steps_per_env < 1:
        parser.error("--iterations, --num-envs, --steps-per-env must be >= 1 and --warmup >= 0")
    background = None if args.background == "config" else args.background
    r = bench_train(args.iterations, algo=args.algo, task=args.task, num_envs=args.num_envs,
                    steps_per_env=args.steps_per_env, warmup=args.warmup, heads=args.heads,
                    threads=args.threads, update_threads=args.update_threads,
                    curiosity_threads=args.curiosity_threads,
                    env_compile=args.env_compile, device=args.device,
                    matmul_dtype=args.matmul_dtype, within_episodes=args.within_episodes,
                    background=background, compile_update=args.compile_update,
                    keep_heap=args.keep_heap)  # fmt: skip
    head = (
        f"{args.algo} on {r['task']}, {r['heads']} value head(s), N={r['num_envs']} x T={r['steps_per_env']}"
    )
    print(
        f"{head}, {r['epochs']} epochs x minibatch {r['minibatch_size']}, threads={r['threads']} "
        f"(update: {r['update_threads']}, curiosity training: {r['curiosity_threads']}), "
        f"matmuls {r['matmul_dtype']}\n"
        f"  machine      {r['cpu']}, {r['cpu_count']} cores, bfloat16 native: {r['bf16_native']}\n"
        f"  end to end   {r['env_steps_per_s']:>9,.0f} env-steps/s\n"
        f"  rollout      {r['rollout_s_per_iter']:>9.2f} s/iter  "
        f"({r['rollout_env_steps_per_s']:,.0f} env-steps/s)\n"
        f"  update       {r['update_s_per_iter']:>9.2f} s/iter  ({r['update_gflop_per_iter']:.0f} GFLOP, "
        f"{r['update_gflop_per_s']:.0f} GFLOP/s; peak here: "
        f"float32 {r['peak_float32_gflop_per_s'] or 0:.0f}, "
        f"bfloat16 {r['peak_bfloat16_gflop_per_s'] or 0:.0f})\n"
        f"  warm-up      {r['warmup_s']:>9.1f} s  (env compiled: {r['env_compiled']})\n"
        f"  page faults  {r['page_faults_per_iter']:>9,.0f} per iter  (heap kept: {r['keep_heap']})"
    )
    if r["heads"] == 2 and args.algo != "ppo":
        fraction = r["centre_fraction"]
        print(
            f"  curiosity    {r['curiosity_s_per_iter']:>9.2f} s/iter  "
            f"({r['curiosity_trainings']:.0f} training(s) in {r['iterations']} iterations"
            + (f", {fraction:.0%} of steps are centres" if fraction is not None else "")
            + (f", background training {r['background_training']}" if r["background_training"] else "")
            + ")"
        )
    if args.json:
        print(json.dumps(r))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
