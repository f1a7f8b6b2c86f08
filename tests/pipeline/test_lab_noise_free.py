"""Issue 3's simulated-data target: in `lab` with a noise-free sensor the SLAM map is within 5 cm of the walls."""

import json

from cslam.cli import main as cli_main


def test_lab_noise_free_maps_within_5cm(tmp_path):
    # The whole default route (81 s simulated, dynamic mode as `cslam run` defaults), so
    # each robot's map covers the room; 30 particles keep it short. Seeds 0-4 at 30 and 100
    # particles give 0.016-0.027 m on the raster, 0.026-0.039 m against the exact faces
    # (BENCHMARKS.md, "On simulated data"): 0.05 m fails only on a real regression.
    rc = cli_main(["run", "--world", "lab", "--noise-free", "--no-ann", "--particles", "30",
                   "--local-workers", "--quiet", "--seed", "0", "--out", str(tmp_path)])
    assert rc == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["run"]["sim_time_s"] > 60.0, m["run"]
    for agent in ("robot_0", "robot_1"):
        r = m["robots"][agent]
        assert r["map_err_mean_m"] < 0.05, (agent, r)
        assert r["map_surf_err_mean_m"] < 0.05, (agent, r)
