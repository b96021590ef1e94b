"""A `mial record` recording, exported to a LeRobotDataset and read back by LeRobot, is the
same data, and the imitation trainer sees identical batches and ends with identical weights
from either.

    models/train/mial record --task reach --episodes 3 --out REC      (any recording)
    cd models/train && VENV/bin/python tests/lerobot_roundtrip.py REC

Runs in the LeRobot venv (requirements-lerobot.txt); exits non-zero on the first difference.
"""
from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from mial_train import lerobot, train_imitation  # noqa: E402


def check_same_data(rec: Path, out: Path) -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    meta = json.loads((rec / "meta.json").read_text())
    eps = lerobot.episodes(rec)
    ds = LeRobotDataset("mial/roundtrip", root=out)
    assert ds.meta.info["codebase_version"] == "v3.0", ds.meta.info["codebase_version"]
    assert ds.fps == meta["rate_hz"] and ds.meta.robot_type == "dobot_magician", (ds.fps, ds.meta.robot_type)
    assert ds.num_episodes == len(eps), (ds.num_episodes, len(eps))
    i = 0
    for e, ep in enumerate(eps):
        arrays = {k: np.load(ep / f"{k}.npy") for k in ("images", "states", "actions", "executed", "targets",
                                                        "timestamps")}
        for t in range(len(arrays["images"])):
            item = ds[i]
            img = np.rint(item["observation.images.top"].numpy().transpose(1, 2, 0) * 255).astype(np.uint8)
            assert np.array_equal(img, arrays["images"][t]), f"episode {e} frame {t}: image differs"
            assert np.array_equal(item["observation.state"].numpy(), arrays["states"][t]), (e, t, "state")
            assert np.array_equal(item["action"].numpy(), arrays["actions"][t]), (e, t, "action")
            assert np.array_equal(item["action.executed"].numpy(), arrays["executed"][t]), (e, t, "executed")
            assert np.array_equal(item["privileged.target"].numpy(), arrays["targets"][t]), (e, t, "target")
            assert abs(float(item["tick_time"]) - arrays["timestamps"][t]) < 1e-5, (e, t, "tick time")  # f32
            assert int(item["episode_index"]) == e and int(item["frame_index"]) == t, (e, t)
            assert abs(float(item["timestamp"]) - t / ds.fps) < 1e-4, (e, t, "timestamp")
            assert item["task"] == lerobot.TASK_TEXT[meta["task"]], item["task"]
            i += 1
    assert i == len(ds), (i, len(ds))
    print(f"same data: {len(eps)} episodes, {i} frames, every field equal")


def check_same_training(rec: Path, out: Path) -> None:
    a = train_imitation.load(rec)
    b = train_imitation.load(Path(f"lerobot:{out}"))
    for name, u, v in zip(("x", "c", "cls", "tgt"), a[:4], b[:4]):
        assert torch.equal(u, v), f"the trainer's {name} differs between the recording and the LeRobotDataset"
    weights = []
    for data in (str(rec), f"lerobot:{out}"):
        with tempfile.TemporaryDirectory() as d:
            train_imitation.main(["--method", "score", "--data", data, "--steps", "5", "--batch", "8", "--threads", "1",
                                  "--seed", "3", "--no-keep-best", "--out", f"{d}/b"])
            weights.append((Path(d) / "b" / "vision.onnx").read_bytes() + (Path(d) / "b" / "policy.onnx").read_bytes())
    assert weights[0] == weights[1], "5 steps from each ended with different weights"
    print("same training: identical batches, identical weights after 5 steps")


def main() -> int:
    rec = Path(sys.argv[1])
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "lerobot"
        lerobot.export(rec, out, "mial/roundtrip")
        check_same_data(rec, out)
        check_same_training(rec, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
