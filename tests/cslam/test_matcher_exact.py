"""Scan matcher shortcuts (pose store, early stop, cell bits, window cache) leave GMapping's climb unchanged."""

import numpy as np
import pytest

from cslam.bench_rbpf import cast_scan, room_segments
from cslam.config import GridConfig, MatcherConfig
from cslam.grid import TiledGrids, returns_of
from cslam.matcher import EXP_CHUNK, ScanMatcher, _best_d2, _cached_d2, _exp_upper, _score_lik, _score_ordered
from cslam.motion import compose
from cslam.scan import ScanSpec

TRUE = np.array([3.1, 2.4, 0.3])
SPEC = ScanSpec.uniform(180, -np.pi / 2, np.deg2rad(1.0), 0.0, 8.0)


def _room_map(tile_cells=32, n_particles=1, n_scans=20, noise_m=0.01):
    segs = room_segments(8.0, 6.0)
    g = TiledGrids(GridConfig(resolution_m=0.05, initial_size_m=12.0, tile_cells=tile_cells), 1,
                   centre_xy=(4.013, 3.021))
    rng = np.random.default_rng(11)
    for d in rng.uniform([-0.4, -0.4, -0.2], [0.4, 0.4, 0.2], (n_scans, 3)):
        p = compose(TRUE, d)
        r = cast_scan(segs, p, SPEC.angles_rad, SPEC.max_range_m) + rng.normal(0, noise_m, SPEC.n_beams)
        g.integrate(p[None], *returns_of(SPEC, r), max_urange_m=8.0)
    g.tables = np.repeat(g.tables, n_particles, axis=0)
    g.recount()
    scan = cast_scan(segs, TRUE, SPEC.angles_rad, SPEC.max_range_m)
    return g, returns_of(SPEC, scan)


def _starts(n, seed=0):
    rng = np.random.default_rng(seed)
    return TRUE + rng.normal(0, [0.08, 0.08, 0.04], (n, 3))


def _reference_climb(m, g, start, r, c, s):
    """GMapping's hill climber in plain Python, every candidate scored by `likelihood`."""
    cfg = m.config
    view = g.subset(np.zeros(1, dtype=int))

    def score(p):
        return float(m.likelihood(view, np.asarray(p, dtype=np.float64)[None], r, c, s)[0][0])

    pose = np.array(start, dtype=np.float64)
    cur, n_ev = score(pose), 1
    ld, ad, refinement, best, came, rounds = cfg.lstep, cfg.astep, 0, -1.0, -1, 0
    moves = np.array([[1, 0, 0], [-1, 0, 0], [0, -1, 0], [0, 1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64)
    while True:
        if best >= cur:
            refinement += 1
            ld *= 0.5
            ad *= 0.5
            came = -1
        best = cur
        nxt, moved = pose, -1
        for k in range(6):
            if k == came:
                continue
            cand = pose + moves[k] * np.array([ld, ld, ad])
            sc = score(cand)
            n_ev += 1
            if sc > cur:
                cur, nxt, moved = sc, cand, k
        pose = nxt
        came = moved ^ 1 if moved >= 0 else -1
        rounds += 1
        if not (cur > best or refinement < cfg.iterations) or rounds >= 200:
            return pose, cur, n_ev


def test_climb_matches_plain_gmapping_climb():
    # The compiled climb (pose store, early stop, bit window) follows the plain one
    # move for move: same optimum, same number of visited poses.
    g, (r, c, s) = _room_map(n_particles=4)
    m = ScanMatcher(MatcherConfig(max_urange_m=8.0))
    starts = _starts(4)
    res = m.match(g, starts, r, c, s)
    for p in range(4):
        pose, score, n_ev = _reference_climb(m, g, starts[p], r, c, s)
        assert np.allclose(res.poses[p, :2], pose[:2], atol=1e-12)
        assert abs(res.poses[p, 2] - pose[2]) < 1e-12
        assert res.score[p] == pytest.approx(score, rel=1e-12)
        assert res.n_evals[p] == n_ev


def test_fit_off_gives_the_same_optimum_with_fewer_poses_scored():
    g, (r, c, s) = _room_map(n_particles=6)
    m = ScanMatcher(MatcherConfig(max_urange_m=8.0))
    starts = _starts(6, seed=1)
    full = m.match(g, starts, r, c, s, fit=True)
    fast = m.match(g, starts, r, c, s, fit=False)
    # Bit for bit: the early stop only drops candidates that cannot win.
    assert np.array_equal(full.poses, fast.poses)
    assert np.array_equal(full.score, fast.score) and np.array_equal(full.log_lik, fast.log_lik)
    assert np.array_equal(full.n_evals, fast.n_evals)
    # Revisited poses are not scored again.
    assert np.all(full.n_scored <= full.n_evals) and full.n_scored.sum() < full.n_evals.sum()
    assert np.array_equal(full.n_scored, fast.n_scored)
    # No fit: mean is the optimum and cov is NaN; with the fit both are proper.
    assert np.array_equal(fast.mean, fast.poses) and np.isnan(fast.cov).all()
    assert np.isfinite(full.cov).all() and np.all(np.linalg.eigvalsh(full.cov) > -1e-12)


@pytest.mark.parametrize("free_cell_test, prior_weight", [(False, 0.0), (True, 4.0)])
def test_climb_weight_is_the_optimum_s_own_score_bit_for_bit(free_cell_test, prior_weight):
    # Without the fit the optimum's score and likelihood are summed from the distances
    # the climb stored, not by scoring it again: they must be those of the climb that
    # scores every candidate in beam order (the fit's), bit for bit.
    g, (r, c, s) = _room_map(n_particles=8)
    m = ScanMatcher(MatcherConfig(max_urange_m=8.0, free_cell_test=free_cell_test, odom_prior_weight=prior_weight))
    starts = _starts(8, seed=3)
    pred = {"prediction": TRUE + np.zeros((8, 3)), "prediction_std": np.array([0.05, 0.05, 0.03])}
    fast = m.match(g, starts, r, c, s, fit=False, **pred)
    full = m.match(g, starts, r, c, s, fit=True, **pred)
    assert np.all(np.abs(fast.poses - starts).max(axis=1) > 1e-3)  # every climb moved
    assert np.array_equal(fast.poses, full.poses)
    assert np.array_equal(fast.score, full.score) and np.array_equal(fast.log_lik, full.log_lik)


@pytest.mark.parametrize("proposal, fitted", [("optimum", False), ("gaussian", True)])
def test_fit_by_default_only_for_the_gaussian_proposal(proposal, fitted):
    g, (r, c, s) = _room_map(n_particles=2)
    res = ScanMatcher(MatcherConfig(max_urange_m=8.0, proposal=proposal)).match(g, _starts(2), r, c, s)
    assert np.isfinite(res.cov).all() == fitted


def _stops_only_below_the_cut(score_at, score: float) -> int:
    """Scores a pose at cuts around its full `score` (`score_at(cut)` -> (score, complete));
    a stop must be below the cut, a complete score the uncut one. Returns the stops.

    A stopped score is partial (`_score_lik`) or an upper bound of the partial
    score (`_score_ordered`); either way it is below the cut."""
    full = score_at(-np.inf)[0]
    stopped = 0
    for cut in (score - 1.0, score + 1e-3, score + 5.0, score + 50.0):
        sc_cut, complete = score_at(cut)
        if not complete:
            stopped += 1
            assert score < cut  # stopped: the full score is indeed below the cut
            assert sc_cut < cut
        else:
            assert sc_cut == full
    assert score_at(score - 1.0)[1]  # reachable: never stopped
    return stopped


def _kernel_args():
    """The room map's scan as the scoring kernels take it: the map's arguments
    (before the pose), the beams (ex, ey, cos, sin) and the matcher's (after them)."""
    g, (r, c, s) = _room_map()
    m = ScanMatcher(MatcherConfig(max_urange_m=8.0))
    cfg = m.config
    head = (g.pool, g.bits, g.tables[0], g.shift, float(g.origin[0]), float(g.origin[1]), g.res)
    tail = (cfg.kernel_size, cfg.free_cell_test, cfg.sigma, cfg.lsigma, cfg.null_likelihood)
    return head, m._beams(r, c, s), tail


def _window_cache(n_beams, kernel=1):
    """An empty window cache of `_score_ordered` (`_cached_d2`) for n_beams beams."""
    return (np.full((n_beams, 4), -(1 << 62), dtype=np.int64), np.empty((n_beams, (2 * kernel + 1) ** 2, 2)),
            np.zeros(n_beams, dtype=np.int64))


def test_early_stop_only_when_the_score_cannot_reach_the_cut():
    head, (ex, ey, cb, sb), tail = _kernel_args()
    rng = np.random.default_rng(4)
    stopped = 0
    pts = np.empty((9, 2))
    for pose in TRUE + rng.normal(0, [0.1, 0.1, 0.05], (40, 3)):
        args = (*head, *pose, 0.0, 0.0, 0.0, ex, ey, cb, sb, *tail, 1)
        buf = np.empty(EXP_CHUNK)
        score, lik, used = _score_lik(*args, -np.inf, buf, pts)
        assert used == ex.size and 0.0 <= score <= ex.size

        def at(cut):
            sc, _, used = _score_lik(*args, cut, buf, pts)
            assert used in (-1, ex.size)
            return sc, used >= 0

        stopped += _stops_only_below_the_cut(at, score)
    assert stopped > 20


def test_climb_order_stops_only_below_the_cut_and_else_gives_the_beam_order_sums():
    # The climb scores candidates with the beams the start pose explains worst
    # first; that may stop a candidate sooner, never one that could reach the cut.
    head, (ex, ey, cb, sb), tail = _kernel_args()
    rng = np.random.default_rng(5)
    buf, d2 = np.empty(EXP_CHUNK), np.empty(ex.size)
    start = TRUE + np.array([0.05, -0.04, 0.03])
    _score_ordered(*head, *start, 0.0, 0.0, 0.0, ex, ey, cb, sb, *tail, -np.inf, buf, d2, *_window_cache(ex.size))
    order = np.argsort(-d2, kind="mergesort")
    # one window cache for all the poses below, as a climb keeps one for its candidates
    cache = _window_cache(ex.size)
    assert np.all(np.diff(d2[order]) <= 0) and (d2 > 1e29).any()  # no-hit beams come first
    beams = tuple(np.ascontiguousarray(a[order]) for a in (ex, ey, cb, sb))
    stopped = 0
    for pose in start + rng.normal(0, [0.05, 0.05, 0.03], (40, 3)):
        score, lik, used = _score_lik(*head, *pose, 0.0, 0.0, 0.0, ex, ey, cb, sb, *tail, 1, -np.inf, buf,
                                      np.empty((9, 2)))
        sc, lk, complete = _score_ordered(*head, *pose, 0.0, 0.0, 0.0, *beams, *tail, -np.inf, buf, d2, *cache)
        assert complete and sc == pytest.approx(score, rel=1e-12, abs=1e-9)
        assert lk == pytest.approx(lik, rel=1e-12)
        stopped += _stops_only_below_the_cut(
            lambda cut: _score_ordered(*head, *pose, 0.0, 0.0, 0.0, *beams, *tail, cut, buf, d2, *cache)[::2], score)
    assert stopped > 20


def test_the_climb_s_stop_bound_is_above_exp_and_close_to_it():
    # The climb stops a candidate on a bound of its score; a bound below exp()
    # could stop a candidate that would have won.
    a = np.concatenate([np.linspace(0.0, 50.0, 200001), [1e-300, 1e-12, 700.0, 1e6]])
    ub = np.array([_exp_upper(v) for v in a])
    assert np.all(ub >= np.exp(-a)) and np.all(ub <= 1.0)
    # In the window's range (d <= 0.15 m at sigma 0.05: a <= 0.45) it is within 2e-4,
    # so it stops candidates about as soon as the exact score would.
    near = a <= 0.45
    assert np.max(ub[near] - np.exp(-a[near])) < 2e-4


@pytest.mark.parametrize("tile_cells", [8, 64, 128])
def test_tile_size_does_not_change_the_likelihood(tile_cells):
    # The bit window (one word per row up to 64 cells, two at 128) and the
    # cell-by-cell path at tile borders agree with 32-cell tiles (to float32
    # rounding: the border path takes the mean hit in float32).
    g32, (r, c, s) = _room_map(32)
    g, _ = _room_map(tile_cells)
    m = ScanMatcher(MatcherConfig(max_urange_m=8.0))
    poses = TRUE + np.random.default_rng(2).normal(0, [0.05, 0.05, 0.03], (12, 3))
    base = np.stack(m.likelihood(g32.subset(np.zeros(12, int)), poses, r, c, s))
    got = np.stack(m.likelihood(g.subset(np.zeros(12, int)), poses, r, c, s))
    np.testing.assert_allclose(got, base, rtol=1e-7, atol=1e-7)
    assert np.median(base[0]) > 0.5 * r.size  # the poses do see the walls


@pytest.mark.parametrize("tile_cells", [8, 32])
def test_a_beam_s_cached_window_gives_the_window_search_s_distance(tile_cells):
    # The climb keeps each beam's window hits and searches the window again only
    # when the beam's cell or free-cell offset changes; every distance must be
    # the search's own, bit for bit, across tile borders too (8-cell tiles).
    g, _ = _room_map(tile_cells)
    head = (g.pool, g.bits, g.tables[0], g.shift)
    ox, oy, res = float(g.origin[0]), float(g.origin[1]), g.res
    rng = np.random.default_rng(3)
    ckey, cpts, cn = _window_cache(1)
    hits = reused = 0
    for _ in range(3000):
        # end points near the room's walls, each a few mm from the one before
        # it half of the time (the same cell: the cache's case)
        if rng.random() < 0.5 or hits == 0:
            x, y = rng.choice([rng.uniform(0.0, 8.0), rng.choice([0.0, 8.0])]), rng.uniform(0.0, 6.0)
            if rng.random() < 0.5:
                x, y = rng.uniform(0.0, 8.0), rng.choice([0.0, 6.0])
            ifx, ify = rng.integers(-1, 2, 2)
        else:
            x, y = x + rng.normal(0, 0.005), y + rng.normal(0, 0.005)
        ihx, ihy = int(np.floor((x - ox) / res)), int(np.floor((y - oy) / res))
        same = (ckey[0, 0], ckey[0, 1], ckey[0, 2], ckey[0, 3]) == (ihx, ihy, ifx, ify)
        want = _best_d2(*head, ihx, ihy, int(ifx), int(ify), ox, oy, res, x, y, 1, -1, np.empty((9, 2)))
        got = _cached_d2(*head, ihx, ihy, int(ifx), int(ify), ox, oy, res, x, y, 1, -1, 0, ckey, cpts, cn)
        assert got == want
        hits += want < 1e29
        reused += same
    assert hits > 600 and reused > 600, (hits, reused)
