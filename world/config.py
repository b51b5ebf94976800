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
    classes: list = field(default_factory=list)          # [[class]] tables (world/classes.py);
    # none: one class from the physics and scenario defaults

    @classmethod
    def load(cls, name_or_path: str) -> "Scenario":
        """A scenario name (file in world/scenarios/) or a path to a TOML file."""
        p = Path(name_or_path)
        if not p.suffix and "/" not in name_or_path:
            p = SCENARIO_DIR / f"{name_or_path}.toml"
            if not p.exists():
                raise SystemExit(f"unknown scenario {name_or_path!r}; known: "
                                 f"{', '.join(known_scenarios())}")
        if not p.is_file():
            raise SystemExit(f"scenario file {name_or_path}: no such file")
        try:
            with open(p, "rb") as f:
                raw = tomllib.load(f)
        except tomllib.TOMLDecodeError as e:
            raise SystemExit(f"{p}: not valid TOML: {e}") from None
        except (OSError, UnicodeDecodeError) as e:
            raise SystemExit(f"{p}: cannot read: {e}") from None
        obs = raw.pop("obstacle", [])
        if not isinstance(obs, list) or not all(isinstance(o, dict) and "polygon" in o
                                                for o in obs):
            raise SystemExit(f"{p}: each [[obstacle]] needs polygon = [[x, y], ...]")
        obstacles = [o["polygon"] for o in obs]
        from world.classes import parse_classes
        if "classes" in raw:
            raise SystemExit(f"{p}: unknown scenario keys ['classes'] (agent classes are "
                             f"[[class]] tables)")
        classes = parse_classes(raw.pop("class", None), str(p))
        known_fields = {f.name for f in dataclasses.fields(cls)} - {"classes"}
        unknown = set(raw) - known_fields
        if unknown:
            raise SystemExit(f"{p}: unknown scenario keys {sorted(unknown)}")
        _check_types(raw, p)
        for key in ("arena", "spawn", "goal"):
            if raw.get(key) is not None:
                raw[key] = tuple(float(v) for v in raw[key])
        sc = cls(obstacles=obstacles, classes=classes, **raw)
        for poly in sc.obstacles:
            if (not isinstance(poly, list) or len(poly) < 3
                    or not all(_numbers(pt, 2) for pt in poly)):
                raise SystemExit(f"{p}: obstacle polygon needs >= 3 points [x, y] in m")
        sc.check_params(f"{p}: [params] ")
        return sc

    def check_params(self, where: str = "") -> None:
        """Every ``[params]`` key must be one this scenario's mode, layout and world plugins
        read (world/params.py, mesh/params.py), of the right type: else SystemExit naming
        the key and the known ones."""
        from mesh.params import ParamError, check
        from world.params import groups_for
        try:
            check(self.params, groups_for(self.mode, self.layout), where)
        except ParamError as e:
            raise SystemExit(str(e)) from None


def known_scenarios() -> list[str]:
    return sorted(x.stem for x in SCENARIO_DIR.glob("*.toml"))


def _numbers(v, n: int) -> bool:
    return (isinstance(v, list) and len(v) == n
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v))


_SHAPES = {"arena": (2, "[width, height] in m"), "spawn": (4, "[x0, y0, x1, y1] in m"),
           "goal": (2, "[x, y] in m")}
_SCALARS = {"name": str, "description": str, "mode": str, "layout": str, "speed": float,
            "radio_range": float, "eta": float, "duration": float, "grant_map": bool,
            "reference_agents": int, "params": dict}


def _check_types(raw: dict, where) -> None:
    """Each scenario key of the type its field holds (SystemExit naming key and type):
    the dataclass itself would take a string arena and fail deep in the run."""
    from mesh.params import MODES
    for key, (n, what) in _SHAPES.items():
        if key in raw and not _numbers(raw[key], n):
            raise SystemExit(f"{where}: {key} must be {what}, got {raw[key]!r}")
    for key, typ in _SCALARS.items():
        if key not in raw:
            continue
        v = raw[key]
        ok = (isinstance(v, typ) if typ in (str, bool, dict)
              else isinstance(v, (int, float) if typ is float else int)
              and not isinstance(v, bool))
        if not ok:
            raise SystemExit(f"{where}: {key} must be {typ.__name__}, got {v!r}")
        if typ is float and v < 0:
            raise SystemExit(f"{where}: {key} must be >= 0, got {v!r}")
    if raw.get("arena") is not None and min(raw["arena"]) <= 0:
        raise SystemExit(f"{where}: arena must be positive, got {raw['arena']!r}")
    if "mode" in raw and raw["mode"] not in MODES:
        raise SystemExit(f"{where}: unknown mode {raw['mode']!r}; known: {', '.join(MODES)}")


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
    ranges: list = field(default_factory=list)   # m per sender id (a team of classes: links
    # can be asymmetric); empty: ``range`` for every sender

    def loss_at(self, d: float) -> float:
        return min(1.0, self.base_loss + self.edge_loss * (d / self.range) ** 2)


@dataclass
class RunConfig:
    agents: int = 12
    duration: float | None = None     # s; None = until Ctrl-C or the scenario's end
    seed: int = 0
    run: str = "main"
    rate: float = 20.0                # Hz, agent control tick and sensor rate
    # when in the control period each agent's reading is taken (world/core.py sensor_phases):
    # "sync" every agent at the tick (the core's and the lockstep runner's), "spread" dealt
    # round the physics steps (python -m world's default)
    sensor_phases: str = "sync"
    spawn: bool = True                # start agent processes ourselves
    start_timeout: float = 60.0       # s, wait this long for every agent's liveliness
    summary: str | None = None
    progress: bool = True
    python: str = ""                  # interpreter for agent processes ("" = this one)
    agent_args: list[str] = field(default_factory=list)
    agent_nice: int = 0               # CPU niceness added to spawned agents (0 = same as world)
    agent_cpu_quota: float = 0.0      # cores each spawned agent may use (cgroup quota; 0 = no limit)
    log_dir: str = "runs/logs"        # the run's process logs go to <log_dir>/<run>-<unix s>/
