"""The contract between the run loop and an algorithm: `Agent`.

The run loop (`curiofly.train.runner.train`) drives any algorithm through it: it calls `Agent.iterate`
until the budget is spent, logs the metrics dict each call returns, saves the env's visitation grid and
checkpoints `Agent.state_dict` (resuming through `Agent.load_state_dict`). PPO's `Trainer`
(`curiofly.train.trainer`) and the SB3 SAC agent (`curiofly.algos.sac.SACAgent`) implement it; an
algorithm never imports the run loop.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from torch import Tensor

from curiofly.envs.contract import BatchedEnv

__all__ = ["Agent", "NonFiniteError", "StepsHook"]

StepsHook = Callable[[int], None]
"""Called with a count of environment steps as an iteration takes them (the progress bar)."""


class NonFiniteError(RuntimeError):
    """Training produced a NaN or inf: a loss, a gradient norm, a parameter, an observation...

    The algorithm raises it naming the quantity, the agent adds the iteration, the run loop the last
    good checkpoint (it writes none of the bad state): "iteration 12: policy loss is nan".

    >>> str(NonFiniteError("policy loss", float("nan")).at(12))
    'iteration 12: policy loss is nan'
    """

    def __init__(
        self,
        quantity: str,
        value: float,
        iteration: int | None = None,
        last_good: Path | None = None,
        stopped: bool = False,
    ) -> None:
        self.quantity, self.value, self.iteration, self.last_good = quantity, value, iteration, last_good
        self.stopped = stopped
        text = f"{quantity} is {value}"
        if iteration is not None:
            text = f"iteration {iteration}: {text}"
        if stopped:
            text += "; the run stopped without saving that state; " + (
                f"last good checkpoint: {last_good}" if last_good else "it had no checkpoint yet"
            )
        super().__init__(text)

    def at(self, iteration: int) -> NonFiniteError:
        """The same error, at ``iteration`` (the 1-based number of the iteration that produced it)."""
        return NonFiniteError(self.quantity, self.value, iteration, self.last_good, self.stopped)

    def saved_last(self, checkpoint: Path | None) -> NonFiniteError:
        """The same error from the run loop, which stopped, naming the last good checkpoint (None: the
        run had none yet)."""
        return NonFiniteError(self.quantity, self.value, self.iteration, checkpoint, stopped=True)


@runtime_checkable
class Agent(Protocol):
    """One algorithm training on one batched env, one iteration (a PPO update, a SAC window) at a time.

    Attributes:
        env: the training env (the run loop saves and clears its ``visitation`` grid, if it has one).
        iteration: iterations done.
        env_steps: environment steps taken in training.
        episodes: training episodes finished.
        elapsed_s: wall time spent in iterations (accumulates over resumes).
    """

    env: BatchedEnv
    iteration: int
    episodes: int
    elapsed_s: float

    @property
    def env_steps(self) -> int:
        """Environment steps taken in training."""
        ...

    def iterate(self, on_steps: StepsHook | None = None) -> dict[str, float]:
        """One iteration; returns its metrics. ``on_steps`` is told the environment steps as they are
        taken (in total the iteration's steps)."""
        ...

    def act(self, obs: Tensor, deterministic: bool = True) -> Tensor:
        """Actions (N, A) for raw observations (N, O): the evaluation action when deterministic."""
        ...

    def env_steps_after(self, iterations: int) -> int:
        """The value of `env_steps` once `iteration` reaches ``iterations`` (the progress bar's total)."""
        ...

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue training, with ``counters`` {iteration, env_steps, episodes,
        elapsed_s}."""
        ...

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a `state_dict`: with the env's state in it, exactly where it was saved (the same
        episodes in flight); without, the env restarts from fresh episodes."""
        ...
