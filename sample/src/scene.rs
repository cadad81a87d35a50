//! The renderer: simple scenes whose pixels follow the recorded signals.
//!
//! A robot scene is a textured background (table and wall) seen by a fixed head camera, with each
//! arm drawn as a capsule from its shoulder to the end-effector position under a fixed linear
//! projection and a two-finger gripper whose opening follows the gripper closure; a wrist camera
//! sees the texture move with the end effector and its own gripper fingers. An egocentric scene is
//! a textured room seen by a moving head camera, with the hands drawn where the recorded wrist and
//! finger transforms project through the camera intrinsics. Every frame gets a lighting gain and
//! per-pixel sensor noise; both are pure functions of the episode seed and the frame's source
//! index, so a frozen or duplicated frame is an exact copy.

use crate::rng::{Stream, hash01};

/// A packed RGB24 image buffer.
#[derive(Debug)]
pub struct Canvas<'a> {
    /// Width in pixels.
    pub w: usize,
    /// Height in pixels.
    pub h: usize,
    /// `w * h * 3` bytes.
    pub px: &'a mut [u8],
}

impl Canvas<'_> {
    fn blend(&mut self, x: usize, y: usize, c: [f32; 3], a: f32) {
        let i = (y * self.w + x) * 3;
        for k in 0..3 {
            let v = self.px[i + k] as f32;
            self.px[i + k] = (v + (c[k] - v) * a).clamp(0.0, 255.0) as u8;
        }
    }

    /// A filled capsule (thick segment) from `a` to `b` with radius `r`, anti-aliased.
    pub fn capsule(&mut self, a: [f32; 2], b: [f32; 2], r: f32, c: [f32; 3]) {
        let x0 = (a[0].min(b[0]) - r - 1.0).floor().max(0.0) as usize;
        let y0 = (a[1].min(b[1]) - r - 1.0).floor().max(0.0) as usize;
        let x1 = ((a[0].max(b[0]) + r + 1.0).ceil() as isize).min(self.w as isize - 1);
        let y1 = ((a[1].max(b[1]) + r + 1.0).ceil() as isize).min(self.h as isize - 1);
        if x1 < 0 || y1 < 0 {
            return;
        }
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len2 = (dx * dx + dy * dy).max(1e-6);
        for y in y0..=y1 as usize {
            for x in x0..=x1 as usize {
                let (px, py) = (x as f32 + 0.5 - a[0], y as f32 + 0.5 - a[1]);
                let t = ((px * dx + py * dy) / len2).clamp(0.0, 1.0);
                let (ex, ey) = (px - t * dx, py - t * dy);
                let d = (ex * ex + ey * ey).sqrt();
                let cov = (r + 0.5 - d).clamp(0.0, 1.0);
                if cov > 0.0 {
                    self.blend(x, y, c, cov);
                }
            }
        }
    }

    /// A filled disc.
    pub fn disc(&mut self, p: [f32; 2], r: f32, c: [f32; 3]) {
        self.capsule(p, p, r, c);
    }
}

/// A tileable colour texture (value noise over a few octaves, in an episode's palette).
#[derive(Debug, Clone)]
pub struct Texture {
    w: usize,
    h: usize,
    px: Vec<u8>,
}

impl Texture {
    /// A `w`×`h` texture from `rng`: a palette of two colours mixed by multi-octave value noise,
    /// plus a horizontal "table edge" at `edge` (fraction of the height; `None` for none).
    pub fn generate(rng: &mut Stream, w: usize, h: usize, edge: Option<f32>) -> Texture {
        let mut col = |lo: f64, hi: f64| rng.range(lo, hi) as f32;
        let c0: [f32; 3] = [col(40.0, 200.0), col(40.0, 200.0), col(40.0, 200.0)];
        let c1: [f32; 3] = [col(40.0, 200.0), col(40.0, 200.0), col(40.0, 200.0)];
        let table: [f32; 3] = [col(60.0, 180.0), col(50.0, 150.0), col(30.0, 120.0)];
        let octaves = [(8usize, 0.5f32), (16, 0.3), (32, 0.2)];
        let grids: Vec<(usize, Vec<f32>)> = octaves
            .iter()
            .map(|&(cell, _)| {
                let gw = w.div_ceil(cell) + 1;
                let gh = h.div_ceil(cell) + 1;
                (cell, (0..gw * gh).map(|_| rng.unit() as f32).collect())
            })
            .collect();
        let mut px = vec![0u8; w * h * 3];
        for y in 0..h {
            for x in 0..w {
                let mut n = 0.0f32;
                for (k, (cell, g)) in grids.iter().enumerate() {
                    let gw = w.div_ceil(*cell) + 1;
                    let fx = x as f32 / *cell as f32;
                    let fy = y as f32 / *cell as f32;
                    let (ix, iy) = (fx as usize, fy as usize);
                    let (tx, ty) = (fx - ix as f32, fy - iy as f32);
                    let (sx, sy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
                    let v00 = g[iy * gw + ix];
                    let v10 = g[iy * gw + ix + 1];
                    let v01 = g[(iy + 1) * gw + ix];
                    let v11 = g[(iy + 1) * gw + ix + 1];
                    let v = v00 * (1.0 - sx) * (1.0 - sy)
                        + v10 * sx * (1.0 - sy)
                        + v01 * (1.0 - sx) * sy
                        + v11 * sx * sy;
                    n += v * octaves[k].1;
                }
                let below = edge.is_some_and(|e| y as f32 >= e * h as f32);
                let (a, b) = if below { (table, c1) } else { (c0, c1) };
                let i = (y * w + x) * 3;
                for c in 0..3 {
                    let v = a[c] * (1.0 - n) + b[c] * n;
                    // fine grain so that blur is measurable
                    let grain = (hash01(x as u64, y as u64, c as u64, 99) - 0.5) * 24.0;
                    px[i + c] = (v + grain).clamp(0.0, 255.0) as u8;
                }
            }
        }
        Texture { w, h, px }
    }

    /// Copies the `cw`×`ch` window at offset `(ox, oy)` (wrapping) into `out`.
    pub fn blit(&self, ox: i64, oy: i64, out: &mut Canvas<'_>) {
        for y in 0..out.h {
            let ty = (oy + y as i64).rem_euclid(self.h as i64) as usize;
            for x in 0..out.w {
                let tx = (ox + x as i64).rem_euclid(self.w as i64) as usize;
                let s = (ty * self.w + tx) * 3;
                let d = (y * out.w + x) * 3;
                out.px[d..d + 3].copy_from_slice(&self.px[s..s + 3]);
            }
        }
    }
}

/// Lighting gain and sensor noise, applied to a finished frame: `v·gain + noise`, where the
/// noise is uniform in ±`noise` grey levels and a pure function of `(seed, frame, pixel)`.
pub fn expose(px: &mut [u8], gain: f32, noise: f32, seed: u64, frame: u64) {
    for (i, v) in px.iter_mut().enumerate() {
        let n = (hash01(seed, frame, i as u64, 7) - 0.5) * 2.0 * noise;
        *v = (*v as f32 * gain + n + 0.5).clamp(0.0, 255.0) as u8;
    }
}

/// Fills the frame with one colour plus sensor noise (black, white and solid-colour defects).
pub fn fill(px: &mut [u8], c: [u8; 3], noise: f32, seed: u64, frame: u64) {
    for (i, v) in px.iter_mut().enumerate() {
        let n = (hash01(seed, frame, i as u64, 11) - 0.5) * 2.0 * noise;
        *v = (c[i % 3] as f32 + n + 0.5).clamp(0.0, 255.0) as u8;
    }
}

/// A separable box blur of radius `r` (the blur defect); edges clamp.
pub fn box_blur(px: &mut [u8], w: usize, h: usize, r: usize) {
    if r == 0 {
        return;
    }
    let n = (2 * r + 1) as u32;
    let mut tmp = vec![0u8; px.len()];
    // horizontal: px → tmp
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                let mut s = 0u32;
                for k in 0..=2 * r {
                    let xx = (x + k).saturating_sub(r).min(w - 1);
                    s += px[(y * w + xx) * 3 + c] as u32;
                }
                tmp[(y * w + x) * 3 + c] = (s / n) as u8;
            }
        }
    }
    // vertical: tmp → px
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                let mut s = 0u32;
                for k in 0..=2 * r {
                    let yy = (y + k).saturating_sub(r).min(h - 1);
                    s += tmp[(yy * w + x) * 3 + c] as u32;
                }
                px[(y * w + x) * 3 + c] = (s / n) as u8;
            }
        }
    }
}

/// One arm's pose as the renderer needs it.
#[derive(Debug, Clone, Copy)]
pub struct ArmView {
    /// End-effector position (m) in the robot base frame: x forward, y left, z up.
    pub pos: [f64; 3],
    /// Gripper closure in [0, 1] (1 = closed).
    pub closure: f64,
    /// Yaw of the gripper about z (rad), for the fingers' direction in the head view.
    pub yaw: f64,
}

/// Which robot camera to render.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RobotCamera {
    /// The fixed head (or exterior) camera.
    Head,
    /// The camera on arm 0 (left) or 1 (right).
    Wrist(usize),
}

/// A robot scene: backgrounds and colours fixed per episode.
#[derive(Debug, Clone)]
pub struct RobotScene {
    head_bg: Texture,
    wrist_bg: Texture,
    arm_colour: [[f32; 3]; 2],
    finger_colour: [f32; 3],
    /// The noise seed of the episode.
    pub seed: u64,
}

/// Projection of the head camera: base-frame metres → pixels (`w`, `h` the image size).
pub fn project_head(p: [f64; 3], w: usize, h: usize) -> [f32; 2] {
    let s = w.min(h) as f64 * 1.6;
    let u = w as f64 * 0.5 - p[1] * s;
    let v = h as f64 * 0.9 - (p[2] - 0.05) * s - (p[0] - 0.3) * s * 0.5;
    [u as f32, v as f32]
}

impl RobotScene {
    /// A scene for one episode.
    pub fn new(seed: u64, label: &str) -> RobotScene {
        let mut rng = Stream::new(seed, &format!("{label}/scene"));
        let head_bg = Texture::generate(&mut rng, 256, 192, Some(0.45));
        let wrist_bg = Texture::generate(&mut rng, 384, 384, None);
        let g = rng.range(150.0, 210.0) as f32;
        RobotScene {
            head_bg,
            wrist_bg,
            arm_colour: [[g, g, g * 1.05], [g * 0.9, g * 0.95, g]],
            finger_colour: [30.0, 30.0, 38.0],
            seed: rng.u64(),
        }
    }

    /// Renders `arms` (`None` for an arm the embodiment lacks) as seen by `camera` into `out`;
    /// `shift` moves the head camera's view (the abrupt-jump defect), in pixels.
    pub fn render(
        &self,
        camera: RobotCamera,
        arms: [Option<ArmView>; 2],
        shift: (i64, i64),
        out: &mut Canvas<'_>,
    ) {
        let (w, h) = (out.w, out.h);
        match camera {
            RobotCamera::Head => {
                self.head_bg.blit(shift.0, shift.1, out);
                for (k, arm) in arms.iter().enumerate() {
                    let Some(a) = arm else { continue };
                    let shoulder = [0.0, if k == 0 { 0.28 } else { -0.28 }, 0.55];
                    let mut sp = project_head(shoulder, w, h);
                    let mut ep = project_head(a.pos, w, h);
                    sp[0] -= shift.0 as f32;
                    sp[1] -= shift.1 as f32;
                    ep[0] -= shift.0 as f32;
                    ep[1] -= shift.1 as f32;
                    let r = w.min(h) as f32 * 0.045;
                    out.capsule(sp, ep, r, self.arm_colour[k]);
                    // fingers: along the gripper's direction, spread by the opening
                    let (dx, dy) = (-(a.yaw.sin()) as f32, (a.yaw.cos()) as f32);
                    let (nx, ny) = (-dy, dx);
                    let len = r * 2.2;
                    let spread = r * (0.35 + 1.2 * (1.0 - a.closure as f32));
                    for s in [-1.0f32, 1.0] {
                        let base = [ep[0] + nx * spread * s, ep[1] + ny * spread * s];
                        let tip = [base[0] + dx * len, base[1] + dy * len];
                        out.capsule(base, tip, r * 0.35, self.finger_colour);
                    }
                }
            }
            RobotCamera::Wrist(k) => {
                let a = arms[k].or(arms[1 - k]).unwrap_or(ArmView {
                    pos: [0.4, 0.0, 0.2],
                    closure: 0.0,
                    yaw: 0.0,
                });
                let s = 600.0;
                let ox = (-a.pos[1] * s) as i64 + shift.0;
                let oy = (-a.pos[0] * s + a.pos[2] * s * 0.3) as i64 + shift.1;
                self.wrist_bg.blit(ox, oy, out);
                let r = w.min(h) as f32 * 0.07;
                let spread = w as f32 * (0.06 + 0.22 * (1.0 - a.closure as f32));
                for sgn in [-1.0f32, 1.0] {
                    let x = w as f32 * 0.5 + sgn * spread;
                    out.capsule(
                        [x, h as f32 + r],
                        [x, h as f32 * 0.62],
                        r,
                        self.finger_colour,
                    );
                }
            }
        }
    }
}

/// The egocentric scene: a textured room and the two hands.
#[derive(Debug, Clone)]
pub struct EgoScene {
    room: Texture,
    skin: [f32; 3],
    /// The noise seed of the episode.
    pub seed: u64,
}

/// One hand as the egocentric renderer needs it: points in the camera frame (ARKit convention:
/// x right, y up, the camera looks down −z), metres.
#[derive(Debug, Clone)]
pub struct HandView {
    /// The wrist.
    pub wrist: [f64; 3],
    /// The finger joints.
    pub fingers: Vec<[f64; 3]>,
}

/// Pinhole projection of a camera-frame point (camera looks down −z) with intrinsics
/// `(fx, fy, cx, cy)`; `None` behind the camera.
pub fn project_pinhole(p: [f64; 3], k: [f64; 4]) -> Option<[f64; 2]> {
    if p[2] > -1e-3 {
        return None;
    }
    let z = -p[2];
    Some([k[2] + k[0] * p[0] / z, k[3] - k[1] * p[1] / z])
}

impl EgoScene {
    /// A scene for one episode.
    pub fn new(seed: u64, label: &str) -> EgoScene {
        let mut rng = Stream::new(seed, &format!("{label}/scene"));
        let room = Texture::generate(&mut rng, 640, 360, Some(0.6));
        let skin = [
            rng.range(170.0, 230.0) as f32,
            rng.range(120.0, 170.0) as f32,
            rng.range(90.0, 130.0) as f32,
        ];
        EgoScene {
            room,
            skin,
            seed: rng.u64(),
        }
    }

    /// Renders the view of a head turned by `(yaw, pitch)` rad, with `hands` (camera frame),
    /// intrinsics `k` for the `out` size, and an extra view `shift` in pixels.
    pub fn render(
        &self,
        yaw: f64,
        pitch: f64,
        hands: &[HandView],
        k: [f64; 4],
        shift: (i64, i64),
        out: &mut Canvas<'_>,
    ) {
        let ox = (yaw * k[0]) as i64 + shift.0;
        let oy = (-pitch * k[1]) as i64 + shift.1;
        self.room.blit(ox, oy, out);
        for hand in hands {
            let Some(w) = project_pinhole(hand.wrist, k) else {
                continue;
            };
            let z = -hand.wrist[2];
            let r = (0.035 * k[0] / z) as f32;
            for f in &hand.fingers {
                if let Some(p) = project_pinhole(*f, k) {
                    out.capsule(
                        [w[0] as f32, w[1] as f32],
                        [p[0] as f32, p[1] as f32],
                        r * 0.22,
                        [self.skin[0] * 0.92, self.skin[1] * 0.9, self.skin[2] * 0.9],
                    );
                }
            }
            out.disc([w[0] as f32, w[1] as f32], r, self.skin);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn luma_mean(px: &[u8]) -> f64 {
        px.iter().map(|&v| v as f64).sum::<f64>() / px.len() as f64
    }

    #[test]
    fn arm_moves_the_pixels_it_should() {
        let scene = RobotScene::new(1, "t");
        let (w, h) = (160, 120);
        let mut a = vec![0u8; w * h * 3];
        let mut b = vec![0u8; w * h * 3];
        let arm = |y: f64| ArmView {
            pos: [0.4, y, 0.2],
            closure: 0.5,
            yaw: 0.0,
        };
        scene.render(
            RobotCamera::Head,
            [None, Some(arm(-0.1))],
            (0, 0),
            &mut Canvas { w, h, px: &mut a },
        );
        scene.render(
            RobotCamera::Head,
            [None, Some(arm(-0.2))],
            (0, 0),
            &mut Canvas { w, h, px: &mut b },
        );
        // the end effector's pixel region differs, a far corner does not
        let at = |px: &[u8], p: [f32; 2]| {
            let i = (p[1] as usize * w + p[0] as usize) * 3;
            [px[i], px[i + 1], px[i + 2]]
        };
        let p1 = project_head([0.4, -0.1, 0.2], w, h);
        assert_ne!(at(&a, p1), at(&b, p1));
        assert_eq!(at(&a, [1.0, 1.0]), at(&b, [1.0, 1.0]));
    }

    #[test]
    fn exposure_noise_and_fill_are_pure_functions() {
        let mut a = vec![100u8; 300];
        let mut b = a.clone();
        expose(&mut a, 1.0, 3.0, 5, 9);
        expose(&mut b, 1.0, 3.0, 5, 9);
        assert_eq!(a, b);
        let mut c = vec![100u8; 300];
        expose(&mut c, 1.0, 3.0, 5, 10);
        assert_ne!(a, c);
        let mut d = vec![100u8; 300];
        expose(&mut d, 2.5, 0.0, 5, 10);
        assert!(luma_mean(&d) >= 250.0);
        fill(&mut d, [6, 6, 6], 2.0, 1, 1);
        assert!(luma_mean(&d) < 8.0);
    }

    #[test]
    fn blur_lowers_local_contrast() {
        let mut rng = Stream::new(2, "b");
        let t = Texture::generate(&mut rng, 64, 48, None);
        let mut px = vec![0u8; 64 * 48 * 3];
        t.blit(
            0,
            0,
            &mut Canvas {
                w: 64,
                h: 48,
                px: &mut px,
            },
        );
        let grad = |p: &[u8]| -> f64 {
            p.chunks(3)
                .zip(p.chunks(3).skip(1))
                .map(|(a, b)| (a[0] as f64 - b[0] as f64).abs())
                .sum()
        };
        let before = grad(&px);
        box_blur(&mut px, 64, 48, 2);
        assert!(grad(&px) < before * 0.5, "{} vs {before}", grad(&px));
    }

    #[test]
    fn pinhole_puts_the_optical_axis_at_the_principal_point() {
        let k = [100.0, 100.0, 64.0, 36.0];
        assert_eq!(project_pinhole([0.0, 0.0, -1.0], k), Some([64.0, 36.0]));
        assert_eq!(project_pinhole([0.0, 0.0, 1.0], k), None);
        let p = project_pinhole([0.1, 0.1, -0.5], k).unwrap();
        assert!(p[0] > 64.0 && p[1] < 36.0);
    }
}
