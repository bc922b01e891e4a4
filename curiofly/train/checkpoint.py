"""Atomic checkpoints in a run folder: ``checkpoints/ckpt_<iteration>.pt``, newest wins on resume.

A checkpoint is written to a temporary file in the same folder, flushed to disk and renamed over its
final name, so a crash mid-write never leaves a truncated checkpoint behind (the next save removes the
temporary file such a crash leaves). A checkpoint that is unreadable all the same (a disk fault, a
copy cut short) raises `CorruptCheckpointError` naming the file, and `load_resumable` then falls back
to the newest readable one: a run keeps at least two (``OutputConfig.keep_checkpoints``).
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
    "CorruptCheckpointError",
    "atomic_write_bytes",
    "atomic_write_text",
    "checkpoint_paths",
    "checkpoints_in",
    "latest_checkpoint",
    "load_checkpoint",
    "load_resumable",
    "read_json",
    "save_checkpoint",
]

_NAME = re.compile(r"^ckpt_(\d+)\.pt$")
_PARTIAL = re.compile(r"^\.ckpt_\d+\.pt\..*\.tmp$")  # what a crash during `_atomic_replace` leaves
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


class CorruptCheckpointError(ValueError):
    """A checkpoint file that cannot be read (truncated, corrupt, not a checkpoint)."""

    def __init__(self, path: Path, reason: str) -> None:
        self.path = path
        super().__init__(f"checkpoint {path} is unreadable (truncated or corrupt): {reason}")


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (temporary file + rename)."""
    _atomic_replace(Path(path), lambda f: f.write(text.encode()))


def atomic_write_bytes(path: str | Path, write: Any) -> None:
    """Call ``write(binary file)`` into a temporary file, then rename it to ``path`` (atomic)."""
    _atomic_replace(Path(path), write)


def checkpoint_paths(run_dir: str | Path) -> list[Path]:
    """The run's checkpoints, oldest first."""
    return checkpoints_in(Path(run_dir) / "checkpoints")


def checkpoints_in(folder: str | Path) -> list[Path]:
    """The ``ckpt_<iteration>.pt`` files of a folder (a run's checkpoints/, or a copy of them), oldest
    first."""
    folder = Path(folder)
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
    if keep < 2:
        raise ValueError(f"keep must be >= 2 (the newest and the previous good checkpoint), got {keep}")
    path = Path(run_dir) / "checkpoints" / f"ckpt_{iteration:07d}.pt"
    payload = {"format": FORMAT_VERSION, **state}
    _atomic_replace(path, lambda f: torch.save(payload, f))
    for partial in path.parent.iterdir():
        if _PARTIAL.match(partial.name):
            partial.unlink(missing_ok=True)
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
    if not path.is_file():
        raise ValueError(f"no checkpoint file {path}")
    try:
        state = torch.load(path, map_location=map_location, weights_only=False)
    except Exception as err:  # torch.load fails in many ways on a damaged file; all mean "unreadable"
        raise CorruptCheckpointError(path, f"{type(err).__name__}: {err}") from None
    if not isinstance(state, dict):
        raise CorruptCheckpointError(path, f"holds a {type(state).__name__}, not a checkpoint")
    if state.get("format") != FORMAT_VERSION:
        raise ValueError(f"{path}: checkpoint format {state.get('format')!r}, expected {FORMAT_VERSION}")
    return state


def load_resumable(
    run_dir: str | Path, map_location: str | torch.device = "cpu"
) -> tuple[dict[str, Any], Path, list[CorruptCheckpointError]]:
    """The newest readable checkpoint of a run folder, for ``--resume``.

    Returns:
        (its state, its path, the errors of the newer checkpoints that were unreadable and skipped).

    Raises:
        ValueError: if the run has no checkpoint, or none is readable (naming each file).
    """
    skipped: list[CorruptCheckpointError] = []
    for path in reversed(checkpoint_paths(run_dir)):
        try:
            return load_checkpoint(path, map_location), path, skipped
        except CorruptCheckpointError as err:
            skipped.append(err)
    if skipped:
        raise ValueError("no readable checkpoint: " + "; ".join(str(e) for e in skipped))
    raise ValueError(f"no checkpoint under {Path(run_dir) / 'checkpoints'}")


def read_json(path: str | Path) -> Any:
    """Load a JSON file (the run's config.json)."""
    return json.loads(Path(path).read_text())
