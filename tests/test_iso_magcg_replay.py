"""ISO-MAGCG's replay core (Algorithm 1) and AGEA: hand-checked weights, critic masking, determinism, ablations, NaN."""

from __future__ import annotations

import math

import gymnasium
import numpy as np
import pytest
import torch

from iso_mj.config import ConfigError
from iso_mj.learners.agea import agea_weights, coalition_values, contributions, potential
from iso_mj.learners.base import EnvSpec, NonFiniteLossError, Transition, learner_config, make_learner
from iso_mj.learners.iso_magcg_replay import CentralCritic

TINY = dict(actor_hidden=[16], critic_hidden=[16], gain_hidden=8, gain_heads=2, gain_layers=1,
            batch_size=16, learning_starts=16, buffer_size=256)
N, D, S, I = 3, 5, 7, 4


def spec(discrete: bool = True) -> EnvSpec:
    space = gymnasium.spaces.Discrete(5) if discrete else gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)
    return EnvSpec(N, D, S, space, I, ("a", "b", "c", "d"))


def transitions(rng: np.random.Generator, sp: EnvSpec, B: int = 32, carry=None) -> Transition:
    masks = rng.random((B, N)) > 0.2
    masks[:, 0] = True
    term = (rng.random((B, N)) > 0.9) & masks
    if sp.discrete:
        actions = rng.integers(0, 5, size=(B, N))
    else:
        actions = rng.uniform(-1, 1, size=(B, N, 2)).astype(np.float32)
    obs = rng.normal(size=(B, N, D)).astype(np.float32) * masks[..., None]
    return Transition(
        obs=obs, state=rng.normal(size=(B, S)).astype(np.float32), masks=masks, actions=actions,
        rewards=rng.normal(size=(B, N)).astype(np.float32) * masks,
        next_obs=rng.normal(size=(B, N, D)).astype(np.float32), next_state=rng.normal(size=(B, S)).astype(np.float32),
        next_masks=masks & ~term, terminated=term, truncated=np.zeros(B, bool),
        labels=np.where(masks, rng.integers(-1, I, size=(B, N)), -1), carry=carry,
    )


def fed(seed: int = 0, discrete: bool = True, **over):
    sp = spec(discrete)
    learner = make_learner("iso_magcg_replay", sp, {**TINY, **over}, seed=seed)
    carry = learner.initial_carry(32)
    learner.observe(transitions(np.random.default_rng(123), sp, carry=carry))
    return learner


# ---------------------------------------------------------------------------- config


def test_config_defaults_are_table_5_and_unknown_keys_are_named():
    cfg = learner_config("iso_magcg_replay")
    assert cfg.actor_hidden == (256, 128, 64) and cfg.critic_hidden == (256, 128, 64)
    assert (cfg.lr_actor, cfg.lr_critic, cfg.lr_intent) == (3e-4, 1e-3, 5e-4)
    assert (cfg.gamma, cfg.tau, cfg.batch_size, cfg.gain_hidden, cfg.gain_heads, cfg.gain_layers) == (0.99, 0.005, 256, 128, 4, 3)
    with pytest.raises(ConfigError, match="batchsize"):
        learner_config("iso_magcg_replay", {"batchsize": 3})
    with pytest.raises(ConfigError, match="gamma"):
        learner_config("iso_magcg_replay", {"gamma": 2.0})
    with pytest.raises(ConfigError, match="unknown learner"):
        learner_config("nope")


# ---------------------------------------------------------------------------- AGEA


def hand_critic(state, slots, present):
    """Q_j = m_j * (2 a_j + 1 * (number of other present agents) + s_0), a_j = slot feature 0."""
    m = present.float()
    others = m.sum(-1, keepdim=True) - m
    return m * (2.0 * slots[..., 0] + others + state[..., :1])


def test_agea_weights_match_a_hand_computation_and_sum_to_one():
    state = torch.tensor([[1.0], [3.0]])
    slots = torch.tensor([[[1.0], [0.0], [2.0]], [[1.0], [0.0], [2.0]]])
    present = torch.ones(2, 3, dtype=torch.bool)
    v_full, v_wo = coalition_values(hand_critic, state, slots, present)
    # by hand, row 0 (s=1): Q = [2+2+1, 0+2+1, 4+2+1] = [5, 3, 7], V(N) = 15
    # without agent 0: Q1 = 0+1+1 = 2, Q2 = 4+1+1 = 6 -> 8; without 1: 2+1+1 + 4+1+1 = 10; without 2: 4 + 2 = 6
    # row 1 (s=3): every Q is 2 higher: V(N) = 21; V(N\0) = 12, V(N\1) = 14, V(N\2) = 10
    assert v_full.tolist() == [15.0, 21.0]
    assert v_wo.tolist() == [[8.0, 12.0], [10.0, 14.0], [6.0, 10.0]]
    eps = 0.01
    c = contributions(v_full, v_wo, present, eps)
    marginal = np.array([(7 + 9) / 2, (5 + 7) / 2, (9 + 11) / 2])  # 8, 6, 10
    expect_c = (marginal - marginal.mean()) / (marginal.std() + eps * 18 + 1e-6)
    np.testing.assert_allclose(c.numpy(), expect_c, rtol=1e-5)
    w = agea_weights(c, tau=0.5)
    e = np.exp(expect_c / 0.5)
    np.testing.assert_allclose(w.numpy(), e / e.sum(), rtol=1e-6)
    assert math.isclose(float(w.sum()), 1.0, rel_tol=1e-6)
    # an agent that is in play nowhere gets weight 0, the rest still sum to 1
    w2 = agea_weights(c, tau=1.0, active=torch.tensor([True, False, True]))
    assert float(w2[1]) == 0.0 and math.isclose(float(w2.sum()), 1.0, rel_tol=1e-6)
    # negative marginals reverse the ranking: the robot whose absence helps most ranks last
    c_neg = contributions(-v_full, -v_wo, present, eps)
    np.testing.assert_allclose(c_neg.numpy(), -expect_c, rtol=1e-5, atol=1e-6)
    phi = potential(w, torch.tensor([1.0, 2.0, 3.0]), torch.tensor([0.5, 0.0, 0.5]), mu=0.2)
    assert math.isclose(float(phi), float((w * torch.tensor([1.0, 2.0, 3.0])).sum()) - 0.1, rel_tol=1e-6)


def _game(marginals: list[float], team_value: float, B: int = 8):
    """A hand-built game: V(N) = team_value in every sample, V(N \\ i) = V(N) - marginal_i."""
    v_full = torch.full((B,), team_value)
    v_wo = v_full[None] - torch.tensor(marginals)[:, None]
    return v_full, v_wo, torch.ones(B, len(marginals), dtype=torch.bool)


def test_agea_robots_that_contribute_equally_get_equal_weights():
    for team_value in (10.0, 0.0, -3.0):
        v_full, v_wo, live = _game([2.0, 2.0, 2.0, 2.0], team_value)
        w = agea_weights(contributions(v_full, v_wo, live, 0.01), tau=1.0)
        np.testing.assert_allclose(w.numpy(), 0.25, rtol=1e-6)


def test_agea_a_robot_that_contributes_nothing_gets_the_smallest_weight():
    v_full, v_wo, live = _game([3.0, 0.0, 2.5, 3.5], 5.0)
    w = agea_weights(contributions(v_full, v_wo, live, 0.01), tau=1.0)
    assert int(w.argmin()) == 1 and float(w[1]) < float(w[[0, 2, 3]].min())


def test_agea_weights_do_not_collapse_near_a_zero_team_value():
    # the collapse seen in training: V(N) ~ 0 and one large marginal
    v_full, v_wo, live = _game([6.3, 0.1, -0.2, 0.05], 1e-4)
    w = agea_weights(contributions(v_full, v_wo, live, 0.01), tau=1.0)
    n = 4
    bound = math.exp(2 * (n - 1) / math.sqrt(n))  # standardised values lie within +-(n-1)/sqrt(n)
    assert float(w.max() / w.min()) <= bound + 1e-6 and float(w.max()) < 0.9
    assert int(w.argmax()) == 0


def test_masking_an_agent_changes_v_only_through_that_agent():
    torch.manual_seed(0)
    critic = CentralCritic(S, N, 6, (32, 32))
    B = 4
    state, slots = torch.randn(B, S), torch.randn(B, N, 6)
    present = torch.ones(B, N, dtype=torch.bool)
    _, v_wo = coalition_values(critic, state, slots, present)
    for i in range(N):
        poked = slots.clone()
        poked[:, i] += 10.0  # another action / intention for agent i
        _, v_wo2 = coalition_values(critic, state, poked, present)
        torch.testing.assert_close(v_wo2[i], v_wo[i])  # V(N \ i) does not see agent i's inputs
        others = [j for j in range(N) if j != i]
        assert not torch.allclose(v_wo2[others], v_wo[others])  # ... but every other coalition does
        # V(N \ i) is the value of the same team with agent i out of play
        gone = present.clone()
        gone[:, i] = False
        q = critic(state, slots * gone[..., None], gone)
        torch.testing.assert_close(v_wo[i], (q * gone).sum(-1))


# ---------------------------------------------------------------------------- learner


def test_update_returns_losses_phi_and_weights():
    learner = fed()
    m = learner.update()
    for key in ("losses/intent", "losses/critic", "losses/actor", "agea/phi", "agea/weight/agent_0",
                "agea/weight/agent_2", "train/updates"):
        assert key in m and math.isfinite(m[key]), key
    assert math.isclose(sum(m[f"agea/weight/agent_{i}"] for i in range(N)), 1.0, rel_tol=1e-5)


def test_same_seed_gives_the_same_first_updates():
    a, b, c = fed(seed=3), fed(seed=3), fed(seed=4)
    ma, mb, mc = a.update(), b.update(), c.update()
    assert ma == mb
    assert ma != mc
    for pa, pb in zip(a.actor.parameters(), b.actor.parameters()):
        torch.testing.assert_close(pa, pb)


@pytest.mark.parametrize("over", [{"gain": False}, {"gain_attention": "mlp"}, {"iso": False}, {"agea": False},
                                  {"gain_heads": 1}])
def test_ablations_build_and_update(over):
    learner = fed(**over)
    m = learner.update()
    assert math.isfinite(m["losses/critic"])
    if over == {"agea": False}:
        assert all(math.isclose(m[f"agea/weight/agent_{i}"], 1 / N, rel_tol=1e-6) for i in range(N))
    if over == {"gain": False}:
        assert "losses/intent" not in m and learner.initial_carry(2) is None


@pytest.mark.parametrize("iso", [True, False])
def test_critic_loss_reaches_gain_only_with_iso(iso):
    learner = fed(iso=iso, alpha1=0.0)  # GAIN moves only if the TD loss reaches it
    before = [p.clone() for p in learner.gain.parameters()]
    learner.update()
    moved = any(not torch.equal(p0, p1) for p0, p1 in zip(before, learner.gain.parameters()))
    assert moved is iso


def test_box_actions_stay_in_bounds_and_learn():
    learner = fed(discrete=False)
    obs, masks = np.random.default_rng(0).normal(size=(2, N, D)).astype(np.float32), np.ones((2, N), bool)
    out = learner.act(obs, masks, explore=True, carry=learner.initial_carry(2))
    assert out.actions.shape == (2, N, 2) and (np.abs(out.actions) <= 1.0).all()
    assert out.intent_probs.shape == (2, N, I)
    assert math.isfinite(learner.update()["losses/actor"])


def test_nan_reward_raises_naming_the_loss_before_any_step():
    learner = fed()
    learner.buffer.data["rewards"][:] = np.nan
    before = [p.clone() for p in learner.critic.parameters()]
    with pytest.raises(NonFiniteLossError, match="critic"):
        learner.update()
    assert all(torch.equal(p0, p1) for p0, p1 in zip(before, learner.critic.parameters()))


def test_state_dict_round_trip():
    a = fed(seed=1)
    a.update()
    b = make_learner("iso_magcg_replay", spec(), TINY, seed=99)
    b.load_state_dict(a.state_dict())
    assert a.update() == b.update()
