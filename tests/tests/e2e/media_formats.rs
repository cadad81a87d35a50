//! wamdata-media against the reference tools: TFRecords of tf.train.Example read and written by
//! the Python `tfrecord` package (CRCs checked on both sides), and videos whose probe agrees
//! with `ffprobe -count_frames` and whose frames match the `ffmpeg` CLI's.

use std::path::Path;
use std::process::Command;

use serde_json::{Value, json};
use wamdata_media::example::{Example, ExampleBuilder};
use wamdata_media::tfrecord::{TfRecordReader, TfRecordWriter, read_record_at};
use wamdata_media::video::{
    DecodeOptions, EncodeConfig, VideoCodec, VideoReader, VideoWriter, probe,
};
use wamdata_tests::run_python;

/// `{"bytes": [hex]}` / `{"floats": [..]}` / `{"ints": [..]}` per feature, as the script prints.
fn example_json(ex: &Example) -> Value {
    let mut m = serde_json::Map::new();
    for key in ex.keys() {
        let v = if let Some(b) = ex.get_bytes(key) {
            json!({ "bytes": b.iter().map(|x| hex(x)).collect::<Vec<_>>() })
        } else if let Some(f) = ex.get_floats(key) {
            json!({ "floats": f.iter().map(|&x| f64::from(x)).collect::<Vec<_>>() })
        } else if let Some(i) = ex.get_ints(key) {
            json!({ "ints": i })
        } else {
            json!({ "empty": true })
        };
        m.insert(key.to_string(), v);
    }
    Value::Object(m)
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

#[test]
fn rust_written_tfrecord_reads_in_python() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("episodes.tfrecord");
    let examples = [
        ExampleBuilder::new()
            .bytes(
                "steps/image",
                vec![vec![0xff, 0xd8, 0x00, 0x01], Vec::new()],
            )
            .floats("steps/action", vec![0.25, -1.5, 1e-7, f32::MAX])
            .ints("steps/frame_index", vec![0, 1, -3, i64::MAX, i64::MIN])
            .bytes(
                "episode/language",
                vec!["pick up the cup ✓".as_bytes().to_vec()],
            )
            .build(),
        ExampleBuilder::new()
            .ints("steps/frame_index", (0..300).collect())
            .floats("steps/action", (0..80).map(|i| i as f32 / 7.0).collect())
            .bytes("steps/image", vec![vec![7u8; 5000]])
            .build(),
    ];
    let file = std::fs::File::create(&path).unwrap();
    let mut w = TfRecordWriter::new(std::io::BufWriter::new(file));
    let spans: Vec<_> = examples
        .iter()
        .map(|e| w.write_record(&e.to_bytes()).unwrap())
        .collect();
    drop(w.finish().unwrap());

    let out: Value = serde_json::from_str(&run_python(
        "read_tfrecord.py",
        &["read", path.to_str().unwrap()],
    ))
    .unwrap();
    assert_eq!(out["crc_checked"], 2, "python checked both records' CRCs");
    let want: Vec<Value> = examples.iter().map(example_json).collect();
    assert_eq!(out["records"], Value::Array(want));

    // The spans point at the payloads: one record read by offset, without a scan.
    let mut f = std::fs::File::open(&path).unwrap();
    let second = read_record_at(&mut f, spans[1]).unwrap();
    assert_eq!(Example::parse(&second).unwrap(), examples[1]);
}

#[test]
fn python_written_tfrecord_reads_in_rust() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("python.tfrecord");
    let written: Value = serde_json::from_str(&run_python(
        "read_tfrecord.py",
        &["write", path.to_str().unwrap()],
    ))
    .unwrap();
    let records: Vec<_> = TfRecordReader::open(&path)
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    let got: Vec<Value> = records
        .iter()
        .map(|(_, payload)| example_json(&Example::parse(payload).unwrap()))
        .collect();
    assert_eq!(Value::Array(got), written["records"]);
    assert_eq!(records.len(), 3);
    // Spans are exact: every payload re-reads by offset.
    let mut f = std::fs::File::open(&path).unwrap();
    for (span, payload) in &records {
        assert_eq!(&read_record_at(&mut f, *span).unwrap(), payload);
    }
}

/// `ffprobe -count_frames` on `path`: (nb_read_frames, codec_name, width, height).
fn ffprobe(path: &Path) -> (u64, String, u32, u32) {
    let s = &wamdata_tests::ffprobe_stream(path);
    (
        s["nb_read_frames"].as_str().unwrap().parse().unwrap(),
        s["codec_name"].as_str().unwrap().to_string(),
        s["width"].as_u64().unwrap() as u32,
        s["height"].as_u64().unwrap() as u32,
    )
}

fn frame(w: u32, h: u32, i: u32) -> Vec<u8> {
    let mut v = Vec::with_capacity((w * h * 3) as usize);
    for y in 0..h {
        for x in 0..w {
            v.extend_from_slice(&[
                ((x + 3 * i) * 4) as u8,
                ((y + i) * 5) as u8,
                (128.0 + 100.0 * ((x + y + i) as f32 / 9.0).sin()) as u8,
            ]);
        }
    }
    v
}

#[test]
fn ffprobe_agrees_with_probe() {
    let dir = tempfile::tempdir().unwrap();
    let mut codecs = vec![(VideoCodec::H264, 96, 64)];
    if VideoCodec::Av1.available() {
        codecs.push((VideoCodec::Av1, 96, 64));
    }
    for (codec, w, h) in codecs {
        let path = dir.path().join(format!("{}.mp4", codec.codec_name()));
        let mut writer = VideoWriter::create(&path, &EncodeConfig::new(codec, w, h, 15)).unwrap();
        for i in 0..45 {
            writer.push_rgb(&frame(w, h, i)).unwrap();
        }
        assert_eq!(writer.finish().unwrap().frames, 45);
        let info = probe(&path).unwrap();
        let (frames, name, fw, fh) = ffprobe(&path);
        assert_eq!(
            (info.frames, info.codec.as_str(), info.width, info.height),
            (frames, name.as_str(), fw, fh),
            "{codec:?}"
        );
        assert_eq!(frames, 45);
        assert!((info.fps - 15.0).abs() < 1e-9 && (info.duration_s - 3.0).abs() < 0.07);
    }
}

/// Files made by the FFmpeg CLI: probe agrees with ffprobe; the first decoded RGB frame is
/// byte-for-byte `ffmpeg -f rawvideo -pix_fmt rgb24`'s; truncated copies (index in front, so only the data is
/// cut) are errors naming the file.
#[test]
fn ffmpeg_cli_files_probe_decode_and_fail_when_truncated() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("cli.mp4");
    let status = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-f", "lavfi", "-i"])
        .arg("testsrc2=size=160x120:rate=25")
        .args(["-frames:v", "50", "-c:v", "libx264", "-pix_fmt", "yuv420p"])
        .args(["-movflags", "+faststart"])
        .arg(&src)
        .status()
        .expect("ffmpeg (the CLI) is required by this test");
    assert!(status.success());
    let info = probe(&src).unwrap();
    assert_eq!((info.frames, info.width, info.height), (50, 160, 120));
    assert_eq!(ffprobe(&src).0, 50);

    let mut reader = VideoReader::open(&src, &DecodeOptions::default()).unwrap();
    let first = reader.next_frame().unwrap().unwrap();
    let cli = Command::new("ffmpeg")
        .args(["-v", "error", "-i"])
        .arg(&src)
        .args(["-frames:v", "1", "-f", "rawvideo", "-pix_fmt", "rgb24", "-"])
        .output()
        .unwrap();
    assert!(cli.status.success());
    assert_eq!(first.data.len(), cli.stdout.len());
    let mae = first
        .data
        .iter()
        .zip(&cli.stdout)
        .map(|(&a, &b)| (i32::from(a) - i32::from(b)).unsigned_abs() as u64)
        .sum::<u64>() as f64
        / first.data.len() as f64;
    assert!(
        first.data == cli.stdout,
        "first frame differs from the ffmpeg CLI's (by {mae:.3} on average)"
    );
    let mut n = 1;
    while reader.next_frame().unwrap().is_some() {
        n += 1;
    }
    assert_eq!(n, 50);

    let bytes = std::fs::read(&src).unwrap();
    let cut = dir.path().join("cut.mp4");
    std::fs::write(&cut, &bytes[..bytes.len() * 9 / 10]).unwrap();
    let e = probe(&cut).expect_err("probe of a truncated mp4");
    assert!(e.to_string().contains("cut.mp4"), "{e}");
    let decoded = VideoReader::open(&cut, &DecodeOptions::default()).and_then(|mut r| {
        while r.next_frame()?.is_some() {}
        Ok(r.frames_read())
    });
    let e = decoded.expect_err("decoding a truncated mp4");
    assert!(e.to_string().contains("cut.mp4"), "{e}");
}
