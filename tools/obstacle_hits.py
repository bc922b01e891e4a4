"""Where a policy's obstacle hits happen (issue 12): one evaluation episode per env copy, every flight
recorded, then the hits set against the layout each flight started from.

    .venv/bin/python tools/obstacle_hits.py models/l2fc --episodes 400 --seed 424242 [--json]
    .venv/bin/python tools/obstacle_hits.py runs/NAME --checkpoint runs/NAME/checkpoints/ckpt_0000950.pt

Per hit: the time into the flight, which obstacle (0 lies on the spawn-goal line, SPEC §3; 1 and 2 are
offset from it by U([-2, 2]^2)), where it stood relative to the spawn (along the line to the goal and
across it), and the horizontal speed at the hit. Per obstacle slot: how often it stands in the way (the
straight spawn-goal segment passes within the hit distance of it; always for obstacle 0) and how often it
is hit when it does and when it does not. Per flight: the hit, success, out-of-bounds and time-out
rates binned by the clearance of the nearest obstacle at the spawn (its XY distance minus the 0.65 m
hit distance), by the yaw error at the spawn (the turn the vehicle must make), by the clearance to the
arena's nearest wall at the spawn (the out-of-bounds rule is |x| or |y| >= 10 m, and spawns lie 0-5 m
inside it), and for ground and air spawns. The last line (with --json) is one JSON
object of the same figures.

``--plot PATH`` draws the binned outcomes (success, obstacle hit, out of bounds, other) as stacked bars,
one panel per binning, to a PNG (written atomically).

``--blind 1,2`` asks whether the policy reacts to where obstacles stand: the policy sees the named slots
as if their obstacles stood `BLIND_DISTANCE` behind it (on the far side from the goal, never in its way),
while the physics keeps them where they are. A policy that steers round what it sees hits the blinded
obstacles more often; one that flies a fixed manoeuvre hits them as often as before.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

from curiofly.envs.observation import MAX_OBSTACLES, OBS_INDEX
from curiofly.envs.termination import CRASH_NONE, CRASH_OUT_OF_BOUNDS
from curiofly.train.checkpoint import atomic_write_bytes
from curiofly.train.evaluate import build_eval_env, evaluate_policy, load_policy, scoring_config

HIT_DISTANCE = 0.65  # m: SPEC §3, obstacle radius 0.25 + vehicle 0.40
BLIND_DISTANCE = 8.0  # m: where a blinded obstacle seems to stand, behind the vehicle
CLEARANCE_BINS = ((0.35, 1.0), (1.0, 2.0), (2.0, 4.0), (4.0, float("inf")))  # m; spawns are >= 1 m away
YAW_ERROR_BINS = ((0.0, 45.0), (45.0, 90.0), (90.0, 135.0), (135.0, 180.01))  # deg, |e_psi| at the spawn
WALL_BINS = ((0.0, 1.0), (1.0, 2.0), (2.0, 5.01))  # m to the nearest wall; the spawn ring is 0-5 m inside


def analyse(
    trajectories: dict[str, np.ndarray], ground_spawn_z: float = 0.1, arena_half_width: float = 10.0
) -> dict[str, object]:
    """The figures of the module docstring from `evaluate_policy`'s trajectories (one per episode);
    a flight that starts at ``ground_spawn_z`` (the task's, SPEC §3: 0.1 m) is a ground spawn (an air
    spawn at exactly that height has probability 0). The bins' out-of-bounds and time-out rates
    need the trajectories' ``crash_reason`` (NaN without it)."""
    pos, obstacles, lengths = trajectories["positions"], trajectories["obstacles"], trajectories["lengths"]
    hit, success = trajectories["obstacle_hit"], trajectories["success"]
    flights = np.arange(len(lengths))
    spawn = pos[:, 0, :2]
    towards_goal = -spawn / np.linalg.norm(spawn, axis=1, keepdims=True)  # the goal is at the origin
    rel = obstacles - spawn[:, None]  # (k, 3, 2)
    along = (rel * towards_goal[:, None]).sum(-1)
    across = np.abs(rel[..., 0] * towards_goal[:, None, 1] - rel[..., 1] * towards_goal[:, None, 0])
    end = pos[flights, lengths - 1, :2]
    to_end = np.linalg.norm(obstacles - end[:, None], axis=-1)
    which = np.argmin(np.where(np.isnan(to_end), np.inf, to_end), 1)  # the obstacle a hit ended at
    earlier = pos[flights, np.maximum(lengths - 11, 0), :2]
    speed = np.linalg.norm(end - earlier, axis=1) / 0.1  # m/s over the last 10 steps (100 Hz)
    clearance = np.nanmin(np.linalg.norm(rel, axis=-1), 1) - HIT_DISTANCE
    length = np.linalg.norm(spawn, axis=1)[:, None]  # (k, 1) the straight flight's length
    in_the_way = (along > 0) & (along < length) & (across < HIT_DISTANCE)  # (k, 3)
    hit_on = hit[:, None] & (which[:, None] == np.arange(3))  # (k, 3) which slot each flight hit

    def quartiles(values: np.ndarray) -> list[float]:
        return [round(float(v), 2) for v in np.percentile(values, [25, 50, 75])] if len(values) else []

    reason = trajectories.get("crash_reason")
    out_of_bounds = None if reason is None else reason == CRASH_OUT_OF_BOUNDS
    timeout = None if reason is None else (reason == CRASH_NONE) & ~success  # neither crashed nor arrived

    def rates(m: np.ndarray) -> dict[str, float]:
        nan = float("nan")
        return {"flights": int(m.sum()), "hit_rate": _rate(hit[m]), "success_rate": _rate(success[m]),
                "out_of_bounds_rate": nan if out_of_bounds is None else _rate(out_of_bounds[m]),
                "timeout_rate": nan if timeout is None else _rate(timeout[m])}  # fmt: skip

    def binned(values: np.ndarray, edges: tuple[tuple[float, float], ...], name: str) -> list[dict]:
        return [{name: [lo, hi if np.isfinite(hi) else None], **rates((values >= lo) & (values < hi))}
                for lo, hi in edges]  # fmt: skip

    spawn_yaw_error = np.degrees(np.abs(trajectories["yaw_error"][:, 0]))
    wall_clearance = arena_half_width - np.abs(spawn).max(1)
    ground = np.abs(pos[:, 0, 2] - ground_spawn_z) < 1e-4
    return {
        "flights": len(lengths),
        "hits": int(hit.sum()),
        "hit_time_s_quartiles": quartiles(lengths[hit] / 100.0),
        "hits_by_obstacle": np.bincount(which[hit], minlength=3).tolist(),
        "hit_obstacle_along_m_quartiles": quartiles(along[flights, which][hit]),
        "hit_obstacle_across_m_quartiles": quartiles(across[flights, which][hit]),
        "hit_speed_m_s_quartiles": quartiles(speed[hit]),
        "by_spawn_clearance": binned(clearance, CLEARANCE_BINS, "clearance_m"),
        "by_spawn_yaw_error": binned(spawn_yaw_error, YAW_ERROR_BINS, "yaw_error_deg"),
        "by_spawn_wall_clearance": [
            {"wall_clearance_m": [lo, hi], **rates((wall_clearance >= lo) & (wall_clearance < hi))}
            for lo, hi in WALL_BINS
        ],
        "by_spawn_height": [
            {"spawn": where, **rates(m)} for where, m in (("ground", ground), ("air", ~ground))
        ],
        "by_obstacle": [
            {
                "obstacle": j,
                "in_the_way": int(in_the_way[:, j].sum()),
                "hit_rate_in_the_way": _rate(hit_on[in_the_way[:, j], j]),
                "hit_rate_not_in_the_way": _rate(hit_on[~in_the_way[:, j], j]),
            }
            for j in range(3)
        ],
    }


def blinded(policy, slots: list[int]):
    """``policy`` seeing the obstacles of ``slots`` `BLIND_DISTANCE` behind the vehicle (module docstring)."""

    def act(obs: torch.Tensor) -> torch.Tensor:
        obs = obs.clone()
        away = obs[:, 0:2] / obs[:, 0:2].norm(dim=1, keepdim=True).clamp(min=1e-3)  # from the goal (origin)
        for j in slots:
            at = OBS_INDEX["obstacles"].start + 3 * j  # slot j's (dx, dy, distance)
            obs[:, at : at + 2] = BLIND_DISTANCE * away
            obs[:, at + 2] = BLIND_DISTANCE
        return policy(obs)

    return act


def _rate(flags: np.ndarray) -> float:
    return float(flags.mean()) if len(flags) else float("nan")


def _outcomes(row: dict) -> str:
    """One bin's rates, as the printed lines give them."""
    return (
        f"hit {row['hit_rate']:.2f}, success {row['success_rate']:.2f}, "
        f"out of bounds {row['out_of_bounds_rate']:.2f}, time-out {row['timeout_rate']:.2f}"
    )


OUTCOME_COLOURS = (
    ("success", "success_rate", "tab:green"),
    ("obstacle hit", "hit_rate", "tab:red"),
    ("out of bounds", "out_of_bounds_rate", "tab:orange"),
)
"""The stacked bars of `plot_bins`, bottom up; the rest of each bar (ground, tilt, time-out) is grey."""


def stacked_shares(rows: list[dict]) -> np.ndarray:
    """(bins, 4) percentages of each bin's flights: success, obstacle hit, out of bounds, and the rest
    (ground, tilt, time-out); a bin without flights (or without crash reasons) has zeros where unknown."""
    known = np.nan_to_num(np.array([[100.0 * r[rate] for _, rate, _ in OUTCOME_COLOURS] for r in rows]))
    rest = np.where(np.array([r["flights"] for r in rows]) > 0, 100.0 - known.sum(1), 0.0)
    return np.concatenate([known, rest[:, None]], 1)


def _bin_label(lo: float, hi: float | None) -> str:
    """A bin's edges as its bar's label ('135-180', '>= 4'); the edges' 0.01 overhangs rounded off."""
    return f">= {lo:g}" if hi is None else f"{lo:g}-{round(hi, 1):g}"


def plot_bins(figures: dict, out: Path, title: str = "") -> Path:
    """The binned outcomes of `analyse`'s ``figures`` as stacked bars to ``out`` (PNG, atomically): one
    panel each for the spawn's yaw error, obstacle clearance and wall clearance, the flights per bin
    under each bar."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = (
        ("by_spawn_yaw_error", "yaw_error_deg", "|yaw error| at the spawn (deg)"),
        ("by_spawn_clearance", "clearance_m", "nearest obstacle's clearance at the spawn (m)"),
        ("by_spawn_wall_clearance", "wall_clearance_m", "nearest wall at the spawn (m)"),
    )
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.8), sharey=True)
    for ax, (key, edge, xlabel) in zip(axes, panels, strict=True):
        rows = figures[key]
        labels = [_bin_label(*r[edge]) + f"\n({r['flights']})" for r in rows]
        shares = stacked_shares(rows)
        bottom = np.zeros(len(rows))
        names = [name for name, _, _ in OUTCOME_COLOURS] + ["other"]
        colours = [colour for _, _, colour in OUTCOME_COLOURS] + ["0.8"]
        for k, (name, colour) in enumerate(zip(names, colours, strict=True)):
            ax.bar(labels, shares[:, k], bottom=bottom, color=colour, label=name)
            bottom += shares[:, k]
        ax.set(xlabel=xlabel + "; flights", ylim=(0, 100))
    axes[0].set_ylabel("% of the bin's flights")
    handles, names = axes[0].get_legend_handles_labels()
    fig.legend(handles, names, loc="lower center", ncol=len(names), fontsize=8, frameon=False)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    atomic_write_bytes(out, lambda f: fig.savefig(f, format="png", dpi=110))
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", help="a run folder or a model folder (models/l2fc)")
    parser.add_argument("--checkpoint", default="", help="a checkpoint file of the run (default: its latest)")
    parser.add_argument("--episodes", type=int, default=400, help="flights, one per env copy (default 400)")
    parser.add_argument("--seed", type=int, default=424242, help="evaluation seed (default 424242)")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON line too")
    parser.add_argument("--plot", default="", help="also draw the binned outcomes to this PNG")
    parser.add_argument("--blind", default="", help="obstacle slots the policy does not see, e.g. '1,2'")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    try:
        slots = sorted({int(j) for j in args.blind.split(",") if j.strip()})
    except ValueError:
        slots = [-1]
    if any(not 0 <= j < MAX_OBSTACLES for j in slots):
        parser.error(f"--blind must be obstacle slots 0-2 separated by commas, got {args.blind!r}")
    torch.set_num_threads(1)
    try:
        cfg, policy, _ = load_policy(args.run, args.checkpoint)
    except ValueError as err:  # no run folder, no such checkpoint
        parser.error(str(err))
    cfg = scoring_config(cfg)
    env = build_eval_env(cfg, args.episodes, args.seed)
    if slots:
        policy = blinded(policy, slots)
    result = evaluate_policy(policy, env, args.episodes, trajectories=args.episodes, seed=args.seed)
    ground_z = getattr(cfg.task, "ground_spawn_z", 0.1)  # Hover: none
    figures = analyse(result.trajectories, ground_z, cfg.task.arena_half_width)
    figures["success_rate"] = result.summary["success_rate"]
    figures["obstacle_hit_rate"] = result.summary["obstacle_hit_rate"]
    for key, value in figures.items():
        if not key.startswith("by_"):
            print(f"{key:34s} {value}")
    for row in figures["by_spawn_clearance"]:  # type: ignore[attr-defined]
        lo, hi = row["clearance_m"]
        print(
            f"  nearest obstacle clearance at spawn [{lo}, {hi or 'inf'}) m: {row['flights']:4d} flights, "
            + _outcomes(row)
        )
    for row in figures["by_spawn_yaw_error"]:  # type: ignore[attr-defined]
        lo, hi = row["yaw_error_deg"]
        print(
            f"  |yaw error| at spawn [{lo:.0f}, {hi:.0f}) deg:       {row['flights']:4d} flights, "
            + _outcomes(row)
        )
    for row in figures["by_spawn_wall_clearance"]:  # type: ignore[attr-defined]
        lo, hi = row["wall_clearance_m"]
        print(
            f"  nearest wall at spawn [{lo:.0f}, {hi:.0f}) m:          {row['flights']:4d} flights, "
            + _outcomes(row)
        )
    for row in figures["by_spawn_height"]:  # type: ignore[attr-defined]
        print(
            f"  {row['spawn']} spawns:                          {row['flights']:4d} flights, "
            + _outcomes(row)
        )
    for row in figures["by_obstacle"]:  # type: ignore[attr-defined]
        rates = f"hit then {row['hit_rate_in_the_way']:.2f}, otherwise {row['hit_rate_not_in_the_way']:.2f}"
        print(f"  obstacle {row['obstacle']}: in the way of {row['in_the_way']:4d} flights, {rates}")
    if args.plot:
        title = (
            f"{args.run}: {args.episodes} flights at seed {args.seed}, success {figures['success_rate']:.1%}"
        )
        print(f"figure: {plot_bins(figures, Path(args.plot), title)}")
    if args.json:
        print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
