//! Portable random draws. The filter uses one seeded `Pcg64Mcg` stream and
//! derives per-chunk streams from it; every transform uses `libm` or tables
//! built with it, so a seed gives the same numbers on every machine and with
//! any thread count.

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

/// The random number generator used throughout the filter.
pub type McRng = Pcg64Mcg;

/// Number of particles per parallel chunk. It is a constant (not derived from
/// the thread count), so chunk-local random streams and results do not depend
/// on how many threads run them.
pub const CHUNK: usize = 2048;

/// A generator seeded from a `u64`.
pub fn rng_from_seed(seed: u64) -> McRng {
    McRng::seed_from_u64(seed)
}

/// Derives an independent generator for chunk `index` from a base value drawn
/// from the master stream.
pub fn chunk_rng(base: u64, index: usize) -> McRng {
    McRng::seed_from_u64(splitmix64(base ^ splitmix64(index as u64 + 0x9E37_79B9)))
}

fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Uniform draw in [0, 1) with 53 random bits.
pub fn uniform(rng: &mut McRng) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / 9_007_199_254_740_992.0)
}

/// Uniform draw in [lo, hi).
pub fn uniform_in(rng: &mut McRng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * uniform(rng)
}

/// Standard normal draw (the portable ziggurat of
/// [`planar::standard_normal`]: one draw of `rng` for most samples).
#[inline]
pub fn gaussian(rng: &mut McRng) -> f64 {
    planar::standard_normal(|| rng.next_u64())
}

/// Fills `out` with standard normal draws: the same as one [`gaussian`]
/// call per entry, in order, with the generator in registers (see
/// [`planar::standard_normals_into`]).
pub fn gaussians(rng: &mut McRng, out: &mut [f64]) {
    *rng = planar::standard_normals_into(out, rng.clone(), |r| r.next_u64());
}

/// Uniform integer in [0, n) for n > 0 (multiply-shift; the bias is below
/// 2^-32 for any n that fits a particle set).
pub fn index_below(rng: &mut McRng, n: usize) -> usize {
    debug_assert!(n > 0);
    let r = rng.next_u64() as u128;
    ((r * n as u128) >> 64) as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A filled slice holds the draws of one `gaussian` call per entry, and
    /// leaves the generator where those calls would.
    #[test]
    fn filled_gaussians_equal_single_draws() {
        let mut one = chunk_rng(3, 5);
        let mut many = one.clone();
        let single: Vec<f64> = (0..10_000).map(|_| gaussian(&mut one)).collect();
        let mut filled = vec![0.0; 10_000];
        gaussians(&mut many, &mut filled);
        assert!(
            single
                .iter()
                .zip(&filled)
                .all(|(a, b)| a.to_bits() == b.to_bits())
        );
        assert_eq!(one.next_u64(), many.next_u64());
    }
}
