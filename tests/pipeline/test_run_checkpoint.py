"""`cslam run` checkpoints: a run stopped at a map exchange and resumed writes what it would have written."""

from __future__ import annotations

import filecmp
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cslam.checkpoint import read, write
from cslam.errors import InputError
from cslam.io.pack import pack, unpack
from cslam.link import Link, LinkConfig
from cslam.maps import OccupancyMap
from cslam.report import write_outputs
from cslam.run_checkpoint import FORMAT, RunCheckpoints, run_identity
from cslam.runner import RunConfig, evaluate, simulate
from cslam.worker import Snapshot

# 150 steps (30 s), an exchange every 5 s: six exchanges. robot_1 fails at 12 s (a
# finished robot in the checkpoint) and the link loses and delays maps (messages
# in flight and its generator), so the saved state has every part.
BASE = dict(world="lab", robots=3, particles=10, ann="none", kinematic=True, merge_every_s=5.0, seed=5, steps=150,
            link={"drop_rate": 0.3, "delay_s": 6.0}, faults={"robot_failures": {"robot_1": 12.0}})
# Figures that differ between a resumed run and one that never stopped.
SESSION_FIELDS = {"wall_s", "real_time_factor", "resumed_at_step", "checkpoints_written", "ms_per_processed_scan",
                  "slam_cpu_s"}


class _Crash(RuntimeError):
    pass


class CrashAfter(RunCheckpoints):
    """Checkpoints that stop the run (an exception, as a crash would) after the n-th save."""

    def __init__(self, *args, n: int, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.n = n

    def save(self, pipeline, progress, runner) -> None:
        super().save(pipeline, progress, runner)
        if self.n_saved == self.n:
            raise _Crash(f"stopped after checkpoint {self.n}")


def _comparable(metrics: dict) -> dict:
    """metrics.json without the per-session figures (time, memory)."""
    run = {k: v for k, v in metrics["run"].items()
           if k not in SESSION_FIELDS and not k.startswith(("rss", "anon_rss", "memory"))}
    robots = {a: {k: v for k, v in r.items() if k not in SESSION_FIELDS} for a, r in metrics["robots"].items()}
    return {"run": run, "robots": robots, "merged": metrics["merged"]}


def _outputs(tmp: Path, data) -> tuple[dict, list[Path]]:
    metrics = evaluate(data)
    return metrics, write_outputs(tmp, data, metrics)


def _stop_after(out: Path, cfg: RunConfig, n: int, *, resume: bool = False) -> None:
    """Run `cfg` into `out` until its n-th checkpoint, then stop it as a crash would."""
    with pytest.raises(_Crash):
        simulate(cfg, progress=False, checkpoints=CrashAfter(out, 0.0, run_identity(cfg), n=n), resume=resume)


def _resume(out: Path, cfg: RunConfig):
    """Resume the run stopped in `out`."""
    return simulate(cfg, progress=False, checkpoints=RunCheckpoints(out, 0.0, run_identity(cfg)), resume=True)


def test_pack_round_trip():
    m = OccupancyMap(np.arange(12, dtype=np.float32).reshape(3, 4), 0.05, (1.5, -2.0))
    snap = Snapshot(m, np.array([1.0, 2.0, 0.5]), 10, 4, 0.01, {"rss_mb": 12.5})
    tree = {"a": [1, 2.5, float("nan"), None, True], ("robot_0", "robot_1"): np.eye(3), "snap": snap,
            "big": 2 ** 100, "t": (1, "x"), "i": np.int64(7)}
    arrays: dict = {}
    packed = json.loads(json.dumps(pack(tree, arrays)))  # through JSON, as saved
    back = unpack(packed, arrays)
    assert back["a"][:2] == [1, 2.5] and np.isnan(back["a"][2]) and back["a"][3:] == [None, True]
    assert np.array_equal(back[("robot_0", "robot_1")], np.eye(3))
    assert back["big"] == 2 ** 100 and back["t"] == (1, "x") and back["i"] == 7
    shared = unpack(json.loads(json.dumps(pack({"x": snap, "y": [snap, m]}, arrays))), arrays)
    assert shared["x"] is shared["y"][0] and shared["x"].map is shared["y"][1]  # one object, as packed
    s = back["snap"]
    assert isinstance(s, Snapshot) and isinstance(s.map, OccupancyMap)
    assert np.array_equal(s.map.log_odds, m.log_odds) and s.map.origin_xy == (1.5, -2.0)
    assert s.n_processed == 4 and s.memory == {"rss_mb": 12.5}
    with pytest.raises(TypeError, match="cannot store a object"):
        pack(object(), {})


def test_link_state_continues_exactly():
    cfg = LinkConfig(drop_rate=0.4, delay_s=2.0)
    a = Link(cfg, np.random.default_rng(1))
    for k in range(10):
        a.send(float(k), "robot_1", "robot_0", {"k": k}, 1.0)
        a.deliver(float(k))
    b = Link(cfg, np.random.default_rng(99))
    arrays: dict = {}
    b.load_state(unpack(json.loads(json.dumps(pack(a.state(), arrays))), arrays))
    assert b.stats() == a.stats() and a.in_flight > 0
    for k in range(10, 30):
        assert a.send(float(k), "robot_1", "robot_0", k, 1.0) == b.send(float(k), "robot_1", "robot_0", k, 1.0)
        assert a.deliver(float(k)) == b.deliver(float(k))
    assert b.stats() == a.stats()


@pytest.mark.parametrize("workers", ["local", "process"])
def test_resumed_run_writes_what_an_unstopped_run_writes(tmp_path, workers):
    cfg = RunConfig(**BASE, workers=workers, gif=workers == "local")
    ref_data = simulate(cfg, progress=False)
    ref_metrics, ref_files = _outputs(tmp_path / "ref", ref_data)

    out = tmp_path / "run"
    # Stopped after the 4th exchange (t = 20 s): robot_1 has failed, maps are in flight.
    _stop_after(out, cfg, 4)
    saved = RunCheckpoints(out, 0.0, run_identity(cfg)).load()
    assert saved["progress"]["steps"] == 100
    assert "robot_1" in saved["pipeline"]["finished"] and saved["pipeline"]["link"]["queue"]

    data = _resume(out, cfg)
    assert data.resumed_at_step == 100 and data.checkpoints_written == 2  # exchanges at 25 and 30 s
    metrics, files = _outputs(out, data)
    assert _comparable(metrics) == _comparable(ref_metrics)
    assert metrics["merged"]["n_merges"] > saved["progress"]["merges"] >= 2  # merges before and after the stop
    for ref, new in zip(ref_files, files):
        assert filecmp.cmp(ref, new, shallow=False), new.name
    # The GIF's frames: those from before the stop came back from the checkpoint.
    assert len(data.frames) == len(ref_data.frames) and (len(data.frames) >= 3 or not cfg.gif)
    for (t_a, maps_a, merged_a), (t_b, maps_b, merged_b) in zip(ref_data.frames, data.frames):
        assert t_a == t_b and maps_a.keys() == maps_b.keys()
        assert all(np.array_equal(maps_a[k].log_odds, maps_b[k].log_odds) for k in maps_a)
        assert np.array_equal(merged_a.log_odds, merged_b.log_odds)


def test_stopped_at_its_last_exchange(tmp_path):
    """Nothing left to simulate after the checkpoint: the resumed run only finishes."""
    cfg = RunConfig(**BASE, workers="local")
    ref = _comparable(evaluate(simulate(cfg, progress=False)))
    _stop_after(tmp_path, cfg, 6)
    data = _resume(tmp_path, cfg)
    assert data.resumed_at_step == 150 and data.steps == 150
    assert _comparable(evaluate(data)) == ref


def test_stopped_at_the_step_its_routes_ended(tmp_path):
    """A checkpoint at the step every route was driven: the resumed run ends there too."""
    base = {k: v for k, v in BASE.items() if k not in ("steps", "link", "faults")}
    ref_data = simulate(RunConfig(**base, workers="local"), progress=False)
    # One exchange, at the run's last step (the same sim time in every run of this seed).
    cfg = RunConfig(**{**base, "merge_every_s": ref_data.sim_time_s}, workers="local")
    ref = simulate(cfg, progress=False)
    assert ref.steps == ref_data.steps and ref.steps < 1200  # ended by the routes, not by max_duration_s
    _stop_after(tmp_path, cfg, 1)
    data = _resume(tmp_path, cfg)
    assert data.resumed_at_step == ref.steps and data.steps == ref.steps
    assert _comparable(evaluate(data)) == _comparable(evaluate(ref))


def test_resume_refuses_another_run(tmp_path):
    cfg = RunConfig(**BASE, workers="local")
    _stop_after(tmp_path, cfg, 1)
    other = RunConfig(**{**BASE, "seed": 6}, workers="local")
    with pytest.raises(InputError, match=r"checkpoint\.npz: checkpoint made with another run_config"):
        _resume(tmp_path, other)


def test_resume_refuses_a_replay_that_lands_elsewhere(tmp_path):
    cfg = RunConfig(**BASE, workers="local")
    _stop_after(tmp_path, cfg, 1)
    path = tmp_path / "checkpoint.npz"
    header, arrays = read(path, FORMAT, run_identity(cfg))
    runner = unpack(header["state"]["runner"], arrays)
    runner["pose"]["robot_0"] = runner["pose"]["robot_0"] + 1e-9  # as if other code had simulated it
    header["state"]["runner"] = pack(runner, arrays)
    write(path, header, arrays)
    with pytest.raises(InputError, match="replaying the simulation to the checkpoint's step gives other true poses"):
        _resume(tmp_path, cfg)


def test_truncated_checkpoint_is_refused_by_name(tmp_path):
    cfg = RunConfig(**BASE, workers="local")
    _stop_after(tmp_path, cfg, 1)
    path = tmp_path / "checkpoint.npz"
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(InputError, match=r"checkpoint\.npz: not a readable checkpoint"):
        _resume(tmp_path, cfg)


def test_cli_killed_run_resumes(tmp_path):
    """A real SIGKILL of `cslam run` after a checkpoint, then `--resume`: the same files."""
    opts = ["run", "--world", "lab", "--robots", "2", "--particles", "10", "--no-ann", "--fast", "--steps", "150",
            "--merge-every", "5", "--seed", "5", "--quiet", "--checkpoint-every", "0"]
    env = {**os.environ, "PYTHONHASHSEED": "0"}
    cli = [sys.executable, "-m", "cslam.cli"]
    subprocess.run([*cli, *opts, "--out", str(tmp_path / "ref")], check=True, env=env, capture_output=True)

    out = tmp_path / "run"
    proc = subprocess.Popen([*cli, *opts, "--out", str(out)], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    progress = out / "progress.json"
    try:
        # Killed once the third exchange's checkpoint and maps are written (t = 15 s of 30).
        while proc.poll() is None:
            try:
                if json.loads(progress.read_text())["steps"] >= 75:
                    break
            except (OSError, ValueError):
                pass
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert (out / "checkpoint.npz").exists() and (out / "robot_0" / "map.yaml").exists()
    assert not (out / "metrics.json").exists()

    done = subprocess.run([*cli, *opts, "--out", str(out), "--resume"], check=True, env=env, capture_output=True,
                          text=True)
    assert "resuming from" in done.stderr
    assert not (out / "checkpoint.npz").exists() and not progress.exists()
    ref_m = json.loads((tmp_path / "ref" / "metrics.json").read_text())
    new_m = json.loads((out / "metrics.json").read_text())
    assert _comparable(new_m) == _comparable(ref_m)
    assert new_m["run"]["resumed_at_step"] >= 75
    for name in ("robot_0/map.pgm", "robot_0/trajectory.tum", "robot_1/trajectory.tum", "merged.pgm",
                 "transforms.json"):
        assert filecmp.cmp(tmp_path / "ref" / name, out / name, shallow=False), name


def test_cli_resume_needs_checkpoints(tmp_path, capsys):
    from cslam.cli import main

    assert main(["run", "--steps", "5", "--no-checkpoint", "--resume", "--out", str(tmp_path / "r")]) == 2
    assert "--resume needs checkpoints" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_ctrl_c_says_how_to_resume(tmp_path, capsys, monkeypatch):
    """Ctrl-C after a checkpoint: exit 130 with the --resume hint; the hinted command completes the run."""
    from cslam.cli import main

    save = RunCheckpoints.save

    def save_then_interrupt(self, *args):
        save(self, *args)
        raise KeyboardInterrupt

    opts = ["run", "--world", "lab", "--robots", "2", "--particles", "10", "--no-ann", "--fast", "--steps", "60",
            "--merge-every", "5", "--local-workers", "--quiet", "--checkpoint-every", "0", "--out", str(tmp_path)]
    monkeypatch.setattr(RunCheckpoints, "save", save_then_interrupt)
    assert main(opts) == 130
    err = capsys.readouterr().err
    assert "checkpoint.npz holds the run so far; the same command with --resume continues it" in err
    monkeypatch.setattr(RunCheckpoints, "save", save)
    assert main([*opts, "--resume"]) == 0
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["run"]["resumed_at_step"] == 25 and metrics["run"]["steps"] == 60


def test_resume_refuses_a_model_retrained_in_place(tmp_path):
    """The options name the model's folder only: a model changed there is caught by what it outputs."""
    import shutil

    from cslam.sensor_model import DEFAULT_MODEL_DIR

    model = tmp_path / "model"
    shutil.copytree(DEFAULT_MODEL_DIR, model)
    cfg = RunConfig(**{**BASE, "ann": str(model)}, workers="local")
    out = tmp_path / "run"
    _stop_after(out, cfg, 1)
    # The same model: resumed (and stopped again at its next checkpoint).
    _stop_after(out, cfg, 1, resume=True)
    conf = json.loads((model / "config.json").read_text())
    conf["target_scale_m"] *= 1.01
    (model / "config.json").write_text(json.dumps(conf))
    with pytest.raises(InputError, match="the sensor models .* correct ranges otherwise"):
        _resume(out, cfg)


def test_sweep_killed_mid_run_resumes_that_run(tmp_path, monkeypatch):
    """A sweep stopped inside a run: re-run, it resumes the run from its checkpoint, with the same row."""
    from cslam import sweep

    cfg = sweep.SweepConfig(name="one", worlds=["lab"], robots=[2], particles=[10], ann=["none"], seeds=[5],
                            run={"kinematic": True, "steps": 150, "merge_every_s": 5.0})
    ref = sweep.run_sweep(cfg, tmp_path / "ref", workers=1, progress=False)

    monkeypatch.setattr(sweep, "CHECKPOINT_EVERY_S", 0.0)
    save = RunCheckpoints.save
    saved_at = []

    def save_then_stop(self, pipeline, progress, runner):
        save(self, pipeline, progress, runner)
        saved_at.append(progress["steps"])
        if len(saved_at) == 3:
            raise KeyboardInterrupt  # Ctrl-C, or a kill: nothing after this runs

    monkeypatch.setattr(RunCheckpoints, "save", save_then_stop)
    out = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        sweep.run_sweep(cfg, out, workers=1, progress=False)
    assert saved_at == [25, 50, 75] and sweep.read_results(out / "results.csv") == []
    (folder,) = (out / "checkpoints").iterdir()
    assert (folder / "checkpoint.npz").exists()

    resumed = []
    monkeypatch.setattr(RunCheckpoints, "load", lambda self, _load=RunCheckpoints.load: resumed.append(1) or _load(self))
    rows = sweep.run_sweep(cfg, out, workers=1, progress=False)
    assert resumed and saved_at[3] == 100  # went on from step 75, not from the start
    assert len(rows) == 1 and rows[0]["status"] == "ok"
    assert {k: v for k, v in rows[0].items() if k != "wall_s"} == {k: v for k, v in ref[0].items() if k != "wall_s"}
    assert not (out / "checkpoints").exists()


def test_sweep_drops_a_checkpoint_of_other_code(tmp_path, monkeypatch, capsys):
    """A sweep re-run after the code changed does not resume its stopped run from the old state."""
    from cslam import sweep

    cfg = sweep.SweepConfig(name="one", worlds=["lab"], robots=[2], particles=[10], ann=["none"], seeds=[5],
                            run={"kinematic": True, "steps": 100, "merge_every_s": 5.0})
    ref = sweep.run_sweep(cfg, tmp_path / "ref", workers=1, progress=False)
    out = tmp_path / "run"
    (job,) = cfg.grid()
    folder = out / "checkpoints" / sweep._job_folder(job)
    folder.mkdir(parents=True)
    run_cfg = RunConfig(world="lab", robots=2, particles=10, ann="none", seed=5, workers="local", **cfg.run)
    stale = {**run_identity(run_cfg), "code": "0" * 40}
    write(folder / "checkpoint.npz", {"format": FORMAT, "identity": stale, "progress": {"steps": 50}, "state": {}}, {})
    loaded = []
    monkeypatch.setattr(RunCheckpoints, "load", lambda self: loaded.append(1))
    rows = sweep.run_sweep(cfg, out, workers=1, progress=False)
    assert not loaded  # started afresh, not from the stale state
    assert "is of other code or options, or unreadable; running" in capsys.readouterr().err
    assert len(rows) == 1 and rows[0]["status"] == "ok"
    assert {k: v for k, v in rows[0].items() if k != "wall_s"} == {k: v for k, v in ref[0].items() if k != "wall_s"}
    assert not (out / "checkpoints").exists()
