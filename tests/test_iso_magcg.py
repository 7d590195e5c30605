"""ISO-MAGCG on the on-policy engine: GAIN feeds actor and value, co-evolution, AGEA weights,
the counterfactual masking, ablations, every world and exact resume."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from iso_mj.worlds import make_env
from iso_mj.worlds.registry import WORLDS
from iso_mj.experiment.ablate import VARIANTS
from iso_mj.experiment.runner import Callback, env_spec, train
from iso_mj.learners.base import Transition, learner_config, make_learner
from iso_mj.learners.iso_magcg import ISOMAGCG
from iso_mj.learners.mappo import MAPPO

TINY = dict(actor_hidden=[16], critic_hidden=[16], gain_hidden=8, gain_heads=2, gain_layers=1,
            rollout_length=16, epochs=2, minibatches=2, gain_epochs=2, gain_batch=8)


def filled(seed: int = 0, world: str = "navigation", **over) -> ISOMAGCG:
    """A fresh learner for `world` (3 robots) and two of its worlds."""
    envs = [make_env(world, n_agents=3, max_steps=12) for _ in range(2)]
    learner = make_learner("iso_magcg", env_spec(envs[0]), {**TINY, **over}, seed=seed)
    return learner, envs


def run(tmp_path, world="navigation", steps=96, **over):
    return train(lambda i: make_env(world, n_agents=3, max_steps=15), "iso_magcg",
                 {"steps": steps, "seed": 0, "num_envs": 2, "eval_every": 48, "eval_episodes": 1},
                 {**TINY, **over}, out=tmp_path, meta={"world": world, "n_agents": 3})


def test_defaults_are_table_5_on_mappo_ppo():
    cfg = learner_config("iso_magcg")
    assert (cfg.actor_hidden, cfg.critic_hidden, cfg.activation) == ((256, 128, 64), (256, 128, 64), "relu")
    assert (cfg.lr_actor, cfg.lr_critic, cfg.lr_intent, cfg.gamma) == (3e-4, 1e-3, 5e-4, 0.99)
    assert (cfg.gain_hidden, cfg.gain_heads, cfg.gain_layers, cfg.gain_batch) == (128, 4, 3, 256)
    assert issubclass(ISOMAGCG, MAPPO)  # the PPO core is MAPPO's, not a copy


@pytest.mark.parametrize("world", sorted(WORLDS))
def test_trains_on_every_world_and_logs_agea_weights(world, tmp_path):
    s = run(tmp_path / world, world)
    assert s["updates"] == 3 and s["intent_accuracy"] is not None
    last = json.loads((tmp_path / world / "metrics.jsonl").read_text().splitlines()[-1])
    w = [last[f"agea/weight/agent_{i}"] for i in range(3)]
    assert abs(sum(w) - 1) < 1e-5 and last["agea/weight_min"] == min(w) and last["agea/weight_max"] == max(w)
    assert 1.0 <= last["agea/effective_robots"] <= 3.0 + 1e-6
    for key in ("losses/intent", "losses/gain_value", "agea/phi", "losses/actor", "losses/critic"):
        assert np.isfinite(last[key]), key


def _rollout(learner: ISOMAGCG, envs, steps: int = 16):
    """Feed `steps` batched steps of random play through the learner's own act (carry included)."""
    rng = np.random.default_rng(0)
    spec = learner.spec
    B, N, d = len(envs), spec.n_agents, spec.obs_dim
    carry = learner.initial_carry(B)
    for t in range(steps):
        obs = rng.normal(size=(B, N, d)).astype(np.float32)
        masks = np.ones((B, N), bool)
        out = learner.act(obs, masks, explore=True, carry=carry)
        learner.observe(Transition(
            obs=obs, state=rng.normal(size=(B, spec.state_dim)).astype(np.float32), masks=masks,
            actions=out.actions, rewards=rng.normal(size=(B, N)).astype(np.float32),
            next_obs=rng.normal(size=(B, N, d)).astype(np.float32),
            next_state=rng.normal(size=(B, spec.state_dim)).astype(np.float32), next_masks=masks,
            terminated=np.zeros((B, N), bool), truncated=np.zeros(B, bool),
            labels=rng.integers(0, spec.n_intents, size=(B, N)), carry=carry))
        carry = out.carry


@pytest.mark.parametrize("iso", [True, False])
def test_the_value_loss_reaches_gain_only_with_iso(iso):
    learner, envs = filled(iso=iso, alpha1=0.0)  # no intention loss: only the value can move GAIN
    _rollout(learner, envs)
    before = [p.clone() for p in learner.gain.parameters()]
    assert learner.update()
    moved = any(not torch.equal(a, b) for a, b in zip(before, learner.gain.parameters()))
    assert moved is iso


def test_actor_and_value_read_the_intentions():
    learner, envs = filled()
    N, I = learner.spec.n_agents, learner.I
    assert learner.actor[0].in_features == learner.spec.obs_dim + N + I + N * I
    assert learner.critic[0].in_features == learner.spec.state_dim + N + N * I + N + learner.spec.obs_dim
    no_gain, _ = filled(gain=False)
    assert no_gain.gain is None and no_gain.actor[0].in_features == learner.spec.obs_dim + N
    old_value, _ = filled(critic_obs=False)  # a checkpoint from before o_i joined the value
    assert old_value.critic[0].in_features == learner.spec.state_dim + N + N * I + N


def test_value_masking_never_hides_a_robot_from_its_own_value():
    learner, _ = filled(agea_mask_prob=0.9)
    N, S, I = learner.spec.n_agents, learner.spec.state_dim, learner.I
    d = learner.spec.obs_dim
    state, p, obs = torch.randn(64, S), torch.softmax(torch.randn(64, N, I), -1), torch.randn(64, N, d)
    x = learner._value_in(state, obs, p, torch.ones(64, N, dtype=torch.bool)).reshape(-1, S + N + N * I + N + d)
    seen = {}
    learner.critic = lambda z: seen.setdefault("x", z)  # capture what the value net is given
    learner._critic_forward(x)
    z = seen["x"]
    me = x[:, S:S + N].argmax(-1)
    presence = z[:, S + N + N * I:S + N + N * I + N]
    assert bool((presence[torch.arange(len(z)), me] == 1).all())  # own presence always kept
    assert float(presence.mean()) < 0.6  # others were masked at about the asked rate
    pz = z[:, S + N:S + N + N * I].reshape(-1, N, I)
    assert bool(((pz.sum(-1) == 0) == (presence == 0)).all())  # a masked robot loses its p too
    own = x.reshape(64, N, -1)[..., S + N + N * I + N:]
    assert torch.equal(z[:, S + N + N * I + N:], own.reshape(-1, d))  # the robot's own o_i is never masked
    assert torch.equal(own, obs)


def test_without_agea_the_weights_are_uniform(tmp_path):
    run(tmp_path, agea=False)
    last = json.loads((tmp_path / "metrics.jsonl").read_text().splitlines()[-1])
    assert [last[f"agea/weight/agent_{i}"] for i in range(3)] == pytest.approx([1 / 3] * 3)


@pytest.mark.parametrize("variant", VARIANTS[1:], ids=lambda v: v.name)
def test_every_ablation_builds_and_trains(variant, tmp_path):
    over = {**TINY, **variant.overrides}
    over["gain_heads"] = 1 if variant.name == "one_head" else over["gain_heads"]
    s = train(lambda i: make_env("navigation", n_agents=3, max_steps=15), "iso_magcg",
              {"steps": 64, "seed": 0, "num_envs": 2, "eval_every": 64, "eval_episodes": 1}, over, out=tmp_path)
    assert s["updates"] == 2


class KillAt(Callback):
    def on_eval(self, record):
        if record["eval"] == 2:
            raise KeyboardInterrupt


def test_resume_after_a_kill_continues_the_same_curve(tmp_path):
    def factory(i):
        return make_env("navigation", n_agents=3, max_steps=25)

    run_cfg = {"steps": 160, "seed": 3, "num_envs": 2, "eval_every": 40, "eval_episodes": 1}
    full = train(factory, "iso_magcg", run_cfg, TINY, out=tmp_path / "a")
    with pytest.raises(KeyboardInterrupt):
        train(factory, "iso_magcg", run_cfg, TINY, out=tmp_path / "b", callbacks=[KillAt()])
    resumed = train(factory, "iso_magcg", run_cfg, TINY, out=tmp_path / "b", resume=True)
    curve = lambda p: (p / "metrics.jsonl").read_text().splitlines()  # noqa: E731
    assert curve(tmp_path / "a") == curve(tmp_path / "b")
    assert (resumed["tsr"], resumed["acr"], resumed["updates"]) == (full["tsr"], full["acr"], full["updates"])


def test_stored_intentions_match_gain_on_the_stored_rollout(monkeypatch, tmp_path):
    """The update reads p_t as the robots acted and p_{t+1} from the next stored step; both
    must equal GAIN rerun on the rollout's observations and carries (the old second pass)."""
    seen = []
    original = ISOMAGCG._ppo

    def checked(self, data):
        t = {k: torch.as_tensor(v) for k, v in data.items()}
        with torch.no_grad():
            self._prepare_rollout(t)
            p, _, hidden = self._intents(t["obs"], t["carry"], t["masks"])
            next_p, _, _ = self._intents(t["next_obs"], hidden, t["next_masks"])
        ended = ~torch.as_tensor(np.isclose(data["state"][1:], data["next_state"][:-1]).all(-1))
        seen.append((float((t["p"] - p).abs().max()), float((t["next_p"] - next_p).abs().max()), int(ended.sum())))
        return original(self, data)

    monkeypatch.setattr(ISOMAGCG, "_ppo", checked)
    run(tmp_path, steps=96)
    assert len(seen) == 3
    assert all(dp < 1e-5 and dn < 1e-5 for dp, dn, _ in seen), seen
    assert sum(e for _, _, e in seen) > 0  # episodes ended inside a rollout: both paths of next_p ran
