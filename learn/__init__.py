"""Learned control: a CTDE MAPPO policy trained in a fast vectorized twin of the
world, exported to plain arrays and flown by the agent processes (``agent/policy.py``).

The only package of the project that imports torch (``learn.mappo``, ``learn.export``);
``learn.twin`` is numpy + numba.
"""
