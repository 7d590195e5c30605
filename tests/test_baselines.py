"""The baselines of issues 13 and 14 (QMIX, QTRAN, MADDPG, COMA, MAT, ROMA): every learner on every
world through the runner with exact resume, and one check of each core rule of issue 13's
(MAT's and ROMA's are in test_mat_roma.py)."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium
import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from iso_mj.cli import app
from iso_mj.worlds import make_env
from iso_mj.worlds.registry import WORLDS
from iso_mj.envs.wrappers import DiscretiseActions
from iso_mj.experiment.runner import train
from iso_mj.experiment.adapt import adapt_env, adapt_factory
from iso_mj.learners.base import LEARNERS, EnvSpec, Transition, make_learner
from iso_mj.learners.coma import COMACritic, counterfactual_advantage
from iso_mj.learners.offpolicy import EpisodeTracker, EpsilonSchedule, StepBuffer
from iso_mj.learners.qmix import QMixer
from iso_mj.learners.qtran import constraint_losses
from resume_helpers import Kill, KillAt, curve

BASELINES = ("qmix", "qtran", "maddpg", "coma", "mat", "roma")

TINY = {
    "qmix": dict(rnn_hidden=8, hypernet_hidden=8, mixing_embed=4, batch_size=4, seq_len=6, learning_starts=16,
                 update_every=8, buffer_size=400, target_update_every=3, epsilon_anneal_steps=60),
    "qtran": dict(rnn_hidden=8, transform_hidden=[8, 8], batch_size=4, seq_len=6, learning_starts=16,
                  update_every=8, buffer_size=400, target_update_every=3, epsilon_anneal_steps=60),
    "maddpg": dict(actor_hidden=[16, 8], critic_hidden=[16, 8], batch_size=16, learning_starts=16, update_every=8,
                   buffer_size=400),
    "coma": dict(rnn_hidden=8, critic_hidden=[16], rollout_len=8, critic_minibatch=8, target_update_every=3),
    "mat": dict(d_model=16, heads=2, layers=2, rollout_length=16, epochs=2, minibatches=2),
    "roma": dict(rnn_hidden=8, hypernet_hidden=8, mixing_embed=4, role_dim=8, role_hidden=8, batch_size=4, seq_len=6,
                 learning_starts=16, update_every=8, buffer_size=400, target_update_every=3, epsilon_anneal_steps=60),
}


# ---------------------------------------------------------------------------- every learner x every world


@pytest.mark.parametrize("world", sorted(WORLDS))
@pytest.mark.parametrize("learner", BASELINES)
def test_baseline_trains_on_every_world_and_resumes_the_same_curve(learner, world, tmp_path):
    factory, adapted = adapt_factory(learner, lambda i: make_env(world, n_agents=3, max_steps=15))
    box = isinstance(make_env(world, n_agents=3).action_space("robot_0"), gymnasium.spaces.Box)
    assert bool(adapted) == (box and not LEARNERS[learner].cls.continuous_actions)
    meta = {"world": world, "n_agents": 3, **adapted}
    run = {"steps": 96, "seed": 3, "num_envs": 2, "eval_every": 32, "eval_episodes": 1}
    full = train(factory, learner, run, TINY[learner], out=tmp_path / "a", meta=meta)
    assert full["env_steps"] == 96 and full["updates"] > 0 and full["tsr"] is not None
    cfg = json.loads((tmp_path / "a" / "config.json").read_text())
    assert cfg["learner"] == learner and cfg["meta"].get("action_adapter") == adapted.get("action_adapter")
    assert Path(full["checkpoint"]).is_file() and (tmp_path / "a" / "summary.json").is_file()
    with pytest.raises(Kill):
        train(factory, learner, run, TINY[learner], out=tmp_path / "b", callbacks=[KillAt(2)], meta=meta)
    assert len(curve(tmp_path / "b")) == 2
    resumed = train(factory, learner, run, TINY[learner], out=tmp_path / "b", resume=True, meta=meta)
    assert curve(tmp_path / "b") == curve(tmp_path / "a")
    for key in ("tsr", "acr", "env_steps", "updates", "episodes"):
        assert resumed[key] == full[key]


def test_no_capability_flag_rules_out_a_world_of_the_paper():
    for world in WORLDS:
        for learner in BASELINES:
            env, _ = adapt_env(learner, make_env(world, n_agents=2))
            space = env.action_space(env.possible_agents[0])
            spec = EnvSpec(2, 4, 4, space)
            assert LEARNERS[learner].cls.supports(spec) is None, (learner, world)


def test_adapt_env_wraps_box_worlds_for_discrete_only_learners():
    for learner in ("qmix", "qtran", "coma"):
        env, record = adapt_env(learner, make_env("defense", n_agents=2))
        assert isinstance(env, DiscretiseActions) and env.action_space("robot_0") == gymnasium.spaces.Discrete(9)
        assert record == {"action_adapter": {"wrapper": "DiscretiseActions", "k": 9, "learner": learner}}
    for learner, world in (("maddpg", "defense"), ("qmix", "navigation")):
        env = make_env(world, n_agents=2)
        assert adapt_env(learner, env) == (env, {})


def test_cli_algos_lists_every_learner_with_capabilities_and_defaults():
    cli = CliRunner()
    result = cli.invoke(app, ["algos"], env={"COLUMNS": "400"})
    assert result.exit_code == 0, result.output
    for name in (*BASELINES, "iso_magcg", "random"):
        assert name in result.output
    assert "DiscretiseActions(9)" in result.output and "lr=0.0005" in result.output
    for name in ("qmix", "qtran", "coma", "roma"):  # value-based: Box worlds through the wrapper
        assert next(line for line in result.output.splitlines() if f" {name} " in line).count("discretised") == 1
    narrow = cli.invoke(app, ["algos"], env={"COLUMNS": "80"})  # the flags stay whole; the defaults move out
    assert narrow.exit_code == 0 and "central critic" in narrow.output and "lr=0.0005" not in narrow.output
    assert all(len(line) <= 80 for line in narrow.output.splitlines())
    detail = cli.invoke(app, ["algos", "qtran"], env={"COLUMNS": "400"})
    assert detail.exit_code == 0 and "lambda_opt" in detail.output and "0.005" in detail.output
    bad = cli.invoke(app, ["algos", "qmixx"])
    assert bad.exit_code == 2 and "qmix" in bad.stderr


# ---------------------------------------------------------------------------- shared pieces


def test_step_buffer_windows_are_consecutive_steps_of_one_world():
    spec = EnvSpec(2, 1, 1, gymnasium.spaces.Discrete(3))
    buf = StepBuffer(spec, capacity=3 * 10, carry_dim=0)  # 10 steps of 3 worlds
    for t in range(25):  # the ring wraps: steps 15..24 remain
        obs = np.array([[[t * 10 + w]] * 2 for w in range(3)], np.float32)
        buf.add({"obs": obs, "first": np.full(3, t % 4 == 0)})
    w = buf.sample_windows(np.random.default_rng(0), 64, 4)
    o = w["obs"][:, :, 0, 0]  # (L, M)
    assert o.shape == (4, 64) and (np.diff(o, axis=0) == 10).all()  # consecutive steps, one world each
    assert o.min() >= 150 and o.max() <= 249
    np.testing.assert_array_equal(w["first"], (o // 10) % 4 == 0)
    assert (buf.all()["obs"][:, 0, 0, 0] == np.arange(150, 250, 10)).all()


def test_step_buffer_checkpoint_stores_next_obs_once_and_restores_every_bit():
    """A checkpoint keeps next_* rows only at episode ends and the newest step; loading it gives
    back the ring bit for bit (-0.0 included), and a checkpoint without packing still loads."""
    spec = EnvSpec(2, 3, 4, gymnasium.spaces.Discrete(3))
    rng = np.random.default_rng(0)
    buf = StepBuffer(spec, capacity=2 * 40)  # 40 steps of 2 worlds; 55 added, so the ring wraps
    obs, state = rng.normal(size=(2, 2, 3)).astype(np.float32), rng.normal(size=(2, 4)).astype(np.float32)
    for t in range(55):
        nxt, nstate = rng.normal(size=obs.shape).astype(np.float32), rng.normal(size=state.shape).astype(np.float32)
        ends = np.array([t % 7 == 6, t % 11 == 10])
        nxt[ends, 0, 0] = 0.0
        buf.add({"obs": obs, "state": state, "masks": np.ones((2, 2), bool), "next_obs": nxt, "next_state": nstate,
                 "next_masks": np.ones((2, 2), bool), "truncated": ends})
        obs, state = nxt.copy(), nstate.copy()
        # a reset whose first obs differs from the last next_obs by a zero's sign only, and one of state
        obs[ends, 0, 0], state[ends] = -0.0, 0.5
    ckpt = buf.state_dict()
    assert "next_obs" not in ckpt["data"]
    stored = ckpt["packed"]["next_obs"]["rows"]
    assert len(stored) == (~ckpt["packed"]["next_obs"]["same"]).sum() < 0.25 * 40 * 2
    back = StepBuffer(spec, capacity=2 * 40)
    back.load_state_dict(ckpt)
    for k, v in buf.all().items():
        assert v.tobytes() == back.all()[k].tobytes(), k
    old = {**ckpt, "data": {**ckpt["data"], **{k: v for k, v in buf.all().items() if k.startswith("next_")}}}
    del old["packed"]
    legacy = StepBuffer(spec, capacity=2 * 40)
    legacy.load_state_dict(old)
    assert all(v.tobytes() == legacy.all()[k].tobytes() for k, v in buf.all().items())


def test_episode_tracker_flags_episode_starts_from_ends_and_restarts():
    tr = EpisodeTracker()

    def step(truncated, next_masks):
        B = len(truncated)
        z = np.zeros((B, 1))
        return Transition(z, z, z, z, z, z, z, np.array(next_masks), z, np.array(truncated), z, None)

    assert tr.first(step([False, False], [[True], [True]])).tolist() == [True, True]  # the very first step
    assert tr.first(step([False, True], [[False], [True]])).tolist() == [False, False]
    assert tr.first(step([False, False], [[True], [True]])).tolist() == [True, True]  # terminated / truncated
    tr.note_reset(np.array([True, False]))
    assert tr.first(step([False, False], [[True], [True]])).tolist() == [True, False]  # a restart by the runner
    assert EpsilonSchedule(1.0, 0.05, 100)(50) == pytest.approx(0.525) and EpsilonSchedule(1.0, 0.05, 100)(10**6) == 0.05


@pytest.mark.parametrize("agent_kind", ["plain", "roma"])
def test_agent_unroll_over_a_window_equals_acting_step_by_step_with_resets(agent_kind):
    """The window pass (input layer and head over the whole window, only the GRU sequential) gives
    what acting one step at a time gives, the state zeroed before each episode start but step 0."""
    from iso_mj.learners.offpolicy import AgentRNN
    from iso_mj.learners.roma import ROMAAgent

    torch.manual_seed(0)
    L, M, N, inp, H, A = 6, 3, 2, 5, 8, 4
    agent = AgentRNN(inp, H, A) if agent_kind == "plain" else ROMAAgent(inp, H, A, 3, 6, 7)
    x, h0 = torch.randn(L, M, N, inp), torch.randn(M, N, H)
    first = torch.zeros(L, M, dtype=torch.bool)
    first[0, 0] = first[2, 1] = first[4, 0] = True  # step 0's flag is ignored: it starts from h0
    q, hs = agent.unroll(x, h0, first)
    h = h0
    for t in range(L):
        if t > 0:
            h = torch.where(first[t][:, None, None], torch.zeros_like(h), h)
        q_t, h = agent.step(x[t], h)
        torch.testing.assert_close(q[t], q_t)
        torch.testing.assert_close(hs[t], h)
    assert q.shape == (L, M, N, A) and hs.shape == (L, M, N, H)


# ---------------------------------------------------------------------------- QMIX: monotonic mixing


def test_qmix_mixing_weights_are_non_negative_so_q_tot_is_monotonic_in_every_q_i():
    torch.manual_seed(0)
    N, S = 4, 7
    mixer = QMixer(N, S, 16, 8)
    with torch.no_grad():
        for p in mixer.parameters():
            p.normal_(0.0, 2.0)  # weights of both signs everywhere in the hypernetworks
    state = torch.randn(256, S)
    w1, _, w2, _ = mixer.weights(state)
    assert (w1 >= 0).all() and (w2 >= 0).all() and (w1 > 0).any()
    qs = torch.randn(256, N, requires_grad=True)
    q_tot = mixer(qs, state)
    (grad,) = torch.autograd.grad(q_tot.sum(), qs)
    assert (grad >= 0).all()
    for i in range(N):
        for delta in (1e-3, 0.5, 10.0):
            up = qs.detach().clone()
            up[:, i] += delta
            assert (mixer(up, state) >= q_tot.detach() - 1e-5).all()
    # and the mixer is not trivially constant: raising a Q_i does raise Q_tot somewhere
    assert (mixer(qs.detach() + 1.0, state) > q_tot.detach() + 1e-3).any()


# ---------------------------------------------------------------------------- QTRAN: the factorisation conditions


def _matrix_game_losses(q1, q2, q_jt, v):
    """L_opt, L_nopt over every joint action of a 2-agent matrix game (batch = joint actions)."""
    q1, q2, q_jt = map(torch.as_tensor, (q1, q2, q_jt))
    a1, a2 = torch.meshgrid(torch.arange(len(q1)), torch.arange(len(q2)), indexing="ij")
    a1, a2 = a1.reshape(-1), a2.reshape(-1)
    g1, g2 = q1.argmax(), q2.argmax()
    n = len(a1)
    return constraint_losses(q_sum_greedy=(q1[g1] + q2[g2]).expand(n), q_jt_greedy=q_jt[g1, g2].expand(n),
                             q_sum_taken=q1[a1] + q2[a2], q_jt_taken=q_jt[a1, a2], v=torch.full((n,), float(v)))


def test_qtran_constraint_losses_vanish_on_a_factorisable_game_and_not_on_a_non_factorisable_one():
    q1, q2 = torch.tensor([1.0, 3.0, -2.0]), torch.tensor([0.5, -1.0, 2.0])
    factorisable = q1[:, None] + q2[None, :] + 4.0  # Q_jt = Q_1 + Q_2 + const
    l_opt, l_nopt = _matrix_game_losses(q1, q2, factorisable, v=4.0)
    assert float(l_opt) == pytest.approx(0.0, abs=1e-10) and float(l_nopt) == pytest.approx(0.0, abs=1e-10)
    # the paper's non-monotonic matrix game (Table 1): the optimum (0, 0) is hidden by the -12s
    game = torch.tensor([[8.0, -12.0, -12.0], [-12.0, 0.0, 0.0], [-12.0, 0.0, 0.0]])
    p1 = p2 = torch.tensor([-5.0, 0.1, 0.0])  # individual greedy action 1: not Q_jt's argmax
    for v in np.linspace(-30, 30, 121):
        l_opt, l_nopt = _matrix_game_losses(p1, p2, game, v=v)
        assert float(l_opt) + float(l_nopt) > 1e-2, v
    # and the losses do not vanish for a wrong V on the factorisable game either
    assert float(sum(_matrix_game_losses(q1, q2, factorisable, v=0.0))) > 1.0


# ---------------------------------------------------------------------------- MADDPG: who sees what


@pytest.mark.parametrize("shared", [False, True])
def test_maddpg_critic_sees_all_actions_and_each_actor_only_its_own_observation(shared):
    N, d, S, A = 3, 5, 6, 4
    spec = EnvSpec(N, d, S, gymnasium.spaces.Discrete(A))
    learner = make_learner("maddpg", spec, {"actor_hidden": [8], "critic_hidden": [8], "shared_actor": shared}, seed=0)
    obs = torch.randn(2, N, d, requires_grad=True)
    out = learner.actor_out(obs)
    for i in range(N):
        (g,) = torch.autograd.grad(out[:, i].sum(), obs, retain_graph=True)
        assert g[:, i].abs().sum() > 0
        assert (g[:, [j for j in range(N) if j != i]] == 0).all()
    state = torch.randn(2, S)
    actions = torch.softmax(torch.randn(2, N, A), -1).requires_grad_(True)
    q = learner.q_values(state, actions, torch.ones(2, N, dtype=torch.bool))
    assert q.shape == (2, N)
    for i in range(N):
        (g,) = torch.autograd.grad(q[:, i].sum(), actions, retain_graph=True)
        for j in range(N):
            assert g[:, j].abs().sum() > 0, (i, j)  # critic i reads every agent's action
    # separate networks per agent: perturbing actor 0's weights moves only agent 0's output;
    # shared: one network, and perturbing the weights of its agent-0 id input does the same
    first = learner.actor.layers[0].weight
    assert first.shape == ((1, d + N, 8) if shared else (N, d, 8))
    with torch.no_grad():
        before = learner.actor_out(obs).clone()
        if shared:
            first[0, d] += 1.0  # the id column of agent 0
        else:
            first[0] += 1.0
        after = learner.actor_out(obs)
    assert not torch.allclose(after[:, 0], before[:, 0]) and torch.equal(after[:, 1:], before[:, 1:])
    if shared:  # the same observation gives different agents different outputs only through the id
        same = torch.randn(1, d).expand(N, d)[None]
        out = learner.actor_out(same)[0]
        assert not torch.allclose(out[0], out[1])


def test_a_maddpg_checkpoint_from_before_shared_actor_loads_with_one_actor_per_agent():
    # Checkpoints written before MADDPGConfig.shared_actor existed lack the key; their actors were unshared.
    from iso_mj.experiment.checkpoints import learner_from_checkpoint

    spec = EnvSpec(3, 5, 6, gymnasium.spaces.Discrete(4))
    old = make_learner("maddpg", spec, {"actor_hidden": [8], "critic_hidden": [8], "shared_actor": False}, seed=0)
    config = old.config.model_dump()
    del config["shared_actor"]
    payload = {"spec": spec.to_dict(), "learner": "maddpg", "learner_config": config, "seed": 0,
               "learner_state": old.state_dict(include_buffer=False)}
    back = learner_from_checkpoint(payload)
    assert not back.config.shared_actor and back.actor.layers[0].weight.shape == (3, 5, 8)
    assert make_learner("maddpg", spec, {}, seed=0).config.shared_actor  # the default now
    obs = torch.randn(2, 3, 5)
    assert torch.equal(back.actor_out(obs), old.actor_out(obs))


@pytest.mark.parametrize("hard", [False, True])
def test_maddpg_policy_action_is_the_gumbel_sample_soft_or_one_hot_with_its_gradient(hard):
    """gumbel_hard: the critic gets the one-hot argmax of the same Gumbel sample, gradients straight
    through the soft one; off: the soft sample itself.  Both logged Q targets come from each update."""
    spec = EnvSpec(2, 3, 4, gymnasium.spaces.Discrete(5))
    learner = make_learner("maddpg", spec, {"actor_hidden": [8], "critic_hidden": [8], "gumbel_hard": hard}, seed=0)
    logits = torch.randn(6, 2, 5, requires_grad=True)
    learner.torch_gen.manual_seed(1)
    a = learner._policy(logits)
    learner.torch_gen.manual_seed(1)
    soft = learner._gumbel_soft(logits.detach())
    if hard:
        assert torch.equal(a.detach(), torch.nn.functional.one_hot(soft.argmax(-1), 5).float())
    else:
        assert torch.allclose(a.detach(), soft) and (a.detach() < 1).all()
    (g,) = torch.autograd.grad((a * torch.arange(5.0)).sum(), logits)
    assert g.abs().sum() > 0  # the actor still gets a gradient through the one-hot
    rng = np.random.default_rng(0)

    def noise(*shape):
        return rng.normal(size=(4, *shape)).astype(np.float32)

    for _ in range(4):  # an update on random transitions logs the target at both inputs
        learner.buffer.add({"obs": noise(2, 3), "state": noise(4), "masks": np.ones((4, 2), bool),
                            "actions": rng.integers(0, 5, (4, 2)), "rewards": noise(2), "next_obs": noise(2, 3),
                            "next_state": noise(4), "next_masks": np.ones((4, 2), bool),
                            "terminated": np.zeros((4, 2), bool)})
    logs = learner._update_once()
    assert np.isfinite(logs["critic/q_next_soft"]) and np.isfinite(logs["critic/q_next_hard"])
    assert logs["critic/q_next_soft"] != logs["critic/q_next_hard"]


# ---------------------------------------------------------------------------- COMA: the counterfactual baseline


def test_coma_baseline_is_the_expectation_of_q_over_the_agents_own_actions():
    q_all = torch.tensor([[[1.0, 4.0, -2.0], [0.0, 3.0, 6.0]]])  # (1 sample, 2 agents, 3 own actions)
    pi = torch.tensor([[[0.2, 0.5, 0.3], [0.6, 0.3, 0.1]]])
    actions = torch.tensor([[1, 2]])
    q_taken, baseline, adv = counterfactual_advantage(q_all, pi, actions)
    hand = [0.2 * 1 + 0.5 * 4 + 0.3 * -2, 0.6 * 0 + 0.3 * 3 + 0.1 * 6]  # 1.6, 1.5
    assert baseline[0].tolist() == pytest.approx(hand)
    assert q_taken[0].tolist() == [4.0, 6.0] and adv[0].tolist() == pytest.approx([4.0 - 1.6, 6.0 - 1.5])


def test_coma_acts_and_learns_on_the_epsilon_floored_policy_and_the_floor_anneals():
    spec = EnvSpec(2, 4, 4, gymnasium.spaces.Discrete(3))
    coma = make_learner("coma", spec, {"rnn_hidden": 8, "critic_hidden": [16], "epsilon_start": 0.5,
                                       "epsilon_finish": 0.01, "epsilon_anneal_steps": 100}, seed=0)
    logits = torch.tensor([[[50.0, 0.0, 0.0], [0.0, 0.0, 50.0]]])  # softmax all but one-hot
    assert coma._policy(logits)[0, 0].tolist() == pytest.approx([0.5 + 0.5 / 3, 0.5 / 3, 0.5 / 3])
    counts = np.bincount(coma._sample(logits.expand(500, 2, 3)).numpy()[:, 0], minlength=3)
    assert counts[1] > 50 and counts[2] > 50  # a third of the floor's mass each: ~83 of 500
    batch = Transition(obs=np.zeros((2, 2, 4), np.float32), state=np.zeros((2, 4), np.float32),
                       actions=np.zeros((2, 2), np.int64), rewards=np.zeros((2, 2), np.float32),
                       next_obs=np.zeros((2, 2, 4), np.float32), next_state=np.zeros((2, 4), np.float32),
                       masks=np.ones((2, 2), bool), next_masks=np.ones((2, 2), bool), terminated=np.zeros((2, 2), bool),
                       truncated=np.zeros(2, bool), labels=np.full((2, 2), -1), carry=None)
    for _ in range(60):  # 120 env steps (2 worlds), past the 100-step anneal, short of a rollout (128)
        coma.observe(batch)
    assert coma.env_steps == 120
    assert coma._policy(logits)[0, 0].tolist() == pytest.approx([0.99 + 0.01 / 3, 0.01 / 3, 0.01 / 3])
    restored = make_learner("coma", spec, {"rnn_hidden": 8, "critic_hidden": [16], "epsilon_anneal_steps": 100}, seed=1)
    restored.load_state_dict(coma.state_dict())
    assert restored.env_steps == 120  # a resumed run keeps its place on the anneal


def test_coma_critic_row_i_varies_the_own_action_with_the_others_fixed():
    torch.manual_seed(0)
    N, d, S, A = 3, 4, 5, 3
    critic = COMACritic(S, d, N, A, (16,))
    state, obs = torch.randn(1, S), torch.randn(1, N, d)
    present = torch.ones(1, N, dtype=torch.bool)
    u = torch.nn.functional.one_hot(torch.tensor([[0, 1, 2]]), A).float()
    q = critic(state, obs, u, present)  # (1, N, A): Q_i(s, (u^-i, a)) for every own action a
    for i in range(N):
        own = u.clone()
        own[0, i] = torch.nn.functional.one_hot(torch.tensor((int(u[0, i].argmax()) + 1) % A), A).float()
        assert torch.equal(critic(state, obs, own, present)[0, i], q[0, i])  # own action is not an input
        other = u.clone()
        j = (i + 1) % N
        other[0, j] = torch.nn.functional.one_hot(torch.tensor((int(u[0, j].argmax()) + 1) % A), A).float()
        assert not torch.allclose(critic(state, obs, other, present)[0, i], q[0, i])  # the others' are
