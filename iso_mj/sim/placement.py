"""Random placement of robots, targets and obstacles, with clearances.

Only the `np.random.Generator` handed in is used, so a seed fixes every layout.
"""

from __future__ import annotations

import numpy as np


class PlacementError(ValueError):
    """The arena is too crowded for the requested layout."""


def sample_separated(
    rng: np.random.Generator,
    count: int,
    half_extent: float,
    *,
    radius: float | np.ndarray = 0.0,
    spacing: float = 0.0,
    avoid: tuple[np.ndarray, np.ndarray] | None = None,
    within: float | None = None,
    max_tries: int = 200,
    what: str = "points",
) -> np.ndarray:
    """`count` points uniform in the square [-h, h]^2 (h = half_extent - radius).

    Each point's circle (its `radius`) stays `spacing` apart from the other points' circles
    and clear of the `avoid` circles (centres (k, 2), radii (k,)). `within`, if given,
    keeps points inside a disc of that radius around the origin.
    Raises PlacementError naming `what` when no layout is found.
    """
    radii = np.broadcast_to(np.asarray(radius, dtype=np.float64), (count,))
    fixed = np.empty((0, 2)) if avoid is None else np.asarray(avoid[0], dtype=np.float64).reshape(-1, 2)
    k = len(fixed)
    # The circles to keep clear of: the `avoid` ones, then each point as it is placed
    # (preallocated: growing an array per point made a 200-robot reset quadratic in copies).
    centres = np.empty((k + count, 2))
    centres[:k] = fixed
    reach = np.empty(k + count)
    reach[:k] = [] if avoid is None else np.asarray(avoid[1], dtype=np.float64).reshape(-1)
    points = np.empty((count, 2))
    for i in range(count):
        h = half_extent - radii[i]
        if h <= 0:
            raise PlacementError(f"cannot place {what}: radius {radii[i]} does not fit in the arena")
        candidates = rng.uniform(-h, h, size=(max_tries, 2))
        first = _first_clear(candidates, centres[: k + i], reach[: k + i], radii[i], spacing, within)
        if first < 0:
            raise PlacementError(
                f"cannot place {count} {what} in a {2 * half_extent:g} m arena with spacing {spacing:g} m; "
                "use a larger arena_size or fewer agents/obstacles"
            )
        points[i] = centres[k + i] = candidates[first]
        reach[k + i] = radii[i]
    return points


def _first_clear(
    candidates: np.ndarray, centres: np.ndarray, reach: np.ndarray, radius: float, spacing: float,
    within: float | None,
) -> int:
    """Index of the first candidate clear of every circle (and inside `within`), or -1.

    The first few candidates are tested alone, the rest only when none of those fits: the
    answer is the same as testing all at once (each candidate's test reads only itself),
    but a sparse arena pays for a handful of candidates instead of all of them.
    """
    for part in (slice(0, _FIRST_BATCH), slice(_FIRST_BATCH, None)):
        batch = candidates[part]
        ok = np.ones(len(batch), dtype=bool)
        if within is not None:
            ok &= np.linalg.norm(batch, axis=1) <= within
        if len(centres):
            gaps = np.linalg.norm(batch[:, None, :] - centres[None], axis=2) - reach[None] - radius
            ok &= (gaps >= spacing).all(axis=1)
        hit = np.flatnonzero(ok)
        if len(hit):
            return part.start + int(hit[0])
    return -1


_FIRST_BATCH = 8
