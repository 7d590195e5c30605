"""Compiled per-step kernels of the defense labeller (numba), one loop nest per job.

The online labeller runs inside every `env.step`. In numpy its work is a few dozen small
array calls (features) plus 300 DTW distances a step at n = 10 against 30 centroids;
through dtaidistance's block matrix that cost about 1.4 ms a step, mostly Python around the
C. Here each job is one compiled call:

* `defense_features_kernel`: the five per-step features of `dtw.defense_features`,
  computed with the same IEEE operations in the same order (no fast-math), for L instants
  at once (L = 1 online, L = T in batch), so batch and online stay one implementation.
* `nearest_centroids`: for each window, the index of the nearest centroid by DTW, equal to
  `argmin` over dtaidistance's `dtw_ndim` distances (the square root of the sum of squared
  frame distances along the best path, no window or pruning settings): the recursion is
  dtaidistance's, cell by cell, so the distances are the same floats. It is faster because
  it only needs the argmin: it starts from a hint (the robot's cluster at the previous
  step, usually still the nearest), then skips a centroid whose first and last cells
  alone already cost more than the best so far (LB_Kim), and abandons one as soon as every
  cell of a DTW row is farther than the best. Both are exact: every warping path starts
  at the first cell, ends at the last, crosses each row, and the costs are non-negative,
  so the final distance is at least each of these bounds. Ties go to the lower index, as `np.argmin` does.

numba is a dependency of tslearn already, so it adds nothing to install; kernels are
cached on disk (`cache=True`), so only the first process compiles them (about 2 s).
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def defense_features_kernel(
    def_pos: np.ndarray,
    def_vel: np.ndarray,
    int_pos: np.ndarray,
    int_alive: np.ndarray,
    def_alive: np.ndarray,
    base: np.ndarray,
    approach_speed: float,
    support_radius: float,
    no_intruder_distance: float,
    tiny: float,
    out: np.ndarray,
) -> None:
    """def_pos, def_vel (L, n, 2); int_pos (L, m, 2); int_alive (L, m); def_alive (L, n);
    base (2,); out (L, n, 5) receives (intruder distance, approach speed, base distance,
    speed, support) in `dtw.FEATURE_NAMES` order."""
    L, n = def_pos.shape[0], def_pos.shape[1]
    m = int_pos.shape[1]
    nearest = np.empty(n, dtype=np.int64)
    for t in range(L):
        for i in range(n):
            px, py = def_pos[t, i, 0], def_pos[t, i, 1]
            best, k, bx, by = np.inf, 0, 0.0, 0.0
            for j in range(m):  # the nearest alive intruder, the first of equals (np.argmin)
                if int_alive[t, j]:
                    dx, dy = int_pos[t, j, 0] - px, int_pos[t, j, 1] - py
                    d = np.sqrt(dx * dx + dy * dy)
                    if d < best:
                        best, k, bx, by = d, j, dx, dy
            vx, vy = def_vel[t, i, 0], def_vel[t, i, 1]
            if best < np.inf:
                scale = max(best, tiny)
                out[t, i, 0] = best
                out[t, i, 1] = vx * (bx / scale) + vy * (by / scale)
            else:
                out[t, i, 0] = no_intruder_distance
                out[t, i, 1] = 0.0
            nearest[i] = k
            ox, oy = px - base[0], py - base[1]
            out[t, i, 2] = np.sqrt(ox * ox + oy * oy)
            out[t, i, 3] = np.sqrt(vx * vx + vy * vy)
        any_intruder = _has_intruder(int_alive, t, m)
        for i in range(n):  # support: a teammate on the same intruder, closer, engaging it, near
            support = 0.0
            if any_intruder:
                for j in range(n):
                    if j == i or not def_alive[t, j] or nearest[j] != nearest[i]:
                        continue
                    if not (out[t, j, 0] < out[t, i, 0] and out[t, j, 1] > approach_speed):
                        continue
                    dx, dy = def_pos[t, i, 0] - def_pos[t, j, 0], def_pos[t, i, 1] - def_pos[t, j, 1]
                    if np.sqrt(dx * dx + dy * dy) < support_radius:
                        support = 1.0
                        break
            out[t, i, 4] = support


@numba.njit(cache=True, nogil=True, inline="always")
def _has_intruder(int_alive: np.ndarray, t: int, m: int) -> bool:
    for j in range(m):
        if int_alive[t, j]:
            return True
    return False


@numba.njit(cache=True, nogil=True)
def _dtw_within(
    frames: np.ndarray, start: int, robot: int, centroids: np.ndarray, c: int, bound: float,
    prev: np.ndarray, cur: np.ndarray,
) -> float:
    """DTW distance between frames[start : start + W, robot] and centroids[c], or inf as soon
    as it is certain to exceed `bound` (a row whose every cell is above bound**2)."""
    W, F = centroids.shape[1], centroids.shape[2]
    if bound < np.inf:  # LB_Kim: every path starts at cell (0, 0) and ends at (W - 1, W - 1)
        low = 0.0
        for f in range(F):
            e = frames[start, robot, f] - centroids[c, 0, f]
            low += e * e
        if W > 1:
            for f in range(F):
                e = frames[start + W - 1, robot, f] - centroids[c, W - 1, f]
                low += e * e
        if np.sqrt(low) > bound:
            return np.inf
    prev[0] = 0.0
    for j in range(1, W + 1):
        prev[j] = np.inf
    for r in range(W):
        cur[0] = np.inf
        row_min = np.inf
        for j in range(W):
            d = 0.0
            for f in range(F):
                e = frames[start + r, robot, f] - centroids[c, j, f]
                d += e * e
            low = prev[j]  # diagonal, then up, then left: dtaidistance's order
            if prev[j + 1] < low:
                low = prev[j + 1]
            if cur[j] < low:
                low = cur[j]
            value = d + low
            cur[j + 1] = value
            if value < row_min:
                row_min = value
        if np.sqrt(row_min) > bound:
            return np.inf
        prev, cur = cur, prev
    return np.sqrt(prev[W])


@numba.njit(cache=True, nogil=True)
def nearest_centroids(
    frames: np.ndarray, ends: np.ndarray, centroids: np.ndarray, hints: np.ndarray, out: np.ndarray
) -> None:
    """Nearest centroid by DTW of each robot's window ending at each of `ends`.

    frames (S, n, F) scaled features; the window (e, i) is frames[ends[e] - W + 1 : ends[e] + 1, i]
    with W = centroids.shape[1]; centroids (k, W, F); hints (n,) the centroid to try first
    for the first end (later ends try the previous end's answer); out (E, n) int64.
    """
    W, k = centroids.shape[1], centroids.shape[0]
    n = frames.shape[1]
    prev = np.empty(W + 1)
    cur = np.empty(W + 1)
    for e in range(ends.shape[0]):
        start = ends[e] - W + 1
        for i in range(n):
            first = hints[i] if e == 0 else out[e - 1, i]
            if first < 0 or first >= k:
                first = 0
            best = _dtw_within(frames, start, i, centroids, first, np.inf, prev, cur)
            chosen = first
            for c in range(k):
                if c == first:
                    continue
                d = _dtw_within(frames, start, i, centroids, c, best, prev, cur)
                if d < best or (d == best and c < chosen):
                    best, chosen = d, c
            out[e, i] = chosen


@numba.njit(cache=True, nogil=True)
def navigation_labels_kernel(
    pos: np.ndarray,
    vel: np.ndarray,
    goal: np.ndarray,
    alive: np.ndarray,
    head: np.ndarray,
    head_ok: np.ndarray,
    still: np.ndarray,
    ptr: int,
    stop_speed: float,
    cos_target: float,
    cos_replan: float,
    d_safe: float,
    wait_steps: int,
    tiny: float,
    out: np.ndarray,
) -> int:
    """One step of `rules.NavigationLabeller` for all robots: labels into `out` (n,), the
    heading ring `head` (H, n, 2) / `head_ok` (H, n) and stationary counters `still` (n,)
    updated in place; returns the ring's next slot.

    The operations are those of the numpy version on complex numbers, written out: a norm
    is `hypot` (numpy's complex abs), a unit vector is v * (1 / |v|) (numpy's complex
    division by a real), a dot product is the real part of u * conj(g).
    """
    n, H = pos.shape[0], head.shape[0]
    for i in range(n):
        vx, vy = vel[i, 0], vel[i, 1]
        speed = np.hypot(vx, vy)
        moving = speed >= stop_speed and alive[i]
        scale = 1.0 / max(speed, tiny)
        ux, uy = vx * scale, vy * scale
        gx, gy = goal[i, 0] - pos[i, 0], goal[i, 1] - pos[i, 1]
        off_path = ux * gx + uy * gy <= cos_target * np.hypot(gx, gy)
        still[i] = still[i] + 1 if (alive[i] and not moving) else 0
        near = False
        for j in range(n):
            if j != i and alive[j] and np.hypot(pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1]) < d_safe:
                near = True
                break
        replan = False
        if moving:
            for h in range(H):
                if head_ok[h, i] and head[h, i, 0] * ux + head[h, i, 1] * uy < cos_replan:
                    replan = True
                    break
        # Record this heading; a dead robot forgets its whole history.
        head[ptr, i, 0], head[ptr, i, 1] = ux, uy
        head_ok[ptr, i] = moving
        if not alive[i]:
            for h in range(H):
                head_ok[h, i] = False
        label = 0  # Navigate, also the fallback; then higher priorities overwrite
        if replan:
            label = 3  # Replan
        if near and off_path and moving:
            label = 1  # Avoid
        if still[i] > wait_steps:
            label = 2  # Wait
        if not alive[i]:
            label = -1
        out[i] = label
    return (ptr + 1) % H


@numba.njit(cache=True, nogil=True)
def frame_costs(frame: np.ndarray, centroids_t: np.ndarray, out: np.ndarray) -> None:
    """The DTW cell costs of one new frame: out[i, j, c] = squared distance of robot i's
    scaled frame (n, F) to frame j of centroid c; centroids_t (W, F, k) is the centroids
    transposed so that the loop over centroids is the inner, contiguous one. Each cost is
    summed over features in order, as `_dtw_within` and dtaidistance do."""
    n, F = frame.shape
    W, k = centroids_t.shape[0], centroids_t.shape[2]
    for i in range(n):
        for j in range(W):
            for c in range(k):
                out[i, j, c] = 0.0
            for f in range(F):
                x = frame[i, f]
                for c in range(k):
                    e = x - centroids_t[j, f, c]
                    out[i, j, c] += e * e


@numba.njit(cache=True, nogil=True)
def nearest_from_costs(costs: np.ndarray, oldest: int, out: np.ndarray) -> None:
    """Nearest centroid of each robot's window from cached cell costs.

    costs (n, W, W, k): a ring over the window's frames (slot `oldest` holds its first),
    each slot the `frame_costs` of that frame. The DTW recursion runs for all k centroids at
    once (the inner loop, which the compiler vectorises), with the same additions and
    minima as `_dtw_within`, so the distances, and the argmin (ties to the lower index), are
    the same; costs are computed once per frame instead of once per window it is in (Tw).
    """
    n, W, k = costs.shape[0], costs.shape[1], costs.shape[3]
    rows = np.empty((2, W + 1, k))  # the previous and the current DP row, by parity
    for i in range(n):
        rows[0, 0, :] = 0.0
        rows[0, 1:, :] = np.inf
        p = 0
        for r in range(W):
            cost = costs[i, (oldest + r) % W]
            prev, cur = rows[p], rows[1 - p]
            cur[0, :] = np.inf
            for j in range(W):
                # Rows taken as 1-D views and the minima as selects: the loop over
                # centroids then compiles to packed vminpd / vaddpd.
                diagonal, up, left, here, cell = prev[j], prev[j + 1], cur[j], cur[j + 1], cost[j]
                for c in range(k):
                    low = up[c] if up[c] < diagonal[c] else diagonal[c]
                    low = left[c] if left[c] < low else low
                    here[c] = cell[c] + low
            p = 1 - p
        best, chosen = np.inf, 0
        for c in range(k):
            d = np.sqrt(rows[p, W, c])
            if d < best:
                best, chosen = d, c
        out[i] = chosen


@numba.njit(cache=True, nogil=True)
def collection_labels_kernel(
    pos: np.ndarray,
    vel: np.ndarray,
    heading: np.ndarray,
    has_heading: bool,
    grip: np.ndarray,
    res_pos: np.ndarray,
    delivered: np.ndarray,
    alive: np.ndarray,
    move_speed: float,
    cos_target: float,
    reach: float,
    d_coop: float,
    tiny: float,
    label: np.ndarray,
    target: np.ndarray,
) -> None:
    """`rules._collection_core` for L instants at once: pos, vel (L, n, 2); heading (L, n)
    (read only with `has_heading`); grip (L, n) int; res_pos (L, R, 2); delivered (L, R);
    alive (L, n); writes label and target (L, n) int64.

    The numpy version's complex operations written out: |v| is `hypot`, v / |v| is
    v * (1 / |v|), exp(i h) is (cos h, sin h), Re(a conj(b)) is a.x b.x + a.y b.y.
    Labels are Collect 0, Transport 1, Cooperate 2, Explore 3 (rules' numbering), -1 dead.
    """
    L, n = pos.shape[0], pos.shape[1]
    R = res_pos.shape[1]
    carrying = np.empty(n, dtype=np.bool_)
    for t in range(L):
        for i in range(n):
            vx, vy = vel[t, i, 0], vel[t, i, 1]
            speed = np.hypot(vx, vy)
            if speed >= move_speed:
                scale = 1.0 / max(speed, tiny)
                dx, dy = vx * scale, vy * scale
            elif has_heading:
                dx, dy = np.cos(heading[t, i]), np.sin(heading[t, i])
            else:
                dx, dy = 0.0, 0.0
            g = grip[t, i]
            carry = g >= 0 and alive[t, i]
            if carry and R:
                carry = not delivered[t, min(max(g, 0), R - 1)]
            carrying[i] = carry
            # The target of a robot that does not carry: the nearest undelivered resource it
            # heads to (cos > cos_target) or is at (within reach).
            best, nearest = np.inf, -1
            px, py = pos[t, i, 0], pos[t, i, 1]
            for r in range(R):
                if delivered[t, r]:
                    continue
                tx, ty = res_pos[t, r, 0] - px, res_pos[t, r, 1] - py
                d = np.hypot(tx, ty)
                if (tx * dx + ty * dy > cos_target * d or d < reach) and d < best:
                    best, nearest = d, r
            if carry:
                target[t, i] = g
            elif nearest >= 0 and alive[t, i]:
                target[t, i] = nearest
            else:
                target[t, i] = -1
        for i in range(n):
            if not alive[t, i]:
                label[t, i] = -1
                continue
            mine = target[t, i]
            coop = False
            if mine >= 0:
                for j in range(n):
                    if j != i and alive[t, j] and target[t, j] == mine and np.hypot(
                        pos[t, i, 0] - pos[t, j, 0], pos[t, i, 1] - pos[t, j, 1]
                    ) < d_coop:
                        coop = True
                        break
            if coop:
                label[t, i] = 2
            elif carrying[i]:
                label[t, i] = 1
            elif mine >= 0:
                label[t, i] = 0
            else:
                label[t, i] = 3
