"""Quality of a labelled data set: the paper's Table 2 for our data (paper 3.2.4, Table 2).

``dataset_quality(ds, binding)`` returns a plain dict (JSON-ready, ``None`` where a number
does not exist) with

* ``total_labels`` and ``class_distribution``: count and share of each intent
  among the labelled robot-steps (label >= 0; shares sum to 1);
* ``auto_check``: pass rate, overall and per intent, of the world's auto-check run on
  trajectories rebuilt episode by episode from the data set's arrays (``positions``,
  ``alive`` and the ``info_<key>`` arrays);
* ``agreement``: agreement share and Cohen's kappa between the data set's labels and a
  second labeller of the same robot-steps.

What the auto-check and the second labeller are is the world's own: its ``LabelBinding``
(``binding``), which the world's folder builds (``iso_mj/worlds/<world>/labels.py``) and
its spec in the registry carries; ``iso_mj.worlds.label_quality(ds)`` looks it up by the
data set's world. This module holds the parts every world shares (agreement, kappa, the
Hungarian mapping, per-episode folding) and the table.

Each section reports ``{"available": False, "reason": ...}`` when it cannot be
computed (no binding for the world, missing info keys, no labels), never a made-up number.

Pure numpy/scipy/sklearn: no torch, no env imports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np
from scipy.optimize import linear_sum_assignment
from sklearn.metrics import cohen_kappa_score

from iso_mj.intent.checks import CheckResult
from iso_mj.intent.dataset import LabelledDataset

QualityFn = Callable[[LabelledDataset, int, int], "tuple[dict[str, Any], dict[str, Any]]"]
"""``quality(ds, max_windows, seed) -> (auto_check section, agreement section)``."""

OnlineLabeller = Callable[[Any, Mapping[str, Any]], np.ndarray]
"""``label(env, infos) -> (n,) intent indices`` of this step, for an env whose infos carry none."""


@dataclass(frozen=True)
class LabelBinding:
    """How a world's intention labels are checked and, where the env does not label, made.

    intents: the labeller's intent names (a data set's must match them).
    quality: the auto-check and the second-labeller agreement of a labelled data set.
    online: ``online(env)`` -> an OnlineLabeller (viz uses it when the env's infos carry
        no "intent"), or None where the world has none.
    """

    intents: tuple[str, ...]
    quality: QualityFn | None = None
    online: Callable[[Any], OnlineLabeller | None] | None = None


def unavailable(reason: str) -> dict[str, Any]:
    """A section that cannot be computed, and why."""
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


def episodes(ds: LabelledDataset) -> list[np.ndarray]:
    """Row indices of each episode, in step order."""
    out = []
    for ep in np.unique(ds.episode):
        rows = np.flatnonzero(ds.episode == ep)
        out.append(rows[np.argsort(ds.step[rows], kind="stable")])
    return out


def missing_infos(ds: LabelledDataset, keys: tuple[str, ...]) -> list[str]:
    """The info_<key> arrays of `keys` that the data set lacks."""
    return [f"info_{k}" for k in keys if k not in ds.infos]


def fold_checks(results: list[CheckResult], intents: tuple[str, ...]) -> dict[str, Any]:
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
# The table
# ---------------------------------------------------------------------------


def dataset_quality(
    ds: LabelledDataset,
    binding: LabelBinding | None,
    *,
    max_windows: int = 1500,
    seed: int = 0,
) -> dict[str, Any]:
    """The paper's Table 2 for a labelled data set (module docstring), checked with the
    world's label `binding` (None: the counts only, both sections unavailable).

    max_windows, seed: size and seed of a subsample where a world's second labeller
    clusters windows (navigation's DTW matrix is max_windows^2).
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
        table["auto_check"] = table["agreement"] = unavailable(reason)
        return table
    if binding is None or binding.quality is None:
        reason = f"no auto-check or second labeller for world {world!r} (not a registered world with labels)"
        check, agreement = unavailable(reason), unavailable(reason)
    elif tuple(intents) != tuple(binding.intents):
        reason = f"data set intents {intents} differ from the {world} labeller's {list(binding.intents)}"
        check, agreement = unavailable(reason), unavailable(reason)
    elif total == 0:
        reason = "no labels in the data set (did the env label online? infos[agent]['intent'])"
        check, agreement = unavailable(reason), unavailable(reason)
    else:
        check, agreement = binding.quality(ds, max_windows, seed)
    table["auto_check"] = check
    table["agreement"] = agreement
    return table
