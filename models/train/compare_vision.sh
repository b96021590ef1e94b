#!/usr/bin/env bash
# tract (as mial runs it) vs onnxruntime at 1 and 2 threads, on the same vision.onnx, in one run.
#   models/train/compare_vision.sh [BUNDLE] [RUNS]
# Needs the trainer's venv (models/train/requirements.txt) as $PYTHON or on PATH as python3.
set -euo pipefail
bundle=${1:-models/paper-score-120}
runs=${2:-200}
py=${PYTHON:-python3}
cargo build --release --quiet
tract_ms=$(./target/release/mial bench "$bundle" --runs "$runs" --json | "$py" -c 'import json,sys; print(json.load(sys.stdin)["vision_ms"]["p50"])')
echo "tract (mial bench, 1 thread): median ${tract_ms} ms"
"$py" models/train/time_onnxruntime.py "$bundle" --runs "$runs" --threads 1 2 --tract-ms "$tract_ms"
