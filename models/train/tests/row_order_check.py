"""row_order.py's checks: its rule at R = 0 names the apple the camera draws first (the sprite's
corner on whole pixels, sim::task::Raster::cell), not the one the centre's unseen fraction of a
pixel names, and R moves the drawn centre up and left:

    cd models/train && VENV/bin/python tests/row_order_check.py

Exits non-zero naming the first check that fails.
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from row_order import cell_f, drawn_cell_f, first  # noqa: E402


def at_pixel(col: float, row: float) -> dict:
    """An apple at pixel (column, row) of the 96 x 96 task image (TASK_VIEW: 370 mm square, x
    0 at the bottom, y 185 mm at the left)."""
    return {"kind": "target", "x": 370.0 - row / 96 * 370.0, "y": 185.0 - col / 96 * 370.0}


def main() -> int:
    # 0.3 px above the row 9 / 10 boundary (pixel 40): the 8 px sprite's corner rounds 35.7 -> 36,
    # drawn centred on 40, in row 10 beside apple 1 (left of it): apple 1 comes first.
    layout = [at_pixel(60.0, 39.7), at_pixel(20.0, 41.9)]
    r0, _ = cell_f(layout[0], 24)
    d0, _ = drawn_cell_f(layout[0], 24)
    if not (abs(r0 - 39.7 / 4) < 1e-6 and abs(d0 - 10.0) < 1e-6):
        print(f"FAIL: drawn row of apple 0 {d0} (centre's {r0}), expected 10.0")
        return 1
    if first(layout, 0.0, 24) != 1:
        print(f"FAIL: R = 0 names apple {first(layout, 0.0, 24)}, the image shows apple 1 first")
        return 1
    # Below the corner's rounding: 0.6 px above the boundary, drawn centred on 39, in row 9: apple 0.
    layout[0] = at_pixel(60.0, 39.4)
    if first(layout, 0.0, 24) != 0:
        print("FAIL: an apple drawn in row 9 is not named before one in row 10")
        return 1
    # Drawn on rows 10.25 and 10.75, the same row: the left one (1) first; R = 0.5 moves them to
    # 9.75 and 10.25, so apple 0 is first.
    pair = [at_pixel(60.0, 41.0), at_pixel(20.0, 43.0)]
    if first(layout, 0.5, 24) != 0 or first(pair, 0.0, 24) != 1 or first(pair, 0.5, 24) != 0:
        print("FAIL: the footprint shift R")
        return 1
    print("ok: row_order names the apple the camera draws first, and R shifts the drawn centre")
    return 0


if __name__ == "__main__":
    sys.exit(main())
