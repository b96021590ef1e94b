#!/usr/bin/env bash
# The whole Table I grid: renders the data with mial, trains the six methods at each
# training-set size, and exports one bundle per (method, N) into models/.
#   models/train/run_table1.sh [--background] [SIZES...]        (default: 4096 32 8)
# Each run is models/train/recipes/$RECIPE.toml (default table1) with --method, --n-train and
# the cell's own options below (cell_args: the ones each committed bundle was trained with);
# METHODS (default: all six) and JOBS (parallel runs, one thread each; default 2) narrow it.
# Each run's collapse diagnostics go to models/train/diag/loc-METHOD-nN.jsonl.
# Run from the repository root with the trainer's venv as $PYTHON (or python3 on PATH).
# --background detaches (nohup) and returns at once; follow models/train/table1.log.
set -euo pipefail
if [ "${1:-}" = "--background" ]; then
  shift
  nohup "$0" "$@" > models/train/table1.out 2>&1 &
  echo "grid running in the background (pid $!); progress: tail -f models/train/table1.log"
  exit 0
fi
sizes=${*:-4096 32 8}
py=${PYTHON:-python3}
data=${DATA:-target/table1-data}
recipe=${RECIPE:-table1}
jobs=${JOBS:-2}
cargo build --release --quiet
[ -f "$data/train/meta.json" ] || ./target/release/mial synth localization --split train --n 4096 --seed 1 --out "$data/train"
[ -f "$data/val/meta.json" ] || ./target/release/mial synth localization --split test --n 512 --seed 2 --out "$data/val"
data=$(realpath "$data")
# What the recipe cannot say per cell: fp32 where bf16 autocast hurt or was slower, the
# coordinate map's larger prior scale, and the longer schedules the N = 4096 cells need to
# converge (docs/experiments/table1.md, "Every N = 4096 row to convergence").
cell_args() {
  local method=$1 n=$2 args=""
  case $method in
    coord) args="--no-bf16 --prior-scale 30" ;;
    onehot) args="--no-bf16" ;;
  esac
  # The conv baseline at N = 8 and 32 trains on the whole set every step: drawn with
  # replacement, its regression head stayed on the labels' mean for a whole run on three seeds
  # in five at N = 8 and one in three at N = 32 (docs/experiments/table1.md, "The head's
  # plateau"); the other rows draw.
  if [ "$n" != 4096 ] && [ "$method" = conv ]; then args="$args --whole-small-set"; fi
  if [ "$n" = 4096 ]; then
    case $method in
      onehot) args="$args --steps 4500 --decay-last 1500" ;;
      coord) args="$args --steps 3000 --decay-last 1000" ;;
      fc | conv | softmax) args="--no-bf16 --steps 3000 --decay-last 1000" ;;
    esac
  fi
  echo "$args"
}
log=models/train/table1.log
mkdir -p models/train/diag
: > "$log"
for n in $sizes; do
  for method in ${METHODS:-score coord onehot softmax conv fc}; do
    while [ "$(jobs -rp | wc -l)" -ge "$jobs" ]; do wait -n; done
    (cd models/train && "$py" -m mial_train.train_localization --recipe "recipes/$recipe.toml" \
        --method "$method" --n-train "$n" $(cell_args "$method" "$n") --data "$data/train" --val "$data/val" \
        --diag "diag/loc-$method-n$n.jsonl" --out "../loc-$method-n$n") 2>&1 \
      | grep --line-buffered -v -i -e warning -e "^ " -e "Consider using" | tee -a "$log" &
  done
done
wait
echo "grid done" | tee -a "$log"
