"""The merging API: `merge_pair` for two maps, `merge_maps` for N.

Method "ours": hypotheses from the rotation-spectrum + correlation search and
from ORB features + our RANSAC, all verified on the grids, the best few
refined by ICP (hypotheses that only touch A's walls from behind, contacts,
are dropped; when all of the search's are, a wide search keeps up to 25 peaks
per rotation, and its winner needs acceptance index 0.99), then accepted only if
the winner passes the acceptance
thresholds and no clearly different alignment does nearly as well: neither a
runner-up of the search nor an explicit rival (the winner slid along the wall
axes or turned by 90/180/270 deg, refined), which repetitive structure makes.
A contender that disagrees with A at a clearly higher rate than the winner
(`verify.clearly_more_disagreement`), or that the look-alike check below
refuses on far stronger evidence than the winner's (`_look_alike`), is told
apart by the maps and does not count; one against which the winner disagrees
clearly more is promoted to winner and judged in turn (once). Last, an
alignment under which an obstacle of
one map stands in the other's free space, away from its walls, or under which
several wall features (pilasters, posts) of one map stand in the other's free
space, is refused (`contradiction`): that is a look-alike place, which the
counts above cannot see.
Method "mexplore": m-explore's estimator and its own confidence rule.
Either way a rejected pair reports "no reliable overlap yet" and fuses nothing.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable, Mapping, Sequence

import numpy as np

from cslam.errors import InputError
from cslam.maps import OccupancyMap
from cslam.merge import contradiction, features, fuse, mexplore, ransac, render, search, verify
from cslam.merge import transform as tf
from cslam.merge.refine import IcpRefiner, surface_normals
from cslam.merge.resample import resample

METHODS = ("ours", "mexplore")
NO_OVERLAP = "no reliable overlap yet"
_REFINE_TOP = 2
_AMBIGUITY_RATIO = 0.8  # a distinct runner-up this close to the winner: too ambiguous
_DISTINCT_ROT_RAD = np.deg2rad(5.0)
_DISTINCT_TRANS_M = 0.5
# a last ICP pass on the winner with more points and a tight gate: on the
# benchmark it lifts success at 10-30 % overlap from 75 to 88 %
_POLISH_POINTS = 4000
_POLISH_GATE = (1.5, 0.7)
_POLISH_ITERS = 6
# explicit rivals of the winner in repetitive structure (see _rivals, _too_close):
# on the worlds set they turn 8 / 100 false merges (all in `loop`) into 0
_RIVAL_STRIDE = 16
_RIVAL_STEP_CELLS = 3
_RIVAL_ICP_ITERS = 8
_RIVAL_PREFILTER = 0.2  # of the winner's rank, before refinement
_RIVAL_MIN_SHIFT_M = 0.3  # beyond the 0.25 m that makes a merge false
_RIVAL_MAX_SHIFT_M = 3.0
_RIVAL_DISTINCT_ROT_RAD = np.deg2rad(3.0)
_RIVAL_DISTINCT_TRANS_M = 0.2
_RIVAL_INDEX_MARGIN = 0.005
_RIVAL_RANK_RATIO = 0.7
_RIVAL_PASSING_RANK_RATIO = 0.5  # for a rival that passes every threshold itself
_RIVAL_SEARCHED = 3  # the search's best hypotheses unlike the winner, refined as rivals
_RIVAL_POINTS = 1000
_RIVAL_MIN_WALL_CELLS = 150  # the wall count winners had to reach before `verify.MIN_WALL_INFORMATION_M`
# a rival whose disagreement rate is higher than the winner's at this level
# (exact conditional binomial test) is told apart by the maps: not a symmetry
_RIVAL_SIGNIFICANCE = 1e-3
# When every hypothesis is a contact (small maps with strong outer walls: B's walls
# on A's from outside outrank the truth, which was the 10th-24th peak of its
# rotation in the `lab` pairs), search again keeping more peaks. Testing ~200
# hypotheses instead of 12 makes a spurious pass likelier, so the winner must
# disagree at half the usual rate: the `loop` ring's half-turn alias of two disjoint
# corners scores 0.987 (tests/data/loop_corners), the recovered truths 0.9975-1.0
# (BENCHMARKS.md, "The wide search").
_WIDE_SEARCH: search.SearchConfig | None = search.SearchConfig(peaks_per_rotation=25, max_hypotheses=200)
_WIDE_MIN_ACCEPTANCE = 0.99
# a contender the look-alike check refuses does not make the winner ambiguous when
# it shows this many wall features, and this many times the winner's (`_look_alike`)
_LOOK_ALIKE_FEATURES = 2 * contradiction.MAX_FEATURES
_LOOK_ALIKE_FEATURE_RATIO = 4
# Hysteresis for an alignment a run has fused at earlier exchanges (`kept_hypotheses`):
# a winner this near it needs only this acceptance index; every other test is the
# same. As a 600-particle filter's map bends after the loop, the truth's index on
# the grown maps sinks to 0.968-0.978 (loop, ANN, seed 4: fused at 70 and 80 s,
# then refused at every exchange to the end); a look-alike place is refused by
# the rivals and the contradiction check, not by its index (0.99 and more here).
KEEP_MIN_ACCEPTANCE = 0.96
_KEEP_SHIFT_M = 0.25  # the false-merge bound: within it, the same alignment
_KEEP_TURN_RAD = np.deg2rad(5.0)


@dataclass
class PairResult:
    """The alignment of map B into map A's frame: p_A = R(dyaw) p_B + (dx, dy)."""

    transform: np.ndarray
    confidence: float
    acceptance_index: float
    accepted: bool
    reason: str
    overlap_cells: int = 0
    method: str = "ours"
    wall_agree_cells: int = 0
    # metres of agreeing wall behind the worst-constrained direction (`verify.Verification`)
    wall_information_m: float = 0.0
    # accepted only by the lower index near an alignment fused before (`merge_pair`'s
    # `kept_hypotheses`): it keeps that merge, it does not move it
    kept: bool = False

    @property
    def dx(self) -> float:
        return float(self.transform[0])

    @property
    def dy(self) -> float:
        return float(self.transform[1])

    @property
    def dyaw(self) -> float:
        return float(self.transform[2])


@dataclass
class MapTransform:
    """One input map's place in the merged frame."""

    name: str
    dx: float
    dy: float
    dyaw: float
    confidence: float
    acceptance_index: float
    accepted: bool

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class MergeResult:
    merged: OccupancyMap
    transforms: list[MapTransform]
    pairs: dict[tuple[int, int], PairResult] = field(default_factory=dict)
    inconsistent_edges: list[tuple[int, int]] = field(default_factory=list)
    reference: int = 0


def _confidence(v: verify.Verification) -> float:
    """In [0, 1): high index and much wall agreement."""
    return float(v.acceptance_index * (1.0 - np.exp(-v.wall_agree_cells / 600.0)))


def _check_map(grid: OccupancyMap, label: str) -> None:
    if grid.log_odds.size == 0 or not grid.known().any():
        raise InputError(f"{label}: the map is empty (no known cells)")
    if not np.isfinite(grid.log_odds).all():
        raise InputError(f"{label}: the map holds NaN or inf log-odds")


def merge_pair(
    grid_a: OccupancyMap,
    grid_b: OccupancyMap,
    method: str = "ours",
    rng: np.random.Generator | None = None,
    *,
    feature_kinds: Sequence[str] = ("orb",),
    prior_hypotheses: Sequence[np.ndarray] = (),
    kept_hypotheses: Sequence[np.ndarray] = (),
) -> PairResult:
    """Estimate the transform of B into A's frame, without a known start pose.

    Args:
        grid_a, grid_b: the maps; B is resampled to A's resolution if needed.
        method: "ours" or "mexplore".
        rng: seeded generator for RANSAC (default: seed 0).
        feature_kinds: feature detectors whose RANSAC hypotheses join the search's.
        prior_hypotheses: transforms (dx, dy, dyaw) B -> A to try besides the
            search's, e.g. this pair's alignment accepted at an earlier map
            exchange (the frames of two robots' maps do not move). They are
            ranked, refined and judged as the search's own: a prior is never
            accepted on the strength of having been accepted before (but see
            `kept_hypotheses`). The m-explore method ignores them.
        kept_hypotheses: alignments this pair has already fused (a run's
            exchanges, `merge.confirm`), tried as priors too. A winner within
            0.25 m and 5 deg of one needs acceptance index
            `KEEP_MIN_ACCEPTANCE` instead of `verify.MIN_ACCEPTANCE` (a
            hysteresis: maps that bend as they grow keep a merge made on
            them); every other test is the same.

    Returns:
        The PairResult; `accepted` False with reason "no reliable overlap yet"
        (and detail) when no hypothesis passes verification.

    Raises:
        InputError: an unknown method, an empty or non-finite map, a prior
            hypothesis that is not 3 finite numbers.
    """
    if method not in METHODS:
        raise InputError(f"merge: --method must be one of {METHODS}, got {method!r}")
    _check_map(grid_a, "map A")
    _check_map(grid_b, "map B")
    kept = [np.asarray(t, dtype=np.float64).reshape(-1) for t in kept_hypotheses]
    priors = [np.asarray(t, dtype=np.float64).reshape(-1) for t in prior_hypotheses]
    priors += [k for k in kept if not any(np.array_equal(k, t) for t in priors)]
    for t in priors:
        if t.shape != (3,) or not np.isfinite(t).all():
            raise InputError(f"merge: a prior hypothesis must be 3 finite numbers (dx, dy, dyaw), got {t!r}")
    rng = rng if rng is not None else np.random.default_rng(0)
    grid_b = resample(grid_b, grid_a.resolution_m)
    masks = (render.masks(grid_a), render.masks(grid_b))  # each part of the pair needs them
    verifier = verify.Verifier(grid_a, grid_b, masks=masks)
    if method == "mexplore":
        est = mexplore.estimate(grid_a, grid_b)
        if est.transform is None:
            return PairResult(np.zeros(3), 0.0, 0.0, False, f"{NO_OVERLAP}: too few feature matches", method=method)
        v = verifier.check(est.transform)
        ok = est.confidence >= mexplore.CONFIDENCE_THRESHOLD
        reason = "accepted" if ok else f"{NO_OVERLAP}: confidence {est.confidence:.2f} < {mexplore.CONFIDENCE_THRESHOLD}"
        return PairResult(est.transform, est.confidence, v.acceptance_index, ok, reason, v.overlap_cells, method, v.wall_agree_cells, v.wall_information_m)

    pair_search = search.PairSearch(grid_a, grid_b, masks=masks)
    hyps = [t for t, _ in pair_search.hypotheses()]
    for kind in feature_kinds:
        hyps += _feature_hypotheses(grid_a, grid_b, kind, rng, masks)
    hyps += priors
    if not hyps:
        return PairResult(np.zeros(3), 0.0, 0.0, False, f"{NO_OVERLAP}: no walls to align")
    scored = _ranked(verifier, hyps)
    wide = False
    if not scored and _WIDE_SEARCH is not None:
        # every hypothesis only touched A's walls from behind: the truth may be the
        # first peak past them, so take more peaks, read from the surfaces the search
        # already made (no second round of turns and FFTs: 0.77 of such a pair's time)
        wide = True
        wide_search = (pair_search if pair_search.reads_as(_WIDE_SEARCH)
                       else search.PairSearch(grid_a, grid_b, _WIDE_SEARCH, masks=masks))
        scored = _ranked(verifier, [t for t, _ in wide_search.hypotheses(_WIDE_SEARCH.peaks_per_rotation,
                                                                         _WIDE_SEARCH.max_hypotheses)])
        del wide_search
    # The kept surfaces (about 1 MB per rotation of a 400 x 400 pair) are done with.
    del pair_search
    if not scored:
        return PairResult(np.zeros(3), 0.0, 0.0, False, f"{NO_OVERLAP}: no hypothesis shares free space")
    (occ_a, free_a), (occ_b, free_b) = masks
    occ_pts_b = render.points_of(occ_b, grid_b)
    normals = (surface_normals(occ_a, free_a), surface_normals(occ_b, free_b))
    refiner = IcpRefiner(occ_a, grid_a.origin_xy, occ_pts_b, grid_a.resolution_m, *normals)
    ctx = _Context(
        verifier=verifier,
        refiner=refiner,
        fine=refiner.with_max_points(_POLISH_POINTS),
        rival_refiner=refiner.with_max_points(_RIVAL_POINTS),
        occ_a=occ_a,
        occ_pts_b=occ_pts_b,
        res_m=grid_a.resolution_m,
        searched=[t for _, t in scored],
        contradiction=contradiction.ContradictionCheck(grid_a, grid_b, masks=masks),
        kept=kept,
    )
    refined, started = [], []
    for v0, t in scored[:_REFINE_TOP]:
        if v0.rank < _AMBIGUITY_RATIO * scored[0][0].rank:
            continue  # far behind the leader: refining it would change nothing
        t_ref, _ = ctx.refiner.refine(t)
        refined.append((verifier.check(t_ref), t_ref))
        started.append(t)
    # a prior (an earlier exchange's alignment) is refined wherever it ranks: a
    # few cm off on the grown maps, its coarse check can rank it below an alias
    for t in priors:
        if any(t is s for s in started):
            continue  # refined above already (`scored` holds the same arrays)
        t_ref, _ = ctx.refiner.refine(t)
        v = verifier.check(t_ref)
        if not v.contact_only:
            refined.append((v, t_ref))
    refined.sort(key=lambda vt: (not vt[0].contact_only, vt[0].rank), reverse=True)
    best_v, best_t = _polish(ctx, *refined[0])
    result = _judge(ctx, best_v, best_t, refined[1:] + scored[_REFINE_TOP:], may_promote=True)
    if wide and result.accepted and result.acceptance_index < _WIDE_MIN_ACCEPTANCE:
        result = replace(result, accepted=False, reason=(
            f"{NO_OVERLAP}: found only by the wide search, acceptance index {result.acceptance_index:.3f} "
            f"< {_WIDE_MIN_ACCEPTANCE}"))
    return result


def _ranked(verifier: verify.Verifier, hyps: Sequence[np.ndarray]) -> list[tuple[verify.Verification, np.ndarray]]:
    """Hypotheses checked on a quarter of B's cells (the refined few get the full
    check), best first, contacts left out.

    Walls touching from behind (no shared free space) are no overlap
    (`Verification.contact_only`): left out of the ranking, they neither win nor
    crowd the truth out of the refined few; the rival check is unchanged.
    """
    scored = sorted(((verifier.check(t, stride=4), t) for t in hyps), key=lambda vt: -vt[0].rank)
    return [(v, t) for v, t in scored if not v.contact_only]


@dataclass
class _Context:
    """What judging one pair's hypotheses needs: the verifier, the refiners, B's walls."""

    verifier: verify.Verifier
    refiner: IcpRefiner
    fine: IcpRefiner
    rival_refiner: IcpRefiner
    occ_a: np.ndarray
    occ_pts_b: np.ndarray
    res_m: float
    searched: list[np.ndarray]
    contradiction: contradiction.ContradictionCheck
    # full refinements by starting transform: a rival tried as a stronger one
    # may be promoted next, and refining it again would give the same result
    refined_as_winner: dict[bytes, tuple[verify.Verification, np.ndarray]] = field(default_factory=dict)
    # alignments fused at earlier exchanges (`merge_pair`'s `kept_hypotheses`)
    kept: list[np.ndarray] = field(default_factory=list)

    def min_acceptance(self, t: np.ndarray, centroid: np.ndarray) -> float:
        """The acceptance index a winner at `t` needs: lower near a kept alignment
        (compared at `centroid`, of B's walls)."""
        for k in self.kept:
            turn, shift = tf.error(t, k, centroid)
            if turn <= _KEEP_TURN_RAD and shift <= _KEEP_SHIFT_M:
                return KEEP_MIN_ACCEPTANCE
        return verify.MIN_ACCEPTANCE


def _polish(ctx: _Context, v: verify.Verification, t: np.ndarray) -> tuple[verify.Verification, np.ndarray]:
    """The last, tight ICP pass on a winner, kept unless it trades agreement for precision."""
    t_fine, _ = ctx.fine.refine(t, iters=_POLISH_ITERS, gate_cells=_POLISH_GATE, passes=1)
    v_fine = ctx.verifier.check(t_fine)
    return (v_fine, t_fine) if v_fine.rank >= v.rank * 0.98 else (v, t)


def _refined_as_winner(ctx: _Context, t: np.ndarray) -> tuple[verify.Verification, np.ndarray]:
    """A hypothesis refined (full ICP) and polished as a winner is, with its full check."""
    key = np.asarray(t, dtype=np.float64).tobytes()
    if key not in ctx.refined_as_winner:
        t_ref, _ = ctx.refiner.refine(t)
        ctx.refined_as_winner[key] = _polish(ctx, ctx.verifier.check(t_ref), t_ref)
    return ctx.refined_as_winner[key]


def _judge(
    ctx: _Context,
    best_v: verify.Verification,
    best_t: np.ndarray,
    others: list[tuple[verify.Verification, np.ndarray]],
    may_promote: bool,
) -> PairResult:
    """Accept or reject the winner against the thresholds, the search's distinct
    runner-ups and its explicit rivals. A contender that would reject the winner
    as ambiguous, passes the thresholds itself and disagrees at a clearly lower
    rate than the winner is promoted instead (once): in repetitive structure a
    wrong slide can explain more walls than the truth, but only at the price of
    contradictions the truth does not have."""
    centroid = ctx.occ_pts_b.mean(axis=0)
    conf = _confidence(best_v)

    def reject(reason: str) -> PairResult:
        return PairResult(best_t, conf, best_v.acceptance_index, False, reason, best_v.overlap_cells, wall_agree_cells=best_v.wall_agree_cells, wall_information_m=best_v.wall_information_m)

    if best_v.contact_only:
        return reject(f"{NO_OVERLAP}: the best hypothesis only touches A's walls from behind (no shared free space)")
    min_acceptance = ctx.min_acceptance(best_t, centroid)
    if not best_v.passes(min_acceptance=min_acceptance):
        return reject(
            f"{NO_OVERLAP}: best hypothesis has acceptance index {best_v.acceptance_index:.2f}, "
            f"{best_v.overlap_cells} overlapping cells, {best_v.wall_agree_cells} agreeing wall cells, "
            f"{best_v.wall_information_m:.2f} m of wall on its weakest direction"
        )
    runner_up = 0.0
    contenders: list[tuple[verify.Verification, np.ndarray]] = []
    for v, t in others:
        rot_d, trans_d = tf.error(t, best_t, centroid)
        if rot_d > _DISTINCT_ROT_RAD or trans_d > _DISTINCT_TRANS_M:
            if v.rank >= _AMBIGUITY_RATIO * best_v.rank:
                v = ctx.verifier.check(t)  # a contender: its full counts, for the test below
                if verify.clearly_more_disagreement(v, best_v, _RIVAL_SIGNIFICANCE) or _look_alike(ctx, v, t, best_t):
                    continue  # the maps tell it apart from the winner
                if v.rank >= _AMBIGUITY_RATIO * best_v.rank:
                    contenders.append((v, t))
            runner_up = max(runner_up, v.rank)
    if runner_up >= _AMBIGUITY_RATIO * best_v.rank:
        if may_promote:
            promoted = _promote(ctx, best_v, best_t, contenders, others)
            if promoted is not None:
                return promoted
        return reject(f"{NO_OVERLAP}: ambiguous, a different alignment scores {runner_up / best_v.rank:.2f} of the best")
    rivals = _rivals(best_t, best_v, ctx.occ_a, ctx.occ_pts_b, ctx.verifier, ctx.rival_refiner, ctx.res_m, ctx.searched)
    if may_promote:
        stronger = _stronger_rival(ctx, best_v, rivals)
        if stronger is not None:
            return _judge(ctx, *stronger, [(best_v, best_t)] + others, may_promote=False)
    close = [(v, t) for v, t in rivals if _too_close(v, best_v) and not _look_alike(ctx, v, t, best_t)]
    if close:
        if may_promote:
            promoted = _promote(ctx, best_v, best_t, close, others)
            if promoted is not None:
                return promoted
        rival_v = max((v for v, _ in close), key=lambda v: v.rank)
        return reject(
            f"{NO_OVERLAP}: ambiguous, repetitive structure: a slid or turned alignment scores "
            f"{rival_v.rank / best_v.rank:.2f} of the best (acceptance index {rival_v.acceptance_index:.3f})"
        )
    # last, as it looks at the one transform about to be accepted: a look-alike
    # place passes every count above and fails here (`contradiction`)
    seen = ctx.contradiction.measure(best_t)
    size_m = seen.refused_size_m()
    if size_m is not None:
        return reject(
            f"{NO_OVERLAP}: an obstacle with {size_m:.2f} m of surface in one map stands in "
            f"the other's free space (a look-alike place, or the place changed)"
        )
    overlap_m2 = best_v.overlap_cells * ctx.res_m ** 2
    if seen.refuses_features(overlap_m2):
        return reject(
            f"{NO_OVERLAP}: {seen.features} wall features (pilasters, posts) of one map stand in "
            f"the other's free space, over {overlap_m2:.0f} m2 of overlap (a look-alike place)"
        )
    kept = best_v.acceptance_index < verify.MIN_ACCEPTANCE
    reason = "accepted"
    if kept:
        reason = (f"accepted: kept, near an alignment fused before, at acceptance index "
                  f"{best_v.acceptance_index:.3f} (>= {min_acceptance} for a kept one)")
    return PairResult(best_t, conf, best_v.acceptance_index, True, reason, best_v.overlap_cells, wall_agree_cells=best_v.wall_agree_cells, wall_information_m=best_v.wall_information_m, kept=kept)


def _look_alike(ctx: _Context, v: verify.Verification, t: np.ndarray, best_t: np.ndarray) -> bool:
    """Whether the maps tell contender `t` (with `v` its verification) apart from
    the winner `best_t` as a look-alike place: the contradiction check refuses
    it, on evidence far stronger than the winner shows (`_LOOK_ALIKE_FEATURES`
    wall features and `_LOOK_ALIKE_FEATURE_RATIO` times the winner's, or an
    obstacle of the check's size where the winner shows under half of it).

    Such a contender is no symmetry that makes the winner a guess (the winner
    passes the same check before it is accepted). In the `loop` ring the
    half-turn alias agrees at the truth's acceptance index, and only its
    pilasters tell: 12 of them seen through, against 1 at the truth (600
    particles, ANN, seed 2, final maps; refused as ambiguous before). Counts
    this small are not: at a 20 s exchange (600 particles, no ANN, seed 0) two
    variants of the alias, 1 and 2 features each, are rivals of each other,
    and dismissing the one with 2 accepted the other.
    """
    seen = ctx.contradiction.measure(t)
    if seen.refuses():
        best = ctx.contradiction.measure(best_t)
        return best.joined_m < 0.5 * contradiction.MAX_CONTRADICTED_M and best.solid_m < 0.5 * contradiction.MAX_SOLID_M
    if not (seen.refuses_features(v.overlap_cells * ctx.res_m ** 2) and seen.features >= _LOOK_ALIKE_FEATURES):
        return False
    return seen.features >= _LOOK_ALIKE_FEATURE_RATIO * ctx.contradiction.measure(best_t).features


def _promote(
    ctx: _Context,
    best_v: verify.Verification,
    best_t: np.ndarray,
    contenders: list[tuple[verify.Verification, np.ndarray]],
    others: list[tuple[verify.Verification, np.ndarray]],
) -> PairResult | None:
    """Judge the best contender that passes and against which the winner
    disagrees clearly more, refined and polished, with the old winner among its
    own contenders; None when there is no such contender."""
    better = [(v, t) for v, t in contenders if v.passes() and verify.clearly_more_disagreement(best_v, v, _RIVAL_SIGNIFICANCE)]
    if not better:
        return None
    _v, t = max(better, key=lambda vt: vt[0].rank)
    return _judge(ctx, *_refined_as_winner(ctx, t), [(best_v, best_t)] + others, may_promote=False)


def _stronger_rival(
    ctx: _Context,
    best_v: verify.Verification,
    rivals: list[tuple[verify.Verification, np.ndarray]],
) -> tuple[verify.Verification, np.ndarray] | None:
    """A rival that, refined as fully as a winner, is the better merge: it passes,
    outranks the winner, and the winner disagrees at a clearly higher rate.

    Rivals get only a cheap refinement, so one near the truth can look worse
    than a wrong winner: in a nearly symmetric world (the `loop` ring turned by
    180 deg) the alias can win the search while the truth, found as its turned
    rival, stops short of converging. Returns the best such rival, or None.
    """
    best = None
    for v, t in rivals:
        if v.rank < _RIVAL_RANK_RATIO * best_v.rank:
            continue  # full refinement would not lift it past the winner
        v_ref, t_ref = _refined_as_winner(ctx, t)
        if (v_ref.passes() and not v_ref.contact_only and v_ref.rank > best_v.rank
                and verify.clearly_more_disagreement(best_v, v_ref, _RIVAL_SIGNIFICANCE)
                and (best is None or v_ref.rank > best[0].rank)):
            best = (v_ref, t_ref)
    return best


def _rivals(
    best_t: np.ndarray,
    best_v: verify.Verification,
    occ_a: np.ndarray,
    occ_pts_b: np.ndarray,
    verifier: verify.Verifier,
    refiner: IcpRefiner,
    res_m: float,
    searched: Sequence[np.ndarray] = (),
) -> list[tuple[verify.Verification, np.ndarray]]:
    """Verifications (with transforms) of the explicit rivals of the winner, each refined:
    slides along A's wall axes and quarter turns (`search.rival_hypotheses`),
    and the search's own best hypotheses that differ from the winner. Rivals
    that refine back onto the winner do not count."""
    centroid_b = occ_pts_b.mean(axis=0)
    pivot = tf.apply(best_t, centroid_b)
    index_floor = verify.MIN_ACCEPTANCE - 4 * _RIVAL_INDEX_MARGIN  # the cheap score is noisier

    cheap: dict[bytes, verify.Verification] = {}

    def cheap_checks(ts: Sequence[np.ndarray]) -> list[verify.Verification]:
        # strided checks, each transform once: the search scores the rivals it
        # returns, and the prefilter below needs them again
        keys = [np.asarray(t, dtype=np.float64).tobytes() for t in ts]
        todo = [i for i, k in enumerate(keys) if k not in cheap]
        if todo:
            for i, v in zip(todo, verifier.check_many(np.array([ts[i] for i in todo]), stride=_RIVAL_STRIDE)):
                cheap[keys[i]] = v
        return [cheap[k] for k in keys]

    def cheap_scores(ts: np.ndarray) -> list[float]:
        # look first for the rivals _too_close would count: index near acceptance
        return [v.rank if v.acceptance_index >= index_floor else 1e-3 * v.rank for v in cheap_checks(ts)]

    cands = search.rival_hypotheses(
        best_t, pivot, search.wall_axes(occ_a), cheap_scores,
        _RIVAL_STEP_CELLS * res_m, _RIVAL_MIN_SHIFT_M, _RIVAL_MAX_SHIFT_M,
    )
    cands += _distinct(searched, [best_t], centroid_b, _RIVAL_SEARCHED)
    out: list[tuple[verify.Verification, np.ndarray]] = []
    for t, v0 in zip(cands, cheap_checks(cands)):
        if v0.rank < _RIVAL_PREFILTER * best_v.rank:
            continue  # refinement would not lift it to a contender; skipping it halves the time
        t_ref, _ = refiner.refine(t, iters=_RIVAL_ICP_ITERS, passes=1)
        rot_d, trans_d = tf.error(t_ref, best_t, centroid_b)
        if rot_d <= _RIVAL_DISTINCT_ROT_RAD and trans_d <= _RIVAL_DISTINCT_TRANS_M:
            continue  # it slid back: the winner is pinned along this direction
        out.append((verifier.check(t_ref), t_ref))
    return out


def _distinct(ts: Sequence[np.ndarray], taken: list[np.ndarray], at_xy: np.ndarray, count: int) -> list[np.ndarray]:
    """The first `count` of `ts` (best first) unlike `taken` and each other."""
    out: list[np.ndarray] = []
    for t in ts:
        if len(out) >= count:
            break
        if all(max(tf.error(t, u, at_xy)[0] / _RIVAL_DISTINCT_ROT_RAD, tf.error(t, u, at_xy)[1] / _RIVAL_DISTINCT_TRANS_M) > 1.0 for u in taken + out):
            out.append(np.asarray(t, dtype=np.float64))
    return out


def _too_close(rival: verify.Verification, best: verify.Verification) -> bool:
    """A rival makes the winner a guess when it is itself an acceptable merge
    agreeing as well as the winner (a corridor slides: less overlap, same
    index, and still explains half its walls), or when it nearly passes and
    explains nearly as many walls; but never when it disagrees at a clearly
    higher rate than the winner: the overlap then holds structure that tells
    the two apart, and the rival is not a symmetry of the map."""
    if verify.clearly_more_disagreement(rival, best, _RIVAL_SIGNIFICANCE):
        return False
    if _passes_as_rival(rival) and rival.acceptance_index >= best.acceptance_index - _RIVAL_INDEX_MARGIN:
        return rival.rank >= _RIVAL_PASSING_RANK_RATIO * best.rank
    return rival.acceptance_index >= verify.MIN_ACCEPTANCE - _RIVAL_INDEX_MARGIN and rival.rank >= _RIVAL_RANK_RATIO * best.rank


def _passes_as_rival(v: verify.Verification) -> bool:
    """Whether a rival counts as an acceptable merge of its own: by the wall
    information test or by the plain wall count that test replaced for winners.
    A corridor slide is poorly constrained along the corridor, and exactly
    that makes it evidence of the symmetry, not a reason to discount it."""
    return v.passes() or v.passes(min_wall_agree_cells=_RIVAL_MIN_WALL_CELLS, min_wall_information_m=0.0)


def _feature_hypotheses(grid_a: OccupancyMap, grid_b: OccupancyMap, kind: str, rng: np.random.Generator,
                        masks: tuple[render.Masks, render.Masks]) -> list[np.ndarray]:
    if not features.available(kind):
        return []
    (occ_a, _), (occ_b, _) = masks
    pa, da = features.detect(render.feature_image(grid_a, occ=occ_a), kind, max_features=500)
    pb, db = features.detect(render.feature_image(grid_b, occ=occ_b), kind, max_features=500)
    ia, ib = features.match(da, db, kind)
    if len(ia) < 4:
        return []
    res = ransac.ransac_rigid(grid_b.centres_of(pb[ib]), grid_a.centres_of(pa[ia]), 3.0 * grid_a.resolution_m, rng)
    return [] if res is None else [res.transform]


def nearest_pair(pairs: Mapping[tuple[int, int], PairResult], k: int) -> PairResult | None:
    """Of map k's pairs, the one that came nearest to a merge (highest confidence); None without pairs."""
    return max((p for e, p in pairs.items() if k in e), key=lambda p: p.confidence, default=None)


def merge_maps(
    grids: Sequence[OccupancyMap],
    names: Sequence[str] | None = None,
    method: str = "ours",
    reference: int = 0,
    rng: np.random.Generator | None = None,
    prior_pairs: Mapping[tuple[int, int], np.ndarray] | None = None,
    review: Callable[[int, int, PairResult, OccupancyMap], PairResult] | None = None,
    kept_pairs: Mapping[tuple[int, int], np.ndarray] | None = None,
) -> MergeResult:
    """Merge N maps into the reference map's frame.

    Pairwise hypotheses for every pair, a maximum-confidence spanning tree
    over the accepted ones, a cycle-consistency check of the edges left out
    (an inconsistent cycle drops its weakest edge and the tree is rebuilt).
    Maps not connected to the reference stay out of the fused map.

    Args:
        prior_pairs: {(i, j): transform of map j into map i's frame, or a
            [K, 3] array of them} to try for that pair besides the search's
            hypotheses (`merge_pair`'s `prior_hypotheses`; i < j), e.g. the
            alignments an earlier merge of these robots accepted. Ignored by
            the m-explore method.
        review: called as review(i, j, pair, map_j) on each pair's result
            before the global alignment, which uses what it returns (a run's
            exchanges hold an alignment until a later one confirms it,
            `merge.confirm`); `pairs` in the result holds what it returned.
        kept_pairs: {(i, j): transform or [K, 3] transforms} the pair has
            already fused, as `merge_pair`'s `kept_hypotheses` (a lower
            acceptance index near them).

    Raises:
        InputError: fewer than one map, a bad reference, names of the wrong
            length, a prior for a pair that is not (i, j) with i < j < N.
    """
    from cslam.merge import multi

    n = len(grids)
    if n == 0:
        raise InputError("merge: no maps given")
    names = list(names) if names is not None else [f"map_{i}" for i in range(n)]
    if len(names) != n:
        raise InputError(f"merge: {len(names)} names for {n} maps")
    if not (0 <= reference < n):
        raise InputError(f"merge: reference index {reference} out of range for {n} maps")
    rng = rng if rng is not None else np.random.default_rng(0)
    for g, name in zip(grids, names):
        _check_map(g, name)
    res = grids[reference].resolution_m
    grids = [resample(g, res) for g in grids]
    prior_pairs = dict(prior_pairs or {})
    kept_pairs = dict(kept_pairs or {})
    for what, given_pairs in (("prior", prior_pairs), ("kept alignment", kept_pairs)):
        for key in given_pairs:
            if not (isinstance(key, tuple) and len(key) == 2 and 0 <= key[0] < key[1] < n):
                raise InputError(f"merge: {what} for pair {key!r}: need (i, j) with 0 <= i < j < {n}")

    def transforms_of(given_pairs, key) -> list[np.ndarray]:
        given = np.asarray(given_pairs.get(key, np.empty((0, 3))), dtype=np.float64)
        return list(given) if given.ndim == 2 else [given]  # merge_pair checks each is 3 numbers

    pairs: dict[tuple[int, int], PairResult] = {}
    for i in range(n):
        for j in range(i + 1, n):
            # m-explore ignores priors
            pair = merge_pair(grids[i], grids[j], method=method, rng=rng,
                              prior_hypotheses=transforms_of(prior_pairs, (i, j)),
                              kept_hypotheses=transforms_of(kept_pairs, (i, j)))
            pairs[(i, j)] = review(i, j, pair, grids[j]) if review is not None else pair
    centroids = [g.known_centroid() for g in grids]
    to_ref, parent_edge, inconsistent = multi.spanning_alignment(n, pairs, reference, centroids)
    fused = fuse.fuse(grids, to_ref, reference)
    out = []
    for k in range(n):
        t = to_ref[k]
        if k == reference:
            out.append(MapTransform(names[k], 0.0, 0.0, 0.0, 1.0, 1.0, True))
        elif t is None:
            best = nearest_pair(pairs, k)
            out.append(MapTransform(names[k], 0.0, 0.0, 0.0, best.confidence if best else 0.0, best.acceptance_index if best else 0.0, False))
        else:
            p = pairs[parent_edge[k]]
            out.append(MapTransform(names[k], float(t[0]), float(t[1]), float(t[2]), p.confidence, p.acceptance_index, True))
    return MergeResult(fused, out, pairs, inconsistent, reference)
