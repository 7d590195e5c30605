"""Name -> (env class, config class), and `make_env`."""

from __future__ import annotations

import re
from typing import Any

from iso_mj.config import (
    CollectionConfig,
    ConfigError,
    DefenseConfig,
    NavigationConfig,
    WorldConfig,
    load_world_config,
)
from iso_mj.envs.base import MujocoParallelEnv
from iso_mj.envs.collection import CollectionEnv
from iso_mj.envs.defense import DefenseEnv
from iso_mj.envs.navigation import NavigationEnv

# The paper's Table 4 order.
WORLDS: dict[str, tuple[type[MujocoParallelEnv], type[WorldConfig]]] = {
    "navigation": (NavigationEnv, NavigationConfig),
    "collection": (CollectionEnv, CollectionConfig),
    "defense": (DefenseEnv, DefenseConfig),
}


def make_env(name: str, **overrides: Any) -> MujocoParallelEnv:
    """The ParallelEnv of world `name` (unwrapped), its YAML defaults overridden by keywords.

    `make_env("navigation", n_agents=8, seed=0)`; an unknown world, an unknown key or a
    value out of range raises ConfigError (a ValueError) that names it and what is allowed.
    """
    key, _, version = name.rpartition("_v") if re.fullmatch(r".+_v\d+", name) else (name, "", "")
    if key not in WORLDS:
        raise ConfigError(f"unknown world {name!r}; known worlds: {', '.join(sorted(WORLDS))}")
    env_cls, config_cls = WORLDS[key]
    if version and int(version) != env_cls.version:
        raise ConfigError(f"{name!r}: this release has {key}_v{env_cls.version} (results depend on the version)")
    return env_cls(load_world_config(key, config_cls, overrides))
