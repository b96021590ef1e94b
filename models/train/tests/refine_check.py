"""`--refine` (Localizer.refine, exported in localize.onnx and run by mial's localize::refine)
checked against a direct float64 loop written here from its definition: the softmax of
sum_k r_k g_k over the (2R+1)^2 cells around the cell f falls in (floor(f * n), clamped to
the map), clipped at the edges, and f its centroid of cell centres; with the peak centre,
around the first cell in raster layout of the largest first-softmax logit. Random g of 1 and 3
channels, f anywhere including outside [0, 1] and on the edge cells; the graph itself under
onnxruntime, an outside runtime, as well as under PyTorch. Also `--track-weight`
(Localizer.track_bias, run by mial's localize::track): the first softmax with the bump
A exp(-d^2 / 2 S^2) around the last f, d in cells, against the same kind of loop.

    cd models/train && VENV/bin/python tests/refine_check.py

Exits non-zero naming the first mismatch.
"""
from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from mial_train.model import Localizer  # noqa: E402


def reference(g: np.ndarray, f: np.ndarray, r: int, wts: list[float], z: np.ndarray | None = None) -> np.ndarray:
    _, h, w = g.shape
    row = min(max(int(np.floor(f[1] * h)), 0), h - 1)
    col = min(max(int(np.floor(f[0] * w)), 0), w - 1)
    if z is not None:
        best = max(range(h * w), key=lambda n: (z[n], -n))  # the first of the largest
        row, col = divmod(best, w)
    cells = [(i, j) for i in range(max(0, row - r), min(h, row + r + 1)) for j in range(max(0, col - r), min(w, col + r + 1))]
    z = np.array([sum(wk * float(g[k, i, j]) for k, wk in enumerate(wts)) for i, j in cells])
    p = np.exp(z - z.max())
    p /= p.sum()
    return np.array([sum(pk * (j + 0.5) / w for pk, (_, j) in zip(p, cells)),
                     sum(pk * (i + 0.5) / h for pk, (i, _) in zip(p, cells))])


def main() -> int:
    rng = np.random.default_rng(0)
    for centre in ("f", "peak"):
        for channels, (h, w), r in ((1, (24, 24), 2), (3, (7, 11), 1), (1, (24, 24), 4)):
            if not check(rng, centre, channels, h, w, r):
                return 1
    if not check_track(rng):
        return 1
    print("ok: Localizer.refine (window at f and at the peak) and its ONNX graph under onnxruntime, and the "
          "tracked softmax, match the direct loop")
    return 0


def check_track(rng) -> bool:
    """The tracked first softmax (no refinement) against a float64 loop over the cells."""
    for h, w, a, sig in ((24, 24, 20.0, 2.0), (7, 11, 300.0, 0.7)):
        loc = Localizer(1, h, w, "score")
        with torch.no_grad():
            loc.conv.weight.fill_(80.0)
            loc.score_weight.fill_(-120.0)
        loc.track_weight, loc.track_sigma = a, sig
        g = rng.uniform(-1, 1, (1, 1, h, w)).astype(np.float32)
        last = rng.uniform(-0.1, 1.1, 2).astype(np.float32)
        with torch.no_grad():
            got = loc(torch.from_numpy(g), last=torch.from_numpy(last)[None])[0].numpy()
        z = np.empty(h * w)
        for i in range(h):
            for j in range(w):
                d2 = (((j + 0.5) / w - last[0]) * w) ** 2 + (((i + 0.5) / h - last[1]) * h) ** 2
                z[i * w + j] = 80.0 * g[0, 0, i, j] - 120.0 * (i * w + j) / (h * w - 1) + a * np.exp(-d2 / (2 * sig ** 2))
        p = np.exp(z - z.max())
        p /= p.sum()
        want = np.array([sum(p[i * w + j] * (j + 0.5) / w for i in range(h) for j in range(w)),
                         sum(p[i * w + j] * (i + 0.5) / h for i in range(h) for j in range(w))])
        if not np.all(np.abs(got - want) < 1e-4):
            print(f"FAIL track {h}x{w} A {a} S {sig}: {got} against the loop's {want}")
            return False
    return True


def check(rng, centre: str, channels: int, h: int, w: int, r: int) -> bool:
    loc = Localizer(channels, h, w, "score")
    loc.refine_radius, loc.refine_weights = r, list(rng.uniform(-5, 5, channels))
    loc.refine_centre = centre
    g = rng.uniform(-1, 1, (64, channels, h, w)).astype(np.float32)
    f = rng.uniform(-0.2, 1.2, (64, 2)).astype(np.float32)
    f[:8] = [[0.0, 0.0], [0.999, 0.999], [1.0, 1.0], [0.5, 0.0], [0.0, 0.5], [0.02, 0.98], [0.98, 0.02], [0.5, 0.5]]
    z = rng.normal(0, 3, (64, h * w)).astype(np.float32)
    # Peaks on the first and last cells and a tie (the first of the two must win).
    z[0, 0], z[1, -1], z[2, [5, 9]] = 50, 50, 50
    zs = z if centre == "peak" else None
    want = np.stack([reference(g[n], f[n], r, loc.refine_weights, None if zs is None else z[n])
                     for n in range(len(g))])
    got = loc.refine(torch.from_numpy(g), torch.from_numpy(f), torch.from_numpy(z)).numpy()
    tag = f"({centre}, {channels} channels, {h}x{w}, R {r})"
    if not np.abs(got - want).max() < 1e-5:
        print(f"FAIL Localizer.refine {tag}: off the loop by {np.abs(got - want).max():.2e}")
        return False
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "refine.onnx"
        torch.onnx.export(_Refine(loc), (torch.from_numpy(g[:1]), torch.from_numpy(f[:1]), torch.from_numpy(z[:1])),
                          str(path), input_names=["g", "f", "z"], output_names=["out"], dynamo=False,
                          dynamic_axes={"g": {0: "n"}, "f": {0: "n"}, "z": {0: "n"}})
        sess = ort.InferenceSession(str(path))
        names = {i.name for i in sess.get_inputs()}  # the f centre's graph has no z
        feeds = {n: v for n, v in (("g", g), ("f", f), ("z", z)) if n in names}
        ort_out = sess.run(None, feeds)[0]
    if not np.abs(ort_out - want).max() < 1e-5:
        print(f"FAIL the exported refine {tag} under onnxruntime: off the loop by {np.abs(ort_out - want).max():.2e}")
        return False
    return True


class _Refine(torch.nn.Module):
    def __init__(self, loc: Localizer):
        super().__init__()
        self.loc = loc

    def forward(self, g, f, z):
        return self.loc.refine(g, f, z)


if __name__ == "__main__":
    sys.exit(main())
