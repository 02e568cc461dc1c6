//! One master seed, many independent random streams.
//!
//! Every random draw in `wac` comes from a [`Rng`] made here from the run's master seed and a
//! named purpose (training resets, evaluation resets, noise, network initialisation, replay
//! sampling, ...). Streams do not overlap in practice and do not shift when another stream
//! draws more or fewer numbers, so one seed reproduces a run exactly.

use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

/// The generator used everywhere: fast, small, and serialisable into checkpoints.
pub type Rng = Xoshiro256PlusPlus;

/// SplitMix64 finaliser, used to spread seeds.
fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// FNV-1a hash of a purpose name, so that streams are named rather than numbered.
fn fnv1a(s: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in s.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01B3);
    }
    h
}

/// The random stream for `purpose` under master seed `seed`.
pub fn stream(seed: u64, purpose: &str) -> Rng {
    Rng::seed_from_u64(splitmix64(seed ^ splitmix64(fnv1a(purpose))))
}

/// A derived 64-bit seed for `purpose` (for example the seed of the i-th evaluation episode).
pub fn derive(seed: u64, purpose: &str, index: u64) -> u64 {
    splitmix64(splitmix64(seed ^ fnv1a(purpose)) ^ index)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngExt;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: Vec<u64> = (0..4).map(|_| stream(7, "noise").random()).collect();
        let mut s = stream(7, "noise");
        let b: Vec<u64> = (0..4).map(|_| s.random()).collect();
        let mut t = stream(7, "replay");
        let c: Vec<u64> = (0..4).map(|_| t.random()).collect();
        // `a` draws one number from four fresh streams, so all four are equal.
        assert!(a.iter().all(|x| *x == a[0]));
        assert_eq!(a[0], b[0]);
        assert_ne!(b, c);
        assert_ne!(derive(1, "eval", 0), derive(1, "eval", 1));
        assert_ne!(derive(1, "eval", 0), derive(2, "eval", 0));
    }
}
