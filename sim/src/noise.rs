//! Portable random numbers for the simulator.
//!
//! Every random stream is a `Pcg64Mcg` seeded from the simulation seed and a
//! fixed stream identifier ([`Stream`]), so each sensor has its own sequence:
//! changing the LiDAR configuration does not change the odometry noise, and
//! the same seed gives bit-identical numbers on every machine. Gaussian
//! samples come from [`planar::standard_normal`].

use rand::Rng;
use rand_pcg::Pcg64Mcg;

/// Identifiers of the independent random streams derived from one seed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u64)]
pub enum Stream {
    /// LiDAR range noise.
    LidarRange = 1,
    /// LiDAR dropouts (NaN returns).
    LidarDropout = 2,
    /// Wheel slip of the odometry.
    OdometrySlip = 3,
    /// Reserved for scenario-level randomness (later issues).
    Scenario = 4,
}

/// SplitMix64 finaliser: a bijective 64-bit mixer.
fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A seeded random source with uniform and Gaussian samplers.
#[derive(Clone, Debug)]
pub struct NoiseRng {
    rng: Pcg64Mcg,
}

impl NoiseRng {
    /// The stream `stream` derived from `seed`.
    pub fn new(seed: u64, stream: Stream) -> Self {
        Self::from_parts(seed, stream as u64)
    }

    /// A stream identified by an arbitrary number (for callers outside the
    /// simulator that need more streams than [`Stream`] lists).
    pub fn from_parts(seed: u64, stream: u64) -> Self {
        let hi = mix64(seed ^ mix64(stream));
        let lo = mix64(hi ^ stream.rotate_left(17) ^ 0x5851_F42D_4C95_7F2D);
        let state = ((hi as u128) << 64) | (lo as u128);
        Self {
            rng: Pcg64Mcg::new(state),
        }
    }

    /// Raw 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.rng.next_u64()
    }

    /// Uniform in [0, 1) with 53 random bits.
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// True with probability `p` (clamped to [0, 1]).
    #[inline]
    pub fn bernoulli(&mut self, p: f64) -> bool {
        self.uniform() < p
    }

    /// A standard normal sample (mean 0, variance 1; see
    /// [`planar::standard_normal`]).
    #[inline]
    pub fn standard_normal(&mut self) -> f64 {
        planar::standard_normal(|| self.rng.next_u64())
    }

    /// `n` standard normal samples: the same as `n` calls of
    /// [`NoiseRng::standard_normal`], drawn in one loop.
    pub fn standard_normals(&mut self, n: usize) -> Vec<f64> {
        let mut out = vec![0.0; n];
        self.rng = planar::standard_normals_into(&mut out, self.rng.clone(), |r| r.next_u64());
        out
    }

    /// A normal sample with mean 0 and standard deviation `sigma`.
    #[inline]
    pub fn gaussian(&mut self, sigma: f64) -> f64 {
        sigma * self.standard_normal()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_independent_and_reproducible() {
        let a: Vec<u64> = {
            let mut r = NoiseRng::new(1, Stream::LidarRange);
            (0..8).map(|_| r.next_u64()).collect()
        };
        let b: Vec<u64> = {
            let mut r = NoiseRng::new(1, Stream::LidarRange);
            (0..8).map(|_| r.next_u64()).collect()
        };
        let c: Vec<u64> = {
            let mut r = NoiseRng::new(1, Stream::OdometrySlip);
            (0..8).map(|_| r.next_u64()).collect()
        };
        let d: Vec<u64> = {
            let mut r = NoiseRng::new(2, Stream::LidarRange);
            (0..8).map(|_| r.next_u64()).collect()
        };
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_ne!(a, d);
    }

    #[test]
    fn uniform_range() {
        let mut r = NoiseRng::new(3, Stream::LidarDropout);
        let mut hits = 0;
        for _ in 0..100_000 {
            let u = r.uniform();
            assert!((0.0..1.0).contains(&u));
            if r.bernoulli(0.1) {
                hits += 1;
            }
        }
        assert!((hits as f64 / 100_000.0 - 0.1).abs() < 0.005);
    }
}
