"""The run's summary as typed sections: what ``Summary.data`` (and ``--summary PATH``) holds.

Why: the summary is read back by other processes and programs (the recorder re-scores a
recording against it, benches and tests read its figures), so its key names are a contract.
Declared once here (field names, types, ranges; a field with a default may be absent, one
without must be there), it is checked when the world publishes it and when the recorder
decodes it, so a misspelt or retyped key fails where it is written, not in a reader.

Sections and who writes them: the world's shell (``SHELL_KEYS``), ``radio`` (the radio
link), ``faults`` / ``honest_agents`` / ``honest_order_parameter`` / ``byzantine`` /
``robustness`` (chaos control), ``allocation`` / ``coverage`` / ``mapping`` / ``consensus``
/ ``radio_tap`` / ``tasks`` (coordination), ``collisions`` / ``avoidance`` (the judge),
``central_plan``, ``goal``, ``classes`` (the roster, mesh/roster.py) and ``recording`` (the
recorder's account, added to the file after the summary is published). Numbers are checked
finite and in range but kept as written (an int stays an int), so a validated summary is the
same JSON.
"""

from __future__ import annotations

import math
from typing import Any

from mesh.codec import (AGENT_ID, CodecError, _bool, _ext, _i, _keys, _l, _map, _opt, _s,
                        _tup, struct)
from mesh.roster import ROSTER

LONG = 1 << 20          # list lengths: the message size and msgpack limits bound them first


def _num(lo: float = -1e12, hi: float = 1e12):
    """A finite number in [lo, hi], kept as written (int or float)."""
    def check(name: str, v: Any):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise CodecError("type", f"{name} must be a number, got {type(v).__name__}")
        if isinstance(v, float) and not math.isfinite(v):
            raise CodecError("nonfinite", f"{name} is {v}")
        if not lo <= v <= hi:
            raise CodecError("range", f"{name}={v} outside [{lo}, {hi}]")
        return v
    check.shape = ("call",)
    return check


NUM = _num()
NONNEG = _num(0.0)
FRACTION = _num(0.0, 1.0)
COUNT = _i(0, 2**53)
ONUM, ONONNEG, OFRACTION, OCOUNT = _opt(NUM), _opt(NONNEG), _opt(FRACTION), _opt(COUNT)
ID_KEY = _s(8)                       # an agent id as a JSON key ("3")
TEXT = _s(4096)
SERIES = _l(_tup(NONNEG, NUM), maxlen=LONG)            # [[sim s, value], ...]
OSERIES = _l(_tup(NONNEG, ONUM), maxlen=LONG)          # values may be None
EVENTS = _l(_ext, maxlen=LONG)       # event records of varying shape: bounded free maps
IDS = _l(AGENT_ID, maxlen=4096)
COUNTS = _map(_s(64), COUNT, 64)     # counts by reason


# ------------------------------------------------------------------ the shell's own
@struct(final=OFRACTION, steady_mean=OFRACTION, series=SERIES)
class OrderParameter:
    final: float | None
    steady_mean: float | None
    series: list


@struct(eta=NONNEG, speed=NONNEG, density_per_m2=NONNEG, rate_hz=NONNEG)
class RunParams:
    """The run's headline parameters (the full resolved set is ArenaInfo's config)."""
    eta: float
    speed: float
    density_per_m2: float
    rate_hz: float


@struct(world=COUNTS, agents=COUNTS, broker=COUNTS, malformed=COUNT, spoofed_at_router=COUNT,
        spoofed=COUNT, unauthorized=COUNT, overflow=COUNT, total=COUNT)
class Rejected:
    """Rejected messages by who caught them (counts by reason) and totals by kind."""
    world: dict
    agents: dict
    broker: dict
    malformed: int
    spoofed_at_router: int
    spoofed: int
    unauthorized: int
    overflow: int
    total: int


@struct(agent=AGENT_ID, event=_s(8), t=NONNEG)
class LivelinessEvent:
    agent: int
    event: str
    t: float


PERCENTILES = _keys({"p50": ONONNEG, "p99": ONONNEG, "max": ONONNEG, "n": OCOUNT})

# ------------------------------------------------------------------ radio (world/radiolink.py)
@struct(at_broker_in=COUNT, at_broker_out=COUNT, at_agents=COUNT, total=COUNT)
class Late:
    at_broker_in: int
    at_broker_out: int
    at_agents: int
    total: int


@struct(batches=COUNT, bytes_out=COUNT, unrouted=COUNT, restarts=COUNT, final_account=_bool)
class BrokerAccount:
    batches: int
    bytes_out: int
    unrouted: int
    restarts: int
    final_account: bool


@struct(model=_s(32), sent=COUNT, delivered=COUNT, dropped_range=COUNT, dropped_loss=COUNT,
        dropped_fault=COUNT, late=Late.check,
        late_bound_ms=_keys({"delay_plus_period": NONNEG}),
        routed_upto=_map(ID_KEY, COUNT, 4096), range=NONNEG, mean_degree=NONNEG,
        deliveries_per_round=NONNEG, n_times_degree=NONNEG, all_to_all_per_round=COUNT,
        connected_fraction=OFRACTION, latency_ms=PERCENTILES, broker_latency_ms=PERCENTILES,
        lag_warned=_bool,
        agents_rx=_keys({k: COUNT for k in ("batches", "packets", "late", "superseded",
                                            "batch_gaps")}),
        broker=BrokerAccount.check)
class Radio:
    """The radio's account: packets sent, delivered and dropped (by cause), late drops at
    each stage, the routed sequence numbers (where a recording's count ends), degree and
    connectivity, latencies, the agents' inbox totals and the broker's own counters."""
    model: str
    sent: int
    delivered: int
    dropped_range: int
    dropped_loss: int
    dropped_fault: int
    late: dict
    late_bound_ms: dict
    routed_upto: dict
    range: float
    mean_degree: float
    deliveries_per_round: float
    n_times_degree: float
    all_to_all_per_round: int
    connected_fraction: float | None
    latency_ms: dict
    broker_latency_ms: dict
    lag_warned: bool
    agents_rx: dict
    broker: dict


# ------------------------------------------------------------------ chaos (world/control.py)
@struct(events=EVENTS, executed=EVENTS, radio_effects=EVENTS, detected=EVENTS, requests=COUNT,
        fuzz_sent=COUNT, partition_cross_links=_l(_tup(NONNEG, COUNT), maxlen=LONG),
        adversaries=EVENTS)
class Faults:
    """What the faults process injected (``events``), what the supervisor executed, the radio
    effects, when the swarm detected each kill or stop, control requests, fuzz messages sent,
    links across partition cuts over time, and the liars respawned (``adversaries``:
    ``{agent, strategy, sim_t, bid?}``)."""
    events: list
    executed: list
    radio_effects: list
    detected: list
    requests: int
    fuzz_sent: int
    partition_cross_links: list
    adversaries: list


@struct(final=OFRACTION, steady_mean=OFRACTION, series=SERIES, heading_series=SERIES,
        near_frozen_m=OSERIES)
class HonestOrder:
    final: float | None
    steady_mean: float | None
    series: list
    heading_series: list
    near_frozen_m: list


@struct(agents=_map(ID_KEY, _s(32), 4096), onset_s=ONONNEG, honest_heading_at_onset=ONUM,
        honest_heading_final=ONUM, heading_shift_rad=ONONNEG, reported_heading_final=ONUM,
        liars_reported_final=_map(ID_KEY, ONUM, 4096))
class Byzantine:
    agents: dict
    onset_s: float | None
    honest_heading_at_onset: float | None
    honest_heading_final: float | None
    heading_shift_rad: float | None
    reported_heading_final: float | None
    liars_reported_final: dict


@struct(consensus=_opt(_s(16)), F=OCOUNT, degree_min=OCOUNT, degree_mean=ONONNEG,
        agents_locally_ok=COUNT, agents_reporting=COUNT)
class Robustness:
    consensus: str | None
    F: int | None
    degree_min: int | None
    degree_mean: float | None
    agents_locally_ok: int
    agents_reporting: int


# ------------------------------------------------------------------ coordination
@struct(progress=_bool, damping=_bool, plausible=_bool, settle_on_bundle=_bool)
class Hardening:
    progress: bool
    damping: bool
    plausible: bool
    settle_on_bundle: bool


@struct(agents=COUNT, claimed=COUNT, serviced=COUNT, claimed_unable=COUNT)
class ClassService:
    agents: int
    claimed: int
    serviced: int
    claimed_unable: int


@struct(tasks=COUNT, claimed=COUNT, double_assigned=COUNT, rounds=OCOUNT, cost=NONNEG,
        optimal_cost=NONNEG, cost_gap=ONUM, greedy_cost=NONNEG, double_serviced=COUNT,
        serviced=COUNT, serviced_by_claimant=COUNT, all_serviced_s=ONONNEG,
        service_times_s=_l(NONNEG, maxlen=LONG),
        serviced_by=_l(_tup(COUNT, AGENT_ID, NONNEG), maxlen=LONG), winner_lists_agree=_bool,
        converged_s=ONONNEG, network_diameter=OCOUNT, capacity=_i(1, 64),
        cbba_bytes_per_agent_s=NONNEG, task_xy=_l(_tup(NUM, NUM), maxlen=LONG),
        starts=_l(_tup(NUM, NUM), maxlen=4096), honest_tasks=COUNT, honest_serviced=COUNT,
        capability_violations=COUNT, hardening=Hardening.check,
        by_class=_map(_s(32), ClassService.check, 64), guard=_map(_s(32), COUNT, 64))
class Allocation:
    """Claims (from the broadcasts) against the optimum (``capacity``: tasks per agent in its
    assignment), service judged from truth, convergence; ``by_class`` in a team of classes,
    ``guard`` (the honest agents' claim-check counts) when hardened."""
    tasks: int
    claimed: int
    double_assigned: int
    rounds: int | None
    cost: float
    optimal_cost: float
    cost_gap: float | None
    greedy_cost: float
    double_serviced: int
    serviced: int
    serviced_by_claimant: int
    all_serviced_s: float | None
    service_times_s: list
    serviced_by: list
    winner_lists_agree: bool
    converged_s: float | None
    network_diameter: int | None
    capacity: int
    cbba_bytes_per_agent_s: float
    task_xy: list
    starts: list
    honest_tasks: int
    honest_serviced: int
    capability_violations: int
    hardening: dict
    by_class: dict | None = None
    guard: dict | None = None


@struct(fraction=FRACTION, time_to_95_s=ONONNEG, floor_s=NONNEG, time_to_95_over_floor=ONONNEG,
        random_search_95_over_floor=NONNEG, sensor_r=NONNEG, area_m2=NONNEG, series=SERIES)
class Coverage:
    fraction: float
    time_to_95_s: float | None
    floor_s: float
    time_to_95_over_floor: float | None
    random_search_95_over_floor: float
    sensor_r: float
    area_m2: float
    series: list


@struct(error=OFRACTION, observed_fraction=FRACTION, error_not_self=OFRACTION,
        from_others_fraction=FRACTION, occupied_recall=FRACTION)
class AgentMap:
    error: float | None
    observed_fraction: float
    error_not_self: float | None
    from_others_fraction: float
    occupied_recall: float


@struct(error=OFRACTION, error_honest=OFRACTION, error_honest_mean=OFRACTION,
        observed_fraction=OFRACTION, bytes_per_agent_s=NONNEG, error_mean=OFRACTION,
        observed_fraction_mean=OFRACTION, error_not_self_max=OFRACTION, agents_scored=COUNT,
        radio_bytes_per_agent_s=NONNEG, per_agent=_map(ID_KEY, AgentMap.check, 4096),
        robust=_bool)
class Mapping:
    error: float | None
    error_honest: float | None
    error_honest_mean: float | None
    observed_fraction: float | None
    bytes_per_agent_s: float
    error_mean: float | None
    observed_fraction_mean: float | None
    error_not_self_max: float | None
    agents_scored: int
    radio_bytes_per_agent_s: float
    per_agent: dict
    robust: bool


@struct(flock_s=NONNEG, order_parameter=OFRACTION, eta=NONNEG)
class Consensus:
    flock_s: float
    order_parameter: float | None
    eta: float


@struct(from_s=ONONNEG, upto=_map(ID_KEY, COUNT, 4096))
class RadioTap:
    """Where the world's radio tap began and which broadcast of each sender it read last:
    a recording re-counts exactly these."""
    from_s: float | None
    upto: dict


@struct(arrived=COUNT, arriving=COUNT, serviced_in_time=COUNT, expired=COUNT,
        open_at_end=COUNT, completion=OFRACTION, wait_p50_s=ONONNEG, wait_p90_s=ONONNEG,
        wait_mean_s=ONONNEG)
class Tasks:
    """The run's tasks as service in time (the coordination plugin): how many existed by the
    end (``arrived``; ``arriving``: of them, those that appeared after the start), were
    serviced before they expired, expired, were still open; the share serviced in time
    (J) and the waits from arrival to service."""
    arrived: int
    arriving: int
    serviced_in_time: int
    expired: int
    open_at_end: int
    completion: float | None
    wait_p50_s: float | None
    wait_p90_s: float | None
    wait_mean_s: float | None


# ------------------------------------------------------------------ the judge (world/judge.py)
@struct(agent_agent=COUNT, agent_obstacle=COUNT, judge_agent_agent=COUNT,
        judge_agent_obstacle=COUNT, judge_near_misses=COUNT, judge_min_separation=ONUM,
        judge_min_obstacle_separation=ONUM, judge_agent_steps=COUNT, judge_checks=COUNT,
        judge_disagreements=COUNT, counted_by=TEXT)
class Collisions:
    """Contacts: pymunk's contact begins (``agent_agent``, ``agent_obstacle``) and the fcl
    judge's continuous count, near misses and closest gaps."""
    agent_agent: int
    agent_obstacle: int
    judge_agent_agent: int
    judge_agent_obstacle: int
    judge_near_misses: int
    judge_min_separation: float | None
    judge_min_obstacle_separation: float | None
    judge_agent_steps: int
    judge_checks: int
    judge_disagreements: int
    counted_by: str


@struct(what=TEXT, p50_ms=ONONNEG, p99_ms_median=ONONNEG, p99_ms_worst_report=ONONNEG,
        max_ms=ONONNEG, cpu_p99_ms_median=ONONNEG,
        with_k_neighbours=_keys({"p50_ms": ONONNEG, "p99_ms_median": ONONNEG,
                                 "decisions": COUNT}),
        max_neighbours=COUNT, decisions=COUNT, infeasible=COUNT, guarded=COUNT, reports=COUNT)
class DecisionTime:
    what: str
    p50_ms: float | None
    p99_ms_median: float | None
    p99_ms_worst_report: float | None
    max_ms: float | None
    cpu_p99_ms_median: float | None
    with_k_neighbours: dict
    max_neighbours: int
    decisions: int
    infeasible: int
    guarded: int
    reports: int


@struct(mode=_s(32), completed=_bool, completion_time_s=ONONNEG, min_separation=ONUM,
        collision_rate=NONNEG, collisions=COUNT, agent_steps=COUNT, agent_steps_are=TEXT,
        arrived=COUNT, mean_arrival_s=ONONNEG, density_per_m2=NONNEG, area_fraction=NONNEG,
        straight_line_bound_s=ONONNEG, decision_ms=_opt(DecisionTime.check), events=EVENTS)
class Avoidance:
    mode: str
    completed: bool
    completion_time_s: float | None
    min_separation: float | None
    collision_rate: float
    collisions: int
    agent_steps: int
    agent_steps_are: str
    arrived: int
    mean_arrival_s: float | None
    density_per_m2: float
    area_fraction: float
    straight_line_bound_s: float | None
    decision_ms: dict | None
    events: list


# ------------------------------------------------------------------ baselines
@struct(what=TEXT, planned_makespan_s=NONNEG, planning_s=NONNEG, expansions=COUNT,
        restarts=COUNT, failed=_l(AGENT_ID, maxlen=4096), dt=NONNEG)
class CentralPlan:
    what: str
    planned_makespan_s: float
    planning_s: float
    expansions: int
    restarts: int
    failed: list
    dt: float


@struct(reached=_bool, time_s=ONONNEG, path_length=NONNEG, shortest_length=NONNEG,
        ratio=ONONNEG)
class Goal:
    reached: bool
    time_s: float | None
    path_length: float
    shortest_length: float
    ratio: float | None


# ------------------------------------------------------------------ the whole summary
SHELL_KEYS = ("agents", "scenario", "seed", "run", "duration_s", "wall_s", "real_time_factor",
              "startup_s", "ended_by", "agent_pids", "order_parameter", "agents_alive_end",
              "status_seq", "liveliness_events", "world_tick_ms", "params", "rejected",
              "rejected_messages")


@struct(agents=_i(1, 4096), scenario=_s(256), seed=_i(-2**63, 2**63), run=_s(64),
        duration_s=NONNEG, wall_s=NONNEG, real_time_factor=ONONNEG, startup_s=NONNEG,
        ended_by=_opt(TEXT), agent_pids=_l(_i(0, 2**31), maxlen=LONG),
        order_parameter=OrderParameter.check, agents_alive_end=COUNT,
        status_seq=_map(ID_KEY, COUNT, 4096),
        liveliness_events=_l(LivelinessEvent.check, maxlen=LONG),
        world_tick_ms=PERCENTILES, params=RunParams.check, rejected=Rejected.check,
        rejected_messages=COUNT,
        classes=_opt(ROSTER), radio=_opt(Radio.check), faults=_opt(Faults.check),
        honest_agents=_opt(IDS), honest_order_parameter=_opt(HonestOrder.check),
        byzantine=_opt(Byzantine.check), robustness=_opt(Robustness.check),
        allocation=_opt(Allocation.check), coverage=_opt(Coverage.check),
        mapping=_opt(Mapping.check), consensus=_opt(Consensus.check),
        radio_tap=_opt(RadioTap.check), tasks=_opt(Tasks.check),
        collisions=_opt(Collisions.check), avoidance=_opt(Avoidance.check),
        central_plan=_opt(CentralPlan.check), goal=_opt(Goal.check),
        recording=_opt(_ext))
class RunSummary:
    """``Summary.data``: the shell's own keys (required) and every plugin's section (absent
    where its plugin is not part of the run). ``recording`` is the recorder's own account
    (its ``RecorderStats``), which the world adds to the file after publishing."""
    agents: int
    scenario: str
    seed: int
    run: str
    duration_s: float
    wall_s: float
    real_time_factor: float | None
    startup_s: float
    ended_by: str | None
    agent_pids: list
    order_parameter: dict
    agents_alive_end: int
    status_seq: dict
    liveliness_events: list
    world_tick_ms: dict
    params: dict
    rejected: dict
    rejected_messages: int
    classes: dict | None = None
    radio: dict | None = None
    faults: dict | None = None
    honest_agents: list | None = None
    honest_order_parameter: dict | None = None
    byzantine: dict | None = None
    robustness: dict | None = None
    allocation: dict | None = None
    coverage: dict | None = None
    mapping: dict | None = None
    consensus: dict | None = None
    radio_tap: dict | None = None
    tasks: dict | None = None
    collisions: dict | None = None
    avoidance: dict | None = None
    central_plan: dict | None = None
    goal: dict | None = None
    recording: dict | None = None


SUMMARY = RunSummary.check
SECTIONS = tuple(k for k in RunSummary.FIELDS if k not in SHELL_KEYS)


def check_summary(data: Any) -> dict:
    """The summary checked against its declared sections (CodecError naming the key)."""
    return SUMMARY("summary", data)
