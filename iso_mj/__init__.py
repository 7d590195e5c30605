"""iso-mj: a MuJoCo-physics benchmark for cooperative multi-robot learning."""

from iso_mj.envs.registry import make_env

__all__ = ["make_env"]
__version__ = "0.1.0"
