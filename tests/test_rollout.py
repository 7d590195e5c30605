"""The rollout layer: batched K worlds = K separate runs; processes/threads = serial; packing."""

from __future__ import annotations

import operator

import numpy as np
import pytest

from iso_mj import make_env
from iso_mj.worlds.navigation.heuristic import navigation_heuristic
from iso_mj.worlds.scripted import random_policy
from iso_mj.rollout import BatchPolicy, Rollout, RolloutError, WorldSeeds, run_episodes, seed_episode


def nav(i: int = 0):
    return make_env("navigation", n_agents=3, max_steps=30)


class LinearPolicy(BatchPolicy):
    """Deterministic actions from the observations alone (so a world's trajectory depends
    only on its own seed, never on the other worlds of the batch)."""

    def __init__(self, obs_dim: int, n_actions: int):
        self.w = np.random.default_rng(0).normal(size=(obs_dim, n_actions))
        self.resets = 0

    def reset(self, rows):
        self.resets += int(rows.sum())

    def act(self, obs, masks, state):
        return (obs @ self.w).argmax(-1)


def trajectories(records_and_rollout):
    records, _ = records_and_rollout
    return [(r["episode"], r["return"], r["length"], r["success"]) for r in records]


def separate_runs(policy_factory, episodes: int, seed: int):
    """Each episode (seed, e) alone in a fresh one-world rollout, stepped by hand."""
    out = []
    for e in range(episodes):
        policy = policy_factory()
        batch = isinstance(policy, BatchPolicy)
        rollout = Rollout([nav()], env_policy=None if batch else policy, seeder=lambda k: None)
        rollout.reset([(seed, e)])
        while rollout.active.any():
            b = rollout.step(policy.act(rollout.obs, rollout.masks, rollout.state) if batch else None)
        r = b.records[0]
        out.append((e, r["return"], r["length"], r["success"]))
    return out


@pytest.mark.parametrize("policy", ["batch", "scripted"])
def test_k_worlds_batched_give_the_same_trajectories_as_separate_runs(policy):
    env = nav()
    d, n_act = env.observation_space(env.possible_agents[0]).shape[0], env.action_space(env.possible_agents[0]).n
    make = (lambda: LinearPolicy(d, n_act)) if policy == "batch" else (lambda: random_policy)
    alone = separate_runs(make, 5, seed=11)
    batched = trajectories(run_episodes(nav, make(), 5, 11, num_envs=3))
    assert batched == alone
    assert len({r for _, r, _, _ in alone}) > 1  # the episodes differ from each other


def test_the_policy_is_called_once_per_step_for_all_worlds():
    calls = []

    class Counting(LinearPolicy):
        def act(self, obs, masks, state):
            calls.append(obs.shape)
            return super().act(obs, masks, state)

    env = nav()
    p = Counting(env.observation_space("robot_0").shape[0] if "robot_0" in env.possible_agents
                 else env.observation_space(env.possible_agents[0]).shape[0], 5)
    records, rollout = run_episodes(nav, p, 4, 0, num_envs=4)
    assert {shape[0] for shape in calls} == {4}
    assert len(calls) == max(r["length"] for r in records)
    assert rollout.stats.steps == sum(r["length"] for r in records)
    assert p.resets == 4


@pytest.mark.parametrize("backend", ["processes", "threads"])
def test_processes_and_threads_step_exactly_as_serial(backend):
    def run(backend, threads):
        rollout = Rollout(nav, num_envs=4, threads=threads, backend=backend,
                          seeder=WorldSeeds([np.random.default_rng(s) for s in range(4)]))
        rollout.start()
        rng = np.random.default_rng(3)
        frames = []
        try:
            for _ in range(70):  # more than two episodes of 30 steps: auto resets included
                b = rollout.step(rng.integers(0, 5, size=(4, 3)))
                frames.append((b.obs, b.state, b.masks, b.labels, b.rewards, b.terminated, b.truncated, b.done,
                               b.next_obs, sorted(b.records)))
        finally:
            rollout.close()
        return frames

    serial = run("serial", 1)
    other = run(backend, 2)
    assert sum(f[7].sum() for f in serial) >= 4  # episodes ended and restarted
    for a, b in zip(serial, other):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)


def test_scripted_policies_run_inside_worker_processes():
    alone = trajectories(run_episodes(nav(), navigation_heuristic, 4, 7))
    workers = trajectories(run_episodes(nav, navigation_heuristic, 4, 7, num_envs=4, threads=2))
    assert workers == alone


def test_arrays_match_the_env_dicts():
    env = nav()
    rollout = Rollout([env], seeder=lambda k: None)
    rollout.reset([(5, 0)])
    ref = nav()
    obs, infos = seed_episode(ref, 5, 0)
    agents = ref.possible_agents
    np.testing.assert_array_equal(rollout.obs[0], np.stack([obs[a] for a in agents]))
    np.testing.assert_array_equal(rollout.labels[0], [infos[a]["intent"] for a in agents])
    np.testing.assert_array_equal(rollout.state[0], ref.state())
    total = 0.0
    rng = np.random.default_rng(0)
    while rollout.active.any():
        a = rng.integers(0, 5, size=(1, 3))
        live = list(ref.agents)
        obs, rew, term, trunc, infos = ref.step({ag: a[0, agents.index(ag)] for ag in live})
        b = rollout.step(a)
        for ag in live:
            i = agents.index(ag)
            assert b.masks[0, i]
            np.testing.assert_array_equal(b.next_obs[0, i], obs[ag])
            assert b.rewards[0, i] == np.float32(rew[ag]) and b.terminated[0, i] == term[ag]
        total += sum(rew.values())
        assert b.truncated[0] == (any(trunc.values()) and not all(term.values()))
        np.testing.assert_array_equal(b.next_masks[0], b.masks[0] & ~b.terminated[0])
        np.testing.assert_array_equal(rollout.masks[0], [ag in ref.agents for ag in agents] if ref.agents else False)
        assert not rollout.obs[0][~rollout.masks[0]].any()
    assert b.records[0]["return"] == pytest.approx(total)
    assert b.records[0]["length"] == ref.step_count


def test_max_episode_steps_cuts_and_truncates():
    records, _ = run_episodes(nav, random_policy, 2, 0, max_episode_steps=7)
    assert [r["length"] for r in records] == [7, 7]


def test_a_failing_world_in_a_worker_is_a_clear_error():
    def tagged(i):
        env = nav(i)
        env.tag = i
        return env

    def bad_in(worlds):
        def policy(env):
            if env.tag in worlds:
                raise ZeroDivisionError(f"boom in world {env.tag}")
            return random_policy(env)
        return policy

    # world 1 lives in the worker process: its error comes back with the worker's traceback
    with pytest.raises(RolloutError, match="boom in world 1"):
        run_episodes(tagged, bad_in({1}), 2, 0, num_envs=2, threads=2)
    # world 0 is stepped here: its error is raised as it is, and the worker's pipe stays usable
    rollout = Rollout(tagged, num_envs=2, threads=2, env_policy=bad_in({0}), seeder=lambda k: (0, k))
    rollout.start()
    with pytest.raises(ZeroDivisionError, match="boom in world 0"):
        rollout.step()
    assert rollout.call(operator.attrgetter("tag")) == [0, 1]
    rollout.close()


def test_bad_action_shape_is_an_error():
    rollout = Rollout([nav()], seeder=lambda k: (0, 0))
    rollout.start()
    with pytest.raises(ValueError, match=r"\(K, N"):
        rollout.step(np.zeros((2, 3), np.int64))


def test_idle_worlds_have_nothing_in_play():
    from iso_mj.rollout import Subscriber

    seen = []

    class Watch(Subscriber):
        def on_step(self, rollout, batch):
            seen.append((batch.active.copy(), batch.masks.copy(), batch.labels.copy()))

    # 4 episodes cut at 5 steps on 3 worlds: two worlds sit idle while the fourth episode runs
    records, _ = run_episodes(nav, random_policy, 4, 0, num_envs=3, max_episode_steps=5, subscribers=[Watch()])
    assert [r["episode"] for r in records] == [0, 1, 2, 3]
    assert any(not active.all() for active, _, _ in seen)
    for active, masks, labels in seen:
        assert not masks[~active].any() and (labels[~active] == -1).all()
