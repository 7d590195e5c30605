"""Policies on the rollout's arrays, and `run_episodes`: E seeded episodes over K worlds.

Two kinds of policy go through the same engine:

- a *batch policy* (`BatchPolicy`, e.g. `LearnerPolicy` over a learner or a checkpoint)
  acts for all K worlds in one call from the (K, N, d) observations;
- a *scripted policy* ``policy(env) -> {agent: action}`` (the heuristics, random, noisy),
  which reads the world itself, runs inside each world's process; its dict goes to
  ``env.step`` untouched, so a seeded episode is what it was when each loop ran its own.
"""

from __future__ import annotations

from typing import Any, Callable, Iterable, Sequence

import numpy as np

from iso_mj.rollout.engine import EpisodeList, Rollout, Subscriber

__all__ = ["BatchPolicy", "EpisodeStats", "IntentAccuracy", "IntentScore", "LearnerPolicy", "is_batch_policy", "run_episodes"]


class BatchPolicy:
    """Acts for K worlds at once.  `intent_probs` holds the last (K, N, |I|) intention
    distributions where the policy predicts them, else None."""

    intent_probs: np.ndarray | None = None

    def start(self, num_worlds: int) -> None:
        """Before the first step of a set of K worlds."""

    def reset(self, rows: np.ndarray) -> None:
        """New episodes start in the worlds `rows` ((K,) bool)."""

    def act(self, obs: np.ndarray, masks: np.ndarray, state: np.ndarray) -> np.ndarray:
        raise NotImplementedError


def is_batch_policy(policy: Any) -> bool:
    return isinstance(policy, BatchPolicy)


class LearnerPolicy(BatchPolicy):
    """A learner (duck-typed: act / initial_carry / reset_carry) as a batch policy: greedy by
    default, sampled with ``explore=True``.  Its carry (GAIN's hidden state) is kept per world
    and zeroed where an episode starts."""

    def __init__(self, learner: Any, explore: bool = False):
        self.learner, self.explore = learner, explore
        self.carry = None
        self.starts: np.ndarray | None = None
        self.intent_probs = None

    def start(self, num_worlds: int) -> None:
        self.carry = self.learner.initial_carry(num_worlds)
        self.starts = np.ones(num_worlds, bool)
        self.intent_probs = None

    def reset(self, rows: np.ndarray) -> None:
        self.starts = rows.copy() if self.starts is None else self.starts | rows

    def act(self, obs: np.ndarray, masks: np.ndarray, state: np.ndarray | None = None) -> np.ndarray:
        if self.starts is None or len(self.starts) != len(obs):
            self.start(len(obs))
        carry = self.learner.reset_carry(self.carry, self.starts)
        out = self.learner.act(obs, masks, explore=self.explore, carry=carry)
        self.carry = out.carry
        self.starts = np.zeros(len(obs), bool)
        self.intent_probs = out.intent_probs
        return out.actions


class EpisodeStats(Subscriber):
    """Per-episode records (return, success, length, the world's event counts), kept in
    episode order whatever world ran them."""

    def __init__(self):
        self.records: dict[int, dict] = {}

    def on_episode(self, rollout, world, record) -> None:
        self.records[record["episode"]] = record

    def ordered(self) -> list[dict]:
        return [self.records[e] for e in sorted(self.records)]


class IntentAccuracy:
    """Running accuracy of argmax p_i against the env's labels, over real agents with a label
    (the paper's intention accuracy; ``iso_mj.experiment.metrics`` re-exports it)."""

    def __init__(self) -> None:
        self.correct = 0
        self.total = 0

    def update(self, probs: np.ndarray | None, labels: np.ndarray, masks: np.ndarray) -> None:
        if probs is None:
            return
        keep = masks & (labels >= 0)
        self.correct += int((probs.argmax(-1) == labels)[keep].sum())
        self.total += int(keep.sum())

    @property
    def value(self) -> float | None:
        return self.correct / self.total if self.total else None


class IntentScore(Subscriber):
    """Intention accuracy of a batch policy's predictions against the env's labels."""

    def __init__(self, policy: Any):
        self.policy, self.accuracy = policy, IntentAccuracy()

    def on_step(self, rollout, batch) -> None:
        probs = getattr(self.policy, "intent_probs", None)
        if probs is not None:
            self.accuracy.update(probs, batch.labels, batch.masks & batch.active[:, None])


def run_episodes(
    worlds: Any,
    policy: Any,
    episodes: int,
    seed: int,
    *,
    num_envs: int = 1,
    threads: int = 1,
    subscribers: Iterable[Subscriber] = (),
    max_episode_steps: int | None = None,
    keep_infos: bool = False,
    rollout: Rollout | None = None,
    on_step: Callable[[], None] | None = None,
    seeds: Sequence[int] | None = None,
) -> tuple[list[dict], Rollout]:
    """Run episodes 0 .. `episodes` - 1 of `seed` (the seeding rule: reset(seed + e)) with
    `policy` over `num_envs` worlds; returns the episode records in episode order and the
    (closed) rollout, whose `stats` hold env steps and stepping seconds.

    `worlds`: an env (one world, here), a list of envs, or a factory ``index -> env``.  A
    batch policy acts once per step for all worlds; a scripted one runs in each world.
    `seeds`: explicit seeds instead (episode e is episode 0 of seeds[e]).
    `rollout`: a Rollout to reuse (then `worlds`, `num_envs`, `threads` are ignored and it is
    left open); it must have been built with this scripted policy as its env_policy.
    """
    if seeds is not None:
        episodes = len(seeds)
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    batch = is_batch_policy(policy)
    stats = EpisodeStats()
    subs = [stats, *subscribers]
    own = rollout is None
    if own:
        if isinstance(worlds, (list, tuple)) or hasattr(worlds, "possible_agents") or not callable(worlds):
            envs = list(worlds) if isinstance(worlds, (list, tuple)) else [worlds]
            rollout = Rollout(envs, threads=threads, env_policy=None if batch else policy,
                              max_episode_steps=max_episode_steps, keep_infos=keep_infos)
        else:
            rollout = Rollout(worlds, num_envs=min(num_envs, episodes), threads=threads,
                              env_policy=None if batch else policy, max_episode_steps=max_episode_steps,
                              keep_infos=keep_infos)
    saved = rollout.seeder, rollout.subscribers
    rollout.seeder, rollout.subscribers = EpisodeList(seed, episodes, seeds), subs
    try:
        rollout.start()
        if batch:
            policy.start(rollout.K)
        while rollout.active.any():
            if batch:
                policy.reset(rollout.starts & rollout.active)
                actions = policy.act(rollout.obs, rollout.masks, rollout.state)
                rollout.step(actions)
            else:
                rollout.step(None)
            if on_step is not None:
                on_step()
    finally:
        rollout.seeder, rollout.subscribers = saved
        if own:
            rollout.close()
    return stats.ordered(), rollout

