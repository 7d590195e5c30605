"""PettingZoo ParallelEnvs over the MuJoCo worlds, one file per world."""

from iso_mj.envs.base import MujocoParallelEnv, StepOutcome
from iso_mj.envs.registry import WORLDS, make_env

__all__ = ["MujocoParallelEnv", "StepOutcome", "WORLDS", "make_env"]
