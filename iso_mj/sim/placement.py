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
    centres = np.empty((0, 2)) if avoid is None else np.asarray(avoid[0], dtype=np.float64).reshape(-1, 2)
    reach = np.empty(0) if avoid is None else np.asarray(avoid[1], dtype=np.float64).reshape(-1)
    points = np.empty((count, 2))
    for i in range(count):
        h = half_extent - radii[i]
        if h <= 0:
            raise PlacementError(f"cannot place {what}: radius {radii[i]} does not fit in the arena")
        candidates = rng.uniform(-h, h, size=(max_tries, 2))
        ok = np.ones(max_tries, dtype=bool)
        if within is not None:
            ok &= np.linalg.norm(candidates, axis=1) <= within
        if len(centres):
            gaps = np.linalg.norm(candidates[:, None, :] - centres[None], axis=2) - reach[None] - radii[i]
            ok &= (gaps >= spacing).all(axis=1)
        first = np.flatnonzero(ok)
        if len(first) == 0:
            raise PlacementError(
                f"cannot place {count} {what} in a {2 * half_extent:g} m arena with spacing {spacing:g} m; "
                "use a larger arena_size or fewer agents/obstacles"
            )
        points[i] = candidates[first[0]]
        centres = np.vstack([centres, points[i]])
        reach = np.append(reach, radii[i])
    return points
