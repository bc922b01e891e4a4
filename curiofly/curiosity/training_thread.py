"""One training at a time in a background thread, for curiosity modules that train beside the run loop.

The thread is not a daemon: an interpreter that exits while a training runs waits for it (a training
is seconds long) instead of killing it halfway through an optimiser step. Its error, if any, reaches
the caller of `join`.

>>> thread = TrainingThread("demo", torch.device("cpu"))
>>> thread.start(lambda: {"loss": 1.0})
>>> thread.join()["loss"], thread.running
(1.0, False)
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import torch

__all__ = ["TrainingThread"]


class TrainingThread:
    """Runs ``train() -> dict[str, float]`` in a thread; `join` waits and returns its metrics.

    Args:
        name: the thread's name (shown by debuggers and ``threading.enumerate``).
        device: the device the training computes on; CUDA work is synchronised before the training
            counts as finished, so its wall time (``background_train_s``) is the real one.
    """

    def __init__(self, name: str, device: torch.device):
        self.name = name
        self.device = device
        self._thread: threading.Thread | None = None
        self._out: dict[str, float] = {}
        self._error: BaseException | None = None

    @property
    def running(self) -> bool:
        """A training was started and not joined yet (it may have finished already)."""
        return self._thread is not None

    def start(self, train: Callable[[], dict[str, float]]) -> None:
        """Start ``train`` in the background; one training at a time (join the previous one first)."""
        if self._thread is not None:
            raise RuntimeError(f"{self.name}: a training is still running; join it first")

        def work() -> None:
            try:
                start = time.perf_counter()
                out = train()
                if self.device.type == "cuda":
                    torch.cuda.synchronize(self.device)
                out["background_train_s"] = time.perf_counter() - start
                self._out = out
            except BaseException as error:  # handed to the caller by join()
                self._error = error

        self._thread = threading.Thread(target=work, name=self.name, daemon=False)
        self._thread.start()

    def join(self) -> dict[str, float]:
        """Wait for the training and return its metrics; raise RuntimeError if it failed."""
        if self._thread is None:
            raise RuntimeError(f"{self.name}: no training to join")
        self._thread.join()
        self._thread = None
        if self._error is not None:
            error, self._error = self._error, None
            raise RuntimeError(f"{self.name}: background training failed") from error
        return self._out
