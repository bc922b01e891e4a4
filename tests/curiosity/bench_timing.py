"""Time HCM and ICM on the paper's shapes (a script, not a test).

    .venv/bin/python tests/curiosity/bench_timing.py [--dtype auto|float32|bfloat16] [--threads 1]

Prints JSON: seconds for intrinsic_reward + observe of one (T = 1024, N = 16) block, and for one
scheduled update() (HCM: 100 steps x minibatch 512 x 10 networks) on a full buffer.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable

import torch

from curiofly.curiosity import CuriosityBlock, CuriosityModule, HCMConfig, ICMConfig, make_curiosity


def synthetic_block(t: int, n: int, generator: torch.Generator, episode: int = 1500) -> CuriosityBlock:
    """Smooth random flight-like data with an episode end every ~``episode`` steps per copy."""
    obs = torch.randn(t + 1, n, 38, generator=generator).cumsum(0) * 0.01
    ends = torch.rand(t, n, generator=generator) < 1.0 / episode
    return CuriosityBlock(
        obs[:-1],
        torch.randn(t, n, 4, generator=generator),
        obs[1:],
        torch.randn(t, n, generator=generator),
        ends,
        torch.zeros(t, n, dtype=torch.bool),
    )


def timed(fn: Callable[[], object]) -> tuple[float, float]:
    """(wall-clock, process CPU) seconds of one call; CPU time is what a busy shared machine hides."""
    wall, cpu = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - wall, time.process_time() - cpu


def bench(module: CuriosityModule, blocks: list[CuriosityBlock]) -> dict[str, float]:
    """Fill the buffer block by block, then time a scheduled update."""
    per_block = [timed(lambda b=b: (module.intrinsic_reward(b), module.observe(b))) for b in blocks]
    module.update(1)  # off schedule: metrics only
    train_wall, train_cpu = timed(lambda: module.update(0))
    module.intrinsic_reward(blocks[-1])
    metrics = module.update(1)
    steady = per_block[2:] or per_block
    return {
        "reward_plus_observe_s_first": per_block[0][0],
        "reward_plus_observe_s_steady": sum(w for w, _ in steady) / len(steady),
        "reward_plus_observe_cpu_s_steady": sum(c for _, c in steady) / len(steady),
        "scheduled_update_s": train_wall,
        "scheduled_update_cpu_s": train_cpu,
        **{k: v for k, v in metrics.items() if "buffer" in k or "fraction" in k},
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--dtype", default="auto", choices=["auto", "float32", "bfloat16"])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--kinds", default="hcm,icm")
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: leave as is)")
    parser.add_argument("--train-steps", type=int, default=100, help="Adam steps of the timed update")
    parser.add_argument("--blocks", type=int, default=6, help="blocks observed before training")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    g = torch.Generator().manual_seed(0)
    t, n = 1024, 16
    blocks = [
        CuriosityBlock(*(x.to(args.device) for x in synthetic_block(t, n, g))) for _ in range(args.blocks)
    ]
    out: dict[str, object] = {"threads": torch.get_num_threads(), "device": args.device}
    for kind in args.kinds.split(","):
        config_type = HCMConfig if kind == "hcm" else ICMConfig
        cfg = config_type(compute_dtype=args.dtype, train_steps=args.train_steps)
        module = make_curiosity(kind, cfg, 38, 4, n, args.device, seed=0)
        out[kind] = {
            "compute_dtype": module.compute_dtype,
            "train_steps": args.train_steps,
            **bench(module, blocks),
        }
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
