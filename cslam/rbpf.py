"""GMapping-class Rao-Blackwellized particle filter on occupancy grids.

One update per laser reading (Grisetti, Stachniss, Burgard 2007; OpenSLAM GMapping):
1. every particle is moved by the odometry increment through the noisy motion
   model (`cslam.motion`), at every reading;
2. when the robot has travelled `linear_update` m, turned `angular_update` rad, or
   `temporal_update` s have passed (or on the first reading), the scan is processed:
   each particle's pose is refined by the scan matcher in its own map (improved
   proposal: the optimum, or a sample from the Gaussian fitted around it), a match
   scoring below `min_score` keeps the motion-model pose; the particle's log weight
   grows by the observation log-likelihood at its pose; when the match of the
   lead particle (the one that would carry the most weight after this scan) is
   poor, a wider search (`cslam.recovery`) runs first;
3. weights are normalised with GMapping's smoothing gain 1 / (ogain * N) (N
   capped at `filter.gain_particle_cap` where set); when
   N_eff < resample_threshold * N the particles are drawn again (low variance) and
   the weights reset;
4. the scan is integrated into every surviving particle's map (right after a
   resampling, once per ancestor, its copies sharing the result).

State lives in arrays over particles, not in particle objects:
- `poses` (N, 3), `log_weights` (N,) since the last resampling, `weight_sums` (N,)
  accumulated over the whole run (the best particle is the one with the largest);
- maps: `cslam.grid.TiledGrids`, tiles shared between particles by reference and
  copied on write, so resampling copies tile tables, never maps;
- trajectories: a tree of scan nodes (parent index, pose, reading index), one node
  per particle per processed scan; a particle holds only the index of its newest
  node, resampling copies that index, and any particle's path is recovered by
  walking parents to the root.
"""

from __future__ import annotations

import numpy as np

from cslam.config import SlamConfig, get_grid, get_matcher, get_motion_model
from cslam.errors import InputError
from cslam.grid import returns_of
from cslam.maps import OccupancyMap
from cslam.memory import RowBuffer
from cslam.motion import compose, relative, wrap
from cslam.recovery import RecoverySearch, lead_particle, usable_beams
from cslam.resample import low_variance_resample, neff, normalize_log_weights
from cslam.scan import ScanSpec


class Rbpf:
    """The filter for one robot.

    Args:
        spec: beam geometry of the laser.
        config: all parameters (validated here).
        rng: the filter's generator (motion noise, proposal, resampling); a seed is accepted.
        initial_pose: pose of the first reading in the map frame.
    """

    def __init__(self, spec: ScanSpec, config: SlamConfig, rng: np.random.Generator | int | None = None,
                 initial_pose=(0.0, 0.0, 0.0)) -> None:
        self.spec = spec
        self.config = config.validate()
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        n = config.filter.particles
        self.n = n
        self.poses = np.tile(np.asarray(initial_pose, dtype=np.float64), (n, 1))
        self.log_weights = np.zeros(n)
        self.weight_sums = np.zeros(n)
        self.grids = get_grid(config, n, centre_xy=tuple(np.asarray(initial_pose, dtype=np.float64)[:2]))
        self.motion = get_motion_model(config, self.rng)
        self.matcher = get_matcher(config)
        self.recovery = RecoverySearch(config.recovery, self.matcher)
        self._laser_offset = np.asarray(spec.laser_offset, dtype=np.float64)
        # Trajectory tree: nodes in creation order, so a parent's index is below its
        # children's; nodes [0, _tree_stable) are ancestors of every particle.
        self._node_parent = np.empty(1024, dtype=np.int64)
        self._node_pose = np.empty((1024, 3))
        self._node_reading = np.empty(1024, dtype=np.int64)
        self._n_nodes = 0
        self._tree_stable = 0
        self.n_tree_compactions = 0
        self.node_of = np.full(n, -1, dtype=np.int64)
        # Per-reading rows in flat arrays (32 B a reading), not lists of Python objects.
        self._reading_t = RowBuffer()
        # Update triggers.
        self._odom_last: np.ndarray | None = None
        self._raw_last: tuple[float, np.ndarray] | None = None  # (t, odometry as given) of the last reading
        self._scan_odom = RowBuffer(3)
        self._lin = 0.0
        self._ang = 0.0
        self._last_update_t = -np.inf
        self._odom_processed: np.ndarray | None = None  # odometry at the last processed scan
        self.n_readings = 0
        self.n_processed = 0
        self.n_resamples = 0
        self.n_match_refused = 0
        self.last_neff = float(n)

    # ---- the update -------------------------------------------------------------------
    def update(self, odom_pose, ranges_m, t: float) -> bool:
        """Feed one laser reading with its odometry pose.

        Args:
            odom_pose: (3,) odometry pose at the reading.
            ranges_m: (n_beams,) ranges; no-returns (0, NaN, inf, out of range) allowed.
            t: time stamp, s.
        Returns:
            True if the reading was processed (matched and integrated), False if only
            the motion was applied (update thresholds not reached).
        Raises:
            InputError: wrong scan length or a non-finite odometry pose.
        """
        odom = np.asarray(odom_pose, dtype=np.float64).reshape(-1)
        if odom.shape != (3,) or not np.isfinite(odom).all():
            raise InputError(f"Rbpf.update: odom_pose must be 3 finite numbers, got {odom_pose!r}")
        if not np.isfinite(t):
            raise InputError(f"Rbpf.update: time stamp t must be finite, got {t!r}")
        try:
            ranges = self.spec.check(ranges_m)
        except ValueError as exc:
            raise InputError(f"Rbpf.update: {exc}") from None
        fc = self.config.filter
        odom = self._odom_at_scan(odom, float(t))
        self._scan_odom.append(odom)
        first = self._odom_last is None
        if not first:
            self.poses = self.motion.sample(self.poses, self._odom_last, odom)
            move = relative(self._odom_last, odom)
            self._lin += float(np.hypot(move[0], move[1]))
            self._ang += float(abs(move[2]))
        self._odom_last = odom
        reading = self.n_readings
        self.n_readings += 1
        self._reading_t.append(float(t))
        trigger = (
            first
            or self._lin >= fc.linear_update
            or self._ang >= fc.angular_update
            or (fc.temporal_update >= 0 and t - self._last_update_t > fc.temporal_update)
        )
        if not trigger:
            return False
        r, cb, sb = returns_of(self.spec, ranges)
        if self.n_processed == 0:
            self.grids.integrate(self._laser_poses(self.poses[:1]), r, cb, sb,
                                 self.config.matcher.max_urange_m, np.array([0]))
            self.grids.share_all_from(0)
        else:
            self._correct(r, cb, sb)
            drawn = self._maybe_resample()
            self._integrate(r, cb, sb, drawn)
        self._add_nodes(reading)
        self._odom_processed = odom
        self._lin = 0.0
        self._ang = 0.0
        self._last_update_t = float(t)
        self.n_processed += 1
        return True

    def _odom_at_scan(self, odom: np.ndarray, t: float) -> np.ndarray:
        """Odometry pose when the scan was taken: at t - laser_lag_s.

        Interpolated along the odometry increment from the reading before (a
        constant-velocity step); held at that reading's pose when the lag is
        longer than the gap. The first reading and lag 0 keep `odom`.
        """
        lag = self.config.filter.laser_lag_s
        prev = self._raw_last
        self._raw_last = (t, odom)
        if lag <= 0.0 or prev is None:
            return odom
        t_prev, odom_prev = prev
        dt = t - t_prev
        frac = min(max(1.0 - lag / dt, 0.0), 1.0) if dt > 0 else 1.0
        step = relative(odom_prev[None, :], odom[None, :])[0] * frac
        return compose(odom_prev[None, :], step[None, :])[0]

    def scan_odometry(self) -> np.ndarray:
        """(n_readings, 3) odometry pose used for each reading (lag-corrected)."""
        return self._scan_odom.array()

    def reading_times(self) -> np.ndarray:
        """(n_readings,) time stamp of each reading, as given to `update`."""
        return self._reading_t.array()

    def _laser_poses(self, poses: np.ndarray) -> np.ndarray:
        return compose(poses, self._laser_offset[None, :])

    def _correct(self, r, cb, sb) -> None:
        mc = self.config.matcher
        off = self.spec.laser_offset
        res = self.matcher.match(self.grids, self.poses, r, cb, sb, off, **self._prediction())
        n_beams = usable_beams(r, mc)
        # Judge the match of the particle resampling would keep, not of the best
        # scorer: a lucky low-weight particle matching well is dropped all the same.
        if self.recovery.enabled:
            lead = lead_particle(self.log_weights, res.log_lik)
            if self.recovery.triggered(res.score, n_beams, lead):
                self.recovery.search(self.grids, self.poses, res, r, cb, sb, off, n_beams, lead)
        ok = res.score > mc.min_score
        self.n_match_refused += int((~ok).sum())
        new = self.poses.copy()
        if mc.proposal == "gaussian":
            # Sample from the Gaussian fitted to the likelihood around the optimum; a
            # small floor keeps it proper when the likelihood is sharply peaked.
            chol = np.linalg.cholesky(res.cov + np.diag([1e-6, 1e-6, 1e-7])[None])
            z = self.rng.standard_normal((self.n, 3))
            sampled = res.mean + np.einsum("nij,nj->ni", chol, z)
            new[ok] = sampled[ok]
            new[:, 2] = wrap(new[:, 2])
        else:
            new[ok] = res.poses[ok]
        self.poses = new
        # The climber already has the likelihood at its optimum; evaluate only the rest.
        lik = res.log_lik.copy()
        redo = ~ok if mc.proposal == "optimum" else np.ones(self.n, dtype=bool)
        if redo.any():
            sub = np.nonzero(redo)[0]
            _, lik_sub = self.matcher.likelihood(self.grids.subset(sub), self.poses[sub], r, cb, sb, off)
            lik[sub] = lik_sub
        self.log_weights += lik
        self.weight_sums += lik

    def _prediction(self) -> dict:
        """The odometry prediction the climb is pulled toward (`matcher.odom_prior_weight`).

        Each particle's pose at the last processed scan (its newest tree node)
        composed with the odometry since, and the motion model's std for that
        increment: the mean and spread of the samples the climb starts from.
        """
        if self.config.matcher.odom_prior_weight <= 0.0:
            return {}
        delta = relative(self._odom_processed, self._odom_last)
        pred = compose(self._node_pose[self.node_of], delta[None, :])
        return {"prediction": pred, "prediction_std": self.motion.noise_std(delta)}

    def _maybe_resample(self) -> np.ndarray | None:
        """Resample if N_eff is low; returns the drawn ancestor indices, or None."""
        w = normalize_log_weights(self.log_weights, self.weight_gain)
        self.last_neff = neff(w)
        if self.last_neff < self.config.filter.resample_threshold * self.n:
            idx = low_variance_resample(w, self.rng)
            self.poses = self.poses[idx]
            self.weight_sums = self.weight_sums[idx]
            self.node_of = self.node_of[idx]
            self.grids.resample(idx)
            self.log_weights = np.zeros(self.n)
            self.n_resamples += 1
            return idx
        return None

    def _integrate(self, r, cb, sb, drawn: np.ndarray | None) -> None:
        """Integrate the scan into every map.

        Right after resampling, copies of one ancestor have the same pose and the
        same map, so the scan is traced once per ancestor and the copies then share
        the result (same maps as tracing each copy, without the work or the tiles).
        """
        urange = self.config.matcher.max_urange_m
        if drawn is None:
            self.grids.integrate(self._laser_poses(self.poses), r, cb, sb, urange)
            return
        _, first, which = np.unique(drawn, return_index=True, return_inverse=True)
        self.grids.integrate(self._laser_poses(self.poses[first]), r, cb, sb, urange, first)
        self.grids.copy_maps(first[which.reshape(-1)])

    def _add_nodes(self, reading: int) -> None:
        need = self._n_nodes + self.n
        if need > self._node_parent.size:
            # Full: drop dead branches first; grow only if that left under half free,
            # so a compaction (linear in the nodes it keeps) is amortised over
            # at least cap / (2 n) processed scans.
            self.compact_tree()
            need = self._n_nodes + self.n
            if 2 * need > self._node_parent.size:
                self._grow_tree(max(2 * self._node_parent.size, 2 * need))
        sl = slice(self._n_nodes, need)
        self._node_parent[sl] = self.node_of
        self._node_pose[sl] = self.poses
        self._node_reading[sl] = reading
        self.node_of = np.arange(self._n_nodes, need, dtype=np.int64)
        self._n_nodes = need

    def _grow_tree(self, cap: int) -> None:
        """Move the node arrays into capacity `cap` (only the used part is copied, so
        the new tail stays untouched, not resident, until nodes fill it)."""
        used = self._n_nodes
        parent = np.empty(cap, dtype=np.int64)
        pose = np.empty((cap, 3))
        reading = np.empty(cap, dtype=np.int64)
        parent[:used] = self._node_parent[:used]
        pose[:used] = self._node_pose[:used]
        reading[:used] = self._node_reading[:used]
        self._node_parent, self._node_pose, self._node_reading = parent, pose, reading

    def compact_tree(self) -> int:
        """Drop the trajectory nodes that no particle descends from any more.

        GMapping frees a trajectory node once no particle references it; here the
        live nodes are found by walking from every particle's newest node to its
        parents, one generation per step for all particles at once, and stopping at
        the prefix already known to be shared by all; the live nodes are then moved
        to the front in their order, indices remapped. Every particle's trajectory
        (`trajectory_of`) is unchanged, and so is the filter (it never reads the tree).

        Returns:
            The number of nodes dropped.
        """
        n_nodes = self._n_nodes
        if n_nodes == 0:
            return 0
        parent = self._node_parent[:n_nodes]
        stable = self._tree_stable
        alive = np.zeros(n_nodes, dtype=bool)
        alive[:stable] = True
        # The first single node met while every lineage is still being followed is
        # the particles' most recent common ancestor: it and its ancestors stay
        # shared by all particles for good, so later walks can stop there.
        mrca = -1
        following_all = True
        frontier = np.unique(self.node_of)
        while True:
            if following_all and mrca < 0 and frontier.size == 1 and frontier[0] >= stable:
                mrca = int(frontier[0])
            live = frontier[frontier >= stable]  # also drops the roots' parent, -1
            if live.size < frontier.size:
                following_all = False
            if live.size == 0:
                break
            alive[live] = True
            frontier = np.unique(parent[live])
        keep = np.flatnonzero(alive)
        k = int(keep.size)
        dropped = n_nodes - k
        if mrca >= 0:
            # Kept nodes below the MRCA are exactly its ancestors (a descendant has a
            # larger index), so after the move [0, new index of MRCA] is the prefix.
            self._tree_stable = int(np.searchsorted(keep, mrca)) + 1
        self.n_tree_compactions += 1
        if dropped == 0:
            return 0
        new_index = np.full(n_nodes, -1, dtype=np.int64)
        new_index[keep] = np.arange(k, dtype=np.int64)
        kept_parent = parent[keep]
        self._node_parent[:k] = np.where(kept_parent >= 0, new_index[np.maximum(kept_parent, 0)], -1)
        self._node_pose[:k] = self._node_pose[keep]
        self._node_reading[:k] = self._node_reading[keep]
        self.node_of = np.where(self.node_of >= 0, new_index[np.maximum(self.node_of, 0)], -1)
        self._n_nodes = k
        return dropped

    # ---- checkpoints (`cslam.checkpoint`) ---------------------------------------------
    # Every attribute is either made again from (spec, config) by the constructor or
    # saved by `state`; a test holds `vars(filter)` to exactly these two lists, so a
    # new attribute cannot be left out of checkpoints unnoticed.
    REBUILT_FIELDS = ("spec", "config", "n", "motion", "matcher", "_laser_offset")
    _ARRAY_FIELDS = ("poses", "log_weights", "weight_sums", "node_of")
    _SCALAR_FIELDS = ("_n_nodes", "_tree_stable", "n_tree_compactions", "_lin", "_ang", "_last_update_t",
                      "n_readings", "n_processed", "n_resamples", "n_match_refused", "last_neff")
    STATE_FIELDS = (_ARRAY_FIELDS + _SCALAR_FIELDS
                    + ("rng", "grids", "recovery", "_node_parent", "_node_pose", "_node_reading", "_reading_t",
                       "_scan_odom", "_odom_last", "_raw_last", "_odom_processed"))

    def state(self) -> tuple[dict[str, np.ndarray], dict]:
        """Everything the filter has learnt, as arrays and JSON-able scalars.

        `Rbpf(spec, config)` followed by `load_state(*state())` continues exactly
        as this filter would (same poses, weights, maps and random draws).

        Returns:
            (arrays keyed by name, scalars including the generator's state).
        """
        arrays = {name: getattr(self, name).copy() for name in self._ARRAY_FIELDS}
        used = self._n_nodes
        arrays.update(node_parent=self._node_parent[:used].copy(), node_pose=self._node_pose[:used].copy(),
                      node_reading=self._node_reading[:used].copy(), reading_t=self._reading_t.array(),
                      scan_odom=self._scan_odom.array())
        for name in ("_odom_last", "_odom_processed"):
            if getattr(self, name) is not None:
                arrays[name.lstrip("_")] = getattr(self, name).copy()
        if self._raw_last is not None:
            arrays["raw_last_odom"] = self._raw_last[1].copy()
        arrays.update({f"grid.{k}": v for k, v in self.grids.state().items()})
        scalars = {name: getattr(self, name) for name in self._SCALAR_FIELDS}
        scalars = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in scalars.items()}
        scalars.update(
            tree_capacity=int(self._node_parent.size),
            raw_last_t=None if self._raw_last is None else float(self._raw_last[0]),
            rng=self.rng.bit_generator.state,
            recovery={"n_triggers": self.recovery.n_triggers, "n_recovered": self.recovery.n_recovered,
                      "n_improved": self.recovery.n_improved},
        )
        return arrays, scalars

    def load_state(self, arrays: dict[str, np.ndarray], scalars: dict) -> None:
        """Take the state `state()` returned (of a filter with this spec and config).

        Raises:
            ValueError: arrays that do not fit this filter (particle count, tiles) or
                a generator of another kind.
        """
        for name in self._ARRAY_FIELDS:
            a = np.asarray(arrays[name])
            if a.shape != getattr(self, name).shape:
                raise ValueError(f"filter state: {name} has shape {a.shape}, this filter {getattr(self, name).shape}")
            setattr(self, name, a.astype(getattr(self, name).dtype))
        if scalars["rng"].get("bit_generator") != type(self.rng.bit_generator).__name__:
            raise ValueError(f"filter state: generator {scalars['rng'].get('bit_generator')!r}, "
                             f"this filter {type(self.rng.bit_generator).__name__!r}")
        # The motion model holds this same generator object: set its state in place.
        self.rng.bit_generator.state = scalars["rng"]
        for name in self._SCALAR_FIELDS:
            setattr(self, name, type(getattr(self, name))(scalars[name]))
        cap = max(int(scalars["tree_capacity"]), self._n_nodes)
        self._node_parent = np.empty(cap, dtype=np.int64)
        self._node_pose = np.empty((cap, 3))
        self._node_reading = np.empty(cap, dtype=np.int64)
        self._node_parent[: self._n_nodes] = arrays["node_parent"]
        self._node_pose[: self._n_nodes] = arrays["node_pose"]
        self._node_reading[: self._n_nodes] = arrays["node_reading"]
        self._reading_t = RowBuffer()
        for t in np.asarray(arrays["reading_t"], dtype=np.float64):
            self._reading_t.append(t)
        self._scan_odom = RowBuffer(3)
        for row in np.asarray(arrays["scan_odom"], dtype=np.float64):
            self._scan_odom.append(row)
        self._odom_last = np.asarray(arrays["odom_last"], dtype=np.float64).copy() if "odom_last" in arrays else None
        self._odom_processed = (np.asarray(arrays["odom_processed"], dtype=np.float64).copy()
                                if "odom_processed" in arrays else None)
        self._raw_last = (None if scalars["raw_last_t"] is None
                          else (float(scalars["raw_last_t"]), np.asarray(arrays["raw_last_odom"], dtype=np.float64).copy()))
        for k, v in scalars["recovery"].items():
            setattr(self.recovery, k, int(v))
        self.grids.load_state({k[len("grid."):]: v for k, v in arrays.items() if k.startswith("grid.")})

    # ---- results ------------------------------------------------------------------
    @property
    def best_particle(self) -> int:
        """Index of the particle with the largest accumulated log-likelihood."""
        return int(np.argmax(self.weight_sums))

    def weights(self) -> np.ndarray:
        """Normalised (smoothed) weights of the particles."""
        return normalize_log_weights(self.log_weights, self.weight_gain)

    @property
    def weight_gain(self) -> float:
        """GMapping's smoothing gain 1 / (ogain * N), N capped at `filter.gain_particle_cap`."""
        cap = self.config.filter.gain_particle_cap
        n = min(self.n, cap) if cap > 0 else self.n
        return 1.0 / (self.config.matcher.ogain * n)

    def pose(self) -> np.ndarray:
        """Current pose of the best particle (3,)."""
        return self.poses[self.best_particle].copy()

    @property
    def uncertainty(self) -> np.ndarray:
        """Weighted covariance (3, 3) of the particle poses (yaw relative to the best)."""
        w = self.weights()
        d = self.poses - self.pose()[None, :]
        d[:, 2] = wrap(d[:, 2])
        mean = w @ d
        dc = d - mean
        return (dc * w[:, None]).T @ dc

    def best_map(self) -> OccupancyMap:
        """Map of the best particle."""
        return self.grids.to_map(self.best_particle)

    def trajectory_of(self, particle: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(reading indices, times, poses (K, 3)) of one particle's processed scans, oldest first."""
        chain = []
        node = int(self.node_of[particle])
        while node >= 0:
            chain.append(node)
            node = int(self._node_parent[node])
        chain = np.array(chain[::-1], dtype=np.int64)
        if chain.size == 0:
            return np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 3))
        readings = self._node_reading[chain]
        t = self._reading_t.array()[readings]
        return readings, t, self._node_pose[chain].copy()

    def best_trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """(t (K,), poses (K, 3)) of the best particle at its processed scans."""
        _, t, poses = self.trajectory_of(self.best_particle)
        return t, poses

    def _tree_bytes(self) -> int:
        """Bytes allocated for the trajectory tree's node arrays (capacity, not only live nodes)."""
        return int(self._node_parent.nbytes + self._node_pose.nbytes + self._node_reading.nbytes)

    def memory_bytes(self) -> int:
        """Bytes held by maps (tiles in use, tables) and the trajectory tree."""
        return self.grids.memory_bytes() + self._tree_bytes()

    def memory_parts(self) -> dict[str, int]:
        """What the filter holds, part by part (to tell a leak from legitimate growth).

        Returns:
            Counts and bytes: `tiles_in_use` / `pool_tiles` (copy-on-write tiles
            referenced / allocated in the pool) and their bytes, `map_tables_bytes`,
            `tree_nodes` / `tree_capacity_nodes` and `tree_bytes` (allocated),
            `per_reading_bytes` (the time and odometry kept for every reading,
            allocated), `readings`, `processed`.
        """
        g = self.grids
        # a tile is its count channels plus its occupancy bit words (`grid.cell_bits`)
        tile_b = int(g.pool[0].nbytes + g.bits[0].nbytes)
        cap = int(self._node_parent.size)
        per_reading = self._reading_t.nbytes + self._scan_odom.nbytes
        in_use = int(g.unique_tiles())
        return {
            "tiles_in_use": in_use,
            "pool_tiles": int(g.pool.shape[0]),
            "tiles_in_use_bytes": in_use * tile_b,
            "pool_bytes": int(g.pool.nbytes + g.bits.nbytes),
            "map_tables_bytes": int(g.tables.nbytes),
            "tree_nodes": int(self._n_nodes),
            "tree_capacity_nodes": cap,
            "tree_bytes": self._tree_bytes(),
            "per_reading_bytes": int(per_reading),
            "readings": int(self.n_readings),
            "processed": int(self.n_processed),
        }
