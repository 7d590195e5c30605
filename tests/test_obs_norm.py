"""MAPPO's ``obs_norm``: the running statistics, when they change (never inside a rollout),
what they do to the inputs, and that they travel with the learner's state."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from iso_mj.experiment.runner import env_spec
from iso_mj.learners.base import Transition, make_learner
from iso_mj.models.nets import RunningNorm, forward_fast, input_norm_of, ortho_mlp, with_input_norm
from iso_mj.worlds import make_env
from ppo_helpers import record_training_start

SMALL = dict(actor_hidden=[16], critic_hidden=[16], rollout_length=8, epochs=1, minibatches=1, obs_norm=True)
RNN = dict(recurrent=True, rnn_hidden=8, chunk_length=8)


def test_running_norm_merges_batches_into_the_statistics_of_all_rows():
    rng = np.random.default_rng(0)
    rows = rng.normal([3.0, -1.0, 0.0], [0.1, 5.0, 2.0], size=(300, 3))
    norm = RunningNorm(3)
    x = torch.as_tensor(rows[:7], dtype=torch.float32)
    assert torch.equal(norm(x), x)  # the identity before the first update
    for part in np.array_split(rows, [1, 50, 120]):  # uneven batches, one of a single row
        norm.update(torch.as_tensor(part))
    np.testing.assert_allclose(norm.mean.numpy(), rows.mean(0), rtol=1e-10)
    np.testing.assert_allclose(norm.var.numpy(), rows.var(0), rtol=1e-10)
    z = norm(torch.as_tensor(rows, dtype=torch.float32)).numpy()
    np.testing.assert_allclose(z.mean(0), 0.0, atol=1e-5)
    np.testing.assert_allclose(z.std(0), 1.0, atol=1e-4)
    far = norm(torch.tensor([[1e6, -1e6, 0.0]]))
    assert far.tolist() == [[5.0, -5.0, pytest.approx(-rows[:, 2].mean() / rows[:, 2].std(), abs=1e-4)]]


def test_with_input_norm_refuses_what_it_cannot_wrap_and_finds_its_norm_inside():
    net = with_input_norm(ortho_mlp(4, (8,), 2), 4)
    assert isinstance(net[0], RunningNorm) and input_norm_of(net) is net[0]
    x = torch.randn(5, 4)
    assert torch.equal(forward_fast(net, x), net(x))
    with pytest.raises(TypeError, match="ortho_mlp or a GRUPolicy"):
        with_input_norm(torch.nn.Linear(4, 2), 4)
    with pytest.raises(ValueError, match="no RunningNorm"):
        input_norm_of(ortho_mlp(4, (8,), 2))


def _rollout(learner, spec, rng, steps: int, B: int = 2) -> np.ndarray:
    """Act and observe `steps` steps of B fake worlds whose observation columns have very
    different scales and offsets; returns the actor's logits at each act (T, B, N, A)."""
    N, d, S = spec.n_agents, spec.obs_dim, spec.state_dim
    scale = np.geomspace(0.01, 100.0, d).astype(np.float32)
    f = lambda *s: rng.standard_normal(s).astype(np.float32)  # noqa: E731
    carry = learner.initial_carry(B)
    state, logits = f(B, S), []
    for _ in range(steps):
        obs = f(B, N, d) * scale + 3.0
        masks = np.ones((B, N), bool)
        x = learner._actor_in(torch.as_tensor(obs))
        with torch.no_grad():
            out = learner.actor.step(x, torch.as_tensor(carry))[0] if carry is not None else forward_fast(learner.actor, x)
        logits.append(out.numpy())
        acted = learner.act(obs, masks, True, carry)
        next_state = f(B, S)  # each world goes on: its next step starts from here
        learner.observe(Transition(obs=obs, state=state, masks=masks, actions=acted.actions, rewards=f(B, N),
                                   next_obs=f(B, N, d) * scale + 3.0, next_state=next_state, next_masks=masks.copy(),
                                   terminated=np.zeros((B, N), bool), truncated=np.zeros(B, bool),
                                   labels=np.full((B, N), -1), carry=carry))
        state, carry = next_state, acted.carry
    return np.stack(logits)


@pytest.mark.parametrize("recurrent", [False, True])
def test_a_rollout_is_trained_on_under_the_statistics_it_was_acted_on(recurrent):
    spec = env_spec(make_env("collection", n_agents=3, max_steps=10))
    config = {**SMALL, **(RNN if recurrent else {})}
    learner = make_learner("mappo", spec, config, seed=0)
    plain = make_learner("mappo", spec, {**config, "obs_norm": False}, seed=0)
    rng = np.random.default_rng(0)
    first = _rollout(learner, spec, rng, steps=8)
    # Before the first update the norm is the identity: the same policy as without it.
    np.testing.assert_array_equal(first, _rollout(plain, spec, np.random.default_rng(0), steps=8))
    learner.update()
    norm = input_norm_of(learner.actor)
    assert norm.count == 8 * 2 * 3
    acted = _rollout(learner, spec, rng, steps=8)  # under the statistics of the first rollout
    seen = {}
    record_training_start(learner, seen)  # the policy PPO's epochs start from: it must be the one that acted
    learner.update()
    np.testing.assert_allclose(seen["logits"].numpy(), torch.log_softmax(torch.as_tensor(acted), -1)
                               .reshape(-1, spec.action_dim).numpy(), atol=1e-5)
    assert norm.count == 2 * 8 * 2 * 3  # and only then the second rollout joins the statistics


def test_the_statistics_standardise_the_inputs_and_travel_with_the_learner_state():
    spec = env_spec(make_env("collection", n_agents=3, max_steps=10))
    a = make_learner("mappo", spec, SMALL, seed=1)
    _rollout(a, spec, np.random.default_rng(0), steps=8)
    x = a._actor_features({k: torch.as_tensor(v) for k, v in a.buffer.data.items()}).reshape(-1, a._actor_dim())
    a.update()
    z = input_norm_of(a.actor)(x).numpy()
    varying = x.std(0).numpy() > 0  # the agent-id columns vary; every obs column here does too
    assert varying[: spec.obs_dim].all()
    np.testing.assert_allclose(z[:, varying].mean(0), 0.0, atol=1e-4)
    np.testing.assert_allclose(z[:, varying].std(0), 1.0, atol=1e-3)
    critic_norm = input_norm_of(a.critic)
    assert critic_norm.count == a.buffer.data["masks"].sum() and critic_norm.mean.shape == (a._critic_dim(),)
    b = make_learner("mappo", spec, SMALL, seed=99)
    b.load_state_dict(a.state_dict())
    assert torch.equal(input_norm_of(b.actor).var, input_norm_of(a.actor).var)
    obs = np.random.default_rng(2).standard_normal((4, 3, spec.obs_dim)).astype(np.float32) * 50.0
    masks = np.ones((4, 3), bool)
    np.testing.assert_array_equal(a.act(obs, masks, False).actions, b.act(obs, masks, False).actions)
    x = b._actor_in(torch.as_tensor(obs))
    assert not torch.allclose(forward_fast(b.actor, x), forward_fast(b.actor[1:], x))  # the norm does act
