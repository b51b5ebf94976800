"""The recorder, for real: one recorded swarm run (world + agents + recorder processes, secure
bus, default record path) read back, re-scored, replayed, played and drawn; a second recorder
on the same run SIGKILLed mid-run and recovered. Plus pure tests of the pieces."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time

import pytest
import zenoh

from mesh.codec import decode, encode
from mesh.keys import Keys
from mesh.messages import Cmd, Heartbeat, Mission, Obs, ReplayStep, Truth
from mesh.transport import Transport
from recorder.gaps import GapTracker
from recorder.logfile import Log, LogError
from recorder.metrics import compare
from recorder.play import key_for
from recorder.scene import scene_update
from recorder.wire import family, from_json, message_json, to_wire
from tests.conftest import ROOT, Procs, free_port, load_summary

AGENTS = 5
DURATION = 8.0
SEED = 3


def _rec(*args, timeout=120, cwd=ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "recorder", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)


def _truths(path) -> int:
    try:
        return sum(1 for _ in Log(path).messages({"/world/truth"}))
    except LogError:
        return 0


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """One recorded run (default path under runs/ of the world's cwd), and a second recorder
    on the same run that is SIGKILLed about 3 s into it."""
    tmp = tmp_path_factory.mktemp("recorder")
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
                             "--credentials-dir", str(creds)], name="world", cwd=tmp)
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
        yield {"tmp": tmp, "path": path, "rel": m.group(1), "out": out, "run": rid,
               "summary": load_summary(summary), "killed": killed, "before": before,
               "kill_ns": kill_ns}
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
    assert counts["/radio/rx"] > counts["/radio/tx"]          # agents hear each other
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


@pytest.mark.slow
def test_info_reports_the_run(run):
    r = _rec("info", run["path"], "--json")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["complete"] and rep["agents_seen"] == list(range(AGENTS))
    assert rep["liveliness"]["up"] == AGENTS and rep["losses"]["gaps"] == 0
    assert DURATION <= rep["duration_s"] <= DURATION + 30
    assert rep["topics"]["/world/truth"]["rate_hz"] > 5
    txt = _rec("info", run["path"]).stdout
    assert "Topic information" in txt and "/radio/rx" in txt and "0 sequence gaps" in txt


@pytest.mark.slow
def test_metrics_equal_the_live_summary(run):
    r = _rec("metrics", run["path"], "--json")
    assert r.returncode == 0, r.stdout + r.stderr
    rows = {c["key"]: c for c in json.loads(r.stdout)["comparison"]}
    bad = [c for c in rows.values() if not c["match"]]
    assert not bad, bad
    for key in ("order_parameter.series", "order_parameter.steady_mean", "radio.mean_degree",
                "radio.sent", "radio.delivered", "radio.deliveries_per_round",
                "radio.connected_fraction", "collisions.agent_agent", "duration_s",
                "agents_alive_end"):
        assert key in rows, key
    assert len(rows["order_parameter.series"]["log"]) >= DURATION * 2 - 1
    assert rows["radio.delivered"]["log"] == run["summary"]["radio"]["delivered"] > 0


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

def test_gap_tracker_counts_skips_restarts_reorders():
    g = GapTracker()
    for q in (1, 2, 3, 6, 7, 5, 1, 2):
        g.observe("/radio/tx", 4, q)
    s = g.streams[("/radio/tx", 4)]
    assert (s.gaps, s.restarts, s.reordered, s.received) == (2, 1, 1, 8)
    assert g.total_gaps == 2 and g.by_stream()["/radio/tx"]["senders"] == 1


def test_wire_json_round_trip_is_byte_exact():
    msgs = [Heartbeat(id=3, seq=9, t=1.5e9, x=1.25, y=-2.0, vx=0.1, vy=0.2, heading=0.3,
                      ext={"cbba": {"bids": [1, 2.5]}, "blob": b"\x00\xff"}),
            Obs(id=1, seq=2, t=1.7e9, sim_t=0.05, x=1.0, y=2.0, vx=0.0, vy=0.0,
                scan=[1.0, 2.5, 3.0], scan_range=5.0, n=5),
            Cmd(id=1, seq=2, t=1.7e9, vx=0.3, vy=-0.4, obs_seq=2, rx_n=7),
            Mission(id=0, mode="flock", arena=[40.0, 40.0], obstacles=[], goal=None,
                    radius=0.25, vmax=0.5, params={"eta": 0.3}),
            Truth(seq=1, t=1.0, sim_t=0.05, ids=[0, 1], x=[1.0, 2.0], y=[1.0, 2.0],
                  vx=[0.1, 0.2], vy=[0.0, 0.1], hits_aa=1),
            ReplayStep(seq=1, now=2.0, obs=b"\x81\xa1k", mission=None, rx=[b"ab", b""])]
    for m in msgs:
        assert to_wire(from_json(message_json(m))) == encode(m), type(m).__name__


def test_family_and_key_for_invert_each_other():
    pre = "swarm/r1"
    for key, fam in (("swarm/r1/agent/3/obs", ("/agent/obs", 3)),
                     ("swarm/r1/radio/rx/12", ("/radio/rx", 12)),
                     ("swarm/r1/world/truth", ("/world/truth", None))):
        topic, ident, rest = family(key, pre)
        assert (topic, ident) == fam
        d = {"receiver": ident} if topic == "/radio/rx" else ({"id": ident} if ident is not None
                                                              else {})
        assert key_for(topic, d) == rest.strip("/")


def test_scene_update_has_arena_agents_and_links():
    arena = {"size": [10.0, 8.0], "obstacles": [[[1, 1], [2, 1], [2, 2]]], "radio_range": 3.0,
             "radius": 0.25}
    upd = scene_update(5.25, {"ids": [0, 1, 2], "x": [1.0, 2.0, 9.0], "y": [1.0, 1.0, 7.0],
                              "vx": [1.0, 0.0, 0.0], "vy": [0.0, 1.0, 0.0]}, arena)
    ents = {e["id"]: e for e in upd["entities"]}
    assert len(ents["arena"]["lines"]) == 2
    ag = ents["agents"]
    assert len(ag["spheres"]) == 3 and len(ag["arrows"]) == 3
    assert len(ag["lines"][0]["points"]) == 2            # one link: agents 0-1 within 3 m
    assert ag["timestamp"] == {"sec": 5, "nsec": 250_000_000}


def test_compare_flags_mismatches():
    rows = compare({"radio": {"sent": 10, "mean_degree": 2.0004}, "x": [1, 2]},
                   {"radio": {"sent": 11, "mean_degree": 2.0}, "x": [1, 2]})
    got = {r["key"]: r["match"] for r in rows}
    assert got == {"radio.sent": False, "radio.mean_degree": True, "x": True}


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
    m.write(6_000, "swarm/u1/radio/tx/3", encode(Heartbeat(**{**vars(hb), "seq": 4})))
    acc = m.finish(lost=0)
    assert acc["rejected_by_reason"] == {"malformed": 1, "nonfinite": 1}
    assert acc["gaps"] == 2 and acc["streams"]["/radio/tx"]["gaps"] == 2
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
