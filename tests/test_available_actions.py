"""No-op actions: collection declares exactly which grips and releases do nothing, EnvSpec
carries it, and MAPPO's ``mask_unavailable`` actor never picks them, acting or training."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from iso_mj import make_env
from iso_mj.config import ConfigError
from iso_mj.experiment.runner import env_spec
from iso_mj.learners.base import Availability, EnvSpec, Transition, learner_config, make_learner, checkpoint_config
from iso_mj.worlds.collection.heuristic import collection_heuristic
from iso_mj.worlds.collection.task import GRIP, RELEASE
from ppo_helpers import record_training_start

SMALL = dict(actor_hidden=[16], critic_hidden=[16], rollout_length=16, epochs=2, minibatches=2, rnn_hidden=8,
             chunk_length=8, mask_unavailable=True)


def test_collection_declares_exactly_the_grips_and_releases_that_do_nothing():
    env = make_env("collection-easy", n_agents=4)
    available = env_spec(env).availability
    assert available == Availability((GRIP, RELEASE), tuple(int(c) for c in env.action_availability()[1]))
    column = dict(zip(available.actions, available.columns))
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=3)
    seen = {(GRIP, True): 0, (GRIP, False): 0, (RELEASE, True): 0, (RELEASE, False): 0}
    for t in range(300):
        # the heuristic, with a random grip or release for some robots (most of them no-ops)
        acts = collection_heuristic(env)
        for agent in env.agents:
            if rng.random() < 0.3:
                acts[agent] = int(rng.choice([GRIP, RELEASE]))
        before = env.grip.copy()
        flags = np.stack([obs[a] for a in env.possible_agents])
        obs, *_ = env.step(acts)
        if not env.agents:
            break
        for i, agent in enumerate(env.possible_agents):
            a = int(acts[agent])
            if a not in column:
                continue
            on = bool(flags[i, column[a]] > 0.5)
            seen[a, on] += 1
            delivered_now = before[i] >= 0 and env.delivered[before[i]]
            if a == GRIP:  # on: it takes hold; off: nothing changes (it held already, or touched nothing)
                assert (before[i] < 0 and env.grip[i] >= 0) if on else (env.grip[i] == before[i] or delivered_now)
            else:  # on exactly when it held something, which it lets go
                assert on == (before[i] >= 0) and env.grip[i] == -1
    assert min(seen.values()) > 0, seen  # each case was met


def test_the_masked_actor_never_picks_a_no_op_and_trains_on_the_policy_that_acted():
    spec = env_spec(make_env("collection", n_agents=3, max_steps=10))
    available = spec.availability
    for recurrent in (False, True):
        learner = make_learner("mappo", spec, {**SMALL, "recurrent": recurrent}, seed=0)
        rng = np.random.default_rng(1)
        B, N, d = 4, spec.n_agents, spec.obs_dim
        carry = learner.initial_carry(B)
        for _ in range(16):
            obs = rng.standard_normal((B, N, d)).astype(np.float32)
            flags = rng.random((B, N, len(available.columns))) < 0.5
            obs[..., list(available.columns)] = flags
            masks = np.ones((B, N), bool)
            out = learner.act(obs, masks, True, carry)
            for k, a in enumerate(available.actions):
                assert not ((out.actions == a) & ~flags[..., k]).any()  # never a no-op
            x = learner._actor_in(torch.as_tensor(obs))
            logits = learner.actor.step(x, torch.as_tensor(carry))[0] if recurrent else learner.actor(x)
            probs = torch.softmax(logits, -1).detach().numpy()
            for k, a in enumerate(available.actions):
                assert (probs[..., a][~flags[..., k]] == 0).all() and (probs[..., a][flags[..., k]] > 0).all()
            state = rng.standard_normal((B, spec.state_dim)).astype(np.float32)
            learner.observe(Transition(obs=obs, state=state, masks=masks, actions=out.actions,
                                       rewards=rng.standard_normal((B, N)).astype(np.float32), next_obs=obs,
                                       next_state=state, next_masks=masks, terminated=np.zeros((B, N), bool),
                                       truncated=np.zeros(B, bool), labels=np.full((B, N), -1), carry=carry))
            carry = out.carry
        seen = {}
        record_training_start(learner, seen)
        metrics = learner.update()
        assert np.isfinite(metrics["losses/actor"]) and np.isfinite(metrics["actor/entropy"])
        for k, a in enumerate(available.actions):  # training masks as acting did
            off = seen["x"][:, available.columns[k]] < 0.5
            probs = torch.softmax(seen["logits"], -1)
            assert off.any() and (probs[off, a] == 0).all() and (probs[~off, a] > 0).all()


def test_masking_with_the_mirror_keeps_the_policy_mirror_symmetric():
    spec = env_spec(make_env("collection", n_agents=3))
    learner = make_learner("mappo", spec, {**SMALL, "mirror_symmetric": True}, seed=0)
    obs = np.random.default_rng(2).standard_normal((5, 3, spec.obs_dim)).astype(np.float32)
    obs[..., list(spec.availability.columns)] = np.random.default_rng(3).random((5, 3, 2)) < 0.5
    mirror = spec.mirror
    x = learner._actor_in(torch.as_tensor(obs))
    xm = learner._actor_in(torch.as_tensor(obs[..., list(mirror.obs_index)] * np.asarray(mirror.obs_sign, np.float32)))
    with torch.no_grad():
        out, out_m = learner.actor(x), learner.actor(xm)
    torch.testing.assert_close(out_m, out[..., list(mirror.action_index)])


def test_mask_unavailable_needs_a_world_that_declares_no_ops():
    with pytest.raises(ConfigError, match="mask_unavailable needs a world .*declares which actions are no-ops"):
        make_learner("mappo", env_spec(make_env("navigation", n_agents=2)), {**SMALL}, seed=0)
    assert env_spec(make_env("navigation", n_agents=2)).availability is None


def test_availability_round_trips_through_the_spec_and_old_specs_have_none():
    spec = env_spec(make_env("collection", n_agents=3))
    assert EnvSpec.from_dict(spec.to_dict()) == spec
    old = spec.to_dict()
    del old["availability"]
    assert EnvSpec.from_dict(old).availability is None
    with pytest.raises(ValueError, match="distinct actions, one observation column each"):
        Availability((5, 5), (1, 2))


def test_mat_refuses_mappos_actor_wrappers_and_reads_its_old_configs():
    for field in ("mirror_symmetric", "mask_unavailable", "obs_norm"):
        with pytest.raises(ConfigError, match=f"unknown field '{field}'"):
            learner_config("mat", {field: True})
    assert learner_config("mat", checkpoint_config("mat", {"mirror_symmetric": False, "layers": 1})).layers == 1
    with pytest.raises(ConfigError, match="unknown field 'mirror_symmetric'"):
        learner_config("mat", checkpoint_config("mat", {"mirror_symmetric": True}))
