"""`cslam run`'s progress shows sim time, scans processed per robot and merges."""

import re

from cslam.runner import RunConfig, simulate


def test_progress_line_reports_scans_processed_per_robot(capsys):
    cfg = RunConfig(world="lab", robots=2, particles=5, ann="none", kinematic=True, merge_every_s=4.0, seed=2,
                    steps=50, workers="local")
    data = simulate(cfg, progress=True)
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("cslam run")]
    assert lines, err
    m = re.search(r"t=(\d+)s scans=(\d+)/(\d+) merges=(\d+) accepted=(\d+)", lines[-1])
    assert m, lines[-1]
    t_s, s0, s1, merges = (int(m.group(k)) for k in (1, 2, 3, 4))
    assert t_s >= 8 and 2 <= merges <= len(data.result.merges)  # the run ends with one more merge
    # The counts are those of the latest exchange: some scans processed, never more than read.
    assert 0 < s0 <= 50 and 0 < s1 <= 50


def test_progress_ends_at_100_percent_when_the_routes_end_before_the_duration(capsys):
    cfg = RunConfig(world="lab", robots=1, particles=5, ann="none", kinematic=True, seed=0, workers="local")
    data = simulate(cfg, progress=True)
    steps = len(data.truth_t["robot_0"])
    assert steps < int(cfg.max_duration_s / 0.2)  # the route ended first
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("cslam run")]
    assert re.search(rf"100%.* {steps}/{steps} ", lines[-1]), lines[-1]
