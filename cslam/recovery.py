"""Recovery search for scans the GMapping hill climber could not match.

GMapping's climber starts at the motion-model pose and takes steps of a few
centimetres and degrees, so when the odometry's yaw is off by more than its
reach (fr079's fast turns: 10-24 degrees over one second) it follows the
odometry into a wrong local optimum and the particle's map is built rotated.
Field practice (the correlative matcher of Olson 2009, Cartographer's real-time
correlative matcher, the recovery modes of GMapping forks) is a wider,
exhaustive search when the local one fails. Here:

1. trigger: the match of the particle that carries the filter is poor, i.e.
   its score per usable beam (each beam scores at most 1, `match_fraction`) is
   below `min_fraction`. That particle is the lead: the one with the largest
   weight once this scan's likelihood is added (what resampling keeps), which is
   the best-scoring particle on most scans. A poor match of some other particle
   does not trigger: the lead is a good hypothesis and resampling removes the
   bad one. The converse does: a single lucky particle matching well while the
   lead does not (fr079 seed 3, reading 4655: the lead 0.36, one low-weight
   particle 0.86) is not a recovered filter, since the lucky particle's weight
   from the scans before is too small for resampling to keep it;
2. every particle scores a grid of candidate poses around its motion-model pose
   (yaw +/- yaw_window, x and y +/- xy_window) with the matcher's own score,
   in its own map;
3. the climber runs from the `starts` best candidates of each particle;
4. the search is taken only if the best score found, or the lead's own score,
   per usable beam rose by at least `min_gain` over the first climb's (a
   smaller gain is another local optimum of an ambiguous scan, as on aces' few
   poorly matched scans, not a recovery); then
   each particle whose searched pose scores higher than its first climb takes
   it. A search never makes a match worse.

A second grid (`slide_window_m` > 0; on in the sick profile) is tried only
when the first is not taken: positions up to a couple of metres off at about
the same yaw (+/- 2 m in 0.2 m steps, +/- 2 deg in 1 deg steps), with the
same climb and gain test. It is for a filter that slid along a corridor (the
axis a corridor's scans leave unconstrained): when it comes back to mapped
ground its yaw is right and its position out of the first grid's reach, and
it would build a second copy of the corridor (aces' first loop at seeds 2
and 4, 1.1-1.8 m; BENCHMARKS.md has the twenty seeds, one made worse).
A scan whose first search is taken is processed as without the slide grid.

Scans that do not trigger are untouched (the filter's path is bit-identical to
running without recovery), and the search draws no random numbers. On a given
scan the lead rule triggers whenever the best-scorer rule did (the lead scores
at most the best) and takes whenever it did (its gain test adds the lead's
gain to the old one).

Cost (measured on aces/fr079, 30 particles, 1225 candidates per particle): 0.5-0.8 s
CPU per searched scan; aces searches 3-8 of its 440 processed scans, fr079 2-3 of 582.
The slide grid adds 2,160 candidates per particle to a search it runs in
(whole aces log at 30 particles: 14-19 s CPU over ten seeds, about as before).
"""

from __future__ import annotations

import numpy as np

from cslam.config import MatcherConfig, RecoveryConfig

# Per-particle arrays of a MatchResult that a recovered match replaces.
_RESULT_FIELDS = ("poses", "score", "log_lik", "mean", "cov", "n_evals", "n_scored")
_CHUNK = 512  # candidate poses scored per matcher call


def _box(yaw_window: float, yaw_step: float, xy_window: float, xy_step: float) -> np.ndarray:
    n_yaw = int(yaw_window / yaw_step)
    n_xy = int(xy_window / xy_step)
    yaw = np.arange(-n_yaw, n_yaw + 1) * yaw_step
    xy = np.arange(-n_xy, n_xy + 1) * xy_step
    gx, gy, gth = np.meshgrid(xy, xy, yaw, indexing="ij")
    return np.column_stack([gx.ravel(), gy.ravel(), gth.ravel()])


def candidate_offsets(config: RecoveryConfig) -> np.ndarray:
    """Offsets (K, 3) (dx, dy in the map frame, dyaw) of the candidate grid, (0, 0, 0) included.

    Args:
        config: windows and steps.
    Returns:
        float64 (K, 3), K = (2 * n_yaw + 1) * (2 * n_xy + 1) ** 2 with
        n_yaw = floor(window / step) per axis.
    """
    return _box(config.yaw_window_rad, config.yaw_step_rad, config.xy_window_m, config.xy_step_m)


def slide_offsets(config: RecoveryConfig) -> np.ndarray:
    """Offsets (K, 3) of the slide grid (`slide_window_m`) not already in `candidate_offsets`.

    Returns:
        float64 (K, 3); K = 0 when `slide_window_m` is 0.
    """
    if config.slide_window_m <= 0:
        return np.zeros((0, 3))
    slide = _box(config.slide_yaw_window_rad, config.yaw_step_rad, config.slide_window_m, config.slide_step_m)
    # both grids are multiples of their steps: rounding only guards the comparison
    seen = {tuple(np.round(o, 9)) for o in candidate_offsets(config)}
    return np.array([o for o in slide if tuple(np.round(o, 9)) not in seen]).reshape(-1, 3)


def usable_beams(ranges_m: np.ndarray, matcher: MatcherConfig) -> int:
    """How many beams the matcher scores: returns within the usable range, every (lskip + 1)-th."""
    n = int(np.count_nonzero(np.asarray(ranges_m) < matcher.max_urange_m))
    return -(-n // (matcher.lskip + 1))


def lead_particle(log_weights: np.ndarray, scan_log_lik: np.ndarray) -> int:
    """The particle that will carry the most weight once this scan is weighed.

    Args:
        log_weights: (N,) log weights accumulated since the last resampling.
        scan_log_lik: (N,) this scan's log-likelihoods (the first climb's).
    Returns:
        Its index (the smoothing gain is monotone, so it does not change the pick).
    """
    return int(np.argmax(np.asarray(log_weights, dtype=np.float64) + np.asarray(scan_log_lik, dtype=np.float64)))


def match_fraction(score: np.ndarray, n_beams: int) -> np.ndarray:
    """Score per usable beam, in [0, 1]; 0 for a scan with no usable beam."""
    return np.asarray(score, dtype=np.float64) / n_beams if n_beams > 0 else np.zeros(np.shape(score))


class RecoverySearch:
    """The wide search, run on the matcher's results of one scan.

    Args:
        config: trigger level and candidate grid.
        matcher: the filter's ScanMatcher (its `likelihood` scores candidates,
            its `match` climbs from them).
    """

    def __init__(self, config: RecoveryConfig, matcher) -> None:
        self.config = config
        self.matcher = matcher
        self.offsets = candidate_offsets(config)
        self.slide = slide_offsets(config)
        self.n_triggers = 0  # scans searched
        self.n_recovered = 0  # scans where the search was taken
        self.n_improved = 0  # particle results replaced

    @property
    def enabled(self) -> bool:
        return self.config.min_fraction > 0.0

    def triggered(self, score: np.ndarray, n_beams: int, lead: int | None = None) -> bool:
        """True when the lead particle's score per usable beam is below the trigger level.

        Args:
            score: (N,) first-climb scores.
            n_beams: usable beams of the scan.
            lead: index of the particle with the largest weight after this scan
                (`lead_particle`); None: the best-scoring particle.
        """
        if not self.enabled or n_beams == 0:
            return False
        ref = float(np.max(score)) if lead is None else float(score[lead])
        return float(match_fraction(np.array([ref]), n_beams)[0]) < self.config.min_fraction

    def search(self, grids, start_poses: np.ndarray, res, ranges, cosb, sinb, laser_offset,
               n_beams: int, lead: int | None = None) -> np.ndarray:
        """Search every particle; update `res` in place where the search finds a better match.

        Args:
            grids: the TiledGrids of all particles.
            start_poses: (N, 3) motion-model poses the first climb started from.
            res: that climb's MatchResult (poses, score, log_lik, mean, cov, n_evals).
            ranges, cosb, sinb: the scan's returns, as given to the matcher.
            laser_offset: laser pose in the robot frame.
            n_beams: usable beams of the scan (`usable_beams`), for the gain test.
            lead: the lead particle (`lead_particle`): its own gain counts besides
                the best score found against the best before; None: only the latter.
        Returns:
            (N,) bool, True where the particle's result was replaced.
        """
        self.n_triggers += 1
        improved = self._search(self.offsets, grids, start_poses, res, ranges, cosb, sinb, laser_offset, n_beams, lead)
        if not improved.any() and len(self.slide):
            # The yaw and the nearby positions did not explain the scan: try the
            # positions a corridor slide leaves out of reach, at about the same yaw.
            improved = self._search(self.slide, grids, start_poses, res, ranges, cosb, sinb, laser_offset, n_beams,
                                    lead)
        return improved

    def _search(self, offsets, grids, start_poses, res, ranges, cosb, sinb, laser_offset, n_beams, lead):
        """One candidate grid: score, climb from the best, take on a clear gain (see `search`)."""
        n = start_poses.shape[0]
        k = offsets.shape[0]
        n_starts = min(self.config.starts, k)
        found = []
        found_score = np.empty(n)
        for p in range(n):
            cand = start_poses[p][None, :] + offsets
            score = np.empty(k)
            # In chunks: the matcher's view copies one map table per candidate.
            for a in range(0, k, _CHUNK):
                b = min(a + _CHUNK, k)
                score[a:b], _ = self.matcher.likelihood(grids.subset(np.full(b - a, p)), cand[a:b], ranges, cosb,
                                                        sinb, laser_offset)
            # Stable sort so ties resolve by candidate order: deterministic across runs.
            best = np.argsort(-score, kind="stable")[:n_starts]
            climbed = self.matcher.match(grids.subset(np.full(n_starts, p)), cand[best], ranges, cosb, sinb,
                                         laser_offset)
            j = int(np.argmax(climbed.score))
            found.append((climbed, j))
            found_score[p] = climbed.score[j]
        improved = np.zeros(n, dtype=bool)
        # The filter has recovered only if the hypothesis it carries got clearly better;
        # a small gain is another local optimum of an ambiguous scan (aces' corridors).
        # Either measure counts: the best score found against the best before (all
        # particles matched poorly), or the lead's own gain (the lead matched poorly
        # while a low-weight particle did not).
        gain = found_score.max() - res.score.max()
        if lead is not None:
            gain = max(gain, found_score[lead] - res.score[lead])
        if gain < self.config.min_gain * n_beams:
            return improved
        self.n_recovered += 1
        for p in np.nonzero(found_score > res.score)[0]:
            climbed, j = found[p]
            for name in _RESULT_FIELDS:
                if hasattr(res, name):
                    getattr(res, name)[p] = getattr(climbed, name)[j]
            improved[p] = True
        self.n_improved += int(improved.sum())
        return improved
