"""Relation error of a trajectory (Kuemmerle et al. 2009, "On measuring the
accuracy of SLAM algorithms").

A relations file lists hand-verified relative poses between pairs of laser
readings, one per line: `t1 t2 x y z roll pitch yaw`, the pose at t2 expressed
in the frame of the pose at t1 (2-D data sets: z, roll, pitch are 0). For each
relation the estimate's own relative pose delta_est = inv(pose(t1)) * pose(t2)
is compared with the true one: the error transform is
e = inv(delta_true) * delta_est (the paper's delta_est (-) delta_true), its
translational error the norm of e's translation and its rotational error the
absolute value of e's angle. The paper's metric is the mean of the squared
errors; its result tables give mean +/- std of the absolute errors (as its
evaluation tool prints them), so both are reported.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cslam.errors import InputError
from cslam.io.table import read_rows


@dataclass(frozen=True)
class Relations:
    """Ground-truth relations.

    Attributes:
        t1, t2: (M,) timestamps of the two readings.
        delta: (M,3) x, y, yaw of the pose at t2 in the frame of the pose at t1.
        source: the file read.
    """

    t1: np.ndarray
    t2: np.ndarray
    delta: np.ndarray
    source: Path

    def __len__(self) -> int:
        return int(self.t1.size)


def load_relations(path: str | Path) -> Relations:
    """Read a Kuemmerle relations file.

    Args:
        path: text file, 8 numbers a line (`#` comments and blank lines allowed).

    Returns:
        The relations in file order.

    Raises:
        InputError: `file:line: what` for a wrong field count, a non-number, a
            non-finite value, a non-planar relation (z, roll or pitch not 0); an
            empty file.
    """
    path = Path(path)
    rows: list[list[float]] = []
    for lineno, row in read_rows(path, 8, "t1 t2 x y z roll pitch yaw", "relation"):
        if max(abs(row[4]), abs(row[5]), abs(row[6])) > 1e-9:
            raise InputError(f"{path}:{lineno}: non-planar relation (z, roll, pitch must be 0 for 2-D evaluation)")
        rows.append(row)
    if not rows:
        raise InputError(f"{path}: no relations (empty file)")
    a = np.array(rows)
    return Relations(a[:, 0].copy(), a[:, 1].copy(), a[:, [2, 3, 7]].copy(), path)


def _wrap(a: np.ndarray) -> np.ndarray:
    w = (a + np.pi) % (2.0 * np.pi) - np.pi
    # the modulo can round up to exactly 2*pi, giving +pi; keep [-pi, pi)
    return np.where(w >= np.pi, w - 2.0 * np.pi, w)


def relative_pose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """inv(a) * b for (M,3) planar poses: b expressed in the frame of a."""
    dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    return np.column_stack([c * dx + s * dy, -s * dx + c * dy, _wrap(b[:, 2] - a[:, 2])])


def _lookup(t_traj: np.ndarray, t: np.ndarray, time_tol_s: float, max_gap_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Index of the nearest trajectory time, whether it is exact, whether it is usable."""
    right = np.clip(np.searchsorted(t_traj, t), 0, t_traj.size - 1)
    left = np.clip(right - 1, 0, t_traj.size - 1)
    pick_left = np.abs(t_traj[left] - t) <= np.abs(t_traj[right] - t)
    idx = np.where(pick_left, left, right)
    gap = np.abs(t_traj[idx] - t)
    return idx, gap <= time_tol_s, gap <= max_gap_s


def relation_error(
    t_traj: np.ndarray,
    poses: np.ndarray,
    relations: Relations | str | Path,
    *,
    time_tol_s: float = 1e-3,
    max_gap_s: float = 0.1,
) -> dict[str, float | int]:
    """Kuemmerle relation error of a trajectory.

    Poses are looked up by timestamp: a trajectory time within `time_tol_s` is
    an exact match; otherwise the nearest pose within `max_gap_s` is used and
    counted (`n_nearest`); a relation with a timestamp farther than that from
    every pose is left out and counted (`n_missing`).

    Args:
        t_traj: (N,) increasing timestamps of the trajectory.
        poses: (N,3) x, y, yaw.
        relations: from `load_relations`, or a path to load.
        time_tol_s: tolerance of an exact timestamp match.
        max_gap_s: largest gap to the nearest pose still used.

    Returns:
        dict with trans_err_mean_m, trans_err_std_m, rot_err_mean_deg,
        rot_err_std_deg (absolute errors), trans_err_sq_mean_m2,
        trans_err_sq_std_m2, rot_err_sq_mean_deg2, rot_err_sq_std_deg2
        (squared errors, the paper's metric), trans_err_max_m, rot_err_max_deg,
        n_relations (used), n_missing, n_nearest.

    Raises:
        ValueError: bad shapes, non-finite values or unsorted timestamps.
        InputError: no relation falls on the trajectory.
    """
    if not isinstance(relations, Relations):
        relations = load_relations(relations)
    t_traj = np.asarray(t_traj, dtype=np.float64).reshape(-1)
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 2 or poses.shape != (t_traj.size, 3) or t_traj.size == 0:
        raise ValueError(f"relation_error: need t (N,) and poses (N,3), N > 0; got {t_traj.shape}, {poses.shape}")
    if not (np.all(np.isfinite(t_traj)) and np.all(np.isfinite(poses))):
        raise ValueError("relation_error: trajectory timestamps and poses must be finite")
    if np.any(np.diff(t_traj) <= 0):
        raise ValueError("relation_error: trajectory timestamps must increase")
    i1, exact1, ok1 = _lookup(t_traj, relations.t1, time_tol_s, max_gap_s)
    i2, exact2, ok2 = _lookup(t_traj, relations.t2, time_tol_s, max_gap_s)
    ok = ok1 & ok2
    n_used = int(ok.sum())
    if n_used == 0:
        raise InputError(
            f"{relations.source}: none of the {len(relations)} relations falls on the trajectory "
            f"(times {t_traj[0]:.3f}..{t_traj[-1]:.3f} s, max gap {max_gap_s} s)"
        )
    delta_est = relative_pose(poses[i1[ok]], poses[i2[ok]])
    err = relative_pose(relations.delta[ok], delta_est)  # inv(delta_true) * delta_est
    trans = np.hypot(err[:, 0], err[:, 1])
    rot = np.rad2deg(np.abs(err[:, 2]))
    return {
        "trans_err_mean_m": float(trans.mean()),
        "trans_err_std_m": float(trans.std()),
        "rot_err_mean_deg": float(rot.mean()),
        "rot_err_std_deg": float(rot.std()),
        "trans_err_sq_mean_m2": float((trans**2).mean()),
        "trans_err_sq_std_m2": float((trans**2).std()),
        "rot_err_sq_mean_deg2": float((rot**2).mean()),
        "rot_err_sq_std_deg2": float((rot**2).std()),
        "trans_err_max_m": float(trans.max()),
        "rot_err_max_deg": float(rot.max()),
        "n_relations": n_used,
        "n_missing": int((~ok).sum()),
        "n_nearest": int((ok & ~(exact1 & exact2)).sum()),
    }
