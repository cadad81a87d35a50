//! Our rotation conventions against scipy's `Rotation`, the reference DROID's and RoboCOIN's
//! own code uses ("xyz" lower case = extrinsic; `from_quat` is xyzw, `scalar_first` is wxyz).

use serde_json::{Value, json};
use wamdata_manifests::rotation::{self, EulerConvention, Mat3, QuatOrder};
use wamdata_tests::run_python;

#[test]
fn conventions_match_scipy() {
    let mut cases = Vec::new();
    let mut ours: Vec<Mat3> = Vec::new();
    let angles = [
        [0.3, -0.2, 1.1],
        [-2.9, 1.2, 0.4],
        [1.0, 0.0, -1.5],
        [0.05, -1.55, 3.0],
    ];
    for conv in ["xyz", "zyx", "yzx", "XYZ", "ZYX", "ZXY"] {
        for a in angles {
            cases.push(json!({"kind": "euler", "convention": conv, "values": a}));
            let c: EulerConvention = conv.parse().unwrap();
            ours.push(rotation::euler_to_matrix(a, c).unwrap());
        }
    }
    let quats = [
        [0.1, -0.7, 0.2, 0.6],
        [0.0, 0.0, -0.167, 0.986],
        [0.5, 0.5, 0.5, -0.5],
    ];
    for q in quats {
        cases.push(json!({"kind": "quat_xyzw", "values": q}));
        ours.push(rotation::quat_to_matrix(q, QuatOrder::Xyzw).unwrap());
        let wxyz = [q[3], q[0], q[1], q[2]];
        cases.push(json!({"kind": "quat_wxyz", "values": wxyz}));
        ours.push(rotation::quat_to_matrix(wxyz, QuatOrder::Wxyz).unwrap());
    }
    for v in [[0.3, -0.2, 1.1], [0.0, 3.0, 0.0], [1e-9, 0.0, 0.0]] {
        cases.push(json!({"kind": "rotvec", "values": v}));
        ours.push(rotation::axis_angle_to_matrix(v).unwrap());
    }
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("cases.json");
    std::fs::write(&file, serde_json::to_vec(&cases).unwrap()).unwrap();
    let theirs: Vec<Value> =
        serde_json::from_str(&run_python("scipy_rotations.py", &[file.to_str().unwrap()])).unwrap();
    assert_eq!(theirs.len(), ours.len());
    for (i, (m, s)) in ours.iter().zip(&theirs).enumerate() {
        for r in 0..3 {
            for c in 0..3 {
                let want = s[r][c].as_f64().unwrap();
                assert!(
                    (m[r][c] - want).abs() < 1e-12,
                    "case {} ({}): R[{r}][{c}] = {} but scipy says {want}",
                    i,
                    cases[i],
                    m[r][c]
                );
            }
        }
        // And back: our inverse Euler reproduces scipy's matrix.
        if cases[i]["kind"] == "euler" {
            let c: EulerConvention = cases[i]["convention"].as_str().unwrap().parse().unwrap();
            let back = rotation::euler_to_matrix(rotation::matrix_to_euler(m, c), c).unwrap();
            assert!(rotation::max_abs_diff(&back, m) < 1e-9, "case {i}");
        }
    }
}
