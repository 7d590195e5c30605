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
from iso_mj.learners.iso_magcg_replay import CentralCritic, action_values, expected_values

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
    assert (cfg.gamma, cfg.batch_size, cfg.gain_hidden, cfg.gain_heads, cfg.gain_layers) == (0.99, 256, 128, 4, 3)
    assert cfg.tau == 0.05 and cfg.target_update_every == 0  # not Table 5's 0.005: issue 12, module docstring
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


def test_a_checkpoint_with_the_old_flat_replay_ring_is_refused_by_name_and_its_policy_still_loads():
    a = fed(seed=1)
    state = a.state_dict()
    rows = len(a.buffer)
    state["buffer"] = {"size": rows, "ptr": rows, "data": {"obs": np.zeros((rows, N, D), np.float32)}}  # the old format
    b = make_learner("iso_magcg_replay", spec(), TINY, seed=99)
    untouched = [p.clone() for p in b.actor.parameters()]
    with pytest.raises(ValueError, match="flat format of before 2026-12-22, which cannot be resumed"):
        b.load_state_dict(state)
    assert all(torch.equal(p0, p1) for p0, p1 in zip(untouched, b.actor.parameters()))  # refused before loading
    b.load_state_dict({**state, "buffer": None})  # what evaluation loads (checkpoints.policy_from_payload)
    for pa, pb in zip(a.actor.parameters(), b.actor.parameters()):
        torch.testing.assert_close(pa, pb)


# ---------------------------------------------------------------------------- issue 12's mends


def test_action_values_put_each_action_in_the_agents_own_slot():
    # Q_j = m_j * (10 * own action index + sum of the other present agents' action indices + s_0 + p_j0)
    def critic(state, slots, present):
        idx = (slots[..., :3] * torch.arange(3.0)).sum(-1)
        m = present.float()
        others = (idx * m).sum(-1, keepdim=True) - idx * m
        return m * (10.0 * idx + others + state[..., :1] + slots[..., 3])

    state = torch.tensor([[0.5]])
    others = torch.nn.functional.one_hot(torch.tensor([[2, 1]]), 3).float()  # a_0 = 2, a_1 = 1 stand for the others
    p = torch.tensor([[[0.25], [0.75]]])
    present = torch.ones(1, 2, dtype=torch.bool)
    q = action_values(critic, state, others, p, present)
    # agent 0 plays a, agent 1 plays 1: Q_0 = 10 a + 1 + 0.5 + 0.25; agent 1 plays a, agent 0 plays 2: Q_1 = 10 a + 2 + 0.5 + 0.75
    expect = torch.tensor([[[1.75, 11.75, 21.75], [3.25, 13.25, 23.25]]])
    torch.testing.assert_close(q, expect)
    # an agent out of play: its slot is zero in every row, and the other's Q no longer counts it
    gone = torch.tensor([[True, False]])
    q2 = action_values(critic, state, others, p, gone)
    torch.testing.assert_close(q2[0, 0], torch.tensor([0.75, 10.75, 20.75]))
    assert float(q2[0, 1].abs().sum()) == 0.0


def test_discrete_actor_loss_is_the_exact_expectation_over_own_actions():
    learner = fed(agea_mu=0.0)
    A = learner.A

    def hand(state, slots, present):  # Q_j = m_j * (j + 1) * (own action index) + 3 * (others' action index sum)
        idx = (slots[..., :A] * torch.arange(float(A))).sum(-1)
        m = present.float()
        others = (idx * m).sum(-1, keepdim=True) - idx * m
        return m * ((torch.arange(N) + 1.0) * idx + 3.0 * others)

    def hand2(state, slots, present):  # Q2 lies above Q1 by 1: the min is Q1
        return hand(state, slots, present) + 1.0

    learner.critic, learner.critic2 = hand, hand2
    B = 2
    logits = torch.randn(B, N, A, requires_grad=True)
    hat = torch.full((B, N, A), -1e4)
    hat[..., 1] = 1e4  # pi_hat plays action 1, always
    mask = torch.ones(B, N, dtype=torch.bool)
    mask[1, 2] = False
    v, q_table = learner.actor_values(logits, hat, torch.zeros(B, S), torch.zeros(B, N, I), mask)
    pi = torch.softmax(logits.detach(), -1)
    expect = torch.zeros(N)
    for i in range(N):
        rows = [b for b in range(B) if mask[b, i]]
        tot = 0.0
        for b in rows:
            n_others = sum(1 for j in range(N) if j != i and mask[b, j])
            tot += sum(float(pi[b, i, a]) * ((i + 1) * a + 3.0 * n_others) for a in range(A))
        expect[i] = tot / len(rows)
    torch.testing.assert_close(v.detach(), expect)
    # the gradient is that of the expectation: pi_a (Q_a - V) per row
    w = torch.tensor([0.2, 0.3, 0.5])
    (-(w * v).sum()).backward()
    q = q_table
    g = -(w[None, :, None] / mask.float().sum(0)[None, :, None]) * pi * (q - (pi * q).sum(-1, keepdim=True))
    torch.testing.assert_close(logits.grad, g * mask[..., None])
    np.testing.assert_allclose(expected_values(pi, q, mask).numpy(), expect.numpy(), rtol=1e-6)


def test_td_target_is_the_min_of_the_twin_targets():
    learner = fed(gamma=0.9)
    q1 = torch.tensor([[1.0, 5.0, -2.0], [0.0, 4.0, 3.0]])
    q2 = torch.tensor([[3.0, 2.0, -1.0], [-6.0, 4.5, 3.0]])
    learner.critic_target = lambda s, x, m: q1
    learner.critic2_target = lambda s, x, m: q2
    r = torch.tensor([[0.5, 0.0, 1.0], [1.0, -1.0, 0.0]])
    term = torch.tensor([[False, False, True], [False, True, False]])
    y = learner.td_target(r, term, torch.zeros(2, S), torch.zeros(2, N, 1), torch.ones(2, N, dtype=torch.bool))
    expect = torch.tensor([[0.5 + 0.9 * 1.0, 0.0 + 0.9 * 2.0, 1.0], [1.0 + 0.9 * -6.0, -1.0, 0.0 + 0.9 * 3.0]])
    torch.testing.assert_close(y, expect)
    # beta = 0: the mean of the twins; beta = 0.5 halfway between mean and min
    learner.config = learner.config.model_copy(update={"twin_pessimism": 0.0})
    y0 = learner.td_target(r, term, torch.zeros(2, S), torch.zeros(2, N, 1), torch.ones(2, N, dtype=torch.bool))
    torch.testing.assert_close(y0, r + 0.9 * (~term).float() * (q1 + q2) / 2)
    learner.config = learner.config.model_copy(update={"twin_pessimism": 0.5})
    yh = learner.td_target(r, term, torch.zeros(2, S), torch.zeros(2, N, 1), torch.ones(2, N, dtype=torch.bool))
    torch.testing.assert_close(yh, (y + y0) / 2)


def test_both_critics_train_and_differ():
    learner = fed()
    c1 = [p.clone() for p in learner.critic.parameters()]
    c2 = [p.clone() for p in learner.critic2.parameters()]
    assert not all(torch.equal(a, b) for a, b in zip(c1, c2))  # initialised apart
    m = learner.update()
    assert any(not torch.equal(a, b) for a, b in zip(c1, learner.critic.parameters()))
    assert any(not torch.equal(a, b) for a, b in zip(c2, learner.critic2.parameters()))
    assert m["critic/q_mean"] != m["critic/q2_mean"]


def test_masking_never_hides_an_agent_from_its_own_q_input():
    learner = fed(critic_mask_prob=0.5)
    mask = torch.as_tensor(np.random.default_rng(0).random((4000, N)) > 0.2)
    present, fit = learner.critic_masks(mask)
    assert bool((present <= mask).all()) and bool((fit <= present).all())  # fitted outputs see their own slot
    rows = mask.any(-1)
    assert bool((present.sum(-1)[rows] >= 1).all())  # a focal robot stays in every row with one in play
    dropped = (mask & ~present).sum().item() / (mask.sum(-1) - 1).clamp_min(0)[rows].sum().item()
    assert 0.4 < dropped < 0.6  # each non-focal robot in play dropped with probability 0.5
    # in an update, the critic is only ever asked about robots in play, and every robot gets masked sometimes
    seen = []
    real = learner.critic.forward

    def spy(state, slots, pres):
        seen.append((slots.detach(), pres.detach()))
        return real(state, slots, pres)

    learner.critic.forward = spy
    learner.update()
    del learner.critic.forward
    pres0, slots0 = seen[0][1], seen[0][0]
    assert bool((slots0.abs().sum(-1)[~pres0] == 0).all())  # a hidden robot's slot is all zero
    # off with AGEA off, or with probability 0
    for over in ({"agea": False}, {"critic_mask_prob": 0.0}):
        p2, f2 = fed(**over).critic_masks(mask)
        assert torch.equal(p2, mask) and torch.equal(f2, mask)


def test_hard_target_updates_copy_every_k():
    learner = fed(target_update_every=2)
    learner._due = 1.0
    learner.update()
    assert not all(torch.equal(a, b) for a, b in zip(learner.critic.parameters(), learner.critic_target.parameters()))
    learner._due = 1.0
    learner.update()
    assert all(torch.equal(a, b) for a, b in zip(learner.critic.parameters(), learner.critic_target.parameters()))
    assert all(torch.equal(a, b) for a, b in zip(learner.critic2.parameters(), learner.critic2_target.parameters()))


def test_box_actor_follows_q1_through_the_action():
    learner = fed(discrete=False, agea_mu=0.0)
    B = 3
    logits = torch.zeros(B, N, 2, requires_grad=True)
    target = torch.tensor([0.5, -0.25])

    def hand(state, slots, present):  # Q_j = -||a_j - target||^2: the best action is `target`
        return -((slots[..., :2] - target) ** 2).sum(-1) * present.float()

    learner.critic = hand
    v, table = learner.actor_values(logits, torch.zeros(B, N, 2), torch.zeros(B, S), torch.zeros(B, N, I),
                                    torch.ones(B, N, dtype=torch.bool))
    assert table is None
    torch.testing.assert_close(v.detach(), torch.full((N,), -float((target ** 2).sum())))
    (-v.sum()).backward()
    # dQ/dlogit at tanh(0) = 0: 2 (target - 0) * 1 / B per row; the loss is -sum, so the gradient is minus that
    torch.testing.assert_close(logits.grad, (-2.0 * target / B).expand(B, N, 2))


def test_update_logs_weight_extremes_and_entropy():
    m = fed().update()
    w = [m[f"agea/weight/agent_{i}"] for i in range(N)]
    assert math.isclose(m["agea/weight_min"], min(w), rel_tol=1e-6) and math.isclose(m["agea/weight_max"], max(w), rel_tol=1e-6)
    assert 0.0 < m["actor/entropy"] <= math.log(5) + 1e-6 and 0.0 <= m["actor/greedy_is_best"] <= 1.0
    assert 0.0 < m["critic/masked_fraction"] < 1.0
