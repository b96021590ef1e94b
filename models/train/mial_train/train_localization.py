"""Train one Table I method on scenes rendered by `mial synth localization`, export a bundle.

    python -m mial_train.train_localization --method score --data DATA/train --n-train 32 \
        --val DATA/val --out models/loc-score-n32

Methods (paper §III, Table I): fc, conv (regression baselines computing f inside
vision.onnx), softmax (plain spatial softmax), onehot, coord, score (the proposed one).
All share the Fig. 2 trunk, Adam, and an MSE position loss on f (unit image coordinates).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from . import loop, recipe
from .augment import shift_by_cells
from .bundle import write_bundle
from .loop import Batch, add_live_range_args, add_loop_args, level_hold_penalty, live_range_penalty
from .model import Localizer, Regression, Trunk, Vision, exported_layer
from .paste import paste_apples

MEAN, STD = (0.5, 0.5, 0.5), (0.5, 0.5, 0.5)
PRIORS = {"softmax": "none", "onehot": "one-hot", "coord": "coord", "score": "score"}
# Sharpness of the softmax over tanh-bounded g: the plain spatial softmax has no learnable
# parameter, so its 1x1 weight is fixed at this value; the other priors start from it.
SHARPNESS = 10.0


class Net(nn.Module):
    def __init__(self, method: str, size: int, sharpness: float = SHARPNESS, score_init: float = 0.0,
                 dropout: float = 0.1, prior_scale: float = 1.0, onehot_form: str = "cell"):
        super().__init__()
        self.trunk = Trunk(1, dropout)
        hg = size // 4
        if method in ("fc", "conv"):
            self.loc = None
            self.reg = Regression(method, 1, hg, hg)
        else:
            self.reg = None
            self.loc = Localizer(1, hg, hg, PRIORS[method], prior_scale=prior_scale, onehot_form=onehot_form)
            with torch.no_grad():
                if self.loc.conv is None:
                    self.loc.weight.fill_(sharpness)
                else:
                    self.loc.conv.weight.zero_()
                    self.loc.conv.weight[0, 0] = sharpness
                    self.loc.conv.bias.zero_()
                    # The softmax is blind to a common offset of its logits: this bias has no
                    # gradient but rounding noise, which Adam would turn into lr-sized steps.
                    self.loc.conv.bias.requires_grad_(False)
                if PRIORS[method] == "score":
                    self.loc.score_weight.fill_(score_init)

    def forward(self, x):
        g = self.trunk(x)
        return self.reg(g) if self.loc is None else self.loc(g)


def batch_indices(n_set: int, batch: int, gen: torch.Generator, fixed: bool = False,
                  whole_small: bool = False) -> torch.Tensor:
    """The scenes of one step: min(batch, n_set) of them drawn with replacement, or the first
    that many without drawing (`fixed`, or `whole_small` when the set is no larger than the
    batch: then every scene once). Nothing drawn leaves `gen` where it was."""
    n = min(batch, n_set)
    if fixed or (whole_small and n_set <= batch):
        return torch.arange(n)
    return torch.randint(0, n_set, (n,), generator=gen)


def load(data: Path, n: int | None = None):
    recipe.require_files(data, ("images.npy", "labels.npy", "meta.json"), "`mial synth localization`")
    images = np.load(data / "images.npy", mmap_mode="r")
    labels = np.load(data / "labels.npy")
    meta = json.loads((data / "meta.json").read_text())
    n = len(images) if n is None else n
    if n > len(images):
        sys.exit(f"{data}: has {len(images)} scenes, asked for {n}")
    x = (np.asarray(images[:n], np.float32) / 255.0 - np.asarray(MEAN, np.float32)) / np.asarray(STD, np.float32)
    x = torch.from_numpy(np.ascontiguousarray(x.transpose(0, 3, 1, 2)))
    y = torch.from_numpy(labels[:n] / meta["size"]).float()
    return x, y, np.asarray(images[:n]), meta


def accuracy(net: Net, x, y, size: int) -> float:
    """The 8 px hit rate of the layer as exported (the softmax unsoftened), on the CPU scenes
    x, y wherever the net is (a chunk at a time on a GPU)."""
    net.eval()
    at = next(net.parameters()).device
    with torch.no_grad(), exported_layer(net.loc):
        f = torch.cat([net(x[i:i + 256].to(at)).cpu() for i in range(0, len(x), 256)])
    d = (f - y).abs() * size
    net.train()
    return float(((d[:, 0] < 8) & (d[:, 1] < 8)).float().mean())


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--method", choices=["fc", "conv", "softmax", "onehot", "coord", "score"])
    ap.add_argument("--data", type=Path, help="training scenes (mial synth --split train)")
    ap.add_argument("--n-train", type=int)
    ap.add_argument("--val", type=Path, help="test scenes for the progress log (mial synth --split test)")
    ap.add_argument("--score-weight", type=float,
                    help="freeze the score map's weight at this value (paper III-F: the ordering is enforced, "
                         "not learnt); methods without a score map ignore it, so one recipe serves all six")
    ap.add_argument("--sharpness", type=float, default=SHARPNESS,
                    help="initial 1x1 weight on g (fixed for the plain softmax)")
    ap.add_argument("--score-init", type=float, default=0.0,
                    help="initial score-map weight (learnt unless --score-weight freezes it)")
    ap.add_argument("--dropout", type=float, default=0.1, help="dropout before the trunk's last 1x1 conv")
    ap.add_argument("--onehot-form", choices=["cell", "row-col"], default="cell",
                    help="onehot: a one-hot of each cell appended (cell, a free H x W table) or one of its "
                         "row and one of its column (row-col, H + W weights: the FSNS encoding the paper "
                         "cites); both export the same H x W table")
    ap.add_argument("--prior-scale", type=float, default=1.0,
                    help="scale the one-hot / coordinate maps in training (folded into their weights on "
                         "export): their weights then move prior-scale times faster under Adam")
    ap.add_argument("--shift-cells", type=int, default=0,
                    help="augment (beyond the paper): translate a scene by up to this many whole feature "
                         "cells each way, its label with it (0: off). Exact: every other apple is later in "
                         "raster order than the labelled one, which is kept whole in view")
    ap.add_argument("--shift-prob", type=float, default=0.5, help="fraction of a batch --shift-cells moves")
    ap.add_argument("--decoy-prob", type=float, default=0.0,
                    help="augment (beyond the paper): the fraction of a batch given a decoy, the labelled apple "
                         "with its hue turned by --decoy-hue degrees, pasted on blank table earlier in raster "
                         "order (not an apple: the label stays). Why: eight scenes show four of the five "
                         "distractors, and a fit that keys on the apple's shape marks the fifth (0: off)")
    ap.add_argument("--decoy-hue", type=float, nargs=2, default=(60.0, 300.0), metavar=("FROM", "TO"),
                    help="the decoy's hue turn, drawn uniformly in degrees")
    ap.add_argument("--copy-prob", type=float, default=0.0,
                    help="augment (beyond the paper): the fraction of a batch given a copy of the labelled apple "
                         "on blank table earlier in raster order; the label moves to the copy (0: off)")
    loop.add_anneal_args(ap, "Why: while the softmax is soft every cell carries mass, so the loss on f "
                         "reaches cells no training target falls in (the one-hot table's unseen quadrant); "
                         "once sharp those cells get no gradient. Measured on one-hot: not kept (table1.md)")
    ap.add_argument("--fixed-batch", action=argparse.BooleanOptionalAction, default=False,
                    help="train every step on the same first --batch scenes (no sampling; ablation of batch composition)")
    ap.add_argument("--whole-small-set", action=argparse.BooleanOptionalAction, default=False,
                    help="when the training set is no larger than --batch, train every step on all of it, "
                         "each scene once, instead of drawing that many with replacement (default: draw). "
                         "Why: eight draws from eight scenes leave about three out and repeat others, so "
                         "each step's mean target moves, and the conv baseline's head stayed on the labels' "
                         "mean for a whole run on three seeds in five at N = 8, one in three at N = 32. Only there "
                         "(run_table1.sh): the other rows fitted no better on the whole set, and FC at "
                         "N = 8 ended on a loss spike (table1.md, \"The head's plateau\")")
    add_live_range_args(ap)
    ap.add_argument("--level-target", type=float, metavar="U",
                    help="hold each map's mean pre-tanh value (its level) at U by --level-weight (off by "
                         "default; e.g. -1, where the healthy runs sit: most cells below g = 0, tanh's slope "
                         "0.42). Why: the live range holds the level only beyond its margin, and a swing "
                         "inside it can leave the one-hot table holding the softmax (collapse.md)")
    ap.add_argument("--level-weight", type=float, default=1.0,
                    help="weight of mean((mean of u over the cells - --level-target)^2)")
    ap.add_argument("--bf16-head", action=argparse.BooleanOptionalAction, default=False,
                    help="run the localizer or regression head under the autocast too")
    add_loop_args(ap, steps=1500, lr=1e-3, clip=0.0)
    return ap


def main(argv=None) -> int:
    ap = parser()
    a = recipe.parse(ap, argv, ("method", "data", "n_train", "out"))
    loop.init_distributed(a)
    torch.manual_seed(a.seed)
    torch.set_num_threads(a.threads)
    torch.set_flush_denormal(a.flush_denormal)
    x, y, raw, meta = load(a.data, a.n_train)
    size = meta["size"]
    val = load(a.val, 512) if a.val else None
    net = Net(a.method, size, a.sharpness, a.score_init, a.dropout, a.prior_scale, a.onehot_form).to(a.device)
    if a.score_weight is not None and a.method == "score":
        with torch.no_grad():
            net.loc.score_weight.fill_(a.score_weight)
        net.loc.score_weight.requires_grad_(False)
    loc_params = [p for p in net.loc.parameters() if p.requires_grad] if net.loc is not None else []
    loc_ids = {id(p) for p in loc_params}
    groups = [{"params": [p for p in net.parameters() if id(p) not in loc_ids and p.requires_grad], "lr": a.lr}]
    if loc_params:
        groups.append({"params": loc_params, "lr": a.lr_loc})
    gen = torch.Generator().manual_seed(a.seed)
    tag = f"[{a.method} n={a.n_train}]"

    def batch(step: int) -> Batch:
        if net.loc is not None:
            net.loc.temperature = loop.anneal_factor(a, step)
        idx = batch_indices(len(x), a.batch, gen, a.fixed_batch, a.whole_small_set)
        n = len(idx)
        xb, yb = x[idx], y[idx]
        if a.decoy_prob > 0 or a.copy_prob > 0:
            xb, yb = paste_apples(xb, yb, meta["sprite"], size // meta["grid"], gen, a.decoy_prob, a.copy_prob,
                                  tuple(a.decoy_hue))
        if a.shift_cells > 0:
            xb, yb, _ = shift_by_cells(xb, yb, a.shift_cells, size // meta["grid"], gen, a.shift_prob,
                                       margin_px=meta["sprite"] // 2)
        # The whole batch is drawn (and shifted) on every rank, then each trains on its share.
        mine = loop.shard(a, torch.arange(n))
        xb, yb = xb[mine].to(a.device), yb[mine].to(a.device)
        with torch.autocast(a.device.split(":")[0], dtype=torch.bfloat16, enabled=a.bf16):
            u, g = net.trunk.features(xb, a.tanh_fp32)
        # The head in f32 unless --bf16-head: score differences of neighbouring cells
        # (1/(H*W) of the score weight) vanish in bf16.
        with torch.autocast(a.device.split(":")[0], dtype=torch.bfloat16, enabled=a.bf16 and a.bf16_head):
            gh = g if a.bf16_head else g.float()
            if net.loc is None:
                f, z = net.reg(gh), None
            else:
                z, f = net.loc.logits(gh).flatten(1), net.loc(gh)
        position = ((f.float() - yb) ** 2).sum(dim=1).mean()
        loss = position + live_range_penalty(u, a.live_margin, a.live_weight)
        # The diagnostics' "loss" includes the penalties; the position loss alone is logged
        # beside it, so that a swing of the level is not read as the loss rising.
        return Batch(loss + level_hold_penalty(u, a.level_target, a.level_weight), g=g, logits=z, pre=u,
                     log={"position_loss": float(position.detach())})

    def progress(step: int) -> str:
        if val is None or a.rank != 0 or not (step % 500 == 0 or step == a.steps):
            return ""
        return f" val-acc {accuracy(net, val[0], val[1], size) * 100:.1f}%"

    t0 = time.time()
    keep = loop.run(a, groups, batch, modules=[net], trunk=net.trunk, tag=tag, every=progress, generators=(gen,))
    extra = {"kept_step": keep.step} if keep is not None else {}
    if a.rank != 0:
        return 0  # every rank holds the same weights; rank 0 exports them
    net = net.cpu().eval()
    if net.loc is not None:
        net.loc.temperature = 1.0  # (a run shorter than its anneal exports the paper's layer)
    if val is not None:
        # PyTorch's own score on the first scenes of the val stream: `cargo test` checks that
        # `mial eval` on the same stream agrees, through tract and the SIMD localizer.
        extra |= {"val_accuracy": accuracy(net, val[0], val[1], size), "val_n": len(val[0]), "val_seed": val[3]["seed"]}
        net.eval()
    rng = np.random.default_rng(a.seed)
    pick = rng.choice(len(raw), size=min(3, len(raw)), replace=False)
    golden = [np.ascontiguousarray(raw[i]) for i in pick]
    write_bundle(
        a.out, name=a.out.name, vision=Vision(net.trunk, net.reg).eval(), loc=net.loc, policy=None,
        input_hw=(size, size), mean=MEAN, std=STD, golden_images=golden, golden_states=[None] * len(golden),
        regression=a.method if a.method in ("fc", "conv") else None,
        source={"command": recipe.command("mial_train.train_localization", argv or sys.argv[1:]),
                "recipe": recipe.relative(a.recipe) or "", "data_seed": meta["seed"], "n_train": a.n_train,
                "method": a.method, "steps": a.steps, "shift_cells": a.shift_cells, "anneal_steps": a.anneal_steps,
                **({"decoy_prob": a.decoy_prob, "decoy_hue": list(a.decoy_hue)} if a.decoy_prob > 0 else {}),
                **({"copy_prob": a.copy_prob} if a.copy_prob > 0 else {}),
                "anneal_from": a.anneal_from, "cosine": a.cosine, "bf16": a.bf16,
                **({"level_target": a.level_target, "level_weight": a.level_weight} if a.level_target is not None else {}),
                "sprite": meta["sprite"], "trained": True, "seconds": round(time.time() - t0),
                "torch": torch.__version__, **({"onehot_form": a.onehot_form} if a.method == "onehot" else {}), **extra})
    print(f"wrote {a.out} in {time.time() - t0:.0f}s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
