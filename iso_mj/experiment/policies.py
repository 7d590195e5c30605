"""Policies by name, for the commands that run one: heuristic, random, or a checkpoint."""

from __future__ import annotations

from pathlib import Path

from iso_mj.envs.base import MujocoParallelEnv
from iso_mj.envs.heuristics import Policy, heuristic_for, random_policy

POLICY_HELP = "heuristic | random | PATH to a training checkpoint"


def resolve_policy(spec: str, env: MujocoParallelEnv) -> Policy:
    """The policy called `spec` for `env`; a path loads a trained learner's checkpoint."""
    if spec == "heuristic":
        return heuristic_for(env.world_name)
    if spec == "random":
        return random_policy
    path = Path(spec)
    if path.exists():
        from iso_mj.experiment.checkpoints import load_policy

        return load_policy(path, env)
    raise ValueError(f"unknown policy {spec!r}: expected {POLICY_HELP} (no file at {path})")
