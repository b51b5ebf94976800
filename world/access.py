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

from mesh.keys import Keys
from mesh.security import INSECURE_WARNING, agent_user, generate, router_overrides
from world.plugin import Plugin, Setup

log = logging.getLogger("world.access")


def insecure_requested(flag: bool) -> bool:
    """``--insecure`` or ``SWARM_INSECURE=1`` in the environment."""
    return flag or os.environ.get("SWARM_INSECURE", "") not in ("", "0")


class Security(Plugin):
    """Make the run's router require credentials (``--insecure``: an open bus, after a loud
    warning)."""

    name = "security"

    def __init__(self, keys: Keys, n_agents: int, insecure: bool = False,
                 directory: str | None = None):
        self.keys, self.n = keys, n_agents
        self.insecure = insecure_requested(insecure)
        self.directory = directory
        self.creds = None

    def configure(self, setup: Setup) -> None:
        if self.insecure:
            sys.stderr.write(INSECURE_WARNING)
            sys.stderr.flush()
            log.warning("insecure bus: no authentication, no access control")
            return
        if self.directory:
            d = Path(self.directory)
        else:
            d = Path(tempfile.mkdtemp(prefix=f"swarm-creds-{self.keys.run}-"))
            atexit.register(shutil.rmtree, d, True)
        creds = self.creds = generate(d, self.n)
        setup.transport_extra.update(router_overrides(creds, self.keys, self.n))
        setup.credentials_dir = d
        setup.agent_flags.append(lambda i: ["--credentials", str(creds.file_for(agent_user(i)))])
        log.info("secure bus: credentials in %s", d)
