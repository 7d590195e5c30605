"""navigation_v0: PettingZoo conformance, physics, rewards, determinism, bad input."""

import gymnasium
import mujoco
import numpy as np
import pytest

from iso_mj import make_env
from iso_mj.config import ConfigError
from iso_mj.worlds.navigation.heuristic import navigation_heuristic
from iso_mj.experiment.evaluation import run_episodes


def test_make_env_exposes_model_data_and_frame_skip():
    env = make_env("navigation", n_agents=8, seed=0)
    assert env.name == "navigation_v0"
    assert isinstance(env.model, mujoco.MjModel) and isinstance(env.data, mujoco.MjData)
    assert env.frame_skip == env.config.frame_skip >= 1
    assert env.possible_agents == [f"robot_{i}" for i in range(8)]
    assert env.intents == ("Navigate", "Avoid", "Wait", "Replan")


# Names, determinism and spaces of every world: tests/test_worlds.py.


def test_two_actuators_and_two_sensors_per_robot():
    m = make_env("navigation", n_agents=4).model
    assert m.nu == 2 * 4 and m.nsensor == 2 * 4


def test_different_seeds_place_robots_targets_and_obstacles_differently():
    env = make_env("navigation", n_agents=4)
    env.reset(seed=1)
    first = env.positions.copy(), env.goals.copy(), env.obstacle_positions.copy()
    env.reset(seed=2)
    assert not np.allclose(first[0], env.positions)
    assert not np.allclose(first[1], env.goals)
    assert not np.allclose(first[2], env.obstacle_positions)


def test_head_on_collision_gives_minus_five_and_a_contact_pair():
    env = make_env("navigation", n_agents=2, n_obstacles=0)
    env.reset(seed=0)
    env.set_layout(starts=[[-1.0, 0.0], [1.0, 0.0]], goals=[[8.0, 8.0], [-8.0, -8.0]])
    got_pair = False
    for _ in range(10):
        _, rewards, _, _, infos = env.step({"robot_0": 1, "robot_1": 2})  # +x and -x: towards each other
        pairs = env.world.contacts().robot_robot()
        got_pair |= any((p == [0, 1]).all() for p in pairs)
        if infos["robot_0"]["collisions"]:
            assert rewards["robot_0"] == pytest.approx(-5.0 - 0.1)
            assert rewards["robot_1"] == pytest.approx(-5.0 - 0.1)
            break
    else:
        pytest.fail("the robots never collided")
    assert got_pair
    # Pressing on keeps the contact: no second penalty for the same collision.
    _, rewards, _, _, _ = env.step({"robot_0": 1, "robot_1": 2})
    assert rewards["robot_0"] == pytest.approx(-0.1)
    assert env.episode_stats["collisions"] == 1.0


def test_reaching_the_target_pays_ten_and_takes_the_robot_out_of_play():
    env = make_env("navigation", n_agents=2, n_obstacles=0)
    env.reset(seed=0)
    env.set_layout(starts=[[0.0, 0.0], [5.0, 5.0]], goals=[[1.0, 0.0], [-5.0, -5.0]])
    for _ in range(10):
        _, rewards, terminations, _, _ = env.step({a: (1 if a == "robot_0" else 0) for a in env.agents})
        if terminations["robot_0"]:
            assert rewards["robot_0"] == pytest.approx(10.0 - 0.1)
            break
    assert env.agents == ["robot_1"]
    assert env.reached.tolist() == [True, False]


def test_progress_shaping_pays_reward_progress_times_progress():
    env = make_env("navigation", n_agents=2, n_obstacles=0, reward_progress=2.0)
    env.reset(seed=0)
    env.set_layout(starts=[[0.0, 0.0], [5.0, 5.0]], goals=[[6.0, 0.0], [-5.0, 5.0]])
    before = np.linalg.norm(env.goals - env.positions, axis=1)
    _, rewards, _, _, _ = env.step({"robot_0": 1, "robot_1": 0})  # robot_0 heads for its target
    progress = before - np.linalg.norm(env.goals - env.positions, axis=1)
    assert progress[0] > 0.05
    assert rewards["robot_0"] == pytest.approx(-0.1 + 2.0 * progress[0])
    assert rewards["robot_1"] == pytest.approx(-0.1 + 2.0 * progress[1])
    assert make_env("navigation", n_agents=2).config.reward_progress == 0.0  # off by default


def test_infos_carry_what_a_labeller_needs():
    env = make_env("navigation", n_agents=3)
    _, infos = env.reset(seed=0)
    info = infos["robot_1"]
    for key in ("position", "velocity", "goal", "nearest_distance"):
        assert key in info
    np.testing.assert_allclose(info["position"], env.positions[1])
    expected = min(np.linalg.norm(env.positions[1] - env.positions[j]) for j in (0, 2))
    assert info["nearest_distance"] == pytest.approx(expected)


def test_heuristic_reaches_tsr_of_at_least_point_eight_at_n4():
    env = make_env("navigation", n_agents=4)
    summary = run_episodes(env, navigation_heuristic, episodes=10, seed=1000)
    assert summary.tsr >= 0.8, summary.successes


def _snapshot(env):
    return env.data.qpos.copy(), env.data.qvel.copy(), env.data.time, env.step_count, list(env.agents)


@pytest.mark.parametrize(
    "bad, culprit",
    [
        ({"robot_0": 5}, "robot_0"),
        ({"robot_1": -1}, "robot_1"),
        ({"robot_2": float("nan")}, "robot_2"),
        ({"robot_0": 1.0}, "robot_0"),
        ({"robot_1": "up"}, "robot_1"),
        ({"robot_2": np.array([1, 2])}, "robot_2"),
    ],
)
def test_bad_actions_raise_naming_agent_and_space_and_leave_world_untouched(bad, culprit):
    env = make_env("navigation", n_agents=3)
    env.reset(seed=0)
    env.step({a: 1 for a in env.agents})
    before = _snapshot(env)
    actions = {a: 0 for a in env.agents} | bad
    with pytest.raises(ValueError, match=culprit) as info:
        env.step(actions)
    assert "Discrete(5)" in str(info.value)
    after = _snapshot(env)
    np.testing.assert_array_equal(before[0], after[0])
    np.testing.assert_array_equal(before[1], after[1])
    assert before[2:] == after[2:]


def test_numpy_integer_actions_are_accepted():
    env = make_env("navigation", n_agents=2)
    env.reset(seed=0)
    env.step({"robot_0": np.int64(1), "robot_1": np.array(3)})
    assert env.step_count == 1


@pytest.mark.parametrize(
    "overrides, field",
    [({"n_agents": 0}, "n_agents"), ({"bogus": 1}, "bogus"), ({"timestep": -1.0}, "timestep"),
     ({"obstacle_radius": [0.9, 0.1]}, "obstacle_radius")],
)
def test_bad_config_names_the_field(overrides, field):
    with pytest.raises(ConfigError, match=field):
        make_env("navigation", **overrides)


def test_unknown_world_lists_the_known_ones():
    with pytest.raises(ConfigError, match="navigation"):
        make_env("moon")


def test_crowded_arena_is_a_clear_error():
    with pytest.raises(ValueError, match="arena"):
        make_env("navigation", n_agents=200, arena_size=4.0).reset(seed=0)


def test_action_space_is_discrete_five():
    env = make_env("navigation", n_agents=2)
    assert env.action_space("robot_0") == gymnasium.spaces.Discrete(5)
