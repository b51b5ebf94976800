"""Per-agent CPU quotas (``python -m world --agent-cpu-quota Q``): each agent process runs in
a cgroup of its own with a kernel-enforced CFS quota, from its first instruction; the groups
go when the run ends. Without the controller (not root) the world refuses in one line."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from mesh import cpuquota
from tests.conftest import assert_no_orphans, load_summary, requires


def test_bad_quota_values_and_a_missing_controller_are_named(tmp_path):
    assert "> 0" in cpuquota.check_cores(0.0)
    assert "minimum" in cpuquota.check_cores(0.001)
    assert "cores" in cpuquota.check_cores(1e6)
    assert cpuquota.check_cores(0.1) is None
    assert "no cgroup v1 cpu controller" in cpuquota.unavailable(tmp_path)
    (tmp_path / "cpu.cfs_quota_us").write_text("-1")
    tmp_path.chmod(0o500)
    try:
        if os.geteuid() != 0:                 # root may write anyway
            assert "not writable" in cpuquota.unavailable(tmp_path)
    finally:
        tmp_path.chmod(0o700)


def test_groups_are_made_limited_and_removed(tmp_path):
    root = tmp_path / "cpu"
    root.mkdir()
    q = cpuquota.CpuQuota("r1", 0.25, root=root)
    g = q.group(3)
    assert (g / "cpu.cfs_quota_us").read_text() == "25000"
    assert (g / "cpu.cfs_period_us").read_text() == "100000"
    for f in g.iterdir():               # a fake tree holds files; the kernel's holds none
        f.unlink()
    q.remove()
    assert not (root / "swarm-r1").exists()


@pytest.mark.slow
@pytest.mark.root
@requires(cpuquota.unavailable() is None, f"needs the cgroup v1 cpu controller, writable "
          f"(root): {cpuquota.unavailable()}")
@pytest.mark.timeout(120)
def test_every_agent_runs_inside_its_own_limited_group(procs):
    p, summary, _, run = procs.world("--agents", "3", "--scenario", "flock", "--duration", "6",
                                     "--agent-cpu-quota", "0.2", "--no-record", "--insecure")
    base = cpuquota.ROOT / f"swarm-{run}"
    seen: dict[int, set[int]] = {}
    deadline = time.monotonic() + 60
    while p.poll() is None and time.monotonic() < deadline:
        for i in range(3):
            procs_file = base / f"agent-{i}" / "cgroup.procs"
            try:
                seen.setdefault(i, set()).update(int(x) for x in procs_file.read_text().split())
                assert (base / f"agent-{i}" / "cpu.cfs_quota_us").read_text().strip() == "20000"
            except FileNotFoundError:
                pass
        time.sleep(0.2)
    assert procs.wait(p, 60) == 0, procs.log(p)[-2000:]
    s = load_summary(summary)
    assert s["agents_alive_end"] == 3
    pids = s["agent_pids"]
    assert sorted(seen) == [0, 1, 2]
    assert set(pids) <= set().union(*seen.values())   # every agent process was inside
    assert not base.exists()                          # removed at the end
    assert_no_orphans(pids)
