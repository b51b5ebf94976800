"""The shared wire of the swarm: Zenoh config, key expressions, message types and their codec.

Every process (world, agent, faults, recorder, compose) imports this package and nothing of
each other; if two processes need to agree on something, it lives here.
"""

PROTOCOL_VERSION = 4
