"""Parameters of the RBPF, one dataclass per concern, loadable from YAML.

Names follow GMapping's (the ROS `slam_gmapping` parameter names are given in
the field comments) so a GMapping configuration translates one to one.

Two profiles ship:
- `sick`: GMapping's defaults for SICK-type lasers in CARMEN logs (30 particles,
  linearUpdate 1.0, angularUpdate 0.5), one configuration for every such log,
  plus the recovery search (`cslam.recovery`, not in GMapping), and without
  the free-cell test GMapping's code means (`matcher.free_cell_test` false; the
  C++ code as written tests a far-away cell, so it runs without it too): its
  whole-cell step back makes the score depend on how the walls lie on the grid;
  without it aces (20 seeds) goes from 0.059 to 0.054 m and fr079 (10 seeds)
  from 0.054 to 0.049 m (BENCHMARKS.md).
- `turtlebot3`: the TurtleBot3 gmapping configuration (100 particles, 0.05 m,
  maxUrange 3.0, linearUpdate 1.0, angularUpdate 0.2, minimumScore 50), plus
  the odometry prior in the climb (`matcher.odom_prior_weight` 4, not in
  GMapping): with 3 m of usable range a corridor leaves the match flat along
  its axis and GMapping's climb drifts there (EXPERIMENTS.md, loop closure).
  It keeps the free-cell test: without it the simulated `loop` fails (ATE
  0.049 -> 0.248 m; EXPERIMENTS.md, "The free-cell test and the heading").

Both cap the particle count in GMapping's weight gain 1 / (ogain * N) at 30
(`filter.gain_particle_cap`, not in GMapping): from 30 particles up the weights
are tempered as GMapping's default filter tempers them, so a 300- or
600-particle filter keeps resampling.

YAML layout (every section and key optional; unknown keys are refused)::

    profile: sick          # base profile the rest overrides
    grid: {resolution_m: 0.05}
    motion: {srr: 0.1, srt: 0.2, str: 0.1, stt: 0.2}
    matcher: {sigma: 0.05, max_urange_m: 30.0}
    filter: {particles: 30, resample_threshold: 0.5}
    recovery: {min_fraction: 0.6}   # wide search on poorly matched scans; 0 disables
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import yaml

from cslam.errors import InputError


@dataclass(frozen=True)
class GridConfig:
    """Occupancy grid.

    Attributes:
        resolution_m: cell size (`delta`).
        initial_size_m: side of the square the grid starts with, centred on the start.
        occ_thresh: hits/visits above which a cell is occupied (`occ_thresh`, 0.25).
        log_odds_occ: log-odds given to occupied cells on export (> logit(0.65)).
        log_odds_free: log-odds given to free cells on export (< logit(0.196)).
        tile_cells: side of a copy-on-write tile in cells (a power of two).
    """

    resolution_m: float = 0.05
    initial_size_m: float = 20.0
    occ_thresh: float = 0.25
    log_odds_occ: float = 2.0
    log_odds_free: float = -2.0
    tile_cells: int = 32

    def validate(self) -> None:
        _positive("grid.resolution_m", self.resolution_m)
        _positive("grid.initial_size_m", self.initial_size_m)
        _in_range("grid.occ_thresh", self.occ_thresh, 0.0, 1.0)
        if not self.log_odds_occ > 0.62:  # logit(0.65): map_server must read it as occupied
            raise InputError(f"grid.log_odds_occ: must be > 0.62 (logit 0.65), got {self.log_odds_occ}")
        if not self.log_odds_free < -1.41:  # logit(0.196)
            raise InputError(f"grid.log_odds_free: must be < -1.41 (logit 0.196), got {self.log_odds_free}")
        if self.tile_cells not in (8, 16, 32, 64, 128):
            raise InputError(f"grid.tile_cells: must be one of 8, 16, 32, 64, 128, got {self.tile_cells}")


@dataclass(frozen=True)
class MotionConfig:
    """GMapping's odometry noise (std per unit of motion).

    Attributes:
        srr: translation error from translation (`srr`).
        srt: rotation error from translation, rad/m (`srt`).
        str: translation error from rotation, m/rad (`str`).
        stt: rotation error from rotation (`stt`).
    """

    srr: float = 0.1
    srt: float = 0.2
    str: float = 0.1
    stt: float = 0.2

    def validate(self) -> None:
        for f in fields(self):
            _non_negative(f"motion.{f.name}", getattr(self, f.name))


@dataclass(frozen=True)
class MatcherConfig:
    """Scan matcher and observation likelihood.

    Attributes:
        sigma: std of the end-point distance in the score (`sigma`, m).
        lsigma: std of the end-point distance in the likelihood (`lsigma`, m).
        ogain: weight smoothing, gain = 1 / (ogain * particles) (`ogain`).
        kernel_size: half size of the search window for the nearest hit (`kernelSize`).
        free_cell_test: the test GMapping's code means: a window cell counts only if
            the cell one free step (sqrt 2 cells) back along the beam does not block
            it (off in the `sick` profile, on in `turtlebot3`; see the matcher's
            module docstring). The C++ code as written tests a far-away cell, so in
            effect it runs without the test (EXPERIMENTS.md).
        lstep: first linear step of the hill climber (`lstep`, m).
        astep: first angular step (`astep`, rad).
        iterations: step halvings (`iterations`).
        min_score: below this score the match is refused and odometry kept (`minimumScore`).
        lskip: use every (lskip + 1)-th beam (`lskip`).
        climb_lskip: during hill climbing use only every (climb_lskip + 1)-th beam;
            the optimum's score and likelihood are then taken over the full scan
            (every (lskip + 1)-th beam). 0: climb on the same beams (GMapping).
        climb_full_levels: with climb_lskip > 0, how many of the last (smallest)
            step sizes are climbed on the full scan (0 to iterations + 1; 0: only
            the optimum is scored on the full scan).
        max_urange_m: usable range: longer returns only clear cells up to it (`maxUrange`).
        null_likelihood: per-beam log-likelihood when no hit is near (GMapping's -0.5).
        proposal: "optimum" (the pose the matcher found, as the C++ GMapping does) or
            "gaussian" (sample from the Gaussian fitted to the likelihood around it).
        odom_prior_weight: weight of the odometry prediction in the climb's objective
            (score - weight / 2 * Mahalanobis^2 under the motion model's noise, made
            robust beyond `odom_prior_kernel_std`); 0 (GMapping) climbs on the scan
            alone. Not in GMapping: like Cartographer's scan matcher's translation /
            rotation delta costs, it keeps directions the scan leaves unconstrained
            (a corridor's axis) on the odometry.
        odom_prior_kernel_std: scale k (in std) of the prior's Cauchy kernel: about
            quadratic within k std, nearly flat far beyond, so a faulty odometry
            step (wheel slip) does not pull the climb off the scan.
        odom_prior_min_std_m, odom_prior_min_std_rad: floors of the prediction's std
            (the motion model gives 0 when the robot stands still).
    """

    sigma: float = 0.05
    lsigma: float = 0.075
    ogain: float = 3.0
    kernel_size: int = 1
    free_cell_test: bool = True
    lstep: float = 0.05
    astep: float = 0.05
    iterations: int = 5
    min_score: float = 0.0
    lskip: int = 0
    climb_lskip: int = 0
    climb_full_levels: int = 0
    max_urange_m: float = 80.0
    null_likelihood: float = -0.5
    proposal: str = "optimum"
    odom_prior_weight: float = 0.0
    odom_prior_kernel_std: float = 3.0
    odom_prior_min_std_m: float = 0.01
    odom_prior_min_std_rad: float = 0.01

    def validate(self) -> None:
        for name in ("sigma", "lsigma", "ogain", "lstep", "astep", "max_urange_m"):
            _positive(f"matcher.{name}", getattr(self, name))
        _int_range("matcher.kernel_size", self.kernel_size, 0, 5)
        _int_range("matcher.iterations", self.iterations, 1, 20)
        _int_range("matcher.lskip", self.lskip, 0, 100)
        _int_range("matcher.climb_lskip", self.climb_lskip, 0, 100)
        _int_range("matcher.climb_full_levels", self.climb_full_levels, 0, self.iterations + 1)
        _non_negative("matcher.min_score", self.min_score)
        _non_negative("matcher.odom_prior_weight", self.odom_prior_weight)
        _positive("matcher.odom_prior_kernel_std", self.odom_prior_kernel_std)
        _positive("matcher.odom_prior_min_std_m", self.odom_prior_min_std_m)
        _positive("matcher.odom_prior_min_std_rad", self.odom_prior_min_std_rad)
        if self.proposal not in ("optimum", "gaussian"):
            raise InputError(f"matcher.proposal: must be 'optimum' or 'gaussian', got {self.proposal!r}")


@dataclass(frozen=True)
class FilterConfig:
    """Particle filter.

    Attributes:
        particles: number of particles (`particles`).
        resample_threshold: resample when N_eff < threshold * particles (`resampleThreshold`).
        linear_update: process a scan after this much travel, m (`linearUpdate`).
        angular_update: ... or this much rotation, rad (`angularUpdate`).
        temporal_update: ... or this much time, s; negative disables (`temporalUpdate`).
        laser_lag_s: how long before its timestamp a scan was taken (a SICK on a
            serial line is stamped after the transfer); the odometry pose used for
            a scan is interpolated at t - laser_lag_s between the reading before
            and this one. 0: the odometry given with the reading is used as is.
        gain_particle_cap: the particle count in GMapping's weight gain
            1 / (ogain * N) stops growing here (0: no cap, GMapping). The gain
            tempers the likelihood for beams that are not independent; tied to N,
            it flattens the weights of a large filter until N_eff never falls and
            nothing is resampled (loop world, 600 particles: 0 resamplings in 268
            scans; EXPERIMENTS.md).
    """

    particles: int = 30
    resample_threshold: float = 0.5
    linear_update: float = 1.0
    angular_update: float = 0.5
    temporal_update: float = -1.0
    laser_lag_s: float = 0.0
    gain_particle_cap: int = 0

    def validate(self) -> None:
        _non_negative("filter.laser_lag_s", self.laser_lag_s)
        _int_range("filter.gain_particle_cap", self.gain_particle_cap, 0, 100_000)
        _int_range("filter.particles", self.particles, 1, 100_000)
        _in_range("filter.resample_threshold", self.resample_threshold, 0.0, 1.0)
        _non_negative("filter.linear_update", self.linear_update)
        _non_negative("filter.angular_update", self.angular_update)


def _grid_poses(yaw_window: float, yaw_step: float, xy_window: float, xy_step: float) -> int:
    """Poses of a candidate box (`cslam.recovery`): yaws x positions, floor(window / step) each side."""
    return (2 * int(yaw_window / yaw_step) + 1) * (2 * int(xy_window / xy_step) + 1) ** 2


@dataclass(frozen=True)
class RecoveryConfig:
    """Recovery search for scans the hill climber could not match (not in GMapping).

    When the lead particle's climb ends with a poor match (the lead: the particle
    with the largest weight once the scan's likelihood is added, i.e. the one
    resampling keeps; score per usable beam below `min_fraction`: the filter has
    lost track, e.g. in a fast turn the odometry's yaw is off by more than the
    climb's reach), every particle scores a grid of candidate poses around its
    motion-model pose with the matcher's own score (yaw within +/- yaw_window_rad,
    x and y within +/- xy_window_m), climbs from the `starts` best; the search is
    taken if the best score, or the lead's, per usable beam rose by at least
    `min_gain`, and then each particle keeps the better of its two results.
    Scans whose lead match clears the threshold are processed exactly as without it.

    Attributes:
        min_fraction: trigger level of score / usable beams (each beam scores at
            most 1); 0 disables the search.
        yaw_window_rad: half width of the yaw window, rad.
        yaw_step_rad: yaw spacing of the candidates, rad.
        xy_window_m: half width of the x and y window, m.
        xy_step_m: x and y spacing of the candidates, m.
        slide_window_m: half width in x and y of a second candidate grid, for a
            filter that has slid along a corridor (its yaw is right, its position
            a metre or two off when it comes back to mapped ground); 0: none.
        slide_yaw_window_rad: half width of that grid's yaw window, rad.
        slide_step_m: x and y spacing of that grid, m (its yaw spacing is
            `yaw_step_rad`).
        starts: number of best candidates the climber starts from.
        min_gain: least gain of the best score (or of the lead's) per usable beam
            for the search to be taken (a small gain is another local optimum of an
            ambiguous scan, not a recovery).
    """

    min_fraction: float = 0.0
    yaw_window_rad: float = 0.436
    yaw_step_rad: float = 0.0175
    xy_window_m: float = 0.2
    xy_step_m: float = 0.1
    slide_window_m: float = 0.0
    slide_yaw_window_rad: float = 0.05
    slide_step_m: float = 0.2
    starts: int = 3
    min_gain: float = 0.1

    def validate(self) -> None:
        _in_range("recovery.min_fraction", self.min_fraction, 0.0, 1.0)
        _in_range("recovery.yaw_window_rad", self.yaw_window_rad, 0.0, 3.1416)
        _positive("recovery.yaw_step_rad", self.yaw_step_rad)
        _in_range("recovery.xy_window_m", self.xy_window_m, 0.0, 2.0)
        _positive("recovery.xy_step_m", self.xy_step_m)
        _in_range("recovery.slide_window_m", self.slide_window_m, 0.0, 5.0)
        _in_range("recovery.slide_yaw_window_rad", self.slide_yaw_window_rad, 0.0, 3.1416)
        _positive("recovery.slide_step_m", self.slide_step_m)
        _int_range("recovery.starts", self.starts, 1, 50)
        _in_range("recovery.min_gain", self.min_gain, 0.0, 1.0)
        n = _grid_poses(self.yaw_window_rad, self.yaw_step_rad, self.xy_window_m, self.xy_step_m)
        if self.slide_window_m > 0:
            n += _grid_poses(self.slide_yaw_window_rad, self.yaw_step_rad, self.slide_window_m, self.slide_step_m)
        if n > 200_000:
            raise InputError(f"recovery: {n} candidate poses per particle; widen the steps or narrow the windows")


@dataclass(frozen=True)
class SlamConfig:
    """Everything the RBPF needs, one section per concern."""

    grid: GridConfig = field(default_factory=GridConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)
    matcher: MatcherConfig = field(default_factory=MatcherConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)

    def validate(self) -> "SlamConfig":
        """Check every section; returns self. Raises InputError naming the field."""
        self.grid.validate()
        self.motion.validate()
        self.matcher.validate()
        self.filter.validate()
        self.recovery.validate()
        return self

    def with_particles(self, n: int) -> "SlamConfig":
        return replace(self, filter=replace(self.filter, particles=int(n))).validate()

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


_SECTIONS = {"grid": GridConfig, "motion": MotionConfig, "matcher": MatcherConfig, "filter": FilterConfig,
             "recovery": RecoveryConfig}

PROFILES: dict[str, SlamConfig] = {
    "sick": SlamConfig(
        grid=GridConfig(initial_size_m=40.0),
        motion=MotionConfig(),
        # No free-cell test: measured on aces and fr079 (seeds, and aces at turned start
        # headings) in BENCHMARKS.md; the test GMapping's code means is
        # `free_cell_test: true` (the C++ code as written does not apply it).
        matcher=MatcherConfig(max_urange_m=80.0, free_cell_test=False),
        filter=FilterConfig(particles=30, linear_update=1.0, angular_update=0.5, gain_particle_cap=30),
        # Not in GMapping: a wide search when the best match is poor (fr079's fast
        # turns); aces' scans all clear 0.55, and a search is taken only on a clear gain.
        # The slide grid, tried when that search gains nothing, takes back a filter
        # that slid along a corridor (aces' first loop at seeds 2 and 4; BENCHMARKS.md).
        recovery=RecoveryConfig(min_fraction=0.6, slide_window_m=2.0),
    ),
    "turtlebot3": SlamConfig(
        grid=GridConfig(initial_size_m=20.0),
        motion=MotionConfig(),
        # Weight 4 and the default 3-std kernel, chosen from weights {1, 2, 4, 8, 16} x
        # kernels {2, 3, 4} on tuning runs (loop seeds 0-4, the wheel-slip and
        # synthetic-room cases), checked on loop seeds 5-9 and the other worlds
        # (EXPERIMENTS.md); the sick profile keeps 0: on aces it helped no seed
        # overall (BENCHMARKS.md).
        matcher=MatcherConfig(max_urange_m=3.0, min_score=50.0, odom_prior_weight=4.0),
        # gain_particle_cap 30: the weight tempering GMapping was tuned with (its 30
        # particles); uncapped, 300 and 600 particles stop resampling (EXPERIMENTS.md).
        filter=FilterConfig(particles=100, linear_update=1.0, angular_update=0.2, temporal_update=0.5,
                            gain_particle_cap=30),
    ),
}


def get_profile(name: str) -> SlamConfig:
    """A shipped profile by name. Raises InputError for an unknown name."""
    if name not in PROFILES:
        raise InputError(f"profile: unknown {name!r}; known: {', '.join(sorted(PROFILES))}")
    return PROFILES[name]


def profile_or_file(name_or_path: str) -> SlamConfig:
    """A shipped profile by name, or a config YAML (a name ending in .yaml / .yml).

    Raises:
        InputError: an unknown profile, or a bad config file.
    """
    if name_or_path.endswith((".yaml", ".yml")):
        return load_config(name_or_path)
    return get_profile(name_or_path)


def config_from_dict(data: dict[str, Any], *, base: SlamConfig | None = None, source: str = "config") -> SlamConfig:
    """Build a SlamConfig from nested dicts (as YAML gives them).

    Args:
        data: {"profile": name?, "grid": {...}, "motion": {...}, ...}.
        base: profile the values override (default: `data["profile"]` or `sick`).
        source: file name used in error messages.
    Raises:
        InputError: unknown section or key, wrong type, out-of-range value.
    """
    if not isinstance(data, dict):
        raise InputError(f"{source}: expected a mapping at the top level")
    data = dict(data)
    profile = data.pop("profile", None)
    if base is None:
        base = get_profile(profile) if profile is not None else PROFILES["sick"]
    elif profile is not None:
        base = get_profile(profile)
    sections = {}
    for name, value in data.items():
        if name not in _SECTIONS:
            raise InputError(f"{source}: unknown section {name!r}; known: {', '.join(_SECTIONS)}")
        if not isinstance(value, dict):
            raise InputError(f"{source}: section {name!r} must be a mapping")
        current = getattr(base, name)
        known = {f.name: f for f in fields(current)}
        updates = {}
        for key, v in value.items():
            if key not in known:
                raise InputError(f"{source}: {name}.{key}: unknown key; known: {', '.join(known)}")
            default = getattr(current, key)
            updates[key] = _coerce(f"{source}: {name}.{key}", v, default)
        sections[name] = replace(current, **updates)
    cfg = replace(base, **sections)
    try:
        return cfg.validate()
    except InputError as exc:
        raise InputError(f"{source}: {exc}") from None


def load_config(path: str | Path, *, base: SlamConfig | None = None) -> SlamConfig:
    """Load a SlamConfig from a YAML file (yaml.safe_load). Raises InputError."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise InputError(f"{path}: cannot read config: {exc.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise InputError(f"{path}: not valid YAML: {exc}".splitlines()[0]) from None
    return config_from_dict(data or {}, base=base, source=str(path))


def _coerce(where: str, value: Any, default: Any) -> Any:
    if value is None:
        raise InputError(f"{where}: unsupported value {value!r}")
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise InputError(f"{where}: expected true or false, got {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(f"{where}: expected an integer, got {value!r}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise InputError(f"{where}: expected a string, got {value!r}")
        return value
    raise InputError(f"{where}: unsupported value {value!r}")


def _positive(name: str, v: float) -> None:
    if not (v == v and v > 0 and v != float("inf")):
        raise InputError(f"{name}: must be > 0, got {v}")


def _non_negative(name: str, v: float) -> None:
    if not (v == v and v >= 0 and v != float("inf")):
        raise InputError(f"{name}: must be >= 0, got {v}")


def _in_range(name: str, v: float, lo: float, hi: float) -> None:
    if not (lo <= v <= hi):
        raise InputError(f"{name}: must be in [{lo}, {hi}], got {v}")


def _int_range(name: str, v: int, lo: int, hi: int) -> None:
    if not (lo <= v <= hi):
        raise InputError(f"{name}: must be in [{lo}, {hi}], got {v}")


# Factories in the kiss-icp style: one place that turns a config into a component.
def get_motion_model(config: SlamConfig, rng):
    from cslam.motion import OdometryMotionModel

    return OdometryMotionModel(config.motion, rng)


def get_grid(config: SlamConfig, n_particles: int | None = None, centre_xy=(0.0, 0.0)):
    from cslam.grid import TiledGrids

    return TiledGrids(config.grid, n_particles or config.filter.particles, centre_xy=centre_xy)


def get_matcher(config: SlamConfig):
    from cslam.matcher import ScanMatcher

    return ScanMatcher(config.matcher, config.grid)
