"""Train the full Fig. 2 network end to end on demonstrations from `mial record`, export a bundle.

    python -m mial_train.train_imitation --method score --data DEMOS/reach --out models/il-reach-score

Methods (paper §IV-B, Table II):
  score  the proposed network: trunk -> g -> spatial softmax with the raster score map -> f
         -> autoregressive policy (FC16-ReLU-FC7-ReLU, one small head per action)
  fc     the baseline: the same trunk, FC1024-ELU-FC128-ELU-FC2 maps g to f, same policy
Teacher forcing (eq. 1): head i sees the demonstrated actions of heads 0..i-1 one-hot, and
the loss is the sum of the four heads' cross-entropies. With --aux-f 0 nothing supervises f:
whatever localization appears, appears from imitating the actions (the paper's setting).
--aux-f W adds W times the squared error of f against the target's position the simulator
recorded (targets.npy): privileged at training only, never an input, same for both methods.
--policy-steps K then freezes the vision half and fits the policy alone, full batch, on the f
the frozen network produces for every demonstrated frame: end to end, the 16-7 policy sees an
f that moves under it and stops at 0.63-0.89 accuracy on dx/dy; on a fixed f it fits the
demonstrations exactly in seconds. --val DIR reports |f - target| and the per-head accuracy
on held-out demonstrations (e.g. `mial record --seed 1000`), so over-fitting shows.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from . import loop, recipe
from .augment import (calibration, mirror_scene, occlude, occlude_at, reverse_x, shift_by_cells, shift_scene, shift_table,
                      tip_point)
from .bundle import read_policy, read_trunk, write_bundle
from .loop import (Batch, add_live_range_args, add_loop_args, entropy_floor_penalty, level_cap_penalty,
                   live_range_penalty, peak_up_penalty, skewness)
from .model import HEAD_SIZES, GatedPolicy, Localizer, Policy, PolicyEnsemble, Regression, Trunk, Vision, exported_layer

MEAN, STD = (0.5, 0.5, 0.5), (0.5, 0.5, 0.5)
# Action values of each head (bundle.ACTION_HEADS) -> class index.
OFFSETS = [sum(HEAD_SIZES[:i]) for i in range(len(HEAD_SIZES))]
DZ_DOWN = 0  # class index of dz = -1 (values -1, 0, +1)


class NormalisedPolicy(Policy):
    """The paper's policy with f and c standardised inside the graph: the state contract stays
    cm and 0/1, f stays unit image coordinates, while the first layer sees inputs of unit scale
    (without it, c in cm drowns f in [0, 1] and the policy learns to ignore the image)."""

    def __init__(self, mean, std):
        super().__init__()
        self.register_buffer("c_mean", torch.as_tensor(mean, dtype=torch.float32))
        self.register_buffer("c_std", torch.as_tensor(std, dtype=torch.float32))

    def forward(self, f, c, prev):
        return super().forward((f - 0.5) / 0.25, (c - self.c_mean) / self.c_std, prev)


class RelativePolicy(NormalisedPolicy):
    """`--policy-input relative` (beyond the paper): the first layer sees f minus the point of
    the image straight below the tip (the camera's calibration, meta.json's view_mm, fixed
    inside the graph) in place of f, with c as before. The pair is an invertible linear map of
    (f, c), so the policy can express what the paper's can and the bundle's contract is
    unchanged; what changes is which function 135 frames pick: the expert's moves depend on
    the target relative to the tip, and with that difference as an input a move the
    demonstrations made from one place is the same input from another."""

    def __init__(self, mean, std, view: dict):
        super().__init__(mean, std)
        scale, origin = calibration(view)  # fixed inside the graph, so the contract stays (f, c, prev)
        self.register_buffer("tip_scale", scale)
        self.register_buffer("tip_origin", origin)

    def forward(self, f, c, prev):
        tip = c[:, [1, 0]] * self.tip_scale - self.tip_origin
        return Policy.forward(self, (f - tip) / 0.25, self.state(c), prev)

    def state(self, c):
        """What the first layer sees of the state: all of it, standardised."""
        return (c - self.c_mean) / self.c_std


class DisplacementPolicy(RelativePolicy):
    """`--policy-input displacement` (beyond the paper): as `relative`, and the tip's x and y
    hidden from the first layer while the gripper is open, so the policy sees only where the
    target lies from the tip, the tip's height and the gripper. Why: reach's expert, and every
    task's expert before the grasp, moves by the target relative to the tip alone
    (sim::task::Task::expert); with the tip's place on the table as an input, 135 frames let
    the policy tie its moves to where the demonstrations happened to be, and a target near the
    robot and to one side, a displacement from the start no demonstration made, is answered
    wrongly (table2.md, "Four hundred fresh layouts"). Closed, the carry goes to the table's
    drop line, so x and y come back. Same bundle contract: the mask is inside policy.onnx.
    Measured on reach, it rolls out worse than `relative` (table2.md, "The tip's place on the
    table as an input"): f's error from its apple depends on where in the image the apple lies,
    and the tip's place is what lets the policy correct for it."""

    def state(self, c):
        s = super().state(c)
        closed = (c[:, 3:4] >= 0.5).to(s.dtype)
        return torch.cat([s[:, :2] * closed, s[:, 2:]], dim=1)


# The largest offset across the image (unit image coordinates) `--policy-mirror` accepts: the
# mirror flips f's offset, so mirrored frames mark the apple twice as far from where the plain
# ones do; at 0.04 that is 30 mm, beyond the 2 cm reach asks for.
MIRROR_OFFSET_LIMIT = 0.04


def f_offset(fs, c, episode, view: dict, axis: int, cls=None) -> float:
    """The median over the demonstrations' last frames of f minus the image point below the
    tip along image axis `axis` (0: u, across; 1: v, down): where the expert ends, its tip is
    over its target (within the task's 2 cm), so this is f's own offset from its apple. With
    `cls`, at each episode's first frame the expert lowers on instead (within 15 mm of its
    target on both axes, before the gripper comes down over the apple). Down the image on the
    committed reach network: +0.057 at the last frames, +0.069 at the first lowering ones, and
    +0.043 against the simulator's positions while it approaches (table2.md, "f to a fraction
    of a cell, and a target behind the tip")."""
    if cls is None:
        at = np.r_[np.nonzero(np.diff(episode))[0], len(episode) - 1]
    else:
        down = (cls[:, 2] == DZ_DOWN).numpy()
        at = np.array([np.nonzero((episode == e) & down)[0][0] for e in np.unique(episode)
                       if ((episode == e) & down).any()])
    at = torch.as_tensor(at)
    return float((fs[at, axis] - tip_point(c[at], view)[:, axis]).median())


def approach_offset(fs, c, episode, view: dict) -> float:
    """f's offset down the image for `--reverse-about approach`: the median over the
    demonstrations of the first frame's f (the arm at its start, nothing over the apple) minus
    the image point below the tip where the expert's approach ends -- the first frame with the
    gripper closed (pick-and-place closes only once centred within half a step), else the
    episode's last (reach ends within its 2 cm). Read at the first lowering frame instead
    (`lowering`), f is where the network puts an apple the gripper is coming over."""
    firsts, ends = [], []
    for e in np.unique(episode):
        idx = np.nonzero(episode == e)[0]
        closed = idx[(c[idx, 3] >= 0.5).numpy()]
        firsts.append(idx[0])
        ends.append(closed[0] if len(closed) else idx[-1])
    tip_v = tip_point(c[torch.as_tensor(ends)], view)[:, 1]
    return float((fs[torch.as_tensor(firsts), 1] - tip_v).median())


def reverse_args(a, view: dict, on: bool | None = None) -> tuple[float, float, bool, bool] | None:
    """`augment.reverse_x`'s offset, least displacement (unit image), frame choice and mode;
    None when the reversal is off (`on`, default --policy-reverse-x)."""
    if not (a.policy_reverse_x if on is None else on):
        return None
    return a.reverse_offset_v, a.reverse_min_mm / abs(view["x_near"] - view["x_far"]), a.reverse_moving, a.reverse_append


def mirror_offset(fs, c, episode, view: dict, about: str, data) -> float:
    """f's offset across the image, for `--policy-mirror`; with `--mirror-about camera`, refuses
    a network whose f sits farther than MIRROR_OFFSET_LIMIT off its apple across the image. The
    offset is read from the demonstrations alone: at each episode's last frame the expert's tip
    is over its target (within the task's 2 cm), so the median of f minus the image point below
    the tip estimates it (the committed reach network: -0.025 there, -0.014 against the
    simulator's positions; a network at -0.065 there, -0.052, rolled out 49.5 % mirrored,
    docs/experiments/table2.md "Four hundred fresh layouts")."""
    offset = f_offset(fs, c, episode, view, 0)
    print(f"--policy-mirror: f's offset across the image, from the demonstrations' last frames: {offset:+.3f}",
          flush=True)
    if about == "camera" and abs(offset) > MIRROR_OFFSET_LIMIT:
        sys.exit(f"--policy-mirror: on {data} this network's f sits {offset:+.3f} of the image across from the "
                 f"tip at the demonstrations' end (limit {MIRROR_OFFSET_LIMIT}); mirrored about the camera's "
                 "centre line, frames would mark the apple twice that far off. Mirror about f's own line "
                 "(--mirror-about f) or leave the mirror off")
    return offset


def new_policy(a, mean, std, meta) -> NormalisedPolicy:
    """The policy `--policy-input` asks for, standardised by the demonstrations' state."""
    if a.policy_input in ("relative", "displacement"):
        if "view_mm" not in meta:
            sys.exit(f"--policy-input {a.policy_input}: {a.data} has no camera calibration (meta.json view_mm)")
        kind = RelativePolicy if a.policy_input == "relative" else DisplacementPolicy
        return kind(mean, std, meta["view_mm"])
    return NormalisedPolicy(mean, std)


def load(data: Path):
    """A `mial record` directory, or `lerobot:PATH` (a LeRobotDataset, mial_train.lerobot)."""
    if str(data).startswith("lerobot:"):
        from . import lerobot

        raw, states, a, targets, episode, meta = lerobot.load(Path(str(data)[len("lerobot:"):]))
    else:
        recipe.require_files(data, ("meta.json",), "`mial record`")
        meta = json.loads((data / "meta.json").read_text())
        eps = sorted(p for p in data.iterdir() if p.is_dir() and p.name.startswith("ep-") and "." not in p.name)
        if not eps:
            sys.exit(f"{data}: no ep-NNN directories (record them with `mial record`)")
        for ep in eps:
            recipe.require_files(ep, tuple(f"{k}.npy" for k in ("images", "states", "actions", "targets")),
                                 "`mial record`")
        arrays = [[np.load(ep / f"{k}.npy") for ep in eps] for k in ("images", "states", "actions", "targets")]
        raw, states, a, targets = (np.concatenate(v) for v in arrays)
        episode = np.concatenate([np.full(len(v), i) for i, v in enumerate(arrays[2])])
    x = (raw.astype(np.float32) / 255.0 - np.asarray(MEAN, np.float32)) / np.asarray(STD, np.float32)
    x = torch.from_numpy(np.ascontiguousarray(x.transpose(0, 3, 1, 2)))
    c = torch.from_numpy(np.asarray(states, np.float32))
    cls = torch.from_numpy(np.asarray(a, np.int64) + np.array([1, 1, 1, 0])).long()  # dx,dy,dz -> 0..2
    tgt = torch.from_numpy(np.asarray(targets, np.float32))
    return x, c, cls, tgt, raw, np.asarray(states, np.float32), meta, np.asarray(episode)


def approach_frames(cls: torch.Tensor, episode: np.ndarray) -> torch.Tensor:
    """Indices of each episode's frames up to the end of its first descent (the first run of
    demonstrated dz = -1; the whole episode if it never goes down): the way to the object,
    where the image decides the action. Read from the demonstrated actions alone."""
    keep = []
    for e in np.unique(episode):
        rows = np.flatnonzero(episode == e)
        down = (cls[rows, 2] == 0).numpy()  # dz class 0 is -1
        if not down.any():
            keep.append(rows)
            continue
        first = int(np.argmax(down))
        rest = down[first:]  # the descent, then what follows it
        keep.append(rows[:first + (len(rest) if rest.all() else int(np.argmin(rest)))])
    return torch.from_numpy(np.concatenate(keep))


def one_hot_prev(cls: torch.Tensor) -> torch.Tensor:
    prev = torch.zeros(len(cls), sum(HEAD_SIZES))
    for h, off in enumerate(OFFSETS):
        prev[torch.arange(len(cls)), off + cls[:, h]] = 1.0
    return prev


def heads_loss(logits: torch.Tensor, cls: torch.Tensor, reduction: str = "mean",
               descent_lateral: float = 1.0) -> torch.Tensor:
    """Eq. 1 under teacher forcing: the sum of the four heads' cross-entropies. With
    `descent_lateral` below 1 the dx and dy terms of frames whose demonstrated dz is -1 count
    that much (--descent-lateral-weight)."""
    if descent_lateral == 1.0:
        return sum(F.cross_entropy(logits[:, off:off + n], cls[:, i], reduction=reduction)
                   for i, (off, n) in enumerate(zip(OFFSETS, HEAD_SIZES)))
    down = cls[:, 2] == DZ_DOWN
    lateral = torch.where(down, descent_lateral, 1.0)
    total = sum((F.cross_entropy(logits[:, off:off + n], cls[:, i], reduction="none") * (lateral if i < 2 else 1.0)).sum()
                for i, (off, n) in enumerate(zip(OFFSETS, HEAD_SIZES)))
    return total / len(cls) if reduction == "mean" else total


def f_corr(f: torch.Tensor, tgt: torch.Tensor) -> dict:
    """The batch's correlation of f with the target per image axis (diagnostics only): a code
    that marks the target by a dip instead of a peak reads as a negative one."""
    df, dt = f - f.mean(0), tgt - tgt.mean(0)
    r = (df * dt).sum(0) / (df.norm(dim=0) * dt.norm(dim=0)).clamp(min=1e-12)
    return {"f_corr_x": float(r[0]), "f_corr_y": float(r[1])}


def locate(vision, loc, x: torch.Tensor) -> torch.Tensor:
    with torch.no_grad():
        return torch.cat([(loc(vision(x[i:i + 128])) if loc is not None else vision(x[i:i + 128]))
                          for i in range(0, len(x), 128)])


def locate_tracked(vision, loc, x: torch.Tensor, episode: np.ndarray) -> torch.Tensor:
    """f of each frame in recording order, the last frame's first-softmax f of the same
    episode ahead (`Localizer.track_bias`, `Localizer.first`), as the runtime locates a rollout tick after tick; with tracking
    off, `locate`."""
    if loc is None or loc.track_weight <= 0:
        return locate(vision, loc, x)
    with torch.no_grad():
        g = torch.cat([vision(x[i:i + 128]) for i in range(0, len(x), 128)])
        out, last = torch.empty(len(x), 2), None
        for t in range(len(x)):
            if t > 0 and episode[t] != episode[t - 1]:
                last = None
            f, _, z = loc.first(g[t:t + 1], last)
            out[t] = (loc.refine(g[t:t + 1], f, z) if loc.refine_radius > 0 else f)[0]
            last = f
    return out


def head_accuracy(policy, fs, c, cls, prev) -> list[float]:
    with torch.no_grad():
        logits = policy(fs, c, prev)
    return [float((logits[:, off:off + n].argmax(1) == cls[:, i]).float().mean())
            for i, (off, n) in enumerate(zip(OFFSETS, HEAD_SIZES))]


def fit_policy(policy, fs, c, cls, prev, steps: int, lr: float, tag: str,
               view: dict | None = None, shift_mm: float = 0.0, seed: int = 0, mirror: float | None = None,
               reverse: tuple[float, float, bool, bool] | None = None, cosine: bool = False, decay: float = 0.0) -> None:
    # AdamW only when asked: plain Adam keeps every recipe's fit as it was.
    opt = torch.optim.AdamW(policy.parameters(), lr=lr, weight_decay=decay) if decay > 0 else \
        torch.optim.Adam(policy.parameters(), lr=lr)
    gen = torch.Generator().manual_seed(seed)
    policy.train()
    for step in range(1, steps + 1):
        if cosine:
            # The augmentations draw a new table shift and mirror every step, so at a constant lr
            # the last step's draw decides where the weights stop; decayed, they settle.
            opt.param_groups[0]["lr"] = lr * 0.5 * (1.0 + math.cos(math.pi * (step - 1) / steps))
        f1, c1, cls1, prev1 = (fs, c, cls, prev) if mirror is None else mirror_scene(fs, c, cls, prev, view, gen, mirror)
        if reverse is not None:
            f1, c1, cls1, prev1 = reverse_x(f1, c1, cls1, prev1, view, gen, *reverse)
        if shift_mm > 0:
            f1, c1 = shift_scene(f1, c1, view, shift_mm, gen)
        logits = policy(f1, c1, prev1)
        loss = heads_loss(logits, cls1)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if step % 1000 == 0 or step == steps:
            print(f"{tag} policy step {step}/{steps} loss {loss.item():.4f}", flush=True)
    policy.eval()


def fit_policies(a, policy, fs, c, cls, prev, meta, tag):
    """The --policy-steps stage: `policy` fitted on the frozen network's f, and with
    --policy-ensemble K, K - 1 more drawn fresh (seeds seed+1 ...) and fitted the same way."""
    members = [policy]
    for k in range(1, a.policy_ensemble):
        torch.manual_seed(a.seed + k)
        members.append(new_policy(a, policy.c_mean, policy.c_std, meta))
    for k, member in enumerate(members):
        name = tag if a.policy_ensemble == 1 else f"{tag} member {k + 1}/{a.policy_ensemble}"
        fit_stage(a, member, (fs, c, cls, prev), meta, name, a.seed + k, reverse_args(a, meta["view_mm"]))
    if a.policy_gate_reverse is not None:
        return gate_reverse(a, policy, fs, c, cls, prev, meta, tag)
    return policy if len(members) == 1 else PolicyEnsemble(members).eval()


def fit_stage(a, member, frames, meta, name, seed, reverse) -> None:
    """One policy of the --policy-steps stage on `frames` (f, c, cls, prev), with the options'
    augmentations and the x reversal `reverse` (`reverse_args`)."""
    fit_policy(member, *frames, a.policy_steps, a.lr_policy, name, view=meta["view_mm"], shift_mm=a.policy_shift,
               seed=seed, mirror=a.mirror_f_centre if a.policy_mirror else None, reverse=reverse,
               cosine=a.policy_cosine, decay=a.policy_decay)


def reverses(a) -> bool:
    """Whether any policy of the stage is fitted with the x reversal."""
    return a.policy_reverse_x or a.policy_gate_reverse is not None


def gate_reverse(a, ahead, fs, c, cls, prev, meta, tag):
    """--policy-gate-reverse MM: a second policy, fitted with the x reversal (the options of
    --policy-reverse-x, which are on for it alone), for targets more than MM behind the tip."""
    torch.manual_seed(a.seed)
    behind = new_policy(a, ahead.c_mean, ahead.c_std, meta)
    view = meta["view_mm"]
    fit_stage(a, behind, (fs, c, cls, prev), meta, f"{tag} behind the tip", a.seed, reverse_args(a, view, on=True))
    margin = a.policy_gate_reverse / abs(view["x_near"] - view["x_far"])
    return GatedPolicy(ahead, behind, view, a.reverse_offset_v, margin).eval()


def policy_frames(a, vision, loc, frames, meta):
    """The policy stage's (f, c, cls, prev): this task's frames, and with --policy-also another
    recording's after them, located by the same frozen network."""
    if a.policy_also is None:
        return frames
    x2, c2, cls2, _, _, _, meta2, ep2 = load(a.policy_also)
    n2 = len(np.unique(ep2))
    if (meta2["camera"], meta2["view_mm"], meta2["step_mm"]) != (meta["camera"], meta["view_mm"], meta["step_mm"]):
        sys.exit(f"--policy-also {a.policy_also}: another camera, view or step than --data's")
    print(f"policy stage also on {a.policy_also}: {n2} {meta2['task']} episodes, {len(x2)} frames", flush=True)
    extra = (locate(vision, loc, x2), c2, cls2, one_hot_prev(cls2))
    return tuple(torch.cat([mine, theirs]) for mine, theirs in zip(frames, extra))


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--method", choices=["score", "fc"])
    ap.add_argument("--data", type=Path, help="a `mial record` directory, or lerobot:PATH (a LeRobotDataset)")
    ap.add_argument("--sharpness", type=float, default=40.0, help="initial 1x1 weight on g")
    ap.add_argument("--score-init", type=float, default=-20.0, help="initial score-map weight")
    ap.add_argument("--freeze-score", action=argparse.BooleanOptionalAction, default=False,
                    help="keep the score-map weight at --score-init (paper III-F: the ordering is enforced)")
    ap.add_argument("--dropout", type=float, default=0.1, help="dropout before the trunk's last 1x1 conv")
    ap.add_argument("--trunk-gain", type=float, default=1.0,
                    help="scale the trunk's last 1x1 conv at init so g starts with contrast")
    ap.add_argument("--aux-f", type=float, default=0.0,
                    help="weight of an auxiliary squared error on f against the recorded target (0: off)")
    ap.add_argument("--shift-cells", type=int, default=0,
                    help="augment: translate images by up to this many feature cells (f loss only; 0: off)")
    ap.add_argument("--shift-prob", type=float, default=1.0,
                    help="fraction of a batch --shift-cells draws a shift for (the rest trains the actions too)")
    ap.add_argument("--table-shift-cells", type=int, default=0,
                    help="augment: see frames with the whole table moved by up to this many feature cells, "
                         "the tip's state moved with it and the action kept (no target position used; 0: off)")
    ap.add_argument("--table-shift-prob", type=float, default=0.5,
                    help="fraction of a batch --table-shift-cells moves")
    ap.add_argument("--occlude", type=int, default=0, metavar="N",
                    help="augment (beyond the paper): paste N squares in the arm's colour at random places "
                         "on a frame, the action kept, so a target the gripper half covers is still marked "
                         "(no position used; 0: off)")
    ap.add_argument("--occlude-px", type=int, default=5, help="side of an --occlude square in pixels "
                    "(the simulated gripper is about 5 px across at 96x96)")
    ap.add_argument("--occlude-prob", type=float, default=0.5, help="fraction of a batch --occlude covers")
    ap.add_argument("--occlude-rgb", type=int, nargs=3, default=[60, 60, 70], metavar=("R", "G", "B"),
                    help="colour of the --occlude squares (default: the simulated arm's)")
    ap.add_argument("--occlude-at-f", type=int, default=0, metavar="N",
                    help="augment (beyond the paper): paste N discs in the arm's colour, of the tip's "
                         "sizes, around the network's own f (from a forward pass without gradient) on "
                         "--occlude-at-f-prob of a batch, the action kept: the gripper over the apple the "
                         "network marks, which the demonstrations show only on arrival (no simulator "
                         "position used; 0: off)")
    ap.add_argument("--occlude-at-f-from", type=int, metavar="STEP",
                    help="start --occlude-at-f at this step (default: when --policy-first releases the "
                         "trunk); later, f has formed on the apples before discs follow it")
    ap.add_argument("--occlude-at-f-prob", type=float, default=0.5, help="fraction of a batch --occlude-at-f covers")
    ap.add_argument("--occlude-at-f-jitter", type=float, default=12.0, metavar="PX",
                    help="each --occlude-at-f disc's centre is f moved by up to this many pixels each way "
                         "(more than the 9 px a network's f was measured to sit off its apple)")
    ap.add_argument("--entropy-floor", type=float, default=0.0,
                    help="normalised softmax entropy below which --entropy-weight penalises (0: off)")
    ap.add_argument("--peak-up", type=float, default=0.0,
                    help="weight of mean(relu(-skewness of g over the cells)): the map marks by a peak, "
                         "not a dip (0: off; beyond the paper, no position used)")
    ap.add_argument("--entropy-weight", type=float, default=1.0,
                    help="weight of mean(relu(floor - H)) on each sample's normalised softmax entropy H")
    ap.add_argument("--level-cap", type=float, metavar="U",
                    help="ceiling on each map's mean pre-tanh value (the map's level; e.g. 0: most cells "
                         "below g = 0), penalised by --level-weight beyond it (off by default; beyond the "
                         "paper, no position used)")
    ap.add_argument("--level-weight", type=float, default=1.0,
                    help="weight of mean(relu(mean of u over the cells - --level-cap))")
    loop.add_anneal_args(ap, "Measured on reach from actions alone: it does not keep the softmax from "
                         "saturating, --entropy-floor does (docs/experiments/collapse.md)")
    ap.add_argument("--score-warmup", type=int, nargs=2, metavar=("FROM", "TO"),
                    help="bring the frozen score map in late: its weight is 0 before step FROM and rises "
                         "linearly to --score-init at step TO, so the softmax starts broad and every cell "
                         "gets a gradient while g learns what to mark (off by default)")
    ap.add_argument("--policy-first", type=int, default=0, metavar="STEPS",
                    help="hold the trunk for the first STEPS steps, training the policy alone on the "
                         "untrained network's f, so that the trunk's first gradients carry what the "
                         "image adds to the state rather than the policy's untrained bias (0: off)")
    ap.add_argument("--zero-f-weights", action=argparse.BooleanOptionalAction, default=False,
                    help="with --policy-first: the policy sees f at the image centre while the trunk is "
                         "held and its first layer's weights on f are set to 0 at the release, so the "
                         "first pull on f grows from the data's correlation, not the seed's random signs")
    ap.add_argument("--trunk-warmup", type=int, default=0, metavar="STEPS",
                    help="ramp the trunk's lr linearly from 0 over STEPS steps after --policy-first "
                         "releases it (0: full lr at once). Alone, on a failing seed, it removed the "
                         "jump of g's mean at the release but the drift came later; with --zero-f-weights it is "
                         "in the reach recipe (table2.md)")
    ap.add_argument("--lr-policy-e2e", type=float, metavar="LR",
                    help="Adam lr of the policy in the end-to-end stage (default: --lr). Higher keeps the "
                         "policy near its best fit on the current f, so the gradient reaching the image "
                         "is what the image adds to the state")
    ap.add_argument("--descent-lateral-weight", type=float, default=1.0, metavar="W",
                    help="in the end-to-end stage, weight of the dx and dy losses on frames whose "
                         "demonstrated dz is -1 (1: as every other term). Over its apple the tip "
                         "covers it, and the sideways steps of a descent turn on offsets the image "
                         "does not show there; the policy stage fits every frame whatever W is. "
                         "Measured, in no recipe: at 0, demonstrations recorded with --descend-within 20 "
                         "train on 3 seeds of 5 (0 of 3 at 1); on the 15 mm ones it lowers reach (table2.md)")
    ap.add_argument("--approach-only", action=argparse.BooleanOptionalAction, default=False,
                    help="in the end-to-end stage, train on each demonstration's frames up to the end of "
                         "its first descent only (read from the demonstrated dz; the policy stage fits "
                         "every frame). Push and pick-and-place spend most frames pushing or carrying, "
                         "which the tip's state explains, so the image's gradient is small. Measured, in no "
                         "recipe, the reach recipe on each task's own demonstrations: pick-and-place 50 / 42.5 / 5 %% "
                         "drawn on seeds 0 / 1 / 2 against 2.5 / 50 %% without (seeds 0 / 1), push 27.5 / 27.5 %% "
                         "against 22.5 (no gain; table2.md)")
    ap.add_argument("--policy-steps", type=int, default=0,
                    help="full-batch steps fitting the policy alone on the frozen network's f (0: off)")
    ap.add_argument("--policy-ensemble", type=int, default=1, metavar="K",
                    help="fit K policies in the --policy-steps stage (the first is the end-to-end one, the "
                         "others fresh) and export their mixture as one policy.onnx (beyond the paper; 1: off). "
                         "Measured on reach, K = 5: no gain (docs/experiments/table2.md)")
    ap.add_argument("--lr-policy", type=float, default=3e-3, help="Adam lr of the --policy-steps stage")
    ap.add_argument("--policy-decay", type=float, default=0.0, metavar="W",
                    help="--policy-steps with AdamW's decoupled weight decay W (default 0: plain Adam; beyond "
                         "the paper)")
    ap.add_argument("--policy-cosine", action=argparse.BooleanOptionalAction, default=False,
                    help="decay --lr-policy to 0 on a half cosine over --policy-steps (default: constant). "
                         "Measured, in no recipe: pick-and-place policy seeds 0-3 on 200 validation layouts "
                         "63.5 / 81 / 78.5 / 53.5 %% against 76 / 82 / 84 / 64 %% constant (table2.md)")
    ap.add_argument("--policy-input", choices=["absolute", "relative", "displacement"], default="absolute",
                    help="what the policy's first layer sees beside the state: f (absolute, the paper), f "
                         "minus the image point below the tip (relative, beyond the paper; needs the camera's "
                         "calibration, meta.json view_mm), or that with the tip's x and y hidden while the "
                         "gripper is open (displacement, beyond the paper; measured worse on reach, 72.2 / 76.5 %% against "
                         "84.5 / 85.2 %% for policy seeds 0 / 2, table2.md). Same bundle contract")
    ap.add_argument("--policy-mirror", action=argparse.BooleanOptionalAction, default=False,
                    help="--policy-steps sees half the frames mirrored about the camera's centre line (f across, "
                         "the tip's y and dy reversed; beyond the paper). Only for a task symmetric about that "
                         "line: reach, not push or pick-place")
    ap.add_argument("--policy-reverse-x", action=argparse.BooleanOptionalAction, default=False,
                    help="--policy-steps sees half the frames with the target's displacement from the tip along "
                         "the table's x reversed (f's v mirrored about the point below the tip plus f's own offset, "
                         "dx reversed; beyond the paper). Only where the expert's move along x is the same on "
                         "either side of the tip: reach and pick-place (its frames with the gripper open), not push")
    ap.add_argument("--policy-gate-reverse", type=float, default=None, metavar="MM",
                    help="export two policy stages as one policy.onnx: the plain one, and one fitted with the x "
                         "reversal (--reverse-about / --reverse-min-mm / --reverse-moving / --reverse-append) used "
                         "where f puts the target more than MM nearer the robot than the tip (beyond the paper; "
                         "default off)")
    ap.add_argument("--reverse-about", choices=["lowering", "approach"], default="lowering",
                    help="where --policy-reverse-x reads f's offset down the image: at the demonstrations' first "
                         "lowering frames (default), or the first frame's f against the tip where the approach "
                         "ends (the grasp, or reach's last frame), where nothing covers the apple")
    ap.add_argument("--reverse-min-mm", type=float, default=0.0, metavar="MM",
                    help="--policy-reverse-x leaves a frame as it was when its target lies within MM of the tip "
                         "along x, where the gripper covers the apple (default 0: every frame)")
    ap.add_argument("--reverse-moving", action=argparse.BooleanOptionalAction, default=False,
                    help="--policy-reverse-x only on frames where the expert moved along x (default: every "
                         "frame with the gripper open)")
    ap.add_argument("--reverse-append", action=argparse.BooleanOptionalAction, default=False,
                    help="--policy-reverse-x keeps every frame as it was and adds the reversed ones after them "
                         "(default: half the frames replaced by their reversal each step)")
    ap.add_argument("--mirror-about", choices=["camera", "f"], default="camera",
                    help="--policy-mirror's line for f: the camera's centre column (camera; refused when f sits "
                         "more than 0.04 of the image off its apple across, read from the demonstrations' last "
                         "frames), or where this network's f marks that line (f: 0.5 plus that offset)")
    ap.add_argument("--policy-shift", type=float, default=0.0, metavar="MM",
                    help="--policy-steps sees each frame with the table moved by up to MM (needs the "
                         "camera's calibration, meta.json view_mm; 0: off)")
    ap.add_argument("--vision-from", type=Path, metavar="BUNDLE",
                    help="start the trunk from BUNDLE's trained vision.onnx (a score-map bundle, e.g. one "
                         "trained on another task's demonstrations of the same objects); with --steps 0 "
                         "only the policy stage trains, on that network's f")
    ap.add_argument("--refine", type=int, default=0, metavar="R",
                    help="export f refined to the centroid of a second softmax over g alone in the (2R+1)^2 cells "
                         "around f's cell, and fit the policy stage on it (beyond the paper; 0: off). The score "
                         "map's row step puts an apple's mass on its first row, so f moves by whole rows; the "
                         "window needs no order (docs/experiments/table2.md, \"f to a fraction of a cell\")")
    ap.add_argument("--refine-centre", choices=["f", "peak"], default="f",
                    help="where --refine's window sits: on f's cell (f) or on the first softmax's most probable "
                         "cell (peak: where two instances share the mass f lies between them, the peak on one)")
    ap.add_argument("--track-weight", type=float, default=0.0, metavar="A",
                    help="the runtime keeps the last frame's instance ahead: on every frame but an episode's "
                         "first, A exp(-d^2 / 2 S^2) added to the first softmax's logits, d the cells from the "
                         "last frame's f (the manifest's track_weight / track_sigma; beyond the paper; 0: off). "
                         "Above its target the gripper hides part of it and f jumps to another apple and back "
                         "(docs/experiments/table2.md, \"The instance kept from tick to tick\"). The policy "
                         "stage is fitted on each frame's f on its own unless --track-in-fit")
    ap.add_argument("--track-in-fit", action=argparse.BooleanOptionalAction, default=False,
                    help="with --track-weight, fit the policy stage on f tracked the same way through each "
                         "demonstration (measured worse: pick-and-place 83.5 %% against 89.0 %% fitted on each "
                         "frame on its own, policy seed 1, table2.md)")
    ap.add_argument("--track-sigma", type=float, default=2.0, metavar="S",
                    help="--track-weight's width S, in feature cells (default 2: an apple is about two cells)")
    ap.add_argument("--refine-weight", type=float, default=3.0, metavar="W",
                    help="--refine's logit scale: W times g's 1x1 weights over the largest of them (default 3: "
                         "the apple's cells share the mass, the table's get almost none)")
    ap.add_argument("--sharpen", type=float, default=1.0, metavar="K",
                    help="with --vision-from: multiply the loaded localizer's logits (g's 1x1 weight and "
                         "the score weight) by K before the policy stage, and export them so (1: as "
                         "loaded). The score map's raster step is 0.21 logits at -120, so two instances a "
                         "few raster positions apart share the softmax; K sharpens that. Measured, reach policy "
                         "stage on five networks: K = 3 gives 69.0 / 73.5 %% greedy / drawn against 66.0 / 68.0 "
                         "(docs/experiments/table2.md)")
    ap.add_argument("--policy-from", type=Path, metavar="BUNDLE",
                    help="start the policy from BUNDLE's policy.onnx, its standardisation kept (e.g. the "
                         "reach policy for pick-and-place, whose approach is the same skill); default: drawn "
                         "fresh from --seed. Measured on pick-and-place, seeds 0 / 1: no gain (table2.md)")
    ap.add_argument("--policy-also", type=Path, metavar="DIR",
                    help="the policy stage also fits on DIR's frames (another `mial record` directory of the "
                         "same camera, e.g. reach demonstrations for pick-and-place, whose approach is the same "
                         "skill), through the same frozen network; needs --policy-steps. Measured on pick-and-place "
                         "with the reach demonstrations, seeds 0 / 1: no gain (table2.md)")
    ap.add_argument("--val", type=Path, help="held-out `mial record` directory to report on (never trained on)")
    add_live_range_args(ap)
    add_loop_args(ap, steps=1500, lr=1e-3, clip=1.0)
    # A run can collapse late (g pinned at -1, f constant): keep the best window by default.
    ap.set_defaults(keep_best=True)
    return ap


def tip_radius_px(width: int) -> tuple[float, float]:
    """The simulated tip's disc radius at the table and at travel height (src/sim/camera.rs:
    width / 60 * (1 + z / 100), z from 0 to 60 mm)."""
    return width / 60.0, width / 60.0 * 1.6


def occlusions(xb: torch.Tensor, step: int, a, gen, trunk, head) -> torch.Tensor:
    """The arm-coloured squares at random places (--occlude) and the discs around the
    network's own f as it stands (--occlude-at-f: a forward pass without gradient through
    `trunk` and `head`, the localizer or regression that makes f, at this step's schedule)."""
    if a.occlude > 0:
        xb = occlude(xb, a.occlude, a.occlude_px, a.occlude_rgb, a.occlude_prob, gen)
    start = a.policy_first if a.occlude_at_f_from is None else a.occlude_at_f_from
    if a.occlude_at_f > 0 and step > start:
        with torch.no_grad(), torch.autocast(a.device.split(":")[0], dtype=torch.bfloat16, enabled=a.bf16):
            f = head(trunk(xb.to(a.device)).float()).float().cpu()
        xb = occlude_at(xb, f, a.occlude_at_f, tip_radius_px(xb.shape[3]), a.occlude_at_f_jitter,
                        a.occlude_rgb, a.occlude_at_f_prob, gen)
    return xb


def localizer_schedule(loc, a, step: int) -> None:
    """The softmax's softening (--anneal-steps) and the score map's warm-up (--score-warmup)
    at this step; both reach 1, the paper's layer, when they end."""
    if loc is None:
        return
    loc.temperature = loop.anneal_factor(a, step)
    if a.score_warmup is not None:
        lo, hi = a.score_warmup
        loc.score_factor = loop.ramp(step, lo, hi - lo)


def build(a, h: int, w: int):
    trunk = Trunk(1, a.dropout)
    with torch.no_grad():
        trunk.body[-2].weight.mul_(a.trunk_gain)
    if a.method == "fc":
        return trunk, None, Regression("fc", 1, h // 4, w // 4)
    loc = Localizer(1, h // 4, w // 4, "score")
    with torch.no_grad():
        loc.conv.weight.zero_()
        loc.conv.weight[0, 0] = a.sharpness
        loc.conv.bias.zero_()
        loc.conv.bias.requires_grad_(False)  # the softmax is blind to it (train_localization.Net)
        loc.score_weight.fill_(a.score_init)
    loc.score_weight.requires_grad_(not a.freeze_score)
    return trunk, loc, None


def main(argv=None) -> int:
    ap = parser()
    a = recipe.parse(ap, argv, ("method", "data", "out"))
    loop.init_distributed(a)
    torch.manual_seed(a.seed)
    torch.set_num_threads(a.threads)
    torch.set_flush_denormal(a.flush_denormal)
    x, c, cls, tgt, raw, states, meta, episode = load(a.data)
    n_eps = len(np.unique(episode))
    pool = approach_frames(cls, episode) if a.approach_only else torch.arange(len(x))
    h, w = x.shape[2], x.shape[3]
    trunk, loc, reg = build(a, h, w)
    if a.sharpen != 1.0 and (a.vision_from is None or loc is None or not a.sharpen > 0):
        sys.exit(f"--sharpen {a.sharpen}: a positive factor, and only with --vision-from of a score-map bundle")
    if a.policy_mirror and a.policy_also is not None:
        sys.exit("--policy-mirror with --policy-also: the other recording's frames would be mirrored too, and "
                 "only reach is symmetric; use one or the other")
    if a.policy_mirror and meta.get("task") != "reach":
        sys.exit(f"--policy-mirror: {a.data} is {meta.get('task')!r} demonstrations; only reach is symmetric "
                 "about the camera's centre line (push sweeps toward one edge, pick-and-place drops at one)")
    if a.refine < 0 or (a.refine > 0 and (loc is None or loc.prior != "score" or not a.refine_weight > 0)):
        sys.exit(f"--refine {a.refine}: a radius of 1 cell or more, a positive --refine-weight, and only for the "
                 "score map (a localizer of kind spatial-softmax with prior score)")
    if not (0.0 <= a.track_weight <= 1000.0) or (a.track_weight > 0 and (loc is None or not 0 < a.track_sigma <= max(h, w) // 4)):
        sys.exit(f"--track-weight {a.track_weight} --track-sigma {a.track_sigma}: a weight of 0 (off) to 1000 logits, "
                 "a width above 0 up to the feature map's side in cells, and only for a spatial-softmax localizer")
    if a.track_in_fit and a.track_weight == 0:
        sys.exit("--track-in-fit: fits the policy stage on tracked f; give --track-weight A too")
    if a.refine_centre != "f" and a.refine == 0:
        sys.exit(f"--refine-centre {a.refine_centre}: places --refine's window; give --refine R too")
    if a.policy_gate_reverse is not None and (a.policy_reverse_x or a.policy_ensemble > 1 or a.policy_steps == 0
                                              or not 0.0 <= a.policy_gate_reverse <= 100.0):
        sys.exit(f"--policy-gate-reverse {a.policy_gate_reverse}: 0 to 100 mm, with --policy-steps, and neither "
                 "--policy-reverse-x (the plain stage stays plain) nor --policy-ensemble")
    if reverses(a) and (meta.get("task") not in ("reach", "pick-place") or a.policy_also is not None):
        sys.exit(f"--policy-reverse-x: {a.data} is {meta.get('task')!r} demonstrations{' with --policy-also' if a.policy_also else ''}; "
                 "only reach's and pick-and-place's moves along x are the same either side of the tip (push "
                 "approaches from one side)")
    if a.vision_from is not None:
        a.vision_from = recipe.in_repository(a.vision_from)  # resolved once: loaded and recorded
        read_trunk(trunk, loc, a.vision_from)
        if a.sharpen != 1.0:
            with torch.no_grad():  # both terms of the logits: the order's margins grow with g's contrast
                loc.conv.weight.mul_(a.sharpen)
                loc.score_weight.mul_(a.sharpen)
    policy = new_policy(a, c.mean(dim=0), c.std(dim=0).clamp(min=1e-3), meta)
    if a.policy_from is not None:
        a.policy_from = recipe.in_repository(a.policy_from)
        read_policy(policy, a.policy_from)
    for m in (trunk, loc, reg, policy):
        if m is not None:
            m.to(a.device)
    prev = one_hot_prev(cls)
    main_params = list(trunk.parameters()) + (list(reg.parameters()) if reg else [])
    # Adam's first steps on fresh moments are lr-sized whatever the gradient's size, so a trunk
    # released after --policy-first moves every weight the same length at once (measured: g's
    # mean -0.05 -> +0.82 within 50 steps). --trunk-warmup ramps its lr instead; on the seed
    # measured that removed the jump but not the drift that followed (table2.md).
    groups = [{"params": main_params, "lr": a.lr, "warmup": (a.policy_first, a.trunk_warmup)},
              {"params": list(policy.parameters()), "lr": a.lr if a.lr_policy_e2e is None else a.lr_policy_e2e}]
    if loc is not None:
        groups.append({"params": [p for p in loc.parameters() if p.requires_grad], "lr": a.lr_loc})
    gen = torch.Generator().manual_seed(a.seed)
    t0 = time.time()
    tag = f"[{a.method} {meta['task']}]"
    print(f"{tag} {n_eps} episodes, {len(x)} frames {w}x{h}"
          + (f", end to end on their {len(pool)} approach frames" if a.approach_only else ""), flush=True)
    held_out = load(a.val) if a.val is not None else None
    last = {}

    def policy_f(step: int, f: torch.Tensor) -> torch.Tensor:
        # While the trunk is held, f is nearly constant and its weights would drift as a bias
        # would; the centre is 0 once standardised, so they get no gradient until they are zeroed.
        return torch.full_like(f, 0.5) if a.zero_f_weights and step <= a.policy_first else f

    def batch(step: int) -> Batch:
        localizer_schedule(loc, a, step)
        if a.zero_f_weights and step == a.policy_first + 1:  # the release (policy_f)
            with torch.no_grad():
                policy.trunk[0].weight[:, :2].zero_()  # its first inputs are f (x, y)
        idx = pool[torch.randint(0, len(pool), (min(a.batch, len(pool)),), generator=gen)]
        xb, tb, cb, moved = x[idx], tgt[idx], c[idx], torch.zeros(len(idx), dtype=torch.bool)
        # A feature cell is 4 pixels: the Fig. 2 trunk pools twice.
        if a.shift_cells > 0:
            xb, tb, moved = shift_by_cells(xb, tb, a.shift_cells, 4, gen, a.shift_prob)
        if a.table_shift_cells > 0:
            xb, cb, tb = shift_table(xb, cb, tb, a.table_shift_cells, 4, meta["view_mm"], gen, a.table_shift_prob)
        xb = occlusions(xb, step, a, gen, trunk, loc if loc is not None else reg)
        # The whole batch is drawn (and shifted) on every rank, then each trains on its share.
        kept_total = int((~moved).sum())  # of the whole batch: each rank's share is divided by it
        mine = loop.shard(a, torch.arange(len(idx)))
        idx, xb, tb, cb, moved = idx[mine], xb[mine], tb[mine], cb[mine], moved[mine]
        xb, tb, moved, cb, pb, kb = (v.to(a.device) for v in (xb, tb, moved, cb, prev[idx], cls[idx]))
        with torch.autocast(a.device.split(":")[0], dtype=torch.bfloat16, enabled=a.bf16), \
                torch.set_grad_enabled(step > a.policy_first):
            u, g = trunk.features(xb, a.tanh_fp32)
        # The localizer in f32: score differences of neighbouring cells (1/(H*W)) vanish in bf16.
        f = loc(g.float()) if loc is not None else reg(g.float())
        keep_a = ~moved
        logits = policy(policy_f(step, f.float())[keep_a], cb[keep_a], pb[keep_a])
        # Summed over this rank's kept samples, divided by the whole batch's: the ranks' mean
        # gradient is then the one-process gradient whatever each share kept.
        loss = heads_loss(logits, kb[keep_a], "sum", a.descent_lateral_weight) * (a.world / kept_total) if keep_a.any() else f.sum() * 0
        if a.aux_f > 0:
            loss = loss + a.aux_f * ((f.float() - tb) ** 2).sum(dim=1).mean()
        loss = loss + live_range_penalty(u, a.live_margin, a.live_weight)
        z = loc.logits(g.float()).flatten(1) * loc.temperature if loc is not None else None
        loss = loss + entropy_floor_penalty(z, a.entropy_floor, a.entropy_weight)
        loss = loss + peak_up_penalty(g, a.peak_up)
        loss = loss + level_cap_penalty(u, a.level_cap, a.level_weight)
        f_err = float(((f.detach().float() - tb) ** 2).sum(dim=1).sqrt().mean())
        last.update(g=g.detach(), f_err=f_err, f_mean=f.detach().float().mean(0).tolist())
        return Batch(loss, g=g, logits=z, pre=u, log={"f_err": f_err, **f_corr(f.detach().float(), tb),
                                                      "g_skew": float(skewness(g.detach(), 1e-6).mean())})

    def progress(step: int) -> str:
        # g pinned at -1 everywhere is the collapse to a constant f: worth seeing early.
        g = last["g"]
        if a.rank != 0:
            return ""
        msg = f" g in [{float(g.min()):.2f}, {float(g.max()):.2f}] |f - target| {last['f_err']:.3f} f mean ({last['f_mean'][0]:.2f}, {last['f_mean'][1]:.2f})"
        if held_out is not None and (step % 250 == 0 or step == a.steps):
            trunk.eval()
            with exported_layer(loc):  # measured on the layer as it will be exported
                vf = locate(Vision(trunk, reg), loc, held_out[0])
            err = (vf - held_out[3]).norm(dim=1).mean()
            # The held-out demonstrations' own actions: what a run can be judged by without
            # positions (the f error beside it is for the report).
            with torch.no_grad():
                act = heads_loss(policy(policy_f(step, vf), held_out[1], one_hot_prev(held_out[2])), held_out[2])
            trunk.train()
            msg += f" held-out |f - target| {float(err):.3f} action loss {float(act):.3f}"
        return msg

    keep = loop.run(a, groups, batch, modules=[m for m in (trunk, loc, reg, policy) if m is not None],
                    trunk=trunk, tag=tag, every=progress)
    if a.rank != 0:
        return 0  # every rank holds the same weights; rank 0 fits the policy stage and exports
    if loc is not None:  # (a run shorter than the anneal or the warm-up exports the paper's layer)
        loc.temperature, loc.score_factor = 1.0, 1.0
    trunk, policy = trunk.cpu(), policy.cpu()
    loc, reg = (m.cpu() if m is not None else None for m in (loc, reg))
    vision = Vision(trunk, reg).eval()
    policy.eval()
    if a.refine > 0:
        with torch.no_grad():
            w = loc.conv.weight.flatten()  # the score map appends no channel: one weight per g channel
            loc.refine_radius, loc.refine_weights = a.refine, (a.refine_weight * w / w.abs().max()).tolist()
            loc.refine_centre = a.refine_centre
    if a.track_weight > 0:
        loc.track_weight, loc.track_sigma = a.track_weight, a.track_sigma
    # The runtime tracks (the manifest); the fit sees each frame's f on its own unless asked.
    tracked_fit = a.track_in_fit and a.track_weight > 0
    fs = locate_tracked(vision, loc, x, episode) if tracked_fit else locate(vision, loc, x)
    a.mirror_f_centre = 0.5
    if a.policy_steps > 0 and a.policy_mirror:
        offset = mirror_offset(fs, c, episode, meta["view_mm"], a.mirror_about, a.data)
        a.mirror_f_centre += offset if a.mirror_about == "f" else 0.0
    a.reverse_offset_v = 0.0
    if a.policy_steps > 0 and reverses(a):
        if a.reverse_about == "lowering":
            a.reverse_offset_v = f_offset(fs, c, episode, meta["view_mm"], 1, cls)
        else:
            a.reverse_offset_v = approach_offset(fs, c, episode, meta["view_mm"])
        print(f"--policy-reverse-x: f's offset down the image, at the demonstrations' "
              f"{'first lowering frames' if a.reverse_about == 'lowering' else 'first frames against the approach end'}: "
              f"{a.reverse_offset_v:+.3f}", flush=True)
    if a.policy_steps > 0:
        policy = fit_policies(a, policy, *policy_frames(a, vision, loc, (fs, c, cls, prev), meta), meta, tag)
    export(a, argv, vision, loc, policy, (x, c, cls, raw, states, meta, n_eps), held_out, fs, prev,
           keep.step if keep is not None else a.steps, t0, tag)
    return 0


def export(a, argv, vision, loc, policy, data, held_out, fs, prev, kept_step, t0, tag) -> None:
    x, c, cls, raw, states, meta, n_eps = data
    h, w = x.shape[2], x.shape[3]
    # Teacher-forced per-head accuracy on the training frames: how well it imitates.
    fit = head_accuracy(policy, fs, c, cls, prev)
    print(f"{tag} teacher-forced train accuracy per head {[round(v, 3) for v in fit]}")
    val = None
    if held_out is not None:
        vx, vc, vcls, vtgt, *_, vep = held_out
        vfs = locate_tracked(vision, loc, vx, vep) if a.track_in_fit else locate(vision, loc, vx)
        val = {"frames": len(vx), "f_error": float((vfs - vtgt).norm(dim=1).mean()),
               "head_accuracy": head_accuracy(policy, vfs, vc, vcls, one_hot_prev(vcls))}
        print(f"{tag} held-out {a.val}: {val['frames']} frames, mean |f - target| {val['f_error']:.3f}, "
              f"accuracy per head {[round(v, 3) for v in val['head_accuracy']]}")
    rng = np.random.default_rng(a.seed)
    pick = rng.choice(len(raw), size=min(3, len(raw)), replace=False)
    write_bundle(
        a.out, name=a.out.name, vision=vision, loc=loc, policy=policy, input_hw=(h, w),
        mean=MEAN, std=STD, golden_images=[np.ascontiguousarray(raw[i]) for i in pick],
        golden_states=[states[i] for i in pick], regression="fc" if vision.reg is not None else None,
        source={"command": recipe.command("mial_train.train_imitation", argv or sys.argv[1:]),
                "recipe": recipe.relative(a.recipe) or "", "data_seed": meta["first_seed"], "task": meta["task"],
                "episodes": n_eps, "frames": len(x), "method": a.method, "steps": a.steps, "aux_f": a.aux_f,
                "shift_cells": a.shift_cells, "table_shift_cells": a.table_shift_cells,
                "occlude": a.occlude, "occlude_at_f": a.occlude_at_f,
                "occlude_at_f_from": a.occlude_at_f_from,
                "anneal_steps": a.anneal_steps, "score_warmup": a.score_warmup, "policy_first": a.policy_first, "trunk_warmup": a.trunk_warmup, "zero_f_weights": a.zero_f_weights,
                "peak_up": a.peak_up,
                **({"level_cap": a.level_cap, "level_weight": a.level_weight} if a.level_cap is not None else {}),
                "vision_from": recipe.relative(a.vision_from), **({"policy_from": recipe.relative(a.policy_from)} if a.policy_from else {}),
                **({"policy_also": recipe.relative(a.policy_also)} if a.policy_also else {}), **({"sharpen": a.sharpen} if a.sharpen != 1.0 else {}),
                **({"refine": a.refine, "refine_weight": a.refine_weight} if a.refine > 0 else {}),
                **({"refine_centre": a.refine_centre} if a.refine > 0 and a.refine_centre != "f" else {}),
                **({"track_weight": a.track_weight, "track_sigma": a.track_sigma, "track_in_fit": a.track_in_fit}
                   if a.track_weight > 0 else {}),
                **({"approach_only": True} if a.approach_only else {}), "lr_policy_e2e": a.lr_policy_e2e, "kept_step": kept_step, "trained": True,
                "seconds": round(time.time() - t0), "train_head_accuracy": fit, "policy_steps": a.policy_steps, "policy_ensemble": a.policy_ensemble,
                "policy_shift_mm": a.policy_shift, **({"policy_decay": a.policy_decay} if a.policy_decay > 0 else {}), **({"policy_input": a.policy_input} if a.policy_input != "absolute" else {}),
                **({"policy_mirror": True, "mirror_about": a.mirror_about, "mirror_f_centre": a.mirror_f_centre}
                   if a.policy_mirror else {}),
                **({"policy_gate_reverse_mm": a.policy_gate_reverse} if a.policy_gate_reverse is not None else {}),
                **({"policy_reverse_x": True, "reverse_offset_v": a.reverse_offset_v, "reverse_about": a.reverse_about,
                    "reverse_min_mm": a.reverse_min_mm, "reverse_moving": a.reverse_moving,
                    "reverse_append": a.reverse_append} if reverses(a) else {}),
                **({f"val_{k}": v for k, v in val.items()} if val else {}), "torch": torch.__version__})
    print(f"wrote {a.out} in {time.time() - t0:.0f}s")


if __name__ == "__main__":
    sys.exit(main())
