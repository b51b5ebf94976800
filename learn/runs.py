"""One controller flying one seed of a scenario: the unit that calibration, the scripted
swarm's sweep and the evaluation are made of, run in-process or in the real mesh and cached
by everything it depends on.

Why cached: a mesh run is real time (two and a half minutes for the dispatch mission), so a
report of dozens of them must be able to stop and resume, and a figure already measured is
never measured again by accident with other code. The key is a digest of the scenario file's
bytes, the parameter overrides, the controller, the policy file's bytes, the seed, where it
runs and its flags; a cached result is reused only for the same key.

Controllers: ``scripted`` flies the scenario's own mode (for ``dispatch``: the mission, CBBA
with deadlines + persistent coverage + ORCA); ``teacher`` the dispatch behaviour with the
scripted rule on the learned actor's observation (``agent.macro.teacher``); ``policy`` a
learned dispatcher (``--policy FILE``).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

CONTROLLERS = ("scripted", "teacher", "policy")
WHERE = ("inproc", "mesh")


@dataclass(frozen=True)
class RunSpec:
    scenario: str
    seed: int
    controller: str = "scripted"
    policy: str = ""
    where: str = "inproc"
    overrides: tuple = ()              # ((param, value), ...) set in the scenario's [params]
    agents: int = 12
    cpu_quota: float = 0.0             # mesh: --agent-cpu-quota (0: none)
    flags: tuple = ()                  # more world flags

    def key(self) -> str:
        h = hashlib.blake2b(digest_size=10)
        h.update(json.dumps(asdict(self), sort_keys=True, default=str).encode())
        h.update(Path(self.scenario).read_bytes())
        if self.policy:
            h.update(Path(self.policy).read_bytes())
        return h.hexdigest()


def with_overrides(path: str, overrides) -> str:
    """A copy of the scenario TOML at ``path`` with ``[params]`` keys set (a temp file)."""
    text = Path(path).read_text()
    lines = text.splitlines()
    try:
        start = lines.index("[params]")
    except ValueError:
        lines.append("[params]")
        start = len(lines) - 1
    end = next((k for k in range(start + 1, len(lines)) if lines[k].startswith("[")),
               len(lines))
    for key, value in overrides:
        v = json.dumps(value) if not isinstance(value, bool) else ("true" if value else "false")
        pat = re.compile(rf"^{re.escape(key)}\s*=")
        for k in range(start + 1, end):
            if pat.match(lines[k]):
                lines[k] = f"{key} = {v}"
                break
        else:
            lines.insert(start + 1, f"{key} = {v}")
            end += 1
    fd, out = tempfile.mkstemp(suffix=".toml", prefix="scenario-")
    with os.fdopen(fd, "w") as f:
        f.write("\n".join(lines) + "\n")
    return out


def _flags(spec: RunSpec, scenario: str, summary: str) -> list[str]:
    argv = ["--agents", str(spec.agents), "--scenario", scenario, "--seed", str(spec.seed),
            "--summary", summary, *spec.flags]
    if spec.controller == "teacher":
        argv += ["--mode", "dispatch"]
    elif spec.controller == "policy":
        argv += ["--policy", spec.policy]
    return argv


def extract(summary: dict) -> dict:
    """What an evaluation keeps of a run's summary."""
    t = summary.get("tasks") or {}
    c = summary.get("collisions") or {}
    r = summary.get("radio") or {}
    out = {"J": t.get("completion"), "arrived": t.get("arrived"),
           "serviced_in_time": t.get("serviced_in_time"), "expired": t.get("expired"),
           "wait_p50_s": t.get("wait_p50_s"), "wait_p90_s": t.get("wait_p90_s"),
           "all_serviced_s": (summary.get("allocation") or {}).get("all_serviced_s"),
           "collisions_aa": c.get("judge_agent_agent"),
           "collisions_ao": c.get("judge_agent_obstacle"),
           "rtf": summary.get("real_time_factor"), "duration_s": summary.get("duration_s"),
           "radio_p99_ms": (r.get("latency_ms") or {}).get("p99")}
    return out


def decision_times(recording: str) -> dict | None:
    """The dispatcher's decision wall time per agent (its Status reports: observation +
    numpy actor or the teacher rule), p50 and p99 over the 1 s reports of a recording."""
    from mesh.codec import CodecError, decode
    from mesh.messages import Status
    from recorder.play import messages
    p50, p99 = [], []
    try:
        for _, key, data in messages(recording):
            if "status" not in key or not isinstance(data, bytes):
                continue
            try:
                s = decode(data, expect=Status)
            except CodecError:
                continue
            rep = s.ext.get("dispatch") if isinstance(s.ext, dict) else None
            if isinstance(rep, dict) and rep.get("n_ms"):
                p50.append(rep["ms_p50"])
                p99.append(rep["ms_p99"])
    except (OSError, ValueError) as e:
        return {"error": repr(e)}
    if not p50:
        return None
    p50.sort()
    p99.sort()
    return {"p50_ms": p50[len(p50) // 2], "p99_ms_median": p99[len(p99) // 2],
            "p99_ms_worst": p99[-1], "reports": len(p50)}


def run_one(spec: RunSpec, run_dir: str) -> dict:
    """Fly it; the extracted figures plus the run's wall time (``error`` if it failed: a
    failed run is a result, counted as a failure, never dropped)."""
    if spec.controller not in CONTROLLERS or spec.where not in WHERE:
        raise ValueError(f"controller {spec.controller!r} / where {spec.where!r}")
    Path(run_dir).mkdir(parents=True, exist_ok=True)
    scenario = with_overrides(spec.scenario, spec.overrides) if spec.overrides else spec.scenario
    summary_path = str(Path(run_dir) / f"{spec.key()}.summary.json")
    t0 = time.time()
    try:
        if spec.where == "inproc":
            from inproc.cli import run
            summary = run(_flags(spec, scenario, summary_path))
            with open(summary_path, "w") as f:
                json.dump(summary, f)
        else:
            argv = [sys.executable, "-m", "world", *_flags(spec, scenario, summary_path),
                    "--no-progress", "--record", str(Path(run_dir) / f"{spec.key()}.mcap"),
                    "--log-dir", str(Path(run_dir) / "logs")]
            if spec.cpu_quota:
                argv += ["--agent-cpu-quota", str(spec.cpu_quota)]
            r = subprocess.run(argv, capture_output=True, text=True, stdin=subprocess.DEVNULL,
                               timeout=1800)
            if r.returncode != 0:
                return {"error": f"exit {r.returncode}: {r.stderr.strip()[-400:]}",
                        "wall_s": round(time.time() - t0, 1)}
            with open(summary_path) as f:
                summary = json.load(f)
    except Exception as e:  # a crash of the run is a failed run, reported as such
        return {"error": f"{type(e).__name__}: {e}", "wall_s": round(time.time() - t0, 1)}
    finally:
        if scenario != spec.scenario:
            os.unlink(scenario)
    out = extract(summary) | {"wall_s": round(time.time() - t0, 1)}
    if spec.where == "mesh":
        rec = str(Path(run_dir) / f"{spec.key()}.mcap")
        out["recording"] = rec
        if spec.controller != "scripted":
            out["decision"] = decision_times(rec)
    return out


class Cache:
    """Finished runs by key, one JSON line each (append-only: a report resumes)."""

    def __init__(self, path: str):
        self.path = Path(path)
        self.done: dict[str, dict] = {}
        if self.path.exists():
            for line in self.path.read_text().splitlines():
                try:
                    d = json.loads(line)
                    self.done[d["key"]] = d["result"]
                except (ValueError, KeyError):
                    continue

    def get(self, spec: RunSpec) -> dict | None:
        return self.done.get(spec.key())

    def put(self, spec: RunSpec, result: dict) -> None:
        self.done[spec.key()] = result
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, "a") as f:
            f.write(json.dumps({"key": spec.key(), "spec": asdict(spec), "result": result})
                    + "\n")


def _work(args):
    spec, run_dir = args
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    return spec, run_one(spec, run_dir)


@dataclass
class Runner:
    """Runs what the cache lacks: in-process runs ``workers`` at a time (CPU-bound, one core
    each), mesh runs one at a time (each needs the whole machine to keep real time)."""
    cache: Cache
    run_dir: str
    workers: int = 2
    progress: bool = True
    log: list = field(default_factory=list)

    def run(self, specs: list[RunSpec]) -> list[dict]:
        todo = [s for s in dict.fromkeys(specs) if self.cache.get(s) is None]
        if todo and self.progress:
            n_in = sum(1 for s in todo if s.where == "inproc")
            print(f"{len(todo)} runs to do ({n_in} in-process, {len(todo) - n_in} mesh); "
                  f"{len(set(specs)) - len(todo)} cached", flush=True)
        inproc = [s for s in todo if s.where == "inproc"]
        mesh = [s for s in todo if s.where == "mesh"]
        done = 0
        if inproc:
            import multiprocessing as mp
            with mp.get_context("spawn").Pool(max(1, self.workers)) as pool:
                for spec, res in pool.imap_unordered(_work, [(s, self.run_dir) for s in inproc]):
                    self.cache.put(spec, res)
                    done += 1
                    self._note(done, len(todo), spec, res)
        for spec in mesh:                                   # real time: one at a time
            res = run_one(spec, self.run_dir)
            self.cache.put(spec, res)
            done += 1
            self._note(done, len(todo), spec, res)
        return [self.cache.get(s) for s in specs]

    def _note(self, k: int, n: int, spec: RunSpec, res: dict) -> None:
        if self.progress:
            what = res.get("error") or f"J {res.get('J')}"
            print(f"[{k}/{n}] {spec.where} {spec.controller} seed {spec.seed} "
                  f"{dict(spec.overrides) or ''}: {what} ({res.get('wall_s')} s)", flush=True)
