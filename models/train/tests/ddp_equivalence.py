"""Two processes under torchrun (gloo, DistributedDataParallel) train the same weights as one
process at the same global batch, for both trainers, on options and on the committed recipes
(Table I's, Table II's reach); and the imitation trainer's --score-gate at 0 is its plain
warm-up, bit for bit.

    cd models/train && python tests/ddp_equivalence.py LOCALIZATION_DATA RECORDING

LOCALIZATION_DATA is a `mial synth localization --split train` directory, RECORDING a
`mial record` one. Dropout is off: its masks are drawn per process, so with it the two runs
differ by design. Exits non-zero when any weight differs by more than float summation order
explains.
"""
from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import onnx
from onnx import numpy_helper


def weights(bundle: Path) -> dict[str, np.ndarray]:
    out = {}
    for graph in sorted(bundle.glob("*.onnx")):
        for t in onnx.load(str(graph)).graph.initializer:
            out[f"{graph.name}:{t.name}"] = numpy_helper.to_array(t)
    return out


def compare(one: Path, two: Path, what: str) -> None:
    a, b = weights(one), weights(two)
    assert a.keys() == b.keys(), (what, a.keys() ^ b.keys())
    worst = max(float(np.max(np.abs(a[k] - b[k]))) if a[k].size else 0.0 for k in a)
    assert np.isfinite(worst) and worst < 1e-4, f"{what}: weights differ by up to {worst}"
    print(f"{what}: 1 process and 2 processes agree to {worst:.2e} over {len(a)} tensors")


def train(module: str, args: list[str], out: Path, procs: int) -> None:
    cmd = [sys.executable, "-m", "torch.distributed.run", f"--nproc_per_node={procs}", "--master_port=29531",
           "-m", module] if procs > 1 else [sys.executable, "-m", module]
    subprocess.run(cmd + args + ["--out", str(out)], check=True, stdout=subprocess.DEVNULL)


def main() -> int:
    data, rec = Path(sys.argv[1]).resolve(), Path(sys.argv[2]).resolve()
    # fp32: under bf16 the two runs round differently (4 vs 8 images per convolution) and Adam
    # turns those roundings into lr-sized steps on near-zero gradients.
    common = ["--steps", "8", "--batch", "8", "--threads", "1", "--seed", "5", "--no-keep-best", "--no-bf16"]
    jobs = [
        ("mial_train.train_localization", ["--method", "score", "--n-train", "64", "--data", str(data),
                                           "--dropout", "0", "--live-weight", "1", "--shift-cells", "2"]),
        ("mial_train.train_imitation", ["--method", "score", "--data", str(rec), "--shift-cells", "2",
                                        "--shift-prob", "0.5", "--aux-f", "1", "--dropout", "0",
                                        "--table-shift-cells", "2", "--entropy-floor", "0.1", "--policy-first", "3",
                                        "--lr-policy-e2e", "3e-3", "--score-warmup", "2", "6", "--score-gate", "0.005",
                                        "--anneal-steps", "6", "--occlude", "4", "--occlude-prob", "0.5"]),
        # The committed recipes as they are, but for the run's length and dropout.
        ("mial_train.train_localization", ["--recipe", "recipes/table1.toml", "--method", "score", "--n-train", "64",
                                           "--data", str(data), "--dropout", "0"]),
        ("mial_train.train_imitation", ["--recipe", "recipes/il-paper-score-reach.toml", "--data", str(rec),
                                        "--dropout", "0", "--policy-steps", "4", "--policy-first", "2",
                                        "--trunk-warmup", "2", "--score-warmup", "2", "6", "--anneal-steps", "6",
                                        "--occlude-at-f-from", "3"]),
    ]
    with tempfile.TemporaryDirectory() as d:
        for i, (module, args) in enumerate(jobs):
            one, two = Path(d) / f"{module}-{i}-1", Path(d) / f"{module}-{i}-2"
            train(module, args + common, one, 1)
            train(module, args + common, two, 2)
            compare(one, two, module + (f" under {args[1]}" if args[0] == "--recipe" else ""))
        # --score-gate 0 never holds the warm-up's clock: the run is the ungated one, bit for bit
        # (the gate's bookkeeping adds no draw from the random stream and no term to the loss).
        args = [x for x in jobs[1][1] if x not in ("--score-gate", "0.005")] + common
        plain, gated = Path(d) / "plain", Path(d) / "gate0"
        train(jobs[1][0], args, plain, 1)
        train(jobs[1][0], args + ["--score-gate", "0"], gated, 1)
        a, b = weights(plain), weights(gated)
        assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a), "--score-gate 0 changed the run"
        print(f"--score-gate 0: the ungated run's weights exactly, over {len(a)} tensors")
    return 0


if __name__ == "__main__":
    sys.exit(main())
