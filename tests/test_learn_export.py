"""The learned dispatcher's export (learn/export.py): the numpy actor the agent loads
(agent/dispatch.py: MacroActor) computes the torch actor's logits and choices on real
observations of the dispatch twin; files of another format or size are refused."""

import json

import numpy as np
import pytest

from tests.conftest import need

torch = need("torch")
need("numba")

from agent import macro  # noqa: E402
from agent.dispatch import FORMAT, MacroActor  # noqa: E402
from learn.export import export_macro  # noqa: E402
from learn.mappo import ActorNet  # noqa: E402

SCENARIO = "learn/scenarios/dispatch.toml"


def random_actor(seed=0):
    torch.manual_seed(seed)
    a = ActorNet()
    for p in a.parameters():
        p.data.normal_(0.0, 0.3)
    a.obs_mean.normal_(0.0, 0.2)
    a.obs_std.uniform_(0.5, 2.0)
    return a


def test_exported_dispatcher_matches_torch(tmp_path):
    from learn.dispatch_twin import DispatchTwin
    a = random_actor()
    path = tmp_path / "d.npz"
    header = export_macro(a, str(path), {"decide_s": 0.5})
    assert header["format"] == FORMAT and header["obs_dim"] == macro.OBS_DIM
    np_actor = MacroActor.load(str(path))
    assert np_actor.header["decide_s"] == 0.5
    tw = DispatchTwin(SCENARIO, 4, seed=1)
    tw.reset()
    for _ in range(20):                       # 10 s of the teacher: tasks known, teammates heard
        inp = tw.decide_inputs()
        tw.step(inp, macro.teacher(inp).reshape(tw.E, tw.N))
    inp = tw.decide_inputs()
    obs = inp.obs.astype(np.float32)          # real observations, not noise
    assert inp.mask[:, :macro.HOLD].any()     # some agents have candidates beside hold
    with torch.no_grad():
        want = a(torch.as_tensor(obs)).numpy()
    got = np_actor.logits(obs)
    assert np.abs(want - got).max() < 1e-4
    masked = np.where(inp.mask, want, -1e9)
    assert (np_actor.choose(obs, inp.mask) == masked.argmax(-1)).all()


def test_other_files_are_refused(tmp_path):
    p = tmp_path / "other.npz"
    np.savez(p, header=np.frombuffer(json.dumps({"format": "other"}).encode(), dtype=np.uint8))
    with pytest.raises(ValueError, match="not a"):
        MacroActor.load(str(p))
    arrays = random_actor(1).arrays()
    q = tmp_path / "small.npz"
    bad = {"format": FORMAT, "obs_dim": macro.OBS_DIM - 1, "n_actions": macro.N_ACTIONS}
    np.savez(q, header=np.frombuffer(json.dumps(bad).encode(), dtype=np.uint8), **arrays)
    with pytest.raises(ValueError, match="retrain"):
        MacroActor.load(str(q))
