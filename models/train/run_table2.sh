#!/usr/bin/env bash
# Table II end to end: records the demonstrations with mial's scripted expert (15 reach,
# 15 push, 10 pick-and-place, as in the paper), trains the proposed network and the FC
# baseline on each, exports one bundle per (task, method) into models/, then evaluates
# each bundle with 40 closed-loop rollouts on layouts the demonstrations never saw. The two
# methods of a task train side by side (one thread each: two cores).
#   models/train/run_table2.sh [--background] [FC_STEPS]
# Run from the repository root with the trainer's venv as $PYTHON (or python3 on PATH).
# --background detaches (nohup) and returns at once; follow models/train/table2.log.
set -euo pipefail
if [ "${1:-}" = "--background" ]; then
  shift
  nohup "$0" "$@" > models/train/table2.out 2>&1 &
  echo "Table II running in the background (pid $!); progress: tail -f models/train/table2.log"
  exit 0
fi
steps=${1:-1500}  # FC steps; the score runs use the steps of their recipe
py=${PYTHON:-python3}
demos=${DEMOS:-target/table2-demos}
cargo build --release --quiet
log=models/train/table2.log
: > "$log"
declare -A count=([reach]=15 [push]=15 [pick-place]=10)
# These bundles (the privileged f loss) were trained on reach demonstrations whose expert
# lowers only once centred: --descend-within 0 (push and pick-and-place ignore it).
for task in reach push pick-place; do
  ./target/release/mial record --task "$task" --episodes "${count[$task]}" --seed 0 --descend-within 0 \
    --out "$demos/$task" | tee -a "$log"
  # Held out, for the trainer's report only: the layouts the evaluation below runs on.
  ./target/release/mial record --task "$task" --episodes 20 --seed 1000 --descend-within 0 \
    --out "$demos/$task-val" | tee -a "$log"
done
demos=$(realpath "$demos")
# The recipes of the committed bundles (docs/experiments/table2.md): models/train/recipes/
# il-score-TASK.toml and il-fc.toml.
for task in reach push pick-place; do
  for method in score fc; do
    if [ "$method" = score ]; then r="recipes/il-score-$task.toml"; else r="recipes/il-fc.toml --steps $steps"; fi
    # shellcheck disable=SC2086
    (cd models/train && "$py" -m mial_train.train_imitation --recipe $r --data "$demos/$task" \
        --val "$demos/$task-val" --out "../il-$task-$method") 2>&1 \
      | grep --line-buffered -v -i warning | tee -a "$log" &
  done
  wait
done
: > models/train/table2-eval.jsonl
for task in reach push pick-place; do
  for method in score fc; do
    ./target/release/mial eval rollout --task "$task" --bundle "models/il-$task-$method" --episodes 40 \
        --seed 1000 --json > "models/train/table2-eval-$task-$method.json" &
  done
  wait
  cat models/train/table2-eval-"$task"-{score,fc}.json >> models/train/table2-eval.jsonl
  rm models/train/table2-eval-"$task"-{score,fc}.json
done
echo "Table II done" | tee -a "$log"
