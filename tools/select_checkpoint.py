"""Pick a run's best checkpoint on validation episodes, to report it on other episodes (issue 12).

    .venv/bin/python tools/select_checkpoint.py RUN --seed 777 --episodes 200 [--folder DIR] [--json]

Evaluates every checkpoint ``ckpt_<iteration>.pt`` of RUN (its ``checkpoints/``, or ``--folder``) on
the same episodes -- the deterministic policy, scored by the task's own success rule, as ``curiofly
eval`` -- prints one line per checkpoint, and names the best: the highest success rate, then the fewest
crashes, then the later checkpoint. A run keeps only its newest ``output.keep_checkpoints`` (3): train
with ``--output.keep-checkpoints 1000`` to keep every one.

The best of many checkpoints on one seed's episodes is biased upwards on those episodes (a maximum of
noisy rates), so the seed that selects is for selection only: report the chosen checkpoint with
``curiofly eval RUN --checkpoint PATH --seed S`` on seeds that neither training nor selection used.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from tqdm import tqdm

from curiofly.train.checkpoint import checkpoints_in, load_checkpoint
from curiofly.train.evaluate import build_eval_env, evaluate_run, load_policy


def best(rows: list[dict]) -> dict:
    """The row to choose: highest success rate, then fewest crashes, then the latest env steps."""
    if not rows:
        raise ValueError("no checkpoints evaluated")
    return max(rows, key=lambda r: (r["success_rate"], -r["crash_rate"], r["train_env_steps"]))


def evaluate_checkpoints(
    run: Path, checkpoints: list[Path], episodes: int, seed: int, min_steps: int = 0
) -> list[dict]:
    """One summary row per checkpoint at or past ``min_steps`` env steps, all on the same episodes."""
    chosen = [
        p for p in checkpoints if not min_steps or load_checkpoint(p)["counters"]["env_steps"] >= min_steps
    ]
    if not chosen:
        raise ValueError(f"no checkpoint at or past {min_steps:,} env steps")
    cfg, _, _ = load_policy(run, str(chosen[-1]))
    env = build_eval_env(cfg, min(episodes, 256), seed)  # one env: every checkpoint meets the same episodes
    rows = []
    for path in tqdm(chosen, desc="checkpoints", unit="ckpt", file=sys.stderr):
        result, _ = evaluate_run(run, episodes, seed, checkpoint=str(path), trajectories=0, env=env)
        summary = result.summary
        keys = ("success_rate", "crash_rate", "obstacle_hit_rate", "timeout_rate", "train_env_steps")
        rows.append({"checkpoint": str(path), **{k: float(summary[k]) for k in keys}})
    return rows


def _parse(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run", type=Path, help="run folder written by curiofly train")
    p.add_argument("--seed", type=int, required=True, help="seed of the validation episodes")
    p.add_argument("--episodes", type=int, default=200, help="validation episodes per checkpoint")
    p.add_argument("--folder", type=Path, help="folder of ckpt_<iteration>.pt files (RUN/checkpoints)")
    p.add_argument("--min-steps", type=float, default=0.0, help="skip checkpoints before this many env steps")
    p.add_argument("--json", action="store_true", help="print every row and the choice as one JSON object")
    args = p.parse_args(argv)
    if args.episodes < 1:
        p.error(f"--episodes must be >= 1, got {args.episodes}")
    if args.seed < 0:
        p.error(f"--seed must be >= 0 (a validation seed of its own), got {args.seed}")
    return args


def main(argv: list[str] | None = None) -> int:
    args = _parse(argv)
    folder = args.folder or args.run / "checkpoints"
    checkpoints = checkpoints_in(folder)
    if not checkpoints:
        print(f"select_checkpoint: no ckpt_<iteration>.pt in {folder}", file=sys.stderr)
        return 2
    try:
        rows = evaluate_checkpoints(args.run, checkpoints, args.episodes, args.seed, int(args.min_steps))
        choice = best(rows)
    except ValueError as err:
        print(f"select_checkpoint: error: {err}", file=sys.stderr)
        return 2
    for r in rows:
        mark = "  <- best" if r is choice else ""
        print(
            f"{r['train_env_steps'] / 1e6:7.2f} M  success {100 * r['success_rate']:5.1f} %  "
            f"crash {100 * r['crash_rate']:5.1f} %  obstacle {100 * r['obstacle_hit_rate']:5.1f} %  "
            f"{Path(r['checkpoint']).name}{mark}"
        )
    print(f"report it on other seeds: curiofly eval {args.run} --checkpoint {choice['checkpoint']} --seed S")
    if args.json:
        print(json.dumps({"seed": args.seed, "episodes": args.episodes, "rows": rows, "best": choice}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
