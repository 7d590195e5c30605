"""One world as fixed-size arrays: the dict <-> array packing, resolved once per world.

A `Layout` says what the arrays look like (N agent slots in `possible_agents` order, the
observation size d, the state size S, the action space); a `WorldSlot` owns one env and
turns its PettingZoo dicts into rows of those arrays and rows of actions back into the
dict that `env.step` takes.  Agent indices are resolved once: when a dict names every
agent in `possible_agents` order (what our worlds return while the whole team plays) it
is packed with one `np.stack`, with no per-agent Python beyond reading the values.

Pure numpy; the env is duck-typed (any PettingZoo ParallelEnv).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

__all__ = ["Layout", "WorldSlot", "seed_episode"]


def seed_episode(env: Any, seed: int, episode: int = 0) -> tuple[dict, dict]:
    """The one seeding rule of every episode loop: ``reset(seed + episode)``, and each agent's
    action space seeded with ``seed + 7919 * episode + i``, so that episode k of a seeded run
    (random and noisy actions included) is the same wherever and in whichever world it runs."""
    out = env.reset(seed=int(seed) + int(episode))
    for i, agent in enumerate(env.possible_agents):
        env.action_space(agent).seed(int(seed) + int(episode) * 7919 + i)
    return out


@dataclass(frozen=True)
class Layout:
    """The array shapes of a world: N slots, observations (d,), state (S,), actions."""

    agents: tuple[str, ...]
    obs_shape: tuple[int, ...]
    obs_dim: int
    state_dim: int
    use_state: bool  # state from env.state(); else the concatenated observations
    action_space: Any
    action_shape: tuple[int, ...]
    action_dtype: Any
    intents: tuple[str, ...]

    @property
    def n(self) -> int:
        return len(self.agents)

    @classmethod
    def of(cls, env: Any, use_state: bool | None = None) -> "Layout":
        agents = tuple(env.possible_agents)
        if not agents:
            raise ValueError("env has no possible_agents")
        ob = env.observation_space(agents[0])
        obs_shape = tuple(ob.shape)
        obs_dim = int(np.prod(obs_shape))
        if use_state is None:
            use_state = getattr(env, "state_space", None) is not None or _has_state(env)
        space = getattr(env, "state_space", None)
        if use_state and space is not None and getattr(space, "shape", None):
            state_dim = int(np.prod(space.shape))
        elif use_state:
            state_dim = int(np.asarray(env.state()).size)
        else:
            state_dim = len(agents) * obs_dim
        act = env.action_space(agents[0])
        shape = tuple(act.shape or ())
        dtype = np.int64 if not shape and np.issubdtype(act.dtype, np.integer) else act.dtype
        return cls(agents, obs_shape, obs_dim, state_dim, bool(use_state), act, shape, np.dtype(dtype),
                   tuple(getattr(env, "intents", ()) or ()))


def _has_state(env: Any) -> bool:
    try:
        env.reset(seed=0)
        env.state()
        return True
    except NotImplementedError:
        return False


class WorldSlot:
    """One env seen as rows of fixed-size arrays; see the module docstring.

    The slot's current rows (`obs`, `mask`, `labels`, `state`) are those of the instant the
    next action is chosen at: zeros and mask False for agents out of play, label -1 where
    none.  `step` writes the step's outcome into the rows `out` hands it.
    """

    def __init__(self, env: Any, layout: Layout, max_episode_steps: int | None = None,
                 env_policy: Callable[[Any], dict] | None = None, keep_infos: bool = False):
        self.env, self.layout = env, layout
        self.max_len, self.env_policy, self.keep_infos = max_episode_steps, env_policy, keep_infos
        self.agents = layout.agents
        self.index = {a: i for i, a in enumerate(self.agents)}
        self._n = layout.n
        self._all = np.arange(self._n)
        self._labelled = bool(layout.intents)
        self._cache: tuple[tuple, np.ndarray] = ((), self._all[:0])
        self.ep_return = 0.0
        self.ep_len = 0
        self.env_seconds = 0.0  # time inside env.step (not the policy, not the packing)

    # ------------------------------------------------------------------ packing

    def _rows(self, keys: tuple) -> np.ndarray | slice:
        """The slot indices of the agents named by `keys` (a dict's keys, in order)."""
        if keys == self.agents:
            return slice(None)
        if keys == self._cache[0]:
            return self._cache[1]
        idx = np.fromiter((self.index[a] for a in keys), np.int64, len(keys))
        self._cache = (keys, idx)
        return idx

    def _pack_obs(self, obs: dict, out: np.ndarray, zeroed: bool = False) -> None:
        """Write `obs` into `out` (N, d), zeros elsewhere (`zeroed`: `out` is zeros already)."""
        if not obs:
            if not zeroed:
                out[:] = 0.0
            return
        keys = tuple(obs)
        values = np.array(list(obs.values()))
        if keys == self.agents:  # the whole team, in order: one copy
            out[:] = values.reshape(self._n, -1)
            return
        if not zeroed:
            out[:] = 0.0
        out[self._rows(keys)] = values.reshape(len(keys), -1)

    def _pack_labels(self, infos: dict | None, out: np.ndarray) -> None:
        out[:] = -1
        if not self._labelled or not infos:
            return
        values = [(i or {}).get("intent") for i in infos.values()]
        out[self._rows(tuple(infos))] = [-1 if v is None else v for v in values]

    def _state(self, obs_row: np.ndarray, out: np.ndarray) -> None:
        if self.layout.use_state:
            state = self.env.state()
            out[:] = state if getattr(state, "ndim", 0) == 1 else np.asarray(state).reshape(-1)
        else:
            out[:] = obs_row.reshape(-1)

    def _mask(self, out: np.ndarray) -> bool:
        """Write the in-play mask; True when the whole team plays."""
        live = self.env.agents
        if len(live) == self._n:
            out[:] = True
            return True
        out[:] = False
        if live:
            out[self._rows(tuple(live))] = True
        return False

    # ------------------------------------------------------------------ episodes

    def reset(self, seed: int, episode: int, obs: np.ndarray, mask: np.ndarray, labels: np.ndarray,
              state: np.ndarray) -> dict | None:
        """Start episode `episode` of `seed` (the seeding rule) and write its first rows.
        Returns the reset infos when the slot keeps infos."""
        ob, infos = seed_episode(self.env, seed, episode)
        infos = infos or {}
        self._pack_obs(ob, obs)
        self._pack_labels(infos, labels)
        self._mask(mask)
        self._state(obs, state)
        self.ep_return, self.ep_len = 0.0, 0
        return infos if self.keep_infos else None

    def step(self, action_row: np.ndarray | None, out_actions: np.ndarray, next_obs: np.ndarray,
             rewards: np.ndarray, terminated: np.ndarray, next_state: np.ndarray, mask: np.ndarray,
             labels: np.ndarray) -> tuple[bool, bool, dict | None, tuple | None]:
        """One env step.  `action_row` (N, ...) in env units, or None to ask the slot's env policy
        (whose dict goes to env.step untouched and is packed into `out_actions`).  Writes the
        outcome rows (`out_actions`, `next_obs`, `rewards`, `terminated`, `next_state` are zeros
        on entry); `mask` and `labels` become those of the next instant.

        Returns (truncated, done, episode record or None, (reward dict, infos dict) or None).
        """
        env = self.env
        live = tuple(env.agents)
        if action_row is None:
            act = self.env_policy(env)
            if act:
                values = np.asarray(list(act.values()))
                out_actions[self._rows(tuple(act))] = values.reshape(len(act), *out_actions.shape[1:])
        else:
            rows = self._rows(live)
            act = dict(zip(live, action_row if isinstance(rows, slice) else action_row[rows]))
        t0 = time.perf_counter()
        try:
            ob, rew, term, trunc, infos = env.step(act)
        except Exception as error:
            self.env_seconds += time.perf_counter() - t0
            if getattr(env, "physics_error", None) is not error:
                raise
            # The physics failed (the env ended the episode, see envs/base.py): a cut with
            # nothing to learn from; the caller keeps the pre-step rows as the next ones.
            mask[:] = False
            labels[:] = -1
            self.ep_len += 1
            record = {**self.episode_record(), "physics_error": str(error)}
            return True, True, record, ({}, {}) if self.keep_infos else None
        self.env_seconds += time.perf_counter() - t0
        infos = infos or {}
        self._pack_obs(ob, next_obs, zeroed=True)
        if rew:
            values = list(rew.values())
            rewards[self._rows(tuple(rew))] = values
            self.ep_return += sum(values)
        if term:
            terminated[self._rows(tuple(term))] = list(term.values())
        self.ep_len += 1
        truncated = any(trunc.values()) if trunc else False
        done = not env.agents or (self.max_len is not None and self.ep_len >= self.max_len)
        if done and not truncated:
            was = np.zeros(self._n, bool)
            was[self._rows(live)] = True
            truncated = not terminated[was].all()  # cut with agents still in play
        self._state(next_obs, next_state)
        full = self._mask(mask)
        self._pack_labels(infos, labels)
        if not full:
            labels[~mask] = -1
        record = self.episode_record() if done else None
        raw = (rew, infos) if self.keep_infos else None
        return bool(truncated), bool(done), record, raw

    def episode_record(self) -> dict:
        stats = dict(getattr(self.env, "episode_stats", None) or {})
        success = stats.get("success")
        return {"return": stats.get("return", self.ep_return), "length": self.ep_len,
                "success": None if success is None else float(success), "stats": stats}
