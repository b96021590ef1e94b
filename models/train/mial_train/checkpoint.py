"""A training run's whole state at one step, to go on from it with one option changed.

Why: a swing of the map's level that starts at step 3040 of a 50-minute run can only be tested
against a change (a larger Adam epsilon, a lower learning rate) by training the 3000 steps
before it again, once per change, and a change made from step 1 moves the whole trajectory, so
the swing may not come where it came. Saved once at step S and resumed, every change meets the
same weights, the same Adam moments and the same next batches: a run resumed with no change
repeats the original bit for bit (`tests/checkpoint_check.py`), so what differs after S is the
change's doing.

What is saved: every module's parameters and buffers, Adam's per-parameter state keyed by the
parameter's name (so a resumed run may split the optimiser's groups differently, as
`--last-eps` does), the global torch generator (dropout), the trainer's own generators (batch
sampling, augmentation) and the step. Not saved: the best-window keeper (a resumed run keeps its
windows from the step it resumes at) and the options, which are the resumed run's own.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import torch
from torch import nn


def add_args(ap: argparse.ArgumentParser) -> None:
    """--checkpoint / --checkpoint-at / --resume / --stop-after, read by `loop.run`."""
    ap.add_argument("--checkpoint", type=Path, metavar="FILE",
                    help="save the run's whole state (weights, Adam's moments, every generator) here "
                         "at --checkpoint-at, to --resume from it with one option changed")
    ap.add_argument("--checkpoint-at", type=int, metavar="STEP", help="the step --checkpoint saves after")
    ap.add_argument("--resume", type=Path, metavar="FILE",
                    help="go on from a --checkpoint file with this run's options (the same ones "
                         "repeat the saved run bit for bit; see mial_train/checkpoint.py)")
    ap.add_argument("--stop-after", type=int, metavar="STEP",
                    help="end the run after this step, its schedule still that of --steps (to follow "
                         "a resumed run a short way; the bundle holds the weights of that step)")


def named_parameters(modules: list[nn.Module]) -> dict[str, nn.Parameter]:
    """Every parameter of `modules` under a name that does not depend on the optimiser's groups."""
    return {f"{i}.{n}": p for i, m in enumerate(modules) for n, p in m.named_parameters()}


def save(path: Path, step: int, modules: list[nn.Module], opt: torch.optim.Optimizer,
         generators: tuple[torch.Generator, ...]) -> None:
    named = named_parameters(modules)
    state = {
        "step": step,
        "modules": [m.state_dict() for m in modules],
        "adam": {n: opt.state[p] for n, p in named.items() if p in opt.state},
        "rng": torch.get_rng_state(),
        "generators": [g.get_state() for g in generators],
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(state, path)


def load(path: Path, modules: list[nn.Module], opt: torch.optim.Optimizer,
         generators: tuple[torch.Generator, ...]) -> int:
    """Restores the state `save` wrote into the modules, the optimiser and the generators;
    returns the step it was saved at. Fails naming the file when it does not fit this run."""
    # On the CPU whichever device saved it; the weights and Adam's moments go to the run's own
    # (a GPU's checkpoint resumes on a machine without one, and the other way round).
    state = torch.load(path, weights_only=False, map_location="cpu")
    if len(state["modules"]) != len(modules) or len(state["generators"]) != len(generators):
        raise SystemExit(f"{path}: saved by a run of another shape ({len(state['modules'])} modules, "
                         f"{len(state['generators'])} generators; this run has {len(modules)} and {len(generators)})")
    for m, sd in zip(modules, state["modules"]):
        try:
            m.load_state_dict(sd)
        except RuntimeError as e:
            raise SystemExit(f"{path}: its weights do not fit this run's network: {e}") from None
    named = named_parameters(modules)
    for n, s in state["adam"].items():
        if n not in named:
            raise SystemExit(f"{path}: Adam state for {n}, which this run's network does not have")
        # Adam keeps its step count on the CPU (unless capturable or fused); the moments beside the weight.
        opt.state[named[n]] = {k: (v.clone() if k == "step" else v.to(named[n].device, copy=True))
                               if torch.is_tensor(v) else v for k, v in s.items()}
    torch.set_rng_state(state["rng"])
    for g, s in zip(generators, state["generators"]):
        g.set_state(s)
    return int(state["step"])
