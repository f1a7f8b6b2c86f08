"""Per-particle occupancy grids as copy-on-write tiles in one shared pool.

GMapping's cell model: each cell counts `hits` (beams that ended in it) and
`visits` (beams that crossed or ended in it) and accumulates the hit points, so
a cell's occupancy is hits / visits and its "mean hit" is a sub-cell point the
scan matcher measures distances to. Unknown cells have visits == 0.

Storage (why: 600 particles must fit and resampling must not copy maps):
- `pool`: float32 [K, 4, T, T]: K tiles of T x T cells in four planes: hits,
  visits, and the sums of the hit offsets (x, y) from the cell centre. Planes,
  not a cell's four numbers side by side, because tracing a ray through free
  space touches only the visits plane, and each particle's tiles come from
  memory, not cache (600 particles: ~125 MB a scan): 16 cells' visits share a
  64-byte line instead of 4. Measured at 600 particles (same poses and weights,
  bit for bit): integration 0.74-0.81 of its time on one thread, its writing
  pass 0.58 on two; the matcher unchanged (it reads hits and sums only of the
  few usable cells, from cache). BENCHMARKS.md, "Map tiles in planes".
- `tables`: int32 [N, nty, ntx]: for particle p, the pool index of each tile of its
  map, or -1 where it has none (never observed).
- `refcount`: int32 [K]: how many table entries point at each tile.
- `bits`: int64 [K, T, 2, W] (W = ceil(T / 64) words per row): per tile row, one
  bit per cell saying "occupied" (hits > FULLNESS * visits, plane OCC) and
  "blocks a beam" (hits >= FULLNESS * visits, plane BLK), kept in step with the
  counts by every write. Why: the scan matcher's window test then reads a few
  words that stay in L1 cache instead of the counts of every window cell (the
  profile showed those dependent loads and branches as most of its time); the
  bits add 3 % to a 32-cell tile.
Resampling copies only the tables (a few kB per particle) and recounts
references; a particle that writes into a tile shared with others first copies
that one tile (copy on write), so only the tiles a scan touches are duplicated
(GMapping's HierarchicalArray2D does the same with its patches). Freed tiles
go to a free list; the pool grows by doubling. The grid grows (tables padded
with -1, origin moved by whole tiles) when a scan reaches beyond it.

No-returns (0, NaN, inf, < min or >= max range; see `cslam.scan`) clear and mark
nothing. Returns beyond the usable range `max_urange_m` clear the cells up to
that range and mark none, as GMapping does.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import njit, prange

from cslam.config import GridConfig
from cslam.maps import OccupancyMap

HITS, VISITS, SUMX, SUMY = 0, 1, 2, 3
FULLNESS = 0.1  # GMapping's m_fullnessThreshold: occupied when hits > FULLNESS * visits
OCC, BLK = 0, 1  # planes of TiledGrids.bits
CLAIM_CHUNK_ENTRIES = 1 << 18  # tile-list entries per chunk of the parallel integration (4 MB)


def words_per_row(tile_cells: int) -> int:
    """64-bit words holding one tile row of cell bits."""
    return max(1, (int(tile_cells) + 63) // 64)


def cell_bits(pool: np.ndarray) -> np.ndarray:
    """The OCC / BLK bits (int64 [K, T, 2, W]) of every cell of a pool of counts, from scratch.

    Args:
        pool: float32 [K, 4, T, T] tiles of counts.
    Returns:
        What `TiledGrids.bits` holds for that pool (the integration keeps it so cell by cell).
    """
    k, t = pool.shape[0], pool.shape[2]
    v = pool[:, VISITS].astype(np.float64)
    h = pool[:, HITS].astype(np.float64)
    planes = np.stack([(v > 0) & (h > FULLNESS * v), (v > 0) & (h >= FULLNESS * v)], axis=2)  # [K, T, 2, T]
    n_w = words_per_row(t)
    padded = np.zeros((k, t, 2, 64 * n_w), dtype=np.uint64)
    padded[..., :t] = planes
    weights = np.left_shift(np.uint64(1), np.arange(64, dtype=np.uint64))
    words = (padded.reshape(k, t, 2, n_w, 64) * weights).sum(axis=-1, dtype=np.uint64)
    return words.view(np.int64)


@njit(cache=True, inline="always")
def _set_bits(pool, bits, k, y, x):
    """Recompute the OCC / BLK bits of cell (y, x) of tile k from its counts."""
    v = pool[k, VISITS, y, x]
    h = pool[k, HITS, y, x]
    w = x >> 6
    b = np.int64(1) << (x & 63)
    # Same expressions as the matcher's cell tests (counts are whole numbers, so exact).
    if v > 0.0 and h > FULLNESS * v:
        bits[k, y, OCC, w] |= b
    else:
        bits[k, y, OCC, w] &= ~b
    if v > 0.0 and h >= FULLNESS * v:
        bits[k, y, BLK, w] |= b
    else:
        bits[k, y, BLK, w] &= ~b


@njit(cache=True, inline="always")
def tile_of(table, shift, ix, iy):
    """Pool index of the tile holding cell (ix, iy) in one particle's map; -1 if none."""
    ty = iy >> shift
    tx = ix >> shift
    if iy < 0 or ix < 0 or ty >= table.shape[0] or tx >= table.shape[1]:
        return -1
    return table[ty, tx]


@njit(cache=True)
def _grow_pool(pool, bits, refcount, free_stack, n_free, need):
    k_old = pool.shape[0]
    k_new = max(2 * k_old, k_old + need)
    new_pool = np.empty((k_new, pool.shape[1], pool.shape[2], pool.shape[3]), dtype=pool.dtype)
    new_pool[:k_old] = pool
    new_bits = np.empty((k_new, bits.shape[1], bits.shape[2], bits.shape[3]), dtype=bits.dtype)
    new_bits[:k_old] = bits
    new_ref = np.zeros(k_new, dtype=refcount.dtype)
    new_ref[:k_old] = refcount
    new_free = np.empty(k_new, dtype=free_stack.dtype)
    new_free[:n_free] = free_stack[:n_free]
    for i in range(k_new - 1, k_old - 1, -1):
        new_free[n_free] = i
        n_free += 1
    return new_pool, new_bits, new_ref, new_free, n_free


@njit(cache=True, inline="always")
def _writable(pool, bits, refcount, free_stack, n_free, table, ty, tx):
    """Make tile (ty, tx) of `table` private (copy on write); returns (k, n_free)."""
    k = table[ty, tx]
    if k >= 0 and refcount[k] == 1:
        return k, n_free
    n_free -= 1
    k_new = free_stack[n_free]
    if k < 0:
        pool[k_new] = 0.0
        bits[k_new] = 0
    else:
        pool[k_new] = pool[k]
        bits[k_new] = bits[k]
        refcount[k] -= 1
    refcount[k_new] = 1
    table[ty, tx] = k_new
    return k_new, n_free


@njit(cache=True, error_model="numpy", inline="always")
def _end_points(lx, ly, lth, ranges, cosb, sinb, urange, ex, ey):
    """Beam end points (clipped to `urange`) into ex, ey; returns their bounding box with the laser."""
    c, s = np.cos(lth), np.sin(lth)
    xmin, xmax, ymin, ymax = lx, lx, ly, ly
    for b in range(ranges.shape[0]):
        r = min(ranges[b], urange)
        dx = cosb[b] * c - sinb[b] * s
        dy = cosb[b] * s + sinb[b] * c
        ex[b] = lx + r * dx
        ey[b] = ly + r * dy
        xmin = min(xmin, ex[b])
        xmax = max(xmax, ex[b])
        ymin = min(ymin, ey[b])
        ymax = max(ymax, ey[b])
    return xmin, xmax, ymin, ymax


@njit(cache=True, error_model="numpy", inline="always")
def _tiles_needed(xmin, xmax, ymin, ymax, shift, ox, oy, res):
    """Upper bound of the tiles a scan can make private: those of its bounding box."""
    tx0 = int(np.floor((xmin - ox) / res)) >> shift
    tx1 = int(np.floor((xmax - ox) / res)) >> shift
    ty0 = int(np.floor((ymin - oy) / res)) >> shift
    ty1 = int(np.floor((ymax - oy) / res)) >> shift
    return (tx1 - tx0 + 1) * (ty1 - ty0 + 1)


@njit(cache=True, error_model="numpy", inline="always")
def _trace(pool, bits, refcount, free_stack, n_free, table, shift, ox, oy, res, lx, ly, ex, ey, ranges, urange):
    """Bresenham every beam of one particle's scan; returns the free count.

    Each tile a ray enters is made private (`_writable`, a no-op for a tile the
    particle already owns), then its counts and bits are updated.
    `_tile_visits` walks the same cells and lists those `_writable` calls.
    `_writable` is called only when the tile needs a copy: inlined by numba, each
    call increments and decrements the reference counts of the five arrays it
    takes (atomic), and calling it at every tile a ray enters made integration
    1.2-1.3 times as long (measured in one process against this code: same maps
    bit for bit; BENCHMARKS.md).
    """
    mask = (1 << shift) - 1
    x0 = int(np.floor((lx - ox) / res))
    y0 = int(np.floor((ly - oy) / res))
    for b in range(ranges.shape[0]):
        x1 = int(np.floor((ex[b] - ox) / res))
        y1 = int(np.floor((ey[b] - oy) / res))
        hit = ranges[b] < urange
        # Bresenham from (x0, y0) to (x1, y1); the end cell handled after.
        adx = abs(x1 - x0)
        ady = -abs(y1 - y0)
        sx = 1 if x0 < x1 else -1
        sy = 1 if y0 < y1 else -1
        err = adx + ady
        x, y = x0, y0
        last_t = -1
        k = -1
        while x != x1 or y != y1:
            t_id = (y >> shift) * 65536 + (x >> shift)
            if t_id != last_t:  # a tile made private stays private for this particle
                k = table[y >> shift, x >> shift]
                if k < 0 or refcount[k] != 1:  # called only to copy: see the docstring
                    k, n_free = _writable(pool, bits, refcount, free_stack, n_free, table, y >> shift, x >> shift)
                last_t = t_id
            cy = y & mask
            cx = x & mask
            # Unsigned indices (all >= 0 here): no negative-index wrap-around code.
            uk, ucy, ucx = np.uint64(k), np.uint64(cy), np.uint64(cx)
            pool[uk, VISITS, ucy, ucx] += 1.0
            # One more visit, no hit: the bits can only clear, and only a set BLK
            # bit (BLK includes OCC) can change.
            if (bits[uk, ucy, BLK, np.uint64(cx >> 6)] >> (cx & 63)) & 1:
                _set_bits(pool, bits, k, cy, cx)
            e2 = 2 * err
            if e2 >= ady:
                err += ady
                x += sx
            if e2 <= adx:
                err += adx
                y += sy
        if hit:
            k = table[y1 >> shift, x1 >> shift]
            if k < 0 or refcount[k] != 1:
                k, n_free = _writable(pool, bits, refcount, free_stack, n_free, table, y1 >> shift, x1 >> shift)
            cy = y1 & mask
            cx = x1 & mask
            pool[k, HITS, cy, cx] += 1.0
            pool[k, VISITS, cy, cx] += 1.0
            pool[k, SUMX, cy, cx] += ex[b] - (ox + (x1 + 0.5) * res)
            pool[k, SUMY, cy, cx] += ey[b] - (oy + (y1 + 0.5) * res)
            _set_bits(pool, bits, k, cy, cx)
    return n_free


@njit(cache=True, error_model="numpy", inline="always")
def _tile_visits(shift, ox, oy, res, lx, ly, ex, ey, ranges, urange, ty0, tx0, ntx, seen, out_ty, out_tx):
    """The tiles `_trace` calls `_writable` on for this scan, each the first time, in its order.

    Only first calls matter: after one the tile is the particle's own and the
    rest do nothing. `seen` (False, one per tile of the scan's bounding box, whose
    first tile is (ty0, tx0), ntx wide) marks them. The same Bresenham walk as
    `_trace`, kept step for step (the parallel integration's equality test
    compares the two paths); it reads nothing shared. Returns the count in out_*.
    """
    x0 = int(np.floor((lx - ox) / res))
    y0 = int(np.floor((ly - oy) / res))
    n = 0
    for b in range(ranges.shape[0]):
        x1 = int(np.floor((ex[b] - ox) / res))
        y1 = int(np.floor((ey[b] - oy) / res))
        adx = abs(x1 - x0)
        ady = -abs(y1 - y0)
        sx = 1 if x0 < x1 else -1
        sy = 1 if y0 < y1 else -1
        err = adx + ady
        x, y = x0, y0
        last_t = -1
        while x != x1 or y != y1:
            t_id = (y >> shift) * 65536 + (x >> shift)
            if t_id != last_t:
                last_t = t_id
                i = ((y >> shift) - ty0) * ntx + (x >> shift) - tx0
                if not seen[i]:
                    seen[i] = True
                    out_ty[n] = y >> shift
                    out_tx[n] = x >> shift
                    n += 1
            e2 = 2 * err
            if e2 >= ady:
                err += ady
                x += sx
            if e2 <= adx:
                err += adx
                y += sy
        if ranges[b] < urange:
            i = ((y1 >> shift) - ty0) * ntx + (x1 >> shift) - tx0
            if not seen[i]:
                seen[i] = True
                out_ty[n] = y1 >> shift
                out_tx[n] = x1 >> shift
                n += 1
    return n


def _visits_bound(reach_m: float, res: float, shift: int) -> int:
    """Most distinct tiles one particle's scan can enter: its bounding box's, a
    square of side 2 * reach around the laser (cells from the rounding added)."""
    side = ((2 * int(np.ceil(reach_m / res)) + 4) >> shift) + 2
    return side * side


@njit(cache=True, error_model="numpy", parallel=True)
def _record_tiles(j0, shift, ox, oy, res, laser_poses, ranges, cosb, sinb, urange, vis_ty, vis_tx, counts, needs):
    """First pass of the parallel integration, in parallel: for particles j0.. j0 + len(counts) - 1,
    the tiles each will make writable (`_tile_visits`) and its pool reserve (`_tiles_needed`)."""
    nb = ranges.shape[0]
    for jj in prange(counts.shape[0]):
        j = j0 + jj
        ex = np.empty(nb)
        ey = np.empty(nb)
        lx, ly = laser_poses[j, 0], laser_poses[j, 1]
        xmin, xmax, ymin, ymax = _end_points(lx, ly, laser_poses[j, 2], ranges, cosb, sinb, urange, ex, ey)
        need = _tiles_needed(xmin, xmax, ymin, ymax, shift, ox, oy, res)
        needs[jj] = need
        tx0 = int(np.floor((xmin - ox) / res)) >> shift
        ty0 = int(np.floor((ymin - oy) / res)) >> shift
        ntx = (int(np.floor((xmax - ox) / res)) >> shift) - tx0 + 1
        seen = np.zeros(need, dtype=np.bool_)
        counts[jj] = _tile_visits(shift, ox, oy, res, lx, ly, ex, ey, ranges, urange, ty0, tx0, ntx, seen,
                                  vis_ty[jj], vis_tx[jj])


@njit(cache=True, error_model="numpy")
def _claim_recorded(pool, bits, refcount, free_stack, n_free, tables, particles, j0, vis_ty, vis_tx, counts, needs,
                    copy_src, copy_dst):
    """Replay the recorded `_writable` calls one particle after another (the pool
    grown where `_integrate` would grow it): the same tables, reference counts and
    pool indices as tracing serially. The tile copies themselves (the replay's
    main cost) are only listed, source (-1: a new, empty tile) and destination,
    for `_apply_copies`: a source is a tile that existed before this scan, and no
    tile is written before the writing pass, so copying later copies the same data.
    Returns the pool arrays, the free count and the number of copies listed."""
    n_copies = 0
    for jj in range(counts.shape[0]):
        if n_free < needs[jj]:
            pool, bits, refcount, free_stack, n_free = _grow_pool(pool, bits, refcount, free_stack, n_free, needs[jj])
        table = tables[particles[j0 + jj]]
        for i in range(counts[jj]):
            ty, tx = vis_ty[jj, i], vis_tx[jj, i]
            k = table[ty, tx]
            if k >= 0 and refcount[k] == 1:
                continue  # private already (as in `_writable`)
            n_free -= 1
            k_new = free_stack[n_free]
            copy_src[n_copies] = k
            copy_dst[n_copies] = k_new
            n_copies += 1
            if k >= 0:
                refcount[k] -= 1
            refcount[k_new] = 1
            table[ty, tx] = k_new
    return pool, bits, refcount, free_stack, n_free, n_copies


@njit(cache=True, error_model="numpy", parallel=True)
def _apply_copies(pool, bits, copy_src, copy_dst, n_copies):
    """The copies `_claim_recorded` listed, in parallel (distinct destinations)."""
    for i in prange(n_copies):
        k, k_new = copy_src[i], copy_dst[i]
        if k < 0:
            pool[k_new] = 0.0
            bits[k_new] = 0
        else:
            pool[k_new] = pool[k]
            bits[k_new] = bits[k]


@njit(cache=True, error_model="numpy")
def _integrate(pool, bits, refcount, free_stack, n_free, tables, particles, shift, ox, oy, res,
               laser_poses, ranges, cosb, sinb, urange):
    """Ray-trace one scan into the maps of `particles` (Bresenham per beam), one after another.

    `ranges` holds only real returns (no-returns removed by the caller).
    Returns the (possibly regrown) pool, bits, refcount, free stack and free count.
    """
    nb = ranges.shape[0]
    ex = np.empty(nb)
    ey = np.empty(nb)
    for j in range(particles.shape[0]):
        lx, ly = laser_poses[j, 0], laser_poses[j, 1]
        xmin, xmax, ymin, ymax = _end_points(lx, ly, laser_poses[j, 2], ranges, cosb, sinb, urange, ex, ey)
        need = _tiles_needed(xmin, xmax, ymin, ymax, shift, ox, oy, res)
        if n_free < need:
            pool, bits, refcount, free_stack, n_free = _grow_pool(pool, bits, refcount, free_stack, n_free, need)
        n_free = _trace(pool, bits, refcount, free_stack, n_free, tables[particles[j]], shift, ox, oy, res,
                        lx, ly, ex, ey, ranges, urange)
    return pool, bits, refcount, free_stack, n_free


@njit(cache=True, error_model="numpy", parallel=True)
def _write_private(pool, bits, refcount, free_stack, n_free, tables, particles, shift, ox, oy, res,
                   laser_poses, ranges, cosb, sinb, urange):
    """Second pass of the parallel integration: every tile to be written is private already.

    Particles then write disjoint tiles, so they run in parallel (prange) with the
    counts, sums and bits of each the same as one after another.
    """
    nb = ranges.shape[0]
    for j in prange(particles.shape[0]):
        ex = np.empty(nb)
        ey = np.empty(nb)
        lx, ly = laser_poses[j, 0], laser_poses[j, 1]
        _end_points(lx, ly, laser_poses[j, 2], ranges, cosb, sinb, urange, ex, ey)
        _trace(pool, bits, refcount, free_stack, n_free, tables[particles[j]], shift, ox, oy, res,
               lx, ly, ex, ey, ranges, urange)


def returns_of(spec, ranges_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ranges, cos, sin) of the real returns of a scan (no-returns dropped)."""
    r = spec.check(ranges_m)
    ok = spec.valid_mask(r)
    return np.ascontiguousarray(r[ok]), np.ascontiguousarray(spec.cos[ok]), np.ascontiguousarray(spec.sin[ok])


class TiledGrids:
    """The maps of all particles (see module docstring).

    Args:
        config: grid parameters.
        n_particles: number of maps.
        centre_xy: world point the initial grid is centred on.
    """

    def __init__(self, config: GridConfig, n_particles: int, centre_xy=(0.0, 0.0)) -> None:
        self.config = config
        self.res = float(config.resolution_m)
        self.tile = int(config.tile_cells)
        self.shift = int(self.tile).bit_length() - 1
        tile_m = self.tile * self.res
        n_t = max(1, int(np.ceil(config.initial_size_m / tile_m)))
        self.origin = np.array([centre_xy[0] - n_t * tile_m / 2, centre_xy[1] - n_t * tile_m / 2])
        self.tables = np.full((n_particles, n_t, n_t), -1, dtype=np.int32)
        k0 = 64
        self.pool = np.zeros((k0, 4, self.tile, self.tile), dtype=np.float32)
        self.bits = np.zeros((k0, self.tile, 2, words_per_row(self.tile)), dtype=np.int64)
        self.refcount = np.zeros(k0, dtype=np.int32)
        self.free_stack = np.arange(k0 - 1, -1, -1, dtype=np.int32)
        self.n_free = k0

    @property
    def n_particles(self) -> int:
        return self.tables.shape[0]

    @property
    def shape_cells(self) -> tuple[int, int]:
        return self.tables.shape[1] * self.tile, self.tables.shape[2] * self.tile

    def ensure_covers(self, xy_min: np.ndarray, xy_max: np.ndarray, margin_m: float = 2.0) -> None:
        """Grow the grid (whole tiles) so the box [xy_min, xy_max] + margin lies inside."""
        tile_m = self.tile * self.res
        nty, ntx = self.tables.shape[1:]
        lo = np.floor((np.asarray(xy_min) - margin_m - self.origin) / tile_m).astype(int)
        hi = np.floor((np.asarray(xy_max) + margin_m - self.origin) / tile_m).astype(int)
        add_lo = np.maximum(0, -lo)
        add_hi = np.maximum(0, hi - np.array([ntx - 1, nty - 1]))
        if not (add_lo.any() or add_hi.any()):
            return
        # Grow by at least a quarter so repeated growth stays cheap.
        add_lo = np.where(add_lo > 0, np.maximum(add_lo, ntx // 4 + 1), 0)
        add_hi = np.where(add_hi > 0, np.maximum(add_hi, nty // 4 + 1), 0)
        new = np.full(
            (self.n_particles, nty + add_lo[1] + add_hi[1], ntx + add_lo[0] + add_hi[0]), -1, dtype=np.int32
        )
        new[:, add_lo[1] : add_lo[1] + nty, add_lo[0] : add_lo[0] + ntx] = self.tables
        self.tables = new
        self.origin = self.origin - add_lo * tile_m

    def integrate(self, laser_poses: np.ndarray, ranges: np.ndarray, cosb: np.ndarray, sinb: np.ndarray,
                  max_urange_m: float, particles: np.ndarray | None = None, *,
                  parallel: bool | None = None) -> None:
        """Integrate one scan (real returns only) into the maps of `particles`.

        Args:
            laser_poses: (len(particles), 3) laser poses in the world.
            ranges, cosb, sinb: returns and their beam directions in the laser frame.
            max_urange_m: usable range (longer returns clear up to it, mark nothing).
            particles: which maps (default all).
            parallel: trace the particles in parallel (numba threads): a first pass
                lists, in parallel, the tiles each particle's rays enter; those are
                made private one particle after another (table and reference-count
                updates only: a few per ray), the tile copies that needs run in
                parallel, and a second pass writes the rays in parallel. Same maps,
                same pool indices as one after another.
                None: when numba has more than one thread and there is more than one map.
        """
        if particles is None:
            particles = np.arange(self.n_particles)
        particles = np.ascontiguousarray(particles, dtype=np.int64)
        laser_poses = np.ascontiguousarray(laser_poses, dtype=np.float64).reshape(-1, 3)
        if ranges.size:
            reach = float(min(ranges.max(), max_urange_m))
            self.ensure_covers(laser_poses[:, :2].min(0) - reach, laser_poses[:, :2].max(0) + reach)
        if parallel is None:
            parallel = particles.size > 1 and numba.get_num_threads() > 1
        args = (self.shift, float(self.origin[0]), float(self.origin[1]), self.res, laser_poses,
                np.ascontiguousarray(ranges, dtype=np.float64), np.ascontiguousarray(cosb, dtype=np.float64),
                np.ascontiguousarray(sinb, dtype=np.float64), float(max_urange_m))
        if not parallel:
            self.pool, self.bits, self.refcount, self.free_stack, self.n_free = _integrate(
                self.pool, self.bits, self.refcount, self.free_stack, self.n_free, self.tables, particles, *args)
            return
        reach = float(min(ranges.max(), max_urange_m)) if ranges.size else 0.0
        bound = _visits_bound(reach, self.res, self.shift)
        # Particles in chunks, so the visit lists stay small (SICK rays cross many tiles).
        chunk = max(1, min(particles.size, CLAIM_CHUNK_ENTRIES // bound))
        vis_ty = np.empty((chunk, bound), dtype=np.int64)
        vis_tx = np.empty((chunk, bound), dtype=np.int64)
        counts = np.empty(chunk, dtype=np.int64)
        needs = np.empty(chunk, dtype=np.int64)
        for j0 in range(0, particles.size, chunk):
            m = min(chunk, particles.size - j0)
            _record_tiles(j0, *args, vis_ty, vis_tx, counts[:m], needs[:m])
            n_calls = int(counts[:m].sum())
            copy_src = np.empty(n_calls, dtype=np.int64)
            copy_dst = np.empty(n_calls, dtype=np.int64)
            self.pool, self.bits, self.refcount, self.free_stack, self.n_free, n_copies = _claim_recorded(
                self.pool, self.bits, self.refcount, self.free_stack, self.n_free, self.tables, particles, j0,
                vis_ty, vis_tx, counts[:m], needs[:m], copy_src, copy_dst)
            _apply_copies(self.pool, self.bits, copy_src, copy_dst, n_copies)
        _write_private(self.pool, self.bits, self.refcount, self.free_stack, self.n_free, self.tables, particles,
                       *args)

    def resample(self, indices: np.ndarray) -> None:
        """Particle i becomes a copy of old particle indices[i]; maps shared, not copied."""
        self.tables = self.tables[np.asarray(indices)]
        self.recount()

    def copy_maps(self, sources: np.ndarray) -> None:
        """Particle i takes particle sources[i]'s map (shared tiles, nothing copied)."""
        sources = np.asarray(sources)
        if sources.shape != (self.n_particles,):
            raise ValueError(f"copy_maps: need one source per particle ({self.n_particles}), got {sources.shape}")
        if np.array_equal(sources, np.arange(self.n_particles)):
            return
        self.tables = self.tables[sources]
        self.recount()

    def share_all_from(self, p: int) -> None:
        """Every particle takes particle p's map (used after the first scan)."""
        self.tables[:] = self.tables[p][None]
        self.recount()

    def subset(self, particles: np.ndarray) -> "_GridView":
        """A read-only view of some particles' maps (for the matcher)."""
        return _GridView(self.pool, self.tables[np.asarray(particles)], self.shift, self.origin, self.res, self.bits)

    def recount(self) -> None:
        used = self.tables[self.tables >= 0]
        self.refcount = np.bincount(used, minlength=self.pool.shape[0]).astype(np.int32)
        free = np.nonzero(self.refcount == 0)[0][::-1].astype(np.int32)
        self.free_stack = np.empty(self.pool.shape[0], dtype=np.int32)
        self.free_stack[: free.size] = free
        self.n_free = int(free.size)

    def channels(self, p: int) -> np.ndarray:
        """Dense float32 [4, ny, nx] (hits, visits, sum x, sum y) of particle p's map."""
        ny, nx = self.shape_cells
        out = np.zeros((4, ny, nx), dtype=np.float32)
        t = self.tile
        tab = self.tables[p]
        for ty, tx in zip(*np.nonzero(tab >= 0)):
            out[:, ty * t : (ty + 1) * t, tx * t : (tx + 1) * t] = self.pool[tab[ty, tx]]
        return out

    def occupancy(self, p: int) -> np.ndarray:
        """hits / visits per cell of particle p's map; -1 where unknown (GMapping's convention)."""
        ch = self.channels(p)
        occ = np.full(ch.shape[1:], -1.0, dtype=np.float32)
        seen = ch[VISITS] > 0
        occ[seen] = ch[HITS][seen] / ch[VISITS][seen]
        return occ

    def to_map(self, p: int, *, crop: bool = True) -> OccupancyMap:
        """Particle p's map as an OccupancyMap (trinary log-odds, see GridConfig)."""
        occ = self.occupancy(p)
        lo = np.zeros(occ.shape, dtype=np.float32)
        lo[occ >= 0] = self.config.log_odds_free
        lo[occ > self.config.occ_thresh] = self.config.log_odds_occ
        origin = self.origin.copy()
        if crop and (occ >= 0).any():
            iy, ix = np.nonzero(occ >= 0)
            y0, y1, x0, x1 = iy.min(), iy.max() + 1, ix.min(), ix.max() + 1
            lo = lo[y0:y1, x0:x1]
            origin = origin + np.array([x0, y0]) * self.res
        return OccupancyMap(lo, self.res, (float(origin[0]), float(origin[1])))

    # ---- checkpoints (`cslam.checkpoint`) ---------------------------------------------
    def state(self) -> dict[str, np.ndarray]:
        """Arrays that restore these maps exactly (`load_state`).

        Only the tiles in use are kept: a free tile's contents are never read
        before `_writable` overwrites it, so the rest of the pool restores as zeros.
        """
        in_use = np.flatnonzero(self.refcount > 0)
        return {
            "origin": self.origin.copy(), "tables": self.tables.copy(), "pool_tiles": np.int64(self.pool.shape[0]),
            "tile_ids": in_use, "pool": self.pool[in_use], "bits": self.bits[in_use],
            "refcount": self.refcount.copy(), "free_stack": self.free_stack.copy(), "n_free": np.int64(self.n_free),
        }

    def load_state(self, state: dict[str, np.ndarray]) -> None:
        """Take the maps `state()` saved (same grid config; shapes checked).

        Raises:
            ValueError: arrays that do not fit this grid's tiles or particle count.
        """
        k = int(state["pool_tiles"])
        ids = np.asarray(state["tile_ids"], dtype=np.int64)
        tables = np.asarray(state["tables"], dtype=np.int32)
        pool = np.zeros((k, *self.pool.shape[1:]), dtype=np.float32)
        bits = np.zeros((k, *self.bits.shape[1:]), dtype=np.int64)
        if (tables.ndim != 3 or tables.shape[0] != self.n_particles or state["pool"].shape[1:] != pool.shape[1:]
                or state["bits"].shape[1:] != bits.shape[1:] or ids.size and (ids.min() < 0 or ids.max() >= k)
                or tables.max(initial=-1) >= k):
            raise ValueError(f"grid state does not fit {self.n_particles} particles with {self.tile}-cell tiles")
        pool[ids] = state["pool"]
        bits[ids] = state["bits"]
        self.pool, self.bits, self.tables = pool, bits, tables
        self.origin = np.asarray(state["origin"], dtype=np.float64).copy()
        self.refcount = np.asarray(state["refcount"], dtype=np.int32).copy()
        self.free_stack = np.asarray(state["free_stack"], dtype=np.int32).copy()
        self.n_free = int(state["n_free"])

    def rebuild_bits(self) -> None:
        """Recompute the cell bits from the counts (for a pool written by other means)."""
        self.bits = cell_bits(self.pool)

    def memory_bytes(self) -> int:
        """Bytes held by tiles in use (counts and cell bits) plus the tables."""
        used = self.pool.shape[0] - self.n_free
        return int(used * (self.pool[0].nbytes + self.bits[0].nbytes) + self.tables.nbytes)

    def unique_tiles(self) -> int:
        return int(self.pool.shape[0] - self.n_free)


class _GridView:
    """The attributes the matcher reads, for a subset of particles."""

    def __init__(self, pool, tables, shift, origin, res, bits) -> None:
        self.pool, self.tables, self.shift, self.origin, self.res = pool, tables, shift, origin, res
        self.bits = bits
