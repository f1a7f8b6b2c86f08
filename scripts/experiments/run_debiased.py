"""`cslam run` with every scan replaced by the simulator's debiased ranges.

The debiased range is the true range plus the same random part and mixed
pixels the raw reading has, without the unit's systematic bias
(`sim.lds.ScanResult.debiased_m`). SLAM on it is the floor a perfect bias
correction would reach, so an ANN run next to it shows what the ANN leaves
(EXPERIMENTS.md, "The ANN against the debiased floor in SLAM"). Every option is
`cslam run`'s; `--no-ann` is the one that makes sense here:

    NUMBA_NUM_THREADS=1 python scripts/experiments/run_debiased.py --world loop --robots 2 \
        --particles 30 --fast --local-workers --quiet --no-checkpoint --seed 0 --no-ann \
        --out runs/ann_floor/loop_deb_s0
"""

from __future__ import annotations

import sys

import numpy as np


def debiased_observations(obs: dict, infos: dict, max_range_m: float) -> dict:
    """`obs` with each agent's scan replaced by its debiased ranges where the raw
    scan has a return (no-returns stay 0.0, as the driver reports them).

    Raises:
        KeyError: infos without `debiased_m` (the env needs `debug_truth=True`).
    """
    out = {}
    for agent, o in obs.items():
        raw = np.asarray(o["scan"])
        deb = np.asarray(infos[agent]["debiased_m"], dtype=np.float32)
        ok = (raw > 0) & np.isfinite(deb) & (deb > 0) & (deb <= max_range_m)
        out[agent] = {**o, "scan": np.where(ok, deb, np.float32(0.0)).astype(np.float32)}
    return out


def install() -> None:
    """Make `sim.env.parallel_env` build envs that report truth and hand out
    debiased scans from `step` (all `cslam run` reads; `reset`'s scans are not used)."""
    import sim.env as env_module

    original_env = env_module.parallel_env
    original_step = env_module.CslamParallelEnv.step

    def step(self, actions):
        obs, rewards, terms, truncs, infos = original_step(self, actions)
        if self.cfg["debug_truth"] and getattr(self, "debiased_scans", False):
            obs = debiased_observations(obs, infos, float(self.sensor_profile.max_range_m))
        return obs, rewards, terms, truncs, infos

    def parallel_env(*args, **kwargs):
        env = original_env(*args, **{**kwargs, "debug_truth": True})
        env.debiased_scans = True
        return env

    env_module.CslamParallelEnv.step = step
    env_module.parallel_env = parallel_env


def main(argv: list[str] | None = None) -> int:
    install()
    from cslam.cli import main as cli_main

    return cli_main(["run", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
