"""Deliberately broken graphs for the runtime's bundle-validation tests.

    python -m mial_train.fixtures --out ../../tests/fixtures
"""
from __future__ import annotations

import argparse
from pathlib import Path

import torch

from .bundle import export_onnx
from .model import HEAD_SIZES, Policy


class _FlatPolicy(torch.nn.Module):
    """A policy whose `logits` output has rank 1 instead of the contract's [1, 11]."""

    def __init__(self):
        super().__init__()
        self.p = Policy()

    def forward(self, f, c, prev):
        return self.p(f, c, prev).reshape(-1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, required=True)
    out = ap.parse_args().out
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(0)
    args = (torch.zeros(1, 2), torch.zeros(1, 4), torch.zeros(1, sum(HEAD_SIZES)))
    export_onnx(_FlatPolicy(), args, out / "policy-rank1.onnx", ["f", "c", "prev"], ["logits"])
    print(f"wrote {out / 'policy-rank1.onnx'}")


if __name__ == "__main__":
    main()
