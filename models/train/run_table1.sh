#!/usr/bin/env bash
# The whole Table I grid: renders the data with mial, trains the six methods at each
# training-set size, and exports one bundle per (method, N) into models/.
#   models/train/run_table1.sh [STEPS]        (log: models/train/table1.log)
# Run from the repository root with the trainer's venv as $PYTHON (or python3 on PATH).
set -euo pipefail
steps=${1:-600}
py=${PYTHON:-python3}
data=${DATA:-target/table1-data}
cargo build --release --quiet
./target/release/mial synth localization --split train --n 4096 --seed 1 --out "$data/train"
./target/release/mial synth localization --split test --n 512 --seed 2 --out "$data/val"
log=models/train/table1.log
root=$(pwd)
: > "$log"
for n in 32 4096 8; do
  for method in score coord onehot softmax conv fc; do
    (cd models/train && "$py" -m mial_train.train_localization --method "$method" --n-train "$n" \
        --data "$(realpath "$data")/train" --val "$(realpath "$data")/val" --steps "$steps" --out "../loc-$method-n$n") 2>&1 \
      | grep --line-buffered -v -i warning | tee -a "$log"
  done
done
echo "grid done" | tee -a "$log"
