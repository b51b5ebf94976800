"""The swarm file: a TOML description of which processes run on which host, validated and
resolved into a plan that says exactly what to start where.

Pure: loading, validating and resolving touch no network and start nothing, so every mistake
in a file (unknown host, duplicate agent id, bad endpoint, missing world, ...) is reported
with a clear message before anything runs, and ``config`` can print the resolved plan for
review. Everything that later starts processes reads only the resolved ``Plan``.
"""

from __future__ import annotations

import dataclasses
import ipaddress
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

BACKENDS = ("local", "netns", "ssh")
DEFAULT_SUBNET = "10.213.0.0/24"
WORLD_PORT = 7447
LAUNCHER_PORT = 7448
_HOST_RE = re.compile(r"^[a-z][a-z0-9]{0,7}$")
_NAME_RE = re.compile(r"^[A-Za-z0-9_\-]{1,40}$")
_RATE_RE = re.compile(r"^\d+(\.\d+)?(bit|kbit|mbit|gbit|bps|kbps|mbps|gbps)$")
_ENDPOINT_RE = re.compile(r"^(tcp|tls)/(\[[0-9a-fA-F:]+\]|[A-Za-z0-9.\-]+):(\d{1,5})$")


class PlanError(ValueError):
    """A mistake in a swarm file; the message says where and what was expected."""


def check_endpoint(ep: str, where: str) -> str:
    """``tcp/HOST:PORT`` or ``tls/HOST:PORT`` with a port in 1..65535."""
    m = _ENDPOINT_RE.match(ep) if isinstance(ep, str) else None
    if not m or not 1 <= int(m.group(3)) <= 65535:
        raise PlanError(f"{where}: bad endpoint {ep!r}: expected tcp/HOST:PORT or tls/HOST:PORT")
    return ep


@dataclass
class Link:
    """Shaping of a host's link (``tc netem``), applied to each direction of that link."""
    delay_ms: float = 0.0      # one-way added delay
    jitter_ms: float = 0.0     # +- jitter around the delay
    loss: float = 0.0          # loss probability, 0..1
    rate: str = ""             # bandwidth limit, e.g. "100mbit" ("" = none)

    @property
    def shaped(self) -> bool:
        return bool(self.delay_ms or self.jitter_ms or self.loss or self.rate)


@dataclass
class Host:
    name: str
    backend: str = "local"
    address: str = ""          # the host's address others reach it at
    python: str = ""           # interpreter on the host ("" = this one / "python3" over ssh)
    agents: list[int] = field(default_factory=list)   # resolved agent ids
    link: Link = field(default_factory=Link)
    router_port: int = 0       # the host launcher's router port (agents connect to it)
    # ssh only
    user: str = ""
    ssh_port: int = 22
    identity: str = ""
    workdir: str = ""          # checkout of swarm-mesh on the remote host
    ssh_options: list[str] = field(default_factory=list)   # extra ``-o KEY=VALUE`` for ssh


@dataclass
class Plan:
    name: str
    source: str
    run: str                   # zenoh run id (namespaces every key)
    scenario: str = "flock"
    seed: int = 0
    duration: float | None = 30.0
    rate: float = 20.0
    radio: dict = field(default_factory=dict)    # world --radio-* flags, by short name
    agent_args: list[str] = field(default_factory=list)
    subnet: str = DEFAULT_SUBNET
    tls: bool = False
    insecure: bool = False     # open bus: no credentials, no ACL (the world's --insecure)
    start_timeout: float = 60.0
    world_host: str = ""
    world_port: int = WORLD_PORT
    recorder_host: str = ""
    faults_host: str = ""
    faults_plan: str = ""
    hosts: dict[str, Host] = field(default_factory=dict)

    @property
    def n_agents(self) -> int:
        return sum(len(h.agents) for h in self.hosts.values())

    @property
    def backend(self) -> str:
        """``netns`` if any host is one (they cannot be mixed with others), else ``local``
        or ``ssh`` per host."""
        kinds = {h.backend for h in self.hosts.values()}
        return "netns" if "netns" in kinds else ("ssh" if kinds == {"ssh"} else "mixed"
                                                 if len(kinds) > 1 else kinds.pop())

    @property
    def scheme(self) -> str:
        return "tls" if self.tls else "tcp"

    def world_endpoint(self) -> str:
        h = self.hosts[self.world_host]
        return f"{self.scheme}/{h.address}:{self.world_port}"

    def agent_hosts(self) -> list[Host]:
        return [h for h in self.hosts.values() if h.agents]

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


_RUN_KEYS = {"scenario", "seed", "duration", "rate", "radio", "agent_args", "start_timeout",
             "run"}
_RADIO_KEYS = {"range", "loss", "edge_loss", "delay_ms", "jitter_ms"}
_HOST_KEYS = {"backend", "address", "python", "agents", "agent_ids", "link", "router_port",
              "user", "ssh_port", "identity", "workdir", "ssh_options"}
_LINK_KEYS = {"delay_ms", "jitter_ms", "loss", "rate"}
_TOP_KEYS = {"name", "run", "network", "world", "recorder", "faults", "hosts"}


def _unknown(d: dict, allowed: set, where: str) -> None:
    extra = sorted(set(d) - allowed)
    if extra:
        raise PlanError(f"{where}: unknown key(s) {extra}; allowed: {sorted(allowed)}")


def _num(d: dict, key: str, where: str, lo: float, hi: float, default, integer=False):
    v = d.get(key, default)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or (integer and not isinstance(v, int)):
        kind = "an integer" if integer else "a number"
        raise PlanError(f"{where}.{key}: expected {kind}, got {v!r}")
    if not lo <= v <= hi:
        raise PlanError(f"{where}.{key}={v} outside [{lo}, {hi}]")
    return v


def _table(d: dict, key: str, where: str) -> dict:
    v = d.get(key, {})
    if not isinstance(v, dict):
        raise PlanError(f"{where}.{key}: expected a table, got {type(v).__name__}")
    return v


def _strlist(d: dict, key: str, where: str) -> list[str]:
    v = d.get(key, [])
    if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
        raise PlanError(f"{where}.{key}: expected a list of strings")
    return list(v)


def load(path: str | Path, name: str | None = None) -> Plan:
    """Read and resolve a swarm file. Raises ``PlanError`` with a clear message."""
    p = Path(path)
    if not p.exists():
        raise PlanError(f"{p}: no such swarm file")
    try:
        with open(p, "rb") as f:
            raw = tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise PlanError(f"{p}: not valid TOML: {e}") from None
    return resolve(raw, source=str(p), name=name or raw.get("name") or p.stem)


def resolve(raw: dict, source: str = "<plan>", name: str = "swarm") -> Plan:
    """A parsed swarm file (dict) -> a validated ``Plan`` with every host's agent ids,
    addresses and ports decided."""
    _unknown(raw, _TOP_KEYS, source)
    if not isinstance(name, str) or not _NAME_RE.match(name):
        raise PlanError(f"{source}: bad name {name!r}: use 1-40 of [A-Za-z0-9_-]")
    run_t = _table(raw, "run", source)
    _unknown(run_t, _RUN_KEYS, f"{source} [run]")
    radio = _table(run_t, "radio", f"{source} [run]")
    _unknown(radio, _RADIO_KEYS, f"{source} [run.radio]")
    for k in radio:
        _num(radio, k, f"{source} [run.radio]", 0.0, 1e6, None)
    for k in ("loss", "edge_loss"):
        _num(radio, k, f"{source} [run.radio]", 0.0, 1.0, None)
    run_id = run_t.get("run", name)
    if not isinstance(run_id, str) or not re.match(r"^[A-Za-z0-9_\-]{1,64}$", run_id):
        raise PlanError(f"{source} [run].run: bad run id {run_id!r}: use 1-64 of [A-Za-z0-9_-]")
    scenario = run_t.get("scenario", "flock")
    if not isinstance(scenario, str) or not scenario:
        raise PlanError(f"{source} [run].scenario: expected a scenario name or TOML path")
    plan = Plan(name=name, source=source, run=run_id, scenario=scenario,
                seed=_num(run_t, "seed", f"{source} [run]", 0, 2**31, 0, integer=True),
                duration=_num(run_t, "duration", f"{source} [run]", 0.1, 1e7, 30.0),
                rate=_num(run_t, "rate", f"{source} [run]", 0.1, 1000.0, 20.0),
                radio=dict(radio), agent_args=_strlist(run_t, "agent_args", f"{source} [run]"),
                start_timeout=_num(run_t, "start_timeout", f"{source} [run]", 1.0, 3600.0, 60.0))

    net = _table(raw, "network", source)
    _unknown(net, {"subnet", "tls", "insecure"}, f"{source} [network]")
    plan.subnet = net.get("subnet", DEFAULT_SUBNET)
    try:
        subnet = ipaddress.ip_network(plan.subnet)
    except ValueError:
        raise PlanError(f"{source} [network].subnet: bad subnet {plan.subnet!r}") from None
    if not subnet.is_private or subnet.version != 4 or subnet.num_addresses < 4:
        raise PlanError(f"{source} [network].subnet: {plan.subnet} must be a private IPv4 "
                        f"network with room for hosts (e.g. {DEFAULT_SUBNET})")
    for k in ("tls", "insecure"):
        if not isinstance(net.get(k, False), bool):
            raise PlanError(f"{source} [network].{k}: expected true or false")
    plan.tls = net.get("tls", False)
    plan.insecure = net.get("insecure", False)

    hosts_t = _table(raw, "hosts", source)
    if not hosts_t:
        raise PlanError(f"{source}: no [hosts.NAME] tables: a plan needs at least one host")
    free_addrs = (str(a) for a in subnet.hosts())
    explicit: dict[int, str] = {}
    counts: list[tuple[str, int]] = []
    for hname, ht in hosts_t.items():
        where = f"{source} [hosts.{hname}]"
        if not _HOST_RE.match(hname):
            raise PlanError(f"{where}: bad host name {hname!r}: use 1-8 lowercase letters/digits, "
                            f"starting with a letter")
        if not isinstance(ht, dict):
            raise PlanError(f"{where}: expected a table")
        _unknown(ht, _HOST_KEYS, where)
        backend = ht.get("backend", "local")
        if backend not in BACKENDS:
            raise PlanError(f"{where}.backend: unknown backend {backend!r}; use one of {BACKENDS}")
        link_t = _table(ht, "link", where)
        _unknown(link_t, _LINK_KEYS, f"{where}.link")
        rate = link_t.get("rate", "")
        if rate and (not isinstance(rate, str) or not _RATE_RE.match(rate)):
            raise PlanError(f"{where}.link.rate: bad rate {rate!r}: e.g. '100mbit', '512kbit'")
        link = Link(delay_ms=_num(link_t, "delay_ms", f"{where}.link", 0.0, 10000.0, 0.0),
                    jitter_ms=_num(link_t, "jitter_ms", f"{where}.link", 0.0, 10000.0, 0.0),
                    loss=_num(link_t, "loss", f"{where}.link", 0.0, 1.0, 0.0), rate=rate)
        if link.shaped and backend != "netns":
            raise PlanError(f"{where}.link: link shaping needs the netns backend "
                            f"(tc netem on the host's own link); {backend!r} hosts cannot be shaped")
        h = Host(name=hname, backend=backend, link=link,
                 python=ht.get("python", ""), user=ht.get("user", ""),
                 identity=ht.get("identity", ""), workdir=ht.get("workdir", ""),
                 ssh_port=_num(ht, "ssh_port", where, 1, 65535, 22, integer=True),
                 router_port=_num(ht, "router_port", where, 0, 65535, 0, integer=True))
        for k in ("python", "user", "identity", "workdir", "address"):
            if not isinstance(ht.get(k, ""), str):
                raise PlanError(f"{where}.{k}: expected a string")
        addr = ht.get("address", "")
        if backend == "netns":
            if addr:
                try:
                    ok = ipaddress.ip_address(addr) in subnet
                except ValueError:
                    ok = False
                if not ok:
                    raise PlanError(f"{where}.address: {addr!r} is not an address in the "
                                    f"network's subnet {plan.subnet}")
            h.router_port = h.router_port or LAUNCHER_PORT
        elif backend == "local":
            if addr and addr not in ("127.0.0.1", "localhost"):
                raise PlanError(f"{where}.address: a local host is 127.0.0.1 (got {addr!r})")
            addr = "127.0.0.1"
        else:
            if not addr:
                raise PlanError(f"{where}.address: an ssh host needs an address (name or IP)")
            if not re.match(r"^[A-Za-z0-9.\-:]+$", addr):
                raise PlanError(f"{where}.address: bad host address {addr!r}")
            if h.user and not re.match(r"^[A-Za-z0-9_.\-]+$", h.user):
                raise PlanError(f"{where}.user: bad user name {h.user!r}")
            if h.workdir and not h.workdir.startswith("/"):
                raise PlanError(f"{where}.workdir: {h.workdir!r} must be an absolute path on "
                                f"the remote host (or left out for the login directory)")
            h.ssh_options = _strlist(ht, "ssh_options", where)
            for o in h.ssh_options:
                if not re.match(r"^[A-Za-z]+=[^\s]+$", o):
                    raise PlanError(f"{where}.ssh_options: bad option {o!r}: use 'Key=Value' "
                                    f"(passed as ssh -o Key=Value)")
            h.router_port = h.router_port or LAUNCHER_PORT
        h.address = addr
        if "agents" in ht and "agent_ids" in ht:
            raise PlanError(f"{where}: give either agents = N or agent_ids = [...], not both")
        if "agent_ids" in ht:
            ids = ht["agent_ids"]
            if not isinstance(ids, list) or not all(isinstance(i, int) and not isinstance(i, bool)
                                                    for i in ids):
                raise PlanError(f"{where}.agent_ids: expected a list of integers")
            for i in ids:
                if not 0 <= i <= 4095:
                    raise PlanError(f"{where}.agent_ids: id {i} outside 0..4095")
                if i in explicit:
                    raise PlanError(f"{where}.agent_ids: duplicate agent id {i} (also on host "
                                    f"{explicit[i]!r})")
                explicit[i] = hname
            h.agents = sorted(ids)
        elif "agents" in ht:
            counts.append((hname, _num(ht, "agents", where, 0, 4096, 0, integer=True)))
        plan.hosts[hname] = h

    # netns addresses: explicit first, then the next free ones in order
    netns = [h for h in plan.hosts.values() if h.backend == "netns"]
    if netns and len(netns) != len(plan.hosts):
        others = sorted(h.name for h in plan.hosts.values() if h.backend != "netns")
        raise PlanError(f"{source}: netns hosts cannot be mixed with other backends "
                        f"(hosts {others}): a namespace cannot reach this machine's or remote hosts")
    taken = {h.address for h in netns if h.address}
    if len(taken) != len([h for h in netns if h.address]):
        raise PlanError(f"{source}: two netns hosts have the same address")
    for h in netns:
        if not h.address:
            h.address = next(a for a in free_addrs if a not in taken)
            taken.add(h.address)
    if netns and len(netns) > subnet.num_addresses - 3:
        raise PlanError(f"{source}: subnet {plan.subnet} too small for {len(netns)} hosts")

    # agent ids: counted hosts take the lowest ids not given explicitly
    total = len(explicit) + sum(c for _, c in counts)
    if total == 0:
        raise PlanError(f"{source}: no agents: give some host agents = N or agent_ids = [...]")
    free_ids = iter(i for i in range(total) if i not in explicit)
    for hname, c in counts:
        plan.hosts[hname].agents = [next(free_ids) for _ in range(c)]
    beyond = sorted(i for i in explicit if i >= total)
    if beyond:
        raise PlanError(f"{source}: agent ids must be exactly 0..{total - 1} (the world numbers "
                        f"agents 0..N-1); ids {beyond} are out of that range")

    # world, recorder, faults
    world = _table(raw, "world", source)
    _unknown(world, {"host", "port"}, f"{source} [world]")
    if "host" not in world:
        raise PlanError(f"{source}: missing [world] host = \"NAME\": one host runs the world "
                        f"(the swarm's router)")
    plan.world_host = _known_host(plan, world["host"], f"{source} [world].host")
    plan.world_port = _num(world, "port", f"{source} [world]", 1, 65535, None, integer=True) or 0
    wh = plan.hosts[plan.world_host]
    if not plan.world_port and wh.backend != "local":
        plan.world_port = WORLD_PORT      # local: a free port is picked at ``up``
    if wh.backend in ("netns", "ssh") and wh.router_port == plan.world_port and wh.agents:
        raise PlanError(f"{source} [hosts.{wh.name}].router_port: {wh.router_port} is the "
                        f"world's port on the same host")
    if plan.world_port:
        check_endpoint(plan.world_endpoint(), f"{source} [world]")
    if wh.backend == "ssh" and not plan.insecure:
        raise PlanError(f"{source} [network]: a world on an ssh host generates the run's "
                        f"credentials remotely, which compose cannot fetch yet; set "
                        f"[network] insecure = true for ssh worlds")
    rec = _beside_world(plan, raw, "recorder", "recorder", {"host", "enabled"}, source,
                        "the world starts it before any agent")
    if rec:
        plan.recorder_host = plan.world_host
        if rec.get("enabled", True) is False:
            plan.recorder_host = ""
    flt = _beside_world(plan, raw, "faults", "faults process", {"host", "plan"}, source,
                        "the world's --chaos PLAN starts it")
    if flt:
        plan.faults_host = plan.world_host
        fp = flt.get("plan", "")
        if not isinstance(fp, str) or not fp:
            raise PlanError(f"{source} [faults].plan: expected the path of a faults plan")
        if not Path(fp).is_absolute():
            fp = str((Path(source).parent / fp).resolve())
        plan.faults_plan = fp
    return plan


def _beside_world(plan: Plan, raw: dict, name: str, what: str, allowed: set, source: str,
                  why: str) -> dict:
    """A ``[recorder]`` / ``[faults]`` table: its keys checked, its host the world's (the
    process runs beside the world because ``why``)."""
    t = _table(raw, name, source)
    if t:
        _unknown(t, allowed, f"{source} [{name}]")
        host = _known_host(plan, t.get("host", plan.world_host), f"{source} [{name}].host")
        if host != plan.world_host:
            raise PlanError(f"{source} [{name}].host: the {what} runs beside the world "
                            f"({why}): use host = {plan.world_host!r}")
    return t


def _known_host(plan: Plan, name, where: str) -> str:
    if name not in plan.hosts:
        raise PlanError(f"{where}: unknown host {name!r}; hosts are {sorted(plan.hosts)}")
    return name
