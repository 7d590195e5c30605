"""Past the paper's team sizes: the 100-robot presets (arena side 2.5 n, paper Table 11)
build, reset and step, and their contacts still count (a collision in navigation, an
interception in defense, with the other 98 robots spread over a 250 m arena)."""

from __future__ import annotations

import numpy as np
import pytest

from iso_mj import make_env


@pytest.fixture(scope="module", params=["navigation-n100", "defense-n100"])
def big_env(request):
    env = make_env(request.param, seed=0)
    yield env
    env.close()


def test_the_presets_are_the_paper_rule(big_env):
    assert big_env.n_agents == 100
    assert big_env.config.arena_size == pytest.approx(2.5 * 100)


def test_a_hundred_robots_step_with_labels(big_env):
    env = big_env
    obs, infos = env.reset(seed=1)
    assert len(obs) == 100 and all(np.isfinite(o).all() for o in obs.values())
    for _ in range(5):
        actions = {a: env.action_space(a).sample() for a in env.agents}
        obs, rewards, terms, truncs, infos = env.step(actions)
        assert len(rewards) == len(env.agents) or any(terms.values())
    intents = {info["intent"] for info in infos.values()}
    assert intents <= set(range(len(env.intents))) and intents, intents
    assert env.state().shape == env.state_space.shape


def test_contacts_count_at_a_hundred_robots(big_env):
    env = big_env
    env.reset(seed=2)
    n = env.n_agents
    # Robots on a grid 5 m apart, far from one another; robot 0 and robot 1 (or defender 0
    # and intruder 0) start 0.6 m apart, centre to centre, driving together.
    grid = np.stack(np.meshgrid(np.arange(10), np.arange(10)), -1).reshape(-1, 2)[:n] * 5.0 - 60.0
    if env.world_name == "navigation":
        starts = grid.copy()
        starts[1] = starts[0] + (0.6, 0.0)
        env.set_layout(starts, goals=grid + 100.0)
        actions = {a: 0 for a in env.agents}
        actions["robot_0"], actions["robot_1"] = 1, 2  # +x and -x: head on
        collisions = 0.0
        for _ in range(3):
            env.step(actions)
            collisions = env.episode_stats["collisions"]
        assert collisions >= 1.0
    else:
        env.set_layout(grid, intruders=grid[:1] + (0.6, 0.0))
        actions = {a: np.zeros(2, np.float32) for a in env.agents}
        actions["robot_0"] = np.array([1.0, 0.0], np.float32)
        for _ in range(5):
            env.step(actions)
            if env.episode_stats["interceptions"]:
                break
        assert env.episode_stats["interceptions"] == 1.0
