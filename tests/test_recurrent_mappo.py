"""rMAPPO (MAPPO's ``recurrent`` actor): training chunks reproduce the acting policy, exact
resume, config checks, and a task that only memory solves."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
import torch
from pettingzoo import ParallelEnv
from iso_mj.config import ConfigError

from iso_mj.experiment.runner import env_spec, train
from iso_mj.learners.base import Transition, learner_config, make_learner
from iso_mj.worlds import make_env
from resume_helpers import Kill, KillAt, curve

RNN = dict(actor_hidden=[16], critic_hidden=[16], rollout_length=16, epochs=2, minibatches=2,
           recurrent=True, rnn_hidden=8, chunk_length=8)


class RememberTheCue(ParallelEnv):
    """Two agents, 6 steps, Discrete(2).  At the first step each agent sees its own cue (+-1);
    afterwards its observation is 0.  Every step pays 1 for the action that matches the cue.
    Without memory the best is 1 + 5 / 2 a episode on average; with it, 6."""

    metadata = {"name": "remember_the_cue_v0"}
    LENGTH = 6

    def __init__(self):
        self.possible_agents = ["a", "b"]
        self._act = gymnasium.spaces.Discrete(2)
        self._obs = gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)

    def observation_space(self, agent):
        return self._obs

    def action_space(self, agent):
        return self._act

    def _o(self):
        first = float(self.t == 0)
        return {a: np.array([(2.0 * self.cue[a] - 1.0) * first, first], np.float32) for a in self.agents}

    def reset(self, seed=None, options=None):
        self.rng = np.random.default_rng(seed)
        self.agents, self.t = list(self.possible_agents), 0
        self.cue = {a: int(self.rng.integers(2)) for a in self.agents}
        return self._o(), {a: {} for a in self.agents}

    def step(self, actions):
        rew = {a: float(int(u) == self.cue[a]) for a, u in actions.items()}
        self.t += 1
        obs = self._o()
        done = self.t >= self.LENGTH
        self.agents = [] if done else self.agents
        return obs, rew, {a: False for a in obs}, {a: done for a in obs}, {a: {} for a in obs}


def test_only_the_recurrent_actor_remembers_the_cue(tmp_path):
    run = {"steps": 3072, "num_envs": 4, "eval_every": 3072, "eval_episodes": 16, "seed": 0}
    cfg = dict(actor_hidden=[32], critic_hidden=[32], rollout_length=24, chunk_length=6, epochs=4,
               minibatches=2, lr_actor=3e-3, lr_critic=3e-3, rnn_hidden=16)
    flat = train(lambda i: RememberTheCue(), "mappo", run, cfg, out=tmp_path / "mlp")
    rnn = train(lambda i: RememberTheCue(), "mappo", run, {**cfg, "recurrent": True}, out=tmp_path / "gru")
    best = 2 * RememberTheCue.LENGTH  # two agents, every step right
    assert rnn["acr"] == best
    assert flat["acr"] < 0.8 * best  # greedy without memory: one fixed action after the first step (about 7)


def _rollout(learner, spec, rng, steps: int, B: int = 3):
    """Act and observe `steps` steps of B fake worlds that end episodes at random, as the runner
    does: a world's next step starts from its next_state unless it ended, and the carry is
    reset (reset_carry) where a world restarts. Returns the logits each act used."""
    N, d, S = spec.n_agents, spec.obs_dim, spec.state_dim
    f = lambda *s: rng.standard_normal(s).astype(np.float32)  # noqa: E731
    carry = learner.reset_carry(learner.initial_carry(B), np.ones(B, bool))
    state, logits = f(B, S), []
    for _ in range(steps):
        obs = f(B, N, d)
        masks = np.ones((B, N), bool)
        with torch.no_grad():
            x = learner._actor_in(torch.as_tensor(obs))
            logits.append(learner.actor.step(x, torch.as_tensor(carry))[0].numpy())
        out = learner.act(obs, masks, True, carry)
        ended = rng.random(B) < 0.2
        next_state = f(B, S)
        learner.observe(Transition(obs=obs, state=state, masks=masks, actions=out.actions, rewards=f(B, N),
                                   next_obs=f(B, N, d), next_state=next_state, next_masks=masks.copy(),
                                   terminated=np.zeros((B, N), bool), truncated=ended,
                                   labels=np.full((B, N), -1), carry=carry))
        state = np.where(ended[:, None], f(B, S), next_state)
        carry = learner.reset_carry(out.carry, ended)
    return np.stack(logits)


@pytest.mark.parametrize("mirror_symmetric", [False, True])  # True: the GRU runs on two streams, one mirrored
def test_training_chunks_reproduce_the_policy_that_acted(mirror_symmetric):
    spec = env_spec(make_env("collection", n_agents=3, max_steps=10))
    learner = make_learner("mappo", spec, {**RNN, "mirror_symmetric": mirror_symmetric}, seed=0)
    rng = np.random.default_rng(0)
    acted = _rollout(learner, spec, rng, steps=16)  # (T, B, N, A)
    data = learner.buffer.data
    assert data["truncated"].any() and not data["truncated"].all()  # episodes end inside chunks
    t = {k: torch.as_tensor(v) for k, v in data.items()}
    sel = t["masks"].reshape(-1)
    with torch.no_grad():
        dist, rows = learner._chunk_policy(learner._chunks(t, learner._actor_features(t), sel, data))
    assert sorted(rows.tolist()) == list(range(int(sel.sum())))
    flat = acted.reshape(-1, spec.action_dim)[rows.numpy()]
    np.testing.assert_allclose(dist.logits.numpy(), torch.log_softmax(torch.as_tensor(flat), -1).numpy(), atol=1e-5)
    m = learner.update()
    assert m["actor/approx_kl"] < 1e-3 and np.isfinite(m["losses/actor"])


def test_chunks_with_every_robot_out_of_play_are_skipped():
    spec = env_spec(make_env("navigation", n_agents=2, max_steps=10))
    learner = make_learner("mappo", spec, {**RNN, "minibatches": 4}, seed=0)  # 2 worlds x 2 chunks: one chunk each
    rng = np.random.default_rng(0)
    _rollout(learner, spec, rng, steps=16, B=2)
    learner.buffer.data["masks"][:8, 0] = False  # world 0's first chunk: nobody in play
    t = {k: torch.as_tensor(v) for k, v in learner.buffer.data.items()}
    chunks = learner._chunks(t, learner._actor_features(t), t["masks"].reshape(-1), learner.buffer.data)
    dist, rows = learner._chunk_policy(chunks, torch.tensor([0]))
    assert dist is None and len(rows) == 0
    m = learner.update()
    assert np.isfinite(m["losses/actor"]) and m["train/agent_steps"] == 3 * 8 * 2


def test_recurrent_state_dict_round_trip_gives_the_same_actions_and_updates():
    spec = env_spec(make_env("navigation", n_agents=3, max_steps=10))
    a = make_learner("mappo", spec, RNN, seed=1)
    _rollout(a, spec, np.random.default_rng(0), steps=5)
    b = make_learner("mappo", spec, RNN, seed=99)
    b.load_state_dict(a.state_dict())
    acted = [_rollout(x, spec, np.random.default_rng(1), steps=11) for x in (a, b)]
    np.testing.assert_array_equal(*acted)
    ma, mb = a.update(), b.update()
    assert ma and ma == mb
    for pa, pb in zip(a.actor.parameters(), b.actor.parameters()):
        assert torch.equal(pa, pb)


@pytest.mark.parametrize("algo", ["mappo", "ippo"])
def test_recurrent_resume_after_a_kill_continues_the_same_curve(algo, tmp_path):
    def factory(i):
        return make_env("navigation", n_agents=3, max_steps=25)

    run = {"steps": 160, "seed": 3, "num_envs": 2, "eval_every": 40, "eval_episodes": 1}
    full = train(factory, algo, run, RNN, out=tmp_path / "a")
    with pytest.raises(Kill):
        train(factory, algo, run, RNN, out=tmp_path / "b", callbacks=[KillAt(2)])
    resumed = train(factory, algo, run, RNN, out=tmp_path / "b", resume=True)
    assert curve(tmp_path / "a") == curve(tmp_path / "b")
    for key in ("tsr", "acr", "env_steps", "updates"):
        assert resumed[key] == full[key]


def test_recurrent_config_errors_name_the_field():
    with pytest.raises(ConfigError, match="chunk_length .*must divide rollout_length"):
        learner_config("mappo", {"recurrent": True, "rollout_length": 128, "chunk_length": 10})
    learner_config("mappo", {"recurrent": False, "rollout_length": 128, "chunk_length": 10})  # unused: fine
    with pytest.raises(ConfigError, match="recurrent: ISO-MAGCG's actor"):
        learner_config("iso_magcg", {"recurrent": True})
    with pytest.raises(ConfigError, match="recurrent"):
        learner_config("mat", {"recurrent": True})  # not a MAT field
