"""The worlds' compiled per-step kernels (numba), and the helpers they share.

They live in one file on purpose: numba's disk cache (`cache=True`) is invalidated by a
change to the file that defines a function, not by a change to another file's function it
calls, so a kernel that called a helper from another module could keep running the old
helper's code after an edit.

- `navigation_observations`: in numpy the observation was about twenty array calls a step
  (pairwise offsets, two argsorts, fancy-indexed gathers, scale and clip), a cost per call
  that dominated the step at the paper's team sizes. One call fills the observation rows
  and each robot's distance to its nearest neighbour (for the infos), with the same float
  operations: values formed in float64 (`np.hypot` for norms), cast to float32, scaled by
  the layout's float32 scale and clipped. The k nearest neighbours and m nearest obstacles
  are chosen by `nearest_offsets` (ties: the lower index first), the argsort's order
  whenever no two distances are equal.
- `observed_bodies`: the numpy version sorted every row of defense's (n, n + m + 1)
  distance matrix to read a handful of positions of that order (the base, the defender
  itself, its nearest other defenders and intruders in play); here those are picked
  directly within each kind, the same bodies whenever no two distances are equal, at
  O(n (n + m) k) instead of a sort, the biggest numpy call of a 200-defender step.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def smallest(values: np.ndarray, count: int, chosen: np.ndarray) -> None:
    """The indices of the `count` smallest `values` into `chosen`, smallest first, ties to
    the lower index: `np.argsort(values)[:count]` whenever no two values are equal. By
    repeated minimum, O(count x len(values)): cheaper than a sort for the few nearest."""
    n = values.shape[0]
    for s in range(count):
        best, at = np.inf, -1
        for j in range(n):
            v = values[j]
            if v < best or at < 0:
                taken = False
                for t in range(s):
                    if chosen[t] == j:
                        taken = True
                        break
                if not taken:
                    best, at = v, j
        chosen[s] = at


@numba.njit(cache=True, nogil=True)
def nearest_offsets(
    dx: np.ndarray, dy: np.ndarray, offset: np.ndarray, skip: int, count: int, chosen: np.ndarray,
    approx: np.ndarray, candidates: np.ndarray, exact: np.ndarray, picked: np.ndarray,
) -> float:
    """The `count` indices j (j != skip) of the smallest hypot(dx[j], dy[j]) - offset[j] into
    `chosen`, smallest first, ties to the lower index, as `smallest` over those values would
    give; returns the smallest value (inf when there is none). approx, candidates, exact and
    picked are scratch arrays of at least len(dx).

    `np.hypot` is the costly part of a pair loop (a libm call per pair), so the pairs are
    ranked first by sqrt(dx^2 + dy^2) - offset, which is within 1e-15 relative of it, and
    hypot is taken only for those within a 1e-9 margin of the count-th: every other pair is
    farther by more than the two can differ, so the answer is the same.
    """
    L = dx.shape[0]
    for j in range(L):
        approx[j] = np.sqrt(dx[j] * dx[j] + dy[j] * dy[j]) - offset[j] if j != skip else np.inf
    available = L - (1 if 0 <= skip < L else 0)
    count = min(count, available)
    if count <= 0:
        return np.inf
    smallest(approx[:L], count, chosen)
    last = approx[chosen[count - 1]]
    limit = last + 1e-9 * (1.0 + abs(last))
    found = 0
    for j in range(L):
        if j != skip and approx[j] <= limit:
            candidates[found] = j
            exact[found] = np.hypot(dx[j], dy[j]) - offset[j]
            found += 1
    smallest(exact[:found], count, picked)
    for s in range(count):
        chosen[s] = candidates[picked[s]]
    return exact[picked[0]]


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
    size = max(n, n_obstacles)
    dx, dy = np.empty(n), np.empty(n)
    ox, oy = np.empty(n_obstacles), np.empty(n_obstacles)
    no_offset = np.zeros(n)
    approx, exact = np.empty(size), np.empty(size)
    candidates, picked = np.empty(size, dtype=np.int64), np.empty(size, dtype=np.int64)
    near = np.empty(size, dtype=np.int64)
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
        for j in range(n):
            dx[j], dy[j] = pos[j, 0] - px, pos[j, 1] - py
        # The nearest neighbour's distance for the infos, and the k nearest for the slots.
        nearest_distance[i] = nearest_offsets(dx, dy, no_offset, i, max(k, 1), near, approx, candidates, exact, picked)
        for s in range(k):
            j = near[s]
            row[nb_pos + 2 * s] = dx[j]
            row[nb_pos + 2 * s + 1] = dy[j]
            row[nb_vel + 2 * s] = vel[j, 0] - vx
            row[nb_vel + 2 * s + 1] = vel[j, 1] - vy
            row[nb_present + s] = 1.0
        if m:
            for o in range(n_obstacles):
                ox[o], oy[o] = obstacles[o, 0] - px, obstacles[o, 1] - py
            nearest_offsets(ox, oy, radii, -1, m, near, approx, candidates, exact, picked)
            for s in range(m):
                o = near[s]
                row[ob_pos + 2 * s] = ox[o]
                row[ob_pos + 2 * s + 1] = oy[o]
                row[ob_radius + s] = radii[o]
        for c in range(dim):
            v = row[c] * scale[c]  # float32 x float32, as numpy's obs *= scale
            row[c] = min(max(v, -clip), clip)


@numba.njit(cache=True, nogil=True)
def observed_bodies(dist: np.ndarray, n: int, k_intruders: int, k_defenders: int, columns: np.ndarray,
                    info: np.ndarray) -> None:
    """dist (n, N) from each defender to the N = n + m + 1 bodies (defenders, intruders with
    inf for those out of play, the base last). Writes, per defender, `columns` (n, 2 + ki + kd):
    itself, the base, its ki nearest intruders, its kd nearest other defenders (the order of
    the observation's slots), and `info` (n, 3): the base, its nearest intruder, its nearest other
    defender (itself when alone)."""
    N = dist.shape[1]
    m = N - n - 1
    base = N - 1
    ki = max(k_intruders, 1)
    kd = max(k_defenders, 1 if n > 1 else 0)
    others = np.empty(n)
    intruders = np.empty(m)
    near_i = np.empty(ki, dtype=np.int64)
    near_d = np.empty(max(kd, 1), dtype=np.int64)
    for i in range(n):
        for j in range(n):
            others[j] = dist[i, j] if j != i else np.inf
        for j in range(m):
            intruders[j] = dist[i, n + j]
        smallest(intruders, ki, near_i)
        if kd:
            smallest(others, kd, near_d)
        columns[i, 0], columns[i, 1] = i, base
        for s in range(k_intruders):
            columns[i, 2 + s] = n + near_i[s]
        for s in range(k_defenders):
            columns[i, 2 + k_intruders + s] = near_d[s]
        info[i, 0], info[i, 1] = base, n + near_i[0]
        info[i, 2] = near_d[0] if n > 1 else i
