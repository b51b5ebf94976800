"""Range scans, once: rays against capsule walls, convex polygons and the other agents' discs.

The per-ray math follows Chipmunk's own segment-query arithmetic (``cpCircleShape``,
``cpSegmentShape``, ``cpPolyShape``, ``cpShapeSegmentQuery``, ``cpSpaceSegmentQueryFirst``)
step for step, so the distances equal pymunk's: a ray whose start lies inside a shape hits it
at alpha 0; the nearest hit with alpha < 1 wins. Each agent's disc has its own radius: the
hit disc's stops the ray, the scanning agent's own is taken off the distance.

One set of per-ray functions (``@elementwise``), two drivers over them: ``scan_all`` (numpy,
one arena: the world, every agent's rays in a few array operations, neighbours from a
KD-tree) and ``scan_envs`` (loops over E envs x N agents: the twin compiles it with numba;
in plain Python it is the reference on small inputs). The culling either driver does only
skips shapes a ray cannot reach, so both give the same numbers. No pymunk in here.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from mesh.geometry import (batched, elementwise, hypot, maximum, minimum, prange, segment_dist,
                           select, sqrt)

DBL_MIN = np.finfo(float).tiny
INF = math.inf


def plane_normals(verts: np.ndarray) -> np.ndarray:
    """Outward unit normal of the edge ending at each vertex of a CCW polygon, as Chipmunk
    computes it (``cpvnormalize(cpvrperp(b - a))``, reciprocal of length + DBL_MIN)."""
    v = np.asarray(verts, float)
    ex, ey = v[:, 0] - np.roll(v[:, 0], 1), v[:, 1] - np.roll(v[:, 1], 1)
    inv = 1.0 / (np.sqrt(ey * ey + ex * ex) + DBL_MIN)
    return np.stack([ey * inv, -ex * inv], axis=1)


@elementwise
def circle_t(dax, day, dbx, dby, rsum):
    """Chipmunk's CircleSegmentQuery: first parameter t in [0, 1] at which the segment from
    (centre + da) to (centre + db) touches the circle, else inf."""
    aa = dax * dax + day * day
    ab = dax * dbx + day * dby
    bb = dbx * dbx + dby * dby
    qa = aa - 2.0 * ab + bb
    qb = ab - aa
    det = qb * qb - qa * (aa - rsum * rsum)
    t = (-qb - sqrt(det)) / qa
    return select((det >= 0.0) & (t >= 0.0) & (t <= 1.0), t, INF)


@elementwise
def disc_inside(dax, day, r):
    """Does a ray that starts at centre + da start inside the disc of radius r?"""
    return sqrt(dax * dax + day * day) - r <= 0.0


@elementwise
def disc_t(dax, day, dbx, dby, r):
    """A ray against a disc of radius r (its start at centre + da): 0 if it starts inside."""
    return select(disc_inside(dax, day, r), 0.0, circle_t(dax, day, dbx, dby, r))


@elementwise
def segment_t(ax, ay, bx, by, tax, tay, tbx, tby, nx, ny, r):
    """Chipmunk's cpSegmentShapeSegmentQuery for a capsule ta-tb of radius r, unit normal n;
    the ray runs from (ax, ay) to (bx, by)."""
    d = (tax - ax) * nx + (tay - ay) * ny
    fnx, fny = select(d > 0.0, -nx, nx), select(d > 0.0, -ny, ny)
    offx, offy = fnx * r - ax, fny * r - ay
    sax, say = tax + offx, tay + offy
    sbx, sby = tbx + offx, tby + offy
    dx, dy = bx - ax, by - ay
    across = (dx * say - dy * sax) * (dx * sby - dy * sbx) <= 0.0
    d_off = d + select(d > 0.0, -r, r)
    ad = -d_off
    bd = (dx * nx + dy * ny) - d_off
    t_flat = select(ad * bd < 0.0, ad / (ad - bd), INF)
    t_cap = INF
    if r != 0.0:
        t1 = circle_t(ax - tax, ay - tay, bx - tax, by - tay, r)
        t2 = circle_t(ax - tbx, ay - tby, bx - tbx, by - tby, r)
        t_cap = minimum(t1, t2)
    return select(across, t_flat, t_cap)


@elementwise
def capsule_inside(ax, ay, tax, tay, tbx, tby, r):
    """Does a ray that starts at (ax, ay) start within the capsule ta-tb of radius r?
    (Chipmunk's point query measures from the segment's second end.)"""
    return segment_dist(ax, ay, tbx, tby, tax, tay) - r <= 0.0


@elementwise
def capsule_t(ax, ay, bx, by, tax, tay, tbx, tby, nx, ny, r):
    """``segment_t``, with a start within the capsule hitting at alpha 0."""
    return select(capsule_inside(ax, ay, tax, tay, tbx, tby, r), 0.0,
                  segment_t(ax, ay, bx, by, tax, tay, tbx, tby, nx, ny, r))


@elementwise
def poly_t(ax, ay, bx, by, verts, normals):
    """Chipmunk's cpPolyShapeSegmentQuery (radius 0): the last edge, in vertex order, that the
    ray enters through gives t; a start inside the polygon hits at 0."""
    t_out = INF
    outside = False
    for i in range(len(verts)):
        nx, ny = normals[i][0], normals[i][1]
        vx, vy = verts[i][0], verts[i][1]
        px, py = verts[i - 1][0], verts[i - 1][1]
        an = ax * nx + ay * ny
        d = an - (vx * nx + vy * ny) - 0.0
        outside = outside | ((nx * (ax - vx) + ny * (ay - vy)) > 0.0)
        bn = bx * nx + by * ny
        t = d / (an - bn)                       # parallel rays: inf or nan, never taken
        qx, qy = ax * (1.0 - t) + bx * t, ay * (1.0 - t) + by * t
        dt = nx * qy - ny * qx
        ok = (d >= 0.0) & (t >= 0.0) & (t <= 1.0) & (nx * py - ny * px <= dt) \
            & (dt <= nx * vy - ny * vx)
        t_out = select(ok, t, t_out)
    return select(outside, t_out, 0.0)


@elementwise
def box_gap(px, py, x0, y0, x1, y1):
    """Distance from (px, py) to the box [x0, x1] x [y0, y1] (0 inside): a lower bound of
    the distance to any shape in it."""
    return hypot(maximum(maximum(x0 - px, px - x1), 0.0), maximum(maximum(y0 - py, py - y1), 0.0))


@elementwise
def free_distance(alpha, scan_range, own):
    """A ray's reading: hit distance less the scanner's radius (>= 0), or the range."""
    return select(alpha < 1.0, maximum(0.0, alpha * scan_range - own), scan_range)


class Geometry:
    """The static shapes a scan can hit: capsule walls and convex polygons (vertex order
    and normals as pymunk keeps them)."""

    def __init__(self, segments=(), polygons=()):
        self.segments = [(np.asarray(a, float), np.asarray(b, float), np.asarray(n, float),
                          float(r)) for a, b, n, r in segments]
        self.polygons = [(np.asarray(v, float), plane_normals(v), np.min(v, axis=0),
                          np.max(v, axis=0)) for v in polygons]

    def arrays(self) -> tuple:
        """The shapes as flat arrays for ``scan_envs``: segments (S, 7) rows ax, ay, bx, by,
        nx, ny, r; every polygon's vertices and normals in turn (V, 2), the offset of each
        polygon's first vertex (P + 1), and the bounding boxes (P, 4) x0, y0, x1, y1."""
        segs = np.array([[*a, *b, *n, r] for a, b, n, r in self.segments],
                        dtype=float).reshape(-1, 7)
        verts = np.concatenate([v for v, *_ in self.polygons]) if self.polygons \
            else np.zeros((0, 2))
        normals = np.concatenate([n for _, n, *_ in self.polygons]) if self.polygons \
            else np.zeros((0, 2))
        offs = np.cumsum([0] + [len(v) for v, *_ in self.polygons]).astype(np.int64)
        boxes = np.array([[*lo, *hi] for _, _, lo, hi in self.polygons],
                         dtype=float).reshape(-1, 4)
        return segs, np.ascontiguousarray(verts), np.ascontiguousarray(normals), offs, boxes


def scan_all(pos: np.ndarray, dirs: np.ndarray, scan_range: float, radius,
             geom: Geometry, who=None) -> np.ndarray:
    """Free distance (n x rays) along each world-frame ray from each agent's centre ``pos``
    (n x 2): to the first wall, obstacle or other agent's disc, less the agent's own radius,
    at least 0; ``scan_range`` where nothing is hit. ``radius`` is every disc's (a float) or
    one per agent (n): the hit disc's radius for the hit, the scanning agent's for the rest.
    With ``who`` (indices into ``pos``) only those agents scan (rows in that order); every
    agent's disc can still be hit."""
    pos = np.asarray(pos, float).reshape(-1, 2)
    n_all = len(pos)
    if np.ndim(radius):
        rad = np.asarray(radius, float).reshape(-1)
        if len(rad) != n_all:
            raise ValueError(f"{len(rad)} radii for {n_all} agents")
        r_max = float(rad.max()) if n_all else 0.0
    else:
        rad, r_max = None, radius
    rows = np.arange(n_all) if who is None else np.asarray(who, dtype=np.int64).reshape(-1)
    return _scan(pos, rows, dirs, scan_range, rad, radius, r_max, geom, subset=who is not None)


def _ray_disc_pairs(pos, who, reach: float, subset: bool) -> tuple[np.ndarray, np.ndarray]:
    """(row in ``who``, index into ``pos``) of every other agent's disc within ``reach``."""
    n = len(who)
    if not n or len(pos) < 2:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    tree = cKDTree(pos)
    if not subset:                         # every agent scans: rows are indices into pos
        pairs = tree.query_pairs(reach, output_type="ndarray")
        return (np.concatenate([pairs[:, 0], pairs[:, 1]]),
                np.concatenate([pairs[:, 1], pairs[:, 0]]))
    near = tree.query_ball_point(pos[who], reach)
    lens = np.fromiter(map(len, near), dtype=np.int64, count=n)
    src = np.repeat(np.arange(n), lens)
    dst = np.fromiter((d for ks in near for d in ks), dtype=np.int64, count=int(lens.sum()))
    other = dst != who[src]
    return src[other], dst[other]


def _scan(pos, who, dirs, scan_range, rad, radius, r_max, geom, subset: bool) -> np.ndarray:
    n, k = len(who), len(dirs)
    own = rad[who][:, None] if rad is not None else radius
    ax, ay = pos[who, :1], pos[who, 1:]                   # (n, 1)
    bx = ax + dirs[None, :, 0] * scan_range               # (n, rays), px + dx * range
    by = ay + dirs[None, :, 1] * scan_range
    alpha = np.full((n, k), np.inf)
    reach = scan_range + 1e-9
    with np.errstate(invalid="ignore", divide="ignore"):  # misses are inf/nan, never taken
        for ta, tb, nrm, r in geom.segments:
            near = np.nonzero(segment_dist(ax[:, 0], ay[:, 0], tb[0], tb[1], ta[0], ta[1])
                              <= reach + r)[0]
            if len(near):
                t = capsule_t(ax[near], ay[near], bx[near], by[near], ta[0], ta[1], tb[0],
                              tb[1], nrm[0], nrm[1], r)
                alpha[near] = np.minimum(alpha[near], t)
        for verts, normals, lo, hi in geom.polygons:
            near = np.nonzero(box_gap(ax[:, 0], ay[:, 0], lo[0], lo[1], hi[0], hi[1])
                              <= reach)[0]
            if len(near):
                t = poly_t(ax[near], ay[near], bx[near], by[near], verts, normals)
                alpha[near] = np.minimum(alpha[near], t)
        src, dst = _ray_disc_pairs(pos, who, scan_range + r_max + 1e-9, subset)
        if len(src):                       # rays of src (rows) against the disc of dst
            cx, cy = pos[dst, :1], pos[dst, 1:]
            r_hit = radius if rad is None else rad[dst, None]    # the disc the ray meets
            t = disc_t(ax[src] - cx, ay[src] - cy, bx[src] - cx, by[src] - cy, r_hit + 0.0)
            np.minimum.at(alpha, src, t)
    return free_distance(alpha, scan_range, own)


@batched
def scan_envs(pos, alive, radius, scan_range, dirs, segs, verts, normals, offs, boxes, out):
    """``scan_all`` for E envs at once: ``pos`` (E, N, 2), ``alive`` (E, N) (a dead agent
    neither scans nor is hit: its readings are the range), ``radius`` (N,), ``dirs`` (R, 2)
    unit vectors, the shapes as ``Geometry.arrays`` gives them; writes ``out`` (E, N, R)."""
    E, N, R = pos.shape[0], pos.shape[1], dirs.shape[0]
    reach = scan_range + 1e-9
    r_max = 0.0
    for j in range(N):
        r_max = maximum(r_max, radius[j])
    cull = scan_range + r_max + 1e-9
    for e in prange(E):
        alpha, bx, by = np.empty(R), np.empty(R), np.empty(R)
        for i in range(N):
            if not alive[e, i]:
                for k in range(R):
                    out[e, i, k] = scan_range
                continue
            ax, ay = pos[e, i, 0], pos[e, i, 1]
            for k in range(R):
                alpha[k] = INF
                bx[k] = ax + dirs[k, 0] * scan_range
                by[k] = ay + dirs[k, 1] * scan_range
            for s in range(segs.shape[0]):
                tax, tay, tbx, tby = segs[s, 0], segs[s, 1], segs[s, 2], segs[s, 3]
                if segment_dist(ax, ay, tbx, tby, tax, tay) > reach + segs[s, 6]:
                    continue
                if capsule_inside(ax, ay, tax, tay, tbx, tby, segs[s, 6]):
                    for k in range(R):
                        alpha[k] = minimum(alpha[k], 0.0)
                    continue
                for k in range(R):
                    t = segment_t(ax, ay, bx[k], by[k], tax, tay, tbx, tby, segs[s, 4],
                                  segs[s, 5], segs[s, 6])
                    alpha[k] = minimum(alpha[k], t)
            for p in range(boxes.shape[0]):
                if box_gap(ax, ay, boxes[p, 0], boxes[p, 1], boxes[p, 2], boxes[p, 3]) > reach:
                    continue
                v, nrm = verts[offs[p]:offs[p + 1]], normals[offs[p]:offs[p + 1]]
                for k in range(R):
                    alpha[k] = minimum(alpha[k], poly_t(ax, ay, bx[k], by[k], v, nrm))
            for j in range(N):
                if j == i or not alive[e, j]:
                    continue
                cx, cy = pos[e, j, 0], pos[e, j, 1]
                dax, day = ax - cx, ay - cy
                if dax * dax + day * day > cull * cull:
                    continue
                if disc_inside(dax, day, radius[j] + 0.0):    # disc_t's 0 for every ray
                    for k in range(R):
                        alpha[k] = minimum(alpha[k], 0.0)
                    continue
                miss = (radius[j] * (1.0 + 1e-6) + 1e-9) ** 2
                for k in range(R):
                    across = dirs[k, 1] * dax - dirs[k, 0] * day   # centre off the ray's line
                    if across * across > miss:                # circle_t's inf, sooner
                        continue
                    t = circle_t(dax, day, bx[k] - cx, by[k] - cy, radius[j] + 0.0)
                    alpha[k] = minimum(alpha[k], t)
            for k in range(R):
                out[e, i, k] = free_distance(alpha[k], scan_range, radius[i])
