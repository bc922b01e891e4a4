"""The deployable policy computes exactly what `curiofly eval` does with a policy, and clips."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from curiofly.export.deployable import ExportCheckError, check_outputs
from curiofly.train.evaluate import load_policy
from tests.export.conftest import MODEL


def test_it_equals_the_eval_policy_clipped_on_real_observations(l2fc_deployable, l2fc_observations) -> None:
    policy, _, source = l2fc_deployable
    _, eval_policy, _ = load_policy(MODEL)
    obs = torch.from_numpy(l2fc_observations[:100])  # curiofly eval's batches (<= 100 rows)
    mean = eval_policy(obs)
    with torch.no_grad():
        out = policy(obs)
    assert torch.equal(out, mean.clamp(-1.0, 1.0))
    assert bool((mean.abs() > 1).any())  # the clip matters for this policy (the env clips the same way)
    counters = torch.load(MODEL / "policy.pt", weights_only=False)["counters"]
    assert source.algo == "ppo" and source.task == "l2fc"
    assert (
        (source.iteration, source.env_steps)
        == (counters["iteration"], counters["env_steps"])
        == (1954, 32014336)
    )


def test_the_observation_is_normalised_with_the_var_floor_and_clipped(l2fc_deployable) -> None:
    policy, _, _ = l2fc_deployable
    state = torch.load(MODEL / "policy.pt", weights_only=False)
    var = state["obs_rms"]["var"]
    floored = var < 0.01
    # raw entries 6-8 and 23 (linear and yaw "acceleration") and the 8 range rays that face away from the
    # goal (entries 51-58, rarely meeting an obstacle): a missing floor shows
    assert floored.nonzero().flatten().tolist() == [6, 7, 8, 23, *range(51, 59)]
    expected = torch.rsqrt(var.clamp_min(0.01)).float()
    assert torch.equal(policy.obs_inv_std, expected)
    far = policy.obs_mean[:38] + 1e3  # a raw observation far outside: its 38 entries clip to +5
    z = policy.normalize(far[None])
    assert torch.equal(z[:, :38], torch.full((1, 38), 5.0)) and bool((z.abs() <= 5.0).all())
    assert z.shape == (1, 68)  # + the 6 collision-course and 24 range features computed from it


def test_check_outputs_names_the_difference_and_the_row() -> None:
    ref = np.zeros((5, 4), np.float32)
    got = ref.copy()
    got[3, 2] = 2e-5
    assert check_outputs(ref, ref, "same") == 0.0
    with pytest.raises(ExportCheckError, match=r"by 2e-05 .* observation 3 of 5"):
        check_outputs(ref, got, "the thing")
    with pytest.raises(ExportCheckError, match="shape"):
        check_outputs(ref, got[:, :3], "the thing")
    nan = ref.copy()
    nan[0, 0] = np.nan
    with pytest.raises(ExportCheckError):
        check_outputs(ref, nan, "NaN output")
