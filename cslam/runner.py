"""`cslam run`: simulate robots in a world, run the CSLAM pipeline, evaluate.

The only module of `cslam` besides the data-generation command that touches
the simulator, and only through `sim.env.parallel_env` (imported lazily) and
the scripted route follower that stands in for the human operators. Ground
truth (`infos`) goes to the evaluation, never to SLAM or merging.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cslam.errors import InputError


@dataclass
class RunConfig:
    """Options of one `cslam run`.

    Attributes:
        world: world name or path (YAML world, or a map_server map).
        robots: number of robots.
        particles: particles per robot's RBPF.
        ann: "default" (the shipped model), "none", a model folder, or a
            comma-separated list of folders (one per robot).
        max_duration_s: sim seconds before the run stops even if routes are not done.
        steps: control steps to run (None: until every route is done or max_duration_s).
        merge_every_s: sim seconds between map exchanges.
        merge_confirm: map exchanges in a row that must accept a robot pair's
            alignment before it is fused (`merge.confirm`; 1: fuse what any
            exchange accepts).
        seed: seeds the env, each filter and the merger.
        kinematic: the simulator's fast mode (exact diff-drive, no dynamics).
        noise: the LDS-01 noise model on (False: noise-free sensor).
        slam_profile: "turtlebot3" (default) or "sick", or a SlamConfig YAML path.
        workers: "process" (one SLAM process per robot) or "local".
        gif: write an animation of the mapping.
        laps: times each robot drives its (closed) route; long runs use many.
        faults: fault schedule for the env (`sim.faults`: robot_failures, sensor, wheel_slip).
        link: map-sharing link (`cslam.link`: drop_rate, delay_s, range_m).
        env_cfg: extra keyword arguments for `sim.env.parallel_env`.
    """

    world: str = "lab"
    robots: int = 2
    particles: int = 100
    ann: str = "default"
    max_duration_s: float = 240.0
    steps: int | None = None
    merge_every_s: float = 10.0
    merge_confirm: int = 2
    seed: int = 0
    kinematic: bool = False
    noise: bool = True
    slam_profile: str = "turtlebot3"
    workers: str = "process"
    merge_method: str = "ours"
    gif: bool = False
    laps: int = 1
    faults: dict | None = None
    link: dict | None = None
    env_cfg: dict = field(default_factory=dict)

    def validate(self) -> "RunConfig":
        if self.robots < 1:
            raise InputError(f"--robots must be >= 1, got {self.robots}")
        if self.particles < 1:
            raise InputError(f"--particles must be >= 1, got {self.particles}")
        if self.steps is not None and self.steps < 1:
            raise InputError(f"--steps must be >= 1, got {self.steps}")
        if not (self.max_duration_s > 0):
            raise InputError(f"--duration must be > 0, got {self.max_duration_s}")
        if not (self.merge_every_s > 0):
            raise InputError(f"--merge-every must be > 0, got {self.merge_every_s}")
        if not (isinstance(self.merge_confirm, int) and not isinstance(self.merge_confirm, bool) and self.merge_confirm >= 1):
            raise InputError(f"--merge-confirm must be an integer >= 1, got {self.merge_confirm!r}")
        if self.laps < 1:
            raise InputError(f"--laps must be >= 1, got {self.laps}")
        return self


def load_run_config(path: str | Path, **overrides) -> RunConfig:
    """A RunConfig from YAML (keys as RunConfig's fields; unknown keys refused).

    Raises:
        InputError: unreadable file, bad YAML, unknown key, wrong type.
    """
    import dataclasses

    import yaml

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except FileNotFoundError:
        raise InputError(f"{path}: no such run config") from None
    except yaml.YAMLError as exc:
        raise InputError(f"{path}: not valid YAML: {str(exc).splitlines()[0]}") from None
    if not isinstance(data, dict):
        raise InputError(f"{path}: a run config is a mapping of keys to values")
    known = {f.name: f for f in dataclasses.fields(RunConfig)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise InputError(f"{path}: unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    kinds = {"world": str, "robots": int, "particles": int, "ann": str, "max_duration_s": float, "steps": int,
             "merge_every_s": float, "merge_confirm": int, "seed": int, "kinematic": bool, "noise": bool, "slam_profile": str,
             "workers": str, "merge_method": str, "gif": bool, "laps": int, "faults": dict, "link": dict, "env_cfg": dict}
    for k, v in data.items():
        kind = kinds[k]
        if v is None and k in ("steps", "faults", "link"):
            continue
        ok = isinstance(v, kind) and not (kind in (int, float) and isinstance(v, bool))
        if kind is float and isinstance(v, int) and not isinstance(v, bool):
            ok = True
        if not ok:
            raise InputError(f"{path}: {k}: expected {kind.__name__}, got {type(v).__name__} {v!r}")
    data.update({k: v for k, v in overrides.items() if v is not None})
    return RunConfig(**data).validate()


@dataclass
class RunData:
    """Everything a run produced, for the evaluation and the report."""

    config: RunConfig
    agents: list[str]
    result: object  # PipelineResult
    truth_t: dict[str, np.ndarray]
    truth_poses: dict[str, np.ndarray]  # world frame, one per reading
    start_pose_world: dict[str, np.ndarray]
    world_spec: object
    sim_time_s: float
    wall_s: float
    steps: int
    collisions: dict[str, int]
    frames: list = field(default_factory=list)  # (t, {agent: OccupancyMap}, merged or None)
    rss_mb: list = field(default_factory=list)  # (t, MB of this process + SLAM workers) at each exchange
    anon_rss_mb: list = field(default_factory=list)  # (t, anonymous MB of the same processes)
    # At each exchange: (t, MB of this process, anonymous MB of it, {agent: the worker's memory parts}).
    memory: list = field(default_factory=list)
    resumed_at_step: int | None = None  # the checkpoint's step, when the run was resumed
    checkpoints_written: int = 0


def _link_config(link: dict | None):
    from cslam.link import LinkConfig

    return LinkConfig.from_config(link, source="link") if link else None


def slam_config_for(cfg: RunConfig):
    from cslam.config import profile_or_file

    return profile_or_file(cfg.slam_profile).with_particles(cfg.particles)


def scan_spec_for(env) -> "object":
    """The ScanSpec of the env's sensor, from what the env says of itself."""
    from cslam.scan import ScanSpec

    prof = env.sensor_profile
    desc = env.robot_desc
    x, y, _z, yaw = desc.laser_offset
    return ScanSpec(np.asarray(env.scan_angles_rad), prof.min_range_m, prof.max_range_m, (x, y, yaw))


def default_model_for_sensor(ann: str, profile_name: str) -> str:
    """`ann` with "default" resolved to the shipped model of the sensor profile.

    The shipped LDS-01 model stays "default"; another profile uses
    cslam/models/<profile>_default, so a run never corrects one profile's
    ranges with a model trained for another.

    Raises:
        InputError: "default" asked for a profile with no shipped model.
    """
    from cslam.sensor_model import DEFAULT_MODEL_DIR

    if ann != "default" or profile_name == "lds01":
        return ann
    path = DEFAULT_MODEL_DIR.parent / f"{profile_name}_default"
    if not (path / "config.json").exists():
        raise InputError(f"--ann: no shipped model for sensor profile {profile_name!r} ({path} missing); "
                         f"give --ann-model DIR or --no-ann")
    return str(path)


def simulate(cfg: RunConfig, *, progress: bool = True, on_merge=None, checkpoints=None,
             resume: bool = False) -> RunData:
    """Run the simulation and the CSLAM pipeline; returns the raw results.

    Args:
        progress: show a progress bar.
        on_merge: called with (MergeRecord, pipeline) after each map exchange is merged
            (`pipeline.latest_maps()` are then the maps it merged). With worker
            processes an exchange may be merged some steps after it was due
            (`MergeRecord.t` is when it was).
        checkpoints: a `cslam.run_checkpoint.RunCheckpoints`: the state is saved at
            map exchanges as it says (None: no checkpoints).
        resume: continue from the checkpoint if there is one: the simulation is
            replayed up to its step without SLAM, then the pipeline is restored
            (the same result as a run that never stopped, but for wall times).
    Raises:
        InputError / SimInputError: bad world, robot, model or option; a
            checkpoint of another run, or whose step the replay does not reproduce.
    """
    from sim.env import parallel_env
    from sim.follower import PurePursuit

    from cslam.merge.confirm import ConfirmConfig
    from cslam.pipeline import CslamPipeline, PipelineConfig
    from cslam.sensor_model import load_sensor_model

    cfg.validate()
    env_cfg = dict(cfg.env_cfg)
    env_cfg.setdefault("kinematic", cfg.kinematic)
    env_cfg.setdefault("noise", cfg.noise)
    if cfg.faults:
        env_cfg["faults"] = cfg.faults
    env = parallel_env(world=cfg.world, num_robots=cfg.robots, seed=cfg.seed, **env_cfg)
    obs, infos = env.reset(seed=cfg.seed)
    agents = list(env.agents)
    spec = scan_spec_for(env)
    ann = cfg.ann if cfg.ann not in ("", None) else "none"
    ann = default_model_for_sensor(ann, env.sensor_profile.name)
    # a model trained for another sensor profile would correct the wrong error curve
    models = load_sensor_model(ann, profile=env.sensor_profile.name, angles_rad=spec.angles_rad)
    if hasattr(models, "models"):  # one model per robot
        if len(models.models) != len(agents):
            raise InputError(f"--ann-model: {len(models.models)} models given for {len(agents)} robots")
        models = {a: models.for_robot(i) for i, a in enumerate(agents)}
    pipeline = CslamPipeline(
        agents, spec, slam_config_for(cfg), models,
        PipelineConfig(merge_every_s=cfg.merge_every_s, merge_method=cfg.merge_method, workers=cfg.workers,
                       link=_link_config(cfg.link), confirm=ConfirmConfig(exchanges=cfg.merge_confirm)),
        seed=cfg.seed,
    )
    desc = env.robot_desc
    followers = {
        a: PurePursuit(_laps(np.asarray(env.routes[a]), cfg.laps), v_max=desc.v_max_mps, w_max=desc.w_max_radps)
        for a in agents
    }
    from cslam.memory import RowBuffer, anon_rss_mb, rss_mb, total_rss_mb

    def sample_rss(t_now: float) -> None:
        pids = [w.process.pid for w in pipeline.slam.values() if hasattr(w, "process")]
        rss.append((float(t_now), total_rss_mb(pids)))
        anon.append((float(t_now), total_rss_mb(pids, anon_rss_mb)))
        memory.append((float(t_now), rss_mb(), anon_rss_mb(), pipeline.memory_parts()))

    rss: list = []
    anon: list = []
    memory: list = []
    sample_rss(0.0)
    # One true pose per reading for the whole run: compact rows, not lists of arrays.
    truth_t = {a: RowBuffer() for a in agents}
    truth_p = {a: RowBuffer(3) for a in agents}
    start = {a: np.asarray(infos[a]["pose"], dtype=np.float64) for a in agents}
    collisions = {a: 0 for a in agents}
    frames: list = []
    dt = float(env.control_dt_s)
    max_steps = cfg.steps if cfg.steps is not None else int(np.ceil(cfg.max_duration_s / dt))

    bar = None
    t = 0.0
    wall0 = time.perf_counter()
    wall_before = 0.0  # wall seconds of the sessions before a resume
    steps = 0
    start_step = 0

    def advance():
        """One control step of the simulation; returns (observations, infos, t)."""
        nonlocal t
        # The followers stand in for human operators: they see the true poses.
        poses = {a: np.asarray(infos[a]["pose"]) for a in env.agents}
        actions = {
            a: np.asarray(followers[a].action(poses[a], others_xy=np.array(
                [poses[b][:2] for b in env.agents if b != a]).reshape(-1, 2)), dtype=np.float32)
            for a in env.agents
        }
        obs, _rew, _term, _trunc, step_infos = env.step(actions)
        for a in obs:
            t = float(step_infos[a]["t"])
            truth_t[a].append(t)
            truth_p[a].append(step_infos[a]["pose"])
            collisions[a] += int(bool(step_infos[a].get("collision", False)))
        return obs, step_infos, t

    def done() -> bool:
        """The run ends after this step: every robot gone, or every route driven."""
        return not env.agents or (cfg.steps is None and all(followers[a].done for a in env.agents))

    def merged(rec) -> None:
        """What follows each map exchange's merge (which may come steps after it was due)."""
        sample_rss(rec.t)
        if cfg.gif:
            # The maps the exchange merged (`latest_maps`), not the workers' maps now.
            frames.append((rec.t, pipeline.latest_maps(), rec.result.merged))
        if on_merge is not None:
            on_merge(rec, pipeline)

    pipeline.on_merged = merged

    try:
        saved = checkpoints.load() if (resume and checkpoints is not None) else None
        if resume and checkpoints is not None and saved is None:
            print(f"cslam run: no checkpoint at {checkpoints.path}: starting from the first step", file=sys.stderr)
        # Fixed for the run (the identity names only the models' folders): one digest.
        models_digest = _models_digest(models, agents, spec) if checkpoints is not None else None
        if saved is not None:
            start_step = int(saved["progress"]["steps"])
            print(f"cslam run: resuming from {checkpoints.path} at step {start_step} "
                  f"(replaying the simulation to it)", file=sys.stderr)
            for _ in range(start_step):
                obs, infos, t = advance()
            _check_replay(checkpoints.path, saved["runner"], env.agents, infos, collisions)
            if saved["runner"].get("sensor_models") != models_digest:
                raise InputError(f"{checkpoints.path}: the sensor models (--ann) correct ranges otherwise than "
                                 f"when the checkpoint was made (a model retrained or replaced?); "
                                 f"delete it to start afresh")
            pipeline.load_state(saved["pipeline"])
            rss[:], anon[:], memory[:] = saved["runner"]["rss"], saved["runner"]["anon"], saved["runner"]["memory"]
            frames[:] = saved["runner"]["frames"]
            wall_before = float(saved["progress"]["wall_s"])
            steps = start_step  # what the run reports if no step is left to do
        if progress:
            from cslam.progress import progress_bar

            bar = progress_bar(total=max_steps, initial=start_step, unit="step", desc="cslam run")
        # A checkpoint taken at the step the run ended on leaves nothing to simulate.
        first = max_steps + 1 if saved is not None and done() else start_step + 1
        for steps in range(first, max_steps + 1):
            obs, infos, t = advance()
            positions = {a: infos[a]["pose"][:2] for a in obs}  # for the radio's range only
            exchanges = pipeline.n_exchanges
            pipeline.step(obs, t, positions)
            # Saved at map exchanges, merge or not: every robot's maps are fresh there.
            if checkpoints is not None and pipeline.n_exchanges > exchanges and checkpoints.due():
                # Merged here, not inside `pipeline.state()`: the progress below (merge
                # counts) and the runner's rows (memory samples, GIF frames) must include them.
                pipeline.drain()
                checkpoints.save(
                    pipeline,
                    {"steps": steps, "sim_time_s": t, "wall_s": wall_before + time.perf_counter() - wall0,
                     "merges": len(pipeline.merges), "merges_accepted": sum(m.n_accepted for m in pipeline.merges)},
                    {"agents": list(env.agents), "pose": {a: np.asarray(infos[a]["pose"]) for a in env.agents},
                     "collisions": dict(collisions), "rss": rss, "anon": anon, "memory": memory, "frames": frames,
                     "sensor_models": models_digest})
            if bar is not None:
                n_acc = sum(m.n_accepted for m in pipeline.merges)
                # Scans processed per robot as of the last exchange (the workers are asked only then).
                scans = "/".join(str(n) for n in pipeline.scans_processed().values())
                bar.set_postfix_str(f"t={t:.0f}s scans={scans} merges={len(pipeline.merges)} accepted={n_acc}",
                                    refresh=False)
                bar.update(1)
            if done():
                if bar is not None and bar.n < bar.total:
                    # Every route driven before --duration ran out: the run is complete, and
                    # its bar (whose total was the duration's steps) should say so.
                    bar.total = bar.n
                    bar.refresh()
                break
        result = pipeline.finish(t)  # merges what is in flight first
    finally:
        if bar is not None:
            bar.close()
        pipeline.close()
        env.close()
    return RunData(
        config=cfg, agents=agents, result=result,
        truth_t={a: v.array() for a, v in truth_t.items()},
        truth_poses={a: v.array() for a, v in truth_p.items()},
        start_pose_world=start, world_spec=env.world_spec, sim_time_s=t,
        wall_s=wall_before + time.perf_counter() - wall0, steps=steps, collisions=collisions, frames=frames, rss_mb=rss,
        anon_rss_mb=anon, memory=memory, resumed_at_step=start_step if saved is not None else None,
        checkpoints_written=0 if checkpoints is None else checkpoints.n_saved,
    )


def _models_digest(models, agents, spec) -> str:
    """What each robot's sensor model makes of one fixed scan: equal for the same
    models, different for a model retrained in place (the run options name only
    its folder)."""
    import hashlib

    n = spec.n_beams
    ranges = np.linspace(spec.min_range_m, spec.max_range_m, n + 2, dtype=np.float32)[1:-1]
    intens = np.linspace(0.0, 4000.0, n, dtype=np.float32)
    h = hashlib.sha1()
    for a in agents:
        model = models[a] if isinstance(models, dict) else models
        h.update(np.asarray(model.correct(ranges, intens), dtype=np.float32).tobytes())
    return h.hexdigest()


def _check_replay(path, saved: dict, agents, infos: dict, collisions: dict) -> None:
    """Refuse a resume whose replayed simulation is not where the checkpoint was taken."""
    why = None
    if list(agents) != list(saved["agents"]):
        why = f"robots {list(agents)} instead of {saved['agents']}"
    elif any(not np.array_equal(np.asarray(infos[a]["pose"]), saved["pose"][a]) for a in agents):
        why = "other true poses"
    elif dict(collisions) != dict(saved["collisions"]):
        why = f"collisions {dict(collisions)} instead of {saved['collisions']}"
    if why is not None:
        raise InputError(f"{path}: replaying the simulation to the checkpoint's step gives {why} "
                         f"(made by other code or on another platform?); delete it to start afresh")


def rss_growth(rss: list, prefix: str = "rss") -> dict:
    """How resident memory moved after start-up.

    The first sample (t = 0) is taken before the worker processes have imported
    anything, so flatness is judged from the first exchange on: the least-squares
    slope of the later samples, in MB per simulated hour.

    Args:
        rss: [(t, MB), ...] as sampled at start and at every exchange.
        prefix: of the keys ("rss", or "anon_rss" for the anonymous part).
    Returns:
        `{prefix}_mb_first_exchange` and `{prefix}_growth_mb_per_h` (NaN with
        fewer than two exchanges).
    """
    later = [(t, r) for t, r in rss[1:] if r == r]
    first = later[0][1] if later else float("nan")
    slope = float("nan")
    if len(later) >= 2 and later[-1][0] > later[0][0]:
        t, r = np.array(later).T
        slope = float(np.polyfit(t / 3600.0, r, 1)[0])
    return {f"{prefix}_mb_first_exchange": first, f"{prefix}_growth_mb_per_h": slope}


def memory_series(samples: list) -> dict:
    """The memory samples of a run as JSON-ready series, one value per exchange.

    Args:
        samples: [(t, MB of this process, anonymous MB of it, {agent: Snapshot.memory}), ...].
    Returns:
        {"t_s", "rss_mb_main", "anon_rss_mb_main": [...], agent: {part: [...]}}: every part of
        `Rbpf.memory_parts` and the worker's, bytes turned into MB (`*_mb`); a
        value is None where that robot had no snapshot yet (or had finished).
    """
    out: dict = {"t_s": [round(s[0], 1) for s in samples], "rss_mb_main": [round(s[1], 1) for s in samples],
                 "anon_rss_mb_main": [round(s[2], 1) for s in samples]}
    agents = sorted({a for s in samples for a in s[3]})
    for a in agents:
        keys = sorted({k for s in samples for k in s[3].get(a, {})})
        series: dict = {}
        for k in keys:
            vals = [s[3].get(a, {}).get(k) for s in samples]
            if k.endswith("_bytes"):
                series[k[: -len("_bytes")] + "_mb"] = [None if v is None else round(v * 1e-6, 3) for v in vals]
            else:
                series[k] = [round(v, 1) if isinstance(v, float) else v for v in vals]
        out[a] = series
    return out


def _laps(route: np.ndarray, laps: int) -> np.ndarray:
    """A closed route driven `laps` times (its first waypoint equals its last)."""
    if laps <= 1:
        return route
    return np.concatenate([route] + [route[1:]] * (laps - 1), axis=0)


def truth_raster(spec, resolution_m: float, pad_m: float = 1.0):
    """The world's wall raster with a margin, so map cells just outside the walls are measured too."""
    from sim.worlds import rasterize

    xmin, ymin, xmax, ymax = spec.bounds
    origin = (xmin - pad_m, ymin - pad_m)
    shape = (int(np.ceil((ymax - ymin + 2 * pad_m) / resolution_m)), int(np.ceil((xmax - xmin + 2 * pad_m) / resolution_m)))
    return rasterize(spec, resolution_m, origin_xy=origin, shape=shape)


def evaluate(data: RunData, *, resolution_m: float = 0.05) -> dict:
    """Metrics of a run against ground truth, laid out as metrics.json.

    Each robot's map frame is its odometry frame, whose world pose is the robot's
    true start pose; the merged map is in the reference robot's frame.
    """
    from cslam import metrics as M

    from sim.raster import distance_to_obstacles

    truth_occ, truth_origin = truth_raster(data.world_spec, resolution_m)

    def to_surface(xy: np.ndarray) -> np.ndarray:
        return distance_to_obstacles(data.world_spec, xy)

    robots: dict[str, dict] = {}
    for a in data.agents:
        res = data.result.robots.get(a)
        entry: dict = {"collisions": data.collisions[a]}
        if res is None:
            entry["failed"] = data.result.failed_workers.get(a, "no result")
            robots[a] = entry
            continue
        start = data.start_pose_world[a]
        entry.update(M.map_error(res.map, start, truth_occ, truth_origin, resolution_m))
        entry.update(M.surface_error(res.map, start, to_surface))
        n = min(len(res.poses), len(data.truth_poses[a]))
        est_w = M.compose(np.broadcast_to(start, (n, 3)), res.poses[:n])
        tru = data.truth_poses[a][:n]
        odom_w = M.compose(np.broadcast_to(start, (n, 3)), M.compose(
            np.broadcast_to(M.inverse(res.odom[0]), (n, 3)), res.odom[:n])) if n else est_w
        entry.update(M.ate_rmse(res.poses[:n], tru, start))
        entry["odom_ate_rmse_m"] = M.ate_rmse(odom_w, tru, np.zeros(3))["ate_rmse_m"] if n else float("nan")
        entry.update(M.rpe(est_w, tru))
        entry["traj_scale"] = M.trajectory_scale(est_w[:, :2], tru[:, :2])
        if n:
            fe = M.transform_error(est_w[-1], tru[-1])
            entry["final_pose_err_m"] = fe["trans_err_m"]
            entry["final_yaw_err_deg"] = fe["rot_err_deg"]
            entry["final_dist_to_start_m"] = float(np.hypot(*(tru[-1, :2] - tru[0, :2])))
            back = entry["final_dist_to_start_m"] <= 0.5
            entry["loop_closed"] = bool(back and M.loop_closed(
                fe["trans_err_m"], fe["rot_err_deg"], entry["map_frac_near_wall"]))
        entry.update({
            "scans_read": res.n_read, "scans_processed": res.n_processed,
            "slam_cpu_s": res.cpu_s,
            "ms_per_processed_scan": 1000.0 * res.cpu_s / max(res.n_processed, 1),
            "pose_std_m": res.pose_std_m,
            "start_pose_world": [float(v) for v in data.start_pose_world[a]],
        })
        robots[a] = entry

    merged: dict = {"n_merges": len(data.result.merges)}
    if data.result.merges:
        last = data.result.merges[-1]
        mr = last.result
        names = [tr.name for tr in mr.transforms]
        ref = names[0]
        ref_start = data.start_pose_world[ref]
        merged["reference"] = ref
        merged["t_s"] = last.t
        merged["merges_with_accepted_pair"] = sum(1 for m in data.result.merges if m.n_accepted > 0)
        first_acc = next((m.t for m in data.result.merges if m.n_accepted > 0), None)
        merged["first_accepted_merge_t_s"] = first_acc
        # every exchange against the truth, not only the last: a wrong merge shown
        # mid-run and corrected later is still a wrong merge
        exchanges = [{"t_s": m.t, **M.merge_errors(m.transforms, data.start_pose_world)}
                     for m in data.result.merges if m.transforms]
        merged["exchanges"] = exchanges
        merged["false_merge_exchanges"] = sum(1 for e in exchanges if e["n_false"] > 0)
        merged["first_false_merge_t_s"] = next((e["t_s"] for e in exchanges if e["n_false"] > 0), None)
        per = {}
        for tr in mr.transforms:
            e = {"accepted": bool(tr.accepted), "confidence": float(tr.confidence),
                 "acceptance_index": float(tr.acceptance_index),
                 "dx_m": float(tr.dx), "dy_m": float(tr.dy), "dyaw_rad": float(tr.dyaw)}
            if tr.accepted and tr.name != ref:
                te = M.placement_error((tr.dx, tr.dy, tr.dyaw), tr.name, ref, data.start_pose_world)
                e["trans_err_m"] = te["trans_err_m"]
                e["rot_err_deg"] = te["rot_err_deg"]
            per[tr.name] = e
        merged["transforms"] = per
        merged["n_accepted"] = sum(1 for tr in mr.transforms if tr.accepted and tr.name != ref)
        merged.update(M.map_error(mr.merged, ref_start, truth_occ, truth_origin, resolution_m))
        merged.update(M.surface_error(mr.merged, ref_start, to_surface))
    run = {
        "world": data.config.world, "robots": data.config.robots, "particles": data.config.particles,
        "ann": data.config.ann, "seed": data.config.seed, "kinematic": data.config.kinematic,
        "noise": data.config.noise, "sensor": str(data.config.env_cfg.get("sensor", "lds01")), "steps": data.steps, "sim_time_s": data.sim_time_s,
        "wall_s": data.wall_s, "real_time_factor": data.sim_time_s / max(data.wall_s, 1e-9),
        "failed_workers": data.result.failed_workers,
        "link": data.result.link_stats,
        "laps": data.config.laps,
        "rss_mb_start": data.rss_mb[0][1] if data.rss_mb else float("nan"),
        "rss_mb_end": data.rss_mb[-1][1] if data.rss_mb else float("nan"),
        "rss_mb_max": max(r for _, r in data.rss_mb) if data.rss_mb else float("nan"),
        "rss_mb_samples": [[round(t, 1), round(r, 1)] for t, r in data.rss_mb],
        **rss_growth(data.rss_mb),
        "anon_rss_mb_samples": [[round(t, 1), round(r, 1)] for t, r in data.anon_rss_mb],
        **rss_growth(data.anon_rss_mb, "anon_rss"),
        "memory_samples": memory_series(data.memory),
        "faults": data.config.faults or {},
        "resumed_at_step": data.resumed_at_step,
        "checkpoints_written": data.checkpoints_written,
    }
    return {"run": run, "robots": robots, "merged": merged}
