"""--update-clip D: each tensor's lr divided by max(1, RMS / D), where RMS is the root mean
square over the tensor of g^2 / v_hat (v_hat: Adam's bias-corrected second moment, this step's
gradient included). This is StableAdamW's update clipping (Wortsman et al., 2023, "Stable and
low-precision training for large-scale vision-language models", Algorithm 1; D = 1 there),
laid over torch's own Adam step.

Why: after a quiet stretch Adam's second moment (decaying at beta2 = 0.999 over ~1000 steps)
still remembers the small gradients, so a hard batch moves every weight of a tensor by ~lr at
once, and keeps doing so while the gradients stay above that memory; at the trunk's last 1x1
conv that swings the whole map's level (collapse.md, "The swing's start"). RMS says how far
this step's gradient outruns the memory (about 1 in steady state, up to 1 / sqrt(1 - beta2) =
32 for a spike), so only those steps are slowed. Measured from a swing's start it slowed the
kick's steps, yet the swing went on (the later gradients outrun v again); a faster v, beta2 =
0.995, stopped it (collapse.md, "Capping Adam's step").
"""
from __future__ import annotations

import argparse

import torch


def add_args(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--update-clip", type=float, default=0.0, metavar="D",
                    help="StableAdamW's update clipping: each tensor's lr divided by max(1, RMS / D), "
                         "RMS the root mean square of g^2 / v_hat over it, i.e. how far this step's "
                         "gradient outruns Adam's memory of them (0: off; 1 as in StableAdamW). It "
                         "slowed a swing's first steps but did not stop the swing; --adam-beta2 "
                         "0.995 did (collapse.md, \"Capping Adam's step\")")


class UpdateClip:
    """Around `opt.step()` of a torch Adam: `before()` keeps the parameters, `after()` scales
    each tensor's step by min(1, D / RMS). No-op (and no copies) when D is 0."""

    def __init__(self, opt: torch.optim.Optimizer, d: float):
        self.opt, self.d = opt, d
        self.kept: list[list[torch.Tensor]] = []
        self.clipped, self.largest = 0, 0.0  # of the last step: tensors slowed, largest RMS

    def before(self) -> None:
        if self.d > 0:
            self.kept = [[p.detach().clone() for p in grp["params"]] for grp in self.opt.param_groups]

    @torch.no_grad()
    def after(self) -> None:
        if self.d <= 0:
            return
        self.clipped, self.largest = 0, 0.0
        for grp, kept in zip(self.opt.param_groups, self.kept):
            beta2, eps = grp["betas"][1], grp["eps"]
            for p, old in zip(grp["params"], kept):
                if p.grad is None or p not in self.opt.state:
                    continue
                st = self.opt.state[p]
                v_hat = st["exp_avg_sq"] / (1 - beta2 ** float(st["step"]))
                rms = float((p.grad.square() / v_hat.clamp(min=eps * eps)).mean().sqrt())
                self.largest = max(self.largest, rms)
                if rms > self.d:
                    p.copy_(old + (p - old) * (self.d / rms))
                    self.clipped += 1
