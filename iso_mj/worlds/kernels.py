"""Compiled helpers shared by the worlds' per-step kernels (numba)."""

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
