"""Left-right mirror symmetry: collection declares it exactly, EnvSpec carries it, and MAPPO's
``mirror_symmetric`` actor (MLP or GRU) acts on a mirrored observation as the mirror image of
how it acts on the original, so it turns the way it was never trained to."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
import torch
from pettingzoo import ParallelEnv

from iso_mj import make_env
from iso_mj.config import ConfigError
from iso_mj.experiment.checkpoints import load_policy
from iso_mj.experiment.runner import env_spec, train
from iso_mj.learners.base import EnvSpec, Mirror, Transition, make_learner
from iso_mj.worlds.collection.heuristic import collection_heuristic
from iso_mj.worlds.collection.task import LEFT, RIGHT

SMALL = dict(actor_hidden=[16], critic_hidden=[16], rollout_length=16, epochs=2, minibatches=2, rnn_hidden=8,
             chunk_length=8)


def _stack(obs: dict, agents) -> np.ndarray:
    return np.stack([obs[a] for a in agents])


def _mirrored(o: np.ndarray, mirror: Mirror) -> np.ndarray:
    return o[..., list(mirror.obs_index)] * np.asarray(mirror.obs_sign, np.float32)


def test_collection_mirror_maps_the_mirrored_world_onto_itself():
    # World b starts as world a reflected across the x axis and takes a's actions mirrored:
    # its observations stay a's, mirrored, through grips (until float rounding meets chaos).
    a, b = (make_env("collection", observe_motion=True, observe_neighbour_velocity=True) for _ in range(2))
    mirror = env_spec(a).mirror
    assert mirror is not None and mirror.action_index[LEFT] == RIGHT and mirror.action_index[RIGHT] == LEFT
    obs_a, _ = a.reset(seed=5)
    b.reset(seed=5)
    b.set_layout(a.positions * [1, -1], -a.headings, a.resource_positions * [1, -1])
    gripped = 0
    for _ in range(40):
        acts = collection_heuristic(a)
        obs_a, rew_a, *_ = a.step(acts)
        obs_b, rew_b, *_ = b.step({k: mirror.action_index[int(u)] for k, u in acts.items()})
        agents = a.possible_agents
        np.testing.assert_allclose(_mirrored(_stack(obs_a, agents), mirror), _stack(obs_b, agents), atol=1e-4)
        np.testing.assert_allclose([rew_a[k] for k in agents], [rew_b[k] for k in agents], atol=1e-4)
        gripped += int((a.grip >= 0).sum())
    assert gripped > 0  # the check covered holding robots, not only driving ones


def test_collection_declares_no_mirror_with_its_depot_off_the_axis():
    env = make_env("collection", depot_position=(0.0, 2.0))
    assert env.mirror_map() is None and env_spec(env).mirror is None
    assert env_spec(make_env("navigation")).mirror is None  # a world that declares none


def test_mirror_must_be_permutations_with_a_sign_per_column():
    Mirror((1, 0), (1.0, -1.0), (0, 2, 1))
    with pytest.raises(ValueError, match="permutations"):
        Mirror((0, 0), (1.0, 1.0), (0, 1))
    with pytest.raises(ValueError, match="sign"):
        Mirror((0, 1), (1.0,), (0, 1))


def test_env_spec_round_trips_its_mirror_and_reads_specs_saved_without_one():
    spec = env_spec(make_env("collection"))
    assert EnvSpec.from_dict(spec.to_dict()) == spec
    old = spec.to_dict()
    del old["mirror"]  # a checkpoint saved before EnvSpec had one
    assert EnvSpec.from_dict(old).mirror is None


@pytest.mark.parametrize("recurrent", [False, True])
def test_mirror_symmetric_actor_acts_on_a_mirrored_stream_as_its_mirror_image(recurrent):
    env = make_env("collection", observe_motion=True)
    spec = env_spec(env)
    learner = make_learner("mappo", spec, {**SMALL, "recurrent": recurrent, "mirror_symmetric": True}, seed=0)
    rng = np.random.default_rng(0)
    N, d, S, B = spec.n_agents, spec.obs_dim, spec.state_dim, 2
    swap = list(spec.mirror.action_index)

    def logits(obs, carry):  # the actor's outputs on one step, and the next carry
        x = learner._actor_in(torch.as_tensor(obs))
        if not recurrent:
            return learner.actor(x), None
        out, h = learner.actor.step(x, torch.as_tensor(carry))
        return out, h

    def check():
        carry = carry_m = learner.initial_carry(B)
        for _ in range(5):  # a stream of steps: the GRU's two states must swap roles under the mirror
            obs = rng.uniform(-1, 1, (B, N, d)).astype(np.float32)
            out, carry = logits(obs, carry)
            out_m, carry_m = logits(_mirrored(obs, spec.mirror), carry_m)
            torch.testing.assert_close(out_m, out[..., swap], atol=1e-6, rtol=0)
            assert not torch.allclose(out, out[..., swap])  # not symmetric by being blind to the sides

    check()
    # after PPO updates too: the symmetry is in the architecture, not in the initial weights
    f = lambda *s: rng.standard_normal(s).astype(np.float32)  # noqa: E731
    carry = learner.initial_carry(B)
    while not learner.update():
        obs = f(B, N, d)
        out = learner.act(obs, np.ones((B, N), bool), explore=True, carry=carry)
        learner.observe(Transition(obs, f(B, S), np.ones((B, N), bool), out.actions, f(B, N), f(B, N, d),
                                   f(B, S), np.ones((B, N), bool), np.zeros((B, N), bool), np.zeros(B, bool),
                                   np.full((B, N), -1), carry))
        carry = out.carry
    check()


def test_mirror_symmetric_needs_a_world_that_declares_a_mirror():
    with pytest.raises(ConfigError, match="mirror_symmetric needs"):
        make_learner("mappo", env_spec(make_env("navigation")), {**SMALL, "mirror_symmetric": True})
    with pytest.raises(ConfigError, match="ISO-MAGCG"):
        make_learner("iso_magcg", env_spec(make_env("collection")), {"mirror_symmetric": True})


class TurnToTheCue(ParallelEnv):
    """One robot, episodes of 4 steps, Discrete(3): stay, left, right. It sees a cue on one
    side (+1: right, -1: left) and a constant; every step pays 1 for turning towards the cue.
    Training episodes show the cue on the right only (``side``); the mirror swaps left and
    right and negates the cue."""

    metadata = {"name": "turn_to_the_cue_v0"}

    def __init__(self, side: float = 1.0):
        self.side = side
        self.possible_agents = ["robot_0"]

    def observation_space(self, agent):
        return gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)

    def action_space(self, agent):
        return gymnasium.spaces.Discrete(3)

    def mirror_map(self):
        return np.array([0, 1]), np.array([-1.0, 1.0]), np.array([0, 2, 1])

    def reset(self, seed=None, options=None):
        self.agents, self.t = list(self.possible_agents), 0
        return {"robot_0": np.array([self.side, 1.0], np.float32)}, {"robot_0": {}}

    def step(self, actions):
        want = 2 if self.side > 0 else 1
        reward = float(int(actions["robot_0"]) == want)
        self.t += 1
        done = self.t >= 4
        obs = {"robot_0": np.array([self.side, 1.0], np.float32)}
        self.agents = [] if done else self.agents
        return obs, {"robot_0": reward}, {"robot_0": False}, {"robot_0": done}, {"robot_0": {}}


def test_a_mirror_symmetric_policy_turns_left_where_it_only_ever_learned_to_turn_right(tmp_path):
    run = {"steps": 2048, "num_envs": 4, "eval_every": 2048, "eval_episodes": 4, "seed": 0}
    cfg = dict(actor_hidden=[16], critic_hidden=[16], rollout_length=16, epochs=4, minibatches=2, lr_actor=3e-3,
               lr_critic=3e-3, mirror_symmetric=True)
    summary = train(lambda i: TurnToTheCue(side=1.0), "mappo", run, cfg, out=tmp_path / "run")
    assert summary["acr"] == 4.0  # it learned to turn right towards a cue on the right
    policy = load_policy(tmp_path / "run" / "checkpoint.pt", TurnToTheCue(side=-1.0))
    left_cue = {"robot_0": np.array([-1.0, 1.0], np.float32)}
    assert policy.act_dict(left_cue, ["robot_0"], new_episode=True)["robot_0"] == 1  # left, never trained
