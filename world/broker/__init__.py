"""The radio broker, in its two roles: the pure routing core (``core.py``: bytes in, batches
out, clocks passed in; tests and in-process runs drive it without a network) and the Zenoh
process around it (``process.py``, ``python -m world.broker``). The world's side of it, the
plugin that starts and watches the process, is ``world/radiolink.py``.
"""
