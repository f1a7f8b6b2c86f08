"""The PettingZoo parallel env: N TurtleBot3-like robots with LDS-01 lasers.

Thin: it composes `World` (bodies), `DiffDriveRobot` (drive + wheel odometry),
`LdsRig` (ray casting + the LDS-01 noise units) and keeps the PettingZoo
bookkeeping. One agent per robot, `robot_0 ... robot_{N-1}`.

One control step is one sensor turn (0.2 s for the LDS-01) by default. In the
dynamic mode physics runs at 240 Hz and the turn's beams are spread over the
physics substeps (beam slice k is cast after substep k), so a moving robot
sees the rotating-sensor motion distortion; `motion_distortion=False` casts
every beam at the end of the step instead. `ray_batches=B` casts the turn in
B slices (after every n_substeps/B substeps) instead of one per substep: fewer,
larger ray batches, a coarser time grid for the distortion (beams of a slice
share one pose; at 12 slices a beam's pose is at most 8 ms off).

`kinematic=True` is the fast mode for sweeps: no dynamics; each robot's
acceleration-limited diff-drive command is integrated exactly and the body is
placed with resetBasePositionAndOrientation, in `kinematic_substeps` steps per
turn (4 by default, so motion distortion is approximated by 4 beam slices;
the arc is exact at any substep count). With the 2-D caster `ray_batches` may
exceed the substeps: slices are then cast at poses along each substep's exact
arc, so e.g. `kinematic_substeps=1, ray_batches=8` keeps 8 distortion slices
with one collision check per turn. Beams are cast by `sim.raycast2d`
against the world's boxes and cylinders and the other robots' laser-housing
circles (`kinematic_raycast="bullet"` uses rayTestBatch instead); collisions
still go through PyBullet's getClosestPoints. It gives up wheel slip from
contact dynamics and physical reaction to collisions (bodies may
interpenetrate; collisions are still detected and reported), and robot parts
other than the housing at the scan height; the sensor, its noise and the
odometry noise are the same.

`faults` (see `sim.faults`) schedules robot failures (the agent is terminated
at its time and leaves `env.agents`; its body stays where it stopped, an
obstacle for the others), sensor faults (applied to the scan after the noise
model, dropouts drawn from a per-robot generator spawned at reset) and wheel
slip (the encoders count the slipping wheel's rotation 1 / (1 - slip_factor)
times; the robot's true motion is unchanged). `infos[agent]["faults"]` lists
the fault events of the step and the faults active at its end, when any.

Ground truth goes into `infos` only, never into observations.
"""

from __future__ import annotations

import os
from dataclasses import fields, is_dataclass
from typing import Any

import numpy as np
import pybullet as p
from gymnasium import spaces
from pettingzoo import ParallelEnv

from sim.errors import SimInputError
from sim.odometry import wrap_angle
from sim.trail import Trail

#: Odometry errors of the default robot: about 9 degrees of heading std after a
#: 10 m straight run on a Burger (see the formulas in sim/odometry.py), the drift
#: of a cheap robot that makes loop closure matter.
DEFAULT_ODOM_NOISE = {"slip_std_per_m": 0.005, "radius_error_std": 0.001}

#: Every accepted cfg key and its default. Unknown keys are rejected.
DEFAULT_CFG: dict[str, Any] = {
    "robot": "turtlebot3_burger",  # URDF model name or path
    "robot_overrides": None,  # dict of RobotDescription overrides (v_max_mps, ...)
    "sensor": "lds01",  # sensor profile name or path
    "noise": True,  # False: noise-free sensor (true ranges, 0.0 out of range)
    "odom_noise": "default",  # "default" (DEFAULT_ODOM_NOISE), None/False (exact), dict of OdomNoise fields, an OdomNoise
    "kinematic": False,
    "kinematic_substeps": 4,
    "physics_hz": 240.0,
    "control_dt_s": None,  # None: one sensor turn
    "motion_distortion": True,
    "ray_batches": None,  # ray batches per control step (<= substeps; kinematic 2-D: <= beams); None: one per substep
    "max_steps": None,  # truncation after this many steps; None: never
    "terminate_on_collision": False,
    "debug_truth": False,  # infos carry true_ranges_m and debiased_m
    "robot_reflectivity": 0.5,
    "world_seed": 0,  # seed of generated spawns/routes (map_server worlds)
    "render_px_per_m": 80.0,
    "kinematic_raycast": "2d",  # kinematic mode's rays: "2d" (sim.raycast2d, fast) or "bullet" (rayTestBatch)
    "faults": None,  # scheduled faults (sim.faults.FaultSchedule.from_config): robot_failures, sensor, wheel_slip
    # Placement error of each robot at reset, uniform in +/- these (default 0: exactly at the
    # spawn, as every figure in EXPERIMENTS.md was made). The worlds are drawn on a 5 cm
    # lattice and a map's origin is its robot's start, so an exact spawn puts every wall
    # face on a cell border and every wall along a grid axis, which no real start does
    # (EXPERIMENTS.md, "Start poses off the world's lattice").
    "spawn_jitter_m": 0.0,
    "spawn_jitter_deg": 0.0,
}


def parallel_env(world: str = "lab", num_robots: int = 2, seed: int | None = None,
                 render_mode: str | None = None, **cfg: Any) -> "CslamParallelEnv":
    """Make the env (see `CslamParallelEnv` for the arguments)."""
    return CslamParallelEnv(world=world, num_robots=num_robots, seed=seed, render_mode=render_mode, **cfg)


def _odom_noise(value: Any):
    from sim.odometry import OdomNoise

    if value is None or value is False:
        return None
    if isinstance(value, str):
        if value != "default":
            raise SimInputError(f"env cfg odom_noise: unknown value {value!r} (use 'default', None, a dict)")
        return OdomNoise(**DEFAULT_ODOM_NOISE)
    if isinstance(value, OdomNoise):
        return value
    if isinstance(value, dict):
        known = {f.name for f in fields(OdomNoise)} if is_dataclass(OdomNoise) else set(value)
        bad = sorted(set(value) - known)
        if bad:
            raise SimInputError(f"env cfg odom_noise: unknown fields {bad}; known {sorted(known)}")
        return OdomNoise(**value)
    raise SimInputError(f"env cfg odom_noise: expected 'default', None, dict or OdomNoise, got {type(value).__name__}")


def _active_faults(table: dict, agent: str, t: float) -> list[str]:
    """Lines naming the sensor faults and wheel slips of `agent` active at t (s)."""
    from sim.faults import TIME_TOL_S

    lines = []
    for kind, key in (("sensor fault", "sensor"), ("wheel slip", "wheel_slip")):
        for entry in table.get(key, {}).get(agent, []):
            t_end = entry["t_end"]
            if t >= entry["t_start"] - TIME_TOL_S and (t_end is None or t < t_end - TIME_TOL_S):
                params = ", ".join(f"{k} {v}" for k, v in entry.items() if k not in ("t_start", "t_end"))
                lines.append(f"t={t:.3f} s {agent}: {kind} active since t={entry['t_start']:.3f} s ({params})")
    return lines


class CslamParallelEnv(ParallelEnv):
    """N differential-drive robots with LDS-01 lasers in one PyBullet world.

    Args:
        world: world name (`worlds/<name>.yaml`), path (world YAML or map_server YAML),
            or a loaded `sim.worlds.WorldSpec`.
        num_robots: robots, at most the world's spawns.
        seed: default seed of the first `reset()`.
        render_mode: None, "rgb_array" (top-down image) or "human" (PyBullet GUI; needs DISPLAY).
        **cfg: see `DEFAULT_CFG`.

    Raises:
        SimInputError: unknown cfg key, bad value, too many robots, "human" without a display.
    """

    metadata = {"name": "cslam_v0", "render_modes": ["rgb_array", "human"], "render_fps": 5, "is_parallelizable": True}

    def __init__(self, world: str = "lab", num_robots: int = 2, seed: int | None = None,
                 render_mode: str | None = None, **cfg: Any) -> None:
        from sim.noise import load_profile
        from sim.urdf import load_robot_description
        from sim.worlds import load_world

        bad = sorted(set(cfg) - set(DEFAULT_CFG))
        if bad:
            raise SimInputError(f"parallel_env: unknown cfg keys {bad}; known {sorted(DEFAULT_CFG)}")
        self.cfg = {**DEFAULT_CFG, **cfg}
        if render_mode not in (None, "rgb_array", "human"):
            raise SimInputError(f"parallel_env: render_mode must be None, 'rgb_array' or 'human', got {render_mode!r}")
        if not isinstance(num_robots, (int, np.integer)) or num_robots < 1:
            raise SimInputError(f"parallel_env: num_robots must be a positive int, got {num_robots!r}")
        self.render_mode = render_mode
        self.num_robots = int(num_robots)
        # The env's generator; reset(seed=...) replaces it, reset() draws on.
        self._rng = np.random.default_rng(seed)

        if isinstance(world, (str, os.PathLike)):
            self.world_spec = load_world(world, num_robots=self.num_robots, seed=int(self.cfg["world_seed"]))
        else:  # an already loaded WorldSpec (benchmarks, generated worlds)
            self.world_spec = world
        if len(self.world_spec.spawns) < self.num_robots:
            raise SimInputError(
                f"parallel_env: world {self.world_spec.name!r} has {len(self.world_spec.spawns)} spawns, "
                f"{self.num_robots} robots asked")
        self.routes = {f"robot_{i}": np.asarray(self.world_spec.routes[i], dtype=np.float64)
                       for i in range(self.num_robots)}
        overrides = self.cfg["robot_overrides"] or {}
        if not isinstance(overrides, dict):
            raise SimInputError(f"env cfg robot_overrides must be a dict of RobotDescription fields, got {overrides!r}")
        self.robot_desc = load_robot_description(self.cfg["robot"], **overrides)
        self.sensor_profile = load_profile(self.cfg["sensor"])
        self._odom_noise = _odom_noise(self.cfg["odom_noise"])

        turn = float(self.sensor_profile.turn_period_s)
        self.control_dt_s = turn if self.cfg["control_dt_s"] is None else float(self.cfg["control_dt_s"])
        if not (np.isfinite(self.control_dt_s) and self.control_dt_s > 0):
            raise SimInputError(f"env cfg control_dt_s must be > 0, got {self.cfg['control_dt_s']}")
        if self.cfg["kinematic"]:
            ks = self.cfg["kinematic_substeps"]
            if isinstance(ks, bool) or not isinstance(ks, (int, np.integer)) or ks < 1:
                raise SimInputError(f"env cfg kinematic_substeps must be a positive int, got {ks!r}")
            self.n_substeps = int(ks)
        else:
            hz = float(self.cfg["physics_hz"])
            if not (np.isfinite(hz) and hz > 0):
                raise SimInputError(f"env cfg physics_hz must be > 0, got {hz}")
            self.n_substeps = int(round(self.control_dt_s * hz))
        if self.n_substeps < 1:
            raise SimInputError("env cfg: fewer than one physics substep per control step")
        self.physics_dt_s = self.control_dt_s / self.n_substeps
        for key, limit in (("spawn_jitter_m", 0.2), ("spawn_jitter_deg", 10.0)):
            v = self.cfg[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= float(v) <= limit:
                raise SimInputError(f"env cfg {key} must be a number in [0, {limit}], got {v!r}")
        if self.cfg["kinematic_raycast"] not in ("2d", "bullet"):
            raise SimInputError(f"env cfg kinematic_raycast must be '2d' or 'bullet', got {self.cfg['kinematic_raycast']!r}")
        max_steps = self.cfg["max_steps"]
        if max_steps is not None and (not isinstance(max_steps, (int, np.integer)) or max_steps < 1):
            raise SimInputError(f"env cfg max_steps must be a positive int or None, got {max_steps!r}")

        self.possible_agents = [f"robot_{i}" for i in range(self.num_robots)]
        self.agents: list[str] = []
        from sim.faults import FaultSchedule

        self.faults = FaultSchedule.from_config(self.cfg["faults"], self.possible_agents, "env cfg faults",
                                                scan_angles_rad=np.asarray(self.sensor_profile.angles_rad))
        self._fault_table = self.faults.to_dict()
        self._slip_agents = set(self._fault_table.get("wheel_slip", {}))
        n = int(self.sensor_profile.n_beams)
        d = self.robot_desc
        self._action_space = {
            a: spaces.Box(np.array([-d.v_max_mps, -d.w_max_radps], dtype=np.float32),
                          np.array([d.v_max_mps, d.w_max_radps], dtype=np.float32), dtype=np.float32)
            for a in self.possible_agents}
        self._observation_space = {
            a: spaces.Dict({
                "scan": spaces.Box(0.0, float(self.sensor_profile.max_range_m), (n,), np.float32),
                "intensity": spaces.Box(0.0, np.inf, (n,), np.float32),
                "odom": spaces.Box(-np.inf, np.inf, (3,), np.float32),
            }) for a in self.possible_agents}
        batches = self.n_substeps if self.cfg["ray_batches"] is None else self.cfg["ray_batches"]
        # The 2-D caster reads poses, not PyBullet, so it can cast between kinematic substeps.
        interp = bool(self.cfg["kinematic"]) and self.cfg["kinematic_raycast"] == "2d"
        hi = n if interp else self.n_substeps
        if isinstance(batches, bool) or not isinstance(batches, (int, np.integer)) or not 1 <= batches <= hi:
            what = "the beams (kinematic 2-D mode)" if interp else "the substeps"
            raise SimInputError(f"env cfg ray_batches must be an int in [1, {hi}] ({what}), "
                                f"got {self.cfg['ray_batches']!r}")
        slices = [slice(int(sl[0]), int(sl[-1]) + 1) for sl in np.array_split(np.arange(n), int(batches)) if sl.size]
        # Beam slice k is cast after substep _cast_after[k]: evenly spread over the turn.
        # Slices (contiguous beam runs) so the rig's index cache hashes them cheaply.
        # Each entry: [(fraction of the substep at which to cast, 1.0 = its end; slice), ...].
        self._cast_after: dict[int, list[tuple[float, slice]]] = {}
        if batches <= self.n_substeps:
            for k, sl in enumerate(slices):
                self._cast_after[int(round((k + 1) * self.n_substeps / batches)) - 1] = [(1.0, sl)]
        else:  # more slices than substeps: cast along each substep's exact arc
            for k, sl in enumerate(slices):
                at = (k + 1) * self.n_substeps / len(slices)  # in substeps from the turn's start
                sub = min(self.n_substeps - 1, int(np.ceil(at - 1e-9)) - 1)
                self._cast_after.setdefault(sub, []).append((min(1.0, at - sub), sl))

        if render_mode == "human":
            if not os.environ.get("DISPLAY"):
                raise SimInputError("parallel_env: render_mode='human' needs a display (DISPLAY is not set); "
                                    "use render_mode='rgb_array' headless")
            self._client = p.connect(p.GUI)
        else:
            self._client = p.connect(p.DIRECT)
        self._robots: list = []
        self._rig = None
        self._world = None
        # A state to render or query before the first reset; it does not draw on self._rng.
        self._build(np.random.default_rng(seed))

    # ----------------------------------------------------------------- spaces
    def observation_space(self, agent: str) -> spaces.Space:
        return self._observation_space[self._check_agent(agent)]

    def action_space(self, agent: str) -> spaces.Space:
        return self._action_space[self._check_agent(agent)]

    def _check_agent(self, agent: str) -> str:
        if agent not in self._action_space:
            raise SimInputError(f"unknown agent {agent!r}; agents are {self.possible_agents}")
        return agent

    # ------------------------------------------------------------ static facts
    @property
    def scan_angles_rad(self) -> np.ndarray:
        return np.asarray(self._rig.angles_rad, dtype=np.float64)

    @property
    def client_id(self) -> int:
        return self._client

    # ------------------------------------------------------------------ build
    def _build(self, rng: np.random.Generator) -> None:
        """(Re)build the PyBullet world, robots and sensors from one generator."""
        from sim.lds import LdsRig
        from sim.noise import SensorUnit
        from sim.robot import DiffDriveRobot
        from sim.world import World

        cid = self._client
        p.resetSimulation(physicsClientId=cid)
        p.setGravity(0, 0, -9.81, physicsClientId=cid)
        p.setTimeStep(self.physics_dt_s, physicsClientId=cid)
        self._world = World(cid, self.world_spec)
        # One child generator per robot and per role, so adding a role later
        # does not shift the others' streams.
        per_robot = rng.spawn(self.num_robots)
        self._robots = []
        units, noise_rngs = [], []
        self._fault_rngs = []
        for i, r_rng in enumerate(per_robot):
            # Children added later go last (faults fourth, placement fifth), so the earlier streams stay as they were.
            odom_rng, unit_rng, noise_rng, fault_rng, place_rng = r_rng.spawn(5)
            robot = DiffDriveRobot(cid, self.robot_desc, self._placed(self.world_spec.spawns[i], place_rng),
                                   kinematic=bool(self.cfg["kinematic"]), odom_noise=self._odom_noise, rng=odom_rng)
            agent = f"robot_{i}"
            if agent in self._slip_agents:
                robot.set_encoder_filter(self._slip_filter(agent))
            self._fault_rngs.append(fault_rng)
            self._world.register_body(robot.body_id, float(self.cfg["robot_reflectivity"]))
            self._robots.append(robot)
            units.append(SensorUnit.draw(self.sensor_profile, unit_rng))
            noise_rngs.append(noise_rng)
        caster = None
        if self.cfg["kinematic"] and self.cfg["kinematic_raycast"] == "2d":
            from sim.raycast2d import RayCaster2D

            caster = RayCaster2D(self.world_spec, float(self.robot_desc.laser_offset[2]), self._world.obstacle_ids,
                                 [r.body_id for r in self._robots], self._robots[0].housing_radius_m)
        self._rig = LdsRig(cid, self.sensor_profile, units if self.cfg["noise"] else None,
                           self._world.reflectivity_of, noise_rngs,
                           own_body_ids=[r.body_id for r in self._robots], caster=caster)
        self._t = 0.0
        self._t_sub = 0.0  # start of the current physics substep (wheel-slip windows)
        self._steps = 0
        self.faults.reset_events()
        self._last_ranges = [np.zeros(self.sensor_profile.n_beams, np.float32) for _ in self._robots]
        self._trails = [Trail(20000) for _ in self._robots]
        for trail, r in zip(self._trails, self._robots):
            trail.append(r.true_pose())

    def _placed(self, spawn, rng: np.random.Generator) -> np.ndarray:
        """The spawn pose moved by the placement error (`spawn_jitter_m`, `spawn_jitter_deg`)."""
        j_m = float(self.cfg["spawn_jitter_m"])
        j_rad = np.deg2rad(float(self.cfg["spawn_jitter_deg"]))
        pose = np.asarray(spawn, dtype=np.float64) + rng.uniform(-1.0, 1.0, 3) * np.array([j_m, j_m, j_rad])
        if j_rad > 0.0:
            pose[2] = wrap_angle(pose[2])
        return pose

    def _slip_filter(self, agent: str):
        """The encoder filter of one robot: wheel slip at the current substep's time."""
        faults = self.faults

        def encoder_increments(d_left_rad: float, d_right_rad: float) -> tuple[float, float]:
            return faults.encoder_increments(agent, self._t_sub, d_left_rad, d_right_rad)

        return encoder_increments

    # ------------------------------------------------------------- the API
    def reset(self, seed: int | None = None, options: dict | None = None):
        """Rebuild the world; the same seed gives the same episode.

        Returns:
            (observations, infos) for every agent.
        """
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self._build(self._rng)
        self.agents = list(self.possible_agents)
        obs, infos = self._sense(moving=False)
        return obs, infos

    def _parse_actions(self, actions: dict) -> None:
        if not isinstance(actions, dict):
            raise SimInputError(f"step: actions must be a dict agent -> (v, w), got {type(actions).__name__}")
        for agent in actions:
            if agent not in self._action_space:
                raise SimInputError(f"step: unknown agent {agent!r}; agents are {self.possible_agents}")
            if agent not in self.agents:
                raise SimInputError(f"step: agent {agent!r} is done (terminated or truncated) and takes no action")
        space = self._action_space
        for i, agent in enumerate(self.possible_agents):
            if agent not in self.agents:
                self._robots[i].set_command(0.0, 0.0)
                continue
            if agent not in actions:  # a live agent without an action stops
                self._robots[i].set_command(0.0, 0.0)
                continue
            try:
                a = np.asarray(actions[agent], dtype=np.float64)
            except (TypeError, ValueError) as exc:
                raise SimInputError(f"step: action of {agent} is not numeric: {actions[agent]!r}") from exc
            if a.shape != (2,):
                raise SimInputError(f"step: action of {agent} must have shape (2,) (v, w), got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise SimInputError(f"step: action of {agent} is not finite: {a.tolist()}")
            a = np.clip(a, space[agent].low, space[agent].high)
            self._robots[i].set_command(float(a[0]), float(a[1]))

    def step(self, actions: dict):
        """Advance one control step (one sensor turn by default).

        Args:
            actions: live agent -> (v m/s, w rad/s); clipped to the limits;
                a live agent left out stops.

        Returns:
            observations, rewards (all 0.0), terminations, truncations, infos
            of the agents live at the start of the step.

        Raises:
            SimInputError: unknown or done agent, NaN/inf or wrong-shape action.
        """
        self._parse_actions(actions)
        live = list(self.agents)
        if not live:
            return {}, {}, {}, {}, {}
        obs, infos = self._sense(moving=True)
        self._steps += 1
        truncate = self.cfg["max_steps"] is not None and self._steps >= self.cfg["max_steps"]
        terminations = {a: bool((self.cfg["terminate_on_collision"] and infos[a]["collision"])
                                or self.faults.failed(a, self._t)) for a in live}
        truncations = {a: bool(truncate and not terminations[a]) for a in live}
        rewards = {a: 0.0 for a in live}
        obs = {a: obs[a] for a in live}
        infos = {a: infos[a] for a in live}
        self.agents = [a for a in live if not (terminations[a] or truncations[a])]
        return obs, rewards, terminations, truncations, infos

    def _laser_poses_at(self, frac: float) -> np.ndarray:
        """Laser poses `frac` of the way through the current kinematic substep."""
        return np.array([r.laser_pose_tuple(frac) for r in self._robots])

    def _laser_poses(self) -> np.ndarray:
        return np.array([r.laser_pose_tuple() for r in self._robots])

    def _sense(self, moving: bool):
        """Run one turn (physics + beams) when `moving`, else a turn at rest."""
        cid = self._client
        rig = self._rig
        collided = np.zeros(len(self._robots), dtype=bool)
        rig.begin_turn()
        t_turn_start = self._t
        if moving:
            dt = self.physics_dt_s
            distort = bool(self.cfg["motion_distortion"])
            dynamic = not self.cfg["kinematic"]
            robots, cast_after = self._robots, self._cast_after
            touched = [False] * len(robots)
            for sub in range(self.n_substeps):
                self._t_sub = t_turn_start + sub * dt
                for r in robots:
                    r.pre_physics_step(dt)
                if dynamic:
                    p.stepSimulation(physicsClientId=cid)
                for i, r in enumerate(robots):
                    r.post_physics_step(dt)
                    # A touch in any substep counts, not only in the last one.
                    touched[i] = r.in_collision() or touched[i]
                if distort and sub in cast_after:
                    for frac, sl in cast_after[sub]:
                        rig.cast_beams(sl, self._laser_poses() if frac >= 1.0 else self._laser_poses_at(frac))
            collided[:] = touched
            if not distort:
                rig.cast_beams(slice(None), self._laser_poses())
            self._t += self.control_dt_s
        else:
            rig.cast_beams(slice(None), self._laser_poses())
        res = rig.end_turn()
        max_r = float(self.sensor_profile.max_range_m)
        faults = self.faults
        events = [] if faults.empty else faults.events(self._t, t_prev=t_turn_start if moving else None)
        obs, infos = {}, {}
        # All robots at once (R, n); each agent gets its own row.
        all_ranges = np.asarray(res.ranges_m, dtype=np.float32)
        # The space is [0, max_range]: anything else is a no-return, as the driver reports.
        all_ranges = np.where(np.isfinite(all_ranges) & (all_ranges >= 0) & (all_ranges <= max_r),
                              all_ranges, 0.0).astype(np.float32)
        all_intensity = np.asarray(res.intensity, dtype=np.float32)
        all_intensity = np.where(np.isfinite(all_intensity) & (all_intensity >= 0), all_intensity, 0.0).astype(np.float32)
        debug = bool(self.cfg["debug_truth"])
        if debug:
            all_true = np.asarray(res.true_ranges_m, dtype=np.float32)
            all_debiased = np.array(res.debiased_m, dtype=np.float32)
        for i, agent in enumerate(self.possible_agents):
            robot = self._robots[i]
            ranges, intensity = all_ranges[i], all_intensity[i]
            if not faults.empty:
                ranges, intensity = faults.apply_scan(agent, self._t, ranges, intensity, self._fault_rngs[i])
            pose = robot.true_pose()  # a fresh array
            obs[agent] = {"scan": ranges, "intensity": intensity, "odom": robot.odom_pose().astype(np.float32)}
            info = {"pose": pose, "t": float(self._t), "collision": bool(collided[i])}
            if debug:
                info["true_ranges_m"] = all_true[i]
                info["debiased_m"] = all_debiased[i]
            if events or not faults.empty:
                lines = [e for e in events if f" {agent}: " in e] + _active_faults(self._fault_table, agent, self._t)
                if lines:
                    info["faults"] = lines
            infos[agent] = info
            self._last_ranges[i] = ranges
            if moving:
                self._trails[i].append(pose)
        return obs, infos

    # ----------------------------------------------------------- rendering
    def render(self):
        """rgb_array: (H, W, 3) uint8 top-down image; human: the GUI shows it (returns None)."""
        if self.render_mode is None:
            return None
        if self.render_mode == "human":
            return None
        from sim.render import beam_hit_points, render_topdown

        poses = np.stack([r.true_pose() for r in self._robots])
        off = self.robot_desc.laser_offset
        angles = self.scan_angles_rad
        hits = [beam_hit_points(poses[i], off, angles, self._last_ranges[i]) for i in range(len(self._robots))]
        return render_topdown(
            self.world_spec, robot_poses=poses, robot_radius_m=float(self.robot_desc.footprint_radius_m),
            beam_hits=hits, routes=[self.routes[a] for a in self.possible_agents],
            trails=[t.points() for t in self._trails], px_per_m=float(self.cfg["render_px_per_m"]))

    def close(self) -> None:
        if self._client is not None and p.isConnected(physicsClientId=self._client):
            p.disconnect(physicsClientId=self._client)
        self._client = None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown: pybullet may be gone
            pass
