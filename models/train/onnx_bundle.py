"""A bundle's graphs under onnxruntime, outside mial: the diagnosis scripts' shared opening
(heldout_f.py, release_pull.py, table1_failures.py)."""
from pathlib import Path

import numpy as np
import onnxruntime as ort
import tomllib


def sessions(bundle: Path, *names: str) -> list:
    """One single-threaded session per graph name (vision, localize, policy); None where the
    bundle has no such graph (the regression baselines have no localize.onnx)."""
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    return [ort.InferenceSession(str(bundle / f"{n}.onnx"), so) if (bundle / f"{n}.onnx").exists() else None
            for n in names]


def preprocess(bundle: Path, images: np.ndarray) -> np.ndarray:
    """uint8 [N, H, W, 3] -> x [N, 3, H, W] with the manifest's [input] mean and std."""
    m = tomllib.loads((bundle / "manifest.toml").read_text())["input"]
    x = (images.astype(np.float32) / 255.0 - np.array(m["mean"], np.float32)) / np.array(m["std"], np.float32)
    return np.ascontiguousarray(x.transpose(0, 3, 1, 2))


def locate(vision, localize, x1: np.ndarray) -> np.ndarray:
    """f [1, 2] of one preprocessed image [1, 3, H, W]: vision.onnx, then localize.onnx if any."""
    out = vision.run(None, {"x": x1})[0]
    return localize.run(None, {"g": out})[0] if localize is not None else out
