"""Name -> (env class, config class), and `make_env`."""

from __future__ import annotations

import re
from importlib import resources
from typing import Any

import yaml

from iso_mj.config import (
    CollectionConfig,
    ConfigError,
    DefenseConfig,
    NavigationConfig,
    WorldConfig,
    load_world_config,
)
from iso_mj.resources import scenario_yaml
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


def presets(world: str) -> list[str]:
    """The named presets of `world` shipped in scenarios/ (`<world>-<name>.yaml`), e.g.
    `presets("collection") == ["collection-easy", "collection-hard"]`."""
    folder = resources.files("iso_mj.scenarios")
    return sorted(f.name.removesuffix(".yaml") for f in folder.iterdir()
                  if f.name.startswith(f"{world}-") and f.name.endswith(".yaml"))


def _preset_values(name: str) -> dict[str, Any]:
    path = scenario_yaml(name)
    with open(path) as f:
        values = yaml.safe_load(f) or {}
    if not isinstance(values, dict):
        raise ConfigError(f"{path}: expected a mapping of field: value, got {type(values).__name__}")
    return values


def make_env(name: str, **overrides: Any) -> MujocoParallelEnv:
    """The ParallelEnv of world `name` (unwrapped), its YAML defaults overridden by keywords.

    `make_env("navigation", n_agents=8, seed=0)`; an unknown world, an unknown key or a
    value out of range raises ConfigError (a ValueError) that names it and what is allowed.
    A preset `<world>-<name>` (`make_env("collection-easy")`) is `scenarios/<world>-<name>.yaml`
    layered on the world's defaults, with the keywords on top.
    """
    world, _, preset = name.partition("-")
    if preset and world in WORLDS:
        if name not in presets(world):
            known = ", ".join(presets(world)) or "none"
            raise ConfigError(f"unknown preset {name!r}; presets of {world}: {known}")
        env_cls, config_cls = WORLDS[world]
        return env_cls(load_world_config(world, config_cls, {**_preset_values(name), **overrides}))
    key, _, version = name.rpartition("_v") if re.fullmatch(r".+_v\d+", name) else (name, "", "")
    if key not in WORLDS:
        raise ConfigError(f"unknown world {name!r}; known worlds: {', '.join(sorted(WORLDS))}")
    env_cls, config_cls = WORLDS[key]
    if version and int(version) != env_cls.version:
        raise ConfigError(f"{name!r}: this release has {key}_v{env_cls.version} (results depend on the version)")
    return env_cls(load_world_config(key, config_cls, overrides))
