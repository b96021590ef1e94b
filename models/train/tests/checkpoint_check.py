"""A run saved at step S and resumed trains the same weights, bit for bit, as the run that went
through without stopping; resumed with the trunk's last convolution in a group of its own at
the default epsilon (`--last-eps 1e-8`) it is the same again; resumed with a larger epsilon it
is not (so the comparison can fail). The resumed runs are given another --seed, so everything
the seed would draw has to come from the saved state.

    cd models/train && python tests/checkpoint_check.py LOCALIZATION_DATA RECORDING

LOCALIZATION_DATA is a `mial synth localization --split train` directory, RECORDING a
`mial record` one. Dropout and the scene shifts stay on: the saved state has to carry the
generators that draw them. Exits non-zero on any difference or on the mutation passing.
"""
from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from ddp_equivalence import weights


def train(module: str, args: list[str], out: Path) -> None:
    subprocess.run([sys.executable, "-m", module] + args + ["--out", str(out)], check=True,
                   stdout=subprocess.DEVNULL)


def worst(one: Path, two: Path) -> float:
    a, b = weights(one), weights(two)
    assert a.keys() == b.keys(), a.keys() ^ b.keys()
    return max(float(np.max(np.abs(a[k] - b[k]))) if a[k].size else 0.0 for k in a)


def check(module: str, args: list[str], d: Path) -> None:
    name = module.rsplit(".", 1)[1]
    state = d / f"{name}.pt"
    train(module, args, d / "through")
    train(module, args + ["--checkpoint", str(state), "--checkpoint-at", "5"], d / "saving")
    # Resumed under another seed: whatever the seed would draw (initial weights, batches, dropout
    # masks) must come from the saved state instead, or the weights differ.
    other = args + ["--seed", "4", "--resume", str(state)]
    train(module, other, d / "resumed")
    train(module, other + ["--last-eps", "1e-8"], d / "split")
    train(module, other + ["--last-eps", "1e-1"], d / "changed")
    for run in ("saving", "resumed", "split"):
        w = worst(d / "through", d / run)
        assert w == 0.0, f"{name}: {run} differs from the run without a stop by up to {w}"
    w = worst(d / "through", d / "changed")
    assert np.isfinite(w) and w > 0.0, f"{name}: a resumed run with --last-eps 1e-1 came out the same"
    print(f"{name}: saved at step 5 and resumed under another seed = the run without a stop, bit for bit "
          f"(also with the last conv split off); --last-eps 1e-1 differs by {w:.2e}")


def main() -> int:
    data, rec = Path(sys.argv[1]).resolve(), Path(sys.argv[2]).resolve()
    common = ["--steps", "10", "--batch", "8", "--threads", "1", "--seed", "3", "--no-keep-best", "--no-bf16"]
    with tempfile.TemporaryDirectory() as d:
        check("mial_train.train_localization", common + [
            "--method", "onehot", "--n-train", "64", "--data", str(data), "--shift-cells", "2",
            "--level-target", "-1", "--level-weight", "0.1", "--decay-last", "4"], Path(d))
        check("mial_train.train_imitation", common + [
            "--method", "score", "--data", str(rec), "--shift-cells", "2", "--shift-prob", "0.5",
            "--policy-first", "3", "--occlude", "4", "--occlude-prob", "0.5"], Path(d))
    return 0


if __name__ == "__main__":
    sys.exit(main())
