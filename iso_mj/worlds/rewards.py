"""A world's reward as named terms (as VMAS's `info()` returns the reward's own parts).

A world env mixes in `NamedRewards`, names its terms in `reward_term_names`, and hands
each step's terms ((n,) arrays, one per name) to `_record_reward_terms`. Then:

- `env.reward_terms`: the last step's team reward (robots in play) by term; the terms add
  up to the team's reward of that step (the sum of the rewards handed out);
- `env.reward_terms_per_robot()`: the same per robot, (n,) arrays;
- `episode_stats["return_<term>"]`: the team's return of each term so far.

Viz logs `reward/<term>` from `env.reward_terms`, so what it shows is what the world paid.
"""

from __future__ import annotations

from typing import ClassVar, Mapping

import numpy as np

RETURN_PREFIX = "return_"  # episode_stats keys of the terms' returns


def split_episode_stats(stats: Mapping[str, float]) -> tuple[dict[str, float], dict[str, float]]:
    """(each reward term's return by term name, the world's event counters) of one
    episode's stats: the ``return_<term>`` keys apart from everything else."""
    terms = {k.removeprefix(RETURN_PREFIX): v for k, v in stats.items() if k.startswith(RETURN_PREFIX)}
    events = {k: v for k, v in stats.items() if not k.startswith(RETURN_PREFIX)}
    return terms, events


class NamedRewards:
    """Mixin for a MujocoParallelEnv whose reward is a sum of named terms."""

    reward_term_names: ClassVar[tuple[str, ...]] = ()
    _n: int
    _live: np.ndarray
    agents: list[str]

    def _reset_reward_terms(self) -> None:
        """No reward yet (at reset): every term zero."""
        self._terms = {term: np.zeros(self._n) for term in self.reward_term_names}
        self._team_terms = {term: 0.0 for term in self.reward_term_names}

    def _record_reward_terms(self, terms: dict[str, np.ndarray], events: dict[str, float]) -> None:
        """Keep this step's `terms` (name -> (n,) per robot) and add the team's sum of each
        over the robots in play to `events` as `return_<term>` (summed into episode_stats)."""
        self._terms = terms
        if len(self.agents) == self._n:  # all in play (most steps): no masking copy per term
            team = {term: float(values.sum()) for term, values in terms.items()}
        else:
            live = self._live
            team = {term: float(values[live].sum()) for term, values in terms.items()}
        # Not one stacked (terms, n).sum(axis=1): numpy sums rows of a 2-D array in another
        # order than a 1-D array, so the returns would differ in the last bits.
        self._team_terms = team
        for term, value in team.items():
            events[RETURN_PREFIX + term] = value

    @property
    def reward_terms(self) -> dict[str, float]:
        """The last step's team reward (robots in play) by term, in `reward_term_names` order."""
        return dict(self._team_terms)

    def reward_terms_per_robot(self) -> dict[str, np.ndarray]:
        """The last step's reward by term, (n,) per robot (robots out of play included)."""
        return {term: values.copy() for term, values in self._terms.items()}
