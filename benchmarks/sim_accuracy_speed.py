"""Accuracy against the 1 ms MuJoCo reference vs speed, per integrator and substeps (docs/simulator.md).

Run: .venv/bin/python benchmarks/sim_accuracy_speed.py [--num-envs 4096] [--count 20]
Prints a Markdown table and, last, one JSON line with every row.
"""

from __future__ import annotations

import argparse
import json

from curiofly.bench.sim import bench_sim
from curiofly.config import SimConfig, VehicleConfig
from curiofly.validate.physics import sim2sim_errors, sim2sim_scenarios

CONFIGS = [("rk4", 1), ("rk4", 2), ("euler", 1), ("euler", 2), ("euler", 5), ("euler", 10)]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--num-envs", type=int, default=4096)
    parser.add_argument("--count", type=int, default=20, help="random sequences per kind")
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--eager", action="store_true", help="time the eager step (no compile wait)")
    parser.add_argument("--only", type=int, default=None, help="the first ONLY configurations (smoke tests)")
    args = parser.parse_args(argv)
    vehicle = VehicleConfig()
    rows = []
    header = "| integrator | substeps | worst pos. error [mm] | worst att. error [deg] | M env-steps/s"
    print(f"{header} (N={args.num_envs}) |")
    print("|---|---|---|---|---|")
    for integrator, substeps in CONFIGS[: args.only]:
        config = SimConfig(integrator=integrator, substeps=substeps)
        pos, att = 0.0, 0.0
        for scenarios in sim2sim_scenarios(vehicle, config.dt, args.count).values():
            p, a = sim2sim_errors(vehicle, config, scenarios)
            pos, att = max(pos, p), max(att, a)
        compiled = SimConfig(integrator=integrator, substeps=substeps, compile=not args.eager)
        rate = bench_sim(args.num_envs, args.steps, compiled)["env_steps_per_s"]
        row = {"integrator": integrator, "substeps": substeps, "pos_err_m": pos, "att_err_deg": att}
        rows.append(row | {"env_steps_per_s": rate})
        print(f"| {integrator} | {substeps} | {pos * 1e3:.2f} | {att:.3f} | {rate / 1e6:.2f} |", flush=True)
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
