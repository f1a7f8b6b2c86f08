"""`cslam sweep`: config checking, the grid, resume after a crash, local vs Ray backends.

The runs themselves are `cslam.sweep.synthetic_run` (deterministic rows, no
simulation) or small runners defined here, so these tests exercise the real
run_sweep / _execute / summarize code in a few seconds; the end-to-end sweep
over `cslam run` is a slow test of its own.
"""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cslam.errors import InputError
from cslam.sweep import (
    COLUMNS,
    KEY_COLUMNS,
    TIMING_COLUMNS,
    SweepConfig,
    SweepWorkersDied,
    load_sweep_config,
    read_results,
    run_one,
    run_sweep,
    summarize,
    synthetic_run,
)

REPO = Path(__file__).resolve().parents[2]


def _write(tmp_path: Path, text: str, name: str = "sweep.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _tiny(**kw) -> SweepConfig:
    """4 jobs: particles {10, 20} x ann {default, none}, seed 0."""
    return SweepConfig(name="tiny", worlds=["lab"], robots=[2], particles=[10, 20], ann=["default", "none"],
                       seeds=[0], **kw)


def _keys(rows) -> list[tuple]:
    return [(r["world"], int(r["robots"]), int(r["particles"]), r["ann"], int(r["seed"])) for r in rows]


def _without_timing(rows) -> list[dict]:
    return sorted(({k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows),
                  key=lambda r: tuple(str(r[k]) for k in KEY_COLUMNS))


# ---------------------------------------------------------------- config


def test_config_keys_lists_and_seeds(tmp_path: Path) -> None:
    cfg = load_sweep_config(_write(tmp_path, """
name: thesis
worlds: [loop, office]
robots: 2
particles: [30, 100]
ann: [on, off, models/mine]
trials: 3
run: {max_duration_s: 50, kinematic: true}
"""))
    assert cfg.name == "thesis" and cfg.worlds == ["loop", "office"] and cfg.robots == [2]
    assert cfg.particles == [30, 100] and cfg.seeds == [0, 1, 2]
    # YAML's bare on/off are booleans: on is the shipped model, off none; folders pass through
    assert cfg.ann == ["default", "none", "models/mine"]
    assert cfg.run == {"max_duration_s": 50, "kinematic": True}
    cfg = load_sweep_config(_write(tmp_path, "seeds: [5, 7]\nann: ['on', 'off']\n", "s.yaml"))
    assert cfg.seeds == [5, 7] and cfg.ann == ["default", "none"] and cfg.name == "s"


@pytest.mark.parametrize("text, message", [
    ("particles: [30]\nparticels: [40]\n", r"sweep.yaml: unknown key\(s\) particels"),
    ("run: {max_duration: 5}\n", r"sweep.yaml: run: unknown key\(s\) max_duration"),
    ("run: [1, 2]\n", "run: expected a mapping"),
    ("particles: [30, abc]\n", "particles: expected a list of int"),
    ("particles: [3.5]\n", "particles: expected a list of int"),
    ("robots: [true]\n", "robots: expected a list of int"),
    ("worlds: [12]\n", "worlds: expected a list of str"),
    ("particles: [0]\n", "particles: must be >= 1, got 0"),
    ("robots: [-1]\n", "robots: must be >= 1"),
    ("particles: []\n", "particles: must not be empty"),
    ("particles: [30, 30]\n", "particles: has repeated values"),
    ("ann: [on, default]\n", "ann: names the same model twice"),
    ("trials: 0\n", "trials: must be an integer >= 1"),
    ("trials: ten\n", "trials: must be an integer >= 1"),
    ("trials: true\n", "trials: must be an integer >= 1"),
    ("trials: 2\nseeds: [1]\n", "either seeds or trials"),
    ("name: [a]\n", "name: expected a non-empty string"),
    ("- a\n- b\n", "a sweep config is a mapping"),
    ("particles: [30\n", "not valid YAML"),
    ("[" * 3000, "not valid YAML: nested too deeply"),  # a fuzz finding: RecursionError before
])
def test_config_errors_name_file_and_field(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(InputError, match=message) as info:
        load_sweep_config(_write(tmp_path, text))
    assert "sweep.yaml" in str(info.value)


def test_config_binary_file(tmp_path: Path) -> None:
    (tmp_path / "b.yaml").write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(InputError, match="b.yaml: not a text"):
        load_sweep_config(tmp_path / "b.yaml")


def test_config_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="nope.yaml: no such sweep config"):
        load_sweep_config(tmp_path / "nope.yaml")


def test_grid_is_the_full_product_in_a_fixed_order() -> None:
    cfg = SweepConfig(worlds=["a", "b"], robots=[1, 2], particles=[10, 30, 100], ann=["default", "none"],
                      seeds=[0, 1])
    grid = cfg.grid()
    assert len(grid) == 2 * 2 * 3 * 2 * 2 == 48
    assert len({tuple(j[k] for k in KEY_COLUMNS) for j in grid}) == 48
    assert grid[0] == {"world": "a", "robots": 1, "particles": 10, "ann": "default", "seed": 0}
    assert grid[1] == {"world": "a", "robots": 1, "particles": 10, "ann": "default", "seed": 1}
    assert grid[-1] == {"world": "b", "robots": 2, "particles": 100, "ann": "none", "seed": 1}
    assert grid == cfg.grid()


# ---------------------------------------------------------------- runners used by the tests


class StopAfter:
    """Runs `synthetic_run`, raising KeyboardInterrupt (a Ctrl-C) before job number `n` + 1."""

    def __init__(self, n: int | None) -> None:
        self.n = n
        self.calls: list[dict] = []

    def __call__(self, job: dict, overrides: dict) -> dict:
        if self.n is not None and len(self.calls) >= self.n:
            raise KeyboardInterrupt
        self.calls.append(dict(job))
        return synthetic_run(job, overrides)


def die_once(job: dict, overrides: dict) -> dict:
    """Kill this worker process on job (20 particles, ANN) the first time (a marker file remembers)."""
    marker = Path(overrides["die_marker"])
    if job["particles"] == 20 and job["ann"] == "default" and not marker.exists():
        marker.write_text("died\n")
        os.kill(os.getpid(), signal.SIGKILL)
    return synthetic_run(job, overrides)


class FailOnNone:
    """Runs that fail (as run_one reports a failure) for ann = none; counts its calls."""

    def __init__(self) -> None:
        self.calls = 0

    def __call__(self, job: dict, overrides: dict) -> dict:
        self.calls += 1
        row = synthetic_run(job, overrides)
        if job["ann"] == "none":
            row.update(status="failed", error="RuntimeError: boom")
        return row


# ---------------------------------------------------------------- resume


def test_interrupted_sweep_resumes_without_repeating_or_losing_rows(tmp_path: Path) -> None:
    cfg = _tiny()
    first = StopAfter(2)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(cfg, tmp_path, workers=1, progress=False, runner=first)
    lines_before = (tmp_path / "results.csv").read_text().splitlines()
    assert len(lines_before) == 1 + 2  # header and the two finished runs
    again = StopAfter(None)
    rows = run_sweep(cfg, tmp_path, workers=1, progress=False, runner=again)
    # only the two missing jobs ran, and every grid point has exactly one row
    assert _keys(again.calls) == _keys(cfg.grid()[2:])
    assert sorted(_keys(rows)) == sorted(_keys(cfg.grid())) and len(rows) == 4
    assert (tmp_path / "results.csv").read_text().splitlines()[:3] == lines_before
    # a third run has nothing to do
    idle = StopAfter(0)
    assert len(run_sweep(cfg, tmp_path, workers=1, progress=False, runner=idle)) == 4 and idle.calls == []


def test_half_written_last_line_is_repaired_and_rerun(tmp_path: Path) -> None:
    cfg = _tiny()
    run_sweep(cfg, tmp_path, workers=1, progress=False, runner=synthetic_run, limit=3)
    results = tmp_path / "results.csv"
    full = results.read_text()
    # a crash in the middle of writing row 3: cut it after its key columns
    cut = full.rstrip("\n").rfind("\n") + 1
    results.write_text(full[: cut + 20])
    rows = run_sweep(cfg, tmp_path, workers=1, progress=False, runner=synthetic_run)
    assert sorted(_keys(rows)) == sorted(_keys(cfg.grid()))
    assert results.read_text().startswith(full[:cut]) and results.read_text().count("\n") == 5
    assert all(r["status"] == "ok" and r["map_err_mean_m"] != "" for r in rows)


def test_half_written_header_is_repaired(tmp_path: Path) -> None:
    (tmp_path / "results.csv").write_text("world,robots,parti")
    rows = run_sweep(_tiny(), tmp_path, workers=1, progress=False, runner=synthetic_run)
    assert len(rows) == 4 and (tmp_path / "results.csv").read_text().startswith("world,robots,particles,")


def test_failed_runs_are_rows_and_not_rerun(tmp_path: Path) -> None:
    first = FailOnNone()
    rows = run_sweep(_tiny(), tmp_path, workers=1, progress=False, runner=first)
    assert first.calls == 4 and sorted(r["status"] for r in rows) == ["failed", "failed", "ok", "ok"]
    assert {r["error"] for r in rows if r["status"] == "failed"} == {"RuntimeError: boom"}
    again = FailOnNone()
    assert len(run_sweep(_tiny(), tmp_path, workers=1, progress=False, runner=again)) == 4
    assert again.calls == 0


def test_resume_refuses_other_run_options(tmp_path: Path) -> None:
    run_sweep(_tiny(run={"max_duration_s": 10}), tmp_path, workers=1, progress=False, runner=synthetic_run, limit=1)
    with pytest.raises(InputError, match="made with other run options or runner"):
        run_sweep(_tiny(run={"max_duration_s": 20}), tmp_path, workers=1, progress=False, runner=synthetic_run)
    with pytest.raises(InputError, match="made with other run options or runner"):
        run_sweep(_tiny(run={"max_duration_s": 10}), tmp_path, workers=1, progress=False, runner=FailOnNone())
    assert len(read_results(tmp_path / "results.csv")) == 1


def test_killed_worker_is_reported_and_the_sweep_resumes(tmp_path: Path) -> None:
    cfg = _tiny(run={"die_marker": str(tmp_path / "died")})
    with pytest.raises(SweepWorkersDied) as info:
        run_sweep(cfg, tmp_path / "out", workers=2, progress=False, runner=die_once)
    exc = info.value
    assert (tmp_path / "died").exists()
    saved = read_results(tmp_path / "out" / "results.csv")
    assert exc.saved == len(saved) and len(saved) + len(exc.lost) == 4
    assert {"particles": 20, "ann": "default"}.items() <= next(
        j for j in exc.lost if j["particles"] == 20 and j["ann"] == "default").items()
    assert "worker process died" in str(exc) and "re-run the same sweep to resume" in str(exc)
    rows = run_sweep(cfg, tmp_path / "out", workers=2, progress=False, runner=die_once)
    assert sorted(_keys(rows)) == sorted(_keys(cfg.grid()))
    assert _without_timing(rows) == _without_timing(
        run_sweep(cfg, tmp_path / "serial", workers=1, progress=False, runner=synthetic_run))


def _cslam(*args: str, env: dict | None = None) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "cslam.cli", "sweep", *args], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def test_cli_sweep_killed_with_sigkill_then_rerun_completes(tmp_path: Path) -> None:
    config = _write(tmp_path, "name: tiny\nworlds: [lab]\nrobots: [2]\nparticles: [10, 20]\nann: [on, off]\nseeds: [0]\n")
    out = tmp_path / "out"
    results = out / "results.csv"
    env = {**os.environ, "CSLAM_SWEEP_SYNTHETIC_DELAY_S": "0.5"}
    proc = _cslam(str(config), "--runner", "synthetic", "--workers", "1", "--out", str(out), env=env)
    deadline = time.monotonic() + 60
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if results.exists() and results.read_text().count("\n") >= 3:
                break
            time.sleep(0.02)
        assert proc.poll() is None, f"sweep ended before it could be killed: {proc.communicate()}"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
        proc.stdout.close()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    before = results.read_text().splitlines()
    assert 3 <= len(before) <= 4  # header + 2 rows (a third may land just before the kill)
    again = _cslam(str(config), "--runner", "synthetic", "--workers", "1", "--out", str(out))
    stdout, stderr = again.communicate(timeout=120)
    assert again.returncode == 0, stderr
    assert "4 runs ok, 0 failed of 4" in stdout
    after = results.read_text().splitlines()
    assert after[: len(before)] == before and len(after) == 5
    rows = read_results(results)
    assert sorted(_keys(rows)) == sorted(_keys(load_sweep_config(config).grid()))
    assert (out / "summary.md").exists() and (out / "metrics.json").exists()


# ---------------------------------------------------------------- backends


def test_local_pool_and_serial_give_identical_rows(tmp_path: Path) -> None:
    cfg = _tiny()
    serial = run_sweep(cfg, tmp_path / "serial", workers=1, progress=False, runner=synthetic_run)
    pool = run_sweep(cfg, tmp_path / "pool", workers=2, progress=False, runner=synthetic_run)
    assert len(serial) == 4 and _without_timing(serial) == _without_timing(pool)
    # different seeds give different figures (the rows are not all the same)
    assert len({r["map_err_mean_m"] for r in serial}) == 4


def test_ray_backend_gives_the_local_rows(tmp_path: Path) -> None:
    ray = pytest.importorskip("ray")
    cfg = _tiny()
    local = run_sweep(cfg, tmp_path / "local", workers=2, progress=False, runner=synthetic_run)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        on_ray = run_sweep(cfg, tmp_path / "ray", backend="ray", workers=2, progress=False, runner=synthetic_run)
    finally:
        ray.shutdown()
    assert len(on_ray) == 4 and _without_timing(on_ray) == _without_timing(local)
    assert (tmp_path / "ray" / "results.csv").read_text().splitlines()[0] == (
        tmp_path / "local" / "results.csv").read_text().splitlines()[0]


def test_unknown_backend_is_an_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="--backend: unknown 'slurm'"):
        run_sweep(_tiny(), tmp_path, backend="slurm", progress=False, runner=synthetic_run)


# ---------------------------------------------------------------- the real runner and the summary


def test_run_one_reports_a_failed_run_as_a_row() -> None:
    row = run_one({"world": "no_such_world_xyz", "robots": 1, "particles": 5, "ann": "none", "seed": 0},
                  {"max_duration_s": 1.0})
    assert row["status"] == "failed" and "no_such_world_xyz" in row["error"]
    assert row["world"] == "no_such_world_xyz" and row["wall_s"] >= 0


def test_summary_tables_match_the_rows(tmp_path: Path) -> None:
    cfg = SweepConfig(name="s", worlds=["lab"], robots=[2], particles=[10, 20], ann=["default", "none"],
                      seeds=[0, 1, 2])
    rows = run_sweep(cfg, tmp_path, workers=1, progress=False, runner=synthetic_run)
    summary = summarize(rows, tmp_path)
    assert summary["runs_ok"] == 12 and summary["runs_failed"] == 0
    by = {(g["particles"], g["ann"]): g for g in summary["groups"]}
    for (p, a), g in by.items():
        sel = [r for r in rows if int(r["particles"]) == p and r["ann"] == a]
        assert g["runs"] == 3
        assert g["loops_closed"] == sum(int(r["loops_closed"]) for r in sel)
        assert g["loops_possible"] == 6
        assert abs(g["merged_map_err_mean_m"] - np.mean([float(r["merged_map_err_mean_m"]) for r in sel])) < 1e-12
        assert g["false_merge_runs"] == sum(1 for r in sel if int(r["merged_false_exchanges"]) > 0)
        assert g["false_merge_checked"] == 3
    assert sum(g["false_merge_runs"] for g in summary["groups"]) > 0  # the synthetic rows have some
    text = (tmp_path / "summary.md").read_text()
    assert "# Sweep summary (12 runs ok, 0 failed)" in text
    g = by[(10, "default")]
    assert f"| {g['merge_success']}/3 | {g['false_merge_runs']}/3 |" in text
    reduction = 100 * (1 - by[(10, "default")]["merged_map_err_mean_m"] / by[(10, "none")]["merged_map_err_mean_m"])
    surf = 100 * (1 - by[(10, "default")]["merged_map_surf_err_mean_m"] / by[(10, "none")]["merged_map_surf_err_mean_m"])
    assert f"- lab, 2 robots, 10 particles: raster {reduction:.0f} %, surface {surf:.0f} %" in text
    assert (tmp_path / "sweep_plots.png").stat().st_size > 10_000
    with open(tmp_path / "results.csv", newline="") as f:
        assert len(list(csv.DictReader(f))) == 12


def test_resuming_a_results_file_with_older_columns_keeps_its_header(tmp_path: Path) -> None:
    # a results.csv begun before the surface columns existed: resumed rows use its columns
    cfg = SweepConfig(name="s", worlds=["lab"], robots=[2], particles=[10], ann=["none"], seeds=[0, 1])
    old = [c for c in COLUMNS if "surf" not in c]
    first = synthetic_run({"world": "lab", "robots": 2, "particles": 10, "ann": "none", "seed": 0}, {})
    with open(tmp_path / "results.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=old, extrasaction="ignore")
        w.writeheader()
        w.writerow(first)
    rows = run_sweep(cfg, tmp_path, workers=1, progress=False, runner=synthetic_run)
    with open(tmp_path / "results.csv", newline="") as f:
        lines = list(csv.reader(f))
    assert lines[0] == old and len(lines) == 3 and all(len(r) == len(old) for r in lines)
    assert sorted(int(r["seed"]) for r in rows) == [0, 1]


def _pool_workers(pid: int) -> list[int]:
    """Process ids of the multiprocessing spawn workers that are children of `pid`."""
    try:
        children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except OSError:
        return []
    workers = []
    for c in children:
        try:
            cmd = Path(f"/proc/{c}/cmdline").read_bytes()
        except OSError:
            continue
        if b"spawn_main" in cmd:
            workers.append(int(c))
    return workers


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc to find the pool's workers")
def test_pool_workers_end_when_the_sweep_is_killed(tmp_path: Path) -> None:
    # SIGKILL leaves the pool no chance to stop its workers: they must notice alone
    config = _write(tmp_path, "worlds: [lab]\nrobots: [2]\nparticles: [10, 20]\nann: [on, off]\nseeds: [0, 1]\n")
    env = {**os.environ, "CSLAM_SWEEP_SYNTHETIC_DELAY_S": "30"}
    proc = _cslam(str(config), "--runner", "synthetic", "--workers", "2", "--out", str(tmp_path / "out"), env=env)
    deadline = time.monotonic() + 60
    workers: list[int] = []
    while time.monotonic() < deadline and proc.poll() is None and len(workers) < 2:
        workers = _pool_workers(proc.pid)
        time.sleep(0.05)
    assert len(workers) == 2, "the pool's workers did not appear"
    proc.kill()
    proc.communicate(timeout=30)
    def alive() -> list[int]:
        out = []
        for w in workers:
            try:
                if b"spawn_main" in Path(f"/proc/{w}/cmdline").read_bytes():
                    out.append(w)
            except OSError:
                pass  # gone
        return out

    deadline = time.monotonic() + 20  # well inside the 30 s each run would still take
    while time.monotonic() < deadline and alive():
        time.sleep(0.2)
    assert not alive(), f"pool workers {alive()} outlived their sweep"


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc to find the pool's workers")
def test_cli_reports_a_killed_pool_worker_and_resumes(tmp_path: Path) -> None:
    config = _write(tmp_path, "worlds: [lab]\nrobots: [2]\nparticles: [10, 20]\nann: [on, off]\nseeds: [0]\n")
    out = tmp_path / "out"
    env = {**os.environ, "CSLAM_SWEEP_SYNTHETIC_DELAY_S": "1.5"}
    proc = _cslam(str(config), "--runner", "synthetic", "--workers", "2", "--out", str(out), env=env)
    deadline = time.monotonic() + 60
    victims: list[int] = []
    while time.monotonic() < deadline and proc.poll() is None and not victims:
        victims = _pool_workers(proc.pid)
        time.sleep(0.05)
    assert victims, "no pool worker appeared"
    os.kill(victims[0], signal.SIGKILL)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 3, (stdout, stderr)
    assert "run(s) lost because a worker process died" in stderr and "re-run the same sweep to resume" in stderr
    saved = len(read_results(out / "results.csv")) if (out / "results.csv").exists() else 0
    assert saved < 4
    again = _cslam(str(config), "--runner", "synthetic", "--workers", "2", "--out", str(out))
    stdout, stderr = again.communicate(timeout=120)
    assert again.returncode == 0, stderr
    rows = read_results(out / "results.csv")
    assert sorted(_keys(rows)) == sorted(_keys(load_sweep_config(config).grid()))


# ---------------------------------------------------------------- sharing the cores


def thread_probe(job: dict, overrides: dict) -> dict:
    """A runner whose row records the numba threads its run would use (in `error`)."""
    import numba

    row = synthetic_run(job, overrides)
    row["error"] = f"threads={numba.get_num_threads()}"
    return row


def test_pool_workers_share_the_cores_out(tmp_path: Path) -> None:
    import numba

    from cslam.pipeline import worker_threads

    rows = run_sweep(_tiny(), tmp_path, workers=2, progress=False, runner=thread_probe)
    expected = max(1, min(int(numba.config.NUMBA_NUM_THREADS), (os.cpu_count() or 1) // 2))
    assert worker_threads(2) == expected
    assert len(rows) == 4 and {r["error"] for r in rows} == {f"threads={expected}"}
    # A serial sweep runs in this process and keeps its threads (all cores by default).
    serial = run_sweep(_tiny(), tmp_path / "serial", workers=1, progress=False, runner=thread_probe)
    assert {r["error"] for r in serial} == {f"threads={numba.get_num_threads()}"}


def test_ray_tasks_use_one_thread(tmp_path: Path) -> None:
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        rows = run_sweep(_tiny(), tmp_path, backend="ray", workers=2, progress=False, runner=thread_probe)
    finally:
        ray.shutdown()
    assert len(rows) == 4 and {r["error"] for r in rows} == {"threads=1"}


def test_largest_runs_start_first() -> None:
    from cslam.sweep import _longest_first

    cfg = SweepConfig(name="t", worlds=["lab", "loop"], robots=[2, 3], particles=[30, 600], ann=["none"], seeds=[0, 1])
    order = _longest_first(cfg.grid())
    cost = [j["particles"] * j["robots"] for j in order]
    assert cost == sorted(cost, reverse=True) and sorted(_keys(order)) == sorted(_keys(cfg.grid()))
    # ties keep the grid's order
    grid = cfg.grid()
    top = [j for j in order if j["particles"] * j["robots"] == cost[0]]
    assert top == [j for j in grid if j["particles"] * j["robots"] == cost[0]]
