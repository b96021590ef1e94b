"""How each failed reach went wrong, from a rollout run with `--record-frames`: where f sat on
the first tick (nearest the named apple or another), when the arm first stepped down, how far
the tip was from the named apple then, and the lateral steps drawn on that tick. The classes
it counts separate a localizer that chose another apple from the start (f0-other) from a
policy that lowered away from the apple f marked (f0-target, down at once or later), and the
named apple's near misses (the arm lowered beside it and stayed on the floor).

    mial eval rollout --task reach --bundle B --episodes 400 --seed 2000 --json \\
        --temperature 1 --record-frames FRAMES > EVAL.json
    python models/train/reach_failures.py EVAL.json FRAMES [--f-offset-u 0.017 --f-offset-v -0.04]

f's offsets (unit image, `heldout_f.py`) are taken off f before its nearest apple is read.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
from collections import Counter
from pathlib import Path

from row_order import VIEW_MM, Y_LEFT_MM


def f_on_table(fu: float, fv: float) -> tuple[float, float]:
    """f (unit image: u across, v down) as the table point (x, y) mm it marks (TASK_VIEW)."""
    return VIEW_MM * (1.0 - fv), Y_LEFT_MM - fu * VIEW_MM


def ticks(frames: Path, seed: int) -> list[dict]:
    path = frames / f"reach-seed-{seed}" / "ticks.csv"
    if not path.exists():
        raise SystemExit(f"{path}: missing (was the rollout run with --record-frames {frames}?)")
    return list(csv.DictReader(path.open()))


def describe(o: dict, rows: list[dict], offset: tuple[float, float]) -> tuple[str, str]:
    """(class, one line) for one failed episode."""
    layout = o["layout"]
    apples = [i for i, obj in enumerate(layout) if obj["kind"] == "target"]
    fx, fy = f_on_table(float(rows[0]["f_x"]) - offset[0], float(rows[0]["f_y"]) - offset[1])
    nearest = min(apples, key=lambda i: math.hypot(layout[i]["x"] - fx, layout[i]["y"] - fy))
    down = next((k for k, r in enumerate(rows) if r["dz"] == "-1"), None)
    t = layout[o["target"]]
    kind = ("named" if o["engaged"] == o["target"] else "other") + \
        ("/f0-target" if nearest == o["target"] else "/f0-other")
    if down is None:
        return kind + "/never-down", f"{o['seed']} {kind}/never-down shortfall {o['shortfall_mm']:.0f} mm"
    kind += "/down-at-once" if down <= 1 else "/down-later"
    # state: x y z (cm) and the gripper
    x, y = (float(v) * 10.0 for v in rows[down]["state"].split()[:2])
    line = (f"{o['seed']} {kind} rivals {o['rivals_within_a_row']} first down at tick {down} "
            f"(dx {rows[down]['dx']}, dy {rows[down]['dy']}), tip {math.hypot(x - t['x'], y - t['y']):.0f} mm "
            f"from the named apple at ({t['x']:.0f}, {t['y']:.0f}), shortfall {o['shortfall_mm']:.0f} mm")
    return kind, line


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("eval", type=Path, help="mial eval rollout --json of a reach run")
    ap.add_argument("frames", type=Path, help="its --record-frames directory")
    ap.add_argument("--f-offset-u", type=float, default=0.0, help="f's offset across the image (default 0)")
    ap.add_argument("--f-offset-v", type=float, default=0.0, help="f's offset down the image (default 0)")
    a = ap.parse_args()
    d = json.loads(a.eval.read_text())
    if d.get("task") != "reach":
        raise SystemExit(f"{a.eval}: a {d.get('task')} rollout; this reads reach only")
    classes: Counter = Counter()
    for o in d["outcomes"]:
        if o["success"]:
            continue
        kind, line = describe(o, ticks(a.frames, o["seed"]), (a.f_offset_u, a.f_offset_v))
        classes[kind] += 1
        print(line)
    print(f"{sum(classes.values())} failures of {len(d['outcomes'])}:")
    for kind, n in sorted(classes.items()):
        print(f"  {kind}: {n}")


if __name__ == "__main__":
    main()
