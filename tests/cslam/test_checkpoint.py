"""Checkpoints: a filter saved and restored continues exactly as the one that never stopped."""

from __future__ import annotations

import filecmp
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cslam import checkpoint
from cslam.bench_rbpf import room_segments, square_route, synthetic_log
from cslam.config import get_profile
from cslam.errors import InputError
from cslam.rbpf import Rbpf
from cslam.scan import ScanSpec

DATA = Path(__file__).resolve().parents[1] / "data"


def _log_and_config(particles: int = 20):
    spec = ScanSpec.lds01()
    cfg = get_profile("turtlebot3")
    # every reading processed, and resampling at every scan, so both paths of the update run
    cfg = replace(cfg, filter=replace(cfg.filter, particles=particles, linear_update=0.0, angular_update=0.0,
                                      temporal_update=-1.0, resample_threshold=1.0)).validate()
    t, _, odom, ranges = synthetic_log(spec, room_segments(6.0, 5.0), square_route(6.0, 5.0),
                                       np.random.default_rng(3), step_m=0.1, range_std_m=0.01)
    return spec, cfg, t, odom, ranges


def _same_filter(a: Rbpf, b: Rbpf) -> None:
    for name in ("poses", "log_weights", "weight_sums", "node_of"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert np.array_equal(a.grids.tables, b.grids.tables) and np.array_equal(a.grids.refcount, b.grids.refcount)
    used = np.flatnonzero(a.grids.refcount > 0)
    assert np.array_equal(a.grids.pool[used], b.grids.pool[used])
    assert np.array_equal(a.grids.bits[used], b.grids.bits[used])
    ta, tb = a.trajectory_of(a.best_particle), b.trajectory_of(b.best_particle)
    assert all(np.array_equal(x, y) for x, y in zip(ta, tb))
    assert (a.n_readings, a.n_processed, a.n_resamples) == (b.n_readings, b.n_processed, b.n_resamples)


def test_restored_filter_continues_bit_for_bit(tmp_path):
    spec, cfg, t, odom, ranges = _log_and_config()
    a = Rbpf(spec, cfg, np.random.default_rng(5), initial_pose=odom[0])
    for k in range(10):
        a.update(odom[k], ranges[k], t[k])
    identity = {"input": "x", "seed": 5}
    path = tmp_path / "checkpoint.npz"
    checkpoint.save(path, a, identity, {"readings_done": 10})
    b, progress = checkpoint.load(path, spec, cfg, identity)
    assert progress == {"readings_done": 10}
    _same_filter(a, b)
    for k in range(10, 22):
        a.update(odom[k], ranges[k], t[k])
        b.update(odom[k], ranges[k], t[k])
    assert a.n_resamples >= 10  # the continued updates resampled, drawing from the restored generator
    _same_filter(a, b)


def test_every_attribute_is_saved_or_rebuilt():
    spec, cfg, t, odom, ranges = _log_and_config(particles=5)
    f = Rbpf(spec, cfg, np.random.default_rng(0), initial_pose=odom[0])
    for k in range(3):
        f.update(odom[k], ranges[k], t[k])
    # an attribute in neither list would be lost at a checkpoint without any error
    assert set(vars(f)) == set(Rbpf.STATE_FIELDS) | set(Rbpf.REBUILT_FIELDS)


def test_checkpoint_of_another_run_is_refused(tmp_path):
    spec, cfg, t, odom, ranges = _log_and_config(particles=5)
    f = Rbpf(spec, cfg, np.random.default_rng(0), initial_pose=odom[0])
    f.update(odom[0], ranges[0], t[0])
    path = tmp_path / "checkpoint.npz"
    checkpoint.save(path, f, {"input": "abc", "seed": 0, "window": (1.5, 2.0)}, {"readings_done": 1})
    # the same identity resumes, though JSON made its tuple a list
    assert checkpoint.load(path, spec, cfg, {"input": "abc", "seed": 0, "window": (1.5, 2.0)})[1]["readings_done"] == 1
    checkpoint.save(path, f, {"input": "abc", "seed": 0}, {"readings_done": 1})
    with pytest.raises(InputError, match="another seed"):
        checkpoint.load(path, spec, cfg, {"input": "abc", "seed": 1})
    with pytest.raises(InputError, match="another input"):
        checkpoint.load(path, spec, cfg, {"input": "abd", "seed": 0})
    # a config with other particles, passed with a matching identity: the arrays do not fit
    with pytest.raises(InputError, match="does not fit"):
        checkpoint.load(path, spec, cfg.with_particles(6), {"input": "abc", "seed": 0})
    # a checkpoint of an older format (format 1: the tiles' counts side by side) is refused by name
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    header = json.loads(str(arrays["header_json"]))
    header["format"] = 1
    arrays["header_json"] = np.array(json.dumps(header))
    old = tmp_path / "old.npz"
    np.savez(old, **arrays)
    with pytest.raises(InputError, match="checkpoint format 1, this version reads 2"):
        checkpoint.load(old, spec, cfg, {"input": "abc", "seed": 0})
    # a truncated file (a crash while copying it, a full disk) names the file
    path.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(InputError, match="checkpoint.npz: not a readable checkpoint"):
        checkpoint.load(path, spec, cfg, {"input": "abc", "seed": 0})


def test_code_digest_follows_every_source_edit(tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "a.py").write_text("x = 1\n")
    (pkg / "sub" / "b.py").write_text("y = 2\n")
    before = checkpoint.source_digest(pkg)
    assert checkpoint.source_digest(pkg) == before
    (pkg / "notes.txt").write_text("not code")
    assert checkpoint.source_digest(pkg) == before
    (pkg / "sub" / "b.py").write_text("y = 2  # a comment\n")
    edited = checkpoint.source_digest(pkg)
    assert edited != before
    (pkg / "sub" / "b.py").rename(pkg / "b.py")  # same bytes, another module
    assert checkpoint.source_digest(pkg) not in (before, edited)
    # The installed package's digest is of its own sources, computed once per process.
    here = Path(checkpoint.__file__).resolve().parent
    assert checkpoint.code_digest() == checkpoint.source_digest(here)


def test_checkpoint_of_other_code_is_refused_by_name(tmp_path):
    spec, cfg, t, odom, ranges = _log_and_config(particles=5)
    f = Rbpf(spec, cfg, np.random.default_rng(0), initial_pose=odom[0])
    f.update(odom[0], ranges[0], t[0])
    path = tmp_path / "checkpoint.npz"
    ident = {"input": "abc", "seed": 0, "code": checkpoint.code_digest()}
    checkpoint.save(path, f, {**ident, "code": "0" * 40}, {"readings_done": 1})
    assert not checkpoint.fits(path, checkpoint.FORMAT, ident)
    with pytest.raises(InputError, match="checkpoint made with another code than this run"):
        checkpoint.load(path, spec, cfg, ident)
    checkpoint.save(path, f, ident, {"readings_done": 1})
    assert checkpoint.fits(path, checkpoint.FORMAT, ident)
    assert not checkpoint.fits(tmp_path / "none.npz", checkpoint.FORMAT, ident)


CLF = DATA / "aces_head300.clf"
COMMON = ["slam-log", str(CLF), "--particles", "10", "--no-progress"]


@pytest.fixture(scope="module")
def whole_run(tmp_path_factory) -> Path:
    """The outputs of the aces slice run without a stop."""
    from cslam.cli import main

    if not CLF.exists():
        pytest.skip(f"{CLF} not present")
    out = tmp_path_factory.mktemp("whole")
    assert main(COMMON + ["--no-checkpoint", "--out", str(out)]) == 0
    return out


def test_slam_log_resumes_after_a_crash_with_the_same_files(tmp_path, monkeypatch, whole_run):
    from cslam.cli import main

    common = COMMON

    out = tmp_path / "crashed"
    args = common + ["--checkpoint-every", "0", "--out", str(out)]
    update = Rbpf.update
    fed = {"n": 0}

    def crash_at_150(self, *a, **k):
        fed["n"] += 1
        if fed["n"] > 150:
            raise RuntimeError("simulated crash")
        return update(self, *a, **k)

    monkeypatch.setattr(Rbpf, "update", crash_at_150)
    with pytest.raises(RuntimeError, match="simulated crash"):
        main(args)
    # what it had done is on disk: the state, and the map and trajectory so far
    m = json.loads((out / "metrics.json").read_text())
    assert m["complete"] is False and 0 < m["scans_fed"] <= 150 and m["checkpoints_written"] > 0
    assert (out / "checkpoint.npz").exists() and (out / "map.pgm").exists()
    done = m["scans_fed"]

    monkeypatch.setattr(Rbpf, "update", update)
    assert main(args + ["--resume"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["complete"] is True and m["scans_fed"] == 300 and m["resumed_at_reading"] == done
    assert not (out / "checkpoint.npz").exists()
    for name in ("trajectory.tum", "map.pgm", "map.yaml"):
        assert filecmp.cmp(whole_run / name, out / name, shallow=False), name

    # bad options: one clear line, exit status 2
    assert main(common + ["--resume", "--no-checkpoint", "--out", str(out)]) == 2
    assert main(common + ["--checkpoint-every", "-1", "--out", str(out)]) == 2


def test_slam_log_killed_mid_run_resumes_with_the_same_files(tmp_path, whole_run):
    """SIGKILL (the OOM killer, a job scheduler): nothing runs on the way out, yet
    the last checkpoint is whole (written to a temporary file, then renamed)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from cslam.cli import main

    out = tmp_path / "killed"
    args = COMMON + ["--checkpoint-every", "0", "--out", str(out)]
    code = f"from cslam.cli import main; raise SystemExit(main({args!r}))"
    proc = subprocess.Popen([sys.executable, "-c", code], stderr=subprocess.DEVNULL, env={**os.environ})
    deadline = time.monotonic() + 120
    while not (out / "checkpoint.npz").exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run ended before its first checkpoint could be killed"
    assert (out / "checkpoint.npz").exists()
    assert main(args + ["--resume"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["complete"] is True and m["resumed_at_reading"] >= 1
    for name in ("trajectory.tum", "map.pgm", "map.yaml"):
        assert filecmp.cmp(whole_run / name, out / name, shallow=False), name
