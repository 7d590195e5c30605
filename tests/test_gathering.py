"""Data-gathering mixes (iso_mj.intent.gathering): every intention shows up, seeded episodes
repeat, each behaviour does what its rule needs, and the mix over a checkpoint is a batch policy."""

from __future__ import annotations

import numpy as np
import pytest

from iso_mj import make_env
from iso_mj.experiment.policies import POLICY_HELP, mix_policy, resolve_policy
from iso_mj.intent.dataset import collect_dataset
from iso_mj.intent.gathering import (
    DETOUR,
    GO,
    WAIT,
    YIELD,
    CheckpointMix,
    NavigationMix,
    NavigationMixParams,
)
from iso_mj.intent.rules import NAVIGATION_INTENTS
from iso_mj.worlds.navigation.task import MOVES
from iso_mj.rollout import BatchPolicy, is_batch_policy


def nav(n=4, seed=0):
    return make_env("navigation", n_agents=n, seed=seed)


def test_navigation_mix_labels_every_intention_at_10_percent():
    env = nav()
    ds = collect_dataset(env, resolve_policy("mix", env), 6, 100, "mix")
    labels = ds.labels[ds.labels >= 0]
    share = np.bincount(labels, minlength=len(NAVIGATION_INTENTS)) / len(labels)
    assert (share >= 0.10).all(), dict(zip(NAVIGATION_INTENTS, share.round(3)))
    # The noisy heuristic it replaces never waits: the mix is what brings Wait in.
    noisy = collect_dataset(env, resolve_policy("noisy:0.3", env), 2, 100, "noisy")
    assert (noisy.labels == NAVIGATION_INTENTS.index("Wait")).mean() < 0.01


def test_mix_episodes_are_reproducible_and_differ_by_seed():
    env = nav()
    a = collect_dataset(env, mix_policy(env), 2, 7, "mix")
    b = collect_dataset(nav(), mix_policy(nav()), 2, 7, "mix")
    np.testing.assert_array_equal(a.actions, b.actions)
    np.testing.assert_array_equal(a.labels, b.labels)
    c = collect_dataset(env, mix_policy(env), 2, 8, "mix")
    assert len(c.actions) != len(a.actions) or not np.array_equal(c.actions, a.actions)


def _one_robot_mix(**params):
    base = dict(p_wait=0.0, p_yield=0.0, p_seek=0.0, p_detour=0.0)
    base.update(params)
    return NavigationMix(NavigationMixParams(**base), moves=MOVES)


def test_wait_stands_still_for_its_drawn_steps_then_resumes():
    mix = _one_robot_mix(p_wait=1.0, wait_steps=(5, 5))
    st = mix.new_state(2, np.random.default_rng(0))
    live = np.ones(2, bool)
    rel = np.array([[[0, 0], [9, 0]], [[-9, 0], [0, 0]]], float)
    acts = [mix.actions(st, np.array([1, 2]), np.zeros((2, 2)), np.array([[5.0, 0], [-5.0, 0]]), rel, live)
            for _ in range(5)]
    assert all((a == 0).all() for a in acts)
    assert (st.mode == WAIT).all()
    st.rng = np.random.default_rng(1)
    no_wait = NavigationMix(NavigationMixParams(p_wait=0.0, p_yield=0.0, p_seek=0.0, p_detour=0.0), moves=MOVES)
    after = no_wait.actions(st, np.array([1, 2]), np.zeros((2, 2)), np.array([[5.0, 0], [-5.0, 0]]), rel, live)
    np.testing.assert_array_equal(after, [1, 2])  # its wait over, the base policy acts again
    assert (st.mode == GO).all()


def test_yield_steps_round_a_near_robot_without_closing_in():
    mix = _one_robot_mix(p_yield=1.0, yield_steps=(6, 6), yield_keep=1.2)
    st = mix.new_state(2, np.random.default_rng(0))
    live = np.array([True, True])
    p = np.array([[0.0, 0.0], [1.2, 0.0]])
    rel = p[None] - p[:, None]
    a = mix.actions(st, np.array([1, 2]), np.zeros((2, 2)), np.array([[5.0, 0], [-5.0, 0]]), rel, live)
    assert (st.mode == YIELD).all()
    for i in range(2):  # at the kept distance: a tangent move, neither towards nor away from the other
        assert abs(MOVES[a[i]] @ rel[i, 1 - i]) < 1e-9 and np.abs(MOVES[a[i]]).sum() == 1
    # Robot 1 out of play: nobody to yield to.
    st2 = mix.new_state(2, np.random.default_rng(0))
    b = mix.actions(st2, np.array([1, 2]), np.zeros((2, 2)), np.array([[5.0, 0], [-5.0, 0]]), rel, np.array([True, False]))
    assert st2.mode[0] == GO and b[0] == 1


def test_detour_turns_away_from_the_current_heading():
    mix = _one_robot_mix(p_detour=1.0, detour_steps=(4, 4))
    for seed in range(6):
        st = mix.new_state(1, np.random.default_rng(seed))
        a = mix.actions(st, np.array([1]), np.array([[2.0, 0.0]]), np.array([[5.0, 0.0]]), np.zeros((1, 1, 2)),
                        np.ones(1, bool))
        assert st.mode[0] == DETOUR
        assert MOVES[a[0]] @ np.array([1.0, 0.0]) <= 0  # back or sideways: a turn of 90 degrees or more


def test_mix_names_and_errors():
    env = nav()
    assert "mix" in POLICY_HELP
    with pytest.raises(ValueError, match="no checkpoint file"):
        resolve_policy("mix:/no/such/file.pt", env)
    with pytest.raises(ValueError, match="no data-gathering mix"):
        mix_policy(make_env("collection", n_agents=2, seed=0))


class _Forward(BatchPolicy):
    """A stand-in checkpoint: every robot moves +x."""

    def act(self, obs, masks, state=None):
        return np.ones(masks.shape, dtype=np.int64)


def test_mix_over_a_batch_policy_runs_in_the_rollout():
    env = nav()
    from iso_mj.worlds.navigation.mix import navigation_mix

    pol = navigation_mix(env, _Forward())
    assert isinstance(pol, CheckpointMix)
    pol.mix = NavigationMix(NavigationMixParams(p_wait=0.2, wait_steps=(6, 6)), moves=MOVES)
    assert is_batch_policy(pol)
    ds = collect_dataset(env, pol, 1, 3, "mix:stub")
    assert (ds.actions == 0).any() and (ds.actions == 1).any()  # waits laid over the checkpoint's moves
    assert (ds.labels == NAVIGATION_INTENTS.index("Wait")).any()


def test_defense_mix_brings_hold_and_support_up_from_the_heuristic():
    from iso_mj.intent.dtw import DEFENSE_INTENTS

    def shares(policy):
        env = make_env("defense", n_agents=8, seed=0)
        ds = collect_dataset(env, resolve_policy(policy, env), 4, 100, policy)
        labels = ds.labels[ds.labels >= 0]
        return np.bincount(labels, minlength=len(DEFENSE_INTENTS)) / len(labels)

    mix, plain = shares("mix"), shares("heuristic")
    hold, support = DEFENSE_INTENTS.index("Hold"), DEFENSE_INTENTS.index("Support")
    assert mix[hold] > plain[hold] + 0.03 and mix[hold] >= 0.05, (mix, plain)
    assert mix[support] > plain[support], (mix, plain)
    assert (mix > 0).all()


def test_defense_hold_comes_to_rest_at_its_post():
    from iso_mj.intent.gathering import HOLD, DefenseMix, DefenseMixParams, ScriptedMix
    from iso_mj.worlds.scripted import heuristic_for

    env = make_env("defense", n_agents=2, seed=0)
    env.reset(seed=1)
    mix = DefenseMix(DefenseMixParams(p_hold=1.0, hold_steps=(200, 200), p_support=0.0))
    pol = ScriptedMix(mix, heuristic_for("defense"))
    for _ in range(60):
        if not env.agents:
            break
        env.step(pol(env))
    state = pol._states[env]
    assert (state.mode == HOLD).all()
    r = np.hypot(*env.positions.T)
    np.testing.assert_allclose(r, 2.5, atol=0.3)
    assert np.hypot(*env.velocities.T).max() < 0.2
