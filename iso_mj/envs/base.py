"""The one ParallelEnv that every world shares.

A world is a subclass that fills a small set of hooks, in the manner of dm_control's
composer tasks and MPE's scenarios:

    _build_world()          compose the MJCF and compile it once (a sim.World)
    _initialize_episode(rng)  place robots, targets, obstacles; randomness only from rng
    _actions_to_ctrl(actions, live)  the validated actions (n, ...) -> one ctrl array
    _after_physics()        read contacts and positions; return StepOutcome
    _observations()         (n, obs_dim) float32, one row per robot
    state()                 the global state vector

This base does everything else once for all worlds: action validation (a bad action
raises before the world is touched; see Actions below), stepping with `mj_step(nstep=frame_skip)`,
the agent list, truncation, the PettingZoo dicts, and rendering.

Actions, in every world: `step(actions)` takes a dict with one valid action for each agent in
`agents`. Actions for robots that have already left play (in `possible_agents`, no longer
in `agents`) are ignored, values unchecked, as PettingZoo's own parallel envs do: a
trainer that keeps a fixed group of robots (TorchRL's `PettingZooWrapper`) may send one for
every robot. A name that is no robot of this env, a robot in play left out, or a value
outside the robot's action space is a ValueError naming it, raised before anything moves.

Rendering, as PettingZoo's envs: `metadata["render_modes"] == ["rgb_array"]` (and
`render_fps`, one frame per env step), `Env(config, render_mode="rgb_array")` (or
`make_env(..., render_mode="rgb_array")`), then `render()` returns an (H, W, 3) uint8
frame of the arena seen from above (`iso_mj.sim.render`; needs `MUJOCO_GL=egl` or another
OpenGL back end). With `render_mode=None`, `render()` warns and returns None. `close()`
frees the renderer; it may be called any number of times.

Physics that fails loudly (as dm_control's PhysicsError): a step whose state goes
non-finite, that sets a MuJoCo warning (mjWARN_BADQACC, mjWARN_CONTACTFULL, ...) or that
puts a robot beyond the walls raises `iso_mj.sim.PhysicsError` from `step()`, naming the
world, the env step and the warning. The episode is over at that point: `agents` is empty,
`episode_stats["physics_errors"]` is 1 and `physics_error` holds the error, so a caller
(the runner) that catches it ends the episode cleanly, counts it, drops that step's
transition (there is none to learn from) and calls `reset()`; `step()` refuses until then.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar, Generic, Mapping, TypeVar

import gymnasium
import mujoco
import numpy as np
from pettingzoo import ParallelEnv

from iso_mj.config import ConfigError, WorldConfig
from iso_mj.sim.render import DEFAULT_SIZE, OverviewRenderer
from iso_mj.sim.world import PhysicsError, World

ConfigT = TypeVar("ConfigT", bound=WorldConfig)


@dataclass
class StepOutcome:
    """What a world reports after the physics of one env step, one entry per robot."""

    rewards: np.ndarray  # (n,) float
    terminated: np.ndarray  # (n,) bool: out of play from now on
    success: bool = False  # the episode's task is complete
    failure: bool = False  # the episode is lost (ends for everyone)
    events: dict[str, float] = field(default_factory=dict)  # counts for episode stats, e.g. collisions


class MujocoParallelEnv(ParallelEnv, Generic[ConfigT]):
    """A PettingZoo ParallelEnv over one compiled MuJoCo world."""

    world_name: ClassVar[str] = ""
    version: ClassVar[int] = 0
    intents: ClassVar[tuple[str, ...]] = ()
    # render_fps is per instance (one frame per env step: 1 / (timestep x frame_skip)); this
    # class value is that of the defaults (0.01 s x 10).
    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10, "is_parallelizable": True}

    def __init__(self, config: ConfigT, render_mode: str | None = None, render_size: tuple[int, int] = DEFAULT_SIZE):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(f"render_mode {render_mode!r} is not supported; allowed: None or one of "
                              f"{self.metadata['render_modes']}")
        self.config = config
        self.render_mode: str | None = render_mode
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / (config.timestep * config.frame_skip)}
        self.world: World = self._build_world()
        self.model: mujoco.MjModel = self.world.model
        self.data: mujoco.MjData = self.world.data
        self.frame_skip: int = config.frame_skip
        self.possible_agents: list[str] = list(self.world.robot_names)
        self._n = len(self.possible_agents)
        self._index = {agent: i for i, agent in enumerate(self.possible_agents)}
        # One space object per agent, always the same one: PettingZoo seeds them one by one.
        self._action_spaces = {a: self._make_action_space() for a in self.possible_agents}
        self._observation_spaces = {a: self._make_observation_space() for a in self.possible_agents}
        self._example_space = self._action_spaces[self.possible_agents[0]]
        self._uniform_bounds = _uniform_bounds(self._example_space)
        space = self._example_space
        self._discrete_range: tuple[int, int] | None = (
            (int(space.start), int(space.start + space.n)) if isinstance(space, gymnasium.spaces.Discrete) else None
        )
        self.state_space: gymnasium.spaces.Box = self._make_state_space()
        self._rng = np.random.default_rng(config.seed)
        self.agents: list[str] = []
        self._live = np.zeros(self._n, dtype=bool)
        self._ctrl = np.zeros(self.model.nu)
        self.step_count = 0
        self.episode_stats: dict[str, float] = {}
        self.physics_error: PhysicsError | None = None  # what ended the episode, if physics failed
        # Made now (so a bad render_size fails here), its GL context only on the first render().
        self._renderer = OverviewRenderer(self.model, config.arena_size, render_size) if render_mode else None

    # ------------------------------------------------------------------ hooks

    def _build_world(self) -> World:
        raise NotImplementedError

    def _make_action_space(self) -> gymnasium.Space:
        raise NotImplementedError

    def _make_observation_space(self) -> gymnasium.spaces.Box:
        raise NotImplementedError

    def _make_state_space(self) -> gymnasium.spaces.Box:
        raise NotImplementedError

    def _initialize_episode(self, rng: np.random.Generator) -> None:
        raise NotImplementedError

    def _actions_to_ctrl(self, actions: np.ndarray, live: np.ndarray) -> np.ndarray:
        """`actions` has one row per robot (zeros for robots out of play)."""
        raise NotImplementedError

    def _after_physics(self) -> StepOutcome:
        raise NotImplementedError

    def _observations(self) -> np.ndarray:
        raise NotImplementedError

    def _infos(self) -> list[dict[str, Any]]:
        """Per-robot info dicts (all n robots; the base keeps the live ones)."""
        return [{} for _ in range(self._n)]

    def _label_intents(self) -> np.ndarray | None:
        """(n,) online intention labels (indices into `intents`, -1 for none) of this instant.

        Called exactly once per reset and once per step, after the physics, so a labeller
        with history sees every frame; the base puts the labels in infos[agent]["intent"].
        """
        return None

    def _infos_with_intents(self) -> list[dict[str, Any]]:
        infos = self._infos()
        labels = self._label_intents() if self.config.intent_labels else None
        if labels is not None:
            for info, label in zip(infos, labels.tolist()):
                info["intent"] = label
        return infos

    def state(self) -> np.ndarray:
        raise NotImplementedError

    # ------------------------------------------------------------------ PettingZoo API

    @property
    def name(self) -> str:
        return f"{self.world_name}_v{self.version}"

    @property
    def n_agents(self) -> int:
        return self._n

    @property
    def live(self) -> np.ndarray:
        """(n,) bool: robots still in play."""
        return self._live.copy()

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.Space:
        return self._action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        mujoco.mj_resetData(self.model, self.data)
        self._initialize_episode(self._rng)
        mujoco.mj_forward(self.model, self.data)
        self.agents = list(self.possible_agents)
        self._live[:] = True
        self.step_count = 0
        self.episode_stats = {"return": 0.0, "success": 0.0, "failure": 0.0}
        self.physics_error = None
        obs = self._observations()
        infos = self._infos_with_intents()
        return dict(zip(self.agents, obs)), dict(zip(self.agents, infos))

    def step(self, actions: Mapping[str, Any]):
        if not self.agents:
            ended = f" (physics failed: {self.physics_error.warning})" if self.physics_error is not None else ""
            raise RuntimeError(f"{self.name}: step() called with no agents in play{ended}; call reset() first")
        full = self._validate_actions(actions)
        agents = self.agents
        try:
            self.world.step(self._actions_to_ctrl(full, self._live))
        except PhysicsError as error:
            raise self._end_by_physics(error) from None
        self.step_count += 1
        outcome = self._after_physics()

        all_live = len(agents) == self._n
        live_idx = slice(None) if all_live else np.flatnonzero(self._live)
        rewards = outcome.rewards[live_idx]
        ended = outcome.success or outcome.failure
        terminated = outcome.terminated[live_idx] | ended
        truncate = self.step_count >= self.config.max_steps and not ended

        stats = self.episode_stats
        stats["return"] += float(rewards.sum())
        for key, value in outcome.events.items():
            stats[key] = stats.get(key, 0.0) + value
        stats["success"] = float(outcome.success)
        stats["failure"] = float(outcome.failure)

        obs = self._observations()[live_idx]
        infos = self._infos_with_intents()
        if not all_live:
            infos = [infos[i] for i in live_idx]
        terminated_list = terminated.tolist()
        truncated_list = [truncate] * len(agents)
        if truncate or ended or any(terminated_list):
            done = terminated | truncate
            self._live[np.flatnonzero(self._live)[done]] = False
            self.agents = [a for a, d in zip(agents, done) if not d]
        return (
            dict(zip(agents, obs)),
            dict(zip(agents, rewards.tolist())),
            dict(zip(agents, terminated_list)),
            dict(zip(agents, truncated_list)),
            dict(zip(agents, infos)),
        )

    def render(self) -> np.ndarray | None:
        """The current state as an (H, W, 3) uint8 frame (render_mode "rgb_array"); with no
        render_mode, a warning and None, as PettingZoo's envs do."""
        if self._renderer is None:
            gymnasium.logger.warn(
                f"{self.name}: render() called without a render_mode; make the env with render_mode='rgb_array'"
            )
            return None
        return self._renderer.render(self.data)

    def close(self) -> None:
        """End the episode and free the renderer (idempotent; render() after it opens a new one)."""
        self.agents = []
        if self._renderer is not None:
            self._renderer.close()

    def _end_by_physics(self, error: PhysicsError) -> PhysicsError:
        """End the episode for everyone after a failed step; the located error to raise."""
        self.physics_error = error.at(self.name, self.step_count + 1)
        self.agents = []
        self._live[:] = False
        self.episode_stats["physics_errors"] = 1.0
        return self.physics_error

    # ------------------------------------------------------------------ validation

    def _validate_actions(self, actions: Mapping[str, Any]) -> np.ndarray:
        """One array of actions for all n robots (zeros for those out of play), or ValueError
        before anything moves. Entries for robots already out of play are dropped unread."""
        if type(actions) is not dict and not isinstance(actions, Mapping):  # the fast path first
            raise ValueError(f"{self.name}: actions must be a dict agent -> action, got {type(actions).__name__}")
        agents = self.agents
        try:
            stacked = [actions[a] for a in agents]
        except KeyError:
            stacked = None
        # More entries than agents in play is fine when the others are robots out of play
        # (checked only then: the fast path pays nothing for it).
        if stacked is None or (len(actions) != len(agents) and not all(a in self._index for a in actions)):
            raise action_names_error(self.name, actions, agents, self.possible_agents)
        space = self._example_space
        try:
            values = np.asarray(stacked)
        except (ValueError, TypeError):  # ragged: the per-agent check below names the culprit
            values = None
        if values is None or not self._all_ok(values, len(agents)):
            bad = next((a for a in agents if not self._action_ok(actions[a])), agents[0])
            raise ValueError(
                f"{self.name}: action for agent {bad!r} is {actions[bad]!r}, which is not in its action space {space}"
            )
        if len(agents) == self._n:
            return values
        full = np.zeros((self._n, *space.shape), dtype=values.dtype)
        full[self._live] = values
        return full

    def _all_ok(self, values: np.ndarray, n_live: int) -> bool:
        """Vectorised check of the stacked actions (the fast path of every step)."""
        space = self._example_space
        # Python's min/max over .tolist() rather than numpy reductions: at the sizes of a
        # step (tens of numbers) each numpy reduction costs ~3 us of call overhead, the
        # builtins a fraction of that.
        if self._discrete_range is not None:
            if values.dtype.kind not in "iu" or values.shape != (n_live,):
                return False
            flat = values.tolist()
            low, stop = self._discrete_range
            return low <= min(flat) and max(flat) < stop
        if values.dtype.kind not in "fiu" or values.shape != (n_live, *space.shape):
            return False
        if self._uniform_bounds is not None:
            low, high = self._uniform_bounds
            flat = values.ravel().tolist()
            # A NaN can hide from min/max but never from the sum (NaN, or inf - inf, is
            # NaN there); infinities fail the finite bounds.
            total = sum(flat)
            return total == total and low <= min(flat) and max(flat) <= high
        return bool((values >= space.low).all() and (values <= space.high).all())

    def _action_ok(self, action: Any) -> bool:
        """The same check for one agent's action, to name the one that is wrong."""
        try:
            value = np.asarray(action)
        except (ValueError, TypeError):
            return False
        return self._all_ok(value[None], 1) if value.dtype != object else False


def action_names_error(where: str, actions: Mapping[str, Any], agents: list[str], possible: list[str]) -> ValueError:
    """The error for an action dict that leaves out an agent in play or names no robot of the
    env (entries for robots out of play are allowed, and ignored)."""
    unknown = sorted(map(str, set(actions) - set(possible)))
    missing = [a for a in agents if a not in actions]
    return ValueError(
        f"{where}: actions must name every agent in play {agents}, and only robots of this env "
        f"(possible_agents); unknown: {unknown}, missing: {missing}"
    )


def _uniform_bounds(space: gymnasium.Space) -> tuple[float, float] | None:
    """(low, high) of a Box whose bounds are the same finite numbers in every dimension."""
    if not isinstance(space, gymnasium.spaces.Box):
        return None
    low, high = np.unique(space.low), np.unique(space.high)
    if len(low) == 1 and len(high) == 1 and np.isfinite(low[0]) and np.isfinite(high[0]):
        return float(low[0]), float(high[0])
    return None
