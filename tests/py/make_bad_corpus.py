"""Writes the corruption corpus under tests/fixtures/bad/ (docs/bad-inputs.md).

Usage: make_bad_corpus.py OUT_DIR [CONTEXT ...]

CONTEXT (default: all) is one of lerobot_v21, egodex, droid_rlds, rosbag, pipeline; naming some
rewrites only those (the pipeline context copies lerobot_v21/sources.toml, which must exist).

Every case is a minimal dataset context (a tiny LeRobot v2.1 dataset, an EgoDex tree, a DROID
RLDS directory, ROS1 and ROS2 bags written by `rosbags`) where one episode is broken and others
are fine, so the inventory test (tests/tests/e2e/bad_inputs.rs) can check that the batch goes on
and the accounting holds. The expected outcome of each case lives in OUT_DIR/INVENTORY.toml,
written by hand: this script only makes the bytes. It is deterministic for one ffmpeg/x264 build
(bitexact flags, fixed sources) and rosbags version, but the committed files are the reference,
not a rerun.

The stage-level cases (a shard with a flipped byte, a checkpoint with a flipped byte, a plan
naming an episode its curated manifest lacks) are not stored: their inputs would hold absolute
paths and a 0.8 MB shard. The `pipeline` context holds two good episodes, a recipe and a training
config; the test runs the pipeline on them and damages the outputs as INVENTORY.toml says. The
symlink case is made by the test too (a symlink out of a temporary copy of the context).
"""

import json
import math
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import zlib
from pathlib import Path

import numpy as np

FPS = 30
FRAMES = 40
W, H = 64, 48


def ffmpeg_video(path, frames=FRAMES, seed=0, fmt="mp4", faststart=False):
    """A small H.264 test pattern with motion (a moving gradient)."""
    os.makedirs(os.path.dirname(path), exist_ok=True)
    args = [
        "ffmpeg", "-v", "error", "-y", "-f", "lavfi",
        "-i", f"testsrc2=size={W}x{H}:rate={FPS}:duration={frames / FPS}",
        "-frames:v", str(frames), "-c:v", "libx264", "-preset", "ultrafast", "-crf", "40",
        "-pix_fmt", "yuv420p", "-g", "10", "-threads", "1",
        "-flags", "+bitexact", "-fflags", "+bitexact", "-map_metadata", "-1",
    ]
    if fmt == "mp4":
        args += ["-f", "mp4"]
        if faststart:
            args += ["-movflags", "+faststart"]
    else:
        args += ["-f", fmt]
    args.append(path)
    subprocess.run(args, check=True)


def write_json(path, v):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as f:
        json.dump(v, f, indent=1, sort_keys=True)
        f.write("\n")


def write_jsonl(path, rows):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as f:
        for r in rows:
            f.write(json.dumps(r, sort_keys=True) + "\n")


# ---------------------------------------------------------------------------------------------
# LeRobot v2.1


def lerobot_info(n_episodes, data_path=None, video_path=None):
    vec = lambda names: {"dtype": "float32", "shape": [len(names)], "names": names}
    scalar = lambda dt: {"dtype": dt, "shape": [1], "names": None}
    return {
        "codebase_version": "v2.1",
        "robot_type": "bad_corpus_arm",
        "total_episodes": n_episodes,
        "total_frames": n_episodes * FRAMES,
        "total_tasks": 1,
        "total_videos": n_episodes,
        "total_chunks": 1,
        "chunks_size": 1000,
        "fps": FPS,
        "splits": {"train": f"0:{n_episodes}"},
        "data_path": data_path
        or "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
        "video_path": video_path
        or "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4",
        "features": {
            "action": vec(["x", "y", "z"]),
            "observation.state": vec(["x", "y", "z"]),
            "observation.images.head": {
                "dtype": "video",
                "shape": [H, W, 3],
                "names": ["height", "width", "channels"],
                "info": {
                    "video.height": H,
                    "video.width": W,
                    "video.codec": "h264",
                    "video.pix_fmt": "yuv420p",
                    "video.is_depth_map": False,
                    "video.fps": FPS,
                    "video.channels": 3,
                    "has_audio": False,
                },
            },
            "timestamp": scalar("float32"),
            "frame_index": scalar("int64"),
            "episode_index": scalar("int64"),
            "index": scalar("int64"),
            "task_index": scalar("int64"),
        },
    }


def lerobot_table(ep, n=FRAMES, width=3, action_type=None):
    import pyarrow as pa

    t = np.arange(n, dtype=np.float64)
    act = np.stack(
        [0.4 + 0.1 * np.sin(0.2 * t + ep), 0.1 * np.cos(0.1 * t), 0.3 + 0.002 * t]
        + [0.01 * t] * (width - 3),
        axis=1,
    ).astype(np.float32)[:, :width]
    state = (act + 0.001).astype(np.float32)
    fsl = lambda a: pa.FixedSizeListArray.from_arrays(pa.array(a.reshape(-1), pa.float32()), a.shape[1])
    cols = {
        "action": fsl(act),
        "observation.state": fsl(state),
        "timestamp": pa.array((t / FPS).astype(np.float32), pa.float32()),
        "frame_index": pa.array(t.astype(np.int64)),
        "episode_index": pa.array(np.full(n, ep, np.int64)),
        "index": pa.array((ep * n + t).astype(np.int64)),
        "task_index": pa.array(np.zeros(n, np.int64)),
    }
    if action_type == "string":
        cols["action"] = pa.array([f"{a[0]:.3f}" for a in act], pa.string())
    return pa.table(cols)


def write_parquet(path, table):
    import pyarrow.parquet as pq

    os.makedirs(os.path.dirname(path), exist_ok=True)
    pq.write_table(table, path, compression="snappy")


def lerobot_dataset(root, episodes, task="Move the block to the left."):
    """episodes: list of (index, table or None, video kind or None)."""
    write_json(os.path.join(root, "meta/info.json"), lerobot_info(len(episodes)))
    write_jsonl(
        os.path.join(root, "meta/episodes.jsonl"),
        [{"episode_index": i, "tasks": [task], "length": FRAMES} for i, _, _ in episodes],
    )
    write_jsonl(os.path.join(root, "meta/tasks.jsonl"), [{"task_index": 0, "task": task}])
    for i, table, video in episodes:
        if table is not None:
            write_parquet(os.path.join(root, f"data/chunk-000/episode_{i:06d}.parquet"), table)
        vpath = os.path.join(root, f"videos/chunk-000/observation.images.head/episode_{i:06d}.mp4")
        if video is not None:
            video(vpath, i)


def good_video(path, i):
    ffmpeg_video(path, seed=i)


def truncated_video(path, i):
    """moov at the end (ffmpeg's default) and the file cut in half: no index to probe."""
    ffmpeg_video(path, seed=i)
    with open(path, "rb") as f:
        b = f.read()
    with open(path, "wb") as f:
        f.write(b[: len(b) // 2])


def zero_length_video(path, i):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    open(path, "wb").close()


def huge_duration_video(path, i):
    """A Matroska stream (probed by content, whatever the name) whose Segment Info declares a
    duration of 10^12 frames at 30 fps (Duration is a float in TimecodeScale units, ms)."""
    ffmpeg_video(path, seed=i, fmt="matroska")
    with open(path, "rb") as f:
        b = bytearray(f.read())
    at = b.find(b"\x44\x89\x88")  # Duration, 8-byte float
    assert at > 0, "no 8-byte Duration element"
    struct.pack_into(">d", b, at + 3, 1e12 / FPS * 1000.0)
    with open(path, "wb") as f:
        f.write(b)


def lerobot_context(out):
    root = os.path.join(out, "lerobot_v21")
    ds = os.path.join(root, "arm")

    def nan_action():
        t = lerobot_table(6)
        import pyarrow as pa

        a = np.array(t.column("action").combine_chunks().values, np.float32).reshape(-1, 3)
        a[7, 1] = np.nan
        return t.set_column(0, "action", pa.FixedSizeListArray.from_arrays(pa.array(a.reshape(-1)), 3))

    def inf_state():
        t = lerobot_table(7)
        import pyarrow as pa

        s = np.array(t.column("observation.state").combine_chunks().values, np.float32).reshape(-1, 3)
        s[3, 2] = np.inf
        return t.set_column(
            1, "observation.state", pa.FixedSizeListArray.from_arrays(pa.array(s.reshape(-1)), 3)
        )

    def timestamps(ep, fn):
        import pyarrow as pa

        t = lerobot_table(ep)
        ts = t.column("timestamp").to_numpy().copy()
        fn(ts)
        return t.set_column(t.schema.get_field_index("timestamp"), "timestamp", pa.array(ts, pa.float32()))

    def swap(ts):
        ts[10], ts[11] = ts[11], ts[10]

    def dup(ts):
        ts[12] = ts[11]

    episodes = [
        (0, lerobot_table(0), good_video),
        (1, lerobot_table(1), truncated_video),
        (2, lerobot_table(2), zero_length_video),
        (3, lerobot_table(3), huge_duration_video),
        (4, None, good_video),  # unreadable parquet, written below
        (5, lerobot_table(5, action_type="string"), good_video),
        (6, nan_action(), good_video),
        (7, inf_state(), good_video),
        (8, lerobot_table(8, width=2), good_video),
        (9, timestamps(9, swap), good_video),
        (10, timestamps(10, dup), good_video),
        (11, lerobot_table(11), None),  # the video is a symlink out, made by the test
        (12, lerobot_table(12), good_video),
    ]
    lerobot_dataset(ds, episodes)
    p = os.path.join(ds, "data/chunk-000/episode_000004.parquet")
    with open(p, "wb") as f:
        f.write(b"PAR1" + bytes(range(256)) * 2 + b"PAR1")

    # paths out of the root from info.json's templates: every episode of these datasets
    for name, data_path in [
        ("escape_dotdot", "../../../outside/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"),
        ("escape_absolute", "/etc/wamdata/episode_{episode_index:06d}.parquet"),
    ]:
        d = os.path.join(root, name)
        write_json(os.path.join(d, "meta/info.json"), lerobot_info(1, data_path=data_path))
        write_jsonl(
            os.path.join(d, "meta/episodes.jsonl"),
            [{"episode_index": 0, "tasks": ["Escape."], "length": FRAMES}],
        )
        write_jsonl(os.path.join(d, "meta/tasks.jsonl"), [{"task_index": 0, "task": "Escape."}])

    with open(os.path.join(root, "sources.toml"), "w") as f:
        f.write(
            """# The LeRobot v2.1 context of the corruption corpus (INVENTORY.toml).
[[source]]
name = "bad_lerobot"
kind = "lerobot"
type = "real"
root = "."
target_fps = 30
frame = "bad_corpus_base"
sub_dataset = "dataset"
cameras = { head = "observation.images.head" }

[source.index_map]
id = "bad_corpus.xyz"
frame = "bad_corpus_base"

[[source.index_map.action]]
field = "action"
components = [0, 1, 2]
to = "right.position"

[[source.index_map.state]]
field = "observation.state"
components = [0, 1, 2]
to = "right.position"
"""
        )


# ---------------------------------------------------------------------------------------------
# EgoDex


JOINTS = ["leftHand", "rightHand"]


def egodex_hdf5(path, n=FRAMES, language="Fold the towel in half.", drop=None, lang_bytes=None):
    import h5py

    os.makedirs(os.path.dirname(path), exist_ok=True)
    with h5py.File(path, "w", track_order=True) as f:
        k = np.array([[40.0, 0, W / 2], [0, 40.0, H / 2], [0, 0, 1]], np.float32)
        f.create_dataset("camera/intrinsic", data=k)
        for j, name in enumerate(["camera"] + JOINTS):
            m = np.tile(np.eye(4, dtype=np.float32), (n, 1, 1))
            t = np.arange(n, dtype=np.float32)
            m[:, 0, 3] = 0.05 * (j - 1.5) + 0.001 * t
            m[:, 2, 3] = -0.5 if name != "camera" else 0.0
            f.create_dataset(f"transforms/{name}", data=m)
        for name in JOINTS:
            f.create_dataset(f"confidences/{name}", data=np.full(n, 0.9, np.float32))
        if drop:
            del f[drop]
        if lang_bytes is not None:
            # a fixed-length ASCII (bytes) attribute, as h5py writes `bytes`
            f.attrs["llm_description"] = np.bytes_(lang_bytes)
        else:
            f.attrs["llm_description"] = language
        f.attrs["llm_type"] = "reset"
        f.attrs["task"] = "fold_towel"


EGODEX_FRAMES = 140  # more than a clip window's span (129), so the fine episodes are kept


def egodex_context(out):
    root = os.path.join(out, "egodex")
    task = os.path.join(root, "part1/fold_towel")
    n = EGODEX_FRAMES
    for k in range(6):
        ffmpeg_video(os.path.join(task, f"{k}.mp4"), frames=n, seed=k)
    egodex_hdf5(os.path.join(task, "0.hdf5"), n=n)
    egodex_hdf5(os.path.join(task, "1.hdf5"), n=n, drop="transforms/camera")
    egodex_hdf5(os.path.join(task, "2.hdf5"), n=n, language="")
    egodex_hdf5(os.path.join(task, "3.hdf5"), n=n, lang_bytes=b"Fold the \xff\xfe towel")
    egodex_hdf5(os.path.join(task, "4.hdf5"), n=n)
    egodex_hdf5(os.path.join(task, "5.hdf5"), n=n, lang_bytes=b"Fold the towel twice.")
    # 4.mp4: index first (faststart), the frame data cut after 60%: probes, does not decode
    ffmpeg_video(os.path.join(task, "4.mp4"), frames=n, seed=4, faststart=True)
    p = os.path.join(task, "4.mp4")
    with open(p, "rb") as f:
        b = f.read()
    with open(p, "wb") as f:
        f.write(b[: int(len(b) * 0.6)])
    with open(os.path.join(root, "sources.toml"), "w") as f:
        f.write(
            """# The EgoDex context of the corruption corpus (INVENTORY.toml).
[[source]]
name = "bad_egodex"
kind = "egodex"
type = "human"
root = "."
target_fps = 30
frame = "arkit_world"
sub_dataset = "task"
cameras = { head = "video" }
"""
        )


# ---------------------------------------------------------------------------------------------
# DROID RLDS


def droid_context(out, here):
    root = os.path.join(out, "droid_rlds")
    os.makedirs(root, exist_ok=True)
    tmp = tempfile.mkdtemp()
    try:
        jpeg = os.path.join(tmp, "f.jpg")
        subprocess.run(
            ["ffmpeg", "-v", "error", "-y", "-f", "lavfi", "-i", "testsrc2=size=32x24:rate=1",
             "-frames:v", "1", "-q:v", "8", "-flags", "+bitexact", jpeg],
            check=True,
        )
        writer = os.path.join(here, "write_droid_rlds.py")
        for shard, first, bad in [
            ("droid-train.tfrecord-00000-of-00002", 0, "payload"),
            ("droid-train.tfrecord-00001-of-00002", 3, "length"),
        ]:
            path = os.path.join(root, shard)
            r = subprocess.run(
                [sys.executable, writer, path, jpeg, str(first), "30,30,30"],
                check=True, capture_output=True, text=True,
            )
            rec = json.loads(r.stdout)["records"][1]
            off, framed = rec["offset"], rec["framed_len"]
            with open(path, "r+b") as f:
                if bad == "payload":
                    at = off + framed - 4  # the payload CRC
                else:
                    at = off + 8  # the length CRC
                f.seek(at)
                c = f.read(4)
                f.seek(at)
                f.write(bytes(x ^ 0xFF for x in c))
    finally:
        shutil.rmtree(tmp)
    with open(os.path.join(root, "sources.toml"), "w") as f:
        f.write(
            """# The DROID RLDS context of the corruption corpus (INVENTORY.toml).
[[source]]
name = "bad_droid"
kind = "droid_rlds"
type = "real"
root = "."
target_fps = 10
frame = "droid_robot_base"
sub_dataset = "droid"
index_map = "droid.rlds.v1"
cameras = { head = "exterior_image_1_left", exterior_2 = "exterior_image_2_left", wrist_right = "wrist_image_left" }
"""
        )


# ---------------------------------------------------------------------------------------------
# ROS bags (rosbag source, docs/ros-bags.md)

ROS_T0_NS = 1_700_000_000 * 10**9
ROS_LATENCY_NS = 2_000_000
ROS_SECONDS = 1.0
ROS_JOINTS = ["finger", "j1", "j2"]


def ros_jpegs(tmp):
    """Three tiny distinct JPEGs (16x12, ffmpeg's test pattern at three times)."""
    out = []
    for k in range(3):
        p = os.path.join(tmp, f"{k}.jpg")
        subprocess.run(
            ["ffmpeg", "-v", "error", "-y", "-f", "lavfi", "-i", "testsrc2=size=16x12:rate=3",
             "-vf", f"select=eq(n\\,{k})", "-frames:v", "1", "-q:v", "10",
             "-flags", "+bitexact", "-fflags", "+bitexact", p],
            check=True,
        )
        with open(p, "rb") as f:
            out.append(f.read())
    return out


def ros_log(path, fmt, jpegs, omit=(), pose_type=None):
    """A one-second robot log with the real `rosbags` writer: `/camera/head/compressed`
    sensor_msgs/CompressedImage (jpeg) at 10 Hz, `/joint_states` sensor_msgs/JointState
    (finger, j1, j2) at 20 Hz, `/ee_pose` geometry_msgs/PoseStamped at 10 Hz; header stamps are
    the log time minus 2 ms. fmt: `ros1` (a .bag file at path, ROS1 serialisation) or `mcap` (a
    rosbag2 directory at path, CDR, rosbags' MCAP storage: uncompressed chunks, chunk CRC 0).
    `pose_type` names a message type of the writer's own (not one ROS ships) for /ee_pose, with
    PoseStamped's fields."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if fmt == "ros1" else Stores.ROS2_HUMBLE)
    pose_msgtype = "geometry_msgs/msg/PoseStamped"
    if pose_type is not None:
        store.register(
            get_types_from_msg("std_msgs/Header header\ngeometry_msgs/Pose pose", pose_type)
        )
        pose_msgtype = pose_type
    T = store.types
    Time = T["builtin_interfaces/msg/Time"]

    def header(stamp_ns, frame_id):
        stamp = Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
        if fmt == "ros1":
            return T["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame_id)
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)

    def image(k, t, stamp):
        return T["sensor_msgs/msg/CompressedImage"](
            header=header(stamp, "head_camera"),
            format="jpeg",
            data=np.frombuffer(jpegs[k % len(jpegs)], dtype=np.uint8),
        )

    def joints(k, t, stamp):
        return T["sensor_msgs/msg/JointState"](
            header=header(stamp, ""),
            name=list(ROS_JOINTS),
            position=np.array([
                0.04 * math.sin(math.pi * t / ROS_SECONDS),
                0.5 * math.sin(t),
                -0.25 * math.cos(2 * t),
            ]),
            velocity=np.array([], dtype=np.float64),
            effort=np.array([], dtype=np.float64),
        )

    def pose(k, t, stamp):
        az = 0.5 * t
        return T[pose_msgtype](
            header=header(stamp, "base_link"),
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](
                    x=0.4 + 0.1 * math.cos(t), y=0.1 * math.sin(t), z=0.3 + 0.02 * t
                ),
                orientation=T["geometry_msgs/msg/Quaternion"](
                    x=0.0, y=0.0, z=math.sin(az / 2), w=math.cos(az / 2)
                ),
            ),
        )

    topics = [
        ("/camera/head/compressed", "sensor_msgs/msg/CompressedImage", 10.0, image),
        ("/joint_states", "sensor_msgs/msg/JointState", 20.0, joints),
        ("/ee_pose", pose_msgtype, 10.0, pose),
    ]
    topics = [x for x in topics if x[0] not in omit]
    events = []
    for topic, msgtype, rate, make in topics:
        for k in range(int(math.floor(ROS_SECONDS * rate + 1e-9))):
            log_ns = ROS_T0_NS + round(k * 1e9 / rate)
            t = (log_ns - ROS_T0_NS) / 1e9
            events.append((log_ns, topic, msgtype, make(k, t, log_ns - ROS_LATENCY_NS)))
    events.sort(key=lambda e: (e[0], e[1]))
    os.makedirs(os.path.dirname(path), exist_ok=True)
    if fmt == "ros1":
        from rosbags.rosbag1 import Writer

        with Writer(Path(path)) as w:
            conns = {t: w.add_connection(t, ty, typestore=store) for t, ty, _, _ in topics}
            for log_ns, topic, ty, msg in events:
                w.write(conns[topic], log_ns, store.serialize_ros1(msg, ty))
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        with Writer(Path(path), version=9, storage_plugin=StoragePlugin.MCAP) as w:
            conns = {t: w.add_connection(t, ty, typestore=store) for t, ty, _, _ in topics}
            for log_ns, topic, ty, msg in events:
                w.write(conns[topic], log_ns, store.serialize_cdr(msg, ty))


def mcap_file(bag_dir):
    (name,) = [n for n in os.listdir(bag_dir) if n.endswith(".mcap")]
    return os.path.join(bag_dir, name)


def mcap_chunks(b):
    """(record offset, data offset, data length, compression) of every top-level chunk record."""
    out = []
    off = 8  # the magic
    while off + 9 <= len(b):
        op = b[off]
        (n,) = struct.unpack_from("<Q", b, off + 1)
        if op == 0x06:
            body = off + 9
            (clen,) = struct.unpack_from("<I", b, body + 28)
            comp = b[body + 32 : body + 32 + clen].decode()
            (size,) = struct.unpack_from("<Q", b, body + 32 + clen)
            out.append((off, body + 40 + clen, size, comp))
        if op == 0x02:  # footer
            break
        off += 9 + n
    return out


def ros_context(out):
    root = os.path.join(out, "rosbag")
    bags = os.path.join(root, "bags")
    tmp = tempfile.mkdtemp()
    try:
        jpegs = ros_jpegs(tmp)
        ros_log(os.path.join(bags, "ros1/fine.bag"), "ros1", jpegs)
        ros_log(os.path.join(bags, "ros2/fine"), "mcap", jpegs)

        # a ROS1 bag cut after 60 %: its index section (at the end) is lost, the scan stops inside
        # the chunk
        p = os.path.join(bags, "bad/truncated.bag")
        ros_log(p, "ros1", jpegs)
        with open(p, "rb") as f:
            b = f.read()
        with open(p, "wb") as f:
            f.write(b[: int(len(b) * 0.6)])

        # a rosbag2 directory whose .mcap is cut after 60 % (inside the one chunk; no summary, no
        # footer); metadata.yaml still lists it
        d = os.path.join(bags, "bad/truncated_mcap")
        ros_log(d, "mcap", jpegs)
        p = mcap_file(d)
        with open(p, "rb") as f:
            b = f.read()
        with open(p, "wb") as f:
            f.write(b[: int(len(b) * 0.6)])

        # the chunk's CRC filled in (as rosbag2's own MCAP writer does; rosbags writes 0), then
        # one bit flipped inside the 6th image's JPEG data
        d = os.path.join(bags, "bad/chunk_crc")
        ros_log(d, "mcap", jpegs)
        p = mcap_file(d)
        with open(p, "rb") as f:
            b = bytearray(f.read())
        ((_, data, size, comp),) = mcap_chunks(b)
        assert comp == ""
        struct.pack_into("<I", b, data - 40 - len(comp) + 24, zlib.crc32(b[data : data + size]))
        at = data
        for _ in range(6):
            at = b.index(b"\xff\xd8\xff", at + 1)
        b[at + 200] ^= 0x10
        with open(p, "wb") as f:
            f.write(b)

        # the length of the chunk's last record (a message) with bit 10 set: it runs 1 KiB past
        # its chunk, into the message indexes and the summary that follow
        d = os.path.join(bags, "bad/record_overrun")
        ros_log(d, "mcap", jpegs)
        p = mcap_file(d)
        with open(p, "rb") as f:
            b = bytearray(f.read())
        ((_, data, size, _),) = mcap_chunks(b)
        at, last = data, None
        while at < data + size:
            (n,) = struct.unpack_from("<Q", b, at + 1)
            last = at
            at += 9 + n
        assert at == data + size and b[last] == 0x05
        (n,) = struct.unpack_from("<Q", b, last + 1)
        assert n < 1024
        struct.pack_into("<Q", b, last + 1, n | 1024)
        with open(p, "wb") as f:
            f.write(b)

        # a rosbag2 (MCAP) bag without the mapped /ee_pose topic
        ros_log(os.path.join(bags, "bad/no_pose"), "mcap", jpegs, omit=("/ee_pose",))
        # /ee_pose with a message type of the writer's own
        ros_log(
            os.path.join(bags, "bad/unknown_type.bag"),
            "ros1",
            jpegs,
            pose_type="lab_msgs/msg/ArmPose",
        )
    finally:
        shutil.rmtree(tmp)
    with open(os.path.join(root, "sources.toml"), "w") as f:
        f.write(
            """# The ROS bag context of the corruption corpus (INVENTORY.toml).
[[source]]
name = "bad_rosbag"
kind = "rosbag"
type = "real"
root = "bags"
target_fps = 10
frame = "base_link"
sub_dataset = "dataset"
cameras = { head = "/camera/head/compressed" }
language = { text = "Move the arm." }

[[source.signal]]
topic = "/joint_states"
joints = ["j1", "j2", "finger"]

[[source.signal]]
topic = "/ee_pose"

[source.index_map]
id = "bad_corpus.ros"
frame = "base_link"

[[source.index_map.state]]
field = "/ee_pose/position"
to = "right.position"

[[source.index_map.state]]
field = "/ee_pose/orientation"
to = "right.rotation"
convert = { kind = "quaternion", order = "xyzw" }

[[source.index_map.state]]
field = "/joint_states/position"
components = [2]
to = "right.gripper"
convert = { kind = "gripper", min = 0.0, max = 0.04 }

[[source.index_map.action]]
field = "/ee_pose/position"
to = "right.position"

[[source.index_map.action]]
field = "/joint_states/position"
components = [2]
to = "right.gripper"
convert = { kind = "gripper", min = 0.0, max = 0.04 }
"""
        )


# ---------------------------------------------------------------------------------------------
# The pipeline context (stage-level cases)

PIPELINE_FRAMES = 140


def pipeline_context(out):
    """Two good 140-frame episodes (enough for clip windows), a recipe and a training config: the
    inventory test runs the pipeline on them and damages its outputs (stage-level cases)."""
    root = os.path.join(out, "pipeline")
    ds = os.path.join(root, "arm")
    global FRAMES
    saved, FRAMES = FRAMES, PIPELINE_FRAMES
    try:
        lerobot_dataset(
            ds,
            [(i, lerobot_table(i, n=PIPELINE_FRAMES), lambda p, i: ffmpeg_video(p, frames=PIPELINE_FRAMES, seed=i)) for i in range(2)],
        )
    finally:
        FRAMES = saved
    with open(os.path.join(out, "lerobot_v21/sources.toml")) as f:
        text = f.read()
    with open(os.path.join(root, "sources.toml"), "w") as f:
        f.write(text.replace("LeRobot v2.1 context", "pipeline context").replace('"bad_lerobot"', '"bad_pipeline"'))
    with open(os.path.join(root, "recipe.toml"), "w") as f:
        f.write(
            """# The pipeline context's recipe: its one real source takes the whole mixture.
name = "bad-corpus"
seed = 0

[shares]
human = 0.0
sim = 0.0
real = 1.0

[budget]
kind = "max"
on_infeasible = "adjust"
"""
        )
    with open(os.path.join(root, "train.toml"), "w") as f:
        f.write(
            """# The pipeline context's training config: a tiny model, one checkpoint per step.
batch_size = 2
checkpoint_every = 1
keep_checkpoints = 1

[model]
d_model = 32
n_layers = 1
n_heads = 4
mlp_ratio = 2
patch = [1, 4, 4]

[encoder]
channels = 4

[text]
dim = 16

[data]
holdout_fraction = 0.0
"""
        )


def main():
    out = sys.argv[1]
    here = os.path.dirname(os.path.abspath(__file__))
    contexts = {
        "lerobot_v21": lambda: lerobot_context(out),
        "egodex": lambda: egodex_context(out),
        "droid_rlds": lambda: droid_context(out, here),
        "rosbag": lambda: ros_context(out),
        "pipeline": lambda: pipeline_context(out),
    }
    wanted = sys.argv[2:] or list(contexts)
    for name in wanted:
        if name not in contexts:
            raise SystemExit(f"unknown context {name!r}: {', '.join(contexts)}")
    for name in wanted:
        root = os.path.join(out, name)
        if os.path.exists(root):
            shutil.rmtree(root)  # the writers create new bags only
        contexts[name]()
    print("ok")


if __name__ == "__main__":
    main()
