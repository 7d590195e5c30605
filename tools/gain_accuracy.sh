#!/usr/bin/env bash
# GAIN's intention accuracy on held-out episodes of each world (issue 5), as measured for
# results/gain_accuracy/: labelled data from the noisy heuristic (each action random with
# probability 0.3, so that every intent shows up), separate seeds for training and
# validation, Table 5 defaults (hidden 128, K = 4 heads, 3 layers), small batches so that
# a few thousand steps give enough updates per epoch.
#   bash tools/gain_accuracy.sh [OUT=results/gain_accuracy]
set -euo pipefail
out=${1:-results/gain_accuracy}
bin=${BIN:-.venv/bin}
data=$(mktemp -d)
run() {  # world agents train_episodes val_episodes epochs patience
  local world=$1 n=$2 train=$3 val=$4 epochs=$5 patience=$6
  "$bin/iso-mj" labels collect --scenario "$world" --agents "$n" --episodes "$train" --seed 100 --policy noisy:0.3 --out "$data/$world-train.npz"
  "$bin/iso-mj" labels collect --scenario "$world" --agents "$n" --episodes "$val" --seed 900 --policy noisy:0.3 --out "$data/$world-val.npz"
  mkdir -p "$out/$world"
  "$bin/iso-mj" labels stats "$data/$world-train.npz" --json > "$out/$world/labels_train.json"
  "$bin/iso-mj" gain train --data "$data/$world-train.npz" --val "$data/$world-val.npz" --out "$out/$world" \
    --epochs "$epochs" --patience "$patience" --batch 4 --lr 1e-3
  rm -f "$out/$world/gain.pt"  # the weights are not kept; metrics.json and confusion.png are
}
run navigation 4 24 8 150 15
run defense 8 80 25 12 4
run collection 6 10 3 12 4
