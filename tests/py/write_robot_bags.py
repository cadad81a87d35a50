"""Writes a small robot log as a ROS bag with the `rosbags` package (no ROS install).

Used by the e2e test `ingest_ros`:

    write_robot_bags.py OUT FORMAT SECONDS JPEG_DIR [--omit TOPIC] [--split]
                        [--rates CAMERA,JOINTS,POSE,TF] [--hold FIRST,END]

FORMAT is `ros1` (a `.bag` file at OUT, ROS1 serialisation, `rosbags.rosbag1.Writer`), `mcap`
or `sqlite3` (a rosbag2 directory at OUT with `metadata.yaml`, CDR, `rosbags.rosbag2.Writer`
with that storage plugin). The log holds, over SECONDS seconds from t0 = 1 700 000 000 s:

- `/camera/head/compressed` sensor_msgs/CompressedImage, 15 Hz (default), format `jpeg`: frame `i` is the
  `i mod n`-th file of JPEG_DIR (sorted by name; the package has no image codec, the test
  encodes them);
- `/joint_states` sensor_msgs/JointState, 50 Hz (default), joints `finger`, `j1`, `j2` (in that order in
  every message): `finger` runs 0 → 0.04 → 0 (0 = open, 0.04 = closed), `j1`, `j2` sines;
- `/ee_pose` geometry_msgs/PoseStamped, 30 Hz (default): position a slow circle, orientation a rotation
  about z by `0.5 t` after a fixed tilt about x of 0.3 rad, written as quaternion xyzw;
- `/tf` tf2_msgs/TFMessage, 20 Hz (default): `base_link` → `tool0` with the same pose as `/ee_pose`, and
  `world` → `base_link` (identity) in the same message;
- `/instruction` std_msgs/String: one message at t0 ("pick up the red cup");
- with `--split`, `/episode_start` std_msgs/String at t0 and at t0 + SECONDS / 2 (each starts an
  episode, its text is `episode <k>`).

Every header stamp is the log (receive) time minus 2 ms; values are functions of the log time
`t = (log_ns - t0) / 1e9`. `--omit TOPIC` leaves that topic out. `--rates` sets the four
rates in Hz (default `15,50,30,20`); message `k` of a topic at `rate` Hz is logged at
`t0 + round(k * 1e9 / rate)` ns, `k = 0 .. floor(SECONDS * rate) - 1`, so stamps are whole
nanoseconds (frame 74 of a 15 Hz topic: 4 933 333 333 ns, a third of a nanosecond before 74 / 15 s).
`--hold FIRST,END` freezes the camera: its messages `FIRST + 1 .. END - 1` carry the same JPEG
bytes as message `FIRST` (a held picture over the stamps of images FIRST .. END - 1; the
messages keep their own stamps), the others their usual `k mod n`-th file.

Prints JSON: the header stamps (ns) and values of every message written, by topic.
"""
import json
import math
import sys
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

T0_NS = 1_700_000_000 * 10**9
LATENCY_NS = 2_000_000
JOINTS = ["finger", "j1", "j2"]


def quat_xyzw(t):
    """Rz(0.5 t) · Rx(0.3) as a quaternion (x, y, z, w)."""
    ax, az = 0.3, 0.5 * t
    qx = (math.sin(ax / 2), 0.0, 0.0, math.cos(ax / 2))
    qz = (0.0, 0.0, math.sin(az / 2), math.cos(az / 2))
    # Hamilton product qz * qx in (x, y, z, w)
    x1, y1, z1, w1 = qz
    x2, y2, z2, w2 = qx
    return (
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
    )


def position(t):
    return (0.4 + 0.1 * math.cos(t), 0.1 * math.sin(t), 0.3 + 0.02 * t)


def finger(t, seconds):
    # 0 -> 0.04 -> 0 over the log
    return 0.04 * math.sin(math.pi * t / seconds)


def main():
    args = sys.argv[1:]
    omit = set()
    split = False
    rates = [15.0, 50.0, 30.0, 20.0]
    hold = None
    rest = []
    i = 0
    while i < len(args):
        if args[i] == "--omit":
            omit.add(args[i + 1])
            i += 2
        elif args[i] == "--rates":
            rates = [float(x) for x in args[i + 1].split(",")]
            if len(rates) != 4 or not all(r > 0 for r in rates):
                raise SystemExit(f"--rates wants four positive rates, got {args[i + 1]!r}")
            i += 2
        elif args[i] == "--hold":
            hold = [int(x) for x in args[i + 1].split(",")]
            if len(hold) != 2 or not 0 <= hold[0] < hold[1]:
                raise SystemExit(f"--hold wants FIRST,END with 0 <= FIRST < END, got {args[i + 1]!r}")
            i += 2
        elif args[i] == "--split":
            split = True
            i += 1
        else:
            rest.append(args[i])
            i += 1
    out, fmt, seconds, jpeg_dir = rest
    seconds = float(seconds)
    jpegs = [p.read_bytes() for p in sorted(Path(jpeg_dir).iterdir()) if p.is_file()]
    if not jpegs:
        raise SystemExit(f"{jpeg_dir}: no JPEG files")

    if fmt == "ros1":
        store = get_typestore(Stores.ROS1_NOETIC)
    else:
        store = get_typestore(Stores.ROS2_HUMBLE)
    if "tf2_msgs/msg/TFMessage" not in store.types:
        # the Noetic store lacks tf2_msgs; its definition is one field
        store.register(
            get_types_from_msg(
                "geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"
            )
        )
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    CompressedImage = store.types["sensor_msgs/msg/CompressedImage"]
    JointState = store.types["sensor_msgs/msg/JointState"]
    PoseStamped = store.types["geometry_msgs/msg/PoseStamped"]
    Pose = store.types["geometry_msgs/msg/Pose"]
    Point = store.types["geometry_msgs/msg/Point"]
    Quaternion = store.types["geometry_msgs/msg/Quaternion"]
    TFMessage = store.types["tf2_msgs/msg/TFMessage"]
    TransformStamped = store.types["geometry_msgs/msg/TransformStamped"]
    Transform = store.types["geometry_msgs/msg/Transform"]
    Vector3 = store.types["geometry_msgs/msg/Vector3"]
    String = store.types["std_msgs/msg/String"]

    def header(stamp_ns, frame_id):
        stamp = Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
        if fmt == "ros1":
            return Header(seq=0, stamp=stamp, frame_id=frame_id)
        return Header(stamp=stamp, frame_id=frame_id)

    # (log time ns, topic, message, record for the JSON)
    events = []
    record = {}

    def add(topic, rate, make):
        if topic in omit:
            return
        n = int(math.floor(seconds * rate + 1e-9))
        for k in range(n):
            log_ns = T0_NS + round(k * 1e9 / rate)
            stamp_ns = log_ns - LATENCY_NS
            t = (log_ns - T0_NS) / 1e9
            msg, values = make(k, t, stamp_ns)
            events.append((log_ns, topic, msg))
            record.setdefault(topic, []).append(
                {"log_ns": log_ns, "stamp_ns": stamp_ns, "values": values}
            )

    def image(k, t, stamp_ns):
        shown = k
        if hold is not None and hold[0] < k < hold[1]:
            shown = hold[0]
        data = jpegs[shown % len(jpegs)]
        msg = CompressedImage(
            header=header(stamp_ns, "head_camera"),
            format="jpeg",
            data=np.frombuffer(data, dtype=np.uint8),
        )
        return msg, {"jpeg": shown % len(jpegs)}

    def joints(k, t, stamp_ns):
        pos = [finger(t, seconds), 0.5 * math.sin(t), -0.25 * math.cos(2 * t)]
        vel = [0.0, 0.5 * math.cos(t), 0.5 * math.sin(2 * t)]
        msg = JointState(
            header=header(stamp_ns, ""),
            name=list(JOINTS),
            position=np.array(pos, dtype=np.float64),
            velocity=np.array(vel, dtype=np.float64),
            effort=np.array([], dtype=np.float64),
        )
        return msg, {"name": JOINTS, "position": pos, "velocity": vel}

    def pose(k, t, stamp_ns):
        p = position(t)
        q = quat_xyzw(t)
        msg = PoseStamped(
            header=header(stamp_ns, "base_link"),
            pose=Pose(
                position=Point(x=p[0], y=p[1], z=p[2]),
                orientation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
            ),
        )
        return msg, {"position": list(p), "orientation": list(q)}

    def tf(k, t, stamp_ns):
        p = position(t)
        q = quat_xyzw(t)
        transforms = [
            TransformStamped(
                header=header(stamp_ns, "world"),
                child_frame_id="base_link",
                transform=Transform(
                    translation=Vector3(x=0.0, y=0.0, z=0.0),
                    rotation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
                ),
            ),
            TransformStamped(
                header=header(stamp_ns, "base_link"),
                child_frame_id="tool0",
                transform=Transform(
                    translation=Vector3(x=p[0], y=p[1], z=p[2]),
                    rotation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
                ),
            ),
        ]
        return TFMessage(transforms=transforms), {"position": list(p), "orientation": list(q)}

    add("/camera/head/compressed", rates[0], image)
    add("/joint_states", rates[1], joints)
    add("/ee_pose", rates[2], pose)
    add("/tf", rates[3], tf)
    if "/instruction" not in omit:
        events.append((T0_NS, "/instruction", String(data="pick up the red cup")))
        record["/instruction"] = [{"log_ns": T0_NS, "values": "pick up the red cup"}]
    if split:
        for k, at in enumerate([T0_NS, T0_NS + round(seconds / 2 * 1e9)]):
            events.append((at, "/episode_start", String(data=f"episode {k}")))
            record.setdefault("/episode_start", []).append(
                {"log_ns": at, "values": f"episode {k}"}
            )
    types = {
        "/camera/head/compressed": "sensor_msgs/msg/CompressedImage",
        "/joint_states": "sensor_msgs/msg/JointState",
        "/ee_pose": "geometry_msgs/msg/PoseStamped",
        "/tf": "tf2_msgs/msg/TFMessage",
        "/instruction": "std_msgs/msg/String",
        "/episode_start": "std_msgs/msg/String",
    }
    # A stable order: by log time, then topic name.
    events.sort(key=lambda e: (e[0], e[1]))
    topics = sorted({e[1] for e in events})

    if fmt == "ros1":
        from rosbags.rosbag1 import Writer

        with Writer(Path(out)) as w:
            conns = {t: w.add_connection(t, types[t], typestore=store) for t in topics}
            for log_ns, topic, msg in events:
                w.write(conns[topic], log_ns, store.serialize_ros1(msg, types[topic]))
    elif fmt in ("mcap", "sqlite3"):
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3
        with Writer(Path(out), version=9, storage_plugin=plugin) as w:
            conns = {t: w.add_connection(t, types[t], typestore=store) for t in topics}
            for log_ns, topic, msg in events:
                w.write(conns[topic], log_ns, store.serialize_cdr(msg, types[topic]))
    else:
        raise SystemExit(f"unknown format {fmt!r}: ros1 | mcap | sqlite3")
    json.dump({"t0_ns": T0_NS, "latency_ns": LATENCY_NS, "topics": record}, sys.stdout)


if __name__ == "__main__":
    main()
