"""Zenoh session configuration and the shared transport CLI flags.

The world is the swarm's router (an embedded Zenoh router listening on an explicit
endpoint); every other process is a client with an explicit connect. Multicast scouting is
off everywhere: nothing goes out of the machine unless an endpoint says so. The transport
lease is short (1 s) so a hung process (SIGSTOP keeps its socket open) is noticed in ~1 s.
Shared memory is off: with it, Zenoh copies every message of 3 KB or more (radio batches,
status reports) into a 16 MB pool per process, and every process that maps a pool faults its
pages in on first touch. Thirty agents did so in the run's first 3-4 s, the time the broker's
pool takes to wrap once, and the radio's lag and late drops peaked there (docs/MILESTONES.md,
"The dense flock's start"). The messages are small; copying them costs less. ``--cfg
transport/shared_memory/enabled:true`` turns it back on.
"""

from __future__ import annotations

import argparse
import json
import logging
import re
import sys
import time
from dataclasses import dataclass, field

import zenoh

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
LEASE_MS = 1000
KEEP_ALIVE = 4          # keep-alives per lease period

log = logging.getLogger("mesh.transport")


@dataclass
class Credentials:
    """User/password for Zenoh's usrpwd authentication (the router checks them)."""
    user: str
    password: str

    @classmethod
    def load(cls, path: str) -> "Credentials":
        """A credentials file holds one line ``user:password``; ValueError (one line) for a
        missing, unreadable or malformed file."""
        try:
            with open(path) as f:
                lines = f.read().strip().splitlines()
        except FileNotFoundError:
            raise ValueError(f"{path}: no such credentials file") from None
        except (OSError, UnicodeDecodeError) as e:
            raise ValueError(f"{path}: cannot read credentials: {e}") from None
        user, _, password = (lines[0] if lines else "").partition(":")
        if not user or not password:
            raise ValueError(f"{path}: expected one line 'user:password'")
        return cls(user, password)


@dataclass
class Transport:
    """How a process joins the bus. ``mode`` is ``router`` (world) or ``client``."""
    mode: str = "client"
    listen: list[str] = field(default_factory=list)
    connect: list[str] = field(default_factory=list)
    lease_ms: int = LEASE_MS
    credentials: Credentials | None = None
    extra: dict[str, str] = field(default_factory=dict)   # raw KEY -> json5 VALUE overrides

    def zenoh_config(self) -> zenoh.Config:
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps(self.mode))
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("scouting/gossip/enabled", "false" if self.mode == "client" else "true")
        conf.insert_json5("transport/link/tx/lease", str(int(self.lease_ms)))
        conf.insert_json5("transport/link/tx/keep_alive", str(KEEP_ALIVE))
        conf.insert_json5("timestamping/enabled", "true")
        conf.insert_json5("transport/shared_memory/enabled", "false")
        if self.listen:
            conf.insert_json5("listen/endpoints", json.dumps(self.listen))
        if self.connect:
            conf.insert_json5("connect/endpoints", json.dumps(self.connect))
        if self.credentials is not None:
            conf.insert_json5("transport/auth/usrpwd/user", json.dumps(self.credentials.user))
            conf.insert_json5("transport/auth/usrpwd/password",
                              json.dumps(self.credentials.password))
        for key, value in self.extra.items():
            conf.insert_json5(key, value)
        return conf

    def open(self, retry_s: float = 0.0, should_stop=lambda: False,
             warn_after_s: float | None = None) -> zenoh.Session:
        """Open a session; for clients, keep retrying for ``retry_s`` seconds (0 = once,
        negative = until ``should_stop()``) so an agent may start before its router, and
        say so once on stderr after ``warn_after_s`` (a user's typo must not look like a
        hang). A router that cannot listen raises ConnectionError in one line."""
        start = time.monotonic()
        deadline = start + retry_s
        delay = 0.05
        warned = warn_after_s is None
        while True:
            try:
                return zenoh.open(self.zenoh_config())
            except zenoh.ZError as e:
                if self.mode != "client":
                    raise ConnectionError(listen_failure(self.listen, e)) from None
                if should_stop() or (retry_s >= 0 and time.monotonic() >= deadline):
                    raise ConnectionError(f"cannot reach router at {', '.join(self.connect)}: "
                                          f"{_brief(e)}") from None
                if not warned and time.monotonic() - start >= warn_after_s:
                    print(f"cannot reach router at {', '.join(self.connect)}; still trying",
                          file=sys.stderr, flush=True)
                    warned = True
                log.info("router not reachable at %s yet, retrying", self.connect)
                time.sleep(delay)
                delay = min(1.0, delay * 2)


def _brief(e: Exception) -> str:
    return " ".join(re.sub(r" at /\S+:\d+\.?", "", str(e)).split())


def listen_failure(endpoints: list[str], e: Exception) -> str:
    """A router's failed open in one line, naming the endpoint."""
    text = _brief(e)
    where = ", ".join(endpoints) or "?"
    m = re.search(r"bound to (\S+?):? \[", text)
    if m:
        where = m.group(1)
    if "in use" in text.lower():
        return f"cannot listen on {where}: address in use"
    return f"cannot open the router on {where}: {text}"


def undeclare_quietly(handles) -> None:
    """Undeclare subscribers / tokens at shutdown; one already gone (session closing, router
    lost) raises ``zenoh.ZError``, which must not stop the others being undeclared."""
    for h in handles:
        try:
            h.undeclare()
        except zenoh.ZError:
            pass


def router(listen: list[str] | str = DEFAULT_ENDPOINT, **kw) -> Transport:
    return Transport(mode="router", listen=[listen] if isinstance(listen, str) else list(listen), **kw)


def client(connect: list[str] | str = DEFAULT_ENDPOINT, **kw) -> Transport:
    return Transport(mode="client", connect=[connect] if isinstance(connect, str) else list(connect), **kw)


def add_transport_args(p: argparse.ArgumentParser, *, role: str) -> None:
    """The transport flags every process shares (``role`` = ``router`` or ``client``)."""
    g = p.add_argument_group("transport")
    if role == "router":
        g.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                       help=f"endpoint(s) the embedded router listens on (default {DEFAULT_ENDPOINT})")
        g.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                       help="other routers to connect to (multi-host)")
    else:
        g.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                       help=f"router endpoint(s) to connect to (default {DEFAULT_ENDPOINT})")
    g.add_argument("--credentials", default=None, metavar="FILE",
                   help="file with one line user:password for the router's authentication")
    g.add_argument("--cfg", action="append", default=[], metavar="KEY:VALUE",
                   help="raw zenoh config override, VALUE in json5 (repeatable)")


def transport_from_args(args: argparse.Namespace, *, role: str) -> Transport:
    extra = {}
    for item in args.cfg:
        key, sep, value = item.partition(":")
        if not sep:
            raise SystemExit(f"--cfg expects KEY:VALUE, got {item!r}")
        try:
            zenoh.Config().insert_json5(key, value)
        except zenoh.ZError as e:
            why = ("VALUE is not valid json5" if "Json5Err" in str(e)
                   else "no such zenoh config key" if "unknown key" in str(e) else _brief(e))
            raise SystemExit(f"--cfg {item!r}: {why}") from None
        extra[key] = value
    try:
        creds = Credentials.load(args.credentials) if args.credentials else None
    except ValueError as e:
        raise SystemExit(f"--credentials {e}") from None
    if role == "router":
        return Transport(mode="router", listen=args.listen or [DEFAULT_ENDPOINT],
                         connect=list(args.connect), credentials=creds, extra=extra)
    return Transport(mode="client", connect=args.connect or [DEFAULT_ENDPOINT],
                     credentials=creds, extra=extra)
