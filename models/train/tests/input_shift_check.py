"""--input-shift's checks: the trunk's shift moves the image by whole pixels with the edge
repeated (against numpy's own edge pad), the shifted trunk is the unshifted one on that image,
and the exported vision.onnx (onnxruntime, outside mial) computes the same g:

    cd models/train && VENV/bin/python tests/input_shift_check.py

Exits non-zero naming the first check that fails.
"""
from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np
import onnxruntime as ort
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from mial_train.bundle import export_onnx  # noqa: E402
from mial_train.model import Trunk, Vision  # noqa: E402


def numpy_shift(x: np.ndarray, dy: int, dx: int) -> np.ndarray:
    """x [N,C,H,W] moved dy down, dx right, the edge repeated: written apart from the trainer's."""
    h, w = x.shape[-2:]
    rows = np.clip(np.arange(h) - dy, 0, h - 1)
    cols = np.clip(np.arange(w) - dx, 0, w - 1)
    return x[:, :, rows][:, :, :, cols]


def main() -> int:
    torch.manual_seed(0)
    trunk = Trunk().eval()
    x = torch.randn(2, 3, 96, 96)
    for dy, dx in [(1, -1), (-2, 3), (0, 1), (3, 0)]:
        trunk.shift = (dy, dx)
        want = numpy_shift(x.numpy(), dy, dx)
        got = trunk.shifted(x).numpy()
        if got.shape != x.shape or not np.array_equal(got, want):
            print(f"FAIL: shift ({dy}, {dx}) is not the image moved with its edge repeated")
            return 1
        with torch.no_grad():
            g = trunk(x).numpy()
            trunk.shift = (0, 0)
            g0 = trunk(torch.from_numpy(want)).numpy()
            trunk.shift = (dy, dx)
        if not np.allclose(g, g0, atol=1e-6):  # NaN fails allclose
            print(f"FAIL: shift ({dy}, {dx}): the shifted trunk is not the trunk on the shifted image")
            return 1
    trunk.shift = (1, -1)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "vision.onnx"
        export_onnx(Vision(trunk), (x[:1],), path, ["x"], ["g"])
        sess = ort.InferenceSession(str(path))
        g_onnx = sess.run(None, {"x": x[:1].numpy()})[0]
    with torch.no_grad():
        g = trunk(x[:1]).numpy()
    if not np.allclose(g_onnx, g, atol=1e-5):
        print(f"FAIL: the exported graph's g differs from the trunk's by {np.abs(g_onnx - g).max():.3g}")
        return 1
    print("ok: the input shift is the image moved with its edge repeated, in the trunk and in vision.onnx")
    return 0


if __name__ == "__main__":
    sys.exit(main())
