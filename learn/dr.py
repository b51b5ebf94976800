"""Domain randomization: each randomized quantity a range, one draw per env per episode.

``TRAIN`` is what training samples from. ``HELD_OUT`` are pseudo-realities never sampled in
training (Ligot & Birattari 2020: evaluate over several pseudo-realities around the design
model): fixed corner and off-range combinations. ``SLICES`` groups the quantities for the
ablation (which slice of randomization mattered most): training with one slice held at its
nominal value.

Units: ``mass`` / ``drag`` / ``tau`` are factors of the world's value (``PhysicsConfig``);
``act_lag`` ms of actuation delay (rounded to control ticks); ``gps_sigma`` m,
``vel_sigma`` m/s; ``radio_range`` factor of the scenario's range; ``base_loss`` /
``edge_loss`` probabilities; ``delay_ms`` / ``jitter_ms`` ms; ``kick`` N (std of a random
force per control tick); ``die_p`` probability that an agent dies during an episode.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from learn.twin import PARAMS, P, TwinSpec, nominal_params

FACTORS = ("mass", "drag", "tau", "radio_range")      # relative to the nominal value


@dataclass
class Ranges:
    """(low, high) per randomized quantity; a quantity not listed stays nominal."""
    ranges: dict = field(default_factory=dict)

    def sample(self, rng: np.random.Generator, n: int, spec: TwinSpec) -> np.ndarray:
        out = np.tile(nominal_params(spec), (n, 1))
        for k, (lo, hi) in self.ranges.items():
            v = rng.uniform(lo, hi, n)
            out[:, P[k]] = out[:, P[k]] * v if k in FACTORS else v
        return out

    def without(self, *names: str) -> "Ranges":
        return Ranges({k: v for k, v in self.ranges.items() if k not in names})


TRAIN = Ranges({
    "mass": (0.7, 1.4), "drag": (0.5, 2.0), "tau": (0.8, 1.5), "act_lag": (0.0, 110.0),
    "gps_sigma": (0.02, 0.10), "vel_sigma": (0.01, 0.06),
    "radio_range": (0.75, 1.15), "base_loss": (0.0, 0.15), "edge_loss": (0.05, 0.3),
    "delay_ms": (0.0, 80.0), "jitter_ms": (0.0, 60.0),
    "kick": (0.0, 0.4), "die_p": (0.0, 0.1),
})

SLICES = {
    "dynamics": ("mass", "drag", "tau"),
    "actuation": ("act_lag", "kick"),
    "sensing": ("gps_sigma", "vel_sigma"),
    "radio": ("radio_range", "base_loss", "edge_loss", "delay_ms", "jitter_ms"),
    "failures": ("die_p",),
}


def setting(spec: TwinSpec, **kw) -> np.ndarray:
    """One parameter row: nominal, with ``kw`` (same units as ``Ranges``) applied."""
    row = nominal_params(spec)
    for k, v in kw.items():
        if k not in P:
            raise KeyError(f"unknown DR quantity {k!r}; known: {PARAMS}")
        row[P[k]] = row[P[k]] * v if k in FACTORS else v
    return row


# pseudo-realities never sampled in training: corners beyond the training box
HELD_OUT = {
    "nominal": {},
    "heavy_laggy": {"mass": 1.6, "drag": 0.4, "tau": 1.6, "act_lag": 120.0},
    "noisy": {"gps_sigma": 0.12, "vel_sigma": 0.08, "kick": 0.5},
    "bad_radio": {"radio_range": 0.7, "base_loss": 0.2, "edge_loss": 0.35, "delay_ms": 100.0,
                  "jitter_ms": 80.0},
    "everything": {"mass": 1.5, "drag": 2.2, "tau": 1.5, "act_lag": 100.0, "gps_sigma": 0.1,
                   "vel_sigma": 0.06, "radio_range": 0.75, "base_loss": 0.12,
                   "edge_loss": 0.3, "delay_ms": 80.0, "jitter_ms": 60.0, "kick": 0.4},
}
