"""The worlds, one folder each (physics, task, heuristic, labels), and the one registry
that names them: `make_env(name)`, `WORLDS[name]` (a WorldSpec), `register(spec)`."""

from iso_mj.intent.quality import LabelBinding
from iso_mj.worlds.registry import WORLDS, label_quality, make_env, presets, register, spec, unregister
from iso_mj.worlds.spec import WorldSpec

__all__ = [
    "WORLDS", "LabelBinding", "WorldSpec", "label_quality", "make_env", "presets", "register", "spec", "unregister",
]
