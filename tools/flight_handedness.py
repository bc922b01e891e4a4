"""Which way a policy's flights turn (issue 12): the handedness of its arcs round the goal.

    .venv/bin/python tools/flight_handedness.py models/l2fc --episodes 64 --seed 424242 [--json]

The trained L2FC policies fly arcs: nose on the goal, a velocity with a sideways part, so that they
circle in. This runs the deterministic policy for one episode per env copy and reports, over the steps
where the vehicle is in the air (z > 0.5 m) and moving (horizontal body-frame speed > 0.5 m/s):

- ``sideways``: the share with the body-frame velocity more sideways than forward, and ``left``: among
  those, the share moving to the vehicle's left (body +y);
- ``yaw_ccw`` / ``yaw_cw``: the shares with a yaw rate above +0.05 / below -0.05 rad/s;
- ``circling_ccw``: among those more than 1 m from the goal, the share circling it counter-clockwise
  seen from above ((p × v)_z > 0). The observation's rotation is built with the yaw error in place of
  the yaw (SPEC §3), so it turns the body velocity into the frame whose x axis points at the goal; there
  p = (-r, 0), and (p × v)_z > 0 where that velocity's y is negative;
- ``action_cw_pair`` / ``action_ccw_pair``: the mean action of rotors 0 and 2 (clockwise, SPEC §1) and of
  rotors 1 and 3: a policy circling clockwise needs a clockwise yaw torque, which the ccw pair gives.

A vehicle whose dynamics had a handedness would make every seed turn the same way; a manoeuvre a seed
picks turns either way. The last line (with --json) is one JSON object of the same figures.
"""

from __future__ import annotations

import argparse
import json

import torch

from curiofly.envs.observation import OBS_INDEX

AIRBORNE_Z = 0.5  # m
MOVING_SPEED = 0.5  # m/s, horizontal, body frame
TURNING_RATE = 0.05  # rad/s


def handedness(obs: torch.Tensor, actions: torch.Tensor, alive: torch.Tensor) -> dict[str, float]:
    """The shares above from a recorded rollout: obs (T, N, 38), actions (T, N, 4), alive (T, N) bool."""
    position = obs[..., OBS_INDEX["position"]]
    velocity = obs[..., OBS_INDEX["lin_vel_body"]]
    yaw_rate = obs[..., OBS_INDEX["ang_vel_body"]][..., 2]
    forward, left = velocity[..., 0], velocity[..., 1]
    moving = alive & (position[..., 2] > AIRBORNE_Z) & (torch.hypot(forward, left) > MOVING_SPEED)
    sideways = moving & (left.abs() > forward.abs())
    rotation = obs[..., OBS_INDEX["rotation"]].unflatten(-1, (3, 3))  # body -> goal-bearing frame
    bearing_velocity = (rotation @ velocity.unsqueeze(-1)).squeeze(-1)
    far = moving & (position[..., :2].norm(dim=-1) > 1.0)

    def share(condition: torch.Tensor, among: torch.Tensor) -> float:
        return float((condition & among).sum()) / max(1, int(among.sum()))

    return {
        "moving_steps": float(moving.sum()),
        "sideways": share(sideways, moving),
        "left": share(left > 0, sideways),
        "yaw_ccw": share(yaw_rate > TURNING_RATE, moving),
        "yaw_cw": share(yaw_rate < -TURNING_RATE, moving),
        "circling_ccw": share(bearing_velocity[..., 1] < 0, far),
        "action_cw_pair": float(actions[..., [0, 2]][moving].mean()) if moving.any() else float("nan"),
        "action_ccw_pair": float(actions[..., [1, 3]][moving].mean()) if moving.any() else float("nan"),
    }


def record(run: str, episodes: int, seed: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One deterministic evaluation episode per env copy of ``run``: (obs, actions, alive), (T, N, ...)."""
    from curiofly.train.evaluate import build_eval_env, load_policy

    cfg, policy, _ = load_policy(run)
    env = build_eval_env(cfg, episodes, seed)
    obs, _ = env.reset(seed=seed)
    alive = torch.ones(episodes, dtype=torch.bool)
    rows: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = []
    while alive.any():
        action = policy(obs).clamp(-1.0, 1.0)
        rows.append((obs.clone(), action, alive.clone()))
        obs, _, terminated, truncated, _ = env.step(action)
        alive &= ~(terminated | truncated)
    return tuple(torch.stack([r[i] for r in rows]) for i in range(3))  # type: ignore[return-value]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", help="a run or model folder")
    parser.add_argument("--episodes", type=int, default=64, help="env copies, one episode each")
    parser.add_argument("--seed", type=int, default=424242)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    torch.set_num_threads(1)
    out = handedness(*record(args.run, args.episodes, args.seed))
    print(f"{args.run}: {int(out['moving_steps'])} steps in the air and moving")
    print(f"  sideways {out['sideways']:.2f} (of which to the left {out['left']:.2f});"
          f" yaw rate ccw {out['yaw_ccw']:.2f}, cw {out['yaw_cw']:.2f}")  # fmt: skip
    pairs = f"cw pair {out['action_cw_pair']:.3f}, ccw pair {out['action_ccw_pair']:.3f}"
    print(f"  circling the goal counter-clockwise {out['circling_ccw']:.2f}; mean action: {pairs}")
    if args.json:
        print(json.dumps({"run": args.run, "episodes": args.episodes, "seed": args.seed, **out}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
