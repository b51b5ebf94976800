"""MAPPO for the learned dispatcher (CTDE), in one readable file: DAgger from the scripted
rule, then PPO that must improve on it.

Read top to bottom: ``Args`` (every knob, with its doc), the networks (a decentralized actor
over the agent's own observation, ``agent/macro.py``, one logit per candidate target; a
centralized critic over the agent-specific global state), the DAgger rounds, the PPO update,
``train``. The pure math (GAE with per-agent death, masked categorical, losses, value norm)
is ``learn/ppo_math.py``; rollouts come from ``learn/workers.py`` (local processes or Ray
actors, the same sampler code).

CTDE: the actor sees only what an agent process sees (``agent.macro.decide_inputs``); the
critic sees the twin's truth (every agent, every open task) plus the agent's own
observation, only during training. Parameter sharing: one actor for all agents.

After Yu et al. 2022 and this project's audit of its first learned controller:
- per-agent terminal at death in GAE (``ppo_math.gae``), dead agents masked out of the losses;
- an entropy bonus over the valid actions only;
- actor and critic with separate Adam optimizers, each with its own gradient-norm clip;
- the critic's warm-up (after imitation, before the actor moves) fits bootstrapped targets
  (GAE(lambda) with its own values), not Monte-Carlo returns;
- imitation by DAgger: the teacher (``macro.teacher``) labels every state the mixed policy
  visits, the mixture moves from the teacher to the student over the rounds;
- a KL-to-teacher weight (cross-entropy to the teacher's choice) annealed to 0, so RL may
  leave the teacher once its own value estimates say so.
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

from agent.macro import N_ACTIONS, OBS_DIM
from learn.ppo_math import (RunningMeanStd, ValueNorm, categorical, gae, huber, imitation_logp,
                            policy_loss, value_loss)


@dataclass
class Args:
    """Every setting of a training run (``python -m learn train --help`` lists them)."""
    scenario: str = "learn/scenarios/dispatch.toml"
    """scenario TOML the twin reads (arena, obstacles, radio, task arrivals, scales)"""
    mix: str = ""
    """a second mission to train on beside --scenario, SCENARIO[:SHARE] (SHARE of the envs,
    default 0.25; e.g. learn/scenarios/service.toml:0.25); its envs see the first mission's
    observation scales, as the exported actor will"""
    n_agents: int = 12
    """agents per env"""
    n_envs: int = 32
    """twin envs sampled in parallel (split over the workers)"""
    n_steps: int = 50
    """decisions per env per rollout (one decision = agent.macro.DECIDE_S of flight)"""
    total_decisions: int = 20_000_000
    """stop after this many agent-decisions were collected"""
    time_limit: float = 900.0
    """s of wall time after which training stops at the end of an iteration (0 = none)"""
    backend: str = "local"
    """rollout workers: local processes, or Ray actors (needs pip install 'ray')"""
    ray_address: str = ""
    """Ray cluster to join ('' = start a local Ray)"""
    workers: int = 1
    """rollout workers beside the learner (0 = sample in the learner's process)"""
    lr_actor: float = 5e-4
    """actor Adam learning rate"""
    lr_critic: float = 5e-4
    """critic Adam learning rate"""
    gamma: float = 0.98
    """discount per decision"""
    gae_lambda: float = 0.95
    """GAE lambda"""
    clip: float = 0.2
    """PPO ratio clip, also the value clip"""
    epochs: int = 5
    """PPO epochs per rollout"""
    minibatches: int = 2
    """minibatches per epoch"""
    ent_coef: float = 0.01
    """entropy bonus weight (valid actions only)"""
    huber_delta: float = 10.0
    """Huber delta of the value loss (on normalized returns)"""
    max_grad_norm: float = 10.0
    """gradient norm clip, actor and critic each"""
    hidden: int = 128
    """actor hidden width (two tanh layers)"""
    critic_hidden: int = 256
    """critic hidden width"""
    dagger_rounds: int = 3
    """imitation rounds before PPO (0 = start from scratch)"""
    dagger_decisions: int = 100_000
    """agent-decisions collected per DAgger round"""
    dagger_epochs: int = 4
    """passes over the aggregated imitation data per round"""
    kl_teacher: float = 0.1
    """initial weight of the cross-entropy to the teacher's choice during PPO"""
    kl_anneal: int = 20
    """PPO iterations over which that weight falls linearly to kl_floor"""
    kl_floor: float = 0.05
    """the weight the teacher's cross-entropy keeps after the anneal (0: none)"""
    label_smoothing: float = 0.0
    """share of the imitation target (DAgger and the teacher term) spread over the valid
    actions (0: the teacher's one-hot choice)"""
    keep_best: bool = True
    """export the actor of the evaluation with the best validation J, not the last one"""
    critic_warmup: int = 5
    """PPO iterations after imitation that train the critic only"""
    dr: bool = True
    """sample each env's physics / sensor / radio from the training ranges (learn/dr.py)"""
    seed: int = 1
    """seed of the twin, the sampler and the network init"""
    out: str = "learn/policies/dispatch.npz"
    """where the final actor is exported (npz + JSON header)"""
    run_dir: str = "runs/learn"
    """scalars.csv, curve.png and checkpoints go to run_dir/<run name>"""
    checkpoint_every: int = 10
    """iterations between checkpoints"""
    eval_every: int = 10
    """iterations between evaluations of the deterministic actor in the twin (0 = none)"""
    eval_seeds: str = "1001-1008"
    """validation seeds of those evaluations (the teacher flies them once for reference)"""
    progress: bool = True
    """show a progress bar"""
    torch_threads: int = 1
    """torch intra-op threads of the learner"""


RANGES = {  # what each numeric setting may be (python -m learn train refuses the rest)
    "n_agents": (1, 256), "n_envs": (1, 4096), "n_steps": (1, 10000),
    "total_decisions": (1, 10**11), "time_limit": (0, 10**7), "workers": (0, 256),
    "lr_actor": (1e-7, 1.0), "lr_critic": (1e-7, 1.0), "gamma": (0.0, 1.0),
    "gae_lambda": (0.0, 1.0), "clip": (0.0, 1.0), "epochs": (1, 100), "minibatches": (1, 1024),
    "ent_coef": (0.0, 10.0), "huber_delta": (1e-6, 1e6), "max_grad_norm": (1e-6, 1e6),
    "hidden": (4, 4096), "critic_hidden": (4, 4096), "dagger_rounds": (0, 100),
    "dagger_decisions": (1, 10**9), "dagger_epochs": (1, 100), "kl_teacher": (0.0, 100.0), "kl_floor": (0.0, 100.0),
    "label_smoothing": (0.0, 0.99),
    "kl_anneal": (0, 10**6), "critic_warmup": (0, 10**6), "checkpoint_every": (1, 10**6),
    "eval_every": (0, 10**6),
    "torch_threads": (1, 256)}


def check_args(a: Args) -> None:
    """A setting out of its range is one line and exit 2 (``SystemExit``)."""
    for name, (lo, hi) in RANGES.items():
        v = getattr(a, name)
        if not (lo <= v <= hi):
            raise SystemExit(f"--{name.replace('_', '-')} {v} is outside [{lo}, {hi}]")
    if a.backend not in ("local", "ray"):
        raise SystemExit(f"--backend {a.backend!r}: known: local, ray")
    if a.workers and a.n_envs % a.workers:
        raise SystemExit(f"--n-envs {a.n_envs} must split evenly over {a.workers} workers")
    if not os.path.isfile(a.scenario):
        raise SystemExit(f"--scenario {a.scenario}: no such file")
    if a.mix:
        from learn.workers import split_mix
        path, share = split_mix(a.mix)
        if not os.path.isfile(path):
            raise SystemExit(f"--mix {a.mix}: no such file {path!r}")
        per = a.n_envs // max(1, a.workers)
        if not (0.0 < share < 1.0) or not 1 <= int(round(per * share)) < per:
            raise SystemExit(f"--mix {a.mix}: SHARE must leave each worker envs of both "
                             f"missions ({per} envs per worker)")


# ---------------------------------------------------------------------------- networks
def _init(layer: nn.Linear, gain: float = math.sqrt(2)) -> nn.Linear:
    nn.init.orthogonal_(layer.weight, gain)
    nn.init.zeros_(layer.bias)
    return layer


class ActorNet(nn.Module):
    """Decentralized actor: the normalized observation -> two tanh layers -> one logit per
    action (``agent.dispatch.MacroActor`` runs the same layers in numpy: ``l0, l1, l2``)."""

    def __init__(self, hidden: int = 128):
        super().__init__()
        self.l0 = _init(nn.Linear(OBS_DIM, hidden))
        self.l1 = _init(nn.Linear(hidden, hidden))
        self.l2 = _init(nn.Linear(hidden, N_ACTIONS), 0.01)
        self.register_buffer("obs_mean", torch.zeros(OBS_DIM))
        self.register_buffer("obs_std", torch.ones(OBS_DIM))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        h = torch.clamp((obs - self.obs_mean) / self.obs_std, -5.0, 5.0)
        return self.l2(torch.tanh(self.l1(torch.tanh(self.l0(h)))))

    def arrays(self) -> dict:
        """The weights as numpy arrays in the export's layout (x @ w + b)."""
        out = {}
        for name in ("l0", "l1", "l2"):
            layer = getattr(self, name)
            out[f"{name}.w"] = layer.weight.detach().cpu().numpy().T.copy()
            out[f"{name}.b"] = layer.bias.detach().cpu().numpy().copy()
        out["obs_mean"] = self.obs_mean.cpu().numpy().copy()
        out["obs_std"] = self.obs_std.cpu().numpy().copy()
        return out


class CriticNet(nn.Module):
    """Centralized critic on the agent-specific global state (LayerNorm on the input)."""

    def __init__(self, state_dim: int, hidden: int = 256):
        super().__init__()
        self.net = nn.Sequential(nn.LayerNorm(state_dim), _init(nn.Linear(state_dim, hidden)),
                                 nn.Tanh(), _init(nn.Linear(hidden, hidden)), nn.Tanh(),
                                 _init(nn.Linear(hidden, 1), 1.0))

    def forward(self, s):
        return self.net(s).squeeze(-1)


# ---------------------------------------------------------------------------- imitation
def dagger(actor: ActorNet, critic: CriticNet, onorm: RunningMeanStd, vnorm: ValueNorm,
           samplers, args: Args, log) -> dict:
    """DAgger: round k executes the teacher with probability beta_k = 1 - k / rounds (per
    agent and decision) and the student otherwise; the teacher labels every visited state;
    the actor fits all labels so far (masked cross-entropy). The critic fits the rounds'
    discounted returns so PPO starts with a critic that knows the teacher's values."""
    t0 = time.time()
    data = {"obs": [], "mask": [], "label": [], "state": [], "ret": []}
    rows = []
    opt = torch.optim.Adam(list(actor.parameters()) + list(critic.parameters()), lr=1e-3)
    frames = 0
    for k in range(args.dagger_rounds):
        beta = 1.0 - k / max(1, args.dagger_rounds)
        got = 0
        while got < args.dagger_decisions:
            ro = samplers.collect(actor.arrays(), mode="dagger", beta=beta)
            T, E, N = ro["reward"].shape
            live = (ro["alive"][:T] & ro["acting"]).reshape(-1)   # who chose: labelled
            B = E * N
            _, ret = gae(ro["reward"].reshape(T, B), np.zeros((T, B)), np.zeros(B),
                         np.broadcast_to(ro["done"][..., None], (T, E, N)).reshape(T, B),
                         ro["alive"][:T].reshape(T, B), ro["alive"][1:].reshape(T, B),
                         args.gamma, 1.0)
            data["obs"].append(ro["obs"].reshape(-1, OBS_DIM)[live])
            data["mask"].append(ro["mask"].reshape(-1, N_ACTIONS)[live])
            data["label"].append(ro["teacher"].reshape(-1)[live])
            data["state"].append(ro["state"][:T].reshape(T * B, -1)[live])
            data["ret"].append(ret.reshape(-1)[live])
            got += int(live.sum())
            frames += T * B
            log.append_episodes(ro["episodes"])
        obs = np.concatenate(data["obs"])
        onorm.update(obs)
        actor.obs_mean.copy_(torch.as_tensor(onorm.mean, dtype=torch.float32))
        actor.obs_std.copy_(torch.as_tensor(onorm.std(), dtype=torch.float32))
        ret = np.concatenate(data["ret"])
        vnorm.update(ret)
        t_obs = torch.as_tensor(obs)
        t_mask = torch.as_tensor(np.concatenate(data["mask"]))
        t_lab = torch.as_tensor(np.concatenate(data["label"]), dtype=torch.long)
        t_st = torch.as_tensor(np.concatenate(data["state"]))
        t_ret = torch.as_tensor(vnorm.normalize(ret), dtype=torch.float32)
        mb = 4096
        la_last = lv_last = float("nan")
        for _ in range(args.dagger_epochs):
            perm = torch.randperm(len(t_obs))
            for s in range(0, max(1, len(perm) - mb + 1), mb):
                idx = perm[s:s + mb]
                lg, _ = categorical(actor(t_obs[idx]), t_mask[idx])
                la = -imitation_logp(lg, t_mask[idx], t_lab[idx], args.label_smoothing).mean()
                lv = huber(critic(t_st[idx]) - t_ret[idx], args.huber_delta).mean()
                opt.zero_grad()
                (la + lv).backward()
                nn.utils.clip_grad_norm_(actor.parameters(), args.max_grad_norm)
                nn.utils.clip_grad_norm_(critic.parameters(), args.max_grad_norm)
                opt.step()
                la_last, lv_last = float(la.detach()), float(lv.detach())
        with torch.no_grad():
            agree = float((torch.argmax(torch.where(t_mask, actor(t_obs), -1e8), -1)
                           == t_lab).float().mean())
        row = {"round": k, "beta": beta, "samples": int(len(t_obs)), "loss/imitation": la_last,
               "loss/value": lv_last, "agreement": round(agree, 4),
               "completion": log.completion(), "wall_s": round(time.time() - t0, 1)}
        rows.append(row)
        log.note(f"dagger round {k}: beta {beta:.2f}, agreement {agree:.3f}, "
                 f"J {row['completion']:.3f}")
    return {"frames": frames, "rounds": rows, "wall_s": round(time.time() - t0, 1)}


# ---------------------------------------------------------------------------- PPO
def update(actor, critic, opt_a, opt_c, vnorm: ValueNorm, ro: dict, args: Args,
           actor_on: bool, kl_w: float) -> dict:
    """PPO epochs over one rollout (T decisions x E envs x N agents)."""
    T, E, N = ro["reward"].shape
    B = E * N
    st = torch.as_tensor(ro["state"])
    with torch.no_grad():
        v_all = critic(st.reshape(-1, st.shape[-1])).reshape(T + 1, B).numpy()
    v_den = vnorm.denormalize(v_all.astype(np.float64))
    alive = ro["alive"].reshape(T + 1, B).astype(np.float64)
    done = np.broadcast_to(ro["done"][..., None], (T, E, N)).reshape(T, B).astype(np.float64)
    adv, ret = gae(ro["reward"].reshape(T, B), v_den[:T], v_den[T], done, alive[:T],
                   alive[1:], args.gamma, args.gae_lambda)
    w = alive[:T]                                   # the value loss: every live step
    wp = w * ro["acting"].reshape(T, B)             # the policy's: the steps it chose in
    live = w > 0
    chose = wp > 0
    vnorm.update(ret[live])
    ret_n = vnorm.normalize(ret)
    adv = (adv - adv[chose].mean()) / (adv[chose].std() + 1e-8)
    f32 = lambda a: torch.as_tensor(np.ascontiguousarray(a).reshape(-1), dtype=torch.float32)  # noqa: E731
    obs = torch.as_tensor(ro["obs"]).reshape(T * B, OBS_DIM)
    mask = torch.as_tensor(ro["mask"]).reshape(T * B, N_ACTIONS)
    act = torch.as_tensor(ro["action"], dtype=torch.long).reshape(-1)
    teach = torch.as_tensor(ro["teacher"], dtype=torch.long).reshape(-1)
    logp_old, adv_t, ret_t, w_t, vold = (f32(ro["logp"]), f32(adv), f32(ret_n), f32(w),
                                         f32(v_all[:T]))
    wp_t = f32(wp)
    st_t = st[:T].reshape(T * B, -1)
    n = T * B
    mb = max(1, n // args.minibatches)
    stats = {k: 0.0 for k in ("loss/policy", "loss/value", "loss/entropy", "loss/teacher",
                              "clipfrac", "approx_kl")}
    k = 0
    for _ in range(args.epochs):
        perm = torch.randperm(n)
        for s in range(0, n - mb + 1, mb):
            idx = perm[s:s + mb]
            wi = w_t[idx]
            vl = value_loss(critic(st_t[idx]), vold[idx], ret_t[idx], wi, args.clip,
                            args.huber_delta)
            opt_c.zero_grad()
            vl.backward()
            nn.utils.clip_grad_norm_(critic.parameters(), args.max_grad_norm)
            opt_c.step()
            lg, ent = categorical(actor(obs[idx]), mask[idx])
            logp = lg.gather(1, act[idx, None]).squeeze(1)
            wpi = wp_t[idx]
            pl, cf, kl = policy_loss(logp, logp_old[idx], adv_t[idx], wpi, args.clip)
            nw = wpi.sum().clamp(min=1.0)
            ent_m = (ent * wpi).sum() / nw
            tl = -(imitation_logp(lg, mask[idx], teach[idx], args.label_smoothing)
                   * wpi).sum() / nw
            if actor_on:
                loss = pl - args.ent_coef * ent_m + kl_w * tl
                opt_a.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(actor.parameters(), args.max_grad_norm)
                opt_a.step()
            for key, val in (("loss/policy", pl), ("loss/value", vl), ("loss/entropy", ent_m),
                             ("loss/teacher", tl), ("clipfrac", cf), ("approx_kl", kl)):
                stats[key] += float(val.detach())
            k += 1
    return {key: v / max(1, k) for key, v in stats.items()}


# ---------------------------------------------------------------------------- the run
class Validation:
    """The deterministic actor (as deployed: masked argmax) on fixed validation seeds in the
    twin, nominal physics, beside the teacher on the same seeds: the learning curve that
    says whether the RL improves on its start (training-time J is of the sampled policy)."""

    def __init__(self, args: Args):
        from learn.evaluate import seed_list, summarize, twin_rows
        self.args, self.seeds = args, seed_list(args.eval_seeds)
        self._rows, self._summ = twin_rows, summarize
        from learn.workers import scales_header
        self.scales = scales_header(args.scenario, args.n_agents)
        t = summarize(twin_rows(args.scenario, self.seeds, {}, args.n_agents)["teacher"])
        self.teacher, self.teacher_per_seed = t["J"], t["per_seed"]

    def run(self, actor: ActorNet) -> dict:
        from agent import macro
        from agent.dispatch import MacroActor
        # the header the export will carry: the scales the agent flies it with
        a = MacroActor(actor.arrays(), {"obs_dim": macro.OBS_DIM, "n_actions": macro.N_ACTIONS,
                                        **self.scales})
        r = self._summ(self._rows(self.args.scenario, self.seeds, {"learned": a},
                                  self.args.n_agents, teacher=False)["learned"])
        return {"val_J": r["J"]["mean"], "val_teacher_J": self.teacher["mean"],
                "val_diff": paired_diff(r["per_seed"], self.teacher_per_seed)}


def paired_diff(a: dict, b: dict) -> float:
    common = [s for s in a if s in b]
    return round(float(np.mean([a[s] - b[s] for s in common])), 4) if common else float("nan")


class Log:
    """Finished episodes (their J), the scalars file and the progress line."""

    def __init__(self, rdir: Path, progress: bool):
        self.rdir = rdir
        self.recent: list[dict] = []
        self.rows: list[dict] = []
        self.progress = progress

    def append_episodes(self, eps) -> None:
        self.recent = (self.recent + [e for e in eps if not e.get("partial")])[-200:]

    def completion(self) -> float:
        js = [e["completion"] for e in self.recent if e.get("completion") is not None]
        return float(np.mean(js)) if js else float("nan")

    def note(self, line: str) -> None:
        if self.progress:
            print(line, flush=True)

    def row(self, row: dict) -> None:
        self.rows.append(row)
        with open(self.rdir / "scalars.csv", "w", newline="") as f:
            keys = list(dict.fromkeys(k for r in self.rows for k in r))
            wr = csv.DictWriter(f, fieldnames=keys)
            wr.writeheader()
            wr.writerows(self.rows)


def run_name(args: Args) -> str:
    return (f"dispatch_s{args.seed}_{'dr' if args.dr else 'nodr'}_"
            f"{time.strftime('%Y%m%d-%H%M%S')}")


def train(args: Args) -> dict:
    """Imitate, then improve; checkpoint, export; returns the run's summary."""
    from learn.export import export_macro
    from learn.workers import make_samplers
    check_args(args)
    torch.manual_seed(args.seed)
    torch.set_num_threads(max(1, args.torch_threads))
    rdir = Path(args.run_dir) / run_name(args)
    rdir.mkdir(parents=True, exist_ok=True)
    (rdir / "args.json").write_text(json.dumps(dataclasses.asdict(args), indent=1))
    log = Log(rdir, args.progress)
    t_start = time.time()
    samplers = make_samplers(args)
    actor = ActorNet(args.hidden)
    critic = CriticNet(samplers.state_dim, args.critic_hidden)
    opt_a = torch.optim.Adam(actor.parameters(), lr=args.lr_actor, eps=1e-5)
    opt_c = torch.optim.Adam(critic.parameters(), lr=args.lr_critic, eps=1e-5)
    vnorm, onorm = ValueNorm(), RunningMeanStd((OBS_DIM,))
    frames = 0
    teacher_j = None
    val = Validation(args) if args.eval_every else None
    best = None                       # (val_J, iteration, actor state) of the best evaluation
    if val is not None:
        log.note(f"teacher on the validation seeds: J {val.teacher['mean']}")
    try:
        if args.dagger_rounds > 0:
            bc = dagger(actor, critic, onorm, vnorm, samplers, args, log)
            frames += bc["frames"]
            teacher_j = bc["rounds"][0]["completion"] if bc["rounds"] else None
            (rdir / "dagger.json").write_text(json.dumps(bc, indent=1))
        per_iter = args.n_envs * args.n_steps * args.n_agents
        it = 0
        while frames < args.total_decisions:
            it += 1
            t0 = time.time()
            ro = samplers.collect(actor.arrays(), mode="policy")
            t_collect = time.time() - t0
            log.append_episodes(ro["episodes"])
            warm = args.dagger_rounds > 0 and it <= args.critic_warmup
            kl_w = max(args.kl_floor, args.kl_teacher * max(
                0.0, 1.0 - max(0, it - args.critic_warmup) / max(1, args.kl_anneal))) \
                if args.dagger_rounds else 0.0
            stats = update(actor, critic, opt_a, opt_c, vnorm, ro, args, actor_on=not warm,
                           kl_w=kl_w)
            # the normalizer moves after the update, so the update saw the rollout's stats
            live = ro["alive"][:-1].reshape(-1)
            onorm.update(ro["obs"].reshape(-1, OBS_DIM)[live])
            actor.obs_mean.copy_(torch.as_tensor(onorm.mean, dtype=torch.float32))
            actor.obs_std.copy_(torch.as_tensor(onorm.std(), dtype=torch.float32))
            frames += per_iter
            row = {"iter": it, "frames": frames, "wall_s": round(time.time() - t_start, 2),
                   "fps_collect": round(per_iter / max(t_collect, 1e-9), 1),
                   "reward_per_decision": float(ro["reward"].mean()),
                   "completion": log.completion(), "kl_teacher_w": round(kl_w, 4),
                   "critic_only": warm, **stats}
            if val is not None and it % args.eval_every == 0:
                row.update(val.run(actor))
                if best is None or row["val_J"] > best[0]:
                    best = (row["val_J"], it, {k: v.detach().clone()
                                               for k, v in actor.state_dict().items()})
            log.row(row)
            log.note(f"iter {it}: {frames / 1e6:.2f} M decisions, J {row['completion']:.3f}, "
                     f"pl {stats['loss/policy']:.3f} vl {stats['loss/value']:.3f} "
                     f"ent {stats['loss/entropy']:.3f} kl {stats['approx_kl']:.4f}")
            if it % args.checkpoint_every == 0:
                torch.save({"actor": actor.state_dict(), "critic": critic.state_dict(),
                            "vnorm": vnorm.state_dict(), "iter": it,
                            "args": dataclasses.asdict(args)}, rdir / "checkpoint.pt")
                export_macro(actor, rdir / f"actor-{it:04d}.npz",
                             header(args, frames, t_start, it))
            if args.time_limit and time.time() - t_start > args.time_limit:
                break
    finally:
        samplers.close()
    torch.save({"actor": actor.state_dict(), "critic": critic.state_dict(),
                "vnorm": vnorm.state_dict(), "args": dataclasses.asdict(args)},
               rdir / "checkpoint.pt")
    head = header(args, frames, t_start, len(log.rows))
    if args.keep_best and best is not None:
        # early stopping on the validation seeds (1001-1008 by default, never the held-out
        # evaluation seeds): a later iteration that lost J is not what ships
        actor.load_state_dict(best[2])
        head |= {"best_iter": best[1], "best_val_J": best[0]}
    if args.out:
        export_macro(actor, args.out, head)
    plot_curve(log.rows, rdir)
    summary = {"run_dir": str(rdir), "frames": frames, "iters": len(log.rows),
               "wall_s": round(time.time() - t_start, 1), "out": args.out,
               "teacher_completion_in_training": teacher_j,
               "final": log.rows[-1] if log.rows else None}
    (rdir / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


def header(args: Args, frames: int, t_start: float, iters: int) -> dict:
    """What the exported actor carries: how it was made, and the observation's scales and
    decision period it was trained with (the agent uses these, not its mission's)."""
    from learn.dispatch_twin import DispatchTwin
    from learn.workers import scales_header
    _, decide_s = DispatchTwin.spec_only(args.scenario, args.n_agents)
    return {"scenario": args.scenario, "mix": args.mix, "n_agents": args.n_agents, "dr": args.dr,
            "seed": args.seed, "frames": frames, "iters": iters,
            "train_wall_s": round(time.time() - t_start, 1),
            "decide_s": decide_s, **scales_header(args.scenario, args.n_agents),
            "command": reproduce_command(args)}


def reproduce_command(args: Args) -> str:
    d = Args()
    flags = []
    for f in dataclasses.fields(Args):
        v = getattr(args, f.name)
        if v != getattr(d, f.name) and f.name not in ("progress",):
            if isinstance(v, bool):
                flags.append(f"--{f.name.replace('_', '-')}" if v else
                             f"--no-{f.name.replace('_', '-')}")
            else:
                flags.append(f"--{f.name.replace('_', '-')} {v}")
    return " ".join(["python -m learn train", *flags])


def plot_curve(rows: list[dict], rdir: Path) -> None:
    """curve.png: J (last 200 episodes) and the entropy over agent-decisions."""
    if not rows:
        return
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fr = [r["frames"] / 1e6 for r in rows]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    ax[0].plot(fr, [r["completion"] for r in rows])
    ax[0].set_ylabel("J (last 200 episodes)")
    ax[1].plot(fr, [r["loss/entropy"] for r in rows])
    ax[1].set_ylabel("policy entropy")
    for a in ax:
        a.set_xlabel("agent-decisions (M)")
        a.grid(alpha=0.3)
    fig.suptitle(f"MAPPO on the dispatch twin: {rdir.name}")
    fig.tight_layout()
    fig.savefig(rdir / "curve.png", dpi=110)
    plt.close(fig)


def main_train(args: Args) -> dict:
    os.environ.setdefault("OMP_NUM_THREADS", str(args.torch_threads))
    return train(args)
