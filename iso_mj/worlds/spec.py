"""What a world is, in one object: `WorldSpec`, filled in by the world's folder and read
by everything else (make_env, the CLI, viz, label quality, the tests).

A world's folder (`iso_mj/worlds/<world>/`) builds its `SPEC`; `iso_mj.worlds.registry`
lists the specs, one line each. Nothing outside the folder and that line names a world.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, Mapping

if TYPE_CHECKING:
    from iso_mj.config import WorldConfig
    from iso_mj.envs.base import MujocoParallelEnv
    from iso_mj.intent.dataset import LabelledDataset

Policy = Callable[["MujocoParallelEnv"], dict]
"""A scripted policy: ``policy(env) -> {agent: action}`` for the agents in play."""

QualityFn = Callable[["LabelledDataset", int, int], "tuple[dict[str, Any], dict[str, Any]]"]
"""``quality(ds, max_windows, seed) -> (auto_check section, agreement section)`` of a labelled
data set of the world (see iso_mj.intent.quality.dataset_quality)."""

OnlineLabeller = Callable[["MujocoParallelEnv", Mapping[str, Any]], Any]
"""``label(env, infos) -> (n,) intent indices`` for this step, for an env whose infos carry none."""


@dataclass(frozen=True)
class LabelBinding:
    """How a world's intention labels are checked and, where the env does not label, made.

    intents: the labeller's intent names (a data set's must match them).
    quality: the auto-check and second-labeller agreement of a labelled data set.
    online: ``online(env)`` -> an OnlineLabeller for viz when the env's infos have no
        "intent" (intent_labels off), or None where the world has no such labeller.
    """

    intents: tuple[str, ...]
    quality: QualityFn | None = None
    online: Callable[["MujocoParallelEnv"], OnlineLabeller | None] | None = None


@dataclass(frozen=True)
class WorldSpec:
    """One world: its name, classes, scripted policy, labels and what viz reads of it.

    name: the registry key (`make_env(name)`, `iso-mj env <name>`, scenarios/<name>.yaml).
    env_class, config_class: the ParallelEnv and its pydantic config.
    heuristic: the scripted reference policy, or None.
    labels: the labeller binding (LabelBinding), or None for a world without intents.
    event_info_keys: episode-stat counter -> the per-robot info key that says which robots
        an event concerns (a count > 0, or a flag that turned on); viz marks them.
    viz_points: Rerun entity name -> env attribute holding positions ((2,), (k, 2) or
        (k, 3)) drawn as points when they change (targets, resources, ...).
    The version and the reward term names are the env class's own (`version`,
    `reward_term_names`): read through the spec, written once.
    """

    name: str
    env_class: type["MujocoParallelEnv"]
    config_class: type["WorldConfig"]
    heuristic: Policy | None = None
    labels: LabelBinding | None = None
    event_info_keys: Mapping[str, str] = field(default_factory=dict)
    viz_points: Mapping[str, str] = field(default_factory=dict)

    @property
    def version(self) -> int:
        return self.env_class.version

    @property
    def id(self) -> str:
        """The versioned id, e.g. `navigation_v0` (results depend on the version)."""
        return f"{self.name}_v{self.version}"

    @property
    def reward_term_names(self) -> tuple[str, ...]:
        return tuple(getattr(self.env_class, "reward_term_names", ()))

    @property
    def intents(self) -> tuple[str, ...]:
        return tuple(self.env_class.intents)
