"""Where a bundle's f lands on recorded demonstrations, frame by frame: the Table II diagnosis.

    python models/train/heldout_f.py models/il-reach-score DEMOS/reach-val [--strip [--about-offset] | --blend]

Runs the bundle's own vision.onnx (and localize.onnx) with onnxruntime, outside mial, on every
frame of a `mial record` directory and compares f with the target the simulator recorded
(targets.npy). Prints the median and mean |f - target|, the fraction of frames beyond 0.05 and
0.1 of the image (beyond 0.1: f is on another instance or between two), and, over the frames
within 0.1, the constant offset (bias) and the spread (sd) that is left around it. --strip
adds one line per episode, a character per frame: `.` within 0.05 of the target, `o` within
0.1, `X` beyond, and the frame where the expert starts to descend marked by `|` before it --
where f is lost as the gripper covers its apple, the strip shows it. A last line measures the
same from the target moved by the median offset over all frames (the policy absorbs a constant
offset, so a network whose f sits 0.09 below every apple is still on it); --about-offset draws
the strip that way too. --blend prints, per episode, the share of the spatial softmax's mass
on the first frame that lies beyond 2.5 cells of its most probable cell (localize.onnx's
softmax map), marking the row-boundary layouts (`rb`: the
recording's `rivals_within_a_row`): where it is large, f averages two instances.
"""
import json
import sys
from pathlib import Path

import numpy as np

from onnx_bundle import locate, preprocess, sessions


def main(bundle: Path, demos: Path, strip: bool = False, about_offset: bool = False) -> None:
    vision, localize = sessions(bundle, "vision", "localize")
    err, episodes = [], []
    for ep in sorted(p for p in demos.iterdir() if p.name.startswith("ep-")):
        images = np.load(ep / "images.npy")
        x = preprocess(bundle, images)
        mine = []
        for t, target in enumerate(np.load(ep / "targets.npy")):
            mine.append(locate(vision, localize, x[t:t + 1])[0] - target)
        err += mine
        episodes.append((ep, np.array(mine)))
    err = np.array(err)
    offset = np.median(err, axis=0)
    if strip:
        for ep, mine in episodes:
            d = np.linalg.norm(mine - offset if about_offset else mine, axis=1)
            chars = ["." if e < 0.05 else "o" if e < 0.1 else "X" for e in d]
            down = np.nonzero(np.load(ep / "actions.npy")[:, 2] < 0)[0]  # dz = -1: over the target
            if len(down):
                chars.insert(int(down[0]), "|")
            print(f"{ep.name} {''.join(chars)}")
    d = np.linalg.norm(err, axis=1)
    near = d < 0.1
    print(f"{bundle.name} on {demos}: {len(d)} frames, |f - target| median {np.median(d):.3f} mean {d.mean():.3f}, "
          f"beyond 0.05: {(d > 0.05).mean():.0%}, beyond 0.1: {(~near).mean():.0%}; within 0.1: "
          f"bias (x, y) {err[near].mean(0).round(4)}, sd {err[near].std(0).round(4)}")
    r = np.linalg.norm(err - offset, axis=1)
    print(f"about the median offset {offset.round(3)}: beyond 0.05: {(r > 0.05).mean():.0%}, "
          f"beyond 0.1: {(r > 0.1).mean():.0%}")


def blend(bundle: Path, demos: Path) -> None:
    vision, localize = sessions(bundle, "vision", "localize")
    if localize is None:
        sys.exit(f"{bundle}: --blend reads a spatial-softmax bundle (no localize.onnx)")
    outcomes = json.loads((demos / "meta.json").read_text())["outcomes"]
    for k, ep in enumerate(sorted(p for p in demos.iterdir() if p.name.startswith("ep-"))):
        g = vision.run(None, {"x": preprocess(bundle, np.load(ep / "images.npy")[:1])})[0]
        p = localize.run(None, {"g": g})[1][0]  # the softmax over the cells (localize.onnx `heat`)
        i, j = np.unravel_index(p.argmax(), p.shape)
        rows, cols = np.indices(p.shape)
        off = 1.0 - p[np.hypot(rows - i, cols - j) <= 2.5].sum()
        print(f"{ep.name} {'rb' if outcomes[k]['rivals_within_a_row'] else '  '} mass off the chosen instance {off:.3f}")

if __name__ == "__main__":
    if {"-h", "--help"} & set(sys.argv[1:]):
        print(__doc__)
        sys.exit(0)
    if "--blend" in sys.argv[1:]:
        args = [v for v in sys.argv[1:] if v != "--blend"]
        sys.exit(blend(Path(args[0]), Path(args[1])) if len(args) == 2 else __doc__)
    flags = {"--strip", "--about-offset"}
    args = [v for v in sys.argv[1:] if v not in flags]
    if len(args) != 2:
        sys.exit(__doc__)
    main(Path(args[0]), Path(args[1]), "--strip" in sys.argv[1:], "--about-offset" in sys.argv[1:])
