"""Scripted policies: a reference for the demo, the tests and the intention labels.

Each takes the env (it may read the world's true state, as a scripted expert does) and
returns an action dict for the agents in play. `random_policy` samples the action spaces;
each world's own heuristic lives in its folder and is reached through its spec.
"""

from __future__ import annotations

from iso_mj.envs.base import MujocoParallelEnv
from iso_mj.worlds.spec import Policy

__all__ = ["Policy", "heuristic_for", "random_policy"]


def random_policy(env: MujocoParallelEnv) -> dict:
    """Uniform samples from each agent's (seeded) action space."""
    return {agent: env.action_space(agent).sample() for agent in env.agents}


def heuristic_for(world: str) -> Policy:
    """The scripted policy of a world, by its name (from the registry)."""
    from iso_mj.worlds.registry import WORLDS

    have = sorted(name for name, s in WORLDS.items() if s.heuristic is not None)
    spec = WORLDS.get(world)
    if spec is None or spec.heuristic is None:
        raise ValueError(f"no heuristic policy for world {world!r}; available: {', '.join(have)}")
    return spec.heuristic
