"""PettingZoo's conventions on every world: metadata, render_mode, render(), close(), and actions
for robots that have left play (ignored, as PettingZoo's own parallel envs do)."""

import warnings

import numpy as np
import pytest

from iso_mj.config import ConfigError
from iso_mj.sim.render import RenderError
from iso_mj.worlds import make_env
from iso_mj.worlds.registry import WORLDS

WORLD_NAMES = sorted(WORLDS)


@pytest.mark.parametrize("world", WORLD_NAMES)
def test_render_returns_frames_that_follow_the_robots(world):
    env = make_env(world, n_agents=3, seed=0, render_mode="rgb_array")
    assert env.render_mode == "rgb_array"
    assert env.metadata["render_modes"] == ["rgb_array"]
    assert env.metadata["render_fps"] == pytest.approx(1.0 / (env.config.timestep * env.config.frame_skip))
    env.reset(seed=0)
    first = env.render()
    assert first.shape == (480, 480, 3) and first.dtype == np.uint8
    assert first.std() > 5.0  # a scene, not a blank buffer
    np.testing.assert_array_equal(env.render(), first)  # the same state draws the same frame
    for k, agent in enumerate(env.possible_agents):
        env.action_space(agent).seed(k)  # the same moves every run
    before = env.data.xpos[env.world.robot_body_ids].copy()
    for _ in range(8):
        if not env.agents:
            break
        env.step({a: env.action_space(a).sample() for a in env.agents})
    assert np.abs(env.data.xpos[env.world.robot_body_ids] - before).max() > 0.05  # they did move
    moved = env.render()
    assert moved.shape == first.shape
    assert (moved != first).any(axis=-1).sum() > 20  # ... and the frame shows it
    env.close()


def test_without_a_render_mode_render_warns_and_returns_none():
    env = make_env("navigation", n_agents=2)
    assert env.render_mode is None
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None


def test_an_unsupported_render_mode_is_a_clear_error():
    with pytest.raises(ConfigError, match=r"render_mode 'human' is not supported; allowed: None or one of \['rgb_array'\]"):
        make_env("navigation", n_agents=2, render_mode="human")
    spec = WORLDS["navigation"]
    with pytest.raises(RenderError, match="render size"):
        spec.env_class(make_env("navigation").config, render_mode="rgb_array", render_size=(0, 480))


def test_render_size_larger_than_the_models_buffer():
    spec = WORLDS["defense"]
    env = spec.env_class(make_env("defense", n_agents=2).config, render_mode="rgb_array", render_size=(600, 800))
    env.reset(seed=1)
    assert env.render().shape == (600, 800, 3)
    env.close()


def test_close_frees_the_renderer_and_may_be_called_twice():
    env = make_env("collection", n_agents=2, render_mode="rgb_array")
    env.reset(seed=0)
    env.render()
    assert env._renderer._renderer is not None
    env.close()
    assert env._renderer._renderer is None and env.agents == []
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env.close()  # nothing left to free: no error, no warning
    make_env("navigation", n_agents=2).close()  # never rendered: fine too
    env.reset(seed=0)
    assert env.render().shape == (480, 480, 3)  # a closed env that is reset draws again
    env.close()


def _until_one_left_play(env):
    """Step navigation's heuristic until a robot has reached its target while another is in play."""
    heuristic = WORLDS["navigation"].heuristic
    while len(env.agents) == env.n_agents:
        env.step(heuristic(env))
    assert 0 < len(env.agents) < env.n_agents
    return [a for a in env.possible_agents if a not in env.agents]


def test_actions_for_robots_out_of_play_are_ignored():
    env, twin = (make_env("navigation", n_agents=3, seed=0) for _ in range(2))
    for e in (env, twin):
        e.reset(seed=3)
        gone = _until_one_left_play(e)
    live = {a: 1 for a in env.agents}
    # Anything goes for a robot that has left: any value, even one outside its action space.
    env.step(live | {gone[0]: 99})
    twin.step(live)
    np.testing.assert_array_equal(env.data.qpos, twin.data.qpos)
    assert env.agents == twin.agents and env.step_count == twin.step_count


def test_unknown_names_missing_robots_and_bad_values_are_still_errors():
    env = make_env("navigation", n_agents=3, seed=0)
    env.reset(seed=3)
    gone = _until_one_left_play(env)
    qpos, live = env.data.qpos.copy(), {a: 1 for a in env.agents}
    with pytest.raises(ValueError, match=r"unknown: \['robot_9'\]"):
        env.step(live | {gone[0]: 0, "robot_9": 0})
    with pytest.raises(ValueError, match=rf"missing: \['{env.agents[0]}'\]"):
        env.step({a: 1 for a in env.possible_agents if a != env.agents[0]})
    with pytest.raises(ValueError, match=rf"action for agent '{env.agents[0]}' is 7"):
        env.step(live | {env.agents[0]: 7, gone[0]: 0})
    np.testing.assert_array_equal(env.data.qpos, qpos)  # nothing moved


@pytest.mark.parametrize("world", WORLD_NAMES)
def test_pettingzoos_own_checks_pass(world):
    """PettingZoo's parallel API test, and its render loop (through the AEC conversion) in
    rgb_array mode. (Its `render_test` itself first makes the env with render_mode="human",
    which needs a display; these worlds render off-screen only, so "human" is refused.)"""
    from pettingzoo.test import parallel_api_test
    from pettingzoo.test.render_test import collect_render_results
    from pettingzoo.utils import parallel_to_aec

    parallel_api_test(make_env(world, n_agents=3, max_steps=30), num_cycles=40)
    env = make_env(world, n_agents=3, max_steps=30, render_mode="rgb_array")
    frames = collect_render_results(parallel_to_aec(env))
    assert all(f.shape == (480, 480, 3) and f.dtype == np.uint8 for f in frames)
    assert any((f != frames[0]).any() for f in frames[1:])
    env.close()
