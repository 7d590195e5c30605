"""The scripted navigation policy: goal seeking with collision avoidance."""

from __future__ import annotations

import numpy as np

from iso_mj.envs.base import MujocoParallelEnv
from iso_mj.worlds.navigation.task import MOVES, ROBOT_RADIUS


def _steer(
    positions: np.ndarray,
    goals: np.ndarray,
    others: np.ndarray,
    obstacles: np.ndarray,
    obstacle_radii: np.ndarray,
    *,
    robot_radius: float,
    influence: float,
) -> np.ndarray:
    """Desired directions (n, 2): attraction to the goal plus repulsion from nearby bodies.

    The repulsion has a tangential part (always turning the same way) so that two robots
    meeting head-on slide past each other instead of stopping face to face.
    """
    to_goal = goals - positions
    distance = np.linalg.norm(to_goal, axis=1, keepdims=True)
    desired = to_goal / np.maximum(distance, 1e-6)

    def push(away: np.ndarray, gap: np.ndarray) -> np.ndarray:
        # away: (n, k, 2) from the body to the robot; gap: (n, k) free distance between surfaces.
        strength = np.clip((influence - gap) / influence, 0.0, None) ** 2
        unit = away / np.maximum(np.linalg.norm(away, axis=2, keepdims=True), 1e-6)
        tangent = np.stack([-unit[..., 1], unit[..., 0]], axis=2)
        return ((2.0 * unit + 1.0 * tangent) * strength[..., None]).sum(axis=1)

    if len(others):
        away = positions[:, None, :] - others[None, :, :]
        gap = np.linalg.norm(away, axis=2) - 2 * robot_radius
        gap[np.isclose(np.linalg.norm(away, axis=2), 0.0)] = np.inf  # itself
        desired = desired + push(away, gap)
    if len(obstacles):
        away = positions[:, None, :] - obstacles[None, :, :]
        gap = np.linalg.norm(away, axis=2) - obstacle_radii[None, :] - robot_radius
        desired = desired + push(away, gap)
    return desired


def navigation_heuristic(env: MujocoParallelEnv) -> dict:
    """Goal seeking with collision avoidance for navigation_v0.

    The desired direction (goal attraction + repulsion with a tangential bias) is mapped
    to the discrete move whose direction best matches it.
    """
    live = env.live
    desired = _steer(
        env.positions,
        env.goals,
        env.positions,
        env.obstacle_positions,
        env.obstacle_radii,
        robot_radius=ROBOT_RADIUS,
        influence=1.0,
    )
    scores = desired @ MOVES[1:].T  # (n, 4) alignment with +x, -x, +y, -y
    actions = 1 + np.argmax(scores, axis=1)
    return {agent: int(actions[i]) for i, agent in enumerate(env.possible_agents) if live[i]}
