"""Where a Table I bundle fails: each miss of a test set sorted by where the target and the
predicted position lie (docs/experiments/table1.md, "Why one-hot and the coordinate map stop
short").

    python models/train/table1_failures.py models/loc-onehot-n4096 [--n 1024] [--seed 1000]

Renders the test scenes with `mial synth localization --split test` (the same scenes `mial
eval localization --seed S` scores), runs vision.onnx and localize.onnx with onnxruntime (an
outside reference, not mial's kernel) and counts a match as the paper does: both axes within
8 px of the first apple in raster order. Misses are split by the quadrant of the target and of
the prediction; the training scenes never put an apple in the bottom-right quadrant, so a
learnt per-cell table (one-hot) keeps its initial value there. For a one-hot bundle the table's
value under the target and under the prediction is printed too. Each miss is also named by the
object it marked (the sprite whose centre lies within 8 px of the prediction on both axes, from
`objects.npy`: another apple, a distractor by kind, or nothing), and with `--train DATA` the
bundle's training scenes' distractors are counted by kind and by whether they lie before their
scene's label in raster order: under a score map only those are ever pushed down by the
position loss, since the ramp already prefers the label to everything after it.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import tempfile
import tomllib
from collections import Counter
from pathlib import Path

import numpy as np

from onnx_bundle import locate, preprocess, sessions

QUADRANTS = ["top-left", "top-right", "bottom-left", "bottom-right (never trained)"]


def quadrant(xy: np.ndarray, size: int) -> np.ndarray:
    """0 top-left, 1 top-right, 2 bottom-left, 3 bottom-right, of pixel positions [N, 2]."""
    half = size / 2
    return (xy[:, 0] >= half).astype(int) + 2 * (xy[:, 1] >= half).astype(int)


def cell_rc(xy: np.ndarray, size: int, h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """The feature-map row and column of pixel positions [N, 2]."""
    return (np.clip((xy[:, 1] * h / size).astype(int), 0, h - 1),
            np.clip((xy[:, 0] * w / size).astype(int), 0, w - 1))


def col_order(table: np.ndarray, size: int, sprite: int) -> None:
    """Prints the table's column profile (each row less its mean, averaged over rows: for the
    row / column form exactly the learnt column weights) and how many of the column pairs the
    raster order ranks are out of order. Only pairs at least a sprite apart can hold two apples
    in one cell row, so only those are counted; the columns are those a centre can fall in."""
    h, w = table.shape
    prof = (table - table.mean(axis=1, keepdims=True)).mean(axis=0)
    lo, hi = int((sprite / 2) * w / size), int((size - sprite / 2) * w / size)
    gap = int(np.ceil(sprite * w / size))
    pairs = [(c, d) for c in range(lo, hi + 1) for d in range(c + gap, hi + 1)]
    bad = [(c, d) for c, d in pairs if prof[c] <= prof[d]]
    print("column profile: " + " ".join(f"{v:.1f}" for v in prof))
    print(f"column pairs ({gap}+ apart, columns {lo}-{hi}) out of raster order: {len(bad)} of {len(pairs)}"
          + (f", e.g. {bad[:6]}" if bad else ""))


def list_misses(table: np.ndarray, target: np.ndarray, pred: np.ndarray, index: np.ndarray, size: int) -> None:
    """The row profile (each column less its mean, averaged over columns: the learnt row weights
    of the row / column form) and its steps, then one line per miss: why a miss happened is read
    from which row and column its prediction fell in against the target's."""
    h, w = table.shape
    prof = (table - table.mean(axis=0, keepdims=True)).mean(axis=1)
    print("row profile: " + " ".join(f"{v:.1f}" for v in prof))
    print("row steps (row r less row r + 1): " + " ".join(f"{v:.1f}" for v in -np.diff(prof)))
    (tr, tc), (pr, pc) = cell_rc(target, size, h, w), cell_rc(pred, size, h, w)
    for i in range(len(index)):
        print(f"scene {index[i]}: target ({target[i, 0]:.0f}, {target[i, 1]:.0f}) px, cell ({tr[i]}, {tc[i]}) "
              f"{table[tr[i], tc[i]]:.1f}; prediction ({pred[i, 0]:.1f}, {pred[i, 1]:.1f}) px, cell ({pr[i]}, {pc[i]}) "
              f"{table[pr[i], pc[i]]:.1f}")


def marked(objects: np.ndarray, pred: np.ndarray, label: np.ndarray, kinds: list[str]) -> Counter:
    """For each miss, what its prediction sits on: `another apple`, a distractor's kind, or
    `nothing` (no sprite centre within 8 px on both axes; the mass split between objects)."""
    out: Counter = Counter()
    for rows, p, t in zip(objects, pred, label):
        rows = rows[rows[:, 0] >= 0]
        near = rows[(np.abs(rows[:, 1:] - p) < 8).all(axis=1) & ~(np.abs(rows[:, 1:] - t) < 1e-3).all(axis=1)]
        if len(near) == 0:
            out["nothing"] += 1
        else:
            k = int(near[np.argmin(np.abs(near[:, 1:] - p).max(axis=1)), 0])
            out["another apple" if k == 0 else kinds[k]] += 1
    return out


def train_distractors(data: Path, n: int, grid: int, size: int, kinds: list[str]) -> None:
    """The first `n` training scenes' distractors by kind: how many, and how many lie before
    their scene's label in raster order (the only ones the score map's position loss sees)."""
    objects, labels = np.load(data / "objects.npy")[:n], np.load(data / "labels.npy")[:n]

    def rank(xy: np.ndarray) -> np.ndarray:
        row, col = cell_rc(xy, size, grid, grid)
        return row * grid + col

    seen: Counter = Counter()
    before: Counter = Counter()
    for rows, t in zip(objects, labels):
        rows = rows[rows[:, 0] > 0]
        for k, r in zip(rows[:, 0], rank(rows[:, 1:]) < rank(t[None])[0]):
            seen[kinds[int(k)]] += 1
            before[kinds[int(k)]] += bool(r)
    print(f"training scenes 0-{n - 1}: distractors (before the label in raster order) "
          + ", ".join(f"{k} {seen[k]} ({before[k]})" for k in kinds[1:]))


def predict(bundle: Path, images: np.ndarray) -> np.ndarray:
    """f in pixels for every image, through the bundle's two ONNX graphs."""
    vision, loc = sessions(bundle, "vision", "localize")
    x = preprocess(bundle, images)
    out = np.empty((len(images), 2), np.float32)
    for i in range(len(images)):
        out[i] = locate(vision, loc, x[i:i + 1])[0]
    return out * images.shape[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bundle", type=Path)
    ap.add_argument("--n", type=int, default=1024)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--mial", default="./target/release/mial")
    ap.add_argument("--train", type=Path, help="training scenes (mial synth --split train) to count the "
                    "bundle's own training distractors in (its manifest's n_train scenes)")
    ap.add_argument("--list", action="store_true",
                    help="also print the table's row profile and every miss (target and prediction, their cells "
                         "and the table's value there)")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([a.mial, "synth", "localization", "--split", "test", "--n", str(a.n),
                        "--seed", str(a.seed), "--out", tmp], check=True, capture_output=True)
        images, labels = np.load(f"{tmp}/images.npy"), np.load(f"{tmp}/labels.npy")
        objects, meta = np.load(f"{tmp}/objects.npy"), json.loads(Path(f"{tmp}/meta.json").read_text())
    size = images.shape[1]
    pred = predict(a.bundle, images)
    miss = ~(np.abs(pred - labels) < 8).all(axis=1)
    print(f"{a.bundle.name}: {a.n} scenes (seed {a.seed}), accuracy {100 * (1 - miss.mean()):.2f} %, "
          f"{miss.sum()} misses")
    qt, qp = quadrant(labels, size), quadrant(pred, size)
    print("| target in | scenes | misses | misses predicting the bottom-right |")
    print("|---|---|---|---|")
    for q, name in enumerate(QUADRANTS):
        sel = qt == q
        print(f"| {name} | {sel.sum()} | {(miss & sel).sum()} | {(miss & sel & (qp == 3)).sum()} |")
    kinds = meta["kinds"]
    print("misses by what they marked: " + ", ".join(
        f"{k} {v}" for k, v in marked(objects[miss], pred[miss], labels[miss], kinds).most_common()))
    manifest = tomllib.loads((a.bundle / "manifest.toml").read_text())
    if a.train is not None:
        train_distractors(a.train, int(manifest.get("source", {}).get("n_train", 8)), meta["grid"], size, kinds)
    loc = manifest["localization"]
    if "table" in loc:
        h, w = loc["height"], loc["width"]
        table = np.array(loc["table"]).reshape(h, w)
        cell = lambda xy: table[cell_rc(xy, size, h, w)]  # noqa: E731
        t, p = cell(labels[miss]), cell(pred[miss])
        print(f"one-hot table at the target / at the prediction over the misses: median {np.median(t):.1f} / "
              f"{np.median(p):.1f}; the prediction's cell scores higher in {(p > t).sum()} of {miss.sum()}")
        same_row = cell_rc(pred[miss], size, h, w)[0] == cell_rc(labels[miss], size, h, w)[0]
        right = pred[miss][:, 0] > labels[miss][:, 0]
        print(f"misses predicting the target's own cell row, to its right (a later apple of that row shared "
              f"the mass): {(same_row & right).sum()} of {miss.sum()}")
        col_order(table, size, manifest.get("source", {}).get("sprite", 12))
        if a.list:
            list_misses(table, labels[miss], pred[miss], np.flatnonzero(miss), size)
        print(f"table over the bottom-right quadrant: {table[h // 2:, w // 2:].min():.2f} .. "
              f"{table[h // 2:, w // 2:].max():.2f}; bottom-left: {table[h // 2:, :w // 2].min():.1f} .. "
              f"{table[h // 2:, :w // 2].max():.1f}")


if __name__ == "__main__":
    main()
