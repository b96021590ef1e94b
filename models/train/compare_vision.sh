#!/usr/bin/env bash
# tract (as mial runs it) vs onnxruntime at 1 and 2 threads, on the same vision.onnx, in one run.
#   models/train/compare_vision.sh [BUNDLE] [RUNS]
# Needs the trainer's venv (models/train/requirements.txt) as $PYTHON or on PATH as python3.
# With MIAL_MULTITHREAD_BIN set to a mial built with `--features multithread`, tract at two
# threads (MIAL_THREADS=2) is timed in the same run too.
set -euo pipefail
bundle=${1:-models/paper-score-120}
runs=${2:-200}
py=${PYTHON:-python3}
cargo build --release --quiet
median() { "$py" -c 'import json,sys; print(json.load(sys.stdin)["vision_ms"]["p50"])'; }
# A discarded first run: on these shared hosts the first process after a quiet spell runs slow.
./target/release/mial bench "$bundle" --runs "$runs" --json > /dev/null
tract_ms=$(./target/release/mial bench "$bundle" --runs "$runs" --json | median)
echo "tract (mial bench, 1 thread): median ${tract_ms} ms"
# The same binary as before the heap change (src/heap.rs): freed activations go back to the
# system each frame, as glibc does by default.
churn_ms=$(MIAL_KEEP_HEAP=0 ./target/release/mial bench "$bundle" --runs "$runs" --json | median)
echo "tract, MIAL_KEEP_HEAP=0 (glibc's default): median ${churn_ms} ms, kept/default heap = $("$py" -c "print(f'{$churn_ms/$tract_ms:.2f}')")"
if [[ -n "${MIAL_MULTITHREAD_BIN:-}" ]]; then
  tract2_ms=$(MIAL_THREADS=2 "$MIAL_MULTITHREAD_BIN" bench "$bundle" --runs "$runs" --json | median)
  echo "tract (MIAL_THREADS=2): median ${tract2_ms} ms, 1-thread/2-thread = $("$py" -c "print(f'{$tract_ms/$tract2_ms:.2f}')")"
fi
"$py" models/train/time_onnxruntime.py "$bundle" --runs "$runs" --threads 1 2 --tract-ms "$tract_ms"
if [[ -n "${MIAL_MULTITHREAD_BIN:-}" ]]; then
  "$py" models/train/time_onnxruntime.py "$bundle" --runs "$runs" --threads 2 --tract-ms "$tract2_ms" | sed 's/^/tract at 2 threads vs /'
fi
