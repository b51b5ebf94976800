"""An independent collision judge: continuous collision checks with python-fcl.

Why: pymunk's contact callbacks count what the solver happened to resolve, at the samples it
took. The judge asks a different library a different question: did two discs' swept volumes
between consecutive physics poses ever touch? So a fast pair that passes *through* each other
between two samples (tunnelling) still counts, and the count does not depend on pymunk.

Per physics step: candidate pairs come from a KD-tree over the step's start positions
(radius = both discs plus both displacements plus the near-miss band, never all pairs); the
closest approach of every candidate is computed at once in numpy, and the pairs that come
within the near-miss band (or are in contact) are checked with ``fcl.continuousCollide``
(translation motion, conservative advancement, spheres in the z=0 plane are the discs).
Bodies vs obstacles (convex polygons and the four walls as fcl convex prisms): a box test,
then the swept distance of each nearby body in numpy, then fcl for those within the band. A
collision is an *event per pair*: counted when a pair that was apart comes into contact, not
again while it stays in contact (it must separate by ``release`` first). The minimum
separation (gap between disc edges, closest approach along the linear motion) over the run
gives near misses. ``step_per_pair`` visits every candidate in Python instead: the same
results, the reference of the tests and bench/world_tick.py.

The pure part, ``Judge.step(ids, p0, p1)``, takes positions and needs no world, so its tests
feed it known trajectories; ``Watch`` is the plugin that judges a running world with it.
"""

from __future__ import annotations

import itertools
import logging
import math

import fcl
import numpy as np
from scipy.spatial import cKDTree

from mesh.geometry import ccw, convex_dist, convex_segment_dist, scalar
from mesh.metrics import Arrivals
from mesh.progress import StuckWatch
from mesh.params import parse
from world.model.contact import RELEASE, WALL_RADIUS
from world.params import TASK_MODES, JudgeParams
from world.plugin import EndView, Plugin, StepView, TickView

log = logging.getLogger("world.judge")

_CCD = fcl.ContinuousCollisionRequest(
    num_max_iterations=10, ccd_motion_type=fcl.CCDMotionType.CCDM_TRANS,
    ccd_solver_type=fcl.CCDSolverType.CCDC_CONSERVATIVE_ADVANCEMENT)
NEAR_MISS = 0.25        # m: gaps below this (but > 0) are counted as near misses
_EPS = 1e-9             # m: the array distances differ from the exact ones by ~1e-15
_KEY = 1 << 20          # pair code i * _KEY + j (agent ids are < 4096)
_FEW = 24               # fewer candidate pairs than this: visiting each costs less than arrays


def _prism(poly, half_h: float = 1.0) -> fcl.CollisionObject:
    """A convex polygon (CCW or CW) extruded to a prism around z=0."""
    P = ccw(poly)
    n = len(P)
    verts = np.vstack([np.c_[P, -half_h * np.ones(n)], np.c_[P, half_h * np.ones(n)]])
    faces = [n, *range(n - 1, -1, -1), n, *range(n, 2 * n)]
    for i in range(n):
        j = (i + 1) % n
        faces += [4, i, j, n + j, n + i]
    return fcl.CollisionObject(fcl.Convex(verts, 2 + n, np.array(faces, dtype=np.int64)),
                               fcl.Transform())


_convex_dist = scalar(convex_dist)                  # (x, y, poly): one point, Python floats
_convex_segment_dist = scalar(convex_segment_dist)  # (ax, ay, bx, by, poly)


def poly_dist(poly: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Distance from many points to a convex polygon (0 inside): ``_convex_dist`` on arrays
    (equal to within rounding)."""
    return convex_dist(pts[:, 0], pts[:, 1], poly)


def seg_poly_dist(poly: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """Distance from many segments q0 -> q1 to a convex polygon: 0 where the segment starts
    inside or crosses an edge, else the least endpoint-edge or vertex-segment distance."""
    return convex_segment_dist(q0[:, 0], q0[:, 1], q1[:, 0], q1[:, 1], poly)


def closest_approach(p0a, p1a, p0b, p1b) -> float:
    """Minimum centre distance of two points moving linearly over [0, 1]."""
    rx, ry = p0b[0] - p0a[0], p0b[1] - p0a[1]
    vx = (p1b[0] - p0b[0]) - (p1a[0] - p0a[0])
    vy = (p1b[1] - p0b[1]) - (p1a[1] - p0a[1])
    vv = vx * vx + vy * vy
    t = 0.0 if vv < 1e-18 else max(0.0, min(1.0, -(rx * vx + ry * vy) / vv))
    return math.hypot(rx + t * vx, ry + t * vy)


class Judge:
    """Continuous collision judge over discs and static convex obstacles. Every disc has
    ``radius`` unless ``radii`` (agent id -> radius) or ``set_radius`` gives it its own."""

    def __init__(self, radius: float, obstacles=(), arena: tuple[float, float] | None = None,
                 wall: float = WALL_RADIUS, release: float = RELEASE,
                 radii: dict[int, float] | None = None):
        self.r = float(radius)
        self.radii: dict[int, float] = {}   # agents whose disc is not ``radius``
        self._rad_ids: list | None = None   # the ids of the last step and their radii
        self._rad_arr = np.zeros(0)
        self._rad: np.ndarray | None = None  # radii of the step being judged (None: all r)
        for i, r in (radii or {}).items():
            self.set_radius(i, r)
        self.release = release
        self.sphere = fcl.Sphere(self.r)
        self.polys: list[list[tuple[float, float]]] = [[tuple(map(float, p)) for p in o]
                                                       for o in obstacles]
        if arena is not None:
            w, h = arena
            t = wall
            self.polys += [[(-t, -t), (w + t, -t), (w + t, t), (-t, t)],        # bottom
                           [(-t, h - t), (w + t, h - t), (w + t, h + t), (-t, h + t)],
                           [(-t, -t), (t, -t), (t, h + t), (-t, h + t)],        # left
                           [(w - t, -t), (w + t, -t), (w + t, h + t), (w - t, h + t)]]
        self.obj_obst = [_prism(p) for p in self.polys]
        self.polys_arr = [np.asarray(p, dtype=float) for p in self.polys]
        if self.polys:
            # axis-aligned boxes: a cheap lower bound of the distance to each polygon, so the
            # exact checks run only near an obstacle
            self.obst_lo = np.array([np.min(p, axis=0) for p in self.polys_arr])
            self.obst_hi = np.array([np.max(p, axis=0) for p in self.polys_arr])
        self._a = fcl.CollisionObject(self.sphere, fcl.Transform())
        self._b = fcl.CollisionObject(self.sphere, fcl.Transform())
        # two reusable fcl discs per distinct radius (a pair may be of one radius)
        self._discs: dict[float, tuple[fcl.CollisionObject, fcl.CollisionObject]] = {
            self.r: (self._a, self._b)}
        self.in_contact: set = set()        # pairs (i, j) i<j, or (i, "o", k)
        self.agent_agent = 0
        self.agent_obstacle = 0
        self.events: list[dict] = []        # first 1000 events: t, kind, who, where
        self.min_separation = math.inf      # m, gap between disc edges, agent-agent
        self.min_obstacle_separation = math.inf
        self.near_misses = 0                # pair-events with 0 < gap < NEAR_MISS
        self._near: set = set()
        self.agent_steps = 0
        self.steps = 0
        self.checks = 0                     # fcl continuous checks run (work done)
        self.disagreements = 0              # fcl said otherwise than closest approach

    # -- radii
    def set_radius(self, i: int, r: float) -> None:
        """Agent i's disc radius from now on (a heterogeneous team)."""
        r = float(r)
        if r == self.r:
            self.radii.pop(i, None)
        else:
            self.radii[i] = r
        self._rad_ids = None

    def radius_of(self, i: int) -> float:
        return self.radii.get(i, self.r)

    def _radii_of(self, ids) -> np.ndarray | None:
        """Radius of each body of a step (aligned with ``ids``); None when all are ``r`` (the
        single-radius path). Cached while the ids stay the same."""
        if not self.radii:
            return None
        ids = ids if isinstance(ids, list) else np.asarray(ids).tolist()
        if ids != self._rad_ids:
            self._rad_ids = list(ids)
            self._rad_arr = np.array([self.radii.get(i, self.r) for i in ids], dtype=float)
        return self._rad_arr

    def _ra(self, a: int) -> float:
        """Radius of body index a of the step being judged."""
        return self.r if self._rad is None else float(self._rad[a])

    def _disc(self, r: float, slot: int) -> fcl.CollisionObject:
        """A reusable fcl sphere of radius r (slot 0 or 1: the two bodies of a pair)."""
        objs = self._discs.get(r)
        if objs is None:
            sphere = fcl.Sphere(r)
            objs = self._discs[r] = (fcl.CollisionObject(sphere, fcl.Transform()),
                                     fcl.CollisionObject(sphere, fcl.Transform()))
        return objs[slot]

    def _nearest_gap(self, tree, p0, rad) -> float:
        """The least gap between disc edges at the instant ``p0`` (over all pairs). With one
        radius that is the nearest centres'; with several, the nearest centres give an upper
        bound u, and every pair with a gap below u is within u + 2 max radius."""
        nn, jj = tree.query(p0, k=2)
        if rad is None:
            return float(nn[:, 1].min()) - 2 * self.r
        u = float((nn[:, 1] - (rad + rad[jj[:, 1]])).min())
        pairs = tree.query_pairs(u + 2 * float(rad.max()) + 1e-9, output_type="ndarray")
        if len(pairs):
            a, b = pairs[:, 0], pairs[:, 1]
            r0 = p0[b] - p0[a]
            d0 = np.sqrt(r0[:, 0] * r0[:, 0] + r0[:, 1] * r0[:, 1])
            u = min(u, float((d0 - (rad[a] + rad[b])).min()))
        return u

    # -- fcl
    def _ccd_pair(self, a0, a1, b0, b1, ra: float, rb: float) -> float | None:
        oa, ob = self._disc(ra, 0), self._disc(rb, 1)
        oa.setTranslation(np.array([a0[0], a0[1], 0.0]))
        ob.setTranslation(np.array([b0[0], b0[1], 0.0]))
        res = fcl.ContinuousCollisionResult()
        self.checks += 1
        fcl.continuousCollide(oa, fcl.Transform(np.array([a1[0], a1[1], 0.0])), ob,
                              fcl.Transform(np.array([b1[0], b1[1], 0.0])), _CCD, res)
        return res.time_of_contact if res.is_collide else None

    def _ccd_obst(self, a0, a1, k, r: float) -> float | None:
        """Time of first contact in [0, 1] of the disc moving a0 -> a1 with obstacle k.

        fcl's conservative advancement never reports sphere-vs-convex contact (measured with
        python-fcl 0.7: 0 hits even for a disc that ends inside a wall), so this uses the
        exact swept volume instead: a translating sphere sweeps a capsule. Contact = the
        capsule of the whole step touches the prism; the first-contact time is found by
        bisection on the swept prefix (monotone: a longer prefix only adds volume). The disc
        has radius r."""
        ob = self.obj_obst[k]
        if not self._sweep_hits(a0, a1, 1.0, ob, r):
            return None
        if self._sweep_hits(a0, a1, 0.0, ob, r):
            return 0.0
        lo, hi = 0.0, 1.0
        for _ in range(12):
            mid = 0.5 * (lo + hi)
            if self._sweep_hits(a0, a1, mid, ob, r):
                hi = mid
            else:
                lo = mid
        return hi

    def _sweep_hits(self, a0, a1, f: float, ob, r: float) -> bool:
        """Does the disc of radius r swept from a0 over the fraction f of the step touch
        ``ob``?"""
        dx, dy = (a1[0] - a0[0]) * f, (a1[1] - a0[1]) * f
        L = math.hypot(dx, dy)
        self.checks += 1
        req, res = fcl.CollisionRequest(), fcl.CollisionResult()
        if L < 1e-9:
            disc = self._disc(r, 0)
            disc.setTranslation(np.array([a0[0], a0[1], 0.0]))
            return fcl.collide(disc, ob, req, res) > 0
        ux, uy = dx / L, dy / L
        rot = np.array([[0.0, uy, ux], [0.0, -ux, uy], [1.0, 0.0, 0.0]])  # z axis -> (ux, uy)
        cap = fcl.CollisionObject(fcl.Capsule(r, L),
                                  fcl.Transform(rot, np.array([a0[0] + dx / 2,
                                                               a0[1] + dy / 2, 0.0])))
        return fcl.collide(cap, ob, req, res) > 0

    def _event(self, t, kind, who, where):
        if len(self.events) < 1000:
            self.events.append({"t": round(t, 3), "kind": kind, "who": who,
                                "at": [round(float(where[0]), 3), round(float(where[1]), 3)]})

    # -- one step
    def step(self, ids: list[int], p0: np.ndarray, p1: np.ndarray, t: float = 0.0,
             dt: float = 0.0) -> None:
        """Judge the motion of bodies ``ids`` from positions ``p0`` to ``p1`` (n x 2) over one
        physics step that ends at time ``t``.

        Broad phase on arrays: the closest approach of every candidate pair (and the swept
        distance of every body to each obstacle near it) in numpy; only pairs whose swept gap
        is inside the near-miss band, or that are in contact or in a near miss, go on to the
        exact per-pair bookkeeping and fcl. The rest can neither touch nor start a near miss;
        they only feed the minimum separations, exactly (``step_per_pair`` visits them all).
        A step with fewer than ``_FEW`` candidates visits each one: cheaper, the same result."""
        self._step(ids, p0, p1, t, dt, per_pair=False)

    def instant(self, pos: np.ndarray, ids=None) -> None:
        """The minimum separation at one instant whose bodies do not all go on to the next
        step (some left the arena): their last poses are compared here, since no step from
        them will be. ``ids`` (aligned with ``pos``) name the bodies for their radii; None
        takes every disc as of ``radius``."""
        pos = np.asarray(pos, dtype=float).reshape(-1, 2)
        if len(pos) > 1:
            rad = None if ids is None else self._radii_of(ids)
            self.min_separation = min(self.min_separation,
                                      self._nearest_gap(cKDTree(pos), pos, rad))

    def step_per_pair(self, ids: list[int], p0: np.ndarray, p1: np.ndarray, t: float = 0.0,
                      dt: float = 0.0) -> None:
        """``step`` with every candidate pair visited in Python (and checked with fcl): the
        reference the vectorized broad phase must equal."""
        self._step(ids, p0, p1, t, dt, per_pair=True)

    def _step(self, ids, p0, p1, t, dt, per_pair: bool) -> None:
        n = len(ids)
        self.steps += 1
        self.agent_steps += n
        if n == 0:
            return
        p0 = np.asarray(p0, dtype=float).reshape(-1, 2)
        p1 = np.asarray(p1, dtype=float).reshape(-1, 2)
        disp = np.hypot(*(p1 - p0).T)
        dmax = float(disp.max()) if n else 0.0
        rad = self._rad = self._radii_of(ids)
        rmax = self.r if rad is None else float(rad.max())
        still: set = set()
        if n > 1:
            tree = cKDTree(p0)
            reach = 2 * rmax + 2 * dmax + max(NEAR_MISS, self.release) + 1e-6
            pairs = tree.query_pairs(reach)      # a set: its order is the visiting order
            if per_pair:
                # least gap between bodies at the step's start (same-instant poses: the tree
                # holds p0; the step's end is the next step's start), for the minimum
                # separation
                self.min_separation = min(self.min_separation,
                                          self._nearest_gap(tree, p0, rad))
                for a, b in pairs:
                    self._agent_pair(a, b, ids, p0, p1, t, dt, still)
            elif pairs:
                self._agent_pairs(pairs, ids, p0, p1, t, dt, still, tree, reach - 2 * rmax)
            elif self.min_separation > reach - 2 * rmax:
                # no pair within reach: the nearest is farther, and only matters while no
                # pair has come closer than that yet
                self.min_separation = min(self.min_separation,
                                          self._nearest_gap(tree, p0, rad))
        if self.polys:
            # distance from each end pose to each obstacle's box (<= distance to the polygon)
            d_lo = self.obst_lo[None, :, :] - p1[:, None, :]
            d_hi = p1[:, None, :] - self.obst_hi[None, :, :]
            box = np.hypot(*np.maximum(np.maximum(d_lo, d_hi), 0.0).transpose(2, 0, 1))
            near = box - (self.r if rad is None else rad[:, None]) <= (disp + NEAR_MISS)[:, None]
            ai, ki = np.nonzero(near)
            if per_pair or len(ai) < _FEW:
                for a, k in zip(ai.tolist(), ki.tolist()):
                    self._obstacle_pair(a, k, ids, p0, p1, disp, t, dt, still)
            else:
                self._obstacle_pairs(ai, ki, ids, p0, p1, disp, t, dt, still)
        self.in_contact = still

    def _agent_pairs(self, pairs, ids, p0, p1, t, dt, still, tree, beyond) -> None:
        """Vectorized broad phase over the candidate pairs (in the set's order); few of them
        are visited one by one. Pairs out of reach have gaps above ``beyond``."""
        ab = np.fromiter(itertools.chain.from_iterable(pairs), dtype=np.intp,
                         count=2 * len(pairs)).reshape(-1, 2)
        a, b = ab[:, 0], ab[:, 1]
        rad = self._rad
        rsum = 2 * self.r if rad is None else rad[a] + rad[b]
        r0 = p0[b] - p0[a]
        d0 = np.sqrt(r0[:, 0] * r0[:, 0] + r0[:, 1] * r0[:, 1])
        if rad is None:
            # the nearest pair at the step's start is a candidate (it is within reach if any
            # pair is): the same value the KD-tree's nearest-neighbour query gives
            self.min_separation = min(self.min_separation, float(d0.min()) - 2 * self.r)
        else:
            # with several radii the least gap may be a pair of big discs out of reach; it
            # matters only if no candidate and no earlier gap is below ``beyond``
            g0 = float((d0 - rsum).min())
            if g0 > beyond - 1e-6 and self.min_separation > beyond - 1e-6:
                g0 = min(g0, self._nearest_gap(tree, p0, rad))
            self.min_separation = min(self.min_separation, g0)
        if len(ab) < _FEW:
            for x, y in ab.tolist():
                self._agent_pair(x, y, ids, p0, p1, t, dt, still)
            return
        v = (p1[b] - p0[b]) - (p1[a] - p0[a])
        vv = np.einsum("ij,ij->i", v, v)
        with np.errstate(invalid="ignore", divide="ignore"):
            s = np.where(vv < 1e-18, 0.0,
                         np.clip(-np.einsum("ij,ij->i", r0, v) / vv, 0.0, 1.0))
        gap = np.hypot(*(r0 + s[:, None] * v).T) - rsum
        visit = gap < NEAR_MISS + _EPS
        if self.in_contact or self._near:
            idv = np.asarray(ids)
            lo, hi = np.minimum(idv[a], idv[b]), np.maximum(idv[a], idv[b])
            code = lo * _KEY + hi
            held = [x for x in (*self.in_contact, *self._near) if len(x) == 2]
            if held:
                visit |= np.isin(code, [i * _KEY + j for i, j in held])
        # the rest only lower min_separation: the exact value of those within reach of it
        low = ~visit & (gap < self.min_separation + _EPS)
        for k in np.nonzero(visit | low)[0].tolist():
            if visit[k]:
                self._agent_pair(int(a[k]), int(b[k]), ids, p0, p1, t, dt, still)
            else:
                g = closest_approach(p0[a[k]], p1[a[k]], p0[b[k]], p1[b[k]]) \
                    - (self._ra(int(a[k])) + self._ra(int(b[k])))
                self.min_separation = min(self.min_separation, g)

    def _agent_pair(self, a, b, ids, p0, p1, t, dt, still) -> None:
        """Exact bookkeeping and fcl for one candidate pair of bodies (indices a, b)."""
        i, j = ids[a], ids[b]
        key = (i, j) if i < j else (j, i)
        ra, rb = self._ra(a), self._ra(b)
        dmin = closest_approach(p0[a], p1[a], p0[b], p1[b])
        gap = dmin - (ra + rb)
        end_gap = math.dist(p1[a], p1[b]) - (ra + rb)
        if gap < self.min_separation:
            self.min_separation = gap
        if 0.0 < gap < NEAR_MISS and key not in self._near:
            self.near_misses += 1
            self._near.add(key)
        elif gap >= NEAR_MISS:
            self._near.discard(key)
        if key in self.in_contact:
            if not end_gap > self.release:  # else separated: may collide again later
                still.add(key)
            return
        toc = self._ccd_pair(p0[a], p1[a], p0[b], p1[b], ra, rb)
        if (toc is not None and gap > 1e-3) or (toc is None and gap < -1e-3):
            self.disagreements += 1         # fcl vs the analytic closest approach
        if toc is not None:
            self.agent_agent += 1
            still.add(key)
            where = p0[a] + toc * (p1[a] - p0[a])
            self._event(t - dt * (1 - toc), "agent_agent", [int(i), int(j)], where)

    def _obstacle_pairs(self, ai, ki, ids, p0, p1, disp, t, dt, still) -> None:
        """Vectorized swept distances of the (body, obstacle) pairs the box test kept."""
        gap = np.empty(len(ai))
        swept = np.empty(len(ai))
        for k in np.unique(ki).tolist():
            m = ki == k
            poly = self.polys_arr[k]
            r = self.r if self._rad is None else self._rad[ai[m]]
            gap[m] = poly_dist(poly, p1[ai[m]]) - r
            swept[m] = seg_poly_dist(poly, p0[ai[m]], p1[ai[m]]) - r
        reach = gap <= disp[ai] + NEAR_MISS + _EPS      # else the pair is skipped outright
        visit = reach & (swept < NEAR_MISS + _EPS)
        if self.in_contact:
            held = {(x[0], x[2]) for x in self.in_contact if len(x) == 3}
            if held:
                idv = np.asarray(ids)
                visit |= np.fromiter(((i, k) in held for i, k in
                                      zip(idv[ai].tolist(), ki.tolist())), dtype=bool,
                                     count=len(ai))
        low = ~visit & reach & (swept < self.min_obstacle_separation + _EPS)
        for m in np.nonzero(visit | low)[0].tolist():
            a, k = int(ai[m]), int(ki[m])
            if visit[m]:
                self._obstacle_pair(a, k, ids, p0, p1, disp, t, dt, still)
            elif _convex_dist(p1[a][0], p1[a][1], self.polys[k]) - self._ra(a) \
                    <= disp[a] + NEAR_MISS:
                sw = _convex_segment_dist(p0[a][0], p0[a][1], p1[a][0], p1[a][1], self.polys[k]) - self._ra(a)
                self.min_obstacle_separation = min(self.min_obstacle_separation, sw)

    def _obstacle_pair(self, a, k, ids, p0, p1, disp, t, dt, still) -> None:
        """Exact bookkeeping and the swept-volume fcl check of body a against obstacle k."""
        i = ids[a]
        key = (i, "o", k)
        poly = self.polys[k]
        r = self._ra(a)
        gap = _convex_dist(p1[a][0], p1[a][1], poly) - r
        if gap > disp[a] + NEAR_MISS:
            return          # it cannot have come within reach during the step
        swept = _convex_segment_dist(p0[a][0], p0[a][1], p1[a][0], p1[a][1], poly) - r
        self.min_obstacle_separation = min(self.min_obstacle_separation, swept)
        if key in self.in_contact:
            if not gap > self.release:
                still.add(key)
            return
        toc = self._ccd_obst(p0[a], p1[a], k, r)
        if (toc is not None and swept > 1e-3) or (toc is None and swept < -1e-3):
            self.disagreements += 1     # fcl vs the analytic swept distance
        if toc is not None:
            self.min_obstacle_separation = min(self.min_obstacle_separation, 0.0)
            self.agent_obstacle += 1
            still.add(key)
            where = p0[a] + toc * (p1[a] - p0[a])
            self._event(t - dt * (1 - toc), "agent_obstacle", [int(i), int(k)], where)

    def report(self) -> dict:
        def r(x):
            return None if not math.isfinite(x) else round(x, 4)
        return {"judge_agent_agent": self.agent_agent,
                "judge_agent_obstacle": self.agent_obstacle,
                "judge_near_misses": self.near_misses,
                "judge_min_separation": r(self.min_separation),
                "judge_min_obstacle_separation": r(self.min_obstacle_separation),
                "judge_agent_steps": self.agent_steps,
                "judge_checks": self.checks,
                "judge_disagreements": self.disagreements,
                "judge_events": self.events[:200]}


# ------------------------------------------------------------------ wiring into the world
GOAL_TOLERANCE = 0.3     # m (the world's goal tolerance)


class Watch(Plugin):
    """The judge plus goal completion for one world run (a plugin: step, tick, summary)."""

    name = "judge"

    def __init__(self, sc, phys, radii: dict[int, float] | None = None):
        self.sc, self.phys = sc, phys
        self.judge = Judge(phys.radius, sc.obstacles, tuple(sc.arena), radii=radii)
        self.prev = None                       # (ids, positions) after the last step
        self.arrivals = None
        self.stop_on_complete = parse(JudgeParams, sc.params).stop_on_complete
        self._status_seq: dict[int, int] = {}
        self.decision_reports: list[dict] = []   # agents' Status ext "orca" (1 Hz each)
        self.orca_last: dict[int, dict] = {}
        self.ctx = None

    def start(self, ctx) -> None:
        self.ctx = ctx
        self.arrivals = Arrivals(ctx.info.goals, ctx.info.n, GOAL_TOLERANCE)
        # who is stuck at the end: a goal run's (a task run's is the coordination plugin's)
        self.stuck_watch = StuckWatch() if (ctx.info.goals and any(
            g is not None for g in ctx.info.goals) and self.sc.mode not in TASK_MODES) else None
        self.prev = (np.arange(ctx.info.n, dtype=np.int64),
                     np.asarray(ctx.info.spawn, dtype=float).reshape(-1, 2))

    def _collect_status(self, statuses) -> None:
        """Take each agent's newest ``orca`` self-report once (decision times measured in
        the agent process)."""
        for i, s in statuses.items():
            if self._status_seq.get(i) == s.seq:
                continue
            self._status_seq[i] = s.seq
            rep = s.ext.get("orca") if isinstance(s.ext, dict) else None
            if isinstance(rep, dict):
                self.orca_last[i] = rep
                if rep.get("n_ms") and len(self.decision_reports) < 100000:
                    self.decision_reports.append(rep)

    def decision_summary(self) -> dict | None:
        reps = self.decision_reports
        if not reps:
            return None

        def num(r, k):
            v = r.get(k)
            return float(v) if isinstance(v, (int, float)) else None
        p50 = sorted(x for x in (num(r, "ms_p50") for r in reps) if x is not None)
        p99 = sorted(x for x in (num(r, "ms_p99") for r in reps) if x is not None)
        mx = [x for x in (num(r, "ms_max") for r in reps) if x is not None]
        cpu99 = sorted(x for x in (num(r, "cpu_p99") for r in reps) if x is not None)
        k99 = sorted(x for x in (num(r, "k_ms_p99") for r in reps) if x is not None)
        k50 = sorted(x for x in (num(r, "k_ms_p50") for r in reps) if x is not None)
        dec = sum(int(r.get("decisions", 0)) for r in self.orca_last.values())
        inf = sum(int(r.get("infeasible", 0)) for r in self.orca_last.values())
        grd = sum(int(r.get("guarded", 0)) for r in self.orca_last.values())
        return {"what": "ORCA decision time in the agent processes, per 1 s Status report",
                "p50_ms": round(p50[len(p50) // 2], 4) if p50 else None,
                "p99_ms_median": round(p99[len(p99) // 2], 4) if p99 else None,
                "p99_ms_worst_report": round(p99[-1], 4) if p99 else None,
                "max_ms": round(max(mx), 4) if mx else None,
                "cpu_p99_ms_median": round(cpu99[len(cpu99) // 2], 4) if cpu99 else None,
                "with_k_neighbours": {"p50_ms": round(k50[len(k50) // 2], 4) if k50 else None,
                                      "p99_ms_median": round(k99[len(k99) // 2], 4)
                                      if k99 else None,
                                      "decisions": sum(int(r.get("n_k", 0)) for r in reps)},
                "max_neighbours": max(int(r.get("max_neighbours", 0))
                                      for r in self.orca_last.values()) if self.orca_last else 0,
                "decisions": dec, "infeasible": inf, "guarded": grd,
                "reports": len(reps)}

    def on_step(self, step: StepView) -> None:
        if self.prev is not None:
            both, k1, k0 = np.intersect1d(step.ids, self.prev[0], assume_unique=True,
                                          return_indices=True)
            if len(both) < len(self.prev[0]):       # some left: their last instant counts
                self.judge.instant(self.prev[1], np.asarray(self.prev[0]).tolist())
            self.judge.step(both.tolist(), self.prev[1][k0], step.pos[k1], step.sim_t, step.dt)
        self.prev = (step.ids, step.pos)

    def on_tick(self, tick: TickView) -> None:
        self._collect_status(tick.statuses)
        if self.stuck_watch is not None:
            self.stuck_watch.sample(tick.snap.ids, tick.snap.pos, tick.sim_t)
        if self.arrivals.tick(tick.snap.ids, tick.snap.pos, tick.sim_t):
            log.info("every agent at its goal at %.2f s", tick.sim_t)
            if self.stop_on_complete:
                self.ctx.request_stop("every agent at its goal")

    def summary(self, end: EndView) -> dict:
        j = self.judge
        collisions = {**end.pymunk_collisions,
                      **{k: v for k, v in j.report().items() if k != "judge_events"},
                      "counted_by": "judge (fcl continuous); agent_agent/agent_obstacle are "
                                    "pymunk contact begins"}
        n_coll = j.agent_agent + j.agent_obstacle
        self._collect_status(end.statuses)
        sc, phys = self.sc, self.phys
        arr = self.arrivals.summary(end.spawn, sc.speed)
        area = sc.arena[0] * sc.arena[1]
        n = self.ctx.info.n
        # discs' area: one radius, or each agent's own where the judge was given radii
        covered = (n * math.pi * phys.radius ** 2 if not j.radii else
                   sum(math.pi * j.radius_of(i) ** 2 for i in range(n)))
        out = {}
        if self.stuck_watch is not None:       # not at its goal, no closer for 20 s
            goals = self.ctx.info.goals
            targets = {i: tuple(goals[i]) for i in end.alive
                       if 0 <= i < len(goals) and goals[i] is not None}
            agents = self.stuck_watch.stuck(targets, end.sim_t, GOAL_TOLERANCE)
            out["stuck"] = {"count": len(agents), "agents": agents,
                            "window_s": self.stuck_watch.window_s}
        return {**out, "collisions": collisions, "avoidance": {
            "mode": sc.mode,
            "completed": arr["completed"],
            "completion_time_s": arr["completion_time_s"],
            "min_separation": None if not math.isfinite(j.min_separation)
            else round(j.min_separation, 4),
            "collision_rate": n_coll / j.agent_steps if j.agent_steps else 0.0,
            "collisions": n_coll,
            "agent_steps": j.agent_steps,
            "agent_steps_are": "bodies x physics steps",
            "arrived": arr["arrived"],
            "mean_arrival_s": arr["mean_arrival_s"],
            "density_per_m2": round(n / area, 5),
            "area_fraction": round(covered / area, 5),
            "straight_line_bound_s": arr["straight_line_bound_s"],
            "decision_ms": self.decision_summary(),
            "events": j.events[:200],
        }}
