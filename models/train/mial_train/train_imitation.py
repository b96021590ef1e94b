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

import sys
import time

import numpy as np
import torch

from . import imitation_args, loop, recipe
from .augment import occlude, occlude_at, shift_by_cells, shift_table
from .bundle import read_policy, read_trunk, write_bundle
from .demos import (MEAN, STD, approach_frames, f_corr, head_accuracy, heads_loss, load, locate,
                    locate_tracked, one_hot_prev)
from .loop import Batch, entropy_floor_penalty, level_cap_penalty, live_range_penalty, peak_up_penalty, skewness
from .model import Localizer, Regression, Trunk, Vision, exported_layer
from .policy_stage import fit_frozen, new_policy, reverses, lower_args


def parser():
    """The options (`imitation_args`), with this module's text as `--help`'s description."""
    return imitation_args.parser(__doc__)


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


def localizer_schedule(loc, a, step: int, score_step: int | None = None) -> None:
    """The softmax's softening (--anneal-steps) and the score map's warm-up (--score-warmup)
    at this step; both reach 1, the paper's layer, when they end. `score_step` is the warm-up's
    own clock where --score-gate holds it back (the step itself otherwise)."""
    if loc is None:
        return
    loc.temperature = loop.anneal_factor(a, step)
    if a.score_warmup is not None:
        lo, hi = a.score_warmup
        loc.score_factor = loop.ramp(step if score_step is None else score_step, lo, hi - lo)


def map_spread(u: torch.Tensor) -> torch.Tensor:
    """This rank's mean over its maps of each pre-tanh map's spread over its own cells (what
    --score-gate reads, averaged over the ranks): a map's own spread, not the batch's, so that
    a level differing from image to image does not count as contrast."""
    return u.detach().float().flatten(1).std(dim=1).mean()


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


def start_vision(a, trunk, loc) -> None:
    """--vision-from: the trunk and localizer from a trained bundle, with --sharpen applied."""
    if a.vision_from is None:
        return
    a.vision_from = recipe.in_repository(a.vision_from)  # resolved once: loaded and recorded
    read_trunk(trunk, loc, a.vision_from)
    trunk.shift = tuple(a.input_shift)
    if a.sharpen != 1.0:
        with torch.no_grad():  # both terms of the logits: the order's margins grow with g's contrast
            loc.conv.weight.mul_(a.sharpen)
            loc.score_weight.mul_(a.sharpen)


def param_groups(a, trunk, loc, reg, policy) -> list[dict]:
    """The end-to-end stage's optimiser groups: trunk (and FC regression), policy, localizer."""
    main_params = list(trunk.parameters()) + (list(reg.parameters()) if reg else [])
    # Adam's first steps on fresh moments are lr-sized whatever the gradient's size, so a trunk
    # released after --policy-first moves every weight the same length at once (measured: g's
    # mean -0.05 -> +0.82 within 50 steps). --trunk-warmup ramps its lr instead; on the seed
    # measured that removed the jump but not the drift that followed (table2.md).
    groups = [{"params": main_params, "lr": a.lr, "warmup": (a.policy_first, a.trunk_warmup)},
              {"params": list(policy.parameters()), "lr": a.lr if a.lr_policy_e2e is None else a.lr_policy_e2e}]
    if loc is not None:
        groups.append({"params": [p for p in loc.parameters() if p.requires_grad], "lr": a.lr_loc})
    return groups


class EndToEnd:
    """The end-to-end stage's batch and progress line for `loop.run`: the Fig. 2 network on
    the demonstrations' frames, teacher-forced, with the stage's augmentations and penalties."""

    def __init__(self, a, data, nets, held_out):
        self.a, self.held_out, self.last = a, held_out, {}
        self.x, self.c, self.cls, self.tgt, self.prev, self.pool, self.meta = data
        self.trunk, self.loc, self.reg, self.policy = nets
        self.gen = torch.Generator().manual_seed(a.seed)
        # The score map's warm-up clock under --score-gate: it starts at FROM and advances on the
        # steps whose map has the contrast asked for (the run's step otherwise).
        self.score_step = a.score_warmup[0] if a.score_warmup is not None else 0

    def policy_f(self, step: int, f: torch.Tensor) -> torch.Tensor:
        # While the trunk is held, f is nearly constant and its weights would drift as a bias
        # would; the centre is 0 once standardised, so they get no gradient until they are zeroed.
        a = self.a
        return torch.full_like(f, 0.5) if a.zero_f_weights and step <= a.policy_first else f

    def frames(self, step: int):
        """This step's batch drawn and augmented on every rank, and this rank's share of it."""
        a, gen, loc = self.a, self.gen, self.loc
        gated = a.score_gate is not None and step > a.score_warmup[0]  # check(): a gate has a warm-up
        localizer_schedule(loc, a, step, self.score_step if gated else None)
        if a.zero_f_weights and step == a.policy_first + 1:  # the release (policy_f)
            with torch.no_grad():
                self.policy.trunk[0].weight[:, :2].zero_()  # its first inputs are f (x, y)
        pool = self.pool
        idx = pool[torch.randint(0, len(pool), (min(a.batch, len(pool)),), generator=gen)]
        xb, tb, cb, moved = self.x[idx], self.tgt[idx], self.c[idx], torch.zeros(len(idx), dtype=torch.bool)
        # A feature cell is 4 pixels: the Fig. 2 trunk pools twice.
        if a.shift_cells > 0:
            xb, tb, moved = shift_by_cells(xb, tb, a.shift_cells, 4, gen, a.shift_prob)
        if a.table_shift_cells > 0:
            xb, cb, tb = shift_table(xb, cb, tb, a.table_shift_cells, 4, self.meta["view_mm"], gen, a.table_shift_prob)
        xb = occlusions(xb, step, a, gen, self.trunk, loc if loc is not None else self.reg)
        # The whole batch is drawn (and shifted) on every rank, then each trains on its share.
        kept_total = int((~moved).sum())  # of the whole batch: each rank's share is divided by it
        mine = loop.shard(a, torch.arange(len(idx)))
        idx, xb, tb, cb, moved = idx[mine], xb[mine], tb[mine], cb[mine], moved[mine]
        return kept_total, tuple(v.to(a.device) for v in (xb, tb, moved, cb, self.prev[idx], self.cls[idx]))

    def batch(self, step: int) -> Batch:
        a, loc = self.a, self.loc
        kept_total, (xb, tb, moved, cb, pb, kb) = self.frames(step)
        with torch.autocast(a.device.split(":")[0], dtype=torch.bfloat16, enabled=a.bf16), \
                torch.set_grad_enabled(step > a.policy_first):
            u, g = self.trunk.features(xb, a.tanh_fp32)
        # The localizer in f32: score differences of neighbouring cells (1/(H*W)) vanish in bf16.
        f = loc(g.float()) if loc is not None else self.reg(g.float())
        spread = map_spread(u)
        if a.score_gate is not None and step >= a.score_warmup[0]:
            self.score_step += float(loop.global_mean(a, spread)) >= a.score_gate
        keep_a = ~moved
        logits = self.policy(self.policy_f(step, f.float())[keep_a], cb[keep_a], pb[keep_a])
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
        self.last.update(g=g.detach(), f_err=f_err, f_mean=f.detach().float().mean(0).tolist())
        log = {"f_err": f_err, **f_corr(f.detach().float(), tb), "g_skew": float(skewness(g.detach(), 1e-6).mean()),
               "map_sd": float(spread)}
        if loc is not None:
            log["score_factor"] = float(loc.score_factor)
        return Batch(loss, g=g, logits=z, pre=u, log=log)

    def progress(self, step: int) -> str:
        # g pinned at -1 everywhere is the collapse to a constant f: worth seeing early.
        a, last, held_out = self.a, self.last, self.held_out
        g = last["g"]
        if a.rank != 0:
            return ""
        msg = f" g in [{float(g.min()):.2f}, {float(g.max()):.2f}] |f - target| {last['f_err']:.3f} f mean ({last['f_mean'][0]:.2f}, {last['f_mean'][1]:.2f})"
        if held_out is not None and (step % 250 == 0 or step == a.steps):
            self.trunk.eval()
            with exported_layer(self.loc):  # measured on the layer as it will be exported
                vf = locate(Vision(self.trunk, self.reg), self.loc, held_out[0])
            err = (vf - held_out[3]).norm(dim=1).mean()
            # The held-out demonstrations' own actions: what a run can be judged by without
            # positions (the f error beside it is for the report).
            with torch.no_grad():
                vf_, c_, p_, k_ = (v.to(a.device) for v in (vf, held_out[1], one_hot_prev(held_out[2]), held_out[2]))
                act = heads_loss(self.policy(self.policy_f(step, vf_), c_, p_), k_)
            self.trunk.train()
            msg += f" held-out |f - target| {float(err):.3f} action loss {float(act):.3f}"
        return msg


def score_gate_report(a, loc, tag: str) -> float | None:
    """The score map's factor the end-to-end stage ended on under --score-gate (None without it).
    The exported layer has the whole score map whatever the stage reached, so a run whose gate
    held the warm-up past its end is said to be one, loudly, and the manifest records it."""
    if a.score_gate is None or loc is None or a.steps == 0:
        return None
    if loc.score_factor < 1.0:
        print(f"{tag} warning: --score-gate {a.score_gate} held the score map's warm-up to a factor of "
              f"{loc.score_factor:.3f} by the last step, and the exported layer has it whole: run longer "
              "(--steps) or lower --score-gate", file=sys.stderr, flush=True)
    return float(loc.score_factor)


def frozen_vision(a, trunk, loc, reg):
    """The trained network as exported, on the CPU: the paper's softmax (a run shorter than the
    anneal or the warm-up exports the paper's layer), with --refine and --track-weight set."""
    if loc is not None:
        loc.temperature, loc.score_factor = 1.0, 1.0
    trunk = trunk.cpu()
    loc, reg = (m.cpu() if m is not None else None for m in (loc, reg))
    if a.refine > 0:
        with torch.no_grad():
            w = loc.conv.weight.flatten()  # the score map appends no channel: one weight per g channel
            loc.refine_radius, loc.refine_weights = a.refine, (a.refine_weight * w / w.abs().max()).tolist()
            loc.refine_centre = a.refine_centre
    if a.track_weight > 0:
        loc.track_weight, loc.track_sigma = a.track_weight, a.track_sigma
    return Vision(trunk, reg).eval(), loc


def main(argv=None) -> int:
    a = recipe.parse(parser(), argv, ("method", "data", "out"))
    loop.init_distributed(a)
    torch.manual_seed(a.seed)
    torch.set_num_threads(a.threads)
    torch.set_flush_denormal(a.flush_denormal)
    x, c, cls, tgt, raw, states, meta, episode = load(a.data)
    n_eps = len(np.unique(episode))
    pool = approach_frames(cls, episode) if a.approach_only else torch.arange(len(x))
    h, w = x.shape[2], x.shape[3]
    trunk, loc, reg = build(a, h, w)
    imitation_args.check(a, meta, loc, h, w)
    start_vision(a, trunk, loc)
    policy = new_policy(a, c.mean(dim=0), c.std(dim=0).clamp(min=1e-3), meta)
    if a.policy_from is not None:
        a.policy_from = recipe.in_repository(a.policy_from)
        read_policy(policy, a.policy_from)
    for m in (trunk, loc, reg, policy):
        if m is not None:
            m.to(a.device)
    prev = one_hot_prev(cls)
    groups = param_groups(a, trunk, loc, reg, policy)
    t0 = time.time()
    tag = f"[{a.method} {meta['task']}]"
    print(f"{tag} {n_eps} episodes, {len(x)} frames {w}x{h}"
          + (f", end to end on their {len(pool)} approach frames" if a.approach_only else ""), flush=True)
    held_out = load(a.val) if a.val is not None else None
    e2e = EndToEnd(a, (x, c, cls, tgt, prev, pool, meta), (trunk, loc, reg, policy), held_out)
    keep = loop.run(a, groups, e2e.batch, modules=[m for m in (trunk, loc, reg, policy) if m is not None],
                    trunk=trunk, tag=tag, every=e2e.progress, generators=(e2e.gen,))
    if a.rank != 0:
        return 0  # every rank holds the same weights; rank 0 fits the policy stage and exports
    a.score_factor_end = score_gate_report(a, loc, tag)
    vision, loc = frozen_vision(a, trunk, loc, reg)
    policy = policy.cpu().eval()
    # The runtime tracks (the manifest); the fit sees each frame's f on its own unless asked.
    tracked_fit = a.track_in_fit and a.track_weight > 0
    fs = locate_tracked(vision, loc, x, episode) if tracked_fit else locate(vision, loc, x)
    a.mirror_f_centre, a.reverse_offset_v = 0.5, 0.0  # the manifest's, when the stage sets none
    if a.policy_steps > 0:
        policy = fit_frozen(a, vision, loc, policy, (fs, c, cls, prev), episode, meta, tag)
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
                "anneal_steps": a.anneal_steps, "score_warmup": a.score_warmup, "score_gate": a.score_gate, "score_factor_end": a.score_factor_end, "policy_first": a.policy_first, "trunk_warmup": a.trunk_warmup, "zero_f_weights": a.zero_f_weights,
                "peak_up": a.peak_up,
                **({"level_cap": a.level_cap, "level_weight": a.level_weight} if a.level_cap is not None else {}),
                "vision_from": recipe.relative(a.vision_from), **({"policy_from": recipe.relative(a.policy_from)} if a.policy_from else {}),
                **({"policy_also": recipe.relative(a.policy_also)} if a.policy_also else {}), **({"sharpen": a.sharpen} if a.sharpen != 1.0 else {}),
                **({"input_shift": list(a.input_shift)} if tuple(a.input_shift) != (0, 0) else {}),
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
                **({"policy_lower_stop_mm": a.policy_lower_stop, "policy_lower_climb": a.policy_lower_climb}
                   if lower_args(a, meta) else {}),
                **({f"val_{k}": v for k, v in val.items()} if val else {}), "torch": torch.__version__})
    print(f"wrote {a.out} in {time.time() - t0:.0f}s")


if __name__ == "__main__":
    sys.exit(main())
