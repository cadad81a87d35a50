"""Writes a small DROID LeRobot-port dataset (LeRobot v2.1, FORMATS.md §5) with pyarrow and ffmpeg.

Usage: write_droid_lerobot.py OUT_DIR EXPECTED_JSON

The port's real field names at 15 Hz (robot_type "Franka"): `observation.state.{cartesian_position,
gripper_position, joint_position}`, `observation.state` (joint7 + gripper), `action.{cartesian_position,
cartesian_velocity, gripper_position, gripper_velocity, joint_position, joint_velocity}`, `action.original`
(7 = cartesian velocity + gripper), `action` (joint7 + gripper), the per-frame defaults, and one small
H.264 mp4 per camera (`observation.images.{exterior_1_left, exterior_2_left, wrist_left}`). Values are
smooth, seeded curves: Euler "xyz" angles well away from gimbal lock, grippers in [0, 1] (1 = closed).
EXPECTED_JSON receives, per episode, the timestamps and the pose and gripper values as pyarrow reads
them back from the written parquet (float32 widened to float64), for the test's expectations."""
import json
import pathlib
import subprocess
import sys

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

FPS = 15
CAMERAS = ["observation.images.exterior_1_left", "observation.images.exterior_2_left", "observation.images.wrist_left"]
LENGTHS = [46, 31]
TASKS = ["Put the marker in the cup", "Open the drawer"]

out = pathlib.Path(sys.argv[1])
expected_path = pathlib.Path(sys.argv[2])
rng = np.random.default_rng(7)

VECTORS = {
    "observation.state.cartesian_position": 6,
    "observation.state.gripper_position": 1,
    "observation.state.joint_position": 7,
    "observation.state": 8,
    "action.cartesian_position": 6,
    "action.cartesian_velocity": 6,
    "action.gripper_position": 1,
    "action.gripper_velocity": 1,
    "action.joint_position": 7,
    "action.joint_velocity": 7,
    "action.original": 7,
    "action": 8,
    "camera_extrinsics.wrist_left": 6,
}


def curves(n, width, scale, offset):
    t = np.arange(n)[:, None] / FPS
    phase = rng.uniform(0, 2 * np.pi, size=width)
    freq = rng.uniform(0.2, 0.8, size=width)
    return (offset + scale * np.sin(2 * np.pi * freq * t + phase)).astype(np.float32)


def episode(idx, n):
    cart = np.concatenate(
        [curves(n, 3, 0.1, np.array([0.5, 0.0, 0.3])), curves(n, 3, 0.6, np.array([3.0, 0.1, -0.4]))], axis=1
    )
    # roll near ±π wraps into [-π, π] as real DROID poses do
    cart[:, 3] = (cart[:, 3] + np.pi) % (2 * np.pi) - np.pi
    act_cart = cart + curves(n, 6, 0.01, 0.0)
    grip = np.clip(curves(n, 1, 0.6, 0.5), 0.0, 1.0)
    act_grip = np.clip(grip + 0.05, 0.0, 1.0)
    joints = curves(n, 7, 0.8, 0.0)
    act_joints = joints + curves(n, 7, 0.02, 0.0)
    cols = {
        "observation.state.cartesian_position": cart,
        "observation.state.gripper_position": grip,
        "observation.state.joint_position": joints,
        "observation.state": np.concatenate([joints, grip], axis=1),
        "action.cartesian_position": act_cart,
        "action.cartesian_velocity": curves(n, 6, 0.5, 0.0),
        "action.gripper_position": act_grip,
        "action.gripper_velocity": curves(n, 1, 0.5, 0.0),
        "action.joint_position": act_joints,
        "action.joint_velocity": curves(n, 7, 0.5, 0.0),
        "action.original": np.concatenate([curves(n, 6, 0.5, 0.0), act_grip], axis=1),
        "action": np.concatenate([act_joints, act_grip], axis=1),
        "camera_extrinsics.wrist_left": curves(n, 6, 0.01, 0.2),
    }
    arrays = {}
    for name, width in VECTORS.items():
        v = cols[name]
        assert v.shape == (n, width), name
        arrays[name] = pa.FixedSizeListArray.from_arrays(pa.array(v.reshape(-1), pa.float32()), width)
    arrays["is_episode_successful"] = pa.array([True] * n)
    arrays["timestamp"] = pa.array((np.arange(n) / FPS).astype(np.float32))
    arrays["frame_index"] = pa.array(np.arange(n), pa.int64())
    arrays["episode_index"] = pa.array([idx] * n, pa.int64())
    base = sum(LENGTHS[:idx])
    arrays["index"] = pa.array(base + np.arange(n), pa.int64())
    arrays["task_index"] = pa.array([idx] * n, pa.int64())
    return pa.table(arrays)


features = {
    name: {"dtype": "float32", "shape": [w], "names": {"axes": [f"{name}_{i}" for i in range(w)]}}
    for name, w in VECTORS.items()
}
features["is_episode_successful"] = {"dtype": "bool", "shape": [1], "names": None}
for cam in CAMERAS:
    features[cam] = {
        "dtype": "video",
        "shape": [48, 64, 3],
        "names": ["height", "width", "channels"],
        "info": {
            "video.height": 48,
            "video.width": 64,
            "video.codec": "h264",
            "video.pix_fmt": "yuv420p",
            "video.is_depth_map": False,
            "video.fps": FPS,
            "video.channels": 3,
            "has_audio": False,
        },
    }
for name, dtype in [("timestamp", "float32"), ("frame_index", "int64"), ("episode_index", "int64"), ("index", "int64"), ("task_index", "int64")]:
    features[name] = {"dtype": dtype, "shape": [1], "names": None}

info = {
    "codebase_version": "v2.1",
    "robot_type": "Franka",
    "total_episodes": len(LENGTHS),
    "total_frames": sum(LENGTHS),
    "total_tasks": len(TASKS),
    "total_videos": len(LENGTHS) * len(CAMERAS),
    "total_chunks": 1,
    "chunks_size": 1000,
    "fps": FPS,
    "splits": {"train": f"0:{len(LENGTHS)}"},
    "data_path": "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
    "video_path": "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4",
    "features": features,
}
(out / "meta").mkdir(parents=True, exist_ok=True)
(out / "meta/info.json").write_text(json.dumps(info, indent=4))
(out / "meta/tasks.jsonl").write_text("".join(json.dumps({"task_index": i, "task": t}) + "\n" for i, t in enumerate(TASKS)))
(out / "meta/episodes.jsonl").write_text(
    "".join(json.dumps({"episode_index": i, "tasks": [TASKS[i]], "length": n}) + "\n" for i, n in enumerate(LENGTHS))
)
expected = {}
for i, n in enumerate(LENGTHS):
    p = out / f"data/chunk-000/episode_{i:06d}.parquet"
    p.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(episode(i, n), p)
    back = pq.read_table(p)
    keys = ["timestamp", "action.cartesian_position", "action.gripper_position",
            "observation.state.cartesian_position", "observation.state.gripper_position"]
    expected[f"episode_{i:06d}"] = {k: [float(v) for v in np.asarray(back[k].to_pylist(), np.float64).reshape(-1)] for k in keys}
    expected[f"episode_{i:06d}"]["task"] = TASKS[i]
    for c, cam in enumerate(CAMERAS):
        v = out / f"videos/chunk-000/{cam}/episode_{i:06d}.mp4"
        v.parent.mkdir(parents=True, exist_ok=True)
        subprocess.run(
            ["ffmpeg", "-loglevel", "error", "-y", "-f", "lavfi", "-i", f"testsrc=size=64x48:rate={FPS}",
             "-frames:v", str(n), "-c:v", "libx264", "-pix_fmt", "yuv420p", "-threads", "1", str(v)],
            check=True,
        )
expected_path.write_text(json.dumps(expected))
