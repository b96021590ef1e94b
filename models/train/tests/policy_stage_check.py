"""The reach policy stage's two input changes, checked against what they claim:

    cd models/train && VENV/bin/python tests/policy_stage_check.py

- `mirror_scene`: a mirrored frame is the frame of the mirrored table (and, mirrored about
  f's own line, of a network whose f sits off its apple). The reference is the
  expert's own rule for dy (toward the target's y, within half a step: 0; sim/task.rs),
  applied to a target and a tip placed at random and to their mirror images: the mirrored
  frame's f, tip and dy must be those of the mirrored placement.
- `reverse_x`: a reversed frame is the frame of the target reflected about the tip along
  the table's x (f's v, and dx by the expert's rule for it), also for a network whose f sits
  off its apple down the image; frames whose reflection would leave the image stay.
- `reverse_x`'s choices of frame: none with the gripper closed (the carry to the drop line),
  none within `min_v` of the tip along x, none the expert did not move along x with
  `moving_only`; with `append` every frame kept as it was and each one that may be reversed
  added after them, reversed as above. `approach_offset` reads back an offset planted between
  the first frame's f and the tip where the gripper first closes. `GatedPolicy` answers with
  its `behind` member exactly where the target (f less its offset) lies more than the margin
  nearer the robot than the tip along x.
- `RelativePolicy`: the point below the tip, in unit image coordinates, is where the camera
  (sim/camera.rs: u from y_left to y_right, v from x_far to x_near) draws an object at the
  tip's x, y; with f on that point the policy's first layer sees 0 for f.
- `lower_tip`: a frame seen lower carries the expert's action at that height (sim/task.rs's
  reach rule written out here: lower toward 20 mm once within 15 mm on both axes, climb straight
  up from below the travel height otherwise or below 15 mm), on a height the arm's 10 mm steps
  reach from the frame's own, down to the 5 mm floor; every other frame, the gripper closed or
  not chosen, as it was; each option alone leaves the other kind of frame alone.
- `--policy-width`: a policy of other hidden widths has them (the default the paper's FC16-FC7,
  FC8 heads) and exports to an ONNX graph of the same contract whose logits onnxruntime
  computes as PyTorch does.
- `DisplacementPolicy`: with the gripper open its actions are those of the same placement with
  the table moved (tip and f together through the camera), and with it closed they are not
  (the carry needs the tip's place).
- `AxesPolicy`: moving the target's and the tip's y (each by its own amount) leaves the dx
  head's logits as they were and changes dy's and dz's; moving their x leaves dy's and changes
  dx's and dz's; its graph exports with the same contract and onnxruntime computes its logits
  as PyTorch does.
- `AxesDisplacementPolicy`: moving the tip and the target together on both axes, or lowering
  the tip, leaves the dx and dy heads' logits as they were and changes dz's; moving the target
  along x alone changes dx's and not dy's, along y the other way round; it exports so too.
- `AxesCarryPolicy`: with the gripper open its dx and dy heads are `AxesDisplacementPolicy`'s
  (the table moved or the tip lowered leaves them, each axis's target moves its own head only);
  closed, moving the target leaves them, moving the tip along y changes dy's and not dx's,
  along x the other way round, and lowering it changes both; it exports so too.

Exits non-zero naming the first mismatch.
"""
from __future__ import annotations

import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from mial_train.augment import lower_tip, mirror_scene, reverse_x  # noqa: E402
from mial_train.bundle import export_onnx  # noqa: E402
from mial_train.model import PAPER_WIDTHS, GatedPolicy  # noqa: E402
from mial_train.policy_stage import AxesCarryPolicy, AxesDisplacementPolicy, AxesPolicy, DisplacementPolicy, RelativePolicy, approach_offset  # noqa: E402

VIEW = {"x_near": 0.0, "x_far": 370.0, "y_left": 185.0, "y_right": -185.0}  # sim/task.rs TASK_VIEW
STEP_MM = 10.0


def pixel(x_mm, y_mm):
    return ((y_mm - VIEW["y_left"]) / (VIEW["y_right"] - VIEW["y_left"]),
            (x_mm - VIEW["x_far"]) / (VIEW["x_near"] - VIEW["x_far"]))


def expert_dy(target_y, tip_y):
    d = target_y - tip_y
    return torch.where(d > STEP_MM / 2, 1, torch.where(d < -STEP_MM / 2, -1, 0))


def toward(goal, cur):
    d = goal - cur
    return torch.where(d > STEP_MM / 2, 1, torch.where(d < -STEP_MM / 2, -1, 0))


def expert_reach(tx, ty, px, py, pz):
    """sim/task.rs Task::expert for reach (travel height 60 mm, lowering to 20 within 15 mm)."""
    above = ((tx - px).abs() <= 15.0) & ((ty - py).abs() <= 15.0)
    sz = torch.where(above, toward(20.0, pz), toward(60.0, pz))
    climb = (sz > 0) & (pz < 60.0 - STEP_MM / 2)
    zero = torch.zeros_like(sz)
    return torch.stack([torch.where(climb, zero, toward(tx, px)), torch.where(climb, zero, toward(ty, py)), sz], dim=1)


def check_lower_tip(g) -> int:
    """`lower_tip` against the expert's rule at the new height (module docstring)."""
    n = 600
    tx, ty = torch.rand(n, generator=g) * 150 + 140, torch.rand(n, generator=g) * 260 - 130
    # A third of the tips within the 15 mm band, the rest anywhere; heights a demonstration holds.
    near = torch.rand(n, generator=g) < 0.4
    px = torch.where(near, tx + (torch.rand(n, generator=g) - 0.5) * 30, torch.rand(n, generator=g) * 180 + 120)
    py = torch.where(near, ty + (torch.rand(n, generator=g) - 0.5) * 30, torch.rand(n, generator=g) * 360 - 195)
    pz = torch.tensor([60.0, 50.0, 40.0])[torch.randint(0, 3, (n,), generator=g)]
    act = expert_reach(tx, ty, px, py, pz)
    keep = (pz == 60.0) | (act[:, 2] == -1)  # below travel height a demonstration only lowers
    tx, ty, px, py, pz, act = tx[keep], ty[keep], px[keep], py[keep], pz[keep], act[keep]
    m = len(tx)
    grip = (torch.rand(m, generator=g) < 0.1).float()
    c = torch.stack([px / 10, py / 10, pz / 10, grip], dim=1)
    cls = torch.cat([act + 1, torch.zeros(m, 1, dtype=torch.long)], dim=1)
    prev = torch.zeros(m, 11)
    for h in range(3):
        prev[torch.arange(m), 3 * h + cls[:, h]] = 1.0
    f = torch.stack(pixel(tx, ty), dim=1)
    lowering, travelling = act[:, 2] == -1, act[:, 2] == 0
    for stop, climb in ((2.0, True), (2.0, False), (None, True)):
        f2, c2, cls2, prev2 = lower_tip(f, c, cls, prev, torch.Generator().manual_seed(3), 1.0, stop, climb, 0.5)
        moved = c2[:, 2] != c[:, 2]
        eligible = (grip < 0.5) & ((lowering & (stop is not None)) | (travelling & climb))
        z2 = c2[:, 2] * 10
        steps = (pz - z2) / STEP_MM
        on_grid = (steps.round() - steps).abs().lt(1e-4) | z2.eq(5.0)
        want = expert_reach(tx, ty, px, py, z2) + 1
        tag = f"FAIL lower_tip (stop {stop}, climb {climb})"
        if not (moved <= eligible).all() or not 0.35 < moved[eligible].float().mean() < 0.65:
            print(f"{tag}: moved {moved.float().mean():.2f}, or a frame it must keep")
            return 1
        if not ((z2[moved] < pz[moved]) & (z2[moved] >= 5.0) & on_grid[moved]).all() or not torch.equal(f2, f):
            print(f"{tag}: a height off the arm's steps, under the floor, or f changed")
            return 1
        if set(z2[moved & (pz == 60.0)].tolist()) != {50.0, 40.0, 30.0, 20.0, 10.0, 5.0}:
            print(f"{tag}: the heights below the travel height are not all seen")
            return 1
        if not torch.equal(cls2[moved, :3], want[moved]) or not torch.equal(cls2[~moved], cls[~moved]):
            print(f"{tag}: a label is not the expert's at the new height, or a kept frame changed")
            return 1
        if not all(torch.equal(prev2[:, 3 * h:3 * h + 3].argmax(1), cls2[:, h]) for h in range(3)):
            print(f"{tag}: the teacher-forced slots do not follow the labels")
            return 1
    return 0


def check_reverse_x(tx, ty, px, c, cls, prev) -> int:
    """`reverse_x` against the reflected placement (module docstring); the expert's dx rule is
    the dy rule's along x."""
    for off in (0.0, 0.04):
        f = torch.stack(pixel(tx, ty), dim=1) + torch.tensor([0.0, off])
        cls_x = cls.clone()
        cls_x[:, 0] = expert_dy(tx, px) + 1
        prev_x = torch.zeros_like(prev)
        prev_x[torch.arange(len(f)), cls_x[:, 0]] = 1.0
        f2, c2, cls2, prev2 = reverse_x(f, c, cls_x, prev_x, VIEW, torch.Generator().manual_seed(2), off)
        moved = f2[:, 1] != f[:, 1]
        rx = torch.where(moved, 2 * px - tx, tx)  # the reflected placement
        v = pixel(rx, ty)[1] + off  # where the reflected target's f lies down the image
        inside = (v >= 0.0) & (v <= 1.0)
        if not (moved <= inside).all() or not 0.25 < moved.float().mean() < 0.6 or not torch.equal(c2, c):
            print(f"FAIL reverse_x (offset {off}): reversed {moved.float().mean():.2f}, some off the image or the tip moved")
            return 1
        want = {"f": torch.stack(pixel(rx, ty), dim=1) + torch.tensor([0.0, off]),
                "dx": expert_dy(rx, px) + 1, "prev dx": cls2[:, 0]}
        for name, (got, exp) in zip(want, ((f2, want["f"]), (cls2[:, 0], want["dx"]), (prev2[:, 0:3].argmax(1), want["prev dx"]))):
            if not torch.allclose(got.float(), exp.float(), atol=1e-5):
                print(f"FAIL reverse_x (offset {off}): {name} is not the reflected placement's")
                return 1
    return 0


def check_reverse_choices(tx, ty, px, c, prev) -> int:
    """`reverse_x`'s frame choices and `approach_offset` (module docstring)."""
    n, off = len(tx), 0.03
    f = torch.stack(pixel(tx, ty), dim=1) + torch.tensor([0.0, off])
    cls = torch.zeros(n, 4, dtype=torch.long)
    cls[:, 0] = expert_dy(tx, px) + 1
    prev_x = torch.zeros_like(prev)
    prev_x[torch.arange(n), cls[:, 0]] = 1.0
    closed = c.clone()
    closed[: n // 2, 3] = 1.0
    min_v = 40.0 / 370.0
    f2, _, cls2, _ = reverse_x(f, closed, cls, prev_x, VIEW, torch.Generator().manual_seed(4), off, min_v, True)
    moved = f2[:, 1] != f[:, 1]
    near = (tx - px).abs() < 40.0 - 1e-3
    if moved[: n // 2].any() or (moved & near).any() or (moved & (cls[:, 0] == 1)).any() or not moved.any():
        print("FAIL reverse_x: reversed a frame with the gripper closed, within min_v of the tip or with dx 0")
        return 1
    fa, ca, clsa, preva = reverse_x(f, c, cls, prev_x, VIEW, torch.Generator().manual_seed(4), off, 0.0, False, True)
    rx = 2 * px - tx
    v = pixel(rx, ty)[1] + off
    eligible = (v >= 0.0) & (v <= 1.0)
    want_f = torch.stack(pixel(rx, ty), dim=1)[eligible] + torch.tensor([0.0, off])
    if (len(fa) != n + int(eligible.sum()) or not torch.equal(fa[:n], f) or not torch.equal(clsa[:n], cls)
            or not torch.equal(ca[n:], c[eligible]) or not torch.allclose(fa[n:], want_f, atol=1e-5)
            or not torch.equal(clsa[n:, 0], expert_dy(rx, px)[eligible] + 1)
            or not torch.equal(preva[n:, 0:3].argmax(1), clsa[n:, 0])):
        print("FAIL reverse_x --reverse-append: the frames kept or the ones added are not the reflected placements")
        return 1
    # Two episodes of three frames: the apple at (250, 40) and (180, -60) mm, the tip over it where
    # the gripper first closes (the second frame; the third carries it away), f planted `off`
    # down the image from the apple.
    episode = torch.tensor([0, 0, 0, 1, 1, 1]).numpy()
    apples = torch.tensor([[250.0, 40.0], [180.0, -60.0]])
    fe = torch.stack(pixel(apples[:, 0], apples[:, 1]), dim=1).repeat_interleave(3, 0) + torch.tensor([0.0, off])
    ce = torch.tensor([[22.0, 0.0, 6.0, 0.0], [25.0, 4.0, 2.0, 1.0], [21.0, -9.0, 6.0, 1.0],
                       [22.0, 0.0, 6.0, 0.0], [18.0, -6.0, 2.0, 1.0], [14.0, -15.0, 6.0, 1.0]])
    got = approach_offset(fe, ce, episode, VIEW)
    if abs(got - off) > 1e-5:
        print(f"FAIL approach_offset: read {got:+.5f}, planted {off:+.5f}")
        return 1
    return 0


class Constant(torch.nn.Module):
    offsets = [0, 3, 6, 9]

    def __init__(self, value: float):
        super().__init__()
        self.value = value

    def forward(self, f, c, prev):
        return torch.full((len(f), 11), self.value)


def check_gate(tx, ty, px, c, prev) -> int:
    """`GatedPolicy` against the placement (module docstring)."""
    off, margin_mm = 0.03, 5.0
    f = torch.stack(pixel(tx, ty), dim=1) + torch.tensor([0.0, off])
    gate = GatedPolicy(Constant(0.0), Constant(1.0), VIEW, off, margin_mm / 370.0)
    with torch.no_grad():
        got = gate(f, c, prev)[:, 0] == 1.0
    want = (px - tx) > margin_mm
    clear = ((px - tx) - margin_mm).abs() > 1e-3
    if not torch.equal(got[clear], want[clear]) or not want.any() or want.all():
        print(f"FAIL GatedPolicy: the behind member answers for {int(got.sum())} frames, "
              f"the placement puts {int(want.sum())} targets more than {margin_mm} mm behind the tip")
        return 1
    return 0


def check_displacement(tx, ty, px, py, prev) -> int:
    """`DisplacementPolicy` against the moved table (module docstring)."""
    torch.manual_seed(3)
    policy = DisplacementPolicy(torch.tensor([22.0, 0.0, 4.0, 0.3]), torch.tensor([4.0, 8.0, 2.0, 0.5]), VIEW)
    dx, dy = torch.rand(len(tx)) * 80 - 40, torch.rand(len(tx)) * 80 - 40
    for closed, should_move in ((0.0, False), (1.0, True)):
        def logits(sx, sy):
            f = torch.stack(pixel(tx + sx, ty + sy), dim=1)
            c = torch.stack([(px + sx) / 10, (py + sy) / 10, torch.full_like(px, 3.0), torch.full_like(px, closed)], dim=1)
            with torch.no_grad():
                return policy(f, c, prev)
        moved = (logits(dx, dy) - logits(0.0, 0.0)).abs().max()
        if not torch.isfinite(moved) or (moved > 1e-4) != should_move:
            state = "closed" if closed else "open"
            print(f"FAIL DisplacementPolicy, gripper {state}: moving the table changes its logits by {float(moved):.2e}")
            return 1
    return 0


def onnx_error(policy, f, c, prev) -> float:
    """The largest difference between onnxruntime's logits for `policy`'s exported graph and
    PyTorch's, over 32 frames run one a call, as the runtime runs them."""
    import tempfile

    import numpy as np
    import onnxruntime as ort

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "policy.onnx"
        export_onnx(policy, (f[:1], c[:1], prev[:1]), path, ["f", "c", "prev"], ["logits"])
        sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        ort_out = np.concatenate([sess.run(None, {"f": f[i:i + 1].numpy(), "c": c[i:i + 1].numpy(),
                                                  "prev": prev[i:i + 1].numpy()})[0] for i in range(32)])
    with torch.no_grad():
        want = policy(f[:32], c[:32], prev[:32]).numpy()
    return float(np.abs(ort_out - want).max())


def check_width(f, c, prev) -> int:
    """`--policy-width` (module docstring): the widths are the layers', the graph PyTorch's."""
    for widths in (PAPER_WIDTHS, (32, 12, 10)):
        torch.manual_seed(5)
        policy = RelativePolicy(torch.tensor([22.0, 0.0, 4.0, 0.3]), torch.tensor([4.0, 8.0, 2.0, 0.5]), VIEW, widths)
        got = (policy.trunk[0].out_features, policy.trunk[2].out_features, policy.heads[0][0].out_features)
        if got != tuple(widths):
            print(f"FAIL --policy-width {widths}: the layers are {got}")
            return 1
        err = onnx_error(policy, f, c, prev)
        if not err <= 1e-4:  # NaN fails too
            print(f"FAIL --policy-width {widths}: onnxruntime's logits differ from PyTorch's by {err:.2e}")
            return 1
    return 0


def exports_as_computed(name: str, policy, tx, ty, px, py, prev) -> int:
    """0 when onnxruntime computes `policy`'s exported logits as PyTorch does on these placements."""
    f = torch.stack(pixel(tx, ty), dim=1)
    c = torch.stack([px / 10, py / 10, torch.full_like(px, 6.0), torch.zeros_like(px)], dim=1)
    err = onnx_error(policy, f, c, prev)
    if not err <= 1e-4:
        print(f"FAIL {name}: onnxruntime's logits differ from PyTorch's by {err:.2e}")
        return 1
    return 0


def check_axes(tx, ty, px, py, prev) -> int:
    """`AxesPolicy` (module docstring): each of dx and dy blind to the other table axis."""
    torch.manual_seed(4)
    policy = AxesPolicy(torch.tensor([22.0, 0.0, 4.0, 0.3]), torch.tensor([4.0, 8.0, 2.0, 0.5]), VIEW)
    d1, d2 = torch.rand(len(tx)) * 80 - 40, torch.rand(len(tx)) * 80 - 40

    def logits(sx_target=0.0, sx_tip=0.0, sy_target=0.0, sy_tip=0.0):
        f = torch.stack(pixel(tx + sx_target, ty + sy_target), dim=1)
        c = torch.stack([(px + sx_tip) / 10, (py + sy_tip) / 10, torch.full_like(px, 6.0), torch.zeros_like(px)], dim=1)
        with torch.no_grad():
            return policy(f, c, prev)

    base = logits()
    # (moved, head that must not change, head that must): dx is slots 0-2, dy 3-5, dz 6-8.
    cases = {"the y's": (logits(sy_target=d1, sy_tip=d2), slice(0, 3), slice(3, 6)),
             "the x's": (logits(sx_target=d1, sx_tip=d2), slice(3, 6), slice(0, 3))}
    for name, (moved, still, changes) in cases.items():
        kept = (moved[:, still] - base[:, still]).abs().max()
        changed = (moved[:, changes] - base[:, changes]).abs().max()
        dz = (moved[:, 6:9] - base[:, 6:9]).abs().max()
        if not (kept <= 1e-5 and changed > 1e-3 and dz > 1e-3):
            print(f"FAIL AxesPolicy: moving {name} of target and tip changes the blind head by {float(kept):.2e}, "
                  f"the other by {float(changed):.2e}, dz by {float(dz):.2e}")
            return 1
    return exports_as_computed("AxesPolicy", policy, tx, ty, px, py, prev)


def check_axes_displacement(tx, ty, px, py, prev) -> int:
    """`AxesDisplacementPolicy` (module docstring): dx and dy read their own displacement alone."""
    torch.manual_seed(5)
    policy = AxesDisplacementPolicy(torch.tensor([22.0, 0.0, 4.0, 0.3]), torch.tensor([4.0, 8.0, 2.0, 0.5]), VIEW)
    shift, d = torch.rand(len(tx)) * 80 - 40, torch.rand(len(tx)) * 40 + 5

    def logits(dx_mm=0.0, dy_mm=0.0, move=0.0, z=6.0):
        f = torch.stack(pixel(tx + move + dx_mm, ty + move + dy_mm), dim=1)
        c = torch.stack([(px + move) / 10, (py + move) / 10, torch.full_like(px, z), torch.zeros_like(px)], dim=1)
        with torch.no_grad():
            return policy(f, c, prev)

    base, lateral = logits(), slice(0, 6)
    # Tip and target moved together on both axes, or the tip lowered: the displacement kept.
    for name, moved in (("the table moved", logits(move=shift)), ("the tip lowered", logits(z=2.0))):
        kept = (moved[:, lateral] - base[:, lateral]).abs().max()
        dz = (moved[:, 6:9] - base[:, 6:9]).abs().max()
        if not (kept <= 1e-5 and dz > 1e-3):
            print(f"FAIL AxesDisplacementPolicy: {name} changes dx / dy by {float(kept):.2e}, dz by {float(dz):.2e}")
            return 1
    # The target moved along x alone: dx changes, dy does not; and the other way round.
    for name, moved, still, changes in (("x", logits(dx_mm=d), slice(3, 6), slice(0, 3)),
                                        ("y", logits(dy_mm=d), slice(0, 3), slice(3, 6))):
        kept = (moved[:, still] - base[:, still]).abs().max()
        changed = (moved[:, changes] - base[:, changes]).abs().max()
        if not (kept <= 1e-5 and changed > 1e-3):
            print(f"FAIL AxesDisplacementPolicy: the target moved along {name} changes the other head by "
                  f"{float(kept):.2e}, its own by {float(changed):.2e}")
            return 1
    return exports_as_computed("AxesDisplacementPolicy", policy, tx, ty, px, py, prev)


def check_axes_carry(tx, ty, px, py, prev) -> int:
    """`AxesCarryPolicy` (module docstring): open, each lateral head reads its own displacement
    alone; closed, its own tip coordinate and the height, and nothing of f."""
    torch.manual_seed(6)
    policy = AxesCarryPolicy(torch.tensor([22.0, 0.0, 4.0, 0.3]), torch.tensor([4.0, 8.0, 2.0, 0.5]), VIEW)
    shift, d = torch.rand(len(tx)) * 80 - 40, torch.rand(len(tx)) * 40 + 5

    def logits(grip, target=(0.0, 0.0), tip=(0.0, 0.0), z=6.0):
        f = torch.stack(pixel(tx + target[0], ty + target[1]), dim=1)
        c = torch.stack([(px + tip[0]) / 10, (py + tip[1]) / 10, torch.full_like(px, z), torch.full_like(px, grip)],
                        dim=1)
        with torch.no_grad():
            return policy(f, c, prev)

    dx, dy, both = slice(0, 3), slice(3, 6), slice(0, 6)
    # (gripper, case, logits moved, head that must stay, head that must change or None)
    cases = [(0.0, "the table moved", logits(0.0, (shift, shift), (shift, shift)), both, None),
             (0.0, "the tip lowered", logits(0.0, z=2.0), both, None),
             (0.0, "the target along x", logits(0.0, (d, 0.0)), dy, dx),
             (0.0, "the target along y", logits(0.0, (0.0, d)), dx, dy),
             (1.0, "the target moved", logits(1.0, (shift, d)), both, None),
             (1.0, "the tip along y", logits(1.0, tip=(0.0, d)), dx, dy),
             (1.0, "the tip along x", logits(1.0, tip=(d, 0.0)), dy, dx),
             (1.0, "the tip lowered", logits(1.0, z=2.0), None, both)]
    for grip, name, moved, still, changes in cases:
        base = logits(grip)
        kept = 0.0 if still is None else float((moved[:, still] - base[:, still]).abs().max())
        changed = 1.0 if changes is None else float((moved[:, changes] - base[:, changes]).abs().max())
        if not (kept <= 1e-5 and changed > 1e-3):  # NaN fails too
            state = "closed" if grip else "open"
            print(f"FAIL AxesCarryPolicy, gripper {state}: {name} changes the head that must stay by {kept:.2e}, "
                  f"the one that must change by {changed:.2e}")
            return 1
    return exports_as_computed("AxesCarryPolicy", policy, tx, ty, px, py, prev)


def main() -> int:
    g = torch.Generator().manual_seed(0)
    n = 512
    tx, ty = torch.rand(n, generator=g) * 150 + 140, torch.rand(n, generator=g) * 260 - 130
    px, py = torch.rand(n, generator=g) * 180 + 120, torch.rand(n, generator=g) * 360 - 195
    f = torch.stack(pixel(tx, ty), dim=1)
    c = torch.stack([px / 10, py / 10, torch.full((n,), 6.0), torch.zeros(n)], dim=1)
    cls = torch.stack([torch.ones(n, dtype=torch.long), expert_dy(ty, py) + 1, torch.ones(n, dtype=torch.long),
                       torch.zeros(n, dtype=torch.long)], dim=1)
    prev = torch.zeros(n, 11)
    prev[torch.arange(n), 3 + cls[:, 1]] = 1.0
    f2, c2, cls2, prev2 = mirror_scene(f, c, cls, prev, VIEW, torch.Generator().manual_seed(1))
    moved = (c2[:, 1] != c[:, 1]) | (f2[:, 0] != f[:, 0])
    if not 0.4 < moved.float().mean() < 0.6:
        print(f"FAIL mirror_scene mirrored {moved.float().mean():.2f} of the frames, not about half")
        return 1
    my, mpy = torch.where(moved, -ty, ty), torch.where(moved, -py, py)  # the mirrored placement
    checks = {"f": (f2, torch.stack(pixel(tx, my), dim=1)), "tip y": (c2[:, 1], mpy / 10),
              "dy": (cls2[:, 1], expert_dy(my, mpy) + 1), "prev dy": (prev2[:, 3:6].argmax(1), cls2[:, 1])}
    for name, (got, want) in checks.items():
        if not torch.allclose(got.float(), want.float(), atol=1e-5):
            print(f"FAIL mirror_scene: {name} is not the mirrored table's")
            return 1
    # A network whose f sits `off` across from its apple, mirrored about its own line (0.5 + off):
    # the mirrored frame's f must sit `off` from the mirrored apple too (--mirror-about f).
    off = -0.05
    f3, *_ = mirror_scene(f + torch.tensor([off, 0.0]), c, cls, prev, VIEW, torch.Generator().manual_seed(1), 0.5 + off)
    if not torch.allclose(f3, torch.stack(pixel(tx, my), dim=1) + torch.tensor([off, 0.0]), atol=1e-5):
        print("FAIL mirror_scene about f's own line: the offset does not stay with the mirrored apple")
        return 1
    if (check_reverse_x(tx, ty, px, c, cls, prev) or check_reverse_choices(tx, ty, px, c, prev)
            or check_gate(tx, ty, px, c, prev) or check_lower_tip(g)):
        return 1
    policy = RelativePolicy(torch.zeros(4), torch.ones(4), VIEW)
    tip = c[:, [1, 0]] * policy.tip_scale - policy.tip_origin
    want = torch.stack(pixel(px, py), dim=1)
    if not torch.allclose(tip, want, atol=1e-6):
        print(f"FAIL RelativePolicy: the point below the tip is off by {float((tip - want).abs().max()):.2e}")
        return 1
    if (check_displacement(tx, ty, px, py, prev) or check_width(f, c, prev) or check_axes(tx, ty, px, py, prev)
            or check_axes_displacement(tx, ty, px, py, prev) or check_axes_carry(tx, ty, px, py, prev)):
        return 1
    print("ok: mirror_scene is the mirrored table, reverse_x the target reflected about the tip (its frame choices, "
          "appended or in place); approach_offset reads the planted offset; GatedPolicy's gate is the placement's; RelativePolicy's tip point is the camera's; "
          "DisplacementPolicy moves with the table while open; other policy widths export as PyTorch computes them; "
          "AxesPolicy's dx and dy are each blind to the other axis and export as PyTorch computes them; "
          "AxesDisplacementPolicy's to the tip's place and height and to the other axis, and export so too; "
          "AxesCarryPolicy's so while open and to f while closed, reading the tip there; "
          "lower_tip labels as the expert at the new height")
    return 0


if __name__ == "__main__":
    sys.exit(main())
