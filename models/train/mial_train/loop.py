"""The one training loop both trainers share.

Adam over parameter groups, an optional half-cosine decay, gradient-norm clipping, the
best-window keeper, a progress line every 100 steps, and the collapse diagnostics
(`--diag FILE.jsonl`): per logged step the fraction of g cells saturated at +-1, the fraction
whose tanh gradient is exactly zero in the dtype g was computed in, the pre-tanh mean and
spread, the softmax's normalised entropy, and the gradient norm of every trunk layer.
"""
from __future__ import annotations

import argparse
import copy
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import torch
import torch.distributed as dist
from torch import nn

from . import checkpoint, update_clip



@dataclass
class Batch:
    """What a trainer's batch function hands back for one step."""

    loss: torch.Tensor
    g: torch.Tensor | None = None  # the trunk's output, in the dtype it was computed in
    logits: torch.Tensor | None = None  # the localizer's softmax logits [N, H*W]
    pre: torch.Tensor | None = None  # the trunk's pre-tanh u
    log: dict = field(default_factory=dict)  # extra numbers for the diagnostics line


class BestWindow:
    """Keeps the weights of the 100-step window with the lowest mean training loss: a run can
    collapse late (g saturated, f pinned), and its last weights are then its worst."""

    def __init__(self, modules, every: int = 100):
        self.modules, self.every = list(modules), every
        self.best, self.step, self.state, self.window = float("inf"), None, None, []

    def add(self, step: int, loss: float) -> None:
        self.window.append(loss)
        if step % self.every == 0:
            mean = sum(self.window) / len(self.window)
            if mean < self.best:
                self.best, self.step = mean, step
                self.state = [copy.deepcopy(m.state_dict()) for m in self.modules]
            self.window = []

    def restore(self) -> bool:
        """Loads the kept weights; False when no window ended (fewer steps than one window)."""
        if self.state is None:
            return False
        for m, sd in zip(self.modules, self.state):
            m.load_state_dict(sd)
        return True


def add_loop_args(ap: argparse.ArgumentParser, steps: int, lr: float, clip: float) -> None:
    """The options of the loop itself (each trainer picks its own defaults)."""
    ap.add_argument("--steps", type=int, default=steps)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--lr", type=float, default=lr)
    ap.add_argument("--lr-loc", type=float, default=5e-2, help="Adam lr of the localization layer's few parameters")
    ap.add_argument("--adam-eps", type=float, default=1e-8)
    ap.add_argument("--adam-beta2", type=float, default=0.999, metavar="B2",
                    help="Adam's second-moment decay. Why it matters: after a quiet stretch a gradient k "
                         "times the recent ones moves each weight by about (1 - 0.9) / sqrt(1 - B2) "
                         "times the lr (3.2 at 0.999, 1.0 at 0.99) and keeps moving it for tens of "
                         "steps, so one hard batch can swing the map's level. 0.99 stopped such a swing but "
                         "collapsed a coordinate-map seed at N = 8; 0.995 stopped it at no measured cost "
                         "(the Table I recipe, recipes/table1.toml; collapse.md, table1.md)")
    ap.add_argument("--last-eps", type=float, metavar="EPS",
                    help="Adam epsilon of the trunk's last 1x1 conv alone (default: --adam-eps): its "
                         "weights together set the map's level. Measured from a swing's start: 1e-3 "
                         "did not stop it, --adam-beta2 0.99 did (collapse.md)")
    ap.add_argument("--last-beta2", type=float, metavar="B2",
                    help="Adam's second-moment decay for the trunk's last 1x1 conv alone (default: "
                         "--adam-beta2): the amplification where the level is set, the rest untouched")
    ap.add_argument("--last-lr", type=float, metavar="LR",
                    help="Adam lr of the trunk's last 1x1 conv alone (default: --lr; 1e-4 did not stop "
                         "a swing either)")
    ap.add_argument("--clip", type=float, default=clip, help="gradient-norm clip (0: off)")
    ap.add_argument("--cosine", action=argparse.BooleanOptionalAction, default=False,
                    help="decay every lr to 0 over the run on a half cosine (default: constant)")
    ap.add_argument("--decay-last", type=int, default=0, metavar="STEPS",
                    help="decay every lr to 0 on a half cosine over the run's last STEPS steps only, "
                         "constant before (0: off; --cosine takes the whole run instead)")
    ap.add_argument("--keep-best", action=argparse.BooleanOptionalAction, default=False,
                    help="export the weights of the 100-step window with the lowest mean training loss")
    ap.add_argument("--diag", type=Path, help="write collapse diagnostics (JSON lines) to this file")
    ap.add_argument("--flush-denormal", action=argparse.BooleanOptionalAction, default=True,
                    help="flush denormal floats to zero (on CPUs where they take the slow path, fp32 "
                         "training ran 3x slower with them)")
    ap.add_argument("--diag-every", type=int, default=10, help="steps between diagnostics lines")
    checkpoint.add_args(ap)
    update_clip.add_args(ap)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--bf16", action=argparse.BooleanOptionalAction, default=True,
                    help="bf16 autocast for the trunk (fp32 with --no-bf16)")
    ap.add_argument("--device", default="cpu", help="cpu, or cuda when there is one (NCCL under torchrun)")
    ap.add_argument("--out", type=Path)


def add_anneal_args(ap: argparse.ArgumentParser, why: str) -> None:
    """--anneal-steps / --anneal-from, read by `anneal_factor`; `why` ends the help."""
    ap.add_argument("--anneal-steps", type=int, default=0,
                    help="soften the softmax at the start: its logits times --anneal-from at step 1, rising "
                         "linearly to x1 at this step (0: off). " + why)
    ap.add_argument("--anneal-from", type=float, default=0.05, help="the softmax's logit factor at step 1")


def anneal_factor(a, step: int) -> float:
    """The softmax's logit factor at this step under --anneal-steps (1 once it ends)."""
    if a.anneal_steps <= 0:
        return 1.0
    return min(1.0, a.anneal_from + (1.0 - a.anneal_from) * (step - 1) / a.anneal_steps)


def add_live_range_args(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--tanh-fp32", action=argparse.BooleanOptionalAction, default=False,
                    help="run the trunk's last 1x1 conv and tanh in f32 under the bf16 autocast")
    ap.add_argument("--live-margin", type=float, default=3.0,
                    help="|pre-tanh| beyond which --live-weight penalises (tanh(3) = 0.995)")
    ap.add_argument("--live-weight", type=float, default=0.0,
                    help="weight of mean(relu(|u| - margin)^2) on the trunk's pre-tanh u (0: off)")


def live_range_penalty(u: torch.Tensor, margin: float, weight: float) -> torch.Tensor:
    """Keeps the tanh in its live range: without it the position loss rewards pushing every
    background cell's pre-activation down without end, Adam turns that vanishing reward into
    full-size steps, and the target cell's u goes down with the shared last layer until its
    gradient is zero (in bf16, exactly zero beyond |u| ~ 3.5)."""
    if weight <= 0:
        return u.sum() * 0
    return weight * torch.relu(u.float().abs() - margin).pow(2).mean()


def entropy_floor_penalty(z: torch.Tensor, floor: float, weight: float) -> torch.Tensor:
    """Keeps the spatial softmax alive: a softmax whose mass sits on one cell has a zero
    gradient with respect to every logit, so nothing reaches the trunk and g freezes wherever
    it is (measured: the gradient of the trunk's last convolution fell from 4.8e-2 to exactly 0
    by step 240 of an action-only reach run, docs/experiments/collapse.md). `z` [N, cells] are
    the logits as the softmax sees them; H is normalised by log(cells), so a good peak over a
    3x3 patch of a 24x24 map has H = 0.35."""
    if floor <= 0 or z is None:
        return torch.zeros(())
    logp = torch.log_softmax(z.float(), dim=1)
    h = -(logp.exp() * logp).sum(1) / math.log(z.shape[1])
    return weight * torch.relu(floor - h).mean()


def peak_up_penalty(g: torch.Tensor, weight: float, std_floor: float = 0.05) -> torch.Tensor:
    """Asks each map to mark by a peak, not a dip: mean(relu(-skewness)) of g over the cells.
    While g's contrast is small the softmax is linear in g, so a map that lowers the target
    (f moved away from it) carries the same information as one that raises it, and which one
    forms is the seed's coin; only the peak survives the sharp softmax and the score map
    (docs/experiments/collapse.md, "A dip instead of a peak"). It fixes the sign, not what the
    peak sits on. The spread is floored at `std_floor` so that the prior stays weak while the
    contrast is still noise."""
    if weight <= 0:
        return torch.zeros(())
    return weight * torch.relu(-skewness(g, std_floor)).mean()


def level_cap_penalty(u: torch.Tensor, cap: float | None, weight: float) -> torch.Tensor:
    """Holds the map's level down: weight * mean(relu(mean of u over the cells - cap)) on the
    pre-tanh u. Why: the softmax is unchanged by adding a constant to its logits, so the action
    loss barely sees where g's cells sit as a whole (only through the tanh's curvature); Adam
    still takes lr-sized steps along that near-free direction, and once it carries the whole
    map up to +1 the tanh flattens the peak and the score map takes f to the first rows
    (docs/experiments/collapse.md, "The level nothing holds"). No position is used. What it
    does not do: leave the peak alone. Its gradient on the last convolution's weights is the
    cells' mean feature, which lowers the peak's cells most, so a cap the level reaches while
    the contrast is forming can flatten the map (seed 1 at cap 0, same record)."""
    if cap is None or weight <= 0:
        return torch.zeros(())
    return weight * torch.relu(map_level(u) - cap).mean()


def level_hold_penalty(u: torch.Tensor, target: float | None, weight: float) -> torch.Tensor:
    """Holds the map's level in place: weight * mean((mean of u over the cells - target)^2) on
    the pre-tanh u, a restoring force on the one direction the position loss is blind to (the
    softmax is unchanged by a constant added to its logits). The live-range penalty holds that
    level only beyond its margin; inside it the level still swings by a unit in ten steps, and
    a swing that flattens g leaves a learnt prior (the one-hot table) holding the softmax on one
    cell with no gradient to the trunk (docs/experiments/collapse.md, "A late collapse"). Only
    the level is held: the cells' contrast about it is the loss's to shape. It brings a swing
    back before the prior takes the softmax; it does not stop one starting ("The level held")."""
    if target is None or weight <= 0:
        return torch.zeros(())
    return weight * (map_level(u) - target).pow(2).mean()


def map_level(u: torch.Tensor) -> torch.Tensor:
    """Each map's level [N]: the mean of its pre-tanh u over the cells, in f32."""
    return u.float().flatten(1).mean(dim=1)


def skewness(g: torch.Tensor, std_floor: float) -> torch.Tensor:
    """Each map's skewness over its cells [N], its spread floored at `std_floor`."""
    v = g.float().flatten(1)
    d = v - v.mean(dim=1, keepdim=True)
    sd = d.pow(2).mean(dim=1).sqrt().clamp(min=std_floor)
    return d.pow(3).mean(dim=1) / sd.pow(3)


def diagnostics(g: torch.Tensor | None, logits: torch.Tensor | None, pre: torch.Tensor | None) -> dict:
    d = {}
    if g is not None:
        g = g.detach()
        d["g_sat_neg"] = float((g < -0.99).float().mean())
        d["g_sat_pos"] = float((g > 0.99).float().mean())
        # tanh's backward is (1 - y^2) in y's own dtype: in bf16 every |y| > 0.998 rounds to 1
        # and its gradient is exactly zero.
        d["g_dead"] = float(((1 - g * g) == 0).float().mean())
        d["g_mean"] = float(g.float().mean())
    if pre is not None:
        pre = pre.detach().float()
        d["pre_mean"], d["pre_std"] = float(pre.mean()), float(pre.std())
    if logits is not None:
        p = torch.softmax(logits.detach().float(), dim=1)
        h = -(p * torch.log(p.clamp_min(1e-30))).sum(1).mean()
        d["entropy"] = float(h / math.log(logits.shape[1]))
    return d


def grad_norms(trunk: nn.Module | None) -> dict:
    if trunk is None:
        return {}
    return {f"grad_{i}": float(m.weight.grad.norm()) for i, m in enumerate(trunk.body)
            if isinstance(m, nn.Conv2d) and m.weight.grad is not None}


def global_mean(a, v: torch.Tensor) -> torch.Tensor:
    """The mean of `v` over the ranks (the whole batch's loss: every rank keeps the same window)."""
    if a.world > 1:
        v = v.clone()
        dist.all_reduce(v)
        v /= a.world
    return v


def init_distributed(a) -> None:
    """Under `torchrun` (WORLD_SIZE > 1): joins the process group (gloo on CPU, NCCL on CUDA)
    and sets a.rank and a.world; alone, rank 0 of 1. Every rank draws the same batch indices
    (same seed) and trains on its shard of them (`shard`), so a run of W processes at global
    batch B takes the steps one process takes at batch B."""
    a.world = int(os.environ.get("WORLD_SIZE", "1"))
    a.rank = int(os.environ.get("RANK", "0"))
    if a.device.startswith("cuda") and not torch.cuda.is_available():
        raise SystemExit(f"--device {a.device}: this PyTorch sees no CUDA GPU (torch.cuda.is_available() is "
                         "False); train with --device cpu, or install a CUDA build of PyTorch on a machine with one")
    if a.world > 1 and not dist.is_initialized():
        if a.device.startswith("cuda"):
            # One GPU a process, chosen before the group forms: NCCL's communicator uses the
            # current device, which PyTorch otherwise guesses from the rank (and warns).
            a.device = f"cuda:{int(os.environ.get('LOCAL_RANK', '0'))}"
            torch.cuda.set_device(a.device)
        dist.init_process_group("nccl" if a.device.startswith("cuda") else "gloo")


def shard(a, idx: torch.Tensor) -> torch.Tensor:
    """This rank's contiguous share of a global batch (all of it when alone)."""
    if a.world == 1:
        return idx
    if len(idx) % a.world:
        raise SystemExit(f"--batch {len(idx)} does not split evenly over {a.world} processes")
    return idx.chunk(a.world)[a.rank]


class _Steps(nn.Module):
    """The trainer's batch function as a module, so DistributedDataParallel sees the forward
    pass (and averages the gradients of every parameter the batch used)."""

    def __init__(self, modules, batch_fn):
        super().__init__()
        self.parts = nn.ModuleList(modules)
        self.batch_fn = batch_fn
        self.last: Batch | None = None

    def forward(self, step: int) -> torch.Tensor:
        self.last = self.batch_fn(step)
        return self.last.loss


def ramp(step: int, start: int, steps: int) -> float:
    """0 up to step `start`, rising linearly to 1 over `steps` steps (the schedules' one shape)."""
    return min(1.0, max(0.0, (step - start) / max(steps, 1)))


def lr_factor(a, group: dict, step: int) -> float:
    """The half-cosine decay (--cosine over the run, --decay-last over its tail) times the
    group's own linear warm-up: a group may carry "warmup": (start, steps), its lr 0 up to step
    `start` and rising to full over `steps`."""
    if a.cosine:
        f = 0.5 * (1 + math.cos(math.pi * (step - 1) / a.steps))
    elif a.decay_last > 0:
        into = max(0, step - 1 - (a.steps - a.decay_last))
        f = 0.5 * (1 + math.cos(math.pi * into / a.decay_last))
    else:
        f = 1.0
    start, steps = group.get("warmup", (0, 0))
    return f * ramp(step, start, steps) if steps > 0 else f


def split_last_conv(a, groups: list[dict], trunk: nn.Module | None) -> list[dict]:
    """--last-eps / --last-beta2 / --last-lr: the trunk's last 1x1 conv moved into a group of
    its own (the rest of its group's settings kept) with that epsilon, beta2 and lr. Unchanged
    when none is given, so the groups, and the rounding of the clip's norm over them, are
    those of before."""
    if (a.last_eps is None and a.last_lr is None and a.last_beta2 is None) or trunk is None:
        return groups
    last = {id(p) for p in trunk.body[-2].parameters()}
    out = []
    for grp in groups:
        mine = [p for p in grp["params"] if id(p) in last]
        out.append({**grp, "params": [p for p in grp["params"] if id(p) not in last]})
        if mine:
            out.append({**grp, "params": mine, "eps": a.adam_eps if a.last_eps is None else a.last_eps,
                        "lr": grp["lr"] if a.last_lr is None else a.last_lr,
                        "betas": (0.9, a.adam_beta2 if a.last_beta2 is None else a.last_beta2)})
    return out


def run(a, groups: list[dict], batch_fn: Callable[[int], Batch], *, modules, trunk: nn.Module | None,
        tag: str, every: Callable[[int], str] | None = None,
        generators: tuple[torch.Generator, ...] = ()) -> BestWindow | None:
    """Train for a.steps; returns the keeper when --keep-best asked for one (restored).
    `generators` are the trainer's own random streams, saved and restored by --checkpoint and
    --resume with the global one."""
    if (a.checkpoint is None) != (a.checkpoint_at is None):
        raise SystemExit("--checkpoint FILE and --checkpoint-at STEP go together")
    groups = split_last_conv(a, groups, trunk)
    params = [p for grp in groups for p in grp["params"]]
    opt = torch.optim.Adam(groups, eps=a.adam_eps, betas=(0.9, a.adam_beta2))
    first = 1 if a.resume is None else checkpoint.load(a.resume, modules, opt, generators) + 1
    base = [grp["lr"] for grp in groups]
    cap = update_clip.UpdateClip(opt, a.update_clip)
    keep = BestWindow(modules) if a.keep_best else None
    diag = open(a.diag, "w") if a.diag is not None and a.rank == 0 else None
    steps = _Steps(modules, batch_fn)
    model = torch.nn.parallel.DistributedDataParallel(steps, find_unused_parameters=True) if a.world > 1 else steps
    t0 = time.time()
    for step in range(first, (a.steps if a.stop_after is None else min(a.steps, a.stop_after)) + 1):
        for grp, lr in zip(opt.param_groups, base):
            grp["lr"] = lr * lr_factor(a, grp, step)
        loss = model(step)
        b = steps.last
        opt.zero_grad(set_to_none=True)
        loss.backward()
        b.loss = global_mean(a, b.loss.detach())
        logging = diag is not None and (step % a.diag_every == 0 or step == 1)
        if logging:
            norms = grad_norms(trunk)
        total = torch.nn.utils.clip_grad_norm_(params, a.clip if a.clip > 0 else float("inf"))
        cap.before()
        opt.step()
        cap.after()
        if keep is not None:
            keep.add(step, b.loss.item())
        if logging:
            line = {"step": step, "loss": b.loss.item(), "grad_total": float(total), **norms,
                    **diagnostics(b.g, b.logits, b.pre), **b.log}
            if a.update_clip > 0:
                line.update(update_clipped=cap.clipped, update_rms_max=cap.largest)
            diag.write(json.dumps(line) + "\n")
            diag.flush()
        if a.rank == 0 and (step % 100 == 0 or step == a.steps):
            msg = f"{tag} step {step}/{a.steps} loss {b.loss.item():.5f} {time.time() - t0:.0f}s"
            print(msg + (every(step) if every else ""), flush=True)
        if a.checkpoint is not None and step == a.checkpoint_at and a.rank == 0:
            checkpoint.save(a.checkpoint, step, modules, opt, generators)
            print(f"{tag} saved the state after step {step} to {a.checkpoint}", flush=True)
    if diag is not None:
        diag.close()
    if keep is not None and keep.restore():
        print(f"{tag} kept the weights of steps {keep.step - 99}-{keep.step} (mean loss {keep.best:.5f})")
        return keep
    return None
