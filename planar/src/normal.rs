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
pub fn standard_normal(next_u64: impl FnMut() -> u64) -> f64 {
    sample(tables(), next_u64)
}

/// Fills `out` with standard normal samples from the generator whose state
/// is `state` and whose step is `next_u64`, and returns the final state:
/// the same samples, from the same draws, as one call of [`standard_normal`]
/// per entry. The tables are looked up once and the state is a local, so a
/// long fill runs in registers.
pub fn standard_normals_into<S>(
    out: &mut [f64],
    mut state: S,
    mut next_u64: impl FnMut(&mut S) -> u64,
) -> S {
    let t = tables();
    for x in out {
        *x = sample(t, || next_u64(&mut state));
    }
    state
}

/// One sample. Every draw happens here, inline, so that the caller's
/// generator can stay in registers; the rare tests (about 1 % of the
/// samples) are out of line.
#[inline(always)]
fn sample(t: &ZigTables, mut next_u64: impl FnMut() -> u64) -> f64 {
    loop {
        let (i, u, x) = layer_point(t, next_u64());
        if x.abs() < t.x[i + 1] {
            return x;
        }
        if i == 0 {
            loop {
                if let Some(x) = tail_point(u < 0.0, next_u64(), next_u64()) {
                    return x;
                }
            }
        }
        if wedge_accepts(t, i, x, next_u64()) {
            return x;
        }
    }
}

/// The layer `i` of the draw `bits`, a signed uniform `u` in (-1, 1) from 52
/// of its bits, and the candidate `x = u * x[i]`.
#[inline(always)]
fn layer_point(t: &ZigTables, bits: u64) -> (usize, f64, f64) {
    let i = (bits & 0xFF) as usize;
    let u = ((bits >> 12) as f64 + 0.5) * (2.0 / (1u64 << 52) as f64) - 1.0;
    (i, u, u * t.x[i])
}

/// True if the candidate `x` of layer `i > 0`, outside the layer's
/// rectangle below the next one, lies under the density (the draw `bits`
/// gives its height).
#[cold]
#[inline(never)]
fn wedge_accepts(t: &ZigTables, i: usize, x: f64, bits: u64) -> bool {
    let y = t.f[i + 1] + uniform(bits) * (t.f[i] - t.f[i + 1]);
    y < libm::exp(-0.5 * x * x)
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

/// A sample from the normal tail beyond `R` (Marsaglia's method) from the
/// draws `a` and `b`, or `None` if they are rejected (draw two more).
#[cold]
#[inline(never)]
fn tail_point(negative: bool, a: u64, b: u64) -> Option<f64> {
    let a = -libm::log(uniform_open0(a)) / ZIG_R;
    let b = -libm::log(uniform_open0(b));
    (2.0 * b > a * a).then(|| {
        let x = ZIG_R + a;
        if negative { -x } else { x }
    })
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

    /// The ziggurat written plainly, in one loop: the reference.
    fn reference_normal(next_u64: &mut dyn FnMut() -> u64) -> f64 {
        let t = tables();
        loop {
            let bits = next_u64();
            let i = (bits & 0xFF) as usize;
            let u = ((bits >> 12) as f64 + 0.5) * (2.0 / (1u64 << 52) as f64) - 1.0;
            let x = u * t.x[i];
            if x.abs() < t.x[i + 1] {
                return x;
            }
            if i == 0 {
                loop {
                    let a = -libm::log(uniform_open0(next_u64())) / ZIG_R;
                    let b = -libm::log(uniform_open0(next_u64()));
                    if 2.0 * b > a * a {
                        return if u < 0.0 { -(ZIG_R + a) } else { ZIG_R + a };
                    }
                }
            }
            let y = t.f[i + 1] + uniform(next_u64()) * (t.f[i] - t.f[i + 1]);
            if y < libm::exp(-0.5 * x * x) {
                return x;
            }
        }
    }

    /// Draws `n` samples with `draw` from a counted generator: the samples'
    /// bits and the number of draws.
    fn counted(
        n: usize,
        draw: impl Fn(usize, &mut dyn FnMut() -> u64) -> Vec<f64>,
    ) -> (Vec<u64>, usize) {
        let mut rng = Pcg64Mcg::new(11);
        let mut draws = 0usize;
        let mut next = || {
            draws += 1;
            rng.next_u64()
        };
        let v = draw(n, &mut next);
        (v.iter().map(|x| x.to_bits()).collect(), draws)
    }

    /// Single calls and the batch give the reference's samples from the
    /// same draws (counted, so a sampler that drew differently would fail).
    #[test]
    fn single_and_batch_samples_equal_the_reference() {
        let n = 400_000;
        let reference = counted(n, |n, next| {
            (0..n).map(|_| reference_normal(next)).collect()
        });
        let single = counted(n, |n, next| {
            (0..n).map(|_| standard_normal(&mut *next)).collect()
        });
        let batch = {
            let mut v = vec![0.0; n];
            let state = (Pcg64Mcg::new(11), 0usize);
            let (_, draws) = standard_normals_into(&mut v, state, |(rng, draws)| {
                *draws += 1;
                rng.next_u64()
            });
            (v.iter().map(|x| x.to_bits()).collect::<Vec<_>>(), draws)
        };
        assert_eq!(reference.0.len(), n);
        assert!(
            reference == single,
            "single calls differ from the reference"
        );
        assert!(reference == batch, "the batch differs from the reference");
        // Rejections happened, and the tail was reached, so every path ran.
        assert!(reference.1 > n + n / 200, "{} draws", reference.1);
        let tail = reference
            .0
            .iter()
            .filter(|&&b| f64::from_bits(b).abs() > ZIG_R)
            .count();
        assert!(tail > 10, "{tail} tail samples");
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
