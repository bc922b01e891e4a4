"""A soak of the run loop: train, checkpoint, evaluate, resume, evaluate, again and again, for a set time;
records the process's resident memory (RSS) and open file handles every ``--sample-every`` seconds and
reports their drift.

Each cycle trains a fresh small run (Hover, PPO by default) for ``--iterations`` iterations with a
checkpoint every iteration, evaluates it, resumes it for as many iterations more, evaluates it again and
deletes its folder, so that nothing a run legitimately keeps grows from cycle to cycle: what drifts is
what the process leaks. The baseline is the first sample after the first cycle (imports, allocator pools
and caches warmed up); drift = (last - baseline) / baseline. Linux (reads /proc/self).

Run: .venv/bin/python benchmarks/soak.py [--minutes 30] [--sample-every 60]
Prints one line per sample and, last, one JSON line (samples, drift_percent of RSS and of open files).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

import torch

from curiofly.train.cli import parse_config
from curiofly.train.evaluate import evaluate_run
from curiofly.train.runner import train


def rss_mb() -> float:
    """Resident set size of this process, MB (VmRSS of /proc/self/status)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status")


def open_files() -> int:
    """File descriptors this process holds open."""
    return len(os.listdir("/proc/self/fd"))


def cycle(
    root: Path,
    index: int,
    algo: str,
    iterations: int,
    episodes: int,
    num_envs: int,
    steps_per_env: int,
    time_limit: int,
) -> None:
    """One train -> evaluate -> resume -> evaluate round on a fresh run folder, then its removal. Hover's
    episodes are cut at ``time_limit`` steps so that an evaluation takes seconds whatever the policy
    does."""
    steps = num_envs * steps_per_env
    flags = (
        f"--algo {algo} --task hover --num-envs {num_envs} --steps-per-env {steps_per_env} --ppo.epochs 2 "
        f"--ppo.minibatch-size {min(512, steps)} --hover.time-limit {time_limit} --env-compile off "
        f"--output.checkpoint-every 1 --output.eval-episodes 0 --output.no-progress --threads 1 "
        f"--total-steps {steps * iterations} --out {root} --name cycle{index}"
    )
    run = train(parse_config(flags.split()), echo=False).run_dir
    evaluate_run(run, episodes, trajectories=1)
    train(parse_config(["--resume", str(run), "--total-steps", str(2 * steps * iterations)]), echo=False)
    evaluate_run(run, episodes, trajectories=1)
    shutil.rmtree(run)


def soak(
    minutes: float,
    sample_every: float,
    algo: str = "ppo",
    iterations: int = 3,
    episodes: int = 16,
    num_envs: int = 16,
    steps_per_env: int = 64,
    time_limit: int = 300,
) -> dict:
    """Cycle for ``minutes``; RSS (MB) and open files sampled every ``sample_every`` s after each cycle."""
    samples: list[dict[str, float]] = []
    start = time.perf_counter()
    next_sample = 0.0
    cycles = 0
    with tempfile.TemporaryDirectory(prefix="curiofly-soak-") as tmp:
        while True:
            cycle(Path(tmp), cycles, algo, iterations, episodes, num_envs, steps_per_env, time_limit)
            cycles += 1
            elapsed = time.perf_counter() - start
            if elapsed >= next_sample or elapsed >= minutes * 60:
                samples.append({"t_s": round(elapsed, 1), "cycles": cycles, "rss_mb": round(rss_mb(), 1),
                                "open_files": open_files()})  # fmt: skip
                print(json.dumps(samples[-1]), flush=True)
                next_sample = elapsed + sample_every
            if elapsed >= minutes * 60:
                break
    first, last = samples[0], samples[-1]

    def drift(key: str) -> float:
        return 100.0 * (last[key] - first[key]) / first[key]

    return {
        "minutes": minutes,
        "cycles": cycles,
        "algo": algo,
        "samples": samples,
        "rss_mb_baseline": first["rss_mb"],
        "rss_mb_last": last["rss_mb"],
        "rss_drift_percent": round(drift("rss_mb"), 2),
        "open_files_baseline": first["open_files"],
        "open_files_last": last["open_files"],
        "open_files_drift_percent": round(drift("open_files"), 2),
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--sample-every", type=float, default=60.0, help="seconds between samples")
    parser.add_argument("--algo", choices=("ppo", "ppo-hcm", "ppo-icm"), default="ppo")
    parser.add_argument("--iterations", type=int, default=3, help="iterations before and after each resume")
    parser.add_argument("--episodes", type=int, default=16, help="episodes of each evaluation")
    parser.add_argument("--num-envs", type=int, default=16)
    parser.add_argument("--steps-per-env", type=int, default=64)
    parser.add_argument("--time-limit", type=int, default=300, help="Hover's episode limit, steps")
    args = parser.parse_args(argv)
    sizes = (args.iterations, args.episodes, args.num_envs, args.steps_per_env, args.time_limit)
    if args.minutes < 0 or args.sample_every <= 0 or min(sizes) < 1:
        parser.error("--minutes must be >= 0, --sample-every > 0, the sizes >= 1")
    torch.set_num_threads(1)
    out = soak(args.minutes, args.sample_every, args.algo, *sizes)
    rss = f"RSS {out['rss_mb_baseline']} -> {out['rss_mb_last']} MB"
    print(f"{out['cycles']} cycles in {args.minutes} min: {rss} "
          f"({out['rss_drift_percent']:+.2f} %), open files {out['open_files_baseline']} -> "
          f"{out['open_files_last']} ({out['open_files_drift_percent']:+.2f} %)")  # fmt: skip
    print(json.dumps(out))


if __name__ == "__main__":
    main()
