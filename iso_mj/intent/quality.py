"""Quality of a labelled data set: the paper's Table 2 for our data (paper 3.2.4, Table 2).

``dataset_quality(ds)`` returns a plain dict (JSON-ready, ``None`` where a number
does not exist) with

* ``total_labels`` and ``class_distribution``: count and share of each intent
  among the labelled robot-steps (label >= 0; shares sum to 1);
* ``auto_check``: pass rate, overall and per intent, of the world's auto-check
  (``iso_mj.intent.checks`` / ``auto_check_defense``) run on trajectories
  rebuilt episode by episode from the data set's arrays (``positions``,
  ``alive`` and the ``info_<key>`` arrays);
* ``agreement``: agreement share and Cohen's kappa between the data set's
  labels and a second labeller of the same robot-steps:

  - navigation: a DTW + Ward clustering of per-robot windows of H = 5 steps of
    (speed, cosine to goal, nearest distance, heading change), the clusters
    mapped to rule labels by the Hungarian assignment on the contingency table
    (``scipy.optimize.linear_sum_assignment``). The pairwise DTW matrix is N^2,
    so at most ``max_windows`` windows (a seeded subsample) are clustered, and
    agreement is measured on them;
  - defense: the rule naming of each label's own window (``name_windows``)
    against the online DTW labeller's label. Note that ``auto_check_defense``
    is the same comparison (it re-tests a label by naming its own window), so
    for defense the two figures differ only in which steps they count (the
    check skips steps before the first full window);
  - collection: a proximity-only variant of the rules (a robot's target is its
    nearest undelivered resource, whatever its heading; Cooperate, Transport,
    Collect, Explore otherwise as in ``label_collection``).

Each section reports ``{"available": False, "reason": ...}`` when it cannot be
computed (unknown world, missing info keys, no labels), never a made-up number.

Pure numpy/scipy/sklearn: no torch, no env imports.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.cluster.hierarchy import fcluster, linkage
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import squareform
from sklearn.metrics import cohen_kappa_score

from iso_mj.intent.checks import CheckResult, auto_check_collection, auto_check_navigation
from iso_mj.intent.dataset import LabelledDataset
from iso_mj.intent.dtw import (
    DEFENSE_INTENTS,
    F_BASE,
    DefenseParams,
    auto_check_defense,
    defense_features,
    dtw_distances,
    name_windows,
    sliding_windows,
)
from iso_mj.intent.rules import (
    COLLECTION_INTENTS,
    NAVIGATION_INTENTS,
    CollectionParams,
    CollectionTrajectory,
    NavigationParams,
    NavigationTrajectory,
    label_collection,
)

KNOWN_WORLDS = ("navigation", "collection", "defense")
"""Worlds whose labels ``dataset_quality`` can check."""

NAVIGATION_KEYS = ("velocity", "goal")
"""info_<key> arrays the navigation auto-check needs (positions are stored apart)."""
NAVIGATION_AGREEMENT_KEYS = ("velocity", "goal", "nearest_distance")
COLLECTION_KEYS = ("velocity", "heading", "grip", "resource_positions", "delivered", "depot")
DEFENSE_KEYS = ("velocity", "base_distance", "nearest_intruder", "nearest_intruder_distance")

NAVIGATION_FEATURES = ("speed", "cos_to_goal", "nearest_distance", "heading_change")
_TINY = 1e-9
# Two defenders' nearest intruders are the same body when their positions,
# rebuilt from float32 relative positions, are closer than this (m).
_SAME_INTRUDER = 1e-3


def _unavailable(reason: str) -> dict[str, Any]:
    return {"available": False, "reason": reason}


def _num(x: float) -> float | None:
    """A float for JSON: None for nan."""
    x = float(x)
    return None if math.isnan(x) else x


# ---------------------------------------------------------------------------
# Agreement between two labellers
# ---------------------------------------------------------------------------


def label_agreement(a: np.ndarray, b: np.ndarray) -> dict[str, Any]:
    """Share of equal labels and Cohen's kappa between two label arrays of the same shape.

    Kappa is None when it is undefined (both labellers give one and the same class
    everywhere: no chance agreement to correct for) or when there are no labels.
    """
    a = np.asarray(a).ravel()
    b = np.asarray(b).ravel()
    if a.shape != b.shape:
        raise ValueError(f"label arrays differ in size: {a.shape} vs {b.shape}")
    if len(a) == 0:
        return {"agreement": None, "kappa": None, "n": 0}
    agreement = float((a == b).mean())
    if len(np.union1d(a, b)) < 2:
        kappa = None
    else:
        kappa = _num(cohen_kappa_score(a, b))
    return {"agreement": agreement, "kappa": kappa, "n": int(len(a))}


def hungarian_mapping(reference: np.ndarray, clusters: np.ndarray) -> dict[int, int]:
    """Cluster id -> reference label maximising the matched count (one-to-one where possible).

    The contingency table (clusters x labels) is matched by
    ``scipy.optimize.linear_sum_assignment``; clusters left over when there are
    more clusters than labels take their majority label.
    """
    reference = np.asarray(reference).ravel()
    clusters = np.asarray(clusters).ravel()
    cluster_ids = np.unique(clusters)
    label_ids = np.unique(reference)
    table = np.zeros((len(cluster_ids), len(label_ids)), dtype=np.int64)
    np.add.at(table, (np.searchsorted(cluster_ids, clusters), np.searchsorted(label_ids, reference)), 1)
    rows, cols = linear_sum_assignment(table, maximize=True)
    mapping = {int(cluster_ids[r]): int(label_ids[c]) for r, c in zip(rows, cols)}
    for r, c in enumerate(cluster_ids):
        if int(c) not in mapping:
            mapping[int(c)] = int(label_ids[np.argmax(table[r])])
    return mapping


def cluster_agreement(reference: np.ndarray, clusters: np.ndarray) -> dict[str, Any]:
    """Agreement and kappa of clusters against reference labels after the Hungarian mapping."""
    reference = np.asarray(reference).ravel()
    clusters = np.asarray(clusters).ravel()
    if len(reference) == 0:
        return {"agreement": None, "kappa": None, "n": 0, "mapping": {}}
    mapping = hungarian_mapping(reference, clusters)
    mapped = np.vectorize(mapping.__getitem__, otypes=[np.int64])(clusters)
    return {**label_agreement(reference, mapped), "mapping": mapping}


# ---------------------------------------------------------------------------
# Episodes
# ---------------------------------------------------------------------------


def _episodes(ds: LabelledDataset) -> list[np.ndarray]:
    """Row indices of each episode, in step order."""
    out = []
    for ep in np.unique(ds.episode):
        rows = np.flatnonzero(ds.episode == ep)
        out.append(rows[np.argsort(ds.step[rows], kind="stable")])
    return out


def _missing(ds: LabelledDataset, keys: tuple[str, ...]) -> list[str]:
    return [f"info_{k}" for k in keys if k not in ds.infos]


def _fold_checks(results: list[CheckResult], intents: tuple[str, ...]) -> dict[str, Any]:
    """Sum per-episode CheckResults into one section of the table."""
    checked = {name: sum(r.counts[name] for r in results) for name in intents}
    passed = {
        name: sum(round(r.per_intent[name] * r.counts[name]) for r in results if r.counts[name])
        for name in intents
    }
    total, total_passed = sum(checked.values()), sum(passed.values())
    return {
        "available": True,
        "pass_rate": total_passed / total if total else None,
        "n_checked": total,
        "n_passed": total_passed,
        "per_intent": {
            name: {
                "pass_rate": passed[name] / checked[name] if checked[name] else None,
                "n_checked": checked[name],
                "n_passed": passed[name],
            }
            for name in intents
        },
    }


# ---------------------------------------------------------------------------
# Navigation
# ---------------------------------------------------------------------------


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
    ds: LabelledDataset, episodes: list[np.ndarray], params: NavigationParams, max_windows: int, seed: int
) -> dict[str, Any]:
    missing = _missing(ds, NAVIGATION_AGREEMENT_KEYS)
    if missing:
        return _unavailable(f"data set lacks {missing}")
    windows, labels = [], []
    for rows in episodes:
        w = sliding_windows(navigation_features(ds, rows, params), params.horizon)  # (T, n, H, 4)
        keep = ds.labels[rows] >= 0
        windows.append(w[keep])
        labels.append(ds.labels[rows][keep])
    windows = np.concatenate(windows) if windows else np.zeros((0, params.horizon, 4))
    labels = np.concatenate(labels) if labels else np.zeros(0, dtype=np.int64)
    if len(labels) < 2:
        return _unavailable(f"{len(labels)} labelled windows; clustering needs at least 2")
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


def _navigation(ds: LabelledDataset, params: NavigationParams, max_windows: int, seed: int) -> tuple[dict, dict]:
    episodes = _episodes(ds)
    missing = _missing(ds, NAVIGATION_KEYS)
    if missing:
        check = _unavailable(f"data set lacks {missing}")
    else:
        results = [auto_check_navigation(navigation_trajectory(ds, rows), ds.labels[rows], params) for rows in episodes]
        check = {**_fold_checks(results, NAVIGATION_INTENTS), "method": "auto_check_navigation"}
    return check, _navigation_agreement(ds, episodes, params, max_windows, seed)


# ---------------------------------------------------------------------------
# Collection
# ---------------------------------------------------------------------------


def collection_trajectory(ds: LabelledDataset, rows: np.ndarray) -> CollectionTrajectory:
    """The collection trajectory of one episode. Resources, delivered flags and
    the depot are shared infos, stored once per robot: read from a robot in play."""
    alive = ds.alive[rows]
    src = np.argmax(alive, axis=1)  # first robot in play at each step (0 if none)
    t = np.arange(len(rows))
    return CollectionTrajectory(
        pos=ds.positions[rows],
        vel=ds.infos["velocity"][rows],
        heading=ds.infos["heading"][rows],
        grip=ds.infos["grip"][rows],
        res_pos=ds.infos["resource_positions"][rows][t, src],
        delivered=ds.infos["delivered"][rows][t, src],
        depot=ds.infos["depot"][rows][0, src[0]],
        alive=alive,
    )


PROXIMITY_ONLY = CollectionParams(cos_target=-2.0)
"""Collection rules with the heading test switched off (cos > -2 always holds):
a robot's target is its nearest undelivered resource."""


def _collection(ds: LabelledDataset, params: CollectionParams) -> tuple[dict, dict]:
    missing = _missing(ds, COLLECTION_KEYS)
    if missing:
        reason = f"data set lacks {missing}"
        return _unavailable(reason), _unavailable(reason)
    episodes = _episodes(ds)
    results, a, b = [], [], []
    variant = CollectionParams(**{**params.__dict__, "cos_target": PROXIMITY_ONLY.cos_target})
    for rows in episodes:
        traj = collection_trajectory(ds, rows)
        labels = ds.labels[rows]
        results.append(auto_check_collection(traj, labels, params))
        keep = labels >= 0
        a.append(labels[keep])
        b.append(label_collection(traj, variant)[keep])
    check = {**_fold_checks(results, COLLECTION_INTENTS), "method": "auto_check_collection"}
    agreement = {
        "available": True,
        "labeller_a": "rules + proximity (data set labels)",
        "labeller_b": "proximity only (target = nearest undelivered resource, heading ignored)",
        **label_agreement(np.concatenate(a), np.concatenate(b)),
    }
    return check, agreement


# ---------------------------------------------------------------------------
# Defense
# ---------------------------------------------------------------------------


def defense_dataset_features(ds: LabelledDataset, rows: np.ndarray, params: DefenseParams = DefenseParams()) -> np.ndarray:
    """(T, n, 5) defender features (dtw.FEATURE_NAMES) of one episode, from infos.

    The data set holds each defender's nearest active intruder (relative
    position and distance), not every intruder: those nearest intruders are
    rebuilt as absolute positions (one candidate per defender, candidates of
    the same body merged), which is all ``defense_features`` reads: each
    defender's own nearest intruder is among the candidates and no candidate is
    nearer. Base distance is taken from info_base_distance.
    """
    pos = ds.positions[rows].astype(float)
    vel = ds.infos["velocity"][rows].astype(float)
    alive = ds.alive[rows]
    cand = pos + ds.infos["nearest_intruder"][rows].astype(float)  # (T, n, 2)
    has = np.isfinite(ds.infos["nearest_intruder_distance"][rows]) & alive
    # Merge candidates of the same intruder: keep the first of each group.
    close = np.linalg.norm(cand[:, :, None] - cand[:, None, :], axis=-1) < _SAME_INTRUDER
    close &= has[:, :, None] & has[:, None, :]
    earlier = np.tril(np.ones(close.shape[1:], dtype=bool), k=-1)  # j < i
    duplicate = (close & earlier).any(axis=-1)
    features = defense_features(pos, vel, cand, has & ~duplicate, np.zeros(2), params, alive)
    features[..., F_BASE] = ds.infos["base_distance"][rows]
    return features


def _defense(ds: LabelledDataset, params: DefenseParams) -> tuple[dict, dict]:
    missing = _missing(ds, DEFENSE_KEYS)
    if missing:
        reason = f"data set lacks {missing}"
        return _unavailable(reason), _unavailable(reason)
    results, a, b = [], [], []
    for rows in _episodes(ds):
        features = defense_dataset_features(ds, rows, params)
        labels = ds.labels[rows]
        results.append(auto_check_defense(features, labels, params, ds.alive[rows]))
        keep = labels >= 0
        a.append(labels[keep])
        b.append(name_windows(sliding_windows(features, params.window), params)[keep])
    check = {**_fold_checks(results, DEFENSE_INTENTS), "method": "auto_check_defense"}
    agreement = {
        "available": True,
        "labeller_a": "DTW nearest-centroid, online (data set labels)",
        "labeller_b": f"naming rules on each label's own {params.window}-step window (name_windows)",
        **label_agreement(np.concatenate(a), np.concatenate(b)),
        "note": "auto_check_defense makes the same comparison, from the first full window on",
    }
    return check, agreement


# ---------------------------------------------------------------------------
# The table
# ---------------------------------------------------------------------------


def dataset_quality(
    ds: LabelledDataset,
    *,
    navigation_params: NavigationParams = NavigationParams(),
    collection_params: CollectionParams = CollectionParams(),
    defense_params: DefenseParams = DefenseParams(),
    max_windows: int = 1500,
    seed: int = 0,
) -> dict[str, Any]:
    """The paper's Table 2 for a labelled data set (module docstring).

    max_windows, seed: size and seed of the subsample clustered for the
    navigation agreement (the DTW matrix is max_windows^2).
    """
    world = str(ds.meta.get("world", ""))
    intents = list(ds.meta.get("intents", []))
    labels = np.asarray(ds.labels)
    labelled = labels >= 0
    total = int(labelled.sum())
    counts = np.bincount(labels[labelled], minlength=len(intents)) if total else np.zeros(len(intents), dtype=np.int64)
    out_of_range = int((labels >= len(intents)).sum())
    distribution = {
        name: {"count": int(counts[k]), "share": float(counts[k] / total) if total else None}
        for k, name in enumerate(intents)
    }
    table: dict[str, Any] = {
        "world": world,
        "env": ds.meta.get("env", ""),
        "policy": ds.meta.get("policy", ""),
        "n_agents": int(ds.meta.get("n_agents", labels.shape[1] if labels.ndim == 2 else 0)),
        "episodes": int(len(np.unique(ds.episode))),
        "steps": int(len(ds)),
        "intents": intents,
        "total_labels": total,
        "unlabelled_in_play": int((np.asarray(ds.alive) & ~labelled).sum()),
        "class_distribution": distribution,
    }
    if out_of_range:
        reason = f"{out_of_range} labels are not indices into the data set's {len(intents)} intents"
        table["auto_check"] = table["agreement"] = _unavailable(reason)
        return table
    expected = {"navigation": NAVIGATION_INTENTS, "collection": COLLECTION_INTENTS, "defense": DEFENSE_INTENTS}
    if world not in expected:
        reason = f"no auto-check or second labeller for world {world!r} (known: {', '.join(KNOWN_WORLDS)})"
        check, agreement = _unavailable(reason), _unavailable(reason)
    elif tuple(intents) != expected[world]:
        reason = f"data set intents {intents} differ from the {world} labeller's {list(expected[world])}"
        check, agreement = _unavailable(reason), _unavailable(reason)
    elif total == 0:
        reason = "no labels in the data set (did the env label online? infos[agent]['intent'])"
        check, agreement = _unavailable(reason), _unavailable(reason)
    elif world == "navigation":
        check, agreement = _navigation(ds, navigation_params, max_windows, seed)
    elif world == "collection":
        check, agreement = _collection(ds, collection_params)
    else:
        check, agreement = _defense(ds, defense_params)
    table["auto_check"] = check
    table["agreement"] = agreement
    return table
