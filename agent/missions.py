"""Coordination behaviours (filled in below)."""
COORDINATION_MODES: dict = {}
