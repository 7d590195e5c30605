"""collection's intention labels: the rule + proximity labeller runs online in the env;
for a data set's Table 2, the auto-check and a proximity-only variant of the rules."""

from __future__ import annotations

import numpy as np

from iso_mj.intent.checks import auto_check_collection
from iso_mj.intent.dataset import LabelledDataset
from iso_mj.intent.quality import LabelBinding, episodes, fold_checks, label_agreement, missing_infos, unavailable
from iso_mj.intent.rules import COLLECTION_INTENTS, CollectionParams, CollectionTrajectory, label_collection

COLLECTION_KEYS = ("velocity", "heading", "grip", "resource_positions", "delivered", "depot")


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


def collection_quality(
    ds: LabelledDataset, max_windows: int = 0, seed: int = 0, params: CollectionParams = CollectionParams()
) -> tuple[dict, dict]:
    """(auto_check, agreement) sections of a collection data set's Table 2 (no subsample:
    max_windows and seed are unused)."""
    missing = missing_infos(ds, COLLECTION_KEYS)
    if missing:
        reason = f"data set lacks {missing}"
        return unavailable(reason), unavailable(reason)
    results, a, b = [], [], []
    variant = CollectionParams(**{**params.__dict__, "cos_target": PROXIMITY_ONLY.cos_target})
    for rows in episodes(ds):
        traj = collection_trajectory(ds, rows)
        labels = ds.labels[rows]
        results.append(auto_check_collection(traj, labels, params))
        keep = labels >= 0
        a.append(labels[keep])
        b.append(label_collection(traj, variant)[keep])
    check = {**fold_checks(results, COLLECTION_INTENTS), "method": "auto_check_collection"}
    agreement = {
        "available": True,
        "labeller_a": "rules + proximity (data set labels)",
        "labeller_b": "proximity only (target = nearest undelivered resource, heading ignored)",
        **label_agreement(np.concatenate(a), np.concatenate(b)),
    }
    return check, agreement


LABELS = LabelBinding(intents=COLLECTION_INTENTS, quality=collection_quality)
