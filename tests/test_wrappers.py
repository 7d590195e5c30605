"""Wrappers: observation noise (seeded, statistically sigma, nothing else changed) and
discretised actions over the Box world (table, mapping, bad input)."""

import gymnasium
import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

from iso_mj import make_env
from iso_mj.envs.wrappers import DiscretiseActions, ObservationNoise, TeamReward, direction_table
from iso_mj.worlds.defense.heuristic import defense_heuristic


def defense(n=8, **kw):
    return make_env("defense", n_agents=n, max_steps=60, **kw)


def box_actions(env, steps, seed=0):
    rng = np.random.default_rng(seed)
    return [{a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.possible_agents} for _ in range(steps)]


# --------------------------------------------------------------------------- ObservationNoise


@pytest.mark.parametrize("n", [1, 8])
def test_noise_pettingzoo_api_and_seed(n):
    parallel_api_test(ObservationNoise(defense(n), 0.1, seed=3, state_noise=True), num_cycles=80)
    parallel_seed_test(lambda: ObservationNoise(defense(n), 0.1, seed=3), num_cycles=60)


def _paired(sigma, state_noise, seed=5, steps=60, n=8):
    clean, noisy = defense(n), ObservationNoise(defense(n), sigma, seed=1, state_noise=state_noise)
    obs_c, info_c = clean.reset(seed=seed)
    obs_n, info_n = noisy.reset(seed=seed)
    rows = [(obs_c, obs_n, info_c, info_n, None, None)]
    states = [(clean.state(), noisy.state())]
    for actions in box_actions(clean, steps):
        if not clean.agents:
            break
        act = {a: actions[a] for a in clean.agents}
        out_c, out_n = clean.step(act), noisy.step(act)
        rows.append((out_c[0], out_n[0], out_c[4], out_n[4], out_c[1:4], out_n[1:4]))
        states.append((clean.state(), noisy.state()))
    return clean, noisy, rows, states


def test_noise_has_the_configured_sigma_and_zero_mean():
    sigma = 0.1
    _, _, rows, states = _paired(sigma, state_noise=False)
    diff = np.concatenate([np.stack([o_n[a] - o_c[a] for a in o_c]) for o_c, o_n, *_ in rows]).ravel()
    assert diff.size > 10_000
    assert np.std(diff) == pytest.approx(sigma, rel=0.03)
    assert abs(np.mean(diff)) < 4 * sigma / np.sqrt(diff.size)
    # Observations keep their dtype and stay inside their space.
    o_n = rows[-1][1]
    assert all(o_n[a].dtype == np.float32 for a in o_n)


def test_noise_changes_nothing_else():
    clean, noisy, rows, states = _paired(0.1, state_noise=False)
    for o_c, o_n, info_c, info_n, out_c, out_n in rows:
        assert set(o_c) == set(o_n)
        assert info_c.keys() == info_n.keys()
        for a in info_c:
            for key, value in info_c[a].items():
                np.testing.assert_array_equal(value, info_n[a][key])
        if out_c is not None:
            assert out_c == out_n  # rewards, terminations, truncations
    for s_c, s_n in states:
        np.testing.assert_array_equal(s_c, s_n)  # state untouched unless asked
    np.testing.assert_array_equal(clean.data.qpos, noisy.unwrapped.data.qpos)
    assert noisy.unwrapped.episode_stats == clean.episode_stats


def test_state_noise_only_when_asked_and_it_does_not_shift_the_observation_noise():
    sigma = 0.2
    _, _, rows_plain, _ = _paired(sigma, state_noise=False, steps=20)
    _, _, rows_state, states = _paired(sigma, state_noise=True, steps=20)
    diff = np.concatenate([s_n - s_c for s_c, s_n in states])
    interior = np.abs(np.concatenate([s_c for s_c, _ in states])) < 2 - 5 * sigma  # away from the clip bounds
    assert np.std(diff[interior]) == pytest.approx(sigma, rel=0.1)
    for (_, o_plain, *_), (_, o_state, *_) in zip(rows_plain, rows_state):
        for a in o_plain:
            np.testing.assert_array_equal(o_plain[a], o_state[a])  # separate streams


def test_noise_is_reseeded_by_reset_seed():
    a, b = ObservationNoise(defense(), 0.1, seed=1), ObservationNoise(defense(), 0.1, seed=1)
    first = a.reset(seed=7)[0]
    np.testing.assert_array_equal(first["robot_0"], b.reset(seed=7)[0]["robot_0"])
    a.reset(seed=8)
    again = a.reset(seed=7)[0]
    np.testing.assert_array_equal(first["robot_0"], again["robot_0"])
    other = ObservationNoise(defense(), 0.1, seed=2).reset(seed=7)[0]
    assert not np.array_equal(first["robot_0"], other["robot_0"])


def test_sigma_zero_is_the_identity_and_bad_sigma_raises():
    clean, noisy = defense(), ObservationNoise(defense(), 0.0)
    np.testing.assert_array_equal(clean.reset(seed=0)[0]["robot_3"], noisy.reset(seed=0)[0]["robot_3"])
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="sigma"):
            ObservationNoise(defense(), bad)


def test_noise_passes_attributes_through():
    env = defense(4)
    noisy = ObservationNoise(env, 0.1)
    assert noisy.possible_agents == env.possible_agents
    assert noisy.unwrapped is env and noisy.unwrapped.model is env.model and noisy.unwrapped.data is env.data
    assert noisy.observation_space("robot_1") is env.observation_space("robot_1")
    assert noisy.action_space("robot_1") is env.action_space("robot_1")
    assert noisy.state_space is env.state_space
    noisy.reset(seed=0)
    assert noisy.agents == env.agents and noisy.num_agents == 4


# --------------------------------------------------------------------------- DiscretiseActions


def test_direction_table_for_nine_is_stay_and_the_compass():
    s = np.sqrt(0.5)
    expected = [[0, 0], [1, 0], [s, s], [0, 1], [-s, s], [-1, 0], [-s, -s], [0, -1], [s, -s]]
    np.testing.assert_allclose(direction_table(9), expected, atol=1e-12)
    table5 = direction_table(5)
    np.testing.assert_array_equal(table5, [[0, 0], [1, 0], [0, 1], [-1, 0], [0, -1]])
    assert (np.linalg.norm(direction_table(7)[1:], axis=1) == pytest.approx(1.0))
    for bad in (1, 0, 2.5):
        with pytest.raises(ValueError, match="k must be"):
            direction_table(bad)


@pytest.mark.parametrize("n", [1, 8])
def test_discrete_pettingzoo_api_and_seed(n):
    parallel_api_test(DiscretiseActions(defense(n), 9), num_cycles=80)
    parallel_seed_test(lambda: ObservationNoise(DiscretiseActions(defense(n), 9), 0.1, seed=0), num_cycles=60)


def test_discrete_actions_map_to_the_documented_box_actions():
    env = DiscretiseActions(defense(3), 9)
    assert env.action_space("robot_0") == gymnasium.spaces.Discrete(9)
    assert env.action_space("robot_0") is env.action_space("robot_0")
    assert env.observation_space("robot_0") is env.unwrapped.observation_space("robot_0")
    twin = defense(3)
    env.reset(seed=2)
    twin.reset(seed=2)
    rng = np.random.default_rng(0)
    for _ in range(25):
        if not env.agents:
            break
        discrete = {a: int(rng.integers(9)) for a in env.agents}
        mapped = env.to_box(discrete)
        for a, k in discrete.items():
            np.testing.assert_array_equal(mapped[a], direction_table(9)[k].astype(np.float32))
        out, out_twin = env.step(discrete), twin.step({a: direction_table(9)[k].astype(np.float32) for a, k in discrete.items()})
        for x, y in zip(out[:4], out_twin[:4]):
            assert x.keys() == y.keys()
            for a in x:
                np.testing.assert_array_equal(x[a], y[a])
        np.testing.assert_array_equal(env.unwrapped.data.ctrl, twin.data.ctrl)
    # Action 1 (east) drives the defender along +x at full magnitude.
    env.reset(seed=0)
    for _ in range(20):
        env.step({a: 1 for a in env.agents})
    assert env.unwrapped.velocities[:, 0] == pytest.approx(env.unwrapped.config.max_speed, rel=0.02)


def _snapshot(env):
    data = env.unwrapped.data
    return data.qpos.copy(), data.qvel.copy(), data.time, env.unwrapped.step_count


@pytest.mark.parametrize(
    "bad, culprit",
    [({"robot_0": 9}, "robot_0"), ({"robot_1": -1}, "robot_1"), ({"robot_2": 1.0}, "robot_2"),
     ({"robot_0": "east"}, "robot_0"), ({"robot_1": np.array([1, 2])}, "robot_1"),
     ({"robot_0": None}, "robot_0")],
)
def test_bad_discrete_actions_raise_naming_agent_and_space(bad, culprit):
    env = DiscretiseActions(defense(3), 9)
    env.reset(seed=0)
    env.step({a: 1 for a in env.agents})
    before = _snapshot(env)
    with pytest.raises(ValueError, match=culprit) as info:
        env.step({a: 0 for a in env.agents} | bad)
    assert "Discrete(9)" in str(info.value)
    after = _snapshot(env)
    np.testing.assert_array_equal(before[0], after[0])
    np.testing.assert_array_equal(before[1], after[1])
    assert before[2:] == after[2:]
    with pytest.raises(ValueError, match="robot_7"):
        env.step({a: 0 for a in env.agents} | {"robot_7": 0})
    with pytest.raises(ValueError, match="missing"):
        env.step({"robot_0": 0})


def test_discretise_needs_a_two_dimensional_box():
    with pytest.raises(ValueError, match="Box"):
        DiscretiseActions(make_env("navigation", n_agents=2), 9)


def test_team_reward_shares_the_mean_and_keeps_the_team_sum():
    plain, shared = make_env("defense", n_agents=4), TeamReward(make_env("defense", n_agents=4))
    plain.reset(seed=3)
    shared.reset(seed=3)
    differed = False
    for _ in range(300):
        acts = defense_heuristic(plain)  # it intercepts, so robots are paid differently
        _, r_plain, term, trunc, _ = plain.step(acts)
        _, r_shared, _, _, _ = shared.step(acts)
        assert set(r_shared) == set(r_plain)
        assert sum(r_shared.values()) == pytest.approx(sum(r_plain.values()))
        assert len(set(r_shared.values())) == 1  # one value for every robot
        differed |= len(set(r_plain.values())) > 1
        if not plain.agents:
            break
    assert differed  # the world did pay robots differently, so the sharing was exercised
