"""Which way the action loss pulls f when the trunk is released: the Table II seed diagnosis.

    python -m mial_train.train_imitation --recipe recipes/il-paper-score-reach.toml --seed S \
        --steps 300 --policy-steps 0 --data DEMOS/reach --out RELEASE
    python models/train/release_pull.py RELEASE DEMOS/reach

With `--policy-first 300` the trunk is held while the policy fits the state; the bundle written
at step 300 is the network the trunk's first gradient comes from. On every demonstrated frame
this takes the teacher-forced cross-entropy of the four heads (the training loss) on the
bundle's policy.onnx, its gradient with respect to f by central differences, and reports how
often the pull (minus the gradient) points toward the target, per image axis, over the frames
where f is more than 0.1 of the image from the target, and the mean cosine of the pull with
target - f. The targets (targets.npy) are read for this report only; nothing trains on them.
Runs with onnxruntime, outside mial.
"""
import sys
from pathlib import Path

import numpy as np

from onnx_bundle import locate, preprocess, sessions

HEADS = (3, 3, 3, 2)
OFFSETS = (0, 3, 6, 9)


def heads_ce(logits: np.ndarray, cls: np.ndarray) -> float:
    out = 0.0
    for i, (off, n) in enumerate(zip(OFFSETS, HEADS)):
        z = logits[off:off + n] - logits[off:off + n].max()
        out -= z[cls[i]] - np.log(np.exp(z).sum())
    return out


def frame_pull(policy, f: np.ndarray, c: np.ndarray, cls: np.ndarray, eps: float = 1e-2) -> np.ndarray:
    prev = np.zeros((1, sum(HEADS)), np.float32)
    prev[0, np.array(OFFSETS) + cls] = 1.0  # teacher forcing: every head sees the demonstrated ones

    def loss(ff):
        return heads_ce(policy.run(None, {"f": ff, "c": c, "prev": prev})[0][0], cls)
    grad = np.zeros(2)
    for k in range(2):
        e = np.zeros((1, 2), np.float32)
        e[0, k] = eps
        grad[k] = (loss(f + e) - loss(f - e)) / (2 * eps)
    return -grad


def main(bundle: Path, demos: Path) -> None:
    vision, localize, policy = sessions(bundle, "vision", "localize", "policy")
    pulls, dirs = [], []
    for ep in sorted(p for p in demos.iterdir() if p.name.startswith("ep-")):
        images, states = np.load(ep / "images.npy"), np.load(ep / "states.npy").astype(np.float32)
        cls = np.load(ep / "actions.npy").astype(np.int64) + np.array([1, 1, 1, 0])  # dx,dy,dz -> 0..2
        x = preprocess(bundle, images)
        for t, target in enumerate(np.load(ep / "targets.npy")):
            f = locate(vision, localize, x[t:t + 1]).astype(np.float32)
            pulls.append(frame_pull(policy, f, states[t:t + 1], cls[t]))
            dirs.append(target - f[0])
    p, d = np.array(pulls), np.array(dirs)
    far = np.abs(d) > 0.1
    agree = [float((np.sign(p[far[:, k], k]) == np.sign(d[far[:, k], k])).mean()) for k in range(2)]
    cos = (p * d).sum(1) / (np.linalg.norm(p, axis=1) * np.linalg.norm(d, axis=1) + 1e-12)
    print(f"{bundle.name} on {demos}: {len(p)} frames; pull toward the target along u in {agree[0]:.0%} "
          f"of {far[:, 0].sum()} frames, along v in {agree[1]:.0%} of {far[:, 1].sum()}; "
          f"mean cos(pull, target - f) {cos.mean():+.3f}")


if __name__ == "__main__":
    if {"-h", "--help"} & set(sys.argv[1:]):
        print(__doc__)
        sys.exit(0)
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(Path(sys.argv[1]), Path(sys.argv[2]))
