"""The world's side of the radio broker process (a plugin): it starts the broker
(``python -m world.broker``) before any agent, watches it, and writes the summary's ``radio``
section from its final account.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import subprocess
import sys
import time

import numpy as np
import zenoh

from mesh.messages import Control, RadioStats
from mesh.metrics import percentiles
from world.plugin import EndView, Plugin, TickView

log = logging.getLogger("world.radiolink")

SETTLED_AFTER_S = 5.0       # run time after which the swarm is past its start (radio lags)


class Lags:
    """The agents' reported sender-to-arrival lags over the run, kept by the second of run
    time they were reported in: the run's percentiles, those once the swarm is past its start
    (``SETTLED_AFTER_S``) and a per-second series. A run's first seconds can cost more than
    its steady state (they did while every process first touched Zenoh's shared-memory
    pools), and a whole-run p99 of a short run then mostly says how the start went; the
    summary tells the two apart."""

    def __init__(self):
        self.by_s: dict[int, list[float]] = {}

    def add(self, sim_t: float, lat_ms) -> None:
        self.by_s.setdefault(max(0, int(sim_t)), []).extend(lat_ms)

    @property
    def all(self) -> list[float]:
        return [x for v in self.by_s.values() for x in v]

    def settled(self) -> list[float]:
        return [x for s, v in self.by_s.items() if s >= SETTLED_AFTER_S for x in v]

    def series(self) -> list[list[float]]:
        """[second, reports, p50, p99] per second of run time."""
        out = []
        for s in sorted(self.by_s):
            v = self.by_s[s]
            if v:
                p = percentiles(v, (50, 99))
                out.append([s, len(v), p["p50"], p["p99"]])
        return out


class RadioLink(Plugin):
    """The world's side of the broker process (a plugin): start it before any agent and wait
    until it is up, keep its latest account, restart it if it dies (its account so far is
    kept), watch the radio's lag (the agents' reports), freeze the broker at the end and
    write the summary's ``radio`` section from its final account."""

    name = "radio"
    LAG_WARN_PERIODS = 3          # radio lag (p99) beyond this many control periods: warn

    def __init__(self, ready_timeout: float = 30.0):
        self.ready_timeout = ready_timeout
        self.proc = None
        self.ctx = None
        self.stats: RadioStats | None = None        # latest account of the live broker
        self.final: RadioStats | None = None
        self.earlier: list[RadioStats] = []         # last accounts of brokers that died
        self.restarts = 0
        self.lag_warned = False
        self.lags = Lags()                          # the agents' reports over the run
        self._recent: list[float] = []              # ... since the last live line
        self._seen: dict[int, int] = {}             # agent -> last Status seq taken
        self._ctl_seq = 0
        self._frozen = False
        self._statuses: dict = {}

    def _on_stats(self, s: RadioStats, key: str) -> None:
        self.stats = s
        if s.final:
            self.final = s

    def argv(self) -> list[str]:
        info = self.ctx.info
        return [info.cfg.python or sys.executable, "-m", "world.broker", "--run", info.keys.run,
                "--agents", str(info.n), "--seed", str(info.cfg.seed),
                "--rate", str(info.cfg.rate),
                "--radio", json.dumps(dataclasses.asdict(info.radio)),
                *self.ctx.child_link("broker")]

    def start(self, ctx) -> None:
        self.ctx = ctx
        ctx.bus.subscribe(ctx.info.keys.radio_stats, RadioStats, self._on_stats)
        self._launch()

    def _launch(self) -> None:
        self.stats = None
        self.proc = self.ctx.spawn("broker", self.argv())
        deadline = time.monotonic() + self.ready_timeout
        while self.stats is None:              # its first account: it is up
            self.ctx.bus.pump()
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise SystemExit(f"the radio broker did not come up (exit code "
                                 f"{self.proc.poll()}); see {self.ctx.info.log_dir or 'its log'}")
            time.sleep(0.02)
        log.info("radio broker pid %d up", self.proc.pid)

    def on_tick(self, tick: TickView) -> None:
        if self.proc.poll() is not None and not self._frozen:
            sys.stderr.write(f"\n*** the radio broker (pid {self.proc.pid}) exited with "
                             f"{self.proc.returncode}; restarting it: no packets are routed "
                             f"meanwhile ***\n")
            if self.stats is not None:
                self.earlier.append(self.stats)
            self.restarts += 1
            self._launch()
        self._statuses = tick.statuses
        for i, st in tick.statuses.items():
            if self._seen.get(i) != st.seq:
                self._seen[i] = st.seq
                self.lags.add(tick.sim_t, st.lat_ms[:1000])
                self._recent.extend(st.lat_ms[:1000])

    def _control(self, op: str) -> None:
        self._ctl_seq += 1
        self.ctx.bus.publish(self.ctx.info.keys.control("broker"), Control(
            seq=self._ctl_seq, t=time.time(), op=op, agents=[], args={}, origin="world"))

    def freeze(self, timeout: float = 5.0) -> RadioStats | None:
        """Stop routing and wait for the final account (None if it never came)."""
        self._frozen = True
        deadline = time.monotonic() + timeout
        while self.final is None:
            if time.monotonic() > deadline or self.proc.poll() is not None:
                log.warning("no final account from the radio broker")
                return None
            self._control("freeze")
            for _ in range(10):
                self.ctx.bus.pump()
                if self.final is not None:
                    break
                time.sleep(0.02)
        return self.final

    def counters(self) -> dict:
        """The run's per-packet counters: the final (or latest) account plus those of any
        broker instance that died; ``rejected`` (by reason) summed the same way."""
        return sum_accounts([*self.earlier, self.final or self.stats])

    def live(self) -> dict:
        """Radio lag over the last second (sender stamp -> arrival, from the agents' reports;
        sender stamp -> broker publish where no agent reported), late drops so far; warns
        once, loudly, when p99 passes a few control periods."""
        recent, self._recent = self._recent, []
        st = self.stats
        if recent:
            p50, p99 = (float(x) for x in np.percentile(np.asarray(recent, dtype=float), (50, 99)))
        elif st is not None and st.recent_ms.get("n"):
            p50, p99 = st.recent_ms["p50"], st.recent_ms["p99"]
        else:
            p50 = p99 = None
        c = self.counters()
        late = (c.get("late_in", 0) + c.get("late_out", 0)
                + agents_rx(self._statuses).get("late", 0))
        rate = self.ctx.info.cfg.rate
        bound_ms = self.LAG_WARN_PERIODS * 1000.0 / rate
        if p99 is not None and p99 > bound_ms and not self.lag_warned:
            self.lag_warned = True
            sys.stderr.write(
                "\n" + "!" * 78 + f"\n!!  RADIO LAG: p99 {p99:.0f} ms over the last second, more "
                f"than {self.LAG_WARN_PERIODS} control periods\n!!  ({bound_ms:.0f} ms). Stale "
                "packets are dropped as late; the machine is overloaded for this swarm.\n"
                + "!" * 78 + "\n")
            sys.stderr.flush()
            log.warning("radio lag p99 %.1f ms > %.1f ms", p99, bound_ms)
        fmt = (lambda v: "-" if v is None else f"{v:.1f}")
        return {"delivered": c.get("delivered", 0),
                "radio_lag_ms": {"p50": p50, "p99": p99, "late": late},
                "line": f"radio lag p50/p99={fmt(p50)}/{fmt(p99)} ms late={late} "
                        f"delivered={c.get('delivered', 0)} "}

    def rejected(self) -> dict:
        return {"broker": self.counters()["rejected"]}

    def summary(self, end: EndView) -> dict:
        final = self.freeze()             # counters final; routed_upto marks where they end
        return {"radio": radio_section(self.ctx.info, end, self.counters(), final,
                                       final or self.stats, self.lags,
                                       lag_warned=self.lag_warned, restarts=self.restarts)}

    def stop(self) -> None:
        if self.proc is None:
            return
        if self.proc.poll() is None:
            try:
                self._control("stop")
            except zenoh.ZError:
                pass
            try:
                self.proc.wait(timeout=3)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)


# ---------------------------------------------------------------- the radio's account, pure
def sum_accounts(accounts) -> dict:
    """Per-packet counters summed over broker accounts (RadioStats; None skipped), with
    ``rejected`` (by reason) summed the same way."""
    out: dict = {"rejected": {}}
    for s in accounts:
        if s is None:
            continue
        for k, v in s.counters.items():
            if isinstance(v, int) and not isinstance(v, bool):
                out[k] = out.get(k, 0) + v
            elif k == "rejected" and isinstance(v, dict):
                for reason, x in v.items():
                    if isinstance(x, int):
                        out["rejected"][reason] = out["rejected"].get(reason, 0) + x
    return out


def agents_rx(statuses) -> dict[str, int]:
    """The agents' radio inbox accounts (Status.rx totals), summed over agents."""
    out: dict[str, int] = {}
    for st in statuses.values():
        for k, v in st.rx.items():
            if isinstance(v, int) and not isinstance(v, bool):
                out[k] = out.get(k, 0) + v
    return out


def radio_section(info, end: EndView, c: dict, final: RadioStats | None,
                  latest: RadioStats | None, lags: Lags, *, lag_warned: bool = False,
                  restarts: int = 0) -> dict:
    """The summary's ``radio`` section from the broker's account: ``c`` its counters
    (``sum_accounts``), ``final`` its final RadioStats (None if it never came), ``latest``
    the account its latency percentiles come from, ``lags`` the agents' reported
    sender-to-arrival lags. One function for the process broker (``RadioLink``) and the
    in-process one (inproc/), so both runs write the same keys."""
    radio_cfg, n = info.radio, info.n
    sent, delivered = c.get("sent", 0), c.get("delivered", 0)
    rounds = sent / max(1, n) if sent else 0
    rx = agents_rx(end.statuses)
    deg = float(np.mean(end.degree_samples)) if end.degree_samples else 0.0
    late = {"at_broker_in": c.get("late_in", 0), "at_broker_out": c.get("late_out", 0),
            "at_agents": rx.get("late", 0)}
    late["total"] = sum(late.values())
    comps = end.components_samples
    return {
        "model": radio_cfg.model,
        **{k: c.get(k, 0) for k in ("sent", "delivered", "dropped_range", "dropped_loss",
                                    "dropped_fault")},
        "late": late,
        "late_bound_ms": {"delay_plus_period": round(
            radio_cfg.delay_ms + radio_cfg.jitter_ms + 1000.0 / info.cfg.rate, 3)},
        "routed_upto": dict(final.routed_upto) if final is not None else {},
        "range": radio_cfg.range,
        "mean_degree": round(deg, 3),
        "deliveries_per_round": round(delivered / rounds, 2) if rounds else 0.0,
        "n_times_degree": round(n * deg, 2),
        "all_to_all_per_round": n * (n - 1),
        "connected_fraction": round(float(np.mean([x == 1 for x in comps])), 4)
        if comps else None,
        "latency_ms": percentiles(lags.all, (50, 99, 100)),
        "latency_settled_ms": {**percentiles(lags.settled(), (50, 99, 100)),
                               "after_s": SETTLED_AFTER_S},
        "latency_series_ms": lags.series(),
        "broker_latency_ms": {k: v for k, v in latest.latency_ms.items()
                              if k in ("n", "p50", "p99", "max")} if latest is not None else {},
        "broker_latency_parts_ms": {k: latest.latency_ms[k] for k in ("to_broker", "in_broker")
                                    if isinstance(latest.latency_ms.get(k), dict)}
        if latest is not None else {},
        "lag_warned": lag_warned,
        "agents_rx": rx,
        "broker": {"batches": c.get("batches", 0), "bytes_out": c.get("bytes_out", 0),
                   "unrouted": c.get("unrouted", 0), "restarts": restarts,
                   "final_account": final is not None},
    }
