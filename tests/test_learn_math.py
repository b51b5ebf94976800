"""The trainer's math as pure functions (learn/mappo.py): GAE, PPO losses, value norm."""

import math

import numpy as np
import pytest

from tests.conftest import need

torch = need("torch")

from learn.mappo import ValueNorm, gae, huber, policy_loss, value_loss  # noqa: E402


def gae_reference(r, v, d, last, gamma, lam):
    """Straight from the definition: A_t = sum_k (gamma lam)^k delta_{t+k}, cut at dones."""
    T = len(r)
    adv = np.zeros(T)
    for t in range(T):
        acc, disc = 0.0, 1.0
        for k in range(t, T):
            nxt = last if k == T - 1 else v[k + 1]
            delta = r[k] + gamma * nxt * (1 - d[k]) - v[k]
            acc += disc * delta
            if d[k]:
                break
            disc *= gamma * lam
        adv[t] = acc
    return adv


def test_gae_matches_definition_with_dones():
    rng = np.random.default_rng(0)
    T, B = 17, 3
    r = rng.normal(size=(T, B))
    v = rng.normal(size=(T, B))
    d = (rng.random((T, B)) < 0.2).astype(float)
    last = rng.normal(size=B)
    adv, ret = gae(r, v, d, last, 0.97, 0.9)
    for b in range(B):
        ref = gae_reference(r[:, b], v[:, b], d[:, b], last[b], 0.97, 0.9)
        assert np.allclose(adv[:, b], ref, atol=1e-12)
    assert np.allclose(ret, adv + v)


def test_gae_lambda_one_is_discounted_return_minus_value():
    r = np.array([[1.0], [2.0], [3.0]])
    v = np.array([[0.5], [0.1], [0.2]])
    adv, ret = gae(r, v, np.zeros((3, 1)), np.array([10.0]), 0.5, 1.0)
    assert ret[0, 0] == pytest.approx(1 + 0.5 * 2 + 0.25 * 3 + 0.125 * 10)
    assert adv[2, 0] == pytest.approx(3 + 0.5 * 10 - 0.2)


def test_policy_loss_clips_and_masks():
    lo = torch.zeros(4)
    ln = torch.log(torch.tensor([1.5, 0.5, 1.0, 3.0]))
    adv = torch.tensor([1.0, -1.0, 2.0, 100.0])
    mask = torch.tensor([1.0, 1.0, 1.0, 0.0])          # the last agent is dead: ignored
    loss, clipfrac, kl = policy_loss(ln, lo, adv, mask, 0.2)
    # min(r A, clip(r) A): 1.2 * 1, 0.8 * -1 -> min(-0.5, -0.8) = -0.8, 1 * 2
    assert float(loss) == pytest.approx(-(1.2 - 0.8 + 2.0) / 3)
    assert float(clipfrac) == pytest.approx(2 / 3)
    assert float(kl) >= 0


def test_value_loss_is_max_of_clipped_and_unclipped():
    v_old = torch.tensor([0.0, 0.0])
    v_new = torch.tensor([1.0, 0.1])
    ret = torch.tensor([1.0, 1.0])
    mask = torch.ones(2)
    vl = value_loss(v_new, v_old, ret, mask, 0.2, 10.0)
    # first: unclipped error 0, clipped (0.2) error 0.8 -> 0.32; second: 0.9 -> 0.405 both
    assert float(vl) == pytest.approx((0.5 * 0.8 ** 2 + 0.5 * 0.9 ** 2) / 2)
    assert float(huber(torch.tensor(20.0), 10.0)) == pytest.approx(10 * (20 - 5))


def test_value_norm_tracks_mean_and_std():
    vn = ValueNorm(beta=0.99)
    rng = np.random.default_rng(1)
    for _ in range(2000):
        vn.update(rng.normal(5.0, 2.0, 256))
    m, s = vn.stats()
    assert m == pytest.approx(5.0, abs=0.1)
    assert s == pytest.approx(2.0, abs=0.1)
    x = np.array([1.0, 5.0, 9.0])
    assert np.allclose(vn.denormalize(vn.normalize(x)), x)
    assert math.isfinite(ValueNorm().stats()[1])       # before any update
