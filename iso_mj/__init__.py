"""iso-mj: a MuJoCo-physics benchmark for cooperative multi-robot learning.

`iso_mj.make_env(name, **overrides)` is the entry point; it is imported lazily so that
the pure-numpy layers (`iso_mj.intent`) load without MuJoCo.
"""

from typing import Any

__all__ = ["make_env"]
__version__ = "0.1.0"


def __getattr__(name: str) -> Any:
    if name == "make_env":
        from iso_mj.worlds.registry import make_env

        return make_env
    raise AttributeError(f"module 'iso_mj' has no attribute {name!r}")
