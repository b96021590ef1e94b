"""The trainers' penalties on the trunk's pre-tanh u (mial_train/loop.py) checked against
direct float64 loops written here from their definitions, on random u of odd sizes:

- `level_hold_penalty(u, T, W)` = W * mean over images of (mean over the cells of u - T)^2;
  its gradient must be the same in every cell of an image (it acts on the level only, never on
  the contrast about it), 2 W (level - T) / (N * cells), and off (exactly zero, no gradient)
  without a target or at weight 0;
- `live_range_penalty(u, M, W)` = W * mean of relu(|u| - M)^2, zero for every u inside ±M.

    cd models/train && VENV/bin/python tests/penalty_check.py

Exits non-zero naming the first mismatch.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from mial_train.loop import level_hold_penalty, live_range_penalty  # noqa: E402


def level_reference(u: np.ndarray, target: float, weight: float) -> tuple[float, np.ndarray]:
    n = u.shape[0]
    cells = u[0].size
    total, grad = 0.0, np.zeros_like(u)
    for i in range(n):
        level = sum(float(v) for v in u[i].ravel()) / cells
        total += (level - target) ** 2
        grad[i] = 2 * weight * (level - target) / (n * cells)
    return weight * total / n, grad


def live_reference(u: np.ndarray, margin: float, weight: float) -> float:
    vals = [max(abs(float(v)) - margin, 0.0) ** 2 for v in u.ravel()]
    return weight * sum(vals) / len(vals)


def close(what: str, got, want, rel: float = 1e-5) -> list[str]:
    """Within `rel` of the reference's scale: the penalties compute in float32."""
    got, want = np.asarray(got, dtype=np.float64), np.asarray(want, dtype=np.float64)
    err = float(np.max(np.abs(got - want)))
    tol = rel * max(1.0, float(np.max(np.abs(want))))
    # A NaN makes `err <= tol` false, so it fails.
    return [] if err <= tol and np.isfinite(got).all() else [f"{what}: off by {err:g}"]


def check_level(rng: np.random.Generator) -> list[str]:
    bad = []
    for shape in [(1, 1, 1, 1), (3, 1, 5, 7), (2, 2, 24, 24), (5, 1, 3, 1)]:
        u = rng.normal(-1.0, 2.0, size=shape)
        for target, weight in [(-1.0, 0.1), (0.5, 2.0), (0.0, 1.0)]:
            ut = torch.tensor(u, requires_grad=True)
            p = level_hold_penalty(ut, target, weight)
            p.backward()
            want, grad = level_reference(u, target, weight)
            bad += close(f"level {shape} T={target} W={weight}", float(p.detach()), want)
            bad += close(f"level gradient {shape} T={target}", ut.grad.numpy(), grad)
            flat = ut.grad.numpy().reshape(shape[0], -1)
            if not np.all(flat == flat[:, :1]):
                bad.append(f"level gradient {shape}: differs between the cells of one image")
    ut = torch.tensor(rng.normal(size=(2, 1, 4, 4)), requires_grad=True)
    for off in [level_hold_penalty(ut, None, 1.0), level_hold_penalty(ut, -1.0, 0.0)]:
        if float(off) != 0.0 or off.requires_grad:
            bad.append("level: not off without a target or at weight 0")
    return bad


def check_live(rng: np.random.Generator) -> list[str]:
    bad = []
    for shape in [(1, 1, 1, 1), (3, 1, 5, 7), (2, 1, 24, 24)]:
        u = rng.normal(0.0, 3.0, size=shape)
        for margin, weight in [(3.0, 1.0), (2.0, 0.5)]:
            got = float(live_range_penalty(torch.tensor(u), margin, weight))
            bad += close(f"live {shape} M={margin}", got, live_reference(u, margin, weight))
    inside = torch.tensor(rng.uniform(-2.9, 2.9, size=(2, 1, 6, 6)))
    if float(live_range_penalty(inside, 3.0, 1.0)) != 0.0:
        bad.append("live: non-zero for u inside the margin")
    return bad


def main() -> int:
    rng = np.random.default_rng(7)
    bad = check_level(rng) + check_live(rng)
    for b in bad:
        print("FAIL", b)
    if not bad:
        print("penalty_check: level hold and live range match the direct loops")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
