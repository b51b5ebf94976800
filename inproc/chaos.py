"""A fault plan (examples/chaos/*.toml, parsed by faults/plan.py) executed in-process.

The faults process's own firing logic (faults/runner.py: ``FaultsRunner._fire``: victims
drawn with the plan's seed from the live agents, one fault per victim, the respawn flags of
a liar, a colluder's target heading, a hang's resume, a radio window) runs unchanged; its
requests and announcements go onto the in-process bus instead of Zenoh, stamped with the
simulated clock, so the world's chaos plugin (world/control.py) executes them as it does
in a real run: kills, hangs and respawns on the in-process agents, radio effects in the
broker core. The run clock is the simulation's own (no telemetry to extrapolate).

Not applied in-process: ``fuzz`` and ``impostor`` (they test the process boundary: the bus's
access control and the receivers' codecs under a flood); a plan with them says so once.
"""

from __future__ import annotations

import logging
import sys

from faults.plan import Plan, Step, schedule
from faults.runner import FaultsRunner
from mesh.messages import Control, FaultEvent

log = logging.getLogger("inproc.chaos")
PROCESS_ONLY = ("fuzz", "impostor")


class InprocFaults(FaultsRunner):
    """``FaultsRunner`` without a session: ``advance(sim_t)`` fires what is due."""

    def __init__(self, plan: Plan, bus, keys, wall):
        super().__init__(plan, transport=None, run=keys.run)
        self.bus = bus
        self.wall = wall                 # () -> the simulated wall clock (message stamps)
        self.pending: list[tuple[float, object]] = [(s.t, s) for s in schedule(plan)]
        self.step_no = 0
        self.sim_t = 0.0
        self.skipped: list[str] = []
        kinds = sorted({f.kind for f in plan.faults if f.kind in PROCESS_ONLY})
        if kinds:
            sys.stderr.write(f"in-process: {', '.join(kinds)} faults of the plan are not "
                             f"applied (they need the process boundary)\n")

    # -- what the faults process would have heard
    def heard(self, alive, headings: dict) -> None:
        with self._lock:
            self.alive = set(alive)
            self.seen_ids |= self.alive
            self.headings.update(headings)

    # -- the runner's outputs, onto the in-process bus
    def _put(self, key: str, data: bytes) -> None:
        self.bus.publish_raw(key, data)

    def control(self, op: str, agents: list[int], args: dict | None = None) -> None:
        target = "radio" if op == "radio" else "supervisor"
        self.bus.publish(self.keys.control(target), Control(
            seq=self._next_seq(), t=self.wall(), op=op, agents=list(agents), args=args or {},
            origin="faults"))

    def event(self, kind: str, agents: list[int], args: dict, phase: str = "start") -> None:
        self.bus.publish(self.keys.fault_event, FaultEvent(
            seq=self._next_seq(), t=self.wall(), kind=kind, agents=list(agents), args=args,
            phase=phase))
        self.log.append({"kind": kind, "agents": list(agents), "phase": phase,
                         "run_t": round(self.sim_t, 3), **{
                             k: v for k, v in args.items() if k in ("strategy", "sent", "refused")}})
        log.info("fault %s %s %s %s", kind, phase, agents, args)

    def advance(self, sim_t: float) -> None:
        """Fire every step (and every follow-up, e.g. a hang's resume) due by ``sim_t``."""
        self.sim_t = sim_t
        pending = self.pending
        while pending:
            pending.sort(key=lambda x: x[0])
            if pending[0][0] > sim_t:
                break
            _, item = pending.pop(0)
            if isinstance(item, Step):
                self.step_no += 1
                if self.plan.faults[item.fault].kind in PROCESS_ONLY:
                    self.skipped.append(self.plan.faults[item.fault].kind)
                    continue
                pending += self._fire(item, self.step_no, sim_t)
            else:
                pending += item() or []
