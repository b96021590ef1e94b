"""Add an int8 vision graph to a bundle: static QDQ quantization calibrated on the task's frames.

    python -m mial_train.quantize BUNDLE --calib DATA [--frames 256] [--seed 0]

DATA is what the bundle was trained on: a `mial synth localization` directory (images.npy) or a
`mial record` directory (ep-NNN/images.npy); frames must already be at the bundle's input size.
onnxruntime's `quantize_static` writes `vision-int8.onnx` (QDQ: int8 weights per output
channel, int8 activations with min/max ranges measured on the calibration frames). The int8
golden outputs come from onnxruntime running that graph node by node as the ONNX spec defines
each operator (no fusion: see `session`) on the bundle's golden inputs, then `localize.onnx`
and the greedy autoregressive `policy.onnx` on its g, so mial's int8 path is checked against
the graph's own definition computed by another engine (docs/bundles.md, "int8"). The manifest gains
an `[int8]` table and the new files' sha256; nothing the f32 path reads changes.
"""
from __future__ import annotations

import argparse
import hashlib
import sys
import tomllib
from pathlib import Path

import numpy as np
import onnxruntime as ort
from onnxruntime.quantization import (CalibrationDataReader, CalibrationMethod, QuantFormat, QuantType,
                                      quantize_static)

from . import recipe
from .bundle import _toml, preprocess
from .model import HEAD_SIZES

GRAPH = "vision-int8.onnx"
GOLDEN = "golden-int8"


def calibration_frames(data: Path, n: int, seed: int, hw: tuple[int, int], pool: int | None = None) -> np.ndarray:
    """n frames drawn from the first `pool` of DATA (uint8 HWC; all of it by default), refused by
    name when their size is not the bundle's."""
    if (data / "images.npy").exists():
        images = np.load(data / "images.npy", mmap_mode="r")
    else:
        eps = sorted(p for p in data.iterdir() if p.is_dir() and p.name.startswith("ep-") and "." not in p.name)
        if not eps:
            sys.exit(f"{data}: neither images.npy nor ep-NNN/images.npy (make it with `mial synth` or `mial record`)")
        images = np.concatenate([np.load(ep / "images.npy") for ep in eps])
    if images.ndim != 4 or tuple(images.shape[1:3]) != hw:
        sys.exit(f"{data}: frames are {images.shape[1:3]}, the bundle's input is {hw} (height, width)")
    pool = len(images) if pool is None else min(pool, len(images))
    pick = np.random.default_rng(seed).permutation(pool)[:n]
    return np.asarray(images[np.sort(pick)])


class Frames(CalibrationDataReader):
    def __init__(self, frames: np.ndarray, mean, std):
        self.items = iter([{"x": preprocess(f, mean, std)} for f in frames])

    def get_next(self):
        return next(self.items, None)


def session(path: Path) -> ort.InferenceSession:
    """onnxruntime with its graph rewrites off: every node (QuantizeLinear, DequantizeLinear,
    Conv, ...) as the ONNX spec defines it. Its fused integer kernels (level ≥ extended) are
    not the reference: on x86 without VNNI their u8·s8 pair sums saturate int16 and move
    5 % of g's cells by more than 0.05 (measured on loc-score-n4096)."""
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL
    return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])


def greedy_policy(policy: ort.InferenceSession, f: np.ndarray, state: np.ndarray):
    """The logits of every head under greedy feedback, as bundle.write_bundle computes them."""
    prev = np.zeros((1, sum(HEAD_SIZES)), np.float32)
    logits, actions, off = [], [], 0
    for size in HEAD_SIZES:
        z = policy.run(None, {"f": f, "c": state[None].astype(np.float32), "prev": prev})[0][0, off:off + size]
        a = int(np.argmax(z))
        logits.append(z)
        actions.append(a)
        prev[0, off + a] = 1.0
        off += size
    return np.concatenate(logits).astype(np.float32), np.asarray(actions, np.int64)


def goldens(bundle: Path, m: dict) -> tuple[list[str], dict]:
    """Writes golden-int8/NN/*.npy from onnxruntime; returns the files and the int8-vs-f32 gaps."""
    vision = session(bundle / GRAPH)
    spatial = m["localization"]["kind"] == "spatial-softmax"
    localize = session(bundle / "localize.onnx") if spatial else None
    policy = session(bundle / "policy.onnx") if "actions" in m else None
    files, gap = [], {"g": 0.0, "f": 0.0, "actions_equal": 0}
    for i in range(m["golden"]["cases"]):
        src = bundle / m["golden"]["dir"] / f"{i:02d}"
        out = bundle / GOLDEN / f"{i:02d}"
        out.mkdir(parents=True, exist_ok=True)
        y = vision.run(None, {"x": np.load(src / "x.npy")})[0]
        arrays = {}
        if spatial:
            arrays["g"] = y
            y = localize.run(None, {"g": y})[0]
            gap["g"] = max(gap["g"], float(np.abs(arrays["g"] - np.load(src / "g.npy")).max()))
        arrays["f"] = y
        gap["f"] = max(gap["f"], float(np.abs(y - np.load(src / "f.npy")).max()))
        if policy is not None:
            arrays["logits"], arrays["actions"] = greedy_policy(policy, y, np.load(src / "state.npy"))
            gap["actions_equal"] += int((arrays["actions"] == np.load(src / "actions.npy")).all())
        for k, v in arrays.items():
            np.save(out / f"{k}.npy", np.ascontiguousarray(v))
            files.append(f"{GOLDEN}/{i:02d}/{k}.npy")
    return files, gap


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bundle", type=Path)
    ap.add_argument("--calib", type=Path, required=True, help="frames of the task (synth or record directory)")
    ap.add_argument("--frames", type=int, default=256, help="calibration frames (default 256)")
    ap.add_argument("--seed", type=int, default=0, help="which frames are drawn (default 0)")
    ap.add_argument("--pool", type=int, help="draw only from the first K frames: the scenes a bundle trained on "
                    "N < all of them saw (Table I at N = 32 / 8; default: every frame)")
    a = ap.parse_args(argv)
    m = tomllib.loads((a.bundle / "manifest.toml").read_text())
    if "int8" in m:
        sys.exit(f"{a.bundle}: already has [int8]; restore the manifest without it (git checkout) to redo it")
    inp = m["input"]
    frames = calibration_frames(a.calib, a.frames, a.seed, (inp["height"], inp["width"]), a.pool)
    quantize_static(str(a.bundle / "vision.onnx"), str(a.bundle / GRAPH), Frames(frames, inp["mean"], inp["std"]),
                    quant_format=QuantFormat.QDQ, per_channel=True, activation_type=QuantType.QInt8,
                    weight_type=QuantType.QInt8, calibrate_method=CalibrationMethod.MinMax)
    files, gap = goldens(a.bundle, m)
    # Flat, because the manifest is tables of scalars; mial reads `vision` and `golden` and
    # ignores nothing else silently: the rest is provenance it prints with `mial inspect`.
    argv = sys.argv[1:] if argv is None else list(argv)
    m["int8"] = {"vision": GRAPH, "golden": GOLDEN, "command": recipe.command("mial_train.quantize", argv),
                 "calibration_frames": len(frames), "calibration_seed": a.seed,
                 "calibration_pool": a.pool or 0, "calibration_method": "minmax",
                 "weights": "int8 per output channel", "activations": "int8", "onnxruntime": ort.__version__,
                 "f32_gap_g": gap["g"], "f32_gap_f": gap["f"]}
    if "actions" in m:
        m["int8"]["f32_actions_equal"] = gap["actions_equal"]
    for f in [GRAPH, *files]:
        m["files"][f] = hashlib.sha256((a.bundle / f).read_bytes()).hexdigest()
    (a.bundle / "manifest.toml").write_text(_toml(m))
    acts = f", actions equal {gap['actions_equal']}/{m['golden']['cases']}" if "actions" in m else ""
    print(f"{a.bundle}: {GRAPH} from {len(frames)} frames of {a.calib}; int8 vs f32 on the golden cases: "
          f"|dg| {gap['g']:.4f}, |df| {gap['f']:.4f}{acts}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
