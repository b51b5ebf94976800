"""MAPPO with centralized training, decentralized execution, in one readable file.

Read top to bottom: ``Args`` (every knob, with its doc), the pure math (``gae``,
``policy_loss``, ``value_loss``, ``ValueNorm``: tested on their own in
tests/test_learn_math.py), the networks (a decentralized actor over the agent's own
observation and the radio neighbours it heard, pooled permutation-invariantly; a centralized
critic over the global state), rollout collection (``learn.workers``: processes beside the
learner, ``--workers p``), and ``train``.

CTDE: the actor sees only what an agent process sees (``agent.policy_obs``); the critic sees
the twin's truth (every agent and task) plus the agent's own features (MAPPO's
agent-specific global state), only during training. Parameter sharing: one actor for all
agents, the agent id is a feature. Agents that die mid-episode are masked out of every loss.
The five MAPPO suggestions (Yu et al. 2022) are the defaults: value normalization,
agent-specific global state, few epochs without many minibatches, clip 0.2, dead-agent masks.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

from agent.policy_obs import K_NBR, NBR_DIM, OBS_DIM, SELF_DIM

OBS_CLIP = 5.0     # normalized own features are clipped to +-OBS_CLIP (agent/policy.py too)


@dataclass
class Args:
    """Every setting of a training run (``python -m learn train --help`` lists them)."""
    scenario: str = "learn/scenarios/service.toml"
    """scenario TOML the twin reads (arena, obstacles, speed, radio range, task rules)"""
    n_agents: int = 12
    """agents per env"""
    horizon: float = 60.0
    """s, episode length in the twin"""
    n_envs: int = 64
    """twin envs sampled in parallel (split over the workers)"""
    n_steps: int = 64
    """decisions per env per rollout (batch = n_envs * n_steps * n_agents samples); one
    decision holds the command for learn.env.DECIDE_EVERY control ticks"""
    total_agent_steps: int = 40_000_000
    """stop after this many agent-steps (frames) were collected"""
    time_limit: float = 840.0
    """s of wall time after which training stops at the end of an iteration (0 = none)"""
    workers: int = 1
    """rollout worker processes beside the learner (0 = sample in the learner's process)"""
    lr: float = 2e-4
    """Adam learning rate (actor and critic)"""
    gamma: float = 0.97
    """discount per decision (DECIDE_EVERY = 4 control ticks = 0.2 s)"""
    gae_lambda: float = 0.95
    """GAE lambda"""
    clip: float = 0.2
    """PPO ratio clip, also the value clip"""
    epochs: int = 4
    """PPO epochs per rollout"""
    minibatches: int = 4
    """minibatches per epoch"""
    ent_coef: float = 0.0
    """entropy bonus weight"""
    vf_coef: float = 1.0
    """value loss weight"""
    huber_delta: float = 10.0
    """Huber delta of the value loss (on normalized returns)"""
    max_grad_norm: float = 10.0
    """gradient norm clip"""
    log_std_init: float = -1.2
    """initial log standard deviation of the Gaussian actions"""
    hidden: int = 64
    """actor hidden width"""
    critic_hidden: int = 128
    """critic hidden width"""
    bc_samples: int = 1_000_000
    """warm start: imitate the greedy rule of learn/teacher.py on this many samples
    (decisions of its rollouts) before MAPPO; 0 = start from scratch"""
    bc_epochs: int = 6
    """passes over the imitation data"""
    bc_noise: float = 0.3
    """std of the noise on the teacher's actions while collecting (visits off its path)"""
    critic_warmup: int = 3
    """first PPO iterations that train the critic only (the warm-started actor waits for a
    critic that knows its returns)"""
    dr: bool = True
    """sample each env's physics / sensor / radio from the training ranges (learn/dr.py)"""
    seed: int = 1
    """seed of the twin, the sampler and the network init"""
    out: str = "learn/policies/service.npz"
    """where the final actor is exported (npz + JSON header)"""
    run_dir: str = "runs/learn"
    """scalars.csv, curve.png and checkpoints go to run_dir/<run name>"""
    checkpoint_every: int = 20
    """iterations between checkpoints"""
    progress: bool = True
    """show a progress bar"""
    torch_threads: int = 2
    """torch intra-op threads of the learner"""


# ---------------------------------------------------------------------------- pure math
def gae(rewards: np.ndarray, values: np.ndarray, dones: np.ndarray, last_values: np.ndarray,
        gamma: float, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """Generalized advantage estimation over (T, B) arrays.

    ``dones[t]`` = the episode ended after step t (no bootstrap across it); ``values[t]`` =
    V(s_t); ``last_values`` = V(s_T) after the rollout. Returns (advantages, returns)."""
    T = rewards.shape[0]
    adv = np.zeros_like(rewards, dtype=np.float64)
    last = np.zeros(rewards.shape[1:], dtype=np.float64)
    for t in range(T - 1, -1, -1):
        nxt = last_values if t == T - 1 else values[t + 1]
        nonterm = 1.0 - dones[t]
        delta = rewards[t] + gamma * nxt * nonterm - values[t]
        last = delta + gamma * lam * nonterm * last
        adv[t] = last
    return adv, adv + values


def policy_loss(logp_new, logp_old, adv, mask, clip: float):
    """PPO clipped surrogate (to minimize), masked mean; with the clip fraction and the
    approximate KL (both masked) for logging."""
    ratio = torch.exp(logp_new - logp_old)
    s1 = ratio * adv
    s2 = torch.clamp(ratio, 1.0 - clip, 1.0 + clip) * adv
    n = mask.sum().clamp(min=1.0)
    loss = -(torch.min(s1, s2) * mask).sum() / n
    with torch.no_grad():
        clipfrac = (((ratio - 1.0).abs() > clip).float() * mask).sum() / n
        approx_kl = (((ratio - 1.0) - (logp_new - logp_old)) * mask).sum() / n
    return loss, clipfrac, approx_kl


def huber(x, delta: float):
    a = x.abs()
    return torch.where(a <= delta, 0.5 * x * x, delta * (a - 0.5 * delta))


def value_loss(v_new, v_old, ret, mask, clip: float, delta: float):
    """Clipped value loss (MAPPO: max of the clipped and unclipped Huber errors), masked
    mean. All in normalized value units."""
    v_clip = v_old + torch.clamp(v_new - v_old, -clip, clip)
    err = torch.max(huber(ret - v_new, delta), huber(ret - v_clip, delta))
    return (err * mask).sum() / mask.sum().clamp(min=1.0)


class ValueNorm:
    """Running mean / variance of the value targets (debiased exponential averages, as in
    the MAPPO reference ``ValueNorm``): the critic learns normalized returns."""

    def __init__(self, beta: float = 0.99999, eps: float = 1e-5):
        self.beta, self.eps = beta, eps
        self.mean = 0.0
        self.mean_sq = 0.0
        self.debias = 0.0

    def update(self, x: np.ndarray) -> None:
        x = np.asarray(x, dtype=np.float64)
        b = self.beta
        self.mean = b * self.mean + (1 - b) * float(x.mean())
        self.mean_sq = b * self.mean_sq + (1 - b) * float((x * x).mean())
        self.debias = b * self.debias + (1 - b)

    def stats(self) -> tuple[float, float]:
        d = max(self.debias, self.eps)
        m = self.mean / d
        var = max(self.mean_sq / d - m * m, 1e-2)
        return m, math.sqrt(var)

    def normalize(self, x):
        m, s = self.stats()
        return (x - m) / s

    def denormalize(self, x):
        m, s = self.stats()
        return x * s + m

    def state_dict(self) -> dict:
        return {"mean": self.mean, "mean_sq": self.mean_sq, "debias": self.debias}


# ---------------------------------------------------------------------------- networks
def _init(layer: nn.Linear, gain: float = math.sqrt(2)) -> nn.Linear:
    nn.init.orthogonal_(layer.weight, gain)
    nn.init.zeros_(layer.bias)
    return layer


class ActorNet(nn.Module):
    """Decentralized actor: own features -> self0; each neighbour slot -> nbr0 -> nbr1 (one
    shared encoder), mean-pooled over the slot mask (count and age are own features);
    [self, pooled] -> head0 -> head1 -> mu. A state-independent log std. The layer names
    are the export's (``agent.policy.Actor``)."""

    def __init__(self, hidden: int = 64, log_std_init: float = -0.5):
        super().__init__()
        h = hidden
        self.self0 = _init(nn.Linear(SELF_DIM, h))
        self.nbr0 = _init(nn.Linear(NBR_DIM, h // 2))
        self.nbr1 = _init(nn.Linear(h // 2, h // 2))
        self.head0 = _init(nn.Linear(h + h // 2, h))
        self.head1 = _init(nn.Linear(h, h))
        self.mu = _init(nn.Linear(h, 2), 0.01)
        self.log_std = nn.Parameter(torch.full((2,), float(log_std_init)))
        # running normalization of the own features (updated by the learner between
        # rollouts, exported with the weights)
        self.register_buffer("obs_mean", torch.zeros(SELF_DIM))
        self.register_buffer("obs_std", torch.ones(SELF_DIM))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        own = torch.clamp((obs[..., :SELF_DIM] - self.obs_mean) / self.obs_std, -OBS_CLIP, OBS_CLIP)
        nbr = obs[..., SELF_DIM:SELF_DIM + K_NBR * NBR_DIM].reshape(*obs.shape[:-1], K_NBR, NBR_DIM)
        mask = obs[..., SELF_DIM + K_NBR * NBR_DIM:]
        hs = torch.tanh(self.self0(own))
        g = torch.tanh(self.nbr1(torch.tanh(self.nbr0(nbr))))
        pooled = (g * mask[..., None]).sum(-2) / mask.sum(-1, keepdim=True).clamp(min=1.0)
        z = torch.tanh(self.head0(torch.cat([hs, pooled], dim=-1)))
        z = torch.tanh(self.head1(z))
        return self.mu(z)

    def dist(self, obs):
        return torch.distributions.Normal(self.forward(obs), self.log_std.exp())

    def arrays(self) -> dict:
        """The weights as numpy arrays in the export's layout (x @ w + b)."""
        out = {}
        for name in ("self0", "nbr0", "nbr1", "head0", "head1", "mu"):
            layer = getattr(self, name)
            out[f"{name}.w"] = layer.weight.detach().cpu().numpy().T.copy()
            out[f"{name}.b"] = layer.bias.detach().cpu().numpy().copy()
        out["log_std"] = self.log_std.detach().cpu().numpy().copy()
        out["obs_mean"] = self.obs_mean.cpu().numpy().copy()
        out["obs_std"] = self.obs_std.cpu().numpy().copy()
        return out


class RunningMeanStd:
    """Mean and variance over every sample seen (parallel-merge formula); the actor's
    observation normalizer."""

    def __init__(self, shape, eps: float = 1e-4):
        self.mean = np.zeros(shape)
        self.var = np.ones(shape)
        self.count = eps

    def update(self, x: np.ndarray) -> None:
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


class CriticNet(nn.Module):
    """Centralized critic on the agent-specific global state (LayerNorm on the input)."""

    def __init__(self, state_dim: int, hidden: int = 128):
        super().__init__()
        self.net = nn.Sequential(nn.LayerNorm(state_dim), _init(nn.Linear(state_dim, hidden)),
                                 nn.Tanh(), _init(nn.Linear(hidden, hidden)), nn.Tanh(),
                                 _init(nn.Linear(hidden, 1), 1.0))

    def forward(self, s):
        return self.net(s).squeeze(-1)


# ------------------------------------------------------------------------------ training
def run_name(args: Args) -> str:
    return f"service_s{args.seed}_{'dr' if args.dr else 'nodr'}_{time.strftime('%Y%m%d-%H%M%S')}"


def train(args: Args) -> dict:
    """Train, checkpoint, export; returns the run's summary (also written as summary.json)."""
    from learn.env import DECIDE_EVERY
    from learn.export import export_actor
    from learn.workers import Samplers
    torch.manual_seed(args.seed)
    torch.set_num_threads(max(1, args.torch_threads))
    rdir = Path(args.run_dir) / run_name(args)
    rdir.mkdir(parents=True, exist_ok=True)
    (rdir / "args.json").write_text(json.dumps(dataclasses.asdict(args), indent=1))
    samplers = Samplers(args)
    actor = ActorNet(args.hidden, args.log_std_init)
    critic = CriticNet(samplers.state_dim, args.critic_hidden)
    opt = torch.optim.Adam(list(actor.parameters()) + list(critic.parameters()), lr=args.lr,
                           eps=1e-5)
    vnorm = ValueNorm()
    onorm = RunningMeanStd((SELF_DIM,))
    per_iter = args.n_envs * args.n_steps * args.n_agents          # decisions (samples)
    iters = max(1, args.total_agent_steps // per_iter)
    bar = None
    if args.progress:
        from tqdm import tqdm
        bar = tqdm(total=iters * per_iter, unit="frame", unit_scale=True, dynamic_ncols=True)
    rows = []
    t_start = time.time()
    frames = 0
    recent: list[dict] = []
    try:
        if args.bc_samples > 0:
            bc = imitate(actor, critic, onorm, vnorm, samplers, args)
            frames += bc["frames"]
            (rdir / "bc.json").write_text(json.dumps(bc, indent=1))
        for it in range(1, iters + 1):
            t0 = time.time()
            ro = samplers.collect(actor.arrays())          # numpy, (T, E, N, ...)
            t_collect = time.time() - t0
            recent = (recent + ro["episodes"])[-200:]
            stats = update(actor, critic, opt, vnorm, ro, args,
                           actor_on=it > (args.critic_warmup if args.bc_samples > 0 else 0))
            # the normalizer moves after the update, so the update saw the rollout's stats
            onorm.update(ro["obs"][..., :SELF_DIM][ro["alive"]])
            actor.obs_mean.copy_(torch.as_tensor(onorm.mean, dtype=torch.float32))
            actor.obs_std.copy_(torch.as_tensor(onorm.std(), dtype=torch.float32))
            frames += per_iter
            dt = time.time() - t0
            row = {"iter": it, "frames": frames, "wall_s": round(time.time() - t_start, 2),
                   "fps": round(per_iter / dt, 1), "fps_collect": round(per_iter / t_collect, 1),
                   "reward_per_step": float(ro["rewards"].mean()),
                   "completion": float(np.mean([e["completion"] for e in recent])) if recent else float("nan"),
                   "hits": float(np.mean([e["hits_aa"] + e["hits_ao"] for e in recent])) if recent else float("nan"),
                   "episodes": len(ro["episodes"]), **stats}
            rows.append(row)
            if bar is not None:
                bar.update(per_iter)
                bar.set_postfix(fps=f"{row['fps']:.0f}", ret=f"{row['reward_per_step']:.3f}",
                                compl=f"{row['completion']:.2f}", pl=f"{stats['loss/policy']:.3f}",
                                vl=f"{stats['loss/value']:.3f}")
            write_scalars(rows, rdir, png=it % args.checkpoint_every == 0)
            if it % args.checkpoint_every == 0 or it == iters:
                torch.save({"actor": actor.state_dict(), "critic": critic.state_dict(),
                            "vnorm": vnorm.state_dict(), "args": dataclasses.asdict(args),
                            "iter": it}, rdir / "checkpoint.pt")
            if args.time_limit and time.time() - t_start > args.time_limit:
                break
    finally:
        samplers.close()
        if bar is not None:
            bar.close()
    torch.save({"actor": actor.state_dict(), "critic": critic.state_dict(),
                "vnorm": vnorm.state_dict(), "args": dataclasses.asdict(args)},
               rdir / "checkpoint.pt")
    write_scalars(rows, rdir)
    header = {"scenario": args.scenario, "n_agents": args.n_agents, "dr": args.dr,
              "seed": args.seed, "frames": frames, "train_wall_s": round(time.time() - t_start, 1),
              "speed": samplers.spec.speed, "radio_range": samplers.spec.radio.range,
              "decide_every": DECIDE_EVERY,
              "command": reproduce_command(args)}
    if args.out:
        export_actor(actor, args.out, header)
    summary = {"run_dir": str(rdir), "frames": frames, "iters": len(rows),
               "wall_s": round(time.time() - t_start, 1), "out": args.out,
               "final": rows[-1] if rows else None}
    (rdir / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


def reproduce_command(args: Args) -> str:
    d = Args()
    flags = []
    for f in dataclasses.fields(Args):
        v = getattr(args, f.name)
        if v != getattr(d, f.name) and f.name not in ("progress",):
            if isinstance(v, bool):
                flags.append(f"--{f.name.replace('_', '-')}" if v else f"--no-{f.name.replace('_', '-')}")
            else:
                flags.append(f"--{f.name.replace('_', '-')} {v}")
    return "nice -n 19 python -m learn train " + " ".join(flags)


def imitate(actor: ActorNet, critic: CriticNet, onorm, vnorm: ValueNorm, samplers, args: Args) -> dict:
    """Warm start: fit the actor's mean to the teacher's actions (MSE) on its rollouts, and
    the critic to their discounted returns."""
    t0 = time.time()
    per = args.n_envs * args.n_steps * args.n_agents
    obs, act, alive, crit_in, ret_all = [], [], [], [], []
    n = 0
    while n < args.bc_samples:
        ro = samplers.collect(actor.arrays(), teacher=args.bc_noise)
        T, E, N = ro["rewards"].shape
        dones = np.broadcast_to(ro["dones"][..., None], (T, E, N)).reshape(T, E * N).astype(float)
        _, ret = gae(ro["rewards"].reshape(T, E * N), np.zeros((T, E * N)), dones,
                     np.zeros(E * N), args.gamma, 1.0)
        obs.append(ro["obs"].reshape(-1, OBS_DIM))
        act.append(ro["actions"].reshape(-1, 2))
        alive.append(ro["alive"].reshape(-1))
        crit_in.append(ro["critic"][:T].reshape(T * E * N, -1))
        ret_all.append(ret.reshape(-1))
        n += per
    obs, act = np.concatenate(obs), np.clip(np.concatenate(act), -1, 1)
    alive, crit_in, ret_all = np.concatenate(alive), np.concatenate(crit_in), np.concatenate(ret_all)
    obs, act, crit_in, ret_all = obs[alive], act[alive], crit_in[alive], ret_all[alive]
    onorm.update(obs[:, :SELF_DIM])
    actor.obs_mean.copy_(torch.as_tensor(onorm.mean, dtype=torch.float32))
    actor.obs_std.copy_(torch.as_tensor(onorm.std(), dtype=torch.float32))
    vnorm.update(ret_all)
    t_obs, t_act = torch.as_tensor(obs), torch.as_tensor(act, dtype=torch.float32)
    t_crit = torch.as_tensor(crit_in)
    t_ret = torch.as_tensor(vnorm.normalize(ret_all), dtype=torch.float32)
    opt = torch.optim.Adam(list(actor.parameters()) + list(critic.parameters()), lr=1e-3)
    mb = 4096
    losses = []
    for _ in range(args.bc_epochs):
        perm = torch.randperm(len(t_obs))
        for s in range(0, len(perm) - mb + 1, mb):
            idx = perm[s:s + mb]
            la = ((actor(t_obs[idx]) - t_act[idx]) ** 2).sum(-1).mean()
            lv = huber(critic(t_crit[idx]) - t_ret[idx], args.huber_delta).mean()
            opt.zero_grad()
            (la + lv).backward()
            opt.step()
            losses.append((float(la.detach()), float(lv.detach())))
    tail = np.mean(losses[-20:], axis=0) if losses else (float("nan"), float("nan"))
    return {"frames": int(n), "samples_used": int(len(t_obs)), "wall_s": round(time.time() - t0, 1),
            "loss/imitation": float(tail[0]), "loss/value": float(tail[1])}


def update(actor: ActorNet, critic: CriticNet, opt, vnorm: ValueNorm, ro: dict, args: Args,
           actor_on: bool = True) -> dict:
    """PPO epochs over one rollout: values, GAE on denormalized values, normalized targets."""
    T, E, N = ro["rewards"].shape
    obs = torch.as_tensor(ro["obs"]).reshape(T * E * N, OBS_DIM)
    crit = torch.as_tensor(ro["critic"])
    with torch.no_grad():
        v_all = critic(crit.reshape(-1, crit.shape[-1])).reshape((T + 1), E, N).numpy()
    v_den = vnorm.denormalize(v_all.astype(np.float64))
    rew = ro["rewards"].reshape(T, E * N)
    dones = np.broadcast_to(ro["dones"][..., None], (T, E, N)).reshape(T, E * N).astype(np.float64)
    adv, ret = gae(rew, v_den[:T].reshape(T, E * N), dones, v_den[T].reshape(E * N),
                   args.gamma, args.gae_lambda)
    mask = ro["alive"].reshape(T, E * N).astype(np.float64)
    vnorm.update(ret[mask > 0])
    ret_n = vnorm.normalize(ret)
    m_ = mask > 0
    adv = (adv - adv[m_].mean()) / (adv[m_].std() + 1e-8)
    tt = lambda a: torch.as_tensor(np.ascontiguousarray(a).reshape(-1), dtype=torch.float32)  # noqa: E731
    act = torch.as_tensor(ro["actions"]).reshape(-1, 2)
    logp_old = tt(ro["logp"])
    adv_t, ret_t, mask_t = tt(adv), tt(ret_n), tt(mask)
    vold_t = tt(v_all[:T])
    crit_t = crit[:T].reshape(T * E * N, -1)
    n = obs.shape[0]
    mb = max(1, n // args.minibatches)
    stats = {"loss/policy": 0.0, "loss/value": 0.0, "loss/entropy": 0.0, "clipfrac": 0.0,
             "approx_kl": 0.0}
    k = 0
    for _ in range(args.epochs):
        perm = torch.randperm(n)
        for s in range(0, n - mb + 1, mb):
            idx = perm[s:s + mb]
            d = actor.dist(obs[idx])
            logp = d.log_prob(act[idx]).sum(-1)
            pl, cf, kl = policy_loss(logp, logp_old[idx], adv_t[idx], mask_t[idx], args.clip)
            vl = value_loss(critic(crit_t[idx]), vold_t[idx], ret_t[idx], mask_t[idx],
                            args.clip, args.huber_delta)
            ent = d.entropy().sum(-1).mean()
            loss = (pl - args.ent_coef * ent if actor_on else 0.0) + args.vf_coef * vl
            opt.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(list(actor.parameters()) + list(critic.parameters()),
                                     args.max_grad_norm)
            opt.step()
            for key, val in (("loss/policy", pl), ("loss/value", vl), ("loss/entropy", ent),
                             ("clipfrac", cf), ("approx_kl", kl)):
                stats[key] += float(val.detach())
            k += 1
    stats = {key: v / max(1, k) for key, v in stats.items()}
    stats["std"] = float(actor.log_std.detach().exp().mean())
    return stats


def write_scalars(rows: list[dict], rdir: Path, png: bool = True) -> None:
    """scalars.csv (one row per iteration) and curve.png (completion and reward)."""
    if not rows:
        return
    with open(rdir / "scalars.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    if not png:
        return
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fr = [r["frames"] / 1e6 for r in rows]
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.6))
    ax[0].plot(fr, [r["completion"] for r in rows])
    ax[0].set_ylabel("task completion (last 200 episodes)")
    ax[1].plot(fr, [r["reward_per_step"] for r in rows])
    ax[1].set_ylabel("reward per agent-decision")
    ax[2].plot(fr, [r["hits"] for r in rows])
    ax[2].set_ylabel("contact events per episode")
    for a in ax:
        a.set_xlabel("agent-steps (M)")
        a.grid(alpha=0.3)
    fig.suptitle(f"MAPPO on the twin: {rdir.name}")
    fig.tight_layout()
    fig.savefig(rdir / "curve.png", dpi=110)
    plt.close(fig)


def main_train(args: Args) -> dict:
    os.environ.setdefault("OMP_NUM_THREADS", str(args.torch_threads))
    return train(args)
