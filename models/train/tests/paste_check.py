"""`mial_train.paste.paste_apples` checked on scenes mial renders (`mial synth localization
--split train`), every rule read back from the pixels with references written here:

- what changed in an image lies inside one sprite box, and that box (one pixel round it) was
  blank table before;
- the box's centre lies in a feature cell strictly before the label's in raster order (the
  cell rank computed here from the scene's grid);
- a decoy leaves the label where it was, and its pixels are the labelled apple's turned about
  the grey axis (Rodrigues' formula in float64 here, not the module's matrix), the turn within
  the asked range (read back from the pixels' mean hue by `colorsys`);
- a copy moves the label to its box's centre, and its pixels are the labelled apple's exactly.

    cd models/train && VENV/bin/python tests/paste_check.py [--mial ../../target/release/mial]

Exits non-zero naming the first mismatch.
"""
from __future__ import annotations

import argparse
import colorsys
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from mial_train.paste import hue_matrix, paste_apples  # noqa: E402
from mial_train.train_localization import load  # noqa: E402

SPRITE, CELL = 12, 4


def fail(msg: str) -> None:
    sys.exit(f"paste_check: {msg}")


def rank(cx: float, cy: float, grid: int) -> int:
    return int(cy // CELL) * grid + int(cx // CELL)


def rodrigues(rgb: np.ndarray, deg: float) -> np.ndarray:
    """rgb [..., 3] turned by deg about the unit grey axis, float64."""
    k = np.ones(3) / np.sqrt(3.0)
    t = np.radians(deg)
    return (rgb * np.cos(t) + np.cross(k, rgb) * np.sin(t) + np.outer(rgb @ k, k).reshape(rgb.shape) * (1 - np.cos(t)))


def mean_hue(patch: np.ndarray) -> float:
    """The mean hue in degrees of a patch's saturated pixels ([3, h, w] in [-1, 1])."""
    px = ((patch.reshape(3, -1).T + 1) / 2).clip(0, 1)
    hs = [colorsys.rgb_to_hsv(*p) for p in px]
    ang = np.array([h * 2 * np.pi for h, s, v in hs if s > 0.5 and v > 0.3])
    return float(np.degrees(np.arctan2(np.sin(ang).mean(), np.cos(ang).mean())) % 360)


def changed_box(before: np.ndarray, after: np.ndarray, i: int) -> tuple[int, int]:
    diff = np.abs(after - before).max(0) > 1e-6
    ys, xs = np.nonzero(diff)
    if len(xs) == 0:
        fail(f"image {i}: nothing pasted though a blank spot was expected")
    if xs.max() - xs.min() >= SPRITE or ys.max() - ys.min() >= SPRITE:
        fail(f"image {i}: pixels changed over {xs.max() - xs.min() + 1} x {ys.max() - ys.min() + 1}, more than a sprite")
    return int(xs.min()), int(ys.min())


def locate_box(before: np.ndarray, after: np.ndarray, i: int) -> tuple[int, int]:
    """The pasted box's top-left: the changed pixels' bounding box grown to a sprite, where the
    pasted piece equals `after` and the rest of the image equals `before`."""
    x0, y0 = changed_box(before, after, i)
    for dy in range(SPRITE):
        for dx in range(SPRITE):
            px, py = x0 - dx, y0 - dy
            if px < 0 or py < 0 or px + SPRITE > before.shape[2] or py + SPRITE > before.shape[1]:
                continue
            rest = after.copy()
            rest[:, py:py + SPRITE, px:px + SPRITE] = before[:, py:py + SPRITE, px:px + SPRITE]
            if np.array_equal(rest, before) and (np.abs(before[:, max(py - 1, 0):py + SPRITE + 1,
                                                              max(px - 1, 0):px + SPRITE + 1] - 1) < 0.03).all():
                return px, py
    fail(f"image {i}: no blank sprite box holds every changed pixel")
    raise AssertionError


def check(x: torch.Tensor, y: torch.Tensor, grid: int, mode: str, hue: tuple[float, float]) -> int:
    gen = torch.Generator().manual_seed(7)
    dec, cop = (1.0, 0.0) if mode == "decoy" else (0.0, 1.0)
    out, lab = paste_apples(x, y, SPRITE, CELL, gen, dec, cop, hue)
    if not (torch.isfinite(out).all() and torch.isfinite(lab).all()):
        fail(f"{mode}: non-finite output")
    xs, ys, labs, outs = x.numpy().astype(np.float64), y.numpy() * 64, lab.numpy() * 64, out.numpy().astype(np.float64)
    pasted = 0
    for i in range(len(x)):
        if np.array_equal(outs[i], xs[i]):
            continue  # no blank spot before the label: allowed, counted below
        pasted += 1
        px, py = locate_box(xs[i], outs[i], i)
        cx, cy = px + SPRITE / 2, py + SPRITE / 2
        if rank(cx, cy, grid) >= rank(*ys[i], grid):
            fail(f"{mode} image {i}: pasted at cell rank {rank(cx, cy, grid)}, not before the label's {rank(*ys[i], grid)}")
        tx, ty = int(round(ys[i][0])) - SPRITE // 2, int(round(ys[i][1])) - SPRITE // 2
        target = xs[i][:, ty:ty + SPRITE, tx:tx + SPRITE]
        piece = outs[i][:, py:py + SPRITE, px:px + SPRITE]
        if mode == "copy":
            if not np.allclose(labs[i], [cx, cy], atol=1e-4):
                fail(f"copy image {i}: label {labs[i]} is not the copy's centre ({cx}, {cy})")
            if not np.array_equal(piece, target):
                fail(f"copy image {i}: the copy's pixels differ from the labelled apple's")
            continue
        if not np.allclose(labs[i], ys[i], atol=1e-4):
            fail(f"decoy image {i}: label moved from {ys[i]} to {labs[i]}")
        turn = (mean_hue(piece) - mean_hue(target)) % 360
        if not hue[0] - 8 <= turn <= hue[1] + 8:
            fail(f"decoy image {i}: hue turned {turn:.0f} degrees, asked {hue[0]:.0f}..{hue[1]:.0f}")
        best = min(np.abs(np.clip(rodrigues(target.transpose(1, 2, 0), d), -1, 1).transpose(2, 0, 1) - piece).max()
                   for d in np.arange(hue[0], hue[1] + 0.05, 0.05))
        if best > 2e-3:
            fail(f"decoy image {i}: pixels are no turn of the labelled apple about the grey axis (off by {best:.4f})")
    return pasted


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mial", default=str(Path(__file__).resolve().parents[3] / "target/release/mial"))
    a = ap.parse_args()
    for deg in (0.0, 37.0, 180.0):
        m = hue_matrix(deg).double().numpy()
        if not (np.allclose(m @ np.ones(3), np.ones(3), atol=1e-6) and np.allclose(m @ m.T, np.eye(3), atol=1e-6)):
            fail(f"hue_matrix({deg}) is not a rotation keeping the grey axis")
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([a.mial, "synth", "localization", "--split", "train", "--n", "48", "--seed", "5",
                        "--out", tmp], check=True, capture_output=True)
        x, y, _, meta = load(Path(tmp), 48)
    if meta["sprite"] != SPRITE or meta["size"] // meta["grid"] != CELL:
        fail(f"scene geometry {meta} is not the 12 px sprite on 4 px cells this check is written for")
    for mode, hue in (("decoy", (60.0, 300.0)), ("decoy", (20.0, 40.0)), ("copy", (60.0, 300.0))):
        n = check(x, y, meta["grid"], mode, hue)
        if n < len(x) // 2:
            fail(f"{mode}: only {n} of {len(x)} images pasted")
        print(f"{mode} (hue {hue[0]:.0f}..{hue[1]:.0f}): {n} of {len(x)} images pasted, every rule held")
    print("paste_check: OK")


if __name__ == "__main__":
    main()
