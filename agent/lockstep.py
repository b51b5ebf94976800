"""Lockstep (replay) driving of an agent: ticks come from queries, not from the wall clock.

``python -m recorder replay-agent`` feeds a fresh agent process the inputs a recorded agent
took, one tick at a time: each ``ReplayStep`` query carries the tick's clock and the raw
sensor, mission and radio bytes of that tick. The agent runs its ordinary loop body on them
(same validation, same neighbour table, same behaviour, same seeded streams) and answers the
query with the Cmd and Heartbeat bytes it would have published. Nothing else changes, so a
recorded run's decisions can be reproduced offline and the first divergence found.
"""

from __future__ import annotations

import logging

from mesh.codec import CodecError, decode, encode
from mesh.messages import ReplayOut, ReplayStep

log = logging.getLogger("agent.lockstep")


class _Capture:
    """Stands in for a publisher: keeps the last bytes put in this tick."""

    def __init__(self):
        self.data: bytes | None = None

    def put(self, data: bytes) -> None:
        self.data = bytes(data)

    def take(self) -> bytes | None:
        data, self.data = self.data, None
        return data


class Lockstep:
    def __init__(self, node, session):
        self.node = node
        self.queryable = session.declare_queryable(node.keys.replay_step(node.cfg.id))
        self.cmd, self.tx, self.status = _Capture(), _Capture(), _Capture()
        self.status_due = False
        self._pending = None        # (query, step seq) answered at the start of the next tick

    def publishers(self):
        return self.cmd, self.tx, self.status

    def _answer(self) -> None:
        if self._pending is None:
            return
        query, seq = self._pending
        self._pending = None
        out = ReplayOut(seq=seq, cmd=self.cmd.take(), tx=self.tx.take())
        self.status.take()
        try:
            query.reply(query.key_expr, encode(out))
        finally:
            query.drop()

    def next_tick(self) -> float | None:
        """Answer the previous step, wait for the next one and queue its inputs; its clock."""
        node = self.node
        self._answer()
        while not node.stop_event.is_set():
            query = self.queryable.try_recv()
            if query is None:
                node.stop_event.wait(0.0005)
                continue
            try:
                step = decode(query.payload.to_bytes() if query.payload is not None else b"",
                              expect=ReplayStep)
            except CodecError as e:
                node.rejections.reject(e, "step")
                query.reply_err(f"rejected: {e}".encode())
                query.drop()
                continue
            if step.mission is not None:
                node.mission_in.append(step.mission)
            if step.obs is not None:
                node.obs_in.append(step.obs)
            for raw in step.rx:
                node.rx.append((step.now, raw))
            self.status_due = bool(step.status)
            self._pending = (query, step.seq)
            return step.now
        return None
