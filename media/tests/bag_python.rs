//! Bags written by the Python `rosbags` package (tests/py/write_bags.py): ROS1 uncompressed,
//! lz4 and bz2, rosbag2 MCAP and sqlite3, all holding the same JointState, PoseStamped,
//! CompressedImage (JPEG, PNG), Image (rgb8 with a padded step, bgr8, mono8), TFMessage and
//! String messages. Every message is decoded and compared with the values the writer was given.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;
use wamdata_media::bag::msg::{RosMessage, TfMessage};
use wamdata_media::bag::{Bag, Container, Encoding, MessageFilter, image_frames, probe_images};

fn python() -> PathBuf {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python");
    assert!(
        p.is_file(),
        "{} is missing: run scripts/setup.sh to create the test venv (rosbags is needed to write the bags)",
        p.display()
    );
    p
}

struct Written {
    _dir: tempfile::TempDir,
    root: PathBuf,
    expected: Vec<Value>,
    jpeg: Vec<u8>,
}

fn write_bags() -> Written {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("bags");
    let (w, h) = (16u32, 12u32);
    let px: Vec<u8> = (0..w * h * 3).map(|i| ((i * 5) % 256) as u8).collect();
    let jpeg = wamdata_media::jpeg::encode_jpeg(&px, w, h, 90).unwrap();
    let jpeg_path = dir.path().join("frame.jpg");
    std::fs::write(&jpeg_path, &jpeg).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/py/write_bags.py");
    let out = Command::new(python())
        .arg(&script)
        .arg(&root)
        .arg(&jpeg_path)
        .output()
        .unwrap_or_else(|e| panic!("running {}: {e}", script.display()));
    assert!(
        out.status.success(),
        "{} failed: {}",
        script.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let expected: Vec<Value> =
        serde_json::from_slice(&std::fs::read(root.join("expected.json")).unwrap()).unwrap();
    Written {
        _dir: dir,
        root,
        expected,
        jpeg,
    }
}

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn u8s(v: &Value) -> Vec<u8> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap() as u8)
        .collect()
}

fn check_header(h: &wamdata_media::bag::msg::Header, f: &Value, enc: Encoding) {
    assert_eq!(h.stamp_ns, f["stamp"].as_i64().unwrap());
    assert_eq!(h.frame_id, f["frame_id"].as_str().unwrap());
    match enc {
        Encoding::Ros1 => assert_eq!(h.seq, Some(f["seq"].as_u64().unwrap() as u32)),
        Encoding::Cdr => assert_eq!(h.seq, None),
    }
}

fn check_message(m: &RosMessage, f: &Value, enc: Encoding) {
    match m {
        RosMessage::JointState(j) => {
            check_header(&j.header, f, enc);
            let names: Vec<&str> = f["name"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_str().unwrap())
                .collect();
            assert_eq!(j.name, names);
            assert_eq!(j.position, f64s(&f["position"]));
            assert_eq!(j.velocity, f64s(&f["velocity"]));
            assert_eq!(j.effort, f64s(&f["effort"]));
        }
        RosMessage::PoseStamped(p) => {
            check_header(&p.header, f, enc);
            assert_eq!(p.pose.position.to_vec(), f64s(&f["position"]));
            assert_eq!(p.pose.orientation.to_vec(), f64s(&f["orientation"]));
        }
        RosMessage::CompressedImage(c) => {
            check_header(&c.header, f, enc);
            assert_eq!(c.format, f["format"].as_str().unwrap());
            assert_eq!(c.data, u8s(&f["data"]));
        }
        RosMessage::Image(i) => {
            check_header(&i.header, f, enc);
            assert_eq!(i.width as u64, f["width"].as_u64().unwrap());
            assert_eq!(i.height as u64, f["height"].as_u64().unwrap());
            assert_eq!(i.step as u64, f["step"].as_u64().unwrap());
            assert_eq!(i.encoding, f["encoding"].as_str().unwrap());
            assert_eq!(i.data, u8s(&f["data"]));
        }
        RosMessage::TfMessage(TfMessage { transforms }) => {
            let want = f["transforms"].as_array().unwrap();
            assert_eq!(transforms.len(), want.len());
            for (t, w) in transforms.iter().zip(want) {
                check_header(&t.header, w, enc);
                assert_eq!(t.child_frame_id, w["child_frame_id"].as_str().unwrap());
                assert_eq!(t.transform.translation.to_vec(), f64s(&w["translation"]));
                assert_eq!(t.transform.rotation.to_vec(), f64s(&w["rotation"]));
            }
        }
        RosMessage::String(s) => assert_eq!(s, f["data"].as_str().unwrap()),
    }
}

/// Every bag: topics, types, encodings and counts as written; every message decoded equal to
/// what was written, in log-time order per topic.
#[test]
fn rosbags_written_bags_decode_to_the_values_written() {
    let w = write_bags();
    let mut want_counts: BTreeMap<&str, u64> = BTreeMap::new();
    let mut want_types: BTreeMap<&str, &str> = BTreeMap::new();
    for e in &w.expected {
        *want_counts.entry(e["topic"].as_str().unwrap()).or_default() += 1;
        want_types.insert(e["topic"].as_str().unwrap(), e["type"].as_str().unwrap());
    }
    for (name, container, enc) in [
        ("ros1_none.bag", Container::Ros1, Encoding::Ros1),
        ("ros1_lz4.bag", Container::Ros1, Encoding::Ros1),
        ("ros1_bz2.bag", Container::Ros1, Encoding::Ros1),
        ("ros2_mcap", Container::Mcap, Encoding::Cdr),
        ("ros2_sqlite3", Container::Sqlite3, Encoding::Cdr),
    ] {
        let path = w.root.join(name);
        let bag = Bag::open(&path).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(bag.container(), container, "{name}");
        assert!(bag.damage().is_none(), "{name}");
        let counts: BTreeMap<&str, u64> = bag
            .topics()
            .iter()
            .map(|t| (t.name.as_str(), t.message_count))
            .collect();
        assert_eq!(counts, want_counts, "{name}");
        for t in bag.topics() {
            assert_eq!(t.msg_type, want_types[t.name.as_str()], "{name} {}", t.name);
            assert_eq!(t.encoding, enc, "{name} {}", t.name);
        }
        if let Some(m) = bag.metadata() {
            let meta: BTreeMap<&str, u64> = m
                .topics
                .iter()
                .map(|t| (t.name.as_str(), t.message_count))
                .collect();
            assert_eq!(meta, want_counts, "{name} metadata.yaml");
        }
        if container == Container::Ros1 {
            let index = bag.ros1_index().unwrap();
            assert!(index.chunk_infos.len() > 1, "{name}: several chunks");
        }
        // per topic, the messages in order
        let mut want: BTreeMap<&str, Vec<&Value>> = BTreeMap::new();
        for e in &w.expected {
            want.entry(e["topic"].as_str().unwrap())
                .or_default()
                .push(e);
        }
        let mut got: BTreeMap<String, usize> = BTreeMap::new();
        let mut n = 0;
        for m in bag.messages(&MessageFilter::all()).unwrap() {
            let m = m.unwrap_or_else(|e| panic!("{e}"));
            let i = got.entry(m.topic.to_string()).or_default();
            let e = want[&*m.topic][*i];
            *i += 1;
            n += 1;
            assert_eq!(m.log_time_ns, e["log_time"].as_u64().unwrap(), "{name}");
            let d = bag.decode(&m).unwrap_or_else(|e| panic!("{name}: {e}"));
            check_message(&d, &e["fields"], enc);
        }
        assert_eq!(n, w.expected.len(), "{name}");
        // a topic filter and a time range
        let t0 = w.expected[0]["log_time"].as_u64().unwrap();
        let filter = MessageFilter::all()
            .topic("/joint_states")
            .time_range(t0 + 100_000_000, t0 + 300_000_000);
        let times: Vec<u64> = bag
            .messages(&filter)
            .unwrap()
            .map(|m| m.unwrap().log_time_ns)
            .collect();
        let want_times: Vec<u64> = want["/joint_states"]
            .iter()
            .map(|e| e["log_time"].as_u64().unwrap())
            .filter(|&t| (t0 + 100_000_000..t0 + 300_000_000).contains(&t))
            .collect();
        assert_eq!(times, want_times, "{name}");
        assert_eq!(times.len(), 2, "{name}");
        let e = bag
            .messages(&MessageFilter::all().topic("/nope"))
            .err()
            .unwrap();
        assert!(e.to_string().contains("/joint_states"), "{e}");
    }
}

/// Image topics as RGB8 frames: raw encodings with their step, PNG and JPEG, a probe and a
/// time range.
#[test]
fn image_topics_give_rgb8_frames() {
    let w = write_bags();
    let (jw, jh, jrgb) = wamdata_media::jpeg::decode_jpeg(&w.jpeg).unwrap();
    for name in [
        "ros1_none.bag",
        "ros1_lz4.bag",
        "ros1_bz2.bag",
        "ros2_mcap",
        "ros2_sqlite3",
    ] {
        let path = w.root.join(name);
        for (topic, codec) in [
            ("/camera/image_raw", "raw_rgb8"),
            ("/camera/bgr", "raw_bgr8"),
            ("/camera/mono", "raw_mono8"),
            ("/camera/png", "png"),
        ] {
            let want: Vec<&Value> = w.expected.iter().filter(|e| e["topic"] == topic).collect();
            let frames: Vec<_> = image_frames(&path, topic, None)
                .unwrap()
                .map(|f| f.unwrap_or_else(|e| panic!("{name} {topic}: {e}")))
                .collect();
            assert_eq!(frames.len(), want.len(), "{name} {topic}");
            for (f, e) in frames.iter().zip(&want) {
                assert_eq!((f.width, f.height), (5, 4), "{name} {topic}");
                assert_eq!(f.codec, codec);
                assert_eq!(f.rgb, u8s(&e["fields"]["rgb"]), "{name} {topic}");
                assert_eq!(f.log_time_ns, e["log_time"].as_u64().unwrap());
                assert_eq!(f.stamp_ns, e["fields"]["stamp"].as_i64().unwrap());
            }
            let p = probe_images(&path, topic).unwrap();
            assert_eq!(
                (p.count, p.width, p.height, p.codec.as_str()),
                (3, 5, 4, codec)
            );
        }
        let frames: Vec<_> = image_frames(&path, "/camera/compressed", None)
            .unwrap()
            .map(|f| f.unwrap())
            .collect();
        assert_eq!(frames.len(), 3);
        for f in &frames {
            assert_eq!((f.width, f.height, &f.rgb), (jw, jh, &jrgb));
            assert_eq!(f.codec, "jpeg");
        }
        // [second, third) frame times: exactly the second frame
        let t1 = frames[1].log_time_ns;
        let t2 = frames[2].log_time_ns;
        let ranged: Vec<u64> = image_frames(&path, "/camera/compressed", Some((t1, t2)))
            .unwrap()
            .map(|f| f.unwrap().log_time_ns)
            .collect();
        assert_eq!(ranged, [t1]);
        let e = image_frames(&path, "/joint_states", None).err().unwrap();
        assert!(e.to_string().contains("not sensor_msgs/Image"), "{e}");
    }
}
