"""CARMEN log reader (`.clf` / `.log`): FLASER, RLASER, ROBOTLASER1, ODOM, PARAM.

Line formats, as CARMEN's logger writes them (the trailing three fields of every
message are `ipc_timestamp ipc_hostname logger_timestamp`):

    PARAM name value ...
    ODOM x y theta tv rv accel ...
    FLASER n r_1..r_n x y theta odom_x odom_y odom_theta ...     (RLASER alike)
    ROBOTLASER1 type start_angle fov resolution max_range accuracy remission_mode
                n r_1..r_n m rem_1..rem_m laser_x laser_y laser_theta
                robot_x robot_y robot_theta tv rv forward_safety side_safety turn_axis ...

In FLASER/RLASER `x y theta` is the laser's pose and `odom_*` the robot's, so
the laser's mounting offset is their difference (fr079: -0.04 m along x, as
its PARAM robot_frontlaser_offset says). The reading's timestamp is the
ipc_timestamp, the one the Kuemmerle relation files refer to.

Beam angles of the old FLASER/RLASER lines follow CARMEN's own reader
(readlog.c): the first beam at -fov/2, resolution from the PARAM
`laser_front_laser_resolution` when the log has it, else guessed from the beam
count (180/181 -> 1 deg, 360/361 -> 0.5 deg, 400/401 -> 0.25 deg); an even
beam count drops the last beam of the 180-degree sweep (180 beams: -90..+89 deg).

No-returns: a SICK reports "nothing seen" as its maximum value (81.91 in fr079
and mit-csail, 50.0 in aces). `max_range_m` is the smaller of the log's stated
maximum (PARAM robot_front_laser_max, ROBOTLASER1 max_range) and the largest
reading in the log, so those values fall on or above it: no-returns by the
`ScanSpec` rule.

Reversing logged as forward motion (repaired by default): fr079's recorder
wrote the robot's reversing as forward motion. In 513 of its 8951 ODOM lines
the translational velocity tv is negative (about -0.5 m/s), yet the logged x, y
keep moving forward along the heading; the FLASER odometry carries the same
poses, while the scans and the ground-truth relations agree with reversing
(flipping those steps cut the RBPF's relation error from 1.85 m to about
0.35 m at 30 particles). So the reader chains the ODOM increments and negates
the translation (in the robot frame; the rotation is kept) of every increment
that points forward along the heading while the tv of the lines at its two
ends says the robot was reversing (tv < 0 at both, or < 0 at one and <= 0 at
the other). An increment that already moves backward is left alone, so a log
that records reversing correctly is untouched; so are logs without ODOM lines
or with tv never negative (aces). A laser reading's odometry is the repaired
chain at the last ODOM line at or before it, composed with the step from that
line to the reading's own odometry (same rule, tv of that line and the next).
The count is `stats["odom_reversed_steps_repaired"]`; `read_carmen(...,
repair_reversed_odometry=False)` keeps the logged odometry.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np

from cslam.errors import InputError
from cslam.io.logs import LaserReading, LogData, wrap_angle
from cslam.scan import ScanSpec

LASER_TAGS = ("ROBOTLASER1", "FLASER", "RLASER")
_MAX_REASONS = 100


class _BadLine(Exception):
    """A malformed line; the message says what is wrong."""


def _plain(tok: str) -> bool:
    """False for what C's strtod would misread but Python accepts: digit
    separators (`1_5`) and non-ASCII digits (a corrupted byte must not become
    a different number)."""
    return tok.isascii() and "_" not in tok


def _floats(tokens: list[str], first_field: int) -> np.ndarray:
    """Convert tokens to float64, naming the first non-numeric field on failure."""
    try:
        values = np.array(tokens, dtype=np.float64)
        joined = "".join(tokens)
        if _plain(joined):
            return values
    except ValueError:
        pass
    for k, tok in enumerate(tokens):
        try:
            float(tok)
            if not _plain(tok):
                raise ValueError(tok)
        except ValueError:
            raise _BadLine(f"field {first_field + k} ({tok[:20]!r}) is not a number") from None
    # numpy refused what Python's float takes (their grammars differ at the edges)
    return np.array([float(tok) for tok in tokens], dtype=np.float64)


def _int(tok: str) -> int:
    if not _plain(tok):
        raise ValueError(tok)
    return int(tok)


def _int_field(tok: str, k: int, what: str) -> int:
    try:
        value = _int(tok)
    except ValueError:
        raise _BadLine(f"field {k} ({what}) is not an integer: {tok[:20]!r}") from None
    if value <= 0:
        raise _BadLine(f"field {k} ({what}) must be positive, got {value}")
    return value


def _parse_odom(tok: list[str]) -> tuple[float, np.ndarray, float]:
    """(t, pose (3,), tv) of an ODOM line."""
    if len(tok) != 10:
        raise _BadLine(f"ODOM expects 10 fields, got {len(tok)}")
    v = _floats(tok[1:8], 1)
    if not np.all(np.isfinite(v)):
        raise _BadLine("ODOM has a non-finite pose, velocity or timestamp")
    return float(v[6]), v[:3], float(v[3])


def _reversing(tv_a: np.ndarray, tv_b: np.ndarray) -> np.ndarray:
    """True where the tv at a step's two ends says the robot was reversing."""
    return (np.minimum(tv_a, tv_b) < 0.0) & (np.maximum(tv_a, tv_b) <= 0.0)


def _forward(start: np.ndarray, end_xy: np.ndarray) -> np.ndarray:
    """True where the translation from pose `start` (N,3) to `end_xy` (N,2)
    points forward along start's heading."""
    d = end_xy - start[:, :2]
    return d[:, 0] * np.cos(start[:, 2]) + d[:, 1] * np.sin(start[:, 2]) > 0.0


def repair_reversed_steps(
    odom_t: np.ndarray, odom_poses: np.ndarray, odom_tv: np.ndarray, reading_t: np.ndarray, reading_poses: np.ndarray
) -> tuple[np.ndarray, np.ndarray, int]:
    """Flip forward-logged steps taken while tv says reversing (module docstring).

    Negating a step's translation in the robot frame keeps its rotation, so
    the repaired chain has the logged headings and its positions are the
    logged start plus the running sum of the world-frame steps, each with the
    sign of its repair. Poses before the first repair keep their exact values.

    Args:
        odom_t: (K,) increasing ODOM timestamps.
        odom_poses: (K,3) logged ODOM poses.
        odom_tv: (K,) logged translational velocities.
        reading_t: (N,) laser reading timestamps.
        reading_poses: (N,3) logged odometry of the readings.

    Returns:
        (repaired ODOM poses (K,3), repaired reading poses (N,3), number of ODOM steps flipped).
    """
    k = odom_t.shape[0]
    if k < 1:
        return odom_poses, reading_poses, 0
    flip = np.zeros(k, dtype=bool)  # flip[i]: the step from line i-1 to line i
    if k > 1:
        flip[1:] = _reversing(odom_tv[:-1], odom_tv[1:]) & _forward(odom_poses[:-1], odom_poses[1:, :2])
    n_flipped = int(flip.sum())
    sign = np.where(flip, -1.0, 1.0)
    steps = np.zeros((k, 2))
    steps[1:] = np.diff(odom_poses[:, :2], axis=0)
    fixed_odom = odom_poses.copy()
    fixed_odom[:, :2] = odom_poses[0, :2] + np.cumsum(sign[:, None] * steps, axis=0)
    touched = np.cumsum(flip) > 0
    fixed_odom[~touched] = odom_poses[~touched]

    j = np.searchsorted(odom_t, reading_t, side="right") - 1
    has = j >= 0
    jj = np.clip(j, 0, k - 1)
    nxt = np.minimum(jj + 1, k - 1)
    tail_flip = has & _reversing(odom_tv[jj], odom_tv[nxt]) & _forward(odom_poses[jj], reading_poses[:, :2])
    tail_sign = np.where(tail_flip, -1.0, 1.0)
    fixed_read = reading_poses.copy()
    fixed_read[:, :2] = fixed_odom[jj, :2] + tail_sign[:, None] * (reading_poses[:, :2] - odom_poses[jj, :2])
    keep = ~(has & (touched[jj] | tail_flip))
    fixed_read[keep] = reading_poses[keep]
    return fixed_odom, fixed_read, n_flipped


def _parse_flaser(tok: list[str]) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, tuple]:
    """(t, ranges, laser_pose, robot_pose, config=(n,)) of a FLASER/RLASER line."""
    if len(tok) < 2:
        raise _BadLine(f"{tok[0]} line has no beam count")
    n = _int_field(tok[1], 1, "num_readings")
    if len(tok) != n + 11:
        raise _BadLine(f"{tok[0]} with {n} ranges expects {n + 11} fields, got {len(tok)}")
    v = _floats(tok[2 : n + 9], 2)
    _floats([tok[n + 10]], n + 10)  # logger timestamp: must be a number, unused
    tail = v[n:]
    if not np.all(np.isfinite(tail)):
        raise _BadLine(f"{tok[0]} has a non-finite pose or timestamp")
    return float(tail[6]), v[:n], tail[0:3], tail[3:6], (n,)


def _parse_robotlaser(tok: list[str]) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, tuple]:
    """(t, ranges, laser_pose, robot_pose, config) of a ROBOTLASER1 line."""
    if len(tok) < 10:
        raise _BadLine(f"ROBOTLASER1 expects at least 24 fields, got {len(tok)}")
    cfg = _floats(tok[2:7], 2)
    n = _int_field(tok[8], 8, "num_readings")
    if len(tok) < n + 10:
        raise _BadLine(f"ROBOTLASER1 with {n} ranges is truncated ({len(tok)} fields)")
    try:
        m = _int(tok[9 + n])
    except ValueError:
        raise _BadLine(f"field {9 + n} (num_remissions) is not an integer: {tok[9 + n][:20]!r}") from None
    if m < 0:
        raise _BadLine(f"field {9 + n} (num_remissions) is negative")
    if len(tok) != n + m + 24:
        raise _BadLine(f"ROBOTLASER1 with {n} ranges and {m} remissions expects {n + m + 24} fields, got {len(tok)}")
    ranges = _floats(tok[9 : 9 + n], 9)
    k = 10 + n + m
    tail = _floats(tok[k : k + 12], k)
    _floats([tok[k + 13]], k + 13)
    if not (np.all(np.isfinite(tail)) and np.all(np.isfinite(cfg))):
        raise _BadLine("ROBOTLASER1 has a non-finite pose, timestamp or configuration")
    start, fov, res, max_range = (float(x) for x in cfg[:4])
    if res <= 0 or max_range <= 0:
        raise _BadLine("ROBOTLASER1 needs a positive angular resolution and maximum range")
    return float(tail[11]), ranges, tail[0:3], tail[3:6], (n, start, fov, res, max_range)


def _relative(robot: np.ndarray, laser: np.ndarray) -> np.ndarray:
    """(N,3) poses of `laser` in the frames of `robot` (both (N,3) world poses)."""
    dx = laser[:, 0] - robot[:, 0]
    dy = laser[:, 1] - robot[:, 1]
    c, s = np.cos(robot[:, 2]), np.sin(robot[:, 2])
    return np.stack([c * dx + s * dy, -s * dx + c * dy, wrap_angle(laser[:, 2] - robot[:, 2])], axis=1)


def _param_float(params: dict[str, str], name: str) -> float | None:
    try:
        value = float(params[name])
    except (KeyError, ValueError):
        return None
    return value if np.isfinite(value) else None


def _guess_resolution_deg(n: int) -> float:
    """CARMEN's guess for a SICK whose configuration the log does not state."""
    if n in (180, 181):
        return 1.0
    if n in (360, 361):
        return 0.5
    if n in (400, 401):
        return 0.25
    return 180.0 / max(n - 1, 1)


def _flaser_angles(n: int, params: dict[str, str], side: str) -> np.ndarray:
    res_deg = _param_float(params, f"laser_{side}_laser_resolution")
    if res_deg is None or res_deg <= 0 or (n - 1) * res_deg > 360.0:
        res_deg = _guess_resolution_deg(n)
    fov_deg = _param_float(params, f"laser_{side}_laser_fov")
    if fov_deg is None or not (0 < fov_deg <= 360.0):
        # odd counts include both ends of the sweep; even ones drop the last beam
        fov_deg = (n - 1) * res_deg if n % 2 else n * res_deg
    return np.deg2rad(-0.5 * fov_deg + res_deg * np.arange(n))


def _laser_offset(rel: np.ndarray, params: dict[str, str], tag: str) -> tuple[float, float, float]:
    """Mounting offset: from the laser/robot pose pairs when they agree, else PARAM."""
    side = "rear" if tag == "RLASER" else "front"
    param_x = _param_float(params, f"robot_{side}laser_offset")
    median = np.median(rel, axis=0)
    consistent = np.all(np.abs(rel[:, :2] - median[:2]) < 1e-3) and np.all(
        np.abs(wrap_angle(rel[:, 2] - median[2])) < 1e-3
    )
    if consistent:
        if param_x is not None and abs(param_x - median[0]) < 1e-3 and abs(median[1]) < 1e-3:
            median[0], median[1] = param_x, 0.0  # the stated value, without rounding noise
        return tuple(float(np.round(v, 6)) for v in median)  # type: ignore[return-value]
    # laser pose is a corrected pose, not a rigid offset: trust the parameters
    yaw = np.pi if tag == "RLASER" else 0.0
    return (param_x or 0.0, 0.0, float(wrap_angle(yaw)))


def read_carmen(
    path: str | Path,
    *,
    skip_bad: bool = False,
    laser: str | None = None,
    max_range_m: float | None = None,
    repair_reversed_odometry: bool = True,
) -> LogData:
    """Read a CARMEN log.

    Args:
        path: the log file.
        skip_bad: skip malformed laser/ODOM/PARAM lines (and laser lines whose
            timestamp does not increase) and count them instead of raising.
        laser: "FLASER", "RLASER" or "ROBOTLASER1"; default the first present
            of ROBOTLASER1, FLASER, RLASER. Other laser lines are ignored.
        max_range_m: no-return threshold; default from the log (module docstring).
        repair_reversed_odometry: flip odometry steps logged forward while tv
            says the robot reversed (module docstring); False keeps the log's.

    Returns:
        LogData with one reading per laser line.

    Raises:
        InputError: `file:line: what` for a malformed line; empty file; no laser lines.
    """
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8", errors="replace")
    except OSError as exc:
        raise InputError(f"{path}: cannot read: {exc.strerror or exc}") from None
    lines = text.splitlines()
    if not any(line.strip() for line in lines):
        raise InputError(f"{path}: empty file")

    tags: Counter[str] = Counter()
    buckets: dict[str, list[tuple[int, list[str]]]] = {t: [] for t in (*LASER_TAGS, "ODOM", "PARAM")}
    for lineno, line in enumerate(lines, start=1):
        tok = line.split()
        if not tok or tok[0].startswith("#"):
            continue
        tags[tok[0]] += 1
        if tok[0] in buckets:
            buckets[tok[0]].append((lineno, tok))

    if laser is None:
        laser = next((t for t in LASER_TAGS if buckets[t]), None)
        if laser is None:
            raise InputError(f"{path}: no laser lines ({', '.join(LASER_TAGS)}) in {len(lines)} lines")
    elif laser not in LASER_TAGS:
        raise InputError(f"laser: must be one of {', '.join(LASER_TAGS)}, got {laser!r}")
    elif not buckets[laser]:
        raise InputError(f"{path}: no {laser} lines")

    bad: list[tuple[int, str]] = []

    params: dict[str, str] = {}
    for lineno, tok in buckets["PARAM"]:
        if len(tok) < 3:
            bad.append((lineno, f"PARAM expects a name and a value, got {len(tok)} fields"))
            continue
        params[tok[1]] = tok[2]

    odom_t: list[float] = []
    odom_p: list[np.ndarray] = []
    odom_tv: list[float] = []
    duplicates = 0
    for lineno, tok in buckets["ODOM"]:
        try:
            t, pose, tv = _parse_odom(tok)
        except _BadLine as exc:
            bad.append((lineno, str(exc)))
            continue
        if odom_t and t <= odom_t[-1]:
            if t == odom_t[-1] and np.array_equal(pose, odom_p[-1]):
                duplicates += 1  # a re-sent message (aces has one): same data, nothing lost
                continue
            bad.append((lineno, f"ODOM timestamp {t:.6f} does not increase (previous {odom_t[-1]:.6f})"))
            continue
        odom_t.append(t)
        odom_p.append(pose)
        odom_tv.append(tv)

    parse = _parse_robotlaser if laser == "ROBOTLASER1" else _parse_flaser
    parsed: list[tuple[int, tuple]] = []
    for lineno, tok in buckets[laser]:
        try:
            parsed.append((lineno, parse(tok)))
        except _BadLine as exc:
            bad.append((lineno, str(exc)))

    # one beam geometry per log: lines that disagree with most of them are malformed
    if parsed:
        config = Counter(p[4] for _, p in parsed).most_common(1)[0][0]
        kept = []
        for lineno, p in parsed:
            if p[4] != config:
                bad.append((lineno, f"{laser} configuration {p[4]} differs from the log's {config}"))
            else:
                kept.append((lineno, p))
        parsed = kept

    readings_rows: list[tuple[int, tuple]] = []
    last_t = -np.inf
    for lineno, p in parsed:
        if p[0] <= last_t:
            bad.append((lineno, f"{laser} timestamp {p[0]:.6f} does not increase (previous {last_t:.6f})"))
            continue
        last_t = p[0]
        readings_rows.append((lineno, p))

    bad.sort()
    if bad and not skip_bad:
        lineno, what = bad[0]
        raise InputError(f"{path}:{lineno}: {what}")
    if not readings_rows:
        raise InputError(f"{path}: no valid {laser} lines ({len(buckets[laser])} found, all malformed)")

    t = np.array([p[0] for _, p in readings_rows])
    with np.errstate(over="ignore"):  # a range beyond float32 (> 3.4e38) becomes inf: a no-return
        ranges = np.array([p[1] for _, p in readings_rows], dtype=np.float32)
    laser_poses = np.array([p[2] for _, p in readings_rows])
    robot_poses = np.array([p[3] for _, p in readings_rows])
    robot_poses[:, 2] = wrap_angle(robot_poses[:, 2])

    n = ranges.shape[1]
    side = "rear" if laser == "RLASER" else "front"
    if laser == "ROBOTLASER1":
        _, start, _fov, res, declared_max = config
        angles = start + res * np.arange(n)
    else:
        angles = _flaser_angles(n, params, side)
        declared_max = _param_float(params, f"robot_{side}_laser_max")
    if max_range_m is None:
        finite = ranges[np.isfinite(ranges)]
        observed = float(finite.max()) if finite.size else np.inf
        max_range_m = min(declared_max, observed) if declared_max and declared_max > 0 else observed
        if not np.isfinite(max_range_m) or max_range_m <= 0:
            raise InputError(f"{path}: no finite positive range in any {laser} line")
    # ranges are float32: a threshold just above float32(v) would make the
    # no-return value v a return once ranges are widened to float64
    max_range_m = min(float(max_range_m), float(np.float32(max_range_m)))
    offset = _laser_offset(_relative(robot_poses, laser_poses), params, laser)
    spec = ScanSpec(angles, 0.0, float(max_range_m), offset)

    odometry = None
    n_repaired = 0
    if odom_t:
        odom_poses = np.array(odom_p)
        odom_poses[:, 2] = wrap_angle(odom_poses[:, 2])
        odom_times = np.array(odom_t)
        if repair_reversed_odometry:
            odom_poses, robot_poses, n_repaired = repair_reversed_steps(
                odom_times, odom_poses, np.array(odom_tv), t, robot_poses
            )
        odometry = (odom_times, odom_poses)
    readings = [LaserReading(float(t[i]), ranges[i], robot_poses[i]) for i in range(len(t))]
    known = {*LASER_TAGS, "ODOM", "PARAM"}
    ignored = sum(c for tag, c in tags.items() if tag not in known) + sum(
        len(buckets[tg]) for tg in LASER_TAGS if tg != laser
    )
    stats = {f"lines_{tag}": c for tag, c in sorted(tags.items())}
    stats["readings"] = len(readings)
    stats["duplicate_odom_lines"] = duplicates
    stats["odom_reversed_steps_repaired"] = n_repaired
    return LogData(
        readings=readings,
        spec=spec,
        skipped_lines=len(bad),
        source=path,
        odometry=odometry,
        ignored_lines=ignored,
        skip_reasons=[f"{path}:{ln}: {what}" for ln, what in bad[:_MAX_REASONS]],
        params=params,
        stats=stats,
    )
