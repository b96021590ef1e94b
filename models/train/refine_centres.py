"""Where the refinement's window should sit: the paper's f, f refined around its own cell and f
refined around the first softmax's most probable cell, side by side on recorded frames
(docs/experiments/table2.md, "The window on the most probable cell").

    python models/train/refine_centres.py BUNDLE DEMOS [--all-frames] [--radius 2] [--weight 3]

BUNDLE is a score-map bundle (its vision.onnx under onnxruntime gives g; the first softmax is
recomputed here from the manifest's weights and score weight, and checked against its
localize.onnx when the bundle refines around f). DEMOS is a `mial record` directory; the first
frame of each episode (the arm at its start) unless --all-frames. For each f: the share of
frames beyond 0.1 of the image from the target (on another instance or between two) and the
share beyond 0.04 (15 mm on the task camera) once the median offset over all frames is taken
off (the policy absorbs a constant offset), over all frames and over the layouts where another
instance lies within one map row of the target (meta.json `rivals_within_a_row`).
"""
from __future__ import annotations

import argparse
import json
import tomllib
from pathlib import Path

import numpy as np

from onnx_bundle import preprocess, sessions


def centroid(q: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    q = q / q.sum()
    return np.array([(q.sum(0) * xs).sum(), (q.sum(1) * ys).sum()])


def window(g: np.ndarray, at: tuple[int, int], radius: int, wts: np.ndarray, xs, ys) -> np.ndarray:
    """The refinement: softmax of sum_k r_k g_k over the cells within `radius` of `at`."""
    _, h, w = g.shape
    r0, r1 = max(at[0] - radius, 0), min(at[0] + radius + 1, h)
    c0, c1 = max(at[1] - radius, 0), min(at[1] + radius + 1, w)
    z = np.tensordot(wts, g[:, r0:r1, c0:c1], 1)
    return centroid(np.exp(z - z.max()), xs[c0:c1], ys[r0:r1])


def three_fs(g: np.ndarray, loc: dict, radius: int, wts: np.ndarray) -> list[np.ndarray]:
    """The paper's f, refined around f's cell, refined around the peak, for one g [C, H, W]."""
    _, h, w = g.shape
    xs, ys = (np.arange(w) + 0.5) / w, (np.arange(h) + 0.5) / h
    score = (np.arange(h * w) / (h * w - 1)).reshape(h, w) * loc["score_weight"]
    z = np.tensordot(np.array(loc["weights"]), g, 1) + score
    f = centroid(np.exp(z - z.max()), xs, ys)
    at_f = (min(int(np.floor(f[1] * h)), h - 1), min(int(np.floor(f[0] * w)), w - 1))
    peak = np.unravel_index(np.argmax(z), z.shape)
    return [f, window(g, at_f, radius, wts, xs, ys), window(g, peak, radius, wts, xs, ys)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bundle", type=Path)
    ap.add_argument("demos", type=Path)
    ap.add_argument("--all-frames", action="store_true", help="every frame, not only each episode's first")
    ap.add_argument("--radius", type=int, default=2, help="window radius R in cells (default 2)")
    ap.add_argument("--weight", type=float, default=3.0, help="the window's logit weight on g (default 3)")
    a = ap.parse_args()
    loc = tomllib.loads((a.bundle / "manifest.toml").read_text())["localization"]
    if loc.get("prior") != "score":
        raise SystemExit(f"{a.bundle}: needs a score-map bundle (prior = \"score\")")
    w = np.array(loc["weights"])
    wts = a.weight * w / np.abs(w).max()
    vision, localize = sessions(a.bundle, "vision", "localize")
    graph_checked = loc.get("refine_radius") == a.radius and loc.get("refine_centre", "f") == "f"
    outcomes = json.loads((a.demos / "meta.json").read_text())["outcomes"]
    rows, worst = [], 0.0
    for k, ep in enumerate(sorted(p for p in a.demos.iterdir() if p.name.startswith("ep-"))):
        x = preprocess(a.bundle, np.load(ep / "images.npy"))
        targets = np.load(ep / "targets.npy")
        for t in range(len(x)) if a.all_frames else [0]:
            g = vision.run(None, {"x": x[t:t + 1]})[0]
            fs = three_fs(g[0], loc, a.radius, wts)
            if graph_checked:
                worst = max(worst, float(np.abs(localize.run(None, {"g": g})[0][0] - fs[1]).max()))
            rows.append((outcomes[k]["rivals_within_a_row"] > 0, targets[t], fs))
    rival = np.array([r[0] for r in rows])
    print(f"{a.bundle.name} on {a.demos}: {len(rows)} frames, {rival.sum()} on row-boundary layouts"
          + (f"; refined around f against localize.onnx {worst:.1e}" if graph_checked else ""))
    for i, name in enumerate(["the paper's f", "refined around f's cell", "refined around the peak"]):
        err = np.array([r[2][i] - r[1] for r in rows])
        off = np.median(err, axis=0)
        d, d0 = np.linalg.norm(err, axis=1), np.linalg.norm(err - off, axis=1)
        print(f"{name:25s} beyond 0.1: {np.mean(d > 0.1):6.1%} (row-boundary {np.mean(d[rival] > 0.1):6.1%}); "
              f"beyond 0.04 about its offset {off.round(3)}: {np.mean(d0 > 0.04):6.1%} "
              f"(row-boundary {np.mean(d0[rival] > 0.04):6.1%})")


if __name__ == "__main__":
    main()
