"""Installs the world-side parts of the coordination stages (filled in below)."""


def install(world) -> None:
    return None
