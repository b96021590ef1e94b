"""The policy stage (`--policy-steps`): the policy fitted alone, full batch, on the frozen
network's f for every demonstrated frame, with the stage's augmentations (the table moved, the
mirror, the x reversal, the tip lowered) and its variants (the relative input, the ensemble,
the gate on targets behind the tip). Every option here is beyond the paper but the plain fit,
and each is measured on and off in docs/experiments/table2.md."""
from __future__ import annotations

import math
import sys

import numpy as np
import torch
from torch import nn

from .augment import calibration, lower_tip, mirror_scene, reverse_x, shift_scene, tip_point
from .demos import DZ_DOWN, heads_loss, load, locate, one_hot_prev
from .model import PAPER_WIDTHS, GatedPolicy, Policy, PolicyEnsemble

# The simulated tasks' workspace floor, mm (sim::task::Task::limits): the lowest tip height a
# rollout reaches, where the safety stage clamps every further step down.
FLOOR_MM = 5.0


class NormalisedPolicy(Policy):
    """The paper's policy with f and c standardised inside the graph: the state contract stays
    cm and 0/1, f stays unit image coordinates, while the first layer sees inputs of unit scale
    (without it, c in cm drowns f in [0, 1] and the policy learns to ignore the image)."""

    def __init__(self, mean, std, widths=PAPER_WIDTHS):
        super().__init__(widths=tuple(widths))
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

    def __init__(self, mean, std, view: dict, widths=PAPER_WIDTHS):
        super().__init__(mean, std, widths)
        scale, origin = calibration(view)  # fixed inside the graph, so the contract stays (f, c, prev)
        self.register_buffer("tip_scale", scale)
        self.register_buffer("tip_origin", origin)

    def forward(self, f, c, prev):
        return Policy.forward(self, self.displacement(f, c), self.state(c), prev)

    def displacement(self, f, c):
        """f minus the image point below the tip, standardised as f is."""
        return (f - (c[:, [1, 0]] * self.tip_scale - self.tip_origin)) / 0.25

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


class AxesPolicy(RelativePolicy):
    """`--policy-input axes` (beyond the paper): as `relative`, with the dx and dy heads each
    its own small network that sees only its own table axis: dx the target's displacement from
    the tip down the image (the table's x), the tip's x, its height and the gripper; dy the
    displacement across (y) and the tip's y with the same two. dz and the gripper keep the
    paper's shared layers on everything, and the autoregressive order (dz reads the dx and dy
    drawn). Why: the expert moves each axis toward its target independently
    (sim::task::Task::expert: dx = sign of x's displacement, dy of y's, down once above), so
    this is its structure, the paper's own argument for an inductive bias that saves samples;
    with one shared first layer a target near the robot and to one side is a displacement no
    demonstration made (table2.md, "Where reach fails"), while each axis alone has been seen
    (targets behind the tip, and far to one side). Same bundle contract; the paper's heads for
    dx and dy are drawn at init as before (so every seed's other weights are as they were) and
    then dropped. Measured: on reach's network every policy seed gains
    (validation 88.5 % mean against 84.2 %), on push's too (89.5 against 85.5 %), across seven
    reach networks nothing on the whole (-8.5 to +2.75 points): the dx head no longer sees the
    tip's y, with which shared layers correct an f whose error along x depends on y."""

    # Inputs of each lateral head: its own axis's displacement, then the tip's coordinate on that
    # axis, its height and the gripper.
    lateral_width = 4

    def __init__(self, mean, std, view: dict, widths=PAPER_WIDTHS):
        super().__init__(mean, std, view, widths)
        w1, _, wh = widths

        def branch() -> nn.Sequential:
            return nn.Sequential(nn.Linear(self.lateral_width, w1), nn.ReLU(), nn.Linear(w1, wh), nn.ReLU(),
                                 nn.Linear(wh, 3))

        self.along = nn.ModuleList([branch(), branch()])
        self.heads[0], self.heads[1] = nn.Identity(), nn.Identity()

    def forward(self, f, c, prev):
        d, s = self.displacement(f, c), self.state(c)
        h = self.trunk(torch.cat([d, s], dim=1))
        dz, grip = (self.head(i, h, prev) for i in (2, 3))
        dx, dy = (self.along[axis](self.lateral_input(d, s, axis)) for axis in (0, 1))
        return torch.cat([dx, dy, dz, grip], dim=1)

    def lateral_input(self, d, s, axis: int):
        """What the head of table axis `axis` (0: x, dx; 1: y, dy) reads. Image v runs along the
        table's x, u along its y (augment.calibration)."""
        return torch.cat([d[:, 1 - axis:2 - axis], s[:, axis:axis + 1], s[:, 2:4]], dim=1)


class AxesDisplacementPolicy(AxesPolicy):
    """`--policy-input axes-displacement` (beyond the paper): as `axes`, with each of the dx and
    dy heads reading only its own axis's displacement of the target from the tip and the
    gripper, not the tip's coordinate nor its height. Why: reach's expert moves each axis by the
    sign of that displacement alone (sim::task::Task::expert), at every height; with the height
    as an input the 135 frames, which all lower straight down, teach the lateral heads to stop
    once below the travel height, so a descent begun 19 mm or more from the apple ends beside it
    on the floor (table2.md, "How the last reach failures happen"), and with the tip's
    coordinate they tie a move to where it was demonstrated. Measured on reach (table2.md,
    "Each lateral head on its displacement alone"): policy seeds 0-4 on the validation layouts
    93.15 % mean against 90.45 %, every seed at 92.5 % or more; the height alone taken away
    (the tip's coordinate kept) 91.75 %, the arm then following f sideways near the floor where
    the gripper covers the apple. Not for push or pick-and-place, whose experts' lateral moves
    depend on the height (the sweep) and on the tip's place (the carry to the table's edge)."""

    lateral_width = 2

    def lateral_input(self, d, s, axis: int):
        return torch.cat([d[:, 1 - axis:2 - axis], s[:, 3:4]], dim=1)


class AxesCarryPolicy(AxesPolicy):
    """`--policy-input axes-carry` (beyond the paper): the lateral heads of `axes-displacement`
    while the gripper is open, and while it is closed each reads its own axis's tip coordinate
    and the tip's height instead. Why: pick-and-place's expert has two rules
    (sim::task::Task::expert): open, each axis steps by the sign of its displacement to the
    apple, as reach's; closed, it climbs to the travel height and carries along y to the drop
    line, a place on the table, not a displacement. `axes-displacement` cannot see where the
    drop line is, `axes` ties the approach to where it was demonstrated; here each phase reads
    what its rule needs and nothing else. Same bundle contract (the gate is inside policy.onnx)."""

    lateral_width = 4

    def lateral_input(self, d, s, axis: int):
        # The gripper as the contract gives it (0 open, 1 closed), undoing the standardisation.
        closed = (s[:, 3:4] * self.c_std[3] + self.c_mean[3] >= 0.5).to(s.dtype)
        return torch.cat([d[:, 1 - axis:2 - axis] * (1 - closed), s[:, axis:axis + 1] * closed,
                          s[:, 2:3] * closed, s[:, 3:4]], dim=1)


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
    if a.policy_input != "absolute":
        if "view_mm" not in meta:
            sys.exit(f"--policy-input {a.policy_input}: {a.data} has no camera calibration (meta.json view_mm)")
        kind = {"relative": RelativePolicy, "displacement": DisplacementPolicy, "axes": AxesPolicy,
                "axes-displacement": AxesDisplacementPolicy, "axes-carry": AxesCarryPolicy}[a.policy_input]
        return kind(mean, std, meta["view_mm"], a.policy_width)
    return NormalisedPolicy(mean, std, a.policy_width)


def fit_policy(policy, fs, c, cls, prev, steps: int, lr: float, tag: str,
               view: dict | None = None, shift_mm: float = 0.0, seed: int = 0, mirror: float | None = None,
               reverse: tuple[float, float, bool, bool] | None = None, cosine: bool = False, decay: float = 0.0,
               lower: tuple[float, float | None, bool] | None = None) -> None:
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
        if lower is not None:
            f1, c1, cls1, prev1 = lower_tip(f1, c1, cls1, prev1, gen, *lower, floor_cm=FLOOR_MM / 10.0)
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
               cosine=a.policy_cosine, decay=a.policy_decay, lower=lower_args(a, meta))


def lower_args(a, meta) -> tuple[float, float | None, bool] | None:
    """`augment.lower_tip`'s step, stop height (cm) and climb; None when both options are off."""
    if a.policy_lower_stop is None and not a.policy_lower_climb:
        return None
    stop = None if a.policy_lower_stop is None else a.policy_lower_stop / 10.0
    return meta["step_mm"][2] / 10.0, stop, a.policy_lower_climb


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


def fit_frozen(a, vision, loc, policy, frames, episode, meta, tag):
    """The whole --policy-steps stage on `frames` (f, c, cls, prev) of the frozen network: the
    offsets the mirror and the reversal read from the demonstrations (kept on `a` for the
    manifest), then `fit_policies`. Returns the policy to export."""
    fs, c, cls, _ = frames
    if a.policy_mirror:
        offset = mirror_offset(fs, c, episode, meta["view_mm"], a.mirror_about, a.data)
        a.mirror_f_centre += offset if a.mirror_about == "f" else 0.0
    if reverses(a):
        if a.reverse_about == "lowering":
            a.reverse_offset_v = f_offset(fs, c, episode, meta["view_mm"], 1, cls)
        else:
            a.reverse_offset_v = approach_offset(fs, c, episode, meta["view_mm"])
        print(f"--policy-reverse-x: f's offset down the image, at the demonstrations' "
              f"{'first lowering frames' if a.reverse_about == 'lowering' else 'first frames against the approach end'}: "
              f"{a.reverse_offset_v:+.3f}", flush=True)
    return fit_policies(a, policy, *policy_frames(a, vision, loc, frames, meta), meta, tag)
