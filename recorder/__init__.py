"""The recorder: every message of a run into one MCAP file, and the tools that read it back.

``python -m recorder record`` is its own process with its own Zenoh session; ``info``, ``play``,
``replay-agent``, ``metrics``, ``render`` and ``recover`` work on the file alone (``play`` and
``replay-agent`` put it back on a bus). It imports ``mesh`` and nothing of world or agent.
"""

VERSION = "1"
