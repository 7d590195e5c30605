"""MAT and ROMA (issue 14): MAT's decoder for agent k reads only the actions of agents before
k, acting auto-regressively agrees with the teacher-forced training pass, minibatches keep
team-steps whole; ROMA's role distributions are per agent, its losses are finite and
differentiable and ignore agents out of play.  (Both run on every world, with exact resume,
in test_baselines.py.)"""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
import torch
from pettingzoo import ParallelEnv
from typer.testing import CliRunner

from iso_mj.cli import app
from iso_mj.worlds import make_env
from iso_mj.experiment.runner import env_spec, train
from iso_mj.learners.base import _MODULES, EnvSpec, Transition, make_learner
from iso_mj.learners.roma import role_losses

MAT_TINY = dict(d_model=16, heads=2, layers=2, rollout_length=8, epochs=1, minibatches=2)
ROMA_TINY = dict(rnn_hidden=8, role_dim=8, role_hidden=8, batch_size=4, seq_len=5, learning_starts=8, update_every=4,
                 buffer_size=200)


def _spec(box: bool, N: int = 4, d: int = 5) -> EnvSpec:
    space = gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32) if box else gymnasium.spaces.Discrete(3, start=0)
    return EnvSpec(N, d, 7, space)


def _actions(spec: EnvSpec, M: int, g: torch.Generator) -> torch.Tensor:
    if spec.discrete:
        return torch.randint(0, spec.action_dim, (M, spec.n_agents), generator=g)
    return torch.rand(M, spec.n_agents, spec.action_dim, generator=g) * 2 - 1


def _other(spec: EnvSpec, a: torch.Tensor) -> torch.Tensor:
    """A different action for every row of `a` (M,) or (M, A)."""
    return (a + 1) % spec.action_dim if spec.discrete else -a - 0.5


# ---------------------------------------------------------------------------------------- MAT


@pytest.mark.parametrize("box", [False, True])
def test_mat_decoder_for_agent_k_reads_only_the_actions_of_agents_before_k(box):
    spec = _spec(box)
    N = spec.n_agents
    mat = make_learner("mat", spec, MAT_TINY, seed=0)
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():  # MAT's init (gain 0.01) leaves the actions' effect tiny: weights of any size instead
        for p in [*mat.encoder.parameters(), *mat.decoder.parameters()]:
            p.copy_(torch.randn(p.shape, generator=g) * 0.5)
    M = 32
    obs = torch.randn(M, N, spec.obs_dim, generator=g)
    masks = torch.ones(M, N, dtype=torch.bool)
    actions = _actions(spec, M, g)
    with torch.no_grad():
        base = mat.decode(obs, actions, masks)
        assert base.shape == (M, N, spec.action_dim)
        for j in range(N):
            changed = actions.clone()
            changed[:, j] = _other(spec, actions[:, j])
            out = mat.decode(obs, changed, masks)
            for k in range(N):
                diff = (out[:, k] - base[:, k]).abs().max()
                if j >= k:  # agent j acts at or after k: invisible to k
                    assert diff <= 1e-7, (j, k, float(diff))
                else:  # agent j acts before k: k's output moves
                    assert diff > 1e-5, (j, k, float(diff))
        # while every agent's output reads every agent's observation (the encoder attends to all)
        for j in range(N):
            moved = obs.clone()
            moved[:, j] = torch.randn(M, spec.obs_dim, generator=g)  # (a constant shift would vanish in LayerNorm)
            out = mat.decode(moved, actions, masks)
            assert ((out - base).abs().amax((0, 2)) > 1e-4).all(), j


@pytest.mark.parametrize("box", [False, True])
def test_mat_acting_auto_regressively_agrees_with_the_teacher_forced_pass(box):
    spec = _spec(box)
    mat = make_learner("mat", spec, MAT_TINY, seed=1)
    rng = np.random.default_rng(0)
    obs = rng.standard_normal((16, spec.n_agents, spec.obs_dim)).astype(np.float32)
    masks = rng.random((16, spec.n_agents)) > 0.25
    greedy = mat.act(obs, masks, explore=False).actions
    o, m = torch.as_tensor(obs), torch.as_tensor(masks)
    with torch.no_grad():
        if spec.discrete:
            forced = mat.decode(o, torch.as_tensor(greedy), m).argmax(-1).numpy()
            np.testing.assert_array_equal(forced, greedy)
        else:  # the greedy action is the mean given the earlier agents' means (in normalised units here: [-1, 1])
            raw = torch.as_tensor(mat._from_env(greedy))
            means = mat.decode(o, raw, m).numpy()
            np.testing.assert_allclose(np.clip(means, -1, 1), greedy, atol=1e-5)
    # and sampling explores: somewhere it differs from the greedy actions
    sampled = mat.act(obs, masks, explore=True).actions
    assert not np.array_equal(sampled, greedy)


def test_mat_minibatches_hold_whole_team_steps_and_every_agent_step_once():
    spec = _spec(False, N=3)
    mat = make_learner("mat", spec, MAT_TINY, seed=0)
    rng = np.random.default_rng(2)
    sel = torch.as_tensor(rng.random(40 * 3) > 0.3)
    rows = sel.nonzero().squeeze(-1)
    mbs = mat._minibatches(sel, 4)
    assert len(mbs) == 4
    seen = torch.cat(mbs)
    assert sorted(seen.tolist()) == list(range(len(rows)))
    teams = [set((rows[mb] // 3).tolist()) for mb in mbs]
    for a in range(4):
        for b in range(a + 1, 4):
            assert not teams[a] & teams[b]  # a team-step is never split across minibatches
    assert max(map(len, mbs)) - min(map(len, mbs)) <= 3 * 2  # balanced up to a few teams


def test_mat_optimisers_share_no_parameter_and_cover_the_transformer():
    spec = _spec(True)
    mat = make_learner("mat", spec, MAT_TINY, seed=0)
    a = {id(p) for p in mat.actor_opt.param_groups[0]["params"]}
    c = {id(p) for g in mat.critic_opt.param_groups for p in g["params"]}
    assert not a & c
    everything = {id(p) for p in [*mat.encoder.parameters(), *mat.decoder.parameters(), mat.log_std]}
    assert a | c == everything
    # the policy loss reaches the encoder (its representations feed the decoder)
    x = mat._rows(torch.randn(2, 4, spec.obs_dim), mat._tokens(torch.zeros(2, 4, 2), torch.ones(2, 4, dtype=torch.bool)))
    mat.actor(x).sum().backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in mat.encoder.parameters())


def test_mat_update_runs_and_changes_both_nets():
    spec = env_spec(make_env("navigation", n_agents=3, max_steps=10))
    mat = make_learner("mat", spec, MAT_TINY, seed=0)
    before = [p.detach().clone() for p in [*mat.encoder.parameters(), *mat.decoder.parameters()]]
    rng = np.random.default_rng(0)
    B, N, d, S = 2, 3, spec.obs_dim, spec.state_dim
    f = lambda *s: rng.standard_normal(s).astype(np.float32)  # noqa: E731
    for _ in range(8):
        obs, masks = f(B, N, d), np.ones((B, N), bool)
        a = mat.act(obs, masks, explore=True).actions
        mat.observe(Transition(obs, f(B, S), masks, a, f(B, N), f(B, N, d), f(B, S), masks, np.zeros((B, N), bool),
                               np.zeros(B, bool), np.full((B, N), -1), None))
    m = mat.update()
    assert m["train/agent_steps"] == 8 * B * N and np.isfinite(m["losses/actor"]) and np.isfinite(m["losses/critic"])
    n_enc = len(list(mat.encoder.parameters()))
    moved = [not torch.equal(x, y) for x, y in zip(before, [*mat.encoder.parameters(), *mat.decoder.parameters()])]
    assert any(moved[:n_enc]) and any(moved[n_enc:])  # the critic's optimiser and the actor's both stepped


@pytest.mark.parametrize("box", [False, True])
def test_mat_one_encoder_pass_gives_the_two_pass_policy_values_and_gradients(box):
    """The PPO epochs run the encoder once for the policy and the values (MAT._policy_and_value);
    MAPPO's default runs the actor's and the critic's nets apart. Same outputs, same gradients."""
    spec = _spec(box)
    mat = make_learner("mat", spec, MAT_TINY, seed=0)
    g = torch.Generator().manual_seed(0)
    M, N = 6, spec.n_agents
    obs = torch.randn(M, N, spec.obs_dim, generator=g)
    masks = torch.ones(M, N, dtype=torch.bool)
    t = {"obs": obs, "actions": _actions(spec, M, g), "masks": masks}
    pick = torch.randperm(M * N, generator=g)[:15]  # a minibatch of agent-steps, teams split
    xa = mat._actor_features(t).reshape(M * N, -1)[pick]
    xc = mat._critic_features(t).reshape(M * N, -1)[pick]
    grads = []
    for fn in (lambda: mat._policy_and_value(xa, xc), lambda: (mat._dist(xa), mat._critic_forward(xc))):
        dist, v = fn()
        mean = dist.logits if not box else dist.mean
        for p in mat.encoder.parameters():
            p.grad = None
        for p in mat.decoder.parameters():
            p.grad = None
        (mean.square().sum() + v.square().sum()).backward()
        grads.append((mean.detach(), v.detach(), [p.grad.clone() for p in [*mat.encoder.parameters(),
                                                                            *mat.decoder.parameters()]]))
    (m1, v1, g1), (m2, v2, g2) = grads
    assert v1.shape == (15, 1) and torch.allclose(m1, m2, atol=1e-6) and torch.allclose(v1, v2, atol=1e-6)
    assert all(torch.allclose(a, b, atol=1e-5) for a, b in zip(g1, g2))


class FollowTheLeader(ParallelEnv):
    """Two agents, 6 steps, Discrete(3), noise observations: agent 0 is paid for action 2, agent 1
    for doing what agent 0 does (a team that acts in order can condition on the leader)."""

    metadata = {"name": "follow_the_leader_v0"}
    possible_agents = ["a", "b"]

    def observation_space(self, agent):
        return gymnasium.spaces.Box(-5.0, 5.0, (3,), np.float32)

    def action_space(self, agent):
        return gymnasium.spaces.Discrete(3)

    def _o(self):
        return {a: self.rng.standard_normal(3).astype(np.float32) for a in self.agents}

    def reset(self, seed=None, options=None):
        self.rng = np.random.default_rng(seed)
        self.agents, self.t = list(self.possible_agents), 0
        return self._o(), {a: {} for a in self.agents}

    def step(self, actions):
        self.t += 1
        a, b = int(actions["a"]), int(actions["b"])
        rew = {"a": float(a == 2), "b": float(b == a)}
        obs = self._o()
        done = self.t >= 6
        self.agents = [] if done else self.agents
        return obs, rew, {k: False for k in obs}, {k: done for k in obs}, {k: {} for k in obs}


def test_mat_learns_to_lead_and_follow(tmp_path):
    cfg = dict(d_model=16, heads=2, layers=1, rollout_length=24, epochs=4, minibatches=2, lr_actor=3e-3, lr_critic=3e-3)
    run = {"num_envs": 2, "eval_episodes": 4}
    before = train(lambda i: FollowTheLeader(), "mat", {**run, "steps": 1, "eval_every": 1}, cfg, out=tmp_path / "a")
    after = train(lambda i: FollowTheLeader(), "mat", {**run, "steps": 1536, "eval_every": 1536}, cfg, out=tmp_path / "b")
    assert before["acr"] < 12  # greedy at init: one arbitrary action each, not both paid
    assert after["acr"] == 12.0  # 2 agents x 6 steps, both paid at every step


# ---------------------------------------------------------------------------------------- ROMA


def test_roma_role_distributions_are_per_agent():
    spec = _spec(False)
    roma = make_learner("roma", spec, ROMA_TINY, seed=0)
    B, N, K = 6, spec.n_agents, roma.config.n_roles
    g = torch.Generator().manual_seed(0)
    obs = torch.randn(B, N, spec.obs_dim, generator=g) * 3
    h = torch.randn(B, N, roma.H, generator=g)
    with torch.no_grad():
        p, q = roma.role_distributions(obs, h)
    for dist in (p, q):
        assert dist.shape == (B, N, K) and (dist >= 0).all()
        torch.testing.assert_close(dist.sum(-1), torch.ones(B, N))
        for i in range(N):
            for j in range(i + 1, N):
                assert (dist[:, i] - dist[:, j]).abs().max() > 1e-3  # different inputs, different roles
    # agent i's role reads its own observation only
    moved = obs.clone()
    moved[:, 0] += 5.0
    with torch.no_grad():
        p2, _ = roma.role_distributions(moved, h)
    assert (p2[:, 0] - p[:, 0]).abs().max() > 1e-3 and torch.equal(p2[:, 1:], p[:, 1:])
    # and the role conditions the agent's Q values through the role decoder
    x = torch.cat([obs, torch.eye(N).expand(B, N, N)], -1)
    with torch.no_grad():
        q_before, _ = roma.agent.step(x, h)
        roma.agent.role_embed.add_(torch.randn(roma.agent.role_embed.shape, generator=g))
        q_after, _ = roma.agent.step(x, h)
    assert (q_after - q_before).abs().max() > 1e-4


def _filled_roma(seed: int = 0):
    spec = env_spec(make_env("navigation", n_agents=3, max_steps=10))
    roma = make_learner("roma", spec, ROMA_TINY, seed=seed)
    rng = np.random.default_rng(seed)
    B, N, d, S = 2, 3, spec.obs_dim, spec.state_dim
    f = lambda *s: rng.standard_normal(s).astype(np.float32)  # noqa: E731
    carry = roma.initial_carry(B)
    for t in range(12):
        obs, masks = f(B, N, d), rng.random((B, N)) > 0.2
        out = roma.act(obs, masks, explore=True, carry=carry)
        roma.observe(Transition(obs, f(B, S), masks, out.actions, f(B, N), f(B, N, d), f(B, S), masks,
                                np.zeros((B, N), bool), np.zeros(B, bool), np.full((B, N), -1), carry))
        carry = out.carry
    return roma


def test_roma_losses_are_finite_and_differentiable():
    roma = _filled_roma()
    b = roma._window()
    loss, metrics = roma._loss(b)
    assert torch.isfinite(loss)
    for key in ("losses/td", "losses/role_mi", "losses/role_dissimilarity", "roles/entropy", "roles/kl"):
        assert np.isfinite(metrics[key]), key
    assert metrics["roles/entropy"] <= np.log(roma.config.n_roles) + 1e-6
    roma.opt.zero_grad()
    loss.backward()
    for name in ("role_encoder", "traj_encoder", "dissimilarity", "decoder"):
        grads = [p.grad for p in getattr(roma.agent, name).parameters()]
        assert all(gr is not None and torch.isfinite(gr).all() for gr in grads), name
        assert any(gr.abs().sum() > 0 for gr in grads), name
    assert roma.agent.role_embed.grad is not None and torch.isfinite(roma.agent.role_embed.grad).all()
    # the role losses alone reach the role and trajectory encoders and the dissimilarity net
    g = torch.Generator().manual_seed(1)
    N, K, E = 4, roma.config.n_roles, roma.config.role_dim
    logits_p = torch.randn(8, N, K, generator=g, requires_grad=True)
    logits_q = torch.randn(8, N, K, generator=g, requires_grad=True)
    logp, logq = logits_p.log_softmax(-1), logits_q.log_softmax(-1)
    terms = role_losses(roma.agent, logp, logq, roma.agent.role(logp), torch.ones(8, N, dtype=torch.bool))
    total = sum(terms[k] for k in ("entropy", "kl", "dissimilarity_loss"))
    assert torch.isfinite(total)
    gp, gq = torch.autograd.grad(total, (logits_p, logits_q))
    assert torch.isfinite(gp).all() and torch.isfinite(gq).all() and gp.abs().sum() > 0 and gq.abs().sum() > 0


def test_roma_role_losses_ignore_agents_out_of_play():
    roma = make_learner("roma", _spec(False), ROMA_TINY, seed=0)
    g = torch.Generator().manual_seed(3)
    N, K = 4, roma.config.n_roles
    logp = torch.randn(8, N, K, generator=g).log_softmax(-1)
    logq = torch.randn(8, N, K, generator=g).log_softmax(-1)
    masks = torch.ones(8, N, dtype=torch.bool)
    masks[:, 3] = False
    masks[0, 1:] = False  # a team-step with one agent in play: no pairs
    ref = role_losses(roma.agent, logp, logq, roma.agent.role(logp), masks)
    noisy_p, noisy_q = logp.clone(), logq.clone()
    noisy_p[~masks] = torch.randn(int((~masks).sum()), K, generator=g).log_softmax(-1)
    noisy_q[~masks] = torch.randn(int((~masks).sum()), K, generator=g).log_softmax(-1)
    out = role_losses(roma.agent, noisy_p, noisy_q, roma.agent.role(noisy_p), masks)
    for k in ref:
        torch.testing.assert_close(out[k], ref[k])
    assert torch.isfinite(ref["dissimilarity_loss"]) and float(ref["dissimilarity_loss"].detach()) != 0.0


# ---------------------------------------------------------------------------------------- the CLI


def test_cli_algos_lists_every_registered_learner():
    result = CliRunner().invoke(app, ["algos"], env={"COLUMNS": "400"})
    assert result.exit_code == 0, result.output
    assert "does not import" not in result.output
    for name in (*_MODULES, "random"):
        assert name in result.output, name
    assert {"mat", "roma"} <= set(_MODULES) and len(_MODULES) >= 9
    detail = CliRunner().invoke(app, ["algos", "roma"], env={"COLUMNS": "400"})
    assert detail.exit_code == 0 and "n_roles" in detail.output and "role_dim" in detail.output
