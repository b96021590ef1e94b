#!/usr/bin/env bash
# tract as mial runs it (with and without mial's fused ELU) against onnxruntime at 1 and 2
# threads, on the same vision.onnx, in interleaved rounds of one run.
#   models/train/compare_vision.sh [BUNDLE] [RUNS] [ROUNDS]
# Needs the trainer's venv (models/train/requirements.txt) as $PYTHON or on PATH as python3.
# With MIAL_MULTITHREAD_BIN set to a mial built with `--features multithread`, tract at two
# threads (MIAL_THREADS=2) is a row too, and the tract/ort_2t ratio uses it (else tract at one).
# A bundle with an int8 graph ([int8], python -m mial_train.quantize) adds tract and onnxruntime
# running it (mial bench --precision int8; onnxruntime with its integer kernels, at 1 thread).
# Prints one row per engine (median of the rounds' medians) and ends with the line
#   ratio tract/ort_1t=R1 tract/ort_2t=R2
set -euo pipefail
bundle=${1:-models/paper-score-120}
runs=${2:-100}
rounds=${3:-5}
py=${PYTHON:-python3}
cargo build --release --quiet
bench() { local bin=$1; shift; "$bin" bench "$bundle" --runs "$runs" --json "$@" | "$py" -c 'import json,sys; print(json.load(sys.stdin)["vision_ms"]["p50"])'; }
# A discarded first run: the first process after a quiet spell runs slow on shared hosts.
bench ./target/release/mial > /dev/null
declare -a fused plain churn two ort1 ort2 q8 ortq8
int8=false
if [[ -f "$bundle/vision-int8.onnx" ]]; then int8=true; fi
for r in $(seq "$rounds"); do
  fused+=("$(bench ./target/release/mial)")
  plain+=("$(MIAL_FUSED_ELU=0 bench ./target/release/mial)")
  churn+=("$(MIAL_KEEP_HEAP=0 bench ./target/release/mial)")
  if [[ -n "${MIAL_MULTITHREAD_BIN:-}" ]]; then two+=("$(MIAL_THREADS=2 bench "$MIAL_MULTITHREAD_BIN")"); fi
  read -r o1 o2 < <("$py" models/train/time_onnxruntime.py "$bundle" --runs "$runs" --threads 1 2 --medians)
  ort1+=("$o1"); ort2+=("$o2")
  if $int8; then
    q8+=("$(bench ./target/release/mial --precision int8)")
    ortq8+=("$("$py" models/train/time_onnxruntime.py "$bundle" --graph vision-int8.onnx --runs "$runs" --threads 1 --medians)")
  fi
  echo "round $r/$rounds: tract ${fused[-1]} ms, tract unfused ${plain[-1]} ms, ort ${o1} / ${o2} ms${q8:+, tract int8 ${q8[-1]} ms, ort int8 ${ortq8[-1]} ms}" >&2
done
med() { printf '%s\n' "$@" | sort -g | awk '{a[NR]=$1} END {print (NR % 2) ? a[(NR+1)/2] : (a[NR/2] + a[NR/2+1]) / 2}'; }
ratio() { "$py" -c "print(f'{$1 / $2:.2f}')"; }
f=$(med "${fused[@]}"); p=$(med "${plain[@]}"); c=$(med "${churn[@]}"); o1=$(med "${ort1[@]}"); o2=$(med "${ort2[@]}")
echo "median of $rounds interleaved rounds of $runs runs, $bundle:"
echo "tract, 1 thread, fused ELU (mial's default): $f ms"
echo "tract, 1 thread, tract's Elu expansion (MIAL_FUSED_ELU=0): $p ms, unfused/fused = $(ratio "$p" "$f")"
echo "tract, 1 thread, glibc's default heap (MIAL_KEEP_HEAP=0): $c ms, default-heap/kept = $(ratio "$c" "$f")"
t2=$f
if [[ -n "${MIAL_MULTITHREAD_BIN:-}" ]]; then
  t2=$(med "${two[@]}")
  echo "tract, 2 threads (MIAL_THREADS=2, multithread build): $t2 ms"
fi
echo "onnxruntime, 1 / 2 threads: $o1 / $o2 ms"
if $int8; then
  q=$(med "${q8[@]}"); oq=$(med "${ortq8[@]}")
  echo "tract, 1 thread, int8 graph (--precision int8): $q ms, int8/f32 = $(ratio "$q" "$f")"
  echo "onnxruntime int8 graph, 1 thread: $oq ms, int8/f32 = $(ratio "$oq" "$o1"); tract int8/ort int8 = $(ratio "$q" "$oq")"
fi
echo "ratio tract/ort_1t=$(ratio "$f" "$o1") tract/ort_2t=$(ratio "$t2" "$o2")"
