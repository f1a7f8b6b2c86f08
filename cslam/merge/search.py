"""Non-feature hypotheses: a rotation spectrum, then cross-correlation.

Rotation: the histograms of wall-gradient orientation (mod 180 degrees,
magnitude-weighted) of both maps are circularly cross-correlated; each peak
gives a rotation theta, and theta + 180 is tried too. This is the idea of the
Hough-spectrum method (Carpin) on gradients instead of Hough lines.

Translation, per candidate rotation: B's coarse layers are rotated and
correlated with A's by FFT, with the score
    sum occ_B * (occ_A - alpha free_A)  -  alpha * sum free_B * occ_A,
so walls meeting walls count for a hypothesis and walls meeting free space
against it; free cells next to their own map's walls are left out
(`SearchConfig.free_margin_cells`). The best peaks over all rotations are the
hypotheses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable

import cv2
import numba
import numpy as np
from scipy import fft as sfft

from cslam.maps import OccupancyMap, nonzero_cells
from cslam.merge import render
from cslam.merge import transform as tf


@dataclass(frozen=True)
class SearchConfig:
    """Parameters of the search.

    Attributes:
        coarse_cells: coarse layers are downsampled so the larger side of A is
            about this many cells.
        bin_deg: orientation histogram bin.
        rotation_peaks: rotation spectrum peaks kept (each also + 180 deg).
        peaks_per_rotation: correlation peaks kept per rotation.
        max_hypotheses: hypotheses returned over all rotations.
        alpha: weight of wall-vs-free disagreement in the correlation.
        rotation_sigma_cells: blur before the gradients of the rotation
            spectrum. At 1 cell a rastered wall's gradients lean towards the
            grid axes: the best of the spectrum's peaks was a median 1.3 deg
            off the true rotation (within 1 deg on 39 % of the synthetic
            pairs), too far for the correlation and ICP; at 2 cells 0.24 deg
            (99.6 %). 1.5 cells: 95 %, 3 cells: 99.6 % but 87 % instead of
            97 % on the worlds' pairs.
        large_factor: from this coarse factor on (maps over about 400 cells,
            20 m at 5 cm) the search runs in its large-map mode: no free space
            counted in blocks holding a wall (`render.coarse_layers`), and the
            best spectrum peaks are tried at extra rotations (below). On the
            benchmark's maps (factor 1-2) the free-space change alone added 2
            false merges (the `loop` ring's alias) to the RBPF set, so smaller
            maps keep the search as it was (BENCHMARKS.md, "Large maps").
        rotation_error_deg: in large-map mode, the spectrum peak's error the
            search covers (`_with_rotation_offsets`). The halves of the real
            fr079 log, each bent its own way by its SLAM, put the peak 1.3 deg
            off.
        rotation_offset_peaks: how many of the best spectrum peaks get the
            extra rotations.
        free_margin_cells: free cells this close (cells, Chebyshev) to their own
            map's walls are left out of the free layers. The blurred walls of one
            map spill onto the free cells in front of the other's walls, so with
            them the correlation paid, at the truth of `cslam run`'s `loop`
            exchanges, about half of what its walls earned, and the truth was
            not among 60 peaks per rotation at most of the exchanges where a
            half-turn alias won. Two cells found the truth at more of those
            exchanges, but proposed more slid hypotheses that outrank the truth
            and fail the index (the merge benchmark's `worlds` set: 73.7 %
            success at >= 30 % overlap against 77.6 % with one cell and 78.9 %
            with none; EXPERIMENTS.md, session 25).
    """

    coarse_cells: int = 160
    bin_deg: float = 0.5
    rotation_peaks: int = 4
    peaks_per_rotation: int = 3
    max_hypotheses: int = 12
    alpha: float = 0.5
    rotation_sigma_cells: float = 2.0
    large_factor: int = 3
    rotation_error_deg: float = 1.5
    rotation_offset_peaks: int = 2
    free_margin_cells: int = 1


@numba.njit(cache=True)
def _strong_gradients(gx, gy, min_mag):  # pragma: no cover - compiled
    """(gx, gy, magnitude) of the pixels whose gradient magnitude exceeds
    `min_mag`, in row-major order: numpy's hypot, mask and three gathers took
    half of a histogram's time. The magnitude is the float32 hypot as glibc's
    hypotf computes it, in double precision and rounded once (equal to numpy's
    np.hypot on float32, checked on millions of values; libm's call itself is
    slow). arctan2 stays numpy's: its SIMD float32 version rounds differently
    from libm's."""
    ny, nx = gx.shape
    out_x = np.empty(ny * nx, np.float32)
    out_y = np.empty(ny * nx, np.float32)
    out_m = np.empty(ny * nx, np.float32)
    n = 0
    for y in range(ny):
        for x in range(nx):
            ax = np.float64(gx[y, x])
            ay = np.float64(gy[y, x])
            m = np.float32(math.sqrt(ax * ax + ay * ay))
            if m > min_mag:
                out_x[n] = gx[y, x]
                out_y[n] = gy[y, x]
                out_m[n] = m
                n += 1
    return out_x[:n], out_y[:n], out_m[:n]


@numba.njit(cache=True)
def _orientation_bins(ang, mag, nbins):  # pragma: no cover - compiled
    """Magnitude-weighted counts of float32 angles in [-pi, pi] folded mod pi
    into `nbins` bins: numpy's float32 `ang % np.pi`, `* (nbins / np.pi)`,
    truncation, clip and `np.bincount(weights=)` in one pass, bit for bit (the
    remainder and the temporaries took 1 ms of a 426-cell map's 3.4 ms)."""
    pi32 = np.float32(np.pi)
    scale = np.float32(nbins / np.pi)
    hist = np.zeros(nbins, np.float64)
    for i in range(ang.size):
        a = ang[i]
        # numpy's remainder: fmod (exact here, |a| <= pi), then + pi for a
        # negative remainder, and +0 for a zero one (a = -pi, -0 or pi)
        if a < 0:
            a = np.float32(a + pi32)
        elif a >= pi32:
            a = np.float32(0.0)
        k = min(int(np.float32(a * scale)), nbins - 1)
        hist[k] += np.float64(mag[i])
    return hist


def orientation_histogram(occ: np.ndarray, bin_deg: float, sigma_cells: float = 1.0) -> np.ndarray:
    """Magnitude-weighted histogram of wall-gradient orientation mod 180 degrees
    (a larger `sigma_cells` biases rastered walls less towards the grid axes)."""
    img = cv2.GaussianBlur(occ.astype(np.float32), (0, 0), sigma_cells)
    gx = cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3)
    kept_gx, kept_gy, kept_mag = _strong_gradients(gx, gy, np.float32(1e-3))
    nbins = int(round(180.0 / bin_deg))
    hist = _orientation_bins(np.arctan2(kept_gy, kept_gx), kept_mag, nbins)
    # soften binning so a wall at a bin edge does not split its vote
    k = np.exp(-0.5 * (np.arange(-4, 5) / 1.5) ** 2)
    hist = np.convolve(np.concatenate([hist[-4:], hist, hist[:4]]), k / k.sum(), mode="valid")
    return hist.astype(np.float64)


def wall_axes(occ: np.ndarray, bin_deg: float = 0.5, min_sep_deg: float = 15.0) -> list[float]:
    """Dominant wall directions (rad, mod 180 deg) of a map: the strongest
    gradient orientation, its perpendicular (rooms are mostly rectangular, and
    a corridor's walls give only one peak), and a second peak if it is neither.

    Returns:
        Unit-direction angles in [0, pi); empty when the map has no walls.
    """
    if not occ.any():
        return []
    # the rotation search's 1-cell blur is off by up to 9 deg on a rastered wall;
    # a slide that far off the wall would leave the corridor
    hist = orientation_histogram(occ, bin_deg, sigma_cells=3.0)
    if hist.max() <= 0:
        return []
    first = (float(np.argmax(hist)) * np.deg2rad(bin_deg)) % np.pi
    axes = [first, (first + np.pi / 2) % np.pi]
    sep = int(round(min_sep_deg / bin_deg))
    masked = hist.copy()
    n = hist.size
    for a in axes:
        k = int(round(np.rad2deg(a) / bin_deg))
        masked[np.arange(k - sep, k + sep + 1) % n] = 0.0
    k2 = int(np.argmax(masked))
    if masked[k2] >= 0.3 * hist.max():
        axes.append((k2 * np.deg2rad(bin_deg)) % np.pi)
    return axes


def rotation_candidates(occ_a: np.ndarray, occ_b: np.ndarray, cfg: SearchConfig) -> list[float]:
    """Rotations (rad) that take B's wall orientations onto A's, best first."""
    ha = orientation_histogram(occ_a, cfg.bin_deg, cfg.rotation_sigma_cells)
    hb = orientation_histogram(occ_b, cfg.bin_deg, cfg.rotation_sigma_cells)
    corr = np.real(np.fft.ifft(np.fft.fft(ha) * np.conj(np.fft.fft(hb))))
    n = corr.size
    out: list[float] = []
    c = corr.copy()
    sep = int(round(6.0 / cfg.bin_deg))
    for _ in range(cfg.rotation_peaks):
        k = int(np.argmax(c))
        if not np.isfinite(c[k]) or c[k] <= 0:
            break
        y0, y1, y2 = corr[(k - 1) % n], corr[k], corr[(k + 1) % n]
        den = y0 - 2 * y1 + y2
        sub = 0.5 * (y0 - y2) / den if den < 0 else 0.0
        theta = np.deg2rad((k + sub) * cfg.bin_deg)
        out += [float(theta), float(theta + np.pi)]
        idx = (np.arange(k - sep, k + sep + 1)) % n
        c[idx] = -np.inf
    return out


def _with_rotation_offsets(yaws: list[float], occ_b: np.ndarray, res_m: float, factor: int,
                           error_deg: float, peaks: int = 2) -> list[float]:
    """The first `peaks` (theta, theta + 180 deg) pairs of `yaws` again at theta + k * step, |k * step| <= error_deg.

    The step turns B's far walls (95th percentile of their distances from B's
    wall centroid) by one coarse block, about what the blurred correlation
    tolerates. Pairs stay adjacent, as the flipped-canvas shortcut of
    `search_hypotheses` expects.
    """
    iy, ix = nonzero_cells(occ_b)
    if len(ix) < 2:
        return yaws
    pts = np.stack([ix, iy], axis=1).astype(np.float64)
    reach_m = res_m * float(np.percentile(np.linalg.norm(pts - pts.mean(axis=0), axis=1), 95))
    block_m = factor * res_m
    step = block_m / max(reach_m, block_m)
    n = int(np.floor(np.deg2rad(error_deg) / step))
    out: list[float] = []
    for i in range(0, len(yaws) - 1, 2):
        ks = range(-n, n + 1) if i < 2 * peaks else (0,)
        for k in ks:
            out += [yaws[i] + k * step, yaws[i + 1] + k * step]
    return out


@numba.njit(cache=True)
def _products(sa1, sa2, sob, sfb, alpha, phase):  # pragma: no cover - compiled
    """The correlation spectra of B's canvas and of the canvas flipped about its
    centre (B turned 180 deg more): a flip conjugates the spectrum and adds a
    phase, so one forward FFT serves two rotations. One fused pass: numpy's
    temporaries cost as much as an FFT here."""
    direct = np.empty_like(sa1)
    flip = np.empty_like(sa1)
    ny, nx = sa1.shape
    for y in range(ny):
        for x in range(nx):
            a1, a2, o, f = sa1[y, x], sa2[y, x], sob[y, x], sfb[y, x]
            direct[y, x] = a1 * o.conjugate() - alpha * a2 * f.conjugate()
            flip[y, x] = phase[y, x] * (a1 * o - alpha * a2 * f)
    return direct, flip


def _flip_partner(yaws: list[float], i: int) -> int | None:
    """Index of the yaw that `yaws[i]` is 180 deg from (the one before it), if any."""
    if i == 0:
        return None
    d = (yaws[i] - yaws[i - 1]) % (2 * np.pi) - np.pi  # 0 when 180 deg apart
    return i - 1 if abs(d) < 1e-9 else None


def _canvas_affine(shape_hw: tuple[int, int], yaw: float, size: int) -> np.ndarray:
    """The 2x3 affine (corner coordinates) of `_rotate_into_canvas` without the warp."""
    h, w = shape_hw
    r = tf.rot(yaw)
    t_corner = np.array([size / 2.0, size / 2.0]) - r @ np.array([w / 2.0, h / 2.0])
    return np.hstack([r, t_corner[:, None]])


def _rotate_into_canvas(img: np.ndarray, yaw: float, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Rotate `img` by `yaw` (CCW in grid coordinates) about its centre into a
    square canvas; returns (canvas, 2x3 affine in corner coordinates)."""
    h, w = img.shape
    c, s = np.cos(yaw), np.sin(yaw)
    r = np.array([[c, -s], [s, c]])
    cb = np.array([w / 2.0, h / 2.0])
    cd = np.array([size / 2.0, size / 2.0])
    t_corner = cd - r @ cb
    # cv2 puts pixel centres at integers: idx = corner - 0.5
    t_idx = r @ np.array([0.5, 0.5]) + t_corner - 0.5
    m = np.hstack([r, t_idx[:, None]]).astype(np.float64)
    out = cv2.warpAffine(img, m, (size, size), flags=cv2.INTER_LINEAR, borderValue=0)
    return out, np.hstack([r, t_corner[:, None]])


def _off_walls(free: np.ndarray, occ: np.ndarray, margin_cells: int) -> np.ndarray:
    """`free` without the cells within `margin_cells` (Chebyshev) of an `occ` cell."""
    k = 2 * margin_cells + 1
    return free & ~cv2.dilate(occ.view(np.uint8), np.ones((k, k), np.uint8)).view(bool)


@dataclass
class _Surface:
    """One rotation's correlation surface and the peaks read from it so far."""

    yaw: float
    affine: np.ndarray  # B's canvas at this yaw (`_rotate_into_canvas`)
    corr: np.ndarray  # suppressed around every peak taken
    taken: list[tuple[float, float, np.ndarray]]  # (score, yaw, t_coarse), best first
    exhausted: bool = False  # no positive peak left


class PairSearch:
    """One pair's search: B's coarse layers correlated with A's at each candidate
    rotation, the surfaces kept so that more peaks can be read from them later.

    A second search of the same pair that only keeps more peaks (the wide search
    of `api.merge_pair`) reads them here instead of turning and correlating
    again: peaks are taken greedily per rotation (the best, then the best away
    from it, ...), so the first k of 25 are the k a 3-peak search takes, and
    continuing on the same suppressed surface gives the rest exactly.
    It holds one float32 surface per rotation (8-16 of them, about 1 MB each
    for 400 x 400 cell maps) while it lives.
    """

    def __init__(self, grid_a: OccupancyMap, grid_b: OccupancyMap, cfg: SearchConfig = SearchConfig(), *,
                 masks: tuple[render.Masks, render.Masks] | None = None) -> None:
        """Args:
            cfg: the search's parameters; its `peaks_per_rotation` and
                `max_hypotheses` are only the defaults of `hypotheses`.
            masks: both maps' `render.masks`, when the caller has them already.
        """
        self.cfg = cfg
        self._res = grid_a.resolution_m
        self._origins = (np.asarray(grid_a.origin_xy), np.asarray(grid_b.origin_xy))
        self._surfaces: list[_Surface] = []
        self._factor = 1
        self._shape = (0, 0)
        self._a_shape = (0, 0)
        (occ_a, free_a), (occ_b, free_b) = render.pair_masks(grid_a, grid_b, masks)
        if not occ_a.any() or not occ_b.any():
            return
        yaws = rotation_candidates(occ_a, occ_b, cfg)
        factor = max(1, int(round(max(grid_a.shape + grid_b.shape) / cfg.coarse_cells)))
        large = factor >= cfg.large_factor
        if large:
            yaws = _with_rotation_offsets(yaws, occ_b, grid_a.resolution_m, factor, cfg.rotation_error_deg,
                                          cfg.rotation_offset_peaks)
        if cfg.free_margin_cells > 0:
            free_a, free_b = _off_walls(free_a, occ_a, cfg.free_margin_cells), _off_walls(free_b, occ_b, cfg.free_margin_cells)
        oa, fa = render.coarse_layers(occ_a, free_a, factor, free_in_wall_blocks=not large)
        ob, fb = render.coarse_layers(occ_b, free_b, factor, free_in_wall_blocks=not large)
        hb, wb = ob.shape
        size = int(np.ceil(np.hypot(hb, wb))) + 2
        ha_, wa_ = oa.shape
        # real=True: sizes that suit real FFTs (360 rather than 350 here), about 0.8 of the time
        shape = (sfft.next_fast_len(ha_ + size, real=True), sfft.next_fast_len(wa_ + size, real=True))
        self._factor, self._shape, self._a_shape = factor, shape, (ha_, wa_)
        spec_a1 = sfft.rfft2(oa - cfg.alpha * fa, shape)
        spec_a2 = sfft.rfft2(oa, shape)
        # B turned by yaw + 180 deg is the yaw canvas flipped about its centre, and a
        # flip is a conjugate and a phase in the spectrum: half the forward FFTs
        flip_phase = (np.exp(2j * np.pi * (size - 1) * np.fft.fftfreq(shape[0]))[:, None] * np.exp(
            2j * np.pi * (size - 1) * np.fft.rfftfreq(shape[1])
        )[None, :]).astype(spec_a1.dtype)
        prods: list[np.ndarray] = []
        m_flip = None
        for i, yaw in enumerate(yaws):
            if prods:  # the flipped canvas of the yaw before: its product is ready
                prod, m = prods.pop(), m_flip
            else:
                rob, m = _rotate_into_canvas(ob, yaw, size)
                rfb, _ = _rotate_into_canvas(fb, yaw, size)
                prod, prod_flip = _products(spec_a1, spec_a2, sfft.rfft2(rob, shape), sfft.rfft2(rfb, shape),
                                            np.float32(cfg.alpha), flip_phase)
                partner = i + 1 < len(yaws) and _flip_partner(yaws, i + 1) == i
                if partner:
                    prods.append(prod_flip)
                    m_flip = _canvas_affine(ob.shape, yaws[i + 1], size)
            self._surfaces.append(_Surface(yaw, m, sfft.irfft2(prod, shape), []))

    def _peaks(self, surface: _Surface, count: int) -> list[tuple[float, float, np.ndarray]]:
        """The first `count` peaks of one rotation's surface, taking more from it as needed."""
        nms = 3
        ha_, wa_ = self._a_shape
        corr = surface.corr
        while len(surface.taken) < count and not surface.exhausted:
            k = int(np.argmax(corr))
            ky, kx = divmod(k, corr.shape[1])
            score = float(corr[ky, kx])
            if score <= 0:
                surface.exhausted = True
                break
            corr[max(0, ky - nms) : ky + nms + 1, max(0, kx - nms) : kx + nms + 1] = -np.inf
            ty = ky if ky < ha_ else ky - self._shape[0]
            tx = kx if kx < wa_ else kx - self._shape[1]
            surface.taken.append((score, surface.yaw, surface.affine[:, 2] + np.array([tx, ty], dtype=np.float64)))
        return surface.taken[:count]

    def hypotheses(self, peaks_per_rotation: int | None = None,
                   max_hypotheses: int | None = None) -> list[tuple[np.ndarray, float]]:
        """Candidate transforms B -> A (metric, (dx, dy, dyaw)) with correlation
        scores, best first: the best `peaks_per_rotation` peaks of each rotation,
        the best `max_hypotheses` of them all (default: the config's)."""
        per = self.cfg.peaks_per_rotation if peaks_per_rotation is None else peaks_per_rotation
        top = self.cfg.max_hypotheses if max_hypotheses is None else max_hypotheses
        found = [f for surface in self._surfaces for f in self._peaks(surface, per)]
        found.sort(key=lambda f: -f[0])
        out = []
        res, factor = self._res, self._factor
        oa_xy, ob_xy = self._origins
        for score, yaw, t_coarse in found[:top]:
            r = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
            # corner coords: u_A = R u_B + factor * t_coarse; world x = origin + res * u
            xy = oa_xy + res * factor * t_coarse - r @ ob_xy
            out.append((np.array([xy[0], xy[1], float((yaw + np.pi) % (2 * np.pi) - np.pi)]), score))
        return out

    def reads_as(self, cfg: SearchConfig) -> bool:
        """Whether a search with `cfg` would make these surfaces (it differs at most
        in how many peaks it keeps), so its hypotheses can be read from them."""
        return replace(cfg, peaks_per_rotation=self.cfg.peaks_per_rotation,
                       max_hypotheses=self.cfg.max_hypotheses) == self.cfg


def search_hypotheses(grid_a: OccupancyMap, grid_b: OccupancyMap, cfg: SearchConfig = SearchConfig(), *,
                      masks: tuple[render.Masks, render.Masks] | None = None) -> list[tuple[np.ndarray, float]]:
    """Candidate transforms B -> A (metric, (dx, dy, dyaw)) with correlation scores, best first.

    Args:
        masks: both maps' `render.masks`, when the caller has them already.
    """
    return PairSearch(grid_a, grid_b, cfg, masks=masks).hypotheses()


def rival_hypotheses(
    best_t: np.ndarray,
    pivot_xy: np.ndarray,
    axes_rad: list[float],
    score: Callable[[np.ndarray], np.ndarray],
    step_m: float,
    min_shift_m: float = 0.3,
    max_shift_m: float = 3.0,
    peaks_per_side: int = 2,
    turn_reach_m: float = 0.45,
) -> list[np.ndarray]:
    """Explicit rivals of an alignment, where repetitive structure would hide them.

    A corridor or a ring of rooms looks the same after a slide along it or a
    quarter turn, so the search's peaks need not contain the alignment that
    competes with the winner. Rivals: for each wall axis and each side, the
    best-scoring 1-D slide of `best_t` by `min_shift_m`..`max_shift_m` (beyond
    any refinement's reach back to the winner); and `best_t` turned by 90,
    180 and 270 deg about `pivot_xy` (A's frame).

    Args:
        best_t: the winning transform B -> A.
        pivot_xy: where the turns pivot, e.g. B's wall centroid moved into A.
        axes_rad: slide directions in A's frame (see `wall_axes`).
        score: cheap scores of transforms [N, 3] -> [N], higher is better
            (one call per slide direction and turn: a batch).
        step_m: slide step (a refinement recovers half a step).
        peaks_per_side: best slides kept per axis and side, at least
            `min_shift_m` apart (a ring repeats at more than one period).
        turn_reach_m: each turn is also tried shifted by up to this much in x and
            y (in `step_m` steps), and its best-scoring placement is kept.

    Returns:
        Unrefined rival transforms (up to 2 x peaks_per_side per axis, then 3 turns).
    """
    best_t = np.asarray(best_t, dtype=np.float64)
    shifts = np.arange(min_shift_m, max_shift_m + 1e-9, step_m)
    out: list[np.ndarray] = []
    for phi in axes_rad:
        d = np.array([np.cos(phi), np.sin(phi)])
        for sign in (1.0, -1.0):
            cands = [best_t + np.array([*(sign * s * d), 0.0]) for s in shifts]
            scores = np.array(score(np.array(cands)), dtype=np.float64)
            for _ in range(peaks_per_side):
                k = int(np.argmax(scores))
                if not np.isfinite(scores[k]):
                    break
                out.append(cands[k])
                scores[np.abs(shifts - shifts[k]) < min_shift_m] = -np.inf
    pivot = np.asarray(pivot_xy, dtype=np.float64)
    # The symmetry centre of a ring is where the walls say, not exactly at B's wall
    # centroid: each turn takes the best offset on a small grid around it (within a
    # refinement's reach of its true place, which a 1.3 m corridor's walls need).
    r = np.arange(-turn_reach_m, turn_reach_m + 1e-9, step_m)
    offsets = np.stack(np.meshgrid(r, r), axis=-1).reshape(-1, 2)
    for k in (1, 2, 3):
        yaw = k * np.pi / 2
        turn = tf.compose(np.array([*(pivot - tf.rot(yaw) @ pivot), yaw]), best_t)
        cands = [turn + np.array([dx, dy, 0.0]) for dx, dy in offsets]
        out.append(cands[int(np.argmax(score(np.array(cands))))])
    return out
