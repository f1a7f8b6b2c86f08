"""`scripts/dev/ab_merge.py rows`: what a merge change is checked with (BENCHMARKS.md, session 18)."""

import json

from tests.scripts_util import load_script


def _module():
    return load_script("scripts/dev/ab_merge.py")


def _row(**kw):
    row = {"pair": 0, "method": "ours", "kind": "overlap", "source": "synthetic", "accepted": True, "success": True,
           "false_merge": False, "reason": "accepted", "overlap_cells": 900, "wall_agree_cells": 120,
           "rot_err_deg": 0.25, "trans_err_m": 0.01, "acceptance_index": 0.995, "ms": 50.0, "cpu_ms": 48.0}
    row.update(kw)
    return row


def test_rows_pass_when_only_the_times_differ_and_fail_on_any_other_field(tmp_path, capsys):
    rows = _module().rows
    old = tmp_path / "old.json"
    old.write_text(json.dumps([_row(), _row(pair=1, rot_err_deg=float("nan"))]))

    def check(*new_rows) -> int:
        new = tmp_path / "new.json"
        new.write_text(json.dumps(list(new_rows)))
        return rows(old, new)

    assert check(_row(ms=70.0, cpu_ms=65.0), _row(pair=1, rot_err_deg=float("nan"))) == 0  # NaN equals NaN here
    assert check(_row(accepted=False), _row(pair=1, rot_err_deg=float("nan"))) == 1
    assert "accepted True -> False" in capsys.readouterr().out
    assert check(_row(trans_err_m=0.01 + 1e-12), _row(pair=1, rot_err_deg=float("nan"))) == 1
    assert check(_row()) == 1  # another number of rows: not the same benchmark
