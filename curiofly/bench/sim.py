"""`curiofly bench sim`: env-steps/s of the motor command layer + physics, batched over N copies."""

from __future__ import annotations

import json
import time

import torch

from curiofly.bench.machine import machine_info
from curiofly.cli_parser import OneLineErrorParser
from curiofly.config import MotorLayerConfig, SimConfig
from curiofly.dynamics import Simulator
from curiofly.envs.motor_layer import MotorLayer, motor_layer_step

__all__ = ["bench_sim", "main"]

DEFAULT_NUM_ENVS = (1, 64, 1024, 4096, 16384)
NOISE_BLOCK = 16  # control steps of OU noise drawn at once


def bench_sim(
    num_envs: int, steps: int, sim_config: SimConfig, device: str = "cpu", repeats: int = 3
) -> dict[str, float]:
    """Time ``steps`` control steps of N copies (motor layer + physics); median over ``repeats``.

    Actions are random in a band around hover, drawn outside the timed loop; the OU noise is drawn in
    blocks of 16 steps, as in the task env. Returns env_steps_per_s (median), min, max and compile_s
    (the first calls' time).
    """
    sim = Simulator(sim=sim_config, device=device)
    layer = MotorLayer(MotorLayerConfig(), dt=sim_config.dt, device=device, dtype=sim.dtype)
    gain, layer_cfg, physics = layer.gain, layer.config, sim.step_unchecked

    def step(state, layer_state, action, white):
        layer_state, command = motor_layer_step(layer_state, action, white, layer_cfg, gain)
        return physics(state, command), layer_state

    fused = torch.compile(step, fullgraph=True, dynamic=False) if sim_config.compile else step
    gen = torch.Generator(device=device).manual_seed(0)
    pos = torch.zeros(num_envs, 3, device=device, dtype=sim.dtype)
    pos[:, 2] = 100.0  # high enough that the ground never matters
    state = sim.initial_state(num_envs, pos=pos)
    layer_state = layer.initial_state(num_envs)
    action = (torch.rand(num_envs, 4, generator=gen, device=device, dtype=sim.dtype) - 0.5) * 0.4 - 0.094

    t0 = time.perf_counter()
    for _ in range(2):  # first call compiles
        white = torch.randn(num_envs, 4, generator=gen, device=device, dtype=sim.dtype)
        state, layer_state = fused(state, layer_state, action, white)
    compile_s = time.perf_counter() - t0
    rates = []
    for _ in range(repeats):
        if device != "cpu":
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        for k in range(steps):
            if k % NOISE_BLOCK == 0:  # one draw per block of steps, as the task env does
                noise = torch.randn(NOISE_BLOCK, num_envs, 4, generator=gen, device=device, dtype=sim.dtype)
            state, layer_state = fused(state, layer_state, action, noise[k % NOISE_BLOCK])
        if device != "cpu":
            torch.cuda.synchronize()
        rates.append(num_envs * steps / (time.perf_counter() - t0))
    if not bool(torch.isfinite(state.pos).all()):
        raise RuntimeError("the benchmark's state went non-finite")
    rates.sort()
    return {
        "env_steps_per_s": rates[len(rates) // 2],
        "min": rates[0],
        "max": rates[-1],
        "compile_s": compile_s,
    }


def main(argv: list[str] | None = None) -> int:
    """Entry point of `curiofly bench sim`."""
    parser = OneLineErrorParser(
        prog="curiofly bench sim",
        description="Env-steps/s of the motor command layer + rigid-body physics (no task logic), median of "
        "3 timed repeats after a warm-up that includes torch.compile's first compilation.",
    )
    parser.add_argument(
        "--num-envs",
        type=int,
        nargs="+",
        default=None,
        help=f"batch sizes N (default: {' '.join(map(str, DEFAULT_NUM_ENVS))})",
    )
    parser.add_argument(
        "--steps",
        type=int,
        default=None,
        help="timed control steps per repeat (default: enough for about 2M env-steps, at least 50)",
    )
    parser.add_argument("--device", default="cpu", help="torch device (default: cpu)")
    parser.add_argument(
        "--no-compile", action="store_true", help="time the eager path instead of torch.compile"
    )
    parser.add_argument("--integrator", choices=("rk4", "euler"), default=SimConfig.integrator)
    parser.add_argument("--substeps", type=int, default=SimConfig.substeps)
    parser.add_argument("--dtype", choices=("float32", "float64"), default=SimConfig.dtype)
    parser.add_argument("--threads", type=int, default=None, help="torch.set_num_threads (default: torch's)")
    parser.add_argument("--json", action="store_true", help="print one JSON object on the last line")
    args = parser.parse_or_status(argv)
    if isinstance(args, int):
        return args
    if args.threads:
        torch.set_num_threads(args.threads)
    sim_config = SimConfig(
        integrator=args.integrator, substeps=args.substeps, dtype=args.dtype, compile=not args.no_compile
    )
    rows = []
    for n in args.num_envs or DEFAULT_NUM_ENVS:
        if n < 1:
            parser.error(f"--num-envs must be >= 1, got {n}")
        steps = args.steps or max(50, 2_000_000 // n)
        result = bench_sim(n, steps, sim_config, args.device)
        rows.append({"num_envs": n, "steps": steps, **result})
        print(
            f"N={n:>6}  {result['env_steps_per_s'] / 1e6:8.3f} M env-steps/s  "
            f"(min {result['min'] / 1e6:.3f}, max {result['max'] / 1e6:.3f}; "
            f"first call {result['compile_s']:.1f} s)",
            flush=True,
        )
    if args.json:
        last = next((r for r in rows if r["num_envs"] == 4096), rows[-1])
        print(
            json.dumps(
                {
                    **last,
                    "integrator": args.integrator,
                    "substeps": args.substeps,
                    "dtype": args.dtype,
                    "compiled": not args.no_compile,
                    "device": args.device,
                    "threads": torch.get_num_threads(),
                    **machine_info(),
                    "all": rows,
                }
            )
        )
    return 0
