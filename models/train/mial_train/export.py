"""Export an untrained fixture bundle from a seed (the parity and latency bundles; trained bundles
are written by mial_train.train_localization and mial_train.train_imitation).

    python -m mial_train.export --fixture --prior score --size 32x48 --out ../parity-score
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from .bundle import write_bundle
from .model import Localizer, Policy, Trunk

MEAN, STD = (0.5, 0.5, 0.5), (0.5, 0.5, 0.5)


def fixture_images(rng: np.random.Generator, n: int, h: int, w: int) -> list[np.ndarray]:
    """Blobs on a light background: enough structure that g has distinct peaks."""
    imgs = []
    yy, xx = np.mgrid[0:h, 0:w]
    for _ in range(n):
        img = np.full((h, w, 3), 235, np.float32) + rng.normal(0, 6, (h, w, 3))
        for _ in range(rng.integers(1, 4)):
            cy, cx, r = rng.uniform(0, h), rng.uniform(0, w), rng.uniform(2, max(3, h / 6))
            mask = (yy - cy) ** 2 + (xx - cx) ** 2 < r * r
            img[mask] = rng.uniform(0, 255, 3)
        imgs.append(np.clip(img, 0, 255).astype(np.uint8))
    return imgs


def make_fixture(prior: str, h: int, w: int, channels: int, seed: int, order: str):
    torch.manual_seed(seed)
    trunk = Trunk(channels)
    # An untrained trunk's tanh output is nearly flat; widen its last layer so the
    # softmax sees real contrast and parity is tested away from the uniform case.
    with torch.no_grad():
        trunk.body[-2].weight.mul_(40.0)
    loc = Localizer(channels, h // 4, w // 4, prior, order)
    if loc.conv is not None:
        with torch.no_grad():
            loc.conv.weight.normal_(0, 2.0)
    policy = Policy()
    # Scaled so that the golden cases sample different actions, not one constant answer.
    with torch.no_grad():
        for p in policy.parameters():
            p.mul_(3.0)
    return trunk, loc, policy


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--fixture", action="store_true", help="untrained weights from --seed (parity/latency)")
    ap.add_argument("--prior", default="score", choices=["none", "one-hot", "coord", "score"])
    ap.add_argument("--order", default="raster", choices=["raster", "column-major", "reverse-raster"])
    ap.add_argument("--size", default="120x120", help="input HxW (multiple of 4)")
    ap.add_argument("--channels", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--golden", type=int, default=3)
    ap.add_argument("--name")
    ap.add_argument("--out", required=True, type=Path)
    a = ap.parse_args(argv)
    h, w = (int(v) for v in a.size.lower().split("x"))
    if not a.fixture:
        ap.error("only --fixture bundles are exported here; trained bundles are written by mial_train.train_localization and mial_train.train_imitation")
    trunk, loc, policy = make_fixture(a.prior, h, w, a.channels, a.seed, a.order)
    rng = np.random.default_rng(a.seed)
    images = fixture_images(rng, a.golden, h, w)
    states = [rng.uniform([-10, -10, 0, 0], [10, 10, 10, 1]).round().astype(np.float32) for _ in images]
    write_bundle(a.out, name=a.name or a.out.name, vision=trunk, loc=loc, policy=policy, input_hw=(h, w),
                 mean=MEAN, std=STD, golden_images=images, golden_states=states,
                 source={"command": "python -m mial_train.export " + " ".join(argv or sys.argv[1:]),
                         "data_seed": a.seed, "trained": False, "torch": torch.__version__})
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
