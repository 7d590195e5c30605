"""How a PettingZoo ParallelEnv maps onto the EnvSpec a learner is built for.

One function, used by the runner (to build the learner) and by checkpoints (to check that
an env fits the spec a checkpoint was trained on), so the two can never disagree.
"""

from __future__ import annotations

from typing import Any

import gymnasium

from iso_mj.config import ConfigError
from iso_mj.learners.base import EnvSpec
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
    return EnvSpec(len(agents), layout.obs_dim, layout.state_dim, act, len(layout.intents), layout.intents)
