"""Key expressions, in one place, so no process spells a topic by hand.

Everything of a run lives under ``swarm/<run>/``: two swarms sharing one router never mix.
"""

from __future__ import annotations

import re

ROOT = "swarm"
_RUN_RE = re.compile(r"^[A-Za-z0-9_\-]{1,64}$")


def check_run(run: str) -> str:
    """A run id is one key chunk: letters, digits, ``_`` and ``-`` only."""
    if not isinstance(run, str) or not _RUN_RE.match(run):
        raise ValueError(f"bad run id {run!r}: use 1-64 of [A-Za-z0-9_-]")
    return run


class Keys:
    """The key expressions of one run. ``Keys("r1").radio_tx(3) == "swarm/r1/radio/tx/3"``."""

    def __init__(self, run: str):
        self.run = check_run(run)
        self.base = f"{ROOT}/{run}"

    # everything of the run
    @property
    def all(self) -> str:
        return f"{self.base}/**"

    @property
    def recorded(self) -> list[str]:
        """What a recorder subscribes to: every key family of the run that carries messages,
        except the per-receiver radio copies (``unrecorded``). One key expression each
        (Zenoh subscribes to one expression at a time)."""
        b = self.base
        return [self.obs("*"), self.mission("*"), self.cmd("*"), self.status("*"),
                self.radio_tx("*"), self.radio_log, self.radio_stats, f"{b}/world/**",
                f"{b}/faults/**", f"{b}/control/**", self.recorder_stats]

    @property
    def recorded_tokens(self) -> list[str]:
        """Liveliness tokens a recorder follows (up / down changes)."""
        return [self.alive("*")]

    @property
    def unrecorded(self) -> dict[str, str]:
        """Keys a recorder deliberately leaves out, and why."""
        return {
            self.radio_rx("*"): "per-receiver batches of radio/tx packets: the broker's "
                                "radio/log says which packet went to whom, so radio/tx + "
                                "radio/log rebuild them exactly; at 192 agents they are ~15k "
                                "messages/s the recorder would spend most of a CPU on",
            self.radio_alive: "the radio broker's liveliness token (its radio/stats say it is up)",
            self.recorder_alive: "recorders' liveliness tokens",
            self.host_alive("*"): "compose host launchers' liveliness tokens",
            self.replay_step("*"): "lockstep replay queries on a replay's private router, not "
                                   "messages of the run",
        }

    # world -> agent i (sensors; only that agent may read them)
    def obs(self, i: int | str) -> str:
        return f"{self.base}/agent/{i}/obs"

    # world -> agent i: mission (map, goal, mode); re-sent periodically
    def mission(self, i: int | str) -> str:
        return f"{self.base}/agent/{i}/mission"

    # agent i -> world: desired velocity
    def cmd(self, i: int | str) -> str:
        return f"{self.base}/agent/{i}/cmd"

    # agent i -> anyone: periodic status (estimates, counters)
    def status(self, i: int | str) -> str:
        return f"{self.base}/agent/{i}/status"

    # agent i -> radio model
    def radio_tx(self, i: int | str) -> str:
        return f"{self.base}/radio/tx/{i}"

    # radio model -> agent j
    def radio_rx(self, j: int | str) -> str:
        return f"{self.base}/radio/rx/{j}"

    # radio broker -> world, recorders: its running account (RadioStats)
    @property
    def radio_stats(self) -> str:
        return f"{self.base}/radio/stats"

    # radio broker -> recorders: which packet went to whom (RadioLog), and its token
    @property
    def radio_log(self) -> str:
        return f"{self.base}/radio/log"

    @property
    def radio_alive(self) -> str:
        return f"{self.base}/radio/alive"

    # liveliness token of agent i
    def alive(self, i: int | str) -> str:
        return f"{self.base}/alive/{i}"

    # lockstep (replay) ticks for agent i: a queryable that answers a ReplayStep
    def replay_step(self, i: int | str) -> str:
        return f"{self.base}/agent/{i}/step"

    # the recorder: liveliness token once it is subscribed; its running account
    @property
    def recorder_alive(self) -> str:
        return f"{self.base}/recorder/alive"

    @property
    def recorder_stats(self) -> str:
        return f"{self.base}/recorder/stats"

    # world -> recorders, viewers: the arena and the resolved config (about 1 Hz)
    @property
    def arena(self) -> str:
        return f"{self.base}/world/arena"

    # world telemetry and ground truth (never subscribed by agents)
    @property
    def truth(self) -> str:
        return f"{self.base}/world/truth"

    @property
    def telemetry(self) -> str:
        return f"{self.base}/world/telemetry"

    @property
    def summary(self) -> str:
        return f"{self.base}/world/summary"

    @property
    def scene(self) -> str:
        return f"{self.base}/world/scene"

    # faults process -> anyone: fault events; -> supervisors: control requests
    @property
    def fault_event(self) -> str:
        return f"{self.base}/faults/event"

    def control(self, target: str) -> str:
        """Requests to a supervisor (``world`` or a host launcher) or to the radio model."""
        return f"{self.base}/control/{target}"

    # liveliness token of a compose host launcher (the router of one host's agents)
    def host_alive(self, host: str) -> str:
        return f"{self.base}/host/{host}"

    def agent_id_from(self, key: str) -> int | None:
        """The agent id in ``.../tx/<id>``, ``.../agent/<id>/...`` or ``.../alive/<id>``."""
        parts = str(key).split("/")
        try:
            if len(parts) >= 5 and parts[2] == "radio" and parts[3] in ("tx", "rx"):
                return int(parts[4])
            if len(parts) >= 4 and parts[2] in ("agent", "alive"):
                return int(parts[3])
        except ValueError:
            return None
        return None
