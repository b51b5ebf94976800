"""A kernel-enforced CPU budget per agent process: the small onboard computer of a real drone.

Why: a policy that decides in 2 ms on a workstation core may not keep up on a flight
controller's share of one. Each agent process runs in a cgroup of its own whose CFS quota
gives it at most ``cores`` of CPU time per period (cgroup v1's ``cpu`` controller: ``cpu.
cfs_quota_us`` / ``cpu.cfs_period_us``), so the kernel, not the agent, enforces the budget,
Zenoh's threads included. Every process starts inside its group (the child joins before it
execs), and the groups are removed when the run ends. Needs write access to the controller
(root here); ``unavailable`` says why not in one line.
"""

from __future__ import annotations

import os
from pathlib import Path

ROOT = Path("/sys/fs/cgroup/cpu")
PERIOD_US = 100_000
MIN_QUOTA_US = 1_000           # the kernel's lower bound on cfs_quota_us


def unavailable(root: Path = ROOT) -> str | None:
    """Why per-agent CPU quotas cannot be set here (None: they can)."""
    if not (root / "cpu.cfs_quota_us").exists():
        return f"no cgroup v1 cpu controller at {root} (cpu.cfs_quota_us)"
    if not os.access(root, os.W_OK):
        return f"{root} is not writable (per-agent CPU quotas need root)"
    return None


def check_cores(cores: float) -> str | None:
    """Why ``cores`` is not a usable quota (None: it is)."""
    if not cores > 0:
        return f"must be > 0 cores, got {cores}"
    if cores * PERIOD_US < MIN_QUOTA_US:
        return (f"{cores} cores is below the kernel's minimum "
                f"({MIN_QUOTA_US / PERIOD_US} cores)")
    if cores > (os.cpu_count() or 1):
        return f"{cores} cores is more than this machine's {os.cpu_count()} cores"
    return None


class CpuQuota:
    """One cgroup per agent under ``<root>/swarm-<run>/agent-<i>``, each limited to
    ``cores`` of CPU time."""

    def __init__(self, run: str, cores: float, root: Path = ROOT):
        self.cores = float(cores)
        self.base = Path(root) / f"swarm-{run}"
        self.quota_us = int(round(self.cores * PERIOD_US))

    def group(self, i: int) -> Path:
        """Agent i's group, made and limited on first use."""
        g = self.base / f"agent-{i}"
        if not g.exists():
            g.mkdir(parents=True, exist_ok=True)
            (g / "cpu.cfs_period_us").write_text(str(PERIOD_US))
            (g / "cpu.cfs_quota_us").write_text(str(self.quota_us))
        return g

    def joiner(self, i: int):
        """A preexec_fn for agent i's process: it moves itself into the group before exec,
        so nothing of it ever runs unlimited. Built in the parent (no allocation in the
        child beyond the write)."""
        procs = str(self.group(i) / "cgroup.procs")

        def join() -> None:
            with open(procs, "w") as f:
                f.write(str(os.getpid()))
        return join

    def members(self, i: int) -> list[int]:
        """The pids in agent i's group (empty once it exited)."""
        try:
            text = (self.base / f"agent-{i}" / "cgroup.procs").read_text()
        except OSError:
            return []
        return [int(x) for x in text.split()]

    def remove(self) -> None:
        """Remove the run's groups (their processes must have exited)."""
        if not self.base.exists():
            return
        for g in sorted(self.base.iterdir()):
            if g.is_dir():
                try:
                    g.rmdir()
                except OSError:
                    pass
        try:
            self.base.rmdir()
        except OSError:
            pass
