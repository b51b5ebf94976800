"""Bad input to every entry point, driven as a user would: a real process, and what it must
give back is one line on stderr naming what was wrong, exit status 2, never a traceback."""

from __future__ import annotations

import os
import select
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mesh.cli import version
from mesh.params import MODES
from tests.conftest import free_port

ROOT = Path(__file__).resolve().parent.parent


def run(module: str, *args, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, stdin=subprocess.DEVNULL,
                          timeout=timeout)


def assert_refused(r: subprocess.CompletedProcess, *words: str, code: int = 2) -> str:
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
         "bad_plan": d / "plan.toml", "not_mcap": d / "a.mcap"}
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
    return f


# ------------------------------------------------------------------ world: files
@pytest.mark.parametrize("case, words", [
    ("bad_toml", ("not valid toml", "bad.toml", "line")),
    ("big", ("arena", "[width, height]", "'big'")),
    ("typo", ("unknown parameter 'etaa'", "known here", "eta")),
])
def test_world_bad_scenario_file(files, case, words):
    assert_refused(run("world", "--scenario", files[case]), *words)


def test_world_missing_scenario_file_is_no_such_file():
    line = assert_refused(run("world", "--scenario", "/no/such.toml"), "/no/such.toml",
                          "no such file")
    assert "unknown scenario" not in line


def test_world_unknown_scenario_name_lists_the_known():
    assert_refused(run("world", "--scenario", "nosuch"), "unknown scenario", "mission", "flock")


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
def test_world_refuses_bad_values_at_parse_time(flag, value, words):
    assert_refused(run("world", flag, value, "--no-record"), *words)


def test_world_unknown_mode_names_the_known():
    line = assert_refused(run("world", "--mode", "nosuch"), "--mode", "nosuch")
    for m in MODES:
        assert repr(m) in line


def test_mode_names_in_mesh_are_the_agent_registry():
    from agent.registry import MODES as REGISTRY
    assert set(MODES) == set(REGISTRY)


@pytest.mark.parametrize("flag, case, words", [
    ("--policy", None, ("--policy", "no such file")),
    ("--policy", "not_npz", ("--policy", "not an .npz")),
    ("--policy", "zip_npz", ("--policy", "not an exported policy")),
    ("--chaos", None, ("--chaos", "no such file")),
    ("--chaos", "bad_plan", ("--chaos", "bad plan", "at")),
    ("--credentials", None, ("--credentials", "no such credentials file")),
    ("--credentials", "empty", ("--credentials", "user:password")),
])
def test_world_bad_files_given_by_flag(files, flag, case, words):
    path = files[case] if case else "/no/such/file"
    assert_refused(run("world", flag, path, "--no-record", "--agents", "1", "--duration", "1"),
                   *words)


@pytest.mark.parametrize("value, words", [
    ("nocolon", ("--cfg", "KEY:VALUE")),
    ("transport/link/tx/lease:{bad", ("--cfg", "json5")),
    ("no/such/key:1", ("--cfg", "no such zenoh config key")),
])
def test_world_bad_cfg(value, words):
    assert_refused(run("world", "--cfg", value, "--no-record", "--duration", "1"), *words)


def test_world_listen_port_in_use():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = run("world", "--listen", f"tcp/127.0.0.1:{port}", "--no-record", "--agents", "1",
                "--duration", "1", "--no-progress", timeout=60)
    assert_refused(r, f"cannot listen on tcp/127.0.0.1:{port}", "address in use")


def test_world_help_shows_defaults_scenarios_and_modes():
    r = run("world", "--help")
    assert r.returncode == 0, r.stderr
    out = " ".join(r.stdout.split())
    assert "(default: 20.0)" in out                 # --rate
    for name in ("mission", "antipodal", "flock"):
        assert name in out
    for m in MODES:
        assert m in out


@pytest.mark.parametrize("module", ["world", "agent", "faults", "recorder", "compose", "learn"])
def test_version(module):
    r = run(module, "--version")
    assert r.returncode == 0, r.stderr
    assert version() in r.stdout and "Traceback" not in r.stderr


# ------------------------------------------------------------------ agent
def test_agent_negative_id():
    assert_refused(run("agent", "--id", "-1"), "--id", ">= 0")


@pytest.mark.parametrize("args, words", [
    (["--mode", "nosuch"], ("--mode", "nosuch", "flock")),
    (["--rate", "0"], ("--rate", "> 0")),
    (["--policy", "/no/p.npz"], ("--policy", "no such file")),
    (["--credentials", "/no/cred"], ("--credentials", "no such")),
])
def test_agent_bad_args(args, words):
    assert_refused(run("agent", "--id", "0", *args), *words)


def test_agent_without_router_says_so_once_then_ends_cleanly_on_ctrl_c():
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
def test_faults_bad_input(args, words):
    assert_refused(run("faults", *args, "--check"), *words)


def test_faults_bad_plan_file(files):
    assert_refused(run("faults", "--plan", files["bad_plan"], "--check"), "bad plan", "at")


# ------------------------------------------------------------------ recorder
def test_recorder_info_missing_and_not_mcap(files):
    assert_refused(run("recorder", "info", "/no/such.mcap"), "/no/such.mcap", "no such file")
    assert_refused(run("recorder", "info", files["not_mcap"]), "a.mcap", "not an mcap")
    r = run("recorder", "info", files["not_mcap"], "/no/such.mcap")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 2       # one line per bad file


def test_recorder_bad_value():
    assert_refused(run("recorder", "play", "x.mcap", "--rate", "0"), "--rate", "> 0")


# ------------------------------------------------------------------ compose, learn
def test_compose_missing_and_malformed_file(files):
    assert_refused(run("compose", "config", "/no/swarm.toml"), "no such swarm file")
    assert_refused(run("compose", "up", files["bad_toml"]), "not valid toml")


def test_learn_bad_args_and_missing_policy(files):
    assert_refused(run("learn", "eval", "--policy", "/no/p.npz"), "--policy", "no such file")
    assert_refused(run("learn", "train", "--no-such-flag"), "unrecognized arguments")
