//! Portable random numbers for the simulator.
//!
//! Every random stream is a `Pcg64Mcg` seeded from the simulation seed and a
//! fixed stream identifier ([`Stream`]), so each sensor has its own sequence:
//! changing the LiDAR configuration does not change the odometry noise, and
//! the same seed gives bit-identical numbers on every machine. Gaussian
//! samples use a ziggurat whose tables are built with `libm`, never the
//! platform maths library.

use rand::Rng;
use rand_pcg::Pcg64Mcg;
use std::sync::OnceLock;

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

    /// Uniform in (0, 1]: safe to take the logarithm of.
    #[inline]
    fn uniform_open0(&mut self) -> f64 {
        ((self.next_u64() >> 11) + 1) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// True with probability `p` (clamped to [0, 1]).
    #[inline]
    pub fn bernoulli(&mut self, p: f64) -> bool {
        self.uniform() < p
    }

    /// A standard normal sample (mean 0, variance 1).
    #[inline]
    pub fn standard_normal(&mut self) -> f64 {
        let t = tables();
        loop {
            let bits = self.next_u64();
            let i = (bits & 0xFF) as usize;
            // 52 bits for a signed uniform in (-1, 1).
            let u = ((bits >> 12) as f64 + 0.5) * (2.0 / (1u64 << 52) as f64) - 1.0;
            let x = u * t.x[i];
            if x.abs() < t.x[i + 1] {
                return x;
            }
            if i == 0 {
                return self.tail(u < 0.0);
            }
            let y = t.f[i + 1] + self.uniform() * (t.f[i] - t.f[i + 1]);
            if y < libm::exp(-0.5 * x * x) {
                return x;
            }
        }
    }

    /// A sample from the normal tail beyond `R` (Marsaglia's method).
    fn tail(&mut self, negative: bool) -> f64 {
        loop {
            let a = -libm::log(self.uniform_open0()) / ZIG_R;
            let b = -libm::log(self.uniform_open0());
            if 2.0 * b > a * a {
                let x = ZIG_R + a;
                return if negative { -x } else { x };
            }
        }
    }

    /// A normal sample with mean 0 and standard deviation `sigma`.
    #[inline]
    pub fn gaussian(&mut self, sigma: f64) -> f64 {
        sigma * self.standard_normal()
    }
}

/// Number of ziggurat layers.
const ZIG_N: usize = 256;
/// Start of the tail for 256 layers.
const ZIG_R: f64 = 3.654_152_885_361_009;
/// Area of each layer for 256 layers.
const ZIG_V: f64 = 0.004_928_673_233_99;

struct ZigTables {
    /// Layer right edges; `x[0]` is the virtual width of the base layer,
    /// `x[1] = R`, `x[N] = 0`.
    x: [f64; ZIG_N + 1],
    /// Unnormalised density exp(-x^2/2) at each `x[i]` (`f[0]` unused).
    f: [f64; ZIG_N + 1],
}

fn tables() -> &'static ZigTables {
    static TABLES: OnceLock<ZigTables> = OnceLock::new();
    TABLES.get_or_init(|| {
        let density = |x: f64| libm::exp(-0.5 * x * x);
        let mut x = [0.0; ZIG_N + 1];
        let mut f = [0.0; ZIG_N + 1];
        x[0] = ZIG_V / density(ZIG_R);
        x[1] = ZIG_R;
        for i in 1..ZIG_N {
            let fi = density(x[i]);
            let next = ZIG_V / x[i] + fi;
            x[i + 1] = if next >= 1.0 {
                0.0
            } else {
                libm::sqrt(-2.0 * libm::log(next))
            };
        }
        x[ZIG_N] = 0.0;
        for i in 0..=ZIG_N {
            f[i] = density(x[i]);
        }
        f[0] = density(x[1]);
        ZigTables { x, f }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ziggurat_layers_close_at_zero() {
        let t = tables();
        // The recursion must end near x = 0 (the top layer).
        assert!(t.x[ZIG_N - 1] < 0.3, "x[N-1] = {}", t.x[ZIG_N - 1]);
        for i in 1..ZIG_N {
            assert!(t.x[i] > t.x[i + 1]);
        }
    }

    #[test]
    fn normal_moments_and_quantiles() {
        let mut rng = NoiseRng::new(7, Stream::LidarRange);
        let n = 400_000;
        let (mut s1, mut s2, mut s4) = (0.0, 0.0, 0.0);
        let (mut within1, mut within2, mut beyond3) = (0usize, 0usize, 0usize);
        for _ in 0..n {
            let z = rng.standard_normal();
            s1 += z;
            s2 += z * z;
            s4 += z * z * z * z;
            if z.abs() < 1.0 {
                within1 += 1;
            }
            if z.abs() < 2.0 {
                within2 += 1;
            }
            if z.abs() > 3.0 {
                beyond3 += 1;
            }
        }
        let nf = n as f64;
        let mean = s1 / nf;
        let var = s2 / nf - mean * mean;
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.01, "var {var}");
        assert!((s4 / nf - 3.0).abs() < 0.06, "kurtosis {}", s4 / nf);
        // Reference values of the standard normal CDF.
        assert!((within1 as f64 / nf - 0.682_689).abs() < 0.004);
        assert!((within2 as f64 / nf - 0.954_500).abs() < 0.002);
        assert!((beyond3 as f64 / nf - 0.002_700).abs() < 0.0006);
    }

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
