"""The trainer end to end on a trivial task: it must learn within a minute."""

import json

import pytest

from tests.conftest import need

need("torch")
need("numba")

from learn.mappo import Args, train  # noqa: E402


@pytest.mark.real          # learns within a wall-clock minute: alone, on every core
@pytest.mark.timeout(240)
def test_trainer_learns_the_tiny_task(tmp_path):
    args = Args(scenario="learn/scenarios/tiny.toml", n_agents=2, horizon=8.0, n_envs=32,
                bc_samples=0, lr=5e-4, log_std_init=-0.5,
                n_steps=40, total_agent_steps=150_000, workers=0, dr=False,
                out=str(tmp_path / "tiny.npz"), run_dir=str(tmp_path / "runs"),
                progress=False, time_limit=60.0, seed=1)
    s = train(args)
    rows = (tmp_path / "runs").glob("*/scalars.csv")
    csv = next(rows).read_text().splitlines()
    assert len(csv) > 10
    first = [r for r in csv[1:] if r.split(",")[6] != "nan"][0].split(",")
    assert float(s["final"]["completion"]) > float(first[6]) + 0.15, (first, s["final"])
    assert s["wall_s"] < 75
    assert (tmp_path / "tiny.npz").exists()
    run = next((tmp_path / "runs").iterdir())
    assert (run / "curve.png").exists() and (run / "checkpoint.pt").exists()
    assert json.loads((run / "summary.json").read_text())["frames"] > 0


def test_workers_processes_collect_the_same_shapes(tmp_path):
    args = Args(n_envs=4, n_steps=8, total_agent_steps=4 * 8 * 12 * 2, workers=2, bc_samples=0,
                bc_epochs=1,
                out=str(tmp_path / "p.npz"), run_dir=str(tmp_path / "runs"), progress=False)
    s = train(args)
    assert s["iters"] == 2 and s["frames"] == 768
