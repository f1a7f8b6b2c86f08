"""Property-based tests (hypothesis) of the parsers and of the grid / transform maths.

Each property says what must hold for every input hypothesis can think of; the
example counts keep the whole file to a few seconds.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cslam.errors import InputError
from cslam.io.carmen import read_carmen
from cslam.io.tum import read_tum, write_tum
from cslam.maps import OccupancyMap
from cslam.metrics import compose, inverse, transform_points, wrap_angle
from cslam.relations import Relations, relation_error
from cslam.scan import ScanSpec
from cslam.trajectory import poses_at_readings

FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
PI = np.pi

finite = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False, allow_infinity=False)
angle = st.floats(min_value=-PI, max_value=PI, exclude_max=True, allow_nan=False)
pose_st = st.tuples(finite, finite, angle).map(lambda p: np.array(p, dtype=np.float64))


def _angdiff(a, b) -> np.ndarray:
    """Smallest signed difference of two angles, robust at the +-pi seam."""
    return np.abs(np.angle(np.exp(1j * (np.asarray(a) - np.asarray(b)))))


@pytest.fixture(scope="module")
def work_dir(tmp_path_factory) -> Path:
    """One folder for the module's examples, each rewriting its files (hypothesis runs a
    body many times; mkdtemp per example left thousands of folders behind). pytest
    removes it with its other temporary folders. Fixture arguments come first: `given`
    fills the rightmost ones."""
    return tmp_path_factory.mktemp("prop")


# ---------------------------------------------------------------- CARMEN


@st.composite
def carmen_logs(draw) -> dict:
    """A valid CARMEN log (FLASER + ODOM lines) and the values it encodes."""
    n = draw(st.integers(min_value=3, max_value=24))
    k = draw(st.integers(min_value=1, max_value=5))
    ranges = draw(st.lists(st.lists(st.integers(0, 50_000), min_size=n, max_size=n), min_size=k, max_size=k))
    poses = draw(st.lists(st.tuples(st.integers(-10**7, 10**7), st.integers(-10**7, 10**7),
                                    st.integers(-3_141_592, 3_141_592)), min_size=k, max_size=k))
    # a log with no positive range at all is refused (tested in test_carmen.py)
    for row in ranges:
        row[0] = max(row[0], 1)
    steps = draw(st.lists(st.integers(1, 10**6), min_size=k, max_size=k))
    t_us = 10**6 * 100 + np.cumsum(steps)  # microseconds: exact in %.6f
    lines, laser_linenos = [], []
    for i in range(k):
        x, y, th = (f"{v / 1e6:.6f}" for v in poses[i])
        ts = f"{t_us[i] / 1e6:.6f}"
        lines.append(f"ODOM {x} {y} {th} 0.100000 0.000000 0.000000 {ts} nohost {ts}")
        rs = " ".join(f"{r / 1000:.3f}" for r in ranges[i])
        lines.append(f"FLASER {n} {rs} {x} {y} {th} {x} {y} {th} {ts} nohost {ts}")
        laser_linenos.append(len(lines))
    return {
        "text": "\n".join(lines) + "\n",
        "n": n,
        "t": t_us / 1e6,
        "ranges": np.array(ranges, dtype=np.float64) / 1000.0,
        "poses": np.array(poses, dtype=np.float64) / 1e6,
        "laser_linenos": laser_linenos,
    }


def _values(data) -> dict:
    return {
        "t": data.timestamps,
        "ranges": data.ranges,
        "odom": data.odom_poses,
        "angles": data.spec.angles_rad,
        "max_range": data.spec.max_range_m,
        "offset": data.spec.laser_offset,
        "odometry": data.odometry,
    }


def _same(a: dict, b: dict) -> bool:
    return (
        np.array_equal(a["t"], b["t"])
        and np.array_equal(a["ranges"], b["ranges"])
        and np.array_equal(a["odom"], b["odom"])
        and np.array_equal(a["angles"], b["angles"])
        and a["max_range"] == b["max_range"]
        and a["offset"] == b["offset"]
        and np.array_equal(a["odometry"][0], b["odometry"][0])
        and np.array_equal(a["odometry"][1], b["odometry"][1])
    )


@FAST
@given(carmen_logs())
def test_carmen_valid_logs_round_trip(work_dir: Path, log: dict) -> None:
    path = work_dir / "prop.clf"
    path.write_text(log["text"])
    data = read_carmen(path)
    assert data.skipped_lines == 0 and len(data.readings) == len(log["t"])
    np.testing.assert_array_equal(data.timestamps, log["t"])
    np.testing.assert_array_equal(data.ranges, log["ranges"].astype(np.float32))
    expected_pose = log["poses"].copy()
    expected_pose[:, 2] = np.where(expected_pose[:, 2] >= PI, expected_pose[:, 2] - 2 * PI, expected_pose[:, 2])
    np.testing.assert_array_equal(data.odom_poses, expected_pose)
    np.testing.assert_array_equal(data.odometry[0], log["t"])
    assert data.spec.n_beams == log["n"]
    # no PARAM: the largest reading is the no-return threshold, so it (and only it) is invalid
    assert data.spec.max_range_m == np.float32(log["ranges"].max())
    valid = data.spec.valid_mask(data.ranges)
    np.testing.assert_array_equal(valid, (data.ranges > 0) & (data.ranges < data.spec.max_range_m))
    assert data.spec.laser_offset == (0.0, 0.0, 0.0)


# A corruption that is indistinguishable from a valid edit (a digit changed, an
# exponent added) cannot be detected, so these characters are not inserted.
_NUMBER_CHARS = set("0123456789.eE+-_")
_STRICT_NUMBER = re.compile(r"^[+-]?((\d+\.?\d*|\.\d+)([eE][+-]?\d+)?|nan|inf|infinity)$", re.IGNORECASE | re.ASCII)
_insert_chars = st.characters(codec="utf-8").filter(lambda c: c not in _NUMBER_CHARS and c not in "\r\n")
_junk_token = st.text(st.characters(codec="utf-8"), min_size=1, max_size=6).filter(
    lambda s: len(s.split()) == 1 and len(s.splitlines()) == 1 and not _STRICT_NUMBER.match(s.split()[0])
).map(lambda s: s.split()[0])


@st.composite
def corruptions(draw, log: dict) -> tuple[str, int]:
    """One corruption of one line (never its tag, which would make it another message)."""
    lines = log["text"].splitlines()
    idx = draw(st.integers(0, len(lines) - 1))
    tok = lines[idx].split(" ")
    kind = draw(st.sampled_from(["delete", "insert", "replace", "truncate", "char"]))
    if kind == "delete":
        del tok[draw(st.integers(1, len(tok) - 1))]
        new = " ".join(tok)
    elif kind == "insert":
        tok.insert(draw(st.integers(1, len(tok))), draw(st.one_of(_junk_token, st.just("1.0"))))
        new = " ".join(tok)
    elif kind == "replace":
        tok[draw(st.integers(1, len(tok) - 1))] = draw(_junk_token)
        new = " ".join(tok)
    elif kind == "truncate":
        new = lines[idx][: draw(st.integers(len(tok[0]) + 1, len(lines[idx]) - 1))]
    else:
        pos = draw(st.integers(len(tok[0]) + 1, len(lines[idx])))
        new = lines[idx][:pos] + draw(_insert_chars) + lines[idx][pos:]
    lines[idx] = new
    return "\n".join(lines) + "\n", idx + 1


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_carmen_corrupted_line_same_values_or_line_numbered_error(work_dir: Path, data) -> None:
    log = data.draw(carmen_logs())
    good = work_dir / "good.clf"
    good.write_text(log["text"])
    reference = _values(read_carmen(good))
    text, lineno = data.draw(corruptions(log))
    bad = work_dir / "bad.clf"
    bad.write_bytes(text.encode("utf-8"))
    try:
        parsed = read_carmen(bad)
    except InputError as exc:
        # the error names the file and the corrupted line
        assert str(exc).startswith(f"{bad}:{lineno}: "), (str(exc), lineno)
        return
    assert _same(_values(parsed), reference), f"corrupted line {lineno} parsed to different values:\n{text}"


@FAST
@given(carmen_logs(), st.data())
def test_carmen_corrupted_tag_only_drops_that_line(work_dir: Path, log: dict, data) -> None:
    lines = log["text"].splitlines()
    idx = data.draw(st.sampled_from([i - 1 for i in log["laser_linenos"]]))
    lines[idx] = "X" + lines[idx]
    path = work_dir / "tag.clf"
    path.write_text("\n".join(lines) + "\n")
    if len(log["laser_linenos"]) == 1:
        with pytest.raises(InputError, match="no laser lines"):
            read_carmen(path)
        return
    parsed = read_carmen(path)
    # an unknown message type is not an error (logs hold many), but it is counted
    assert parsed.ignored_lines == 1 and len(parsed.readings) == len(log["t"]) - 1


def test_carmen_rejects_what_strtod_would_misread(tmp_path: Path) -> None:
    """Regression of a property-test finding: `1_5` and non-ASCII digits parsed as numbers."""
    base = "FLASER 3 1.0 2.0 3.0 0 0 0 0 0 0 5.0 host 5.0\n"
    for bad_tok, field in (("2_0", 3), ("\u0662.0", 3)):
        p = tmp_path / "x.clf"
        p.write_text(base.replace(" 2.0 ", f" {bad_tok} "))
        with pytest.raises(InputError, match=rf"x.clf:1: field {field} .* is not a number"):
            read_carmen(p)
    p = tmp_path / "n.clf"
    p.write_text(base.replace("FLASER 3", "FLASER \u0663"))
    with pytest.raises(InputError, match=r"n.clf:1: field 1 \(num_readings\) is not an integer"):
        read_carmen(p)


# ---------------------------------------------------------------- TUM


@FAST
@given(st.lists(st.tuples(st.integers(1, 10**6), st.floats(-1e4, 1e4), st.floats(-1e4, 1e4),
                          st.floats(-50.0, 50.0)), min_size=1, max_size=30))
def test_tum_write_read_round_trip(work_dir: Path, rows) -> None:
    t = 1000.0 + np.cumsum([r[0] for r in rows]) / 1e6
    poses = np.array([[r[1], r[2], r[3]] for r in rows])
    path = work_dir / "traj.tum"
    write_tum(path, t, poses)
    t2, poses2 = read_tum(path)
    np.testing.assert_allclose(t2, t, atol=5e-7, rtol=0)
    np.testing.assert_allclose(poses2[:, :2], poses[:, :2], atol=6e-10, rtol=0)
    assert np.all(_angdiff(poses2[:, 2], poses[:, 2]) < 1e-8)
    assert np.all((poses2[:, 2] >= -PI) & (poses2[:, 2] < PI))


# ---------------------------------------------------------------- SE(2)


@FAST
@given(pose_st, pose_st, pose_st)
def test_se2_group_identities(a, b, c) -> None:
    zero = np.zeros(3)
    for p in (compose(a, inverse(a)), compose(inverse(a), a)):
        np.testing.assert_allclose(p[:2], zero[:2], atol=1e-9)
        assert _angdiff(p[2], 0.0) < 1e-12
    aa = inverse(inverse(a))
    np.testing.assert_allclose(aa[:2], a[:2], atol=1e-9)
    assert _angdiff(aa[2], a[2]) < 1e-12
    left, right = compose(compose(a, b), c), compose(a, compose(b, c))
    np.testing.assert_allclose(left[:2], right[:2], atol=1e-8)
    assert _angdiff(left[2], right[2]) < 1e-12
    # inverse of a product reverses the order
    lhs, rhs = inverse(compose(a, b)), compose(inverse(b), inverse(a))
    np.testing.assert_allclose(lhs[:2], rhs[:2], atol=1e-8)


@settings(max_examples=300, deadline=None)
@given(st.one_of(st.floats(-1e6, 1e6), st.sampled_from([PI, -PI, 3 * PI, -3 * PI,
                                                       float(np.nextafter(-PI, -4)), float(np.nextafter(PI, 0))])))
def test_wrap_angle_range_and_equivalence(a: float) -> None:
    w = float(wrap_angle(a))
    # closed at +pi: metrics.wrap_angle returns +pi for a just below -pi (reported to the lead)
    assert -PI <= w < PI
    assert abs(np.sin(w) - np.sin(a)) < 1e-9 and abs(np.cos(w) - np.cos(a)) < 1e-9
    if -PI <= a < PI:
        assert _angdiff(w, a) < 1e-12


@FAST
@given(pose_st, pose_st, st.lists(st.tuples(finite, finite), min_size=1, max_size=20))
def test_transform_points_consistent_with_compose(a, b, pts) -> None:
    p = np.array(pts)
    np.testing.assert_allclose(transform_points(compose(a, b), p), transform_points(a, transform_points(b, p)),
                               atol=1e-8)
    np.testing.assert_allclose(transform_points(inverse(a), transform_points(a, p)), p, atol=1e-8)
    # a pose maps the origin of its frame to its own position, and distances are kept
    np.testing.assert_allclose(transform_points(a, np.zeros((1, 2)))[0], a[:2], atol=1e-12)
    d0 = np.linalg.norm(p - p[0], axis=1)
    q = transform_points(a, p)
    np.testing.assert_allclose(np.linalg.norm(q - q[0], axis=1), d0, atol=1e-8)


# ---------------------------------------------------------------- ScanSpec


@FAST
@given(
    st.floats(0.0, 5.0),
    st.floats(0.01, 100.0),
    st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.just(0.0), st.just(-0.0)),
             min_size=1, max_size=50),
)
def test_scan_valid_mask_never_accepts_bad_readings(min_r: float, span: float, ranges) -> None:
    spec = ScanSpec(np.zeros(len(ranges)), min_r, min_r + span)
    r64 = np.array(ranges, dtype=np.float64)
    with np.errstate(over="ignore"):  # huge doubles become inf in float32: still no-returns
        r32 = r64.astype(np.float32)
    for r in (r64, r32):
        m = spec.valid_mask(r)
        assert m.dtype == bool and m.shape == r.shape
        bad = ~np.isfinite(r) | (r <= 0) | (r >= spec.max_range_m) | (r < spec.min_range_m)
        assert not np.any(m & bad)
        # and everything else is a return
        assert np.all(m | bad)


# ---------------------------------------------------------------- OccupancyMap


@FAST
@given(st.floats(0.01, 1.0), st.tuples(st.floats(-100, 100), st.floats(-100, 100)),
       st.lists(st.tuples(st.integers(-500, 500), st.integers(-500, 500)), min_size=1, max_size=30),
       st.lists(st.tuples(st.floats(0.0, 0.999), st.floats(0.0, 0.999)), min_size=1, max_size=30))
def test_occupancy_cell_of_centres_of_round_trip(res, origin, cells, fracs) -> None:
    m = OccupancyMap(np.zeros((4, 5)), res, origin)
    ixy = np.array(cells, dtype=np.int64)
    np.testing.assert_array_equal(m.cell_of(m.centres_of(ixy)), ixy)
    # any point strictly inside a cell maps to that cell
    f = np.array(fracs)[: len(ixy)]
    ixy = ixy[: len(f)]
    pts = (ixy + 0.01 + 0.98 * f) * res + np.array(origin)
    np.testing.assert_array_equal(m.cell_of(pts), ixy)
    # and a cell's centre is half a cell from its lower-left corner
    np.testing.assert_allclose(m.centres_of(ixy) - (ixy * res + np.array(origin)), 0.5 * res, atol=1e-9)


# ---------------------------------------------------------------- relation error


@st.composite
def trajectories(draw):
    n = draw(st.integers(3, 25))
    steps = draw(st.lists(st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(-0.5, 0.5)),
                          min_size=n, max_size=n))
    poses = [np.zeros(3)]
    for s in steps[1:]:
        poses.append(compose(poses[-1], np.array(s)))
    return np.arange(n, dtype=np.float64) * 0.2, np.array(poses)


@FAST
@given(trajectories(), pose_st, st.data())
def test_relation_error_invariant_under_rigid_transform(traj, g, data) -> None:
    t, poses = traj
    m = data.draw(st.integers(1, 10))
    pairs = np.array(data.draw(st.lists(st.tuples(st.integers(0, len(t) - 1), st.integers(0, len(t) - 1)),
                                        min_size=m, max_size=m)))
    noise = np.array(data.draw(st.lists(st.tuples(st.floats(-0.1, 0.1), st.floats(-0.1, 0.1), st.floats(-0.1, 0.1)),
                                        min_size=m, max_size=m)))
    from cslam.relations import relative_pose

    true_delta = compose(relative_pose(poses[pairs[:, 0]], poses[pairs[:, 1]]), noise)
    rel = Relations(t[pairs[:, 0]], t[pairs[:, 1]], true_delta, Path("prop.relations"))
    base = relation_error(t, poses, rel)
    moved = relation_error(t, compose(g, poses), rel)
    for key in ("trans_err_mean_m", "trans_err_max_m"):
        assert abs(base[key] - moved[key]) < 1e-7, key
    for key in ("rot_err_mean_deg", "rot_err_max_deg"):
        assert abs(base[key] - moved[key]) < 1e-7, key
    assert base["n_relations"] == moved["n_relations"] == m
    # the error of the exact relations is zero
    exact = Relations(rel.t1, rel.t2, relative_pose(poses[pairs[:, 0]], poses[pairs[:, 1]]), rel.source)
    assert relation_error(t, compose(g, poses), exact)["trans_err_max_m"] < 1e-8


# ---------------------------------------------------------------- poses_at_readings


@FAST
@given(trajectories(), pose_st)
def test_poses_at_readings_identity_when_every_reading_processed(traj, map_from_odom) -> None:
    _, odom = traj
    n = len(odom)
    processed = compose(map_from_odom, odom)
    out = poses_at_readings(odom, np.arange(n), processed)
    np.testing.assert_allclose(out[:, :2], processed[:, :2], atol=1e-9)
    assert np.all(_angdiff(out[:, 2], processed[:, 2]) < 1e-9)


@FAST
@given(trajectories(), pose_st, st.data())
def test_poses_at_readings_fills_gaps_with_odometry(traj, map_from_odom, data) -> None:
    # when the filter's poses are the odometry moved rigidly, every filled-in pose is too
    _, odom = traj
    n = len(odom)
    idx = np.array(sorted(data.draw(st.sets(st.integers(0, n - 1), min_size=1, max_size=n))))
    out = poses_at_readings(odom, idx, compose(map_from_odom, odom[idx]))
    expected = compose(map_from_odom, odom)
    np.testing.assert_allclose(out[:, :2], expected[:, :2], atol=1e-8)
    assert np.all(_angdiff(out[:, 2], expected[:, 2]) < 1e-9)


# ---------------------------------------------------------------- the fuzz harness (cslam.fuzz)


def _planted(blob: bytes, work: Path) -> None:
    """A parser with two planted bugs and a documented error."""
    if b"KEY" in blob:
        raise KeyError("planted")
    if len(blob) % 3 == 0:
        raise InputError("fuzz.txt:1: bad")
    if b"\x00" in blob:
        np.float32(1e39)  # an overflow warning: the harness counts it as a finding


def test_fuzz_harness_finds_planted_bugs_and_spares_documented_errors(tmp_path: Path) -> None:
    from cslam.fuzz import Target, fuzz_mutate, mutate

    rng = np.random.default_rng(3)
    seeds = [b"hello world KE Y", b"bad input", b"plain text"]
    # the mutator is deterministic for a seed and changes its input
    a = [mutate(seeds[0], np.random.default_rng(5), seeds) for _ in range(3)]
    assert a == [mutate(seeds[0], np.random.default_rng(5), seeds) for _ in range(3)] and a[0] != seeds[0]
    assert any(mutate(s, rng, seeds) != s for s in seeds)
    # seeds must parse; a splice of the two makes "hello KEY ok"
    report = fuzz_mutate(Target("planted", _planted, [b"hello KE", b"Y ok"], (InputError,)), 2.0, tmp_path, seed=1)
    sigs = {f["signature"].split(" at ")[0] for f in report["findings"]}
    assert sigs == {"KeyError", "RuntimeWarning"}
    assert report["execs"] > 100 and report["rejected"] > 0 and report["parsed"] > 0
    key = next(f for f in report["findings"] if f["signature"].startswith("KeyError"))
    assert b"KEY" in Path(key["input"]).read_bytes()
    assert "KeyError: 'planted'" in Path(key["input"]).with_suffix(".txt").read_text()


def test_fuzz_carmen_short_run_finds_nothing(tmp_path: Path) -> None:
    from cslam.fuzz import fuzz_mutate, targets

    report = fuzz_mutate(targets()["carmen"], 3.0, tmp_path, seed=7)
    assert report["execs"] > 50 and report["parsed"] > 0 and report["rejected"] > 0
    assert report["findings"] == [], report["findings"]


def test_tum_and_relations_reject_digit_separators_and_unicode_digits(tmp_path: Path) -> None:
    from cslam.relations import load_relations

    good_tum = "1.0 0.5 0.25 0 0 0 0 1\n"
    for bad, field in (("0_5", 2), ("\u0660.5", 2)):
        p = tmp_path / "t.tum"
        p.write_text(good_tum.replace("0.5", bad, 1))
        with pytest.raises(InputError, match=rf"t.tum:1: field {field} .* is not a number"):
            read_tum(p)
    p = tmp_path / "r.relations"
    p.write_text("1.0 2_0 0.1 0 0 0 0 0.5\n")
    with pytest.raises(InputError, match=r"r.relations:1: field 2 \('2_0'\) is not a number"):
        load_relations(p)


def test_relation_error_refuses_non_finite_trajectories() -> None:
    rel = Relations(np.array([0.0]), np.array([0.2]), np.array([[0.1, 0.0, 0.0]]), Path("x.relations"))
    t = np.array([0.0, 0.2])
    with pytest.raises(ValueError, match="must be finite"):
        relation_error(t, np.array([[0, 0, 0], [np.nan, 0, 0]], dtype=float), rel)
    with pytest.raises(ValueError, match="must be finite"):
        relation_error(np.array([0.0, np.nan]), np.zeros((2, 3)), rel)


def test_poses_at_readings_hangs_each_reading_off_the_nearest_processed_one() -> None:
    # Odometry drifts 0.1 m per reading along x; the filter's poses at readings 0 and 4
    # are the truth (x = 0 and 4 * 0.9). Readings 1-2 go forward from 0, reading 3
    # (nearer 4 in time) backward from 4, so its error is one step's drift, not three.
    odom = np.array([[1.0 * k, 0.0, 0.0] for k in range(6)])
    truth_x = 0.9 * np.arange(6)
    idx = np.array([0, 4])
    poses = np.array([[0.0, 0.0, 0.0], [truth_x[4], 0.0, 0.0]])
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0])
    out = poses_at_readings(odom, idx, poses, t)
    np.testing.assert_allclose(out[:, 0], [0.0, 1.0, 2.0, truth_x[4] - 1.0, truth_x[4], truth_x[4] + 1.0])
    # By time, not index: reading 2 closer in time to reading 4 is taken from it.
    t_uneven = np.array([0.0, 1.0, 3.5, 3.6, 4.0, 5.0])
    out = poses_at_readings(odom, idx, poses, t_uneven)
    assert out[2, 0] == truth_x[4] - 2.0
    # A tie (reading 2, two steps from each) goes to the one before.
    assert poses_at_readings(odom, idx, poses, t)[2, 0] == 2.0
    with pytest.raises(ValueError, match="t_all"):
        poses_at_readings(odom, idx, poses, t[:3])
