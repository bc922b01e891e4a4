"""``curiofly plot flights RUN``: fly a run's (or a model folder's) deterministic policy from random
spawns and draw the flights (`curiofly.viz.flights.draw_flights`, the paper's figure 5)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from curiofly.cli_parser import OneLineErrorParser
from curiofly.train.evaluate import build_eval_env, eval_seed, evaluate_policy, load_policy
from curiofly.viz.flights import FlightScene, draw_flights, outcome_text

__all__ = ["add_flight_arguments", "collect_flights", "main", "plot_flights"]


def collect_flights(
    run: str | Path, episodes: int = 2, seed: int = -1, checkpoint: str = "", device: str = ""
) -> tuple[dict[str, np.ndarray], FlightScene]:
    """``episodes`` flights of a run folder's deterministic policy, one per env copy, from random spawns.

    Args:
        run: a run folder written by ``curiofly train`` (PPO, PPO+curiosity or SAC).
        episodes: K, the flights (each copy's first episode; copy i starts in spawn cell i + 1).
        seed: env seed; -1: the evaluation's default (the run's seed + 1000003).
        checkpoint: a checkpoint file instead of the run's newest.
        device: torch device; empty: the run's.

    Returns:
        (trajectories as in ``EvalResult.trajectories``, the scene of the run's task).
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    cfg, policy, state = load_policy(run, checkpoint, device)
    seed = eval_seed(cfg, seed)
    env = build_eval_env(cfg, episodes, seed)
    task = cfg.task
    result = evaluate_policy(policy, env, episodes, episodes, seed, task.goal, task.yaw_freeze_half_width)
    counters = state.get("counters", {})
    label = f"{Path(run).resolve().name}: {cfg.algo_name} on {cfg.task_name}"
    if "iteration" in counters:
        label += f", iteration {int(counters['iteration'])}"
    if "env_steps" in counters:
        steps = int(counters["env_steps"])
        label += f" ({steps / 1e6:.2f} M env steps)" if steps >= 100_000 else f" ({steps:,} env steps)"
    label += f"; deterministic policy, eval seed {seed}"
    return result.trajectories, FlightScene.from_config(cfg, label)


def add_flight_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments of `collect_flights` on the command line, shared by ``curiofly plot flights`` and
    ``curiofly play``: RUN, --episodes, --seed, --checkpoint, --device."""
    parser.add_argument("run", help="a run folder written by curiofly train, or a model folder")
    parser.add_argument("--episodes", type=int, default=2, metavar="K", help="flights (default 2)")
    parser.add_argument(
        "--seed", type=int, default=-1, metavar="S", help="env seed; -1: curiofly eval's (run seed + 1000003)"
    )
    parser.add_argument("--checkpoint", default="", metavar="C", help="a checkpoint file, not the newest")
    parser.add_argument("--device", default="", help="torch device; empty: the run's")


def plot_flights(
    run: str | Path,
    out: str | Path | None = None,
    episodes: int = 2,
    seed: int = -1,
    checkpoint: str = "",
    device: str = "",
) -> tuple[Path, Path, dict[str, np.ndarray], FlightScene]:
    """`collect_flights` then `draw_flights`; ``out`` defaults to ``RUN/figures/flights.png``.

    Returns:
        (PNG path, PDF path, trajectories, scene).
    """
    traj, scene = collect_flights(run, episodes, seed, checkpoint, device)
    png, pdf = draw_flights(traj, Path(run) / "figures" / "flights.png" if out is None else out, scene)
    return png, pdf, traj, scene


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``curiofly plot flights``."""
    parser = OneLineErrorParser(
        prog="curiofly plot flights",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Fly a run's deterministic policy (the Gaussian's mean; SAC: tanh of it) for K episodes\n"
        "from random spawns, scored by the task's own success rule as in curiofly eval, and draw them as\n"
        "the paper's figure 5: a top view (obstacles with their hit distance dashed, goal region, spawns,\n"
        "the path coloured by time, yaw arrows every 0.5 s, arena bounds) and a 3-D view. Each flight's\n"
        "outcome and time are in the legend. Writes PATH.png and PATH.pdf side by side.",
        epilog="Flight i is env copy i's first episode; on L2FC it starts in spawn cell i (SPEC §3, with\n"
        "the default stagger_sectors), and --seed redraws the spawn inside that cell and the obstacles.\n\n"
        "examples:\n"
        "  curiofly plot flights runs/l2fc-ppo-hcm-s0\n"
        "  curiofly plot flights runs/l2fc-ppo-hcm-s0 --episodes 3 --seed 7 --out /tmp/flights.png",
    )
    add_flight_arguments(parser)
    parser.add_argument(
        "--out", default=None, metavar="PATH.png", help="figure; PATH.pdf beside it (RUN/figures/flights.png)"
    )
    args = parser.parse_or_status(argv)
    if isinstance(args, int):
        return args
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    if args.out is not None and Path(args.out).suffix.lower() not in (".png", ".pdf"):
        parser.error(f"--out must end in .png or .pdf, got {args.out}")
    import torch

    torch.set_num_threads(1)  # a handful of flights: one thread, the machine may be busy training
    try:
        png, pdf, traj, scene = plot_flights(args.run, args.out, args.episodes, args.seed, args.checkpoint,
                                             args.device)  # fmt: skip
    except (ValueError, FileNotFoundError) as err:
        print(f"curiofly plot flights: error: {err}", file=sys.stderr)
        return 2
    for i in range(len(traj["lengths"])):
        print(f"flight {i + 1}: {outcome_text(traj, i, scene)}")
    print(f"figure: {png}\n        {pdf}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
