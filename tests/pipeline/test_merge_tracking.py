"""The pipeline tries every pair's last accepted alignment again at each later map exchange."""

import numpy as np

from cslam.merge import api
from cslam.runner import RunConfig, simulate


def test_later_merges_get_the_last_accepted_alignment(monkeypatch):
    calls = []
    real = api.merge_maps

    def recording(grids, names, **kw):
        out = real(grids, names, **kw)
        calls.append((list(names), dict(kw.get("prior_pairs") or {}), out))
        return out

    monkeypatch.setattr(api, "merge_maps", recording)
    cfg = RunConfig(world="lab", robots=2, particles=10, ann="none", kinematic=True, merge_every_s=5.0, seed=5,
                    steps=150, workers="local")
    simulate(cfg, progress=False)
    assert len(calls) >= 4
    last = None  # the pair's latest accepted transform before each call
    n_with_prior = 0
    for names, priors, out in calls:
        assert names == ["robot_0", "robot_1"]
        if last is None:
            assert priors == {}
        else:
            assert set(priors) == {(0, 1)}
            np.testing.assert_array_equal(priors[(0, 1)], last)
            n_with_prior += 1
        pair = out.pairs[(0, 1)]
        if pair.accepted:
            last = np.array(pair.transform)
    # the run accepts a merge early enough for later exchanges to carry it
    assert n_with_prior >= 2
