"""The paper's network (Fig. 2) as PyTorch modules.

The trunk turns x [N,3,H,W] into g [N,Cg,H/4,W/4]; a localization layer turns g into
f [N,2K] (normalised image coordinates, docs/bundles.md); the policy turns (f, c) into four
discrete actions, autoregressively (eq. 1).
"""
from __future__ import annotations

import contextlib

import torch
from torch import nn
import torch.nn.functional as F

# Action space of the paper: a0..a2 in {-1,0,+1} (dx, dy, dz), a3 in {open, close}.
HEAD_SIZES = (3, 3, 3, 2)
STATE_SIZE = 4  # end effector x, y, z, gripper


def conv3(cin: int, cout: int) -> nn.Conv2d:
    return nn.Conv2d(cin, cout, 3, padding=1)


class Trunk(nn.Module):
    """Conv3x3(16)-ELU-Conv3x3(32)-ELU-Conv3x3(64)-ELU-MaxPool2D-Conv3x3(64)-ELU-
    Conv3x3(128)-ELU-MaxPool2D-Conv3x3(128)-ELU-Conv3x3(128)-ELU-Dropout-Conv1x1(Cg)-Tanh."""

    def __init__(self, channels: int = 1, dropout: float = 0.1):
        super().__init__()
        self.body = nn.Sequential(
            conv3(3, 16), nn.ELU(), conv3(16, 32), nn.ELU(), conv3(32, 64), nn.ELU(),
            nn.MaxPool2d(2),
            conv3(64, 64), nn.ELU(), conv3(64, 128), nn.ELU(),
            nn.MaxPool2d(2),
            conv3(128, 128), nn.ELU(), conv3(128, 128), nn.ELU(),
            nn.Dropout(dropout),
            nn.Conv2d(128, channels, 1), nn.Tanh(),
        )
        # (down, right) pixels the image is moved by before the convolutions, edges repeated
        # (--input-shift; part of the exported graph, not of the weights).
        self.shift = (0, 0)

    def shifted(self, x: torch.Tensor) -> torch.Tensor:
        """x moved `self.shift` pixels down and right, the uncovered rows and columns repeating
        the edge (an ONNX Pad in edge mode and a Slice), the same size."""
        dy, dx = self.shift
        if dy == 0 and dx == 0:
            return x
        h, w = x.shape[-2:]
        p = F.pad(x, (max(dx, 0), max(-dx, 0), max(dy, 0), max(-dy, 0)), mode="replicate")
        y0, x0 = max(-dy, 0), max(-dx, 0)
        return p[..., y0:y0 + h, x0:x0 + w]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(self.shifted(x))

    def features(self, x: torch.Tensor, tanh_fp32: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """(u, g): the last 1x1 conv's output before the tanh, and g. With `tanh_fp32` the 1x1
        conv and the tanh run in f32 even under an autocast (the same function as `forward`)."""
        h = self.body[:-2](self.shifted(x))
        if tanh_fp32:
            with torch.autocast(x.device.type, enabled=False):
                u = self.body[-2](h.float())
        else:
            u = self.body[-2](h)
        return u, torch.tanh(u)


def cell_centres(n: int) -> torch.Tensor:
    """Coordinate of each feature-map cell centre in [0, 1] (the manifest's `unit-cell-centre`)."""
    return (torch.arange(n, dtype=torch.float32) + 0.5) / n


def score_map(h: int, w: int, order: str = "raster") -> torch.Tensor:
    """Frozen preference score S [H,W]: 0.0 at the preferred-first cell, 1.0 at the last."""
    idx = torch.arange(h * w, dtype=torch.float32)
    rank = {
        "raster": idx.reshape(h, w),
        "column-major": idx.reshape(w, h).t(),
        "reverse-raster": idx.flip(0).reshape(h, w),
    }[order]
    return rank / max(h * w - 1, 1)


class Localizer(nn.Module):
    """Spatial softmax over g with an appended prior, written as the paper describes it:
    append the prior channels to g, 1x1 bottleneck convolution, softmax over space,
    expected coordinates. `prior` is one of none, one-hot, coord, score.

    `prior_scale` multiplies the appended one-hot or coordinate maps during training, and is
    folded into their weights on export (`kernel_parameters`, localize.onnx), so the graph and
    the kernel are the paper's whatever it is. Why: Adam moves a weight by about its learning
    rate per step whatever the gradient's size, and the raster order asks the coordinate map's
    row weight for about -120 (the score map's weight): at lr 0.05 from 0 that is 2400 steps,
    more than a Table I run has. A scale of 10 gets there in a tenth of them.

    `onehot_form` is how the one-hot prior is parametrised in training. "row-col" (FSNS, the
    encoding the paper cites for it: a one-hot of the cell's row and one of its column appended,
    H + W channels) learns a weight per row and per column, so a cell's prior is row[i] + col[j]
    and cells no training target reached still get their row's and column's. "cell" appends a
    one-hot per cell (H * W channels), a free table. Both export the same contract: the H x W
    table of the folded form (docs/bundles.md), so the runtime and the graph are unchanged."""

    def __init__(self, channels: int, h: int, w: int, prior: str, order: str = "raster",
                 prior_scale: float = 1.0, onehot_form: str = "cell"):
        super().__init__()
        self.prior, self.order, self.h, self.w = prior, order, h, w
        self.prior_scale = prior_scale
        self.row_col = prior == "one-hot" and onehot_form == "row-col"
        if onehot_form not in ("cell", "row-col"):
            raise ValueError(f"onehot_form {onehot_form!r}: cell or row-col")
        extra = {"none": 0, "one-hot": 0 if self.row_col else h * w, "coord": 2, "score": 0}[prior]
        if prior == "none":
            # Plain spatial softmax: no learnable parameters (one channel, weight 1).
            self.register_buffer("weight", torch.ones(1, channels, 1, 1) / channels)
            self.conv = None
        else:
            self.conv = nn.Conv2d(channels + extra, 1, 1)
        if self.row_col:
            self.row = nn.Parameter(torch.zeros(h))
            self.col = nn.Parameter(torch.zeros(w))
        elif prior == "one-hot":
            eye = torch.eye(h * w).reshape(h * w, h, w)
            self.register_buffer("prior_maps", eye * prior_scale)
        elif prior == "coord":
            ys, xs = torch.meshgrid(cell_centres(h), cell_centres(w), indexing="ij")
            self.register_buffer("prior_maps", torch.stack([xs, ys]) * prior_scale)
        if prior == "score":
            # The score map's weight is learnt but the map itself is frozen (paper III-F);
            # starting negative means "prefer early cells" from the first step.
            self.register_buffer("prior_maps", score_map(h, w, order)[None])
            self.score_weight = nn.Parameter(torch.tensor(-8.0))
        self.register_buffer("xs", cell_centres(w))
        self.register_buffer("ys", cell_centres(h))

    def logits(self, g: torch.Tensor) -> torch.Tensor:
        n = g.shape[0]
        if self.conv is None:
            return F.conv2d(g, self.weight)
        if self.prior == "score":
            return self.conv(g) + self.score_factor * self.score_weight * self.prior_maps[None]
        if self.row_col:
            return self.conv(g) + self.row_col_table()[None, None]
        maps = self.prior_maps[None].expand(n, -1, -1, -1)
        return self.conv(torch.cat([g, maps], dim=1))

    # Training may soften the softmax (a factor on its logits below 1, train_imitation's
    # --anneal-steps) or bring the frozen score map in late (a factor on its weight,
    # --score-warmup); both are 1 whenever the layer is exported or evaluated.
    temperature = 1.0
    score_factor = 1.0
    # `--refine R` (beyond the paper; 0: off): f moved to the centroid of a second softmax,
    # sum_k refine_weights[k] g_k without the prior, over the (2R+1)^2 cells around f's cell.
    # Why: the raster score map's row step (24 raster positions, 5 logits at the paper's
    # weight) puts nearly all of an apple's mass on its first row, so f moves by whole rows as
    # the apple moves within one; inside the chosen instance's window no order is needed
    # (docs/experiments/table2.md, "f to a fraction of a cell").
    refine_radius = 0
    refine_weights: list[float] = []
    # Where the window sits: "f" (the cell f falls in) or "peak" (the first softmax's most
    # probable cell, the first on a tie as ONNX ArgMax). Where two instances share the mass f
    # lies between them and a window there holds parts of both; the peak lies on one.
    refine_centre = "f"
    # `--track-weight A --track-sigma S` (beyond the paper; 0: off): on every frame but an
    # episode's first, A exp(-d^2 / 2 S^2) added to the logits, d the distance in cells from
    # each cell's centre to the last frame's first-softmax f (`track_bias`, `first`); the runtime's is localize::track.
    # Why: above its target the gripper hides part of it, and another apple a row lower but
    # further left wins the raster order (docs/experiments/table2.md, "The instance kept from
    # tick to tick"). Not part of localize.onnx, which locates one frame on its own.
    track_weight = 0.0
    track_sigma = 0.0

    def track_bias(self, last: torch.Tensor) -> torch.Tensor:
        """The logits' bump [N, H*W] around each row of `last` [N, 2] (unit image coordinates)."""
        dx = (self.xs[None, None, :] - last[:, 0, None, None]) * self.w
        dy = (self.ys[None, :, None] - last[:, 1, None, None]) * self.h
        bump = self.track_weight * torch.exp(-(dx ** 2 + dy ** 2) / (2.0 * self.track_sigma ** 2))
        return bump.reshape(len(last), self.h * self.w)

    def first(self, g: torch.Tensor, last: torch.Tensor | None = None):
        """The first softmax: its f [N, 2], map p [N, H, W] and logits z [N, H*W]; with `last`
        (the previous frame's first-softmax f of each) and tracking on, the logits get
        `track_bias(last)`. The bump sits on the first softmax's f, not the refined one: the
        refined f lies inside the apple, below its first row, and a bump there pulls the next
        frame's peak, window and f further down it, tick after tick."""
        n = g.shape[0]
        z = self.logits(g).reshape(n, self.h * self.w)
        if last is not None and self.track_weight > 0:
            z = z + self.track_bias(last)
        if self.temperature != 1.0:
            z = z * self.temperature
        p = torch.softmax(z, dim=1).reshape(n, self.h, self.w)
        fx = (p.sum(dim=1) * self.xs).sum(dim=1)
        fy = (p.sum(dim=2) * self.ys).sum(dim=1)
        return torch.stack([fx, fy], dim=1), p, z

    def forward(self, g: torch.Tensor, return_map: bool = False, last: torch.Tensor | None = None):
        f, p, z = self.first(g, last)
        if self.refine_radius > 0:
            f = self.refine(g, f, z)
        return (f, p) if return_map else f

    def refine(self, g: torch.Tensor, f: torch.Tensor, z: torch.Tensor | None = None) -> torch.Tensor:
        """The `refine_radius` step (above) on the first softmax's f and, for the peak centre,
        its logits z [N, H*W]; the runtime's is localize::refine, this graph its reference
        (localize.onnx)."""
        n, r = g.shape[0], self.refine_radius
        if self.refine_centre == "peak":
            at = torch.argmax(z, dim=1).to(torch.float32)
            row = torch.floor(at / self.w)
            col = at - row * self.w
        else:
            col = torch.floor(f[:, 0] * self.w).clamp(0, self.w - 1)
            row = torch.floor(f[:, 1] * self.h).clamp(0, self.h - 1)
        cols = torch.arange(self.w, dtype=torch.float32)
        rows = torch.arange(self.h, dtype=torch.float32)
        near = (((rows[None, :] - row[:, None]).abs() <= r)[:, :, None]
                & ((cols[None, :] - col[:, None]).abs() <= r)[:, None, :])
        wts = torch.tensor(self.refine_weights, dtype=g.dtype)
        z = (g * wts[None, :, None, None]).sum(dim=1)
        z = torch.where(near, z, torch.full_like(z, -1e30)).reshape(n, self.h * self.w)
        q = torch.softmax(z, dim=1).reshape(n, self.h, self.w)
        return torch.stack([(q.sum(dim=1) * self.xs).sum(dim=1), (q.sum(dim=2) * self.ys).sum(dim=1)], dim=1)

    def row_col_table(self) -> torch.Tensor:
        """The row / column one-hot weights as the H x W table they add to the logits."""
        return (self.row[:, None] + self.col[None, :]) * self.prior_scale

    def kernel_parameters(self) -> dict:
        """The folded form docs/bundles.md fixes: logits = sum_k w_k g_k + P."""
        if self.conv is None:
            w = self.weight.flatten()
            return {"weights": w.tolist(), "bias": 0.0}
        w = self.conv.weight.detach().flatten()
        c = w.numel() - (self.h * self.w if self.prior == "one-hot" and not self.row_col
                         else 2 if self.prior == "coord" else 0)
        out = {"weights": w[:c].tolist(), "bias": float(self.conv.bias.detach())}
        # The maps were scaled by prior_scale: their weights in the exported form are scaled back.
        if self.row_col:
            out["table"] = self.row_col_table().detach().flatten().tolist()
        elif self.prior == "one-hot":
            out["table"] = (w[c:] * self.prior_scale).tolist()
        elif self.prior == "coord":
            out["a"], out["b"] = float(w[c] * self.prior_scale), float(w[c + 1] * self.prior_scale)
        elif self.prior == "score":
            out["score_weight"] = float(self.score_weight.detach())
        if self.refine_radius > 0:
            out["refine_radius"], out["refine_weights"] = self.refine_radius, list(self.refine_weights)
            if self.refine_centre != "f":
                out["refine_centre"] = self.refine_centre
        if self.track_weight > 0:
            out["track_weight"], out["track_sigma"] = float(self.track_weight), float(self.track_sigma)
        return out


@contextlib.contextmanager
def exported_layer(loc):
    """The localizer as it will be exported (no softening, the whole score map) for the span."""
    saved = (loc.temperature, loc.score_factor) if loc is not None else None
    if loc is not None:
        loc.temperature, loc.score_factor = 1.0, 1.0
    try:
        yield
    finally:
        if loc is not None:
            loc.temperature, loc.score_factor = saved


# The paper's control layers (Fig. 2): FC16-ReLU-FC7-ReLU, each head FC8-ReLU.
PAPER_WIDTHS = (16, 7, 8)


class Policy(nn.Module):
    """(f, c) -> FC16-ReLU-FC7-ReLU -> h; head i: (h, one-hot a_<i) -> FC8-ReLU-FC(3|2).

    `forward` takes the previous actions as one concatenated one-hot vector `prev`
    [N, 11] and returns all heads' logits [N, 11]; head i reads only the slots of the
    heads before it, so calling it once per head while filling `prev` in is eq. (1).
    `widths` (first, second, head hidden layer) defaults to the paper's (16, 7, 8); other
    widths keep the same inputs, outputs and bundle contract."""

    def __init__(self, f_size: int = 2, state_size: int = STATE_SIZE, widths: tuple[int, int, int] = PAPER_WIDTHS):
        super().__init__()
        w1, w2, wh = widths
        self.trunk = nn.Sequential(nn.Linear(f_size + state_size, w1), nn.ReLU(), nn.Linear(w1, w2), nn.ReLU())
        self.offsets = [sum(HEAD_SIZES[:i]) for i in range(len(HEAD_SIZES))]
        self.heads = nn.ModuleList(
            nn.Sequential(nn.Linear(w2 + self.offsets[i], wh), nn.ReLU(), nn.Linear(wh, size))
            for i, size in enumerate(HEAD_SIZES)
        )

    def forward(self, f: torch.Tensor, c: torch.Tensor, prev: torch.Tensor) -> torch.Tensor:
        h = self.trunk(torch.cat([f, c], dim=1))
        return torch.cat([self.head(i, h, prev) for i in range(len(self.heads))], dim=1)

    def head(self, i: int, h: torch.Tensor, prev: torch.Tensor) -> torch.Tensor:
        """Head i's logits from the shared layers' h and the one-hot slots of the heads before it."""
        return self.heads[i](torch.cat([h, prev[:, : self.offsets[i]]], dim=1))


class PolicyEnsemble(nn.Module):
    """K policies fitted on the same f and state, exported as one policy.onnx with the same
    contract: each head's logits are the log of the members' mean probabilities, so drawing at
    T = 1 draws from their mixture and greedy takes its mode. Why: fitted on 135 frames one
    policy's draw of initial weights moves reach success by about 5 points (table2.md); the
    mean of K draws does not depend on one of them. Beyond the paper, which fits one; measured
    on five reach networks, K = 5 gains nothing: the members fail on the same layouts."""

    def __init__(self, members: list[nn.Module]):
        super().__init__()
        self.members = nn.ModuleList(members)
        self.offsets = members[0].offsets

    def forward(self, f: torch.Tensor, c: torch.Tensor, prev: torch.Tensor) -> torch.Tensor:
        outs = [m(f, c, prev) for m in self.members]
        heads = []
        for off, size in zip(self.offsets, HEAD_SIZES):
            p = torch.stack([torch.softmax(o[:, off:off + size], dim=1) for o in outs]).mean(dim=0)
            # A probability that underflows would make a logit -inf, which the runtime refuses
            # (a non-finite value holds the arm): floor it far below any decision's scale.
            heads.append(torch.log(p.clamp_min(1e-30)))
        return torch.cat(heads, dim=1)


class GatedPolicy(nn.Module):
    """Two policies fitted on the same f and state, exported as one policy.onnx with the same
    contract: `behind`'s logits where f lies more than `margin` (unit image) below the image
    point under the tip plus f's own offset down the image -- the target nearer the robot than
    the tip along the table's x -- and `ahead`'s elsewhere (`--policy-gate-reverse`, beyond the
    paper). Why: the policy stage fitted with `--policy-reverse-x` learns the targets behind the
    tip that the demonstrations hardly show and loses on the others (table2.md, "Targets behind
    the tip, once more"); the gate keeps each where it was the better. The gate reads only f and
    the state, so every head of one decision sees the same member."""

    def __init__(self, ahead: nn.Module, behind: nn.Module, view: dict, f_offset_v: float, margin: float):
        super().__init__()
        self.ahead, self.behind = ahead, behind
        self.offsets = ahead.offsets
        dv = view["x_near"] - view["x_far"]
        # The tip's v, unit image, from its x in cm (augment.calibration's v row), plus the offset.
        self.v_scale, self.v_origin = 10.0 / dv, view["x_far"] / dv - f_offset_v
        self.margin = margin

    def forward(self, f: torch.Tensor, c: torch.Tensor, prev: torch.Tensor) -> torch.Tensor:
        tip_v = c[:, 0:1] * self.v_scale - self.v_origin
        back = (f[:, 1:2] - tip_v) > self.margin
        return torch.where(back, self.behind(f, c, prev), self.ahead(f, c, prev))


class Vision(nn.Module):
    """What vision.onnx computes: the trunk, and for the regression baselines their head too
    (then the graph's output is f instead of g)."""

    def __init__(self, trunk: Trunk, reg: "Regression | None" = None):
        super().__init__()
        self.trunk, self.reg = trunk, reg

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        g = self.trunk(x)
        return g if self.reg is None else self.reg(g)


class Regression(nn.Module):
    """The Table I baselines that compute f inside the vision graph."""

    def __init__(self, kind: str, channels: int, h: int, w: int):
        super().__init__()
        if kind == "fc":
            self.net = nn.Sequential(nn.Flatten(), nn.Linear(channels * h * w, 1024), nn.ELU(),
                                     nn.Linear(1024, 128), nn.ELU(), nn.Linear(128, 2))
        elif kind == "conv":
            c = 32
            self.net = nn.Sequential(
                conv3(channels, c), nn.ELU(), conv3(c, c), nn.ELU(), conv3(c, c), nn.ELU(), nn.MaxPool2d(2),
                conv3(c, c), nn.ELU(), conv3(c, c), nn.ELU(), nn.MaxPool2d(2),
                conv3(c, c), nn.ELU(), conv3(c, c), nn.ELU(), nn.Conv2d(c, c, 1), nn.ELU(), nn.Conv2d(c, 2, 1),
                nn.AdaptiveAvgPool2d(1), nn.Flatten())
        else:
            raise ValueError(kind)

    def forward(self, g: torch.Tensor) -> torch.Tensor:
        return self.net(g)
