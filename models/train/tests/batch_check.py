"""The localization trainer's batch indices (`batch_indices`): drawn with replacement by
default, exactly as the loop drew them before `--whole-small-set` existed (so the committed
cells that draw are unchanged), and with `--whole-small-set` every scene once per step when the
set is no larger than the batch, the generator left untouched for the augmentations after it.

    cd models/train && python tests/batch_check.py

Exits non-zero on the first rule broken.
"""
from __future__ import annotations

import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from mial_train.train_localization import batch_indices  # noqa: E402


def check(ok: bool, what: str) -> None:
    if not ok:
        sys.exit(f"FAIL: {what}")


def main() -> int:
    # Default: the draws the loop made before, step after step from the same generator.
    for n_set, batch in ((8, 32), (32, 32), (4096, 32)):
        ours, theirs = torch.Generator().manual_seed(3), torch.Generator().manual_seed(3)
        for _ in range(5):
            want = torch.randint(0, n_set, (min(batch, n_set),), generator=theirs)
            got = batch_indices(n_set, batch, ours)
            check(torch.equal(got, want), f"drawn indices at N = {n_set} differ from torch.randint")
    # Whole set: N = 8 and 32 (no larger than the batch of 32) are each scene once, and the
    # generator has not moved.
    for n_set in (8, 32):
        gen = torch.Generator().manual_seed(3)
        before = gen.get_state()
        got = batch_indices(n_set, 32, gen, whole_small=True)
        check(sorted(got.tolist()) == list(range(n_set)), f"whole set at N = {n_set} is {got.tolist()}")
        check(torch.equal(gen.get_state(), before), f"the whole set at N = {n_set} moved the generator")
    # Only up to the batch: at N = 33 and 4096 the option draws as before.
    for n_set in (33, 4096):
        a, b = torch.Generator().manual_seed(5), torch.Generator().manual_seed(5)
        check(torch.equal(batch_indices(n_set, 32, a, whole_small=True), batch_indices(n_set, 32, b)),
              f"--whole-small-set changed the draws at N = {n_set}")
    # --fixed-batch: the first scenes, at every size.
    check(torch.equal(batch_indices(4096, 32, torch.Generator(), fixed=True), torch.arange(32)),
          "--fixed-batch is not the first 32 scenes")
    print("batch indices: drawn as before by default, each scene once up to the batch with --whole-small-set")
    return 0


if __name__ == "__main__":
    sys.exit(main())
