"""Rollout storage and minibatches."""

import torch

from curiofly.storage.rollout import RolloutBuffer, TrainBatch, iterate_minibatches


def test_insert_and_curiosity_block_are_time_major():
    buf = RolloutBuffer(3, 2, obs_dim=38, act_dim=4)
    for t in range(3):
        obs = torch.full((2, 38), float(t))
        buf.insert(
            t,
            obs,
            torch.ones(2, 4) * t,
            torch.zeros(2),
            torch.tensor([t, -t]).float(),
            torch.tensor([t == 1, False]),
            torch.tensor([False, t == 2]),
            obs + 1,
        )
    block = buf.curiosity_block()
    assert block.obs.shape == (3, 2, 38) and block.rewards[:, 1].tolist() == [0.0, -1.0, -2.0]
    assert buf.done.tolist() == [[False, False], [True, False], [False, True]]
    assert block.next_obs[2, 0, 0].item() == 3.0


def test_minibatches_cover_every_sample_once_per_epoch():
    b = 10
    batch = TrainBatch(
        obs=torch.arange(b).float()[:, None].repeat(1, 38),
        actions=torch.zeros(b, 4),
        logp_old=torch.arange(b).float(),
        advantages=torch.arange(b).float() * 2,
        returns=torch.arange(b).float()[:, None].repeat(1, 2),
        values_old=torch.zeros(b, 2),
    )
    mbs = list(iterate_minibatches(batch, 4, epochs=2, generator=torch.Generator().manual_seed(0)))
    assert [len(m.obs) for m in mbs] == [4, 4, 2] * 2
    for epoch in (mbs[:3], mbs[3:]):
        ids = torch.cat([m.logp_old for m in epoch]).long()
        assert sorted(ids.tolist()) == list(range(b))
        for m in epoch:  # fields stay aligned after the shuffle
            assert torch.equal(m.advantages, m.logp_old * 2) and torch.equal(m.obs[:, 5], m.logp_old)
            assert m.returns.shape[1] == 2
