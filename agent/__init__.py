"""One swarm agent: its own process, its own Zenoh session, every decision local.

Mechanisms are pure functions of the agent's local view (``consensus``, ``planner``,
``steering``, ...); ``node`` is the imperative shell that owns the session and the loop.
"""
