"""defense_v0: PettingZoo conformance, physics, interceptions and rewards, determinism, bad input."""

import gymnasium
import mujoco
import numpy as np
import pytest

from iso_mj import make_env
from iso_mj.config import ConfigError
from iso_mj.worlds.defense.heuristic import defense_heuristic
from iso_mj.worlds.scripted import heuristic_for
from iso_mj.experiment.evaluation import run_episodes
from iso_mj.sim import KIND_INTRUDER, KIND_ROBOT

BOX = "Box(-1.0, 1.0, (2,), float32)"


def still(env):
    return {a: np.zeros(2, dtype=np.float32) for a in env.agents}


def test_make_env_exposes_model_data_spaces_and_intents():
    env = make_env("defense", n_agents=8, seed=0)
    assert env.name == "defense_v0"
    assert isinstance(env.model, mujoco.MjModel) and isinstance(env.data, mujoco.MjData)
    assert env.possible_agents == [f"robot_{i}" for i in range(8)]
    assert env.intents == ("Intercept", "Patrol", "Support", "Retreat", "Hold")
    assert env.action_space("robot_0") == gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)
    assert env.state_space.shape == (8 * 8 + 4 * 5,)  # the paper's R^(8n + 4m)
    assert env.config.arena_size == 25.0 and env.config.n_intruders == 5


def test_everyone_is_force_driven_and_intruders_are_their_own_kind():
    env = make_env("defense", n_agents=4, n_intruders=3)
    m = env.model
    assert m.nu == 2 * (4 + 3)
    assert [m.actuator(i).trntype for i in range(m.nu)] == [mujoco.mjtTrn.mjTRN_JOINT] * m.nu
    assert all(m.actuator(i).gaintype == mujoco.mjtGain.mjGAIN_FIXED for i in range(m.nu))  # motors
    intruders = [m.geom(f"intruder_{j}/shell").id for j in range(3)]
    assert (env.world.geom_kind[intruders] == KIND_INTRUDER).all()
    assert (env.world.geom_kind[[m.geom(f"robot_{i}/shell").id for i in range(4)]] == KIND_ROBOT).all()


def test_observation_dimension_does_not_depend_on_n():
    dims = {make_env("defense", n_agents=n).observation_space("robot_0").shape for n in (1, 8, 15)}
    assert len(dims) == 1


def test_different_seeds_place_defenders_and_intruders_differently():
    env = make_env("defense", n_agents=4)
    env.reset(seed=1)
    first = env.positions.copy(), env.intruder_positions.copy()
    env.reset(seed=2)
    assert not np.allclose(first[0], env.positions)
    assert not np.allclose(first[1], env.intruder_positions)


def test_spawn_defenders_near_base_intruders_on_the_edge():
    env = make_env("defense", n_agents=15)
    for seed in range(3):
        env.reset(seed=seed)
        radius = np.linalg.norm(env.positions, axis=1)
        assert (radius <= env.config.spawn_radius).all() and (radius > env.config.base_radius).all()
        edge = np.abs(env.intruder_positions).max(axis=1)
        np.testing.assert_allclose(edge, env.config.arena_size / 2 - 0.5)


def _expected_observation(env, i):
    """The spec table's observation of defender i, computed the slow way."""
    cfg = env.config
    half, size, vmax, vi = cfg.arena_size / 2, cfg.arena_size, cfg.max_speed, cfg.intruder_speed
    K, M = cfg.n_intruders_observed, cfg.n_neighbours
    p, v = env.positions[i], env.velocities[i]
    out = [p / half, v / vmax, -p / half, -v / vmax]
    slots, flags = [], []
    active = np.flatnonzero(env.active)
    order = active[np.argsort(np.linalg.norm(env.intruder_positions[active] - p, axis=1))]
    for s in range(K):
        if s < len(order):
            j = order[s]
            slots += [(env.intruder_positions[j] - p) / size, (env.intruder_velocities[j] - v) / (vmax + vi)]
            flags.append(1.0)
        else:
            slots += [np.zeros(2), np.zeros(2)]
            flags.append(0.0)
    others = [j for j in range(env.n_agents) if j != i]
    others.sort(key=lambda j: np.linalg.norm(env.positions[j] - p))
    for s in range(M):
        if s < len(others):
            j = others[s]
            slots += [(env.positions[j] - p) / size, (env.velocities[j] - v) / (2 * vmax)]
            flags.append(1.0)
        else:
            slots += [np.zeros(2), np.zeros(2)]
            flags.append(0.0)
    return np.clip(np.concatenate(out + slots + [np.array(flags)]), -2, 2)


@pytest.mark.parametrize("n, m", [(1, 1), (3, 5), (8, 5)])
def test_observations_match_the_spec_table(n, m):
    env = make_env("defense", n_agents=n, n_intruders=m, seed=0)
    obs, _ = env.reset(seed=4)
    rng = np.random.default_rng(0)
    for step in range(30):
        for i, agent in enumerate(env.agents):
            np.testing.assert_allclose(obs[agent], _expected_observation(env, i), rtol=1e-5, atol=1e-6)
        if not env.agents:
            break
        obs, *_ = env.step(defense_heuristic(env) if step % 2 else {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})
        if not env.agents:
            break


def test_infos_carry_what_a_labeller_needs():
    env = make_env("defense", n_agents=3)
    _, infos = env.reset(seed=0)
    env.step(still(env))
    _, _, _, _, infos = env.step({a: np.array([0.5, -0.5], np.float32) for a in env.agents})
    info = infos["robot_1"]
    np.testing.assert_allclose(info["position"], env.positions[1])
    np.testing.assert_allclose(info["velocity"], env.velocities[1])
    assert info["base_distance"] == pytest.approx(np.linalg.norm(env.positions[1]))
    gaps = np.linalg.norm(env.intruder_positions - env.positions[1], axis=1)
    j = int(np.argmin(gaps))
    assert info["nearest_intruder_distance"] == pytest.approx(gaps[j])
    np.testing.assert_allclose(info["nearest_intruder"], env.intruder_positions[j] - env.positions[1])
    np.testing.assert_allclose(info["nearest_intruder_velocity"], env.intruder_velocities[j] - env.velocities[1])
    expected = min(np.linalg.norm(env.positions[1] - env.positions[k]) for k in (0, 2))
    assert info["nearest_distance"] == pytest.approx(expected)
    assert info["interceptions"] == 0 and info["intruders_left"] == 5


def test_a_unit_force_command_settles_at_max_speed():
    env = make_env("defense", n_agents=1, n_intruders=1)
    env.reset(seed=0)
    env.set_layout([[-10.0, 0.0]], [[0.0, 11.0]])
    for _ in range(20):  # 2 s: eight time constants
        env.step({"robot_0": np.array([1.0, 0.0], np.float32)})
    assert env.velocities[0, 0] == pytest.approx(env.config.max_speed, rel=0.01)
    assert abs(env.velocities[0, 1]) < 1e-6


def test_driving_into_an_intruder_intercepts_it_pays_eight_and_parks_it():
    env = make_env("defense", n_agents=2, n_intruders=2, dodge_gain=0.0)
    env.reset(seed=0)
    env.set_layout([[5.0, 0.0], [-8.0, -8.0]], [[9.0, 0.0], [0.0, -11.0]])
    for _ in range(30):
        _, rewards, terms, _, infos = env.step({"robot_0": np.array([1.0, 0.0], np.float32), "robot_1": np.zeros(2, np.float32)})
        if infos["robot_0"]["interceptions"]:
            break
    else:
        pytest.fail("the defender never intercepted the intruder")
    # The interception is a MuJoCo contact between the two geoms, still in data.contact.
    geoms = {tuple(sorted(g)) for g in env.data.contact.geom.tolist()}
    assert tuple(sorted((env.model.geom("robot_0/shell").id, env.model.geom("intruder_0/shell").id))) in geoms
    assert rewards["robot_0"] == pytest.approx(8.0 + env.config.reward_area)
    assert rewards["robot_1"] == pytest.approx(env.config.reward_area)  # not near it: no support
    assert env.active.tolist() == [False, True]
    assert np.linalg.norm(env.intruder_positions[0]) > 5 * env.config.arena_size  # parked far outside
    assert not terms["robot_0"] and env.agents == ["robot_0", "robot_1"]
    assert env.episode_stats["interceptions"] == 1.0
    assert infos["robot_0"]["intruders_left"] == 1
    # Out of play: at rest, no command, never touched again, not observed.
    for _ in range(5):
        obs, rewards, *_ = env.step({"robot_0": np.array([1.0, 0.0], np.float32), "robot_1": np.zeros(2, np.float32)})
    np.testing.assert_array_equal(env.intruder_velocities[0], 0.0)
    np.testing.assert_array_equal(env.intruder_positions[0], [10 * env.config.arena_size] * 2)  # its parking spot
    assert env.data.ctrl[4:6].tolist() == [0.0, 0.0]
    assert rewards["robot_0"] == pytest.approx(env.config.reward_area)
    flags = obs["robot_0"][env._layout.flag_block]
    assert flags.tolist() == [1, 0, 0, 1, 0, 0]  # one intruder and one defender left to see


def test_two_defenders_engaging_an_intruder_share_the_support_bonus_and_the_episode_succeeds():
    env = make_env("defense", n_agents=3, n_intruders=1, dodge_gain=0.0)
    env.reset(seed=0)
    env.set_layout([[4.0, 0.0], [6.0, 1.5], [-9.0, 9.0]], [[8.0, 0.0]])
    push = {"robot_0": np.array([1.0, 0.0], np.float32), "robot_1": np.zeros(2, np.float32), "robot_2": np.zeros(2, np.float32)}
    for _ in range(30):
        _, rewards, terms, truncs, infos = env.step(push)
        if env.episode_stats["interceptions"]:
            break
    area = env.config.reward_area  # the intruder is out of play by the time the ring is checked
    assert rewards["robot_0"] == pytest.approx(8.0 + 3.0 + area)
    assert rewards["robot_1"] == pytest.approx(3.0 + area)
    assert rewards["robot_2"] == pytest.approx(area)
    assert env.episode_stats["joint_interceptions"] == 1.0
    assert all(terms.values()) and not any(truncs.values()) and env.agents == []
    assert env.episode_stats["success"] == 1.0 and env.episode_stats["failure"] == 0.0


def test_an_intruder_in_the_ring_costs_and_a_breach_fails_the_episode_for_everyone():
    env = make_env("defense", n_agents=2, n_intruders=1, dodge_gain=0.0)
    env.reset(seed=0)
    env.set_layout([[-10.0, -10.0], [10.0, -10.0]], [[4.0, 0.0]])
    _, rewards, *_ = env.step(still(env))
    assert rewards["robot_0"] == pytest.approx(env.config.reward_ring)
    for _ in range(40):
        _, rewards, terms, _, _ = env.step(still(env))
        if not env.agents:
            break
    assert np.linalg.norm(env.intruder_positions[0]) < env.config.base_radius
    assert rewards == {a: pytest.approx(env.config.reward_ring + env.config.reward_breach) for a in rewards}
    assert all(terms.values())
    assert env.episode_stats["failure"] == 1.0 and env.episode_stats["breaches"] == 1.0
    assert env.episode_stats["success"] == 0.0


def test_intruders_head_for_the_base_and_slide_around_a_defender_in_the_way():
    env = make_env("defense", n_agents=1, n_intruders=1)
    env.reset(seed=0)
    env.set_layout([[5.0, 0.0]], [[11.0, 0.2]])
    ys = []
    for _ in range(60):
        env.step(still(env))
        ys.append(env.intruder_positions[0, 1])
        if not env.agents:
            break
    assert max(ys) > 1.0  # went around on its side (+y), no contact
    assert env.episode_stats["interceptions"] == 0.0
    speed = np.linalg.norm(env.intruder_velocities[0])
    assert speed == pytest.approx(env.config.intruder_speed, rel=0.05)


def test_heuristic_succeeds_on_a_seeded_majority_at_n8():
    env = make_env("defense", n_agents=8)
    summary = run_episodes(env, defense_heuristic, episodes=6, seed=100)
    assert summary.tsr > 0.5, summary.successes
    assert heuristic_for("defense") is defense_heuristic


def test_random_policy_rarely_defends():
    env = make_env("defense", n_agents=8)
    summary = run_episodes(env, lambda e: {a: e.action_space(a).sample() for a in e.agents}, episodes=2, seed=0)
    assert summary.tsr == 0.0


def _snapshot(env):
    return env.data.qpos.copy(), env.data.qvel.copy(), env.data.ctrl.copy(), env.data.time, env.step_count, list(env.agents)


GOOD = np.array([0.5, -0.5], np.float32)


@pytest.mark.parametrize(
    "bad, culprit",
    [
        ({"robot_0": np.array([1.5, 0.0], np.float32)}, "robot_0"),
        ({"robot_1": np.array([0.0, -1.01])}, "robot_1"),
        ({"robot_2": np.array([np.nan, 0.0], np.float32)}, "robot_2"),
        ({"robot_0": np.array([np.inf, 0.0])}, "robot_0"),
        ({"robot_1": np.zeros(3, np.float32)}, "robot_1"),
        ({"robot_2": 0.5}, "robot_2"),
        ({"robot_0": np.array(["a", "b"])}, "robot_0"),
        ({"robot_1": np.array([0.5 + 0j, 0.0])}, "robot_1"),
        ({"robot_2": [[0.1, 0.2]]}, "robot_2"),
        ({"robot_0": None}, "robot_0"),
    ],
)
def test_bad_actions_raise_naming_agent_and_space_and_leave_world_untouched(bad, culprit):
    env = make_env("defense", n_agents=3)
    env.reset(seed=0)
    env.step({a: GOOD for a in env.agents})
    before = _snapshot(env)
    with pytest.raises(ValueError, match=culprit) as info:
        env.step({a: GOOD for a in env.agents} | bad)
    assert BOX in str(info.value)
    after = _snapshot(env)
    for x, y in zip(before[:3], after[:3]):
        np.testing.assert_array_equal(x, y)
    assert before[3:] == after[3:]


def test_lists_and_float64_actions_are_accepted():
    env = make_env("defense", n_agents=2)
    env.reset(seed=0)
    env.step({"robot_0": [0.1, 0.2], "robot_1": np.array([1.0, -1.0])})
    assert env.step_count == 1


@pytest.mark.parametrize(
    "overrides, field",
    [({"n_agents": 0}, "n_agents"), ({"bogus": 1}, "bogus"), ({"ring_radius": 1.0}, "ring_radius"),
     ({"n_intruders_observed": 0}, "n_intruders_observed"), ({"n_intruders": 0}, "n_intruders")],
)
def test_bad_config_names_the_field(overrides, field):
    with pytest.raises(ConfigError, match=field):
        make_env("defense", **overrides)


def test_set_layout_rejects_bad_layouts():
    env = make_env("defense", n_agents=1, n_intruders=1)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="inside the base"):
        env.set_layout([[5.0, 0.0]], [[0.5, 0.0]])
    with pytest.raises(ValueError, match="2 intruders"):
        env.set_layout([[5.0, 0.0]], [[8.0, 0.0], [9.0, 0.0]])


def test_cli_env_defense_runs():
    from typer.testing import CliRunner

    from iso_mj.cli import app

    result = CliRunner().invoke(app, ["env", "defense", "-n", "8", "-e", "2"])
    assert result.exit_code == 0, result.output
    assert "defense_v0" in result.output
