"""Learned control: a dispatcher (each agent's choice of target) trained by CTDE MAPPO in a
fast vectorized twin of the world, exported to plain arrays and flown by the agent processes
(mode ``dispatch``: ``agent/dispatch.py``).

The only package of the project that imports torch (``learn.mappo``, ``learn.ppo_math``);
``learn.twin`` is numpy + numba.
"""
