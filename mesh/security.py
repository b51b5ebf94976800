"""Per-run credentials and the router's access-control list: who may say what on the bus.

Why: the swarm must not run on trust. The world's embedded router requires Zenoh user/password
authentication (no or wrong credentials: the session cannot open) and applies an ACL with
default deny, so an agent can publish only as itself (its own ``radio/tx``, ``cmd``,
``status`` and liveliness token) and hear only its own inputs (``obs``, ``mission``,
``radio/rx``); ground truth and other agents' inputs stay closed to it. A compromised agent can
still lie about itself, which is what W-MSR (agent/resilient.py) is for.

Roles (user names): ``agent-<i>`` for each agent id; ``recorder`` (hears everything, publishes
only its own stats and liveliness); ``faults`` (publishes control requests, fault events and,
for fuzzing, onto agents' and the world's inputs; hears telemetry, status, liveliness, summary);
``observer`` (read-only: tests, viewers); ``broker`` (the radio broker process: hears every
agent's ``radio/tx``, truth, and radio/broker control requests; may put only on agents'
``radio/rx`` and its own stats, log and token); ``router`` (another router of the same run, e.g. a
compose host: may route anything of the run). The rule format was checked against the
eclipse-zenoh 1.10.2 wheel by experiment (tests/test_security.py keeps checking it).

Pure functions build the files and the config; nothing here opens a session.
"""

from __future__ import annotations

import json
import os
import secrets
from dataclasses import dataclass
from pathlib import Path

from mesh.keys import Keys

ROLES = ("recorder", "faults", "observer", "router", "broker")
DICTIONARY = "users.txt"

PUB = ["put", "delete"]
SUB = ["declare_subscriber"]


def agent_user(i: int) -> str:
    return f"agent-{i}"


def cred_path(directory: str | Path, user: str) -> Path:
    """Where the credential file of ``user`` lives in a run's credentials directory."""
    return Path(directory) / f"{user}.cred"


@dataclass
class CredentialSet:
    """The credentials of one run: a directory with the router's dictionary and one
    ``<user>.cred`` file (``user:password``, mode 0600) per agent and role."""
    directory: Path
    users: dict[str, str]

    @property
    def dictionary_file(self) -> Path:
        return self.directory / DICTIONARY

    def file_for(self, user: str) -> Path:
        return cred_path(self.directory, user)


def generate(directory: str | Path, n_agents: int, roles=ROLES) -> CredentialSet:
    """Fresh random passwords for agents ``0..n-1`` and ``roles``, written to ``directory``."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    os.chmod(d, 0o700)
    users = {agent_user(i): secrets.token_urlsafe(18) for i in range(n_agents)}
    users.update({r: secrets.token_urlsafe(18) for r in roles})
    _write_private(d / DICTIONARY, "".join(f"{u}:{p}\n" for u, p in users.items()))
    for u, p in users.items():
        _write_private(cred_path(d, u), f"{u}:{p}\n")
    return CredentialSet(d, users)


def _write_private(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)


def _rule(rid: str, flows: list[str], messages: list[str], keys: list[str]) -> dict:
    return {"id": rid, "permission": "allow", "flows": flows, "messages": messages,
            "key_exprs": keys}


def FAULT_SAY(keys: Keys) -> list[str]:
    """What the faults process may publish: control requests, fault events and, for fuzzing,
    anything on agents' and the world's inputs."""
    return [keys.control("*"), keys.fault_event, keys.radio_rx("*"), keys.obs("*"),
            keys.mission("*"), keys.radio_tx("*"), keys.cmd("*"), keys.status("*")]


def acl(keys: Keys, n_agents: int, roles=ROLES) -> dict:
    """The ``access_control`` config of a run's router: default deny, one subject per user.

    Ingress = what a client sends into the router (puts, declarations); egress = what the
    router forwards to it. Both are closed unless a rule opens them.
    """
    rules, subjects, policies = [], [], []
    for i in range(n_agents):
        u = agent_user(i)
        own_out = [keys.radio_tx(i), keys.cmd(i), keys.status(i)]
        own_in = [keys.obs(i), keys.mission(i), keys.radio_rx(i)]
        rs = [_rule(f"{u}-pub", ["ingress"], PUB, own_out),
              _rule(f"{u}-alive", ["ingress"], ["liveliness_token"], [keys.alive(i)]),
              _rule(f"{u}-sub", ["ingress"], SUB, own_in),
              # the router tells the client who listens (its subscriber declarations, often
              # wildcards like radio/tx/*); without them a declared publisher's write-side
              # filter drops every put locally. Declarations carry no data.
              _rule(f"{u}-heard", ["egress"], SUB, [keys.all]),
              _rule(f"{u}-hear", ["egress"], ["put"], own_in),
              # lockstep replays answer step queries (agent/lockstep.py)
              _rule(f"{u}-step", ["ingress", "egress"], ["declare_queryable", "query", "reply"],
                    [keys.replay_step(i)])]
        rules += rs
        subjects.append({"id": u, "usernames": [u]})
        policies.append({"rules": [r["id"] for r in rs], "subjects": [u]})
    everything = [keys.all]
    role_rules = {
        "recorder": [
            _rule("recorder-hear", ["ingress", "egress"],
                  SUB + ["put", "declare_liveliness_subscriber", "liveliness_token",
                         "liveliness_query", "reply"], everything),
            _rule("recorder-say", ["ingress"], PUB + ["liveliness_token"],
                  [keys.recorder_stats, keys.recorder_alive]),
            _rule("recorder-step", ["ingress", "egress"], ["query", "reply"],
                  [keys.replay_step("*")]),
        ],
        "faults": [
            _rule("faults-say", ["ingress"], PUB, FAULT_SAY(keys)),
            _rule("faults-heard", ["egress"], SUB, [keys.all]),
            _rule("faults-hear", ["ingress", "egress"],
                  SUB + ["put", "declare_liveliness_subscriber", "liveliness_token",
                         "liveliness_query", "reply"],
                  [keys.telemetry, keys.summary, keys.status("*"), keys.alive("*"),
                   keys.fault_event]),
        ],
        "observer": [
            _rule("observer-hear", ["ingress", "egress"],
                  SUB + ["put", "declare_liveliness_subscriber", "liveliness_token",
                         "liveliness_query", "reply"], everything),
        ],
        "broker": [
            _rule("broker-hear", ["ingress", "egress"], SUB + ["put"],
                  [keys.radio_tx("*"), keys.truth, keys.control("radio"),
                   keys.control("broker")]),
            _rule("broker-heard", ["egress"], SUB, [keys.all]),
            _rule("broker-say", ["ingress"], PUB + ["liveliness_token"],
                  [keys.radio_rx("*"), keys.radio_stats, keys.radio_log, keys.radio_alive]),
        ],
        "router": [
            _rule("router-all", ["ingress", "egress"],
                  PUB + SUB + ["query", "reply", "declare_queryable", "liveliness_token",
                               "declare_liveliness_subscriber", "liveliness_query"],
                  everything),
        ],
    }
    for role in roles:
        rs = role_rules[role]
        rules += rs
        subjects.append({"id": role, "usernames": [role]})
        policies.append({"rules": [r["id"] for r in rs], "subjects": [role]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def router_overrides(creds: CredentialSet, keys: Keys, n_agents: int) -> dict[str, str]:
    """Zenoh config overrides (KEY -> json5 VALUE) that make a router secure for this run."""
    return {"transport/auth/usrpwd/dictionary_file": json.dumps(str(creds.dictionary_file)),
            "access_control": json.dumps(acl(keys, n_agents))}


INSECURE_WARNING = (
    "\n" + "!" * 78 + "\n"
    "!!  INSECURE BUS: no authentication, no access control. Any process that reaches\n"
    "!!  this router can join, read ground truth and speak as any agent. Experiments only.\n"
    + "!" * 78 + "\n")
