"""scenarios/*.yaml hold overrides only: every key a real field, no value a copy of a default.

The defaults live once, in the pydantic configs; a YAML value equal to the default it
would override is a copy that can drift (navigation.yaml once lacked reward_progress while
repeating every other default), so it fails here. A preset `<world>-<name>.yaml` is
checked against what it layers on: the world's defaults with its own YAML on top.
"""

from __future__ import annotations

import sys
from importlib import resources
from pathlib import Path

import pytest
import yaml

from iso_mj.worlds.registry import WORLDS

FOLDER = Path(str(resources.files("iso_mj.scenarios")))
FILES = sorted(p.name.removesuffix(".yaml") for p in FOLDER.glob("*.yaml"))


def _values(name: str) -> dict:
    values = yaml.safe_load((FOLDER / f"{name}.yaml").read_text()) or {}
    assert isinstance(values, dict), f"{name}.yaml: expected a mapping of field: value"
    return values


def _same(a, b) -> bool:
    # YAML has lists where the configs have tuples (obstacle_radius: [0.4, 0.9])
    norm = lambda v: list(v) if isinstance(v, (list, tuple)) else v  # noqa: E731
    return norm(a) == norm(b)


def test_every_scenario_file_belongs_to_a_registered_world():
    assert {"navigation", "collection", "defense", "collection-easy", "collection-hard"} <= set(FILES)
    for name in FILES:
        assert name.partition("-")[0] in WORLDS, f"scenarios/{name}.yaml names no registered world"


@pytest.mark.parametrize("name", FILES)
def test_every_key_is_a_field_and_no_value_repeats_what_it_overrides(name):
    world, _, preset = name.partition("-")
    model = WORLDS[world].config_class
    below = model().model_dump()  # what this file layers on: the defaults ...
    if preset:
        below.update(_values(world))  # ... and, for a preset, the world's own YAML
    values = _values(name)
    unknown = sorted(set(values) - set(model.model_fields))
    assert not unknown, f"scenarios/{name}.yaml: {unknown} are not fields of {model.__name__}"
    copies = sorted(k for k, v in values.items() if _same(v, below[k]))
    assert not copies, f"scenarios/{name}.yaml repeats {copies} at the value they already have; delete them"
    model.model_validate({**below, **values})  # and the layered result is a valid config


def test_the_check_catches_a_copied_default(tmp_path, monkeypatch):
    """The check above can fail: a YAML that copies a default is refused."""
    (tmp_path / "navigation.yaml").write_text("max_steps: 200\nn_obstacles: 9\n")
    monkeypatch.setattr(sys.modules[__name__], "FOLDER", tmp_path)
    with pytest.raises(AssertionError, match=r"repeats \['max_steps'\]"):
        test_every_key_is_a_field_and_no_value_repeats_what_it_overrides("navigation")
    (tmp_path / "navigation.yaml").write_text("max_stepz: 100\n")
    with pytest.raises(AssertionError, match="max_stepz"):
        test_every_key_is_a_field_and_no_value_repeats_what_it_overrides("navigation")
