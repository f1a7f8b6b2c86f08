"""Prior hypotheses: an alignment accepted at an earlier exchange is tried again, and judged again.

The `loop_features` maps (tests/data/README.md) are a pair the search alone does
not merge (its best is the ring's half-turn alias, refused for its pilasters)
although the truth fits them at acceptance index 0.9992. The `loop_contacts`
maps are a pair whose truth the search missed until it left the free cells next
to walls out of its correlation (`SearchConfig.free_margin_cells`).
"""

import numpy as np
import pytest

from cslam.errors import InputError
from cslam.merge import api, contradiction, search
from cslam.merge import transform as tf
from tests.cslam.run_maps import LOOP_TRUTH, robot_maps


def _loop_maps():
    return robot_maps("loop_features")


def test_search_alone_does_not_merge_the_loop_pair():
    # the premise of the next tests: on these maps the search's best is an alias, refused
    a, b = _loop_maps()
    res = api.merge_pair(a, b)
    # if a better search now finds the truth, the prior tests below need another such pair
    assert not res.accepted, f"the search alone now merges this pair ({res.transform}): pick another for the prior tests"
    assert api.verify.Verifier(a, b).check(LOOP_TRUTH).acceptance_index > 0.999


def _near(t, truth, centroid, rot_deg=2.0, trans_m=0.3):
    rot, trans = tf.error(t, truth, centroid)
    return np.rad2deg(rot) <= rot_deg and trans <= trans_m


def test_free_cells_next_to_walls_are_left_out_of_the_search():
    # loop_contacts: with the free cells next to walls in its free layers, the
    # correlation pays at the truth for the walls' blur on them, and none of the
    # search's hypotheses is near the truth; without them, one is, and it is merged
    a, b = robot_maps("loop_contacts")
    c = b.known_centroid()
    old = search.SearchConfig(free_margin_cells=0)
    assert not any(_near(t, LOOP_TRUTH, c) for t, _ in search.PairSearch(a, b, old).hypotheses())
    assert any(_near(t, LOOP_TRUTH, c) for t, _ in search.PairSearch(a, b).hypotheses())
    res = api.merge_pair(a, b)
    assert res.accepted and _near(res.transform, LOOP_TRUTH, c, 1.0, 0.10), (res.reason, res.transform)


@pytest.mark.parametrize("offset", [(0.0, 0.0, 0.0), (0.12, -0.08, np.deg2rad(1.5))])
def test_an_earlier_alignment_is_found_again(offset):
    # an earlier exchange's alignment, a little off as earlier maps make it, is refined onto these maps
    a, b = _loop_maps()
    res = api.merge_pair(a, b, prior_hypotheses=[LOOP_TRUTH + np.array(offset)])
    assert res.accepted, res.reason
    rot, trans = tf.error(res.transform, LOOP_TRUTH, np.zeros(2))
    # the SLAM maps themselves are a few cm off each other at the true start poses
    assert np.rad2deg(rot) < 1.0 and trans < 0.10, (np.rad2deg(rot), trans, res.transform)


def test_a_prior_passes_the_same_checks(monkeypatch):
    # the ring's half-turn alias, as a merge without the wall-feature check accepts it
    a, b = _loop_maps()
    with monkeypatch.context() as m:
        m.setattr(contradiction, "MAX_FEATURES", 10**9)
        alias = api.merge_pair(a, b)
    assert alias.accepted
    res = api.merge_pair(a, b, prior_hypotheses=[alias.transform])
    assert not res.accepted and "wall features" in res.reason, res.reason


def test_merge_maps_passes_priors_per_pair():
    a, b = _loop_maps()
    assert not api.merge_maps([a, b], ["a", "b"]).transforms[1].accepted
    out = api.merge_maps([a, b], ["a", "b"], prior_pairs={(0, 1): LOOP_TRUTH})
    t = out.transforms[1]
    assert t.accepted
    rot, trans = tf.error(np.array([t.dx, t.dy, t.dyaw]), LOOP_TRUTH, np.zeros(2))
    assert np.rad2deg(rot) < 1.0 and trans < 0.10


@pytest.mark.parametrize("bad", [np.array([1.0, np.nan, 0.0]), np.array([1.0, 2.0])])
def test_bad_prior_hypothesis_is_refused(bad):
    a, b = _loop_maps()
    with pytest.raises(InputError, match="prior hypothesis"):
        api.merge_pair(a, b, prior_hypotheses=[bad])


@pytest.mark.parametrize("key", [(1, 0), (0, 2), (0,)])
def test_prior_for_a_pair_that_is_not_one_is_refused(key):
    a, b = _loop_maps()
    with pytest.raises(InputError, match="prior for pair"):
        api.merge_maps([a, b], prior_pairs={key: LOOP_TRUTH})


# --- `cslam merge --prior`: a run's or an earlier merge's transforms.json -------------


def _run_layout(tmp_path):
    """The loop maps laid out as `cslam run` writes them: robot_N/map.yaml."""
    from cslam.io.mapserver import save_map

    paths = []
    for name, m in zip(("robot_0", "robot_1"), _loop_maps()):
        (tmp_path / name).mkdir()
        paths.append(save_map(tmp_path / name / "map.yaml", m))
    return paths


def _transforms(tmp_path, entries):
    import json

    p = tmp_path / "prior.json"
    p.write_text(json.dumps(entries))
    return p


def _placed(name, t, accepted=True):
    return {"name": name, "dx": float(t[0]), "dy": float(t[1]), "dyaw": float(t[2]), "confidence": 0.9,
            "acceptance_index": 0.99, "accepted": accepted}


def test_merge_command_names_run_maps_by_folder_and_takes_a_prior(tmp_path):
    import json

    from cslam.cli import main

    paths = _run_layout(tmp_path)
    assert main(["merge", *map(str, paths), "--out", str(tmp_path / "plain")]) == 0
    plain = json.loads((tmp_path / "plain" / "transforms.json").read_text())
    assert [e["name"] for e in plain] == ["robot_0", "robot_1"] and not plain[1]["accepted"]
    # the reference placed away from the origin: the prior is the relative alignment
    ref = np.array([1.0, -2.0, 0.3])
    prior = _transforms(tmp_path, [_placed("robot_0", ref), _placed("robot_1", tf.compose(ref, LOOP_TRUTH))])
    assert main(["merge", *map(str, paths), "--prior", str(prior), "--out", str(tmp_path / "again")]) == 0
    again = json.loads((tmp_path / "again" / "transforms.json").read_text())
    assert again[1]["accepted"]
    rot, trans = tf.error(np.array([again[1][k] for k in ("dx", "dy", "dyaw")]), LOOP_TRUTH, np.zeros(2))
    assert np.rad2deg(rot) < 1.0 and trans < 0.10
    assert json.loads((tmp_path / "again" / "metrics.json").read_text())["prior_pairs"] == 1


def test_merge_command_prior_of_an_unaccepted_map_is_not_used(tmp_path):
    import json

    from cslam.cli import main

    paths = _run_layout(tmp_path)
    prior = _transforms(tmp_path, [_placed("robot_0", np.zeros(3)), _placed("robot_1", LOOP_TRUTH, accepted=False)])
    assert main(["merge", *map(str, paths), "--prior", str(prior), "--out", str(tmp_path / "o")]) == 0
    assert json.loads((tmp_path / "o" / "metrics.json").read_text())["prior_pairs"] == 0


@pytest.mark.parametrize(
    "content, message",
    [
        ("{not json", "not valid JSON"),
        ('{"name": "robot_0"}', "expected a list"),
        ('[{"name": "robot_0", "dx": 0, "dy": 0, "accepted": true}]', "entry 0 has no field 'dyaw'"),
        ('[{"name": "robot_0", "dx": "a", "dy": 0, "dyaw": 0, "accepted": true}]', "must be finite numbers"),
        ('[{"name": "robot_0", "dx": NaN, "dy": 0, "dyaw": 0, "accepted": true}]', "must be finite numbers"),
    ],
)
def test_merge_command_bad_prior_file_is_one_clear_error(tmp_path, capsys, content, message):
    from cslam.cli import main

    paths = _run_layout(tmp_path)
    bad = tmp_path / "bad.json"
    bad.write_text(content)
    assert main(["merge", *map(str, paths), "--prior", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and message in err, err
    assert not (tmp_path / "o").exists()  # refused before anything was written


@pytest.mark.parametrize("kind", ["missing", "folder"])
def test_merge_command_unreadable_prior_is_one_clear_error(tmp_path, capsys, kind):
    from cslam.cli import main

    paths = _run_layout(tmp_path)
    prior = tmp_path / "prior.json"
    if kind == "folder":
        prior.mkdir()
    assert main(["merge", *map(str, paths), "--prior", str(prior), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert str(prior) in err and ("no such file" in err or "cannot read" in err), err


def test_merge_command_refuses_names_that_repeat_both_ways(tmp_path):
    from cslam.cli import main
    from cslam.io.mapserver import save_map

    a, b = _loop_maps()
    for d in ("x/robot", "y/robot"):
        (tmp_path / d).mkdir(parents=True)
    pa, pb = save_map(tmp_path / "x/robot/map.yaml", a), save_map(tmp_path / "y/robot/map.yaml", b)
    assert main(["merge", str(pa), str(pb), "--out", str(tmp_path / "o")]) == 2
