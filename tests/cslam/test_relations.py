"""Kuemmerle relation error: zero for a perfect trajectory, analytic values for known perturbations."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cslam.cli import main as cli_main
from cslam.errors import InputError
from cslam.io.tum import write_tum
from cslam.relations import Relations, load_relations, relation_error, relative_pose

DATA = Path(__file__).resolve().parents[1] / "data"


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a * b for (M,3) planar poses."""
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    return np.column_stack([a[:, 0] + c * b[:, 0] - s * b[:, 1], a[:, 1] + s * b[:, 0] + c * b[:, 1], a[:, 2] + b[:, 2]])


def random_walk(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = 100.0 + 0.1 * np.arange(n)
    steps = np.column_stack([rng.uniform(0.0, 0.3, n), rng.normal(0, 0.02, n), rng.normal(0, 0.2, n)])
    poses = np.zeros((n, 3))
    for i in range(1, n):
        poses[i] = compose(poses[i - 1 : i], steps[i : i + 1])[0]
    poses[:, 2] = (poses[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return t, poses


def relations_from(t: np.ndarray, poses: np.ndarray, i1: np.ndarray, i2: np.ndarray) -> Relations:
    return Relations(t[i1], t[i2], relative_pose(poses[i1], poses[i2]), Path("synthetic.relations"))


def test_perfect_trajectory_has_zero_error() -> None:
    t, truth = random_walk(200, seed=1)
    rng = np.random.default_rng(2)
    i1 = rng.integers(0, 200, 300)
    i2 = rng.integers(0, 200, 300)
    res = relation_error(t, truth, relations_from(t, truth, i1, i2))
    assert res["n_relations"] == 300 and res["n_missing"] == 0 and res["n_nearest"] == 0
    assert res["trans_err_mean_m"] < 1e-12 and res["rot_err_mean_deg"] < 1e-10
    # the metric is relative: moving the whole trajectory rigidly changes nothing
    moved = compose(np.tile([[5.0, -3.0, 2.0]], (200, 1)), truth)
    res2 = relation_error(t, moved, relations_from(t, truth, i1, i2))
    assert res2["trans_err_mean_m"] < 1e-10 and res2["rot_err_mean_deg"] < 1e-8


def test_known_perturbation_gives_analytic_error() -> None:
    t, truth = random_walk(200, seed=3)
    i1 = np.arange(0, 200, 2)  # relations (even -> next odd): odd poses only ever appear as t2
    i2 = i1 + 1
    rel = relations_from(t, truth, i1, i2)
    # each odd pose moved by e in its own frame: delta_est = delta_true * e, so the error is e
    est = truth.copy()
    e = np.array([[0.05, -0.02, 0.03]])
    est[1::2] = compose(truth[1::2], np.repeat(e, 100, axis=0))
    res = relation_error(t, est, rel)
    assert res["trans_err_mean_m"] == pytest.approx(np.hypot(0.05, 0.02), abs=1e-12)
    assert res["trans_err_std_m"] == pytest.approx(0.0, abs=1e-12)
    assert res["rot_err_mean_deg"] == pytest.approx(np.rad2deg(0.03), abs=1e-10)
    # two magnitudes, half each: mean 0.2, population std 0.1, mean square 0.05
    est = truth.copy()
    shift = np.zeros((100, 3))
    shift[:, 0] = np.where(np.arange(100) % 2 == 0, 0.1, 0.3)
    shift[:, 2] = np.where(np.arange(100) % 2 == 0, np.deg2rad(1.0), -np.deg2rad(3.0))
    est[1::2] = compose(truth[1::2], shift)
    res = relation_error(t, est, rel)
    assert res["trans_err_mean_m"] == pytest.approx(0.2, abs=1e-12)
    assert res["trans_err_std_m"] == pytest.approx(0.1, abs=1e-12)
    assert res["trans_err_sq_mean_m2"] == pytest.approx(0.05, abs=1e-12)
    assert res["rot_err_mean_deg"] == pytest.approx(2.0, abs=1e-9)
    assert res["rot_err_std_deg"] == pytest.approx(1.0, abs=1e-9)
    assert res["rot_err_sq_mean_deg2"] == pytest.approx(5.0, abs=1e-8)


def test_timestamp_lookup_exact_nearest_missing() -> None:
    t, truth = random_walk(50, seed=4)
    i1, i2 = np.arange(0, 40), np.arange(6, 46)
    rel = relations_from(t, truth, i1, i2)
    res = relation_error(t + 5e-4, truth, rel)  # within the 1 ms tolerance: exact
    assert res["n_nearest"] == 0 and res["trans_err_mean_m"] < 1e-12
    res = relation_error(t + 0.02, truth, rel)  # 20 ms off: the nearest pose, counted
    assert res["n_nearest"] == 40 and res["n_missing"] == 0 and res["trans_err_mean_m"] < 1e-12
    # keep every other pose: relations on the dropped ones are 0.1 s from any pose: missing
    res = relation_error(t[::2], truth[::2], rel, max_gap_s=0.05)
    both_even = int(np.sum((i1 % 2 == 0) & (i2 % 2 == 0)))
    assert res["n_relations"] == both_even and res["n_missing"] == 40 - both_even
    with pytest.raises(InputError, match="none of the 40 relations"):
        relation_error(t + 100.0, truth, rel)


def test_load_relations_slice_and_errors(tmp_path: Path) -> None:
    rel = load_relations(DATA / "aces_head300.relations")
    assert len(rel) == 31
    assert rel.t1[0] == 90.239599 and rel.t2[0] == 90.719599
    np.testing.assert_array_equal(rel.delta[0], [0.422330, -0.000750, 0.017260])
    cases = [
        ("1 2 0.1 0 0 0 0 0.1\n1 2 3\n", r"r\.rel:2: relation expects 8 fields"),
        ("1 2 0.1 0 0 0 0 zz\n", r"r\.rel:1: field 8 \('zz'\) is not a number"),
        ("1 2 0.1 0 0.5 0 0 0.1\n", r"r\.rel:1: non-planar"),
        ("", r"r\.rel: no relations"),
    ]
    for content, pattern in cases:
        path = tmp_path / "r.rel"
        path.write_text(content)
        with pytest.raises(InputError, match=pattern):
            load_relations(path)


def test_eval_relations_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    t, truth = random_walk(100, seed=5)
    rel_path = tmp_path / "r.relations"
    i1, i2 = np.arange(0, 90), np.arange(3, 93)
    d = relative_pose(truth[i1], truth[i2])
    rows = [f"{t[a]:.6f} {t[b]:.6f} {x:.6f} {y:.6f} 0 0 0 {th:.6f}" for a, b, (x, y, th) in zip(i1, i2, d)]
    rel_path.write_text("\n".join(rows) + "\n")
    traj = tmp_path / "traj.tum"
    write_tum(traj, t, truth)
    out = tmp_path / "out"
    assert cli_main(["eval-relations", str(traj), str(rel_path), "--out", str(out)]) == 0
    printed = json.loads(capsys.readouterr().out)
    written = json.loads((out / "metrics.json").read_text())
    assert printed == written
    assert written["n_relations"] == 90 and written["trans_err_mean_m"] < 2e-6  # 6 decimals in the file
    bad = tmp_path / "bad.relations"
    bad.write_text("1 2 3\n")
    assert cli_main(["eval-relations", str(traj), str(bad)]) == 2
    assert "bad.relations:1:" in capsys.readouterr().err
