"""The bodies each defender observes, chosen by one compiled loop over defenders (numba).

The numpy version sorted every row of the (n, n + m + 1) distance matrix (argsort) to read
a handful of positions of that order: the base, the defender itself, its nearest other
defenders and its nearest intruders in play. Here those are picked directly, by repeated
minimum within each kind (ties to the lower index): the same bodies as the sort's whenever
no two distances are equal, at O(n (n + m) k) instead of O(n (n + m) log(n + m)), which is
what made the sort the biggest numpy call of a 200-defender step.
"""

from __future__ import annotations

import numba
import numpy as np

from iso_mj.worlds.kernels import smallest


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
