//! The real bags in tests/fixtures/third_party (SOURCES.md there): ROS1 (one uncompressed chunk), rosbag2 MCAP
//! (zstd chunk: talker; uncompressed chunk: cdr_test) and rosbag2 sqlite3 (cdr_test). Topics,
//! types and counts must equal the bag's own index and its metadata.yaml; the std_msgs/String
//! messages decode; the same bag in MCAP and sqlite3 storage gives the same bytes.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use wamdata_media::bag::msg::MsgErrorKind;
use wamdata_media::bag::{Bag, Container, Encoding, MessageFilter, RosMessage};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/third_party")
}

fn counts(bag: &Bag) -> BTreeMap<String, (String, u64)> {
    bag.topics()
        .iter()
        .map(|t| (t.name.clone(), (t.msg_type.normalized(), t.message_count)))
        .collect()
}

fn meta_counts(bag: &Bag) -> BTreeMap<String, (String, u64)> {
    bag.metadata()
        .expect("a metadata.yaml")
        .topics
        .iter()
        .map(|t| (t.name.clone(), (t.msg_type.normalized(), t.message_count)))
        .collect()
}

/// Messages per topic by reading them all.
fn read_counts(bag: &Bag) -> BTreeMap<String, u64> {
    let mut out: BTreeMap<String, u64> = bag.topics().iter().map(|t| (t.name.clone(), 0)).collect();
    for m in bag.messages(&MessageFilter::all()).unwrap() {
        let m = m.unwrap_or_else(|e| panic!("{e}"));
        *out.get_mut(&*m.topic).unwrap() += 1;
    }
    out
}

#[test]
fn the_ros1_bag_matches_its_index() {
    let path = fixtures().join("rosbag1/fake_sensors_sample.bag");
    let bag = Bag::open(&path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(bag.container(), Container::Ros1);
    let index = bag.ros1_index().unwrap();
    assert!(index.is_complete());
    let want: BTreeMap<String, (String, u64)> = index
        .connections
        .values()
        .map(|c| {
            (
                c.topic.clone(),
                (c.msg_type.clone(), index.message_counts()[&c.id]),
            )
        })
        .collect();
    assert_eq!(counts(&bag), want);
    assert_eq!(
        want.keys().map(String::as_str).collect::<Vec<_>>(),
        ["/my_magnetic_field", "/my_temperature"]
    );
    let read = read_counts(&bag);
    assert_eq!(
        read,
        want.iter()
            .map(|(k, v)| (k.clone(), v.1))
            .collect::<BTreeMap<_, _>>()
    );
    for t in bag.topics() {
        assert_eq!(t.encoding, Encoding::Ros1);
        assert!(t.md5sum.as_deref().is_some_and(|m| m.len() == 32));
    }
    // neither type is one the decoders read: a clear error
    let m = bag
        .messages(&MessageFilter::all())
        .unwrap()
        .next()
        .unwrap()
        .unwrap();
    let e = bag.decode(&m).unwrap_err();
    assert_eq!(e.kind, MsgErrorKind::UnsupportedType);
    assert!(e.to_string().contains("sensor_msgs/"), "{e}");
    // the time range of the chunk info, filtered
    let ci = &index.chunk_infos[0];
    let n = bag
        .messages(&MessageFilter::all().time_range(ci.start_ns, ci.end_ns))
        .unwrap()
        .count();
    assert_eq!(n, 19, "the last message is at end_ns, outside [start, end)");
}

#[test]
fn the_mcap_bags_match_their_metadata() {
    for (name, file) in [("talker", "talker.mcap"), ("cdr_test", "cdr_test_0.mcap")] {
        let dir = fixtures().join("ros2_mcap").join(name);
        let bag = Bag::open(&dir).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(bag.container(), Container::Mcap);
        assert_eq!(counts(&bag), meta_counts(&bag), "{name}");
        let read = read_counts(&bag);
        assert_eq!(
            read,
            counts(&bag).into_iter().map(|(k, v)| (k, v.1)).collect(),
            "{name}"
        );
        let meta = bag.metadata().unwrap();
        assert_eq!(meta.storage_identifier, "mcap");
        assert_eq!(
            meta.message_count,
            bag.topics().iter().map(|t| t.message_count).sum::<u64>()
        );
        // the times in metadata.yaml are those of the messages
        let times: Vec<u64> = bag
            .messages(&MessageFilter::all())
            .unwrap()
            .map(|m| m.unwrap().log_time_ns)
            .collect();
        assert_eq!(times.iter().min(), Some(&meta.starting_time_ns), "{name}");
        assert_eq!(
            times.iter().max().unwrap() - times.iter().min().unwrap(),
            meta.duration_ns,
            "{name}"
        );
        // the bare .mcap gives the same topics
        let bare = Bag::open(dir.join(file)).unwrap();
        assert!(bare.metadata().is_none());
        assert_eq!(counts(&bare), counts(&bag), "{name} bare");
        for t in bag.topics() {
            assert_eq!(t.encoding, Encoding::Cdr);
        }
    }
}

#[test]
fn the_talker_strings_decode() {
    let bag = Bag::open(fixtures().join("ros2_mcap/talker")).unwrap();
    assert_eq!(bag.topic("/topic").unwrap().msg_type, "std_msgs/String");
    let strings: Vec<String> = bag
        .messages(&MessageFilter::all().topic("/topic"))
        .unwrap()
        .map(|m| match bag.decode(&m.unwrap()).unwrap() {
            RosMessage::String(s) => s,
            other => panic!("{other:?}"),
        })
        .collect();
    let want: Vec<String> = (0..10).map(|i| format!("Hello, world! {i}")).collect();
    assert_eq!(strings, want);
    assert_eq!(bag.topic("/parameter_events").unwrap().message_count, 0);
}

#[test]
fn the_sqlite3_bag_matches_its_metadata_and_the_mcap_copy() {
    let dir = fixtures().join("ros2_sqlite3/cdr_test");
    let bag = Bag::open(&dir).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(bag.container(), Container::Sqlite3);
    assert_eq!(counts(&bag), meta_counts(&bag));
    let bare = Bag::open(dir.join("cdr_test_0.db3")).unwrap();
    assert_eq!(counts(&bare), counts(&bag));
    let mcap = Bag::open(fixtures().join("ros2_mcap/cdr_test")).unwrap();
    let all = |b: &Bag| -> Vec<(String, u64, Vec<u8>)> {
        b.messages(&MessageFilter::all())
            .unwrap()
            .map(|m| {
                let m = m.unwrap_or_else(|e| panic!("{e}"));
                (m.topic.to_string(), m.log_time_ns, m.data)
            })
            .collect()
    };
    let (a, b) = (all(&bag), all(&mcap));
    assert_eq!(a.len(), 7);
    assert_eq!(a, b, "the same messages in both storages");
    let one = bag
        .messages(&MessageFilter::all().topic("/test_topic"))
        .unwrap()
        .count();
    assert_eq!(one, 3);
}

#[test]
fn bad_paths_and_kinds_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("x.bag");
    std::fs::write(&p, b"hello, this is not a bag").unwrap();
    let e = Bag::open(&p).unwrap_err();
    assert!(
        e.to_string().contains("x.bag") && e.to_string().contains("not a ROS bag"),
        "{e}"
    );
    let e = Bag::open(dir.path().join("missing.bag")).unwrap_err();
    assert!(e.to_string().contains("missing.bag"), "{e}");
    // a rosbag2 directory with an unknown storage plugin
    let d = dir.path().join("b");
    std::fs::create_dir(&d).unwrap();
    let yaml = std::fs::read_to_string(fixtures().join("ros2_mcap/cdr_test/metadata.yaml"))
        .unwrap()
        .replace("storage_identifier: mcap", "storage_identifier: leveldb");
    std::fs::write(d.join("metadata.yaml"), &yaml).unwrap();
    let e = Bag::open(&d).unwrap_err();
    assert!(e.to_string().contains("unknown storage 'leveldb'"), "{e}");
    std::fs::write(
        d.join("metadata.yaml"),
        yaml.replace("version: 7", "version: 42"),
    )
    .unwrap();
    let e = Bag::open(&d).unwrap_err();
    assert!(e.to_string().contains("version 42"), "{e}");
    // the listed file is missing
    let yaml =
        std::fs::read_to_string(fixtures().join("ros2_mcap/cdr_test/metadata.yaml")).unwrap();
    std::fs::write(d.join("metadata.yaml"), yaml).unwrap();
    let e = Bag::open(&d).unwrap_err();
    assert!(e.to_string().contains("cdr_test_0.mcap"), "{e}");
}
