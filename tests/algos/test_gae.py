"""GAE golden values computed by hand (gamma = 0.5, lambda = 0.5, so gamma * lambda = 0.25)."""

import pytest
import torch

from curiofly.algos.gae import combined_advantage, compute_advantages, gae

G, L = 0.5, 0.5
R_EXT = [1.0, 2.0, 3.0, 4.0]
V = [0.5, 1.0, 1.5, 2.0]


def _col(values):
    return torch.tensor(values).reshape(4, 1)


def _mask(step=None):
    m = torch.zeros(4, 1, dtype=torch.bool)
    if step is not None:
        m[step] = True
    return m


def test_crash_cuts_bootstrap_and_recursion():
    # terminated (crash) at t = 1; next_values[1] = V(final obs) = 9.0 must be ignored.
    # d3 = 4 + .5*2.5 - 2 = 3.25            A3 = 3.25
    # d2 = 3 + .5*2.0 - 1.5 = 2.5           A2 = 2.5 + .25*3.25 = 3.3125
    # d1 = 2 - 1 = 1.0 (terminal)           A1 = 1.0
    # d0 = 1 + .5*1.0 - .5 = 1.0            A0 = 1.0 + .25*1.0 = 1.25
    adv = gae(_col(R_EXT), _col(V), _col([1.0, 9.0, 2.0, 2.5]), _mask(1), _mask(), G, L)
    assert adv.flatten().tolist() == pytest.approx([1.25, 1.0, 3.3125, 3.25])


def test_truncation_bootstraps_from_final_obs_value():
    # truncated at t = 1: d1 = 2 + .5*9.0 - 1 = 5.5, A1 = 5.5 (recursion cut), A0 = 1.0 + .25*5.5 = 2.375
    adv = gae(_col(R_EXT), _col(V), _col([1.0, 9.0, 2.0, 2.5]), _mask(), _mask(1), G, L)
    assert adv.flatten().tolist() == pytest.approx([2.375, 5.5, 3.3125, 3.25])


def test_success_uses_r_minus_v_not_r_alone():
    # success (terminated) at t = 2 with r = 10: d2 = 10 - 1.5 = 8.5 (the authors' bug would give 10)
    # d1 = 2 + .5*1.5 - 1 = 1.75, A1 = 1.75 + .25*8.5 = 3.875; A0 = 1.0 + .25*3.875 = 1.96875
    rewards = _col([1.0, 2.0, 10.0, 4.0])
    adv = gae(rewards, _col(V), _col([1.0, 1.5, 7.0, 2.5]), _mask(2), _mask(), G, L)
    assert adv.flatten().tolist() == pytest.approx([1.96875, 3.875, 8.5, 3.25])


def test_authors_success_delta_is_r_alone_when_asked():
    # the same success at t = 2 with reward_only there: d2 = 10 (the authors' GAE), A2 = 10;
    # A1 = 1.75 + .25*10 = 4.25; A0 = 1.0 + .25*4.25 = 2.0625
    rewards = _col([1.0, 2.0, 10.0, 4.0])
    nv = _col([1.0, 1.5, 7.0, 2.5])
    adv = gae(rewards, _col(V), nv, _mask(2), _mask(), G, L, reward_only=_mask(2))
    assert adv.flatten().tolist() == pytest.approx([2.0625, 4.25, 10.0, 3.25])
    none = gae(rewards, _col(V), nv, _mask(2), _mask(), G, L, reward_only=torch.zeros(4, 1, dtype=torch.bool))
    assert torch.equal(none, gae(rewards, _col(V), nv, _mask(2), _mask(), G, L))


def test_authors_success_delta_in_both_heads_and_the_combined_advantage():
    # success at t = 2, r_ext = 10, r_int = [0, 0, 1, 0]; V_C = 1 everywhere. With reward_only at t = 2:
    # ext: d2 = 10 -> as above [2.0625, 4.25, 10, 3.25]
    # int: d3 = 0 + .5*1 - 1 = -.5; d2 = 1 (r alone); d1 = 0 + .5*1 - 1 = -.5 -> -.5 + .25 = -.25;
    #      d0 = -.5 -> -.5 + .25*(-.25) = -.5625
    # combined: d2 = 11, d1 = 2 + .5*2.5 - 2 = 1.25 -> 1.25 + 2.75 = 4; d0 = 1 + .5*2 - 1.5 = .5 -> 1.5
    r = torch.tensor([[[1.0, 0.0]], [[2.0, 0.0]], [[10.0, 1.0]], [[4.0, 0.0]]])
    v = torch.tensor([[[V[t], 1.0]] for t in range(4)])
    nv = torch.tensor([[[1.0, 1.0]], [[1.5, 1.0]], [[7.0, 1.0]], [[2.5, 1.0]]])
    out = compute_advantages(r, v, nv, _mask(2), _mask(), G, L, reward_only=_mask(2))
    assert out.per_head[:, 0, 0].tolist() == pytest.approx([2.0625, 4.25, 10.0, 3.25])
    assert out.per_head[:, 0, 1].tolist() == pytest.approx([-0.5625, -0.25, 1.0, -0.5])
    assert out.policy[:, 0].tolist() == pytest.approx([1.5, 4.0, 11.0, 3.25 - 0.5])


def test_curiosity_head_and_combined_advantage():
    # curiosity head with the crash at t = 1: r_int = [2, 0, 0, 4], V_C = 1 everywhere,
    # next V_C = [1, 3 (final obs, ignored), 1, 2]
    # d3 = 4 + 1 - 1 = 4 -> 4; d2 = .5 - 1 = -.5 -> -.5 + 1 = .5; d1 = -1 -> -1; d0 = 2 + .5 - 1 = 1.5 -> 1.25
    # combined: d3 = 8 + .5*4.5 - 3 = 7.25; d2 = 3 + 1.5 - 2.5 = 2 -> 2 + .25*7.25 = 3.8125;
    #           d1 = 2 - 2 = 0 -> 0; d0 = 3 + .5*2 - 1.5 = 2.5 -> 2.5
    r = torch.tensor([[R_EXT[t], [2.0, 0.0, 0.0, 4.0][t]] for t in range(4)]).reshape(4, 1, 2)
    v = torch.tensor([[V[t], 1.0] for t in range(4)]).reshape(4, 1, 2)
    nv = torch.tensor([[1.0, 1.0], [9.0, 3.0], [2.0, 1.0], [2.5, 2.0]]).reshape(4, 1, 2)
    out = compute_advantages(r, v, nv, _mask(1), _mask(), G, L)
    torch.testing.assert_close(
        out.per_head[..., 0], gae(r[..., 0], v[..., 0], nv[..., 0], _mask(1), _mask(), G, L)
    )
    assert out.per_head[:, 0, 1].tolist() == pytest.approx([1.25, -1.0, 0.5, 4.0])
    assert out.policy[:, 0].tolist() == pytest.approx([2.5, 0.0, 3.8125, 7.25])
    assert out.returns[:, 0, 1].tolist() == pytest.approx([2.25, 0.0, 1.5, 5.0])
    direct = combined_advantage(r[..., 0], r[..., 1], v, nv, _mask(1), _mask(), G, L)
    assert direct[:, 0].tolist() == pytest.approx([2.5, 0.0, 3.8125, 7.25])


@pytest.mark.parametrize("authors", [False, True])
def test_sum_of_the_heads_equals_the_combined_form(authors: bool) -> None:
    """The policy advantage is one GAE per head plus a sum; by linearity it is the combined TD error's
    GAE (`combined_advantage`), here on random rollouts with crashes, successes and truncations."""
    gen = torch.Generator().manual_seed(0)
    t, n = 64, 8
    r = torch.randn(t, n, 2, generator=gen, dtype=torch.float64)
    v, nv = (torch.randn(t, n, 2, generator=gen, dtype=torch.float64) for _ in range(2))
    term = torch.rand(t, n, generator=gen) < 0.05
    trunc = (torch.rand(t, n, generator=gen) < 0.05) & ~term
    only = term & (torch.rand(t, n, generator=gen) < 0.5) if authors else None
    out = compute_advantages(r, v, nv, term, trunc, 0.99, 0.95, reward_only=only)
    combined = combined_advantage(r[..., 0], r[..., 1], v, nv, term, trunc, 0.99, 0.95, reward_only=only)
    torch.testing.assert_close(out.policy, combined, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(out.policy, out.per_head.sum(-1), rtol=0, atol=0)


def test_one_head_policy_advantage_is_extrinsic_gae():
    out = compute_advantages(
        _col(R_EXT)[..., None],
        _col(V)[..., None],
        _col([1.0, 9.0, 2.0, 2.5])[..., None],
        _mask(1),
        _mask(),
        G,
        L,
    )
    torch.testing.assert_close(out.policy, out.per_head[..., 0])
    assert out.returns[:, 0, 0].tolist() == pytest.approx([1.75, 2.0, 4.8125, 5.25])  # A + V


def test_copies_are_independent():
    # two copies side by side give the same numbers as each alone
    r = torch.cat((_col(R_EXT), _col([1.0, 2.0, 10.0, 4.0])), 1)
    v = torch.cat((_col(V), _col(V)), 1)
    nv = torch.cat((_col([1.0, 9.0, 2.0, 2.5]), _col([1.0, 1.5, 7.0, 2.5])), 1)
    term = torch.cat((_mask(1), _mask(2)), 1)
    adv = gae(r, v, nv, term, torch.zeros(4, 2, dtype=torch.bool), G, L)
    for c in range(2):
        alone = gae(r[:, c : c + 1], v[:, c : c + 1], nv[:, c : c + 1], term[:, c : c + 1], _mask(), G, L)
        torch.testing.assert_close(adv[:, c : c + 1], alone)


def test_shape_errors_name_the_problem():
    with pytest.raises(ValueError, match="share a shape"):
        gae(_col(R_EXT), _col(V)[:3], _col(V), _mask(), _mask(), G, L)
    with pytest.raises(ValueError, match="H in"):
        compute_advantages(
            torch.zeros(4, 1, 3), torch.zeros(4, 1, 3), torch.zeros(4, 1, 3), _mask(), _mask(), G, L
        )
