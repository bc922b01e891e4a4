"""Atomic checkpoints in a run folder: ``checkpoints/ckpt_<iteration>.pt``, newest wins on resume.

A checkpoint is written to a temporary file in the same folder, flushed to disk and renamed over its
final name, so a crash mid-write never leaves a truncated checkpoint behind.
"""

from __future__ import annotations

import json
import os
import re
import tempfile
from pathlib import Path
from typing import Any

import torch

__all__ = [
    "atomic_write_text",
    "checkpoint_paths",
    "latest_checkpoint",
    "load_checkpoint",
    "read_json",
    "save_checkpoint",
]

_NAME = re.compile(r"^ckpt_(\d+)\.pt$")
FORMAT_VERSION = 1

MODEL_FILE = "policy.pt"
"""The weights file of a model folder (`curiofly.export.model_folder`), read where checkpoints/ is absent."""


def _atomic_replace(path: Path, write: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (temporary file + rename)."""
    _atomic_replace(Path(path), lambda f: f.write(text.encode()))


def checkpoint_paths(run_dir: str | Path) -> list[Path]:
    """The run's checkpoints, oldest first."""
    folder = Path(run_dir) / "checkpoints"
    if not folder.is_dir():
        return []
    found = [(int(m.group(1)), p) for p in folder.iterdir() if (m := _NAME.match(p.name))]
    return [p for _, p in sorted(found)]


def latest_checkpoint(run_dir: str | Path) -> Path | None:
    """The newest checkpoint of a run folder, or None."""
    paths = checkpoint_paths(run_dir)
    return paths[-1] if paths else None


def save_checkpoint(run_dir: str | Path, iteration: int, state: dict[str, Any], keep: int = 3) -> Path:
    """Write ``state`` as ``checkpoints/ckpt_<iteration>.pt`` atomically; keep the ``keep`` newest.

    Args:
        run_dir: the run folder.
        iteration: PPO updates done (names the file).
        state: a picklable dict (typically `Trainer.state_dict` plus the config).
        keep: how many checkpoints to keep.

    Returns:
        The checkpoint's path.
    """
    path = Path(run_dir) / "checkpoints" / f"ckpt_{iteration:07d}.pt"
    payload = {"format": FORMAT_VERSION, **state}
    _atomic_replace(path, lambda f: torch.save(payload, f))
    for old in checkpoint_paths(run_dir)[:-keep]:
        old.unlink(missing_ok=True)
    return path


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Load a checkpoint written by `save_checkpoint` (a run folder picks its newest)."""
    path = Path(path)
    if path.is_dir():
        found = latest_checkpoint(path)
        if found is None and (path / MODEL_FILE).exists():  # a model folder (curiofly.export)
            found = path / MODEL_FILE
        if found is None:
            raise ValueError(
                f"no checkpoint in {path / 'checkpoints'}: was the run started with this folder?"
            )
        path = found
    state = torch.load(path, map_location=map_location, weights_only=False)
    if state.get("format") != FORMAT_VERSION:
        raise ValueError(f"{path}: checkpoint format {state.get('format')!r}, expected {FORMAT_VERSION}")
    return state


def read_json(path: str | Path) -> Any:
    """Load a JSON file (the run's config.json)."""
    return json.loads(Path(path).read_text())
