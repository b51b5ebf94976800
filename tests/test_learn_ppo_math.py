"""The macro trainer's math (learn/ppo_math.py) against its definitions: GAE with a death that
ends one agent's episode only, masked categorical log-probabilities and entropy, PPO losses."""

import math

import numpy as np
import pytest
import torch

from learn.ppo_math import ValueNorm, categorical, gae, huber, policy_loss, value_loss


def gae_reference(r, v, last, done, alive, alive_next, gamma, lam):
    """A_t = sum_k (gamma lam)^k delta_{t+k}, cut where the episode or the agent ends."""
    T = len(r)
    adv = np.zeros(T)
    for t in range(T):
        if not alive[t]:
            continue
        acc, disc = 0.0, 1.0
        for k in range(t, T):
            nxt = last if k == T - 1 else v[k + 1]
            cont = (1 - done[k]) * alive_next[k]
            acc += disc * (r[k] + gamma * nxt * cont - v[k])
            if not cont:
                break
            disc *= gamma * lam
        adv[t] = acc
    return adv


def test_gae_matches_the_definition_with_episode_ends_and_deaths():
    rng = np.random.default_rng(0)
    T, B = 23, 5
    r, v = rng.normal(size=(T, B)), rng.normal(size=(T, B))
    last = rng.normal(size=B)
    done = (rng.random((T, B)) < 0.1).astype(float)
    alive = np.ones((T + 1, B))
    for b in range(B):                        # each agent dies at a random step (or never)
        k = int(rng.integers(3, T + 3))
        alive[k:, b] = 0.0
    adv, ret = gae(r, v, last, done, alive[:T], alive[1:], 0.97, 0.9)
    for b in range(B):
        ref = gae_reference(r[:, b], v[:, b], last[b], done[:, b], alive[:T, b], alive[1:, b],
                            0.97, 0.9)
        assert np.allclose(adv[:, b], ref, atol=1e-12)
    assert np.allclose(ret, adv + v)
    # the dying step bootstraps nothing: its advantage is r - V
    b = int(np.argmin(alive.sum(0)))
    k = int(alive[:, b].sum()) - 1
    if 0 <= k < T and not done[k, b]:
        assert adv[k, b] == pytest.approx(r[k, b] - v[k, b])


def test_masked_categorical_never_picks_invalid_and_entropy_counts_valid_only():
    logits = torch.tensor([[2.0, 100.0, 0.0], [0.0, 0.0, 0.0]])
    mask = torch.tensor([[True, False, True], [True, True, True]])
    lg, ent = categorical(logits, mask)
    p = lg.exp()
    assert float(p[0, 1]) == 0.0 and math.isclose(float(p[0].sum()), 1.0, rel_tol=1e-6)
    q = torch.softmax(torch.tensor([2.0, 0.0]), 0)
    assert float(ent[0]) == pytest.approx(float(-(q * q.log()).sum()), rel=1e-5)
    assert float(ent[1]) == pytest.approx(math.log(3), rel=1e-6)


def test_policy_and_value_losses_clip_and_weight():
    lo = torch.zeros(4)
    ln = torch.log(torch.tensor([1.5, 0.5, 1.0, 3.0]))
    adv = torch.tensor([1.0, -1.0, 2.0, 100.0])
    w = torch.tensor([1.0, 1.0, 1.0, 0.0])           # the last agent is dead: ignored
    loss, clipfrac, kl = policy_loss(ln, lo, adv, w, 0.2)
    assert float(loss) == pytest.approx(-(1.2 - 0.8 + 2.0) / 3)
    assert float(clipfrac) == pytest.approx(2 / 3)
    assert float(kl) >= 0
    vl = value_loss(torch.tensor([1.0, 0.0]), torch.tensor([0.0, 0.0]),
                    torch.tensor([1.0, 0.0]), torch.tensor([1.0, 1.0]), 0.2, 10.0)
    # the clipped estimate 0.2 is off by 0.8: max(0, 0.5 * 0.64) / 2
    assert float(vl) == pytest.approx(0.5 * 0.64 / 2)


def test_gae_lambda_one_is_the_discounted_return_minus_the_value():
    r = np.array([[1.0], [2.0], [3.0]])
    v = np.array([[0.5], [0.1], [0.2]])
    ones = np.ones((3, 1))
    adv, ret = gae(r, v, np.array([10.0]), np.zeros((3, 1)), ones, ones, 0.5, 1.0)
    assert ret[0, 0] == pytest.approx(1 + 0.5 * 2 + 0.25 * 3 + 0.125 * 10)
    assert adv[2, 0] == pytest.approx(3 + 0.5 * 10 - 0.2)


def test_value_loss_takes_the_larger_error_and_huber_goes_linear():
    vl = value_loss(torch.tensor([1.0, 0.1]), torch.tensor([0.0, 0.0]),
                    torch.tensor([1.0, 1.0]), torch.ones(2), 0.2, 10.0)
    # first: unclipped error 0, clipped (0.2) error 0.8; second: 0.9 either way
    assert float(vl) == pytest.approx((0.5 * 0.8 ** 2 + 0.5 * 0.9 ** 2) / 2)
    assert float(huber(torch.tensor(20.0), 10.0)) == pytest.approx(10 * (20 - 5))
    assert float(huber(torch.tensor(-3.0), 10.0)) == pytest.approx(0.5 * 9)


def test_value_norm_tracks_mean_and_std():
    vn = ValueNorm(beta=0.9)
    rng = np.random.default_rng(1)
    for _ in range(300):
        vn.update(rng.normal(5.0, 2.0, 256))
    m, s = vn.stats()
    assert abs(m - 5.0) < 0.2 and abs(s - 2.0) < 0.2
    x = np.array([1.0, 9.0])
    assert np.allclose(vn.denormalize(vn.normalize(x)), x)
    assert math.isfinite(ValueNorm().stats()[1])       # before any update


def test_imitation_target_smoothed_over_the_valid_actions_only():
    from learn.ppo_math import categorical, imitation_logp
    logits = torch.tensor([[2.0, 0.5, -1.0, 7.0]])
    mask = torch.tensor([[True, True, True, False]])         # the last action is invalid
    lg, _ = categorical(logits, mask)
    label = torch.tensor([0])
    assert torch.allclose(imitation_logp(lg, mask, label), lg[0, 0])
    got = imitation_logp(lg, mask, label, 0.3)
    want = 0.7 * lg[0, 0] + 0.3 * lg[0, :3].mean()
    assert torch.isfinite(got).all() and torch.allclose(got, want)
    # the smoothed target's optimum is a finite margin, not probability 1 for the label
    z = torch.zeros(1, 4, requires_grad=True)
    opt = torch.optim.SGD([z], lr=1.0)
    for _ in range(500):
        opt.zero_grad()
        (-imitation_logp(categorical(z, mask)[0], mask, label, 0.3).mean()).backward()
        opt.step()
    p = categorical(z, mask)[0].exp()[0]
    assert abs(float(p[0]) - 0.8) < 0.01 and abs(float(p[1]) - 0.1) < 0.01
