"""Time a bundle's vision.onnx in onnxruntime, to compare with tract on the same machine.

    python models/train/time_onnxruntime.py models/paper-score-120 [--threads 1 2] [--runs 200]

Prints the median and p90 milliseconds per run for each thread count, and, when
`--tract-ms` is given (mial's median for the same graph, from `cargo bench --bench inference`
or `mial infer --json`), the tract/onnxruntime ratio.
"""
from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort


def time_session(path: Path, x: np.ndarray, threads: int, runs: int) -> list[float]:
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    for _ in range(10):
        sess.run(None, {"x": x})
    out = []
    for _ in range(runs):
        t = time.perf_counter()
        sess.run(None, {"x": x})
        out.append((time.perf_counter() - t) * 1e3)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bundle", type=Path)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--tract-ms", type=float, help="tract's median for the same graph, to print the ratio")
    ap.add_argument("--medians", action="store_true", help="print only the medians, one per thread count")
    ap.add_argument("--graph", default="vision.onnx", help="graph file in the bundle (vision-int8.onnx: the int8 one)")
    a = ap.parse_args()
    x = np.load(a.bundle / "golden" / "00" / "x.npy")
    for threads in a.threads:
        ms = sorted(time_session(a.bundle / a.graph, x, threads, a.runs))
        med, p90 = statistics.median(ms), ms[int(0.9 * len(ms))]
        if a.medians:
            print(f"{med:.3f}", end=" " if threads != a.threads[-1] else "\n")
            continue
        line = f"onnxruntime {ort.__version__} threads={threads}: median {med:.2f} ms, p90 {p90:.2f} ms"
        if a.tract_ms:
            line += f", tract/onnxruntime = {a.tract_ms / med:.2f}"
        print(line)


if __name__ == "__main__":
    main()
