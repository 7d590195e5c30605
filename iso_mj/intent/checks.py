"""Automatic consistency checks of labels (paper 3.2.4 (3), Table 2 "Auto-Check Pass").

Each check re-tests a label against the behaviour its intent names, with a
computation other than the labeller's: positions and future displacement where
the rules read velocities at one step, sliding windows where they count runs,
angles where they take dot products. A label passes when the behaviour is seen;
the pass rate is the share of checked labels that pass. Steps near the end of
a trajectory that lack the look-ahead, and NO_LABEL entries, are not checked.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from iso_mj.intent.rules import (
    AVOID,
    COLLECT,
    COLLECTION_INTENTS,
    COOPERATE,
    EXPLORE,
    NAVIGATE,
    NAVIGATION_INTENTS,
    NO_LABEL,
    REPLAN,
    TRANSPORT,
    WAIT,
    CollectionParams,
    CollectionTrajectory,
    NavigationParams,
    NavigationTrajectory,
)


@dataclass(frozen=True)
class CheckResult:
    """Outcome of an auto-check.

    pass_rate: share of checked labels that pass (nan when none was checked).
    per_intent: intent name -> pass rate of its labels (nan when none).
    counts: intent name -> number of its labels checked.
    n_checked: number of labels checked in all.
    """

    pass_rate: float
    per_intent: dict[str, float]
    counts: dict[str, int]
    n_checked: int


def summarise_checks(
    labels: np.ndarray, passed: np.ndarray, checked: np.ndarray, intents: tuple[str, ...]
) -> CheckResult:
    """Fold per-label pass flags into a CheckResult (labels, passed, checked same shape)."""
    checked = checked & (labels >= 0)
    per_intent: dict[str, float] = {}
    counts: dict[str, int] = {}
    for k, name in enumerate(intents):
        m = checked & (labels == k)
        counts[name] = int(m.sum())
        per_intent[name] = float(passed[m].mean()) if m.any() else float("nan")
    n = int(checked.sum())
    rate = float(passed[checked].mean()) if n else float("nan")
    return CheckResult(pass_rate=rate, per_intent=per_intent, counts=counts, n_checked=n)


def _future_ok(alive: np.ndarray, k: int) -> np.ndarray:
    """(T, n): alive over [t, t + k] (False where t + k is past the end)."""
    T = alive.shape[0]
    ok = np.zeros_like(alive)
    if T > k:
        win = sliding_window_view(alive, k + 1, axis=0)  # (T - k, n, k + 1)
        ok[: T - k] = win.all(axis=-1)
    return ok


def _path_length(pos: np.ndarray, k: int) -> np.ndarray:
    """(T, n): length of the polyline pos[t .. t + k] (0 past the end)."""
    T = pos.shape[0]
    out = np.zeros(pos.shape[:2])
    if T > k:
        seg = np.linalg.norm(np.diff(pos, axis=0), axis=-1)  # (T - 1, n)
        csum = np.concatenate([np.zeros((1, seg.shape[1])), np.cumsum(seg, axis=0)])
        out[: T - k] = csum[k:] - csum[: T - k]
    return out


def _shift_back(x: np.ndarray, k: int) -> np.ndarray:
    """x[t + k] placed at t (edge-padded past the end)."""
    if k == 0:
        return x
    pad = np.repeat(x[-1:], k, axis=0)
    return np.concatenate([x[k:], pad], axis=0)


# ---------------------------------------------------------------------------
# Navigation
# ---------------------------------------------------------------------------


def auto_check_navigation(
    traj: NavigationTrajectory,
    labels: np.ndarray,
    params: NavigationParams = NavigationParams(),
    lookahead: int = 2,
) -> CheckResult:
    """Re-test navigation labels (T, n) against their behaviour.

    * Navigate: the distance to the goal shrinks over the next `lookahead` steps.
    * Avoid: another alive robot within d_safe (pairwise distances by
      broadcasting over all robots and steps) and the next step's displacement
      makes less than cos_target of its length in progress to the goal.
    * Wait: the highest speed over the last wait_steps + 1 steps (sliding
      window) is below stop_speed.
    * Replan: the wrapped difference of velocity angles (arctan2) between the
      current step and one of the previous H - 1 moving steps exceeds the
      replan angle.
    """
    p = params
    labels = np.asarray(labels)
    T, n = traj.n_steps, traj.n_agents
    if labels.shape != (T, n):
        raise ValueError(f"labels have shape {labels.shape}, expected {(T, n)}")
    alive = traj.alive
    dgoal = np.linalg.norm(traj.goal - traj.pos, axis=-1)
    passed = np.zeros((T, n), dtype=bool)
    checked = np.zeros((T, n), dtype=bool)

    # Navigate: progress to the goal over the look-ahead.
    m = labels == NAVIGATE
    ok = _future_ok(alive, lookahead)
    checked |= m & ok
    passed |= m & ok & (_shift_back(dgoal, lookahead) < dgoal)

    # Avoid: neighbour within d_safe, and the next displacement is not straight to the goal.
    m = labels == AVOID
    ok = _future_ok(alive, 1)
    dist = np.linalg.norm(traj.pos[:, :, None] - traj.pos[:, None, :], axis=-1)
    others = alive[:, None, :] & ~np.eye(n, dtype=bool)[None]
    nearest = np.where(others, dist, np.inf).min(axis=-1)
    progress = dgoal - _shift_back(dgoal, 1)
    length = _path_length(traj.pos, 1)
    efficiency = np.where(length > 0, progress / np.where(length > 0, length, 1.0), 1.0)
    checked |= m & ok
    passed |= m & ok & (nearest <= p.d_safe) & (efficiency <= p.cos_target)

    # Wait: sliding maximum of the speed.
    m = labels == WAIT
    speed = np.linalg.norm(traj.vel, axis=-1)
    w = p.wait_steps + 1
    slow = np.zeros((T, n), dtype=bool)
    if T >= w:
        slow[w - 1 :] = sliding_window_view(np.where(alive, speed, np.inf), w, axis=0).max(-1) < p.stop_speed
    checked |= m
    passed |= m & slow

    # Replan: angle differences over the horizon.
    m = labels == REPLAN
    angle = np.arctan2(traj.vel[..., 1], traj.vel[..., 0])
    moving = alive & (speed >= p.stop_speed)
    limit = np.deg2rad(p.replan_angle_deg)
    turned = np.zeros((T, n), dtype=bool)
    for k in range(1, min(p.horizon, T)):
        dtheta = np.abs((angle[k:] - angle[:-k] + np.pi) % (2 * np.pi) - np.pi)
        alive_between = sliding_window_view(alive, k + 1, axis=0).all(-1)
        turned[k:] |= (dtheta > limit) & moving[k:] & moving[:-k] & alive_between
    checked |= m
    passed |= m & turned

    return summarise_checks(labels, passed, checked, NAVIGATION_INTENTS)


# ---------------------------------------------------------------------------
# Collection
# ---------------------------------------------------------------------------


def auto_check_collection(
    traj: CollectionTrajectory,
    labels: np.ndarray,
    params: CollectionParams = CollectionParams(),
    lookahead: int = 2,
) -> CheckResult:
    """Re-test collection labels (T, n) against their behaviour, from positions.

    A robot's *focus* is the set of resources it works on: the one it
    carries, or else the undelivered resources it makes efficient progress to
    over the next `lookahead` steps (progress / path length > cos_target) or
    is within reach of. Then:

    * Collect: not carrying, and a non-empty focus (or it grips a resource
      within the look-ahead);
    * Transport: carrying, and the distance to the depot shrinks over the
      look-ahead or the carried resource is delivered within it;
    * Cooperate: another alive robot within d_coop shares a focus resource;
    * Explore: not carrying and an empty focus.
    """
    p = params
    labels = np.asarray(labels)
    T, n = traj.n_steps, traj.n_agents
    if labels.shape != (T, n):
        raise ValueError(f"labels have shape {labels.shape}, expected {(T, n)}")
    R = traj.delivered.shape[1]
    alive = traj.alive
    k = lookahead
    ok = _future_ok(alive, k)

    rows = np.arange(T)[:, None]
    carrying = (traj.grip >= 0) & alive
    if R:
        carrying &= ~traj.delivered[rows, np.clip(traj.grip, 0, R - 1)]

    # Progress to each resource over the look-ahead, per unit of path travelled.
    dres = np.linalg.norm(traj.res_pos[:, None, :, :] - traj.pos[:, :, None, :], axis=-1)  # (T, n, R)
    progress = dres - _shift_back(dres, k)
    length = _path_length(traj.pos, k)[..., None]
    ratio = np.where(length > 1e-9, progress / np.maximum(length, 1e-9), 0.0)
    undelivered = ~traj.delivered[:, None, :]
    focus = undelivered & ((ratio > p.cos_target) | (dres < p.reach))  # (T, n, R)
    carried = np.arange(R) == traj.grip[..., None]
    focus = np.where(carrying[..., None], carried, focus) & alive[..., None]
    has_focus = focus.any(-1)

    grips_soon = np.zeros((T, n), dtype=bool)
    for j in range(1, k + 1):
        grips_soon |= _shift_back(carrying, j)

    ddepot = np.linalg.norm(traj.pos - traj.depot, axis=-1)
    if R:
        carried_delivered_soon = _shift_back(traj.delivered, k)[rows, np.clip(traj.grip, 0, R - 1)]
    else:
        carried_delivered_soon = np.zeros((T, n), dtype=bool)

    dist = np.linalg.norm(traj.pos[:, :, None] - traj.pos[:, None, :], axis=-1)
    shared = np.einsum("tir,tjr->tij", focus.astype(np.int32), focus.astype(np.int32)) > 0
    partner = ((dist < p.d_coop) & alive[:, None, :] & ~np.eye(n, dtype=bool)[None] & shared).any(-1)

    behaviour = {
        COLLECT: ~carrying & (has_focus | grips_soon),
        TRANSPORT: carrying & ((_shift_back(ddepot, k) < ddepot) | carried_delivered_soon),
        COOPERATE: partner,
        EXPLORE: ~carrying & ~has_focus,
    }
    passed = np.zeros((T, n), dtype=bool)
    for intent, seen in behaviour.items():
        passed |= (labels == intent) & seen
    checked = ok & (labels != NO_LABEL)
    return summarise_checks(labels, passed, checked, COLLECTION_INTENTS)
