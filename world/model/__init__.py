"""The world's models, written once: the radio channel (``radio``), range scans (``scan``),
task placement and arrivals (``placement``), and the contact constants (``contact``).

The world core, the radio broker and the learned-control twin call these same functions, so
a twin env and a world run with the same seed and the same states see the same deliveries,
scans and tasks (tests/test_model_parity.py checks it event by event). Pure: numpy only (no
Zenoh, no pymunk, no numba). The per-element math is ``@elementwise`` (mesh/geometry.py) and
the loop kernels ``@batched``: numpy runs them here; the twin compiles the same source with
numba (learn/jit.py). What the recorder and the agents also need (the service judge,
geometry, graph search) lives in ``mesh``.
"""
