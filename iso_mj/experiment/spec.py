"""How a PettingZoo ParallelEnv maps onto the EnvSpec a learner is built for.

One function, used by the runner (to build the learner) and by checkpoints (to check that
an env fits the spec a checkpoint was trained on), so the two can never disagree.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from iso_mj.config import ConfigError
from iso_mj.learners.base import Availability, EnvSpec, Mirror
from iso_mj.rollout import Layout

__all__ = ["env_spec"]


def env_spec(env: Any, layout: Layout | None = None) -> EnvSpec:
    """The EnvSpec of a ParallelEnv (all agents must share one observation and action space);
    ConfigError naming the agent that differs or the unsupported space."""
    agents = list(env.possible_agents)
    if not agents:
        raise ConfigError("env has no possible_agents")
    act, ob = env.action_space(agents[0]), env.observation_space(agents[0])
    for a in agents[1:]:
        if env.action_space(a) != act or env.observation_space(a).shape != ob.shape:
            raise ConfigError(f"agents must share one action and observation space; {a!r} differs from {agents[0]!r}")
    if not isinstance(act, (gymnasium.spaces.Discrete, gymnasium.spaces.Box)):
        raise ConfigError(f"unsupported action space {act}: the runner handles Discrete and Box")
    layout = layout or Layout.of(env)
    return EnvSpec(len(agents), layout.obs_dim, layout.state_dim, act, len(layout.intents), layout.intents,
                   _mirror(env, layout.obs_dim, act), _availability(env, layout.obs_dim, act))


def _mirror(env: Any, obs_dim: int, act: gymnasium.Space) -> Mirror | None:
    """The world's left-right symmetry (``mirror_map()``: obs index, obs sign, action index),
    if it declares one that fits its spaces; None otherwise (a wrapper that changes the
    observations' or actions' size hides it)."""
    maps = _declared(env, "mirror_map", act)
    if maps is None:
        return None
    obs_index, obs_sign, action_index = (tuple(np.asarray(m).tolist()) for m in maps)
    if len(obs_index) != obs_dim or len(action_index) != int(act.n):
        return None
    return Mirror(obs_index, obs_sign, action_index)


def _availability(env: Any, obs_dim: int, act: gymnasium.Space) -> Availability | None:
    """The actions the world declares no-ops unless an observation flag is set
    (``action_availability()``: actions, observation columns), if it declares them and they
    fit its spaces; None otherwise (a wrapper that changes the sizes hides them)."""
    maps = _declared(env, "action_availability", act)
    if maps is None:
        return None
    actions, columns = (tuple(int(v) for v in np.asarray(m).tolist()) for m in maps)
    if any(not 0 <= a < int(act.n) for a in actions) or any(not 0 <= c < obs_dim for c in columns):
        return None
    return Availability(actions, columns)


def _declared(env: Any, method: str, act: gymnasium.Space) -> Any:
    """What the world's ``method()`` declares about its Discrete actions (index maps), or
    None: the env has no such method, it declares nothing, or the actions are not Discrete."""
    declare = getattr(env, method, None)
    if not callable(declare) or not isinstance(act, gymnasium.spaces.Discrete):
        return None
    return declare()
