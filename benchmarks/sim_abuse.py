"""The simulator under abuse: random, saturated and alternating +-1 actions from random states; prints
the count of non-finite states (it must be 0).

Every copy starts from a random state -- anywhere in a 20 m box from the ground (z = 0, contact) to
10 m, any attitude, linear velocity up to 30 m/s, angular velocity up to 60 rad/s per axis, rotor speeds
and command-layer state anywhere in their ranges -- and is stepped through the motor command layer and
the rigid body (RK4, the task env's path, SPEC §1-2) for ``--horizon`` control steps under one of three
action patterns, then redrawn: uniform random in [-1, 1]^4; saturated (each copy holds one corner of
{-1, +1}^4, so full throttle, cut-off and every differential extreme); alternating (+1 / -1 flipped
every step, each motor with its own phase). A state counts as non-finite if any entry of the vehicle's
or the command layer's state is NaN or inf after a step.

Run: .venv/bin/python benchmarks/sim_abuse.py [--steps 10000000] [--num-envs 8192]
Prints one summary line and, last, one JSON line.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import torch

from curiofly.config import MotorLayerConfig, SimConfig, VehicleConfig
from curiofly.dynamics import Simulator
from curiofly.dynamics.state import VehicleState
from curiofly.envs.motor_layer import MotorLayerState, motor_layer_step

PATTERNS = ("random", "saturated", "alternating")


def random_states(
    n: int, gen: torch.Generator, vehicle: VehicleConfig
) -> tuple[VehicleState, MotorLayerState]:
    """N random vehicle and command-layer states (see the module docstring)."""

    def uniform(shape: tuple[int, ...], low: float, high: float) -> torch.Tensor:
        return torch.rand(shape, generator=gen) * (high - low) + low

    quat = torch.randn(n, 4, generator=gen)
    quat = quat / quat.norm(dim=1, keepdim=True)
    pos = torch.cat((uniform((n, 2), -10.0, 10.0), uniform((n, 1), 0.0, 10.0)), 1)
    pos[: n // 8, 2] = 0.0  # an eighth on the ground plane itself
    vehicle_state = VehicleState(
        pos, quat, uniform((n, 3), -30.0, 30.0), uniform((n, 3), -60.0, 60.0),
        uniform((n, 4), 0.0, vehicle.max_rotor_speed),
    )  # fmt: skip
    layer = MotorLayerState(uniform((n, 4), 0.0, 1.0), uniform((n, 4), -0.1, 0.1), uniform((n, 4), 0.0, 1.0))
    return vehicle_state, layer


def actions(pattern: torch.Tensor, corners: torch.Tensor, phase: torch.Tensor, step: int,
            gen: torch.Generator) -> torch.Tensor:  # fmt: skip
    """(N, 4) actions of step ``step``: per copy its pattern (0 random, 1 saturated, 2 alternating)."""
    n = pattern.shape[0]
    rand = torch.rand(n, 4, generator=gen) * 2.0 - 1.0
    alternating = 1.0 - 2.0 * ((phase + step) % 2).float()
    out = torch.where((pattern == 1)[:, None], corners, rand)
    return torch.where((pattern == 2)[:, None], alternating, out)


def abuse(total_steps: int, num_envs: int, horizon: int, seed: int = 0, compile: bool = False) -> dict:
    """Step ``total_steps`` copy-steps (rounded up to whole batches) and count non-finite states.

    Returns:
        steps, non_finite (states with a NaN or inf entry after a step), per pattern counts,
        max |position| and |velocity| seen (m, m/s), wall seconds.
    """
    vehicle, sim_config, layer_config = VehicleConfig(), SimConfig(compile=compile), MotorLayerConfig()
    sim = Simulator(vehicle, sim_config)
    gain = layer_config.filter_gain(sim_config.dt)
    physics = sim.step_unchecked

    def step(state: VehicleState, layer: MotorLayerState, action: torch.Tensor, white: torch.Tensor):
        layer, command = motor_layer_step(layer, action, white, layer_config, gain)
        return physics(state, command), layer

    fused = torch.compile(step, fullgraph=True, dynamic=False) if compile else step
    gen = torch.Generator().manual_seed(seed)
    pattern = torch.arange(num_envs) % len(PATTERNS)  # (N,) an even split
    bad = torch.zeros(len(PATTERNS), dtype=torch.int64)
    max_pos = max_vel = torch.zeros(())
    steps, t0 = 0, time.perf_counter()
    while steps < total_steps:
        state, layer = random_states(num_envs, gen, vehicle)
        corners = torch.randint(0, 2, (num_envs, 4), generator=gen).float() * 2.0 - 1.0
        phase = torch.randint(0, 2, (num_envs, 4), generator=gen)
        for k in range(horizon):
            white = torch.randn(num_envs, 4, generator=gen)
            state, layer = fused(state, layer, actions(pattern, corners, phase, k, gen), white)
            flat = torch.cat((*state, *layer), 1)  # (N, 3 + 4 + 3 + 3 + 4 + 3 x 4)
            finite = torch.isfinite(flat).all(1)
            bad += torch.bincount(pattern[~finite], minlength=len(PATTERNS))
            max_pos = torch.maximum(max_pos, state.pos.abs().nan_to_num(0.0).max())
            max_vel = torch.maximum(max_vel, state.vel.abs().nan_to_num(0.0).max())
            steps += num_envs
            if steps >= total_steps:
                break
    counts = bad.tolist()
    return {
        "steps": steps,
        "non_finite": sum(counts),
        "non_finite_by_pattern": dict(zip(PATTERNS, counts, strict=True)),
        "max_abs_position_m": float(max_pos),
        "max_abs_velocity_m_s": float(max_vel),
        "num_envs": num_envs,
        "horizon": horizon,
        "seed": seed,
        "wall_s": time.perf_counter() - t0,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10_000_000, help="copy-steps in total")
    parser.add_argument("--num-envs", type=int, default=8192)
    parser.add_argument(
        "--horizon", type=int, default=500, help="control steps before the states are redrawn"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--compile", action="store_true", help="torch.compile the step (faster, after a wait)"
    )
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    if min(args.steps, args.num_envs, args.horizon) < 1:
        parser.error("--steps, --num-envs and --horizon must be >= 1")
    torch.set_num_threads(args.threads)
    out = abuse(args.steps, args.num_envs, args.horizon, args.seed, args.compile)
    rate = out["steps"] / out["wall_s"] if out["wall_s"] > 0 else math.nan
    print(f"{out['non_finite']} non-finite states in {out['steps']:,} steps ({out['non_finite_by_pattern']}; "
          f"{rate:,.0f} steps/s)")  # fmt: skip
    print(json.dumps(out))


if __name__ == "__main__":
    main()
