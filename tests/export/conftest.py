"""The shipped model's deployable policy and real-episode observations, shared by the export tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

MODEL = Path(__file__).resolve().parents[2] / "models" / "l2fc"


@pytest.fixture(scope="session")
def l2fc_deployable():
    """(DeployablePolicy, config, source) of models/l2fc."""
    from curiofly.export.deployable import load_deployable

    return load_deployable(MODEL)


@pytest.fixture(scope="session")
def l2fc_observations(l2fc_deployable) -> np.ndarray:
    """2,000 observations models/l2fc meets in its evaluation episodes (2.4 s of 50 flights)."""
    import torch

    from curiofly.export.observations import episode_observations

    torch.set_num_threads(1)
    policy, cfg, _ = l2fc_deployable
    return episode_observations(policy, cfg, 2_000, num_envs=50, stride=6)
