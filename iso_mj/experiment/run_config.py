"""How long and how to run a training run: RunConfig, the one source of its defaults.

Apart from the runner (which imports torch) so that the CLI builds its `train` options
from it (iso_mj.cli_options) without importing torch.
"""

from __future__ import annotations

import os
from typing import Any

from pydantic import Field

from iso_mj.config import _Strict, validate

__all__ = ["RunConfig", "validate_run"]


class RunConfig(_Strict):
    """How long and how to run; the learner's own settings live in its config."""

    steps: int = Field(100_000, ge=1, description="Env steps to train (one step of one world each).")
    seed: int = Field(0, ge=0, description="Run seed: learner init, per-world and evaluation seeds.")
    num_envs: int = Field(default_factory=lambda: os.cpu_count() or 1, ge=1, le=1024, description="Worlds stepped together.")
    threads: int = Field(1, ge=1, le=256, description=(
        "Rollout workers: 1 steps the worlds in this process, T > 1 in T worker processes (iso_mj.rollout "
        "says why processes). Training and evaluation alike; results are the same for any T."))
    eval_every: int = Field(10_000, ge=1, description="Env steps between evaluations (and checkpoints).")
    eval_episodes: int = Field(10, ge=1, description=(
        "Episodes per evaluation, on fixed evaluation seeds, run twice: greedy and sampled actions."))
    torch_threads: int = Field(1, ge=1, le=256, description=(
        "torch.set_num_threads for the run (process-wide). 1 by default: small nets on a busy CPU are "
        "much faster single-threaded (measured: 7 ms vs 390 ms per tiny update on 2 loaded cores)."))
    max_episode_steps: int | None = Field(None, ge=1, description="Cut episodes after this many steps (None: the env's own limit).")


def validate_run(values: dict[str, Any]) -> RunConfig:
    """RunConfig from `values`; ConfigError naming the field and what it allows."""
    return validate(RunConfig, values, "run")
