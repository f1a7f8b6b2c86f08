"""GMapping-style scan matcher and observation likelihood on each particle's own map.

Likelihood of one beam (Grisetti et al. 2007; OpenSLAM GMapping's `ScanMatcher`):
the end point is projected into the map; in a (2k+1)^2 window around its cell we
look for an occupied cell (hits/visits > 0.1) whose neighbour one free step back
along the beam is not occupied (so the beam did not pass through a wall), and take
the one whose mean hit point is nearest to the end point, at distance d. Then

    score      += exp(-d^2 / sigma)                  (for the hill climber)
    likelihood += -d^2 / lsigma   or, if none found, null_likelihood / lsigma

The free-cell test is optional (`free_cell_test`). The C++ GMapping means it but
does not run it: its step back is delta^2 x sqrt 2 (3.5 mm) and its offset is
`world2map` of a difference vector, the world origin's cell index, so the cell it
tests lies hundreds of cells away (EXPERIMENTS.md, "The free-cell test and the
heading"). Here the step back is a whole-cell offset, so for a beam that grazes a
wall it usually lands on the wall's own next cell and rejects the true match;
which beams it rejects depends on how they lie against the grid's axes, not the
wall. That makes the score rugged in heading:
in a bare corridor the climbs from the true pose scatter by 0.5-0.7 deg with the
test and by under 0.1 deg without it, and a filter in a corridor turned 1-2 deg
against the grid drifts toward the grid's axis (EXPERIMENTS.md, "The free-cell
test and the heading").

The hill climber starts at the motion-model pose, tries +/- lstep in x and y and
+/- astep in yaw, moves to the best improvement, halves the steps when none
improves, and stops after `iterations` halvings. A match whose score is below
`min_score` is refused and the odometry pose kept. Every evaluated pose and its
likelihood is kept so a Gaussian can be fitted around the optimum (the improved
proposal of Grisetti 2007).

Not in GMapping, optional (`odom_prior_weight` > 0; on in the turtlebot3 profile):
the climb maximises the score plus a pull toward each particle's odometry
prediction (a Cauchy kernel of the Mahalanobis distance under the motion model's
noise: quadratic near the prediction, nearly flat far from it), as Cartographer's
scan matcher weighs translation and rotation deltas. GMapping's score is soft
(exp(-d^2 / 0.05): 0.998 at d = 1 cm), so a direction a scan leaves unconstrained,
a corridor's axis within a 3 m usable range, is nearly flat and the climb drifts
along it; the prior holds it on the odometry. The reported score and likelihood
stay the scan's own; the Gaussian fit is of the likelihood alone.

Speed (measured, see BENCHMARKS.md; the profile showed this file at ~90 % of a
600-particle update, the window's dependent loads of every cell's counts from L2
and its branches on them the main part): the window test reads the grid's cell
bits (`TiledGrids.bits`: occupied / blocks-a-beam per cell, one word per tile row,
in L1) and visits only the usable cells; exp() is called in batches per chunk of
beams (summed in beam order); the per-beam window search is
inlined and takes one tile lookup when the window and its free-cell neighbours
lie in one tile (most beams; a window across tiles reads the same bits cell by
cell); beam end points in the laser frame are computed once
per scan. The climber does not re-score the pose it just came from nor any pose it
scored before in the same climb (bit-equal poses come back after a step halving),
and, when no Gaussian fit is asked for (the `optimum` proposal), stops scoring a
candidate once the beams left cannot lift it above the current best. Then the
candidates' beams are also taken in the order of how badly the start pose
explains them (no hit first, then the largest distance): a losing candidate falls
behind there first, so it is stopped after about a quarter as many beams (a third
of the climb's beams saved; matcher time 0.78-0.79 on LDS scans, 0.84-0.85 on SICK
scans; BENCHMARKS.md, session 15). That test runs after every beam, on an upper
bound of the score (a polynomial above exp(), no library call), and exp() runs
only for the candidates scored to the end (matcher time 0.89-0.95; BENCHMARKS.md,
session 17). Sums in that order differ from the beam-order ones by rounding
(~1e-13), which could turn a move only on a tie that close; the optimum's score
and likelihood (the particle's weight) are summed in beam order again, from the
distances its scoring stored (no second window search: 0.94-0.96 of the time on
LDS scans; BENCHMARKS.md, session 16). None of these
changes the climb's path; the window sums may differ from the cell-by-cell code
in the last bit (the compiler's fastmath reassociation), not its outcome.
A climb keeps each beam's window hits (the mean hits of its usable cells) from
the last time it searched that beam's window, keyed by the end point's cell and
free-cell offset, and searches again only when they change (`_cached_d2`): the
map is read-only during a climb, so the hits are the same, and at the finer
step sizes most candidates leave most beams in their cells. Every window search
writes its hits to memory first (`_window_hits`, then `_nearest_d2`), cached or
not, so the distances are the same bits either way (0.80-0.93 of the CPU time
of a `slam-log` run on simulated LDS logs, identical trajectories and maps;
BENCHMARKS.md, session 28).
Optionally (`climb_lskip` > 0) the climb scores only every (climb_lskip + 1)-th
beam and the optimum is then scored on the full scan (optionally polished there,
`climb_full_levels`): about 4x faster, but on aces it made the filter less robust
(see BENCHMARKS.md), so the profiles keep 0.

All loops are numba; particles are matched in parallel (prange) because the
maps are read-only here.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from cslam.config import GridConfig, MatcherConfig
from numba.cpython.unsafe.numbers import trailing_zeros

from cslam.grid import BLK, FULLNESS, HITS, OCC, SUMX, SUMY, VISITS, tile_of

FREE_CELL_RATIO = np.sqrt(2.0)  # GMapping's m_freeCellRatio
MAX_ROUNDS = 200  # bound on hill-climber rounds (each 6 evaluations)
# Slack of the early stop: far above the rounding of a sum of a few thousand terms <= 1.
CUT_MARGIN = 1e-6
EXP_CHUNK = 32  # beams per batch of exp() calls
UPPER_MARGIN = 1e-9  # slack of the stop on a score's upper bound, for the bound's own rounding
FLOOR_SHIFT = 1048576.0
FLOOR_SHIFT_I = 1048576


@njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def _window_hits(pool, bits, table, shift, ihx, ihy, ifx, ify, ox, oy, res, kernel, free_mask, pts):
    """The usable mean hits near cell (ihx, ihy): those of the occupied cells of the
    (2 kernel + 1)^2 window whose neighbour one free step back along the beam
    (offset (ifx, ify)) does not block it, written to `pts` as (x, y) rows; returns
    how many.

    `free_mask`: -1 applies the free-cell test, 0 skips it (a mask, not a branch, in the
    fast path).
    """
    mask = (1 << shift) - 1
    tile = mask + 1
    n = 0
    lx = ihx & mask
    ly = ihy & mask
    # The window, shifted by the free-cell offset, must lie in the cell's tile.
    x_lo = lx - kernel + min(ifx, 0)
    x_hi = lx + kernel + max(ifx, 0)
    y_lo = ly - kernel + min(ify, 0)
    y_hi = ly + kernel + max(ify, 0)
    if (ihx >= 0 and ihy >= 0 and x_lo >= 0 and x_hi < tile and y_lo >= 0 and y_hi < tile
            and (ihy >> shift) < table.shape[0] and (ihx >> shift) < table.shape[1]):
        # Fast path (most beams): window and free neighbours inside one tile, one table lookup.
        k = table[np.uint64(ihy >> shift), np.uint64(ihx >> shift)]
        if k < 0:
            return 0
        bx = ox + (ihx - lx + 0.5) * res  # centre of the tile's cell (0, 0)
        by = oy + (ihy - ly + 0.5) * res
        w = x_lo >> 6
        uk = np.uint64(k)
        if (x_hi >> 6) == w:
            # Which window cells are usable comes from bit words that stay in L1,
            # instead of loading the counts of every cell and its neighbour (the
            # profile's main cost); only usable cells are visited, lowest bit first.
            x0 = lx - kernel
            sh = x0 - (w << 6)
            width_mask = (np.int64(1) << (2 * kernel + 1)) - 1
            uw = np.uint64(w)
            for iy in range(ly - kernel, ly + kernel + 1):
                blk = (bits[uk, np.uint64(iy + ify), BLK, uw] >> (sh + ifx)) & free_mask
                use = (bits[uk, np.uint64(iy), OCC, uw] >> sh) & ~blk & width_mask
                while use != 0:
                    ix = x0 + trailing_zeros(use)
                    use &= use - 1
                    uy, ux = np.uint64(iy), np.uint64(ix)
                    ih = 1.0 / pool[uk, HITS, uy, ux]
                    pts[n, 0] = bx + ix * res + pool[uk, SUMX, uy, ux] * ih
                    pts[n, 1] = by + iy * res + pool[uk, SUMY, uy, ux] * ih
                    n += 1
            return n
        # Window across a word of the bits (tiles over 64 cells only): cell by cell.
        for iy in range(ly - kernel, ly + kernel + 1):
            for ix in range(lx - kernel, lx + kernel + 1):
                v = pool[k, VISITS, iy, ix]
                h = pool[k, HITS, iy, ix]
                if v <= 0.0 or h <= FULLNESS * v:
                    continue
                if free_mask != 0:
                    fv = pool[k, VISITS, iy + ify, ix + ifx]
                    if fv > 0.0 and pool[k, HITS, iy + ify, ix + ifx] >= FULLNESS * fv:
                        continue
                ih = 1.0 / h
                pts[n, 0] = bx + ix * res + pool[k, SUMX, iy, ix] * ih
                pts[n, 1] = by + iy * res + pool[k, SUMY, iy, ix] * ih
                n += 1
        return n
    nty = table.shape[0]
    ntx = table.shape[1]
    for kx in range(-kernel, kernel + 1):
        cx = ihx + kx
        if cx < 0 or (cx >> shift) >= ntx:
            continue
        for ky in range(-kernel, kernel + 1):
            cy = ihy + ky
            if cy < 0 or (cy >> shift) >= nty:
                continue
            k = table[cy >> shift, cx >> shift]
            if k < 0:
                continue
            iy = cy & mask
            ix = cx & mask
            if (bits[k, iy, OCC, ix >> 6] >> (ix & 63)) & 1 == 0:
                continue
            fx = cx + ifx
            fy = cy + ify
            kf = tile_of(table, shift, fx, fy) if free_mask != 0 else -1
            if kf >= 0:
                fix = fx & mask
                if (bits[kf, fy & mask, BLK, fix >> 6] >> (fix & 63)) & 1 != 0:
                    continue
            h = pool[k, HITS, iy, ix]
            pts[n, 0] = ox + (cx + 0.5) * res + pool[k, SUMX, iy, ix] / h
            pts[n, 1] = oy + (cy + 0.5) * res + pool[k, SUMY, iy, ix] / h
            n += 1
    return n


@njit(cache=True)
def _window_scratch(kernel):
    """Room for one window's mean hits (`_window_hits`)."""
    return np.empty(((2 * kernel + 1) ** 2, 2))


@njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def _nearest_d2(pts, n, phx, phy):
    """Squared distance from (phx, phy) to the nearest of the first n points of `pts`; 1e30 if none."""
    best = 1e30
    for j in range(n):
        dx = phx - pts[j, 0]
        dy = phy - pts[j, 1]
        d2 = dx * dx + dy * dy
        if d2 < best:
            best = d2
    return best


@njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def _best_d2(pool, bits, table, shift, ihx, ihy, ifx, ify, ox, oy, res, phx, phy, kernel, free_mask, pts):
    """Squared distance from (phx, phy) to the nearest usable mean hit near cell (ihx, ihy); 1e30 if none.

    `pts`: scratch for the window's mean hits, (2 kernel + 1)^2 rows of (x, y).
    """
    n = _window_hits(pool, bits, table, shift, ihx, ihy, ifx, ify, ox, oy, res, kernel, free_mask, pts)
    return _nearest_d2(pts, n, phx, phy)


@njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def _cached_d2(pool, bits, table, shift, ihx, ihy, ifx, ify, ox, oy, res, phx, phy, kernel, free_mask,
               b, ckey, cpts, cn):
    """`_best_d2` for beam `b` of a climb, from the mean hits its window held when the
    beam last fell on this cell and free-cell offset (the map does not change during a
    climb, so they are the same); the window is searched only on a change."""
    if not (ckey[b, 0] == ihx and ckey[b, 1] == ihy and ckey[b, 2] == ifx and ckey[b, 3] == ify):
        cn[b] = _window_hits(pool, bits, table, shift, ihx, ihy, ifx, ify, ox, oy, res, kernel, free_mask, cpts[b])
        ckey[b, 0] = ihx
        ckey[b, 1] = ihy
        ckey[b, 2] = ifx
        ckey[b, 3] = ify
    return _nearest_d2(cpts[b], cn[b], phx, phy)


@njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def _laser_at(px, py, pth, lo_x, lo_y, lo_th):
    """(x, y, cos, sin of the heading) of the laser, mounted at (lo_x, lo_y, lo_th), at robot pose (px, py, pth)."""
    c, s = np.cos(pth), np.sin(pth)
    lth = pth + lo_th
    return px + c * lo_x - s * lo_y, py + s * lo_x + c * lo_y, np.cos(lth), np.sin(lth)


@njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def _score_constants(res, free_test, sigma, lsigma, null_l):
    """(1 / res, free step in cells, free-cell mask, no-hit log-likelihood, 1 / sigma, 1 / lsigma) of a score."""
    # GMapping's free-cell ratio, in cells; with a zero step the offsets come out 0 exactly.
    free_step = 1.4142135623730951 if free_test else 0.0
    free_mask = np.int64(-1) if free_test else np.int64(0)
    return 1.0 / res, free_step, free_mask, null_l / lsigma, 1.0 / sigma, 1.0 / lsigma


@njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def _beam_cell(ox, oy, inv, lx, ly, cl, sl, bex, bey, bcb, bsb, free_step):
    """End point (phx, phy) of one beam, its cell (ihx, ihy) and free-cell offset (ifx, ify):
    end point (bex, bey) and direction (bcb, bsb) in the laser frame, the laser at
    (lx, ly) turned by (cl, sl) = cos, sin of its heading."""
    phx = lx + cl * bex - sl * bey
    phy = ly + sl * bex + cl * bey
    dx = bcb * cl - bsb * sl
    dy = bcb * sl + bsb * cl
    # Map coordinates are positive inside the grid, so int() is floor there.
    gx = (phx - ox) * inv
    gy = (phy - oy) * inv
    # floor() by truncation of a shifted value: exact for gx > -FLOOR_SHIFT, and any
    # cell further out is outside the grid either way.
    ihx = int(gx + FLOOR_SHIFT) - FLOOR_SHIFT_I
    ihy = int(gy + FLOOR_SHIFT) - FLOOR_SHIFT_I
    ifx = int(gx - free_step * dx + FLOOR_SHIFT) - FLOOR_SHIFT_I - ihx
    ify = int(gy - free_step * dy + FLOOR_SHIFT) - FLOOR_SHIFT_I - ihy
    return phx, phy, ihx, ihy, ifx, ify


@njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def _beam_d2(pool, bits, table, shift, ox, oy, res, inv, lx, ly, cl, sl, bex, bey, bcb, bsb, free_step, kernel,
             free_mask, pts):
    """`_best_d2` of one beam (`_beam_cell`'s arguments)."""
    phx, phy, ihx, ihy, ifx, ify = _beam_cell(ox, oy, inv, lx, ly, cl, sl, bex, bey, bcb, bsb, free_step)
    return _best_d2(pool, bits, table, shift, ihx, ihy, ifx, ify, ox, oy, res, phx, phy, kernel, free_mask, pts)


@njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def _tally(best, args, n_args, lik, inv_sigma, inv_lsigma, no_hit):
    """One beam's part of a score: its exp() argument queued in `args` (a hit) and its
    log-likelihood added; returns (n_args, lik)."""
    if best < 1e29:
        args[n_args] = -best * inv_sigma
        return n_args + 1, lik - best * inv_lsigma
    return n_args, lik + no_hit


@njit(cache=True, error_model="numpy")
def _add_exps(total, args, n):
    """total + exp(args[0]) + ... + exp(args[n - 1]), added in that order.

    No fastmath here: it would let the compiler split the sum into interleaved
    partial sums; the score stays the sum in beam order.
    """
    for j in range(n):
        total += np.exp(args[j])
    return total


# numba's reference counting off where it is not needed (`_score_lik`), if this
# numba has the switch (an internal option; without it the code is the same, slower).
try:
    from numba.core.cpu import CPUTargetOptions as _CpuOptions

    _NO_REFCOUNT = {"_nrt": False} if hasattr(_CpuOptions, "_nrt") else {}
except ImportError:
    _NO_REFCOUNT = {}


@njit(cache=True, fastmath=True, error_model="numpy", **_NO_REFCOUNT)
def _score_lik(pool, bits, table, shift, ox, oy, res, px, py, pth, lo_x, lo_y, lo_th,
               ex, ey, cosb, sinb, kernel, free_test, sigma, lsigma, null_l, step, cut, args, pts):
    """(score, log-likelihood, beams used) of a scan at robot pose (px, py, pth).

    `ex`, `ey` are the beam end points in the laser frame (computed once per scan),
    so a candidate pose costs one rotation per beam. Scoring stops early, returning
    beams used = -1 (and partial sums), once the score cannot reach `cut` even if
    every remaining beam scored its maximum of 1; -inf never stops. `args`: a
    buffer of EXP_CHUNK floats; `pts`: one of a window's mean hits, (2 kernel + 1)^2
    rows of (x, y).

    Compiled without numba's reference counting (it allocates nothing: the exp
    buffer comes from the caller). With it, numba's inlining of `_best_d2`
    incremented and decremented the counts of the arrays it takes at every
    beam; without, the matcher takes 0.90-0.94 of the time, with the same
    results bit for bit (BENCHMARKS.md, session 14).
    """
    lx, ly, cl, sl = _laser_at(px, py, pth, lo_x, lo_y, lo_th)
    inv, free_step, free_mask, no_hit, inv_sigma, inv_lsigma = _score_constants(res, free_test, sigma, lsigma, null_l)
    score = 0.0
    lik = 0.0
    used = 0
    n_beams = (ex.shape[0] + step - 1) // step
    # exp() is a library call that stalls the beam loop (~40 % of the time once the
    # window test was cheap): arguments are gathered per chunk of beams and
    # exponentiated in a tight loop, summed in beam order.
    b = 0
    nb = ex.shape[0]
    while b < nb:
        if score + (n_beams - used) < cut:
            return score, lik, -1
        n_args = 0
        b_end = min(b + EXP_CHUNK * step, nb)
        while b < b_end:
            best = _beam_d2(pool, bits, table, shift, ox, oy, res, inv, lx, ly, cl, sl, ex[b], ey[b], cosb[b],
                            sinb[b], free_step, kernel, free_mask, pts)
            used += 1
            b += step
            n_args, lik = _tally(best, args, n_args, lik, inv_sigma, inv_lsigma, no_hit)
        score = _add_exps(score, args, n_args)
    return score, lik, used


@njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def _exp_upper(a):
    """An upper bound of exp(-a) for a >= 0 that costs no library call: Taylor's series
    cut after its a^4 term (the remainder, -a^5 / 120 e^(-xi), is <= 0), within 2e-4
    of exp(-a) up to a = 0.45 (a window's hits at sigma 0.05); 1 past a ~ 2.8."""
    return min(1.0, 1.0 - a * (1.0 - a * (0.5 - a * (0.16666666666666666 - a * 0.041666666666666664))))


@njit(cache=True, fastmath=True, error_model="numpy", **_NO_REFCOUNT)
def _score_ordered(pool, bits, table, shift, ox, oy, res, px, py, pth, lo_x, lo_y, lo_th,
                   pex, pey, pcb, psb, kernel, free_test, sigma, lsigma, null_l, cut, args, d2_out, ckey, cpts, cn):
    """`_score_lik` of a climb candidate, the beams taken in the climb's order.

    `pex`, `pey`, `pcb`, `psb` are the (subsampled) beams in the order the climb
    chose; `ckey`, `cpts`, `cn` the climb's window cache, in that order too
    (`_cached_d2`: each beam's cell key, window hits and their count). Scoring
    stops once the score cannot reach `cut` even if every beam left scored its
    maximum of 1. With the beams the start pose explained worst first a
    losing candidate stops after about a quarter as many beams as in beam order
    (BENCHMARKS.md, session 15). The test runs after every beam on an upper bound
    of the score so far (`_exp_upper` per hit, no exp() call), so a stop is one the
    exact score would make too, sooner; exp() runs only for a candidate scored to
    the end. Its score is then the exact sum in the climb's order: it equals
    `_score_lik`'s up to rounding (about 1e-13), which can turn a move only on a
    tie that close. Each beam's squared distance goes to `d2_out` (1e30: no hit).
    Returns (score, log-likelihood, complete); when stopped, the bound and the
    partial log-likelihood.
    """
    lx, ly, cl, sl = _laser_at(px, py, pth, lo_x, lo_y, lo_th)
    inv, free_step, free_mask, no_hit, inv_sigma, inv_lsigma = _score_constants(res, free_test, sigma, lsigma, null_l)
    nb = pex.shape[0]
    upper = 0.0
    lik = 0.0
    # Slack for the bound's own rounding (a sum of a few hundred terms <= 1).
    cut_upper = cut - UPPER_MARGIN
    for k in range(nb):
        phx, phy, ihx, ihy, ifx, ify = _beam_cell(ox, oy, inv, lx, ly, cl, sl, pex[k], pey[k], pcb[k], psb[k],
                                                  free_step)
        best = _cached_d2(pool, bits, table, shift, ihx, ihy, ifx, ify, ox, oy, res, phx, phy, kernel, free_mask,
                          k, ckey, cpts, cn)
        d2_out[k] = best
        if best < 1e29:
            upper += _exp_upper(best * inv_sigma)
            lik -= best * inv_lsigma
        else:
            lik += no_hit
        if upper + (nb - k - 1) < cut_upper:
            return upper, lik, False
    score = 0.0
    n_args = 0
    for k in range(nb):
        if d2_out[k] < 1e29:
            args[n_args] = -d2_out[k] * inv_sigma
            n_args += 1
            if n_args == EXP_CHUNK:
                score = _add_exps(score, args, n_args)
                n_args = 0
    return _add_exps(score, args, n_args), lik, True


@njit(cache=True, fastmath=True, error_model="numpy", **_NO_REFCOUNT)
def _sums_in_beam_order(d2, order, sigma, lsigma, null_l, args, d2_beam):
    """(score, log-likelihood) that `_score_lik` gives a pose whose beams' squared
    distances are `d2`, stored in the climb's order (`d2[k]` is beam `order[k]`'s);
    `d2_beam` is a buffer of their size.

    The same arithmetic in the same (beam) order as `_score_lik`: the same sums, bit
    for bit, without searching the windows again.
    """
    _inv, _free_step, _free_mask, no_hit, inv_sigma, inv_lsigma = _score_constants(1.0, False, sigma, lsigma, null_l)
    nb = d2.shape[0]
    for k in range(nb):
        d2_beam[order[k]] = d2[k]
    score = 0.0
    lik = 0.0
    n_args = 0
    for b in range(nb):
        n_args, lik = _tally(d2_beam[b], args, n_args, lik, inv_sigma, inv_lsigma, no_hit)
        # exp() batches of the same beams as `_score_lik`'s: the compiler may split a
        # batch's sum, so other batches could round otherwise.
        if (b + 1) % EXP_CHUNK == 0 or b == nb - 1:
            score = _add_exps(score, args, n_args)
            n_args = 0
    return score, lik


@njit(cache=True, fastmath=True, error_model="numpy")
def _log_prior(x, y, th, prior):
    """The odometry prediction's pull on pose (x, y, th), in score units (<= 0).

    `prior` = (cx, cy, cth, cos cth, sin cth, 1/var_x, 1/var_y, 1/var_th, weight,
    k^2): the prediction and the inverse variances in its own frame (the motion
    model's noise is independent along, across and in yaw). With m^2 the squared
    Mahalanobis distance, the pull is -weight * k^2/2 * log(1 + m^2 / k^2) (Cauchy):
    about -weight * m^2 / 2 within k std, and nearly flat far beyond, so an
    odometry fault (a slipping wheel) many std off leaves the climb to the scan.
    """
    dx = x - prior[0]
    dy = y - prior[1]
    lx = prior[3] * dx + prior[4] * dy
    ly = -prior[4] * dx + prior[3] * dy
    dth = th - prior[2]
    dth = (dth + np.pi) % (2.0 * np.pi) - np.pi
    m2 = prior[5] * lx * lx + prior[6] * ly * ly + prior[7] * dth * dth
    return -0.5 * prior[8] * prior[9] * np.log1p(m2 / prior[9])


@njit(cache=True, fastmath=True, error_model="numpy")
def _climb(pool, bits, table, shift, ox, oy, res, x0, y0, th0, lo_x, lo_y, lo_th, ex, ey, cosb, sinb,
           kernel, free_test, sigma, lsigma, null_l, step, lstep, astep, iterations, ev_pose, ev_lik, ev_score, ev_full,
           n_ev0, use_cut, prior, use_prior):
    """GMapping's hill climber from (x0, y0, th0), scoring every `step`-th beam.

    Three shortcuts that leave the climb's path, optimum, score and likelihood
    unchanged: the neighbour a move came from is not scored again (its score is
    known to be lower); a pose scored before in this climb (bit for bit the same:
    after a halving, two half steps land where one full step did) takes its stored
    score; with `use_cut`, a candidate stops being scored once it cannot beat the
    current best (its stored likelihood is then partial: no Gaussian fit then), its
    beams taken worst-explained first (`_score_ordered`; the optimum's score and
    likelihood are then summed in beam order from the distances its scoring stored,
    `_sums_in_beam_order`).
    Evaluated poses go to ev_pose / ev_lik / ev_score / ev_full from index n_ev0 on.
    With `use_prior` the climb maximises score + `_log_prior` (the odometry
    prediction's pull, see `ScanMatcher.match`); without it the prior is 0.0 and
    the climb is GMapping's, bit for bit.
    Returns (x, y, th, score, lik, n_evals, n_scored) with score (of the scan alone)
    and lik over the beams used, n_evals counting from 0 (so including the n_ev0
    already stored), n_scored the poses actually scored (not taken from the store).
    """
    cx, cy, cth = x0, y0, th0
    exp_args = np.empty(EXP_CHUNK)
    if use_cut:
        # Candidates are scored in the order of the beams the start pose explains worst
        # (largest distance, no hit first): a losing candidate falls behind the best
        # there first, so the early stop fires sooner (`_score_ordered`).
        pex = np.ascontiguousarray(ex[::step])
        pey = np.ascontiguousarray(ey[::step])
        pcb = np.ascontiguousarray(cosb[::step])
        psb = np.ascontiguousarray(sinb[::step])
        d2 = np.empty(pex.shape[0])
        # each beam's window as it last fell (`_cached_d2`): keys no cell has
        ckey = np.full((pex.shape[0], 4), np.int64(-(1 << 62)))
        cpts = np.empty((pex.shape[0], (2 * kernel + 1) ** 2, 2))
        cn = np.zeros(pex.shape[0], dtype=np.int64)
        cur_s, cur_l, _ = _score_ordered(pool, bits, table, shift, ox, oy, res, cx, cy, cth, lo_x, lo_y, lo_th,
                                         pex, pey, pcb, psb, kernel, free_test, sigma, lsigma, null_l, -np.inf,
                                         exp_args, d2, ckey, cpts, cn)
        order = np.argsort(-d2, kind="mergesort")
        pex = pex[order]
        pey = pey[order]
        pcb = pcb[order]
        psb = psb[order]
        ckey = ckey[order]
        cpts = cpts[order]
        cn = cn[order]
        # The current pose's distances, in the climb's order: its beam-order sums come
        # from them at the end, without scoring it again.
        d2_cur = d2[order]
    else:
        win = _window_scratch(kernel)  # `_score_lik`'s; the early-stopped climb has its cache
        cur_s, cur_l, _ = _score_lik(pool, bits, table, shift, ox, oy, res, cx, cy, cth, lo_x, lo_y, lo_th,
                                     ex, ey, cosb, sinb, kernel, free_test, sigma, lsigma, null_l, step, -np.inf,
                                     exp_args, win)
    # `cur` is the climb's objective: the score plus the prior's pull (0.0 without it).
    cur = cur_s + (_log_prior(cx, cy, cth, prior) if use_prior else 0.0)
    n_ev = n_ev0
    ev_pose[n_ev, 0] = cx
    ev_pose[n_ev, 1] = cy
    ev_pose[n_ev, 2] = cth
    ev_lik[n_ev] = cur_l
    ev_score[n_ev] = cur_s
    ev_full[n_ev] = True
    n_ev += 1
    n_scored = 1
    best_score = -np.inf
    ld = lstep
    ad = astep
    refinement = 0
    rounds = 0
    came_from = -1
    while True:
        if best_score >= cur:
            refinement += 1
            ld *= 0.5
            ad *= 0.5
            came_from = -1
        best_score = cur
        bx, by, bth, bs, bl = cx, cy, cth, cur_s, cur_l
        moved = -1
        for m in range(6):
            if m == came_from:
                continue
            tx, ty, tth = cx, cy, cth
            if m == 0:
                tx += ld
            elif m == 1:
                tx -= ld
            elif m == 2:
                ty -= ld
            elif m == 3:
                ty += ld
            elif m == 4:
                tth += ad
            else:
                tth -= ad
            pr = _log_prior(tx, ty, tth, prior) if use_prior else 0.0
            seen = -1
            for j in range(n_ev0, n_ev):
                if ev_pose[j, 0] == tx and ev_pose[j, 1] == ty and ev_pose[j, 2] == tth:
                    seen = j
                    break
            if seen >= 0:
                sc, lk, full = ev_score[seen], ev_lik[seen], ev_full[seen]
            else:
                if use_cut:
                    # A partial score stays below `cur`, and `cur` only grows: never a move.
                    sc, lk, full = _score_ordered(pool, bits, table, shift, ox, oy, res, tx, ty, tth, lo_x, lo_y,
                                                  lo_th, pex, pey, pcb, psb, kernel, free_test, sigma, lsigma,
                                                  null_l, cur - pr - CUT_MARGIN, exp_args, d2, ckey, cpts, cn)
                else:
                    sc, lk, used = _score_lik(pool, bits, table, shift, ox, oy, res, tx, ty, tth, lo_x, lo_y,
                                              lo_th, ex, ey, cosb, sinb, kernel, free_test, sigma, lsigma, null_l,
                                              step, -np.inf, exp_args, win)
                    full = used >= 0
                n_scored += 1
            if n_ev < ev_lik.shape[0]:
                ev_pose[n_ev, 0] = tx
                ev_pose[n_ev, 1] = ty
                ev_pose[n_ev, 2] = tth
                ev_lik[n_ev] = lk
                ev_score[n_ev] = sc
                ev_full[n_ev] = full
                n_ev += 1
            if full and sc + pr > cur:
                cur = sc + pr
                bx, by, bth, bs, bl = tx, ty, tth, sc, lk
                moved = m
                if use_cut:
                    # A move is never to a pose scored before (it was below `cur` then, and
                    # `cur` only grows), so these are the distances the candidate just stored.
                    d2, d2_cur = d2_cur, d2
        cx, cy, cth, cur_s, cur_l = bx, by, bth, bs, bl
        # Moves come in opposite pairs (0, 1), (2, 3), (4, 5).
        came_from = moved ^ 1 if moved >= 0 else -1
        rounds += 1
        if not (cur > best_score or refinement < iterations) or rounds >= MAX_ROUNDS:
            break
    if use_cut:
        # The optimum's score and likelihood summed in beam order, as the climb in beam
        # order has them: the particle's weight does not depend on the climb's order.
        # (`d2`, the candidates' buffer, is free now: the sums' scratch.)
        cur_s, cur_l = _sums_in_beam_order(d2_cur, order, sigma, lsigma, null_l, exp_args, d2)
    return cx, cy, cth, cur_s, cur_l, n_ev, n_scored


@njit(cache=True, parallel=True, fastmath=True, error_model="numpy")
def _match_all(pool, bits, tables, shift, ox, oy, res, poses, lo_x, lo_y, lo_th, ex, ey, cosb, sinb,
               kernel, free_test, sigma, lsigma, null_l, step, climb_step, full_levels, lstep, astep, iterations, fit,
               priors, use_prior, out_pose, out_score, out_lik, out_mean, out_cov, out_nev, out_nscored):
    n = poses.shape[0]
    max_ev = 2 * (6 * MAX_ROUNDS + 1)
    n_full = (ex.shape[0] + step - 1) // step
    n_climb = (ex.shape[0] + climb_step - 1) // climb_step
    # Likelihoods of the coarse climb are over fewer beams; scaled to the full scan for the fit.
    lik_scale = n_full / max(n_climb, 1)
    coarse = climb_step != step
    # Coarse climb on the beam subsample over the first step sizes, then the last
    # `full_levels` step sizes on the full scan: same step schedule as one climb.
    it_coarse = max(iterations - full_levels, 0)
    fine = 0.5 ** (it_coarse + 1)
    # Without the Gaussian fit only the moves matter, so hopeless candidates may stop early.
    use_cut = not fit
    for p in prange(n):
        ev_pose = np.empty((max_ev, 3))
        ev_lik = np.empty(max_ev)
        ev_score = np.empty(max_ev)
        ev_full = np.empty(max_ev, dtype=np.bool_)
        x, y, th = poses[p, 0], poses[p, 1], poses[p, 2]
        n_ev = 0
        if coarse:
            # The coarse score sums fewer beams: the prior is scaled with it, keeping their balance.
            prior_coarse = priors[p].copy()
            prior_coarse[8] *= n_climb / n_full
            x, y, th, sc, lk, n_ev, n_sc = _climb(pool, bits, tables[p], shift, ox, oy, res, x, y, th, lo_x, lo_y,
                                                  lo_th, ex, ey, cosb, sinb, kernel, free_test, sigma, lsigma, null_l,
                                                  climb_step, lstep, astep, it_coarse, ev_pose, ev_lik, ev_score,
                                                  ev_full, 0, use_cut, prior_coarse, use_prior)
            for j in range(n_ev):
                ev_lik[j] *= lik_scale
            if full_levels > 0:
                x, y, th, sc, lk, n_ev, n_sc2 = _climb(pool, bits, tables[p], shift, ox, oy, res, x, y, th, lo_x,
                                                       lo_y, lo_th, ex, ey, cosb, sinb, kernel, free_test, sigma,
                                                       lsigma, null_l, step, lstep * fine, astep * fine,
                                                       iterations - it_coarse - 1, ev_pose, ev_lik, ev_score, ev_full,
                                                       n_ev, use_cut, priors[p], use_prior)
                n_sc += n_sc2
            else:
                # The weight and the min_score test use the full scan at the optimum.
                sc, lk, _ = _score_lik(pool, bits, tables[p], shift, ox, oy, res, x, y, th, lo_x, lo_y, lo_th,
                                       ex, ey, cosb, sinb, kernel, free_test, sigma, lsigma, null_l, step, -np.inf,
                                       np.empty(EXP_CHUNK), _window_scratch(kernel))
                n_sc += 1
        else:
            x, y, th, sc, lk, n_ev, n_sc = _climb(pool, bits, tables[p], shift, ox, oy, res, x, y, th, lo_x, lo_y,
                                                  lo_th, ex, ey, cosb, sinb, kernel, free_test, sigma, lsigma, null_l,
                                                  step, lstep, astep, iterations, ev_pose, ev_lik, ev_score, ev_full,
                                                  0, use_cut, priors[p], use_prior)
        out_nscored[p] = n_sc
        out_pose[p, 0] = x
        out_pose[p, 1] = y
        out_pose[p, 2] = th
        out_score[p] = sc
        out_lik[p] = lk
        out_nev[p] = n_ev
        if not fit:
            out_mean[p, 0] = x
            out_mean[p, 1] = y
            out_mean[p, 2] = th
            for a in range(3):
                for b in range(3):
                    out_cov[p, a, b] = np.nan
            continue
        # Gaussian fit of the likelihood over the evaluated poses (angles relative to the optimum).
        lmax = ev_lik[0]
        for j in range(n_ev):
            lmax = max(lmax, ev_lik[j])
        wsum = 0.0
        m0 = 0.0
        m1 = 0.0
        m2 = 0.0
        for j in range(n_ev):
            w = np.exp(ev_lik[j] - lmax)
            wsum += w
            m0 += w * ev_pose[j, 0]
            m1 += w * ev_pose[j, 1]
            m2 += w * (ev_pose[j, 2] - th)
        m0 /= wsum
        m1 /= wsum
        m2 /= wsum
        out_mean[p, 0] = m0
        out_mean[p, 1] = m1
        out_mean[p, 2] = th + m2
        for a in range(3):
            for b in range(3):
                out_cov[p, a, b] = 0.0
        for j in range(n_ev):
            w = np.exp(ev_lik[j] - lmax) / wsum
            d0 = ev_pose[j, 0] - m0
            d1 = ev_pose[j, 1] - m1
            d2 = ev_pose[j, 2] - th - m2
            out_cov[p, 0, 0] += w * d0 * d0
            out_cov[p, 0, 1] += w * d0 * d1
            out_cov[p, 0, 2] += w * d0 * d2
            out_cov[p, 1, 1] += w * d1 * d1
            out_cov[p, 1, 2] += w * d1 * d2
            out_cov[p, 2, 2] += w * d2 * d2
        out_cov[p, 1, 0] = out_cov[p, 0, 1]
        out_cov[p, 2, 0] = out_cov[p, 0, 2]
        out_cov[p, 2, 1] = out_cov[p, 1, 2]


@njit(cache=True, parallel=True, fastmath=True, error_model="numpy")
def _lik_all(pool, bits, tables, shift, ox, oy, res, poses, lo_x, lo_y, lo_th, ex, ey, cosb, sinb,
             kernel, free_test, sigma, lsigma, null_l, step, out_score, out_lik):
    for p in prange(poses.shape[0]):
        sc, lk, _ = _score_lik(pool, bits, tables[p], shift, ox, oy, res, poses[p, 0], poses[p, 1], poses[p, 2],
                               lo_x, lo_y, lo_th, ex, ey, cosb, sinb, kernel, free_test, sigma, lsigma, null_l, step,
                               -np.inf, np.empty(EXP_CHUNK), _window_scratch(kernel))
        out_score[p] = sc
        out_lik[p] = lk


def _check_poses(grids, poses: np.ndarray) -> None:
    if poses.ndim != 2 or poses.shape[1] != 3 or poses.shape[0] != grids.tables.shape[0]:
        raise ValueError(f"matcher: need one (3,) pose per map: {grids.tables.shape[0]} maps, poses {poses.shape}")
    if not np.isfinite(poses).all():
        raise ValueError("matcher: poses must be finite")


class MatchResult:
    """Per-particle results of one matching pass (arrays over particles).

    `mean` / `cov` are the Gaussian fit when the match was asked for it (else the
    optimum and NaN); `n_evals` counts the poses the climb visited (GMapping's
    count), `n_scored` those actually scored (the rest were known from before).
    """

    def __init__(self, n: int) -> None:
        self.poses = np.empty((n, 3))
        self.score = np.empty(n)
        self.log_lik = np.empty(n)
        self.mean = np.empty((n, 3))
        self.cov = np.empty((n, 3, 3))
        self.n_evals = np.empty(n, dtype=np.int64)
        self.n_scored = np.empty(n, dtype=np.int64)


class ScanMatcher:
    """Scan matching and likelihood of a scan against each particle's map.

    Args:
        config: matcher parameters.
        grid_config: for the resolution (used only for checks).
    """

    def __init__(self, config: MatcherConfig, grid_config: GridConfig | None = None) -> None:
        self.config = config

    def _beams(self, ranges, cosb, sinb):
        # The matcher uses only returns within the usable range (GMapping's m_usableRange).
        # End points in the laser frame are computed once per scan, not once per candidate pose.
        keep = ranges < self.config.max_urange_m
        r = np.asarray(ranges, dtype=np.float64)[keep]
        cb = np.ascontiguousarray(cosb[keep], dtype=np.float64)
        sb = np.ascontiguousarray(sinb[keep], dtype=np.float64)
        return np.ascontiguousarray(r * cb), np.ascontiguousarray(r * sb), cb, sb

    def match(self, grids, poses: np.ndarray, ranges: np.ndarray, cosb: np.ndarray, sinb: np.ndarray,
              laser_offset=(0.0, 0.0, 0.0), *, fit: bool | None = None, prediction: np.ndarray | None = None,
              prediction_std: np.ndarray | None = None) -> MatchResult:
        """Hill-climb every particle's pose in its own map.

        Args:
            grids: the TiledGrids holding every particle's map.
            poses: (N, 3) start poses (motion-model samples).
            ranges, cosb, sinb: real returns of the scan and their beam directions.
            laser_offset: laser pose in the robot frame.
            fit: fit the Gaussian around the optimum (mean, cov); None: only when the
                proposal samples from it (`proposal: gaussian`). Without the fit the
                climb skips candidates that cannot win: same optimum, score and
                likelihood, less work.
            prediction: (N, 3) each particle's odometry prediction (its pose at the last
                processed scan composed with the odometry since); with
                `odom_prior_weight` > 0 the climb maximises score plus a robust
                (Cauchy) pull toward it, about -weight / 2 * Mahalanobis^2 within
                `odom_prior_kernel_std` std (`_log_prior`), so a direction the scan
                does not constrain (a corridor's axis) follows the odometry instead
                of drifting.
            prediction_std: (3,) std of the prediction along, across and in yaw (the
                motion model's, floored by `odom_prior_min_std_m` / `_rad`).
        Returns:
            MatchResult with the optimum, its score and log-likelihood, and the Gaussian fit.
        """
        c = self.config
        _check_poses(grids, poses)
        ex, ey, cb, sb = self._beams(ranges, cosb, sinb)
        n = poses.shape[0]
        res = MatchResult(n)
        step = c.lskip + 1
        climb_step = max(c.lskip, c.climb_lskip) + 1
        if fit is None:
            fit = c.proposal == "gaussian"
        use_prior = c.odom_prior_weight > 0.0 and prediction is not None
        priors = np.zeros((n, 10))
        if use_prior:
            pred = np.asarray(prediction, dtype=np.float64)
            std = np.maximum(np.asarray(prediction_std, dtype=np.float64),
                             [c.odom_prior_min_std_m, c.odom_prior_min_std_m, c.odom_prior_min_std_rad])
            priors[:, :3] = pred
            priors[:, 3] = np.cos(pred[:, 2])
            priors[:, 4] = np.sin(pred[:, 2])
            priors[:, 5:8] = 1.0 / std ** 2
            priors[:, 8] = c.odom_prior_weight
            priors[:, 9] = c.odom_prior_kernel_std ** 2
        _match_all(grids.pool, grids.bits, grids.tables, grids.shift, float(grids.origin[0]), float(grids.origin[1]),
                   grids.res, np.ascontiguousarray(poses, dtype=np.float64), *map(float, laser_offset), ex, ey, cb, sb,
                   c.kernel_size, c.free_cell_test, c.sigma, c.lsigma, c.null_likelihood, step, climb_step,
                   c.climb_full_levels, c.lstep, c.astep, c.iterations, bool(fit), priors, use_prior, res.poses,
                   res.score, res.log_lik, res.mean, res.cov, res.n_evals, res.n_scored)
        res.poses[:, 2] = (res.poses[:, 2] + np.pi) % (2 * np.pi) - np.pi
        res.mean[:, 2] = (res.mean[:, 2] + np.pi) % (2 * np.pi) - np.pi
        return res

    def likelihood(self, grids, poses: np.ndarray, ranges: np.ndarray, cosb: np.ndarray, sinb: np.ndarray,
                   laser_offset=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
        """(score, log-likelihood) of the scan at each particle's pose, no search."""
        c = self.config
        _check_poses(grids, poses)
        ex, ey, cb, sb = self._beams(ranges, cosb, sinb)
        n = poses.shape[0]
        score = np.empty(n)
        lik = np.empty(n)
        _lik_all(grids.pool, grids.bits, grids.tables, grids.shift, float(grids.origin[0]), float(grids.origin[1]),
                 grids.res, np.ascontiguousarray(poses, dtype=np.float64), *map(float, laser_offset), ex, ey, cb, sb,
                 c.kernel_size, c.free_cell_test, c.sigma, c.lsigma, c.null_likelihood, c.lskip + 1, score, lik)
        return score, lik
