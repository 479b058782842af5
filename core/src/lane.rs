//! The private lane abstraction every fast-path kernel is written against (DESIGN "Fast path").
//!
//! A kernel body is written once, generic over [`Lane`]; it is instantiated for [`Wide`]
//! (`wide::f32x8`, or `f32` under the `force-scalar` feature) over the bulk of a column and for
//! `f32` over the tail, so the tail and the scalar build run the very same arithmetic. No lane
//! operation here is fused or approximated, which is what lets the projection and splat kernels
//! be bit-identical to `reference::<f32>`.

use bytemuck::cast;
use core::ops::{Add, BitAnd, BitOr, Div, Mul, Not, Sub};
use wide::{f32x4, f32x8, u32x4, u32x8};

/// The bulk lane type of the fast path.
#[cfg(not(feature = "force-scalar"))]
pub(crate) type Wide = f32x8;
/// The bulk lane type of the fast path (scalar: `force-scalar` is on).
#[cfg(feature = "force-scalar")]
pub(crate) type Wide = f32;

/// The half-width lane type, for short rows (`wide::f32x4`, or `f32` under `force-scalar`).
#[cfg(not(feature = "force-scalar"))]
pub(crate) type Half = f32x4;
/// The half-width lane type (scalar: `force-scalar` is on).
#[cfg(feature = "force-scalar")]
pub(crate) type Half = f32;

/// `WIDTH` f32 values processed together; see the module docs.
pub(crate) trait Lane:
    Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + Div<Output = Self>
{
    /// Per-lane boolean.
    type Mask: Copy
        + BitAnd<Output = Self::Mask>
        + BitOr<Output = Self::Mask>
        + Not<Output = Self::Mask>;
    /// Number of lanes.
    const WIDTH: usize;
    /// Every lane set to `v`.
    fn splat(v: f32) -> Self;
    /// Lane k = `s[k]`; `s` must hold at least `WIDTH` values.
    fn load(s: &[f32]) -> Self;
    /// `s[k]` = lane k; `s` must hold at least `WIDTH` values.
    fn store(self, s: &mut [f32]);
    /// Lane k = `start + k` (exact below 2²⁴).
    fn ramp(start: f32) -> Self;
    /// Correctly rounded square root.
    fn sqrt(self) -> Self;
    /// The largest integer ≤ self (NaN and infinities unchanged; a zero's sign may differ).
    fn floor(self) -> Self;
    /// `self < o`, false when either is NaN.
    fn lt(self, o: Self) -> Self::Mask;
    /// `self <= o`, false when either is NaN.
    fn le(self, o: Self) -> Self::Mask;
    /// `self > o`, false when either is NaN.
    fn gt(self, o: Self) -> Self::Mask;
    /// `self >= o`, false when either is NaN.
    fn ge(self, o: Self) -> Self::Mask;
    /// Neither infinite nor NaN.
    fn finite(self) -> Self::Mask;
    /// Per lane `if m { a } else { b }`.
    fn select(m: Self::Mask, a: Self, b: Self) -> Self;
    /// Writes `self` into the lanes of `s[..WIDTH]` where `m` is set and leaves the others, as
    /// one load and one whole-vector store of old + ((new − old) & m) in integer lanes: a
    /// select of the loaded value would be compiled into `vmaskmovps`, which AMD Zen 1–3 run
    /// as microcode (≈ 12 cycles a 256-bit store): project+splat took 1.35–1.9× as long there.
    fn merge_store(self, m: Self::Mask, s: &mut [f32]);
    /// Bit k set iff lane k of `m` is true.
    fn bits(m: Self::Mask) -> u32;
    /// Lane k as f32.
    fn lane(self, k: usize) -> f32;
    /// Entry k < `WIDTH`: ⌊j_k⌋·`row` + ⌊i_k⌋ (truncation) where lane k of `on` is set, which
    /// needs 0 ≤ i_k, j_k and the index below 2³¹; `u32::MAX` elsewhere and past `WIDTH`.
    fn node_index(i: Self, j: Self, row: u32, on: Self::Mask) -> [u32; 8];
}

impl Lane for f32 {
    type Mask = bool;
    const WIDTH: usize = 1;
    #[inline(always)]
    fn splat(v: f32) -> Self {
        v
    }
    #[inline(always)]
    fn load(s: &[f32]) -> Self {
        s[0]
    }
    #[inline(always)]
    fn store(self, s: &mut [f32]) {
        s[0] = self;
    }
    #[inline(always)]
    fn ramp(start: f32) -> Self {
        start
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        // libm's inline-asm sqrtss, not real::sqrt_f32: this lane runs the few tail elements of
        // a wide kernel (or all of a force-scalar one, where no 256-bit code runs), so the
        // SSE/AVX transition costs little here, while a sqrt LLVM can see through made it
        // rework curvature_band's loops into 60 % more instructions (x86-64-v3, measured).
        libm::sqrtf(self)
    }
    #[inline(always)]
    fn floor(self) -> Self {
        libm::floorf(self)
    }
    #[inline(always)]
    fn lt(self, o: Self) -> bool {
        self < o
    }
    #[inline(always)]
    fn le(self, o: Self) -> bool {
        self <= o
    }
    #[inline(always)]
    fn gt(self, o: Self) -> bool {
        self > o
    }
    #[inline(always)]
    fn ge(self, o: Self) -> bool {
        self >= o
    }
    #[inline(always)]
    fn finite(self) -> bool {
        self.is_finite()
    }
    #[inline(always)]
    fn select(m: bool, a: Self, b: Self) -> Self {
        if m { a } else { b }
    }
    #[inline(always)]
    fn merge_store(self, m: bool, s: &mut [f32]) {
        if m {
            s[0] = self;
        }
    }
    #[inline(always)]
    fn bits(m: bool) -> u32 {
        m as u32
    }
    #[inline(always)]
    fn lane(self, _k: usize) -> f32 {
        self
    }
    #[inline(always)]
    fn node_index(i: Self, j: Self, row: u32, on: bool) -> [u32; 8] {
        let mut out = [u32::MAX; 8];
        if on {
            out[0] = (j as u32).wrapping_mul(row).wrapping_add(i as u32);
        }
        out
    }
}

impl Lane for f32x8 {
    type Mask = f32x8;
    const WIDTH: usize = 8;
    #[inline(always)]
    fn splat(v: f32) -> Self {
        f32x8::splat(v)
    }
    #[inline(always)]
    fn load(s: &[f32]) -> Self {
        let a: [f32; 8] = s[..8].try_into().expect("load needs 8 lanes");
        f32x8::from_array(a)
    }
    #[inline(always)]
    fn store(self, s: &mut [f32]) {
        s[..8].copy_from_slice(&self.to_array());
    }
    #[inline(always)]
    fn ramp(start: f32) -> Self {
        f32x8::splat(start) + f32x8::from_array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0])
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f32x8::sqrt(self)
    }
    #[inline(always)]
    fn floor(self) -> Self {
        f32x8::floor(self)
    }
    #[inline(always)]
    fn lt(self, o: Self) -> f32x8 {
        self.simd_lt(o)
    }
    #[inline(always)]
    fn le(self, o: Self) -> f32x8 {
        self.simd_le(o)
    }
    #[inline(always)]
    fn gt(self, o: Self) -> f32x8 {
        self.simd_gt(o)
    }
    #[inline(always)]
    fn ge(self, o: Self) -> f32x8 {
        self.simd_ge(o)
    }
    #[inline(always)]
    fn finite(self) -> f32x8 {
        self.is_finite()
    }
    #[inline(always)]
    fn select(m: f32x8, a: Self, b: Self) -> Self {
        m.select(a, b)
    }
    #[inline(always)]
    fn merge_store(self, m: f32x8, s: &mut [f32]) {
        let old = Self::load(s).to_bits();
        let new = old + ((self.to_bits() - old) & m.to_bits());
        Self::from_bits(new).store(s);
    }
    #[inline(always)]
    fn bits(m: f32x8) -> u32 {
        m.to_bitmask()
    }
    #[inline(always)]
    fn lane(self, k: usize) -> f32 {
        self.as_array()[k]
    }
    #[inline(always)]
    fn node_index(i: Self, j: Self, row: u32, on: f32x8) -> [u32; 8] {
        let (i, j): (u32x8, u32x8) = (cast(i.fast_trunc_int()), cast(j.fast_trunc_int()));
        // `on` is all ones where set: or-ing its complement leaves those lanes, sets the rest.
        ((j * u32x8::splat(row) + i) | !on.to_bits()).to_array()
    }
}

impl Lane for f32x4 {
    type Mask = f32x4;
    const WIDTH: usize = 4;
    #[inline(always)]
    fn splat(v: f32) -> Self {
        f32x4::splat(v)
    }
    #[inline(always)]
    fn load(s: &[f32]) -> Self {
        let a: [f32; 4] = s[..4].try_into().expect("load needs 4 lanes");
        f32x4::from_array(a)
    }
    #[inline(always)]
    fn store(self, s: &mut [f32]) {
        s[..4].copy_from_slice(&self.to_array());
    }
    #[inline(always)]
    fn ramp(start: f32) -> Self {
        f32x4::splat(start) + f32x4::from_array([0.0, 1.0, 2.0, 3.0])
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f32x4::sqrt(self)
    }
    #[inline(always)]
    fn floor(self) -> Self {
        f32x4::floor(self)
    }
    #[inline(always)]
    fn lt(self, o: Self) -> f32x4 {
        self.simd_lt(o)
    }
    #[inline(always)]
    fn le(self, o: Self) -> f32x4 {
        self.simd_le(o)
    }
    #[inline(always)]
    fn gt(self, o: Self) -> f32x4 {
        self.simd_gt(o)
    }
    #[inline(always)]
    fn ge(self, o: Self) -> f32x4 {
        self.simd_ge(o)
    }
    #[inline(always)]
    fn finite(self) -> f32x4 {
        self.is_finite()
    }
    #[inline(always)]
    fn select(m: f32x4, a: Self, b: Self) -> Self {
        m.select(a, b)
    }
    #[inline(always)]
    fn merge_store(self, m: f32x4, s: &mut [f32]) {
        let old = Self::load(s).to_bits();
        let new = old + ((self.to_bits() - old) & m.to_bits());
        Self::from_bits(new).store(s);
    }
    #[inline(always)]
    fn bits(m: f32x4) -> u32 {
        m.to_bitmask()
    }
    #[inline(always)]
    fn lane(self, k: usize) -> f32 {
        self.as_array()[k]
    }
    #[inline(always)]
    fn node_index(i: Self, j: Self, row: u32, on: f32x4) -> [u32; 8] {
        let (i, j): (u32x4, u32x4) = (cast(i.fast_trunc_int()), cast(j.fast_trunc_int()));
        let t = ((j * u32x4::splat(row) + i) | !on.to_bits()).to_array();
        [t[0], t[1], t[2], t[3], u32::MAX, u32::MAX, u32::MAX, u32::MAX]
    }
}

/// Number of set bits of a lane bitmask (`bits < 256`, which [`Lane::bits`] of an 8-lane mask
/// is): one `popcnt` where the target has it, else a table lookup (the default x86-64 target
/// has no `popcnt`, and `count_ones` there is a dozen instructions).
#[inline(always)]
pub(crate) fn ones(bits: u32) -> usize {
    debug_assert!(bits < 256);
    #[cfg(target_feature = "popcnt")]
    {
        bits.count_ones() as usize
    }
    #[cfg(not(target_feature = "popcnt"))]
    {
        ONES[(bits & 0xff) as usize] as usize
    }
}

/// `ONES[b]` = set bits of `b`.
#[cfg(not(target_feature = "popcnt"))]
static ONES: [u8; 256] = {
    let mut t = [0u8; 256];
    let mut b = 0;
    while b < 256 {
        t[b] = (b as u32).count_ones() as u8;
        b += 1;
    }
    t
};

#[cfg(test)]
mod tests {
    use super::*;

    fn check<L: Lane>() {
        let v: [f32; 8] = [0.0, -0.0, 1.5, f32::NAN, f32::INFINITY, -2.5, 1e-40, 8388607.5];
        let a = L::load(&v);
        let b = L::splat(1.0);
        let m = a.lt(b);
        for (k, &x) in v.iter().enumerate().take(L::WIDTH) {
            assert_eq!(L::bits(m) >> k & 1 == 1, x < 1.0, "lane {k}");
            assert_eq!(L::bits(a.finite()) >> k & 1 == 1, x.is_finite(), "lane {k}");
            assert_eq!(L::ramp(3.0).lane(k), 3.0 + k as f32);
            let s = L::select(m, a, b).lane(k);
            assert_eq!(s.to_bits(), if x < 1.0 { x } else { 1.0 }.to_bits());
            let f = a.floor().lane(k);
            assert!(f == libm::floorf(x) || x.is_nan() && f.is_nan(), "{x}");
        }
        // merge_store moves bits: set lanes take `a`'s (NaN payloads, −0, subnormals), the
        // others and those past WIDTH keep theirs.
        let old = [f32::from_bits(0x7fc0_1234), -0.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0];
        let mut s = old;
        a.merge_store(m, &mut s);
        for k in 0..8 {
            let want = if k < L::WIDTH && v[k] < 1.0 { v[k] } else { old[k] };
            assert_eq!(s[k].to_bits(), want.to_bits(), "lane {k}");
        }
        // Node indices: set lanes ⌊j⌋·row + ⌊i⌋, the others and those past WIDTH u32::MAX.
        let i: [f32; 8] = [0.0, 0.99, 7.5, 3.0, 1e-40, 2.0, 31.999, 5.25];
        let j: [f32; 8] = [0.0, 0.0, 1.0, 2.5, 4.0, 9.75, 0.5, 100.0];
        let on = L::load(&[1.0, 1.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0]).gt(L::splat(0.0));
        let got = L::node_index(L::load(&i), L::load(&j), 32, on);
        for k in 0..8 {
            let want =
                if k >= L::WIDTH || k == 3 { u32::MAX } else { j[k] as u32 * 32 + i[k] as u32 };
            assert_eq!(got[k], want, "lane {k}");
        }
    }

    #[test]
    fn ones_counts_bits() {
        for b in 0..256u32 {
            assert_eq!(ones(b), b.count_ones() as usize);
        }
    }

    #[test]
    fn lanes_agree_with_scalar_semantics() {
        check::<f32>();
        check::<f32x4>();
        check::<f32x8>();
    }
}
