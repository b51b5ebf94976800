"""Lockstep (replay) driving of an agent: ticks come from queries, not from the wall clock.

``python -m recorder replay-agent`` feeds a fresh agent process the inputs a recorded agent
took, one tick at a time: each ``ReplayStep`` query carries the tick's clock and the raw
sensor, mission and radio bytes of that tick. The agent's core (agent/core.py, the code every
agent runs: same validation, same neighbour table, same behaviour, same seeded streams)
ticks on them and the query is answered with the Cmd and Heartbeat bytes it returned.
Nothing else changes, so a recorded run's decisions can be reproduced offline and the first
divergence found.
"""

from __future__ import annotations

import logging

from mesh.codec import CodecError, decode, encode
from mesh.messages import ReplayOut, ReplayStep

log = logging.getLogger("agent.lockstep")
POLL_S = 0.0005             # s between looks at the queryable


class Lockstep:
    def __init__(self, core, session, keys, stop_event):
        self.core = core
        self.stop_event = stop_event
        self.queryable = session.declare_queryable(keys.replay_step(core.cfg.id))

    def next_step(self):
        """The next valid ReplayStep query (a bad one is answered with an error, counted);
        None once stopped."""
        while not self.stop_event.is_set():
            query = self.queryable.try_recv()
            if query is None:
                self.stop_event.wait(POLL_S)
                continue
            try:
                step = decode(query.payload.to_bytes() if query.payload is not None else b"",
                              expect=ReplayStep)
            except CodecError as e:
                self.core.rejections.reject(e, "step")
                query.reply_err(f"rejected: {e}".encode())
                query.drop()
                continue
            return query, step
        return None

    def run(self) -> None:
        """Per step: tick the core on its inputs, answer with what it published."""
        while (got := self.next_step()) is not None:
            query, step = got
            out = self.core.tick(step.now, [step.obs] if step.obs is not None else [],
                                 [step.mission] if step.mission is not None else [],
                                 [(step.now, raw) for raw in step.rx],
                                 status=bool(step.status))
            try:
                query.reply(query.key_expr, encode(ReplayOut(seq=step.seq, cmd=out.cmd,
                                                             tx=out.tx)))
            finally:
                query.drop()
