"""TUM trajectory files: one line `t x y z qx qy qz qw` per pose.

Planar poses go out with z = 0 and a yaw-only quaternion (qx = qy = 0,
qz = sin(yaw/2), qw = cos(yaw/2)), so `evo` and the TUM tools read them; on the
way in, yaw is taken from the full quaternion, so files written by other tools
read too.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cslam.errors import InputError
from cslam.io.atomic import atomic_file
from cslam.io.table import read_rows


def write_tum(path: str | Path, t: np.ndarray, poses: np.ndarray) -> None:
    """Write planar poses as a TUM trajectory.

    Args:
        path: output file.
        t: (N,) timestamps in seconds.
        poses: (N,3) x, y, yaw.

    Raises:
        ValueError: shapes disagree or values are not finite.
    """
    t = np.asarray(t, dtype=np.float64).reshape(-1)
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] != 3 or poses.shape[0] != t.size:
        raise ValueError(f"write_tum: need t (N,) and poses (N,3), got {t.shape} and {poses.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(poses))):
        raise ValueError("write_tum: timestamps and poses must be finite")
    half = 0.5 * poses[:, 2]
    zeros = np.zeros_like(half)
    table = np.column_stack([t, poses[:, 0], poses[:, 1], zeros, zeros, zeros, np.sin(half), np.cos(half)])
    # whole or not at all: `slam-log` rewrites it at every checkpoint
    with atomic_file(path) as f:
        f.write("# timestamp tx ty tz qx qy qz qw\n")
        np.savetxt(f, table, fmt=["%.6f"] + ["%.9f"] * 7)


def read_tum(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a TUM trajectory as planar poses.

    Args:
        path: TUM text file (`#` comments and blank lines allowed).

    Returns:
        (t (N,), poses (N,3) x, y, yaw in [-pi, pi)).

    Raises:
        InputError: `file:line: what` for a malformed line, a zero quaternion,
            a timestamp that does not increase; an empty file.
    """
    path = Path(path)
    rows: list[list[float]] = []
    for lineno, row in read_rows(path, 8, "t x y z qx qy qz qw", "TUM line"):
        qnorm = np.linalg.norm(row[4:8])
        if qnorm < 1e-9:
            raise InputError(f"{path}:{lineno}: zero quaternion")
        if rows and row[0] <= rows[-1][0]:
            raise InputError(f"{path}:{lineno}: timestamp {row[0]:.6f} does not increase (previous {rows[-1][0]:.6f})")
        rows.append(row)
    if not rows:
        raise InputError(f"{path}: no poses (empty TUM file)")
    a = np.array(rows)
    q = a[:, 4:8] / np.linalg.norm(a[:, 4:8], axis=1, keepdims=True)
    qx, qy, qz, qw = q.T
    yaw = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    yaw = np.where(yaw >= np.pi, yaw - 2.0 * np.pi, yaw)  # arctan2 gives (-pi, pi]; keep [-pi, pi)
    return a[:, 0].copy(), np.column_stack([a[:, 1], a[:, 2], yaw])

