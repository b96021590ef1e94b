"""Which order a policy's choices follow: for each `mial eval rollout --json` file, how many
episodes' engaged instance the task's own rule explains (the apple whose centre, as the
camera draws it, lies in the first feature cell in raster order, `sim::task::target_index`)
against a footprint rule (the apple whose drawn centre moved up and left by R cells falls in
the first cell: R = 0 is the task's rule; R near the apple's radius, 1 cell at 96 px, is where
its pixels first meet the raster scan). Needs the outcomes' `layout` (mial eval rollout
writes it).

    python models/train/row_order.py EVAL.json [EVAL.json ...] [--grid 24] [--list]
"""
import argparse
import json
import math

VIEW_MM, Y_LEFT_MM = 370.0, 185.0  # src/sim/task.rs TASK_VIEW: x 0..370 (far edge at the top), y 185..-185
OBJECT_MM, PX_PER_CELL = 30.0, 4  # TASK_VIEW.object_mm; the Fig. 2 trunk quarters the image


def cell_f(o: dict, grid: int) -> tuple[float, float]:
    """Fractional (row, column) of an object's centre on the feature grid."""
    return (VIEW_MM - o["x"]) / VIEW_MM * grid, (Y_LEFT_MM - o["y"]) / VIEW_MM * grid


def drawn_cell_f(o: dict, grid: int) -> tuple[float, float]:
    """Fractional (row, column) of the centre the camera draws the object with: its sprite's
    corner rounded to whole pixels, half away from zero (sim/camera.rs View::drawn_centre)."""
    side = max(math.floor(OBJECT_MM / VIEW_MM * grid * PX_PER_CELL + 0.5), 2)
    half = side / 2

    def drawn(t: float) -> float:
        p = t * PX_PER_CELL - half
        return (math.copysign(math.floor(abs(p) + 0.5), p) + half) / PX_PER_CELL
    return tuple(drawn(t) for t in cell_f(o, grid))


def first(layout: list, r: float, grid: int) -> int:
    apples = [i for i, o in enumerate(layout) if o["kind"] == "target"]

    def key(i):
        row, col = drawn_cell_f(layout[i], grid)
        return math.floor(row - r), math.floor(col - r)
    return min(apples, key=key)


def explained(outs: list, r: float, grid: int) -> int:
    return sum(first(o["layout"], r, grid) == o["engaged"] for o in outs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("evals", nargs="+")
    ap.add_argument("--grid", type=int, default=24, help="feature cells per side (96 px / 4)")
    ap.add_argument("--list", action="store_true", help="print each row-boundary layout")
    a = ap.parse_args()
    rs = [k / 20 for k in range(0, 31)]
    for path in a.evals:
        d = json.load(open(path))
        outs = d["outcomes"]
        if any("layout" not in o for o in outs):
            raise SystemExit(f"{path}: outcomes without `layout` (written by an older mial)")
        rb = [o for o in outs if o["rivals_within_a_row"] > 0]
        best = max(rs, key=lambda r: (explained(outs, r, a.grid), -abs(r - 0.75)))
        print(f"{path}: {len(outs)} episodes, success {d['success_rate']:.3f}; engaged explained by the "
              f"task's rule {explained(outs, 0, a.grid)} (row boundary {explained(rb, 0, a.grid)} of {len(rb)}), "
              f"by the footprint rule at R = {best:.2f} cells {explained(outs, best, a.grid)} "
              f"(row boundary {explained(rb, best, a.grid)} of {len(rb)})")
        if a.list:
            for o in rb:
                cells = [(i, tuple(round(c, 2) for c in cell_f(x, a.grid))) for i, x in enumerate(o["layout"])
                         if x["kind"] == "target"]
                print(f"  seed {o['seed']} target {o['target']} engaged {o['engaged']} "
                      f"footprint {first(o['layout'], best, a.grid)} success {o['success']} apples (row, col) {cells}")


if __name__ == "__main__":
    main()
