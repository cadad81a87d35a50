//! Seeded bijections on `[0, n)` that hold no table: a four-round alternating Feistel network on
//! `Z_b × Z_{2^h}` with `2^h·b` the smallest such product covering `n` (`h` about half the bit
//! width of `n`), restricted to `[0, n)` by cycle-walking.
//!
//! The epoch order uses one per shard to visit the shard's windows in a seeded order: the i-th
//! window read from a shard is `Feistel::new(n, key).apply(i)`, computed in O(1) time and with
//! 48 bytes of state, whatever `n` is.
//!
//! `x = l·2^h + r` is split into `l ∈ Z_b` and `r ∈ Z_{2^h}`; rounds alternate
//! `l ← (l + F(r)) mod b` and `r ← r ⊕ G(l)`, each a bijection, so the network permutes
//! `[0, 2^h·b)`. Because `2^h·b − n < 2^h ≈ √n`, a cycle-walk step (re-applying the network while
//! the image is `≥ n`) is needed for fewer than one input in `√n`: unlike a network on the covering
//! power of two (up to 2× the domain, a mispredicted branch on a third of the inputs) this costs
//! almost nothing, and it needs no division. The round functions are a keyed
//! multiply–xorshift–multiply mix (no external RNG), reduced to the half's range by a
//! multiply-high. This is a shuffle for statistical quality, not a cipher.

/// Rounds of the network: two of each kind. Four rounds of a good mix make a pseudo-random
/// permutation (Luby–Rackoff); fewer leave visible structure between nearby inputs.
const ROUNDS: usize = 4;

/// The splitmix64 finaliser: a bijective 64-bit mix whose every output bit depends on every input
/// bit.
pub(crate) fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Mixes two words into one (a keyed hash of `b` under `a`); used to derive every sub-key and
/// every phase of the epoch order from its master key.
pub(crate) fn mix2(a: u64, b: u64) -> u64 {
    mix64(a ^ mix64(b.wrapping_add(0x9e37_79b9_7f4a_7c15)))
}

/// A seeded permutation of `[0, n)`: `apply` maps each `i < n` to a distinct value `< n`.
///
/// The same `(n, key)` always gives the same permutation; different keys give unrelated ones.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Feistel {
    n: u64,
    /// Bits of the low half `r`.
    h: u32,
    /// Range of the high half `l`: `b = ⌈n / 2^h⌉`.
    b: u64,
    keys: [u64; ROUNDS],
}

impl Feistel {
    /// The permutation of `[0, n)` selected by `key`. `n` may be 0 (then nothing may be applied)
    /// and must be at most 2^62.
    pub fn new(n: u64, key: u64) -> Self {
        assert!(n <= 1 << 62, "feistel domain too large: {n}");
        let bits = if n <= 1 {
            0
        } else {
            64 - (n - 1).leading_zeros()
        };
        let h = bits / 2;
        let mut keys = [0u64; ROUNDS];
        for (r, k) in keys.iter_mut().enumerate() {
            *k = mix2(key, r as u64);
        }
        Self {
            n,
            h,
            b: n.div_ceil(1 << h).max(1),
            keys,
        }
    }

    /// The size of the domain.
    pub fn len(&self) -> u64 {
        self.n
    }

    /// Whether the domain is empty.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The image of `i` under the permutation; `i` must be below [`Feistel::len`] (checked in
    /// debug builds; in release an out-of-domain `i` gives an unspecified value, possibly
    /// out of range, or loops if the domain is empty).
    #[inline]
    pub fn apply(&self, i: u64) -> u64 {
        debug_assert!(i < self.n, "feistel input {i} outside [0, {})", self.n);
        let mut x = i;
        loop {
            x = self.network(x);
            if x < self.n {
                return x;
            }
        }
    }

    /// One pass of the network: a bijection on `[0, 2^h·b)`.
    #[inline]
    fn network(&self, x: u64) -> u64 {
        let (h, b) = (self.h, self.b);
        let (mut l, mut r) = (x >> h, x & ((1u64 << h) - 1));
        for k in self.keys.chunks_exact(2) {
            // l ← (l + F(r)) mod b, with F(r) reduced into [0, b) by a multiply-high.
            let f = ((u128::from(mix_round(r, k[0])) * u128::from(b)) >> 64) as u64;
            let s = l + f;
            l = if s >= b { s - b } else { s };
            // r ← r ⊕ G(l), G(l) the top h bits of the mix (0 when h = 0).
            r ^= ((u128::from(mix_round(l, k[1])) << h) >> 64) as u64;
        }
        (l << h) | r
    }
}

/// The round mix: keyed multiply–xorshift–multiply; its high bits are the well-mixed ones.
#[inline(always)]
fn mix_round(x: u64, key: u64) -> u64 {
    let z = (x ^ key).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    (z ^ (z >> 32)).wrapping_mul(0xd6e8_feb8_6659_fd93)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn image(n: u64, key: u64) -> Vec<u64> {
        let f = Feistel::new(n, key);
        (0..n).map(|i| f.apply(i)).collect()
    }

    proptest! {
        #[test]
        fn is_a_bijection(n in 0u64..3000, key in any::<u64>()) {
            let mut seen = vec![false; n as usize];
            for v in image(n, key) {
                prop_assert!(v < n, "{v} outside [0, {n})");
                prop_assert!(!seen[v as usize], "{v} hit twice");
                seen[v as usize] = true;
            }
        }
    }

    #[test]
    fn every_power_of_two_boundary_is_a_bijection() {
        for bits in 0..14u32 {
            for n in [(1u64 << bits).saturating_sub(1), 1 << bits, (1 << bits) + 1] {
                let mut v = image(n, 0xfeed ^ n);
                v.sort_unstable();
                assert_eq!(v, (0..n).collect::<Vec<_>>(), "n = {n}");
            }
        }
    }

    #[test]
    fn keys_select_different_permutations_that_look_shuffled() {
        let a = image(1000, 1);
        let b = image(1000, 2);
        assert_ne!(a, b);
        // Not close to the identity: few fixed points, and successive inputs land far apart.
        let fixed = a
            .iter()
            .enumerate()
            .filter(|(i, v)| *i as u64 == **v)
            .count();
        assert!(fixed < 10, "{fixed} fixed points");
        let near = a.windows(2).filter(|w| w[0].abs_diff(w[1]) <= 10).count();
        // A uniform permutation has P(|Δ| ≤ 10) ≈ 2%; allow 3× that.
        assert!(
            near < 60,
            "{near} of 999 successive images within 10 of each other"
        );
    }
}
