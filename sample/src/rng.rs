//! Seeded randomness: one independent stream per labelled purpose, so that what one episode draws
//! never depends on what another drew or on the order threads run in.

use rand_core::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

/// A seeded random stream (PCG-64 MCG, whose output sequence is fixed by its specification).
pub struct Stream(Pcg64Mcg);

impl Stream {
    /// The stream for `label` under `seed` (e.g. `("agibot/327/685001", "trajectory")`).
    pub fn new(seed: u64, label: &str) -> Stream {
        let mut h = blake3::Hasher::new();
        h.update(&seed.to_le_bytes());
        h.update(label.as_bytes());
        let digest = h.finalize();
        let mut s = [0u8; 16];
        s.copy_from_slice(&digest.as_bytes()[..16]);
        Stream(Pcg64Mcg::from_seed(s))
    }

    /// A uniform `u64`.
    pub fn u64(&mut self) -> u64 {
        self.0.next_u64()
    }

    /// Uniform in `[0, 1)`.
    pub fn unit(&mut self) -> f64 {
        (self.0.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `[lo, hi)`.
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    /// Uniform integer in `[lo, hi)`.
    pub fn int(&mut self, lo: u64, hi: u64) -> u64 {
        debug_assert!(hi > lo);
        lo + self.u64() % (hi - lo)
    }

    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.unit().max(1e-300);
        let u2 = self.unit();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// A stateless hash of `(a, b, c, d)` to `[0, 1)`: per-pixel sensor noise without a stream.
pub fn hash01(a: u64, b: u64, c: u64, d: u64) -> f32 {
    let mut x = a
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(b.wrapping_mul(0xC2B2_AE3D_27D4_EB4F))
        .wrapping_add(c.wrapping_mul(0x1656_67B1_9E37_79F9))
        .wrapping_add(d.wrapping_mul(0x27D4_EB2F_1656_67C5));
    x ^= x >> 33;
    x = x.wrapping_mul(0xFF51_AFD7_ED55_8CCD);
    x ^= x >> 33;
    x = x.wrapping_mul(0xC4CE_B9FE_1A85_EC53);
    x ^= x >> 33;
    (x >> 40) as f32 * (1.0 / (1u64 << 24) as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_reproducible_and_independent() {
        let a: Vec<u64> = (0..4).map(|_| Stream::new(1, "x").u64()).collect();
        assert!(a.windows(2).all(|w| w[0] == w[1]));
        assert_ne!(Stream::new(1, "x").u64(), Stream::new(1, "y").u64());
        assert_ne!(Stream::new(1, "x").u64(), Stream::new(2, "x").u64());
        let mut s = Stream::new(3, "n");
        let xs: Vec<f64> = (0..20_000).map(|_| s.normal()).collect();
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64;
        assert!(
            mean.abs() < 0.03 && (var - 1.0).abs() < 0.05,
            "{mean} {var}"
        );
        let u = hash01(1, 2, 3, 4);
        assert!((0.0..1.0).contains(&u));
        assert_eq!(u, hash01(1, 2, 3, 4));
    }
}
