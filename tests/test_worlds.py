"""What every world owes: PettingZoo conformance, names, finite observations inside their
spaces, determinism and valid intention labels. One parametrised suite over the registry
(as dm_control's suite_test does), so a new world is covered the day it is registered;
each world's own file tests its physics and rewards."""

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

from iso_mj import make_env
from iso_mj.worlds import WORLDS

# (world, n): n = 1 and the paper's smallest team of every registered world, plus
# navigation's n = 10 of issue 2.
CASES = sorted({(w, n) for w, spec in WORLDS.items() for n in (1, *spec.team_sizes[:1])} | {("navigation", 10)})


@pytest.mark.parametrize("world, n", CASES)
def test_pettingzoo_parallel_api(world, n):
    parallel_api_test(make_env(world, n_agents=n, max_steps=50), num_cycles=60)


@pytest.mark.parametrize("world, n", CASES)
def test_pettingzoo_seed_determinism(world, n):
    parallel_seed_test(lambda: make_env(world, n_agents=n, max_steps=40), num_cycles=40)


@pytest.mark.parametrize("world", sorted(WORLDS))
def test_every_model_element_has_a_unique_name(world):
    m = make_env(world, n_agents=3).model
    for kind, count in (("body", m.nbody), ("geom", m.ngeom), ("joint", m.njnt), ("actuator", m.nu),
                        ("site", m.nsite), ("sensor", m.nsensor), ("equality", m.neq)):
        names = [getattr(m, kind)(i).name for i in range(count)]
        assert all(names), f"unnamed {kind}: {names}"
        assert len(set(names)) == len(names), f"duplicate {kind} names"


def _random_rollout(env, seed: int, steps: int):
    """Observations, states and labels of a seeded random rollout (restarting when it ends)."""
    obs, infos = env.reset(seed=seed)
    for i, agent in enumerate(env.possible_agents):
        env.action_space(agent).seed(seed + i)
    frames = []
    for _ in range(steps):
        frames.append((obs, env.state(), infos))
        if not env.agents:
            obs, infos = env.reset()
            continue
        obs, _, _, _, infos = env.step({a: env.action_space(a).sample() for a in env.agents})
    return frames


@pytest.mark.parametrize("world, n", [c for c in CASES if c[1] > 1])
def test_observations_state_and_labels_are_finite_and_valid(world, n):
    env = make_env(world, n_agents=n)
    for obs, state, infos in _random_rollout(env, seed=0, steps=50):
        for agent, o in obs.items():
            assert np.isfinite(o).all() and env.observation_space(agent).contains(o), agent
        assert state.shape == env.state_space.shape and env.state_space.contains(state)
        for agent in obs:
            assert 0 <= infos[agent]["intent"] < len(env.intents), (agent, infos[agent])


@pytest.mark.parametrize("world", sorted(WORLDS))
def test_same_seed_same_trajectory_different_seed_different_start(world):
    def states(seed):
        return np.array([state for _, state, _ in _random_rollout(make_env(world, n_agents=4), seed, 30)])

    np.testing.assert_array_equal(states(3), states(3))
    assert not np.allclose(states(3)[0], states(4)[0])


def _snapshot(env):
    d = env.data
    arrays = (d.qpos.copy(), d.qvel.copy(), d.ctrl.copy(), d.eq_active.copy(), d.mocap_pos.copy())
    return arrays, (d.time, env.step_count, list(env.agents))


@pytest.mark.parametrize("world", sorted(WORLDS))
def test_unknown_or_missing_agents_and_non_dicts_raise_and_leave_the_world_untouched(world):
    env = make_env(world, n_agents=2)
    env.reset(seed=0)
    good = {a: env.action_space(a).sample() for a in env.agents}
    env.step(good)
    before = _snapshot(env)
    with pytest.raises(ValueError, match="robot_7"):
        env.step(good | {"robot_7": good["robot_0"]})
    with pytest.raises(ValueError, match=r"missing: \['robot_1'\]"):
        env.step({"robot_0": good["robot_0"]})
    with pytest.raises(ValueError, match="dict"):
        env.step(list(good.values()))
    after = _snapshot(env)
    for x, y in zip(before[0], after[0]):
        np.testing.assert_array_equal(x, y)
    assert before[1] == after[1]
