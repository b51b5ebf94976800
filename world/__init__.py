"""The world process: pymunk physics, sensors, the radio channel, supervision, truth metrics.
It is also the swarm's embedded Zenoh router."""
