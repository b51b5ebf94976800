"""Hosts as Linux network namespaces, joined by veth pairs to a bridge in a switch namespace.

Nothing is created in the machine's own namespace: the bridge lives in ``<prefix>-sw``, each
host is ``<prefix>-<host>`` with one interface ``eth0`` (its veth end) and its own loopback.
Link shaping is ``tc netem`` on both ends of a host's veth, so each direction of that host's
link gets the delay/jitter/loss/rate. Every name carries the run's unique prefix, so parallel
runs never collide, and teardown deletes exactly the namespaces with that prefix (after
killing whatever still runs inside them).

The command builders are pure (tested without root); ``apply``/``teardown`` run them.
"""

from __future__ import annotations

import ipaddress
import logging
import os
import re
import signal
import subprocess
import time

from compose.plan import Link, Plan

log = logging.getLogger("compose.netns")
PREFIX_RE = re.compile(r"^swc-[a-z0-9]{4,12}$")
BRIDGE = "swcbr0"           # lives in the run's switch namespace only


def ns_name(prefix: str, host: str) -> str:
    return f"{prefix}-{host}"


def switch_name(prefix: str) -> str:
    return f"{prefix}-sw"


def netem_args(link: Link) -> list[str]:
    """``tc qdisc ... netem`` arguments for a link (empty when the link is not shaped)."""
    if not link.shaped:
        return []
    args = ["netem"]
    if link.delay_ms or link.jitter_ms:
        args += ["delay", f"{link.delay_ms:g}ms"]
        if link.jitter_ms:
            args += [f"{link.jitter_ms:g}ms"]
    if link.loss:
        args += ["loss", f"{link.loss * 100:g}%"]
    if link.rate:
        args += ["rate", link.rate]
    return args


def tbf_args(rate: str) -> list[str]:
    """``tc qdisc ... tbf`` arguments for a bandwidth limit (kernels without netem)."""
    return ["tbf", "rate", rate, "burst", "64kb", "latency", "100ms"]


def kernel_shaping(link: Link, netem: bool) -> list[str]:
    """The qdisc for a host's link: netem does everything; without it only the rate is the
    kernel's (tbf) and delay/jitter go to ``compose.shaper``; loss is refused."""
    if netem:
        return netem_args(link)
    if link.loss:
        raise ValueError("link.loss needs tc netem (kernel module sch_netem), which this kernel "
                         "lacks; cut a link with `python -m compose link FILE HOST down` instead")
    return tbf_args(link.rate) if link.rate else []


def needs_relay(link: Link, netem: bool) -> bool:
    return not netem and bool(link.delay_ms or link.jitter_ms)


def setup_commands(plan: Plan, prefix: str, netem: bool = True) -> list[list[str]]:
    """The ``ip``/``tc`` commands that build the plan's namespaces, in order."""
    if not PREFIX_RE.match(prefix):
        raise ValueError(f"bad namespace prefix {prefix!r}")
    sw = switch_name(prefix)
    plen = ipaddress.ip_network(plan.subnet).prefixlen
    cmds = [["ip", "netns", "add", sw],
            ["ip", "-n", sw, "link", "set", "lo", "up"],
            ["ip", "-n", sw, "link", "add", BRIDGE, "type", "bridge"],
            ["ip", "-n", sw, "link", "set", BRIDGE, "up"]]
    for h in plan.hosts.values():
        ns = ns_name(prefix, h.name)
        cmds += [["ip", "netns", "add", ns],
                 ["ip", "-n", ns, "link", "set", "lo", "up"],
                 ["ip", "-n", sw, "link", "add", h.name, "type", "veth", "peer", "name", "eth0",
                  "netns", ns],
                 ["ip", "-n", sw, "link", "set", h.name, "master", BRIDGE],
                 ["ip", "-n", sw, "link", "set", h.name, "up"],
                 ["ip", "-n", ns, "addr", "add", f"{h.address}/{plen}", "dev", "eth0"],
                 ["ip", "-n", ns, "link", "set", "eth0", "up"]]
        qdisc = kernel_shaping(h.link, netem)
        if qdisc:
            cmds += [["ip", "netns", "exec", ns, "tc", "qdisc", "add", "dev", "eth0", "root", *qdisc],
                     ["ip", "netns", "exec", sw, "tc", "qdisc", "add", "dev", h.name, "root", *qdisc]]
    return cmds


def exec_prefix(prefix: str, host: str) -> list[str]:
    """Run a command inside the host's namespace."""
    return ["ip", "netns", "exec", ns_name(prefix, host)]


def link_command(prefix: str, host: str, up: bool) -> list[str]:
    """Cut or restore a host's link (the switch-side end of its veth)."""
    return ["ip", "-n", switch_name(prefix), "link", "set", host, "up" if up else "down"]


def shape_command(prefix: str, host: str, link: Link) -> list[list[str]]:
    """Change a host's shaping at run time (both ends), e.g. loss 100 % for a partition."""
    netem = netem_args(link) or ["netem", "delay", "0ms"]
    return [["ip", "netns", "exec", ns_name(prefix, host), "tc", "qdisc", "replace", "dev", "eth0",
             "root", *netem],
            ["ip", "netns", "exec", switch_name(prefix), "tc", "qdisc", "replace", "dev", host,
             "root", *netem]]


def _run(cmd: list[str], check: bool = True) -> subprocess.CompletedProcess:
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=30)
    if check and r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed: {r.stderr.strip() or r.stdout.strip()}")
    return r


def netem_available(prefix: str) -> bool:
    """Whether this kernel has ``tc netem`` (tried on the loopback of a throw-away namespace)."""
    ns = f"{prefix}-probe"
    _run(["ip", "netns", "add", ns])
    try:
        r = _run(["ip", "netns", "exec", ns, "tc", "qdisc", "add", "dev", "lo", "root", "netem",
                  "delay", "1ms"], check=False)
        return r.returncode == 0
    finally:
        _run(["ip", "netns", "del", ns], check=False)


def apply(plan: Plan, prefix: str, netem: bool = True) -> None:
    """Build the namespaces; on any failure delete what was made and re-raise."""
    if os.geteuid() != 0:
        raise PermissionError("the netns backend needs root (ip netns, veth, tc)")
    try:
        for cmd in setup_commands(plan, prefix, netem):
            _run(cmd)
    except BaseException:
        teardown(prefix)
        raise


def existing(prefix: str) -> list[str]:
    """Namespaces that carry this prefix (exactly ``<prefix>-...``)."""
    r = _run(["ip", "netns", "list"], check=False)
    names = [line.split()[0] for line in r.stdout.splitlines() if line.strip()]
    return [n for n in names if n.startswith(prefix + "-")]


def pids_in(ns: str) -> list[int]:
    r = _run(["ip", "netns", "pids", ns], check=False)
    return [int(x) for x in r.stdout.split() if x.isdigit()]


def teardown(prefix: str, grace: float = 3.0) -> list[int]:
    """Kill every process still inside the prefix's namespaces, then delete them.
    Returns the pids that had to be killed."""
    if not PREFIX_RE.match(prefix):
        raise ValueError(f"bad namespace prefix {prefix!r}")
    names = existing(prefix)
    killed: list[int] = []
    for sig in (signal.SIGCONT, signal.SIGTERM):
        for ns in names:
            for pid in pids_in(ns):
                try:
                    os.kill(pid, sig)
                    if sig == signal.SIGTERM:
                        killed.append(pid)
                except ProcessLookupError:
                    pass
    deadline = time.monotonic() + grace
    while time.monotonic() < deadline and any(pids_in(ns) for ns in names):
        time.sleep(0.1)
    for ns in names:
        for pid in pids_in(ns):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    for ns in names:
        for _ in range(20):
            if _run(["ip", "netns", "del", ns], check=False).returncode == 0 or ns not in existing(prefix):
                break
            time.sleep(0.1)
    left = existing(prefix)
    if left:
        log.warning("namespaces left behind: %s", left)
    return killed
