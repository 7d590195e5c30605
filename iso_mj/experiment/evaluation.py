"""Running a policy for whole episodes and summarising them (TSR, return, collisions)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from iso_mj.envs.base import MujocoParallelEnv
from iso_mj.envs.heuristics import Policy
from iso_mj.experiment.metrics import average_cumulative_reward, task_success_rate


@dataclass
class EpisodeSummary:
    """Totals of a set of episodes, one entry per episode."""

    returns: list[float] = field(default_factory=list)
    successes: list[float] = field(default_factory=list)
    lengths: list[int] = field(default_factory=list)
    events: dict[str, list[float]] = field(default_factory=dict)
    env_steps: int = 0
    seconds: float = 0.0

    @property
    def tsr(self) -> float | None:
        """Task success rate: the share of episodes that succeeded (None before any episode)."""
        return task_success_rate(self.successes)

    @property
    def mean_return(self) -> float | None:
        """ACR: the mean over episodes of the team return (None before any episode)."""
        return average_cumulative_reward(self.returns)

    @property
    def steps_per_second(self) -> float:
        return self.env_steps / self.seconds if self.seconds > 0 else float("nan")

    def mean_event(self, name: str) -> float:
        values = self.events.get(name, [])
        return float(np.mean(values)) if values else 0.0


def reset_episode(env: MujocoParallelEnv, seed: int, episode: int) -> tuple[dict, dict]:
    """reset(seed + episode) and seed each agent's action space from the same numbers, so
    that episode k of a seeded run (random actions included) is the same wherever it runs."""
    out = env.reset(seed=seed + episode)
    for i, agent in enumerate(env.possible_agents):
        env.action_space(agent).seed(seed + episode * 7919 + i)
    return out


def run_episodes(
    env: MujocoParallelEnv,
    policy: Policy,
    episodes: int,
    seed: int,
    on_step: Callable[[], None] | None = None,
    on_episode: Callable[[int, dict], None] | None = None,
) -> EpisodeSummary:
    """Run `episodes` episodes with seeds seed, seed + 1, ...; `seconds` counts env.step only."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    summary = EpisodeSummary()
    for episode in range(episodes):
        reset_episode(env, seed, episode)
        while env.agents:
            actions = policy(env)
            start = time.perf_counter()  # env time only: steps/s should not include the policy
            env.step(actions)
            summary.seconds += time.perf_counter() - start
            summary.env_steps += 1
            if on_step is not None:
                on_step()
        stats = dict(env.episode_stats)
        summary.returns.append(stats.pop("return"))
        summary.successes.append(stats.pop("success"))
        stats.pop("failure", None)
        summary.lengths.append(env.step_count)
        for key, value in stats.items():
            summary.events.setdefault(key, []).append(value)
        if on_episode is not None:
            on_episode(episode, env.episode_stats)
    return summary
