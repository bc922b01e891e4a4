"""Several policies flown from the same spawns (issue 12): is a failure the spawn's or the policy's?

    .venv/bin/python tools/spawn_outcomes.py models/l2fc runs/A runs/B@runs/B/checkpoints/ckpt_0000950.pt \
        --episodes 200 --seed 424242 [--json]

Each policy (a run or model folder, ``@CHECKPOINT`` for one checkpoint of a run) flies the first episode
of every env copy from the evaluation env of ``--seed``, so all of them start from the same spawns,
obstacles and goal (checked: a policy whose spawns or obstacles differ is an error). Per spawn: how many
of the policies succeed from it. Over the spawns: the share that at least one policy solves (a lower
bound on the share of spawns that can be solved at all), the share that every policy solves, the mean
pairwise correlation of the failures (near 0: each policy fails on spawns of its own; near 1: the same
spawns fail for all), and the spawns that none solves, with their position, yaw error and each policy's
crash reason. The last line (with --json) is one JSON object of the same figures.

With ``--noise-draws K`` (one policy is then enough) each policy also flies every spawn under K draws
of the motor noise (draw 0 the seed's own, the others `BatchedQuadEnv.reset`'s ``noise_seed`` 1..K-1):
the spawns it solves at every draw, at none (its own blind spots) and at some (chance). The JSON then
holds ``noise`` with these shares per policy.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np
import torch

from curiofly.distill import first_flights
from curiofly.envs.termination import CRASH_NONE, CRASH_REASONS
from curiofly.train.evaluate import build_eval_env, evaluate_policy, load_policy, scoring_config


def fly(spec: str, episodes: int, seed: int) -> dict[str, np.ndarray]:
    """The first flight of each of ``episodes`` env copies of policy ``spec`` (RUN or RUN@CHECKPOINT)."""
    run, _, checkpoint = spec.partition("@")
    cfg, policy, _ = load_policy(run, checkpoint)
    env = build_eval_env(scoring_config(cfg), episodes, seed)
    trajectories = evaluate_policy(policy, env, episodes, trajectories=episodes, seed=seed).trajectories
    return {
        "success": trajectories["success"],
        "crash_reason": trajectories["crash_reason"],
        "spawn": trajectories["positions"][:, 0, :],
        "yaw_error": trajectories["yaw_error"][:, 0],
        "obstacles": trajectories["obstacles"],
    }


def noise_draws(spec: str, episodes: int, seed: int, draws: int) -> np.ndarray:
    """(draws, episodes) success of policy ``spec``'s first flight from each spawn of ``--seed`` under
    ``draws`` draws of the motor noise (draw 0: the seed's own noise, as `fly` flies)."""
    run, _, checkpoint = spec.partition("@")
    cfg, policy, _ = load_policy(run, checkpoint)
    env = build_eval_env(scoring_config(cfg), episodes, seed)
    flights = [first_flights(policy, env, seed, noise_seed=k or None) for k in range(draws)]
    return torch.stack(flights).cpu().numpy()


def noise_figures(solved: np.ndarray) -> dict[str, float]:
    """Shares of the spawns a policy solves at every, at no and at some of its noise draws (draws, E)."""
    count = solved.sum(0)
    draws = solved.shape[0]
    return {
        "success_rate": float(solved.mean()),
        "solved_always": float((count == draws).mean()),
        "solved_never": float((count == 0).mean()),
        "solved_sometimes": float(((count > 0) & (count < draws)).mean()),
    }


def compare(names: list[str], flights: list[dict[str, np.ndarray]]) -> dict[str, object]:
    """The figures of the module docstring from `fly`'s flights of each policy (same spawns, same order).

    Raises:
        ValueError: if two policies did not start from the same spawns and obstacles.
    """
    for name, f in zip(names[1:], flights[1:], strict=True):
        if not (
            np.allclose(f["spawn"], flights[0]["spawn"])
            and np.allclose(f["obstacles"], flights[0]["obstacles"], equal_nan=True)
        ):
            raise ValueError(f"{name} did not start from the spawns of {names[0]} (another task config?)")
    solved = np.stack([f["success"].astype(bool) for f in flights])  # (P, E)
    n_policies, n_spawns = solved.shape
    by_count = solved.sum(0)  # (E,) policies that solve each spawn
    failed = (~solved)[solved.std(1) > 0]  # a policy that never (or always) fails has no correlation
    pairs = np.corrcoef(failed)[np.triu_indices(len(failed), 1)] if len(failed) > 1 else np.array([])
    unsolved = []
    for k in np.nonzero(by_count == 0)[0]:
        codes = [int(f["crash_reason"][k]) for f in flights]  # no crash and no success: a time-out
        reasons = ["time-out" if c == CRASH_NONE else CRASH_REASONS[c] for c in codes]
        unsolved.append(
            {
                "spawn": int(k),
                "position_m": [round(float(v), 2) for v in flights[0]["spawn"][k]],
                "yaw_error_deg": round(float(np.degrees(flights[0]["yaw_error"][k])), 1),
                "crash_reasons": reasons,
            }
        )
    return {
        "policies": names,
        "spawns": n_spawns,
        "success_rate": [float(s.mean()) for s in solved],
        "solved_by_any": float((by_count > 0).mean()),
        "solved_by_all": float((by_count == n_policies).mean()),
        "spawns_by_policies_solving": np.bincount(by_count, minlength=n_policies + 1).tolist(),
        "failure_correlation_mean": float(pairs.mean()) if pairs.size else float("nan"),
        "unsolved": unsolved,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policies", nargs="+", help="run or model folders, RUN@CHECKPOINT for a checkpoint")
    parser.add_argument("--episodes", type=int, default=200, help="spawns, one per env copy (default 200)")
    parser.add_argument("--seed", type=int, default=424242, help="evaluation seed (default 424242)")
    parser.add_argument(
        "--noise-draws", type=int, default=1, help="motor-noise draws per spawn and policy (default 1)"
    )
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON line too")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    if args.noise_draws < 1:
        parser.error(f"--noise-draws must be >= 1, got {args.noise_draws}")
    if len(args.policies) < 2 and args.noise_draws == 1:
        parser.error(
            f"name at least two policies to compare (or --noise-draws > 1), got {len(args.policies)}"
        )
    torch.set_num_threads(1)
    if args.noise_draws > 1:
        noise = {}
        for spec in args.policies:
            try:
                noise[spec] = noise_figures(noise_draws(spec, args.episodes, args.seed, args.noise_draws))
            except ValueError as err:
                parser.error(f"{spec}: {err}")
            f = noise[spec]
            print(
                f"{spec}: success {f['success_rate']:.1%} over {args.noise_draws} noise draws; spawns solved "
                f"at every draw {f['solved_always']:.1%}, at none {f['solved_never']:.1%}, at some "
                f"{f['solved_sometimes']:.1%}",
                flush=True,
            )
        if len(args.policies) < 2:
            if args.json:
                print(json.dumps({"policies": args.policies, "noise": noise}))
            return 0
    flights = []
    for spec in args.policies:
        try:
            flights.append(fly(spec, args.episodes, args.seed))
        except ValueError as err:  # no run folder, no such checkpoint
            parser.error(f"{spec}: {err}")
        print(f"{spec}: success {flights[-1]['success'].mean():.1%}", flush=True)
    try:
        figures = compare(args.policies, flights)
    except ValueError as err:
        parser.error(str(err))
    print(f"spawns solved by at least one policy: {figures['solved_by_any']:.1%}")
    print(f"spawns solved by every policy:        {figures['solved_by_all']:.1%}")
    print(
        f"spawns by the number of policies solving them (0..{len(flights)}):",
        figures["spawns_by_policies_solving"],
    )
    print(f"mean pairwise correlation of the failures: {figures['failure_correlation_mean']:.2f}")
    for row in figures["unsolved"]:  # type: ignore[attr-defined]
        print(
            f"  unsolved spawn {row['spawn']}: at {row['position_m']} m, yaw error "
            f"{row['yaw_error_deg']} deg, ends {', '.join(row['crash_reasons'])}"
        )
    if args.json:
        print(json.dumps({**figures, "noise": noise} if args.noise_draws > 1 else figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
