"""The dispatcher's trainer end to end on a small budget (learn/mappo.py): DAgger rounds, a
critic-only warm-up, PPO with the annealed pull to the teacher, the export the agent loads;
and the rollout workers as processes."""

import csv
import json
import math

import numpy as np
import pytest

from tests.conftest import need

need("torch")
need("numba")

from agent.dispatch import MacroActor  # noqa: E402
from learn.mappo import Args, train  # noqa: E402


def small(tmp_path, **kw) -> Args:
    # the budget counts every decision collected: 2 DAgger rounds of 2 rollouts (960 each,
    # no deaths without DR), then 3 PPO iterations
    base = dict(n_envs=4, n_steps=20, workers=0, dagger_rounds=2, dagger_decisions=1500,
                dagger_epochs=3, total_decisions=(4 + 3) * 4 * 20 * 12, critic_warmup=1,
                kl_anneal=2, dr=False, time_limit=0.0, seed=1, progress=False,
                out=str(tmp_path / "d.npz"), run_dir=str(tmp_path / "runs"))
    return Args(**{**base, **kw})


@pytest.mark.timeout(300)
def test_dagger_then_ppo_exports_an_actor_the_agent_flies(tmp_path):
    s = train(small(tmp_path))
    run = next((tmp_path / "runs").iterdir())
    rows = list(csv.DictReader(open(run / "scalars.csv")))
    assert [int(r["iter"]) for r in rows] == [1, 2, 3]
    assert rows[0]["critic_only"] == "True" and rows[1]["critic_only"] == "False"
    for r in rows:
        for k in ("loss/policy", "loss/value", "loss/entropy", "approx_kl"):
            assert math.isfinite(float(r[k])), (k, r)
        assert float(r["loss/entropy"]) > 0            # an entropy over the valid actions
    dag = json.loads((run / "dagger.json").read_text())["rounds"]
    assert [r["beta"] for r in dag] == [1.0, 0.5]
    # the student imitates the teacher on the states the mixture visited
    assert dag[-1]["agreement"] > 0.6, dag
    actor = MacroActor.load(s["out"])
    h = actor.header
    assert h["decide_s"] == 0.5 and h["deadline_scale_s"] > 0 and "python -m learn train" in h["command"]
    assert (run / "curve.png").exists() and (run / "checkpoint.pt").exists()
    assert s["frames"] == (4 + 3) * 4 * 20 * 12


@pytest.mark.timeout(300)
def test_worker_processes_collect_the_same_rollouts_shape(tmp_path):
    s = train(small(tmp_path, workers=2, dagger_rounds=0, total_decisions=2 * 4 * 20 * 12))
    assert s["iters"] == 2 and s["frames"] == 2 * 4 * 20 * 12


@pytest.mark.timeout(300)
def test_the_export_is_the_evaluation_with_the_best_validation_j(tmp_path):
    """keep_best: the actor that ships is the one of the best validation evaluation (the
    first, on a tie), not the last iteration's; the header says which, and its home sectors."""
    import numpy as np
    s = train(small(tmp_path, eval_every=1, eval_seeds="1001", checkpoint_every=1))
    run = next((tmp_path / "runs").iterdir())
    rows = list(csv.DictReader(open(run / "scalars.csv")))
    vals = [float(r["val_J"]) for r in rows]
    k = max(range(len(vals)), key=lambda i: (vals[i], -i))
    h = MacroActor.load(s["out"]).header
    assert h["best_iter"] == int(rows[k]["iter"]) and h["best_val_J"] == vals[k], (h, vals)
    assert h["sectors"] == 12
    with np.load(s["out"]) as shipped, np.load(run / f"actor-{h['best_iter']:04d}.npz") as it:
        for name in ("l0.w", "l1.w", "l2.w", "obs_mean", "obs_std"):
            assert np.array_equal(shipped[name], it[name]), name


def test_a_second_mission_gets_its_share_of_the_envs_and_the_first_ones_scales(tmp_path):
    """``--mix service.toml:0.25``: a quarter of each sampler's envs fly the static service
    task, observed with the arrivals mission's scales (the ones the header carries and the
    agent flies the actor with); the rollout holds both, on one env axis."""
    from agent import macro
    from learn.workers import Sampler, cfg_of, split_mix
    assert split_mix("") == ("", 0.0)
    assert split_mix("a/b.toml") == ("a/b.toml", 0.25)
    assert split_mix("a/b.toml:0.5") == ("a/b.toml", 0.5)
    a = small(tmp_path, n_envs=4, mix="learn/scenarios/service.toml:0.25")
    s = Sampler(cfg_of(a), a.n_envs, 1)
    main, mix = s.tws
    assert (main.E, mix.E) == (3, 1)
    assert mix.macro == main.macro and mix.spec.horizon == 60.0 and main.spec.horizon == 150.0
    arrays = {"l0.w": np.zeros((macro.OBS_DIM, macro.N_ACTIONS)),
              "l0.b": np.zeros(macro.N_ACTIONS)}
    ro = s.collect(arrays, mode="dagger", beta=1.0)
    assert ro["obs"].shape[:3] == (a.n_steps, 4, 12)
    assert ro["state"].shape[1] == 4 and ro["teacher"].shape == (a.n_steps, 4, 12)
    # the last env is the service task's: its labels are its teacher's, on its own tasks
    assert mix.spec.n_tasks == 12 and (ro["teacher"] == ro["action"]).all()


@pytest.mark.timeout(300)
def test_validation_scores_the_committed_actor_as_the_agent_flies_it(tmp_path):
    """The training curve's val_J flies the actor with the scales its export will carry (its
    home sectors above all): the committed actor, which departs from its teacher on about
    1 % of decisions, then scores about the teacher's J (+0.045 on these two seeds). Flown
    without its sectors it read 0.23 below the teacher here, 0.25 on all eight."""
    import torch
    from learn.mappo import ActorNet, Validation
    z = np.load("learn/policies/dispatch.npz")
    net = ActorNet(hidden=z["l0.w"].shape[1])
    with torch.no_grad():
        for name in ("l0", "l1", "l2"):
            getattr(net, name).weight.copy_(torch.from_numpy(z[f"{name}.w"].T.copy()))
            getattr(net, name).bias.copy_(torch.from_numpy(z[f"{name}.b"].copy()))
        net.obs_mean.copy_(torch.from_numpy(z["obs_mean"]))
        net.obs_std.copy_(torch.from_numpy(z["obs_std"]))
    v = Validation(small(tmp_path, eval_seeds="1001-1002"))
    assert v.scales["sectors"] == 12
    r = v.run(net)
    assert r["val_diff"] >= -0.05, r


@pytest.mark.parametrize("mix", ["learn/scenarios/service.toml:nan",
                                 "learn/scenarios/service.toml:1.5",
                                 "learn/scenarios/service.toml:0.01", "nope.toml:0.25"])
def test_a_bad_mix_is_one_line_and_exit_2(mix):
    from learn.mappo import check_args
    with pytest.raises(SystemExit, match="--mix"):
        check_args(Args(mix=mix))
