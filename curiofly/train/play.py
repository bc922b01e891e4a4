"""``curiofly play RUN|MODEL``: fly a policy from random spawns and render the flights as an animation or
a still (`curiofly.viz.play.render_flights`), through the same flights as ``curiofly plot flights``
(`curiofly.train.flights.collect_flights`)."""

from __future__ import annotations

import argparse
import sys

from curiofly.cli_parser import OneLineErrorParser, ensure_writable_folder
from curiofly.train.evaluate import require_run_folder
from curiofly.train.flights import add_flight_arguments, collect_flights
from curiofly.viz.flights import outcome_text
from curiofly.viz.play import FORMATS, check_out, render_flights

__all__ = ["main"]


def _parser() -> OneLineErrorParser:
    parser = OneLineErrorParser(
        prog="curiofly play",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Fly a run's (or a model folder's) deterministic policy for K episodes from random\n"
        "spawns, as curiofly eval does, and render them: top view and 3-D view (obstacles as cylinders,\n"
        "the goal region, the path, the heading as arrows) over a time axis (distance to the goal against\n"
        "time).\n"
        ".gif and .mp4 (needs ffmpeg) are animations, at most --max-frames frames (flights subsampled in\n"
        "time, the clock in the title); .png is the last frame.",
        epilog="Flight i is env copy i's first episode; on L2FC it starts in spawn cell i (SPEC §3), and\n"
        "--seed redraws the spawn inside that cell and the obstacles.\n\n"
        "examples:\n"
        "  curiofly play models/l2fc                                  # models/l2fc/figures/play.gif\n"
        "  curiofly play runs/RUN --episodes 3 --seed 7 --out flight.gif\n"
        "  curiofly play models/l2fc --out still.png",
    )
    add_flight_arguments(parser)
    parser.add_argument(
        "--out", default=None, metavar="PATH", help=f"{' | '.join(FORMATS)} (default RUN/figures/play.gif)"
    )
    parser.add_argument("--fps", type=int, default=15, help="animation frames per second (default 15)")
    parser.add_argument(
        "--max-frames", type=int, default=120, metavar="F", help="animation frames (default 120)"
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``curiofly play``: 0 written, 2 a user mistake."""
    parser = _parser()
    args = parser.parse_or_status(argv)
    if isinstance(args, int):
        return args
    for name in ("episodes", "fps", "max_frames"):
        if getattr(args, name) < 1:
            print(f"curiofly play: error: --{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}",
                  file=sys.stderr)  # fmt: skip
            return 2
    import torch

    torch.set_num_threads(1)  # a handful of flights: one thread, the machine may be busy training
    try:
        run = require_run_folder(args.run)  # before any folder is made for --out
        out = check_out(args.out if args.out is not None else run / "figures" / "play.gif")
        ensure_writable_folder(out.parent, out)
        traj, scene = collect_flights(args.run, args.episodes, args.seed, args.checkpoint, args.device)
    except (ValueError, FileNotFoundError) as err:
        print(f"curiofly play: error: {err}", file=sys.stderr)
        return 2
    written = render_flights(traj, out, scene, fps=args.fps, max_frames=args.max_frames)
    for i in range(len(traj["lengths"])):
        print(f"flight {i + 1}: {outcome_text(traj, i, scene)}")
    print(f"written: {written}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
