"""Rollout storage and minibatches."""

import torch

from curiofly.storage.rollout import RolloutBuffer, TrainBatch, iterate_minibatches


def filled(t: int = 5, n: int = 2) -> RolloutBuffer:
    """A buffer whose step t holds t everywhere (rewards t and -t per copy, an end at t = 1 and t = 2)."""
    buf = RolloutBuffer(t, n, obs_dim=38, act_dim=4)
    steps = torch.arange(t, dtype=torch.float32)
    buf.obs.copy_(steps[:, None, None].expand(t, n, 38))
    buf.next_obs.copy_(buf.obs + 1)
    buf.actions.copy_(steps[:, None, None].expand(t, n, 4))
    buf.rewards.copy_(torch.stack([steps, -steps], 1))
    buf.terminated[1, 0] = buf.truncated[2, 1] = True
    return buf


def test_curiosity_block_is_time_major():
    buf = filled(3)
    block = buf.curiosity_block()
    assert block.obs.shape == (3, 2, 38) and block.rewards[:, 1].tolist() == [0.0, -1.0, -2.0]
    assert buf.done.tolist() == [[False, False], [True, False], [False, True]]
    assert block.next_obs[2, 0, 0].item() == 3.0


def test_rows_are_views_and_move_to_front_holds_the_tail_over():
    buf = filled(5)
    tail = buf.rows(3, 5)
    assert tail.num_steps == 2 and tail.obs[:, 0, 0].tolist() == [3.0, 4.0]
    tail.rewards[0, 0] = 99.0  # a view: writes reach the buffer
    assert buf.rewards[3, 0] == 99.0
    buf.move_to_front(3)  # steps 3, 4 become 0, 1; the rest is left for the next rollout to overwrite
    assert buf.obs[:2, 0, 0].tolist() == [3.0, 4.0] and buf.rewards[:2, 0].tolist() == [99.0, 4.0]
    assert buf.next_obs[:2, 1, 0].tolist() == [4.0, 5.0] and not buf.done[:2].any()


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
