//! The one rotation module (SPEC §3): quaternions (declared order), Euler angles (declared
//! convention), axis-angle, matrices, and the 6D representation used in the rotation slots.
//!
//! Conventions, stated once:
//! - A matrix is `Mat3 = [[f64; 3]; 3]` indexed `m[row][col]`; it maps body-frame vectors into the
//!   reference frame (`v_ref = R · v_body`).
//! - 6D = the first two **columns** of R, column-major: `[R00, R10, R20, R01, R11, R21]`. (DROID's
//!   policy code flattens rows instead; that is not what this module does.) The way back is
//!   Gram–Schmidt, so any 6-vector whose two columns are independent gives a proper rotation.
//! - Quaternions are unit quaternions in a declared component order, [`QuatOrder::Xyzw`] (AgiBot,
//!   ROS) or [`QuatOrder::Wxyz`] (InternData-A1, scipy `scalar_first=True`). Inputs are normalised;
//!   outputs are canonical (w ≥ 0).
//! - Euler conventions follow scipy's `Rotation.from_euler` strings: lower case = extrinsic
//!   (rotations about the fixed axes, applied in order), upper case = intrinsic (about the moving
//!   axes). Extrinsic `"xyz"` with angles (a, b, c) is R = Rz(c)·Ry(b)·Rx(a) — DROID's and
//!   RoboCOIN's convention. Tait–Bryan sequences (three distinct axes) are supported.
//! - Axis-angle is the rotation vector: axis × angle in radians.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// A 3×3 matrix, `m[row][col]`.
pub type Mat3 = [[f64; 3]; 3];

/// The identity rotation.
pub const IDENTITY: Mat3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// Why a rotation could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RotationError {
    /// A quaternion of (near) zero norm has no rotation.
    #[error("quaternion has zero norm ({norm:e}); it encodes no rotation")]
    ZeroQuaternion {
        /// The norm that was found.
        norm: f64,
    },
    /// The two columns of a 6D vector are (near) zero or parallel.
    #[error(
        "6D rotation columns are degenerate (zero or parallel); Gram–Schmidt cannot orthonormalise them"
    )]
    DegenerateRot6,
    /// A value was NaN or infinite.
    #[error("rotation input contains a non-finite value")]
    NonFinite,
    /// An Euler convention string could not be parsed.
    #[error(
        "invalid Euler convention '{0}': use three distinct axes, all lower case (extrinsic, e.g. \"xyz\") or all upper case (intrinsic, e.g. \"XYZ\")"
    )]
    BadEulerConvention(String),
}

/// Component order of a quaternion as stored by a source.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum QuatOrder {
    /// `[x, y, z, w]` (AgiBot World, ROS messages).
    Xyzw,
    /// `[w, x, y, z]` (InternData-A1, scipy `scalar_first=True`).
    Wxyz,
}

impl QuatOrder {
    /// Reorders a stored quaternion into `(x, y, z, w)`.
    pub fn to_xyzw(self, q: [f64; 4]) -> [f64; 4] {
        match self {
            QuatOrder::Xyzw => q,
            QuatOrder::Wxyz => [q[1], q[2], q[3], q[0]],
        }
    }

    /// Reorders `(x, y, z, w)` into this storage order.
    pub fn from_xyzw(self, q: [f64; 4]) -> [f64; 4] {
        match self {
            QuatOrder::Xyzw => q,
            QuatOrder::Wxyz => [q[3], q[0], q[1], q[2]],
        }
    }
}

/// An Euler-angle convention in scipy's notation (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EulerConvention {
    axes: [usize; 3],
    extrinsic: bool,
}

impl EulerConvention {
    /// Extrinsic x, then y, then z (scipy `"xyz"`): R = Rz(c)·Ry(b)·Rx(a). DROID and RoboCOIN.
    pub const EXTRINSIC_XYZ: EulerConvention = EulerConvention {
        axes: [0, 1, 2],
        extrinsic: true,
    };

    /// Whether the rotations are about the fixed axes.
    pub fn is_extrinsic(&self) -> bool {
        self.extrinsic
    }
}

impl FromStr for EulerConvention {
    type Err = RotationError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || RotationError::BadEulerConvention(s.to_string());
        let chars: Vec<char> = s.chars().collect();
        if chars.len() != 3 {
            return Err(bad());
        }
        let lower = chars.iter().all(|c| c.is_ascii_lowercase());
        let upper = chars.iter().all(|c| c.is_ascii_uppercase());
        if !(lower || upper) {
            return Err(bad());
        }
        let mut axes = [0usize; 3];
        for (i, c) in chars.iter().enumerate() {
            axes[i] = match c.to_ascii_lowercase() {
                'x' => 0,
                'y' => 1,
                'z' => 2,
                _ => return Err(bad()),
            };
        }
        if axes[0] == axes[1] || axes[1] == axes[2] || axes[0] == axes[2] {
            return Err(bad());
        }
        Ok(EulerConvention {
            axes,
            extrinsic: lower,
        })
    }
}

impl fmt::Display for EulerConvention {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for &a in &self.axes {
            let c = ['x', 'y', 'z'][a];
            let c = if self.extrinsic {
                c
            } else {
                c.to_ascii_uppercase()
            };
            write!(f, "{c}")?;
        }
        Ok(())
    }
}

impl Serialize for EulerConvention {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_string())
    }
}

impl<'de> Deserialize<'de> for EulerConvention {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// Matrix product `a · b`.
pub fn mat_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut out = [[0.0; 3]; 3];
    for (r, row) in out.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| a[r][k] * b[k][c]).sum();
        }
    }
    out
}

/// Transpose (the inverse of a rotation).
pub fn transpose(m: &Mat3) -> Mat3 {
    let mut out = [[0.0; 3]; 3];
    for (r, row) in m.iter().enumerate() {
        for (c, v) in row.iter().enumerate() {
            out[c][r] = *v;
        }
    }
    out
}

/// Elementary rotation by `angle` about axis `axis` (0 = x, 1 = y, 2 = z).
pub fn axis_rotation(axis: usize, angle: f64) -> Mat3 {
    let (s, c) = angle.sin_cos();
    match axis {
        0 => [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]],
        1 => [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]],
        _ => [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]],
    }
}

fn all_finite(v: &[f64]) -> Result<(), RotationError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(RotationError::NonFinite)
    }
}

/// Quaternion (in `order`) → rotation matrix. The quaternion is normalised first.
pub fn quat_to_matrix(q: [f64; 4], order: QuatOrder) -> Result<Mat3, RotationError> {
    all_finite(&q)?;
    let [x, y, z, w] = order.to_xyzw(q);
    let norm = (x * x + y * y + z * z + w * w).sqrt();
    if norm < 1e-12 {
        return Err(RotationError::ZeroQuaternion { norm });
    }
    let (x, y, z, w) = (x / norm, y / norm, z / norm, w / norm);
    Ok([
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - z * w),
            2.0 * (x * z + y * w),
        ],
        [
            2.0 * (x * y + z * w),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - x * w),
        ],
        [
            2.0 * (x * z - y * w),
            2.0 * (y * z + x * w),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ])
}

/// Rotation matrix → unit quaternion in `order`, canonical (w ≥ 0). Shepperd's method.
pub fn matrix_to_quat(m: &Mat3, order: QuatOrder) -> [f64; 4] {
    let t = m[0][0] + m[1][1] + m[2][2];
    let (x, y, z, w);
    if t > m[0][0] && t > m[1][1] && t > m[2][2] {
        let s = (1.0 + t).sqrt() * 2.0;
        w = 0.25 * s;
        x = (m[2][1] - m[1][2]) / s;
        y = (m[0][2] - m[2][0]) / s;
        z = (m[1][0] - m[0][1]) / s;
    } else if m[0][0] > m[1][1] && m[0][0] > m[2][2] {
        let s = (1.0 + m[0][0] - m[1][1] - m[2][2]).sqrt() * 2.0;
        w = (m[2][1] - m[1][2]) / s;
        x = 0.25 * s;
        y = (m[0][1] + m[1][0]) / s;
        z = (m[0][2] + m[2][0]) / s;
    } else if m[1][1] > m[2][2] {
        let s = (1.0 + m[1][1] - m[0][0] - m[2][2]).sqrt() * 2.0;
        w = (m[0][2] - m[2][0]) / s;
        x = (m[0][1] + m[1][0]) / s;
        y = 0.25 * s;
        z = (m[1][2] + m[2][1]) / s;
    } else {
        let s = (1.0 + m[2][2] - m[0][0] - m[1][1]).sqrt() * 2.0;
        w = (m[1][0] - m[0][1]) / s;
        x = (m[0][2] + m[2][0]) / s;
        y = (m[1][2] + m[2][1]) / s;
        z = 0.25 * s;
    }
    let n = (x * x + y * y + z * z + w * w).sqrt();
    let sign = if w < 0.0 { -1.0 } else { 1.0 };
    order.from_xyzw([sign * x / n, sign * y / n, sign * z / n, sign * w / n])
}

/// Euler angles (radians, in the order the convention names the axes) → rotation matrix.
pub fn euler_to_matrix(angles: [f64; 3], conv: EulerConvention) -> Result<Mat3, RotationError> {
    all_finite(&angles)?;
    let r = |i: usize| axis_rotation(conv.axes[i], angles[i]);
    Ok(if conv.extrinsic {
        // Fixed axes, first rotation applied first: R = R3 · R2 · R1.
        mat_mul(&r(2), &mat_mul(&r(1), &r(0)))
    } else {
        // Moving axes: R = R1 · R2 · R3.
        mat_mul(&r(0), &mat_mul(&r(1), &r(2)))
    })
}

/// Rotation matrix → Euler angles in `conv`. The middle angle lies in [-π/2, π/2] and the outer
/// two in (-π, π]; at gimbal lock (middle angle ±π/2) the third angle is set to 0.
pub fn matrix_to_euler(m: &Mat3, conv: EulerConvention) -> [f64; 3] {
    // An extrinsic sequence (a, b, c) about axes (i, j, k) equals the intrinsic sequence
    // (c, b, a) about (k, j, i); decompose intrinsically and map back.
    let axes = if conv.extrinsic {
        [conv.axes[2], conv.axes[1], conv.axes[0]]
    } else {
        conv.axes
    };
    let [i, j, k] = axes;
    // +1 when (i, j, k) is a cyclic permutation of (x, y, z).
    let s = if (j + 3 - i) % 3 == 1 { 1.0 } else { -1.0 };
    let sin_b = (s * m[i][k]).clamp(-1.0, 1.0);
    let b = sin_b.asin();
    let (a, c) = if sin_b.abs() < 1.0 - 1e-12 {
        ((-s * m[j][k]).atan2(m[k][k]), (-s * m[i][j]).atan2(m[i][i]))
    } else {
        ((s * m[k][j]).atan2(m[j][j]), 0.0)
    };
    if conv.extrinsic { [c, b, a] } else { [a, b, c] }
}

/// Rotation vector (axis × angle, radians) → rotation matrix (Rodrigues).
pub fn axis_angle_to_matrix(v: [f64; 3]) -> Result<Mat3, RotationError> {
    all_finite(&v)?;
    let theta = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    // Through the quaternion, which is exact for small angles too.
    let half = 0.5 * theta;
    let k = if theta < 1e-12 {
        0.5 // sin(θ/2)/θ → 1/2
    } else {
        half.sin() / theta
    };
    quat_to_matrix([v[0] * k, v[1] * k, v[2] * k, half.cos()], QuatOrder::Xyzw)
}

/// Rotation matrix → rotation vector with angle in [0, π].
pub fn matrix_to_axis_angle(m: &Mat3) -> [f64; 3] {
    let [x, y, z, w] = matrix_to_quat(m, QuatOrder::Xyzw);
    let s = (x * x + y * y + z * z).sqrt();
    if s < 1e-12 {
        return [2.0 * x / w, 2.0 * y / w, 2.0 * z / w];
    }
    let theta = 2.0 * s.atan2(w);
    [x / s * theta, y / s * theta, z / s * theta]
}

/// Rotation matrix → 6D `[R00, R10, R20, R01, R11, R21]` (first two columns, column-major).
pub fn matrix_to_rot6(m: &Mat3) -> [f64; 6] {
    [m[0][0], m[1][0], m[2][0], m[0][1], m[1][1], m[2][1]]
}

/// 6D → rotation matrix by Gram–Schmidt on the two columns; the third column is their cross
/// product, so the result is a proper rotation (det = +1).
pub fn rot6_to_matrix(r: [f64; 6]) -> Result<Mat3, RotationError> {
    all_finite(&r)?;
    let a1 = [r[0], r[1], r[2]];
    let a2 = [r[3], r[4], r[5]];
    let n1 = norm(a1);
    if n1 < 1e-9 {
        return Err(RotationError::DegenerateRot6);
    }
    let b1 = scale(a1, 1.0 / n1);
    let d = dot(b1, a2);
    let u2 = [a2[0] - d * b1[0], a2[1] - d * b1[1], a2[2] - d * b1[2]];
    let n2 = norm(u2);
    if n2 < 1e-9 {
        return Err(RotationError::DegenerateRot6);
    }
    let b2 = scale(u2, 1.0 / n2);
    let b3 = cross(b1, b2);
    Ok([
        [b1[0], b2[0], b3[0]],
        [b1[1], b2[1], b3[1]],
        [b1[2], b2[2], b3[2]],
    ])
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}
fn scale(a: [f64; 3], k: f64) -> [f64; 3] {
    [a[0] * k, a[1] * k, a[2] * k]
}
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Largest absolute element-wise difference of two matrices.
pub fn max_abs_diff(a: &Mat3, b: &Mat3) -> f64 {
    let mut m: f64 = 0.0;
    for r in 0..3 {
        for c in 0..3 {
            m = m.max((a[r][c] - b[r][c]).abs());
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn is_rotation(m: &Mat3) -> bool {
        let should_be_identity = mat_mul(m, &transpose(m));
        let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
        max_abs_diff(&should_be_identity, &IDENTITY) < 1e-9 && (det - 1.0).abs() < 1e-9
    }

    fn arb_quat() -> impl Strategy<Value = [f64; 4]> {
        prop::array::uniform4(-1.0f64..1.0).prop_filter("non-degenerate", |q| {
            q.iter().map(|x| x * x).sum::<f64>() > 1e-3
        })
    }

    fn arb_conv() -> impl Strategy<Value = EulerConvention> {
        prop::sample::select(vec![
            "xyz", "xzy", "yxz", "yzx", "zxy", "zyx", "XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX",
        ])
        .prop_map(|s| s.parse().unwrap())
    }

    #[test]
    fn known_values() {
        // 90° about z, xyzw.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let m = quat_to_matrix([0.0, 0.0, h, h], QuatOrder::Xyzw).unwrap();
        let want = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
        assert!(max_abs_diff(&m, &want) < 1e-12);
        // The same quaternion stored wxyz.
        let m2 = quat_to_matrix([h, 0.0, 0.0, h], QuatOrder::Wxyz).unwrap();
        assert!(max_abs_diff(&m2, &want) < 1e-12);
        // 6D takes columns: first column (0,1,0), second (-1,0,0).
        assert_eq!(
            matrix_to_rot6(&m).map(|v| (v * 1e9).round() / 1e9),
            [0.0, 1.0, 0.0, -1.0, 0.0, 0.0]
        );
        // Extrinsic xyz = Rz·Ry·Rx; intrinsic XYZ = Rx·Ry·Rz.
        let (a, b, c) = (0.3, -0.2, 1.1);
        let ext = euler_to_matrix([a, b, c], EulerConvention::EXTRINSIC_XYZ).unwrap();
        let manual = mat_mul(
            &axis_rotation(2, c),
            &mat_mul(&axis_rotation(1, b), &axis_rotation(0, a)),
        );
        assert!(max_abs_diff(&ext, &manual) < 1e-12);
        let int = euler_to_matrix([a, b, c], "XYZ".parse().unwrap()).unwrap();
        let manual = mat_mul(
            &axis_rotation(0, a),
            &mat_mul(&axis_rotation(1, b), &axis_rotation(2, c)),
        );
        assert!(max_abs_diff(&int, &manual) < 1e-12);
        // Axis-angle π/2 about x.
        let m = axis_angle_to_matrix([FRAC_PI_2, 0.0, 0.0]).unwrap();
        assert!(max_abs_diff(&m, &axis_rotation(0, FRAC_PI_2)) < 1e-12);
    }

    #[test]
    fn errors_are_clear() {
        assert_eq!(
            quat_to_matrix([0.0; 4], QuatOrder::Xyzw),
            Err(RotationError::ZeroQuaternion { norm: 0.0 })
        );
        assert_eq!(
            rot6_to_matrix([1.0, 0.0, 0.0, 2.0, 0.0, 0.0]),
            Err(RotationError::DegenerateRot6)
        );
        assert!(quat_to_matrix([f64::NAN, 0.0, 0.0, 1.0], QuatOrder::Xyzw).is_err());
        assert!("xyx".parse::<EulerConvention>().is_err());
        assert!("xYz".parse::<EulerConvention>().is_err());
        assert!("xy".parse::<EulerConvention>().is_err());
        assert_eq!("zyx".parse::<EulerConvention>().unwrap().to_string(), "zyx");
    }

    #[test]
    fn gimbal_lock_reproduces_the_matrix() {
        for conv in ["xyz", "XYZ", "zyx", "ZXY"] {
            let conv: EulerConvention = conv.parse().unwrap();
            for b in [FRAC_PI_2, -FRAC_PI_2] {
                let m = euler_to_matrix([0.4, b, -0.7], conv).unwrap();
                let back = euler_to_matrix(matrix_to_euler(&m, conv), conv).unwrap();
                assert!(max_abs_diff(&m, &back) < 1e-9, "{conv}");
            }
        }
    }

    proptest! {
        #[test]
        fn rot6_round_trip(q in arb_quat()) {
            let m = quat_to_matrix(q, QuatOrder::Xyzw).unwrap();
            prop_assert!(is_rotation(&m));
            let back = rot6_to_matrix(matrix_to_rot6(&m)).unwrap();
            prop_assert!(max_abs_diff(&m, &back) < 1e-12);
        }

        #[test]
        fn gram_schmidt_gives_a_rotation(r in prop::array::uniform6(-2.0f64..2.0)) {
            if let Ok(m) = rot6_to_matrix(r) {
                prop_assert!(is_rotation(&m));
                // The first column keeps the direction of the first input column.
                let n = (r[0]*r[0] + r[1]*r[1] + r[2]*r[2]).sqrt();
                for i in 0..3 { prop_assert!((m[i][0] - r[i] / n).abs() < 1e-9); }
            }
        }

        #[test]
        fn quaternion_orders_agree_and_round_trip(q in arb_quat()) {
            let m = quat_to_matrix(q, QuatOrder::Xyzw).unwrap();
            let wxyz = QuatOrder::Wxyz.from_xyzw(q);
            let m2 = quat_to_matrix(wxyz, QuatOrder::Wxyz).unwrap();
            prop_assert!(max_abs_diff(&m, &m2) < 1e-12);
            // -q is the same rotation.
            let neg = quat_to_matrix(q.map(|v| -v), QuatOrder::Xyzw).unwrap();
            prop_assert!(max_abs_diff(&m, &neg) < 1e-12);
            let back = matrix_to_quat(&m, QuatOrder::Xyzw);
            prop_assert!(back[3] >= 0.0);
            prop_assert!(max_abs_diff(&quat_to_matrix(back, QuatOrder::Xyzw).unwrap(), &m) < 1e-12);
        }

        #[test]
        fn quaternion_to_6d_equals_the_matrix_route(q in arb_quat()) {
            // Independent route: axis and angle read off the quaternion, then Rodrigues'
            // formula R = I + sin θ K + (1 − cos θ) K², then the first two columns.
            let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
            let [x, y, z, w] = q.map(|v| v / n);
            let s = (x * x + y * y + z * z).sqrt();
            prop_assume!(s > 1e-6);
            let theta = 2.0 * s.atan2(w);
            let k = [x / s, y / s, z / s];
            let kx = [[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]];
            let kx2 = mat_mul(&kx, &kx);
            let mut rod = IDENTITY;
            for r in 0..3 { for c in 0..3 {
                rod[r][c] += theta.sin() * kx[r][c] + (1.0 - theta.cos()) * kx2[r][c];
            } }
            let a = matrix_to_rot6(&quat_to_matrix(q, QuatOrder::Xyzw).unwrap());
            let b = [rod[0][0], rod[1][0], rod[2][0], rod[0][1], rod[1][1], rod[2][1]];
            for i in 0..6 { prop_assert!((a[i] - b[i]).abs() < 1e-9); }
        }

        #[test]
        fn euler_round_trip(
            conv in arb_conv(),
            a in -PI..PI,
            b in -1.5f64..1.5,
            c in -PI..PI,
        ) {
            let m = euler_to_matrix([a, b, c], conv).unwrap();
            prop_assert!(is_rotation(&m));
            let back = matrix_to_euler(&m, conv);
            let m2 = euler_to_matrix(back, conv).unwrap();
            prop_assert!(max_abs_diff(&m, &m2) < 1e-9);
            // Away from gimbal lock the angles themselves come back (modulo 2π).
            for (x, y) in [a, b, c].iter().zip(back) {
                let d = (x - y).rem_euclid(2.0 * PI);
                prop_assert!(d.min(2.0 * PI - d) < 1e-9, "{conv}: {:?} vs {:?}", [a, b, c], back);
            }
            // Euler → 6D equals the matrix route: the 6D of the composed elementary matrices.
            let elementary: Vec<Mat3> = (0..3).map(|i| axis_rotation(conv.axes[i], [a, b, c][i])).collect();
            let composed = if conv.is_extrinsic() {
                mat_mul(&elementary[2], &mat_mul(&elementary[1], &elementary[0]))
            } else {
                mat_mul(&elementary[0], &mat_mul(&elementary[1], &elementary[2]))
            };
            let (x6, y6) = (matrix_to_rot6(&m), matrix_to_rot6(&composed));
            for i in 0..6 { prop_assert!((x6[i] - y6[i]).abs() < 1e-12); }
        }

        #[test]
        fn axis_angle_round_trip(axis in prop::array::uniform3(-1.0f64..1.0), angle in 0.0f64..(PI - 1e-3)) {
            let n = (axis[0]*axis[0] + axis[1]*axis[1] + axis[2]*axis[2]).sqrt();
            prop_assume!(n > 1e-3);
            let v = axis.map(|a| a / n * angle);
            let m = axis_angle_to_matrix(v).unwrap();
            prop_assert!(is_rotation(&m));
            let back = matrix_to_axis_angle(&m);
            for i in 0..3 { prop_assert!((v[i] - back[i]).abs() < 1e-9); }
        }
    }
}
