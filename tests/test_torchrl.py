"""TorchRL, the field's training library, runs every world as it is: its PettingZooWrapper
passes check_env_specs, and its collector goes through episode ends, robots leaving play
one by one on the way (the wrapper keeps sending their actions; the env ignores them).

The set-up is the README's: PettingZooWrapper(env, use_mask=True, categorical_actions=True,
return_state=True, done_on_any=False).
"""

import warnings

import numpy as np
import pytest
import torch

from iso_mj.worlds import make_env
from iso_mj.worlds.registry import WORLDS

import torchrl  # noqa: E402  (a dev dependency, in the lock)
from torchrl.collectors import Collector  # noqa: E402
from torchrl.envs.libs.pettingzoo import PettingZooWrapper  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

# Short episodes, so a few hundred frames hold several of them in every world.
SHORT = {"navigation": {"max_steps": 150}, "collection": {"max_steps": 25}, "defense": {"max_steps": 25}}


def wrap(env, **kwargs):
    with warnings.catch_warnings():  # "PettingZoo in TorchRL is tested using version 1.24.3"
        warnings.simplefilter("ignore")
        return PettingZooWrapper(env, use_mask=True, categorical_actions=True, return_state=True, **kwargs)


def heuristic_policy(env, tenv):
    """The world's scripted policy as a TorchRL policy: actions for the robots in play, zeros
    for the others (what a learned policy over the fixed group sends them too)."""
    heuristic = WORLDS[env.world_name].heuristic
    (group, robots), = tenv.group_map.items()
    spec = tenv.full_action_spec[group, "action"]

    def policy(td):
        chosen = heuristic(env) if env.agents else {}
        action = spec.zero()
        for i, robot in enumerate(robots):
            if robot in chosen:
                action[i] = torch.as_tensor(np.asarray(chosen[robot]), dtype=spec.dtype)
        td.set((group, "action"), action)
        return td

    return policy


@pytest.mark.parametrize("world", sorted(SHORT))
def test_a_torchrl_collector_runs_every_world_through_episode_ends(world):
    env = make_env(world, n_agents=3, seed=0, **SHORT[world])
    tenv = wrap(env, done_on_any=False)
    check_env_specs(tenv)
    (group, robots), = tenv.group_map.items()
    assert robots == env.possible_agents
    if world == "defense":  # Box actions: a bounded continuous spec, one (2,) force per robot
        assert isinstance(tenv.full_action_spec[group, "action"], torchrl.data.Bounded)
        assert tenv.full_action_spec[group, "action"].shape == (3, 2)
    frames = 3 * SHORT[world]["max_steps"]
    collector = Collector(tenv, policy=heuristic_policy(env, tenv), frames_per_batch=frames, total_frames=frames)
    (batch,) = list(collector)
    collector.shutdown()
    done = batch["next", "done"].squeeze(-1)
    assert done.sum() >= 2  # episodes ended, and the collector reset and went on
    mask = batch[group, "mask"]
    # A robot that left play is masked out until the episode ends for all of them.
    partial = mask.any(-1) & ~mask.all(-1)
    if world == "navigation":
        assert partial.any(), "no robot reached its target while another was still in play"
    robot_done = batch["next", group, "done"].squeeze(-1)
    np.testing.assert_array_equal(done.numpy(), robot_done.all(-1).numpy())  # done_on_any=False: all of them
    rewards = batch["next", group, "reward"].squeeze(-1)
    assert torch.isfinite(rewards).all() and batch["next", "state"].shape[-1] == env.state_space.shape[0]


def test_the_default_done_on_any_ends_the_episode_at_the_first_arrival():
    """Why the README sets done_on_any=False: TorchRL's default for a parallel env ends the
    episode when the first robot is done (here, reaches its target)."""
    env = make_env("navigation", n_agents=3, seed=0, max_steps=150)
    tenv = wrap(env)  # done_on_any left at its default
    collector = Collector(tenv, policy=heuristic_policy(env, tenv), frames_per_batch=150, total_frames=150)
    (batch,) = list(collector)
    collector.shutdown()
    done = batch["next", "done"].squeeze(-1)
    robot_done = batch["next", "robot", "done"].squeeze(-1)
    first = int(done.float().argmax())
    assert done.any() and robot_done[first].any() and not robot_done[first].all()
