//! A portable standard normal sampler: a 256-layer ziggurat (Marsaglia and
//! Tsang) whose tables are built with `libm`, never the platform maths
//! library, so a stream of random bits gives the same samples on every
//! machine. Most samples take one 64-bit draw, a table look-up and a
//! multiplication; about 1 % also need an `exp`, and the tail beyond 3.65
//! two logarithms.

use std::sync::OnceLock;

/// A standard normal sample (mean 0, variance 1) from the random bits that
/// `next_u64` draws (one draw for most samples).
#[inline]
pub fn standard_normal(mut next_u64: impl FnMut() -> u64) -> f64 {
    let t = tables();
    loop {
        let bits = next_u64();
        let i = (bits & 0xFF) as usize;
        // 52 bits for a signed uniform in (-1, 1).
        let u = ((bits >> 12) as f64 + 0.5) * (2.0 / (1u64 << 52) as f64) - 1.0;
        let x = u * t.x[i];
        if x.abs() < t.x[i + 1] {
            return x;
        }
        if i == 0 {
            return tail(u < 0.0, &mut next_u64);
        }
        let y = t.f[i + 1] + uniform(next_u64()) * (t.f[i] - t.f[i + 1]);
        if y < libm::exp(-0.5 * x * x) {
            return x;
        }
    }
}

/// Uniform in [0, 1) from the top 53 of `bits`.
#[inline]
fn uniform(bits: u64) -> f64 {
    (bits >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Uniform in (0, 1] from the top 53 of `bits`: safe to take the logarithm
/// of.
#[inline]
fn uniform_open0(bits: u64) -> f64 {
    ((bits >> 11) + 1) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A sample from the normal tail beyond `R` (Marsaglia's method).
fn tail(negative: bool, next_u64: &mut impl FnMut() -> u64) -> f64 {
    loop {
        let a = -libm::log(uniform_open0(next_u64())) / ZIG_R;
        let b = -libm::log(uniform_open0(next_u64()));
        if 2.0 * b > a * a {
            let x = ZIG_R + a;
            return if negative { -x } else { x };
        }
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
    use rand::Rng;
    use rand_pcg::Pcg64Mcg;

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
        let mut rng = Pcg64Mcg::new(7);
        let n = 400_000;
        let (mut s1, mut s2, mut s4) = (0.0, 0.0, 0.0);
        let (mut within1, mut within2, mut beyond3) = (0usize, 0usize, 0usize);
        for _ in 0..n {
            let z = standard_normal(|| rng.next_u64());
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
}
