"""The pipeline tries every pair's alignments again at each later map exchange, and fuses
an alignment only once two exchanges in a row have accepted it (`merge.confirm`)."""

import numpy as np

from cslam.merge import api
from cslam.merge.confirm import HELD
from cslam.runner import RunConfig, simulate


def _run(monkeypatch, **kw):
    calls = []
    real = api.merge_maps

    def recording(grids, names, **kwargs):
        out = real(grids, names, **kwargs)
        calls.append((list(names), dict(kwargs.get("prior_pairs") or {}), out))
        return out

    monkeypatch.setattr(api, "merge_maps", recording)
    cfg = RunConfig(world="lab", robots=2, particles=10, ann="none", kinematic=True, merge_every_s=5.0, seed=5,
                    steps=150, workers="local", **kw)
    simulate(cfg, progress=False)
    return calls


def test_later_merges_get_the_fused_and_held_alignments(monkeypatch):
    calls = _run(monkeypatch)
    assert len(calls) >= 4
    fused = held = None  # the pair's alignments before each call
    kinds = []
    for names, priors, out in calls:
        assert names == ["robot_0", "robot_1"]
        expected = [t for t in (fused, held) if t is not None]
        if not expected:
            assert priors == {}
        else:
            assert set(priors) == {(0, 1)}
            np.testing.assert_array_equal(priors[(0, 1)], np.array(expected))
        pair = out.pairs[(0, 1)]
        robot_1 = out.transforms[1]
        if pair.accepted:
            assert held is not None or fused is not None, "a first acceptance was fused without being held"
            fused, held = np.array(pair.transform), None
            kinds.append("fused")
            assert robot_1.accepted
        elif pair.reason.startswith(HELD):
            held = np.array(pair.transform)
            kinds.append("held")
            assert not robot_1.accepted and (robot_1.dx, robot_1.dy, robot_1.dyaw) == (0.0, 0.0, 0.0)
        else:
            held = None
            kinds.append("refused")
    # the run holds its first acceptance once, then fuses it at later exchanges
    first = kinds.index("fused")
    assert kinds[first - 1] == "held" and "held" not in kinds[:first - 1]
    assert kinds.count("fused") >= 2


def test_confirm_1_fuses_at_the_first_acceptance(monkeypatch):
    calls = _run(monkeypatch, merge_confirm=1)
    reasons = [out.pairs[(0, 1)].reason for _, _, out in calls]
    assert not any(r.startswith(HELD) for r in reasons)
    assert "accepted" in reasons
