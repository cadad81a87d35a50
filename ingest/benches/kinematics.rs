//! Forward-kinematics rate on the SO-101 chain (`base_link` → `gripper_frame_link`: five
//! revolute joints and the fixed tool frame), one core: `wamdata_ingest::kinematics` (the
//! flattened chain, and the whole per-frame path with units and limit checks) against `k`'s
//! own tree update (`set_joint_positions` + `end_transform`), which the flat chain replaced.
//!
//! `cargo bench -p wamdata-ingest --bench kinematics`

use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

use wamdata_ingest::kinematics::{ArmKinematics, Chain};
use wamdata_manifests::index_map::{AngleUnit, ArmSide, KinematicsConfig, Stream};

const N: usize = 2_000_000;

fn configs() -> Vec<[f64; 5]> {
    // A cheap deterministic walk within the limits (|q| < 1.5 rad).
    (0..1024)
        .map(|i| {
            let t = i as f64 * 0.618;
            [
                (t).sin() * 1.5,
                (t * 1.3).cos() * 1.5,
                (t * 0.7).sin() * 1.5,
                (t * 1.9).cos() * 1.5,
                (t * 2.3).sin() * 1.5,
            ]
        })
        .collect()
}

fn rate(name: &str, n: usize, mut f: impl FnMut(usize)) {
    let t = Instant::now();
    for i in 0..n {
        f(i);
    }
    let s = t.elapsed().as_secs_f64();
    println!(
        "{name:<44} {:>8.2} M poses/s per core ({:.0} ns/pose)",
        n as f64 / s / 1e6,
        s / n as f64 * 1e9
    );
}

fn main() {
    let urdf = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/fixtures/third_party/urdf/so101_new_calib.urdf");
    let qs = configs();
    let chain = Chain::from_urdf_file(&urdf, "base_link", "gripper_frame_link").unwrap();
    rate("Chain::pose (flat chain)", N, |i| {
        black_box(chain.pose(black_box(&qs[i % qs.len()])).unwrap());
    });
    let cfg = KinematicsConfig {
        stream: Stream::State,
        field: "observation.state".into(),
        components: vec![0, 1, 2, 3, 4],
        joints: chain.joints().iter().map(|j| j.name.clone()).collect(),
        names: None,
        urdf: urdf.display().to_string(),
        base_link: "base_link".into(),
        tip_link: "gripper_frame_link".into(),
        units: AngleUnit::Deg,
        offset: None,
        sign: None,
        to: ArmSide::Right,
    };
    let arm = ArmKinematics::new(&cfg, &urdf).unwrap();
    let deg: Vec<[f64; 5]> = qs.iter().map(|q| q.map(f64::to_degrees)).collect();
    let mut out = [0.0; 9];
    rate("ArmKinematics::evaluate (deg, limits, 6D)", N, |i| {
        arm.evaluate(black_box(&deg[i % deg.len()]), &mut out)
            .unwrap();
        black_box(&out);
    });
    let robot = urdf_rs::read_file(&urdf).unwrap();
    let tree: k::Chain<f64> = k::Chain::from(&robot);
    let end = tree.find_link("gripper_frame_link").unwrap();
    let root = tree.find_link("base_link").unwrap();
    let serial = k::SerialChain::from_end_to_root(end, root);
    rate(
        "k::SerialChain (set positions + end_transform)",
        N / 10,
        |i| {
            serial
                .set_joint_positions(black_box(&qs[i % qs.len()]))
                .unwrap();
            black_box(serial.end_transform());
        },
    );
}
