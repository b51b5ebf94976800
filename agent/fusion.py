"""Log-odds occupancy mapping and idempotent map fusion over a lossy radio.

Why: agents must share maps with no global map server, and naive re-adding of neighbours'
fused maps counts the same evidence again and again (overconfident maps). Here each agent
keeps one evidence layer per *source* agent, split into tiles; a tile of a source travels as
(source, tile, version, bytes) and a receiver keeps the highest version it has seen. That merge
is idempotent, commutative and associative, so duplicates, reordering and relays (multi-hop,
several paths) never double count. The fused map is the clamped sum of the per-source layers.
Only the owner of a layer creates new versions of it; everyone relays what is new to them,
within a byte budget per broadcast.
"""

from __future__ import annotations

import math
import struct
from collections import OrderedDict

import numpy as np

from agent.robust_fusion import RobustParams, robust_fuse

L_HIT = math.log(0.7 / 0.3)       # +0.847: a ray ended in this cell
L_MISS = math.log(0.4 / 0.6)      # -0.405: a ray passed through this cell
L_CLAMP = 4.0                     # |log-odds| bound per layer and of the fused map
Q = 0.05                          # quantum of the int8 wire form (|L| <= 6.35)
TILE = 8                          # cells per tile side
HEADER = struct.Struct("<HHI")    # source id, tile index, version
OWN_EVERY_S = 1.0                 # at most one new version of an own tile per second


class OccupancyLayer:
    """Log-odds evidence of one agent's own scans (float, clamped)."""

    def __init__(self, arena, cell):
        self.cell = float(cell)
        self.nx = max(1, int(math.ceil(arena[0] / cell)))
        self.ny = max(1, int(math.ceil(arena[1] / cell)))
        self.L = np.zeros((self.ny, self.nx), dtype=np.float32)

    def cell_of(self, x, y):
        c, r = int(math.floor(x / self.cell)), int(math.floor(y / self.cell))
        if 0 <= c < self.nx and 0 <= r < self.ny:
            return r, c
        return None

    def integrate_ray(self, x, y, ang, dist, max_range, start=0.0, mover=False) -> set:
        """Misses along the ray up to ``dist``, a hit at ``dist`` if it ended before
        ``max_range``. Each cell gets at most one update per ray. Returns touched cells.
        ``mover``: the ray ended on a drone, not a wall: misses up to its cell, no hit.
        (The reference walk: ``integrate_scan`` makes the same updates for a whole scan.)"""
        ux, uy = math.cos(ang), math.sin(ang)
        hit = dist < max_range - 1e-6
        end_cell = self.cell_of(x + ux * dist, y + uy * dist) if hit else None
        if mover:
            hit = False
        touched = set()
        step = self.cell * 0.5
        t = start
        stop = dist - (step * 0.5 if hit else 0.0)
        while t < stop:
            rc = self.cell_of(x + ux * t, y + uy * t)
            if rc is not None and rc != end_cell and rc not in touched:
                touched.add(rc)
            t += step
        for rc in touched:
            self.L[rc] = max(-L_CLAMP, self.L[rc] + L_MISS)
        if end_cell is not None and hit:
            self.L[end_cell] = min(L_CLAMP, self.L[end_cell] + L_HIT)
            touched.add(end_cell)
        return touched

    def integrate_scan(self, x, y, scan, scan_range, radius, movers=(),
                       mover_r: float = 0.0) -> set:
        """World-frame rays ``scan[k]`` at angle 2*pi*k/len(scan), free distance measured from
        the body's edge: the surface is at ``scan[k] + radius`` from the centre.

        A hit within ``mover_r`` of one of ``movers`` (world (x, y) of the drones heard
        nearby) is that drone, not a wall: it marks no obstacle (measured: drones painted
        into the maps, at the spawn and where they passed, were up to half the wrong cells).

        The updates, floats and the touched set's order are ``integrate_ray``'s, ray after
        ray, to the bit (tests/test_fusion.py): its loop, with the per-step calls inlined."""
        n = len(scan)
        r2 = mover_r * mover_r
        step = self.cell * 0.5
        L = self.L
        touched: set = set()
        for k, d in enumerate(scan):
            hit = d < scan_range - 1e-6
            dist = d + radius if hit else scan_range
            a = 2 * math.pi * k / n
            ux, uy = math.cos(a), math.sin(a)
            if hit:                 # as integrate_ray: hit against its own max range
                hit = dist < scan_range + radius - 1e-6
            end_cell = self.cell_of(x + ux * dist, y + uy * dist) if hit else None
            if hit and movers:
                hx, hy = x + dist * ux, y + dist * uy
                if any((hx - qx) ** 2 + (hy - qy) ** 2 < r2 for qx, qy in movers):
                    hit = False
            stop = dist - (step * 0.5 if hit else 0.0)
            cells = self._ray_cells(x, y, ux, uy, radius, stop, end_cell)
            for rc in cells:
                L[rc] = max(-L_CLAMP, L[rc] + L_MISS)
            if end_cell is not None and hit:
                L[end_cell] = min(L_CLAMP, L[end_cell] + L_HIT)
                cells.add(end_cell)
            touched |= cells
        return touched

    def _ray_cells(self, x, y, ux, uy, t, stop, end_cell) -> set:
        """The cells ``integrate_ray``'s walk passes from ``t`` to ``stop`` (end cell left
        out), added in the same order: the same loop with ``cell_of`` inlined."""
        cell, nx, ny, floor = self.cell, self.nx, self.ny, math.floor
        step = cell * 0.5
        cells: set = set()
        add = cells.add
        last = None
        while t < stop:
            c, r = floor((x + ux * t) / cell), floor((y + uy * t) / cell)
            if 0 <= c < nx and 0 <= r < ny:
                rc = (r, c)
                if rc != last and rc != end_cell:
                    add(rc)
                last = rc
            t += step
        return cells


def quantize(a: np.ndarray) -> bytes:
    return np.clip(np.round(a / Q), -127, 127).astype(np.int8).tobytes()


def dequantize(b: bytes, shape) -> np.ndarray:
    return np.frombuffer(b, dtype=np.int8).astype(np.float32).reshape(shape) * Q


class MapFusion:
    """Own layer + the newest version of every (source, tile) heard; fused = clamped sum."""

    def __init__(self, me: int, arena, cell: float = 0.5, budget_bytes: int = 200,
                 max_sources: int = 4096, robust=None):
        self.me = me
        self.robust = robust       # agent.robust_fusion.RobustParams, or None: the plain sum
        self.own = OccupancyLayer(arena, cell)
        self.ny, self.nx = self.own.L.shape
        self.tx = (self.nx + TILE - 1) // TILE
        self.ty = (self.ny + TILE - 1) // TILE
        self.budget = budget_bytes
        self.max_sources = max_sources
        # (source, tile) -> (version, int8 bytes); own tiles are here too (as sent)
        self.tiles: dict[tuple[int, int], tuple[int, bytes]] = {}
        self.sources: set[int] = set()             # every source in ``tiles``
        # each tile's rows, columns, shape and size, computed once (they are read per record)
        self._slices = []
        for t in range(self.tx * self.ty):
            r, c = divmod(t, self.tx)
            self._slices.append((slice(r * TILE, min(self.ny, (r + 1) * TILE)),
                                 slice(c * TILE, min(self.nx, (c + 1) * TILE))))
        self._shapes = [(rs.stop - rs.start, cs.stop - cs.start) for rs, cs in self._slices]
        self._sizes = [h * w for h, w in self._shapes]
        self.others_sum = np.zeros((self.ny, self.nx), dtype=np.float32)
        self.own_ver: dict[int, int] = {}
        self.own_dirty: dict[int, float] = {}      # tile -> time first changed since sent
        self.own_sent_t: dict[int, float] = {}
        self.outbox: OrderedDict = OrderedDict()   # (source, tile) keys to (re)broadcast
        self.rr: list = []                         # round-robin of everything known
        self.rr_k = 0
        self.self_seen = np.zeros((self.ny, self.nx), dtype=bool)
        self.bytes_sent = 0
        self.received = 0
        self.rejected = 0
        self.duplicates = 0

    # -- geometry of tiles ------------------------------------------------------------------
    def tile_slice(self, t: int):
        return self._slices[t]

    def tile_shape(self, t: int):
        return self._shapes[t]

    # -- own evidence -----------------------------------------------------------------------
    def integrate_scan(self, x, y, scan, scan_range, radius, now: float, movers=(),
                       mover_r: float = 0.0) -> None:
        touched = self.own.integrate_scan(x, y, scan, scan_range, radius, movers, mover_r)
        for r, c in touched:
            self.self_seen[r, c] = True
            t = (r // TILE) * self.tx + c // TILE
            self.own_dirty.setdefault(t, now)

    # -- receiving --------------------------------------------------------------------------
    def apply(self, src: int, t: int, ver: int, data: bytes) -> bool:
        """Merge one tile entry; True if it was new. Idempotent: an entry whose version we
        already have (or older) changes nothing."""
        if src == self.me:
            return False
        if not (0 <= t < self.tx * self.ty) or len(data) != self._sizes[t]:
            self.rejected += 1
            return False
        key = (src, t)
        old = self.tiles.get(key)
        if old is not None and old[0] >= ver:
            self.duplicates += 1
            return False
        if old is None and len(self.sources) >= self.max_sources:
            self.rejected += 1
            return False
        shape = self.tile_shape(t)
        rs, cs = self.tile_slice(t)
        new = np.clip(dequantize(data, shape), -L_CLAMP, L_CLAMP)
        if old is not None:
            self.others_sum[rs, cs] -= np.clip(dequantize(old[1], shape), -L_CLAMP, L_CLAMP)
        else:
            self.rr.append(key)
            self.sources.add(src)
        self.others_sum[rs, cs] += new
        self.tiles[key] = (ver, bytes(data))
        self.outbox[key] = True            # relay what is new to us
        self.outbox.move_to_end(key)
        self.received += 1
        return True

    def records(self, payload) -> tuple[list[tuple[int, int, int, bytes]], bool]:
        """Split an ``ext["map"]`` payload into (source, tile, version, bytes) records; the
        flag is False if it is malformed (the records before the fault are returned: each
        record is self-contained)."""
        if not isinstance(payload, (bytes, bytearray)):
            return [], False
        data, k, out = bytes(payload), 0, []
        while k < len(data):
            if k + HEADER.size > len(data):
                return out, False
            src, t, ver = HEADER.unpack_from(data, k)
            k += HEADER.size
            if not 0 <= t < self.tx * self.ty:
                return out, False
            size = self._sizes[t]
            if k + size > len(data):
                return out, False
            out.append((src, t, ver, data[k:k + size]))
            k += size
        return out, True

    def receive(self, payload) -> bool:
        """A neighbour's ``ext["map"]``: concatenated header+tile records. False if malformed
        (records before the fault are kept: each record is self-contained)."""
        records, ok = self.records(payload)
        for rec in records:
            self.apply(*rec)
        if not ok:
            self.rejected += 1
        return ok

    # -- sending ----------------------------------------------------------------------------
    def _snapshot_own(self, now: float) -> None:
        for t, since in list(self.own_dirty.items()):
            if now - self.own_sent_t.get(t, -1e9) < OWN_EVERY_S:
                continue
            rs, cs = self.tile_slice(t)
            ver = self.own_ver.get(t, 0) + 1
            self.own_ver[t] = ver
            key = (self.me, t)
            if key not in self.tiles:
                self.rr.append(key)
                self.sources.add(self.me)
            self.tiles[key] = (ver, quantize(self.own.L[rs, cs]))
            self.outbox[key] = True
            self.outbox.move_to_end(key, last=False)     # own news first
            self.own_sent_t[t] = now
            del self.own_dirty[t]

    def outgoing(self, now: float) -> bytes:
        """Records for this broadcast, at most ``budget`` bytes: new own tiles, then news
        heard from others, then a round-robin refresh of everything known (for agents that
        missed it: loss, late arrival)."""
        self._snapshot_own(now)
        out, used = [], 0
        while self.outbox:
            key = next(iter(self.outbox))
            rec = self._record(key)
            if used + len(rec) > self.budget and out:
                break
            self.outbox.popitem(last=False)
            out.append(rec)
            used += len(rec)
        if not out and self.rr:
            for _ in range(len(self.rr)):
                key = self.rr[self.rr_k % len(self.rr)]
                self.rr_k += 1
                rec = self._record(key)
                if used + len(rec) > self.budget and out:
                    break
                out.append(rec)
                used += len(rec)
        blob = b"".join(out)
        self.bytes_sent += len(blob)
        return blob

    def _record(self, key) -> bytes:
        ver, data = self.tiles[key]
        return HEADER.pack(key[0], key[1], ver) + data

    # -- the fused map ----------------------------------------------------------------------
    def fused(self) -> np.ndarray:
        if self.robust is not None:
            return self.robust_fused()[0]
        return np.clip(self.own.L + self.others_sum, -L_CLAMP, L_CLAMP)

    def layers(self) -> dict[int, np.ndarray]:
        """Every other source's layer as heard: the newest version of each of its tiles."""
        out: dict[int, np.ndarray] = {}
        for (src, t), (_, data) in self.tiles.items():
            if src == self.me:
                continue
            layer = out.get(src)
            if layer is None:
                layer = out[src] = np.zeros((self.ny, self.nx), dtype=np.float32)
            layer[self.tile_slice(t)] = np.clip(dequantize(data, self.tile_shape(t)),
                                                -L_CLAMP, L_CLAMP)
        return out

    def robust_fused(self) -> tuple[np.ndarray, dict[int, float]]:
        """The fused map by ``agent/robust_fusion.py`` and the weight each source got."""
        return robust_fuse(self.own.L, self.layers(), self.robust or RobustParams(),
                           clamp=L_CLAMP)

    def report(self) -> dict:
        """For scoring by the world: fused map (int8 log-odds / Q), cells seen by own scans;
        with robust fusion also the weight it gave each source."""
        extra = {}
        if self.robust is not None:
            f, weights = self.robust_fused()
            extra = {"source_weights": {int(k): round(w, 3) for k, w in weights.items()}}
        else:
            f = self.fused()
        return {"map": {"nx": self.nx, "ny": self.ny, "cell": self.own.cell,
                        "q": Q, "fused": quantize(f),
                        "self": np.packbits(self.self_seen.ravel()).tobytes(),
                        "bytes_sent": self.bytes_sent, "received": self.received,
                        "duplicates": self.duplicates, "rejected": self.rejected,
                        "sources": len(self.sources), **extra}}
