"""`scripts/experiments/run_debiased.py`: SLAM's floor for a bias correction (EXPERIMENTS.md)."""

import numpy as np

import sim.env as env_module
from tests.scripts_util import load_script


def _module():
    return load_script("scripts/experiments/run_debiased.py")


def _drive(env, steps=3):
    obs, infos = env.reset(seed=0)
    for _ in range(steps):
        obs, _r, _te, _tr, infos = env.step({a: np.array([0.1, 0.2], np.float32) for a in env.agents})
    return obs, infos


def test_scans_become_the_debiased_ranges_where_the_laser_returned():
    mod = _module()
    env = env_module.parallel_env(world="lab", num_robots=1, seed=0, kinematic=True, debug_truth=True)
    try:
        obs, infos = _drive(env)
        (agent,) = obs
        raw = obs[agent]["scan"]
        out = mod.debiased_observations(obs, infos, max_range_m=3.5)[agent]["scan"]
    finally:
        env.close()
    deb = infos[agent]["debiased_m"]
    hit = raw > 0
    assert hit.sum() > 100 and (~hit).any()
    np.testing.assert_array_equal(out[hit], deb[hit].astype(np.float32))
    assert (out[~hit] == 0.0).all()  # no-returns stay no-returns
    # the unit's bias is what goes: the raw returns differ from these by millimetres
    assert 0.0005 < np.abs(raw[hit] - out[hit]).mean() < 0.05
    assert out.dtype == np.float32


def test_installed_env_hands_out_debiased_scans(monkeypatch):
    # the script patches sim.env for its process; restore it after this test
    monkeypatch.setattr(env_module, "parallel_env", env_module.parallel_env)
    monkeypatch.setattr(env_module.CslamParallelEnv, "step", env_module.CslamParallelEnv.step)
    _module().install()
    env = env_module.parallel_env(world="lab", num_robots=1, seed=0, kinematic=True)
    try:
        obs, infos = _drive(env)
    finally:
        env.close()
    (agent,) = obs
    hit = obs[agent]["scan"] > 0
    np.testing.assert_array_equal(obs[agent]["scan"][hit], infos[agent]["debiased_m"][hit])
