"""first_choice.py's checks: its K x K mean is a direct loop's over the cells inside the map (odd
and even K, edges and corners), its apples' grid cells are row_order's (the sim's TASK_VIEW,
written there independently), and the pick is the apple whose cell holds the logits' largest:

    cd models/train && VENV/bin/python tests/first_choice_check.py

Exits non-zero naming the first check that fails.
"""
from __future__ import annotations

import random
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from first_choice import apples, picked, pool  # noqa: E402
from row_order import cell_f  # noqa: E402

GRID = 24
VIEW = {"x_far": 370.0, "x_near": 0.0, "y_left": 185.0, "y_right": -185.0}  # sim/task.rs TASK_VIEW


def direct_mean(g: np.ndarray, k: int) -> np.ndarray:
    """The mean over rows i - k//2 .. i - k//2 + k - 1 (columns alike), clipped to the map."""
    h, w = g.shape
    out = np.empty_like(g)
    for i in range(h):
        for j in range(w):
            r0, c0 = i - k // 2, j - k // 2
            rows = range(max(r0, 0), min(r0 + k, h))
            cols = range(max(c0, 0), min(c0 + k, w))
            out[i, j] = np.mean([g[r, c] for r in rows for c in cols])
    return out


def main() -> int:
    rng = np.random.default_rng(0)
    for k in (1, 2, 3, 4):
        for h, w in ((24, 24), (5, 7)):
            g = rng.uniform(-1, 1, (h, w)).astype(np.float64)
            if not np.allclose(pool(g, k), direct_mean(g, k), atol=1e-12, rtol=0):
                print(f"FAIL: pool(g, {k}) on a {h}x{w} map is not the mean over the cells inside the map")
                return 1
    r = random.Random(1)
    layout = [{"kind": "target", "x": r.uniform(120, 300), "y": r.uniform(-185, 185)} for _ in range(50)]
    layout.append({"kind": {"distractor": 2}, "x": 200.0, "y": 0.0})
    for (i, row, col), o in zip(apples(layout, VIEW, GRID, GRID), layout):
        want = cell_f(o, GRID)
        if abs(row - want[0]) > 1e-9 or abs(col - want[1]) > 1e-9:
            print(f"FAIL: apple {i} at {o}: grid ({row}, {col}) against row_order's {want}")
            return 1
    if len(apples(layout, VIEW, GRID, GRID)) != 50:
        print("FAIL: a distractor counted as an apple")
        return 1
    for _ in range(200):
        three = [{"kind": "target", "x": r.uniform(120, 300), "y": r.uniform(-185, 185)} for _ in range(3)]
        cands = apples(three, VIEW, GRID, GRID)
        if min(abs(a[1] - b[1]) + abs(a[2] - b[2]) for a in cands for b in cands if a is not b) < 2:
            continue  # two apples within a cell of each other: the nearest centre may be either
        pick = r.randrange(3)
        z = np.zeros((GRID, GRID))
        z[int(cands[pick][1]), int(cands[pick][2])] = 1.0
        if picked(z, cands) != cands[pick][0]:
            print(f"FAIL: the logits' largest in apple {pick}'s cell picked another")
            return 1
    print("ok: first_choice's K x K mean is the direct loop's, its grid cells row_order's, its pick the argmax's apple")
    return 0


if __name__ == "__main__":
    sys.exit(main())
