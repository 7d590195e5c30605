"""The ParallelEnv base that every world shares, and wrappers over any world.

The worlds themselves and `make_env` are in `iso_mj.worlds` (one folder per world, one
registry); this package knows nothing of them.
"""

from iso_mj.envs.base import MujocoParallelEnv, StepOutcome

__all__ = ["MujocoParallelEnv", "StepOutcome"]
