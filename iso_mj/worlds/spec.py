"""What a world is, in one object: `WorldSpec`, filled in by the world's folder and read
by everything else (make_env, the CLI, viz, label quality, the tests).

A world's folder (`iso_mj/worlds/<world>/`) builds its `SPEC`; `iso_mj.worlds.registry`
lists the specs, one line each. Nothing outside the folder and that line names a world.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Mapping

from iso_mj.config import WorldConfig
from iso_mj.envs.base import MujocoParallelEnv
from iso_mj.intent.quality import LabelBinding

Policy = Callable[[MujocoParallelEnv], dict]
"""A scripted policy: ``policy(env) -> {agent: action}`` for the agents in play."""


@dataclass(frozen=True)
class WorldSpec:
    """One world: its name, classes, scripted policy, labels and what viz reads of it.

    name: the registry key (`make_env(name)`, `iso-mj env <name>`, scenarios/<name>.yaml).
    env_class, config_class: the ParallelEnv and its pydantic config.
    heuristic: the scripted reference policy, or None.
    labels: the labeller binding (iso_mj.intent.quality.LabelBinding: auto-check, second
        labeller, online labeller), or None for a world without intents.
    mix: the data-gathering mix, ``mix(env, inner=None)``: over the heuristic, or over a
        trained batch policy `inner` (iso_mj.intent.gathering; `--policy mix[:PATH]`).
    event_info_keys: episode-stat counter -> the per-robot info key that says which robots
        an event concerns (a count > 0, or a flag that turned on); viz marks them.
    viz_points: Rerun entity name -> env attribute holding positions ((2,), (k, 2) or
        (k, 3)) drawn as points when they change (targets, resources, ...).
    team_sizes: the paper's team sizes n (Table 4), smallest first; any n >= 1 works.
    The version and the reward term names are the env class's own (`version`,
    `reward_term_names`): read through the spec, written once.
    """

    name: str
    env_class: type[MujocoParallelEnv]
    config_class: type[WorldConfig]
    heuristic: Policy | None = None
    labels: LabelBinding | None = None
    mix: Callable[..., object] | None = None
    event_info_keys: Mapping[str, str] = field(default_factory=dict)
    viz_points: Mapping[str, str] = field(default_factory=dict)
    team_sizes: tuple[int, ...] = ()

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


def info_value(info: Mapping[str, object], key: str) -> object:
    """`info[key]`, where a dotted key reads into nested dicts (`reward_terms.delivery`);
    None when absent."""
    value: object = info
    for part in key.split("."):
        if not isinstance(value, Mapping) or part not in value:
            return None
        value = value[part]
    return value
