"""Augmentations that keep the labels exact: whole-cell translations of the image (the raster
order of every object that stays in view is unchanged, the label moves with it), the
table moved under a calibrated camera (the tip's state moved with the image, the expert's
relative action kept), and arm-coloured squares or discs pasted over the image (the action
kept: the apple under one is still the one the expert went for)."""
from __future__ import annotations

import torch

from .demos import one_hot_prev


def shift_by_cells(x, tgt, cells: int, cell_px: int, gen, prob: float = 1.0, margin_px: int | None = None):
    """Translate each image of x, with probability `prob`, by a random whole number of
    feature-map cells (up to `cells` each way, zero included), filling with its corner colour,
    and move its target with it. Whole cells keep every object's cell, hence the preference
    order and the label, exactly; an image whose target would come within `margin_px`
    (default: one cell) of the border stays unshifted. Returns the images, the targets and
    which samples moved (the imitation trainer's action loss skips those: the arm did not move)."""
    n, _, h, w = x.shape
    k = torch.randint(-cells, cells + 1, (n, 2), generator=gen) * cell_px  # (dx, dy) pixels
    if prob < 1.0:  # (no draw at 1: runs made before --shift-prob replay exactly)
        k[torch.rand(n, generator=gen) >= prob] = 0
    moved_t = tgt + k.float() / torch.tensor([w, h], dtype=torch.float32)
    edge = (cell_px if margin_px is None else margin_px) / torch.tensor([w, h])
    inside = ((moved_t > edge) & (moved_t < 1 - edge)).all(1)
    k[~inside] = 0
    moved = (k != 0).any(1)
    return translate(x, k), torch.where(moved[:, None], moved_t, tgt), moved


def translate(x: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
    """Each image x[i] moved by k[i] = (dx, dy) pixels, the uncovered border filled with its
    top-left corner's colour (the table's)."""
    _, _, h, w = x.shape
    out = x.clone()
    for i in torch.nonzero((k != 0).any(1)).flatten().tolist():
        dx, dy = int(k[i, 0]), int(k[i, 1])
        out[i] = x[i, :, :1, :1]
        out[i, :, max(dy, 0):h + min(dy, 0), max(dx, 0):w + min(dx, 0)] = \
            x[i, :, max(-dy, 0):h + min(-dy, 0), max(-dx, 0):w + min(-dx, 0)]
    return out


def calibration(view: dict):
    """The camera's affine map from the tip's (x, y), cm, to the unit image point below it
    (u across from y_left, v down from x_far; sim/camera.rs): (u, v) = c[:, [1, 0]] * scale - origin."""
    du, dv = view["y_right"] - view["y_left"], view["x_near"] - view["x_far"]
    return torch.tensor([10.0 / du, 10.0 / dv]), torch.tensor([view["y_left"] / du, view["x_far"] / dv])


def tip_point(c, view: dict):
    """The unit image point below each frame's tip (`calibration`)."""
    scale, origin = calibration(view)
    return c[:, [1, 0]] * scale - origin


def mirror_scene(fs, c, cls, prev, view: dict, gen, f_centre: float = 0.5):
    """Half the frames seen in the mirror of the table's centre line (the camera's middle
    column, y = (y_left + y_right) / 2): f across the image, the tip's y and the demonstrated
    dy reversed, the teacher-forced dy slots of `prev` with them. Valid only where the task is
    symmetric about that line -- reach; push sweeps toward one edge and pick-and-place drops at
    one, so neither is. f's constant offset across the image (under 0.02 of the image on the
    reach network, table2.md) flips with it: the mirrored frames mark the apple that far
    from where the plain ones do, unless `f_centre` is where f sits for an apple on the centre
    line (0.5 plus that offset; `--mirror-about f`)."""
    m = torch.rand(len(fs), generator=gen) < 0.5
    centre_cm = (view["y_left"] + view["y_right"]) / 20.0
    f2, c2, cls2, prev2 = fs.clone(), c.clone(), cls.clone(), prev.clone()
    f2[m, 0] = 2.0 * f_centre - f2[m, 0]
    c2[m, 1] = 2.0 * centre_cm - c2[m, 1]
    cls2[m, 1] = 2 - cls2[m, 1]  # dy classes -1, 0, +1 -> +1, 0, -1
    prev2[m, 3:6] = prev2[m, 3:6].flip(1)  # the dy head's one-hot slots (model.HEAD_SIZES)
    return f2, c2, cls2, prev2


def reverse_x(fs, c, cls, prev, view: dict, gen, f_offset_v: float = 0.0, min_v: float = 0.0,
              moving_only: bool = False, append: bool = False):
    """Half the frames seen with the target's displacement from the tip along the table's x
    reversed (`--policy-reverse-x`): f's v mirrored about the image point below the tip (plus
    f's own offset down the image, so an f on the tip's apple stays on it), the demonstrated dx
    and the teacher-forced dx slots of `prev` reversed, the tip where it was. Valid where the
    expert's move along x depends only on the target relative to the tip, the same on either
    side of it: reach, and pick-and-place on its way to the apple (sim::task::Task::expert;
    the frames with the gripper closed carry to a line and stay as they were). Why: the
    demonstrations start at HOME and their targets lie mostly beyond it, so a target nearer the
    robot than the tip is a displacement the policy seldom saw (table2.md, "f to a fraction of
    a cell, and a target behind the tip"); this turns each far one into a near one. A frame
    whose mirrored f would leave the image, or whose f lies within `min_v` of the image (down
    it) of the point it is mirrored about -- the gripper over the apple, where f's error is not
    the same on both sides -- stays as it was; with `moving_only`, so does every frame where the
    expert did not move along x (centred over its apple, where f may have left it for another
    instance while the gripper hides it). With `append`, every frame stays as it was and each one
    that may be reversed is added reversed after them (the frames of targets beyond the tip keep
    their full weight)."""
    tip_v = tip_point(c, view)[:, 1]
    d = fs[:, 1] - (tip_v + f_offset_v)
    v2 = 2.0 * (tip_v + f_offset_v) - fs[:, 1]
    m = (v2 >= 0.0) & (v2 <= 1.0) & (c[:, 3] < 0.5) & (d.abs() >= min_v)
    if not append:
        m &= torch.rand(len(fs), generator=gen) < 0.5
    if moving_only:
        m &= cls[:, 0] != 1  # dx class 1 is dx = 0
    f2, cls2, prev2 = fs.clone(), cls.clone(), prev.clone()
    f2[m, 1] = v2[m]
    cls2[m, 0] = 2 - cls2[m, 0]  # dx classes -1, 0, +1 -> +1, 0, -1
    prev2[m, 0:3] = prev2[m, 0:3].flip(1)  # the dx head's one-hot slots (model.HEAD_SIZES)
    if append:
        return (torch.cat([fs, f2[m]]), torch.cat([c, c[m]]), torch.cat([cls, cls2[m]]),
                torch.cat([prev, prev2[m]]))
    return f2, c, cls2, prev2


def shift_table(x, c, tgt, cells: int, cell_px: int, view: dict, gen, prob: float):
    """The image-side twin of `shift_scene`, for the end-to-end stage: each frame, with
    probability `prob`, is seen with the whole table (objects, and the arm with it) moved by a
    random whole number of feature cells, up to `cells` each way: the image translated, the
    tip's x, y (cm) moved by the same distance through the camera's calibration (meta.json's
    view_mm), and the demonstrated action kept, since every decision the expert makes before
    the grasp is relative to the target (gripper closed: rows only, the drop line is the
    table's edge). Whole cells keep the raster order; up to 2 cells (31 mm) no object leaves
    the view (objects lie 55 mm or more inside it). No target position is used: the moved
    frames train the actions, and with them the localization, from many more target
    positions than the demonstrations have. `tgt` moves along for the progress log only."""
    n, _, h, w = x.shape
    k = torch.randint(-cells, cells + 1, (n, 2), generator=gen) * cell_px  # (du, dv) pixels
    k[torch.rand(n, generator=gen) >= prob] = 0
    k[c[:, 3] >= 0.5, 0] = 0
    # u runs along the world's y, v along its x (camera.rs, TaskView).
    mm_per_px = torch.tensor([(view["y_right"] - view["y_left"]) / w, (view["x_near"] - view["x_far"]) / h])
    d_mm = k.float() * mm_per_px
    c2 = c.clone()
    c2[:, 0] += d_mm[:, 1] / 10.0
    c2[:, 1] += d_mm[:, 0] / 10.0
    return translate(x, k), c2, tgt + k.float() / torch.tensor([w, h], dtype=torch.float32)


def shift_scene(fs, c, view: dict, shift_mm: float, gen):
    """The same demonstration with the whole table moved by a random (dx, dy) up to `shift_mm`:
    f moves through the camera's calibration (meta.json's view_mm), the tip's x, y (cm) move
    with it, and the expert's action stays right, since every decision it makes before the
    grasp is relative to the target. A held object's drop line is not (it is the table's
    edge), so frames with the gripper closed move in x only."""
    n = len(fs)
    d = (torch.rand(n, 2, generator=gen) * 2 - 1) * shift_mm
    d[:, 1] *= (c[:, 3] < 0.5).float()
    du = d[:, 1] / (view["y_right"] - view["y_left"])
    dv = d[:, 0] / (view["x_near"] - view["x_far"])
    f2 = fs + torch.stack([du, dv], dim=1)
    c2 = c.clone()
    c2[:, :2] += d / 10.0
    return f2, c2


def occlude(x, blobs: int, px: int, rgb, prob: float, gen):
    """Each image, with probability `prob`, with `blobs` squares of `px` pixels in the arm's
    colour `rgb` (0-255) pasted at uniformly random places. No position is used: where a square
    falls on the demonstrated target, the action still names that apple, so the trunk learns
    to mark an apple the arm half covers -- as the gripper does on arrival over its target,
    where a network trained from actions alone let f jump to the next apple
    (docs/experiments/table2.md). `x` is normalised to [-1, 1]."""
    n, _, h, w = x.shape
    hit = torch.rand(n, generator=gen) < prob
    uv = torch.stack([torch.randint(0, w - px + 1, (n, blobs), generator=gen),
                      torch.randint(0, h - px + 1, (n, blobs), generator=gen)], dim=2)
    colour = (torch.tensor(rgb, dtype=x.dtype) / 255 - 0.5) / 0.5
    out = x.clone()
    for i in torch.nonzero(hit).flatten().tolist():
        for u, v in uv[i].tolist():
            out[i, :, v:v + px, u:u + px] = colour[:, None, None]
    return out


def occlude_at(x, centres, discs: int, radius_px: tuple[float, float], jitter_px: float, rgb,
               prob: float, gen):
    """Each image, with probability `prob`, with `discs` discs in the arm's colour `rgb` pasted
    around `centres` [N, 2] (unit image coordinates, (x, y)): each disc's centre is that image's
    point moved by up to `jitter_px` each way, its radius drawn in `radius_px` (the simulated
    tip's disc, which grows with height). The imitation trainer passes the network's own f:
    no position from the simulator, yet the discs fall on or beside the apple the network is
    marking, which random squares rarely do, so the frames the demonstrations have only at
    arrival -- the gripper over its apple, the action still naming that apple -- are seen
    throughout. `x` is normalised to [-1, 1]."""
    n, _, h, w = x.shape
    hit = torch.rand(n, generator=gen) < prob
    jit = (torch.rand(n, discs, 2, generator=gen) * 2 - 1) * jitter_px
    rad = radius_px[0] + torch.rand(n, discs, generator=gen) * (radius_px[1] - radius_px[0])
    colour = (torch.tensor(rgb, dtype=x.dtype) / 255 - 0.5) / 0.5
    ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float32) + 0.5,
                            torch.arange(w, dtype=torch.float32) + 0.5, indexing="ij")
    out = x.clone()
    for i in torch.nonzero(hit).flatten().tolist():
        cx, cy = float(centres[i, 0]) * w, float(centres[i, 1]) * h
        mask = torch.zeros(h, w, dtype=torch.bool)
        for k in range(discs):
            u, v = cx + float(jit[i, k, 0]), cy + float(jit[i, k, 1])
            mask |= (xs - u) ** 2 + (ys - v) ** 2 <= float(rad[i, k]) ** 2
        out[i][:, mask] = colour[:, None]
    return out


def lower_tip(fs, c, cls, prev, gen, step_cm: float, stop_cm: float | None, climb: bool, floor_cm: float):
    """Half the frames that may be seen at another height seen with the tip lower, on one of
    the heights the arm's steps reach below the frame's own (`step_cm` apart, down to
    `floor_cm`, the workspace's floor), f as it was (`--policy-lower-stop`,
    `--policy-lower-climb`; beyond the paper). The demonstrations never go below the height
    where the task ends: reach's expert lowers 10 mm a tick from its travel height once within
    15 mm of its apple, and the episode ends at 2 cm three ticks later, so its frames hold
    three heights and a policy that lowers once too often, or too early, is on a height it
    never saw and keeps lowering to the floor (table2.md, "Below the demonstrations' lowest
    frame"). The label is the expert's own rule at the new height (sim::task::Task::expert),
    read from the frame's demonstrated action alone, no position used:
    - `stop_cm` (lowering frames, demonstrated dz = -1: the tip is above its target): dz toward
      `stop_cm`, the height the expert lowers to, dx and dy as demonstrated, or 0 where dz is
      +1 (the expert climbs straight up from below its travel height);
    - `climb` (travelling frames, demonstrated dz = 0 at the episode's highest height: the tip
      is not above its target): dx = dy = 0 and dz = +1, since the expert climbs back to its
      travel height before it moves across the table.
    Frames with the gripper closed stay as they were."""
    z = c[:, 2]
    top = float(z.max())
    dz = cls[:, 2] - 1
    lowering = (dz == -1) & (stop_cm is not None)
    travelling = (dz == 0) & ((z - top).abs() < step_cm / 2) & climb
    # Heights below the frame's own, on the arm's step grid, down to the floor.
    room = torch.ceil((z - floor_cm) / step_cm - 1e-4)
    m = (lowering | travelling) & (c[:, 3] < 0.5) & (room >= 1) & (torch.rand(len(fs), generator=gen) < 0.5)
    k = (torch.rand(len(fs), generator=gen) * room).floor() + 1  # 1 .. room steps down, the last clamped
    z2 = torch.clamp(z - k * step_cm, min=floor_cm)
    c2, cls2 = c.clone(), cls.clone()
    c2[m, 2] = z2[m]
    if stop_cm is not None:
        d = stop_cm - z2
        toward = torch.where(d > step_cm / 2, 2, torch.where(d < -step_cm / 2, 0, 1))
        low = m & lowering
        cls2[low, 2] = toward[low]
        # Below the stop height the expert climbs straight up, wherever the target lies.
        rise = low & (toward == 2)
        cls2[rise, 0], cls2[rise, 1] = 1, 1
    up = m & travelling
    cls2[up, 0], cls2[up, 1], cls2[up, 2] = 1, 1, 2
    prev2 = prev.clone()
    prev2[m] = one_hot_prev(cls2[m])  # the teacher-forced slots follow the new labels
    return fs, c2, cls2, prev2
