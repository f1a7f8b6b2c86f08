"""Reusable conformance checks for our PettingZoo parallel envs.

PettingZoo's `parallel_api_test` checks the API shape and its seed test stops
after one step; these go further: every observation of every agent lies in its
space at every step, two envs with one seed give identical rollouts over many
steps, and spaces are cached objects. Each check raises AssertionError with a
message that names the agent, the step and the key.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np
from gymnasium.utils.env_checker import data_equivalence


def _policy_actions(env, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Random in-space actions from our own generator (not the spaces' RNG)."""
    actions = {}
    for agent in env.agents:
        space = env.action_space(agent)
        actions[agent] = rng.uniform(space.low, space.high).astype(space.dtype)
    return actions


def check_spaces_are_cached(env) -> None:
    """`observation_space(a)` / `action_space(a)` return the same object each call.

    Raises:
        AssertionError: naming the agent whose space is rebuilt.
    """
    for agent in env.possible_agents:
        assert env.observation_space(agent) is env.observation_space(agent), f"{agent}: observation_space not cached"
        assert env.action_space(agent) is env.action_space(agent), f"{agent}: action_space not cached"


def _check_obs(env, obs: dict[str, Any], step: int) -> None:
    for agent in env.agents:
        assert agent in obs, f"step {step}: live agent {agent} has no observation"
    for agent, o in obs.items():
        space = env.observation_space(agent)
        if space.contains(o):
            continue
        # Find the offending key for a useful message.
        detail = ""
        if isinstance(o, dict) and hasattr(space, "spaces"):
            for key, sub in space.spaces.items():
                if key not in o:
                    detail = f"key {key!r} missing"
                    break
                if not sub.contains(o[key]):
                    v = np.asarray(o[key])
                    detail = (f"key {key!r}: shape {v.shape} dtype {v.dtype} "
                              f"min {np.nanmin(v) if v.size else None} max {np.nanmax(v) if v.size else None}, space {sub}")
                    break
        raise AssertionError(f"step {step}: observation of {agent} not in its space: {detail}")


def check_observations_in_spaces(env, steps: int = 50, seed: int = 0) -> int:
    """Every observation of every agent is in its space after reset and each step.

    Args:
        env: a ParallelEnv (reset here).
        steps: steps to run (fewer if all agents finish).
        seed: reset seed; actions come from a generator seeded with it.

    Returns:
        The number of steps run.

    Raises:
        AssertionError: naming step, agent and key.
    """
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    _check_obs(env, obs, 0)
    n = 0
    for n in range(1, steps + 1):
        if not env.agents:
            return n - 1
        obs, _, _, _, _ = env.step(_policy_actions(env, rng))
        _check_obs(env, obs, n)
    return n


def _rollout(env, seed: int, steps: int, action_seed: int) -> list[tuple]:
    """Env outputs under one fixed action sequence (actions do not depend on `seed`)."""
    rng = np.random.default_rng(action_seed)
    obs, infos = env.reset(seed=seed)
    trace = [(obs, infos)]
    for _ in range(steps):
        if not env.agents:
            break
        trace.append(env.step(_policy_actions(env, rng)))
    return trace


def check_seed_determinism(make_env: Callable[[], Any], seed: int = 0, steps: int = 100, *,
                           action_seed: int = 12345, require_seed_effect: bool = True) -> None:
    """Two envs reset with one seed give identical rollouts for `steps` steps.

    Both runs get the same random action sequence. Observations, rewards,
    terminations, truncations and infos are compared at every step with
    `gymnasium.utils.env_checker.data_equivalence`. With `require_seed_effect`,
    a third run with another seed and the same actions must differ, so the
    check cannot pass on an env that ignores its seed (turn it off for an env
    with no randomness, e.g. noise-free sensor and odometry).

    Args:
        make_env: builds a fresh env.
        seed: the shared seed.
        steps: steps per rollout.
        action_seed: seed of the action sequence.
        require_seed_effect: also demand that seed + 1 changes the rollout.

    Raises:
        AssertionError: at the first step that differs, or if another seed gives the same rollout.
    """
    env_a, env_b = make_env(), make_env()
    try:
        trace_a = _rollout(env_a, seed, steps, action_seed)
        trace_b = _rollout(env_b, seed, steps, action_seed)
        assert len(trace_a) == len(trace_b), f"rollout lengths differ: {len(trace_a)} vs {len(trace_b)}"
        for k, (a, b) in enumerate(zip(trace_a, trace_b)):
            assert data_equivalence(a, b), f"rollouts with seed {seed} differ at step {k}"
        if require_seed_effect:
            trace_c = _rollout(env_b, seed + 1, min(steps, 5), action_seed)
            same = all(data_equivalence(a, c) for a, c in zip(trace_a, trace_c))
            assert not same, f"seeds {seed} and {seed + 1} gave identical rollouts: the seed is ignored"
    finally:
        for env in (env_a, env_b):
            env.close()
