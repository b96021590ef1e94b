"""Copies of the labelled apple pasted into its own scene, the label kept exact (Table I,
beyond the paper; docs/experiments/table1.md, "Eight scenes and the objects they never show").

With eight training scenes the learner sees four of the test split's five distractors; the
fifth (the cookie) is round like the apple, and a fit that keyed on the shape marks it. Two
label-exact ways to show the trunk more of what the labels already say, using only the
labelled position and the scene's blank background:

- a decoy: the apple's own sprite with its hue turned by `hue_deg[0]`..`hue_deg[1]` degrees
  about the grey axis, pasted on blank table earlier in raster order than the label. Not an
  apple, so the label stays; placed earlier, it is a shape the position loss teaches the trunk
  to leave unmarked (a decoy later in raster order would teach nothing: the score map already
  prefers the label).
- a copy: the sprite itself pasted on blank table earlier in raster order; it becomes the first
  apple, so the label moves to it (every other apple lies at or after the label's cell)."""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F


def hue_matrix(deg: float) -> torch.Tensor:
    """The 3x3 rotation by `deg` about the grey axis (1, 1, 1): white and every grey stay."""
    t = math.radians(deg)
    c, s = math.cos(t), math.sin(t)
    k = (1.0 - c) / 3.0
    r = s / math.sqrt(3.0)
    return torch.tensor([[c + k, k - r, k + r], [k + r, c + k, k - r], [k - r, k + r, c + k]])


def blank_boxes(img: torch.Tensor, sprite: int, tol: float = 0.02) -> torch.Tensor:
    """[H - sprite + 1, W - sprite + 1] bool: where a sprite's box, with one pixel round it,
    holds only the background (the top-left corner's colour). `img` is [3, H, W] in [-1, 1]."""
    bg = ((img - img[:, :1, :1]).abs() <= tol).all(0).float()
    bg = F.pad(bg, (1, 1, 1, 1), value=0.0)
    return F.avg_pool2d(bg[None, None], sprite + 2, stride=1)[0, 0] >= 1.0 - 1e-6


def _spot(img: torch.Tensor, label_px: torch.Tensor, pick: torch.Tensor, sprite: int, cell_px: int,
          grid: int) -> tuple[int, int] | None:
    """The top-left corner, drawn by `pick` in [0, 1), of a blank sprite box of `img` whose centre
    lies in a cell strictly before the label's in raster order (row-major over the grid); None
    if there is none."""
    ys, xs = torch.nonzero(blank_boxes(img, sprite), as_tuple=True)
    half = sprite / 2
    cell = lambda px: torch.clamp((px / cell_px).long(), 0, grid - 1)  # noqa: E731
    rank = cell(ys.float() + half) * grid + cell(xs.float() + half)
    keep = rank < int(cell(label_px[1:2])[0] * grid + cell(label_px[0:1])[0])
    xs, ys = xs[keep], ys[keep]
    if len(xs) == 0:
        return None
    k = min(int(pick * len(xs)), len(xs) - 1)
    return int(xs[k]), int(ys[k])


def paste_apples(x, tgt, sprite: int, cell_px: int, gen, decoy_prob: float, copy_prob: float,
                 hue_deg: tuple[float, float] = (60.0, 300.0)):
    """Each image, with probability `decoy_prob`, gets one decoy and, with probability
    `copy_prob`, one copy (module doc), each on a blank spot drawn uniformly among those
    earlier in raster order than the label; an image with no such spot stays as it was.
    `x` [N, 3, H, W] in [-1, 1], `tgt` [N, 2] unit (x, y) centres. Returns new images and labels."""
    n, _, h, w = x.shape
    grid = w // cell_px
    decoy = torch.rand(n, generator=gen) < decoy_prob
    copy = torch.rand(n, generator=gen) < copy_prob
    hues = hue_deg[0] + torch.rand(n, generator=gen) * (hue_deg[1] - hue_deg[0])
    picks = torch.rand(n, 2, generator=gen)
    out, lab = x.clone(), tgt.clone()
    half = sprite // 2
    scale = torch.tensor([w, h], dtype=tgt.dtype)
    for i in torch.nonzero(decoy | copy).flatten().tolist():
        c = torch.round(tgt[i] * scale).long()
        x0, y0 = int(c[0]) - half, int(c[1]) - half
        if x0 < 0 or y0 < 0 or x0 + sprite > w or y0 + sprite > h:
            continue
        patch = x[i, :, y0:y0 + sprite, x0:x0 + sprite]
        if decoy[i] and (spot := _spot(out[i], lab[i] * w, picks[i, 0], sprite, cell_px, grid)):
            px, py = spot
            rot = hue_matrix(float(hues[i])).to(x.dtype)
            piece = torch.einsum("ij,jhw->ihw", rot, patch)
            out[i, :, py:py + sprite, px:px + sprite] = torch.clamp(piece, -1.0, 1.0)
        if copy[i] and (spot := _spot(out[i], lab[i] * w, picks[i, 1], sprite, cell_px, grid)):
            px, py = spot
            out[i, :, py:py + sprite, px:px + sprite] = patch
            lab[i] = torch.tensor([px + half, py + half], dtype=tgt.dtype) / scale
    return out, lab
