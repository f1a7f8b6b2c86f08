"""`scripts/dev/run_pairs.py`: every robot pair of a `cslam run` folder against the truth (BENCHMARKS.md, session 20)."""

import json
import shutil
from pathlib import Path

from tests.scripts_util import load_script

DATA = Path(__file__).resolve().parents[1] / "data" / "loop_alias"


def _module():
    return load_script("scripts/dev/run_pairs.py")


def _run_folder(tmp_path: Path) -> Path:
    """The `loop_alias` maps laid out as a `cslam run` folder, with their true start poses."""
    run = tmp_path / "loop_s1"
    for name in ("robot_0", "robot_1"):
        (run / name).mkdir(parents=True)
        shutil.copy(DATA / f"{name}.pgm", run / name / f"{name}.pgm")
        shutil.copy(DATA / f"{name}.yaml", run / name / "map.yaml")
    starts = {"robot_0": [3.0, 0.7, 0.0], "robot_1": [11.3, 3.0, 1.5707963267948966]}  # tests/data/README.md
    (run / "metrics.json").write_text(json.dumps({"robots": {k: {"start_pose_world": v} for k, v in starts.items()}}))
    return run


def test_a_pair_the_maps_allow_is_measured_against_the_truth(tmp_path):
    (row,) = _module().pair_rows(_run_folder(tmp_path))
    assert (row["a"], row["b"]) == ("robot_0", "robot_1")
    # the maps support the truth on their own, and the merger finds it (the ring's
    # half-turn alias lies 10.8 m away)
    assert row["truth_passes"] and row["truth_acceptance_index"] > 0.98
    assert row["accepted"] and row["rot_err_deg"] < 1.0 and row["trans_err_m"] < 0.05


def test_a_folder_without_metrics_is_refused(tmp_path, capsys):
    assert _module().main([str(tmp_path)]) == 2
    assert "no metrics.json" in capsys.readouterr().err
