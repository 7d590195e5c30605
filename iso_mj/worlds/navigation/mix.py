"""navigation's data-gathering mix (iso_mj.intent.gathering.NavigationMix) bound to the
env: over the heuristic, or over a trained checkpoint from the observation arrays."""

from __future__ import annotations

from typing import Any

import numpy as np

from iso_mj.intent.gathering import CheckpointMix, NavigationMix, ScriptedMix
from iso_mj.rollout import BatchPolicy
from iso_mj.worlds.navigation.heuristic import navigation_heuristic
from iso_mj.worlds.navigation.task import MOVES, NavigationEnv, observation_layout


def navigation_mix(env: NavigationEnv, inner: BatchPolicy | None = None) -> Any:
    """The mix over the heuristic (a scripted policy), or over `inner` (a batch policy)."""
    mix = NavigationMix(moves=MOVES)
    if inner is None:
        return ScriptedMix(mix, navigation_heuristic)
    scale = observation_layout(env.config).scale

    def features(o: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        # Own position, velocity and goal offset, un-scaled from the observation's first blocks.
        pos, vel, to_goal = o[:, 0:2] / scale[0:2], o[:, 2:4] / scale[2:4], o[:, 4:6] / scale[4:6]
        return vel, to_goal, pos[None, :, :] - pos[:, None, :]

    return CheckpointMix(mix, inner, features)
