//! Scalar and lane (SIMD-friendly) number types shared by the trainer and the
//! query kernel.
//!
//! Every fused multiply-add goes through `mul_add`, which is exactly rounded on
//! every platform, and no code relies on re-association, so a kernel compiled
//! with or without AVX2/FMA gives bit-identical results.

use std::fmt::Debug;
use std::ops::{Add, Div, Mul, Neg, Sub};

/// A real scalar: `f32` (training and inference) or `f64` (gradient checks).
pub trait Real:
    Copy
    + Send
    + Sync
    + Default
    + Debug
    + PartialOrd
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + 'static
{
    /// Converts from `f64` (rounding to nearest).
    fn from_f64(x: f64) -> Self;
    /// Converts to `f64` (exact).
    fn to_f64(self) -> f64;
    /// `self * a + b` with one rounding.
    fn fma(self, a: Self, b: Self) -> Self;
    /// Square root (IEEE, exactly rounded).
    fn sqrt(self) -> Self;
    /// Sine (libm).
    fn sin(self) -> Self;
    /// Cosine (libm).
    fn cos(self) -> Self;
    /// Exponential (libm).
    fn exp(self) -> Self;
    /// `ln(1 + x)` (libm).
    fn ln_1p(self) -> Self;
    /// Zero.
    fn zero() -> Self {
        Self::from_f64(0.0)
    }
}

impl Real for f32 {
    #[inline(always)]
    fn from_f64(x: f64) -> Self {
        x as f32
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self as f64
    }
    #[inline(always)]
    fn fma(self, a: Self, b: Self) -> Self {
        self.mul_add(a, b)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f32::sqrt(self)
    }
    #[inline(always)]
    fn sin(self) -> Self {
        libm::sinf(self)
    }
    #[inline(always)]
    fn cos(self) -> Self {
        libm::cosf(self)
    }
    #[inline(always)]
    fn exp(self) -> Self {
        libm::expf(self)
    }
    #[inline(always)]
    fn ln_1p(self) -> Self {
        libm::log1pf(self)
    }
}

impl Real for f64 {
    #[inline(always)]
    fn from_f64(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self
    }
    #[inline(always)]
    fn fma(self, a: Self, b: Self) -> Self {
        self.mul_add(a, b)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn sin(self) -> Self {
        libm::sin(self)
    }
    #[inline(always)]
    fn cos(self) -> Self {
        libm::cos(self)
    }
    #[inline(always)]
    fn exp(self) -> Self {
        libm::exp(self)
    }
    #[inline(always)]
    fn ln_1p(self) -> Self {
        libm::log1p(self)
    }
}

/// A fixed number of scalars processed together (structure of arrays).
pub trait Lane:
    Copy
    + Send
    + Sync
    + Debug
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + 'static
{
    /// Scalar type of one lane.
    type S: Real;
    /// Number of lanes.
    const N: usize;
    /// All lanes set to `s`.
    fn splat(s: Self::S) -> Self;
    /// Lane-wise `a * b + c`, one rounding.
    fn fma(a: Self, b: Self, c: Self) -> Self;
    /// Lane-wise `s * b + c` for a broadcast scalar weight `s`, one rounding.
    fn fma_s(s: Self::S, b: Self, c: Self) -> Self;
    /// Lane-wise `x > 0 ? x : 0` (NaN gives 0).
    fn relu(self) -> Self;
    /// Lane-wise `pre > 0 ? self : 0`.
    fn mask_pos(self, pre: Self) -> Self;
    /// Lane-wise square root.
    fn sqrt(self) -> Self;
    /// Lane `i`.
    fn get(&self, i: usize) -> Self::S;
    /// Sets lane `i`.
    fn set(&mut self, i: usize, s: Self::S);
    /// Sum of the lanes in a fixed order (lane 0 first), in f64.
    fn sum_f64(self) -> f64 {
        let mut acc = 0.0;
        for i in 0..Self::N {
            acc += self.get(i).to_f64();
        }
        acc
    }
}

impl Lane for f64 {
    type S = f64;
    const N: usize = 1;
    #[inline(always)]
    fn splat(s: f64) -> Self {
        s
    }
    #[inline(always)]
    fn fma(a: Self, b: Self, c: Self) -> Self {
        a.mul_add(b, c)
    }
    #[inline(always)]
    fn fma_s(s: f64, b: Self, c: Self) -> Self {
        s.mul_add(b, c)
    }
    #[inline(always)]
    fn relu(self) -> Self {
        if self > 0.0 { self } else { 0.0 }
    }
    #[inline(always)]
    fn mask_pos(self, pre: Self) -> Self {
        if pre > 0.0 { self } else { 0.0 }
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn get(&self, _i: usize) -> f64 {
        *self
    }
    #[inline(always)]
    fn set(&mut self, _i: usize, s: f64) {
        *self = s;
    }
}

/// `L` f32 lanes. Operations are plain loops the compiler turns into vector
/// instructions (AVX2/FMA when the caller is compiled for them).
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(32))]
pub struct F32s<const L: usize>(pub [f32; L]);

impl<const L: usize> Default for F32s<L> {
    /// Every lane `+0.0`.
    #[inline(always)]
    fn default() -> Self {
        F32s([0.0; L])
    }
}

macro_rules! lanewise_binop {
    ($tr:ident, $f:ident, $op:tt) => {
        impl<const L: usize> $tr for F32s<L> {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: Self) -> Self {
                let mut r = [0.0f32; L];
                for i in 0..L {
                    r[i] = self.0[i] $op o.0[i];
                }
                F32s(r)
            }
        }
    };
}
lanewise_binop!(Add, add, +);
lanewise_binop!(Sub, sub, -);
lanewise_binop!(Mul, mul, *);
lanewise_binop!(Div, div, /);

impl<const L: usize> Lane for F32s<L> {
    type S = f32;
    const N: usize = L;
    #[inline(always)]
    fn splat(s: f32) -> Self {
        F32s([s; L])
    }
    #[inline(always)]
    fn fma(a: Self, b: Self, c: Self) -> Self {
        let mut r = [0.0f32; L];
        for i in 0..L {
            r[i] = a.0[i].mul_add(b.0[i], c.0[i]);
        }
        F32s(r)
    }
    #[inline(always)]
    fn fma_s(s: f32, b: Self, c: Self) -> Self {
        let mut r = [0.0f32; L];
        for i in 0..L {
            r[i] = s.mul_add(b.0[i], c.0[i]);
        }
        F32s(r)
    }
    #[inline(always)]
    fn relu(self) -> Self {
        // A bit mask rather than a select: the same results (+0.0 for a
        // negative, zero or NaN input), and in the training kernel LLVM
        // turns the select into partly scalar code.
        let mut r = [0.0f32; L];
        for i in 0..L {
            let keep = if self.0[i] > 0.0 { u32::MAX } else { 0 };
            r[i] = f32::from_bits(self.0[i].to_bits() & keep);
        }
        F32s(r)
    }
    #[inline(always)]
    fn mask_pos(self, pre: Self) -> Self {
        // A bit mask, as in `relu`.
        let mut r = [0.0f32; L];
        for i in 0..L {
            let keep = if pre.0[i] > 0.0 { u32::MAX } else { 0 };
            r[i] = f32::from_bits(self.0[i].to_bits() & keep);
        }
        F32s(r)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        let mut r = [0.0f32; L];
        for i in 0..L {
            r[i] = self.0[i].sqrt();
        }
        F32s(r)
    }
    #[inline(always)]
    fn get(&self, i: usize) -> f32 {
        self.0[i]
    }
    #[inline(always)]
    fn set(&mut self, i: usize, s: f32) {
        self.0[i] = s;
    }
}

/// Instruction-set levels of the dispatched kernels, as the values of their
/// `const ISA: u8` parameter (see [`simd_dispatch`]). Ordered: each level has
/// every feature of the one below.
pub mod isa {
    /// Portable code.
    pub const PORTABLE: u8 = 0;
    /// x86-64 AVX2 + FMA.
    pub const AVX2: u8 = 1;
    /// x86-64 AVX-512 (F, VL, BW, DQ) + AVX2 + FMA.
    pub const AVX512: u8 = 2;
}

/// Defines `$name`, which runs the `#[inline(always)]` function `$inner`
/// compiled for AVX2 + FMA when the CPU has them (runtime detection, see
/// [`simd_level`]) and as portable code otherwise. Every build gives
/// bit-identical results: only exactly rounded operations are used, in the
/// same order.
///
/// Two forms:
/// - `=> inner` (or `=> inner::<T>` for a generic `inner`): both builds
///   call the same `inner`;
/// - `=> inner::<ISA>` for an `inner<const ISA: u8>`: each build calls
///   `inner` with a level of [`isa`], so that it may pick a lane layout or
///   use x86-64 intrinsics such as prefetches. On an AVX-512 CPU the AVX2
///   build gets `ISA = AVX512`: `inner` then runs its hot part in functions
///   compiled for AVX-512 (the rest of the code gains nothing from it, and
///   LLVM's AVX-512 code for scalar loops is slower).
///
/// Attributes (doc comments) before `fn` are kept on `$name`.
macro_rules! simd_dispatch {
    ($(#[$m:meta])* fn $name:ident ($($a:ident : $t:ty),* $(,)?) -> $r:ty => $inner:ident::<ISA>) => {
        $(#[$m])*
        fn $name($($a: $t),*) -> $r {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2,fma")]
                fn avx2<const ISA: u8>($($a: $t),*) -> $r {
                    $inner::<ISA>($($a),*)
                }
                match $crate::lane::simd_level() {
                    // SAFETY: AVX-512 (with AVX2 and FMA) was detected at runtime.
                    $crate::lane::SimdLevel::Avx512 => {
                        return unsafe { avx2::<{ $crate::lane::isa::AVX512 }>($($a),*) };
                    }
                    // SAFETY: AVX2 and FMA were detected at runtime.
                    $crate::lane::SimdLevel::Avx2Fma => {
                        return unsafe { avx2::<{ $crate::lane::isa::AVX2 }>($($a),*) };
                    }
                    $crate::lane::SimdLevel::Portable => {}
                }
            }
            $inner::<{ $crate::lane::isa::PORTABLE }>($($a),*)
        }
    };
    ($(#[$m:meta])* fn $name:ident $(<$($g:ident : $b:path),*>)? ($($a:ident : $t:ty),* $(,)?) -> $r:ty => $inner:path) => {
        $(#[$m])*
        fn $name $(<$($g: $b),*>)? ($($a: $t),*) -> $r {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2,fma")]
                fn avx2 $(<$($g: $b),*>)? ($($a: $t),*) -> $r {
                    $inner($($a),*)
                }
                if $crate::lane::simd_level() >= $crate::lane::SimdLevel::Avx2Fma {
                    // SAFETY: AVX2 and FMA were detected at runtime.
                    return unsafe { avx2 $(::<$($g),*>)? ($($a),*) };
                }
            }
            $inner($($a),*)
        }
    };
}
pub(crate) use simd_dispatch;

/// Instruction set used by the batched kernels, from the least to the most
/// capable.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum SimdLevel {
    /// Portable code (on x86-64 without FMA, `mul_add` is a slow but exact
    /// software routine).
    Portable,
    /// x86-64 AVX2 + FMA.
    Avx2Fma,
    /// x86-64 AVX-512 F, VL, BW and DQ (with AVX2 + FMA).
    Avx512,
}

/// The highest level the kernels may use (`SimdLevel as u8`).
static LEVEL_CAP: std::sync::atomic::AtomicU8 = std::sync::atomic::AtomicU8::new(u8::MAX);

/// Caps the instruction set of the kernels at `level` (`None`: no cap). Used
/// by tests to compare every path bit for bit, and by the bench to time
/// each. Affects the whole process.
pub fn cap_simd_level(level: Option<SimdLevel>) {
    let cap = level.map_or(u8::MAX, |l| l as u8);
    LEVEL_CAP.store(cap, std::sync::atomic::Ordering::SeqCst);
}

/// The best level this CPU supports, ignoring any cap (detected once).
pub fn detected_simd_level() -> SimdLevel {
    static DETECTED: std::sync::OnceLock<SimdLevel> = std::sync::OnceLock::new();
    *DETECTED.get_or_init(detect)
}

fn detect() -> SimdLevel {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::is_x86_feature_detected as has;
        let avx2 = has!("avx2") && has!("fma");
        if avx2 && has!("avx512f") && has!("avx512vl") && has!("avx512bw") && has!("avx512dq") {
            return SimdLevel::Avx512;
        }
        if avx2 {
            return SimdLevel::Avx2Fma;
        }
    }
    SimdLevel::Portable
}

/// The instruction set the batched kernels use on this CPU: the detected
/// level, lowered to the cap of [`cap_simd_level`].
pub fn simd_level() -> SimdLevel {
    let cap = LEVEL_CAP.load(std::sync::atomic::Ordering::Relaxed);
    let best = detected_simd_level();
    if (best as u8) <= cap {
        return best;
    }
    match cap {
        0 => SimdLevel::Portable,
        1 => SimdLevel::Avx2Fma,
        _ => SimdLevel::Avx512,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Inputs of every class: signed zeros, subnormals, normals,
    /// infinities and NaNs.
    const CLASSES: [f32; 12] = [
        0.0,
        -0.0,
        1.0e-40,
        -1.0e-40,
        1.5,
        -1.5,
        f32::MAX,
        f32::MIN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::NAN,
        -f32::NAN,
    ];

    #[test]
    fn relu_and_mask_pos_give_the_selects_bits() {
        let select = |pre: f32, x: f32| if pre > 0.0 { x } else { 0.0 };
        for &a in &CLASSES {
            let r = F32s::<8>::splat(a).relu();
            assert_eq!(r.0[3].to_bits(), select(a, a).to_bits(), "relu({a})");
            for &pre in &CLASSES {
                let m = F32s::<8>::splat(a).mask_pos(F32s::splat(pre));
                let want = select(pre, a).to_bits();
                assert_eq!(m.0[5].to_bits(), want, "mask_pos({a}, {pre})");
            }
        }
    }
}
