"""Access control for real: the world's router, its per-run credentials and its
default-deny ACL, probed by real Zenoh sessions. Each refusal has a positive control beside
it (the same session or role is shown to work where it is allowed), so a dead bus cannot pass.
"""

from __future__ import annotations

import os
import stat
import threading
import time

import pytest

from mesh.codec import CodecError, decode, encode
from mesh.keys import Keys
from mesh.messages import Heartbeat, RadioBatch, Status, Truth
from mesh.security import INSECURE_WARNING, ROLES, acl, agent_user, generate
from mesh.transport import Credentials, Transport
from tests.conftest import assert_no_orphans, load_summary
from world.access import Security
from world.plugin import Setup

MARK = 2**45          # sequence numbers of the probes' messages


def test_credentials_are_private_and_distinct_and_the_acl_denies_by_default(tmp_path):
    creds = generate(tmp_path / "c", 3)
    pw = set(creds.users.values())
    assert len(pw) == len(creds.users) == 3 + len(ROLES)
    for u in creds.users:
        f = creds.file_for(u)
        assert stat.S_IMODE(os.stat(f).st_mode) == 0o600 and Credentials.load(f).user == u
    a = acl(Keys("r"), 3)
    assert a["enabled"] and a["default_permission"] == "deny"
    mine = [r for r in a["rules"] if r["id"].startswith("agent-1-")]
    said = {k for r in mine if "ingress" in r["flows"] and "put" in r["messages"]
            for k in r["key_exprs"]}
    assert said == {Keys("r").radio_tx(1), Keys("r").cmd(1), Keys("r").status(1)}
    heard = {k for r in mine if "egress" in r["flows"] and "put" in r["messages"]
             for k in r["key_exprs"]}
    assert Keys("r").truth not in heard and heard == {Keys("r").obs(1), Keys("r").mission(1),
                                                      Keys("r").radio_rx(1)}


def test_insecure_says_so_loudly(capsys):
    setup = Setup({})
    Security(Keys("r"), 3, insecure=True).configure(setup)
    assert setup.credentials_dir is None and not setup.transport_extra and not setup.agent_flags
    assert INSECURE_WARNING.strip() in capsys.readouterr().err


def test_secure_bus_gives_the_router_an_acl_and_every_agent_its_credentials(tmp_path):
    setup = Setup({})
    Security(Keys("r"), 3, directory=str(tmp_path / "c")).configure(setup)
    assert setup.credentials_dir == tmp_path / "c"
    assert "access_control" in setup.transport_extra
    flags = setup.agent_flags[0](2)
    assert flags == ["--credentials", str(tmp_path / "c" / "agent-2.cred")]
    assert (tmp_path / "c" / "agent-2.cred").stat().st_mode & 0o777 == 0o600


class Listener:
    """A subscriber that keeps what it heard (thread-safe count and last payloads)."""

    def __init__(self, session, key):
        self.items: list[bytes] = []
        self.lock = threading.Lock()
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample):
        with self.lock:
            self.items.append(sample.payload.to_bytes())

    def decoded(self, cls):
        out = []
        with self.lock:
            items = list(self.items)
        for b in items:
            try:
                out.append(decode(b, expect=cls))
            except CodecError:
                pass
        return out


def test_router_refuses_impostors_and_confines_a_compromised_agent(procs, tmp_path):
    cdir = tmp_path / "creds"
    p, summary, port, run = procs.world("--agents", "3", "--duration", "5", "--no-record", "--scenario", "flock",
                                        "--credentials-dir", str(cdir))
    ep = [f"tcp/127.0.0.1:{port}"]
    keys = Keys(run)
    deadline = time.time() + 30
    while not (cdir / "observer.cred").exists():
        assert time.time() < deadline and p.poll() is None, procs.log(p)
        time.sleep(0.05)
    obs_s = Transport(mode="client", connect=ep,
                      credentials=Credentials.load(cdir / "observer.cred")).open(retry_s=30)
    try:
        truth_obs = Listener(obs_s, keys.truth)
        status_obs = Listener(obs_s, keys.status("*"))
        tx_obs = Listener(obs_s, keys.radio_tx("*"))
        while not truth_obs.items:
            assert time.time() < deadline, "observer heard no truth"
            time.sleep(0.05)
        # no credentials, a wrong password, an unknown user: the session cannot open
        for cred in (None, Credentials(agent_user(0), "wrong"), Credentials("mallory", "x")):
            with pytest.raises(ConnectionError):
                Transport(mode="client", connect=ep, credentials=cred).open(retry_s=0)
        # a compromised agent 0 (its real credentials)
        a0 = Transport(mode="client", connect=ep,
                       credentials=Credentials.load(cdir / "agent-0.cred")).open(retry_s=5)
        try:
            own_obs = Listener(a0, keys.obs(0))
            spy = [Listener(a0, k) for k in (keys.truth, keys.obs(1), keys.radio_rx(1),
                                             keys.mission(2), keys.telemetry)]
            for k in range(10):
                t = time.time()
                a0.put(keys.status(1), encode(Status(id=1, seq=MARK + k, t=t, neighbours=[],
                                                     rejected={}, lat_ms=[], heading=3.0)))
                a0.put(keys.radio_tx(1), encode(Heartbeat(id=1, seq=MARK + k, t=t, x=1.0,
                                                          y=1.0, vx=0.0, vy=0.0, heading=3.0)))
                # on its own key it is let through, so the world sees the forged sender id
                a0.put(keys.radio_tx(0), encode(Heartbeat(id=1, seq=MARK + k, t=t, x=1.0,
                                                          y=1.0, vx=0.0, vy=0.0, heading=3.0)))
                a0.put(keys.status(0), encode(Status(id=0, seq=MARK + k, t=t, neighbours=[],
                                                     rejected={}, lat_ms=[], heading=3.0)))
                time.sleep(0.1)
            time.sleep(0.5)
            assert own_obs.items, "agent 0's credentials hear nothing of its own inputs"
            assert [len(s.items) for s in spy] == [0] * len(spy)
        finally:
            a0.close()
        forged = [m for m in status_obs.decoded(Status) if m.seq >= MARK]
        assert {m.id for m in forged} == {0}, "a status as agent 1 got through the router"
        tx = [m for m in tx_obs.decoded(Heartbeat) if m.seq >= MARK]
        assert len(tx) == 10 and {m.id for m in tx} == {1}    # only the own-key ones
        assert all(isinstance(m, Truth) for m in truth_obs.decoded(Truth)[:1])
    finally:
        obs_s.close()
    assert procs.wait(p, timeout=60) == 0, procs.log(p)[-2000:]
    s = load_summary(summary)
    assert s["rejected"]["broker"].get("spoofed", 0) >= 10     # the broker caught the forgeries
    assert s["rejected"]["spoofed"] >= 10
    assert_no_orphans(s["agent_pids"])


def test_only_the_broker_speaks_on_radio_rx(procs, tmp_path):
    """Receivers take what arrives on ``radio/rx`` as the broker's batches (they drop late
    and superseded packets on its header without decoding them), which holds because the
    router lets no agent publish there: a compromised agent's real credentials cannot put a
    batch for another agent, nor for itself. The broker's batches flow beside them (the
    positive control), and the agents' radio account shows none of the forgeries."""
    cdir = tmp_path / "creds"
    p, summary, port, run = procs.world("--agents", "3", "--duration", "5", "--no-record",
                                        "--scenario", "flock", "--credentials-dir", str(cdir))
    ep = [f"tcp/127.0.0.1:{port}"]
    keys = Keys(run)
    deadline = time.time() + 30
    while not (cdir / "observer.cred").exists():
        assert time.time() < deadline and p.poll() is None, procs.log(p)
        time.sleep(0.05)
    obs_s = Transport(mode="client", connect=ep,
                      credentials=Credentials.load(cdir / "observer.cred")).open(retry_s=30)
    try:
        rx_obs = Listener(obs_s, keys.radio_rx("*"))
        while not rx_obs.decoded(RadioBatch):
            assert time.time() < deadline and p.poll() is None, "observer heard no batch"
            time.sleep(0.05)
        a0 = Transport(mode="client", connect=ep,
                       credentials=Credentials.load(cdir / "agent-0.cred")).open(retry_s=5)
        try:
            own_rx = Listener(a0, keys.radio_rx(0))
            for k in range(10):
                t = time.time()
                for to in (1, 0):
                    forged = Heartbeat(id=2, seq=MARK + k, t=t, x=1.0, y=1.0, vx=0.0,
                                       vy=0.0, heading=3.0)
                    a0.put(keys.radio_rx(to), encode(RadioBatch(
                        seq=MARK + k, t=t, to=to, pk=[encode(forged)], delay=[0.0], src=[2],
                        sseq=[MARK + k], sent=[t])))
                time.sleep(0.1)
            time.sleep(0.5)
            # (its own session hands its puts to its own subscriber: that is not the bus)
            assert [b for b in own_rx.decoded(RadioBatch) if b.seq < MARK], \
                "agent 0's credentials hear no batch of the broker's for it"
        finally:
            a0.close()
        heard = rx_obs.decoded(RadioBatch)
        assert len([b for b in heard if b.seq < MARK]) >= 10      # the broker's, all along
        assert not [b for b in heard if b.seq >= MARK], "a forged batch got through"
    finally:
        obs_s.close()
    assert procs.wait(p, timeout=60) == 0, procs.log(p)[-2000:]
    s = load_summary(summary)
    rx = s["radio"]["agents_rx"]
    assert rx["batches"] > 0 and rx["batch_gaps"] < MARK    # no agent took a forged batch
    assert s["rejected"]["agents"] == {}
    assert_no_orphans(s["agent_pids"])
