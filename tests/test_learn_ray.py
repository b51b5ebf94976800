"""The rollout workers as Ray actors (``python -m learn train --backend ray``): a tiny budget
trained with two Ray workers on a local Ray gives the same rollouts' shapes and an actor the
agent loads. Ray is an extra; under CI it must be installed (the test extra brings it)."""

import pytest

from tests.conftest import need

need("torch")
need("numba")
need("ray")

from agent.dispatch import MacroActor  # noqa: E402
from learn.mappo import Args, train  # noqa: E402


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_two_ray_workers_train_a_tiny_budget(tmp_path):
    import ray
    try:
        s = train(Args(n_envs=4, n_steps=10, workers=2, backend="ray", dagger_rounds=1,
                       dagger_decisions=400, dagger_epochs=1, critic_warmup=0,
                       total_decisions=(1 + 2) * 4 * 10 * 12, dr=False, time_limit=0.0,
                       progress=False, seed=2, out=str(tmp_path / "r.npz"),
                       run_dir=str(tmp_path / "runs")))
    finally:
        if ray.is_initialized():
            ray.shutdown()
    assert s["frames"] == 3 * 4 * 10 * 12 and s["iters"] == 2
    assert MacroActor.load(s["out"]).header["n_agents"] == 12
