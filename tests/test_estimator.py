"""The agent's own-state filter (agent/estimator.py): pure, seeded, no Zenoh."""

import math

import numpy as np

from agent.estimator import PoseFilter


def motor(v, u, dt, tau=0.25, accel=3.0):
    """The world's motor model (world/physics.py), integrated simply."""
    a = (np.asarray(u) - v) / tau
    n = np.linalg.norm(a)
    if n > accel:
        a = a * accel / n
    return v + a * dt


def fly(filtered: bool, seed: int = 0, steps: int = 600, dt: float = 0.05):
    """RMS position error of the filter (or of the raw fixes) on a turning, braking path."""
    rng = np.random.default_rng(seed)
    p, v = np.zeros(2), np.zeros(2)
    f = PoseFilter()
    errs = []
    cmd = (0.0, 0.0)
    for k in range(steps):
        t = k * dt
        for _ in range(5):                       # 100 Hz physics under a 20 Hz agent
            v = motor(v, cmd, dt / 5)
            p = p + v * dt / 5
        fix = (p[0] + rng.normal(0, 0.05), p[1] + rng.normal(0, 0.05),
               v[0] + rng.normal(0, 0.03), v[1] + rng.normal(0, 0.03))
        est = f.update(t, fix, cmd) if filtered else fix
        errs.append(math.hypot(est[0] - p[0], est[1] - p[1]))
        # the agent's next command: circles, with a stop every 5 s
        cmd = (0.0, 0.0) if int(t) % 5 == 4 else (0.8 * math.cos(t / 2), 0.8 * math.sin(t / 2))
    return float(np.sqrt(np.mean(np.square(errs[20:]))))


def test_filter_cuts_position_noise_at_least_in_half():
    for seed in (0, 1, 2):
        raw, filt = fly(False, seed), fly(True, seed)
        assert raw > 0.06                       # 2-D, sigma 0.05 per axis
        assert filt < 0.5 * raw, (raw, filt)


def test_repeated_fix_is_predicted_over_not_counted_twice():
    a, b = PoseFilter(), PoseFilter()
    for f in (a, b):
        f.update(0.0, (0.0, 0.0, 0.5, 0.0), (0.5, 0.0))
        f.update(0.05, (0.03, 0.0, 0.5, 0.0), (0.5, 0.0))
    # a hears nothing new at 0.10 (the same fix again); b gets no update at all until 0.15
    a.update(0.10, (0.03, 0.0, 0.5, 0.0), (0.5, 0.0))
    sa = a.update(0.15, (0.08, 0.01, 0.5, 0.0), (0.5, 0.0))
    sb = b.update(0.15, (0.08, 0.01, 0.5, 0.0), (0.5, 0.0))
    assert np.allclose(sa, sb, atol=1e-9)


def test_jump_resets_and_first_fix_is_taken_as_is():
    f = PoseFilter()
    assert f.update(0.0, (1.0, 2.0, 0.0, 0.0), (0.0, 0.0)) == (1.0, 2.0, 0.0, 0.0)
    # a 5 m jump (a restarted world, a respawn) is not blended: the filter starts again there
    assert f.update(0.05, (6.0, 2.0, 0.0, 0.0), (0.0, 0.0)) == (6.0, 2.0, 0.0, 0.0)


def test_tracks_a_command_it_predicts():
    """Accelerating from rest with known commands, the estimate leads the lagging fixes
    little: after 2 s at 1 m/s the velocity estimate is within 5 cm/s of the truth."""
    rng = np.random.default_rng(3)
    f = PoseFilter()
    p, v = np.zeros(2), np.zeros(2)
    for k in range(40):
        for _ in range(5):
            v = motor(v, (1.0, 0.0), 0.01)
            p = p + v * 0.01
        est = f.update(k * 0.05, (p[0] + rng.normal(0, 0.05), p[1] + rng.normal(0, 0.05),
                                  v[0] + rng.normal(0, 0.03), v[1] + rng.normal(0, 0.03)),
                       (1.0, 0.0))
    assert abs(est[2] - v[0]) < 0.05 and abs(est[3] - v[1]) < 0.05
    assert math.hypot(est[0] - p[0], est[1] - p[1]) < 0.08
