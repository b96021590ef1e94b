"""What a bundle's policy does with f, outside mial: for f at each image column u (the target
straight ahead of the tip in x), the action the policy takes greedily at every tip y along a
line at travel height, drawn as one row of characters: `>` dy +1 (toward the robot's left),
`<` dy -1, `v` down, `.` stay, and `|` where the target f names lies. A policy that follows f
stops and goes down at the `|` of every row; one that learned the demonstrations' positions
instead stops where they were. Runs policy.onnx with onnxruntime, heads in order as eq. 1.

    python models/train/policy_map.py BUNDLE [--x 250] [--z 60] [--f-offset-v 0]

`--from-home` asks another question: with the tip where every episode starts (HOME, 220, 0,
60 mm) and f on a target at each point of the table (20 mm grid, f's offsets added), is the
first move the reach expert's (sim::task::Task::expert: each axis toward the target beyond
half a 10 mm step, down only within 15 mm)? One character per point: `o` right on dx and dy,
`x` (dx) `y` (dy) or `#` (both) wrong, `v` lowered away from the target; the count of wrong
points closes the map. Targets the demonstrations never started toward are where it fails.

    python models/train/policy_map.py BUNDLE --from-home [--f-offset-u 0] [--f-offset-v 0]
"""
import argparse
from pathlib import Path

import numpy as np
import onnxruntime as ort

VIEW_MM, Y_LEFT_MM = 370.0, 185.0  # src/sim/task.rs TASK_VIEW
HOME_MM = (220.0, 0.0, 60.0)  # src/sim/task.rs HOME
HALF_STEP_MM, DESCEND_MM = 5.0, 15.0  # half of safety.step_mm; REACH_DESCEND_MM


def greedy(sess, f, c) -> list[int]:
    """dx, dy, dz in {-1, 0, 1}: each head's most probable value given the heads before it."""
    prev = np.zeros((1, 11), np.float32)
    out = []
    for off in (0, 3, 6):
        logits = sess.run(None, {"f": f, "c": c, "prev": prev})[0][0]
        k = int(np.argmax(logits[off:off + 3]))
        prev[0, off + k] = 1.0
        out.append(k - 1)
    return out


def expert_sign(d: float) -> int:
    return 1 if d > HALF_STEP_MM else -1 if d < -HALF_STEP_MM else 0


def from_home(sess, off_u: float, off_v: float) -> None:
    """The map `--from-home` prints (module docstring)."""
    c = np.array([[HOME_MM[0] / 10, HOME_MM[1] / 10, HOME_MM[2] / 10, 0.0]], np.float32)
    ys = range(160, -161, -20)  # the image's left (y 185) first, as the camera sees it
    print("tip at HOME (220, 0, 60) mm; rows: target x (far first), columns: target y from 160 to -160 mm")
    wrong = total = 0
    for x in range(340, 79, -20):
        row = ""
        for y in ys:
            f = np.array([[(Y_LEFT_MM - y) / VIEW_MM + off_u, (VIEW_MM - x) / VIEW_MM + off_v]], np.float32)
            dx, dy, dz = greedy(sess, f, c)
            ex, ey = expert_sign(x - HOME_MM[0]), expert_sign(y - HOME_MM[1])
            near = abs(x - HOME_MM[0]) <= DESCEND_MM and abs(y - HOME_MM[1]) <= DESCEND_MM
            bad_x, bad_y, bad_z = dx != ex, dy != ey, dz < 0 and not near
            row += "v" if bad_z else "#" if bad_x and bad_y else "x" if bad_x else "y" if bad_y else "o"
            wrong += bad_x or bad_y or bad_z
            total += 1
        print(f"x {x:3d}  {row}")
    print(f"wrong first move on {wrong} of {total} targets")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bundle", type=Path)
    ap.add_argument("--x", type=float, default=250.0, help="the tip's x and the target's, mm")
    ap.add_argument("--z", type=float, default=60.0, help="the tip's height, mm (travel height 60)")
    ap.add_argument("--f-offset-v", type=float, default=0.0,
                    help="added to f's v: the localizer's constant offset, if it has one (table2.md)")
    ap.add_argument("--f-offset-u", type=float, default=0.0, help="added to f's u (with --from-home)")
    ap.add_argument("--from-home", action="store_true",
                    help="the first move from HOME toward a target at each point of the table (docstring)")
    a = ap.parse_args()
    sess = ort.InferenceSession(str(a.bundle / "policy.onnx"))
    if a.from_home:
        return from_home(sess, a.f_offset_u, a.f_offset_v)
    fv = (VIEW_MM - a.x) / VIEW_MM + a.f_offset_v
    ys = range(-150, 151, 10)
    print(f"{a.bundle}: tip at x {a.x:.0f} mm, z {a.z:.0f} mm, gripper open; y from -150 to 150 mm in 10 mm steps")
    for u in np.arange(0.10, 0.91, 0.05):
        target_y = Y_LEFT_MM - VIEW_MM * u
        row = ""
        for y in ys:
            c = np.array([[a.x / 10, y / 10, a.z / 10, 0.0]], np.float32)
            dx, dy, dz = greedy(sess, np.array([[u, fv]], np.float32), c)
            row += "v" if dz < 0 else ">" if dy > 0 else "<" if dy < 0 else "."
        mark = int(round((target_y + 150) / 10))
        row = row[:mark] + "|" + row[mark:] if 0 <= mark <= len(row) else row
        print(f"u {u:.2f} target y {target_y:5.0f}  {row}")


if __name__ == "__main__":
    main()
