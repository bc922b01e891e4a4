"""``python -m tests.train.kill_driver POINT K ARGV...``: run ``curiofly train ARGV`` and kill the process
with SIGKILL (kill -9: no handler, no clean-up) at one point of iteration K (`test_resume_kill`):

- ``rollout``: after the third env step of iteration K;
- ``checkpoint``: half-way through writing iteration K's checkpoint (half its bytes are on disk);
- ``metrics``: half-way through appending iteration K's row to metrics.jsonl;
- ``between``: after iteration K's row is logged, before its checkpoint is written.
"""

from __future__ import annotations

import io
import os
import signal
import sys
from typing import Any

import curiofly.envs.batched as batched
import curiofly.train.checkpoint as checkpoint
import curiofly.train.logger as logger
import curiofly.train.runner as runner
from curiofly.train.cli import main as train_main


def _die() -> None:
    sys.stdout.flush()
    os.kill(os.getpid(), signal.SIGKILL)


def install(point: str, k: int) -> None:
    """Patch the run loop so that the process kills itself at ``point`` of iteration ``k``."""
    logged = [0]  # iterations logged so far
    log = logger.MetricsLogger.log

    def logging(self: Any, iteration: int, *args: Any) -> None:
        if point == "metrics" and iteration == k:
            with open(self.jsonl_path, "a") as f:
                f.write(f'{{"iteration": {iteration}, "env_st')
                f.flush()
                os.fsync(f.fileno())
            _die()
        log(self, iteration, *args)
        logged[0] = iteration

    logger.MetricsLogger.log = logging  # type: ignore[method-assign]
    if point == "rollout":
        step = batched.BatchedQuadEnv.step
        calls = [0]

        def stepping(self: Any, actions: Any) -> Any:
            if logged[0] == k - 1:
                calls[0] += 1
                if calls[0] == 3:
                    _die()
            return step(self, actions)

        batched.BatchedQuadEnv.step = stepping  # type: ignore[method-assign]
    if point == "checkpoint":
        save = checkpoint.torch.save

        def saving(obj: Any, f: Any, *args: Any, **kwargs: Any) -> None:
            if isinstance(obj, dict) and obj.get("counters", {}).get("iteration") == k:
                blob = io.BytesIO()
                save(obj, blob, *args, **kwargs)
                f.write(blob.getvalue()[: len(blob.getvalue()) // 2])
                f.flush()
                os.fsync(f.fileno())
                _die()
            save(obj, f, *args, **kwargs)

        checkpoint.torch.save = saving  # type: ignore[assignment]
    if point == "between":
        write = runner._checkpoint

        def checkpointing(run_dir: Any, agent: Any, *args: Any) -> Any:
            if agent.iteration == k:
                _die()
            return write(run_dir, agent, *args)

        runner._checkpoint = checkpointing  # type: ignore[assignment]


if __name__ == "__main__":
    install(sys.argv[1], int(sys.argv[2]))
    raise SystemExit(train_main(sys.argv[3:]))
