"""HCM's training step against an earlier revision's networks and buffer, A B A B in one process.

One scheduled HCM training is ``train_steps`` (100) Adam steps, each on K = 5 minibatches of 512
segments per kind (SPEC §7): a minibatch gather from the segment buffer, the losses of all ten networks,
their backward pass, the per-network clip and Adam. This script times that step with this checkout's
``curiofly/curiosity/hcm.py``, ``hcm_nets.py`` and ``buffer.py`` and with the same three files at
``--baseline`` (a git revision), alternating every ``--steps`` steps so that a machine's drifting load
hits both alike. Each version's `HCM` module times its own ``train_now``; both start from the same
weights, a fresh Adam and the same buffer (synthetic flight-like rows), so each does the same work.
Reports medians of the per-step wall time (one torch thread each), their ratio, and the achieved
GFLOP/s of the step's matmuls against the bfloat16 / float32 peaks measured in the same run.
``--train-threads 2`` times this checkout's step on two threads (`HCM`'s ``train_threads``; the
baseline keeps one).

    .venv/bin/python benchmarks/hcm_train_ab.py --baseline HEAD~3 --json
    .venv/bin/python benchmarks/hcm_train_ab.py --baseline HEAD --train-threads 2 --json

Without ``--baseline`` only this checkout is timed. The last line (with --json) is one JSON object.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType

import torch

ROOT = Path(__file__).resolve().parents[1]


def train_step_flops(members: int, batch: int, n: int, state_dim: int, channels: int, hidden: int) -> float:
    """Matmul FLOPs of one HCM training step (forward, input and weight gradients) over both kinds.

    Per member and segment: A's and B's MLPs (inverse 2F -> H -> 9, forward F + 9 -> H -> F), B's reward
    encoder (n -> F) and decoder (F -> n), and the convolutions and A's reconstruction as row-pair matmuls
    (2 (D + 2) -> C per position; the three encoders and W_aᵀ). Every matmul costs 3x its forward FLOPs
    (its input feeds a trained encoder, so the input gradient is needed too).
    """
    f = channels * (n // 2)
    mlp = 2 * (2 * f * hidden + hidden * 9 + (f + 9) * hidden + hidden * f)
    reward_b = 2 * (n * f + f * n)
    convs = 4 * 2 * (n // 2) * 2 * (state_dim + 2) * channels
    return float(3 * members * batch * (2 * mlp + reward_b + convs))


def _module_at(
    revision: str, relative: str, name: str, directory: Path, renamed: dict[str, str] | None = None
) -> ModuleType:
    """``relative`` as it was at git ``revision``, imported as a module called ``name``; ``renamed``
    maps the absolute module names it imports from to others (the baseline's own copies)."""
    source = subprocess.run(
        ["git", "-C", str(ROOT), "show", f"{revision}:{relative}"], check=True, capture_output=True, text=True
    ).stdout
    for old, new in (renamed or {}).items():
        source = source.replace(f"from {old} import", f"from {new} import")
    path = directory / f"{name}.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def _flight_rows(count: int, channels: int, generator: torch.Generator) -> torch.Tensor:
    """Stored rows [position, rotation matrix, Γ, 1] like a flight's: metres-scale positions that drift,
    matrix entries in [-1, 1], rounded to 2 decimals as HCM stores them, a sparse Γ."""
    rows = torch.rand(count, channels, generator=generator) * 2.0 - 1.0
    rows[:, :3] = torch.cumsum(torch.randn(count, 3, generator=generator) * 0.02, 0).remainder(10.0)
    rows[:, -2] = (torch.rand(count, generator=generator) < 0.01).float() * 500.0
    rows[:, -1] = 1.0
    return rows.mul(100.0).round().div(100.0)


def _trainer(hcm_module, nets_module, buffer_module, config, buffer_state: dict, threads: int = 1):
    """An `HCM` of ``hcm_module`` whose networks and buffer are those of ``nets_module`` /
    ``buffer_module`` (this checkout's or an earlier revision's), with the same initial weights, a fresh
    Adam and the buffer ``buffer_state``: its `HCM.train_now` is the step being timed,
    ``config.train_steps`` steps a call, on ``threads`` threads (a revision before the option: 1)."""
    extra = {"train_threads": threads} if threads != 1 else {}
    hcm = hcm_module.HCM(config, obs_dim=38, act_dim=4, num_envs=16, device="cpu", seed=0, **extra)
    cfg = config
    nets = nets_module.HCMNetworks(
        cfg.ensemble_size, cfg.segment_length, cfg.state_dim, cfg.feature_channels, cfg.hidden,
        generator=torch.Generator().manual_seed(0),
    )  # fmt: skip
    nets.load_state_dict(hcm.nets.state_dict())
    hcm.nets = hcm.scoring_nets = nets
    hcm.optimiser = torch.optim.Adam(nets.parameters(), lr=cfg.learning_rate, fused=True)
    hcm.buffer = buffer_module.SegmentBuffer(cfg.buffer_size, cfg.window, cfg.state_dim + 2, "cpu")
    hcm.buffer.load_state_dict(buffer_state)
    return hcm


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default="", help="a git revision to time against (default: none)")
    parser.add_argument("--rounds", type=int, default=6, help="timed rounds per variant (alternating)")
    parser.add_argument("--steps", type=int, default=5, help="training steps per round")
    parser.add_argument("--batch-size", type=int, default=512, help="segments per member (SPEC: 512)")
    parser.add_argument("--segments", type=int, default=65536, help="segments in the buffer (SPEC: 65536)")
    parser.add_argument("--compute-dtype", choices=("auto", "float32", "bfloat16"), default="auto")
    parser.add_argument("--train-threads", type=int, choices=(1, 2), default=1,
                        help="threads of this checkout's training step (the baseline's: 1)")  # fmt: skip
    parser.add_argument("--no-peaks", action="store_true", help="skip measuring the matmul peaks")
    parser.add_argument("--no-keep-heap", dest="keep_heap", action="store_false",
                        help="leave glibc's malloc as it is (a training keeps its heap: "
                        "TrainConfig.keep_heap)")  # fmt: skip
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.rounds < 1 or args.steps < 1:
        parser.error("--rounds and --steps must be >= 1")

    from curiofly.bench.train import matmul_peaks
    from curiofly.curiosity import buffer, hcm, hcm_nets
    from curiofly.curiosity.config import HCMConfig
    from curiofly.runtime import keep_heap

    torch.set_num_threads(1)
    if args.keep_heap:  # both variants in this one process alike, as in a training
        keep_heap()
    config = HCMConfig(batch_size=args.batch_size, compute_dtype=args.compute_dtype, train_steps=args.steps)
    rows = _flight_rows(args.segments + config.window, config.state_dim + 2, torch.Generator().manual_seed(2))
    filled = buffer.SegmentBuffer(config.buffer_size, config.window, config.state_dim + 2, "cpu")
    filled.add(rows, torch.arange(args.segments))
    state = filled.state_dict()

    variants = {"this": _trainer(hcm, hcm_nets, buffer, config, state, args.train_threads)}
    dtype = variants["this"].compute_dtype
    with tempfile.TemporaryDirectory() as tmp:
        if args.baseline:
            old_nets = _module_at(
                args.baseline, "curiofly/curiosity/hcm_nets.py", "hcm_nets_baseline", Path(tmp)
            )
            old_buffer = _module_at(
                args.baseline, "curiofly/curiosity/buffer.py", "buffer_baseline", Path(tmp)
            )
            renamed = {"curiofly.curiosity.hcm_nets": old_nets.__name__}
            renamed["curiofly.curiosity.buffer"] = old_buffer.__name__
            old_hcm = _module_at(
                args.baseline, "curiofly/curiosity/hcm.py", "hcm_baseline", Path(tmp), renamed
            )
            variants = {"baseline": _trainer(old_hcm, old_nets, old_buffer, config, state), **variants}
        for variant in variants.values():
            variant.train_now()  # warm-up: oneDNN builds its kernels
        times: dict[str, list[float]] = {name: [] for name in variants}
        for _ in range(args.rounds):
            for name, variant in variants.items():
                t0 = time.perf_counter()
                variant.train_now()
                times[name].append((time.perf_counter() - t0) / args.steps)

    cfg = config
    scheduled = HCMConfig().train_steps  # the steps of one scheduled training (SPEC §7: 100)
    flops = train_step_flops(cfg.ensemble_size, cfg.batch_size, cfg.segment_length, cfg.state_dim,
                             cfg.feature_channels, cfg.hidden)  # fmt: skip
    result: dict = {
        "compute_dtype": dtype, "step_gflop": flops / 1e9, "batch_size": cfg.batch_size,
        "train_threads": args.train_threads, "keep_heap": args.keep_heap,
    }  # fmt: skip
    for name, ts in times.items():
        median = statistics.median(ts)
        result[name] = {
            "step_ms": 1e3 * median,
            "gflop_per_s": flops / median / 1e9,
            "training_s": median * scheduled,
            "rounds_ms": [1e3 * t for t in ts],
        }
        print(f"{name:>9}: {1e3 * median:7.1f} ms per step, {flops / median / 1e9:6.1f} GFLOP/s, "
              f"{median * scheduled:5.1f} s per training of {scheduled} steps")  # fmt: skip
    if "baseline" in times:
        ratios = [b / t for b, t in zip(times["baseline"], times["this"], strict=True)]
        result["speedup"] = statistics.median(ratios)
        result["speedup_range"] = [min(ratios), max(ratios)]
        print(f"  speed-up: {result['speedup']:.2f}x (rounds {min(ratios):.2f}-{max(ratios):.2f})")
    if not args.no_peaks:
        result["peak_gflop_per_s"] = matmul_peaks()
        print(f"  matmul peaks (GFLOP/s): {result['peak_gflop_per_s']}")
    if args.json:
        print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
