"""Running a policy for whole episodes (through iso_mj.rollout) and summarising them (TSR, return, collisions)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from iso_mj.envs.base import MujocoParallelEnv
from iso_mj.envs.heuristics import Policy
from iso_mj.experiment.metrics import average_cumulative_reward, task_success_rate
from iso_mj.rollout import BatchPolicy, Subscriber, seed_episode
from iso_mj.rollout import run_episodes as _run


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
    """The one seeding rule (iso_mj.rollout.seed_episode): reset(seed + episode) and each agent's
    action space seeded from the same numbers, so that episode k of a seeded run (random
    actions included) is the same wherever it runs."""
    return seed_episode(env, seed, episode)


class _Hooks(Subscriber):
    def __init__(self, on_episode):
        self.on_episode_cb = on_episode

    def on_episode(self, rollout, world, record) -> None:
        if self.on_episode_cb is not None:
            self.on_episode_cb(record["episode"], record["stats"])


def run_episodes(
    env: MujocoParallelEnv | Callable[[int], MujocoParallelEnv],
    policy: Policy | BatchPolicy,
    episodes: int,
    seed: int,
    on_step: Callable[[], None] | None = None,
    on_episode: Callable[[int, dict], None] | None = None,
    *,
    num_envs: int = 1,
    threads: int = 1,
) -> EpisodeSummary:
    """Run episodes 0 .. `episodes` - 1 of `seed` (reset seeds seed, seed + 1, ...) through the
    rollout layer and summarise them in episode order.

    `env`: one env, or a factory ``index -> env`` for `num_envs` worlds in `threads` workers.
    `policy`: a scripted ``policy(env) -> dict`` or a batch policy (a checkpoint's).
    `on_step()` after each (batched) step; `on_episode(episode, episode_stats)` as each ends.
    `seconds` counts the time inside env.step only (per worker, when threads > 1)."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if hasattr(env, "possible_agents") and num_envs > 1:
        raise ValueError("run_episodes: num_envs > 1 needs an env factory (index -> env), not one env")
    worlds = env
    records, rollout = _run(worlds, policy, episodes, seed, num_envs=num_envs, threads=threads,
                            subscribers=[_Hooks(on_episode)], on_step=on_step)
    summary = EpisodeSummary()
    for rec in records:
        stats = dict(rec["stats"])
        summary.returns.append(stats.pop("return", rec["return"]))
        summary.successes.append(stats.pop("success", rec["success"]))
        stats.pop("failure", None)
        summary.lengths.append(rec["length"])
        for key, value in stats.items():
            summary.events.setdefault(key, []).append(value)
    summary.env_steps = rollout.stats.steps
    summary.seconds = rollout.stats.env_seconds / rollout.T
    return summary
