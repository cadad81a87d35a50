"""Write robot bags with the Python `rosbags` writer, for media/tests/bag_python.rs.

Usage: write_bags.py OUT_DIR JPEG_FILE

Writes, into OUT_DIR:
  ros1_none.bag, ros1_lz4.bag, ros1_bz2.bag   ROS1 v2.0 (uncompressed, lz4 and bz2 chunks)
  ros2_mcap/                                  rosbag2 directory, MCAP storage
  ros2_sqlite3/                               rosbag2 directory, sqlite3 storage
  expected.json                               the values written, per topic and message

Every bag holds the same messages: JointState, PoseStamped, CompressedImage (the JPEG given,
made by the Rust test, and a PNG written here with zlib), Image (rgb8 with a padded step, bgr8,
mono8), TFMessage and String. Deterministic: the same inputs give the same files.
"""

import json
import struct
import sys
import zlib
from pathlib import Path

import numpy as np
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

T0 = 1_700_000_000_000_000_000
STEP_NS = 100_000_000


def png_rgb(w, h, rgb):
    """A minimal RGB8 PNG (filter 0 on every row)."""
    raw = b"".join(b"\x00" + bytes(rgb[y * w * 3 : (y + 1) * w * 3]) for y in range(h))

    def chunk(kind, data):
        c = struct.pack(">I", len(data)) + kind + data
        return c + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b"")


def pixels(w, h, c, seed):
    return [(seed * 31 + i * 7) % 256 for i in range(w * h * c)]


def plan(jpeg):
    """The messages: (topic, ros2 type, log time, fields) with plain Python values."""
    msgs = []
    for i in range(5):
        t = T0 + i * STEP_NS
        msgs.append(("/joint_states", "sensor_msgs/msg/JointState", t, {
            "stamp": t - 1_000_000, "frame_id": "base", "seq": i,
            "name": ["j1", "j2", "j3"],
            "position": [0.1 * i, -0.2 * i, 1.5 + i],
            "velocity": [0.01 * i, 0.0, -0.5],
            "effort": [],
        }))
        msgs.append(("/pose", "geometry_msgs/msg/PoseStamped", t + 1000, {
            "stamp": t - 2_000_000, "frame_id": "world", "seq": i,
            "position": [0.3 + 0.01 * i, -0.1, 0.25 * i],
            "orientation": [0.0, 0.0, float(np.sin(0.05 * i)), float(np.cos(0.05 * i))],
        }))
    for i in range(3):
        t = T0 + 5_000_000 + i * STEP_NS
        msgs.append(("/camera/compressed", "sensor_msgs/msg/CompressedImage", t, {
            "stamp": t - 3_000_000, "frame_id": "cam", "seq": i,
            "format": "rgb8; jpeg compressed bgr8", "data": list(jpeg),
        }))
        w, h = 5, 4
        rgb = pixels(w, h, 3, i)
        msgs.append(("/camera/png", "sensor_msgs/msg/CompressedImage", t + 1, {
            "stamp": t, "frame_id": "cam", "seq": i, "format": "png",
            "data": list(png_rgb(w, h, rgb)), "rgb": rgb, "width": w, "height": h,
        }))
        # rgb8 with two padding bytes per row
        step = w * 3 + 2
        data = []
        for y in range(h):
            data += rgb[y * w * 3 : (y + 1) * w * 3] + [0xEE, 0xEE]
        msgs.append(("/camera/image_raw", "sensor_msgs/msg/Image", t + 2, {
            "stamp": t, "frame_id": "cam", "seq": i, "height": h, "width": w,
            "encoding": "rgb8", "is_bigendian": 0, "step": step, "data": data, "rgb": rgb,
        }))
        bgr = []
        for p in range(w * h):
            bgr += [rgb[3 * p + 2], rgb[3 * p + 1], rgb[3 * p]]
        msgs.append(("/camera/bgr", "sensor_msgs/msg/Image", t + 3, {
            "stamp": t, "frame_id": "cam", "seq": i, "height": h, "width": w,
            "encoding": "bgr8", "is_bigendian": 0, "step": w * 3, "data": bgr, "rgb": rgb,
        }))
        mono = pixels(w, h, 1, i + 10)
        msgs.append(("/camera/mono", "sensor_msgs/msg/Image", t + 4, {
            "stamp": t, "frame_id": "cam", "seq": i, "height": h, "width": w,
            "encoding": "mono8", "is_bigendian": 0, "step": w, "data": mono,
            "rgb": [v for v in mono for _ in range(3)],
        }))
    for i in range(2):
        t = T0 + 7_000_000 + i * STEP_NS
        msgs.append(("/tf", "tf2_msgs/msg/TFMessage", t, {
            "transforms": [
                {"stamp": t - k, "frame_id": "world", "seq": 0, "child_frame_id": f"link{k}",
                 "translation": [1.0 * k, 2.0 + i, -3.0], "rotation": [0.0, 0.0, 0.0, 1.0]}
                for k in range(2)
            ],
        }))
    msgs.append(("/instruction", "std_msgs/msg/String", T0 + 9_000_000, {"data": "pick up the red cup"}))
    msgs.sort(key=lambda m: m[2])
    return msgs


def build(ts, ros1, typ, f):
    """A rosbags message object of type `typ` from the plain fields `f`."""
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]

    def header(g):
        stamp = Time(sec=g["stamp"] // 1_000_000_000, nanosec=g["stamp"] % 1_000_000_000)
        if ros1:
            return Header(seq=g["seq"], stamp=stamp, frame_id=g["frame_id"])
        return Header(stamp=stamp, frame_id=g["frame_id"])

    T = ts.types[typ]
    if typ.endswith("JointState"):
        return T(header=header(f), name=f["name"], position=np.array(f["position"], dtype=np.float64),
                 velocity=np.array(f["velocity"], dtype=np.float64), effort=np.array(f["effort"], dtype=np.float64))
    if typ.endswith("PoseStamped"):
        P, Q, Pose = (ts.types[f"geometry_msgs/msg/{n}"] for n in ("Point", "Quaternion", "Pose"))
        return T(header=header(f), pose=Pose(position=P(*f["position"]), orientation=Q(*f["orientation"])))
    if typ.endswith("CompressedImage"):
        return T(header=header(f), format=f["format"], data=np.array(f["data"], dtype=np.uint8))
    if typ.endswith("/Image"):
        return T(header=header(f), height=f["height"], width=f["width"], encoding=f["encoding"],
                 is_bigendian=f["is_bigendian"], step=f["step"], data=np.array(f["data"], dtype=np.uint8))
    if typ.endswith("TFMessage"):
        TS, Tr, V, Q = (ts.types[f"geometry_msgs/msg/{n}"] for n in ("TransformStamped", "Transform", "Vector3", "Quaternion"))
        return T(transforms=[
            TS(header=header(x), child_frame_id=x["child_frame_id"],
               transform=Tr(translation=V(*x["translation"]), rotation=Q(*x["rotation"])))
            for x in f["transforms"]
        ])
    if typ.endswith("String"):
        return T(data=f["data"])
    raise ValueError(typ)


def write_ros1(path, msgs, compression):
    ts = get_typestore(Stores.ROS1_NOETIC)
    # the noetic store lacks tf2_msgs: register TFMessage from its definition
    ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
    w = Writer1(path)
    if compression:
        w.set_compression(compression)
    # small chunks, so that the bags hold several
    w.chunk_threshold = 4096
    with w:
        conns = {}
        for topic, typ, t, f in msgs:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=ts)
            w.write(conns[topic], t, ts.serialize_ros1(build(ts, True, typ, f), typ))


def write_ros2(path, msgs, plugin):
    ts = get_typestore(Stores.ROS2_HUMBLE)
    with Writer2(path, version=9, storage_plugin=plugin) as w:
        conns = {}
        for topic, typ, t, f in msgs:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=ts)
            w.write(conns[topic], t, ts.serialize_cdr(build(ts, False, typ, f), typ))


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    out, jpeg = Path(sys.argv[1]), Path(sys.argv[2]).read_bytes()
    out.mkdir(parents=True, exist_ok=True)
    msgs = plan(jpeg)
    write_ros1(out / "ros1_none.bag", msgs, None)
    write_ros1(out / "ros1_lz4.bag", msgs, Writer1.CompressionFormat.LZ4)
    write_ros1(out / "ros1_bz2.bag", msgs, Writer1.CompressionFormat.BZ2)
    write_ros2(out / "ros2_mcap", msgs, StoragePlugin.MCAP)
    write_ros2(out / "ros2_sqlite3", msgs, StoragePlugin.SQLITE3)
    expected = [{"topic": tp, "type": ty, "log_time": t, "fields": f} for tp, ty, t, f in msgs]
    (out / "expected.json").write_text(json.dumps(expected, indent=1))


if __name__ == "__main__":
    main()
