"""Range scans of every agent at once: numpy ray casting against capsule walls, convex
polygons and the other agents' discs.

Why: one pymunk segment query per ray costs a Python call each (8 rays x n agents per control
tick). These kernels cast all rays in a few array operations and follow Chipmunk's own
segment-query arithmetic (``cpCircleShape``, ``cpSegmentShape``, ``cpPolyShape``,
``cpShapeSegmentQuery``, ``cpSpaceSegmentQueryFirst``), step for step, so the distances
equal pymunk's: a ray whose start lies inside a shape hits it at alpha 0; the nearest hit
with alpha < 1 wins. Pure functions of arrays; no pymunk inside.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

DBL_MIN = np.finfo(float).tiny


def plane_normals(verts: np.ndarray) -> np.ndarray:
    """Outward unit normal of the edge ending at each vertex of a CCW polygon, as Chipmunk
    computes it (``cpvnormalize(cpvrperp(b - a))``, reciprocal of length + DBL_MIN)."""
    v = np.asarray(verts, float)
    ex, ey = v[:, 0] - np.roll(v[:, 0], 1), v[:, 1] - np.roll(v[:, 1], 1)
    inv = 1.0 / (np.sqrt(ey * ey + ex * ex) + DBL_MIN)
    return np.stack([ey * inv, -ex * inv], axis=1)


def _circle_t(dax, day, dbx, dby, rsum):
    """Chipmunk's CircleSegmentQuery: first parameter t in [0, 1] at which the segment from
    (centre + da) to (centre + db) touches the circle, else inf."""
    aa = dax * dax + day * day
    ab = dax * dbx + day * dby
    bb = dbx * dbx + dby * dby
    qa = aa - 2.0 * ab + bb
    qb = ab - aa
    det = qb * qb - qa * (aa - rsum * rsum)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-qb - np.sqrt(det)) / qa
    return np.where((det >= 0.0) & (t >= 0.0) & (t <= 1.0), t, np.inf)


def _segment_t(ax, ay, bx, by, ta, tb, n, r):
    """Chipmunk's cpSegmentShapeSegmentQuery for a capsule ta-tb of radius r, unit normal n;
    rays start at (ax, ay) (one per row) and end at (bx, by)."""
    nx, ny = n
    d = (ta[0] - ax) * nx + (ta[1] - ay) * ny
    fnx, fny = np.where(d > 0.0, -nx, nx), np.where(d > 0.0, -ny, ny)
    offx, offy = fnx * r - ax, fny * r - ay
    sax, say = ta[0] + offx, ta[1] + offy
    sbx, sby = tb[0] + offx, tb[1] + offy
    dx, dy = bx - ax, by - ay
    across = (dx * say - dy * sax) * (dx * sby - dy * sbx) <= 0.0
    d_off = d + np.where(d > 0.0, -r, r)
    ad = -d_off
    bd = (dx * nx + dy * ny) - d_off
    with np.errstate(invalid="ignore", divide="ignore"):
        t_flat = np.where(ad * bd < 0.0, ad / (ad - bd), np.inf)
    t_cap = np.inf
    if r != 0.0:
        t1 = _circle_t(ax - ta[0], ay - ta[1], bx - ta[0], by - ta[1], r)
        t2 = _circle_t(ax - tb[0], ay - tb[1], bx - tb[0], by - tb[1], r)
        t_cap = np.minimum(t1, t2)
    return np.where(across, t_flat, t_cap)


def _segment_dist(px, py, ta, tb):
    """Distance from points to the segment ta-tb, as Chipmunk's segment point query takes it
    (a start within the capsule radius of it hits at alpha 0)."""
    dx, dy = ta[0] - tb[0], ta[1] - tb[1]
    t = np.clip((dx * (px - tb[0]) + dy * (py - tb[1])) / (dx * dx + dy * dy), 0.0, 1.0)
    cx, cy = tb[0] + dx * t, tb[1] + dy * t
    return np.sqrt((px - cx) ** 2 + (py - cy) ** 2)


def _poly_t(ax, ay, bx, by, verts, normals):
    """Chipmunk's cpPolyShapeSegmentQuery (radius 0): the last edge, in vertex order, that the
    ray enters through gives t; a start inside the polygon hits at 0."""
    t_out = np.full(np.shape(bx), np.inf)
    outside = np.zeros(np.shape(ax), dtype=bool)
    m = len(verts)
    for i in range(m):
        nx, ny = normals[i]
        vx, vy = verts[i]
        px, py = verts[i - 1]
        an = ax * nx + ay * ny
        d = an - (vx * nx + vy * ny) - 0.0
        outside |= (nx * (ax - vx) + ny * (ay - vy)) > 0.0
        bn = bx * nx + by * ny
        with np.errstate(invalid="ignore", divide="ignore"):    # parallel rays: t is inf/nan
            t = d / (an - bn)
            qx, qy = ax * (1.0 - t) + bx * t, ay * (1.0 - t) + by * t
            dt = nx * qy - ny * qx
            ok = (d >= 0.0) & (t >= 0.0) & (t <= 1.0) & (nx * py - ny * px <= dt) \
                & (dt <= nx * vy - ny * vx)
        t_out = np.where(ok, t, t_out)
    return np.where(outside, t_out, 0.0)


class Geometry:
    """The static shapes a scan can hit: capsule walls and convex polygons (vertex order
    and normals as pymunk keeps them)."""

    def __init__(self, segments=(), polygons=()):
        self.segments = [(np.asarray(a, float), np.asarray(b, float), np.asarray(n, float),
                          float(r)) for a, b, n, r in segments]
        self.polygons = [(np.asarray(v, float), plane_normals(v), np.min(v, axis=0),
                          np.max(v, axis=0)) for v in polygons]


def scan_all(pos: np.ndarray, dirs: np.ndarray, scan_range: float, radius,
             geom: Geometry) -> np.ndarray:
    """Free distance (n x rays) along each world-frame ray from each agent's centre ``pos``
    (n x 2): to the first wall, obstacle or other agent's disc, less the agent's own radius,
    at least 0; ``scan_range`` where nothing is hit. ``radius`` is every disc's (a float) or
    one per agent (n): the hit disc's radius for the hit, the scanning agent's for the rest."""
    pos = np.asarray(pos, float).reshape(-1, 2)
    n, k = len(pos), len(dirs)
    if np.ndim(radius):
        rad = np.asarray(radius, float).reshape(-1)
        if len(rad) != n:
            raise ValueError(f"{len(rad)} radii for {n} agents")
        r_max, own = (float(rad.max()) if n else 0.0), rad[:, None]
    else:
        rad, r_max, own = None, radius, radius
    ax, ay = pos[:, :1], pos[:, 1:]                       # (n, 1)
    bx = ax + dirs[None, :, 0] * scan_range               # (n, rays), px + dx * range
    by = ay + dirs[None, :, 1] * scan_range
    alpha = np.full((n, k), np.inf)
    reach = scan_range + 1e-9
    for ta, tb, nrm, r in geom.segments:
        near = np.nonzero(_segment_dist(ax[:, 0], ay[:, 0], ta, tb) <= reach + r)[0]
        if len(near):
            sx, sy, ex, ey = ax[near], ay[near], bx[near], by[near]
            t = _segment_t(sx, sy, ex, ey, ta, tb, nrm, r)
            t = np.where(_segment_dist(sx, sy, ta, tb) - r <= 0.0, 0.0, t)
            alpha[near] = np.minimum(alpha[near], t)
    for verts, normals, lo, hi in geom.polygons:
        gap = np.hypot(np.maximum(np.maximum(lo[0] - ax[:, 0], ax[:, 0] - hi[0]), 0.0),
                       np.maximum(np.maximum(lo[1] - ay[:, 0], ay[:, 0] - hi[1]), 0.0))
        near = np.nonzero(gap <= reach)[0]
        if len(near):
            t = _poly_t(ax[near], ay[near], bx[near], by[near], verts, normals)
            alpha[near] = np.minimum(alpha[near], t)
    if n > 1:
        pairs = cKDTree(pos).query_pairs(scan_range + r_max + 1e-9, output_type="ndarray")
        if len(pairs):
            src = np.concatenate([pairs[:, 0], pairs[:, 1]])
            dst = np.concatenate([pairs[:, 1], pairs[:, 0]])
            cx, cy = pos[dst, :1], pos[dst, 1:]
            dax, day = ax[src] - cx, ay[src] - cy
            r_hit = radius if rad is None else rad[dst, None]    # the disc the ray meets
            t = _circle_t(dax, day, bx[src] - cx, by[src] - cy, r_hit + 0.0)
            inside = np.sqrt(dax * dax + day * day) - r_hit <= 0.0
            t = np.where(inside, 0.0, t)
            np.minimum.at(alpha, src, t)
    hit = alpha < 1.0
    return np.where(hit, np.maximum(0.0, alpha * scan_range - own), scan_range)
