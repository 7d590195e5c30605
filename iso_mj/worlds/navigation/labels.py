"""navigation's intention labels: the rule labeller online (iso_mj.intent.rules), the
auto-check and a second labeller (DTW + Ward over short windows) for a data set's Table 2."""

from __future__ import annotations

from typing import Any, Callable, Mapping

import numpy as np
from scipy.cluster.hierarchy import fcluster, linkage
from scipy.spatial.distance import squareform

from iso_mj.intent.checks import auto_check_navigation
from iso_mj.intent.dataset import LabelledDataset
from iso_mj.intent.dtw import dtw_distances, sliding_windows
from iso_mj.intent.quality import (
    LabelBinding,
    cluster_agreement,
    episodes,
    fold_checks,
    missing_infos,
    unavailable,
)
from iso_mj.intent.rules import NAVIGATION_INTENTS, NavigationLabeller, NavigationParams, NavigationTrajectory

NAVIGATION_KEYS = ("velocity", "goal")
"""info_<key> arrays the navigation auto-check needs (positions are stored apart)."""
NAVIGATION_AGREEMENT_KEYS = ("velocity", "goal", "nearest_distance")
NAVIGATION_FEATURES = ("speed", "cos_to_goal", "nearest_distance", "heading_change")
_TINY = 1e-9


def navigation_trajectory(ds: LabelledDataset, rows: np.ndarray) -> NavigationTrajectory:
    """The navigation trajectory of the rows of one episode."""
    return NavigationTrajectory(
        pos=ds.positions[rows], vel=ds.infos["velocity"][rows], goal=ds.infos["goal"][rows], alive=ds.alive[rows]
    )


def navigation_features(ds: LabelledDataset, rows: np.ndarray, params: NavigationParams = NavigationParams()) -> np.ndarray:
    """(T, n, 4) per-step features (NAVIGATION_FEATURES) of one episode's robots.

    Nearest distance is capped at 2 d_safe (farther makes no difference to the
    rules, and `inf` for a robot alone would break the scaling); heading change
    is the angle (rad) between this step's and the previous step's velocity,
    0 unless the robot moves (speed >= stop_speed) at both.
    """
    vel = ds.infos["velocity"][rows].astype(float)
    to_goal = ds.infos["goal"][rows].astype(float) - ds.positions[rows].astype(float)
    speed = np.linalg.norm(vel, axis=-1)
    dgoal = np.linalg.norm(to_goal, axis=-1)
    cos = np.einsum("tnd,tnd->tn", vel, to_goal) / np.maximum(speed * dgoal, _TINY)
    cos = np.where(speed >= params.stop_speed, cos, 0.0)
    nearest = np.minimum(ds.infos["nearest_distance"][rows].astype(float), 2 * params.d_safe)
    moving = (speed >= params.stop_speed) & ds.alive[rows]
    angle = np.arctan2(vel[..., 1], vel[..., 0])
    turn = np.zeros_like(speed)
    dtheta = np.abs((angle[1:] - angle[:-1] + np.pi) % (2 * np.pi) - np.pi)
    turn[1:] = np.where(moving[1:] & moving[:-1], dtheta, 0.0)
    return np.stack([speed, cos, nearest, turn], axis=-1)


def _navigation_agreement(
    ds: LabelledDataset, runs: list[np.ndarray], params: NavigationParams, max_windows: int, seed: int
) -> dict[str, Any]:
    missing = missing_infos(ds, NAVIGATION_AGREEMENT_KEYS)
    if missing:
        return unavailable(f"data set lacks {missing}")
    windows, labels = [], []
    for rows in runs:
        w = sliding_windows(navigation_features(ds, rows, params), params.horizon)  # (T, n, H, 4)
        keep = ds.labels[rows] >= 0
        windows.append(w[keep])
        labels.append(ds.labels[rows][keep])
    windows = np.concatenate(windows) if windows else np.zeros((0, params.horizon, 4))
    labels = np.concatenate(labels) if labels else np.zeros(0, dtype=np.int64)
    if len(labels) < 2:
        return unavailable(f"{len(labels)} labelled windows; clustering needs at least 2")
    index = np.arange(len(labels))
    if len(index) > max_windows:
        index = np.sort(np.random.default_rng(seed).choice(len(index), max_windows, replace=False))
    sample, reference = windows[index], labels[index]
    mean = sample.mean(axis=(0, 1))
    std = np.maximum(sample.std(axis=(0, 1)), 1e-6)
    dist = dtw_distances((sample - mean) / std)
    k = max(2, len(np.unique(reference)))
    clusters = fcluster(linkage(squareform(dist, checks=False), method="ward"), t=k, criterion="maxclust") - 1
    result = cluster_agreement(reference, clusters)
    result["mapping"] = {f"cluster {c}": NAVIGATION_INTENTS[label] for c, label in result["mapping"].items()}
    return {
        "available": True,
        "labeller_a": "rules (data set labels)",
        "labeller_b": f"DTW + Ward, {k} clusters of {params.horizon}-step windows of "
        f"({', '.join(NAVIGATION_FEATURES)}), Hungarian-mapped to rule labels",
        **result,
        "n_windows": int(len(labels)),
        "subsampled": bool(len(index) < len(labels)),
    }


def navigation_quality(
    ds: LabelledDataset, max_windows: int, seed: int, params: NavigationParams = NavigationParams()
) -> tuple[dict, dict]:
    """(auto_check, agreement) sections of a navigation data set's Table 2."""
    runs = episodes(ds)
    missing = missing_infos(ds, NAVIGATION_KEYS)
    if missing:
        check = unavailable(f"data set lacks {missing}")
    else:
        results = [auto_check_navigation(navigation_trajectory(ds, rows), ds.labels[rows], params) for rows in runs]
        check = {**fold_checks(results, NAVIGATION_INTENTS), "method": "auto_check_navigation"}
    return check, _navigation_agreement(ds, runs, params, max_windows, seed)


def online_labeller(env: Any) -> Callable[[Any, Mapping], np.ndarray]:
    """The online rule labeller (paper 3.2.4) for an env whose infos carry no intent."""
    labeller = NavigationLabeller(env.n_agents)
    last = {"step": 0}

    def label(e: Any, infos: Mapping) -> np.ndarray:
        if e.step_count <= last["step"]:
            labeller.reset()
        last["step"] = e.step_count
        in_play = np.array([a in infos for a in e.possible_agents])  # those stepped, this step
        return labeller.step(e.positions, e.velocities, e.goals, in_play)

    return label


LABELS = LabelBinding(intents=NAVIGATION_INTENTS, quality=navigation_quality, online=online_labeller)
