//! Fuzzing of the TFRecord framing and tf.train.Example decoding (docs/bad-inputs.md): arbitrary
//! bytes and mutated valid files (bit flips, truncation, splices, huge length fields with a valid
//! length CRC) never panic and never yield a record whose CRCs do not hold; a declared 2^40
//! length errors within a second (nothing is allocated from it). proptest-driven (cargo-fuzz needs a nightly toolchain; this one is stable). The
//! case count is CI-light by default; `scripts/fuzz.sh` runs it with a large `PROPTEST_CASES` in
//! release.

use std::io::Cursor;
use std::time::{Duration, Instant};

use proptest::prelude::*;
use wamdata_media::example::{Example, ExampleBuilder};
use wamdata_media::tfrecord::{
    HEADER_LEN, RecordSpan, TfRecordReader, TfRecordWriter, masked_crc32c, read_record_at,
};

fn cases(default: u32) -> ProptestConfig {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default);
    ProptestConfig {
        cases,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

/// A tf.train.Example shaped like a DROID episode (a few steps).
fn example(k: u8, steps: usize) -> Vec<u8> {
    ExampleBuilder::new()
        .bytes(
            "steps/language_instruction",
            vec![vec![b'a' + k % 26; 7]; steps],
        )
        .floats(
            "steps/action_dict/cartesian_position",
            (0..steps * 6)
                .map(|i| i as f32 * 0.01 + f32::from(k))
                .collect(),
        )
        .ints(
            "steps/is_first",
            (0..steps).map(|i| i64::from(i == 0)).collect(),
        )
        .bytes(
            "steps/observation/exterior_image_1_left",
            vec![vec![0xff, 0xd8, k, 0xff, 0xd9]; steps],
        )
        .encode_to_vec()
}

/// A valid TFRecord file of `payloads`, with the spans the writer reported.
fn file_of(payloads: &[Vec<u8>]) -> (Vec<u8>, Vec<RecordSpan>) {
    let mut w = TfRecordWriter::new(Vec::new());
    let spans = payloads
        .iter()
        .map(|p| w.write_record(p).expect("writing to memory"))
        .collect();
    (w.finish().expect("writing to memory"), spans)
}

/// Reads every record (at most `limit` items), decoding each payload as an Example and touching
/// its features. Returns the payloads read without error, by record index.
fn read_all(bytes: &[u8], limit: usize) -> Vec<(u64, Vec<u8>)> {
    let mut out = Vec::new();
    for (index, item) in TfRecordReader::new(Cursor::new(bytes))
        .take(limit)
        .enumerate()
    {
        match item {
            Ok((span, payload)) => {
                assert_eq!(span.len as usize, payload.len());
                assert!(span.record_end() as usize <= bytes.len());
                if let Ok(ex) = Example::parse(&payload) {
                    for k in ex.keys().map(str::to_string).collect::<Vec<_>>() {
                        let _ = (ex.get_bytes(&k), ex.get_floats(&k), ex.get_ints(&k));
                    }
                    let _ = ex.to_bytes();
                }
                out.push((index as u64, payload));
            }
            Err(e) => {
                // every error says where it is
                let text = e.to_string();
                assert!(!text.is_empty());
            }
        }
    }
    out
}

#[derive(Debug, Clone)]
enum Mutation {
    /// Flip bit `bit` of byte `at` (modulo the length).
    Flip { at: usize, bit: u8 },
    /// Keep only the first `at` bytes.
    Truncate { at: usize },
    /// Copy `len` bytes from `from` over `to` (a splice of the file into itself).
    Splice { from: usize, to: usize, len: usize },
    /// Insert `bytes` at `at`.
    Insert { at: usize, bytes: Vec<u8> },
    /// Set record `record`'s length field to `len`, with a valid length CRC.
    HugeLength { record: usize, len: u64 },
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<usize>(), 0u8..8).prop_map(|(at, bit)| Mutation::Flip { at, bit }),
        any::<usize>().prop_map(|at| Mutation::Truncate { at }),
        (any::<usize>(), any::<usize>(), 1usize..64).prop_map(|(from, to, len)| Mutation::Splice {
            from,
            to,
            len
        }),
        (
            any::<usize>(),
            proptest::collection::vec(any::<u8>(), 1..16)
        )
            .prop_map(|(at, bytes)| Mutation::Insert { at, bytes }),
        (
            any::<usize>(),
            prop_oneof![
                Just(u64::MAX),
                Just(1u64 << 40),
                Just(1u64 << 30),
                (1u64 << 20)..(1u64 << 34),
                0u64..4096
            ]
        )
            .prop_map(|(record, len)| Mutation::HugeLength { record, len }),
    ]
}

fn apply(bytes: &mut Vec<u8>, spans: &[RecordSpan], m: &Mutation) {
    let n = bytes.len().max(1);
    match m {
        Mutation::Flip { at, bit } => {
            if !bytes.is_empty() {
                bytes[at % n] ^= 1 << bit;
            }
        }
        Mutation::Truncate { at } => bytes.truncate(at % n),
        Mutation::Splice { from, to, len } => {
            let (from, to) = (from % n, to % n);
            let len = (*len).min(bytes.len() - from).min(bytes.len() - to);
            let chunk = bytes[from..from + len].to_vec();
            bytes[to..to + len].copy_from_slice(&chunk);
        }
        Mutation::Insert { at, bytes: ins } => {
            let at = at % (bytes.len() + 1);
            bytes.splice(at..at, ins.iter().copied());
        }
        Mutation::HugeLength { record, len } => {
            let s = spans[record % spans.len()];
            let start = s.record_start() as usize;
            if start + HEADER_LEN as usize > bytes.len() {
                return;
            }
            let lb = len.to_le_bytes();
            bytes[start..start + 8].copy_from_slice(&lb);
            bytes[start + 8..start + 12].copy_from_slice(&masked_crc32c(&lb).to_le_bytes());
        }
    }
}

proptest! {
    #![proptest_config(cases(128))]

    /// Arbitrary bytes: the reader yields records or errors and ends; nothing panics.
    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..2048)) {
        read_all(&bytes, 10_000);
        let _ = Example::parse(&bytes);
    }

    /// Arbitrary bytes framed as one valid record: the Example decoder sees them as a payload.
    #[test]
    fn arbitrary_payloads_decode_or_fail_cleanly(bytes in proptest::collection::vec(any::<u8>(), 0..2048)) {
        let (file, _) = file_of(std::slice::from_ref(&bytes));
        let got = read_all(&file, 10);
        prop_assert_eq!(got.len(), 1);
        prop_assert_eq!(&got[0].1, &bytes);
    }

    /// A valid file, mutated: every record read without error is one of the originals at its own
    /// index (the CRCs catch the damage), and a declared huge length errors without allocating it.
    #[test]
    fn mutated_files_never_yield_damaged_records(
        steps in proptest::collection::vec(1usize..12, 1..5),
        mutations in proptest::collection::vec(mutation(), 1..4),
    ) {
        let payloads: Vec<Vec<u8>> = steps.iter().enumerate().map(|(k, &s)| example(k as u8, s)).collect();
        let (mut bytes, spans) = file_of(&payloads);
        for m in &mutations {
            apply(&mut bytes, &spans, m);
        }
        let start = Instant::now();
        let got = read_all(&bytes, 10_000);
        prop_assert!(start.elapsed() < Duration::from_secs(5));
        // flips and truncation keep the record indices aligned with the originals (a flipped
        // payload is skipped as one record, a flipped length stops the reader); a new length or
        // moved bytes may not
        let aligned = mutations
            .iter()
            .all(|m| matches!(m, Mutation::Flip { .. } | Mutation::Truncate { .. }));
        for (i, p) in &got {
            if aligned {
                prop_assert_eq!(p, &payloads[*i as usize], "record {}", i);
            } else {
                // a record that passes both CRCs is an original one (moved by the splice)
                prop_assert!(payloads.contains(p), "record {} is not an original", i);
            }
        }
        // the random-access path, over every original span, on the damaged bytes
        for s in &spans {
            if let Ok(p) = read_record_at(&mut Cursor::new(&bytes), *s) {
                prop_assert_eq!(p.len() as u64, s.len);
            }
        }
    }

    /// Random spans against a valid file: errors, never panics or oversized reads.
    #[test]
    fn random_spans_never_panic(offset in any::<u64>(), len in any::<u64>()) {
        let (bytes, _) = file_of(&[example(1, 3), example(2, 5)]);
        let _ = read_record_at(&mut Cursor::new(&bytes), RecordSpan { offset, len });
    }

    /// Mutated Examples: decode or fail, getters never panic.
    #[test]
    fn mutated_examples_never_panic(
        steps in 1usize..16,
        mutations in proptest::collection::vec(mutation(), 1..6),
    ) {
        let mut bytes = example(3, steps);
        let fake = [RecordSpan { offset: HEADER_LEN, len: 0 }];
        for m in mutations.iter().filter(|m| !matches!(m, Mutation::HugeLength { .. })) {
            apply(&mut bytes, &fake, m);
        }
        if let Ok(ex) = Example::parse(&bytes) {
            for k in ex.keys().map(str::to_string).collect::<Vec<_>>() {
                let _ = (ex.get_bytes(&k), ex.get_floats(&k), ex.get_ints(&k));
            }
        }
    }
}

/// A length field declaring 2^40 bytes (with a valid CRC) errors at once, without allocating it.
#[test]
fn a_declared_two_to_the_forty_length_errors_fast() {
    for len in [1u64 << 40, u64::MAX, (1u64 << 30) - 1] {
        let mut bytes = len.to_le_bytes().to_vec();
        bytes.extend_from_slice(&masked_crc32c(&len.to_le_bytes()).to_le_bytes());
        bytes.extend_from_slice(b"a few payload bytes");
        let start = Instant::now();
        let items: Vec<_> = TfRecordReader::new(Cursor::new(&bytes)).collect();
        assert!(start.elapsed() < Duration::from_secs(1), "{len}");
        assert_eq!(items.len(), 1, "{len}");
        let e = items[0].as_ref().expect_err("a huge length is an error");
        let text = e.to_string();
        assert!(
            text.contains("record 0") || text.contains("offset 0") || text.contains("byte 0"),
            "the error names the record: {text}"
        );
    }
}
