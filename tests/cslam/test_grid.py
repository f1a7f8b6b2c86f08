"""Occupancy grid: ray integration, no-returns, growth, copy-on-write sharing."""

import numpy as np
import pytest

import cslam.grid as grid_module
from cslam.config import GridConfig
from cslam.grid import BLK, HITS, OCC, VISITS, TiledGrids, cell_bits, returns_of
from cslam.scan import ScanSpec

RES = 0.05


def _one_beam_grid(range_m, n_particles=1, size_m=4.0):
    spec = ScanSpec(np.array([0.0]), 0.1, 5.0)
    g = TiledGrids(GridConfig(resolution_m=RES, initial_size_m=size_m), n_particles)
    r, c, s = returns_of(spec, np.array([range_m]))
    # The laser sits in the centre of a cell, beam along +x.
    x0 = g.origin[0] + 40.5 * RES
    y0 = g.origin[1] + 40.5 * RES
    g.integrate(np.array([[x0, y0, 0.0]]), r, c, s, max_urange_m=4.0, particles=np.array([0]))
    return g, x0, y0


def test_ray_marks_end_cell_occupied_and_cells_before_free():
    g, x0, y0 = _one_beam_grid(1.0)
    ch = g.channels(0)
    iy = int(np.floor((y0 - g.origin[1]) / RES))
    ix0 = int(np.floor((x0 - g.origin[0]) / RES))
    ix1 = int(np.floor((x0 + 1.0 - g.origin[0]) / RES))
    assert ix1 - ix0 == 20
    assert ch[HITS, iy, ix1] == 1 and ch[VISITS, iy, ix1] == 1  # end cell: one hit in one visit
    assert np.all(ch[VISITS, iy, ix0:ix1] == 1) and np.all(ch[HITS, iy, ix0:ix1] == 0)  # free before it
    assert ch[VISITS, iy, ix1 + 1 :].sum() == 0  # nothing beyond
    assert ch[VISITS].sum() == 21  # and nothing off the ray
    occ = g.to_map(0, crop=False)
    assert occ.occupied()[iy, ix1] and occ.free()[iy, ix1 - 1] and not occ.known()[iy, ix1 + 1]


def test_end_point_mean_is_kept_inside_the_cell():
    g, x0, y0 = _one_beam_grid(1.013)
    ch = g.channels(0)
    iy, ix = np.nonzero(ch[HITS])
    centre_x = g.origin[0] + (ix[0] + 0.5) * RES
    assert abs(centre_x + ch[2, iy[0], ix[0]] - (x0 + 1.013)) < 1e-5


@pytest.mark.parametrize("bad", [0.0, np.nan, np.inf, -1.0, 5.0, 7.0, 0.05])
def test_no_returns_clear_and_mark_nothing(bad):
    g, _, _ = _one_beam_grid(bad)
    assert g.channels(0)[VISITS].sum() == 0
    assert g.unique_tiles() == 0


def test_return_beyond_usable_range_clears_up_to_it_and_marks_nothing():
    spec = ScanSpec(np.array([0.0]), 0.1, 10.0)
    g = TiledGrids(GridConfig(resolution_m=RES, initial_size_m=4.0), 1)
    r, c, s = returns_of(spec, np.array([6.0]))
    g.integrate(np.array([[0.0125, 0.0125, 0.0]]), r, c, s, max_urange_m=3.0)
    ch = g.channels(0)
    assert ch[HITS].sum() == 0
    assert ch[VISITS].sum() == 60  # 3.0 m / 0.05 m cells, end cell excluded


def test_grid_grows_when_the_robot_leaves_it():
    spec = ScanSpec(np.array([0.0]), 0.1, 50.0)
    g = TiledGrids(GridConfig(resolution_m=RES, initial_size_m=3.2), 1)
    before = g.shape_cells
    r, c, s = returns_of(spec, np.array([10.0]))
    g.integrate(np.array([[0.0, 0.0, np.pi]]), r, c, s, max_urange_m=40.0)
    assert g.shape_cells[1] > before[1]
    pts = g.to_map(0).occupied_points()
    assert pts.shape == (1, 2) and abs(pts[0, 0] + 10.0) < RES and abs(pts[0, 1]) < RES


def test_resampled_particles_share_tiles_and_copy_only_on_write():
    g, x0, y0 = _one_beam_grid(1.0, n_particles=1)
    g2 = TiledGrids(GridConfig(resolution_m=RES, initial_size_m=4.0), 3)
    spec = ScanSpec(np.array([0.0, np.pi / 2]), 0.1, 5.0)
    r, c, s = returns_of(spec, np.array([1.0, 1.0]))
    g2.integrate(np.array([[0.0, 0.0, 0.0]]), r, c, s, 4.0, particles=np.array([0]))
    g2.share_all_from(0)
    shared = g2.unique_tiles()
    assert shared >= 1 and np.all(g2.refcount[g2.tables[0][g2.tables[0] >= 0]] == 3)
    # Particle 2 writes: only the tiles it touches are duplicated, the others keep the original.
    r1, c1, s1 = returns_of(spec, np.array([0.5, np.nan]))
    g2.integrate(np.array([[0.0, 0.0, 0.0]]), r1, c1, s1, 4.0, particles=np.array([2]))
    assert shared < g2.unique_tiles() <= 2 * shared
    assert np.array_equal(g2.channels(0), g2.channels(1))
    assert g2.channels(2)[HITS].sum() == g2.channels(0)[HITS].sum() + 1
    g2.resample(np.array([2, 2, 2]))
    assert np.array_equal(g2.channels(0), g2.channels(2))
    assert g2.unique_tiles() == shared  # the original tiles went back to the free list


def test_copy_maps_shares_tiles_without_copying():
    g, _, _ = _one_beam_grid(1.0, n_particles=3)
    used = g.unique_tiles()
    g.copy_maps(np.array([0, 0, 0]))
    assert np.array_equal(g.tables[1], g.tables[0]) and np.array_equal(g.tables[2], g.tables[0])
    assert g.unique_tiles() == used  # shared, not duplicated
    assert np.array_equal(g.channels(2), g.channels(0))
    with pytest.raises(ValueError, match="one source per particle"):
        g.copy_maps(np.array([0, 0]))


def test_cell_bits_follow_gmapping_fullness_at_the_boundary():
    # OCC: hits > 0.1 visits; BLK: hits >= 0.1 visits; unknown cells neither.
    pool = np.zeros((1, 4, 64, 64), dtype=np.float32)
    for x, (h, v) in {0: (1, 10), 1: (2, 10), 2: (0, 5), 3: (0, 0), 63: (3, 3)}.items():
        pool[0, HITS, 7, x], pool[0, VISITS, 7, x] = h, v
    bits = cell_bits(pool)
    assert bits.shape == (1, 64, 2, 1)
    occ, blk = int(bits[0, 7, OCC, 0]), int(bits[0, 7, BLK, 0])
    assert occ == 0b10 - (1 << 63) and blk == 0b11 - (1 << 63)  # bit 63 is the sign bit of int64
    assert not bits[0, :7].any() and not bits[0, 8:].any()
    wide = cell_bits(np.zeros((2, 4, 128, 128), dtype=np.float32))
    assert wide.shape == (2, 128, 2, 2)  # two 64-bit words per row


@pytest.mark.parametrize("tile_cells", [8, 32, 128])
def test_cell_bits_kept_in_step_with_counts(tile_cells):
    # Integration into shared, copied-on-write and resampled maps, with pool growth,
    # leaves every tile in use with the bits recomputed from scratch.
    spec = ScanSpec.uniform(90, -np.pi, 2 * np.pi / 90, 0.1, 6.0)
    g = TiledGrids(GridConfig(resolution_m=RES, initial_size_m=4.0, tile_cells=tile_cells), 4)
    rng = np.random.default_rng(3)
    for k in range(12):
        ranges = rng.uniform(0.2, 7.0, 90)
        ranges[rng.random(90) < 0.1] = np.nan
        poses = np.array([1.0, 0.5, 0.0]) * k * 0.1 + rng.normal(0, 0.05, (4, 3))
        g.integrate(poses, *returns_of(spec, ranges), max_urange_m=5.0)
        if k % 4 == 3:
            g.resample(rng.integers(0, 4, 4))
    used = np.unique(g.tables[g.tables >= 0])
    assert used.size > 4 and (tile_cells == 128 or g.pool.shape[0] > 64)  # small tiles: the pool grew
    assert np.array_equal(g.bits[used], cell_bits(g.pool[used]))
    assert g.bits[used].any()


@pytest.mark.parametrize("chunk_entries", [None, 1])
def test_parallel_integration_gives_the_same_maps_and_tiles(monkeypatch, chunk_entries):
    # Tiles listed in parallel, claimed one particle after another, then written in
    # parallel: the same counts, bits, tables and free list as one pass per
    # particle; also when the particles go in chunks of one.
    if chunk_entries is not None:
        monkeypatch.setattr(grid_module, "CLAIM_CHUNK_ENTRIES", chunk_entries)
    spec = ScanSpec.uniform(120, -np.pi, 2 * np.pi / 120, 0.1, 8.0)
    grids = [TiledGrids(GridConfig(resolution_m=RES, initial_size_m=4.0, tile_cells=16), 5) for _ in range(2)]
    rng = np.random.default_rng(8)
    for k in range(8):
        ranges = rng.uniform(0.3, 9.0, 120)
        poses = np.array([0.3, 0.2, 0.1]) * k + rng.normal(0, 0.05, (5, 3))
        draw = rng.integers(0, 5, 5) if k % 3 == 2 else None
        for g, parallel in zip(grids, (False, True)):
            g.integrate(poses, *returns_of(spec, ranges), max_urange_m=6.0, parallel=parallel)
            if draw is not None:
                g.resample(draw)
    a, b = grids
    assert a.pool.shape == b.pool.shape and a.pool.shape[0] > 64
    assert np.array_equal(a.tables, b.tables) and np.array_equal(a.refcount, b.refcount)
    assert a.n_free == b.n_free and np.array_equal(a.free_stack[: a.n_free], b.free_stack[: b.n_free])
    used = np.unique(a.tables[a.tables >= 0])
    assert np.array_equal(a.pool[used], b.pool[used]) and np.array_equal(a.bits[used], b.bits[used])
    assert a.pool[used, HITS].sum() > 100
