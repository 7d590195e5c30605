"""Worlds we did not write, found by what their installed package provides.

mpe2 renames its environments as they change (``simple_spread_v3`` in mpe2 0.x,
``simple_spread_v4`` in 1.2), so code that names one version breaks on the next
release. ``simple_spread()`` takes whichever version is installed, newest first.
"""

from __future__ import annotations

import importlib
import re
from types import ModuleType

__all__ = ["simple_spread", "simple_spread_module"]


def simple_spread_module() -> ModuleType:
    """mpe2's newest ``simple_spread_vN`` module; ImportError naming what to install if none."""
    try:
        mpe2 = importlib.import_module("mpe2")
    except ImportError as error:
        raise ImportError("MPE's simple_spread needs the package mpe2 (pip install mpe2, or the dev extra)") from error
    versions = sorted((int(m.group(1)), name) for name in dir(mpe2)
                      if (m := re.fullmatch(r"simple_spread_v(\d+)", name)))
    if not versions:
        raise ImportError(f"mpe2 {getattr(mpe2, '__version__', '?')} provides no simple_spread_vN environment")
    return getattr(mpe2, versions[-1][1])


def simple_spread(**kwargs):
    """``simple_spread_vN.parallel_env(**kwargs)`` for the newest N installed."""
    return simple_spread_module().parallel_env(**kwargs)
