"""Bad input to every entry point: what it must give back is one line on stderr naming what
was wrong, exit status 2, never a traceback.

Most cases drive the entry point's ``main`` in this process exactly as ``python -m X`` does
(``sys.argv`` set, ``sys.exit(cli.run_main(main))``'s status taken, stdout and stderr
captured at the file descriptors), and check that the call left the process as it found it
(signal handlers, logging, environment, threads, working directory). One real launch per
entry point family (world, agent, recorder, faults, compose, learn) keeps the process path
itself covered: ``python -m X`` resolves to that main, its exit status, nothing but the one
line on stderr.
"""

from __future__ import annotations

import importlib
import logging
import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from mesh import cli
from mesh.cli import version
from mesh.params import MODES
from tests.conftest import free_port

ROOT = Path(__file__).resolve().parent.parent


def run(module: str, *args, timeout: float = 60.0) -> subprocess.CompletedProcess:
    """A real ``python -m module args...``."""
    return subprocess.run([sys.executable, "-m", module, *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, stdin=subprocess.DEVNULL,
                          timeout=timeout)


@dataclass
class Ran:
    returncode: int
    stdout: str
    stderr: str


def _process_state() -> tuple:
    root = logging.getLogger()
    return ({s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)},
            list(root.handlers), root.level, dict(os.environ), os.getcwd())


def _threads() -> set:
    return {t.ident for t in threading.enumerate()}


@pytest.fixture
def call(capfd, monkeypatch):
    """``call(module, *args)``: ``module.__main__.main`` run in-process the way ``python -m
    module args...`` runs it; returns its exit status and what it wrote."""
    monkeypatch.chdir(ROOT)

    def _call(module: str, *args) -> Ran:
        before, threads = _process_state(), _threads()  # importing it is checked too
        main = importlib.import_module(f"{module}.__main__").main
        monkeypatch.setattr(sys, "argv", [str(ROOT / module / "__main__.py"), *map(str, args)])
        capfd.readouterr()
        try:
            code = cli.run_main(main)          # what sys.exit() is given
        except SystemExit as e:                # argparse: --help, --version, usage errors
            code = e.code
        out, err = capfd.readouterr()
        assert _process_state() == before, "the entry point changed the process's state"
        assert not _threads() - threads, "the entry point left a thread running"
        return Ran(0 if code is None else code, out, err)
    return _call


def assert_refused(r, *words: str, code: int = 2) -> str:
    err = r.stderr
    assert "Traceback" not in err, err
    assert r.returncode == code, (r.returncode, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    for w in words:
        assert w.lower() in lines[0].lower(), (w, lines[0])
    return lines[0]


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("bad")
    f = {"bad_toml": d / "bad.toml", "big": d / "big.toml", "typo": d / "typo.toml",
         "empty": d / "empty.cred", "not_npz": d / "p.npz", "zip_npz": d / "z.npz",
         "bad_plan": d / "plan.toml", "not_mcap": d / "a.mcap", "velocity_npz": d / "v.npz"}
    f["bad_toml"].write_text('name = "x"\narena = [40, 40\nmode = "flock"\n')
    f["big"].write_text('name = "x"\narena = "big"\n')
    f["typo"].write_text('name = "x"\nmode = "flock"\n[params]\netaa = 0.1\n')
    f["empty"].write_text("")
    f["not_npz"].write_text("not a zip")
    import zipfile
    with zipfile.ZipFile(f["zip_npz"], "w") as z:
        z.writestr("other.npy", b"")
    f["bad_plan"].write_text('[[fault]]\nkind = "crash"\nat = "soon"\n')
    f["not_mcap"].write_text("hello")
    import json
    import numpy as np
    # a velocity actor's export (the learned control before the dispatcher): not flown any more
    head = json.dumps({"format": "swarm-mesh-actor/1", "obs_dim": 66}).encode()
    np.savez(f["velocity_npz"], header=np.frombuffer(head, dtype=np.uint8),
             **{"l0.w": np.zeros((66, 4))})
    return f


# ------------------------------------------------------------------ world: files
@pytest.mark.parametrize("case, words", [
    ("bad_toml", ("not valid toml", "bad.toml", "line")),
    ("big", ("arena", "[width, height]", "'big'")),
    ("typo", ("unknown parameter 'etaa'", "known here", "eta")),
])
def test_world_bad_scenario_file(call, files, case, words):
    assert_refused(call("world", "--scenario", files[case]), *words)


def test_world_missing_scenario_file_is_no_such_file(call):
    line = assert_refused(call("world", "--scenario", "/no/such.toml"), "/no/such.toml",
                          "no such file")
    assert "unknown scenario" not in line


def test_world_unknown_scenario_name_lists_the_known(call):
    assert_refused(call("world", "--scenario", "nosuch"), "unknown scenario", "mission", "flock")


# ------------------------------------------------------------------ world: values
@pytest.mark.parametrize("flag, value, words", [
    ("--radio-range", "-1", ("--radio-range", "> 0")),
    ("--radio-loss", "1.5", ("--radio-loss", "[0, 1]")),
    ("--radio-edge-loss", "-0.1", ("--radio-edge-loss", "[0, 1]")),
    ("--radio-delay-ms", "-1", ("--radio-delay-ms", ">= 0")),
    ("--radio-jitter-ms", "-2", ("--radio-jitter-ms", ">= 0")),
    ("--duration", "-5", ("--duration", "> 0")),
    ("--eta", "-0.5", ("--eta", ">= 0")),
    ("--agents", "0", ("--agents", ">= 1")),
    ("--start-timeout", "0", ("--start-timeout", "> 0")),
    ("--rate", "0", ("--rate", "> 0")),
    ("--rate", "nan", ("--rate", "finite")),
    ("--rate", "fast", ("--rate", "not a number")),
])
def test_world_refuses_bad_values_at_parse_time(call, flag, value, words):
    assert_refused(call("world", flag, value, "--no-record"), *words)


def test_world_unknown_mode_names_the_known(call):
    line = assert_refused(call("world", "--mode", "nosuch"), "--mode", "nosuch")
    for m in MODES:
        assert repr(m) in line


def test_mode_names_in_mesh_are_the_agent_registry():
    from agent.registry import MODES as REGISTRY
    assert set(MODES) == set(REGISTRY)


@pytest.mark.parametrize("flag, case, words", [
    ("--policy", None, ("--policy", "no such file")),
    ("--policy", "not_npz", ("--policy", "not an .npz")),
    ("--policy", "zip_npz", ("--policy", "not an exported policy")),
    ("--policy", "velocity_npz", ("--policy", "not a learned dispatcher", "swarm-mesh-actor/1")),
    ("--chaos", None, ("--chaos", "no such file")),
    ("--chaos", "bad_plan", ("--chaos", "bad plan", "at")),
    ("--credentials", None, ("--credentials", "no such credentials file")),
    ("--credentials", "empty", ("--credentials", "user:password")),
])
def test_world_bad_files_given_by_flag(call, files, flag, case, words):
    path = files[case] if case else "/no/such/file"
    assert_refused(call("world", flag, path, "--no-record", "--agents", "1", "--duration", "1"),
                   *words)


@pytest.mark.parametrize("value, words", [
    ("nocolon", ("--cfg", "KEY:VALUE")),
    ("transport/link/tx/lease:{bad", ("--cfg", "json5")),
    ("no/such/key:1", ("--cfg", "no such zenoh config key")),
])
def test_world_bad_cfg(call, value, words):
    assert_refused(call("world", "--cfg", value, "--no-record", "--duration", "1"), *words)


def test_world_listen_port_in_use():
    """Real launch (the world family's): the router cannot listen, found once the run has
    started opening its session; ``python -m world`` says so in one line with status 2."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = run("world", "--listen", f"tcp/127.0.0.1:{port}", "--no-record", "--agents", "1",
                "--duration", "1", "--no-progress", timeout=60)
    line = assert_refused(r, f"cannot listen on tcp/127.0.0.1:{port}", "address in use")
    assert line.startswith("python -m world: error: "), line


def test_world_help_shows_defaults_scenarios_and_modes(call):
    r = call("world", "--help")
    assert r.returncode == 0, r.stderr
    out = " ".join(r.stdout.split())
    assert "(default: 20.0)" in out                 # --rate
    for name in ("mission", "antipodal", "flock"):
        assert name in out
    for m in MODES:
        assert m in out


@pytest.mark.parametrize("module", ["world", "agent", "faults", "recorder", "compose", "learn"])
def test_version(call, module):
    r = call(module, "--version")
    assert r.returncode == 0, r.stderr
    assert version() in r.stdout and "Traceback" not in r.stderr


# ------------------------------------------------------------------ agent
def test_agent_negative_id(call):
    assert_refused(call("agent", "--id", "-1"), "--id", ">= 0")


@pytest.mark.parametrize("args, words", [
    (["--mode", "nosuch"], ("--mode", "nosuch", "flock")),
    (["--rate", "0"], ("--rate", "> 0")),
    (["--policy", "/no/p.npz"], ("--policy", "no such file")),
    (["--credentials", "/no/cred"], ("--credentials", "no such")),
])
def test_agent_bad_args(call, args, words):
    assert_refused(call("agent", "--id", "0", *args), *words)


def test_agent_refuses_a_file_that_is_not_a_learned_dispatcher(call, files):
    assert_refused(call("agent", "--id", "0", "--policy", files["velocity_npz"]), "--policy",
                   "not a learned dispatcher", "swarm-mesh-actor/1")


def test_agent_without_router_says_so_once_then_ends_cleanly_on_ctrl_c():
    """Real launch (the agent family's): signals and a router that is not there."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    p = subprocess.Popen([sys.executable, "-m", "agent", "--id", "0", "--connect", endpoint],
                         cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, start_new_session=True)
    try:
        got, deadline = b"", time.monotonic() + 20
        while b"still trying" not in got and time.monotonic() < deadline:
            ready, _, _ = select.select([p.stderr], [], [], 0.5)
            if ready:
                got += os.read(p.stderr.fileno(), 4096)
            assert p.poll() is None, got.decode(errors="replace")
        text = got.decode(errors="replace")
        assert f"cannot reach router at {endpoint}; still trying" in text, text
        p.send_signal(signal.SIGINT)
        rc = p.wait(timeout=15)
        rest = p.stderr.read().decode(errors="replace")
        assert rc in (0, 130), (rc, text + rest)
        assert "Traceback" not in text + rest
        assert (text + rest).count("cannot reach router") == 1, text + rest
    finally:
        if p.poll() is None:
            os.kill(p.pid, signal.SIGKILL)
            p.wait(timeout=5)
        p.stderr.close()


# ------------------------------------------------------------------ faults
@pytest.mark.parametrize("args, words", [
    (["--fault", "crash five"], ("--fault", "'five'", "time")),
    (["--fault", "crash"], ("--fault", "KIND AT")),
    (["--fault", "crash 5 count=="], ("--fault",)),
    (["--plan", "/no/plan.toml"], ("--plan", "no such file")),
])
def test_faults_bad_input(call, args, words):
    assert_refused(call("faults", *args, "--check"), *words)


def test_faults_bad_input_real_launch():
    """Real launch (the faults family's)."""
    line = assert_refused(run("faults", "--fault", "crash five", "--check"), "--fault", "'five'",
                          "time")
    assert line.startswith("python -m faults: error: "), line


def test_faults_bad_plan_file(call, files):
    assert_refused(call("faults", "--plan", files["bad_plan"], "--check"), "bad plan", "at")


# ------------------------------------------------------------------ recorder
def test_recorder_info_missing_and_not_mcap(call, files):
    assert_refused(call("recorder", "info", "/no/such.mcap"), "/no/such.mcap", "no such file")
    assert_refused(call("recorder", "info", files["not_mcap"]), "a.mcap", "not an mcap")


def test_recorder_info_two_bad_files_real_launch(files):
    """Real launch (the recorder family's): one line per bad file, status 2."""
    r = run("recorder", "info", files["not_mcap"], "/no/such.mcap")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 2, r.stderr                     # one line per bad file
    assert "a.mcap" in lines[0] and "not an mcap" in lines[0].lower(), lines
    assert "/no/such.mcap" in lines[1] and "no such file" in lines[1].lower(), lines


def test_recorder_bad_value(call):
    assert_refused(call("recorder", "play", "x.mcap", "--rate", "0"), "--rate", "> 0")


# ------------------------------------------------------------------ compose, learn
def test_compose_missing_and_malformed_file(call, files):
    assert_refused(call("compose", "up", files["bad_toml"]), "not valid toml")


def test_compose_missing_file_real_launch():
    """Real launch (the compose family's)."""
    assert_refused(run("compose", "config", "/no/swarm.toml"), "no such swarm file")


def test_learn_bad_args_and_missing_policy(call):
    assert_refused(call("learn", "eval", "--policy", "/no/p.npz"), "--policy", "no such file")
    assert_refused(call("learn", "eval", "--teacher-seeds", "soon"), "--teacher-seeds",
                   "seeds like")


def test_learn_unknown_flag_real_launch():
    """Real launch (the learn family's)."""
    line = assert_refused(run("learn", "train", "--no-such-flag"), "unrecognized arguments")
    assert line.startswith("python -m learn: error: "), line
