"""Fit an env to a learner's action space: value-based learners run on Box worlds through
``DiscretiseActions``.

    env, record = adapt_env("qmix", make_env("defense"))   # Discrete(9) over the Box (2,)
    record == {"action_adapter": {"wrapper": "DiscretiseActions", "k": 9, "learner": "qmix"}}

The record goes into the run's ``meta`` (hence its config.json), so a reader sees that the
learner acted through the wrapper.  A learner that supports the env's space as it is gets
the env back untouched and an empty record.

It sits in `experiment`, not in `learners`, because it wraps envs: learners know nothing of
the worlds (see tools/import_graph.py).
"""

from __future__ import annotations

from typing import Any, Callable

import gymnasium

from iso_mj.learners.base import _entry

__all__ = ["DISCRETE_DIRECTIONS", "adapt_env", "adapt_factory", "needs_discrete_actions"]

DISCRETE_DIRECTIONS = 9  # stay + 8 compass directions (the wrapper's documented table)


def needs_discrete_actions(learner: str, env) -> bool:
    """True where `learner` cannot act in the env's Box actions but can in Discrete ones."""
    cls = _entry(learner).cls
    space = env.action_space(env.possible_agents[0])
    return isinstance(space, gymnasium.spaces.Box) and not cls.continuous_actions and cls.discrete_actions


def adapt_env(learner: str, env, k: int = DISCRETE_DIRECTIONS) -> tuple[Any, dict]:
    """(the env `learner` can run on, the record of what was done: {} when nothing)."""
    if not needs_discrete_actions(learner, env):
        return env, {}
    from iso_mj.envs.wrappers import DiscretiseActions

    return DiscretiseActions(env, k), {"action_adapter": {"wrapper": "DiscretiseActions", "k": k, "learner": learner}}


def adapt_factory(learner: str, factory: Callable[[int], Any], k: int = DISCRETE_DIRECTIONS) -> tuple[Callable[[int], Any], dict]:
    """A runner env factory wrapped by `adapt_env`, and its record (one probe env is built)."""
    _, record = adapt_env(learner, factory(0), k)
    if not record:
        return factory, {}
    return (lambda i: adapt_env(learner, factory(i), k)[0]), record
