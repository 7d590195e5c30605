"""Neural network modules: GAIN (the intention network) and its supervised trainer.

The names below load lazily, so that `iso_mj.models.gain_config` (what the CLI reads to
build its options) imports without torch.
"""

from typing import Any

__all__ = ["GAIN", "GAINConfig", "GAINOutput", "EdgeAttention", "HierarchicalAttention", "intention_loss"]


def __getattr__(name: str) -> Any:
    if name == "GAINConfig":
        from iso_mj.models.gain_config import GAINConfig

        return GAINConfig
    if name in __all__:
        from iso_mj.models import gain

        return getattr(gain, name)
    raise AttributeError(f"module 'iso_mj.models' has no attribute {name!r}")
