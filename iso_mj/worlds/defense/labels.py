"""defense's intention labels: the DTW + Ward labeller runs online in the env; for a data
set's Table 2, the auto-check and the rule naming of each label's own window."""

from __future__ import annotations

import numpy as np

from iso_mj.intent.dataset import LabelledDataset
from iso_mj.intent.dtw import (
    DEFENSE_INTENTS,
    F_BASE,
    DefenseParams,
    auto_check_defense,
    defense_features,
    name_windows,
    sliding_windows,
)
from iso_mj.intent.quality import LabelBinding, episodes, fold_checks, label_agreement, missing_infos, unavailable

DEFENSE_KEYS = ("velocity", "base_distance", "nearest_intruder", "nearest_intruder_distance")
# Two defenders' nearest intruders are the same body when their positions,
# rebuilt from float32 relative positions, are closer than this (m).
_SAME_INTRUDER = 1e-3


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


def defense_quality(
    ds: LabelledDataset, max_windows: int = 0, seed: int = 0, params: DefenseParams = DefenseParams()
) -> tuple[dict, dict]:
    """(auto_check, agreement) sections of a defense data set's Table 2 (no subsample:
    max_windows and seed are unused). The agreement re-tests a label by naming its own
    window, as auto_check_defense does, so the two differ only in which steps they count
    (the check skips steps before the first full window)."""
    missing = missing_infos(ds, DEFENSE_KEYS)
    if missing:
        reason = f"data set lacks {missing}"
        return unavailable(reason), unavailable(reason)
    results, a, b = [], [], []
    for rows in episodes(ds):
        features = defense_dataset_features(ds, rows, params)
        labels = ds.labels[rows]
        results.append(auto_check_defense(features, labels, params, ds.alive[rows]))
        keep = labels >= 0
        a.append(labels[keep])
        b.append(name_windows(sliding_windows(features, params.window), params)[keep])
    check = {**fold_checks(results, DEFENSE_INTENTS), "method": "auto_check_defense"}
    agreement = {
        "available": True,
        "labeller_a": "DTW nearest-centroid, online (data set labels)",
        "labeller_b": f"naming rules on each label's own {params.window}-step window (name_windows)",
        **label_agreement(np.concatenate(a), np.concatenate(b)),
        "note": "auto_check_defense makes the same comparison, from the first full window on",
    }
    return check, agreement


LABELS = LabelBinding(intents=DEFENSE_INTENTS, quality=defense_quality)
