"""The recorder, for real: one recorded swarm run (world + agents + recorder processes, secure
bus, default record path) read back, re-scored, replayed, played and drawn; a second recorder
on the same run SIGKILLed mid-run and recovered; a short mission with a liar and a crash
re-scored stage by stage. Plus pure tests of the pieces (keys, radio rebuild against the
broker itself, census, info from the summary section, comparison rules)."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time

import msgspec
import pytest
import zenoh

from mesh.codec import decode, encode
from mesh.keys import Keys
from mesh.messages import (Cmd, Heartbeat, Mission, Obs, RadioBatch, RadioLog,
                           ReplayStep, Truth)
from mesh.params import resolve_mode
from mesh.transport import Transport
from recorder.census import Census
from recorder.gaps import GapTracker
from recorder.logfile import Log, LogError
from recorder.metrics import compare
from recorder.play import key_for
from recorder.radio import RadioRebuild
from recorder.scene import arena_update, heard_pairs, scene_update
from recorder.wire import family, from_json, message_json, to_wire
from tests.conftest import ROOT, Procs, free_port, load_summary

AGENTS = 5
DURATION = 8.0
SEED = 3
# a short mission with every stage: consensus for 3 s, then sweep, maps, CBBA and service on
# a small arena, while agent 2 is respawned as a liar at 2 s and agent 4 crashes at 4 s
MISSION = """name = "mission_short"
arena = [12.0, 12.0]
spawn = [4.0, 4.0, 8.0, 8.0]
mode = "mission"
speed = 1.0
radio_range = 6.0
eta = 0.3
duration = 60.0
[params]
flock_s = 3.0
flock_speed = 0.5
sensor_r = 1.0
cell = 0.5
map_cell = 0.5
map_budget = 240
map_every = 2
tasks_per_agent = 1
tasks_anywhere = true
capacity = 1
task_sense_r = 2.0
task_service = 2.0
service_tol = 0.3
settle_s = 1.0
service_at_known = 0.98
service_after = 6.0
stop_when_serviced = true
stop_at_coverage = 0.95
orca_memory_s = 4.0
orca_obstacle_pad = 0.05
[[obstacle]]
polygon = [[2.0, 2.0], [3.0, 2.0], [3.0, 3.0], [2.0, 3.0]]
[[obstacle]]
polygon = [[9.0, 8.5], [10.0, 8.5], [9.5, 10.0]]
"""
PLAN = """seed = 4
[[fault]]
kind = "byzantine"
at = 2.0
agents = [2]
strategy = "fixed"
[[fault]]
kind = "crash"
at = 4.0
agents = [4]
"""


def _rec(*args, timeout=120, cwd=ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "recorder", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)


def _truths(path) -> int:
    try:
        return sum(1 for _ in Log(path).messages({"/world/truth"}))
    except LogError:
        return 0


@pytest.fixture(scope="module")
def run(shared_run):
    """One recorded run (default path under runs/ of the world's cwd), and a second recorder
    on the same run that is SIGKILLed about 3 s into it. Built once per test session, alone
    (tests/conftest.py: shared_run); the tests that read it share the machine."""
    return shared_run("recorder-run", _record_run)


def _record_run(tmp):
    procs = Procs(tmp)
    port = free_port()
    rid = f"rec{os.getpid() % 100000}"
    summary = tmp / "summary.json"
    creds = tmp / "creds"
    try:
        world = procs.start(["-m", "world", "--agents", str(AGENTS), "--duration", str(DURATION),
                             "--seed", str(SEED), "--scenario", "flock",
                             "--listen", f"tcp/127.0.0.1:{port}",
                             "--run", rid, "--summary", str(summary), "--no-progress",
                             "--credentials-dir", str(creds)], name="world", cwd=tmp,
                            env={"PYTHONPATH": str(ROOT)})      # this tree, from another cwd
        world.creds_dir = creds
        cred = Procs.cred(world, "recorder", timeout=60)
        killed = tmp / "killed.mcap"
        rec2 = procs.start(["-m", "recorder", "record", "--run", rid, "-o", str(killed),
                            "--connect", f"tcp/127.0.0.1:{port}", "--credentials", str(cred)],
                           name="recorder2")
        deadline = time.monotonic() + 90
        while _truths(killed) < 60:          # 3 s of the run's 20 Hz truth on disk
            assert time.monotonic() < deadline and world.poll() is None, procs.log(world)
            time.sleep(0.3)
        before = _truths(killed)
        kill_ns = time.time_ns()
        os.kill(rec2.pid, signal.SIGKILL)
        rec2.wait(timeout=10)
        assert procs.wait(world, 120) == 0, procs.log(world)
        out = procs.log(world)
        m = re.search(r"recording to (\S+\.mcap)", out)
        assert m, out
        path = tmp / m.group(1)
        return {"tmp": tmp, "path": path, "rel": m.group(1), "out": out, "run": rid,
                "summary": load_summary(summary), "killed": killed, "before": before,
                "kill_ns": kill_ns}
    finally:
        procs.cleanup()


@pytest.fixture(scope="module")
def stages(shared_run):
    """The short mission above, recorded (14 s of sim time, 6 agents, secure bus); built
    once per test session, alone."""
    return shared_run("recorder-stages", _record_stages)


def _record_stages(tmp):
    procs = Procs(tmp)
    (tmp / "mission_short.toml").write_text(MISSION)
    (tmp / "plan.toml").write_text(PLAN)
    mcap = tmp / "mission.mcap"
    try:
        world, summary, _, _ = procs.world(
            "--agents", "6", "--scenario", str(tmp / "mission_short.toml"), "--duration", "14",
            "--seed", "2", "--chaos", str(tmp / "plan.toml"), "--record", str(mcap))
        assert procs.wait(world, 180) == 0, procs.log(world)[-3000:]
        return {"path": mcap, "summary": load_summary(summary)}
    finally:
        procs.cleanup()


@pytest.mark.slow
def test_default_path_printed_at_start_and_end(run):
    rel = run["rel"]
    assert re.fullmatch(rf"runs/{run['run']}-\d{{8}}-\d{{6}}\.mcap", rel), rel
    assert re.search(rf"recorded to {re.escape(rel)}: \d+ messages, gaps 0, lost 0", run["out"]), \
        run["out"]
    assert run["path"].exists()
    assert run["summary"]["recording"]["path"] == rel
    assert run["summary"]["recording"]["complete"] is True


@pytest.mark.slow
def test_every_family_present_independent_reader(run):
    """Read with the mcap package's own indexed reader (not ours): channels, schemas, counts."""
    from mcap.reader import make_reader
    with open(run["path"], "rb") as f:
        summ = make_reader(f).get_summary()
    topics = {c.topic: c for c in summ.channels.values()}
    counts = {topics_id.topic: summ.statistics.channel_message_counts.get(cid, 0)
              for cid, topics_id in summ.channels.items()}
    ticks = DURATION * 20
    assert 0.97 * ticks <= counts["/world/truth"] <= ticks + 1
    assert counts["/agent/obs"] >= 0.97 * ticks * AGENTS
    assert counts["/agent/cmd"] >= 0.9 * ticks * AGENTS
    assert counts["/radio/tx"] == counts["/agent/cmd"]
    assert "/radio/rx" not in counts                          # rebuilt from tx + log instead
    assert counts["/radio/log"] >= DURATION * 5               # ~10 Hz while packets flow
    assert counts["/radio/stats"] >= DURATION - 1
    assert counts["/agent/status"] >= (DURATION - 1) * AGENTS
    assert counts["/agent/mission"] >= AGENTS
    assert counts["/alive"] == AGENTS
    assert counts["/world/summary"] == 1
    assert counts["/world/telemetry"] >= DURATION - 1
    assert counts["/world/arena"] >= DURATION - 1
    assert 0.9 * ticks / 2 <= counts["/scene"] <= ticks / 2 + 1
    assert "/raw" not in counts                              # nothing was rejected
    for t, c in topics.items():
        assert c.message_encoding == "json"
        assert summ.schemas[c.schema_id].encoding == "jsonschema"
    assert summ.schemas[topics["/scene"].schema_id].name == "foxglove.SceneUpdate"
    with open(run["path"], "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert {"recorder", "config", "summary", "recording"} <= set(meta)
    cfg = json.loads(meta["config"]["json"])
    assert cfg["run"]["seed"] == SEED and cfg["scenario"]["name"] == "flock"


@pytest.mark.slow
def test_pymcap_cli_doctor_finds_no_errors(run):
    r = subprocess.run([sys.executable, "-m", "pymcap_cli.cli", "doctor", str(run["path"])],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.slow
def test_zero_loss_per_sender(run):
    """Every heartbeat each agent numbered (1..its last) is in the file, through the last one
    the world routed; the recorder's account says no gap and no loss."""
    seqs: dict[int, list[int]] = {}
    for e in Log(run["path"]).messages({"/radio/tx"}):
        d = json.loads(e.data)
        seqs.setdefault(d["id"], []).append(d["seq"])
    said: dict[int, int] = {}                  # what each agent says it sent, last Status
    for e in Log(run["path"]).messages({"/agent/status"}):
        d = json.loads(e.data)
        said[d["id"]] = d["ext"]["sent"]
    routed = {int(k): v for k, v in run["summary"]["radio"]["routed_upto"].items()}
    assert sorted(seqs) == list(range(AGENTS))
    for i, s in seqs.items():
        assert s == list(range(1, len(s) + 1)), f"agent {i}: gaps in heartbeats"
        assert len(s) >= routed[i] > 100
        assert len(s) >= said[i] >= len(s) - 25         # its last report is < 1 s old
    acc = run["summary"]["recording"]
    assert acc["gaps"] == 0 and acc["lost"] == 0 and acc["rejected"] == 0, acc
    for stream, v in acc["streams"].items():
        assert v["gaps"] == 0, (stream, v)
    assert acc["streams"]["/radio/log"]["received"] > 0
    # every delivery the broker counted is named in its log, once
    logged = [(s_, q, d, b) for e in Log(run["path"]).messages({"/radio/log"})
              for s_, q, d, b in zip(*(json.loads(e.data)[k] for k in ("src", "sseq", "dst",
                                                                        "bseq")))]
    assert len(logged) == len(set(logged)) == run["summary"]["radio"]["delivered"] > 0


@pytest.mark.slow
def test_info_reports_the_run(run):
    r = _rec("info", run["path"], "--json")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["complete"] and rep["agents_seen"] == list(range(AGENTS))
    assert rep["liveliness"]["up"] == AGENTS and rep["losses"]["gaps"] == 0
    assert DURATION <= rep["duration_s"] <= DURATION + 30
    assert rep["topics"]["/world/truth"]["rate_hz"] > 5
    assert rep["source"] == "summary section"
    assert rep["radio"]["deliveries_logged"] == rep["radio"]["deliveries_counted"] > 0
    txt = _rec("info", run["path"]).stdout
    assert "Topic information" in txt and "/radio/log" in txt and "0 missing" in txt
    # reading every message gives the same report, only slower
    scan = json.loads(_rec("info", run["path"], "--json", "--scan").stdout)
    assert scan["source"] == "scan" and scan["complete"]
    for key in ("messages", "topics", "agents_seen", "liveliness", "losses", "radio",
                "duration_s", "faults"):
        assert scan[key] == rep[key], key


@pytest.mark.slow
def test_info_on_several_files(run, tmp_path):
    """The README's own glob: complete, killed and missing files in one call; each readable
    one reported (the killed one by scanning), one error line for the missing one."""
    missing = tmp_path / "nope.mcap"
    r = _rec("info", run["path"], run["killed"], missing, "--json")
    assert r.returncode == 2, r.stderr
    reps = json.loads(r.stdout)
    assert [x["path"] for x in reps] == [str(run["path"]), str(run["killed"])]
    assert reps[0]["source"] == "summary section" and reps[0]["complete"]
    assert reps[1]["source"] == "scan" and not reps[1]["complete"]
    assert reps[1]["messages"] == sum(1 for _ in Log(run["killed"]).messages())
    assert f"error: {missing}: no such file" in r.stderr
    txt = _rec("info", run["path"], run["killed"])
    assert txt.returncode == 0 and txt.stdout.count("Files:") == 2
    assert "INCOMPLETE" in txt.stderr


@pytest.mark.slow
def test_info_reads_the_summary_section_only(run, tmp_path, monkeypatch):
    """On a complete file no chunk is read: with the record reader disabled the report is
    the same, and a file whose chunks were damaged after the fact still reports from its
    summary, while --scan finds the damage."""
    from recorder import info as info_mod
    full = info_mod.info(str(run["path"]), scan=True)

    def no_chunks(self):
        raise AssertionError("the summary path read the records")
    monkeypatch.setattr(Log, "records", no_chunks)
    fast = info_mod.info(str(run["path"]))
    assert fast["source"] == "summary section"
    for key in ("messages", "topics", "agents_seen", "losses", "radio"):
        assert fast[key] == full[key], key
    monkeypatch.undo()
    from mcap.reader import make_reader
    with open(run["path"], "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    c = max(chunks, key=lambda x: x.chunk_length)     # its compressed records, not a header
    mid = c.chunk_start_offset + c.chunk_length // 2
    data = bytearray(run["path"].read_bytes())
    data[mid:mid + 64] = bytes(b ^ 0xA5 for b in data[mid:mid + 64])
    broken = tmp_path / "damaged.mcap"
    broken.write_bytes(bytes(data))
    assert info_mod.info(str(broken))["messages"] == full["messages"]
    scan = info_mod.info(str(broken), scan=True)
    assert not scan["complete"] and "DAMAGED" in scan["status"]


def test_info_counts_a_file_whose_account_is_another_format(tmp_path):
    """An account in the metadata that is not this recorder's shape (an older release wrote
    per-topic counts as plain numbers) is not trusted: the file is counted message by
    message instead, and the report says so."""
    from mcap.writer import Writer
    from recorder import info as info_mod
    path = tmp_path / "older.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        ch = w.register_channel("/world/telemetry", "json", w.register_schema("t", "jsonschema", b"{}"))
        for k in range(3):
            w.add_message(ch, log_time=k * 10**9, data=b"{}", publish_time=k * 10**9)
        w.add_metadata("recording", {"messages": "3", "topics": json.dumps({"/world/telemetry": 3}),
                                     "streams": "{}"})
        w.finish()
    rep = info_mod.info(str(path))
    assert rep["source"] == "scan" and rep["messages"] == 3


def _agree_or_named(res: dict) -> dict:
    """Every metric matches, or it names the missing messages it depends on and the
    recorder's own account counts missing messages too."""
    rows = {c["key"]: c for c in res["comparison"]}
    for c in rows.values():
        if not c["match"]:
            assert c["missing"] and res["recorder_missing"] > 0, c
    assert res["missing_total"] == res["recorder_missing"]
    return rows


@pytest.mark.slow
def test_metrics_equal_the_live_summary(run):
    r = _rec("metrics", run["path"], "--json")
    res = json.loads(r.stdout)
    rows = _agree_or_named(res)
    assert r.returncode == (0 if all(c["match"] for c in rows.values()) else 1), r.stderr
    assert res["recorder_missing"] == 0          # test_zero_loss_per_sender: nothing missing
    assert all(c["match"] for c in rows.values())
    for key in ("order_parameter.series", "order_parameter.steady_mean", "radio.mean_degree",
                "radio.sent", "radio.delivered", "radio.deliveries_per_round",
                "radio.connected_fraction", "collisions.agent_agent", "duration_s",
                "agents_alive_end", "honest_order_parameter.series", "robustness.degree_min",
                "avoidance.min_separation"):
        assert key in rows, key
    assert len(rows["order_parameter.series"]["log"]) >= DURATION * 2 - 1
    assert rows["radio.delivered"]["log"] == run["summary"]["radio"]["delivered"] > 0
    assert "radio.range" not in rows and "agents" not in rows      # config echoes, not scores


@pytest.mark.slow
def test_metrics_re_derive_every_stage_of_a_mission(stages):
    """Consensus, coverage, allocation, mapping, avoidance and faults, each from the
    recording alone: every key matches the live summary or names what is missing."""
    r = _rec("metrics", stages["path"], "--json")
    res = json.loads(r.stdout)
    rows = _agree_or_named(res)
    s = stages["summary"]
    assert s["byzantine"]["agents"] == {"2": "fixed"} and s["agents_alive_end"] == 5
    for key in ("consensus.order_parameter", "coverage.fraction", "coverage.series",
                "coverage.floor_s", "allocation.claimed", "allocation.double_assigned",
                "allocation.cost", "allocation.optimal_cost", "allocation.serviced",
                "allocation.service_times_s", "allocation.winner_lists_agree",
                "allocation.cbba_bytes_per_agent_s", "mapping.error", "mapping.per_agent",
                "mapping.bytes_per_agent_s", "avoidance.completed", "avoidance.min_separation",
                "faults.events", "faults.requests", "honest_agents",
                "honest_order_parameter.series", "honest_order_parameter.heading_series",
                "byzantine.heading_shift_rad", "byzantine.onset_s", "radio.delivered",
                "order_parameter.series", "duration_s"):
        assert key in rows, key
    assert len(rows["faults.events"]["log"]) == 2
    assert rows["allocation.converged_s"]["rule"] == "within"
    assert rows["avoidance.min_separation"]["rule"] == "bound"
    assert r.returncode == (0 if all(c["match"] for c in rows.values()) else 1)


@pytest.mark.slow
def test_replay_agent_of_a_mission(stages):
    """A mission agent (CBBA bids, map tiles, ORCA) replayed from its rebuilt radio batches."""
    r = _rec("replay-agent", stages["path"], "--id", 0, "--json")
    rep = json.loads(r.stdout)
    if rep["missing_inputs"]:                    # the bus lost some of its inputs: named
        assert rep["first_divergence"] is None or rep["first_divergence"]["missing_inputs"] \
            or rep["identical"], rep
    else:
        assert r.returncode == 0 and rep["identical"], rep
    assert rep["steps"] >= 0.9 * 14 * 20


@pytest.mark.slow
def test_replay_agent_reproduces_commands_exactly(run):
    for agent in (0, AGENTS - 1):
        r = _rec("replay-agent", run["path"], "--id", agent, "--json")
        rep = json.loads(r.stdout)
        assert r.returncode == 0 and rep["identical"], rep
        assert rep["steps"] == rep["identical_steps"] >= 0.9 * DURATION * 20
        assert rep["missing_inputs"] == 0


@pytest.mark.slow
def test_replay_agent_reports_first_divergence(run):
    """Same inputs, another seed: the heading noise differs from the first decision on."""
    r = _rec("replay-agent", run["path"], "--id", 1, "--agent-arg=--seed=99")
    assert r.returncode == 1
    assert "FIRST DIVERGENCE at step 1 (cmd seq 1" in r.stdout, r.stdout
    assert re.search(r"vx: recorded -?[\d.e-]+, replayed -?[\d.e-]+", r.stdout), r.stdout


@pytest.mark.slow
@pytest.mark.real          # message timing against the recording's: at normal priority
def test_play_is_seen_live_with_original_timing(run):
    """A plain Zenoh router + subscriber; ``play`` connects and republishes truth and
    liveliness under a new run id at four times the speed."""
    RATE = 4
    port = free_port()
    new = f"{run['run']}p"
    keys = Keys(new)
    got: list[tuple[int, int]] = []
    ups: list[str] = []
    lock = threading.Lock()

    def on_truth(s):
        with lock:
            got.append((time.time_ns(), decode(s.payload.to_bytes(), expect=Truth).seq))

    def on_alive(s):
        if s.kind == zenoh.SampleKind.PUT:
            ups.append(str(s.key_expr))
    session = Transport(mode="router", listen=[f"tcp/127.0.0.1:{port}"]).open()
    subs = [session.declare_subscriber(keys.truth, on_truth),
            session.liveliness().declare_subscriber(keys.alive("*"), on_alive)]
    try:
        r = _rec("play", run["path"], "--connect", f"tcp/127.0.0.1:{port}", "--run", new,
                 "--topics", "/world/truth", "/alive", "--rate", RATE, "--start-delay", 1.0)
        assert r.returncode == 0, r.stderr
        time.sleep(0.3)
    finally:
        for s in subs:
            s.undeclare()
        session.close()
    rec = [(e.log_time, json.loads(e.data)["seq"]) for e in
           Log(run["path"]).messages({"/world/truth"})]
    assert [q for _, q in got] == [q for _, q in rec]          # all of them, in order
    assert len(ups) == AGENTS
    # timing: each message's offset from the first, scaled by the rate, within tolerance
    t0g, t0r = got[0][0], rec[0][0]
    errs = sorted(abs((g - t0g) - (r_ - t0r) / RATE) / 1e6 for (g, _), (r_, _) in zip(got, rec))
    span_rec = (rec[-1][0] - rec[0][0]) / RATE / 1e9
    span_got = (got[-1][0] - got[0][0]) / 1e9
    assert abs(span_got - span_rec) <= 0.05 * span_rec + 0.1, (span_got, span_rec)
    assert errs[int(0.95 * (len(errs) - 1))] < 50.0, errs[-10:]


@pytest.mark.slow
def test_play_rebuilds_the_radio_batches(run):
    """``/radio/rx`` is not recorded; ``play`` rebuilds agent 1's batches from radio/tx and
    the broker's log: every one decodes, for agent 1, numbered 1.., packets as logged."""
    port = free_port()
    new = f"{run['run']}x"
    got: list[RadioBatch] = []

    def on_rx(s):
        got.append(decode(s.payload.to_bytes(), expect=RadioBatch))
    session = Transport(mode="router", listen=[f"tcp/127.0.0.1:{port}"]).open()
    sub = session.declare_subscriber(Keys(new).radio_rx(1), on_rx)
    try:
        r = _rec("play", run["path"], "--connect", f"tcp/127.0.0.1:{port}", "--run", new,
                 "--topics", "/radio/rx", "--rate", 8, "--start-delay", 1.0)
        assert r.returncode == 0 and "not rebuilt" not in r.stdout, r.stdout + r.stderr
        time.sleep(0.5)
    finally:
        sub.undeclare()
        session.close()
    logged = [(s_, q) for e in Log(run["path"]).messages({"/radio/log"})
              for s_, q, d in zip(*(json.loads(e.data)[k] for k in ("src", "sseq", "dst")))
              if d == 1]
    assert [b.seq for b in got] == list(range(1, len(got) + 1)) and {b.to for b in got} == {1}
    heard = [(decode(p, expect=Heartbeat).id, decode(p, expect=Heartbeat).seq)
             for b in got for p in b.pk]
    assert heard == logged and len(heard) > 50


@pytest.mark.slow
def test_render_png_and_gif(run):
    png, gif = run["tmp"] / "run.png", run["tmp"] / "run.gif"
    r = _rec("render", run["path"], "-o", png, "--gif", gif, "--fps", "3")
    assert r.returncode == 0, r.stderr
    from PIL import Image
    with Image.open(png) as im:
        assert im.format == "PNG" and im.size[0] > 800 and im.size[1] > 400
        assert len(im.convert("L").getcolors(1 << 16) or []) > 20      # a picture, not a blank
    with Image.open(gif) as im:
        assert im.format == "GIF" and im.n_frames >= DURATION * 3 - 2


@pytest.mark.slow
def test_sigkill_recorder_then_recover(run):
    """The killed recorder's file has no summary; everything up to its last complete chunk
    (<= flush period, 0.5 s) reads back, and ``recover`` makes it a valid file."""
    killed = run["killed"]
    lg = Log(killed)
    n = sum(1 for _ in lg.messages())
    assert not lg.complete and "INCOMPLETE" in lg.status_line()
    truth = [(e.log_time, json.loads(e.data)["seq"]) for e in
             Log(killed).messages({"/world/truth"})]
    assert len(truth) >= run["before"] >= 60
    assert truth[-1][0] >= run["kill_ns"] - 1.0e9     # lost at most the last ~1 s
    # nothing before that point is missing: same truth seqs as the complete recording
    full = [json.loads(e.data)["seq"] for e in Log(run["path"]).messages({"/world/truth"})]
    assert [q for _, q in truth] == [q for q in full if q <= truth[-1][1]]
    fixed = run["tmp"] / "fixed.mcap"
    r = _rec("recover", killed, "-o", fixed)
    assert r.returncode == 0 and f"recovered {n} messages" in r.stdout, r.stdout + r.stderr
    lf = Log(fixed)
    assert sum(1 for _ in lf.messages()) == n and lf.complete and not lf.problem
    r = subprocess.run([sys.executable, "-m", "pymcap_cli.cli", "doctor", str(fixed)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout
    info = json.loads(_rec("info", killed, "--json").stdout)
    assert info["messages"] == n and not info["complete"]


@pytest.mark.slow
def test_corrupt_and_truncated_files_give_clear_errors(run, tmp_path):
    data = run["path"].read_bytes()
    bad = {"missing": None, "empty": b"", "text": b"hello, not mcap\n",
           "magic_only": data[:8], "truncated": data[: len(data) // 3]}
    flipped = bytearray(data)
    mid = len(data) // 2
    flipped[mid:mid + 64] = bytes(b ^ 0x5A for b in flipped[mid:mid + 64])
    bad["flipped"] = bytes(flipped)
    from recorder.__main__ import main
    for name, content in bad.items():
        p = tmp_path / f"{name}.mcap"
        if content is not None:
            p.write_bytes(content)
        for argv in (["info", p], ["metrics", p], ["render", p, "-o", tmp_path / "x.png"],
                     ["replay-agent", p, "--id", "0", "--max-steps", "3"],
                     ["recover", p, "-o", tmp_path / f"{name}-fixed.mcap"]):
            r = _inproc(main, argv)
            assert "Traceback" not in r.stderr, (name, argv, r.stderr)
            if name in ("missing", "empty", "text", "magic_only"):
                assert r.returncode == 2 and r.stderr.startswith("error: "), (name, argv,
                                                                              r.stderr)


class _R:
    def __init__(self, rc, stdout, stderr):
        self.returncode, self.stdout, self.stderr = rc, stdout, stderr


def _inproc(main, argv) -> _R:
    import contextlib
    import io
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main([str(a) for a in argv])
        except Exception:
            import traceback
            traceback.print_exc()
            rc = 99
    return _R(rc, out.getvalue(), err.getvalue())


# ------------------------------------------------------------------ pure pieces, no processes

def test_gap_tracker_counts_skips_restarts_reorders_tails():
    g = GapTracker()
    for q in (1, 2, 3, 6, 7, 5, 1, 2):
        g.observe("/radio/tx", 4, q)
    s = g.streams[("/radio/tx", 4)]
    # 5 came late (not lost), 4 never came; then a restart from 1
    assert (s.gaps, s.restarts, s.reordered, s.received) == (1, 1, 1, 8)
    assert g.total_gaps == 1 and g.by_stream()["/radio/tx"]["senders"] == 1
    assert g.close("/radio/tx", 4, 5) == 3 and g.total_gaps == 4      # 3, 4, 5 after 2
    assert g.close("/radio/tx", 4, 5) == 3 and g.total_gaps == 4      # said once
    # 4 went missing before the restart (counted, no longer named), 3..5 after it
    assert g.describe("/radio/tx") == ["agent 4: seq 3..5 (after the last one seen); 1 more"]
    g.observe("/world/truth", None, 1)
    g.observe("/world/truth", None, 4)
    assert g.describe("/world/truth") == ["seq 2, 3"]


def test_census_reads_final_words_and_absences():
    """Tails from the summary, deliveries against the broker's final account, readings the
    world never sent to an agent it saw go down, one faults sequence over two topics."""
    c = Census()
    t = [0]

    def add(topic, fields, seq=0):
        t[0] += 1
        c.add(topic, t[0], 10, fields, seq)
    add("/world/arena", {"config": {"run": {"rate": 20.0}}})
    for q in (1, 2, 3):
        add("/radio/tx", {"id": 0, "seq": q}, q)
        add("/agent/obs", {"id": 0, "seq": q}, q)
        add("/world/truth", None, q)
    add("/alive", {"agent": 0, "event": "down"})
    add("/alive", {"agent": 0, "event": "up"})
    add("/agent/obs", {"id": 0, "seq": 40}, 40)             # away meanwhile: not missing
    add("/faults/event", {"seq": 2}, 2)                      # the control 1 comes after it
    add("/control/supervisor", {"seq": 1, "origin": "faults"}, 1)
    add("/radio/log", {"src": [0, 0], "seq": 1}, 1)
    add("/radio/stats", {"final": 1, "counters": {"delivered": 5}}, 1)
    add("/world/summary", {"data": {"duration_s": 0.25, "status_seq": {},
                                    "radio": {"routed_upto": {"0": 4}}}})
    c.close()
    d = c.as_dict()
    assert d["streams"]["/radio/tx"]["tail"] == 1                   # seq 4 never recorded
    assert d["streams"]["/world/truth"]["tail"] == 2                # ticks 4, 5 of 0.25 s
    assert d["streams"]["/agent/obs"]["gaps"] == 0
    assert d["streams"]["/faults"] == {"gaps": 0, "tail": 0, "received": 2, "senders": 1,
                                       "restarts": 0, "reordered": 1}
    assert d["radio"] == {"deliveries_logged": 2, "deliveries_counted": 5,
                          "deliveries_unknown": 3}
    assert d["gaps"] == 3 and d["liveliness"] == {"up": 1, "down": 1}


def test_recorded_keys_cover_every_key_but_the_radio_copies():
    """Every key expression ``Keys`` can produce is either recorded (a subscription of
    ``recorded``, or a liveliness token of ``recorded_tokens``) or deliberately left out
    (``unrecorded``, with a reason), never both."""
    import inspect

    import zenoh
    k = Keys("r1")
    produced = {}
    for name, member in inspect.getmembers(Keys):
        if name.startswith("_") or name in ("all", "recorded", "recorded_tokens",
                                            "unrecorded", "agent_id_from"):
            continue
        if isinstance(member, property):
            produced[name] = getattr(k, name)
        elif callable(member):
            produced[name] = getattr(k, name)("7")
    assert len(produced) >= 18, sorted(produced)
    rec = [zenoh.KeyExpr(x) for x in k.recorded + k.recorded_tokens]
    out = [zenoh.KeyExpr(x) for x in k.unrecorded]
    for name, key in produced.items():
        ke = zenoh.KeyExpr(key)
        inside = any(r.includes(ke) for r in rec)
        left = any(o.includes(ke) for o in out)
        assert inside != left, (name, key, inside, left)
        assert key.startswith(k.base + "/")
    assert not any(r.intersects(zenoh.KeyExpr(k.radio_rx(3))) for r in rec)
    assert all(len(why) > 20 for why in k.unrecorded.values())


P3 = ROOT / "tests" / "data" / "protocol3_mission.mcap"       # see tests/data/README.md


def test_a_protocol_3_recording_is_read_by_info_metrics_and_replay():
    """A recording made with protocol 3 (the wire before the compiled structs and the radio
    batch's header): info reads it, every metric re-derived from it matches its live
    summary, and its agents' inputs, rebuilt as today's wire, make a fresh agent core (the
    code replay-agent's lockstep agent runs) decide exactly what was recorded."""
    from agent.__main__ import config_from_argv
    from agent.core import AgentCore
    from mesh.messages import ReplayOut
    from recorder import legacy
    from recorder.info import info
    from recorder.metrics import metrics_from_log
    from recorder.replay import agent_argv, build_steps, compare_step, load_inputs
    rep = info(str(P3), scan=True)
    assert rep["complete"] and rep["agents"] == 3 and rep["messages"] == 1882
    res = metrics_from_log(str(P3))
    res["comparison"] = compare(res["metrics"], res["summary"], res["rules"], res["deps"],
                                res["missing"])
    rows = _agree_or_named(res)
    assert res["missing_total"] == 0 and all(c["match"] for c in rows.values())
    for key in ("allocation.serviced", "allocation.claimed", "coverage.fraction",
                "mapping.error", "consensus.order_parameter", "radio.delivered"):
        assert key in rows, key
    assert rows["allocation.serviced"]["log"] == 2
    for agent in range(3):
        inp = load_inputs(str(P3), agent)
        assert inp["config"].protocol == 3 and 3 in legacy.SAME_AS_TODAY
        steps = build_steps(inp)
        assert len(steps) >= 160 and not any(s["missing"] for s in steps)
        cfg = config_from_argv(agent_argv(inp, agent, "tcp/127.0.0.1:9")[2:])
        core = AgentCore(cfg, wall=lambda: 0.0)        # the heartbeat's t is not compared
        for s in steps:
            st = s["step"]
            assert all(len(decode(b, expect=RadioBatch).src) > 0 for b in st.rx)
            out = core.tick(st.now, [st.obs] if st.obs is not None else [],
                            [st.mission] if st.mission is not None else [],
                            [(st.now, raw) for raw in st.rx], status=bool(st.status))
            bad = compare_step(s, ReplayOut(seq=st.seq, cmd=out.cmd, tx=out.tx))
            assert bad is None, (agent, st.seq, bad)
        assert core.rejections.total == 0


@pytest.mark.slow
def test_replay_agent_of_a_protocol_3_recording():
    """The same through the command line: a fresh agent process in lockstep."""
    r = _rec("replay-agent", P3, "--id", 2, "--json")
    rep = json.loads(r.stdout)
    assert r.returncode == 0 and rep["identical"] and rep["missing_inputs"] == 0, rep
    assert rep["steps"] == rep["identical_steps"] >= 160
    assert _rec("info", P3).returncode == 0 and _rec("metrics", P3).returncode == 0


def test_radio_rebuild_equals_the_brokers_batches(monkeypatch):
    """Drive the broker core itself (loss, delay, jitter, split batches, log messages split
    mid-batch) and rebuild its batches from its broadcasts and its log, fed in the order a
    recording holds them (some broadcasts written after the log entry naming them): every
    batch is exact (each packet's header too) but its flush stamp; a broadcast never recorded is named."""
    import numpy as np

    import world.broker.core as wb
    from world.config import RadioConfig
    from world.radio import RadioModel
    from world.spatial import Snapshot
    monkeypatch.setattr(wb, "LOG_MAX", 37)
    n = 10
    core = wb.BrokerCore(RadioModel(RadioConfig(range=5.0, delay_ms=20, jitter_ms=30), seed=2),
                         n, 0.05, batch_bytes=600)
    pos = np.random.default_rng(5).uniform(0, 8, (n, 2))
    core.snapshot = Snapshot(0.0, list(range(n)), pos, np.zeros_like(pos))
    rec, real = [], []
    t0 = 1000.0
    for tick in range(40):
        now = t0 + tick * 0.05
        for i in range(n):
            hb = Heartbeat(id=i, seq=tick + 1, t=now, x=float(i), y=0.0, vx=0.1, vy=0.2,
                           heading=0.3, ext={"map": bytes([i, tick])})
            core.accept(i, encode(hb), now + 0.001)
            delay = 0.2 if (i, tick) in ((3, 7), (5, 20)) else 0.001   # written late
            if (i, tick) != (6, 30):                                     # never written
                rec.append((int((now + delay) * 1e9), "tx", message_json(hb)))
        for k in range(5):
            f = now + 0.01 * k + 0.002
            real += [decode(d, expect=RadioBatch) for _, d in core.flush(f)]
            rec += [(int(f * 1e9) + 1, "log", message_json(m))
                    for m in core.take_log(f, force=k == 4)]
    for k in range(20):
        f = t0 + 2.5 + 0.01 * k
        real += [decode(d, expect=RadioBatch) for _, d in core.flush(f)]
    rec += [(int(f * 1e9) + 1, "log", message_json(m)) for m in core.take_log(f, force=True)]
    rec.sort(key=lambda x: x[0])
    rb = RadioRebuild()
    got = []
    for ns, what, data in rec:
        got += rb.tx(ns, data) if what == "tx" else rb.log(ns, json.loads(data))
    got += rb.finish()
    by = {(b.to, b.seq): b for b in got}
    assert sorted(by) == sorted((b.to, b.seq) for b in real) and len(got) == len(real)
    missing = stamped = 0
    late_from: set[int] = set()          # receivers from their first batch written late on
    for b in sorted(real, key=lambda x: (x.to, x.seq)):
        g = by[(b.to, b.seq)]
        if {(3, 8), (5, 21)} & set(zip(g.src, g.sseq)):
            late_from.add(b.to)
        written_late = b.to in late_from
        if (6, 31) in zip(g.src, g.sseq):
            assert g.missing == [(6, 31)] and g.data() is None
            missing += 1
            continue
        r = decode(g.data(), expect=RadioBatch)
        assert (r.to, r.seq, r.pk, r.delay) == (b.to, b.seq, b.pk, b.delay)
        assert (r.src, r.sseq, r.sent) == (b.src, b.sseq, b.sent) and len(b.src) == len(b.pk)
        if not written_late:                             # the estimated flush stamp
            assert abs(r.t - b.t) < 0.02
            stamped += 1
    assert missing >= 1 and not rb.log_gaps and stamped > len(real) // 4, (stamped, len(real))


def test_radio_rebuild_flags_batches_next_to_a_missing_log_message():
    rb = RadioRebuild()
    hb = lambda i, q: message_json(Heartbeat(id=i, seq=q, t=1.0, x=0.0, y=0.0, vx=0.0,
                                             vy=0.0, heading=0.0))
    for i in (0, 1):
        rb.tx(1, hb(i, 1))
    log = lambda seq, src, dst, bseq: json.loads(message_json(RadioLog(
        seq=seq, t=2.0, src=src, sseq=[1] * len(src), dst=dst, bseq=bseq,
        delay=[0.0] * len(src))))
    out = rb.log(2, log(1, [0], [1], [1]))
    out += rb.log(3, log(3, [1, 0], [0, 2], [1, 1]))       # log message 2 never recorded
    out += rb.finish()
    assert rb.log_gaps == [(0, 2)]
    assert [(b.to, b.seq, b.uncertain) for b in out] == [(1, 1, True), (0, 1, True),
                                                          (2, 1, False)]


def test_wire_json_round_trip_is_byte_exact():
    msgs = [Heartbeat(id=3, seq=9, t=1.5e9, x=1.25, y=-2.0, vx=0.1, vy=0.2, heading=0.3,
                      ext={"cbba": {"bids": [1, 2.5]}, "blob": b"\x00\xff"}),
            Obs(id=1, seq=2, t=1.7e9, sim_t=0.05, x=1.0, y=2.0, vx=0.0, vy=0.0,
                scan=[1.0, 2.5, 3.0], scan_range=5.0, n=5),
            Cmd(id=1, seq=2, t=1.7e9, vx=0.3, vy=-0.4, obs_seq=2, rx_n=7),
            Mission(id=0, mode="flock", arena=[40.0, 40.0], obstacles=[], goal=None,
                    radius=0.25, vmax=0.5, params=resolve_mode("flock", {"eta": 0.3})),
            Truth(seq=1, t=1.0, sim_t=0.05, ids=[0, 1], x=[1.0, 2.0], y=[1.0, 2.0],
                  vx=[0.1, 0.2], vy=[0.0, 0.1], hits_aa=1),
            ReplayStep(seq=1, now=2.0, obs=b"\x81\xa1k", mission=None, rx=[b"ab", b""])]
    for m in msgs:
        assert to_wire(from_json(message_json(m))) == encode(m), type(m).__name__


def test_family_and_key_for_invert_each_other():
    pre = "swarm/r1"
    for key, fam in (("swarm/r1/agent/3/obs", ("/agent/obs", 3)),
                     ("swarm/r1/radio/tx/12", ("/radio/tx", 12)),
                     ("swarm/r1/radio/log", ("/radio/log", None)),
                     ("swarm/r1/world/truth", ("/world/truth", None))):
        topic, ident, rest = family(key, pre)
        assert (topic, ident) == fam
        d = {"id": ident} if ident is not None else {}
        assert key_for(topic, d) == rest.strip("/")


def test_scene_update_has_agents_and_heard_links_and_the_arena_apart():
    arena = {"size": [10.0, 8.0], "obstacles": [[[1, 1], [2, 1], [2, 2]]], "radio_range": 3.0,
             "radius": 0.25}
    # the log says 0 -> 1, 1 -> 0 and 2 -> 5 (5 is not in this truth): one link to draw
    links = heard_pairs([[0, 1], [2]], [[1, 0], [5]])
    assert links == [(0, 1), (2, 5)]
    upd = scene_update(5.25, {"ids": [0, 1, 2], "x": [1.0, 2.0, 9.0], "y": [1.0, 1.0, 7.0],
                              "vx": [1.0, 0.0, 0.0], "vy": [0.0, 1.0, 0.0]}, arena, links=links)
    ents = {e["id"]: e for e in upd["entities"]}
    assert set(ents) == {"agents"}              # the static arena is its own topic, sent once
    assert len(arena_update(5.0, arena)["entities"][0]["lines"]) == 2
    ag = ents["agents"]
    assert len(ag["spheres"]) == 3 and len(ag["arrows"]) == 3
    assert ag["spheres"][0]["color"] != ag["spheres"][1]["color"]      # one colour per agent
    assert len(ag["lines"][0]["points"]) == 2
    assert ag["timestamp"] == {"sec": 5, "nsec": 250_000_000}
    assert scene_update(5.25, {"ids": [0], "x": [1.0], "y": [1.0], "vx": [0.0], "vy": [0.0]},
                        arena)["entities"][0]["lines"] == []


def test_compare_flags_mismatches_by_rule_and_names_missing_messages():
    rows = compare({"radio": {"sent": 10, "mean_degree": 2.0004}, "x": [1, 2], "a": {"t": 4.6},
                    "m": {"sep": 0.5}, "n": 3},
                   {"radio": {"sent": 11, "mean_degree": 2.0}, "x": [1, 2], "a": {"t": 4.65},
                    "m": {"sep": 0.49}, "n": 2},
                   rules={"a.t": ("within", 0.11), "m.sep": ("bound", 1e-3)},
                   deps={"radio": {"/radio/tx"}, "radio.sent": {"/radio/tx"}},
                   missing={"/radio/tx": ["agent 3: seq 7"]})
    got = {r["key"]: r["match"] for r in rows}
    assert got == {"radio.sent": False, "radio.mean_degree": True, "x": True, "a.t": True,
                   "m.sep": True, "n": False}
    by = {r["key"]: r for r in rows}
    assert by["radio.sent"]["missing"] == ["radio/tx: agent 3: seq 7"]
    assert by["n"]["missing"] == []                       # a mismatch nothing explains
    assert not compare({"m": {"sep": 0.5}}, {"m": {"sep": 0.52}},
                       rules={"m.sep": ("bound", 1e-3)})[0]["match"]


def test_mcap_log_keeps_messages_exactly_and_rejects_raw(tmp_path):
    from recorder.record import McapLog
    path = tmp_path / "unit.mcap"
    m = McapLog(path, "u1")
    hb = Heartbeat(id=3, seq=1, t=100.0, x=1.0, y=2.0, vx=0.0, vy=0.0, heading=0.5)
    spoof = Cmd(id=5, seq=1, t=100.0, vx=0.1, vy=0.0)
    nan = Cmd(id=2, seq=2, t=100.0, vx=float("nan"), vy=0.0)
    truth = Truth(seq=1, t=100.0, sim_t=0.05, ids=[3], x=[1.0], y=[2.0], vx=[0.1], vy=[0.0])
    m.write(1_000, "swarm/u1/radio/tx/3", encode(hb))
    m.write(2_000, "swarm/u1/agent/2/cmd", encode(spoof))
    m.write(3_000, "swarm/u1/agent/2/cmd", b"\x93garbage")
    m.write(4_000, "swarm/u1/agent/2/cmd", encode(nan))
    m.write(5_000, "swarm/u1/world/truth", encode(truth))
    m.write(6_000, "swarm/u1/radio/tx/3", encode(msgspec.structs.replace(hb, seq=4)))
    acc = m.finish(lost=0)
    assert acc["rejected_by_reason"] == {"malformed": 1, "nonfinite": 1}
    assert acc["gaps"] == 2 and acc["streams"]["/radio/tx"]["gaps"] == 2
    assert acc["topics"]["/raw"]["messages"] == 2 and acc["agents_seen"] == [2, 3]
    lg = Log(path)
    got = [(e.topic, e.log_time, e.sequence, e.json()) for e in lg.messages()]
    assert lg.complete and not lg.problem
    topics = [t for t, *_ in got]
    assert topics == ["/radio/tx", "/agent/cmd", "/raw", "/raw", "/world/truth", "/scene",
                      "/radio/tx"]
    assert to_wire(got[0][3]) == encode(hb) and got[0][2] == 1
    assert got[1][3]["key_id"] == 2 and key_for("/agent/cmd", got[1][3]) == "agent/2/cmd"
    assert {got[2][3]["reason"], got[3][3]["reason"]} == {"malformed", "nonfinite"}
    assert lg.meta_json("recording", "gaps") == 2


def test_fast_writer_writes_what_the_stock_writer_writes():
    import io
    import random

    from mcap.writer import CompressionType, Writer

    from recorder.fastwrite import FastWriter

    def make(cls):
        buf = io.BytesIO()
        w = cls(buf, compression=CompressionType.ZSTD, chunk_size=4096)
        w.start(profile="", library="t")
        sid = w.register_schema("s", "jsonschema", b"{}")
        chans = [w.register_channel(t, "json", sid) for t in ("/a", "/b", "/c")]
        r = random.Random(7)
        for i in range(3000):
            w.add_message(r.choice(chans), log_time=10_000 + 7 * i - (50 if i % 9 == 0 else 0),
                          data=r.randbytes(r.randrange(0, 80)), publish_time=i, sequence=i)
            if i % 701 == 0:
                w.flush()
        w.finish()
        return buf.getvalue(), w
    stock, _ = make(Writer)
    fast, w = make(FastWriter)
    assert w.fast and fast == stock
