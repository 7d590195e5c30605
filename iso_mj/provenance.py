"""What a result ran on: the versions of the packages that shape it and the project's commit.

Every file under ``results/`` carries ``provenance()`` so that a figure can be traced to
the locked dependency set and the code that produced it.
"""

from __future__ import annotations

import platform
import subprocess
from importlib import metadata
from pathlib import Path

__all__ = ["provenance"]

_PACKAGES = ("mujoco", "torch", "numpy", "pettingzoo", "gymnasium", "dm-control", "rerun-sdk")


def _commit() -> str | None:
    """The checkout's commit, with ``+dirty`` when tracked files differ from it; None outside git."""
    root = Path(__file__).resolve().parent.parent
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                             timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return sha + ("+dirty" if dirty else "")


def provenance() -> dict:
    """{"iso_mj_commit": ..., "python": ..., "versions": {package: version or None}}."""
    versions = {}
    for name in _PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {"iso_mj_commit": _commit(), "python": platform.python_version(), "versions": versions}
