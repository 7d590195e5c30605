"""The per-step navigation observations as one compiled loop over robots (numba).

In numpy the observation was about twenty array calls a step (pairwise offsets, two
argsorts, fancy-indexed gathers, scale and clip), a cost per call that dominated the step
at the paper's team sizes. Here one call fills the observation rows and each robot's
distance to its nearest neighbour (for the infos), with the same float operations: values
are formed in float64 (`np.hypot` for norms), cast to float32, scaled by the layout's
float32 scale and clipped, as before. The k nearest neighbours and m nearest obstacles are
chosen by repeated minimum (ties: the lower index first), which is the argsort's order
whenever no two distances are equal.
"""

from __future__ import annotations

import numba
import numpy as np

from iso_mj.worlds.kernels import smallest


@numba.njit(cache=True, nogil=True)
def navigation_observations(
    pos: np.ndarray,
    vel: np.ndarray,
    goals: np.ndarray,
    goal_distance: np.ndarray,
    obstacles: np.ndarray,
    radii: np.ndarray,
    k: int,
    m: int,
    columns: np.ndarray,
    scale: np.ndarray,
    clip: float,
    obs: np.ndarray,
    nearest_distance: np.ndarray,
) -> None:
    """Fill `obs` (n, dim) float32 and `nearest_distance` (n,) (inf when alone).

    columns: first column of the blocks nb_pos, nb_vel, nb_present, ob_pos, ob_radius.
    """
    n, dim = obs.shape
    n_obstacles = obstacles.shape[0]
    distance = np.empty(n)
    gap = np.empty(n_obstacles)
    gap_x = np.empty(n_obstacles)
    gap_y = np.empty(n_obstacles)
    near = np.empty(max(k, 1), dtype=np.int64)
    near_ob = np.empty(max(m, 1), dtype=np.int64)
    nb_pos, nb_vel, nb_present, ob_pos, ob_radius = columns[0], columns[1], columns[2], columns[3], columns[4]
    for i in range(n):
        row = obs[i]
        row[:] = 0.0
        px, py = pos[i, 0], pos[i, 1]
        vx, vy = vel[i, 0], vel[i, 1]
        row[0], row[1] = px, py
        row[2], row[3] = vx, vy
        row[4], row[5] = goals[i, 0] - px, goals[i, 1] - py
        row[6] = goal_distance[i]
        closest = np.inf
        for j in range(n):
            d = np.hypot(pos[j, 0] - px, pos[j, 1] - py) if j != i else np.inf
            distance[j] = d
            if d < closest:
                closest = d
        nearest_distance[i] = closest
        if k:
            smallest(distance, k, near)
            for s in range(k):
                j = near[s]
                row[nb_pos + 2 * s] = pos[j, 0] - px
                row[nb_pos + 2 * s + 1] = pos[j, 1] - py
                row[nb_vel + 2 * s] = vel[j, 0] - vx
                row[nb_vel + 2 * s + 1] = vel[j, 1] - vy
                row[nb_present + s] = 1.0
        if m:
            for o in range(n_obstacles):
                gap_x[o], gap_y[o] = obstacles[o, 0] - px, obstacles[o, 1] - py
                gap[o] = np.hypot(gap_x[o], gap_y[o]) - radii[o]
            smallest(gap, m, near_ob)
            for s in range(m):
                o = near_ob[s]
                row[ob_pos + 2 * s] = gap_x[o]
                row[ob_pos + 2 * s + 1] = gap_y[o]
                row[ob_radius + s] = radii[o]
        for c in range(dim):
            v = row[c] * scale[c]  # float32 x float32, as numpy's obs *= scale
            row[c] = min(max(v, -clip), clip)
