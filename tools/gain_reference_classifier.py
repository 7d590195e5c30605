"""The reference GAIN is measured against: a gradient-boosted classifier on 5-step observation windows.

    .venv/bin/python tools/gain_reference_classifier.py --train TRAIN.npz --test TEST.npz --out DIR

Each labelled robot-step becomes one sample: the robot's own observations at steps
t - 4 .. t of its episode, concatenated (steps before the episode's start, or where the
robot was out of play, are zeros, with one flag per step saying which), the same
information a GRU sees over 5 steps, and nothing about the other robots beyond what
each observation holds.  sklearn's HistGradientBoostingClassifier learns the intention
from it, with its own early stopping on a seeded 10% of the training samples.

Same split as GAIN in tools/gain_accuracy.sh: trained on the training file (GAIN
trains on 80% of its episodes and picks its epoch on the other 20%), measured on the
test file of other seeds.  Writes DIR/reference.json: test metrics (accuracy,
majority rate, macro-F1, per-class recall, confusion, from
iso_mj.models.gain_training.classification_metrics), the settings and provenance.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def windows(ds, window: int) -> tuple[np.ndarray, np.ndarray]:
    """(M, window * (d + 1)) features and (M,) labels of every labelled robot-step."""
    S, n, d = ds.obs.shape
    feats, labels = [], []
    for rows in ds.episodes().values():
        obs = ds.obs[rows]  # (T, n, d)
        alive = ds.alive[rows].astype(np.float32)
        T = len(rows)
        frames = np.concatenate([obs * alive[..., None], alive[..., None]], axis=-1)  # (T, n, d + 1)
        padded = np.concatenate([np.zeros((window - 1, n, d + 1), np.float32), frames], axis=0)
        stack = np.stack([padded[k : k + T] for k in range(window)], axis=2)  # (T, n, window, d + 1)
        lab = ds.labels[rows]
        keep = (lab >= 0) & ds.alive[rows]
        feats.append(stack[keep].reshape(int(keep.sum()), -1))
        labels.append(lab[keep])
    return np.concatenate(feats), np.concatenate(labels)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--train", required=True)
    parser.add_argument("--test", required=True)
    parser.add_argument("--out", required=True, type=Path)
    parser.add_argument("--window", type=int, default=5)
    parser.add_argument("--max-iter", type=int, default=300)
    parser.add_argument("--learning-rate", type=float, default=0.1)
    parser.add_argument("--max-leaf-nodes", type=int, default=31)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    from sklearn.ensemble import HistGradientBoostingClassifier

    from iso_mj.intent.dataset import load_dataset
    from iso_mj.models.gain_training import classification_metrics
    from iso_mj.provenance import provenance

    train, test = load_dataset(args.train), load_dataset(args.test)
    if train.intents != test.intents:
        raise SystemExit(f"intents differ: {train.intents} vs {test.intents}")
    x, y = windows(train, args.window)
    xt, yt = windows(test, args.window)
    start = time.perf_counter()
    clf = HistGradientBoostingClassifier(
        max_iter=args.max_iter, learning_rate=args.learning_rate, max_leaf_nodes=args.max_leaf_nodes,
        early_stopping=True, validation_fraction=0.1, n_iter_no_change=10, random_state=args.seed,
    ).fit(x, y)
    seconds = time.perf_counter() - start
    test_metrics = classification_metrics(yt, clf.predict(xt), train.intents)
    train_metrics = classification_metrics(y, clf.predict(x), train.intents)
    result = {
        "model": "sklearn HistGradientBoostingClassifier on 5-step observation windows",
        "test": test_metrics,
        "train": {k: train_metrics[k] for k in ("n", "accuracy", "macro_f1", "majority_rate")},
        "accuracy": test_metrics["accuracy"],
        "macro_f1": test_metrics["macro_f1"],
        "settings": {"window": args.window, "max_iter": args.max_iter, "iterations_run": int(clf.n_iter_),
                     "learning_rate": args.learning_rate, "max_leaf_nodes": args.max_leaf_nodes,
                     "early_stopping": "10% of the training samples, 10 iterations", "seed": args.seed,
                     "features": int(x.shape[1])},
        "data": {"train": args.train, "test": args.test, "world": train.meta.get("world"),
                 "train_samples": int(len(y)), "test_samples": int(len(yt))},
        "fit_seconds": round(seconds, 1),
        "provenance": provenance(),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "reference.json").write_text(json.dumps(result, indent=2))
    recall = ", ".join(f"{k} {v['recall']:.3f}" for k, v in test_metrics["per_class"].items())
    print(f"reference classifier on {args.test}: accuracy {test_metrics['accuracy']:.4f}, macro-F1 "
          f"{test_metrics['macro_f1']:.4f}, majority {test_metrics['majority_rate']:.4f}; recall {recall} "
          f"({int(clf.n_iter_)} iterations, {seconds:.0f} s)")


if __name__ == "__main__":
    main()
