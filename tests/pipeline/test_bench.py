"""`cslam bench` runs its sections and writes their figures as it goes."""

import json

from cslam.cli import main as cli_main


def test_bench_quick_sections_write_metrics(tmp_path, monkeypatch):
    monkeypatch.setenv("CSLAM_DATASETS", str(tmp_path / "absent"))
    rc = cli_main(["bench", "--quick", "--only", "ann,logs", "--out", str(tmp_path)])
    assert rc == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["ann"]["ms_per_scan_batch"] > 0
    assert m["ann"]["ann_over_identity"] > 0
    # No datasets folder: the section says so instead of failing or inventing figures.
    assert "skipped" in m["logs"] and "absent" in m["logs"]["skipped"]


def test_bench_unknown_section_is_refused(tmp_path, capsys):
    assert cli_main(["bench", "--only", "gpu", "--out", str(tmp_path)]) == 2
    assert "gpu" in capsys.readouterr().err
