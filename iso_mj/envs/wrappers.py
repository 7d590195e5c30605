"""Wrappers over any of our ParallelEnvs, for the robustness tests and for value-based learners.

`ObservationNoise(env, sigma)`: seeded Gaussian noise on the observations (paper: sigma = 0.1),
and on `state()` only when asked. Rewards, terminations, truncations, infos (the ground truth
that intention labellers read), the action path and the physics are the wrapped env's, untouched.

`DiscretiseActions(env, k)`: `Discrete(k)` over a world whose actions are `Box` of shape (2,)
(defense_v0), so that QMIX, QTRAN or COMA can run on it. Action 0 stays (the Box centre);
actions 1 ... k-1 are k - 1 evenly spaced directions at full magnitude, counter-clockwise
from +x: direction i points at angle 2 pi (i - 1) / (k - 1), and maps to
centre + half_range * (cos, sin). For k = 9 (with the Box [-1, 1]^2):

| action | 0 | 1 | 2 | 3 | 4 | 5 | 6 | 7 | 8 |
|---|---|---|---|---|---|---|---|---|---|
| direction | stay | E | NE | N | NW | W | SW | S | SE |
| Box action | (0, 0) | (1, 0) | (.71, .71) | (0, 1) | (-.71, .71) | (-1, 0) | (-.71, -.71) | (0, -1) | (.71, -.71) |

`TeamReward(env)`: every robot in a step's reward dict receives the team's mean reward of that
step (BenchMARL's and EPyMARL's shared reward): the team's sum, and so the ACR, is unchanged,
but a robot's own credit (defense's interception bonus to the robot that touched) is spread
over the team. The issue-17 audit compares learning with and without it.

All are PettingZoo `BaseParallelWrapper`s: `possible_agents`, `agents`, the spaces, `state()`,
and `unwrapped` (with `model`, `data`, the world's arrays) reach the wrapped env; wrappers stack.
"""

from __future__ import annotations

from typing import Any, Mapping

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv
from pettingzoo.utils import BaseParallelWrapper

from iso_mj.envs.base import action_names_error


def _env_name(env: ParallelEnv) -> str:
    return str(getattr(env.unwrapped, "name", type(env.unwrapped).__name__))


class ObservationNoise(BaseParallelWrapper):
    """Adds N(0, sigma^2) to every observation entry (and to `state()` when `state_noise`).

    The noise is then clipped into the observation (state) space, so noisy observations stay
    valid; our observations are normalised well inside their bounds, so the clip is rare.
    The noise generator is seeded from `seed` and reseeded on every `reset(seed=s)` from
    (`seed`, s): the same seeds give the same noise, whatever the wrapped env does with s.
    Observation noise and state noise come from separate streams, so calling `state()`
    never changes the observation noise.
    """

    def __init__(self, env: ParallelEnv, sigma: float, seed: int | None = None, state_noise: bool = False):
        super().__init__(env)
        if not (np.isfinite(sigma) and sigma >= 0.0):
            raise ValueError(f"ObservationNoise: sigma must be a finite number >= 0, got {sigma!r}")
        if seed is not None and (not isinstance(seed, (int, np.integer)) or seed < 0):
            raise ValueError(f"ObservationNoise: seed must be an int >= 0 or None, got {seed!r}")
        self.sigma = float(sigma)
        self.state_noise = bool(state_noise)
        self._seed = seed
        self._reseed(None)

    def _reseed(self, reset_seed: int | None) -> None:
        entropy = [
            0x0B5E, int(self._seed is not None), int(self._seed or 0), int(reset_seed is not None), int(reset_seed or 0)
        ]
        observation_stream, state_stream = np.random.SeedSequence(entropy).spawn(2)
        self._obs_rng = np.random.default_rng(observation_stream)
        self._state_rng = np.random.default_rng(state_stream)

    def _noisy(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        if not obs or self.sigma == 0.0:
            return obs
        agents = list(obs)
        clean = np.stack([np.asarray(obs[a]) for a in agents])
        noisy = clean + self.sigma * self._obs_rng.standard_normal(clean.shape, dtype=np.float32)
        space = self.env.observation_space(agents[0])
        if isinstance(space, gymnasium.spaces.Box):
            np.clip(noisy, space.low, space.high, out=noisy)
        noisy = noisy.astype(clean.dtype, copy=False)
        return dict(zip(agents, noisy))

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._reseed(seed)
        obs, infos = self.env.reset(seed=seed, options=options)
        return self._noisy(obs), infos

    def step(self, actions: Mapping[str, Any]):
        obs, rewards, terminations, truncations, infos = self.env.step(actions)
        return self._noisy(obs), rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        state = self.env.state()
        if not self.state_noise or self.sigma == 0.0:
            return state
        noisy = state + self.sigma * self._state_rng.standard_normal(state.shape, dtype=np.float32)
        space = getattr(self.env, "state_space", None)
        if isinstance(space, gymnasium.spaces.Box):
            np.clip(noisy, space.low, space.high, out=noisy)
        return noisy.astype(state.dtype, copy=False)


def direction_table(k: int) -> np.ndarray:
    """(k, 2): row 0 stays, row i >= 1 is the unit vector at angle 2 pi (i - 1) / (k - 1)."""
    if not isinstance(k, (int, np.integer)) or k < 2:
        raise ValueError(f"DiscretiseActions: k must be an int >= 2 (stay + k - 1 directions), got {k!r}")
    angles = 2.0 * np.pi * np.arange(k - 1) / (k - 1)
    table = np.zeros((k, 2))
    table[1:, 0], table[1:, 1] = np.cos(angles), np.sin(angles)
    table[np.abs(table) < 1e-12] = 0.0  # exact zeros on the axes
    return table


class DiscretiseActions(BaseParallelWrapper):
    """`Discrete(k)` actions over a Box (2,) world; see the module docstring for the table."""

    def __init__(self, env: ParallelEnv, k: int = 9):
        super().__init__(env)
        table = direction_table(k)
        box = env.action_space(env.possible_agents[0])
        for agent in env.possible_agents:
            space = env.action_space(agent)
            if not isinstance(space, gymnasium.spaces.Box) or space.shape != (2,) or space != box:
                raise ValueError(
                    f"DiscretiseActions needs the same Box action space of shape (2,) for every agent; "
                    f"agent {agent!r} has {space}"
                )
        if not (np.isfinite(box.low).all() and np.isfinite(box.high).all()):
            raise ValueError(f"DiscretiseActions needs a bounded Box, got {box}")
        centre, half = (box.high + box.low) / 2.0, (box.high - box.low) / 2.0
        self.k = int(k)
        self.table = table
        self.box_actions = (centre + half * table).astype(box.dtype)  # (k, 2): what each action sends
        self._spaces = {agent: gymnasium.spaces.Discrete(self.k) for agent in env.possible_agents}
        self._space = gymnasium.spaces.Discrete(self.k)

    def action_space(self, agent: str) -> gymnasium.spaces.Discrete:
        return self._spaces[agent]

    def step(self, actions: Mapping[str, Any]):
        return self.env.step(self.to_box(actions))

    def to_box(self, actions: Mapping[str, Any]) -> dict[str, np.ndarray]:
        """The wrapped env's Box actions for discrete `actions`, or ValueError naming the culprit."""
        name = f"{_env_name(self)} (DiscretiseActions k={self.k})"
        if not isinstance(actions, Mapping):
            raise ValueError(f"{name}: actions must be a dict agent -> action, got {type(actions).__name__}")
        agents, possible = list(self.env.agents), self.env.possible_agents
        # As the env base: entries for robots already out of play are ignored, others are errors.
        if any(a not in actions for a in agents) or (len(actions) != len(agents) and any(a not in possible for a in actions)):
            raise action_names_error(name, actions, agents, possible)
        try:
            values = np.asarray([actions[a] for a in agents])
        except (ValueError, TypeError):
            values = None
        if values is None or not self._ok(values, len(agents)):
            bad = next((a for a in agents if not self._ok_one(actions[a])), agents[0])
            raise ValueError(
                f"{name}: action for agent {bad!r} is {actions[bad]!r}, which is not in its action space {self._space}"
            )
        rows = self.box_actions[values.astype(np.int64)]
        return dict(zip(agents, rows))

    def _ok(self, values: np.ndarray, count: int) -> bool:
        return (
            values.dtype.kind in "iu"
            and values.shape == (count,)
            and bool(((values >= 0) & (values < self.k)).all())
        )

    def _ok_one(self, action: Any) -> bool:
        try:
            value = np.asarray(action)
        except (ValueError, TypeError):
            return False
        return value.dtype != object and self._ok(value[None], 1)


class TeamReward(BaseParallelWrapper):
    """Each robot's reward replaced by the mean over the robots in this step's reward dict;
    observations, infos (``reward/<term>`` stay per robot), flags and physics untouched."""

    def step(self, actions: Mapping[str, Any]):
        obs, rewards, terminated, truncated, infos = self.env.step(actions)
        if rewards:
            mean = float(np.mean([float(r) for r in rewards.values()]))
            rewards = {agent: mean for agent in rewards}
        return obs, rewards, terminated, truncated, infos
