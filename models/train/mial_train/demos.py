"""The demonstrations as the imitation trainer sees them: a `mial record` directory (or a
LeRobotDataset) read into tensors, the action classes and their teacher-forced one-hots, the
loss of eq. 1, and f located by a network over every frame."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from . import recipe
from .model import HEAD_SIZES

MEAN, STD = (0.5, 0.5, 0.5), (0.5, 0.5, 0.5)


# Action values of each head (bundle.ACTION_HEADS) -> class index.
OFFSETS = [sum(HEAD_SIZES[:i]) for i in range(len(HEAD_SIZES))]


DZ_DOWN = 0  # class index of dz = -1 (values -1, 0, +1)


def load(data: Path):
    """A `mial record` directory, or `lerobot:PATH` (a LeRobotDataset, mial_train.lerobot)."""
    if str(data).startswith("lerobot:"):
        from . import lerobot

        raw, states, a, targets, episode, meta = lerobot.load(Path(str(data)[len("lerobot:"):]))
    else:
        recipe.require_files(data, ("meta.json",), "`mial record`")
        meta = json.loads((data / "meta.json").read_text())
        eps = sorted(p for p in data.iterdir() if p.is_dir() and p.name.startswith("ep-") and "." not in p.name)
        if not eps:
            sys.exit(f"{data}: no ep-NNN directories (record them with `mial record`)")
        for ep in eps:
            recipe.require_files(ep, tuple(f"{k}.npy" for k in ("images", "states", "actions", "targets")),
                                 "`mial record`")
        arrays = [[np.load(ep / f"{k}.npy") for ep in eps] for k in ("images", "states", "actions", "targets")]
        raw, states, a, targets = (np.concatenate(v) for v in arrays)
        episode = np.concatenate([np.full(len(v), i) for i, v in enumerate(arrays[2])])
    x = (raw.astype(np.float32) / 255.0 - np.asarray(MEAN, np.float32)) / np.asarray(STD, np.float32)
    x = torch.from_numpy(np.ascontiguousarray(x.transpose(0, 3, 1, 2)))
    c = torch.from_numpy(np.asarray(states, np.float32))
    cls = torch.from_numpy(np.asarray(a, np.int64) + np.array([1, 1, 1, 0])).long()  # dx,dy,dz -> 0..2
    tgt = torch.from_numpy(np.asarray(targets, np.float32))
    return x, c, cls, tgt, raw, np.asarray(states, np.float32), meta, np.asarray(episode)


def approach_frames(cls: torch.Tensor, episode: np.ndarray) -> torch.Tensor:
    """Indices of each episode's frames up to the end of its first descent (the first run of
    demonstrated dz = -1; the whole episode if it never goes down): the way to the object,
    where the image decides the action. Read from the demonstrated actions alone."""
    keep = []
    for e in np.unique(episode):
        rows = np.flatnonzero(episode == e)
        down = (cls[rows, 2] == 0).numpy()  # dz class 0 is -1
        if not down.any():
            keep.append(rows)
            continue
        first = int(np.argmax(down))
        rest = down[first:]  # the descent, then what follows it
        keep.append(rows[:first + (len(rest) if rest.all() else int(np.argmin(rest)))])
    return torch.from_numpy(np.concatenate(keep))


def one_hot_prev(cls: torch.Tensor) -> torch.Tensor:
    prev = torch.zeros(len(cls), sum(HEAD_SIZES))
    for h, off in enumerate(OFFSETS):
        prev[torch.arange(len(cls)), off + cls[:, h]] = 1.0
    return prev


def heads_loss(logits: torch.Tensor, cls: torch.Tensor, reduction: str = "mean",
               descent_lateral: float = 1.0) -> torch.Tensor:
    """Eq. 1 under teacher forcing: the sum of the four heads' cross-entropies. With
    `descent_lateral` below 1 the dx and dy terms of frames whose demonstrated dz is -1 count
    that much (--descent-lateral-weight)."""
    if descent_lateral == 1.0:
        return sum(F.cross_entropy(logits[:, off:off + n], cls[:, i], reduction=reduction)
                   for i, (off, n) in enumerate(zip(OFFSETS, HEAD_SIZES)))
    down = cls[:, 2] == DZ_DOWN
    lateral = torch.where(down, descent_lateral, 1.0)
    total = sum((F.cross_entropy(logits[:, off:off + n], cls[:, i], reduction="none") * (lateral if i < 2 else 1.0)).sum()
                for i, (off, n) in enumerate(zip(OFFSETS, HEAD_SIZES)))
    return total / len(cls) if reduction == "mean" else total


def f_corr(f: torch.Tensor, tgt: torch.Tensor) -> dict:
    """The batch's correlation of f with the target per image axis (diagnostics only): a code
    that marks the target by a dip instead of a peak reads as a negative one."""
    df, dt = f - f.mean(0), tgt - tgt.mean(0)
    r = (df * dt).sum(0) / (df.norm(dim=0) * dt.norm(dim=0)).clamp(min=1e-12)
    return {"f_corr_x": float(r[0]), "f_corr_y": float(r[1])}


def locate(vision, loc, x: torch.Tensor) -> torch.Tensor:
    """f of the CPU frames x, 128 at a time on the vision's device (a GPU's while training), on
    the CPU."""
    at = next(vision.parameters()).device

    def chunk(xb: torch.Tensor) -> torch.Tensor:
        out = vision(xb.to(at))
        return (loc(out) if loc is not None else out).cpu()

    with torch.no_grad():
        return torch.cat([chunk(x[i:i + 128]) for i in range(0, len(x), 128)])


def locate_tracked(vision, loc, x: torch.Tensor, episode: np.ndarray) -> torch.Tensor:
    """f of each frame in recording order, the last frame's first-softmax f of the same
    episode ahead (`Localizer.track_bias`, `Localizer.first`), as the runtime locates a rollout tick after tick; with tracking
    off, `locate`."""
    if loc is None or loc.track_weight <= 0:
        return locate(vision, loc, x)
    with torch.no_grad():
        g = torch.cat([vision(x[i:i + 128]) for i in range(0, len(x), 128)])
        out, last = torch.empty(len(x), 2), None
        for t in range(len(x)):
            if t > 0 and episode[t] != episode[t - 1]:
                last = None
            f, _, z = loc.first(g[t:t + 1], last)
            out[t] = (loc.refine(g[t:t + 1], f, z) if loc.refine_radius > 0 else f)[0]
            last = f
    return out


def head_accuracy(policy, fs, c, cls, prev) -> list[float]:
    with torch.no_grad():
        logits = policy(fs, c, prev)
    return [float((logits[:, off:off + n].argmax(1) == cls[:, i]).float().mean())
            for i, (off, n) in enumerate(zip(OFFSETS, HEAD_SIZES))]
