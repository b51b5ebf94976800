"""Typed configuration of a world run: scenario (from TOML), physics, radio, run settings.

Every field has a unit; the resolved config is logged at start and written into the summary.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

SCENARIO_DIR = Path(__file__).parent / "scenarios"


@dataclass
class Scenario:
    name: str
    description: str = ""
    arena: tuple[float, float] = (40.0, 40.0)          # m, walled rectangle (w, h)
    spawn: tuple[float, float, float, float] = (14.0, 14.0, 26.0, 26.0)  # m, start region
    obstacles: list[list[list[float]]] = field(default_factory=list)  # convex polygons, m
    mode: str = "flock"                                  # agent behaviour the mission asks for
    speed: float = 0.5                                   # m/s cruise speed
    radio_range: float = 6.0                             # m
    eta: float = 0.3                                     # rad, heading noise width
    goal: tuple[float, float] | None = None              # m, for goto missions
    grant_map: bool = False                              # agents are given the obstacle map
    duration: float | None = None                        # s, the scenario's own end
    params: dict = field(default_factory=dict)           # extra mission parameters
    layout: str = "random"                               # start/goal layout (world/layouts.py)
    reference_agents: int = 12                           # the swarm size the spawn region /
    # layout is drawn for: up to this many get exactly it, more grow it at its density

    @classmethod
    def load(cls, name_or_path: str) -> "Scenario":
        """A scenario name (file in world/scenarios/) or a path to a TOML file."""
        p = Path(name_or_path)
        if not p.suffix:
            p = SCENARIO_DIR / f"{name_or_path}.toml"
        if not p.exists():
            known = sorted(x.stem for x in SCENARIO_DIR.glob("*.toml"))
            raise SystemExit(f"unknown scenario {name_or_path!r}; known: {', '.join(known)}")
        with open(p, "rb") as f:
            raw = tomllib.load(f)
        obstacles = [o["polygon"] for o in raw.pop("obstacle", [])]
        known_fields = {f.name for f in dataclasses.fields(cls)}
        unknown = set(raw) - known_fields
        if unknown:
            raise SystemExit(f"{p}: unknown scenario keys {sorted(unknown)}")
        for key in ("arena", "spawn", "goal"):
            if raw.get(key) is not None:
                raw[key] = tuple(float(v) for v in raw[key])
        sc = cls(obstacles=obstacles, **raw)
        for poly in sc.obstacles:
            if len(poly) < 3:
                raise SystemExit(f"{p}: obstacle polygon needs >= 3 points")
        return sc


@dataclass
class PhysicsConfig:
    hz: float = 100.0            # physics steps per second
    radius: float = 0.25         # m, agent disc radius
    mass: float = 1.0            # kg
    drag: float = 0.5            # N per (m/s), linear drag
    tau: float = 0.25            # s, velocity-tracking time constant of the motor controller
    accel_max: float = 3.0       # m/s^2
    speed_max: float = 1.5       # m/s
    gps_sigma: float = 0.05      # m, position noise of the pose sensor
    vel_sigma: float = 0.03      # m/s, velocity noise
    scan_rays: int = 8           # rays of the range scan (world frame, evenly spaced)
    scan_range: float = 4.0      # m


@dataclass
class RadioConfig:
    range: float = 6.0           # m, nothing is delivered beyond this
    base_loss: float = 0.01      # loss probability at distance 0
    edge_loss: float = 0.10      # added loss probability at distance == range (grows as d^2)
    delay_ms: float = 0.0        # fixed delivery delay
    jitter_ms: float = 0.0       # uniform extra delay in [0, jitter]
    model: str = "physical"      # "physical" (the above) or "perfect" (no loss, delay, range)

    def loss_at(self, d: float) -> float:
        return min(1.0, self.base_loss + self.edge_loss * (d / self.range) ** 2)


@dataclass
class RunConfig:
    agents: int = 12
    duration: float | None = None     # s; None = until Ctrl-C or the scenario's end
    seed: int = 0
    run: str = "main"
    rate: float = 20.0                # Hz, agent control tick and sensor rate
    spawn: bool = True                # start agent processes ourselves
    start_timeout: float = 60.0       # s, wait this long for every agent's liveliness
    summary: str | None = None
    progress: bool = True
    python: str = ""                  # interpreter for agent processes ("" = this one)
    agent_args: list[str] = field(default_factory=list)
    agent_nice: int = 0               # CPU niceness added to spawned agents (0 = same as world)
