"""The whole swarm in one process, in lockstep, on a simulated clock (inproc/swarm.py)."""
