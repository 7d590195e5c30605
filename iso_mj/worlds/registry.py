"""The registry: world name -> WorldSpec, and `make_env`.

Each world's folder builds its own `SPEC` (iso_mj/worlds/<world>/__init__.py); this file
lists them, one line a world, in the paper's Table 4 order. A world added elsewhere (a
test's, a plug-in's) calls `register(spec)`.
"""

from __future__ import annotations

import re
from importlib import resources
from typing import Any

import yaml

from iso_mj.config import ConfigError, WorldConfig, load_world_config, validate
from iso_mj.envs.base import MujocoParallelEnv
from iso_mj.intent.dataset import LabelledDataset
from iso_mj.intent.quality import dataset_quality
from iso_mj.resources import scenario_yaml
from iso_mj.worlds import collection, defense, navigation
from iso_mj.worlds.spec import WorldSpec

WORLDS: dict[str, WorldSpec] = {}


def register(spec: WorldSpec, *, replace: bool = False) -> WorldSpec:
    """Add `spec` to the registry (ValueError if its name is taken, unless `replace`)."""
    if not re.fullmatch(r"[a-z][a-z0-9]*", spec.name):
        raise ValueError(f"world name {spec.name!r}: lower-case letters and digits only (no '-' or '_v')")
    if spec.name in WORLDS and not replace and WORLDS[spec.name] is not spec:
        raise ValueError(f"world {spec.name!r} is already registered ({WORLDS[spec.name].env_class.__name__})")
    if spec.env_class.world_name != spec.name:
        raise ValueError(f"world {spec.name!r}: its env class says world_name = {spec.env_class.world_name!r}")
    WORLDS[spec.name] = spec
    return spec


def unregister(name: str) -> None:
    """Drop a world added with `register` (for tests)."""
    WORLDS.pop(name, None)


register(navigation.SPEC)
register(collection.SPEC)
register(defense.SPEC)


def _split_version(name: str) -> tuple[str, str]:
    """("collection", "1") for the versioned id "collection_v1"; (name, "") for any other name."""
    versioned = re.fullmatch(r"(.+)_v(\d+)", name)
    return (versioned[1], versioned[2]) if versioned else (name, "")


def world_family(name: str) -> str:
    """The plain world name behind a plain name, a versioned id or a preset: "collection" for
    "collection", "collection_v1" and "collection-easy" (unregistered names pass through)."""
    return _split_version(name)[0].partition("-")[0]


def spec(name: str) -> WorldSpec:
    """The spec of world `name` (its plain name or a versioned id `name_vN`); ConfigError
    naming the known worlds otherwise."""
    key = _split_version(name)[0]
    if key not in WORLDS:
        raise ConfigError(f"unknown world {name!r}; known worlds: {', '.join(sorted(WORLDS))}")
    return WORLDS[key]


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


def _config(world: str, config_cls: type[WorldConfig], overrides: dict[str, Any]) -> WorldConfig:
    """The world's config: its shipped YAML (if any) with `overrides` on top, validated. A
    registered world without a scenarios/<world>.yaml takes its pydantic defaults."""
    try:
        scenario_yaml(world)
    except FileNotFoundError:
        return validate(config_cls, overrides, where=f"{world} config")
    return load_world_config(world, config_cls, overrides)


def world_config(name: str, **overrides: Any) -> tuple[WorldSpec, WorldConfig]:
    """The spec and validated config of world `name` (a plain name, a versioned id or a preset
    `<world>-<name>`) with `overrides` on top: what `make_env` builds, without building it."""
    world, _, preset = name.partition("-")
    if preset and world in WORLDS:
        if name not in presets(world):
            known = ", ".join(presets(world)) or "none"
            raise ConfigError(f"unknown preset {name!r}; presets of {world}: {known}")
        s = WORLDS[world]
        return s, _config(world, s.config_class, {**_preset_values(name), **overrides})
    s = spec(name)
    version = _split_version(name)[1]
    if version and int(version) != s.version:
        raise ConfigError(f"{name!r}: this release has {s.id} (results depend on the version)")
    return s, _config(s.name, s.config_class, overrides)


def make_env(name: str, *, render_mode: str | None = None, **overrides: Any) -> MujocoParallelEnv:
    """The ParallelEnv of world `name` (unwrapped), its YAML defaults overridden by keywords.

    `make_env("navigation", n_agents=8, seed=0)`; an unknown world, an unknown key or a
    value out of range raises ConfigError (a ValueError) that names it and what is allowed.
    A preset `<world>-<name>` (`make_env("collection-easy")`) is `scenarios/<world>-<name>.yaml`
    layered on the world's defaults, with the keywords on top. `render_mode` ("rgb_array"
    or None) is the env's, as PettingZoo's, not part of the world's config.
    """
    s, config = world_config(name, **overrides)
    return s.env_class(config, render_mode=render_mode)


def label_quality(ds: LabelledDataset, *, max_windows: int = 1500, seed: int = 0) -> dict[str, Any]:
    """The paper's Table 2 of a labelled data set (iso_mj.intent.quality.dataset_quality),
    checked with the labeller binding of the data set's world (`ds.meta["world"]`); an
    unregistered world, or one without labels, gets the counts and says why the rest is
    unavailable."""
    s = WORLDS.get(str(ds.meta.get("world", "")))
    return dataset_quality(ds, s.labels if s is not None else None, max_windows=max_windows, seed=seed)
