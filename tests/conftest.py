"""Fixtures shared by the whole suite."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import torch


@pytest.fixture(autouse=True)
def _one_torch_thread() -> Iterator[None]:
    """One torch thread per test: on a shared 2-core machine a second OpenMP thread mostly waits for a
    busy core and small matmuls run tens of times slower. The previous setting is restored after."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


@pytest.fixture(scope="session")
def tiny_l2fc_run(tmp_path_factory: pytest.TempPathFactory):
    """A real L2FC PPO run folder, shared by the tests that read one (flights, export): one iteration of
    4 x 32 steps, episodes cut at 200 steps, its own end-of-training evaluation of 4 episodes. Tests
    must not write into it (copy it, or write their outputs elsewhere)."""
    from curiofly.cli import main as cli

    out = tmp_path_factory.mktemp("runs")
    args = "train --algo ppo --task l2fc --total-steps 128 --num-envs 4 --steps-per-env 32 --ppo.epochs 1"
    args += " --env-compile off --l2fc.time-limit 200 --output.eval-episodes 4 --output.no-progress"
    args += " --output.no-tensorboard --name tiny --out"
    assert cli(args.split() + [str(out)]) == 0
    return out / "tiny"
