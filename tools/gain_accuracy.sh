#!/usr/bin/env bash
# GAIN's intention accuracy on held-out episodes of each world (issue 12), as measured for
# results/gain_accuracy/<world>/:
#   - labelled data from the data-gathering mix (`--policy mix`, iso_mj.intent.gathering:
#     waits, yields, detours, support, hold over the heuristic) so that every intention
#     has a share of 10% or more (collection: noisy:0.3, which has that already);
#     training seeds 100.., test seeds 900.. (never seen);
#   - labels_train.json / labels_test.json: `iso-mj labels stats` (Table 2 for our data);
#   - metrics.json: GAIN (Table 5 defaults: hidden 128, K = 4 heads, 3 layers) trained on
#     80% of the training episodes with weight decay, dropout, label smoothing and input
#     noise, its epoch chosen by validation accuracy on the other 20% (early stopping),
#     under a time budget; held-out figures ("test") on the test file;
#   - reference.json: tools/gain_reference_classifier.py (gradient boosting on 5-step
#     observation windows) on the same training file, measured on the same test file;
#   - summary.json / summary.md: accuracy, majority rate, macro-F1 and per-class recall of
#     both, and the label distribution beside the paper's Table 2.
# Every JSON carries iso_mj.provenance.provenance().
#   bash tools/gain_accuracy.sh [OUT=results/gain_accuracy]
#   WORLDS="navigation" SECONDS_BUDGET=480 bash tools/gain_accuracy.sh
set -euo pipefail
out=${1:-results/gain_accuracy}
bin=${BIN:-.venv/bin}
data=${DATA:-$(mktemp -d)}
worlds=${WORLDS:-"navigation defense collection"}
budget=${SECONDS_BUDGET:-480}
export OMP_NUM_THREADS=1
run() {  # world agents train_episodes test_episodes policy
  local world=$1 n=$2 train=$3 test=$4 policy=$5
  mkdir -p "$out/$world"
  [ -f "$data/$world-train.npz" ] || "$bin/iso-mj" labels collect --scenario "$world" --agents "$n" --episodes "$train" --seed 100 --policy "$policy" --out "$data/$world-train.npz"
  [ -f "$data/$world-test.npz" ] || "$bin/iso-mj" labels collect --scenario "$world" --agents "$n" --episodes "$test" --seed 900 --policy "$policy" --out "$data/$world-test.npz"
  "$bin/iso-mj" labels stats "$data/$world-train.npz" --json > "$out/$world/labels_train.json"
  "$bin/iso-mj" labels stats "$data/$world-test.npz" --json > "$out/$world/labels_test.json"
  "$bin/python" - "$data/$world-train.npz" "$data/$world-test.npz" "$out/$world" "$budget" <<'EOF'
import sys, torch
torch.set_num_threads(1)
from iso_mj.models.gain import GAINConfig
from iso_mj.models.gain_training import train_gain
train, test, out, budget = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
res = train_gain(train, out, GAINConfig(), test_path=test, epochs=200, batch=16, lr=1e-3, patience=8,
                 select="accuracy", weight_decay=0.01, dropout=0.1, label_smoothing=0.05, obs_noise=0.02,
                 max_seconds=budget, progress=False)
t = res["test"]
print(f"GAIN {out}: test accuracy {t['accuracy']:.4f}, macro-F1 {t['macro_f1']:.4f}, majority {t['majority_rate']:.4f}, "
      f"best epoch {res['best_epoch']}, {res['stopped']}")
EOF
  rm -f "$out/$world/gain.pt"  # the weights are not kept; metrics.json and confusion.png are
  "$bin/python" tools/gain_reference_classifier.py --train "$data/$world-train.npz" --test "$data/$world-test.npz" --out "$out/$world"
  "$bin/python" - "$out/$world" <<'EOF'
import json, sys
from pathlib import Path
from iso_mj.provenance import provenance
d = Path(sys.argv[1])
TABLE2 = {  # the paper's Table 2 distribution (shares)
    "navigation": {"Navigate": 0.42, "Avoid": 0.28, "Wait": 0.18, "Replan": 0.12},
    "collection": {"Collect": 0.35, "Transport": 0.25, "Cooperate": 0.24, "Explore": 0.16},
    "defense": {"Intercept": 0.22, "Patrol": 0.28, "Support": 0.20, "Retreat": 0.15, "Hold": 0.15},
}
labels = json.loads((d / "labels_train.json").read_text())
gain = json.loads((d / "metrics.json").read_text())["test"]
ref = json.loads((d / "reference.json").read_text())["test"]
world = labels["world"]
dist = {k: v["share"] for k, v in labels["class_distribution"].items()}
summary = {
    "world": world, "policy": labels["policy"], "train_labels": labels["total_labels"], "test_labels": gain["n"],
    "label_share_train": dist, "label_share_paper_table2": TABLE2.get(world),
    "min_share": min(dist.values()),
    "gain": {k: gain[k] for k in ("accuracy", "majority_rate", "macro_f1")} | {"recall": {k: v["recall"] for k, v in gain["per_class"].items()}},
    "reference": {k: ref[k] for k in ("accuracy", "majority_rate", "macro_f1")} | {"recall": {k: v["recall"] for k, v in ref["per_class"].items()}},
    "gain_beats_reference": gain["accuracy"] > ref["accuracy"],
    "provenance": provenance(),
}
(d / "summary.json").write_text(json.dumps(summary, indent=2))
rows = [f"# GAIN accuracy: {world}", "", f"Held-out test episodes (seeds 900..), {gain['n']} labels; policy `{labels['policy']}`.", "",
        "| | accuracy | majority rate | macro-F1 | " + " | ".join(f"recall {k}" for k in gain["per_class"]) + " |",
        "|---|---|---|---|" + "---|" * len(gain["per_class"])]
for name, m in (("GAIN", gain), ("reference (gradient boosting, 5-step windows)", ref)):
    rows.append(f"| {name} | {m['accuracy']:.3f} | {m['majority_rate']:.3f} | {m['macro_f1']:.3f} | "
                + " | ".join(f"{v['recall']:.3f}" for v in m["per_class"].values()) + " |")
rows += ["", "| intention | share (train) | paper Table 2 |", "|---|---|---|"]
for k, v in dist.items():
    p = (TABLE2.get(world) or {}).get(k)
    rows.append(f"| {k} | {v:.3f} | {'-' if p is None else f'{p:.2f}'} |")
(d / "summary.md").write_text("\n".join(rows) + "\n")
print("\n".join(rows))
EOF
}
for w in $worlds; do
  case $w in
    navigation) run navigation 4 80 25 mix ;;
    defense) run defense 8 160 50 mix ;;
    collection) run collection 6 12 4 noisy:0.3 ;;  # its noisy data has every share >= 14% already
  esac
done
