"""LeRobot datasets (v3.0) both ways, through LeRobot's own code.

    python -m mial_train.lerobot export RECORDING OUT [--repo-id mial/reach]

`export` turns a `mial record` directory into a LeRobotDataset with LeRobot's writer
(`LeRobotDataset.create`, `add_frame`, `save_episode`, `finalize`), so the files are what
LeRobot itself writes:

  observation.images.top   uint8 [H, W, 3]   the camera (stored as images, not video)
  observation.state        float32 [4]       x, y, z (cm), gripper (0 open, 1 closed)
  action                   int64 [4]         dx, dy, dz in {-1, 0, 1}, gripper in {0, 1}
  action.executed          int64 [4]         what the arm was sent (differs only under --noise)
  privileged.target        float32 [2]       the target's centre, unit image coordinates (the
                                             simulator's truth: training-time supervision only)
  tick_time                float32 [1]       the tick's real time since the episode's first frame

LeRobot's own `timestamp` is frame_index / fps (it refuses a data set whose timestamps do not
restart at 0 each episode and advance by 1/fps within 1e-4 s); a recording's real tick times go
to `tick_time`. fps is the recording's control rate, the task text the task's sentence,
`robot_type` the arm. mial's meta.json travels as `meta/mial_recording.json` (LeRobot ignores
it), so `--policy-shift` still finds the camera's calibration.

`load(path)` reads a LeRobotDataset back (`LeRobotDataset(repo_id, root=path)`) into the arrays
the imitation trainer uses; `--data lerobot:PATH` goes through it.

Needs `lerobot` (models/train/requirements-lerobot.txt: its torch pin differs from the
trainer's, so it has a venv of its own; the trainer runs in it unchanged).
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import numpy as np

TASK_TEXT = {
    "reach": "put the tip within 2 cm of the first apple in raster order of the camera image",
    "push": "push the first apple in raster order at least 30 cm toward the image's right",
    "pick-place": "pick the first apple in raster order by suction and put it down at the table's right edge",
}
ROBOT_TYPE = {"magician": "dobot_magician", "motomini": "yaskawa_motomini"}
STATE_NAMES = ["x", "y", "z", "gripper"]
ACTION_NAMES = ["dx", "dy", "dz", "gripper"]
MIAL_META = "meta/mial_recording.json"


def features(h: int, w: int) -> dict:
    return {
        "observation.images.top": {"dtype": "image", "shape": (h, w, 3), "names": ["height", "width", "channels"]},
        "observation.state": {"dtype": "float32", "shape": (4,), "names": STATE_NAMES},
        "action": {"dtype": "int64", "shape": (4,), "names": ACTION_NAMES},
        "action.executed": {"dtype": "int64", "shape": (4,), "names": ACTION_NAMES},
        "privileged.target": {"dtype": "float32", "shape": (2,), "names": ["u", "v"]},
        "tick_time": {"dtype": "float32", "shape": (1,), "names": ["seconds"]},
    }


def episodes(recording: Path) -> list[Path]:
    eps = sorted(p for p in recording.iterdir() if p.is_dir() and p.name.startswith("ep-") and "." not in p.name)
    if not eps:
        sys.exit(f"{recording}: no ep-NNN directories (record them with `mial record`)")
    return eps


def export(recording: Path, out: Path, repo_id: str) -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    meta = json.loads((recording / "meta.json").read_text())
    fps = meta["rate_hz"]
    if abs(fps - round(fps)) > 1e-9:
        sys.exit(f"{recording}/meta.json: rate_hz {fps} is not a whole number of frames per second (LeRobot's fps)")
    h, w = meta["camera"]["height"], meta["camera"]["width"]
    ds = LeRobotDataset.create(repo_id, fps=int(round(fps)), features=features(h, w), root=out,
                               robot_type=ROBOT_TYPE.get(meta["arm"], meta["arm"]), use_videos=False)
    task = TASK_TEXT[meta["task"]]
    eps = episodes(recording)
    for i, ep in enumerate(eps):
        images = np.load(ep / "images.npy")
        states = np.load(ep / "states.npy").astype(np.float32)
        actions = np.load(ep / "actions.npy").astype(np.int64)
        executed = np.load(ep / "executed.npy").astype(np.int64)
        targets = np.load(ep / "targets.npy").astype(np.float32)
        times = np.load(ep / "timestamps.npy").astype(np.float32)
        for t in range(len(images)):
            ds.add_frame({
                "observation.images.top": images[t], "observation.state": states[t], "action": actions[t],
                "action.executed": executed[t], "privileged.target": targets[t], "tick_time": times[t:t + 1],
                "task": task,
            })
        ds.save_episode()
        print(f"lerobot export: episode {i + 1}/{len(eps)} ({len(images)} frames)", flush=True)
    ds.finalize()
    shutil.copyfile(recording / "meta.json", out / MIAL_META)
    print(f"wrote {out}: {len(eps)} episodes, LeRobotDataset v3.0 (repo id {repo_id})")


def load(path: Path):
    """(images uint8 [T,H,W,3], states, actions, targets, episode index per frame, meta)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    info = json.loads((path / "meta/info.json").read_text())
    ds = LeRobotDataset(info.get("repo_id", "mial/local"), root=path)
    hf = ds.hf_dataset.with_format("numpy", columns=["observation.state", "action", "privileged.target",
                                                     "episode_index"])
    states = np.asarray(hf["observation.state"], np.float32)
    actions = np.asarray(hf["action"], np.int64)
    targets = np.asarray(hf["privileged.target"], np.float32)
    episode = np.asarray(hf["episode_index"], np.int64)
    # Images through LeRobot's own item path (decoded from what it stored), back to uint8.
    images = np.stack([np.rint(ds[i]["observation.images.top"].numpy().transpose(1, 2, 0) * 255).astype(np.uint8)
                       for i in range(len(ds))])
    mial_meta = path / MIAL_META
    meta = json.loads(mial_meta.read_text()) if mial_meta.is_file() else {
        "task": next(k for k, v in TASK_TEXT.items() if v in ds.meta.tasks.index), "first_seed": None}
    return images, states, actions, targets, episode, meta


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    ex = sub.add_parser("export", help="a `mial record` directory -> a LeRobotDataset v3.0")
    ex.add_argument("recording", type=Path)
    ex.add_argument("out", type=Path, help="the data set's root (must not exist)")
    ex.add_argument("--repo-id", help="the data set's id (default: mial/TASK)")
    a = ap.parse_args(argv)
    if a.out.exists():
        ap.error(f"{a.out} exists: LeRobot writes a new data set")
    task = json.loads((a.recording / "meta.json").read_text())["task"]
    export(a.recording, a.out, a.repo_id or f"mial/{task}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
