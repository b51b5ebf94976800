"""Secure-by-default bus for a world run: per-run credentials and the router's ACL.

Why: the world is the swarm's router, so it is where membership is enforced. Unless told
``--insecure``, each run generates credentials (mesh/security.py) in a private directory,
configures its router to require them with a default-deny ACL, and hands every agent it spawns
its own ``--credentials`` file. Other processes of the run (recorder, faults, compose hosts,
test observers) use the role files in the same directory: ``<dir>/<role>.cred``.
"""

from __future__ import annotations

import atexit
import logging
import os
import shutil
import sys
import tempfile
from pathlib import Path

from mesh.security import INSECURE_WARNING, agent_user, generate, router_overrides

log = logging.getLogger("world.access")


def insecure_requested(flag: bool) -> bool:
    """``--insecure`` or ``SWARM_INSECURE=1`` in the environment."""
    return flag or os.environ.get("SWARM_INSECURE", "") not in ("", "0")


def secure(world, insecure: bool = False, directory: str | None = None):
    """Make ``world`` (not yet running) require credentials; returns the CredentialSet, or
    None (after a loud warning) for an open bus."""
    if insecure_requested(insecure):
        sys.stderr.write(INSECURE_WARNING)
        sys.stderr.flush()
        log.warning("insecure bus: no authentication, no access control")
        world.creds = None
        return None
    if directory:
        d = Path(directory)
    else:
        d = Path(tempfile.mkdtemp(prefix=f"swarm-creds-{world.keys.run}-"))
        atexit.register(shutil.rmtree, d, True)
    creds = generate(d, world.n)
    world.transport.extra.update(router_overrides(creds, world.keys, world.n))
    world.creds = creds
    world.agent_argv_extra.append(
        lambda i: ["--credentials", str(creds.file_for(agent_user(i)))])
    log.info("secure bus: credentials in %s", d)
    return creds
