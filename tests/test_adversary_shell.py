"""The allocation and map liars and the hardening switches inside the agent's behaviour
shells (agent/missions.py), driven tick by tick without processes; the chaos plan syntax for
them; their Status reports through the typed codec."""

from __future__ import annotations

import math
from types import SimpleNamespace as NS

import numpy as np
import pytest

from agent import cbba
from agent.adversary import UNBEATABLE, Adversary
from agent.missions import Allocate, MapBuild
from agent.neighbours import Neighbour, NeighbourTable
from faults.plan import PlanError, parse
from mesh.codec import decode, encode
from mesh.messages import Status
from mesh.params import resolve_mode

TASKS = [[0, 1.0, 0.0, 0.5], [1, 3.0, 0.0, 0.5], [2, 5.0, 0.0, 0.5]]


def run_shells(params: dict, liar: int | None, ticks: int = 120, dt: float = 0.1):
    """Three ``Allocate`` shells on a line 2 m apart, everyone hears everyone; agent
    ``liar`` (if any) is a ``grab`` liar with the unbeatable bid. Motion is straight at
    1 m/s; the returned dict holds the shells, the positions and the last broadcasts."""
    pos = {i: [2.0 * i, 1.0] for i in range(3)}
    shells = {i: Allocate(i, np.random.default_rng(i)) for i in range(3)}
    if liar is not None:
        shells[liar].compromise(Adversary("grab", agent_id=liar))
    m = NS(params=resolve_mode("allocate", params), vmax=1.0)
    ext: dict[int, dict] = {}
    tables = {i: NeighbourTable(i, 1.0) for i in range(3)}
    for k in range(1, ticks + 1):
        now = k * dt
        for i, sh in shells.items():
            for j, e in ext.items():
                if j != i:
                    tables[i].table[j] = Neighbour(j, k, now, now, *pos[j], 0.0, 0.0, 0.0, e)
            v = NS(mission=m, sensed={"tasks": TASKS, "mission_t": now}, neighbours=tables[i],
                   x=pos[i][0], y=pos[i][1], vx=0.0, vy=0.0, scan=[], now=now)
            d = sh.step(v)
            ext[i] = d.ext
            pos[i][0] += d.vx * dt
            pos[i][1] += d.vy * dt
    return {"shells": shells, "pos": pos, "ext": ext}


def test_default_params_keep_the_shell_unhardened():
    r = run_shells({}, None, ticks=5)
    for sh in r["shells"].values():
        assert sh.guard is None and not sh.st.params.settle_on_bundle
        assert "guard" not in sh.report()


def test_grab_liar_broadcasts_the_lie_and_never_flies():
    r = run_shells({}, liar=1, ticks=60)
    lie = cbba.decode_msg(1, r["ext"][1]["cbba"])
    assert lie is not None
    assert all(lie.z[j] == 1 and lie.y[j] == UNBEATABLE for j in range(3))
    assert r["pos"][1] == [2.0, 1.0]                # it never moves to service anything
    for i in (0, 2):                                # unhardened: the honest believe it
        assert all(r["shells"][i].st.z[j] == 1 for j in range(3))


def test_plausibility_check_in_the_shell_frees_the_tasks():
    r = run_shells({"guard_plausible": True, "capacity": 2}, liar=1, ticks=200)
    honest = [r["shells"][i] for i in (0, 2)]
    for sh in honest:
        assert sh.guard is not None and sh.st.params.settle_on_bundle
        assert sh.report()["guard"]["caught"] >= 1
    done = set().union(*(sh.st.done for sh in honest))
    assert done == {0, 1, 2}, [(sh.st.bundle, sh.st.done) for sh in honest]


def test_guard_from_sets_the_service_phase_once():
    sh = run_shells({"guard_progress": True}, None, ticks=2)["shells"][0]
    assert sh.guard.params.active_from == -math.inf
    sh.guard_from(5.0)
    sh.guard_from(9.0)
    assert sh.guard.params.active_from == 5.0


def test_invert_liar_sends_inverted_own_tiles():
    m = NS(params=resolve_mode("map", {"map_budget": 4000}), vmax=1.0, arena=[6.0, 6.0],
           radius=0.15)
    shells = {}
    for strat in (None, "invert"):
        b = MapBuild(0, np.random.default_rng(0))
        if strat:
            b.compromise(Adversary(strat, agent_id=0))
        scan = [2.0] * 8
        v = NS(mission=m, sensed={}, neighbours=NeighbourTable(0, 1.0), x=3.0, y=3.0, vx=0.0,
               vy=0.0, scan=scan, scan_range=3.0, now=1.0)
        b.ticks = 0
        shells[strat] = b.map_tick(v)["map"]
    honest, lie = (shells[k] for k in (None, "invert"))
    assert honest != lie and len(honest) == len(lie)


def test_status_with_guard_and_source_weights_passes_the_codec():
    b = MapBuild(0, np.random.default_rng(0))
    m = NS(params=resolve_mode("map", {"map_robust": True}), vmax=1.0, arena=[6.0, 6.0],
           radius=0.15)
    v = NS(mission=m, sensed={}, neighbours=NeighbourTable(0, 1.0), x=3.0, y=3.0, vx=0.0,
           vy=0.0, scan=[2.0] * 8, scan_range=3.0, now=1.0)
    b.map_tick(v)
    assert b.fusion.robust is not None
    rep = b.report()
    assert isinstance(rep["map"]["source_weights"], list)
    a = run_shells({"guard_damping": True}, None, ticks=3)["shells"][0]
    ext = {**rep, **a.report()}
    st = Status(id=0, seq=1, t=1.0, neighbours=[], rejected={}, lat_ms=[], heading=0.0, rx={},
                ext=ext)
    back = decode(encode(st), expect=Status)
    assert back.ext["guard"]["damping"] is True and "source_weights" in back.ext["map"]


def test_plan_accepts_allocation_and_map_liars_and_rejects_bad_bids():
    p = parse({"fault": [{"kind": "byzantine", "at": 0.5, "agents": [1, 2], "strategy": "grab",
                          "bid": "plausible"},
                         {"kind": "byzantine", "at": 0.5, "agents": [3], "strategy": "invert"}]})
    assert [f.strategy for f in p.faults] == ["grab", "invert"] and p.faults[0].bid == "plausible"
    for bad in ({"strategy": "grab", "bid": "huge"}, {"strategy": "invert", "bid": "max"},
                {"strategy": "fixed", "bid": "max"}, {"strategy": "steal"}):
        with pytest.raises(PlanError):
            parse({"fault": [{"kind": "byzantine", "at": 0.0, "agents": [1], **bad}]})
