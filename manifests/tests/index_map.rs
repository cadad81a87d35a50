//! Index maps: declarations, validation errors, slot contents checked numerically, and the
//! round trip a = C⁻¹(Norm⁻¹(Gather(Scatter(Norm(C(a)))))) as a property.

use std::collections::BTreeMap;

use proptest::prelude::*;
use wamdata_manifests::ACTION_DIM;
use wamdata_manifests::index_map::{IndexMap, IndexMapConfig, IndexMapErrorKind, Mapping};
use wamdata_manifests::rotation::{self, EulerConvention, QuatOrder};
use wamdata_manifests::stats::{NormMode, Normalizer, StatsAccumulator, StatsConfig};

/// Every conversion kind, both arms, hand and reserved slots, action and state.
const FULL_MAP: &str = r#"
id = "test.full.v1"
frame = "test_base"

[[reserved]]
slot = 0
name = "base_vx"
unit = "m/s"

[[reserved]]
slot = 1
name = "base_yaw_rate"
unit = "rad/s"

[[action]]
field = "left_pose"
components = [0, 1, 2]
to = "left.position"

[[action]]
field = "left_pose"
components = [3, 4, 5, 6]
to = "left.rotation"
convert = { kind = "quaternion", order = "xyzw" }

[[action]]
field = "left_effector"
to = "left.gripper"
convert = { kind = "gripper", min = 0.0, max = 120.0 }

[[action]]
field = "left_hand"
components = [0, 1, 2, 3, 4, 5, 6]
to = "left.hand"

[[action]]
field = "right_pos_mm"
to = "right.position"
convert = { kind = "linear", scale = 0.001 }

[[action]]
field = "right_euler"
to = "right.rotation"
convert = { kind = "euler", convention = "xyz" }

[[action]]
field = "right_open_scale"
to = "right.gripper"
convert = { kind = "gripper", flip = true }

[[action]]
field = "base_velocity"
components = [0, 1]
to = "reserved"

[[state]]
field = "left_quat_wxyz"
to = "left.rotation"
convert = { kind = "quaternion", order = "wxyz" }

[[state]]
field = "right_axis_angle"
to = "right.rotation"
convert = { kind = "axis_angle" }

[[state]]
field = "left_matrix"
to = "right.hand"
components = [0]
offset = 23
"#;

const MATRIX_MAP: &str = r#"
id = "test.matrix.v1"
frame = "test_base"

[[action]]
field = "m"
to = "left.rotation"
convert = { kind = "matrix", layout = "row_major" }

[[action]]
field = "r6"
to = "right.rotation"
convert = { kind = "rot6" }
"#;

fn build(text: &str) -> IndexMap {
    IndexMapConfig::from_toml_str(text)
        .unwrap_or_else(|e| panic!("{e}"))
        .build()
        .unwrap_or_else(|e| panic!("{e}"))
}

fn convert(m: &Mapping, native: &BTreeMap<String, Vec<f64>>) -> Vec<f64> {
    let mut out = vec![0.0; m.local_dim()];
    m.convert(|f| native.get(f).map(Vec::as_slice), &mut out)
        .unwrap_or_else(|e| panic!("{e}"));
    out
}

fn native(pairs: &[(&str, Vec<f64>)]) -> BTreeMap<String, Vec<f64>> {
    pairs
        .iter()
        .map(|(k, v)| (k.to_string(), v.clone()))
        .collect()
}

#[test]
fn known_values_land_in_the_right_slots() {
    let map = build(FULL_MAP);
    let a = map.action();
    let h = std::f64::consts::FRAC_1_SQRT_2;
    let n = native(&[
        // 90° about z as xyzw.
        ("left_pose", vec![0.1, 0.2, 0.3, 0.0, 0.0, h, h]),
        ("left_effector", vec![30.0]),
        ("left_hand", vec![0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6]),
        ("right_pos_mm", vec![500.0, -250.0, 1000.0]),
        ("right_euler", vec![0.0, 0.0, std::f64::consts::FRAC_PI_2]),
        ("right_open_scale", vec![0.25]),
        ("base_velocity", vec![0.5, -0.1]),
    ]);
    let local = convert(a, &n);
    let mut u = [0.0f32; ACTION_DIM];
    let mask = a.scatter(&local, &mut u);
    let close = |slot: usize, v: f64| {
        assert!(
            (f64::from(u[slot]) - v).abs() < 1e-6,
            "slot {slot}: {} vs {v}",
            u[slot]
        )
    };
    close(0, 0.1);
    close(1, 0.2);
    close(2, 0.3);
    // Rz(90°): first column (0, 1, 0), second column (-1, 0, 0).
    for (i, v) in [0.0, 1.0, 0.0, -1.0, 0.0, 0.0].into_iter().enumerate() {
        close(3 + i, v);
    }
    close(9, 0.25); // 30 / 120
    for i in 0..7 {
        close(10 + i, 0.1 * i as f64);
    }
    close(34, 0.5);
    close(35, -0.25);
    close(36, 1.0);
    // Extrinsic xyz with yaw 90° is the same rotation as above.
    for (i, v) in [0.0, 1.0, 0.0, -1.0, 0.0, 0.0].into_iter().enumerate() {
        close(37 + i, v);
    }
    close(43, 0.75); // 1 − open scale
    close(68, 0.5);
    close(69, -0.1);
    // The mask marks exactly the mapped slots; everything else is 0.
    let mapped: Vec<usize> = (0..17).chain(34..44).chain(68..70).collect();
    assert_eq!(mask.indices().collect::<Vec<_>>(), mapped);
    for s in 0..ACTION_DIM {
        if !mask.get(s) {
            assert_eq!(u[s], 0.0, "unmapped slot {s} carries a value");
        }
    }
    // State mapping: wxyz order and axis-angle.
    let s = map.state();
    let st = native(&[
        ("left_quat_wxyz", vec![h, 0.0, 0.0, h]),
        (
            "right_axis_angle",
            vec![0.0, 0.0, std::f64::consts::FRAC_PI_2],
        ),
        ("left_matrix", vec![7.0]),
    ]);
    let local = convert(s, &st);
    let mut u = [0.0f32; ACTION_DIM];
    let mask = s.scatter(&local, &mut u);
    for (i, v) in [0.0, 1.0, 0.0, -1.0, 0.0, 0.0].into_iter().enumerate() {
        assert!((f64::from(u[3 + i]) - v).abs() < 1e-6);
        assert!((f64::from(u[37 + i]) - v).abs() < 1e-6);
    }
    assert_eq!(u[67], 7.0, "hand offset 23 of the right block is slot 67");
    assert_eq!(mask.count(), 13);
}

#[test]
fn fully_masked_map_for_egocentric() {
    let map = IndexMapConfig::fully_masked("egodex.v1", "arkit_world")
        .build()
        .unwrap();
    assert_eq!(map.action().local_dim(), 0);
    assert_eq!(map.action().mask().count(), 0);
    let mut u = [1.0f32; ACTION_DIM];
    map.action().scatter(&[], &mut u);
    assert!(u.iter().all(|&v| v == 0.0));
}

#[test]
fn conversion_errors_name_the_field() {
    let map = build(FULL_MAP);
    let a = map.action();
    let mut out = vec![0.0; a.local_dim()];
    let mut n = native(&[
        ("left_pose", vec![0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 0.0]),
        ("left_effector", vec![30.0]),
    ]);
    let e = a
        .convert(|f| n.get(f).map(Vec::as_slice), &mut out)
        .unwrap_err();
    assert_eq!(e.field, "left_pose");
    assert!(e.to_string().contains("zero norm"), "{e}");
    n.insert(
        "left_pose".into(),
        vec![0.1, f64::NAN, 0.3, 0.0, 0.0, 0.0, 1.0],
    );
    let e = a
        .convert(|f| n.get(f).map(Vec::as_slice), &mut out)
        .unwrap_err();
    assert!(e.to_string().contains("component 1 is not finite"), "{e}");
    n.insert("left_pose".into(), vec![0.1, 0.2, 0.3]);
    let e = a
        .convert(|f| n.get(f).map(Vec::as_slice), &mut out)
        .unwrap_err();
    assert!(
        e.to_string()
            .contains("component 3 requested but the field has width 3"),
        "{e}"
    );
    n.insert("left_pose".into(), vec![0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 1.0]);
    let e = a
        .convert(|f| n.get(f).map(Vec::as_slice), &mut out)
        .unwrap_err();
    assert_eq!(e.field, "left_hand");
    assert!(e.to_string().contains("missing"), "{e}");
}

fn build_err(text: &str) -> IndexMapErrorKind {
    match IndexMapConfig::from_toml_str(text) {
        Err(e) => e.kind,
        Ok(c) => c.build().expect_err("should not validate").kind,
    }
}

#[test]
fn invalid_declarations_are_refused() {
    let head = "id = \"x\"\nframe = \"f\"\n";
    type Expect = fn(&IndexMapErrorKind) -> bool;
    let cases: Vec<(String, Expect)> = vec![
        (
            format!(
                "{head}[[action]]\nfield = \"a\"\nto = \"left.position\"\n[[action]]\nfield = \"b\"\nto = \"left.position\"\n"
            ),
            |k| matches!(k, IndexMapErrorKind::SlotConflict { slot: 0, .. }),
        ),
        (
            format!(
                "{head}[[action]]\nfield = \"a\"\ncomponents = [0, 1]\nto = \"left.position\"\n"
            ),
            |k| {
                matches!(
                    k,
                    IndexMapErrorKind::ComponentCount {
                        expected: 3,
                        got: 2,
                        ..
                    }
                )
            },
        ),
        (
            format!(
                "{head}[[action]]\nfield = \"q\"\nto = \"left.gripper\"\nconvert = {{ kind = \"quaternion\", order = \"xyzw\" }}\n"
            ),
            |k| matches!(k, IndexMapErrorKind::ConversionNotAllowed { .. }),
        ),
        (
            format!("{head}[[action]]\nfield = \"q\"\nto = \"left.rotation\"\n"),
            |k| matches!(k, IndexMapErrorKind::ConversionNotAllowed { .. }),
        ),
        (
            format!("{head}[[action]]\nfield = \"v\"\ncomponents = [0]\nto = \"reserved\"\n"),
            |k| matches!(k, IndexMapErrorKind::Reserved { slot: 0, .. }),
        ),
        (
            format!(
                "{head}[[action]]\nfield = \"h\"\ncomponents = [0, 1, 2]\nto = \"left.hand\"\noffset = 22\n"
            ),
            |k| matches!(k, IndexMapErrorKind::OutOfBlock { capacity: 24, .. }),
        ),
        (
            format!("{head}[[action]]\nfield = \"h\"\nto = \"left.hand\"\n"),
            |k| matches!(k, IndexMapErrorKind::ComponentCount { .. }),
        ),
        (
            format!("{head}[[action]]\nfield = \"p\"\nto = \"left.position\"\noffset = 1\n"),
            |k| matches!(k, IndexMapErrorKind::UnexpectedOffset { .. }),
        ),
        (
            format!(
                "{head}[[action]]\nfield = \"g\"\nto = \"left.gripper\"\nconvert = {{ kind = \"gripper\", min = 1.0, max = 1.0 }}\n"
            ),
            |k| matches!(k, IndexMapErrorKind::NotInvertible { .. }),
        ),
        (
            format!(
                "{head}[[action]]\nfield = \"p\"\nto = \"left.position\"\nconvert = {{ kind = \"linear\", scale = 0.0 }}\n"
            ),
            |k| matches!(k, IndexMapErrorKind::NotInvertible { .. }),
        ),
        (
            format!(
                "{head}[[action]]\nfield = \"p\"\ncomponents = [0, 0, 1]\nto = \"left.position\"\n"
            ),
            |k| matches!(k, IndexMapErrorKind::RepeatedComponent { component: 0, .. }),
        ),
        // Unknown keys, unknown targets, unknown conversions and bad Euler strings fail to parse.
        (format!("{head}colour = 1\n"), |k| {
            matches!(k, IndexMapErrorKind::Parse(_))
        }),
        (
            format!("{head}[[action]]\nfield = \"p\"\nto = \"middle.position\"\n"),
            |k| matches!(k, IndexMapErrorKind::Parse(m) if m.contains("invalid target")),
        ),
        (
            format!(
                "{head}[[action]]\nfield = \"p\"\nto = \"left.rotation\"\nconvert = {{ kind = \"euler\", convention = \"xyx\" }}\n"
            ),
            |k| matches!(k, IndexMapErrorKind::Parse(m) if m.contains("Euler")),
        ),
        (
            format!(
                "{head}[[action]]\nfield = \"p\"\nto = \"left.position\"\nconvert = {{ kind = \"linear\", scal = 2.0 }}\n"
            ),
            |k| matches!(k, IndexMapErrorKind::Parse(_)),
        ),
        ("frame = \"f\"\n".to_string(), |k| {
            matches!(k, IndexMapErrorKind::Parse(_))
        }),
        ("id = \"\"\nframe = \"f\"\n".to_string(), |k| {
            matches!(k, IndexMapErrorKind::MissingIdentity)
        }),
    ];
    for (text, ok) in cases {
        let kind = build_err(&text);
        assert!(ok(&kind), "unexpected error {kind:?} for\n{text}");
    }
}

fn unit_quat(v: [f64; 4]) -> Option<[f64; 4]> {
    let n = v.iter().map(|x| x * x).sum::<f64>().sqrt();
    (n > 0.1).then(|| {
        let s = if v[3] < 0.0 { -1.0 } else { 1.0 };
        v.map(|x| s * x / n)
    })
}

prop_compose! {
    fn arb_action_native()(
        pos in prop::array::uniform3(-2.0f64..2.0),
        q in prop::array::uniform4(-1.0f64..1.0),
        eff in 0.0f64..120.0,
        hand in prop::array::uniform7(-1.5f64..1.5),
        mm in prop::array::uniform3(-2000.0f64..2000.0),
        ea in -3.1f64..3.1, eb in -1.45f64..1.45, ec in -3.1f64..3.1,
        open in 0.0f64..1.0,
        vel in prop::array::uniform2(-1.0f64..1.0),
    ) -> Option<BTreeMap<String, Vec<f64>>> {
        let q = unit_quat(q).filter(|q| q[3] > 0.05)?;
        Some(native(&[
            ("left_pose", vec![pos[0], pos[1], pos[2], q[0], q[1], q[2], q[3]]),
            ("left_effector", vec![eff]),
            ("left_hand", hand.to_vec()),
            ("right_pos_mm", mm.to_vec()),
            ("right_euler", vec![ea, eb, ec]),
            ("right_open_scale", vec![open]),
            ("base_velocity", vel.to_vec()),
        ]))
    }
}

prop_compose! {
    fn arb_state_native()(
        q in prop::array::uniform4(-1.0f64..1.0),
        aa in prop::array::uniform3(-1.7f64..1.7),
        x in -5.0f64..5.0,
    ) -> Option<BTreeMap<String, Vec<f64>>> {
        let q = unit_quat(q).filter(|q| q[3] > 0.05)?;
        let theta = aa.iter().map(|v| v * v).sum::<f64>().sqrt();
        (theta < std::f64::consts::PI - 0.1).then(|| native(&[
            ("left_quat_wxyz", QuatOrder::Wxyz.from_xyzw(q).to_vec()),
            ("right_axis_angle", aa.to_vec()),
            ("left_matrix", vec![x]),
        ]))
    }
}

prop_compose! {
    fn arb_matrix_native()(q1 in prop::array::uniform4(-1.0f64..1.0), q2 in prop::array::uniform4(-1.0f64..1.0))
        -> Option<BTreeMap<String, Vec<f64>>> {
        let m1 = rotation::quat_to_matrix(unit_quat(q1)?, QuatOrder::Xyzw).ok()?;
        let m2 = rotation::quat_to_matrix(unit_quat(q2)?, QuatOrder::Xyzw).ok()?;
        let row_major: Vec<f64> = m1.iter().flatten().copied().collect();
        Some(native(&[("m", row_major), ("r6", rotation::matrix_to_rot6(&m2).to_vec())]))
    }
}

/// Runs u = Scatter(Norm(C(a))) and back, returning the recovered native values.
fn round_trip(
    m: &Mapping,
    norm: &Normalizer,
    a: &BTreeMap<String, Vec<f64>>,
) -> BTreeMap<String, Vec<Option<f64>>> {
    let mut local = convert(m, a);
    norm.normalize(&mut local);
    let mut u = [0.0f32; ACTION_DIM];
    let mask = m.scatter(&local, &mut u);
    for s in 0..ACTION_DIM {
        assert_eq!(mask.get(s), m.slots().contains(&s));
        if !mask.get(s) {
            assert_eq!(u[s], 0.0);
        }
    }
    let mut back = vec![0.0; m.local_dim()];
    m.gather(&u, &mut back).unwrap();
    norm.denormalize(&mut back);
    m.invert(&back).unwrap()
}

/// The round trip passes through the f32 80-D vector, whose precision is relative to the
/// channel's magnitude (24-bit mantissa, ~6e-8), so the bound is 1e-5 of the larger of 1 and the
/// largest magnitude the field takes in the sample set (a 2000 mm channel keeps 0.02 mm).
fn assert_close(
    a: &BTreeMap<String, Vec<f64>>,
    b: &BTreeMap<String, Vec<Option<f64>>>,
    magnitude: &BTreeMap<String, f64>,
) {
    for (field, values) in a {
        let got = &b[field];
        let tol = 1e-5 * magnitude[field].max(1.0);
        for (i, v) in values.iter().enumerate() {
            let g = got[i].unwrap_or_else(|| panic!("{field}[{i}] not recovered"));
            assert!(
                (g - v).abs() <= tol,
                "{field}[{i}]: {v} came back as {g} (tolerance {tol})"
            );
        }
    }
}

fn magnitudes(samples: &[BTreeMap<String, Vec<f64>>]) -> BTreeMap<String, f64> {
    let mut out = BTreeMap::new();
    for s in samples {
        for (k, v) in s {
            let m = out.entry(k.clone()).or_insert(0.0f64);
            *m = v.iter().fold(*m, |acc, x| acc.max(x.abs()));
        }
    }
    out
}

/// Statistics from the samples themselves, then every sample through the round trip.
fn check_round_trip(m: &Mapping, samples: Vec<Option<BTreeMap<String, Vec<f64>>>>, mode: NormMode) {
    let samples: Vec<_> = samples.into_iter().flatten().collect();
    if samples.len() < 4 {
        return;
    }
    let mut acc = StatsAccumulator::for_mapping(m, StatsConfig::default());
    for s in &samples {
        acc.push(&convert(m, s)).unwrap();
    }
    let norm = Normalizer::new(mode, &acc.finish(), m).unwrap();
    let mags = magnitudes(&samples);
    for a in &samples {
        assert_close(a, &round_trip(m, &norm, a), &mags);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn action_round_trip(
        samples in prop::collection::vec(arb_action_native(), 8..40),
        mode in prop::sample::select(vec![NormMode::Quantile, NormMode::MeanStd]),
    ) {
        check_round_trip(build(FULL_MAP).action(), samples, mode);
    }

    #[test]
    fn state_round_trip(samples in prop::collection::vec(arb_state_native(), 8..40)) {
        check_round_trip(build(FULL_MAP).state(), samples, NormMode::Quantile);
    }

    #[test]
    fn matrix_and_rot6_round_trip(samples in prop::collection::vec(arb_matrix_native(), 8..30)) {
        check_round_trip(build(MATRIX_MAP).action(), samples, NormMode::MeanStd);
    }
}

#[test]
fn euler_slots_equal_the_matrix_route() {
    // RoboCOIN/DROID: extrinsic xyz angles → 6D must equal the 6D of Rz·Ry·Rx.
    let map = build(FULL_MAP);
    let (a, b, c) = (0.3, -0.4, 2.0);
    let n = native(&[
        ("left_pose", vec![0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]),
        ("left_effector", vec![0.0]),
        ("left_hand", vec![0.0; 7]),
        ("right_pos_mm", vec![0.0; 3]),
        ("right_euler", vec![a, b, c]),
        ("right_open_scale", vec![0.0]),
        ("base_velocity", vec![0.0; 2]),
    ]);
    let local = convert(map.action(), &n);
    let mut u = [0.0f32; ACTION_DIM];
    map.action().scatter(&local, &mut u);
    let m = rotation::mat_mul(
        &rotation::axis_rotation(2, c),
        &rotation::mat_mul(
            &rotation::axis_rotation(1, b),
            &rotation::axis_rotation(0, a),
        ),
    );
    let want = rotation::matrix_to_rot6(&m);
    for i in 0..6 {
        assert!((f64::from(u[37 + i]) - want[i]).abs() < 1e-6);
    }
    assert_eq!(
        EulerConvention::EXTRINSIC_XYZ,
        "xyz".parse::<EulerConvention>().unwrap()
    );
}
