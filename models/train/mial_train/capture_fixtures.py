"""Recorded camera buffers for mial's capture tests, with reference RGB from independent code.

    python -m mial_train.capture_fixtures --out ../../tests/fixtures/capture

- yuyv_16x8.raw: a YUYV 4:2:2 buffer as a V4L2 webcam delivers it (random chroma, a luma ramp
  that reaches both clipping ends); yuyv_16x8.rgb: RGB8 from the BT.601 limited-range equations
  in float, rounded (numpy; not mial's fixed-point code).
- frame_32x16.jpg: a baseline JPEG (4:2:0, as MJPEG webcams send) of a smooth test pattern;
  frame_32x16.rgb: how libjpeg (through Pillow) decodes it.
"""

import argparse
import io
import pathlib

import numpy as np
from PIL import Image


def yuyv(out: pathlib.Path) -> None:
    rng = np.random.default_rng(7)
    w, h = 16, 8
    y = np.clip(np.round(np.linspace(0, 255, w * h)).reshape(h, w) + rng.integers(-8, 9, (h, w)), 0, 255).astype(np.uint8)
    u = rng.integers(0, 256, (h, w // 2))
    v = rng.integers(0, 256, (h, w // 2))
    raw = np.zeros((h, w // 2, 4), np.uint8)
    raw[..., 0], raw[..., 1], raw[..., 2], raw[..., 3] = y[:, 0::2], u, y[:, 1::2], v
    (out / "yuyv_16x8.raw").write_bytes(raw.tobytes())
    yf = (y.astype(np.float64) - 16) * 1.164
    uf = np.repeat(u, 2, axis=1).astype(np.float64) - 128
    vf = np.repeat(v, 2, axis=1).astype(np.float64) - 128
    r = yf + 1.596 * vf
    g = yf - 0.392 * uf - 0.813 * vf
    b = yf + 2.017 * uf
    rgb = np.clip(np.round(np.stack([r, g, b], -1)), 0, 255).astype(np.uint8)
    (out / "yuyv_16x8.rgb").write_bytes(rgb.tobytes())


def mjpeg(out: pathlib.Path) -> None:
    w, h = 32, 16
    xs, ys = np.meshgrid(np.arange(w), np.arange(h))
    img = np.stack([xs * 8, ys * 16, 255 - xs * 4], -1).clip(0, 255).astype(np.uint8)
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, "JPEG", quality=90, subsampling=2)
    data = buf.getvalue()
    (out / "frame_32x16.jpg").write_bytes(data)
    decoded = np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))
    (out / "frame_32x16.rgb").write_bytes(decoded.tobytes())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=pathlib.Path, required=True)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    yuyv(args.out)
    mjpeg(args.out)


if __name__ == "__main__":
    main()
