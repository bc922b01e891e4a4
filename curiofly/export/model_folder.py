"""A model folder: a trained policy without its training state, loadable wherever a run folder is.

Layout (``curiofly export RUN --format model --out DIR``)::

    DIR/config.json   the run's configuration (the network shapes and the task the policy was trained on)
    DIR/policy.pt     the policy's weights, its log-std and the observation normaliser; no value heads,
                      optimiser, curiosity or random-generator state
    DIR/eval.json     the run's evaluation of that policy, when it has one
    DIR/distill.json  (``curiofly distill`` only) the teachers, seeds and rounds the policy was distilled with

`curiofly.train.checkpoint.load_checkpoint` reads ``policy.pt`` where a run folder has ``checkpoints/``,
so ``curiofly eval DIR``, ``curiofly plot flights DIR`` and `curiofly.train.evaluate.load_policy` take
either.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import torch

from curiofly.train.checkpoint import (
    MODEL_FILE,
    atomic_write_text,
    latest_checkpoint,
    load_checkpoint,
    read_json,
)

__all__ = [
    "DISTILL_FILE",
    "MODEL_FILE",
    "POLICY_KEYS",
    "policy_state",
    "write_model_folder",
    "write_policy_folder",
]

DISTILL_FILE = "distill.json"
"""How ``curiofly distill`` made a model folder: teachers, seeds and each round's figures."""

POLICY_KEYS = ("log_std", "policy.")
"""Prefixes of the model state a deterministic or sampling policy needs (the value heads are left out)."""


def policy_state(state: dict[str, Any]) -> dict[str, Any]:
    """The policy-only part of a PPO checkpoint ``state``: what `load_policy` reads, nothing else."""
    model = {k: v for k, v in state["model"].items() if k.startswith(POLICY_KEYS)}
    return {
        "format": state["format"],
        "model": model,
        "obs_rms": state["obs_rms"],
        "counters": state["counters"],
        "num_value_heads": state["num_value_heads"],
        "config": state["config"],
        "policy_only": True,
    }


def write_model_folder(run: str | Path, out: str | Path, checkpoint: str = "") -> Path:
    """Write the model folder of ``run``'s newest (or the given) checkpoint to ``out``.

    Every file is written under a temporary name and renamed, and the folder itself is assembled beside
    ``out`` and renamed into place, so an interrupted export leaves either the old folder or the new one.

    Raises:
        ValueError: ``run`` is not a PPO run folder with a checkpoint, or ``out`` is inside ``run``.
    """
    run, out = Path(run), Path(out)
    config_path = run / "config.json"
    if not config_path.exists():
        raise ValueError(f"{run} is not a run folder (no config.json)")
    config = read_json(config_path)
    if config.get("algo") == "sac":
        raise ValueError(f"{run}: model folders hold PPO policies; SAC runs are not supported yet")
    source = Path(checkpoint) if checkpoint else latest_checkpoint(run)
    if source is None:
        raise ValueError(f"{run}: no checkpoint in {run / 'checkpoints'}")
    state = load_checkpoint(source)  # checks the format version
    iteration = int(state["counters"]["iteration"])
    own_eval = run / "eval" / f"eval_{iteration:07d}.json"
    summary = read_json(own_eval) if own_eval.exists() else None
    return write_policy_folder(state, config, out, summary)


def write_policy_folder(
    state: dict[str, Any],
    config: dict[str, Any],
    out: str | Path,
    eval_summary: dict[str, Any] | None = None,
    record: dict[str, Any] | None = None,
) -> Path:
    """Write a model folder at ``out`` from a PPO checkpoint ``state`` (its policy part only), the run
    configuration ``config``, an evaluation summary for eval.json (JSON-ready: no NaN) and, from
    ``curiofly distill``, its ``record`` as distill.json.

    Every file is written under a temporary name and renamed, and the folder itself is assembled beside
    ``out`` and renamed into place, so an interrupted write leaves either the old folder or the new one.
    """
    out = Path(out)
    tmp = out.with_name(out.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    torch.save(policy_state(state), tmp / MODEL_FILE)
    atomic_write_text(tmp / "config.json", json.dumps(config, indent=1) + "\n")
    if eval_summary is not None:
        atomic_write_text(tmp / "eval.json", json.dumps(eval_summary, indent=1) + "\n")
    if record is not None:
        atomic_write_text(tmp / DISTILL_FILE, json.dumps(record, indent=1) + "\n")
    if out.exists():
        old = out.with_name(out.name + ".old")
        shutil.rmtree(old, ignore_errors=True)
        out.replace(old)
        tmp.replace(out)
        shutil.rmtree(old)
    else:
        tmp.replace(out)
    return out
