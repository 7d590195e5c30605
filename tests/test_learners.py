"""MAPPO and IPPO: GAE by hand, every world through the runner, exact resume, masks,
Box actions, and learning a task where one action pays."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium
import numpy as np
import pytest
import torch
from pettingzoo import ParallelEnv

from iso_mj.config import ConfigError
from iso_mj.worlds import make_env
from iso_mj.worlds.registry import WORLDS
from iso_mj.experiment.runner import SUMMARY_KEYS, env_spec, train
from iso_mj.learners.base import LEARNERS, Transition, learner_config, make_learner
from iso_mj.learners.ippo import IPPO
from iso_mj.learners.mappo import MAPPO, continuation, gae
from resume_helpers import Kill, KillAt, curve

ALGOS = ["mappo", "ippo"]
TINY = dict(actor_hidden=[16], critic_hidden=[16], rollout_length=16, epochs=2, minibatches=2)


# ---------------------------------------------------------------------------
# GAE
# ---------------------------------------------------------------------------


def test_gae_and_continuation_match_a_hand_computation():
    """One world, two slots, T = 4, gamma 0.9, lambda 0.5.

    t=0: both in play.  t=1: the world truncates (time limit).  t=2: a new episode (its state is
    not t=1's next_state); slot 0 terminates.  t=3: slot 0 out of play; slot 1 in play, the last
    step of the rollout."""
    gamma, lam = 0.9, 0.5
    state = np.array([[0.0], [1.0], [5.0], [6.0]], np.float32)[:, None, :]  # (T, B=1, S=1)
    next_state = np.array([[1.0], [2.0], [6.0], [7.0]], np.float32)[:, None, :]
    masks = np.array([[1, 1], [1, 1], [1, 1], [0, 1]], bool)[:, None]
    next_masks = np.array([[1, 1], [1, 1], [0, 1], [0, 1]], bool)[:, None]
    truncated = np.array([0, 1, 0, 0], bool)[:, None]
    cont = continuation(state, next_state, masks, next_masks, truncated)
    # slot 0: t0 -> t1 continues; t1 truncated; t2 terminated; t3 (out of play) nothing after the rollout
    # slot 1: t0 -> t1; t1 truncated; t2 -> t3; t3 is the rollout's last step
    assert cont[:, 0].tolist() == [[True, True], [False, False], [False, True], [False, False]]

    r = np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0], [0.0, 7.0]], np.float32)[:, None]
    v = np.array([[10.0, 20.0], [11.0, 21.0], [12.0, 22.0], [0.0, 23.0]], np.float32)[:, None]
    nv = np.array([[11.0, 21.0], [30.0, 40.0], [99.0, 23.0], [0.0, 50.0]], np.float32)[:, None]
    adv, ret = gae(r, v, nv, next_masks.astype(np.float32), cont.astype(np.float32), gamma, lam)

    # slot 0
    d1 = 3 + gamma * 30 - 11  # truncated: bootstrap from the real last state's value
    d0 = 1 + gamma * 11 - 10
    d2 = 5 - 12  # terminated: V(s') = 99 must not count
    a0 = [d0 + gamma * lam * d1, d1, d2, 0.0]
    # slot 1
    e3 = 7 + gamma * 50 - 23  # the rollout ends: bootstrap, nothing after
    e2 = 6 + gamma * 23 - 22
    e1 = 4 + gamma * 40 - 21
    e0 = 2 + gamma * 21 - 20
    a1 = [e0 + gamma * lam * e1, e1, e2 + gamma * lam * e3, e3]
    np.testing.assert_allclose(adv[:, 0, 0], a0, rtol=1e-6)
    np.testing.assert_allclose(adv[:, 0, 1], a1, rtol=1e-6)
    np.testing.assert_allclose(ret, adv + v, rtol=1e-6)


# ---------------------------------------------------------------------------
# Registry and config
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("algo", ALGOS)
def test_config_defaults_are_table_6_and_every_field_is_described(algo):
    cfg = learner_config(algo)
    assert cfg.actor_hidden == (64, 64) and cfg.critic_hidden == (64, 64)
    assert cfg.clip == 0.2 and cfg.gae_lambda == 0.95
    for name, field in type(cfg).model_fields.items():
        assert field.description, f"{algo}.{name} has no description"
    with pytest.raises(ConfigError, match="clipp"):
        learner_config(algo, {"clipp": 0.1})


def test_ippo_reuses_mappo_and_differs_only_in_the_value_input():
    assert LEARNERS["ippo"].cls is IPPO and issubclass(IPPO, MAPPO)
    spec = env_spec(make_env("navigation", n_agents=3, max_steps=10))
    m, i = make_learner("mappo", spec, seed=0), make_learner("ippo", spec, seed=0)
    assert m.centralised_critic and not i.centralised_critic
    # MAPPO: the agent-specific state [s, o_i, id_i]; without critic_obs, [s, id_i]; IPPO: [o_i, id_i].
    assert m.critic[0].in_features == spec.state_dim + spec.obs_dim + 3 and i.critic[0].in_features == spec.obs_dim + 3
    plain = make_learner("mappo", spec, {"critic_obs": False}, seed=0)
    assert plain.critic[0].in_features == spec.state_dim + 3
    for pm, pi in zip(m.actor.parameters(), i.actor.parameters()):  # same seed: the same actor
        assert torch.equal(pm, pi)


# ---------------------------------------------------------------------------
# Every world through the runner
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("world", sorted(WORLDS))
@pytest.mark.parametrize("algo", ALGOS)
def test_runs_end_to_end_on_every_world(algo, world, tmp_path):
    n = 3
    s = train(lambda i: make_env(world, n_agents=n, max_steps=15), algo,
              {"steps": 96, "seed": 0, "num_envs": 2, "eval_every": 48, "eval_episodes": 1},
              TINY, out=tmp_path, meta={"world": world, "n_agents": n})
    assert set(SUMMARY_KEYS) <= set(s) and s["env_steps"] == 96
    assert s["updates"] == 3  # one per 16 steps x 2 worlds
    last = json.loads((tmp_path / "metrics.jsonl").read_text().splitlines()[-1])
    for key in ("losses/actor", "losses/critic", "actor/entropy", "critic/explained_variance", "grad_norm/actor"):
        assert np.isfinite(last[key]), key
    assert json.loads((tmp_path / "config.json").read_text())["learner"] == algo


# ---------------------------------------------------------------------------
# Resume
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("algo,world", [("mappo", "navigation"), ("ippo", "defense")])  # Discrete, Box
def test_resume_after_a_kill_continues_the_same_curve(algo, world, tmp_path):
    def factory(i):
        return make_env(world, n_agents=3, max_steps=25)

    # 40 env steps between checkpoints, 32 per rollout: checkpoints fall mid-rollout
    run = {"steps": 160, "seed": 3, "num_envs": 2, "eval_every": 40, "eval_episodes": 1}
    full = train(factory, algo, run, TINY, out=tmp_path / "a")
    with pytest.raises(Kill):
        train(factory, algo, run, TINY, out=tmp_path / "b", callbacks=[KillAt(2)])
    assert len(curve(tmp_path / "b")) == 2
    resumed = train(factory, algo, run, TINY, out=tmp_path / "b", resume=True)
    a, b = curve(tmp_path / "a"), curve(tmp_path / "b")
    assert a == b and "losses/critic" in a[-1]
    for key in ("tsr", "acr", "env_steps", "updates", "episodes"):
        assert resumed[key] == full[key]


def test_state_dict_round_trip_gives_the_same_actions_and_updates():
    spec = env_spec(make_env("defense", n_agents=3, max_steps=10))
    a = make_learner("mappo", spec, TINY, seed=1)
    rng = np.random.default_rng(0)
    for _ in range(5):
        a.observe(random_transition(spec, rng, B=2))
    b = make_learner("mappo", spec, TINY, seed=99)
    b.load_state_dict(a.state_dict())
    obs, masks = rng.standard_normal((2, 3, spec.obs_dim)).astype(np.float32), np.ones((2, 3), bool)
    np.testing.assert_array_equal(a.act(obs, masks, True).actions, b.act(obs, masks, True).actions)
    batches = [random_transition(spec, rng, B=2) for _ in range(11)]
    for x in batches:
        a.observe(x)
        b.observe(x)
    ma, mb = a.update(), b.update()
    assert ma and ma == mb
    for pa, pb in zip(a.actor.parameters(), b.actor.parameters()):
        assert torch.equal(pa, pb)


# ---------------------------------------------------------------------------
# Masks, Box actions
# ---------------------------------------------------------------------------


def random_transition(spec, rng, B=2, masks=None) -> Transition:
    N, d, S = spec.n_agents, spec.obs_dim, spec.state_dim
    masks = np.ones((B, N), bool) if masks is None else masks
    if spec.discrete:
        actions = rng.integers(0, spec.action_space.n, (B, N))
    else:
        actions = rng.uniform(-1, 1, (B, N, spec.action_dim)).astype(np.float32)
    f = lambda *s: rng.standard_normal(s).astype(np.float32)  # noqa: E731
    return Transition(obs=f(B, N, d) * masks[..., None], state=f(B, S), masks=masks, actions=actions,
                      rewards=f(B, N) * masks, next_obs=f(B, N, d), next_state=f(B, S), next_masks=masks.copy(),
                      terminated=np.zeros((B, N), bool), truncated=np.zeros(B, bool),
                      labels=np.full((B, N), -1), carry=None)


@pytest.mark.parametrize("algo", ALGOS)
def test_agents_out_of_play_do_not_change_the_update(algo):
    """Whatever a masked slot's observation, action and reward hold, the update is the same."""
    spec = env_spec(make_env("navigation", n_agents=3, max_steps=10))
    rng = np.random.default_rng(1)
    masks = np.ones((2, 3), bool)
    masks[0, 2] = masks[1, 0] = False
    batches = [random_transition(spec, rng, masks=masks) for _ in range(16)]
    noisy = [x._replace(obs=np.where(masks[..., None], x.obs, 7.0), rewards=np.where(masks, x.rewards, 1e3),
                        actions=np.where(masks, x.actions, 4)) for x in batches]
    outs = []
    for data in (batches, noisy):
        learner = make_learner(algo, spec, TINY, seed=0)
        for x in data:
            learner.observe(x)
        outs.append((learner.update(), [p.detach().clone() for p in learner.actor.parameters()]))
    assert outs[0][0]["train/agent_steps"] == 16 * 4
    for pa, pb in zip(outs[0][1], outs[1][1]):
        assert torch.equal(pa, pb)
    assert outs[0][0]["losses/critic"] == outs[1][0]["losses/critic"]


def test_update_waits_for_a_full_rollout():
    spec = env_spec(make_env("navigation", n_agents=2, max_steps=10))
    learner = make_learner("mappo", spec, TINY, seed=0)
    rng = np.random.default_rng(0)
    for _ in range(15):
        learner.observe(random_transition(spec, rng))
        assert learner.update() == {}
    learner.observe(random_transition(spec, rng))
    m = learner.update()
    assert m["train/updates"] == 1 and learner.buffer.t == 0


def test_box_actions_are_clipped_for_the_env_but_the_rollout_keeps_the_sample():
    spec = env_spec(make_env("defense", n_agents=3, max_steps=10))
    learner = make_learner("mappo", spec, {**TINY, "log_std_init": 1.5}, seed=0)
    low, high = spec.action_space.low, spec.action_space.high
    rng = np.random.default_rng(0)
    x = random_transition(spec, rng, B=4)
    out = learner.act(x.obs, x.masks, explore=True)
    assert out.actions.shape == (4, 3, 2) and (out.actions >= low).all() and (out.actions <= high).all()
    learner.observe(x._replace(actions=out.actions))
    stored = learner.buffer.data["actions"][0]
    assert (np.abs(stored) > 1).any()  # the unclipped samples (std e^1.5 in normalised units)
    np.testing.assert_allclose(np.clip(stored, -1, 1), out.actions, rtol=1e-6)
    greedy = learner.act(x.obs, x.masks, explore=False).actions
    np.testing.assert_array_equal(greedy, learner.act(x.obs, x.masks, explore=False).actions)


# ---------------------------------------------------------------------------
# Learning a trivial task
# ---------------------------------------------------------------------------


class OneActionPays(ParallelEnv):
    """Two agents, 8 steps; Discrete(4): action 2 pays +1, the rest 0.  Box(-1, 1, (1,)): the
    reward is -|a - 0.5|.  Observations are noise; the env has no state()."""

    metadata = {"name": "one_action_pays_v0"}

    def __init__(self, box: bool = False):
        self.box = box
        self.possible_agents = ["a", "b"]
        self._act = gymnasium.spaces.Box(-1.0, 1.0, (1,), np.float32) if box else gymnasium.spaces.Discrete(4)
        self._obs = gymnasium.spaces.Box(-5.0, 5.0, (3,), np.float32)

    def observation_space(self, agent):
        return self._obs

    def action_space(self, agent):
        return self._act

    def _o(self):
        return {a: self.rng.standard_normal(3).astype(np.float32) for a in self.agents}

    def reset(self, seed=None, options=None):
        self.rng = np.random.default_rng(seed)
        self.agents, self.t = list(self.possible_agents), 0
        return self._o(), {a: {} for a in self.agents}

    def step(self, actions):
        self.t += 1
        if self.box:
            rew = {a: -abs(float(np.asarray(u).reshape(-1)[0]) - 0.5) for a, u in actions.items()}
        else:
            rew = {a: float(int(u) == 2) for a, u in actions.items()}
        obs = self._o()
        done = self.t >= 8
        self.agents = [] if done else self.agents
        return obs, rew, {a: False for a in obs}, {a: done for a in obs}, {a: {} for a in obs}


@pytest.mark.parametrize("algo", ALGOS)
def test_learns_the_action_that_pays(algo, tmp_path):
    cfg = dict(actor_hidden=[16], critic_hidden=[16], rollout_length=32, epochs=4, minibatches=2, lr_actor=3e-3)
    before = train(lambda i: OneActionPays(), algo, {"steps": 1, "num_envs": 2, "eval_every": 1, "eval_episodes": 4},
                   cfg, out=tmp_path / "before")
    after = train(lambda i: OneActionPays(), algo, {"steps": 2048, "num_envs": 2, "eval_every": 2048, "eval_episodes": 4},
                  cfg, out=tmp_path / "after")
    assert before["acr"] < 16  # greedy at init is one fixed arbitrary action per agent: not both paying
    assert after["acr"] == 16.0  # 2 agents x 8 steps, every action the paying one


def test_box_gaussian_moves_its_mean_to_the_best_action(tmp_path):
    cfg = dict(actor_hidden=[16], critic_hidden=[16], rollout_length=32, epochs=4, minibatches=2, lr_actor=3e-3)
    s = train(lambda i: OneActionPays(box=True), "mappo",
              {"steps": 4096, "num_envs": 2, "eval_every": 4096, "eval_episodes": 4}, cfg, out=tmp_path)
    assert s["acr"] > -0.15 * 16  # greedy actions within 0.15 of 0.5 on average (start: mean 0, ACR -8)


def test_a_checkpoint_from_before_critic_obs_loads_with_the_old_value_input():
    # Checkpoints written before MAPPOConfig.critic_obs existed lack the key; they valued [s, id_i].
    from iso_mj.experiment.checkpoints import learner_from_checkpoint

    spec = env_spec(make_env("navigation", n_agents=3, max_steps=10))
    old = make_learner("mappo", spec, {"critic_obs": False}, seed=0)
    config = old.config.model_dump()
    del config["critic_obs"]
    payload = {"spec": spec.to_dict(), "learner": "mappo", "learner_config": config, "seed": 0,
               "learner_state": old.state_dict()}
    back = learner_from_checkpoint(payload)
    assert not back.config.critic_obs and back.critic[0].in_features == spec.state_dim + 3
    for p, q in zip(old.critic.parameters(), back.critic.parameters()):
        assert torch.equal(p, q)
