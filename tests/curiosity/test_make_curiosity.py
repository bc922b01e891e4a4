"""The factory the run loop uses."""

from __future__ import annotations

import pytest
import torch

from curiofly.curiosity import (
    HCM,
    ICM,
    BackgroundTraining,
    CuriosityModule,
    HCMConfig,
    ICMConfig,
    make_curiosity,
)


def test_factory_builds_each_kind_with_defaults_or_a_config() -> None:
    icm = make_curiosity("icm", None, obs_dim=38, act_dim=4, num_envs=2, device="cpu", seed=0)
    hcm = make_curiosity("hcm", HCMConfig(segment_length=10), 38, 4, 2, torch.device("cpu"), seed=1)
    assert isinstance(icm, ICM) and isinstance(icm, CuriosityModule) and icm.config == ICMConfig()
    assert isinstance(hcm, BackgroundTraining) and isinstance(hcm.inner, HCM)  # the default: overlap
    assert hcm.config.segment_length == 10


def test_factory_rejects_mismatched_configs_and_kinds() -> None:
    with pytest.raises(TypeError, match="HCMConfig"):
        make_curiosity("hcm", ICMConfig(), 38, 4, 1, "cpu", 0)
    with pytest.raises(TypeError, match="ICMConfig"):
        make_curiosity("icm", HCMConfig(), 38, 4, 1, "cpu", 0)
    with pytest.raises(ValueError, match="kind"):
        make_curiosity("rnd", None, 38, 4, 1, "cpu", 0)  # type: ignore[arg-type]


def test_same_seed_same_module() -> None:
    a = make_curiosity("hcm", HCMConfig(segment_length=4, ensemble_size=2), 38, 4, 1, "cpu", seed=3)
    b = make_curiosity("hcm", HCMConfig(segment_length=4, ensemble_size=2), 38, 4, 1, "cpu", seed=3)
    c = make_curiosity("hcm", HCMConfig(segment_length=4, ensemble_size=2), 38, 4, 1, "cpu", seed=4)
    pa, pb, pc = (next(m.nets.parameters()) for m in (a, b, c))  # type: ignore[attr-defined]
    assert torch.equal(pa, pb) and not torch.equal(pa, pc)
