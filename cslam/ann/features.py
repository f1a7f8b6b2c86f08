"""Per-beam input features a robot can compute from its own scan (pure numpy).

No ground truth enters here: every feature comes from the raw scan itself.
Feature names (the order in a model's config is the column order):

- ``raw_m``: the raw range.
- ``intensity``: the reported return strength.
- ``angle``: the beam bearing, as two columns cos/sin (bearing is circular).
- ``incidence_est_rad``: the incidence angle of the beam on the surface it hit,
  estimated from the neighbouring returns (0 = head-on, pi/2 = grazing); 0.0
  where no neighbour returned, since head-on is the most common case.
"""

from __future__ import annotations

from typing import Sequence

import numba
import numpy as np

FEATURES: tuple[str, ...] = ("raw_m", "intensity", "angle", "incidence_est_rad")
DEFAULT_FEATURES: tuple[str, ...] = ("raw_m", "intensity", "incidence_est_rad")


def check_features(features: Sequence[str], where: str = "features") -> tuple[str, ...]:
    """Validate a list of feature names.

    Raises:
        ValueError: an unknown or repeated name, or no ``raw_m``.
    """
    feats = tuple(str(f) for f in features)
    for f in feats:
        if f not in FEATURES:
            raise ValueError(f"{where}: unknown feature {f!r} (known: {', '.join(FEATURES)})")
    if len(set(feats)) != len(feats):
        raise ValueError(f"{where}: repeated feature in {list(feats)}")
    if "raw_m" not in feats:
        raise ValueError(f"{where}: the feature list must contain 'raw_m'")
    return feats


def n_columns(features: Sequence[str]) -> int:
    """Number of input columns for a feature list (``angle`` takes two)."""
    return sum(2 if f == "angle" else 1 for f in features)


def is_full_turn(angles_rad: np.ndarray) -> bool:
    """True when the beams cover a full circle, so the first and last are neighbours."""
    a = np.asarray(angles_rad, dtype=np.float64)
    if a.size < 3:
        return False
    step = (a[-1] - a[0]) / (a.size - 1)
    return bool(abs(abs(step) * a.size - 2.0 * np.pi) < 1.5 * abs(step))


@numba.njit(cache=True, fastmath=True)
def _incidence_kernel(r: np.ndarray, c: np.ndarray, s: np.ndarray, wrap: bool, out: np.ndarray) -> None:
    """out[k, i] = incidence of beam i of scan k; `r` must have no-returns as 0.0 (no NaN)."""
    n_rows, n = r.shape
    for k in range(n_rows):
        for i in range(n):
            ri = r[k, i]
            if ri <= 0.0:
                out[k, i] = 0.0
                continue
            ip = i - 1
            inx = i + 1
            if wrap:
                if ip < 0:
                    ip = n - 1
                if inx >= n:
                    inx = 0
            xi = ri * c[i]
            yi = ri * s[i]
            xa, ya, xb, yb = xi, yi, xi, yi
            if inx < n and r[k, inx] > 0.0:
                xa = r[k, inx] * c[inx]
                ya = r[k, inx] * s[inx]
            if ip >= 0 and r[k, ip] > 0.0:
                xb = r[k, ip] * c[ip]
                yb = r[k, ip] * s[ip]
            tx = xa - xb
            ty = ya - yb
            norm2 = tx * tx + ty * ty
            if norm2 > 0.0:
                v = abs(tx * c[i] + ty * s[i]) / np.sqrt(norm2)
                out[k, i] = np.arcsin(min(v, 1.0))
            else:
                out[k, i] = 0.0


def estimate_incidence(ranges_m: np.ndarray, angles_rad: np.ndarray, *, wrap: bool | None = None) -> np.ndarray:
    """Incidence angle of each beam, from the line through its neighbours' points.

    The surface direction at beam i is p[i+1] - p[i-1] (points in the laser
    frame), one-sided where a neighbour did not return; the incidence is the
    angle between the beam and the surface normal, arcsin(|u . t| / |t|).
    (A numba kernel: the sensor model runs this on every scan.)

    Args:
        ranges_m: (n,) or (R, n) ranges; entries <= 0 or non-finite are no-returns.
        angles_rad: (n,) beam bearings.
        wrap: treat the first and last beam as neighbours; None decides from the angles.

    Returns:
        float64 array shaped like ``ranges_m`` in [0, pi/2]; 0.0 where no neighbour returned.
    """
    r = np.asarray(ranges_m, dtype=np.float64)
    a = np.asarray(angles_rad, dtype=np.float64)
    if wrap is None:
        wrap = is_full_turn(a)
    r2 = np.ascontiguousarray(r.reshape(1, -1) if r.ndim == 1 else r)
    with np.errstate(invalid="ignore"):
        r2 = np.where(np.isfinite(r2) & (r2 > 0.0), r2, 0.0)
    if r2.shape[-1] != a.size:
        raise ValueError(f"ranges have {r2.shape[-1]} beams, angles {a.size}")
    out = np.empty_like(r2)
    _incidence_kernel(r2, np.cos(a), np.sin(a), bool(wrap), out)
    return out.reshape(r.shape)


def feature_matrix(
    features: Sequence[str],
    raw_m: np.ndarray,
    intensity: np.ndarray,
    angle_rad: np.ndarray,
    incidence_est_rad: np.ndarray,
) -> np.ndarray:
    """Stack per-beam features into an (N, F) float64 matrix (inputs flattened)."""
    cols: list[np.ndarray] = []
    for f in features:
        if f == "raw_m":
            cols.append(np.ravel(raw_m))
        elif f == "intensity":
            cols.append(np.ravel(intensity))
        elif f == "angle":
            ang = np.ravel(angle_rad)
            cols.extend([np.cos(ang), np.sin(ang)])
        elif f == "incidence_est_rad":
            cols.append(np.ravel(incidence_est_rad))
        else:
            raise ValueError(f"unknown feature {f!r}")
    return np.stack([np.asarray(cc, dtype=np.float64) for cc in cols], axis=1)
