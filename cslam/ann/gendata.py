"""Making ANN data from the simulator: a calibration rig and robots driving worlds.

Rig mode (`generate_rig`, pure numpy via `sim.noise`): as a lab calibrates a
laser: a flat board 0.6 m wide of one of several reflectivities (0.1-0.9) is
put at a known distance (board centre 0.12-3.5 m, drawn with density
proportional to distance so every range band gets similar row counts, since
a far board covers fewer beams), turned by a known incidence angle (0-70
degrees) and at a random bearing around the sensor; every beam that hits the
board is a row. World name "rig".

Route mode (`generate_route`, `sim.env` with ``debug_truth=True``, imported
lazily): robots drive each world's routes with pure pursuit, then wander
(random turns, backing away from anything nearer than 0.35 m in front, as
seen in the robot's own scan) until each has its quota of rows.

Units: rig unit k of seed s is ``SensorUnit.draw(profile, default_rng([s, k]))``
(board poses and noise from ``default_rng([s, k, session, 1])``),
id ``s * 10000 + k``. In route mode the env draws each robot's unit from the
episode seed; robot i of episode e gets id ``s * 10000 + 5000 + e * R + i``
(R robots per episode), a different unit from every rig unit.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from cslam.ann.dataset import COLUMNS, AnnDataset, make_dataset, unit_id_of
from cslam.ann.features import estimate_incidence

RIG_REFLECTIVITIES = (0.1, 0.3, 0.5, 0.7, 0.9)
RIG_BOARD_WIDTH_M = 0.6
RIG_MAX_INCIDENCE_RAD = np.deg2rad(70.0)
ROUTE_UNIT_OFFSET = 5000


def _progress(total: int, desc: str, enabled: bool) -> Any:
    from cslam.progress import progress_bar

    return progress_bar(total=total, desc=desc, unit="rows", enabled=enabled)


def rig_scene(
    angles_rad: np.ndarray, centre_m: np.ndarray, bearing_rad: np.ndarray, incidence_rad: np.ndarray, width_m: float = RIG_BOARD_WIDTH_M
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """True ranges, per-beam incidence and hit mask of B boards, one per scan.

    Args:
        angles_rad: (n,) beam bearings.
        centre_m, bearing_rad, incidence_rad: (B,) board centre distance, its
            bearing from the sensor and the angle between its normal and the
            line of sight to its centre.

    Returns:
        (true_m (B, n), incidence (B, n), hit (B, n)).
    """
    a = angles_rad[None, :]
    psi = bearing_rad[:, None]
    c = centre_m[:, None] * np.stack([np.cos(psi), np.sin(psi)])  # (2, B, 1)
    # Normal points back at the sensor, turned by the incidence angle.
    phi = psi + np.pi + incidence_rad[:, None]
    nx, ny = np.cos(phi), np.sin(phi)
    ux, uy = np.cos(a), np.sin(a)
    denom = ux * nx + uy * ny  # < 0 for beams that face the board
    with np.errstate(divide="ignore", invalid="ignore"):
        r = (c[0] * nx + c[1] * ny) / denom
    px, py = r * ux - c[0], r * uy - c[1]
    along = np.abs(-ny * px + nx * py)  # offset from the board centre along the board
    hit = (denom < -1e-6) & (r > 0) & (along <= width_m / 2)
    inc = np.arccos(np.clip(-denom, 0.0, 1.0))
    return np.where(hit, r, 0.0), np.where(hit, inc, 0.0), hit


def generate_rig(
    profile_name: str = "lds01",
    *,
    units: int = 4,
    samples: int = 20000,
    seed: int = 0,
    session: int = 0,
    boards_per_batch: int = 64,
    progress: bool = True,
) -> AnnDataset:
    """Calibration-rig rows for `units` sensor units, `samples` rows each.

    Args:
        session: calibration session: the same seed and another session give
            the same units with new board poses and noise (held-out rig data
            for a per-unit model).

    Returns:
        The data set (world "rig").
    """
    from sim.noise import SensorUnit, load_profile

    profile = load_profile(profile_name)
    angles = profile.angles_rad
    lo, hi = profile.min_range_m, profile.max_range_m
    rows: dict[str, list[np.ndarray]] = {c: [] for c in COLUMNS}
    bar = _progress(units * samples, "rig", progress)
    for k in range(units):
        unit = SensorUnit.draw(profile, np.random.default_rng([seed, k]))
        rng = np.random.default_rng([seed, k, session, 1])
        got = 0
        while got < samples:
            b = boards_per_batch
            centre = np.sqrt(rng.uniform(lo**2, hi**2, b))
            bearing = rng.uniform(-np.pi, np.pi, b)
            inc_c = rng.uniform(-RIG_MAX_INCIDENCE_RAD, RIG_MAX_INCIDENCE_RAD, b)
            rho = np.asarray(RIG_REFLECTIVITIES)[rng.integers(0, len(RIG_REFLECTIVITIES), b)]
            true_m, inc, hit = rig_scene(angles, centre, bearing, inc_c)
            meas = unit.measure(true_m, rho[:, None], inc, hit, rng)
            inc_est = estimate_incidence(meas.ranges_m, angles, wrap=profile.full_turn)
            keep = hit & (meas.ranges_m > 0) & (true_m >= lo) & (true_m <= hi)
            n_keep = int(keep.sum())
            take = min(n_keep, samples - got)
            sel = np.flatnonzero(keep.ravel())[:take]
            _append(rows, sel, meas.ranges_m, meas.intensity, np.broadcast_to(angles, true_m.shape), inc_est, true_m, meas.debiased_m, unit_id_of(seed, k), 0)
            got += take
            bar.update(take)
    bar.close()
    return make_dataset(rows, ["rig"], profile=profile.name, seed=seed, mode="rig", extra={"session": session, "rig": {
        "reflectivities": list(RIG_REFLECTIVITIES), "board_width_m": RIG_BOARD_WIDTH_M,
        "max_incidence_deg": float(np.rad2deg(RIG_MAX_INCIDENCE_RAD))}})


def _append(rows: dict[str, list[np.ndarray]], sel: np.ndarray, raw: Any, inten: Any, ang: Any, inc_est: Any, true_m: Any, debiased: Any, unit_id: int, world_id: int) -> None:
    rows["raw_m"].append(np.ravel(raw)[sel])
    rows["intensity"].append(np.ravel(inten)[sel])
    rows["angle_rad"].append(np.ravel(ang)[sel])
    rows["incidence_est_rad"].append(np.ravel(inc_est)[sel])
    rows["true_m"].append(np.ravel(true_m)[sel])
    rows["debiased_m"].append(np.ravel(debiased)[sel])
    rows["unit_id"].append(np.full(sel.size, unit_id, dtype=np.int64))
    rows["world_id"].append(np.full(sel.size, world_id, dtype=np.int32))


def _wander(scan: np.ndarray, angles: np.ndarray, rng: np.random.Generator, state: dict[str, float], v_max: float, w_max: float) -> tuple[float, float]:
    """Random wandering that turns away from anything close ahead (from the robot's own scan)."""
    front = np.abs(np.angle(np.exp(1j * angles))) < np.deg2rad(35)
    ahead = scan[front]
    ahead = ahead[ahead > 0]
    near = float(ahead.min()) if ahead.size else np.inf
    if near < 0.35:
        if state.get("turn", 0.0) == 0.0:
            state["turn"] = float(rng.choice([-1.0, 1.0]))
        return -0.02, state["turn"] * w_max * 0.8
    state["turn"] = 0.0
    if rng.random() < 0.1:
        state["w"] = float(rng.uniform(-0.6, 0.6) * w_max)
    return 0.7 * v_max, state.get("w", 0.0)


def generate_route(
    worlds: Sequence[str],
    *,
    units: int = 2,
    samples: int = 20000,
    seed: int = 0,
    robots_per_episode: int = 2,
    max_steps: int = 3000,
    beam_stride: int = 1,
    progress: bool = True,
    profile_name: str = "lds01",
) -> AnnDataset:
    """Rows from robots driving each world's routes, then wandering.

    Args:
        worlds: world names or map_server YAML paths.
        units: sensor units (robots) per world.
        samples: rows per unit.
        seed: base seed (episode seeds derive from it).
        robots_per_episode: robots in the world at once.
        max_steps: step cap per episode (a robot stuck in a corner ends early).
        beam_stride: keep every k-th scan's rows (less correlated data per row).
        profile_name: the sensor profile the robots carry (robots/sensors/<name>.yaml).

    Returns:
        The data set (one world entry per world).
    """
    from sim.env import parallel_env
    from sim.follower import PurePursuit

    rows: dict[str, list[np.ndarray]] = {c: [] for c in COLUMNS}
    names = [str(w) for w in worlds]
    bar = _progress(len(names) * units * samples, "route", progress)
    episode = 0
    manifest_profile = profile_name
    for w_idx, world in enumerate(names):
        left = units
        while left > 0:
            n_rob = min(robots_per_episode, left)
            ep_seed = int(np.random.SeedSequence([seed, w_idx, episode]).generate_state(1)[0])
            env = parallel_env(world=world, num_robots=n_rob, seed=ep_seed, kinematic=True, debug_truth=True, world_seed=seed,
                               sensor=profile_name)
            try:
                manifest_profile = env.sensor_profile.name
                obs, infos = env.reset(seed=ep_seed)
                angles = np.asarray(env.scan_angles_rad, dtype=np.float64)
                agents = list(env.possible_agents)
                rng = np.random.default_rng([seed, w_idx, episode, 1])
                desc = env.robot_desc
                followers = [PurePursuit(env.world_spec.routes[i], v_max=desc.v_max_mps, w_max=desc.w_max_radps) for i in range(n_rob)]
                wander_state = [dict() for _ in range(n_rob)]
                got = [0] * n_rob
                uids = [unit_id_of(seed, ROUTE_UNIT_OFFSET + episode * robots_per_episode + i) for i in range(n_rob)]
                for step in range(max_steps):
                    for i, agent in enumerate(agents):
                        if got[i] >= samples or step % beam_stride:
                            continue
                        raw = obs[agent]["scan"]
                        true_m = infos[agent]["true_ranges_m"]
                        keep = (raw > 0) & np.isfinite(true_m) & (true_m > 0)
                        sel = np.flatnonzero(keep)[: samples - got[i]]
                        inc_est = estimate_incidence(raw, angles)
                        _append(rows, sel, raw, obs[agent]["intensity"], angles, inc_est, true_m, infos[agent]["debiased_m"], uids[i], w_idx)
                        got[i] += sel.size
                        bar.update(sel.size)
                    if min(got) >= samples:
                        break
                    actions = {}
                    for i, agent in enumerate(agents):
                        f = followers[i]
                        if not f.done:
                            actions[agent] = np.array(f.action(infos[agent]["pose"]), dtype=np.float32)
                        if f.done or infos[agent].get("collision"):
                            actions[agent] = np.array(_wander(obs[agent]["scan"], angles, rng, wander_state[i], desc.v_max_mps, desc.w_max_radps), dtype=np.float32)
                    obs, _, _, _, infos = env.step(actions)
            finally:
                env.close()
            left -= n_rob
            episode += 1
    bar.close()
    return make_dataset(rows, names, profile=manifest_profile, seed=seed, mode="route")
