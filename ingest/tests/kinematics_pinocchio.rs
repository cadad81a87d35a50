//! `wamdata_ingest::kinematics` against pinocchio (`tests/py/pin_fk.py`, the `pin` wheel of
//! `scripts/requirements-test.txt`): the real SO-101 and SO-100 URDFs of
//! `tests/fixtures/third_party/urdf/`, the zero configuration and 1,000 random ones drawn by
//! pinocchio within its own reading of the joint limits; position within 1e-6 m, rotation
//! within 1e-6 rad (geodesic angle of R_ours^T R_pin).

use std::path::{Path, PathBuf};
use std::process::Command;

use wamdata_ingest::kinematics::Chain;

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."))
}

/// The project's Python (`.venv`, made by `scripts/setup.sh --deps-only`), or `WAMDATA_PYTHON`.
fn python() -> PathBuf {
    if let Ok(p) = std::env::var("WAMDATA_PYTHON") {
        return PathBuf::from(p);
    }
    let p = workspace_root().join(".venv/bin/python");
    assert!(
        p.exists(),
        "{} is missing: run scripts/setup.sh --deps-only to create the test environment",
        p.display()
    );
    p
}

#[derive(serde::Deserialize)]
struct Reference {
    pinocchio: String,
    configs: Vec<Vec<f64>>,
    positions: Vec<[f64; 3]>,
    rotations: Vec<[[f64; 3]; 3]>,
}

/// The geodesic angle between two rotations.
fn angle(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> f64 {
    // ‖A − B‖_F = 2√2 · sin(θ/2): well conditioned at small angles (acos of the trace is not).
    let mut f = 0.0;
    for r in 0..3 {
        for c in 0..3 {
            f += (a[r][c] - b[r][c]).powi(2);
        }
    }
    2.0 * (f.sqrt() / (2.0 * std::f64::consts::SQRT_2))
        .min(1.0)
        .asin()
}

fn compare(urdf: &str, base: &str, tip: &str, joints: &[&str], seed: u64) {
    let path = workspace_root()
        .join("tests/fixtures/third_party/urdf")
        .join(urdf);
    let dir = tempfile::tempdir().unwrap();
    let spec = dir.path().join("spec.json");
    let n = 1000;
    std::fs::write(
        &spec,
        serde_json::json!({
            "urdf": path.display().to_string(),
            "base_link": base,
            "tip_link": tip,
            "joints": joints,
            "random": n,
            "seed": seed,
        })
        .to_string(),
    )
    .unwrap();
    let script = workspace_root().join("tests/py/pin_fk.py");
    let out = Command::new(python())
        .arg(&script)
        .arg(&spec)
        .output()
        .expect("cannot start python");
    assert!(
        out.status.success(),
        "{} failed ({}):\n{}",
        script.display(),
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let reference: Reference = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(reference.configs.len(), n + 1);
    assert!(reference.configs[0].iter().all(|&q| q == 0.0));

    let chain = Chain::from_urdf_file(&path, base, tip).unwrap();
    let names: Vec<&str> = chain.joints().iter().map(|j| j.name.as_str()).collect();
    assert_eq!(names, joints, "our chain's movable joints");
    let (mut max_p, mut max_r) = (0.0f64, 0.0f64);
    for (i, q) in reference.configs.iter().enumerate() {
        let pose = chain.pose(q).unwrap();
        let dp = pose
            .position
            .iter()
            .zip(&reference.positions[i])
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>()
            .sqrt();
        let dr = angle(&pose.rotation, &reference.rotations[i]);
        assert!(
            dp <= 1e-6 && dr <= 1e-6,
            "{urdf} config {i} {q:?}: position off by {dp:e} m, rotation by {dr:e} rad \
             (ours {:?} {:?}, pinocchio {:?} {:?})",
            pose.position,
            pose.rotation,
            reference.positions[i],
            reference.rotations[i]
        );
        max_p = max_p.max(dp);
        max_r = max_r.max(dr);
    }
    eprintln!(
        "{urdf} {base} → {tip}: {} configurations vs pinocchio {}: max position error {max_p:.3e} m, \
         max rotation error {max_r:.3e} rad",
        n + 1,
        reference.pinocchio
    );
}

const ARM: [&str; 5] = [
    "shoulder_pan",
    "shoulder_lift",
    "elbow_flex",
    "wrist_flex",
    "wrist_roll",
];

#[test]
fn so101_tool_frame_matches_pinocchio() {
    compare(
        "so101_new_calib.urdf",
        "base_link",
        "gripper_frame_link",
        &ARM,
        101,
    );
}

#[test]
fn so101_between_inner_links_matches_pinocchio() {
    // A base that is not the URDF root: the pose is relative to that link.
    compare(
        "so101_new_calib.urdf",
        "shoulder_link",
        "gripper_link",
        &ARM[1..],
        7,
    );
}

#[test]
fn so100_gripper_and_jaw_match_pinocchio() {
    compare("so100.urdf", "base", "gripper", &ARM, 100);
    let mut with_jaw = ARM.to_vec();
    with_jaw.push("gripper");
    compare("so100.urdf", "base", "jaw", &with_jaw, 5);
}
