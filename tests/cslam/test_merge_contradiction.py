"""Map merging: an obstacle one map saw and the other saw through refuses the merge.

Look-alike rooms (one plan, other furniture) agree on every copied wall and
score an acceptance index as high as a true merge; only where they disagree
tells them apart: in whole objects standing in the other map's free space.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cslam.io.mapserver import load_map
from cslam.maps import OccupancyMap
from cslam.merge import api, contradiction
from cslam.merge import transform as tf
from tests.cslam.run_maps import LOOP_TRUTH, robot_maps

RES = 0.05
DATA = Path(__file__).resolve().parents[1] / "data"


def _room(box_at: tuple[int, int] | None = None) -> OccupancyMap:
    """A 5 m x 4 m room seen from inside, optionally with a 0.5 m box at cell (row, col)."""
    lo = np.zeros((90, 110), np.float32)
    lo[5:85, 5:105] = -2.0
    lo[5:7, 5:105] = lo[83:85, 5:105] = 3.0
    lo[5:85, 5:7] = lo[5:85, 103:105] = 3.0
    if box_at is not None:
        r, c = box_at
        lo[r:r + 10, c:c + 10] = 3.0
    return OccupancyMap(lo, RES, (0.0, 0.0))


def test_identical_maps_contradict_nowhere():
    check = contradiction.ContradictionCheck(_room(), _room())
    assert check.measure(np.zeros(3)).joined_m == 0.0


@pytest.mark.parametrize("b_has_box", [True, False])
def test_a_box_in_the_others_free_space_is_measured_either_way(b_has_box):
    # the box is in the room's middle, far from every wall: all 100 of its
    # cells stand where the other map saw free floor (0.05 m each)
    with_box, without = _room(box_at=(40, 50)), _room()
    a, b = (without, with_box) if b_has_box else (with_box, without)
    got = contradiction.ContradictionCheck(a, b).measure(np.zeros(3)).joined_m
    assert got == pytest.approx(100 * RES)
    assert got >= contradiction.MAX_CONTRADICTED_M


def test_a_doubled_wall_is_not_a_contradiction():
    # a second wall 0.2 m inside the first (as a SLAM map's doubled wall), 2 m
    # long: within FAR_M of the other map's wall, a wall a few cells off
    doubled = _room()
    doubled.log_odds[9:11, 30:70] = 3.0
    assert contradiction.ContradictionCheck(_room(), doubled).measure(np.zeros(3)).joined_m == 0.0
    # the same wall 0.6 m inside stands in the other's free floor
    far = _room()
    far.log_odds[17:19, 30:70] = 3.0
    assert contradiction.ContradictionCheck(_room(), far).measure(np.zeros(3)).joined_m == pytest.approx(80 * RES)


def test_a_dotted_trail_is_not_an_object_but_a_solid_outline_is():
    # A robot driving past leaves one return per processed scan: a dotted trail.
    # 22 dots two cells apart (2.2 m) in the room's free middle: joined they are
    # 1.1 m of surface, each dot alone 0.05 m; the merge stands
    trail = _room()
    trail.log_odds[45, 30:74:2] = 3.0
    got = contradiction.ContradictionCheck(_room(), trail).measure(np.zeros(3))
    assert got.joined_m == pytest.approx(22 * RES)
    assert got.solid_m == pytest.approx(RES)
    assert not got.refuses()
    # an object's outline seen solid, 1.2 m: under the joined limit, refused as solid
    outline = _room()
    outline.log_odds[45, 30:54] = 3.0
    got = contradiction.ContradictionCheck(_room(), outline).measure(np.zeros(3))
    assert got.joined_m == got.solid_m == pytest.approx(24 * RES)
    assert got.joined_m < contradiction.MAX_CONTRADICTED_M
    assert got.solid_m >= contradiction.MAX_SOLID_M
    assert got.refuses()


def test_a_wall_where_the_other_map_carved_free_up_to_its_unknown_is_not_a_contradiction():
    # A missed its right wall: grazing rays carved free space through it up to
    # the unknown beyond (as in a long corridor). B's wall there lies in A's
    # free cells, but at A's free/unknown border, which is not clear sight
    grazed = _room()
    grazed.log_odds[7:83, 103:105] = -2.0
    assert contradiction.ContradictionCheck(grazed, _room()).measure(np.zeros(3)).joined_m == 0.0
    # with no margin at the unknown border the same wall would refuse the merge
    assert contradiction.ContradictionCheck(grazed, _room(), edge_m=0.0).measure(np.zeros(3)).joined_m >= contradiction.MAX_CONTRADICTED_M


def test_the_check_follows_the_transform():
    # B is the boxed room turned by 180 deg: its cell (iy, ix) is the room's cell
    # (ny-1-iy, nx-1-ix), so B -> A is a half turn plus the room's size
    room_box = _room(box_at=(40, 50))
    ny, nx = room_box.shape
    b = OccupancyMap(np.ascontiguousarray(room_box.log_odds[::-1, ::-1]), RES, (0.0, 0.0))
    t_true = np.array([nx * RES, ny * RES, np.pi])
    check = contradiction.ContradictionCheck(_room(), b)
    assert check.measure(t_true).joined_m == pytest.approx(100 * RES)
    # half a metre off, B's walls stand in A's free floor
    assert check.measure(t_true + [0.5, 0.0, 0.0]).joined_m > 3.0


# where the search found the look-alike rooms' alias before session 25 (with the
# contradiction check off it was accepted there, at acceptance index 0.980)
OFFICE_TWIN_ALIAS = np.array([7.65, 0.0, -np.pi])


def test_office_twin_rooms_are_refused_for_their_furniture():
    # the two robots' maps of one `cslam run --world office` (tests/data/README.md):
    # each mapped the south room at its end of the corridor, built to one plan
    a, b = robot_maps("office_twin")
    assert not api.merge_pair(a, b).accepted
    # the alias passes every count of the verification, 10 m from the truth ...
    alias = api.verify.Verifier(a, b).check(OFFICE_TWIN_ALIAS)
    assert alias.passes() and alias.acceptance_index >= 0.98
    truth = np.array([17.6, 0.0, np.pi])  # compose(inverse(spawn_0), spawn_1) of `office`
    _, trans = tf.error(OFFICE_TWIN_ALIAS, truth, np.zeros(2))
    assert trans > 5.0
    # ... and only the other room's furniture, seen through, refuses it
    assert contradiction.ContradictionCheck(a, b).measure(OFFICE_TWIN_ALIAS).joined_m > 2 * contradiction.MAX_CONTRADICTED_M
    res = api.merge_pair(a, b, prior_hypotheses=[OFFICE_TWIN_ALIAS])
    assert not res.accepted, res.reason


def test_loop_half_turn_alias_is_refused_for_its_pilasters(monkeypatch):
    # `cslam run --world loop` maps at its 80 s exchange (tests/data/README.md):
    # the ring's corridors look alike after a half turn but for the pilasters
    a, b = robot_maps("loop_features")
    res = api.merge_pair(a, b)
    assert not res.accepted and "wall features" in res.reason, res.reason
    check = contradiction.ContradictionCheck(a, b)
    alias = check.measure(res.transform)
    assert alias.features >= 5 and alias.refuses_features(res.overlap_cells * RES**2)
    assert check.measure(LOOP_TRUTH).features == 0
    # without the feature check the search's best is accepted: a half turn off
    # the truth at acceptance index 0.988, walls agreeing as a true merge's do
    monkeypatch.setattr(contradiction, "MAX_FEATURES", 10**9)
    accepted = api.merge_pair(a, b)
    assert accepted.accepted and accepted.acceptance_index >= 0.985
    rot, trans = tf.error(accepted.transform, LOOP_TRUTH, b.known_centroid())
    assert np.rad2deg(rot) > 170.0 and trans > 2.0


@pytest.mark.parametrize(("features", "overlap_m2", "refused"), [
    (1, 5.0, False),  # one feature: a true merge of bent maps has one now and then
    (2, 20.0, True),
    (2, 21.0, False),  # a large overlap holds more misfits: one per FEATURE_AREA_M2 is allowed
    (9, 90.0, True),
])
def test_feature_rule_counts_per_overlap(features, overlap_m2, refused):
    assert contradiction.MAX_FEATURES == 2 and contradiction.FEATURE_AREA_M2 == 10.0
    assert contradiction.Contradicted(0.0, 0.0, features).refuses_features(overlap_m2) is refused


def test_a_pilaster_seen_through_is_one_feature():
    # B has a 0.3 x 0.15 m pilaster on A's right wall; A saw the wall bare
    plain, b = _room(), _room()
    b.log_odds[40:46, 100:103] = 3.0
    got = contradiction.ContradictionCheck(plain, b).measure(np.zeros(3))
    assert got.features == 1
    # the maps agree without it
    assert contradiction.ContradictionCheck(_room(), _room()).measure(np.zeros(3)).features == 0


def test_a_true_merge_with_a_robots_trail_is_accepted(monkeypatch):
    # `cslam run --world office` maps (tests/data/README.md): robot_2 saw another
    # robot drive through a doorway and kept its dotted trail, where robot_0 saw
    # clear floor. Joined, the trail is 0.6 m of obstacle; solid, its dots are
    # 0.05-0.15 m each. Given the alignment as a prior (as the pipeline passes
    # a pair's last accepted one), the merge is accepted
    import json

    d = DATA / "office_trail"
    a, b = load_map(d / "robot_0.yaml"), load_map(d / "robot_2.yaml")
    ref = np.array(json.loads((d / "truth.json").read_text())["map_b_to_a"])
    got = contradiction.ContradictionCheck(a, b).measure(ref)
    assert got.joined_m == pytest.approx(0.6)
    assert got.solid_m <= 0.25
    res = api.merge_pair(a, b, prior_hypotheses=[ref])
    assert res.accepted, res.reason
    # the search (since session 25) proposes an alignment of its own, 0.09 m from
    # `ref` and fitting the bent maps better; `ref` is the nearest fit to the start
    # poses, not the best one
    rot, trans = tf.error(res.transform, ref, b.known_centroid())
    assert np.rad2deg(rot) <= 1.0 and trans <= 0.10
    assert res.acceptance_index >= api.verify.Verifier(a, b).check(ref).acceptance_index
    # a joined limit low enough to catch the twin aliases the solid one does
    # would refuse this true merge
    monkeypatch.setattr(contradiction, "MAX_CONTRADICTED_M", 0.6)
    refused = api.merge_pair(a, b, prior_hypotheses=[ref])
    assert not refused.accepted and "free space" in refused.reason, refused.reason


def test_merge_command_says_why_a_map_stays_unmerged(tmp_path, capsys):
    from cslam.cli import main

    paths = [DATA / "loop_features" / f"robot_{k}.yaml" for k in (0, 1)]
    assert main(["merge", *map(str, paths), "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    assert "robot_1: not merged" in out
    assert "nearest: no reliable overlap yet: 6 wall features (pilasters, posts)" in out
    assert "robot_0: merged" in out and out.count("nearest:") == 1


def _line(x0: int, x1: int, y: int) -> np.ndarray:
    """Cells (x, y) of a horizontal run of wall from column x0 to x1 inclusive."""
    xs = np.arange(x0, x1 + 1)
    return np.stack([xs, np.full(xs.size, y)], axis=1)


@pytest.mark.parametrize(("walls", "straight"), [
    # the piece's own wall carries on along its line past both ends: a wall of a
    # bent map two cells off the other's for a stretch
    ([_line(0, 29, 10)], True),
    # the wall carries on one cell beside the line (a wall two cells thick)
    ([_line(0, 9, 11), _line(10, 15, 10), _line(16, 29, 11)], True),
    # a pilaster's face: the wall it stands on is three cells behind it
    ([_line(0, 9, 13), _line(10, 15, 10), _line(16, 29, 13)], False),
    # a pilaster shifted along the wall: its face carries on past one end only
    ([_line(0, 9, 13), _line(10, 20, 10), _line(21, 29, 13)], False),
    # a post standing alone
    ([_line(10, 15, 10)], False),
])
def test_a_straight_wall_piece_is_told_from_a_pilasters_face(walls, straight):
    cells = np.concatenate(walls).astype(np.float64)
    piece = _line(10, 15, 10)
    assert contradiction._straight_piece(cells, piece[:, 0], piece[:, 1]) is straight


def test_an_l_shaped_cluster_is_no_straight_piece():
    # a pilaster's face with one side: two cells thick across its line
    face = np.concatenate([_line(10, 15, 10), [[10, 11], [10, 12]]])
    cells = np.concatenate([_line(0, 29, 10), face]).astype(np.float64)
    assert not contradiction._straight_piece(cells, face[:, 0], face[:, 1])


def _merged_near_the_truth(folder: str):
    """(map A, map B, result) of a `loop` pair in tests/data that merges within
    1 deg and 5 cm of the truth, with at most one wall feature seen through."""
    a, b = robot_maps(folder)
    res = api.merge_pair(a, b)
    assert res.accepted, res.reason
    rot, trans = tf.error(res.transform, LOOP_TRUTH, b.known_centroid())
    assert np.rad2deg(rot) <= 1.0 and trans <= 0.05
    assert contradiction.ContradictionCheck(a, b).measure(res.transform).features <= 1
    return a, b, res


def test_bent_maps_of_a_true_merge_show_no_wall_features(monkeypatch):
    # `cslam run --world loop` final maps (tests/data/README.md, `loop_bent`):
    # each robot's map is within 2.5 cm of the truth, yet one rigid transform
    # leaves a stretch of robot_1's west wall two cells inside robot_0's free
    # space, in 11 pieces of a pilaster's size
    a, b, res = _merged_near_the_truth("loop_bent")
    # counting every piece, the true merge is refused as a look-alike place
    monkeypatch.setattr(contradiction, "_CONTINUES_MIN", 10**9)
    assert contradiction.ContradictionCheck(a, b).measure(res.transform).features >= 10
    refused = api.merge_pair(a, b)
    assert not refused.accepted and "wall features" in refused.reason, refused.reason


def test_a_rival_with_wall_features_seen_through_is_no_ambiguity(monkeypatch):
    # `loop_rival` final maps (tests/data/README.md): the ring's half-turn alias
    # agrees nearly as well as the truth (rank 0.91 of it), but 12 pilasters of
    # one map stand in the other's free space under it
    a, b = _merged_near_the_truth("loop_rival")[:2]
    # taken as a symmetry of the map, the alias makes the winner a guess
    monkeypatch.setattr(api, "_look_alike", lambda ctx, v, t, best_t: False)
    refused = api.merge_pair(a, b)
    assert not refused.accepted and "ambiguous" in refused.reason, refused.reason
