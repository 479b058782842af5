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

impl_real!(f32, libm::sqrtf, libm::floorf, libm::ceilf);
impl_real!(f64, libm::sqrt, libm::floor, libm::ceil);

#[cfg(test)]
mod tests {
    use super::Real;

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
