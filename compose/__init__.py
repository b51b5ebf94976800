"""``python -m compose``: one swarm across several hosts, from one swarm file."""
