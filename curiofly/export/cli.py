"""``curiofly export RUN --format model --out DIR``: a trained policy out of its run folder."""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Annotated, Literal

import tyro

from curiofly.export.model_folder import write_model_folder

__all__ = ["ExportArgs", "main"]


@dataclass(frozen=True)
class ExportArgs:
    """``curiofly export RUN``: write a run's trained policy in a form that needs no run folder.

    'model': a model folder (config.json, policy.pt with the policy's weights and observation
    normaliser, eval.json), loadable wherever a run folder is (``curiofly eval DIR``, ``curiofly plot
    flights DIR``, ``curiofly.train.evaluate.load_policy(DIR)``); a few hundred kB for the paper's
    networks.
    """

    run: Annotated[str, tyro.conf.Positional]
    """The run folder (as written by ``curiofly train``)."""
    out: str
    """Where to write (a folder for 'model')."""
    format: Literal["model"] = "model"
    """What to write."""
    checkpoint: str = ""
    """A checkpoint file to export instead of the run's newest."""


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``curiofly export``."""
    args = tyro.cli(ExportArgs, args=argv, prog="curiofly export")
    try:
        path = write_model_folder(args.run, args.out, args.checkpoint)
    except (ValueError, FileNotFoundError) as err:
        print(f"curiofly export: {err}", file=sys.stderr)
        return 2
    print(f"written: {path}")
    return 0
