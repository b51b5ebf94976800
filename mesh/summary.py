"""The run's summary as typed sections: what ``Summary.data`` (and ``--summary PATH``) holds.

Why: the summary is read back by other processes and programs (the recorder re-scores a
recording against it, benches and tests read its figures), so its key names are a contract.
Declared once here (field names, types, ranges; a field with a default may be absent, one
without must be there), it is checked when the world publishes it and when the recorder
decodes it, so a misspelt or retyped key fails where it is written, not in a reader.

Sections and who writes them: the world's shell (``SHELL_KEYS``), ``radio`` (the radio
link), ``faults`` / ``honest_agents`` / ``honest_order_parameter`` / ``byzantine`` /
``robustness`` (chaos control), ``allocation`` / ``coverage`` / ``mapping`` / ``consensus``
/ ``radio_tap`` / ``tasks`` / ``stuck`` (coordination), ``collisions`` / ``avoidance`` /
``stuck`` of a goal run (the judge),
``central_plan``, ``goal``, ``classes`` (the roster, mesh/roster.py) and ``recording`` (the
recorder's account, added to the file after the summary is published). Numbers are checked
finite and in range but kept as written (an int stays an int), so a validated summary is the
same JSON.
"""

from typing import Annotated, Any, Union

from msgspec import Meta, Struct

from mesh.codec import (AGENT_ID, Checked, Free, Record, array, integer,
                        optional_keys, table, text)
from mesh.roster import ROSTER

LONG = 1 << 20          # list lengths: the message size and msgpack limits bound them first


def _num(lo: float = -1e12, hi: float = 1e12):
    """A finite number in [lo, hi], kept as written (int or float)."""
    return Union[Annotated[int, Meta(ge=int(lo), le=int(hi))],
                 Annotated[float, Meta(ge=float(lo), le=float(hi))]]


NUM = _num()
NONNEG = _num(0.0)
FRACTION = _num(0.0, 1.0)
COUNT = integer(0, 2**53)
ONUM, ONONNEG, OFRACTION, OCOUNT = NUM | None, NONNEG | None, FRACTION | None, COUNT | None
ID_KEY = text(8)                     # an agent id as a JSON key ("3")
TEXT = text(4096)
EVENTS = array(Free, LONG)           # event records of varying shape: bounded free maps
IDS = array(AGENT_ID, 4096)
COUNTS = table(text(64), COUNT, 64)  # counts by reason


class _Pair(Struct, array_like=True, forbid_unknown_fields=True, gc=False):
    """``[sim s, value]``."""
    t: NONNEG
    value: NUM


class _OPair(Struct, array_like=True, forbid_unknown_fields=True, gc=False):
    """``[sim s, value or None]``."""
    t: NONNEG
    value: ONUM


class _Count(Struct, array_like=True, forbid_unknown_fields=True, gc=False):
    """``[sim s, count]``."""
    t: NONNEG
    n: COUNT


class _Serviced(Struct, array_like=True, forbid_unknown_fields=True, gc=False):
    """``[task, agent, sim s]``."""
    task: COUNT
    agent: AGENT_ID
    t: NONNEG


class _XY(Struct, array_like=True, forbid_unknown_fields=True, gc=False):
    x: NUM
    y: NUM


SERIES = array(_Pair, LONG)          # [[sim s, value], ...]
OSERIES = array(_OPair, LONG)        # values may be None


# ------------------------------------------------------------------ the shell's own
class OrderParameter(Record):
    final: OFRACTION
    steady_mean: OFRACTION
    series: SERIES


class RunParams(Record):
    """The run's headline parameters (the full resolved set is ArenaInfo's config)."""
    eta: NONNEG
    speed: NONNEG
    density_per_m2: NONNEG
    rate_hz: NONNEG


class Rejected(Record):
    """Rejected messages by who caught them (counts by reason) and totals by kind."""
    world: COUNTS
    agents: COUNTS
    broker: COUNTS
    malformed: COUNT
    spoofed_at_router: COUNT
    spoofed: COUNT
    unauthorized: COUNT
    overflow: COUNT
    total: COUNT


class LivelinessEvent(Record):
    agent: AGENT_ID
    event: text(8)
    t: NONNEG


PERCENTILES = optional_keys("Percentiles", p50=ONONNEG, p99=ONONNEG, max=ONONNEG, n=OCOUNT)

# ------------------------------------------------------------------ radio (world/radiolink.py)
SETTLED_LAGS = optional_keys("SettledLags", p50=ONONNEG, p99=ONONNEG, max=ONONNEG,
                             after_s=NONNEG)
LATE_BOUND = optional_keys("LateBound", delay_plus_period=NONNEG)
AGENTS_RX = optional_keys("AgentsRx", **{k: COUNT for k in ("batches", "packets", "late",
                                                          "superseded", "batch_gaps")})


class Late(Record):
    at_broker_in: COUNT
    at_broker_out: COUNT
    at_agents: COUNT
    total: COUNT


class BrokerAccount(Record):
    batches: COUNT
    bytes_out: COUNT
    unrouted: COUNT
    restarts: COUNT
    final_account: bool


class Radio(Record):
    """The radio's account: packets sent, delivered and dropped (by cause), late drops at
    each stage, the routed sequence numbers (where a recording's count ends), degree and
    connectivity, latencies, the agents' inbox totals and the broker's own counters."""
    model: text(32)
    sent: COUNT
    delivered: COUNT
    dropped_range: COUNT
    dropped_loss: COUNT
    dropped_fault: COUNT
    late: Late
    late_bound_ms: LATE_BOUND
    routed_upto: table(ID_KEY, COUNT, 4096)
    range: NONNEG
    mean_degree: NONNEG
    deliveries_per_round: NONNEG
    n_times_degree: NONNEG
    all_to_all_per_round: COUNT
    connected_fraction: OFRACTION
    latency_ms: PERCENTILES
    broker_latency_ms: PERCENTILES
    lag_warned: bool
    agents_rx: AGENTS_RX
    broker: BrokerAccount
    # the same lags once the swarm is past its first ``after_s`` seconds, and per second
    latency_settled_ms: SETTLED_LAGS = None
    latency_series_ms: array(array(ONONNEG, 4, 4), 100_000) = None
    # the broker's latency in two parts: sender stamp -> the bus hands it to the broker;
    # from there -> publish
    broker_latency_parts_ms: optional_keys("BrokerLatencyParts", to_broker=PERCENTILES,
                                           in_broker=PERCENTILES) = None


# ------------------------------------------------------------------ chaos (world/control.py)
class Faults(Record):
    """What the faults process injected (``events``), what the supervisor executed, the radio
    effects, when the swarm detected each kill or stop, control requests, fuzz messages sent,
    links across partition cuts over time, and the liars respawned (``adversaries``:
    ``{agent, strategy, sim_t, bid?}``)."""
    events: EVENTS
    executed: EVENTS
    radio_effects: EVENTS
    detected: EVENTS
    requests: COUNT
    fuzz_sent: COUNT
    partition_cross_links: array(_Count, LONG)
    adversaries: EVENTS
    crashed: IDS = None                 # the agents the supervisor killed


class HonestOrder(Record):
    final: OFRACTION
    steady_mean: OFRACTION
    series: SERIES
    heading_series: SERIES
    near_frozen_m: OSERIES


class Byzantine(Record):
    agents: table(ID_KEY, text(32), 4096)
    onset_s: ONONNEG
    honest_heading_at_onset: ONUM
    honest_heading_final: ONUM
    heading_shift_rad: ONONNEG
    reported_heading_final: ONUM
    liars_reported_final: table(ID_KEY, ONUM, 4096)


class Robustness(Record):
    consensus: text(16) | None
    F: OCOUNT
    degree_min: OCOUNT
    degree_mean: ONONNEG
    agents_locally_ok: COUNT
    agents_reporting: COUNT


# ------------------------------------------------------------------ coordination
class Hardening(Record):
    progress: bool
    damping: bool
    plausible: bool
    settle_on_bundle: bool


class ClassService(Record):
    agents: COUNT
    claimed: COUNT
    serviced: COUNT
    claimed_unable: COUNT


class Reauctions(Record):
    """Seconds from a claimant's crash to another agent's first claim of each of its open
    tasks: percentiles and every value."""
    n: COUNT
    p50: ONONNEG
    p99: ONONNEG
    max: ONONNEG
    values: array(NONNEG, LONG)


class Stuck(Record):
    """Agents alive at the end that got no closer to where they still had to be (an open
    claim's task, or their goal) over the last ``window_s`` (mesh/progress.py StuckWatch);
    ``open_claims``: agents with an open claim (task runs)."""
    count: COUNT
    agents: IDS
    window_s: NONNEG
    open_claims: COUNT = None


class Allocation(Record):
    """Claims (from the broadcasts) against the optimum (``capacity``: tasks per agent in its
    assignment), service judged from truth, convergence; ``by_class`` in a team of classes,
    ``guard`` (the honest agents' claim-check counts) when hardened."""
    tasks: COUNT
    claimed: COUNT
    double_assigned: COUNT
    rounds: OCOUNT
    cost: NONNEG
    optimal_cost: NONNEG
    cost_gap: ONUM
    greedy_cost: NONNEG
    double_serviced: COUNT
    serviced: COUNT
    serviced_by_claimant: COUNT
    all_serviced_s: ONONNEG
    service_times_s: array(NONNEG, LONG)
    serviced_by: array(_Serviced, LONG)
    winner_lists_agree: bool
    converged_s: ONONNEG
    network_diameter: OCOUNT
    capacity: integer(1, 64)
    cbba_bytes_per_agent_s: NONNEG
    task_xy: array(_XY, LONG)
    starts: array(_XY, 4096)
    honest_tasks: COUNT
    honest_serviced: COUNT
    capability_violations: COUNT
    hardening: Hardening
    by_class: table(text(32), ClassService, 64) = None
    guard: table(text(32), COUNT, 64) = None
    # bans by honest agents judged from truth: of honest agents and of the named liars
    false_bans: COUNT = None
    liar_bans: COUNT = None
    # a crashed claimant's open tasks (mesh/progress.py Reauction) and their new claims
    orphaned: COUNT = None
    reauctioned: COUNT = None
    reauction_latency_s: Reauctions = None
    # honest agents alive at the end, the tasks they could still get done, done of those
    survivors: COUNT = None
    survivor_tasks: COUNT = None
    survivor_serviced: COUNT = None
    # every dwell of its service time on a task serviced twice, in time order per task
    doubles: array(_Serviced, LONG) = None
    # of the tasks serviced twice, those the later servicer could not have known were done
    # (mesh/tasks.py unknowable_doubles): nobody had said so on the radio yet (the servicer
    # died first, or never knew), or it had declared the one who said so gone (lease)
    doubles_untold: COUNT = None
    doubles_presumed_gone: COUNT = None


class Coverage(Record):
    fraction: FRACTION
    time_to_95_s: ONONNEG
    floor_s: NONNEG
    time_to_95_over_floor: ONONNEG
    random_search_95_over_floor: NONNEG
    sensor_r: NONNEG
    area_m2: NONNEG
    series: SERIES


class AgentMap(Record):
    error: OFRACTION
    observed_fraction: FRACTION
    error_not_self: OFRACTION
    from_others_fraction: FRACTION
    occupied_recall: FRACTION


class Mapping(Record):
    error: OFRACTION
    error_honest: OFRACTION
    error_honest_mean: OFRACTION
    observed_fraction: OFRACTION
    bytes_per_agent_s: NONNEG
    error_mean: OFRACTION
    observed_fraction_mean: OFRACTION
    error_not_self_max: OFRACTION
    agents_scored: COUNT
    radio_bytes_per_agent_s: NONNEG
    per_agent: table(ID_KEY, AgentMap, 4096)
    robust: bool


class Consensus(Record):
    flock_s: NONNEG
    order_parameter: OFRACTION
    eta: NONNEG


class RadioTap(Record):
    """Where the world's radio tap began and which broadcast of each sender it read last:
    a recording re-counts exactly these."""
    from_s: ONONNEG
    upto: table(ID_KEY, COUNT, 4096)


class Tasks(Record):
    """The run's tasks as service in time (the coordination plugin): how many existed by the
    end (``arrived``; ``arriving``: of them, those that appeared after the start), were
    serviced before they expired, expired, were still open; the share serviced in time
    (J) and the waits from arrival to service."""
    arrived: COUNT
    arriving: COUNT
    serviced_in_time: COUNT
    expired: COUNT
    open_at_end: COUNT
    completion: OFRACTION
    wait_p50_s: ONONNEG
    wait_p90_s: ONONNEG
    wait_mean_s: ONONNEG


# ------------------------------------------------------------------ the judge (world/judge.py)
WITH_K = optional_keys("WithK", p50_ms=ONONNEG, p99_ms_median=ONONNEG, decisions=COUNT)


class Collisions(Record):
    """Contacts: pymunk's contact begins (``agent_agent``, ``agent_obstacle``) and the fcl
    judge's continuous count, near misses and closest gaps."""
    agent_agent: COUNT
    agent_obstacle: COUNT
    judge_agent_agent: COUNT
    judge_agent_obstacle: COUNT
    judge_near_misses: COUNT
    judge_min_separation: ONUM
    judge_min_obstacle_separation: ONUM
    judge_agent_steps: COUNT
    judge_checks: COUNT
    judge_disagreements: COUNT
    counted_by: TEXT


class DecisionTime(Record):
    what: TEXT
    p50_ms: ONONNEG
    p99_ms_median: ONONNEG
    p99_ms_worst_report: ONONNEG
    max_ms: ONONNEG
    cpu_p99_ms_median: ONONNEG
    with_k_neighbours: WITH_K
    max_neighbours: COUNT
    decisions: COUNT
    infeasible: COUNT
    guarded: COUNT
    reports: COUNT


class Avoidance(Record):
    mode: text(32)
    completed: bool
    completion_time_s: ONONNEG
    min_separation: ONUM
    collision_rate: NONNEG
    collisions: COUNT
    agent_steps: COUNT
    agent_steps_are: TEXT
    arrived: COUNT
    mean_arrival_s: ONONNEG
    density_per_m2: NONNEG
    area_fraction: NONNEG
    straight_line_bound_s: ONONNEG
    decision_ms: DecisionTime | None
    events: EVENTS


# ------------------------------------------------------------------ baselines
class CentralPlan(Record):
    what: TEXT
    planned_makespan_s: NONNEG
    planning_s: NONNEG
    expansions: COUNT
    restarts: COUNT
    failed: array(AGENT_ID, 4096)
    dt: NONNEG


class Goal(Record):
    reached: bool
    time_s: ONONNEG
    path_length: NONNEG
    shortest_length: NONNEG
    ratio: ONONNEG


# ------------------------------------------------------------------ the whole summary
SHELL_KEYS = ("agents", "scenario", "seed", "run", "duration_s", "wall_s", "real_time_factor",
              "startup_s", "ended_by", "agent_pids", "order_parameter", "agents_alive_end",
              "status_seq", "liveliness_events", "world_tick_ms", "params", "rejected",
              "rejected_messages")


class RunSummary(Record):
    """``Summary.data``: the shell's own keys (required) and every plugin's section (absent
    where its plugin is not part of the run). ``recording`` is the recorder's own account
    (its ``RecorderStats``), which the world adds to the file after publishing."""
    agents: integer(1, 4096)
    scenario: text(256)
    seed: integer(-2**63, 2**63)
    run: text(64)
    duration_s: NONNEG
    wall_s: NONNEG
    real_time_factor: ONONNEG
    startup_s: NONNEG
    ended_by: TEXT | None
    agent_pids: array(integer(0, 2**31), LONG)
    order_parameter: OrderParameter
    agents_alive_end: COUNT
    status_seq: table(ID_KEY, COUNT, 4096)
    liveliness_events: array(LivelinessEvent, LONG)
    world_tick_ms: PERCENTILES
    params: RunParams
    rejected: Rejected
    rejected_messages: COUNT
    classes: ROSTER | None = None
    radio: Radio | None = None
    faults: Faults | None = None
    honest_agents: IDS | None = None
    honest_order_parameter: HonestOrder | None = None
    byzantine: Byzantine | None = None
    robustness: Robustness | None = None
    allocation: Allocation | None = None
    coverage: Coverage | None = None
    mapping: Mapping | None = None
    consensus: Consensus | None = None
    radio_tap: RadioTap | None = None
    tasks: Tasks | None = None
    collisions: Collisions | None = None
    avoidance: Avoidance | None = None
    stuck: Stuck | None = None
    central_plan: CentralPlan | None = None
    goal: Goal | None = None
    recording: Free | None = None


class SummaryMap(dict, Checked):
    """The codec type of ``Summary.data``: a ``RunSummary``'s wire form, as written."""
    SCHEMA = RunSummary


SUMMARY = SummaryMap
SECTIONS = tuple(k for k in RunSummary.FIELDS if k not in SHELL_KEYS)


def check_summary(data: Any) -> dict:
    """The summary checked against its declared sections (CodecError naming the key)."""
    return RunSummary.check("summary", data)
