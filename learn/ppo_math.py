"""The trainer's math as pure functions: GAE with per-agent death, the masked categorical
policy's log-probabilities and entropy, the PPO losses, value normalization.

Why separate: each is checked on its own against its definition (tests/test_learn_ppo_math.py),
without an environment, and the trainer (``learn/mappo.py``) reads top to bottom around them.
What differs from a textbook PPO, after Yu et al. 2022 (MAPPO) and Huang & Ontanon 2020
(invalid-action masking):

- an agent that dies mid-episode is a terminal *for that agent*: its last step does not
  bootstrap from the value of a state it is no longer in, and its later steps are masked out;
- invalid actions (a candidate slot with no task behind it) get logits of -1e8, so they are
  never sampled and carry no gradient; the entropy bonus counts valid actions only;
- returns are learned normalized (running mean / std of the targets).
"""

from __future__ import annotations

import math

import numpy as np
import torch

MASKED = -1e8


def gae(rewards, values, last_values, done, alive, alive_next, gamma: float, lam: float):
    """Generalized advantage estimation over (T, B) arrays (B = envs x agents).

    ``done[t]``: the episode ended after step t (no bootstrap across it); ``alive[t]``: the
    agent acted at step t; ``alive_next[t]``: it is still alive at step t+1 (False at its
    death: a terminal for that agent alone). ``values[t]`` = V(s_t), ``last_values`` =
    V(s_T). Steps where the agent was dead get advantage 0. Returns (advantages, returns)."""
    rewards = np.asarray(rewards, dtype=np.float64)
    T = rewards.shape[0]
    adv = np.zeros_like(rewards)
    last = np.zeros(rewards.shape[1:], dtype=np.float64)
    for t in range(T - 1, -1, -1):
        nxt = last_values if t == T - 1 else values[t + 1]
        cont = (1.0 - done[t]) * alive_next[t]           # the same agent goes on
        delta = rewards[t] + gamma * nxt * cont - values[t]
        last = (delta + gamma * lam * cont * last) * alive[t]
        adv[t] = last
    return adv, adv + np.asarray(values, dtype=np.float64)


def masked_logits(logits: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    return torch.where(mask, logits, torch.full_like(logits, MASKED))


def categorical(logits: torch.Tensor, mask: torch.Tensor):
    """(log-softmax over valid actions, entropy over valid actions) of masked logits."""
    lg = torch.log_softmax(masked_logits(logits, mask), dim=-1)
    p = lg.exp()
    ent = -(torch.where(mask, p * lg, torch.zeros_like(lg))).sum(-1)
    return lg, ent


def imitation_logp(lg: torch.Tensor, mask: torch.Tensor, label: torch.Tensor,
                   smoothing: float = 0.0) -> torch.Tensor:
    """Per sample, the log-likelihood of the teacher's choice ``label``, with ``smoothing``
    of the target spread evenly over the valid actions (0: the one-hot choice). A one-hot
    target pushes the choice's probability towards 1 without end, leaving PPO a policy with
    nothing left to explore; a smoothed one keeps the teacher's ranking at a finite margin."""
    own = lg.gather(1, label[:, None]).squeeze(1)
    if smoothing <= 0.0:
        return own
    valid = mask.float()
    spread = torch.where(mask, lg, torch.zeros_like(lg)).sum(-1) / valid.sum(-1).clamp(min=1.0)
    return (1.0 - smoothing) * own + smoothing * spread


def policy_loss(logp_new, logp_old, adv, weight, clip: float):
    """PPO clipped surrogate (to minimize), weighted mean over live samples; with the clip
    fraction and the approximate KL for logging."""
    ratio = torch.exp(logp_new - logp_old)
    s1 = ratio * adv
    s2 = torch.clamp(ratio, 1.0 - clip, 1.0 + clip) * adv
    n = weight.sum().clamp(min=1.0)
    loss = -(torch.min(s1, s2) * weight).sum() / n
    with torch.no_grad():
        clipfrac = (((ratio - 1.0).abs() > clip).float() * weight).sum() / n
        approx_kl = (((ratio - 1.0) - (logp_new - logp_old)) * weight).sum() / n
    return loss, clipfrac, approx_kl


def huber(x, delta: float):
    a = x.abs()
    return torch.where(a <= delta, 0.5 * x * x, delta * (a - 0.5 * delta))


def value_loss(v_new, v_old, ret, weight, clip: float, delta: float):
    """Clipped value loss (the max of the clipped and unclipped Huber errors), weighted mean;
    all in normalized value units."""
    v_clip = v_old + torch.clamp(v_new - v_old, -clip, clip)
    err = torch.max(huber(ret - v_new, delta), huber(ret - v_clip, delta))
    return (err * weight).sum() / weight.sum().clamp(min=1.0)


class ValueNorm:
    """Running mean / variance of the value targets (debiased exponential averages, as the
    MAPPO reference's ``ValueNorm``)."""

    def __init__(self, beta: float = 0.99999, eps: float = 1e-5):
        self.beta, self.eps = beta, eps
        self.mean = 0.0
        self.mean_sq = 0.0
        self.debias = 0.0

    def update(self, x) -> None:
        x = np.asarray(x, dtype=np.float64)
        if not x.size:
            return
        b = self.beta
        self.mean = b * self.mean + (1 - b) * float(x.mean())
        self.mean_sq = b * self.mean_sq + (1 - b) * float((x * x).mean())
        self.debias = b * self.debias + (1 - b)

    def stats(self) -> tuple[float, float]:
        d = max(self.debias, self.eps)
        m = self.mean / d
        return m, math.sqrt(max(self.mean_sq / d - m * m, 1e-2))

    def normalize(self, x):
        m, s = self.stats()
        return (x - m) / s

    def denormalize(self, x):
        m, s = self.stats()
        return x * s + m

    def state_dict(self) -> dict:
        return {"mean": self.mean, "mean_sq": self.mean_sq, "debias": self.debias}

    def load_state_dict(self, d: dict) -> None:
        self.mean, self.mean_sq, self.debias = d["mean"], d["mean_sq"], d["debias"]


class RunningMeanStd:
    """Mean and variance over every sample seen (parallel-merge formula): the actor's
    observation normalizer, exported with its weights."""

    def __init__(self, shape, eps: float = 1e-4):
        self.mean = np.zeros(shape)
        self.var = np.ones(shape)
        self.count = eps

    def update(self, x) -> None:
        x = np.asarray(x, dtype=np.float64).reshape(-1, *self.mean.shape)
        if not len(x):
            return
        bm, bv, bn = x.mean(0), x.var(0), len(x)
        d = bm - self.mean
        tot = self.count + bn
        self.mean = self.mean + d * bn / tot
        self.var = (self.var * self.count + bv * bn + d * d * self.count * bn / tot) / tot
        self.count = tot

    def std(self, floor: float = 1e-2) -> np.ndarray:
        return np.maximum(np.sqrt(self.var), floor)
