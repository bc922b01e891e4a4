"""Each deployable format reproduces the PyTorch module within 1e-5 on real-episode observations, carries
its metadata, and is not written when its check fails."""

from __future__ import annotations

import re
import subprocess

import numpy as np
import onnx
import pytest
import torch

from curiofly.export import c_format, onnx_format
from curiofly.export.deployable import TOLERANCE, DeployablePolicy, ExportCheckError, PolicySource
from curiofly.export.torchscript_format import read_torchscript, write_torchscript
from curiofly.nets.split_mlp import SplitInputMLP

NEEDS_CC = pytest.mark.skipif(
    c_format.c_compiler() is None, reason="no C compiler here (cc, gcc, clang, $CC)"
)


def _random_policy(features) -> DeployablePolicy:
    """A small split network with random weights and normaliser behind ``features`` (raw 38 entries in)."""
    width = features.input_dim(38)
    net = SplitInputMLP(width, 28, 16, 4, out_std=1.0, generator=torch.Generator().manual_seed(2))
    gen = torch.Generator().manual_seed(3)
    mean, inv_std = torch.randn(width, generator=gen), torch.rand(width, generator=gen) + 0.5
    return DeployablePolicy(net, mean, inv_std, 5.0, features).eval()


def reference(policy, obs: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return policy(torch.from_numpy(obs)).numpy()


def test_onnx_matches_pytorch_with_a_dynamic_batch_and_says_what_it_is(
    l2fc_deployable, l2fc_observations, tmp_path
) -> None:
    policy, _, source = l2fc_deployable
    out = tmp_path / "p.onnx"
    worst = onnx_format.write_onnx(policy, source, out, l2fc_observations)
    assert worst <= TOLERANCE
    for rows in (1, 7, len(l2fc_observations)):
        got = onnx_format.run_onnx(out, l2fc_observations[:rows])
        assert np.abs(got - reference(policy, l2fc_observations[:rows])).max() <= TOLERANCE
    model = onnx.load(out)
    meta = {p.key: p.value for p in model.metadata_props}
    assert meta["opset"] == str(onnx_format.OPSET) == str(model.opset_import[0].version)
    assert (meta["input_name"], meta["output_name"]) == ("obs", "action")
    assert [i.name for i in model.graph.input] == ["obs"] and [o.name for o in model.graph.output] == [
        "action"
    ]
    assert '"iteration": 1954' in meta["source"]  # models/l2fc's checkpoint


def test_a_failed_onnx_check_writes_nothing_and_gives_the_difference(
    l2fc_deployable, l2fc_observations, tmp_path, monkeypatch
) -> None:
    policy, _, source = l2fc_deployable
    real = onnx_format.run_onnx
    monkeypatch.setattr(onnx_format, "run_onnx", lambda model, obs: real(model, obs) + 3e-5)
    out = tmp_path / "p.onnx"
    with pytest.raises(
        ExportCheckError, match=r"ONNX model \(onnxruntime\) differs from PyTorch by 3\.\d+e-05"
    ):
        onnx_format.write_onnx(policy, source, out, l2fc_observations)
    assert list(tmp_path.iterdir()) == []


def test_torchscript_matches_pytorch_and_carries_its_metadata(
    l2fc_deployable, l2fc_observations, tmp_path
) -> None:
    policy, _, source = l2fc_deployable
    out = tmp_path / "p.pt"
    assert write_torchscript(policy, source, out, l2fc_observations) <= TOLERANCE
    module, meta = read_torchscript(out)
    with torch.no_grad():
        got = module(torch.from_numpy(l2fc_observations[:3])).numpy()  # another batch size than traced
    assert np.abs(got - reference(policy, l2fc_observations[:3])).max() <= TOLERANCE
    assert meta["format"] == "torchscript" and "clip" in meta["computes"]


def test_c_out_names_a_stem_or_a_folder(tmp_path) -> None:
    assert c_format.c_paths(tmp_path / "fw" / "pol") == (tmp_path / "fw" / "pol.h", tmp_path / "fw" / "pol.c")
    assert c_format.c_paths(tmp_path / "pol.c")[0] == tmp_path / "pol.h"
    assert c_format.c_paths(f"{tmp_path}/")[1] == tmp_path / "curiofly_policy.c"
    assert c_format.c_paths(tmp_path)[0] == tmp_path / "curiofly_policy.h"  # an existing folder


@NEEDS_CC
def test_the_c_export_compiles_strictly_and_matches_pytorch(
    l2fc_deployable, l2fc_observations, tmp_path
) -> None:
    policy, _, source = l2fc_deployable
    header, src, worst = c_format.write_c(policy, source, tmp_path / "l2fc_policy", l2fc_observations)
    assert worst is not None and worst <= TOLERANCE
    # write_c compiled it with cc -std=c99 -Wall -Wextra -Werror -O2 and a driver and ran it on the
    # observations; pedantic ISO C on top:
    pedantic = [c_format.c_compiler(), "-std=c99", "-Wall", "-Werror", "-pedantic", "-fsyntax-only", str(src)]
    assert subprocess.run(pedantic, capture_output=True).returncode == 0
    text = src.read_text()
    assert re.findall(r"#include <(\w+\.h)>", text) == ["math.h"]
    body = text.split("void curiofly_policy_forward")[1]
    assert "malloc" not in text and re.findall(r"\b(\w+f)\(", body) == ["clampf", "tanhf", "tanhf", "clampf"]
    assert "void curiofly_policy_forward(const float obs[CURIOFLY_POLICY_OBS_DIM]" in header.read_text()


@NEEDS_CC
def test_a_c_policy_that_does_not_match_is_not_written(tmp_path, monkeypatch) -> None:
    policy = tiny_policy()
    obs = np.random.default_rng(0).normal(0.0, 3.0, (200, 38)).astype(np.float32)
    header, src, worst = c_format.write_c(policy, SOURCE, tmp_path / "ok", obs)  # a random 8-wide network
    assert worst is not None and worst <= TOLERANCE and src.exists()
    real = c_format.c_sources

    def off_by_a_little(*args, **kwargs):
        header, text = real(*args, **kwargs)
        return header, text.replace("h1[i] = tanhf(s);", "h1[i] = tanhf(s * 1.001f);")

    monkeypatch.setattr(c_format, "c_sources", off_by_a_little)
    with pytest.raises(ExportCheckError, match="C policy .* differs from PyTorch"):
        c_format.write_c(policy, SOURCE, tmp_path / "bad", obs)
    assert not (tmp_path / "bad.c").exists() and not (tmp_path / "bad.h").exists()


SOURCE = PolicySource("tiny", "ppo", "l2fc", 0, 0)


def tiny_policy() -> DeployablePolicy:
    """A random 8-wide policy around a random normaliser (compiles in a blink)."""
    gen = torch.Generator().manual_seed(1)
    net = SplitInputMLP(38, 28, 8, 4, out_std=3.0, generator=gen)  # large outputs: the clip is exercised
    return DeployablePolicy(
        net, torch.randn(38, generator=gen), torch.rand(38, generator=gen) + 0.1, 5.0
    ).eval()


@NEEDS_CC
@pytest.mark.parametrize(
    ("goal_frame", "nearest_first", "collision"),
    [
        (True, False, False),
        (False, True, False),
        (True, True, False),
        (False, False, True),
        (True, True, True),
    ],
)
def test_input_features_travel_in_every_format(
    l2fc_observations, tmp_path, goal_frame, nearest_first, collision
):
    """A policy whose input has the goal-frame features (`--net.goal-frame-features`), its obstacles
    nearest first (`--net.obstacle-order nearest`) or the collision-course features
    (`--net.collision-features`) takes the raw 38-entry observation in ONNX, TorchScript and C, and each
    matches PyTorch."""
    from curiofly.nets.obs_features import COLLISION_DIM, GOAL_FRAME_DIM, ObservationFeatures

    width = 38 + (GOAL_FRAME_DIM if goal_frame else 0) + (COLLISION_DIM if collision else 0)
    policy = _random_policy(ObservationFeatures(goal_frame, nearest_first, collision))
    assert policy.obs_dim == 38
    obs = l2fc_observations[:300]
    if nearest_first:  # the flights' obstacles come in every order, so the sort is exercised
        dist = torch.as_tensor(obs[:, 30:37:3])
        assert (dist.argsort(dim=1) != torch.arange(3)).any(1).float().mean() > 0.3
    source = PolicySource("test", "ppo", "l2fc", 1, 1)
    assert onnx_format.write_onnx(policy, source, tmp_path / "p.onnx", obs) <= TOLERANCE
    assert np.abs(onnx_format.run_onnx(tmp_path / "p.onnx", obs) - reference(policy, obs)).max() <= TOLERANCE
    assert write_torchscript(policy, source, tmp_path / "p.pt", obs) <= TOLERANCE
    header, source_text = c_format.c_sources(policy, source)
    assert "#define CURIOFLY_POLICY_OBS_DIM 38" in header and f"#define IN_DIM {width}" in source_text
    assert ("obstacles_nearest_first(z)" in source_text) == nearest_first
    assert ("append_collision_features(z" in source_text) == collision
    _, _, worst = c_format.write_c(policy, source, tmp_path / "fw/", obs)
    assert worst is not None and worst <= TOLERANCE


def test_the_turning_collision_path_travels_in_onnx_and_torchscript_and_not_in_c(l2fc_observations, tmp_path):
    """`--net.collision-path turning`: ONNX and TorchScript match PyTorch on real flights (which turn);
    the C export refuses it with a clear error rather than compute the straight-line features."""
    from curiofly.nets.obs_features import ObservationFeatures, turn_rate

    policy = _random_policy(ObservationFeatures(False, False, collision=True, turning=True))
    obs = l2fc_observations[:300]
    assert (turn_rate(torch.as_tensor(obs)).abs() > 0.1).float().mean() > 0.2  # the arcs are exercised
    source = PolicySource("test", "ppo", "l2fc", 1, 1)
    assert onnx_format.write_onnx(policy, source, tmp_path / "p.onnx", obs) <= TOLERANCE
    assert write_torchscript(policy, source, tmp_path / "p.pt", obs) <= TOLERANCE
    with pytest.raises(ValueError, match="collision-path turning"):
        c_format.c_sources(policy, source)


def _grazing(obs: np.ndarray, rays: int) -> np.ndarray:
    """Copies of ``obs`` with obstacle 0 moved so that one ray passes just inside its collision circle
    (1e-7 to 1e-6 m), where the entry distance's slope is infinite and float rounding shows most."""
    from curiofly.nets.obs_features import RANGE_HIT_RADIUS

    out = obs.astype(np.float64)
    rng = np.random.default_rng(5)
    for row in out:
        bearing = np.arctan2(-row[1], -row[0]) + 2 * np.pi * rng.integers(rays) / rays  # one ray's direction
        along, miss = rng.uniform(1.0, 3.0), RANGE_HIT_RADIUS - 10 ** rng.uniform(-7, -6)
        dx = along * np.cos(bearing) - miss * np.sin(bearing)
        dy = along * np.sin(bearing) + miss * np.cos(bearing)
        row[28:31] = dx, dy, np.hypot(dx, dy)
    return out.astype(np.float32)


def test_the_range_features_travel_in_every_format(l2fc_observations, tmp_path):
    """`--net.range-features` (after the collision-course features): ONNX, TorchScript and C match
    PyTorch on real flights, near obstacles too, on observations without obstacles (Hover's) and on
    rays that graze a circle."""
    from curiofly.nets.obs_features import COLLISION_DIM, ObservationFeatures, range_features

    rays = 12
    policy = _random_policy(ObservationFeatures(False, False, collision=True, range_rays=rays))
    obs = l2fc_observations[:300]
    assert (range_features(torch.as_tensor(obs), rays) > 0).any(-1).float().mean() > 0.2  # rays that see
    empty = obs[:40].copy()
    empty[:, 28:37] = 0.0  # Hover's empty obstacle slots: every ray reads 0
    obs = np.concatenate([obs, empty, _grazing(obs[:60], rays)])
    source = PolicySource("test", "ppo", "l2fc", 1, 1)
    assert onnx_format.write_onnx(policy, source, tmp_path / "p.onnx", obs) <= TOLERANCE
    assert write_torchscript(policy, source, tmp_path / "p.pt", obs) <= TOLERANCE
    _, source_text = c_format.c_sources(policy, source)
    assert f"append_range_features(z, {38 + COLLISION_DIM})" in source_text
    calls = set(re.findall(r"\b(sqrtf?|tanhf)\(", source_text))
    assert calls == {"sqrt", "sqrtf", "tanhf"} and "libm's tanhf, sqrtf and sqrt only" in source_text
    if c_format.c_compiler() is not None:
        _, _, worst = c_format.write_c(policy, source, tmp_path / "fw/", obs)
        assert worst is not None and worst <= TOLERANCE


@NEEDS_CC
def test_a_tanh_squashed_policy_exports_tanh_of_its_mean_in_every_format(l2fc_observations, tmp_path):
    """`--net.action-squash tanh`: every format outputs tanh of the policy's mean (the command the run's
    env received), not its clip, and says so in its metadata."""
    clipped = tiny_policy()  # large outputs
    policy = DeployablePolicy(clipped.net, clipped.obs_mean, clipped.obs_inv_std, 5.0, squash="tanh").eval()
    obs = l2fc_observations[:300]
    with torch.no_grad():
        mean = policy.net(policy.normalize(torch.from_numpy(obs)))
    assert (mean.abs() > 1.5).float().mean() > 0.05  # where tanh and the clip differ
    assert torch.equal(torch.from_numpy(reference(policy, obs)), torch.tanh(mean))
    source = PolicySource("test", "ppo", "l2fc", 1, 1)
    assert onnx_format.write_onnx(policy, source, tmp_path / "p.onnx", obs) <= TOLERANCE
    assert write_torchscript(policy, source, tmp_path / "p.pt", obs) <= TOLERANCE
    header, source_text = c_format.c_sources(policy, source)
    assert "act[i] = tanhf(s);" in source_text and "computes: tanh(policy_mean(" in header
    _, _, worst = c_format.write_c(policy, source, tmp_path / "c/", obs)
    assert worst is not None and worst <= TOLERANCE
    with pytest.raises(ValueError, match="squash must be 'clip' or 'tanh'"):
        DeployablePolicy(clipped.net, clipped.obs_mean, clipped.obs_inv_std, 5.0, squash="sigmoid")
