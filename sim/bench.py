"""Benchmarks of the env against a bare PyBullet loop doing the same work.

Figures are simulated seconds per wall second (the real-time factor), measured
in one process on one machine, so the ratio env / bare loop is meaningful.
The bare loop loads the same world bodies and the same robot URDF, drives the
wheels with the same velocity motors, steps the physics at the same rate and
casts the same rays (the same beam slice per substep) with `rayTestBatch`,
reading the wheel joints every substep as odometry must. It leaves out
everything that makes the env an env: the noise model, odometry integration,
action checking, observation and info dicts.

`cslam bench` calls `bench_compare` and writes the figures to metrics.json.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Sequence

import numpy as np
import pybullet as p

#: Command every robot drives in the benchmark: a slow arc, so robots move
#: (beams change) without racing into walls within a few seconds.
BENCH_COMMAND = (0.15, 0.4)


def _timer(clock: str):
    if clock == "wall":
        return time.perf_counter
    if clock == "cpu":
        return time.process_time
    raise ValueError(f"bench: clock must be 'wall' or 'cpu', got {clock!r}")


def bench_world(world: str, num_robots: int, spacing_m: float = 0.6):
    """The world spec with `num_robots` spawns (a grid in free space when the file has fewer).

    Args:
        world: world name or path.
        num_robots: robots to place.
        spacing_m: grid spacing of the generated spawns.

    Returns:
        A `WorldSpec` with at least `num_robots` spawns and routes.
    """
    from sim.worlds import load_world, rasterize

    try:
        spec = load_world(world, num_robots=num_robots)
        if len(spec.spawns) >= num_robots:
            return spec
    except ValueError:
        spec = load_world(world)
    res = 0.05
    occ, origin = rasterize(spec, res)
    from scipy.ndimage import distance_transform_edt

    clear_m = distance_transform_edt(~occ) * res
    xmin, ymin, xmax, ymax = spec.bounds
    spawns = []
    for y in np.arange(ymin + spacing_m, ymax - 0.3, spacing_m):
        for x in np.arange(xmin + spacing_m, xmax - 0.3, spacing_m):
            ix, iy = int((x - origin[0]) / res), int((y - origin[1]) / res)
            if 0 <= iy < occ.shape[0] and 0 <= ix < occ.shape[1] and clear_m[iy, ix] >= 0.3:
                spawns.append(np.array([x, y, 0.0]))
    if len(spawns) < num_robots:
        raise ValueError(f"bench: world {spec.name!r} has room for {len(spawns)} robots, {num_robots} asked")
    # Spread the chosen spawns over the free grid.
    pick = np.linspace(0, len(spawns) - 1, num_robots).round().astype(int)
    spawns = [spawns[i] for i in pick]
    routes = [np.array([s[:2], s[:2] + [0.1, 0.0], s[:2]]) for s in spawns]
    return dataclasses.replace(spec, spawns=spawns, routes=routes)


def bench_env(num_robots_list: Sequence[int] = (1, 2, 4, 8), sim_seconds: float = 10.0, *,
              kinematic: bool = False, world: str = "lab", seed: int = 0, clock: str = "wall",
              **cfg) -> dict[int, float]:
    """Real-time factor of `CslamParallelEnv` per robot count.

    Args:
        num_robots_list: robot counts to measure.
        sim_seconds: simulated time per measurement.
        kinematic: the fast kinematic mode.
        world: world name or path (spawns are added when it has too few).
        seed: env seed.
        clock: "wall" (perf_counter) or "cpu" (this process's CPU time, less
            sensitive to other load on the machine).
        **cfg: further env cfg.

    Returns:
        {num_robots: sim seconds per wall (or CPU) second}.
    """
    from sim.env import CslamParallelEnv

    timer = _timer(clock)
    out = {}
    for n in num_robots_list:
        env = CslamParallelEnv(world=bench_world(world, n), num_robots=n, seed=seed, kinematic=kinematic, **cfg)
        try:
            env.reset(seed=seed)
            steps = max(1, int(round(sim_seconds / env.control_dt_s)))
            action = np.asarray(BENCH_COMMAND, dtype=np.float32)
            t0 = timer()
            for _ in range(steps):
                env.step({a: action for a in env.agents})
            wall = timer() - t0
            out[n] = steps * env.control_dt_s / wall
        finally:
            env.close()
    return out


def bench_bare_loop(num_robots_list: Sequence[int] = (1, 2, 4, 8), sim_seconds: float = 10.0, *,
                    kinematic: bool = False, world: str = "lab", robot: str = "turtlebot3_burger",
                    sensor: str = "lds01", physics_hz: float = 240.0, kinematic_substeps: int = 4,
                    motion_distortion: bool = True, ray_batches: int | None = None,
                    clock: str = "wall") -> dict[int, float]:
    """Real-time factor of bare PyBullet calls doing the env's work.

    Args: as `bench_env`, plus the env's robot, sensor and stepping settings.

    Returns:
        {num_robots: sim seconds per wall (or CPU) second}.
    """
    from sim.noise import load_profile
    from sim.urdf import load_robot_description
    from sim.world import World

    desc = load_robot_description(robot)
    prof = load_profile(sensor)
    turn = float(prof.turn_period_s)
    n_sub = kinematic_substeps if kinematic else int(round(turn * physics_hz))
    dt = turn / n_sub
    angles = np.asarray(prof.angles_rad, dtype=np.float64)
    if not motion_distortion:
        cast_after = {n_sub - 1: np.arange(angles.size)}
    else:
        nb = n_sub if ray_batches is None else int(ray_batches)
        cast_after = {int(round((k + 1) * n_sub / nb)) - 1: sl
                      for k, sl in enumerate(np.array_split(np.arange(angles.size), nb))}
    lx, ly, lz, lyaw = (float(v) for v in desc.laser_offset)
    r_start = 0.04  # LdsRig's default housing radius
    timer = _timer(clock)
    out = {}
    for n in num_robots_list:
        spec = bench_world(world, n)
        cid = p.connect(p.DIRECT)
        try:
            p.setGravity(0, 0, -9.81, physicsClientId=cid)
            p.setTimeStep(dt, physicsClientId=cid)
            World(cid, spec)
            flags = p.URDF_USE_INERTIA_FROM_FILE | p.URDF_USE_IMPLICIT_CYLINDER
            bodies, wheels = [], []
            for s in spec.spawns[:n]:
                body = p.loadURDF(str(desc.urdf_path), [float(s[0]), float(s[1]), 0.0],
                                  p.getQuaternionFromEuler([0, 0, float(s[2])]), useFixedBase=kinematic,
                                  flags=flags, physicsClientId=cid)
                joints = {p.getJointInfo(body, j, physicsClientId=cid)[1].decode(): j
                          for j in range(p.getNumJoints(body, physicsClientId=cid))}
                bodies.append(body)
                wheels.append([joints[desc.left_wheel_joint], joints[desc.right_wheel_joint]])
            v, w = BENCH_COMMAND
            half = 0.5 * desc.wheel_separation_m
            sl, sr = desc.wheel_axis_signs
            wheel_speeds = [sl * (v - w * half) / desc.wheel_radius_m, sr * (v + w * half) / desc.wheel_radius_m]
            torque = [float(desc.wheel_torque_max_nm)] * 2
            reach = float(desc.footprint_radius_m) + 0.01
            steps = max(1, int(round(sim_seconds / turn)))
            pose = np.array([[float(s[0]), float(s[1]), float(s[2])] for s in spec.spawns[:n]])
            t0 = timer()
            for _ in range(steps):
                for k in range(n_sub):
                    if kinematic:
                        # The same calls the kinematic robot makes: move, look for overlaps, set wheel joints.
                        pose[:, 0] += v * dt * np.cos(pose[:, 2])
                        pose[:, 1] += v * dt * np.sin(pose[:, 2])
                        pose[:, 2] += w * dt
                        for b, jw, q in zip(bodies, wheels, pose):
                            p.resetBasePositionAndOrientation(b, [q[0], q[1], 0.0],
                                                              p.getQuaternionFromEuler([0, 0, q[2]]),
                                                              physicsClientId=cid)
                            found = p.getOverlappingObjects([q[0] - reach, q[1] - reach, 0.0],
                                                            [q[0] + reach, q[1] + reach, 0.2],
                                                            physicsClientId=cid) or ()
                            for other in {o for o, _ in found if o != b}:
                                p.getClosestPoints(b, other, 0.0, physicsClientId=cid)
                            for j in jw:
                                p.resetJointState(b, j, 0.0, 0.0, physicsClientId=cid)
                    else:
                        for b, jw in zip(bodies, wheels):
                            p.setJointMotorControlArray(b, jw, p.VELOCITY_CONTROL, targetVelocities=wheel_speeds,
                                                        forces=torque, physicsClientId=cid)
                        p.stepSimulation(physicsClientId=cid)
                        for b, jw in zip(bodies, wheels):
                            p.getJointStates(b, jw, physicsClientId=cid)
                            p.getContactPoints(bodyA=b, physicsClientId=cid)
                    if k in cast_after:
                        _cast(cid, bodies, angles[cast_after[k]], lx, ly, lz, lyaw, r_start, float(prof.max_range_m))
            wall = timer() - t0
            out[n] = steps * turn / wall
        finally:
            p.disconnect(physicsClientId=cid)
    return out


def _cast(cid: int, bodies: list[int], angles: np.ndarray, lx: float, ly: float, lz: float, lyaw: float,
          r_start: float, r_end: float) -> None:
    """One batch of rays for every robot at its current base pose (the bare loop's sensor)."""
    starts, ends = [], []
    for b in bodies:
        pos, orn = p.getBasePositionAndOrientation(b, physicsClientId=cid)
        yaw = p.getEulerFromQuaternion(orn)[2]
        c, s = np.cos(yaw), np.sin(yaw)
        ox, oy = pos[0] + c * lx - s * ly, pos[1] + s * lx + c * ly
        a = yaw + lyaw + angles
        ca, sa = np.cos(a), np.sin(a)
        z = np.full(a.size, lz)
        starts.append(np.stack([ox + r_start * ca, oy + r_start * sa, z], axis=1))
        ends.append(np.stack([ox + r_end * ca, oy + r_end * sa, z], axis=1))
    st, en = np.concatenate(starts), np.concatenate(ends)
    batch = p.MAX_RAY_INTERSECTION_BATCH_SIZE
    for i in range(0, len(st), batch):
        p.rayTestBatch(st[i:i + batch], en[i:i + batch], physicsClientId=cid)


def bench_compare(num_robots_list: Sequence[int] = (1, 2, 4, 8), sim_seconds: float = 10.0, *,
                  world: str = "lab", repeats: int = 2, clock: str = "wall",
                  ray_batches: int | None = None) -> dict:
    """Env vs bare loop, dynamic and kinematic, measured in one run.

    Env and bare loop are measured back to back for each robot count (so a
    change in machine load hits both), `repeats` times, keeping the best rate
    of each.

    Returns:
        {"clock": clock, "dynamic": {n: {...}}, "kinematic": {n: {...}},
        "kinematic_variants": `bench_kinematic_variants`} with, per
        robot count, `env_rtf` and `bare_rtf` (sim s per wall or CPU s) and
        `env_time_over_bare` (the env's time for the same work over the bare
        loop's; 1.0 = no overhead, the target is <= 1.3).
    """
    result: dict = {"clock": clock, "ray_batches": ray_batches}
    for mode, kin in (("dynamic", False), ("kinematic", True)):
        result[mode] = {}
        for n in num_robots_list:
            env_best = bare_best = 0.0
            for _ in range(max(1, repeats)):
                rb = None if kin or ray_batches is None else ray_batches
                env_best = max(env_best, bench_env((n,), sim_seconds, kinematic=kin, world=world, clock=clock,
                                                   ray_batches=rb)[n])
                bare_best = max(bare_best, bench_bare_loop((n,), sim_seconds, kinematic=kin, world=world,
                                                           clock=clock, ray_batches=rb)[n])
            result[mode][str(n)] = {"env_rtf": env_best, "bare_rtf": bare_best,
                                    "env_time_over_bare": bare_best / env_best}
    result["kinematic_variants"] = bench_kinematic_variants(num_robots_list, sim_seconds, world=world,
                                                            repeats=repeats, clock=clock)
    return result


#: Kinematic-mode settings `bench_kinematic_variants` measures (name -> env cfg).
KINEMATIC_VARIANTS: dict[str, dict] = {
    "2d_default": {},  # 2-D caster, 4 substeps = 4 beam slices
    "bullet_rays": {"kinematic_raycast": "bullet"},  # rayTestBatch instead (the previous fast mode)
    "2d_1substep_4slices": {"kinematic_substeps": 1, "ray_batches": 4},  # one collision check per turn
    "2d_noise_free": {"noise": False},  # without the LDS-01 noise model
}


def bench_kinematic_variants(num_robots_list: Sequence[int] = (1, 2, 4, 8), sim_seconds: float = 10.0, *,
                             world: str = "lab", repeats: int = 2, clock: str = "wall") -> dict:
    """Real-time factors of the kinematic mode under `KINEMATIC_VARIANTS`, measured in one run.

    Returns:
        {variant: {str(num_robots): sim s per wall (or CPU) s}} (best of `repeats`).
    """
    out: dict = {}
    for name, cfg in KINEMATIC_VARIANTS.items():
        out[name] = {}
        for n in num_robots_list:
            out[name][str(n)] = max(bench_env((n,), sim_seconds, kinematic=True, world=world, clock=clock, **cfg)[n]
                                    for _ in range(max(1, repeats)))
    return out
