"""Where the shipped data lives: robot MJCF, arena pieces and scenario YAML.

The folders `agents/`, `assets/` and `scenarios/` sit at the top of the checkout and
are installed as the packages `iso_mj.agents`, `iso_mj.assets` and `iso_mj.scenarios`
(see pyproject.toml), so the same lookup works from a checkout, an editable install
and a wheel. Nothing here walks `../` from a source file.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path


def _package_file(package: str, name: str) -> Path:
    path = Path(str(resources.files(package) / name))
    if not path.is_file():
        raise FileNotFoundError(f"{name!r} is not shipped in {package} (looked at {path})")
    return path


def agent_xml(name: str) -> Path:
    """Path of a robot body in `agents/`, e.g. `agent_xml("point_mass.xml")`."""
    return _package_file("iso_mj.agents", name)


def asset_path(name: str) -> Path:
    """Path of an arena piece or mesh in `assets/`, e.g. `asset_path("arena.xml")`."""
    return _package_file("iso_mj.assets", name)


def scenario_yaml(name: str) -> Path:
    """Path of a scenario's YAML defaults in `scenarios/`, e.g. `scenario_yaml("navigation")`."""
    return _package_file("iso_mj.scenarios", f"{name}.yaml")
