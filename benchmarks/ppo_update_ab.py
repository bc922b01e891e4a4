"""The PPO update's fused kernels against a saved earlier version of ``ppo_fused``, A B A B in one process.

Times whole training iterations (rollout + values + GAE + the 15 x 32 minibatch update) of one `Trainer`
whose update is switched between the two kernels every iteration (same model, same optimisers, the same
kind of batch), and also the minibatch step alone (fused step + clip + Adam, per minibatch of 512), so
that a machine's drifting load hits both alike. Medians of CPU time (one torch thread) and the ratios.

    .venv/bin/python benchmarks/ppo_update_ab.py --baseline /path/to/old_ppo_fused.py --json
    .venv/bin/python benchmarks/ppo_update_ab.py --baseline old.py --num-envs 256 --steps-per-env 64

``--baseline`` is a copy of an earlier ``curiofly/algos/ppo_fused.py`` (e.g. ``git show REV:curiofly/
algos/ppo_fused.py > old.py``); without it the float32 fused update is the baseline. The last line (with
--json) is one JSON object.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import json
import os
import statistics
import time

import torch


def _load(path: str):
    spec = importlib.util.spec_from_file_location("ppo_fused_baseline", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default="", help="an earlier ppo_fused.py (default: float32 update)")
    parser.add_argument("--task", choices=("l2fc", "hover"), default="l2fc")
    parser.add_argument("--num-envs", type=int, default=16)
    parser.add_argument("--steps-per-env", type=int, default=1024)
    parser.add_argument("--iterations", type=int, default=4, help="timed iterations per kernel")
    parser.add_argument("--epochs", type=int, default=15)
    parser.add_argument("--minibatch-size", type=int, default=512)
    parser.add_argument("--step-reps", type=int, default=8, help="minibatch-step timings per kernel")
    parser.add_argument("--env-compile", choices=("on", "off"), default="on")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)

    from curiofly.algos.ppo_fused import FusedPPOStep
    from curiofly.bench.train import matmul_peaks, update_flops
    from curiofly.train.presets import preset_config
    from curiofly.train.trainer import Trainer

    torch.set_num_threads(1)
    base = preset_config("paper", "ppo", args.task)
    p = base.algo
    ppo_algo = dataclasses.replace(p, steps_per_env=args.steps_per_env,
                                   ppo=dataclasses.replace(p.ppo, epochs=args.epochs,  # type: ignore[union-attr]
                                                           minibatch_size=args.minibatch_size))  # fmt: skip
    cfg = dataclasses.replace(base, algo=ppo_algo, num_envs=args.num_envs, threads=1,
                              env_compile=args.env_compile)  # fmt: skip
    trainer = Trainer(cfg)
    ppo, model = trainer.ppo, trainer.model
    mm = model.policy.matmul_dtype or torch.float32
    new = ppo.fused
    assert new is not None, "the fused update is off in this configuration"
    c = (ppo_algo.ppo.clip_eps, ppo_algo.ppo.ent_coef, ppo_algo.ppo.vf_coef)
    if args.baseline:
        old = _load(args.baseline).FusedPPOStep(model, mm, *c)
        old_name = os.path.basename(args.baseline)
    else:
        old = FusedPPOStep(model, torch.float32, *c)
        old_name = "float32"
    kernels = {"baseline": old, "new": new}
    trainer.iterate()  # warm-up: the env's compile, first Adam steps
    for k in kernels.values():
        ppo.fused = k
        trainer.iterate()
    times: dict[str, dict[str, list[float]]] = {
        k: {"rollout": [], "update": [], "total": []} for k in kernels
    }
    for _ in range(args.iterations):
        for name, k in kernels.items():
            ppo.fused = k
            t0 = time.process_time()
            m = trainer.iterate()
            times[name]["total"].append(time.process_time() - t0)
            times[name]["rollout"].append(m["time/rollout_s"])
            times[name]["update"].append(m["time/update_s"])

    # the minibatch step alone, on the last rollout's size of rows
    rows = torch.randn(16384, model.obs_dim + model.act_dim + 2 + model.num_value_heads)
    g = torch.Generator().manual_seed(0)
    step_ms: dict[str, list[float]] = {k: [] for k in kernels}
    plan = ppo._adam_plan()
    for rep in range(args.step_reps + 1):
        for name, k in kernels.items():
            ppo.fused = k
            t0 = time.process_time()
            for _ in range(20):
                k(rows.index_select(0, torch.randint(0, 16384, (args.minibatch_size,), generator=g)))
                ppo._clip()
                ppo._adam_step(plan)
            if rep:
                step_ms[name].append((time.process_time() - t0) / 20 * 1e3)
    ppo.fused = new
    med = {k: {f: statistics.median(v) for f, v in d.items()} for k, d in times.items()}
    step = {k: statistics.median(v) for k, v in step_ms.items()}
    flops = update_flops(cfg.iteration_env_steps, ppo_algo.ppo.epochs, model.num_value_heads)
    peaks = matmul_peaks()
    out = {
        "baseline": old_name,
        "num_envs": args.num_envs,
        "steps_per_env": args.steps_per_env,
        "matmul_dtype": str(mm).removeprefix("torch."),
        "load_average": os.getloadavg()[0],
        "medians_s": med,
        "step_ms": step,
        "step_ratio": step["baseline"] / step["new"],
        "update_ratio": med["baseline"]["update"] / med["new"]["update"],
        "total_ratio": med["baseline"]["total"] / med["new"]["total"],
        "env_steps_per_cpu_s": {k: cfg.iteration_env_steps / v["total"] for k, v in med.items()},
        "update_gflop_per_s": {k: flops / v["update"] / 1e9 for k, v in med.items()},
        "peak_gflop_per_s": peaks,
    }
    for name in kernels:
        print(f"{name:9s} rollout {med[name]['rollout']:.3f} s  update {med[name]['update']:.3f} s  "
              f"iteration {med[name]['total']:.3f} s CPU "
              f"({out['env_steps_per_cpu_s'][name]:,.0f} env-steps/s)  "
              f"step {step[name]:.3f} ms/minibatch")  # fmt: skip
    print(
        f"ratios: step {out['step_ratio']:.2f}  update {out['update_ratio']:.2f}  "
        f"iteration {out['total_ratio']:.2f}  (load {out['load_average']:.1f})"
    )
    if args.json:
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
