"""Wire message types. One typed struct per kind (``msgspec.Struct``, checked as it is
decoded: mesh/codec.py); each field's type says what it may hold.

Times: ``t`` is the sender's clock in seconds (wall clock for agents, Unix epoch; sim time
is ``sim_t``). Positions in metres, velocities in m/s, angles in radians.

The mechanism payloads in ``Heartbeat.ext``, ``Obs.ext`` and ``Status.ext`` are declared here
too, each once: ``HeartbeatExt``, ``ObsExt``, ``StatusExt`` (the keys a mechanism may put, each
with its type). A payload is checked by that declaration and by nothing else: the CBBA payload
arrives as a ``CbbaPayload`` (a map the codec checked), which agent/cbba.py takes as it is.
The payloads of the hot messages (a heartbeat's, a sensor reading's) are decoded straight
into their structs, in compiled code, and turned into the maps and lists their readers use.
"""

import msgspec
from msgspec import Struct

from mesh.codec import (AGENT_ID, ANGLE, F, MAX_ID, MAX_LIST, MAX_MESSAGE_BYTES, REASONS, SEQ,
                        TIME, UNSET, CodecError, Free, Message, Positional, UnsetType, array, blob,
                        checked_list, checked_map, convert, integer, keyed, message, num,
                        optional_keys, plain, text)
from mesh.params import MISSION_PARAMS
from mesh.roster import ROSTER
from mesh.runconfig import RUN_CONFIG
from mesh.summary import SUMMARY

POINT = array(F, maxlen=2, minlen=2)
POLYGON = array(POINT, maxlen=64, minlen=3)
COUNT = integer(0, 2**53)
FINITE = num(-float("inf"), float("inf"))
TASK_ID = integer(0, 2**31)
SERVICE = num(0.0, 1e6)
MAX_TASKS = 1024
MAX_WP = 16          # waypoints a CBBA claimant may state (agent/cbba.py with_way)


# -- tasks: positional records ([id, x, y, service, ...])
def _with_weight(t: list) -> None:
    if len(t) == 5:
        raise CodecError("type", "a sensed task is [id, x, y, service(, capability, "
                                 "weight(, due))]: a capability needs its weight")


class SensedTask(Positional):
    """``[id, x m, y m, service s]``, or with what it needs, ``[id, x, y, service,
    capability, weight]`` (a team of classes), or with its deadline on the mission clock as
    well, ``[id, x, y, service, capability, weight, due s]`` (tasks that expire)."""
    id: TASK_ID
    x: F
    y: F
    service: SERVICE
    cap: text(32) | UnsetType = UNSET
    weight: SERVICE | UnsetType = UNSET
    due: TIME | UnsetType = UNSET

    PLAIN_CHECK = staticmethod(_with_weight)


class GossipTask(Positional):
    """A gossiped task: ``[id, x m, y m, service s]``, or with its deadline on the mission
    clock, ``[id, x, y, service, due s]``."""
    id: TASK_ID
    x: F
    y: F
    service: SERVICE
    due: TIME | UnsetType = UNSET


# -- the CBBA payload (agent/cbba.py encode_msg): checked here, taken as it is by decode_msg
def _aligned(d) -> None:
    if not len(d["ids"]) == len(d["y"]) == len(d["z"]):
        raise CodecError("schema", "cbba: ids, y and z differ in length")
    if len(d["sa"]) != len(d["st"]):
        raise CodecError("schema", "cbba: sa and st differ in length")
    if len(d.get("ga", ())) != len(d.get("gt", ())):
        raise CodecError("schema", "cbba: ga and gt differ in length")
    if len(d.get("wp", ())) % 2:
        raise CodecError("schema", "cbba: wp is x0, y0, x1, y1, ...: an odd length")


# the bid of a task its winner has serviced (agent/cbba.py mark_done): nobody outbids it, and
# a packet that carries it (own or relayed) says that task was serviced by that winner
LOCKED_BID = 1e6


class CbbaPayload(dict):
    """``Heartbeat.ext["cbba"]`` as the codec checked it (``CbbaWire``, and the aligned
    lists of equal length): agent/cbba.py decode_msg takes such a map without checking it
    again, and checks any other map against the same declaration (``validate``)."""

    @classmethod
    def validate(cls, obj) -> "CbbaPayload":
        return _CBBA_PLAIN(convert(obj, CbbaWire))


class CbbaWire(Struct, forbid_unknown_fields=True, gc=False):
    """CBBA's broadcast state: task ids sorted, with the sender's bids ``y`` and winners
    ``z`` (-1: none) aligned with them; the agents it has news of (``sa``) with the news'
    stamps (``st``); the tasks it knows (``tasks``, sent now and then), its path ``b`` and
    the tasks it believes done; the winners it declares gone (crashed: ``ga``, with the
    information time each declaration is about, ``gt``), its phase (``ph``: 1 = on its way
    to its first task, 0 = holding claims it does not fly to yet) and its waypoints before
    that task (``wp``: x0, y0, x1, y1, ..., at most ``MAX_WP`` points)."""
    ids: array(TASK_ID, MAX_TASKS)
    y: array(FINITE, MAX_TASKS)
    z: array(integer(-1, MAX_ID), MAX_TASKS)
    sa: array(AGENT_ID, MAX_ID + 1)
    st: array(FINITE, MAX_ID + 1)
    tasks: array(SensedTask, MAX_TASKS) | UnsetType = UNSET
    b: array(TASK_ID, MAX_TASKS) | UnsetType = UNSET
    done: array(TASK_ID, MAX_TASKS) | UnsetType = UNSET
    ga: array(AGENT_ID, MAX_ID + 1) | UnsetType = UNSET
    gt: array(FINITE, MAX_ID + 1) | UnsetType = UNSET
    ph: integer(0, 1) | UnsetType = UNSET
    wp: array(F, 2 * MAX_WP) | UnsetType = UNSET

    PLAIN_AS = CbbaPayload
    PLAIN_CHECK = staticmethod(_aligned)


_CBBA_PLAIN = plain(CbbaWire)


class DspTarget(Positional):
    """``[x, y, task]``: where a dispatcher flies, the task or -1."""
    x: F
    y: F
    task: integer(-1, 2**31)


# -- typed ext sub-schemas: what mechanisms put into Heartbeat.ext, Obs.ext, Status.ext
# (decoded straight into these structs and turned into maps: mesh/codec.py ``plain``)
HeartbeatExt = optional_keys(
    "HeartbeatExt",
    cbba=CbbaWire,                      # CBBA bids, winners, timestamps (agent/cbba.py)
    cov=blob(),                         # coverage bitmap (agent/coverage.py)
    map=blob(),                         # map tiles (agent/fusion.py)
    dsp=optional_keys("DispatchGossip",  # a dispatcher's target and gossip (agent/dispatch.py)
                      tgt=DspTarget,
                      k=array(GossipTask, 64),              # [id, x, y, service(, due)]
                      d=array(TASK_ID, 64)))                # tasks believed done
ObsExt = optional_keys(
    "ObsExt",
    tasks=array(SensedTask),            # sensed [id, x, y, service(, capability, weight(, due))]
    mission_t=TIME,                     # s, the mission clock
    central=array(F, maxlen=4, minlen=4))   # the centralized plan's reference x, y, vx, vy


class Dropped(Positional):
    id: AGENT_ID
    t: TIME


class SourceWeight(Positional):
    id: AGENT_ID
    weight: num(0.0, 1.0)


class Banned(Positional):
    id: AGENT_ID
    bans: COUNT


def _counts(*names):
    return {k: COUNT for k in names}


def _floats(*names, hi=1e7):
    return {k: num(0.0, hi) for k in names}


StatusExt = checked_map(optional_keys(
    "StatusExt",
    gaps=COUNT, sent=COUNT, stalls=COUNT,                   # the shell's own account
    byzantine=text(32),                 # the lie it was told to tell (chaos)
    dropped=array(Dropped, 64),         # neighbours dropped: (id, t)
    robust=optional_keys("Robust", consensus=text(16), noise=text(16), degree=COUNT, F=COUNT,
                         trimmed=COUNT, ok=bool, f_max=COUNT),
    orca=optional_keys("OrcaReport", **_counts("decisions", "infeasible", "guarded",
                                               "max_neighbours", "n_ms", "n_k"),
                       **_floats("ms_p50", "ms_p99", "ms_max", "cpu_p50", "cpu_p99",
                                 "k_ms_p50", "k_ms_p99")),
    map=optional_keys("MapReport", nx=COUNT, ny=COUNT, cell=num(0.0, 1e3), q=F, fused=blob(),
                      self=blob(), bytes_sent=COUNT, received=COUNT, duplicates=COUNT,
                      rejected=COUNT, sources=COUNT,
                      # robust fusion: the weight it gives each source, [[id, weight], ...]
                      source_weights=array(SourceWeight)),
    # the claim checks' switches and counts (agent/claim_guard.py), when hardened
    guard=optional_keys("GuardReport", **{k: bool for k in ("progress", "damping", "plausible")},
                        **_counts("bans", "damped", "caught", "released", "lapsed",
                                  "implausible_bid", "implausible_lock", "capability",
                                  "future_stamp", "position_lie", "over_capacity", "overdue"),
                        # who it banned how often: [[id, bans], ...] (the world judges who lied)
                        banned=array(Banned, MAX_ID + 1)),
    # winners declared gone (crashed; agent/cbba.py) and the claims of theirs it reset
    gone=optional_keys("GoneReport", agents=array(AGENT_ID, MAX_ID + 1), released=COUNT),
    central=optional_keys("CentralReport", missing_reference=COUNT),
    cbba_bad=COUNT, cov_known=num(0.0, 1.0), cov_bad=COUNT,
    phase=text(32),                     # the mission's phase: flock, sweep, service, park
    parks=COUNT,                        # parking spots chosen with nothing left to do
    detour=optional_keys("DetourReport", plans=COUNT, failed=COUNT,    # paths round obstacles
                         round_agents=COUNT),                          # ... round drones
    dispatch=optional_keys("DispatchReport", **_counts("decisions", "n_ms", "known", "done",
                                                       "serviced", "bad"),
                           **_floats("ms_p50", "ms_p99", "ms_max"))),
    "StatusExt", "``Status.ext``: what the shell and the behaviour report.")


class TaskKind(Positional):
    cap: text(32)
    weight: SERVICE


TaskKinds = checked_list(array(TaskKind), "TaskKinds",
                         "``ArenaInfo.task_kinds``: ``[capability, weight]`` per task.")

_BYTES = blob(MAX_MESSAGE_BYTES)
REJECTED = keyed(REASONS + ("overflow",), COUNT)                   # counts by reason
RX_ACCOUNT = keyed(("batches", "packets", "late", "superseded", "batch_gaps"), COUNT)


@message
class Heartbeat(Message, tag="hb"):
    """One radio packet per agent per tick: liveness + the estimates neighbours need.

    ``ext`` carries mechanism payloads keyed by mechanism name (``HeartbeatExt``).
    """
    id: AGENT_ID
    seq: SEQ
    t: TIME
    x: F
    y: F
    vx: F
    vy: F
    heading: ANGLE
    ext: HeartbeatExt = msgspec.field(default_factory=dict)

    ID_FIELDS = ("id",)


@message
class RadioBatch(Message, tag="rxb"):
    """What one receiver hears in one broker flush: ``pk[k]`` is a packet exactly as its
    sender broadcast it (Heartbeat bytes), ``delay[k]`` the channel delay in ms the radio
    gave it, and its header as the broker read it when it validated the packet: sender
    ``src[k]``, the sender's sequence number ``sseq[k]`` and its send stamp ``sent[k]`` (the
    Heartbeat's ``t``). One message per receiver per flush, so the bus carries n messages
    where a per-packet radio carried n x degree. ``seq`` counts batches per receiver (a gap
    is a batch lost between the broker and the receiver). Only the broker may publish a
    batch (the router's ACL), so the receiver drops a packet older than its delay plus two
    control periods (``late``) and all but the newest of each sender (``superseded``) from
    the header alone, and decodes only the packets it uses."""
    seq: SEQ
    t: TIME
    to: AGENT_ID
    pk: array(_BYTES, MAX_LIST)
    delay: array(num(0.0, 1e6), MAX_LIST)
    src: array(AGENT_ID, MAX_LIST) = msgspec.field(default_factory=list)
    sseq: array(SEQ, MAX_LIST) = msgspec.field(default_factory=list)
    sent: array(TIME, MAX_LIST) = msgspec.field(default_factory=list)

    ID_FIELDS = ("to", "src")


@message
class RadioStats(Message, tag="radiostats"):
    """The radio broker's running account (about 1 Hz, and once with ``final=1`` after the
    world froze it): per-packet counters (sent, delivered, dropped by range / loss / fault,
    late at the broker), the latency sender stamp -> broker publish over the run
    (``latency_ms``: p50/p99/max/n, and the same of its two parts: ``to_broker``, sender
    stamp -> the bus hands it to the broker, and ``in_broker``, from there -> publish) and
    over the last second (``recent_ms``), and the last routed sequence number per sender
    (``routed_upto``, final only)."""
    seq: SEQ
    t: TIME
    sim_t: TIME
    final: integer(0, 1)
    counters: Free
    latency_ms: Free
    recent_ms: Free
    routed_upto: Free
    ext: Free = msgspec.field(default_factory=dict)


@message
class RadioLog(Message, tag="radiolog"):
    """Which packet the broker delivered to whom, in delivery order: entry k says packet
    ``sseq[k]`` of sender ``src[k]`` went to ``dst[k]`` in that receiver's batch ``bseq[k]``.
    Published every ~0.1 s (or every 4096 deliveries) for recorders: with the broadcasts on
    ``radio/tx`` it rebuilds every receiver's exact input, without a second copy of each
    packet per receiver on the bus. ``delay[k]`` is the channel delay (ms) it was given."""
    seq: SEQ
    t: TIME
    src: array(AGENT_ID)
    sseq: array(SEQ)
    dst: array(AGENT_ID)
    bseq: array(SEQ)
    delay: array(num(0.0, 1e6))


@message
class Obs(Message, tag="obs"):
    """Sensor reading for one agent (noisy GPS-like pose and velocity, range scan).

    ``scan[k]`` is the free distance along world-frame angle ``2*pi*k/len(scan)``, capped at
    ``scan_range``. ``n`` is the number of agent slots in the run (ids are ``0..n-1``).
    ``ext``: extra sensors (``ObsExt``).
    """
    id: AGENT_ID
    seq: SEQ
    t: TIME
    sim_t: TIME
    x: F
    y: F
    vx: F
    vy: F
    scan: array(num(0.0, 1e6), 360)
    scan_range: num(0.0, 1e6)
    n: integer(0, 4096)
    ext: ObsExt = msgspec.field(default_factory=dict)

    ID_FIELDS = ("id",)


@message
class Cmd(Message, tag="cmd"):
    """The velocity an agent wants; the world turns it into bounded forces.

    ``obs_seq`` (the sensor reading this decision used) and ``rx_n`` (radio packets taken
    from the inbox so far) say what the decision was based on, so a recording can feed the
    same inputs to a fresh agent tick by tick (``python -m recorder replay-agent``)."""
    id: AGENT_ID
    seq: SEQ
    t: TIME
    vx: F
    vy: F
    obs_seq: SEQ = 0
    rx_n: SEQ = 0

    ID_FIELDS = ("id",)


@message
class Mission(Message, tag="mission"):
    """What the world tells an agent about its task. ``mode`` names the behaviour
    (``flock``, ``goto`` ...). ``obstacles`` is only filled when the scenario grants the map
    (the single-agent baseline); swarm agents get an empty list and must sense. ``radius``
    and ``vmax`` are the agent's own body and cruise speed.

    ``params``: the resolved parameter groups of the mode's behaviour by wire name
    (``mesh.params.resolve_mode``: ``{"flock": {"eta": ..., ...}, ...}``), every field of a
    group present and checked against its declared type and range. ``roster``: the team of
    classes (``mesh.roster``: class name -> its agents, speeds, body, payload,
    capabilities), empty without one. ``radio_range`` and ``max_speed``: how far the radio
    reaches and the motors' top speed in this run (a class of the roster has its own),
    what a failure detector bounds a neighbour's silence by; 0 where the sender does not
    say (a silence is then never a failure)."""
    id: AGENT_ID
    mode: text(32)
    arena: POINT
    obstacles: array(POLYGON, 256)
    goal: POINT | None
    radius: num(0.0, 100.0)
    vmax: num(0.0, 1e3)
    params: MISSION_PARAMS = msgspec.field(default_factory=dict)
    roster: ROSTER = msgspec.field(default_factory=dict)
    radio_range: num(0.0, 1e6) = 0.0
    max_speed: num(0.0, 1e3) = 0.0

    ID_FIELDS = ("id",)


@message
class Status(Message, tag="status"):
    """An agent's periodic self-report (about 1 Hz): neighbour table, rejected-input counts,
    radio latencies it measured since the last report (sender stamp -> taken, of the packets
    it used), its consensus heading, and its radio inbox account ``rx`` (totals since start:
    ``packets`` taken, ``late`` dropped as too old, ``superseded`` by a newer packet of the
    same sender in the same tick, ``batch_gaps`` batches that never arrived); ``ext``: what the
    shell and the behaviour report (``StatusExt``)."""
    id: AGENT_ID
    seq: SEQ
    t: TIME
    neighbours: array(AGENT_ID, 4096)
    rejected: REJECTED
    lat_ms: array(num(0.0, 1e7), 4096)
    heading: ANGLE
    ext: StatusExt = msgspec.field(default_factory=dict)
    rx: RX_ACCOUNT = msgspec.field(default_factory=dict)

    ID_FIELDS = ("id",)


@message
class Truth(Message, tag="truth"):
    """Ground truth of every live body. Published by the world for recorders and judges only.

    ``hits_aa`` / ``hits_ao``: agent-agent / agent-obstacle contacts that began since the
    previous Truth, so collisions can be recounted from a recording."""
    seq: SEQ
    t: TIME
    sim_t: TIME
    ids: array(AGENT_ID)
    x: array(F)
    y: array(F)
    vx: array(F)
    vy: array(F)
    hits_aa: COUNT = 0
    hits_ao: COUNT = 0


@message
class Telemetry(Message, tag="telemetry"):
    """World metrics at a low rate (order parameter, mean degree, deliveries this tick, ...)."""
    seq: SEQ
    t: TIME
    sim_t: TIME
    order: num(0.0, 1.0)
    degree: num(0.0, 1e4)
    deliveries: COUNT
    alive: integer(0, 4096)
    rtf: num(0.0, 1e6)
    ext: Free = msgspec.field(default_factory=dict)


@message
class Control(Message, tag="control"):
    """A request to a supervisor or the radio model (kill, stop, cont, respawn, radio ...)."""
    seq: SEQ
    t: TIME
    op: text(32)
    agents: array(AGENT_ID, 4096)
    args: Free
    origin: text(64)

    ID_FIELDS = ("agents",)


@message
class FaultEvent(Message, tag="fault"):
    """A fault that was injected (``phase`` = ``start`` or ``end``), for the record."""
    seq: SEQ
    t: TIME
    kind: text(32)
    agents: array(AGENT_ID, 4096)
    args: Free
    phase: text(16)

    ID_FIELDS = ("agents",)


@message
class Summary(Message, tag="summary"):
    """The run's final summary JSON, published once when the world ends: its sections as
    declared in mesh/summary.py (names, types, ranges), what ``--summary PATH`` writes."""
    t: TIME
    data: SUMMARY


@message
class ArenaInfo(Message, tag="arena"):
    """The arena (walled rectangle ``size``, convex obstacle polygons), the run's resolved
    config (``mesh.runconfig.RunConfig``: run, scenario, physics and radio settings, every
    parameter group resolved, the roster) and its layout (``starts[i]``, ``goals[i]``
    (None: no goal) of agent i, the tasks placed as ``[x, y, service s]``), published by the
    world about once per second on ``world/arena`` for recorders and viewers (agents never
    read it: swarm agents must sense obstacles and tasks). The layout is what a recording is
    re-scored against. ``task_kinds[j]``: ``[capability, weight]`` of task j, where some task
    needs one (a team of classes; empty otherwise)."""
    t: TIME
    size: POINT
    obstacles: array(POLYGON, 256)
    radio_range: num(0.0, 1e6)
    radius: num(0.0, 100.0)
    config: RUN_CONFIG
    starts: array(POINT) = msgspec.field(default_factory=list)
    goals: array(POINT | None) = msgspec.field(default_factory=list)
    tasks: array(array(F, maxlen=3, minlen=3)) = msgspec.field(default_factory=list)
    task_kinds: TaskKinds = msgspec.field(default_factory=list)


@message
class RecorderStats(Message, tag="recstats"):
    """The recorder's running account (about 1 Hz, and once with ``final=1`` when the file is
    complete): messages and bytes written, sequence gaps seen per sender (summed in ``gaps``,
    per stream in ``ext``), messages it could not keep (``lost``) and undecodable ones kept raw
    (``rejected``)."""
    seq: SEQ
    t: TIME
    path: text(4096)
    messages: integer(0, 2**62)
    bytes: integer(0, 2**62)
    gaps: integer(0, 2**62)
    lost: integer(0, 2**62)
    rejected: integer(0, 2**62)
    final: integer(0, 1) = 0
    ext: Free = msgspec.field(default_factory=dict)


@message
class ReplayStep(Message, tag="step"):
    """One control tick for an agent in lockstep (replay) mode: the tick's clock ``now`` and
    the raw inputs it takes in that tick (a new sensor reading and mission, if any, and the
    radio batches, ``RadioBatch`` bytes), exactly as they crossed the bus; ``status`` = 1 when
    the recorded agent also published its Status in that tick."""
    seq: SEQ
    now: TIME
    obs: _BYTES | None
    mission: _BYTES | None
    rx: array(_BYTES, MAX_LIST)
    status: integer(0, 1) = 0


@message
class ReplayOut(Message, tag="stepout"):
    """What a lockstep agent produced for one ``ReplayStep``: its Cmd and radio Heartbeat
    bytes (None when it held still without deciding)."""
    seq: SEQ
    cmd: _BYTES | None
    tx: _BYTES | None
