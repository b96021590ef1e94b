"""reach_failures.py's checks: f read as a table point inverts row_order's cell of a point (the
sim's TASK_VIEW, written there independently), and two hand-made failed episodes land in the
classes their ticks describe:

    cd models/train && VENV/bin/python tests/reach_failures_check.py

Exits non-zero naming the first check that fails.
"""
from __future__ import annotations

import random
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from reach_failures import describe, f_on_table  # noqa: E402
from row_order import cell_f  # noqa: E402

GRID = 24
LAYOUT = [{"kind": "target", "x": 250.0, "y": -50.0}, {"kind": "target", "x": 200.0, "y": 100.0},
          {"kind": {"distractor": 1}, "x": 150.0, "y": 0.0}]


def unit(obj: dict) -> tuple[float, float]:
    """The object's image point (u, v) from row_order's cell."""
    row, col = cell_f(obj, GRID)
    return col / GRID, row / GRID


def tick(k: int, x_cm: float, y_cm: float, z_cm: float, f: tuple[float, float], dz: int) -> dict:
    return {"tick": str(k), "state": f"{x_cm} {y_cm} {z_cm} 0", "f_x": f"{f[0]}", "f_y": f"{f[1]}",
            "dx": "0", "dy": "0", "dz": str(dz), "gripper": "open"}


def main() -> int:
    rng = random.Random(0)
    for _ in range(100):
        obj = {"x": rng.uniform(120, 300), "y": rng.uniform(-185, 185)}
        x, y = f_on_table(*unit(obj))
        if abs(x - obj["x"]) > 1e-9 or abs(y - obj["y"]) > 1e-9:
            print(f"FAIL f_on_table(unit({obj})) = ({x}, {y})")
            return 1
    # f on the other apple from the first tick, down on tick 3: a localizer's choice.
    other = {"seed": 1, "target": 0, "engaged": 1, "rivals_within_a_row": 1, "shortfall_mm": 100.0, "layout": LAYOUT}
    rows = [tick(k, 22.0, 0.0, 6.0, unit(LAYOUT[1]), 0) for k in range(3)] + [tick(3, 20.0, 10.0, 6.0, unit(LAYOUT[1]), -1)]
    kind, line = describe(other, rows, (0.0, 0.0))
    if kind != "other/f0-other/down-later" or "tick 3" not in line:
        print(f"FAIL another apple from the start: {kind!r}, {line!r}")
        return 1
    # f on the named apple, down on the first tick 30 mm short of it: the policy lowered early.
    early = {"seed": 2, "target": 0, "engaged": 0, "rivals_within_a_row": 0, "shortfall_mm": 12.0, "layout": LAYOUT}
    rows = [tick(0, 22.0, -5.0, 6.0, unit(LAYOUT[0]), -1)]
    kind, line = describe(early, rows, (0.0, 0.0))
    if kind != "named/f0-target/down-at-once" or "tip 30 mm" not in line:
        print(f"FAIL lowered at once beside the named apple: {kind!r}, {line!r}")
        return 1
    # An offset f that only its offset puts on the named apple.
    u, v = unit(LAYOUT[0])
    kind, _ = describe(early, [tick(0, 22.0, -5.0, 6.0, (u + 0.25, v + 0.3), -1)], (0.25, 0.3))
    if not kind.startswith("named/f0-target"):
        print(f"FAIL f's offset not taken off: {kind!r}")
        return 1
    print("reach_failures: OK")
    return 0


if __name__ == "__main__":
    sys.exit(main())
