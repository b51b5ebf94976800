"""Wire message types. One dataclass per kind; each field has a validator in its spec.

Times: ``t`` is the sender's clock in seconds (wall clock for agents, Unix epoch; sim time
is ``sim_t``). Positions in metres, velocities in m/s, angles in radians.
"""

from __future__ import annotations

from dataclasses import field

from mesh.codec import (REASONS, AGENT_ID, ANGLE, F, MAX_LIST, MAX_MESSAGE_BYTES, SEQ, TIME, _b, _bool,
                        _ext, _f, _i, _keys, _l, _opt, _s, _tup, message)

POINT = _l(F, maxlen=2, minlen=2)
POLYGON = _l(POINT, maxlen=64, minlen=3)
COUNT = _i(0, 2**53)

_TASK4 = _tup(_i(0, 2**31), F, F, _f(0.0, 1e6))
_TASK6 = _tup(_i(0, 2**31), F, F, _f(0.0, 1e6), _s(32), _f(0.0, 1e6))


def SENSED_TASK(name, v):
    """A sensed task: ``[id, x m, y m, service s]``, or with what it needs, ``[id, x, y,
    service, capability, weight]`` (a team of classes)."""
    return _TASK6(name, v) if isinstance(v, (list, tuple)) and len(v) == 6 else _TASK4(name, v)


_TASK5 = _tup(_i(0, 2**31), F, F, _f(0.0, 1e6), TIME)


def GOSSIP_TASK(name, v):
    """A gossiped task: ``[id, x m, y m, service s]``, or with its deadline on the mission
    clock, ``[id, x, y, service, due s]``."""
    return _TASK5(name, v) if isinstance(v, (list, tuple)) and len(v) == 5 else _TASK4(name, v)


# -- typed ext sub-schemas: what mechanisms put into Heartbeat.ext, Obs.ext, Status.ext
HEARTBEAT_EXT = _keys({
    "cbba": _ext,                       # CBBA bids, winners, timestamps (agent/cbba.py checks)
    "cov": _b(),                        # coverage bitmap (agent/coverage.py)
    "map": _b(),                        # map tiles (agent/fusion.py)
    "dsp": _keys({                      # a dispatcher's target and gossip (agent/dispatch.py)
        "tgt": _tup(F, F, _i(-1, 2**31)),                   # where it flies, the task or -1
        "k": _l(GOSSIP_TASK, maxlen=64),                    # [id, x, y, service(, due)]
        "d": _l(_i(0, 2**31), maxlen=64),                   # tasks believed done
    }),
    "pol": _keys({                      # a learned policy's gossip (agent/policy.py)
        "k": _l(_tup(_i(0, 2**31), F, F, _f(0.0, 1e6))),    # known tasks [id, x, y, service]
        "d": _l(_i(0, 2**31)),                              # tasks believed done
        "v": _i(0, 2**62),                                  # visited cells, a bit mask
    }),
})
OBS_EXT = _keys({
    "tasks": _l(SENSED_TASK),          # sensed [id, x m, y m, service s(, capability, weight)]
    "mission_t": TIME,                  # s, the mission clock
    "central": _l(F, maxlen=4, minlen=4),   # the centralized plan's reference x, y, vx, vy
})
STATUS_EXT = _keys({
    "gaps": COUNT, "sent": COUNT, "stalls": COUNT,          # the shell's own account
    "byzantine": _s(32),                # the lie it was told to tell (chaos)
    "dropped": _l(_tup(AGENT_ID, TIME), maxlen=64),         # neighbours dropped: (id, t)
    "robust": _keys({"consensus": _s(16), "noise": _s(16), "degree": COUNT, "F": COUNT,
                     "trimmed": COUNT, "ok": _bool, "f_max": COUNT}),
    "orca": _keys({k: COUNT for k in ("decisions", "infeasible", "guarded", "max_neighbours",
                                      "n_ms", "n_k")}
                  | {k: _f(0.0, 1e7) for k in ("ms_p50", "ms_p99", "ms_max", "cpu_p50",
                                               "cpu_p99", "k_ms_p50", "k_ms_p99")}),
    "map": _keys({"nx": COUNT, "ny": COUNT, "cell": _f(0.0, 1e3), "q": F, "fused": _b(),
                  "self": _b(), "bytes_sent": COUNT, "received": COUNT, "duplicates": COUNT,
                  "rejected": COUNT, "sources": COUNT,
                  # robust fusion: the weight it gives each source, [[id, weight], ...]
                  "source_weights": _l(_tup(AGENT_ID, _f(0.0, 1.0)))}),
    # the claim checks' switches and counts (agent/claim_guard.py), when hardened
    "guard": _keys({k: _bool for k in ("progress", "damping", "plausible")}
                   | {k: COUNT for k in ("bans", "damped", "caught", "released", "lapsed",
                                         "implausible_bid", "implausible_lock", "capability",
                                         "future_stamp", "position_lie")}
                   # who it banned how often: [[id, bans], ...] (the world judges who lied)
                   | {"banned": _l(_tup(AGENT_ID, COUNT), maxlen=4096)}),
    # winners declared gone (crashed; agent/cbba.py) and the claims of theirs it reset
    "gone": _keys({"agents": _l(AGENT_ID, maxlen=4096), "released": COUNT}),
    "central": _keys({"missing_reference": COUNT}),
    "cbba_bad": COUNT, "cov_known": _f(0.0, 1.0), "cov_bad": COUNT,
    "phase": _s(32),                    # the mission's phase: flock, sweep, service, park
    "parks": COUNT,                     # parking spots chosen with nothing left to do
    "detour": _keys({"plans": COUNT, "failed": COUNT,      # paths planned round obstacles
                     "round_agents": COUNT}),               # ... round drones in the way
    "dispatch": _keys({k: COUNT for k in ("decisions", "n_ms", "known", "done", "serviced",
                                          "bad")}
                      | {k: _f(0.0, 1e7) for k in ("ms_p50", "ms_p99", "ms_max")}),
    "policy": _keys({k: COUNT for k in ("decisions", "n_ms", "known", "done", "bad")}
                    | {k: _f(0.0, 1e7) for k in ("tick_cpu_ms", "ms_p50", "ms_p99", "ms_max",
                                                 "cpu_p50", "cpu_p99")}),
})


@message("hb", id=AGENT_ID, seq=SEQ, t=TIME, x=F, y=F, vx=F, vy=F, heading=ANGLE,
         ext=HEARTBEAT_EXT)
class Heartbeat:
    """One radio packet per agent per tick: liveness + the estimates neighbours need.

    ``ext`` carries mechanism payloads keyed by mechanism name (``HEARTBEAT_EXT``).
    """
    id: int
    seq: int
    t: float
    x: float
    y: float
    vx: float
    vy: float
    heading: float
    ext: dict = field(default_factory=dict)

    ID_FIELDS = ("id",)


@message("rxb", seq=SEQ, t=TIME, to=AGENT_ID, pk=_l(_b(MAX_MESSAGE_BYTES), maxlen=MAX_LIST),
         delay=_l(_f(0.0, 1e6), maxlen=MAX_LIST))
class RadioBatch:
    """What one receiver hears in one broker flush: ``pk[k]`` is a packet exactly as its
    sender broadcast it (Heartbeat bytes), ``delay[k]`` the channel delay in ms the radio
    gave it. One message per receiver per flush, so the bus carries n messages where a
    per-packet radio carried n x degree. ``seq`` counts batches per receiver (a gap is a
    batch lost between the broker and the receiver). The receiver drops a packet older than
    its delay plus one control period (``late``): stale data is worse than none."""
    seq: int
    t: float
    to: int
    pk: list
    delay: list

    ID_FIELDS = ("to",)


@message("radiostats", seq=SEQ, t=TIME, sim_t=TIME, final=_i(0, 1), counters=_ext,
         latency_ms=_ext, recent_ms=_ext, routed_upto=_ext, ext=_ext)
class RadioStats:
    """The radio broker's running account (about 1 Hz, and once with ``final=1`` after the
    world froze it): per-packet counters (sent, delivered, dropped by range / loss / fault,
    late at the broker), the latency sender stamp -> broker publish over the run
    (``latency_ms``: p50/p99/max/n) and over the last second (``recent_ms``), and the last
    routed sequence number per sender (``routed_upto``, final only)."""
    seq: int
    t: float
    sim_t: float
    final: int
    counters: dict
    latency_ms: dict
    recent_ms: dict
    routed_upto: dict
    ext: dict = field(default_factory=dict)


@message("radiolog", seq=SEQ, t=TIME, src=_l(AGENT_ID), sseq=_l(SEQ), dst=_l(AGENT_ID),
         bseq=_l(SEQ), delay=_l(_f(0.0, 1e6)))
class RadioLog:
    """Which packet the broker delivered to whom, in delivery order: entry k says packet
    ``sseq[k]`` of sender ``src[k]`` went to ``dst[k]`` in that receiver's batch ``bseq[k]``.
    Published every ~0.1 s (or every 4096 deliveries) for recorders: with the broadcasts on
    ``radio/tx`` it rebuilds every receiver's exact input, without a second copy of each
    packet per receiver on the bus. ``delay[k]`` is the channel delay (ms) it was given."""
    seq: int
    t: float
    src: list
    sseq: list
    dst: list
    bseq: list
    delay: list


@message("obs", id=AGENT_ID, seq=SEQ, t=TIME, sim_t=TIME, x=F, y=F, vx=F, vy=F,
         scan=_l(_f(0.0, 1e6), maxlen=360), scan_range=_f(0.0, 1e6), n=_i(0, 4096),
         ext=OBS_EXT)
class Obs:
    """Sensor reading for one agent (noisy GPS-like pose and velocity, range scan).

    ``scan[k]`` is the free distance along world-frame angle ``2*pi*k/len(scan)``, capped at
    ``scan_range``. ``n`` is the number of agent slots in the run (ids are ``0..n-1``).
    ``ext``: extra sensors (``OBS_EXT``).
    """
    id: int
    seq: int
    t: float
    sim_t: float
    x: float
    y: float
    vx: float
    vy: float
    scan: list
    scan_range: float
    n: int
    ext: dict = field(default_factory=dict)

    ID_FIELDS = ("id",)


@message("cmd", id=AGENT_ID, seq=SEQ, t=TIME, vx=F, vy=F, obs_seq=SEQ, rx_n=SEQ)
class Cmd:
    """The velocity an agent wants; the world turns it into bounded forces.

    ``obs_seq`` (the sensor reading this decision used) and ``rx_n`` (radio packets taken
    from the inbox so far) say what the decision was based on, so a recording can feed the
    same inputs to a fresh agent tick by tick (``python -m recorder replay-agent``)."""
    id: int
    seq: int
    t: float
    vx: float
    vy: float
    obs_seq: int = 0
    rx_n: int = 0

    ID_FIELDS = ("id",)


@message("mission", id=AGENT_ID, mode=_s(32), arena=POINT, obstacles=_l(POLYGON, maxlen=256),
         goal=_opt(POINT), radius=_f(0.0, 100.0), vmax=_f(0.0, 1e3), params=_ext)
class Mission:
    """What the world tells an agent about its task. ``mode`` names the behaviour
    (``flock``, ``goto`` ...). ``obstacles`` is only filled when the scenario grants the map
    (the single-agent baseline); swarm agents get an empty list and must sense."""
    id: int
    mode: str
    arena: list
    obstacles: list
    goal: list | None
    radius: float
    vmax: float
    params: dict = field(default_factory=dict)

    ID_FIELDS = ("id",)


@message("status", id=AGENT_ID, seq=SEQ, t=TIME, neighbours=_l(AGENT_ID, maxlen=4096),
         rejected=_keys({r: COUNT for r in REASONS + ("overflow",)}),
         lat_ms=_l(_f(0.0, 1e7), maxlen=4096), heading=ANGLE, ext=STATUS_EXT,
         rx=_keys({k: COUNT for k in ("batches", "packets", "late", "superseded",
                                      "batch_gaps")}))
class Status:
    """An agent's periodic self-report (about 1 Hz): neighbour table, rejected-input counts,
    radio latencies it measured since the last report (sender stamp -> taken, of the packets
    it used), its consensus heading, and its radio inbox account ``rx`` (totals since start:
    ``packets`` taken, ``late`` dropped as too old, ``superseded`` by a newer packet of the
    same sender in the same tick, ``batch_gaps`` batches that never arrived); ``ext``: what the
    shell and the behaviour report (``STATUS_EXT``)."""
    id: int
    seq: int
    t: float
    neighbours: list
    rejected: dict
    lat_ms: list
    heading: float
    ext: dict = field(default_factory=dict)
    rx: dict = field(default_factory=dict)

    ID_FIELDS = ("id",)


@message("truth", seq=SEQ, t=TIME, sim_t=TIME, ids=_l(AGENT_ID), x=_l(F), y=_l(F),
         vx=_l(F), vy=_l(F), hits_aa=_i(0, 2**53), hits_ao=_i(0, 2**53))
class Truth:
    """Ground truth of every live body. Published by the world for recorders and judges only.

    ``hits_aa`` / ``hits_ao``: agent-agent / agent-obstacle contacts that began since the
    previous Truth, so collisions can be recounted from a recording."""
    seq: int
    t: float
    sim_t: float
    ids: list
    x: list
    y: list
    vx: list
    vy: list
    hits_aa: int = 0
    hits_ao: int = 0


@message("telemetry", seq=SEQ, t=TIME, sim_t=TIME, order=_f(0.0, 1.0), degree=_f(0.0, 1e4),
         deliveries=_i(0, 2**53), alive=_i(0, 4096), rtf=_f(0.0, 1e6), ext=_ext)
class Telemetry:
    """World metrics at a low rate (order parameter, mean degree, deliveries this tick, ...)."""
    seq: int
    t: float
    sim_t: float
    order: float
    degree: float
    deliveries: int
    alive: int
    rtf: float
    ext: dict = field(default_factory=dict)


@message("control", seq=SEQ, t=TIME, op=_s(32), agents=_l(AGENT_ID, maxlen=4096),
         args=_ext, origin=_s(64))
class Control:
    """A request to a supervisor or the radio model (kill, stop, cont, respawn, radio ...)."""
    seq: int
    t: float
    op: str
    agents: list
    args: dict
    origin: str

    ID_FIELDS = ("agents",)


@message("fault", seq=SEQ, t=TIME, kind=_s(32), agents=_l(AGENT_ID, maxlen=4096), args=_ext,
         phase=_s(16))
class FaultEvent:
    """A fault that was injected (``phase`` = ``start`` or ``end``), for the record."""
    seq: int
    t: float
    kind: str
    agents: list
    args: dict
    phase: str

    ID_FIELDS = ("agents",)


@message("summary", t=TIME, data=_ext)
class Summary:
    """The run's final summary JSON, published once when the world ends."""
    t: float
    data: dict


@message("arena", t=TIME, size=POINT, obstacles=_l(POLYGON, maxlen=256), radio_range=_f(0.0, 1e6),
         radius=_f(0.0, 100.0), config=_ext, starts=_l(POINT), goals=_l(_opt(POINT)),
         tasks=_l(_l(F, maxlen=3, minlen=3)), task_kinds=_l(_tup(_s(32), _f(0.0, 1e6))))
class ArenaInfo:
    """The arena (walled rectangle ``size``, convex obstacle polygons), the run's resolved
    config and its layout (``starts[i]``, ``goals[i]`` (None: no goal) of agent i, the tasks
    placed as ``[x, y, service s]``), published by the world about once per second on
    ``world/arena`` for recorders and viewers (agents never read it: swarm agents must sense
    obstacles and tasks). The layout is what a recording is re-scored against.
    ``task_kinds[j]``: ``[capability, weight]`` of task j, where some task needs one (a team
    of classes; empty otherwise)."""
    t: float
    size: list
    obstacles: list
    radio_range: float
    radius: float
    config: dict = field(default_factory=dict)
    starts: list = field(default_factory=list)
    goals: list = field(default_factory=list)
    tasks: list = field(default_factory=list)
    task_kinds: list = field(default_factory=list)


@message("recstats", seq=SEQ, t=TIME, path=_s(4096), messages=_i(0, 2**62), bytes=_i(0, 2**62),
         gaps=_i(0, 2**62), lost=_i(0, 2**62), rejected=_i(0, 2**62), final=_i(0, 1), ext=_ext)
class RecorderStats:
    """The recorder's running account (about 1 Hz, and once with ``final=1`` when the file is
    complete): messages and bytes written, sequence gaps seen per sender (summed in ``gaps``,
    per stream in ``ext``), messages it could not keep (``lost``) and undecodable ones kept raw
    (``rejected``)."""
    seq: int
    t: float
    path: str
    messages: int
    bytes: int
    gaps: int
    lost: int
    rejected: int
    final: int = 0
    ext: dict = field(default_factory=dict)


@message("step", seq=SEQ, now=TIME, obs=_opt(_b(MAX_MESSAGE_BYTES)),
         mission=_opt(_b(MAX_MESSAGE_BYTES)), rx=_l(_b(MAX_MESSAGE_BYTES), maxlen=MAX_LIST),
         status=_i(0, 1))
class ReplayStep:
    """One control tick for an agent in lockstep (replay) mode: the tick's clock ``now`` and
    the raw inputs it takes in that tick (a new sensor reading and mission, if any, and the
    radio batches, ``RadioBatch`` bytes), exactly as they crossed the bus; ``status`` = 1 when the recorded agent
    also published its Status in that tick."""
    seq: int
    now: float
    obs: bytes | None
    mission: bytes | None
    rx: list
    status: int = 0


@message("stepout", seq=SEQ, cmd=_opt(_b(MAX_MESSAGE_BYTES)), tx=_opt(_b(MAX_MESSAGE_BYTES)))
class ReplayOut:
    """What a lockstep agent produced for one ``ReplayStep``: its Cmd and radio Heartbeat
    bytes (None when it held still without deciding)."""
    seq: int
    cmd: bytes | None
    tx: bytes | None
