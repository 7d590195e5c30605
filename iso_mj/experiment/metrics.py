"""The paper's evaluation metrics (4.2.2): TSR, ACR, CE, CS and intention accuracy.

Each returns None where it does not apply (no episodes, no labels, no stored baseline),
so that ``summary.json`` can hold null rather than a made-up number.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Sequence

import numpy as np

from iso_mj.rollout import IntentAccuracy  # defined where the rollout scores a policy; re-exported here

__all__ = [
    "IntentAccuracy",
    "average_cumulative_reward",
    "convergence_speed",
    "cooperation_efficiency",
    "cooperation_efficiency_of_run",
    "independent_result_path",
    "load_independent_return",
    "task_success_rate",
]


def _finite(values: Sequence[float | None]) -> list[float]:
    return [float(v) for v in values if v is not None and math.isfinite(float(v))]


def task_success_rate(successes: Sequence[float | None]) -> float | None:
    """TSR: the share of episodes that succeeded (episodes without a success flag are left out)."""
    vals = _finite(successes)
    return float(np.mean(vals)) if vals else None


def average_cumulative_reward(returns: Sequence[float]) -> float | None:
    """ACR: mean over episodes of the team return (summed over agents and steps)."""
    vals = _finite(returns)
    return float(np.mean(vals)) if vals else None


def independent_result_path(world: str, n_agents: int, root: str | os.PathLike | None = None) -> Path:
    """Where the independent-learner result for (world, n) is stored: a summary.json copy at
    ``<root>/independent/<world>_n<n>.json`` (root: $ISO_MJ_RESULTS, else ./results)."""
    base = Path(root if root is not None else os.environ.get("ISO_MJ_RESULTS", "results"))
    return base / "independent" / f"{world}_n{n_agents}.json"


def load_independent_return(world: str | None, n_agents: int, root: str | os.PathLike | None = None) -> float | None:
    """R_indep (its "acr") from the stored independent-learner result, or None if there is none."""
    if not world:
        return None
    path = independent_result_path(world, n_agents, root)
    if not path.is_file():
        return None
    try:
        value = json.loads(path.read_text()).get("acr")
    except (OSError, ValueError):
        return None
    return float(value) if value is not None else None


def cooperation_efficiency(r_coop: float | None, r_indep: float | None) -> float | None:
    """CE = (R_coop - R_indep) / |R_indep| (|.| so that a better return is a positive CE when
    returns are negative); None where either is missing or R_indep is 0."""
    if r_coop is None or r_indep is None or r_indep == 0:
        return None
    return (r_coop - r_indep) / abs(r_indep)


def cooperation_efficiency_of_run(acr: float | None, world: str | None, n_agents: int,
                                  root: str | os.PathLike | None = None) -> tuple[float | None, str | None]:
    """(CE of a run's ACR against the stored independent-learner result for (world, n), and
    None), or (None, a note saying why CE is unavailable)."""
    ce = cooperation_efficiency(acr, load_independent_return(world, n_agents, root))
    if ce is not None:
        return ce, None
    if not world:
        return None, "unavailable: no world name for an independent-learner result"
    return None, f"unavailable: no independent-learner result at {independent_result_path(world, n_agents, root)}"


def convergence_speed(episodes: Sequence[int], values: Sequence[float | None], fraction: float = 0.9) -> int | None:
    """CS: training episodes completed at the first evaluation whose value reaches
    ``fraction`` of the final one (the runner passes the TSR curve).  None with no curve or a
    final value <= 0 (there is no performance to converge to)."""
    pairs = [(e, v) for e, v in zip(episodes, values) if v is not None and math.isfinite(v)]
    if not pairs or pairs[-1][1] <= 0:
        return None
    target = fraction * pairs[-1][1]
    return int(next(e for e, v in pairs if v >= target))
