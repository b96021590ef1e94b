#!/usr/bin/env bash
# The whole Table I grid: renders the data with mial, trains the six methods at each
# training-set size, and exports one bundle per (method, N) into models/.
#   models/train/run_table1.sh [--background] [STEPS] [SIZES...]
# Run from the repository root with the trainer's venv as $PYTHON (or python3 on PATH).
# --background detaches (nohup) and returns at once; follow models/train/table1.log.
set -euo pipefail
if [ "${1:-}" = "--background" ]; then
  shift
  nohup "$0" "$@" > models/train/table1.out 2>&1 &
  echo "grid running in the background (pid $!); progress: tail -f models/train/table1.log"
  exit 0
fi
steps=${1:-600}
shift || true
sizes=${*:-32 4096 8}
py=${PYTHON:-python3}
data=${DATA:-target/table1-data}
cargo build --release --quiet
./target/release/mial synth localization --split train --n 4096 --seed 1 --out "$data/train"
./target/release/mial synth localization --split test --n 512 --seed 2 --out "$data/val"
data=$(realpath "$data")
log=models/train/table1.log
: > "$log"
for n in $sizes; do
  for method in score coord onehot softmax conv fc; do
    (cd models/train && "$py" -m mial_train.train_localization --method "$method" --n-train "$n" \
        --data "$data/train" --val "$data/val" --steps "$steps" --out "../loc-$method-n$n") 2>&1 \
      | grep --line-buffered -v -i warning | tee -a "$log"
  done
done
echo "grid done" | tee -a "$log"
