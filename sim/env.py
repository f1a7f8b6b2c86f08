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
turn (4 by default, so motion distortion is approximated by 4 beam slices).
It gives up wheel slip from contact dynamics and physical reaction to
collisions (bodies may interpenetrate; collisions are still detected and
reported); the sensor, its noise and the odometry noise are the same.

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
    "ray_batches": None,  # ray batches per control step (<= substeps); None: one per physics substep
    "max_steps": None,  # truncation after this many steps; None: never
    "terminate_on_collision": False,
    "debug_truth": False,  # infos carry true_ranges_m and debiased_m
    "robot_reflectivity": 0.5,
    "world_seed": 0,  # seed of generated spawns/routes (map_server worlds)
    "render_px_per_m": 80.0,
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
        max_steps = self.cfg["max_steps"]
        if max_steps is not None and (not isinstance(max_steps, (int, np.integer)) or max_steps < 1):
            raise SimInputError(f"env cfg max_steps must be a positive int or None, got {max_steps!r}")

        self.possible_agents = [f"robot_{i}" for i in range(self.num_robots)]
        self.agents: list[str] = []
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
        if isinstance(batches, bool) or not isinstance(batches, (int, np.integer)) or not 1 <= batches <= self.n_substeps:
            raise SimInputError(f"env cfg ray_batches must be an int in [1, {self.n_substeps}] (the substeps), "
                                f"got {self.cfg['ray_batches']!r}")
        # Beam slice k is cast after substep _cast_after[k]: evenly spread over the turn.
        self._cast_after = {int(round((k + 1) * self.n_substeps / batches)) - 1: sl
                            for k, sl in enumerate(np.array_split(np.arange(n), int(batches)))}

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
        for i, r_rng in enumerate(per_robot):
            odom_rng, unit_rng, noise_rng = r_rng.spawn(3)
            robot = DiffDriveRobot(cid, self.robot_desc, np.asarray(self.world_spec.spawns[i], dtype=np.float64),
                                   kinematic=bool(self.cfg["kinematic"]), odom_noise=self._odom_noise, rng=odom_rng)
            self._world.register_body(robot.body_id, float(self.cfg["robot_reflectivity"]))
            self._robots.append(robot)
            units.append(SensorUnit.draw(self.sensor_profile, unit_rng))
            noise_rngs.append(noise_rng)
        self._rig = LdsRig(cid, self.sensor_profile, units if self.cfg["noise"] else None,
                           self._world.reflectivity_of, noise_rngs,
                           own_body_ids=[r.body_id for r in self._robots])
        self._t = 0.0
        self._steps = 0
        self._last_ranges = [np.zeros(self.sensor_profile.n_beams, np.float32) for _ in self._robots]
        self._trails: list[list[np.ndarray]] = [[r.true_pose()[:2].copy()] for r in self._robots]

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
        terminations = {a: bool(self.cfg["terminate_on_collision"] and infos[a]["collision"]) for a in live}
        truncations = {a: bool(truncate and not terminations[a]) for a in live}
        rewards = {a: 0.0 for a in live}
        obs = {a: obs[a] for a in live}
        infos = {a: infos[a] for a in live}
        self.agents = [a for a in live if not (terminations[a] or truncations[a])]
        return obs, rewards, terminations, truncations, infos

    def _laser_poses(self) -> np.ndarray:
        return np.stack([r.laser_pose_world() for r in self._robots])

    def _sense(self, moving: bool):
        """Run one turn (physics + beams) when `moving`, else a turn at rest."""
        cid = self._client
        rig = self._rig
        collided = np.zeros(len(self._robots), dtype=bool)
        rig.begin_turn()
        if moving:
            dt = self.physics_dt_s
            distort = bool(self.cfg["motion_distortion"])
            dynamic = not self.cfg["kinematic"]
            for sub in range(self.n_substeps):
                for r in self._robots:
                    r.pre_physics_step(dt)
                if dynamic:
                    p.stepSimulation(physicsClientId=cid)
                for i, r in enumerate(self._robots):
                    r.post_physics_step(dt)
                    # A touch in any substep counts, not only in the last one.
                    collided[i] |= r.in_collision()
                if distort and sub in self._cast_after:
                    rig.cast_beams(self._cast_after[sub], self._laser_poses())
            if not distort:
                rig.cast_beams(np.arange(self.sensor_profile.n_beams), self._laser_poses())
            self._t += self.control_dt_s
        else:
            rig.cast_beams(np.arange(self.sensor_profile.n_beams), self._laser_poses())
        res = rig.end_turn()
        max_r = float(self.sensor_profile.max_range_m)
        obs, infos = {}, {}
        for i, agent in enumerate(self.possible_agents):
            robot = self._robots[i]
            ranges = np.asarray(res.ranges_m[i], dtype=np.float32)
            # The space is [0, max_range]: anything else is a no-return, as the driver reports.
            ranges = np.where(np.isfinite(ranges) & (ranges >= 0) & (ranges <= max_r), ranges, 0.0).astype(np.float32)
            intensity = np.asarray(res.intensity[i], dtype=np.float32)
            intensity = np.where(np.isfinite(intensity) & (intensity >= 0), intensity, 0.0).astype(np.float32)
            pose = np.asarray(robot.true_pose(), dtype=np.float64).copy()
            obs[agent] = {"scan": ranges, "intensity": intensity,
                          "odom": np.asarray(robot.odom_pose(), dtype=np.float32).copy()}
            info = {"pose": pose, "t": float(self._t), "collision": bool(collided[i])}
            if self.cfg["debug_truth"]:
                info["true_ranges_m"] = np.asarray(res.true_ranges_m[i], dtype=np.float32).copy()
                info["debiased_m"] = np.asarray(res.debiased_m[i], dtype=np.float32).copy()
            infos[agent] = info
            self._last_ranges[i] = ranges
            if moving:
                self._trails[i].append(pose[:2].copy())
                if len(self._trails[i]) > 20000:
                    del self._trails[i][: len(self._trails[i]) - 20000]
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
            trails=[np.asarray(t) for t in self._trails], px_per_m=float(self.cfg["render_px_per_m"]))

    def close(self) -> None:
        if self._client is not None and p.isConnected(physicsClientId=self._client):
            p.disconnect(physicsClientId=self._client)
        self._client = None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown: pybullet may be gone
            pass
