"""Which apple a score-map bundle's softmax picks on each recorded episode's first frame, before
the arm has moved or covered anything, against the apple the task names (the apple whose
centre, as the camera draws it, lies in the first feature cell in raster order,
sim::task::target_index). The pick is the apple nearest the most
probable cell of the bundle's logits (weight * g + score_weight * S, the manifest's). Variants
of g test what would make the pick follow the centres instead of where an apple's pixels begin:
`--soften K` reads g as tanh(u / K), u the trunk's map before its tanh (K = 1 is the bundle), and
`--pool K` averages g over K x K cells. Runs vision.onnx with onnxruntime, outside mial.

    mial record --task reach --episodes 400 --seed 3000 --out DEMOS/reach-3000
    python models/train/first_choice.py BUNDLE DEMOS/reach-3000 [--soften 1 2 4] [--pool 2 3]
"""
import argparse
import json
import tomllib
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort


def sessions(bundle: Path) -> tuple[ort.InferenceSession, dict]:
    """vision.onnx with its last Tanh removed (its output is u, the map before the tanh), and the
    manifest's localization table."""
    m = onnx.load(bundle / "vision.onnx")
    tanh = [n for n in m.graph.node if n.op_type == "Tanh"]
    if not tanh or tanh[-1].output[0] != m.graph.output[0].name:
        raise SystemExit(f"{bundle / 'vision.onnx'}: its output is not a Tanh's (a score-map bundle is needed)")
    m.graph.output[0].name = tanh[-1].input[0]
    m.graph.node.remove(tanh[-1])
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    loc = tomllib.loads((bundle / "manifest.toml").read_text())["localization"]
    if loc.get("prior") != "score":
        raise SystemExit(f"{bundle / 'manifest.toml'}: [localization] prior {loc.get('prior')!r}, not score")
    return ort.InferenceSession(m.SerializeToString(), opts), loc


def pool(g: np.ndarray, k: int) -> np.ndarray:
    """g averaged over the k x k cells around each (those inside the map)."""
    h, w = g.shape
    p = np.pad(g, ((k // 2, k - 1 - k // 2),) * 2, constant_values=np.nan)
    return np.nanmean(np.stack([p[i:i + h, j:j + w] for i in range(k) for j in range(k)]), axis=0)


def apples(layout: list, view: dict, h: int, w: int) -> list[tuple[int, float, float]]:
    """(index, row, column) of each apple's centre on the feature grid (sim/camera.rs TaskView)."""
    return [(i, (o["x"] - view["x_far"]) / (view["x_near"] - view["x_far"]) * h,
             (o["y"] - view["y_left"]) / (view["y_right"] - view["y_left"]) * w)
            for i, o in enumerate(layout) if o["kind"] == "target"]


def picked(z: np.ndarray, cands: list) -> int:
    r, c = divmod(int(np.argmax(z)), z.shape[1])
    return min(cands, key=lambda a: (a[1] - r - 0.5) ** 2 + (a[2] - c - 0.5) ** 2)[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bundle", type=Path)
    ap.add_argument("demos", type=Path, help="a `mial record` directory (meta.json with each episode's layout)")
    ap.add_argument("--soften", type=float, nargs="*", default=[1.0], metavar="K")
    ap.add_argument("--pool", type=int, nargs="*", default=[], metavar="K")
    a = ap.parse_args()
    sess, loc = sessions(a.bundle)
    meta = json.loads((a.demos / "meta.json").read_text())
    h, w = loc["height"], loc["width"]
    score = (np.arange(h * w, dtype=np.float32) / (h * w - 1)).reshape(h, w)
    variants = {f"tanh(u / {k:g})": (lambda u, k=k: np.tanh(u / k)) for k in a.soften}
    variants.update({f"{k}x{k} mean of g": (lambda u, k=k: pool(np.tanh(u), k)) for k in a.pool})
    named = {v: [0, 0] for v in variants}
    rows = 0
    for ep, o in enumerate(meta["outcomes"]):
        x = np.load(a.demos / f"ep-{ep:03d}" / "images.npy")[0].astype(np.float32) / 255.0
        x = ((x - 0.5) / 0.5).transpose(2, 0, 1)[None]
        u = sess.run(None, {sess.get_inputs()[0].name: x})[0][0, 0]
        cands = apples(o["layout"], meta["view_mm"], h, w)
        row = o["rivals_within_a_row"] > 0
        rows += row
        for v, fn in variants.items():
            ok = picked(loc["weights"][0] * fn(u) + loc["score_weight"] * score, cands) == o["target"]
            named[v][0] += ok
            named[v][1] += ok and row
    n = len(meta["outcomes"])
    print(f"{a.bundle} on the first frames of {n} episodes of {a.demos} ({rows} with another apple within one map row)")
    for v, (k, kr) in named.items():
        print(f"  g = {v}: picks the named apple in {k} / {n} ({100 * k / n:.2f} %), on the row-boundary layouts {kr} / {rows}")


if __name__ == "__main__":
    main()
