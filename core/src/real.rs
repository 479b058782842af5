//! The scalar type of the reference implementations: f32 or f64, with libm for the functions,
//! so results do not depend on std being linked.

use core::fmt::Debug;
use core::ops::{Add, Div, Mul, Neg, Sub};

/// A real number the reference stages are generic over (f32 as the fast path's oracle, f64 as
/// the most accurate setting the benches measure error against).
pub trait Real:
    Copy
    + Debug
    + PartialOrd
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + 'static
{
    /// 0.
    const ZERO: Self;
    /// 1.
    const ONE: Self;
    /// +∞ (the empty depth-map value, METHOD §1).
    const INFINITY: Self;
    /// Exact conversion from f32.
    fn from_f32(v: f32) -> Self;
    /// Conversion from f64 (rounded for f32).
    fn from_f64(v: f64) -> Self;
    /// Conversion to f32 (rounded for f64).
    fn to_f32(self) -> f32;
    /// Conversion to f64 (exact).
    fn to_f64(self) -> f64;
    /// Conversion from a node index.
    fn from_usize(v: usize) -> Self;
    /// Square root (libm).
    fn sqrt(self) -> Self;
    /// Largest integer ≤ self (libm).
    fn floor(self) -> Self;
    /// Smallest integer ≥ self (libm).
    fn ceil(self) -> Self;
    /// Neither infinite nor NaN.
    fn is_finite(self) -> bool;
    /// Saturating conversion to i64 (NaN gives 0).
    fn to_i64(self) -> i64;
    /// `self.floor().to_i64()`, exactly, without a libm call.
    #[inline]
    fn floor_i64(self) -> i64 {
        let t = self.to_i64();
        if Self::from_i64(t) > self { t.saturating_sub(1) } else { t }
    }
    /// `self.ceil().to_i64()`, exactly, without a libm call.
    #[inline]
    fn ceil_i64(self) -> i64 {
        let t = self.to_i64();
        if Self::from_i64(t) < self { t.saturating_add(1) } else { t }
    }
    /// Conversion from i64 (rounded).
    fn from_i64(v: i64) -> Self;
}

macro_rules! impl_real {
    ($t:ty, $sqrt:path, $floor:path, $ceil:path) => {
        impl Real for $t {
            const ZERO: Self = 0.0;
            const ONE: Self = 1.0;
            const INFINITY: Self = <$t>::INFINITY;
            #[inline]
            fn from_f32(v: f32) -> Self {
                v as $t
            }
            #[inline]
            fn from_f64(v: f64) -> Self {
                v as $t
            }
            #[inline]
            fn to_f32(self) -> f32 {
                self as f32
            }
            #[inline]
            fn to_f64(self) -> f64 {
                self as f64
            }
            #[inline]
            fn from_usize(v: usize) -> Self {
                v as $t
            }
            #[inline]
            fn sqrt(self) -> Self {
                $sqrt(self)
            }
            #[inline]
            fn floor(self) -> Self {
                $floor(self)
            }
            #[inline]
            fn ceil(self) -> Self {
                $ceil(self)
            }
            #[inline]
            fn is_finite(self) -> bool {
                <$t>::is_finite(self)
            }
            #[inline]
            fn to_i64(self) -> i64 {
                self as i64
            }
            #[inline]
            fn from_i64(v: i64) -> Self {
                v as $t
            }
        }
    };
}

impl_real!(f32, sqrt_f32, libm::floorf, libm::ceilf);
impl_real!(f64, sqrt_f64, libm::floor, libm::ceil);

/// Correctly rounded √x (IEEE 754, like `libm::sqrtf`), through a one-lane `wide` vector so
/// that under AVX it is a VEX-encoded `vsqrtps`. `libm::sqrtf` is an inline-asm legacy-SSE
/// `sqrtss`, and a legacy-SSE instruction after 256-bit code (whose upper halves the compiler
/// cannot clean up around inline asm) pays the SSE/AVX transition penalty: in the x86-64-v3
/// build it made the grid sampler 3.5× slower.
#[inline(always)]
pub(crate) fn sqrt_f32(x: f32) -> f32 {
    wide::f32x4::splat(x).sqrt().as_array()[0]
}

/// Correctly rounded √x; see [`sqrt_f32`].
#[inline(always)]
pub(crate) fn sqrt_f64(x: f64) -> f64 {
    wide::f64x2::splat(x).sqrt().as_array()[0]
}

#[cfg(test)]
mod tests {
    use super::{Real, sqrt_f32, sqrt_f64};

    /// The vector square roots are libm's, bit for bit: edge values and every 2¹²-th f32 bit
    /// pattern (both correctly rounded, so any difference is a bug in the lane route).
    #[test]
    fn vector_square_roots_equal_libm() {
        let same32 = |x: f32| {
            let (a, b) = (sqrt_f32(x), libm::sqrtf(x));
            assert!(a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()), "√{x:e}");
        };
        let same64 = |x: f64| {
            let (a, b) = (sqrt_f64(x), libm::sqrt(x));
            assert!(a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()), "√{x:e}");
        };
        for x in [0.0f32, -0.0, 1e-45, 1e-40, 1.0, 2.0, 3.0, f32::MAX, f32::INFINITY, -1.0] {
            same32(x);
            same64(x as f64);
            same64(x as f64 * 1e200);
        }
        same32(f32::NAN);
        for bits in (0..=u32::MAX).step_by(1 << 12) {
            same32(f32::from_bits(bits));
            same64(f32::from_bits(bits) as f64 * 1.000_000_1);
        }
    }

    #[test]
    fn fast_floor_and_ceil_match_libm_on_edge_values() {
        let xs = [
            0.0f32,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            2.5,
            -2.5,
            1e-40,
            -1e-40,
            16777215.5,
            -16777217.0,
            9.3e18,
            -9.3e18,
            1e30,
            -1e30,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            0.999_999_9,
        ];
        for x in xs {
            assert_eq!(x.floor_i64(), x.floor().to_i64(), "floor {x}");
            assert_eq!(x.ceil_i64(), x.ceil().to_i64(), "ceil {x}");
            let y = x as f64;
            assert_eq!(y.floor_i64(), y.floor().to_i64(), "floor {y}");
            assert_eq!(y.ceil_i64(), y.ceil().to_i64(), "ceil {y}");
        }
    }
}
