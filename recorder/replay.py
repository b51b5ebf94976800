"""``replay-agent FILE --id I``: feed a fresh agent process exactly the inputs agent I took in
the recorded run, tick by tick, and compare what it decides with what was recorded.

Every recorded ``Cmd`` says what its decision was based on: ``t`` (the tick's clock),
``obs_seq`` (the sensor reading) and ``rx_n`` (radio packets taken from the inbox so far).
Agent I's radio input is rebuilt from the recording (``recorder/radio.py``: its batches from
the broker's ``radio/log``, their packets from ``radio/tx``). So decision k is replayed as
one ``ReplayStep``: clock = that ``t``, the Obs with ``obs_seq`` if it is new, the rebuilt
batches that bring the packets taken to ``rx_n(k)`` (an agent takes whole batches, so each
decision's count falls on a batch boundary; where it does not, a batch is missing on one
side and the step says so), the missions recorded since the previous decision, and
``status`` when the agent also reported in that tick. A fresh ``python -m agent --lockstep``
(same id, run, seed, rate and recorded agent flags, on a private router of ours) answers each
step with its Cmd and Heartbeat bytes; they must equal the recorded ones field by field
(the Heartbeat's ``t`` is the sender's wall clock and is not compared). The first step that
differs is reported with what differed and which inputs it had; an input the recording
lacks (a gap) is named, since it explains a divergence.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time

from mesh.codec import CodecError, decode, encode
from mesh.keys import Keys
from mesh.messages import Cmd, Heartbeat, ReplayOut, ReplayStep
from mesh.transport import Transport
from recorder import legacy
from recorder.logfile import Log, LogError
from recorder.radio import RadioRebuild
from recorder.wire import from_json, to_wire

HB_IGNORE = ("t",)          # wall clock of the sender


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def load_inputs(path: str, agent: int) -> dict:
    """Everything agent ``agent`` received and produced, from the recording (a protocol 2
    recording's missions rewritten into today's wire, recorder/legacy.py)."""
    log = Log(path)
    missions: list[tuple[int, dict]] = []
    obs: dict[int, bytes] = {}
    radio = RadioRebuild(receivers={agent})
    batches = []
    cmds: list[dict] = []
    txs: dict[int, dict] = {}
    status_t: set[float] = set()
    config = None
    want = {"/agent/mission", "/agent/obs", "/radio/log", "/agent/cmd", "/radio/tx",
            "/agent/status", "/world/arena"}
    for e in log.messages(want):
        t = e.topic
        if t == "/radio/log":
            batches += radio.log(e.log_time, json.loads(e.data))
            continue
        if t == "/world/arena":
            if config is None:
                config = json.loads(e.data).get("config") or {}
            continue
        if t == "/radio/tx":
            batches += radio.tx(e.log_time, e.data)
        d = json.loads(e.data)
        if d.get("id") != agent:
            continue
        if t == "/agent/obs":
            obs[d["seq"]] = to_wire(from_json(e.data))
        elif t == "/agent/mission":
            missions.append((e.log_time, from_json(e.data)))
        elif t == "/agent/cmd":
            d["_log_time"] = e.log_time
            cmds.append(d)
        elif t == "/radio/tx":
            txs[d["seq"]] = d
        elif t == "/agent/status":
            status_t.add(d["t"])
    batches += radio.finish()
    if config is None:
        raise LogError(f"{path}: no world/arena in the recording: the run's config (seed, "
                       f"rate, agent flags) is unknown")
    try:
        cfg = legacy.run_config(config)
    except CodecError as e:
        raise LogError(f"{path}: the recorded world/arena config does not parse: {e}") from None
    old = legacy.is_legacy(config)
    missions = [(ns, to_wire(legacy.mission(m) if old else legacy.fill_mission(m))) for ns, m in missions]
    if not cmds:
        raise LogError(f"{path}: agent {agent} made no recorded decision (no /agent/cmd with "
                       f"id {agent}); agents in this file: see `python -m recorder info`")
    cmds.sort(key=lambda c: c["seq"])
    batches.sort(key=lambda b: (b.instance, b.seq))
    run = (log.metadata.get("recorder") or {}).get("run") or cfg.run.run
    return {"missions": missions, "obs": obs, "batches": batches, "cmds": cmds, "txs": txs,
            "status_t": status_t, "config": cfg, "run": run,
            "log_gaps": radio.log_gaps, "complete": log.complete and not log.problem}


def _batch_notes(b, prev) -> list[str]:
    """What is known to be wrong with one rebuilt batch (and the gap before it)."""
    notes = []
    if prev is not None and b.instance == prev.instance and b.seq > prev.seq + 1:
        notes.append(f"radio batches {prev.seq + 1}..{b.seq - 1} to agent {b.to} are in no "
                     f"recorded radio/log message")
    if b.missing:
        notes.append(f"radio batch {b.seq}: packets {b.missing[:5]} (sender, seq) are not in "
                     f"the recorded radio/tx")
    if b.uncertain:
        notes.append(f"radio batch {b.seq} is next to a missing radio/log message: it may "
                     f"lack packets")
    return notes


def build_steps(inp: dict, max_steps: int | None = None) -> list[dict]:
    """One step per recorded decision: the ReplayStep and what it should produce."""
    steps = []
    prev_obs = None
    mi = 0
    missions = inp["missions"]
    batches = inp["batches"]
    bi, taken = 0, 0                # batches fed so far, and their packets
    off = False                     # the packet counts disagree (said once)
    for k, c in enumerate(inp["cmds"]):
        if max_steps is not None and k >= max_steps:
            break
        missing = []
        if k and c["seq"] != inp["cmds"][k - 1]["seq"] + 1:
            missing.append(f"decisions {inp['cmds'][k - 1]['seq'] + 1}..{c['seq'] - 1} are not "
                           f"in the recording: their inputs cannot be fed")
        obs = None
        if c["obs_seq"] != prev_obs:
            obs = inp["obs"].get(c["obs_seq"])
            if obs is None:
                missing.append(f"obs seq {c['obs_seq']} is not in the recording")
        mission = None          # the newest mission recorded since the previous decision
        while mi < len(missions) and missions[mi][0] <= c["_log_time"]:
            mission = missions[mi][1]
            mi += 1
        if not steps and mission is None and missions:
            mission, mi = missions[0][1], 1
        rx = []
        while bi < len(batches) and taken + batches[bi].packets <= c["rx_n"]:
            b = batches[bi]
            missing += _batch_notes(b, batches[bi - 1] if bi else None)
            data = b.data()
            if data is not None:
                rx.append(data)
            taken += b.packets
            bi += 1
        if taken != c["rx_n"] and not off:
            off = True              # said once, where the counts part
            nxt = batches[bi].packets if bi < len(batches) else None
            missing.append(f"the agent had taken {c['rx_n']} radio packets by this decision; "
                           f"the rebuilt batches give {taken}" +
                           (f" (the next has {nxt})" if nxt is not None else
                            " (no more in the log)") +
                           ": a batch it got is not in the log, or one in the log never "
                           "reached it")
        elif taken == c["rx_n"]:
            off = False
        step = ReplayStep(seq=k + 1, now=c["t"], obs=obs, mission=mission, rx=rx,
                          status=int(c["t"] in inp["status_t"]))
        expect_tx = inp["txs"].get(c["seq"])
        steps.append({"step": step, "cmd": c, "tx": expect_tx, "missing": missing})
        prev_obs = c["obs_seq"]
    return steps


def _fields(msg) -> dict:
    return {f: getattr(msg, f) for f in msg.FIELDS}


def _diff(got: dict, want: dict, ignore=()) -> dict:
    return {k: {"recorded": want.get(k), "replayed": got.get(k)} for k in set(got) | set(want)
            if k not in ignore and not k.startswith("_") and k != "k"
            and got.get(k) != want.get(k)}


def compare_step(s: dict, out: ReplayOut | None) -> dict | None:
    """None if the replayed outputs equal the recorded ones, else what differs."""
    if out is None:
        return {"what": "no answer from the replayed agent"}
    want_cmd = {f: s["cmd"][f] for f in Cmd.FIELDS if f in s["cmd"]}
    if out.cmd is None:
        return {"what": "the replayed agent made no decision", "recorded_cmd": want_cmd}
    try:
        got_cmd = _fields(decode(out.cmd, expect=Cmd))
    except CodecError as e:
        return {"what": f"replayed cmd does not decode: {e}"}
    d = _diff(got_cmd, want_cmd)
    if d:
        return {"what": "cmd differs", "fields": d}
    if s["tx"] is not None:
        if out.tx is None:
            return {"what": "the replayed agent sent no radio packet"}
        got_tx = _fields(decode(out.tx, expect=Heartbeat))
        want_tx = {f: s["tx"][f] for f in Heartbeat.FIELDS if f in s["tx"]}
        d = _diff(got_tx, from_json(json.dumps(want_tx).encode()), ignore=HB_IGNORE)
        if d:
            return {"what": "radio heartbeat differs", "fields": d}
    return None


def agent_argv(inp: dict, agent: int, endpoint: str) -> list[str]:
    run_cfg = inp["config"].run             # the seed, rate and agent flags of the run
    argv = ["-m", "agent", "--id", str(agent), "--connect", endpoint, "--run", inp["run"],
            "--seed", str(run_cfg.seed), "--rate", str(run_cfg.rate), "--lockstep"]
    return argv + [str(a) for a in run_cfg.agent_args]


def replay_agent(path: str, agent: int, max_steps: int | None = None,
                 timeout: float = 10.0, python: str | None = None,
                 extra_args: list[str] | None = None) -> dict:
    """``extra_args`` are appended to the agent's flags (e.g. ``--seed 1`` to see a
    replay diverge on purpose)."""
    inp = load_inputs(path, agent)
    steps = build_steps(inp, max_steps)
    keys = Keys(inp["run"])
    port = _free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    session = Transport(mode="router", listen=[endpoint]).open()
    argv = [python or sys.executable] + agent_argv(inp, agent, endpoint) + list(extra_args or [])
    proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, start_new_session=True)
    first = None
    identical = 0
    t0 = time.monotonic()
    try:
        _wait_ready(session, keys, agent, proc, timeout * 3)
        for s in steps:
            out = _ask(session, keys.replay_step(agent), s["step"], timeout)
            bad = compare_step(s, out)
            if bad is None:
                identical += 1
                continue
            if first is None:
                st = s["step"]
                first = {"step": st.seq, "cmd_seq": s["cmd"]["seq"], "t": st.now, **bad,
                         "inputs": {"obs_seq": s["cmd"]["obs_seq"] if st.obs else None,
                                    "rx_batches": len(st.rx), "mission": st.mission is not None,
                                    "status": bool(st.status)},
                         "missing_inputs": s["missing"]}
                break
    finally:
        _stop(proc)
        session.close()
    err = proc.stderr.read().decode(errors="replace")[-2000:] if proc.stderr else ""
    missing = [m for s in steps for m in s["missing"]]
    return {"file": str(path), "agent": agent, "run": inp["run"], "steps": len(steps),
            "recorded_decisions": len(inp["cmds"]), "identical_steps": identical,
            "identical": first is None and identical == len(steps) and len(steps) > 0,
            "first_divergence": first, "missing_inputs": len(missing),
            "wall_s": round(time.monotonic() - t0, 3),
            "agent_stderr": err if first is not None else ""}


def _wait_ready(session, keys: Keys, agent: int, proc, timeout: float) -> None:
    """Until the lockstep agent's queryable answers (an empty step is rejected, harmlessly)."""
    deadline = time.monotonic() + timeout
    key = keys.replay_step(agent)
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise LogError(f"the replayed agent exited with code {proc.returncode}: "
                           + proc.stderr.read().decode(errors="replace")[-800:])
        for reply in session.get(key, payload=b"", timeout=0.5):
            return                  # any reply, ok or err, means the queryable is there
        time.sleep(0.1)
    raise LogError(f"the replayed agent did not come up within {timeout:.0f} s")


def _ask(session, key: str, step: ReplayStep, timeout: float) -> ReplayOut | None:
    for reply in session.get(key, payload=encode(step), timeout=timeout):
        if reply.ok is None:
            continue
        try:
            return decode(reply.ok.payload.to_bytes(), expect=ReplayOut)
        except CodecError:
            return None
    return None


def _stop(proc) -> None:
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5)


def print_report(r: dict, out=sys.stdout) -> None:
    w = out.write
    w(f"replayed agent {r['agent']} of run {r['run']}: {r['identical_steps']}/{r['steps']} "
      f"decisions identical ({r['wall_s']:.1f} s)\n")
    if r["missing_inputs"]:
        w(f"note: {r['missing_inputs']} inputs are missing from the recording (gaps)\n")
    if r["identical"]:
        w("IDENTICAL: every command and radio packet reproduced exactly\n")
        return
    f = r["first_divergence"]
    if f is None:
        w("no steps to replay\n")
        return
    w(f"FIRST DIVERGENCE at step {f['step']} (cmd seq {f['cmd_seq']}, t={f['t']:.6f}): "
      f"{f['what']}\n")
    for k, v in (f.get("fields") or {}).items():
        w(f"  {k}: recorded {v['recorded']!r}, replayed {v['replayed']!r}\n")
    w(f"  inputs of that step: {json.dumps(f['inputs'])}\n")
    for m in f.get("missing_inputs") or []:
        w(f"  missing input: {m}\n")
