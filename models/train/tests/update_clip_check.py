"""--update-clip (mial_train/update_clip.py) checked against StableAdamW's update clipping
written out here in float64 from its definition (Wortsman et al. 2023, Algorithm 1, without
weight decay): m and v bias-corrected, RMS = sqrt(mean over the tensor of g^2 / max(v_hat,
eps^2)), step = -lr / max(1, RMS / D) * m_hat / (sqrt(v_hat) + eps):

- a quiet stretch of small gradients, then one gradient 30x them: there RMS is far over D
  (the amplification the clipping is for) and the step must be Adam's divided by RMS / D;
- a second tensor with steady noisy gradients, RMS about 1 throughout, slowed only on the
  steps where it is over D;
- D = 0 must be plain torch Adam, bit for bit.

    cd models/train && VENV/bin/python tests/update_clip_check.py

Exits non-zero naming the first mismatch.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from mial_train.update_clip import UpdateClip  # noqa: E402

LR, B1, B2, EPS, D = 1e-3, 0.9, 0.999, 1e-8, 1.0


def gradients(rng: np.random.Generator, steps: int) -> list[list[np.ndarray]]:
    """Per step, gradients of a 37-element and a 5x3 tensor (odd sizes): the first quiet,
    then 30x on the last step; the second steady throughout."""
    out = []
    for t in range(steps):
        a = rng.normal(0, 1e-3, 37) * (30.0 if t == steps - 1 else 1.0)
        b = 1e-2 + rng.normal(0, 3e-3, (5, 3))
        out.append([a, b])
    return out


def reference(p0: list[np.ndarray], grads, d: float) -> tuple[list[np.ndarray], list[float]]:
    """Float64 Adam with the clipping; also each tensor's RMS on the last step."""
    p = [x.astype(np.float64).copy() for x in p0]
    m = [np.zeros_like(x) for x in p]
    v = [np.zeros_like(x) for x in p]
    ratios = []
    for t, gs in enumerate(grads, start=1):
        ratios = []
        for i, g in enumerate(gs):
            m[i] = B1 * m[i] + (1 - B1) * g
            v[i] = B2 * v[i] + (1 - B2) * g * g
            v_hat = v[i] / (1 - B2 ** t)
            step = -LR * (m[i] / (1 - B1 ** t)) / (np.sqrt(v_hat) + EPS)
            r = float(np.sqrt(np.mean(g * g / np.maximum(v_hat, EPS * EPS))))
            ratios.append(r)
            if d > 0 and r > d:
                step = step / (r / d)
            p[i] = p[i] + step
    return p, ratios


def run_torch(p0, grads, d: float) -> list[np.ndarray]:
    params = [torch.nn.Parameter(torch.tensor(x, dtype=torch.float64)) for x in p0]
    opt = torch.optim.Adam(params, lr=LR, betas=(B1, B2), eps=EPS)
    cap = UpdateClip(opt, d)
    for gs in grads:
        for p, g in zip(params, gs):
            p.grad = torch.tensor(g, dtype=torch.float64)
        cap.before()
        opt.step()
        cap.after()
    return [p.detach().numpy() for p in params]


def fail(msg: str) -> None:
    print("FAIL:", msg)
    sys.exit(1)


def main() -> None:
    rng = np.random.default_rng(7)
    p0 = [rng.normal(0, 0.1, 37), rng.normal(0, 0.1, (5, 3))]
    grads = gradients(rng, 3000)
    want, ratios = reference(p0, grads, D)
    if not ratios[0] > 10 * D:
        fail(f"the spike's RMS is {ratios[0]:.3f}: the check does not reach the clipping")
    got = run_torch(p0, grads, D)
    for i, (g, w) in enumerate(zip(got, want)):
        err = float(np.max(np.abs(g - w)))
        if not err < 1e-12:  # fails on NaN too
            fail(f"tensor {i}: clipped run differs from the hand-written Adam + cap by {err:.3e}")
    unclipped, _ = reference(p0, grads, 0.0)
    if not float(np.max(np.abs(unclipped[0] - got[0]))) > 1e-4:
        fail("the spike's step was not slowed")
    plain = run_torch(p0, grads, 0.0)
    params = [torch.nn.Parameter(torch.tensor(x, dtype=torch.float64)) for x in p0]
    opt = torch.optim.Adam(params, lr=LR, betas=(B1, B2), eps=EPS)
    for gs in grads:
        for p, g in zip(params, gs):
            p.grad = torch.tensor(g, dtype=torch.float64)
        opt.step()
    for i, (x, p) in enumerate(zip(plain, params)):
        if not np.array_equal(x, p.detach().numpy()):
            fail(f"tensor {i}: --update-clip 0 is not plain Adam")
    print(f"update_clip_check: ok (spike RMS {ratios[0]:.1f}, its step / {ratios[0] / D:.1f}; steady RMS "
          f"{ratios[1]:.2f}; off = plain Adam)")


if __name__ == "__main__":
    main()
