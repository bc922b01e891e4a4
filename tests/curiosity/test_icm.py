"""ICM for continuous actions behind the curiosity interface."""

from __future__ import annotations

import io

import pytest
import torch

from curiofly.curiosity import ICM, CuriosityBlock, ICMConfig

SMALL = dict(hidden=32, buffer_size=1024, batch_size=64, train_steps=5)


def make_block(t: int, n: int, seed: int = 0, offset: float = 0.0) -> CuriosityBlock:
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(t + 1, n, 38, generator=g).cumsum(0) * 0.05 + offset
    actions = torch.tanh(obs[1:, :, :4] - obs[:-1, :, :4])  # an action that explains the change
    ends = torch.zeros(t, n, dtype=torch.bool)
    return CuriosityBlock(obs[:-1], actions, obs[1:], torch.ones(t, n), ends, ends.clone())


def test_shapes_and_metrics() -> None:
    icm = ICM(ICMConfig(**SMALL), obs_dim=38, act_dim=4, num_envs=3, device="cpu", seed=0)
    block = make_block(20, 3)
    r = icm.intrinsic_reward(block)
    assert r.shape == (20, 3) and r.dtype == torch.float32 and (r > 0).all()
    icm.observe(block)
    assert len(icm.buffer) == 60
    metrics = icm.update(0)
    for key in (
        "r_int_mean",
        "r_int_max",
        "inverse_loss",
        "forward_loss",
        "train_inverse_loss",
        "train_forward_loss",
        "buffer_transitions",
        "trained",
        "time_s",
    ):
        assert key in metrics
    assert icm.update(1)["trained"] == 0.0


def test_bonus_forms() -> None:
    block = make_block(10, 2)
    obs, nxt = block.obs.reshape(20, 38), block.next_obs.reshape(20, 38)
    icm = ICM(ICMConfig(**SMALL), 38, 4, 2, "cpu", seed=0)
    net = icm.nets
    phi_hat = net.forward_model(
        torch.cat([net.encoder(obs.round(decimals=2)), block.actions.reshape(20, 4)], -1)
    )
    err = phi_hat - net.encoder(nxt.round(decimals=2))
    torch.testing.assert_close(icm.intrinsic_reward(block).reshape(20), 12.0 * 0.5 * err.pow(2).mean(-1))
    norm = ICM(ICMConfig(**SMALL, bonus_form="norm"), 38, 4, 2, "cpu", seed=0)
    torch.testing.assert_close(norm.intrinsic_reward(block).reshape(20), 6.0 * err.norm(dim=-1))


def test_authors_variant_has_unshared_encoders_and_a_decoder() -> None:
    icm = ICM(ICMConfig(**SMALL, variant="authors"), 38, 4, 1, "cpu", seed=0)
    assert icm.nets.next_encoder is not None and icm.nets.decoder is not None
    paper = ICM(ICMConfig(**SMALL), 38, 4, 1, "cpu", seed=0)
    assert paper.nets.next_encoder is None and paper.nets.decoder is None
    with pytest.raises(ValueError, match="bonus_form"):
        ICMConfig(variant="authors", bonus_form="norm")


def test_novelty_decays_for_trained_transitions() -> None:
    cfg = ICMConfig(**{**SMALL, "train_steps": 300, "learning_rate": 1e-3})
    icm = ICM(cfg, 38, 4, 2, "cpu", seed=0)
    seen, unseen = make_block(100, 2, seed=1), make_block(100, 2, seed=2, offset=2.0)
    before = icm.intrinsic_reward(seen).mean()
    icm.observe(seen)
    icm.update(0)
    after_seen, after_unseen = icm.intrinsic_reward(seen).mean(), icm.intrinsic_reward(unseen).mean()
    assert after_seen < 0.5 * before
    assert after_seen < 0.5 * after_unseen


def test_save_load_round_trip() -> None:
    cfg = ICMConfig(**SMALL)
    a = ICM(cfg, 38, 4, 2, "cpu", seed=0)
    for k in range(2):
        block = make_block(30, 2, seed=k)
        a.observe(block)
        a.update(k)
    buf = io.BytesIO()
    torch.save(a.state_dict(), buf)
    buf.seek(0)
    b = ICM(cfg, 38, 4, 2, "cpu", seed=7)
    b.load_state_dict(torch.load(buf, weights_only=True))
    probe = make_block(30, 2, seed=5)
    torch.testing.assert_close(b.intrinsic_reward(probe), a.intrinsic_reward(probe))
    a.update(2)
    b.update(2)
    for pa, pb in zip(a.nets.parameters(), b.nets.parameters(), strict=True):
        torch.testing.assert_close(pa, pb)
    with pytest.raises(ValueError, match="not an ICM"):
        b.load_state_dict({"kind": "hcm"})
