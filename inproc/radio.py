"""The radio broker in the world's interpreter (a plugin in ``RadioLink``'s place): the same
pure routing core the broker process runs (world/broker/core.py: ``BrokerCore``), fed by the
in-process runner, and the summary's ``radio`` section written by the same function as a
real run's (world/radiolink.py: ``radio_section``).
"""

from __future__ import annotations

import logging

from mesh.codec import CodecError
from mesh.messages import Control
from world.broker.core import HOLD_S, BrokerCore
from world.control import radio_effect
from world.plugin import EndView, Plugin, TickView
from world.radio import make_model
from world.radiolink import Lags, radio_section, sum_accounts

log = logging.getLogger("inproc.radio")


class InprocRadio(Plugin):
    name = "radio"

    def __init__(self):
        self.core: BrokerCore | None = None
        self.ctx = None
        self.lags = Lags()                      # the agents' reports over the run
        self._seen: dict[int, int] = {}
        self._stats_seq = 0

    def start(self, ctx) -> None:
        self.ctx = ctx
        info = ctx.info
        # the radio config as the world core completed it (per-sender ranges of a team)
        self.core = BrokerCore(make_model(info.radio, info.cfg.seed), info.n,
                               1.0 / info.cfg.rate, hold_s=HOLD_S)
        ctx.bus.subscribe(info.keys.control("radio"), Control, self._on_radio)

    def _on_radio(self, c: Control, key: str) -> None:
        """A ``control/radio`` request, as the broker process applies it."""
        if c.op != "radio":
            self.core.rejections.add("range", f"radio op {c.op!r}", key)
            return
        try:
            e = radio_effect(c, self.core.sim_now)
        except CodecError as err:
            self.core.rejections.reject(err, key)
            return
        self.core.add_effect(e)

    def on_tick(self, tick: TickView) -> None:
        for i, st in tick.statuses.items():
            if self._seen.get(i) != st.seq:
                self._seen[i] = st.seq
                self.lags.add(tick.sim_t, st.lat_ms[:1000])

    def live(self) -> dict:
        return {"delivered": self.core.counters().get("delivered", 0)}

    def rejected(self) -> dict:
        return {"broker": self.core.rejections.snapshot()}

    def summary(self, end: EndView) -> dict:
        self.core.freeze()
        self._stats_seq += 1
        final = self.core.stats(self._stats_seq, self.ctx.wall(), final=True)
        return {"radio": radio_section(self.ctx.info, end, sum_accounts([final]), final, final,
                                       self.lags)}
