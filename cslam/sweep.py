"""Experiment grids: worlds x robots x particles x ANN on/off x seeds.

One row per run is appended to `results.csv` as soon as that run finishes (the
file is flushed and fsynced per row), so a crash loses at most the runs in
flight; re-running the same sweep skips every row already there (keyed by
world, robots, particles, ann, seed) and runs only the rest. Rows are
identical for identical seeds on every backend except the timing columns
(`wall_s`), which are named as such.

Backends: a local process pool (concurrent.futures) by default, or Ray
(`backend="ray"`, optional dependency) on a local instance or a cluster
address. No scheduler of our own: both just map a runner over the grid. The
runner is `run_one` (a real `cslam run` per grid point) unless another
picklable top-level function is given; `synthetic_run` simulates nothing and
gives deterministic rows, to test the sweep machinery or a cluster's set-up.
Parallel runs share the cores out: each pool worker's filter gets cores //
workers numba threads (a Ray task one, the CPU Ray reserves for it), and the
largest runs (particles x robots) start first.

A run in flight saves a `cslam run` checkpoint every minute in
`OUT/checkpoints/<grid point>/` (removed once its row is written), so a sweep
killed mid-run loses at most a minute of each run in flight: re-running it
resumes them from there, with the rows they would have had (a checkpoint
saved by other code, the package updated since, is dropped and its run
starts afresh: one run never mixes two versions of the filter). A worker
process that dies (killed, out of memory) loses only its run: the
rows already finished stay in `results.csv`, `run_sweep` raises
`SweepWorkersDied` naming how many runs were lost, and re-running resumes
with them. A run that fails with an exception is a row with status "failed"
and is not re-run on resume. `sweep_run.json` records the `run` options and
the runner a results file was made with; resuming with different ones is
refused, so one file never mixes two set-ups.

Config YAML (unknown keys are rejected):

    name: thesis
    worlds: [loop]
    robots: [2]
    particles: [30, 100, 300, 600]
    ann: [on, off]          # on = the shipped model, off = none, or model folders
    trials: 10              # seeds 0..9 (or `seeds: [..]`)
    run:                    # any RunConfig field, applied to every run
      max_duration_s: 200
      kinematic: true
"""

from __future__ import annotations

import csv
import itertools
import json
import os
import re
import sys
import time
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from cslam.errors import InputError
from cslam.io.atomic import atomic_write
from cslam.metrics import FALSE_MERGE_ROT_DEG, FALSE_MERGE_TRANS_M

KEY_COLUMNS = ["world", "robots", "particles", "ann", "seed"]
# Runs in flight keep a checkpoint in OUT/checkpoints/<grid point>/ (`run_one`).
CHECKPOINTS_KEY = "_checkpoints_dir"
CHECKPOINT_EVERY_S = 60.0
TIMING_COLUMNS = ["wall_s"]
COLUMNS = KEY_COLUMNS + [
    "status", "error", "sim_time_s",
    "map_err_mean_m", "map_err_p95_m", "ate_rmse_m", "loops_closed", "n_robots_evaluated",
    "merged_accepted", "merged_map_err_mean_m", "merged_map_err_p95_m", "merged_trans_err_m", "merged_rot_err_deg",
    "merged_completeness_mean_m",
    # against the exact obstacle faces (`metrics.surface_error`): the raster
    # columns above reward ranges that read long
    "map_surf_err_mean_m", "merged_map_surf_err_mean_m",
    # map exchanges whose merge put a robot > 5 deg or 0.25 m from the truth (`metrics.merge_errors`)
    "merged_false_exchanges",
] + TIMING_COLUMNS

_TOP_KEYS = {"name", "worlds", "robots", "particles", "ann", "trials", "seeds", "run"}

Runner = Callable[[dict[str, Any], dict[str, Any]], dict[str, Any]]


class SweepWorkersDied(RuntimeError):
    """Worker processes died during a sweep; their runs are not in results.csv.

    Attributes:
        lost: the grid points whose runs were lost (re-run the sweep to resume).
        saved: rows in results.csv when the sweep stopped.
    """

    def __init__(self, lost: list[dict[str, Any]], saved: int, cause: str) -> None:
        self.lost = lost
        self.saved = saved
        super().__init__(
            f"{len(lost)} run(s) lost because a worker process died ({cause}); "
            f"{saved} row(s) are saved in results.csv; re-run the same sweep to resume"
        )


@dataclass
class SweepConfig:
    name: str = "sweep"
    worlds: list[str] = field(default_factory=lambda: ["lab"])
    robots: list[int] = field(default_factory=lambda: [2])
    particles: list[int] = field(default_factory=lambda: [30])
    ann: list[str] = field(default_factory=lambda: ["on", "off"])
    seeds: list[int] = field(default_factory=lambda: [0])
    run: dict[str, Any] = field(default_factory=dict)

    def grid(self) -> list[dict[str, Any]]:
        """Every run of the sweep, in a fixed order."""
        return [
            {"world": w, "robots": int(r), "particles": int(p), "ann": str(a), "seed": int(s)}
            for w, r, p, a, s in itertools.product(self.worlds, self.robots, self.particles, self.ann, self.seeds)
        ]


def load_sweep_config(path: str | Path) -> SweepConfig:
    """Read a sweep YAML. Raises InputError naming the file and the field."""
    import yaml

    from cslam.runner import RunConfig

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise InputError(f"{path}: no such sweep config") from None
    except yaml.YAMLError as exc:
        raise InputError(f"{path}: not valid YAML: {exc}".splitlines()[0]) from None
    except RecursionError:  # PyYAML recurses per nesting level (found by cslam.fuzz)
        raise InputError(f"{path}: not valid YAML: nested too deeply") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text (UTF-8) file") from None
    if not isinstance(data, dict):
        raise InputError(f"{path}: a sweep config is a mapping of keys to values")
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise InputError(f"{path}: unknown key(s) {', '.join(sorted(unknown))}; known: {', '.join(sorted(_TOP_KEYS))}")

    def as_list(key: str, kind, default):
        v = data.get(key, default)
        v = v if isinstance(v, list) else [v]
        # YAML gives typed scalars: 3.5 or true is not a particle count, and a
        # world name must be text; converting would hide a typo
        if kind is int:
            ok = all(isinstance(x, int) and not isinstance(x, bool) for x in v)
        elif kind is str:
            ok = all(isinstance(x, str) for x in v)
        else:
            ok = all(isinstance(x, (str, bool)) for x in v)
        if not ok:
            raise InputError(f"{path}: {key}: expected a list of {kind.__name__}, got {v!r}")
        out = [kind(x) for x in v]
        if not out:
            raise InputError(f"{path}: {key}: must not be empty")
        if len(set(out)) != len(out):
            raise InputError(f"{path}: {key}: has repeated values {v!r}")
        return out

    name = data.get("name", path.stem)
    if not isinstance(name, str) or not name.strip():
        raise InputError(f"{path}: name: expected a non-empty string, got {name!r}")
    cfg = SweepConfig(name=name)
    cfg.worlds = as_list("worlds", str, cfg.worlds)
    cfg.robots = as_list("robots", int, cfg.robots)
    cfg.particles = as_list("particles", int, cfg.particles)
    cfg.ann = [_ann_name(a) for a in as_list("ann", _ann_token, cfg.ann)]
    if len(set(cfg.ann)) != len(cfg.ann):
        raise InputError(f"{path}: ann: names the same model twice {data.get('ann')!r} (on = default, off = none)")
    if "seeds" in data and "trials" in data:
        raise InputError(f"{path}: give either seeds or trials, not both")
    if "trials" in data:
        n = data["trials"]
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise InputError(f"{path}: trials: must be an integer >= 1, got {n!r}")
        cfg.seeds = list(range(n))
    else:
        cfg.seeds = as_list("seeds", int, cfg.seeds)
    for r in cfg.robots:
        if r < 1:
            raise InputError(f"{path}: robots: must be >= 1, got {r}")
    for p in cfg.particles:
        if p < 1:
            raise InputError(f"{path}: particles: must be >= 1, got {p}")
    run = data.get("run", {}) or {}
    if not isinstance(run, dict):
        raise InputError(f"{path}: run: expected a mapping")
    allowed = {f.name for f in fields(RunConfig)} - {"world", "robots", "particles", "ann", "seed"}
    bad = set(run) - allowed
    if bad:
        raise InputError(f"{path}: run: unknown key(s) {', '.join(sorted(bad))}; known: {', '.join(sorted(allowed))}")
    cfg.run = dict(run)
    return cfg


def _ann_token(v: Any) -> str:
    # YAML reads bare on/off as booleans.
    if v is True:
        return "on"
    if v is False:
        return "off"
    return str(v)


def _ann_name(v: str) -> str:
    return {"on": "default", "off": "none"}.get(v, v)


def _job_folder(job: dict[str, Any]) -> str:
    """A file name for one grid point (its key; an ANN model path made safe)."""
    ann = re.sub(r"[^A-Za-z0-9_.-]+", "_", str(job["ann"])).strip("_")[-40:]
    return (f"{job['world']}_r{job['robots']}_p{job['particles']}_{ann}_{zlib.crc32(str(job['ann']).encode()):08x}"
            f"_s{job['seed']}")


def run_one(job: dict[str, Any], run_overrides: dict[str, Any]) -> dict[str, Any]:
    """Run one grid point and return its results row (never raises for a failed run).

    With `run_overrides[CHECKPOINTS_KEY]` (a folder; `run_sweep` sets it) the run
    saves a checkpoint there every `CHECKPOINT_EVERY_S` seconds and resumes from
    one it finds (a sweep killed mid-run), removing it once the row is made; one
    of other code or options, or unreadable, is dropped and the run starts from
    the beginning.
    """
    from cslam.runner import RunConfig, evaluate, simulate

    row: dict[str, Any] = {k: job[k] for k in KEY_COLUMNS}
    t0 = time.perf_counter()
    checkpoints = None
    try:
        opts = {"workers": "local", **run_overrides}
        folder = opts.pop(CHECKPOINTS_KEY, None)
        cfg = RunConfig(world=job["world"], robots=job["robots"], particles=job["particles"], ann=job["ann"],
                        seed=job["seed"], **opts)
        if folder is not None:
            from cslam.run_checkpoint import RunCheckpoints, run_identity

            checkpoints = RunCheckpoints(Path(folder) / _job_folder(job), CHECKPOINT_EVERY_S, run_identity(cfg))
        resume = checkpoints is not None and checkpoints.path.exists()
        if resume and not checkpoints.fits():
            # Saved by other code (updated since the sweep stopped), or unreadable: nobody
            # to ask here, and starting this run afresh is always right.
            print(f"cslam sweep: {checkpoints.path} is of other code or options, or unreadable; running "
                  f"{_job_folder(job)} from the start", file=sys.stderr)
            checkpoints.remove()
            resume = False
        m = evaluate(simulate(cfg, progress=False, checkpoints=checkpoints, resume=resume))
        row.update(_row_from_metrics(m))
        row["status"] = "ok"
        row["error"] = ""
    except Exception as exc:  # a failed run is a row, not a lost sweep
        row["status"] = "failed"
        row["error"] = f"{type(exc).__name__}: {exc}".splitlines()[0][:300]
    if checkpoints is not None:  # the row is made, and a failed run is not re-run
        checkpoints.remove()
        try:
            checkpoints.path.parent.rmdir()
        except OSError:
            pass
    row["wall_s"] = round(time.perf_counter() - t0, 3)
    return row


SYNTHETIC_DELAY_ENV = "CSLAM_SWEEP_SYNTHETIC_DELAY_S"


def synthetic_run(job: dict[str, Any], run_overrides: dict[str, Any]) -> dict[str, Any]:
    """A stand-in runner that simulates nothing: figures drawn from the job's key.

    The same job gives the same row in any process or backend (seeded from a
    CRC of the key, not Python's salted `hash`). It sleeps for the seconds in
    the environment variable CSLAM_SWEEP_SYNTHETIC_DELAY_S (default 0), so a
    test can kill a sweep between rows.

    Args:
        job: one grid point (KEY_COLUMNS).
        run_overrides: ignored (kept for the runner signature).

    Returns:
        A results row with status "ok".
    """
    t0 = time.perf_counter()
    delay = float(os.environ.get(SYNTHETIC_DELAY_ENV, "0") or 0)
    if delay > 0:
        time.sleep(delay)
    key = [zlib.crc32(str(job["world"]).encode()), int(job["robots"]), int(job["particles"]),
           zlib.crc32(str(job["ann"]).encode()), int(job["seed"])]
    rng = np.random.default_rng([abs(k) for k in key])
    err = rng.uniform(0.02, 0.2, size=4)
    row: dict[str, Any] = {k: job[k] for k in KEY_COLUMNS}
    row.update({
        "status": "ok", "error": "", "sim_time_s": round(float(rng.uniform(10, 100)), 3),
        "map_err_mean_m": round(float(err[0]), 6), "map_err_p95_m": round(float(err[0] + err[1]), 6),
        "ate_rmse_m": round(float(err[2]), 6), "loops_closed": int(rng.integers(0, int(job["robots"]) + 1)),
        "n_robots_evaluated": int(job["robots"]), "merged_accepted": int(rng.integers(0, 3)),
        "merged_map_err_mean_m": round(float(err[3]), 6), "merged_map_err_p95_m": round(float(2 * err[3]), 6),
        "merged_trans_err_m": round(float(rng.uniform(0, 0.1)), 6), "merged_rot_err_deg": round(float(rng.uniform(0, 2)), 6),
        "merged_completeness_mean_m": round(float(rng.uniform(0, 0.1)), 6),
        "map_surf_err_mean_m": round(float(rng.uniform(0.02, 0.2)), 6),
        "merged_map_surf_err_mean_m": round(float(rng.uniform(0.02, 0.2)), 6),
        "merged_false_exchanges": int(rng.integers(0, 2)),
    })
    row["wall_s"] = round(time.perf_counter() - t0, 3)
    return row


RUNNERS: dict[str, Runner] = {"cslam": run_one, "synthetic": synthetic_run}


def _row_from_metrics(m: dict) -> dict[str, Any]:
    robots = [r for r in m["robots"].values() if "map_err_mean_m" in r]
    merged = m.get("merged", {})
    tr = [t for t in merged.get("transforms", {}).values() if "trans_err_m" in t]
    return {
        "sim_time_s": round(m["run"]["sim_time_s"], 3),
        "map_err_mean_m": _mean([r["map_err_mean_m"] for r in robots]),
        "map_err_p95_m": _mean([r["map_err_p95_m"] for r in robots]),
        "ate_rmse_m": _mean([r.get("ate_rmse_m", float("nan")) for r in robots]),
        "loops_closed": sum(1 for r in robots if r.get("loop_closed")),
        "n_robots_evaluated": len(robots),
        "merged_accepted": merged.get("n_accepted", 0),
        "merged_map_err_mean_m": merged.get("map_err_mean_m", float("nan")),
        "merged_map_err_p95_m": merged.get("map_err_p95_m", float("nan")),
        "merged_trans_err_m": _mean([t["trans_err_m"] for t in tr]),
        "merged_rot_err_deg": _mean([t["rot_err_deg"] for t in tr]),
        "merged_completeness_mean_m": merged.get("map_completeness_mean_m", float("nan")),
        "map_surf_err_mean_m": _mean([r.get("map_surf_err_mean_m", float("nan")) for r in robots]),
        "merged_map_surf_err_mean_m": merged.get("map_surf_err_mean_m", float("nan")),
        "merged_false_exchanges": merged.get("false_merge_exchanges", 0),
    }


def _mean(v: list[float]) -> float:
    v = [x for x in v if x is not None and np.isfinite(x)]
    return float(np.round(np.mean(v), 6)) if v else float("nan")


def _row_key(row: dict[str, Any]) -> tuple:
    return (str(row["world"]), int(row["robots"]), int(row["particles"]), str(row["ann"]), int(row["seed"]))


def read_results(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return [r for r in csv.DictReader(f) if r.get("status")]


def _header(path: Path) -> list[str] | None:
    """The columns of an existing results.csv (None when there is none yet)."""
    if not path.exists() or path.stat().st_size == 0:
        return None
    with open(path, newline="") as f:
        return next(csv.reader(f), None)


def _append_row(path: Path, row: dict[str, Any]) -> None:
    # a file begun by an older version keeps its own columns, so resumed rows line up
    fields = _header(path)
    new = fields is None
    fields = fields or COLUMNS
    with open(path, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        if new:
            w.writeheader()
        w.writerow({k: _fmt(row.get(k, "")) for k in fields})
        f.flush()
        os.fsync(f.fileno())


def _fmt(v: Any) -> Any:
    if isinstance(v, float):
        return repr(round(v, 6))
    return v


def run_sweep(cfg: SweepConfig, out: Path, *, backend: str = "local", workers: int | None = None,
              address: str | None = None, progress: bool = True, limit: int | None = None,
              runner: Runner = run_one) -> list[dict]:
    """Run every grid point not yet in `out/results.csv`; returns all rows.

    Args:
        cfg: the sweep.
        out: output folder (results.csv, sweep_run.json).
        backend: "local" (process pool; in-process when one worker) or "ray".
        workers: parallel runs (default: CPU count, at most the number of jobs).
        address: Ray cluster address (default: start a local instance).
        progress: show a progress bar on stderr.
        limit: run at most this many new jobs (for tests and partial runs).
        runner: picklable top-level function (job, run_overrides) -> row.

    Returns:
        Every row of results.csv (old and new).

    Raises:
        InputError: an unknown backend, ray missing, or results made with other run options.
        SweepWorkersDied: worker processes died; finished rows are kept.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    results = out / "results.csv"
    _check_setup(out, cfg, runner)
    _repair_tail(results)
    done = {_row_key(r) for r in read_results(results)}
    todo = [j for j in cfg.grid() if _row_key(j) not in done]
    if limit is not None:
        todo = todo[:limit]
    bar = None
    if progress:
        from cslam.progress import progress_bar

        bar = progress_bar(total=len(todo), unit="run", desc=f"sweep {cfg.name}")
    lost: list[dict[str, Any]] = []
    try:
        overrides = {**cfg.run, CHECKPOINTS_KEY: str(out / "checkpoints")}
        for row in _execute(todo, overrides, backend=backend, workers=workers, address=address,
                            runner=runner, lost=lost):
            _append_row(results, row)
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    try:
        (out / "checkpoints").rmdir()  # empty once every run in flight has its row
    except OSError:
        pass
    rows = read_results(results)
    if lost:
        raise SweepWorkersDied(lost, len(rows), lost[0].get("_cause", "unknown"))
    return rows


def _runner_name(runner: Runner) -> str:
    """A name stable across processes (a callable object is named by its class)."""
    qual = getattr(runner, "__qualname__", None) or type(runner).__qualname__
    module = getattr(runner, "__module__", None) or type(runner).__module__
    return f"{module}.{qual}"


def _check_setup(out: Path, cfg: SweepConfig, runner: Runner) -> None:
    """Record the run options and runner of out/results.csv; refuse to mix two set-ups."""
    setup = {"run": cfg.run, "runner": _runner_name(runner)}
    path = out / "sweep_run.json"
    encoded = json.loads(json.dumps(setup, sort_keys=True, default=str))
    if path.exists() and (out / "results.csv").exists():
        try:
            previous = json.loads(path.read_text())
        except (OSError, ValueError):
            previous = None  # unreadable: the rows decide; rewrite it below
        if previous is not None and previous != encoded:
            raise InputError(
                f"{out}/results.csv was made with other run options or runner ({previous}); "
                f"this sweep has {encoded}: use another --out, or delete the results to start again"
            )
    atomic_write(path, (json.dumps(encoded, sort_keys=True, indent=2) + "\n").encode("utf-8"))


def _repair_tail(path: Path) -> None:
    """Drop a half-written last line (a crash mid-write), so the file stays valid CSV."""
    if not path.exists():
        return
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        cut = data.rfind(b"\n")
        with open(path, "wb") as f:
            f.write(data[: cut + 1] if cut >= 0 else b"")
            f.flush()
            os.fsync(f.fileno())


def _init_pool_worker(parent_pid: int, numba_threads: int) -> None:
    """Pool-worker initializer: the worker's share of the cores, and its end with the sweep.

    Each run's filter is parallel over its particles (numba, one thread per core by
    default); with several runs side by side that would put workers x cores threads
    on the cores, and numba's threads then wait on each other (two workers on two
    cores: 15 % longer runs than with one thread each, EXPERIMENTS.md). A run gets
    cores // workers threads instead (`pipeline.worker_threads`, within numba's maximum).
    """
    import numba

    numba.set_num_threads(numba_threads)
    _exit_with_parent(parent_pid)


def _run_on_one_core(runner: Runner, job: dict, overrides: dict) -> dict:
    """A Ray task: Ray reserves one CPU per run, so the run's filter uses one thread."""
    import numba

    numba.set_num_threads(1)
    return runner(job, overrides)


def _longest_first(todo: list[dict]) -> list[dict]:
    """Jobs ordered by expected cost, largest first (particles x robots; ties keep grid order).

    With several runs in parallel, starting the longest first keeps a 600-particle
    run from starting last beside idle cores (longest-processing-time-first).
    """
    return sorted(todo, key=lambda j: -int(j["particles"]) * int(j["robots"]))


def _exit_with_parent(parent_pid: int, poll_s: float = 1.0) -> None:
    """Pool-worker initializer: end this worker when the sweep that started it is
    gone. A sweep killed by SIGTERM or SIGKILL cannot stop its pool, and its
    workers would go on with runs whose rows nobody writes, holding the cores."""
    import threading

    def watch() -> None:
        while True:
            time.sleep(poll_s)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _execute(todo: list[dict], overrides: dict, *, backend: str, workers: int | None, address: str | None,
             runner: Runner, lost: list[dict]) -> Iterator[dict]:
    """Yield one row per finished job; jobs lost to a dead worker go to `lost`."""
    if backend not in ("local", "ray"):
        raise InputError(f"--backend: unknown {backend!r} (local or ray)")
    if not todo:
        return
    if backend == "local":
        from concurrent.futures import ProcessPoolExecutor, as_completed
        from concurrent.futures.process import BrokenProcessPool
        import multiprocessing as mp

        n = workers or max(1, min(len(todo), os.cpu_count() or 1))
        if n == 1:
            for job in todo:
                yield runner(job, overrides)
            return
        from cslam.pipeline import worker_threads

        with ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("spawn"), initializer=_init_pool_worker,
                                 initargs=(os.getpid(), worker_threads(n))) as pool:
            futures = {pool.submit(runner, job, overrides): job for job in _longest_first(todo)}
            for fut in as_completed(futures):
                try:
                    row = fut.result()
                except BrokenProcessPool as exc:
                    lost.append({**futures[fut], "_cause": f"{type(exc).__name__}: {exc}"})
                    continue
                yield row
    else:
        try:
            import ray
        except ImportError:
            raise InputError("--backend ray: the ray package is not installed (pip install 'cslam-lab[ray]')") from None
        if not ray.is_initialized():
            if address:
                ray.init(address=address, log_to_driver=False)
            else:
                ray.init(num_cpus=workers or os.cpu_count(), log_to_driver=False, include_dashboard=False)
        remote = ray.remote(num_cpus=1)(_run_on_one_core)
        pending = {remote.remote(runner, job, overrides): job for job in _longest_first(todo)}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            job = pending.pop(ready[0])
            try:
                row = ray.get(ready[0])
            except ray.exceptions.RayError as exc:  # worker died after Ray's own retries
                lost.append({**job, "_cause": f"{type(exc).__name__}: {str(exc).splitlines()[0][:200]}"})
                continue
            yield row


def summarize(rows: list[dict], out: Path) -> dict:
    """Write summary.md and the plots from the rows; returns the summary figures."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    out = Path(out)
    ok = [r for r in rows if r.get("status") == "ok"]
    groups: dict[tuple, list[dict]] = {}
    for r in ok:
        groups.setdefault((r["world"], int(r["robots"]), int(r["particles"]), r["ann"]), []).append(r)

    def col(rs, k):
        return np.array([float(r[k]) for r in rs if r.get(k) not in ("", None) and np.isfinite(float(r[k]))])

    table = []
    for (w, nr, p, a), rs in sorted(groups.items()):
        me, mm = col(rs, "map_err_mean_m"), col(rs, "merged_map_err_mean_m")
        ms = col(rs, "merged_map_surf_err_mean_m")
        loops = int(sum(int(r["loops_closed"]) for r in rs))
        table.append({
            "world": w, "robots": nr, "particles": p, "ann": a, "runs": len(rs),
            "map_err_mean_m": float(me.mean()) if me.size else float("nan"),
            "map_err_std_m": float(me.std()) if me.size else float("nan"),
            "merged_map_err_mean_m": float(mm.mean()) if mm.size else float("nan"),
            "merged_map_err_std_m": float(mm.std()) if mm.size else float("nan"),
            "merged_map_surf_err_mean_m": float(ms.mean()) if ms.size else float("nan"),
            "merged_map_surf_err_std_m": float(ms.std()) if ms.size else float("nan"),
            "loops_closed": loops, "loops_possible": int(sum(int(r["n_robots_evaluated"]) for r in rs)),
            "merge_success": int(sum(1 for r in rs if int(r["merged_accepted"]) > 0)),
            # rows of an older results.csv have no such column: not counted either way
            "false_merge_runs": int(sum(1 for r in rs if int(r.get("merged_false_exchanges") or 0) > 0)),
            "false_merge_checked": int(sum(1 for r in rs if r.get("merged_false_exchanges") not in ("", None))),
        })
    lines = [f"# Sweep summary ({len(ok)} runs ok, {len(rows) - len(ok)} failed)", "",
             "| world | robots | particles | ann | runs | map err (m) | merged map err (m) | merged surface err (m) | loops closed | merges accepted | runs with a false merge |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for t in table:
        lines.append(f"| {t['world']} | {t['robots']} | {t['particles']} | {t['ann']} | {t['runs']} | "
                     f"{t['map_err_mean_m']:.3f} +/- {t['map_err_std_m']:.3f} | "
                     f"{t['merged_map_err_mean_m']:.3f} +/- {t['merged_map_err_std_m']:.3f} | "
                     f"{t['merged_map_surf_err_mean_m']:.3f} +/- {t['merged_map_surf_err_std_m']:.3f} | "
                     f"{t['loops_closed']}/{t['loops_possible']} | {t['merge_success']}/{t['runs']} | "
                     f"{t['false_merge_runs']}/{t['false_merge_checked']} |")
    lines += ["", "A false merge: at some map exchange of the run, a robot's accepted transform was more than "
              f"{FALSE_MERGE_ROT_DEG:g} deg or {FALSE_MERGE_TRANS_M:g} m from the truth."]
    # ANN effect per world/particles: merged-map error reduction, same seeds.
    lines += ["", "ANN effect (merged-map error, same seeds): reduction = 1 - err_ann / err_no_ann;",
              "raster = against the wall raster, surface = against the exact obstacle faces", ""]
    for (w, nr, p, a), rs in sorted(groups.items()):
        if a != "default":
            continue
        off = groups.get((w, nr, p, "none"))
        if not off:
            continue
        parts = []
        for name, k in (("raster", "merged_map_err_mean_m"), ("surface", "merged_map_surf_err_mean_m")):
            on_e, off_e = col(rs, k), col(off, k)
            if on_e.size and off_e.size:
                parts.append(f"{name} {100 * (1 - on_e.mean() / off_e.mean()):.0f} %")
        if parts:
            lines.append(f"- {w}, {nr} robots, {p} particles: " + ", ".join(parts))
    (out / "summary.md").write_text("\n".join(lines) + "\n")

    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for a, style in (("default", "-o"), ("none", "--s")):
        sel = [t for t in table if t["ann"] == a]
        for w in sorted({t["world"] for t in sel}):
            s = sorted([t for t in sel if t["world"] == w], key=lambda t: t["particles"])
            if not s:
                continue
            ps = [t["particles"] for t in s]
            label = f"{w}, {'ANN' if a == 'default' else 'no ANN'}"
            axes[0].errorbar(ps, [t["merged_map_err_mean_m"] for t in s], yerr=[t["merged_map_err_std_m"] for t in s],
                             fmt=style, capsize=3, label=label)
            axes[1].plot(ps, [t["loops_closed"] for t in s], style, label=label)
            axes[2].plot(ps, [t["merge_success"] / max(t["runs"], 1) for t in s], style, label=label)
    axes[0].set_ylabel("merged map error (m)")
    axes[1].set_ylabel("loops closed (count)")
    axes[2].set_ylabel("merge success rate")
    particle_counts = sorted({t["particles"] for t in table})
    for ax in axes:
        ax.set_xlabel("particles")
        ax.set_xscale("log")
        # the grid's own counts as ticks: the log axis's minor labels (3x10^1, 4x10^1, ...) overlap
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xticks(particle_counts, [str(p) for p in particle_counts])
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "sweep_plots.png", dpi=110)
    plt.close(fig)
    return {"groups": table, "runs_ok": len(ok), "runs_failed": len(rows) - len(ok)}
