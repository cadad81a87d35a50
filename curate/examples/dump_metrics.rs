//! Prints the vision metrics of a video as CSV and the default rules' findings on stderr (a
//! tuning aid): `cargo run -p wamdata-curate --example dump_metrics -- FILE.mp4`.
fn main() {
    let path = std::env::args().nth(1).expect("usage: dump_metrics FILE");
    let m = wamdata_curate::vision::decode::decode_metrics(
        std::path::Path::new(&path),
        &Default::default(),
    )
    .expect("open");
    println!("frame,mean,std,dark,sat,spread,chstd,sharp,mad,exact,lag,hist,struct");
    for f in &m.frames {
        println!(
            "{},{:.2},{:.2},{:.3},{:.3},{:.2},{:.2},{:.1},{:.3},{},{},{:.3},{:.3}",
            f.frame,
            f.mean,
            f.std,
            f.dark_frac,
            f.sat_frac,
            f.colour_spread,
            f.channel_std,
            f.sharpness,
            f.diff_mad,
            f.exact_repeat as u8,
            f.repeat_lag,
            f.hist_dist,
            f.struct_change
        );
    }
    let rules = wamdata_curate::vision::rules::VisionRulesConfig::default().build();
    for f in rules.detect(&m.frames, m.failure.as_ref(), 0, m.frames.len() as u64) {
        eprintln!(
            "finding {}..{} {}",
            f.range.start,
            f.range.end,
            f.reason.code()
        );
    }
    if let Some(e) = &m.failure {
        println!("FAIL at {}: {}", e.frame, e.message);
    }
}
