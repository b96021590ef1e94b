"""The imitation trainer's options, in groups as `--help` shows them, and the checks that
refuse a combination before anything trains (each message names the option and why)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import loop
from .loop import add_live_range_args, add_loop_args
from .model import PAPER_WIDTHS
from .policy_stage import FLOOR_MM, reverses


def check(a, meta: dict, loc, h: int, w: int) -> None:
    """Refuses, naming the option, a combination the trainer cannot honour (`loc`: the score-map
    localizer, None for FC; h x w: the demonstrations' frames)."""
    if a.sharpen != 1.0 and (a.vision_from is None or loc is None or not a.sharpen > 0):
        sys.exit(f"--sharpen {a.sharpen}: a positive factor, and only with --vision-from of a score-map bundle")
    if tuple(a.input_shift) != (0, 0) and (a.vision_from is None or a.steps != 0 or max(map(abs, a.input_shift)) > 3):
        sys.exit(f"--input-shift {a.input_shift[0]} {a.input_shift[1]}: only with --vision-from and --steps 0 (a trained "
                 f"network's calibration), each at most 3 px (less than a feature cell)")
    if (a.policy_lower_stop is not None or a.policy_lower_climb) and (
            meta.get("task") != "reach" or a.policy_steps == 0 or a.policy_also is not None
            or not FLOOR_MM <= (a.policy_lower_stop or FLOOR_MM) <= 100.0):
        sys.exit(f"--policy-lower-stop {a.policy_lower_stop} / --policy-lower-climb: only with --policy-steps on reach's "
                 f"demonstrations ({a.data} is {meta.get('task')!r}), no --policy-also, a stop height from "
                 f"{FLOOR_MM:g} (the workspace's floor) to 100 mm")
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
    if a.score_gate is not None and (a.score_warmup is None or loc is None or not 0.0 <= a.score_gate < 10.0):
        sys.exit(f"--score-gate {a.score_gate}: holds --score-warmup's ramp, so it needs --score-warmup FROM TO and "
                 "the score map (--method score); a spread from 0 (never holds) below 10")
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


def parser(description: str) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_data_args(ap.add_argument_group("data and network"))
    add_image_args(ap.add_argument_group("images in the end-to-end stage (beyond the paper; no position used)"))
    add_e2e_args(ap.add_argument_group("the end-to-end stage: what keeps f from collapsing (docs/experiments/collapse.md)"))
    add_policy_args(ap.add_argument_group("the policy stage (--policy-steps)"))
    add_policy_augment_args(ap.add_argument_group("the policy stage's augmentations (beyond the paper)"))
    add_localizer_args(ap.add_argument_group("the exported localizer"))
    g = ap.add_argument_group("the training loop")
    add_live_range_args(g)
    add_loop_args(g, steps=1500, lr=1e-3, clip=1.0)
    # A run can collapse late (g pinned at -1, f constant): keep the best window by default.
    ap.set_defaults(keep_best=True)
    return ap


def add_data_args(g) -> None:
    g.add_argument("--method", choices=["score", "fc"])
    g.add_argument("--data", type=Path, help="a `mial record` directory, or lerobot:PATH (a LeRobotDataset)")
    g.add_argument("--val", type=Path, help="held-out `mial record` directory to report on (never trained on)")
    g.add_argument("--sharpness", type=float, default=40.0, help="initial 1x1 weight on g")
    g.add_argument("--score-init", type=float, default=-20.0, help="initial score-map weight")
    g.add_argument("--freeze-score", action=argparse.BooleanOptionalAction, default=False,
                    help="keep the score-map weight at --score-init (paper III-F: the ordering is enforced)")
    g.add_argument("--dropout", type=float, default=0.1, help="dropout before the trunk's last 1x1 conv")
    g.add_argument("--trunk-gain", type=float, default=1.0,
                    help="scale the trunk's last 1x1 conv at init so g starts with contrast")
    g.add_argument("--aux-f", type=float, default=0.0,
                    help="weight of an auxiliary squared error on f against the recorded target (0: off)")


def add_image_args(g) -> None:
    g.add_argument("--shift-cells", type=int, default=0,
                    help="augment: translate images by up to this many feature cells (f loss only; 0: off)")
    g.add_argument("--shift-prob", type=float, default=1.0,
                    help="fraction of a batch --shift-cells draws a shift for (the rest trains the actions too)")
    g.add_argument("--table-shift-cells", type=int, default=0,
                    help="augment: see frames with the whole table moved by up to this many feature cells, "
                         "the tip's state moved with it and the action kept (no target position used; 0: off)")
    g.add_argument("--table-shift-prob", type=float, default=0.5,
                    help="fraction of a batch --table-shift-cells moves")
    g.add_argument("--occlude", type=int, default=0, metavar="N",
                    help="augment (beyond the paper): paste N squares in the arm's colour at random places "
                         "on a frame, the action kept, so a target the gripper half covers is still marked "
                         "(no position used; 0: off)")
    g.add_argument("--occlude-px", type=int, default=5, help="side of an --occlude square in pixels "
                    "(the simulated gripper is about 5 px across at 96x96)")
    g.add_argument("--occlude-prob", type=float, default=0.5, help="fraction of a batch --occlude covers")
    g.add_argument("--occlude-rgb", type=int, nargs=3, default=[60, 60, 70], metavar=("R", "G", "B"),
                    help="colour of the --occlude squares (default: the simulated arm's)")
    g.add_argument("--occlude-at-f", type=int, default=0, metavar="N",
                    help="augment (beyond the paper): paste N discs in the arm's colour, of the tip's "
                         "sizes, around the network's own f (from a forward pass without gradient) on "
                         "--occlude-at-f-prob of a batch, the action kept: the gripper over the apple the "
                         "network marks, which the demonstrations show only on arrival (no simulator "
                         "position used; 0: off)")
    g.add_argument("--occlude-at-f-from", type=int, metavar="STEP",
                    help="start --occlude-at-f at this step (default: when --policy-first releases the "
                         "trunk); later, f has formed on the apples before discs follow it")
    g.add_argument("--occlude-at-f-prob", type=float, default=0.5, help="fraction of a batch --occlude-at-f covers")
    g.add_argument("--occlude-at-f-jitter", type=float, default=12.0, metavar="PX",
                    help="each --occlude-at-f disc's centre is f moved by up to this many pixels each way "
                         "(more than the 9 px a network's f was measured to sit off its apple)")


def add_e2e_args(g) -> None:
    g.add_argument("--entropy-floor", type=float, default=0.0,
                    help="normalised softmax entropy below which --entropy-weight penalises (0: off)")
    g.add_argument("--peak-up", type=float, default=0.0,
                    help="weight of mean(relu(-skewness of g over the cells)): the map marks by a peak, "
                         "not a dip (0: off; beyond the paper, no position used)")
    g.add_argument("--entropy-weight", type=float, default=1.0,
                    help="weight of mean(relu(floor - H)) on each sample's normalised softmax entropy H")
    g.add_argument("--level-cap", type=float, metavar="U",
                    help="ceiling on each map's mean pre-tanh value (the map's level; e.g. 0: most cells "
                         "below g = 0), penalised by --level-weight beyond it (off by default; beyond the "
                         "paper, no position used)")
    g.add_argument("--level-weight", type=float, default=1.0,
                    help="weight of mean(relu(mean of u over the cells - --level-cap))")
    loop.add_anneal_args(g, "Measured on reach from actions alone: it does not keep the softmax from "
                         "saturating, --entropy-floor does (docs/experiments/collapse.md)")
    g.add_argument("--score-warmup", type=int, nargs=2, metavar=("FROM", "TO"),
                    help="bring the frozen score map in late: its weight is 0 before step FROM and rises "
                         "linearly to --score-init at step TO, so the softmax starts broad and every cell "
                         "gets a gradient while g learns what to mark (off by default)")
    g.add_argument("--score-gate", type=float, metavar="SD",
                    help="hold --score-warmup's ramp while g has no contrast: from FROM on, its clock "
                         "advances only on steps whose pre-tanh map spreads over its cells by at least "
                         "SD (the batch's mean), so the score map, which takes f to the first rows of a "
                         "map without contrast, comes in once g marks something (off by default)")
    g.add_argument("--policy-first", type=int, default=0, metavar="STEPS",
                    help="hold the trunk for the first STEPS steps, training the policy alone on the "
                         "untrained network's f, so that the trunk's first gradients carry what the "
                         "image adds to the state rather than the policy's untrained bias (0: off)")
    g.add_argument("--zero-f-weights", action=argparse.BooleanOptionalAction, default=False,
                    help="with --policy-first: the policy sees f at the image centre while the trunk is "
                         "held and its first layer's weights on f are set to 0 at the release, so the "
                         "first pull on f grows from the data's correlation, not the seed's random signs")
    g.add_argument("--trunk-warmup", type=int, default=0, metavar="STEPS",
                    help="ramp the trunk's lr linearly from 0 over STEPS steps after --policy-first "
                         "releases it (0: full lr at once). Alone, on a failing seed, it removed the "
                         "jump of g's mean at the release but the drift came later; with --zero-f-weights it is "
                         "in the reach recipe (table2.md)")
    g.add_argument("--lr-policy-e2e", type=float, metavar="LR",
                    help="Adam lr of the policy in the end-to-end stage (default: --lr). Higher keeps the "
                         "policy near its best fit on the current f, so the gradient reaching the image "
                         "is what the image adds to the state")
    g.add_argument("--descent-lateral-weight", type=float, default=1.0, metavar="W",
                    help="in the end-to-end stage, weight of the dx and dy losses on frames whose "
                         "demonstrated dz is -1 (1: as every other term). Over its apple the tip "
                         "covers it, and the sideways steps of a descent turn on offsets the image "
                         "does not show there; the policy stage fits every frame whatever W is. "
                         "Measured, in no recipe: at 0, demonstrations recorded with --descend-within 20 "
                         "train on 3 seeds of 5 (0 of 3 at 1); on the 15 mm ones it lowers reach (table2.md)")
    g.add_argument("--approach-only", action=argparse.BooleanOptionalAction, default=False,
                    help="in the end-to-end stage, train on each demonstration's frames up to the end of "
                         "its first descent only (read from the demonstrated dz; the policy stage fits "
                         "every frame). Push and pick-and-place spend most frames pushing or carrying, "
                         "which the tip's state explains, so the image's gradient is small. Measured, in no "
                         "recipe, the reach recipe on each task's own demonstrations: pick-and-place 50 / 42.5 / 5 %% "
                         "drawn on seeds 0 / 1 / 2 against 2.5 / 50 %% without (seeds 0 / 1), push 27.5 / 27.5 %% "
                         "against 22.5 (no gain; table2.md)")


def add_policy_args(g) -> None:
    g.add_argument("--policy-steps", type=int, default=0,
                    help="full-batch steps fitting the policy alone on the frozen network's f (0: off)")
    g.add_argument("--policy-ensemble", type=int, default=1, metavar="K",
                    help="fit K policies in the --policy-steps stage (the first is the end-to-end one, the "
                         "others fresh) and export their mixture as one policy.onnx (beyond the paper; 1: off). "
                         "Measured on reach, K = 5: no gain (docs/experiments/table2.md)")
    g.add_argument("--policy-width", type=int, nargs=3, default=list(PAPER_WIDTHS), metavar=("H1", "H2", "HEAD"),
                    help="the policy's hidden widths: its two shared layers and each head's (default 16 7 8, the "
                         "paper's FC16-FC7 and FC8; beyond the paper otherwise). Same bundle contract")
    g.add_argument("--lr-policy", type=float, default=3e-3, help="Adam lr of the --policy-steps stage")
    g.add_argument("--policy-decay", type=float, default=0.0, metavar="W",
                    help="--policy-steps with AdamW's decoupled weight decay W (default 0: plain Adam; beyond "
                         "the paper)")
    g.add_argument("--policy-cosine", action=argparse.BooleanOptionalAction, default=False,
                    help="decay --lr-policy to 0 on a half cosine over --policy-steps (default: constant). "
                         "Measured, in no recipe: pick-and-place policy seeds 0-3 on 200 validation layouts "
                         "63.5 / 81 / 78.5 / 53.5 %% against 76 / 82 / 84 / 64 %% constant (table2.md)")
    g.add_argument("--policy-input", choices=["absolute", "relative", "displacement", "axes", "axes-displacement", "axes-carry"],
                   default="absolute",
                    help="what the policy's first layer sees beside the state: f (absolute, the paper), f "
                         "minus the image point below the tip (relative, beyond the paper; needs the camera's "
                         "calibration, meta.json view_mm), or that with the tip's x and y hidden while the "
                         "gripper is open (displacement, beyond the paper; measured worse on reach, 72.2 / 76.5 %% against "
                         "84.5 / 85.2 %% for policy seeds 0 / 2, table2.md), or relative with dx and dy each read by its own small "
                         "network from its own table axis alone, as the expert moves (axes, beyond the paper; push's "
                         "recipe, table2.md \"Each axis its own head\"), or that with dx and dy reading only "
                         "their own axis's displacement and the gripper (axes-displacement, beyond the paper; "
                         "reach's recipe, table2.md \"Each lateral head on its displacement alone\"), or that "
                         "while the gripper is open and the tip's own coordinate and height while it is closed "
                         "(axes-carry, beyond the paper; pick-and-place's recipe, table2.md \"Each phase its own "
                         "rule\"). "
                         "Same bundle contract")
    g.add_argument("--policy-shift", type=float, default=0.0, metavar="MM",
                    help="--policy-steps sees each frame with the table moved by up to MM (needs the "
                         "camera's calibration, meta.json view_mm; 0: off)")
    g.add_argument("--policy-from", type=Path, metavar="BUNDLE",
                    help="start the policy from BUNDLE's policy.onnx, its standardisation kept (e.g. the "
                         "reach policy for pick-and-place, whose approach is the same skill); default: drawn "
                         "fresh from --seed. Measured on pick-and-place, seeds 0 / 1: no gain (table2.md)")
    g.add_argument("--policy-also", type=Path, metavar="DIR",
                    help="the policy stage also fits on DIR's frames (another `mial record` directory of the "
                         "same camera, e.g. reach demonstrations for pick-and-place, whose approach is the same "
                         "skill), through the same frozen network; needs --policy-steps. Measured on pick-and-place "
                         "with the reach demonstrations, seeds 0 / 1: no gain (table2.md)")


def add_policy_augment_args(g) -> None:
    g.add_argument("--policy-mirror", action=argparse.BooleanOptionalAction, default=False,
                    help="--policy-steps sees half the frames mirrored about the camera's centre line (f across, "
                         "the tip's y and dy reversed; beyond the paper). Only for a task symmetric about that "
                         "line: reach, not push or pick-place")
    g.add_argument("--mirror-about", choices=["camera", "f"], default="camera",
                    help="--policy-mirror's line for f: the camera's centre column (camera; refused when f sits "
                         "more than 0.04 of the image off its apple across, read from the demonstrations' last "
                         "frames), or where this network's f marks that line (f: 0.5 plus that offset)")
    g.add_argument("--policy-lower-stop", type=float, default=None, metavar="MM",
                    help="--policy-steps sees half the lowering frames (demonstrated dz = -1) with the tip on a "
                         "lower height the arm's steps reach, dz labelled toward MM, the height the expert lowers "
                         "to (reach: 20), dx and dy as demonstrated (beyond the paper; default off). Reach only. "
                         "Measured with --policy-input axes-displacement: 95.75 %% of validation reaches against "
                         "94.45 %% lowering to the floor, where the tip pushes its apple (the reach recipe's)")
    g.add_argument("--policy-lower-climb", action=argparse.BooleanOptionalAction, default=False,
                    help="--policy-steps sees half the travelling frames (dz = 0 at the demonstrations' highest "
                         "height) with the tip lower, labelled climb straight up (dx = dy = 0, dz = +1), the "
                         "expert's rule before it moves across the table (beyond the paper; default off). Reach only")
    g.add_argument("--policy-reverse-x", action=argparse.BooleanOptionalAction, default=False,
                    help="--policy-steps sees half the frames with the target's displacement from the tip along "
                         "the table's x reversed (f's v mirrored about the point below the tip plus f's own offset, "
                         "dx reversed; beyond the paper). Only where the expert's move along x is the same on "
                         "either side of the tip: reach and pick-place (its frames with the gripper open), not push")
    g.add_argument("--policy-gate-reverse", type=float, default=None, metavar="MM",
                    help="export two policy stages as one policy.onnx: the plain one, and one fitted with the x "
                         "reversal (--reverse-about / --reverse-min-mm / --reverse-moving / --reverse-append) used "
                         "where f puts the target more than MM nearer the robot than the tip (beyond the paper; "
                         "default off)")
    g.add_argument("--reverse-about", choices=["lowering", "approach"], default="lowering",
                    help="where --policy-reverse-x reads f's offset down the image: at the demonstrations' first "
                         "lowering frames (default), or the first frame's f against the tip where the approach "
                         "ends (the grasp, or reach's last frame), where nothing covers the apple")
    g.add_argument("--reverse-min-mm", type=float, default=0.0, metavar="MM",
                    help="--policy-reverse-x leaves a frame as it was when its target lies within MM of the tip "
                         "along x, where the gripper covers the apple (default 0: every frame)")
    g.add_argument("--reverse-moving", action=argparse.BooleanOptionalAction, default=False,
                    help="--policy-reverse-x only on frames where the expert moved along x (default: every "
                         "frame with the gripper open)")
    g.add_argument("--reverse-append", action=argparse.BooleanOptionalAction, default=False,
                    help="--policy-reverse-x keeps every frame as it was and adds the reversed ones after them "
                         "(default: half the frames replaced by their reversal each step)")


def add_localizer_args(g) -> None:
    g.add_argument("--vision-from", type=Path, metavar="BUNDLE",
                    help="start the trunk from BUNDLE's trained vision.onnx (a score-map bundle, e.g. one "
                         "trained on another task's demonstrations of the same objects); with --steps 0 "
                         "only the policy stage trains, on that network's f")
    g.add_argument("--sharpen", type=float, default=1.0, metavar="K",
                    help="with --vision-from: multiply the loaded localizer's logits (g's 1x1 weight and "
                         "the score weight) by K before the policy stage, and export them so (1: as "
                         "loaded). The score map's raster step is 0.21 logits at -120, so two instances a "
                         "few raster positions apart share the softmax; K sharpens that. Measured, reach policy "
                         "stage on five networks: K = 3 gives 69.0 / 73.5 %% greedy / drawn against 66.0 / 68.0; "
                         "with --policy-input axes-displacement, K = 5 (reach's recipe) 94.45 %% mean drawn over "
                         "policy seeds 0-4 against 93.15 %% at 3 (docs/experiments/table2.md)")
    g.add_argument("--input-shift", type=int, nargs=2, default=[0, 0], metavar=("DOWN", "RIGHT"),
                    help="with --vision-from and --steps 0: move the image DOWN and RIGHT pixels (negative: up, "
                         "left; edges repeated) before the loaded trunk, inside the exported vision.onnx, and fit "
                         "the policy stage on the f it gives (beyond the paper; 0 0: as loaded). Where an "
                         "apple's drawn centre lies on a cell boundary the task names it by the later cell, and the "
                         "reach network's first picks follow the earlier one more often (1217 against 1201 of 1240); "
                         "a pixel down moves those apples off the boundary. Measured on reach, 1 -1: "
                         "the named apple chosen on 97.25-98.5 %% of validation layouts against 96.5-97.25 %%, "
                         "success 96.5 %% mean over policy seeds 0-4 against 96.35 %%; not in any recipe "
                         "(docs/experiments/table2.md, \"The target the image shows\")")
    g.add_argument("--refine", type=int, default=0, metavar="R",
                    help="export f refined to the centroid of a second softmax over g alone in the (2R+1)^2 cells "
                         "around f's cell, and fit the policy stage on it (beyond the paper; 0: off). The score "
                         "map's row step puts an apple's mass on its first row, so f moves by whole rows; the "
                         "window needs no order (docs/experiments/table2.md, \"f to a fraction of a cell\")")
    g.add_argument("--refine-centre", choices=["f", "peak"], default="f",
                    help="where --refine's window sits: on f's cell (f) or on the first softmax's most probable "
                         "cell (peak: where two instances share the mass f lies between them, the peak on one)")
    g.add_argument("--refine-weight", type=float, default=3.0, metavar="W",
                    help="--refine's logit scale: W times g's 1x1 weights over the largest of them (default 3: "
                         "the apple's cells share the mass, the table's get almost none)")
    g.add_argument("--track-weight", type=float, default=0.0, metavar="A",
                    help="the runtime keeps the last frame's instance ahead: on every frame but an episode's "
                         "first, A exp(-d^2 / 2 S^2) added to the first softmax's logits, d the cells from the "
                         "last frame's f (the manifest's track_weight / track_sigma; beyond the paper; 0: off). "
                         "Above its target the gripper hides part of it and f jumps to another apple and back "
                         "(docs/experiments/table2.md, \"The instance kept from tick to tick\"). The policy "
                         "stage is fitted on each frame's f on its own unless --track-in-fit")
    g.add_argument("--track-sigma", type=float, default=2.0, metavar="S",
                    help="--track-weight's width S, in feature cells (default 2: an apple is about two cells)")
    g.add_argument("--track-in-fit", action=argparse.BooleanOptionalAction, default=False,
                    help="with --track-weight, fit the policy stage on f tracked the same way through each "
                         "demonstration (measured worse: pick-and-place 83.5 %% against 89.0 %% fitted on each "
                         "frame on its own, policy seed 1, table2.md)")
