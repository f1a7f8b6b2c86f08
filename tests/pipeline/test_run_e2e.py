"""End-to-end `cslam run` on the lab world: files, metrics, map and merge quality."""

import json

import numpy as np
import pytest

from cslam.cli import main as cli_main
from cslam.io.mapserver import load_map
from cslam.io.tum import read_tum


@pytest.fixture(scope="module")
def lab_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    rc = cli_main(["run", "--world", "lab", "--robots", "2", "--particles", "15", "--steps", "160",
                   "--merge-every", "10", "--local-workers", "--quiet", "--gif", "--seed", "3", "--out", str(out)])
    assert rc == 0
    return out


def test_run_writes_every_output(lab_run):
    for name in ["metrics.json", "summary.png", "merged.yaml", "merged.pgm", "transforms.json", "mapping.gif"]:
        assert (lab_run / name).is_file(), name
    import imageio.v2 as imageio

    frames = imageio.mimread(lab_run / "mapping.gif")
    assert len(frames) == 3  # one frame per map exchange: 10, 20, 30 s of a 32 s run
    for agent in ["robot_0", "robot_1"]:
        for name in ["map.yaml", "map.pgm", "trajectory.tum", "ground_truth.tum"]:
            assert (lab_run / agent / name).is_file(), f"{agent}/{name}"
        t_est, _ = read_tum(lab_run / agent / "trajectory.tum")
        t_true, _ = read_tum(lab_run / agent / "ground_truth.tum")
        assert len(t_est) == len(t_true) == 160  # one row per laser reading
        np.testing.assert_allclose(t_est, t_true)
        m = load_map(lab_run / agent / "map.yaml")
        assert m.resolution_m == pytest.approx(0.05)


def test_run_metrics_meet_bounds(lab_run):
    m = json.loads((lab_run / "metrics.json").read_text())
    assert set(m) == {"run", "robots", "merged"}
    assert m["run"]["steps"] == 160
    for agent in ["robot_0", "robot_1"]:
        r = m["robots"][agent]
        # A 5 x 5 m lab with the noisy LDS-01 and 15 particles: walls within 8 cm on average.
        assert r["map_err_mean_m"] < 0.08, r
        # against the exact wall faces, not the raster: within 8 cm as well
        assert r["map_surf_err_mean_m"] < 0.08, r
        assert r["ate_rmse_m"] < 0.15, r
        # the path is drawn at the right size within 3 % (a long-reading laser shows here)
        assert 0.97 < r["traj_scale"] < 1.03, r
        assert r["scans_processed"] > 10
    mg = m["merged"]
    assert mg["n_accepted"] == 1, mg
    tr = mg["transforms"]["robot_1"]
    assert tr["accepted"]
    # The merger never saw the start poses; its transform matches the true one.
    assert tr["trans_err_m"] < 0.15 and tr["rot_err_deg"] < 2.0, tr
    # every exchange is checked against the truth; the last one is the final merge above
    assert len(mg["exchanges"]) == mg["n_merges"] >= 2
    assert mg["exchanges"][-1]["max_trans_err_m"] == pytest.approx(tr["trans_err_m"])
    assert mg["false_merge_exchanges"] == 0 and mg["first_false_merge_t_s"] is None, mg["exchanges"]
    assert mg["map_err_mean_m"] < 0.10
    assert mg["map_surf_err_mean_m"] < 0.10
    transforms = json.loads((lab_run / "transforms.json").read_text())
    assert [t["name"] for t in transforms] == ["robot_0", "robot_1"]
    assert {"dx", "dy", "dyaw", "confidence", "acceptance_index", "accepted"} <= set(transforms[1])


def test_bad_option_exits_with_one_line(capsys, tmp_path):
    rc = cli_main(["run", "--particles", "0", "--out", str(tmp_path)])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--particles" in err[0]
    rc = cli_main(["run", "--merge-confirm", "0", "--out", str(tmp_path)])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--merge-confirm must be an integer >= 1, got 0" in err[0]
    rc = cli_main(["run", "--world", str(tmp_path / "nope.yaml"), "--steps", "2", "--out", str(tmp_path)])
    assert rc == 2
    assert "nope.yaml" in capsys.readouterr().err
