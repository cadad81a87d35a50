//! Hostile bags and payloads: random byte flips and truncations of every fixture bag (ROS1,
//! both MCAPs, a copy of the sqlite3 bag) and of message payloads in both encodings. Opening,
//! streaming and decoding must give messages or errors, never a panic. Every length those
//! readers allocate for is bounded first (ros1::MAX_DATA_LEN, the MCAP record limit, the counts
//! checked against the bytes left in msg), so a hostile length cannot ask for more.
//!
//! 64 cases per property by default; `PROPTEST_CASES=5000 cargo nextest run -p wamdata-media
//! --test bag_fuzz` for a longer run.

use std::path::{Path, PathBuf};

use proptest::prelude::*;
use wamdata_media::bag::msg::{self, SUPPORTED_TYPES};
use wamdata_media::bag::{Bag, Encoding, MessageFilter, image_frames, probe_images};

fn cases() -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(64)
}

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/third_party")
}

/// (file name, bytes) of every fixture bag file.
fn fixture_files() -> Vec<(&'static str, Vec<u8>)> {
    [
        ("x.bag", "rosbag1/fake_sensors_sample.bag"),
        ("x.mcap", "ros2_mcap/talker/talker.mcap"),
        ("y.mcap", "ros2_mcap/cdr_test/cdr_test_0.mcap"),
        ("x.db3", "ros2_sqlite3/cdr_test/cdr_test_0.db3"),
    ]
    .into_iter()
    .map(|(n, p)| (n, std::fs::read(fixtures().join(p)).unwrap()))
    .collect()
}

/// Opens, lists, streams and decodes everything; returns the messages read before an error.
fn exercise(path: &Path) -> usize {
    let Ok(bag) = Bag::open(path) else {
        return 0;
    };
    let _ = bag.damage().map(ToString::to_string);
    let Ok(messages) = bag.messages(&MessageFilter::all()) else {
        return 0;
    };
    let mut n = 0;
    for m in messages {
        let Ok(m) = m else { break };
        n += 1;
        let _ = bag.decode(&m);
    }
    if let Some(t) = bag.topics().first() {
        let _ = bag
            .messages(
                &MessageFilter::all()
                    .topic(t.name.clone())
                    .time_range(0, u64::MAX),
            )
            .map(Iterator::count);
        let _ = probe_images(path, &t.name);
        let _ = image_frames(path, &t.name, None).map(Iterator::count);
    }
    n
}

fn mutate(good: &[u8], flips: &[(usize, u8)], cut: Option<usize>) -> Vec<u8> {
    let mut b = good.to_vec();
    for &(i, bit) in flips {
        let i = i % b.len();
        b[i] ^= 1 << (bit % 8);
    }
    if let Some(c) = cut {
        b.truncate(c % (b.len() + 1));
    }
    b
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(), ..ProptestConfig::default() })]

    #[test]
    fn flipped_and_truncated_bags_never_panic(
        flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 0..4),
        cut in proptest::option::of(any::<usize>()),
    ) {
        let dir = tempfile::tempdir().unwrap();
        for (name, good) in fixture_files() {
            let p = dir.path().join(name);
            std::fs::write(&p, mutate(&good, &flips, cut)).unwrap();
            exercise(&p);
        }
    }

    #[test]
    fn random_payloads_never_panic(
        data in proptest::collection::vec(any::<u8>(), 0..512),
        type_idx in 0usize..SUPPORTED_TYPES.len(),
        cdr in any::<bool>(),
    ) {
        let enc = if cdr { Encoding::Cdr } else { Encoding::Ros1 };
        let mut d = data.clone();
        if cdr && d.len() >= 2 {
            // mostly a valid encapsulation header, so the fields are reached
            d[0] = 0;
            d[1] &= 1;
        }
        let _ = msg::decode(SUPPORTED_TYPES[type_idx], enc, &d);
    }
}

/// The real String payloads of the talker bag, cut at every byte: an error each time, except
/// the whole payload.
#[test]
fn cut_payloads_are_errors() {
    let bag = Bag::open(fixtures().join("ros2_mcap/talker")).unwrap();
    for m in bag.messages(&MessageFilter::all().topic("/topic")).unwrap() {
        let m = m.unwrap();
        assert!(bag.decode(&m).is_ok());
        for cut in 0..m.data.len() - 1 {
            let e = msg::decode("std_msgs/msg/String", Encoding::Cdr, &m.data[..cut]);
            assert!(e.is_err(), "cut {cut}");
        }
    }
}

/// A truncated bag gives the messages before the damage, then an error.
#[test]
fn truncated_bags_give_the_messages_before_the_damage() {
    let dir = tempfile::tempdir().unwrap();
    for (name, good) in fixture_files() {
        if name.ends_with(".db3") {
            continue; // SQLite has no streaming notion of "before the damage"
        }
        let full = {
            let p = dir.path().join(format!("full_{name}"));
            std::fs::write(&p, &good).unwrap();
            exercise(&p)
        };
        assert!(full > 0, "{name}");
        let p = dir.path().join(name);
        std::fs::write(&p, &good[..good.len() * 3 / 4]).unwrap();
        let bag = Bag::open(&p).unwrap_or_else(|e| panic!("{name}: {e}"));
        let mut ok = 0;
        let mut err = None;
        for m in bag.messages(&MessageFilter::all()).unwrap() {
            match m {
                Ok(_) => ok += 1,
                Err(e) => err = Some(e),
            }
        }
        let err = err.unwrap_or_else(|| panic!("{name}: a cut bag must end in an error"));
        assert!(err.to_string().contains(name), "{err}");
        assert!(ok <= full, "{name}");
    }
}

/// The regression seed's case by hand (bag_fuzz.proptest-regressions): bit 3 of byte 4443 of
/// cdr_test_0.mcap is in the length of a message record inside the file's one uncompressed
/// chunk, and makes it 2048 bytes longer than the chunk has left. mcap 0.26 subtracts that
/// length from the chunk's remaining bytes unchecked: a panic with overflow checks, and in
/// release a wrapped count, after which it yields that record with the bytes that follow the
/// chunk as its data and reads the following records as the chunk's. The framing
/// (media/src/bag/mcap_framing.rs) stops the bytes at that record: the messages before it are
/// read, byte for byte the originals, then the error names the record and its chunk — in the
/// stream (summary intact) and in the scan of a file without a summary.
#[test]
fn a_record_past_its_chunk_gives_the_messages_before_it_then_an_error() {
    use wamdata_media::bag::{BagErrorKind, BagMessage};
    let good = std::fs::read(fixtures().join("ros2_mcap/cdr_test/cdr_test_0.mcap")).unwrap();
    // the records of the chunk at byte 42 (uncompressed: its records start 9 + 40 bytes in)
    assert_eq!(good[42], 0x06);
    let (mut at, mut before) = (42 + 9 + 40, 0);
    while at < 4441 {
        before += usize::from(good[at] == 0x05);
        at += 9 + u64::from_le_bytes(good[at + 1..at + 9].try_into().unwrap()) as usize;
    }
    assert_eq!((at, good[at]), (4441, 0x05));
    let dir = tempfile::tempdir().unwrap();
    let orig = dir.path().join("good.mcap");
    std::fs::write(&orig, &good).unwrap();
    let originals: Vec<BagMessage> = Bag::open(&orig)
        .unwrap()
        .messages(&MessageFilter::all())
        .unwrap()
        .map(Result::unwrap)
        .collect();
    let bad = mutate(&good, &[(7211712761912524227, 11)], None);
    assert_eq!(bad[4443] ^ good[4443], 0x08);
    let check = |e: &wamdata_media::bag::BagError| {
        assert!(
            matches!(
                e.kind,
                BagErrorKind::RecordPastChunk {
                    chunk_at: 42,
                    left: 2264,
                    ..
                }
            ),
            "{e}"
        );
        let s = e.to_string();
        assert!(s.contains("x.mcap: at byte 4441: "), "{s}");
    };

    let p = dir.path().join("x.mcap");
    std::fs::write(&p, &bad).unwrap();
    let bag = Bag::open(&p).unwrap();
    assert!(bag.damage().is_none(), "the summary is intact");
    let mut got = Vec::new();
    let mut err = None;
    for m in bag.messages(&MessageFilter::all()).unwrap() {
        match m {
            Ok(m) => got.push(m),
            Err(e) => err = Some(e),
        }
    }
    check(&err.expect("the stream ends in an error"));
    assert_eq!(got.len(), before);
    assert_eq!(got[..], originals[..before]);

    // cut after the chunk: no summary, so opening scans and finds the same damage
    let end = 42 + 9 + u64::from_le_bytes(good[43..51].try_into().unwrap()) as usize;
    std::fs::write(&p, &bad[..end]).unwrap();
    let bag = Bag::open(&p).unwrap();
    check(bag.damage().expect("the scan stops at the record"));
}

/// A file cut inside its chunk: the scan's damage says which chunk, how long it is declared and
/// how many of its bytes are there.
#[test]
fn a_cut_mcap_names_the_chunk_it_ends_inside() {
    use wamdata_media::bag::BagErrorKind;
    let good = std::fs::read(fixtures().join("ros2_mcap/cdr_test/cdr_test_0.mcap")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("x.mcap");
    std::fs::write(&p, &good[..3000]).unwrap();
    let bag = Bag::open(&p).unwrap();
    let e = bag.damage().expect("a cut file is damaged");
    assert!(
        matches!(
            e.kind,
            BagErrorKind::Truncated {
                needed: 6663,
                got: 2958,
                ..
            }
        ),
        "{e}"
    );
    assert!(
        e.to_string()
            .contains("x.mcap: at byte 42: truncated: an MCAP chunk needs 6663 bytes, 2958 left"),
        "{e}"
    );
    // the stream gives the messages before the cut, then the same error
    let last = bag.messages(&MessageFilter::all()).unwrap().last().unwrap();
    assert_eq!(last.unwrap_err(), *e);
}

/// Found by `scripts/fuzz.sh 600000` (release): bit 4 of byte 22235 of the sqlite3 fixture turns
/// a message row id 6 into 22 inside its b-tree leaf, so `WHERE id > 7 ORDER BY id` returns rows
/// 22 and 7 again and again: the paged stream never ended. Row ids that do not increase are an
/// error now.
#[test]
fn a_sqlite_bag_whose_row_ids_go_back_is_an_error_not_a_loop() {
    let mut b = std::fs::read(fixtures().join("ros2_sqlite3/cdr_test/cdr_test_0.db3")).unwrap();
    assert_eq!(b[22235], 0x06);
    b[22235] ^= 0x10;
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("x.db3");
    std::fs::write(&p, &b).unwrap();
    let bag = Bag::open(&p).unwrap();
    let items: Vec<_> = bag
        .messages(&MessageFilter::all())
        .unwrap()
        .take(100)
        .collect();
    assert!(items.len() < 100, "the stream does not end");
    let e = items.last().unwrap().as_ref().unwrap_err().to_string();
    assert!(
        e.contains("x.db3: message row 7: ") && e.contains("comes after row 22"),
        "{e}"
    );
    assert_eq!(exercise(&p), items.len() - 1);
}
