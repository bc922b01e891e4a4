"""BackgroundTraining around HCM and ICM: 'exact' equals the module alone, 'overlap' scores with the
networks due, held-back entries reach the buffer, the release schedule, checkpoints, errors."""

from __future__ import annotations

import io
import math
import threading

import pytest
import torch

from curiofly.curiosity import HCM, ICM, BackgroundTraining, HCMConfig, ICMConfig, make_curiosity
from tests.curiosity.test_hcm import SMALL, make_block
from tests.curiosity.test_icm import make_block as make_icm_block

ICM_SMALL = dict(hidden=32, buffer_size=1024, batch_size=64, train_steps=5)


def hcm(seed: int = 0, copies: int = 2, **overrides) -> HCM:
    return HCM(HCMConfig(**{**SMALL, **overrides}), 38, 4, copies, "cpu", seed=seed)


def _numbers(metrics: dict[str, float]) -> dict[str, float]:
    """The metrics that do not measure wall time."""
    return {k: v for k, v in metrics.items() if not k.startswith("time") and k != "background_train_s"}


def _same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def _state_of(nets: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in nets.state_dict().items()}


def _equal(nets: torch.nn.Module, state: dict[str, torch.Tensor]) -> bool:
    return all(torch.equal(v, state[k]) for k, v in nets.state_dict().items())


def test_exact_around_hcm_gives_the_numbers_of_hcm_alone() -> None:
    blocks = [make_block(30, 2, seed=30 + k) for k in range(5)]
    alone, wrapped = hcm(), BackgroundTraining(hcm(), "exact")
    logs_alone, logs_wrapped = [], []
    for k, block in enumerate(blocks):
        assert torch.equal(wrapped.intrinsic_reward(block), alone.intrinsic_reward(block))
        alone.observe(block)
        wrapped.observe(block)
        logs_alone.append(alone.update(k))
        logs_wrapped.append(wrapped.update(k))
    wrapped.wait()
    for pa, pw in zip(alone.nets.parameters(), wrapped.nets.parameters(), strict=True):
        assert torch.equal(pa, pw)
    train = set(HCM.train_keys)
    for k, (a, w) in enumerate(zip(logs_alone, logs_wrapped, strict=True)):
        a, w = _numbers(a), _numbers(w)
        assert a.keys() == w.keys()
        assert all(_same(a[key], w[key]) for key in a.keys() - train), k
        for key in train:  # a training's losses arrive with the next update
            assert _same(w[key], logs_alone[k - 1][key]) if k else math.isnan(w[key])
    assert logs_wrapped[1]["background_train_s"] > 0 and "time_wait_s" in logs_wrapped[1]


@pytest.mark.parametrize("train_every", [1, 2, 4])
def test_overlap_scores_each_block_with_the_networks_due_for_it(train_every: int) -> None:
    """'overlap' = the module alone, except that block j is scored by the networks of the newest
    training at an update u <= j - train_every (so with train_every 1 it equals 'exact'); the training
    data are the same."""
    blocks = [make_block(30, 2, seed=40 + k) for k in range(9)]
    alone, ov = hcm(train_every=train_every), BackgroundTraining(hcm(train_every=train_every), "overlap")
    snapshots = {-1: _state_of(alone.nets)}  # the networks after the training at update u
    for j, block in enumerate(blocks):
        due = max(u for u in snapshots if u <= j - train_every) if j >= train_every else -1
        trained_now = _state_of(alone.nets)
        alone.nets.load_state_dict(snapshots[due])
        expected = alone.intrinsic_reward(block)
        alone.nets.load_state_dict(trained_now)
        assert torch.equal(ov.intrinsic_reward(block), expected)
        alone.observe(block)
        ov.observe(block)
        alone.update(j)
        ov.update(j)
        if j % train_every == 0:
            snapshots[j] = _state_of(alone.nets)
    ov.wait()
    assert len(ov.buffer) == len(alone.buffer)  # segments held back during a training were all added
    assert torch.equal(ov.buffer.state_dict()["rows"], alone.buffer.state_dict()["rows"])
    for pa, po in zip(alone.nets.parameters(), ov.nets.parameters(), strict=True):
        assert torch.equal(pa, po)


def test_overlap_training_runs_beside_the_loop_until_it_is_due(monkeypatch: pytest.MonkeyPatch) -> None:
    inner = hcm(train_every=2)
    module = BackgroundTraining(inner, "overlap")
    blocks = [make_block(30, 2, seed=70 + k) for k in range(3)]
    release, started = threading.Event(), threading.Event()
    original = inner.train_now

    def blocked() -> dict[str, float]:
        started.set()
        assert release.wait(30), "the test never released the training"
        return original()

    monkeypatch.setattr(inner, "train_now", blocked)
    module.intrinsic_reward(blocks[0])
    module.observe(blocks[0])
    frozen = _state_of(inner.scoring_nets)
    module.update(0)  # starts the training, returns at once
    assert started.wait(10)
    size = len(module.buffer)
    module.intrinsic_reward(blocks[1])  # block 1 is scored while the training is still blocked
    assert _equal(inner.scoring_nets, frozen)
    module.observe(blocks[1])
    metrics = module.update(1)  # not due: no wait either
    assert len(module.buffer) == size and metrics["buffer_segments"] > size  # held back, counted as added
    assert module._worker.running  # still blocked, not joined
    release.set()
    module.intrinsic_reward(blocks[2])  # due: joins, then the held-back segments join the buffer
    assert len(module.buffer) == metrics["buffer_segments"]
    assert _equal(inner.scoring_nets, _state_of(inner.nets)) and not _equal(inner.nets, frozen)


def test_overlap_scoring_copy_is_frozen_until_the_due_update() -> None:
    """Without a bonus in between (update after update), the due update itself refreshes the copy."""
    inner = hcm(train_every=2)
    module = BackgroundTraining(inner, "overlap")
    block = make_block(30, 2, seed=75)
    module.intrinsic_reward(block)
    module.observe(block)
    before = _state_of(inner.scoring_nets)
    module.update(0)
    module.update(1)
    module.wait()  # the training has finished, but its networks are not due yet
    trained = _state_of(inner.nets)
    assert _equal(inner.scoring_nets, before) and not _equal(inner.nets, before)
    module.update(2)  # refreshes the copy, then starts the next training (which changes inner.nets)
    assert _equal(inner.scoring_nets, trained)
    assert not any(p.requires_grad for p in inner.scoring_nets.parameters())


def test_train_metrics_do_not_depend_on_checkpoints() -> None:
    blocks = [make_block(30, 2, seed=80 + k) for k in range(6)]
    plain, saved = (BackgroundTraining(hcm(train_every=2), "overlap") for _ in range(2))
    for k, block in enumerate(blocks):
        logs = []
        for module in (plain, saved):
            module.intrinsic_reward(block)
            module.observe(block)
            if module is saved:
                module.state_dict()  # joins whatever is in flight
            logs.append(_numbers(module.update(k)))
        assert logs[0].keys() == logs[1].keys()
        assert all(_same(logs[0][key], logs[1][key]) for key in logs[0]), k
        if k % 2 == 0 and k > 0:  # the losses of update k - 2's training arrive at update k
            assert not math.isnan(logs[0]["train_inverse_loss_a"])
        else:
            assert math.isnan(logs[0]["train_inverse_loss_a"])


@pytest.mark.parametrize("mode", ["exact", "overlap"])
def test_checkpoint_mid_training_resumes_to_the_same_numbers(mode: str) -> None:
    blocks = [make_block(30, 2, seed=60 + k) for k in range(5)]
    run = BackgroundTraining(hcm(train_every=2), mode)  # type: ignore[arg-type]
    for k in range(5):
        if k == 1:  # update 0's training is in flight; in 'overlap', block 1 is still to score with the copy
            buffer = io.BytesIO()
            torch.save(run.state_dict(), buffer)
            buffer.seek(0)
            resumed = BackgroundTraining(hcm(seed=1, train_every=2), mode)  # type: ignore[arg-type]
            resumed.load_state_dict(torch.load(buffer, weights_only=False))
        if k >= 1:
            assert torch.equal(resumed.intrinsic_reward(blocks[k]), run.intrinsic_reward(blocks[k]))
            resumed.observe(blocks[k])
            run.observe(blocks[k])
            a, b = _numbers(run.update(k)), _numbers(resumed.update(k))
            assert a.keys() == b.keys() and all(_same(a[key], b[key]) for key in a), k
        else:
            run.intrinsic_reward(blocks[k])
            run.observe(blocks[k])
            run.update(k)
    run.wait()
    resumed.wait()
    for pa, pb in zip(run.nets.parameters(), resumed.nets.parameters(), strict=True):
        assert torch.equal(pa, pb)


def test_a_state_of_hcm_alone_loads_into_overlap_and_scores_with_its_trained_networks() -> None:
    alone = hcm()
    block = make_block(30, 2, seed=65)
    alone.intrinsic_reward(block)
    alone.observe(block)
    alone.update(0)
    module = BackgroundTraining(hcm(seed=5), "overlap")
    module.load_state_dict(alone.state_dict())
    probe = make_block(30, 2, seed=66)
    assert torch.equal(module.intrinsic_reward(probe), alone.intrinsic_reward(probe))


def test_overlap_training_errors_reach_the_caller_and_keep_the_buffer(monkeypatch) -> None:
    inner = hcm(copies=1, train_every=2)
    module = BackgroundTraining(inner, "overlap")
    blocks = [make_block(30, 1, seed=90 + k) for k in range(3)]

    def broken() -> dict[str, float]:
        raise FloatingPointError("boom")

    monkeypatch.setattr(inner, "train_now", broken)
    module.intrinsic_reward(blocks[0])
    module.observe(blocks[0])
    module.update(0)
    module.intrinsic_reward(blocks[1])  # not due yet: the error waits
    module.observe(blocks[1])
    expected = module.update(1)["buffer_segments"]
    with pytest.raises(RuntimeError, match="background training failed"):
        module.intrinsic_reward(blocks[2])
    assert len(module.buffer) == expected  # the held-back segments were not lost


def test_exact_training_errors_reach_the_caller(monkeypatch: pytest.MonkeyPatch) -> None:
    inner = hcm(copies=1)
    module = BackgroundTraining(inner, "exact")
    block = make_block(20, 1)
    module.observe(block)

    def broken() -> dict[str, float]:
        raise FloatingPointError("boom")

    monkeypatch.setattr(inner, "train_now", broken)
    module.update(0)
    with pytest.raises(RuntimeError, match="background training failed") as caught:
        module.intrinsic_reward(block)
    assert isinstance(caught.value.__cause__, FloatingPointError)


def test_exact_around_icm_gives_the_numbers_of_icm_alone() -> None:
    blocks = [make_icm_block(20, 2, seed=k) for k in range(5)]
    cfg = ICMConfig(**{**ICM_SMALL, "train_every": 1})
    alone = ICM(cfg, 38, 4, 2, "cpu", seed=0)
    wrapped = BackgroundTraining(ICM(cfg, 38, 4, 2, "cpu", seed=0), "exact")
    previous: dict[str, float] = {}
    for k, block in enumerate(blocks):
        assert torch.equal(wrapped.intrinsic_reward(block), alone.intrinsic_reward(block))
        alone.observe(block)
        wrapped.observe(block)
        a, w = _numbers(alone.update(k)), _numbers(wrapped.update(k))
        assert a.keys() == w.keys() and a["trained"] == 1.0
        for key in a:
            expected = previous.get(key, math.nan) if key in ICM.train_keys else a[key]
            assert _same(w[key], expected), (k, key)
        previous = a
    wrapped.wait()
    for pa, pw in zip(alone.nets.parameters(), wrapped.nets.parameters(), strict=True):
        assert torch.equal(pa, pw)


def test_overlap_around_icm_trains_on_the_same_data() -> None:
    blocks = [make_icm_block(20, 2, seed=10 + k) for k in range(5)]
    cfg = ICMConfig(**{**ICM_SMALL, "train_every": 2})
    alone = ICM(cfg, 38, 4, 2, "cpu", seed=0)
    wrapped = BackgroundTraining(ICM(cfg, 38, 4, 2, "cpu", seed=0), "overlap")
    for k, block in enumerate(blocks):
        r_alone, r_wrapped = alone.intrinsic_reward(block), wrapped.intrinsic_reward(block)
        if k in (0, 2, 4):  # the last training's networks are due
            assert torch.equal(r_wrapped, r_alone)
        else:  # scored by the copy from before update k - 1's training
            assert not torch.equal(r_wrapped, r_alone)
        alone.observe(block)
        wrapped.observe(block)
        assert wrapped.update(k)["buffer_transitions"] == alone.update(k)["buffer_transitions"]
    wrapped.wait()
    assert torch.equal(wrapped.buffer.state_dict()["data"], alone.buffer.state_dict()["data"])
    for pa, pw in zip(alone.nets.parameters(), wrapped.nets.parameters(), strict=True):
        assert torch.equal(pa, pw)


def test_factory_wraps_hcm_for_the_background_modes_only() -> None:
    def build(mode: str):
        return make_curiosity("hcm", HCMConfig(**{**SMALL, "background_training": mode}), 38, 4, 1, "cpu", 0)

    assert isinstance(build("off"), HCM)
    for mode in ("exact", "overlap"):
        module = build(mode)
        assert isinstance(module, BackgroundTraining) and module.mode == mode
        assert isinstance(module.inner, HCM) and module.lookahead == module.inner.lookahead
    with pytest.raises(ValueError, match="mode"):
        BackgroundTraining(hcm(), "off")  # type: ignore[arg-type]


@pytest.mark.parametrize("mode", ["exact", "overlap"])
def test_the_loop_core_is_lent_to_the_training_only_while_the_loop_waits(mode: str, monkeypatch) -> None:
    inner = hcm()
    calls: list[bool] = []
    monkeypatch.setattr(inner, "lend_caller_core", calls.append)
    wrapped = BackgroundTraining(inner, mode)  # type: ignore[arg-type]
    assert calls == [False]
    block = make_block(30, 2, seed=7)
    wrapped.intrinsic_reward(block)
    wrapped.observe(block)
    wrapped.update(0)  # starts a training: the loop computes on
    assert calls == [False]
    wrapped.wait()  # the loop waits: lent for the wait only
    assert calls == [False, True, False]
