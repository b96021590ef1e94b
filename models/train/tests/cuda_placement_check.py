"""Both trainers' `--device cuda` path, held to the GPU's placement rules on a machine without
one, and trained to the same weights as `--device cpu`.

    cd models/train && python tests/cuda_placement_check.py LOCALIZATION_DATA LOCALIZATION_VAL RECORDING RECORDING_VAL

LOCALIZATION_DATA / _VAL are `mial synth localization --split train` / `--split val`
directories, RECORDING / _VAL `mial record` ones (reach). Each run goes a few steps through the
recipes' end-to-end stage (and the imitation trainer's policy stage and held-out progress line)
under `cuda_stand_in.stand_in_cuda()`: an op mixing a GPU tensor with a CPU one, a numpy() of a
GPU tensor or a GPU draw from a CPU generator fails the run, as it would on a GPU. The stand-in
computes on the CPU, so the exported weights must then be those of the same command with
`--device cpu`, bit for bit. What it cannot show is in cuda_stand_in's docstring; the rules
themselves are checked first, on ops PyTorch is known to accept and to refuse on a GPU.
Where PyTorch sees a GPU the same runs go to it instead, the weights compared to 1e-2.
"""
from __future__ import annotations

import contextlib
import io
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from cuda_stand_in import available, stand_in_cuda  # noqa: E402
from ddp_equivalence import weights  # noqa: E402
from mial_train import loop, train_imitation, train_localization  # noqa: E402


# On a machine with a GPU the same runs go to it, and the weights must agree to float rounding
# that Adam's first steps may enlarge (TF32 off, so that matmuls and convolutions round as fp32).
REAL = torch.cuda.is_available()
TOLERANCE = 1e-2 if REAL else 0.0


def refused(fn) -> bool:
    try:
        fn()
    except (RuntimeError, TypeError):
        return True
    return False


def check_rules() -> None:
    """The stand-in refuses what a GPU refuses and accepts what it accepts."""
    with stand_in_cuda():
        d, c = torch.ones(3, device="cuda"), torch.ones(3)
        assert refused(lambda: d + c), "a CPU tensor beside a GPU one"
        assert refused(lambda: torch.where(d > 0, d, c)), "torch.where across devices"
        assert refused(lambda: d.numpy()), "numpy() of a GPU tensor"
        assert refused(lambda: np.asarray(d)), "np.asarray of a GPU tensor"
        gen = torch.Generator().manual_seed(0)
        assert refused(lambda: torch.rand(3, device="cuda", generator=gen)), "a GPU draw from a CPU generator"
        assert refused(lambda: torch.nn.Linear(3, 2)(d)), "a CPU module on a GPU input"
        lin = torch.nn.Linear(3, 2).to("cuda")
        out = lin(d[None]) + torch.tensor(1.0)  # a CPU scalar goes along
        out.sum().backward()
        assert float(lin.weight.grad.abs().sum()) > 0
        picked = d[torch.tensor([0, 2])]  # CPU indices into a GPU tensor
        assert picked.cpu().tolist() == [1.0, 1.0] and not refused(lambda: picked.cpu().numpy())
        assert torch.equal(d.cpu() + c, torch.full((3,), 2.0)), "a copy to the CPU is a CPU tensor"
    print("stand-in rules: the GPU's refusals refused, its allowances allowed")


@contextlib.contextmanager
def cuda_allowed():
    """The trainers' own `torch.cuda.is_available()` check sees a GPU (and only that check)."""
    real = loop.init_distributed

    def init(a):
        with available():
            real(a)

    loop.init_distributed = init
    try:
        yield
    finally:
        loop.init_distributed = real


def run(main, argv: list[str], device: str) -> None:
    quiet = io.StringIO()
    with contextlib.redirect_stdout(quiet):
        if device == "cuda" and REAL:
            assert main(argv + ["--device", "cuda"]) == 0
        elif device == "cuda":
            with cuda_allowed(), stand_in_cuda():
                assert main(argv + ["--device", "cuda"]) == 0
        else:
            assert main(argv + ["--device", "cpu"]) == 0


def same(module, argv: list[str], what: str, root: Path) -> None:
    one, two = root / f"{what}-cpu", root / f"{what}-cuda"
    run(module.main, argv + ["--out", str(one)], "cpu")
    run(module.main, argv + ["--out", str(two)], "cuda")
    a, b = weights(one), weights(two)
    diff = differ(a, b)
    assert not diff, f"{what}: --device cuda trained other weights than --device cpu: {diff[:4]}"
    print(f"{what}: --device cuda {'on the GPU' if REAL else 'under the GPU rules'}, the --device cpu weights "
          f"{f'to {TOLERANCE}' if REAL else 'exactly'} ({len(a)} tensors)")


def differ(a: dict, b: dict) -> list[str]:
    """The tensors of bundle weights a and b that disagree (beyond TOLERANCE; NaN disagrees)."""
    assert a and a.keys() == b.keys(), a.keys() ^ b.keys()
    return [k for k in a if a[k].shape != b[k].shape
            or not (a[k].size == 0 or float(np.max(np.abs(a[k] - b[k]))) <= TOLERANCE)]


def resumed(argv: list[str], root: Path) -> None:
    """A checkpoint saved on the GPU resumes on the CPU, and one saved on the CPU on the GPU,
    each to the weights of the run without a stop (as tests/checkpoint_check.py on the CPU)."""
    through, runs = root / "through", {}
    run(train_localization.main, argv + ["--out", str(through)], "cpu")
    for saved, resumes in (("cuda", "cpu"), ("cpu", "cuda")):
        state = root / f"saved-{saved}.pt"
        run(train_localization.main, argv + ["--checkpoint", str(state), "--checkpoint-at", "3",
                                             "--out", str(root / f"saving-{saved}")], saved)
        out = root / f"resumed-{resumes}"
        run(train_localization.main, argv + ["--seed", "4", "--resume", str(state), "--out", str(out)], resumes)
        runs[f"saved on {saved}, resumed on {resumes}"] = out
    a = weights(through)
    for what, out in runs.items():
        assert not differ(a, weights(out)), f"checkpoint {what}: other weights than the run without a stop"
    print(f"checkpoint at step 3: {' and '.join(runs)}, the run without a stop exactly")


def main() -> int:
    data, val, rec, rec_val = (Path(p).resolve() for p in sys.argv[1:5])
    # The stand-in reports the meta device (cuda_stand_in.STAND_IN); load_state_dict warns that a
    # copy into a meta parameter does nothing, but the stand-in's copy_ copies (the checkpoint
    # comparison below fails otherwise).
    warnings.filterwarnings("ignore", message=".*copying from a non-meta parameter")
    if REAL:
        torch.backends.cuda.matmul.allow_tf32 = torch.backends.cudnn.allow_tf32 = False
        torch.backends.cudnn.deterministic = True
        print(f"on the GPU: {torch.cuda.get_device_name()}")
    else:
        check_rules()
    torch.set_num_threads(1)
    short = ["--steps", "6", "--threads", "1", "--seed", "3"]
    with tempfile.TemporaryDirectory() as d:
        root = Path(d)
        loc = ["--recipe", "recipes/table1.toml", "--n-train", "8", "--data", str(data), "--val", str(val),
               "--batch", "8", "--diag", str(root / "diag.jsonl"), *short]
        for method in ("fc", "conv", "softmax", "onehot", "coord", "score"):
            same(train_localization, loc + ["--method", method, "--no-bf16"], f"localization {method}", root)
        # Every batch option of the grid and its extensions, on the score map.
        same(train_localization, loc + ["--method", "score", "--no-bf16", "--whole-small-set", "--shift-cells", "2",
                                        "--decoy-prob", "0.5", "--copy-prob", "0.5", "--anneal-steps", "4"],
             "localization score, shifted and pasted", root)
        resumed(loc + ["--method", "score", "--no-bf16", "--no-keep-best", "--shift-cells", "2"], root)
        il = ["--data", str(rec), "--val", str(rec_val), "--policy-steps", "4", "--batch", "8", "--no-bf16", *short]
        same(train_imitation, ["--recipe", "recipes/il-paper-score-reach.toml", *il, "--policy-first", "2",
                               "--trunk-warmup", "2", "--anneal-steps", "4", "--score-warmup", "2", "5",
                               "--occlude-at-f-from", "3", "--refine", "2", "--refine-centre", "peak",
                               "--track-weight", "20"], "imitation score (Table II reach recipe)", root)
        same(train_imitation, ["--recipe", "recipes/il-paper-fc.toml", *il, "--shift-cells", "2",
                               "--table-shift-cells", "2"], "imitation fc", root)
    return 0


if __name__ == "__main__":
    sys.exit(main())
