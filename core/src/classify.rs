//! Classification (METHOD §7): every foam particle is wave foam, surface foam or airborne
//! spray, re-decided every frame.
//!
//! - Spray: fewer than n_spray water neighbours within h_k.
//! - Otherwise, with s the water speed at the particle (or its own speed, with
//!   `classify_by_foam_speed`): wave foam if s > τ_hi, surface foam if s < τ_lo, and in between
//!   the previous type is kept (hysteresis, so a speed oscillating inside [τ_lo, τ_hi] never
//!   flips it). Spray that lands inside the band becomes wave foam: it arrives with momentum.
//! - τ_hi = `wave_speed_high`·U and τ_lo = `wave_speed_low`·U, with U = `speed_scale`, or
//!   ½ of the 95th percentile of the frame's water speed ([`speed_scale`]) when
//!   `speed_from_percentile` is set. The percentile comes from a histogram of s², not a sort.
//!
//! Speeds are compared squared (s² against τ²), so no square root is taken per particle.
//!
//! **Tolerance contract**: the fast path computes s² with the same operations in the same order
//! as [`crate::reference::classify`]`::<f32>`, so the kinds are identical to it. Against
//! `reference::<f64>` the kinds agree wherever |s² − τ²| > 2⁻²¹·τ² for both thresholds.

use crate::error::{Error, Result};
use crate::foam::FoamKind;
use crate::lane::{Lane, Wide};
use crate::params::Params;
use crate::real::Real;
use crate::water::WaterView;

/// Bins of the speed histogram behind the percentile form of U.
pub const SPEED_BINS: usize = 1024;

/// Per-foam-particle inputs of the classification: the water velocity and water neighbour
/// count at each particle (from the neighbour stage, METHOD §8) and the particle's own velocity.
#[derive(Clone, Copy, Debug)]
pub struct ClassifyInput<'a> {
    /// Water velocity at each foam particle, [x, y, z].
    pub water_vel: [&'a [f32]; 3],
    /// Water neighbours within h_k of each foam particle.
    pub neighbors: &'a [u32],
    /// The foam particles' own velocity, [x, y, z].
    pub foam_vel: [&'a [f32]; 3],
}

impl ClassifyInput<'_> {
    fn check(&self, n: usize) -> Result<()> {
        let cols = [
            ("water_vel.x", self.water_vel[0].len()),
            ("water_vel.y", self.water_vel[1].len()),
            ("water_vel.z", self.water_vel[2].len()),
            ("neighbors", self.neighbors.len()),
            ("foam_vel.x", self.foam_vel[0].len()),
            ("foam_vel.y", self.foam_vel[1].len()),
            ("foam_vel.z", self.foam_vel[2].len()),
        ];
        for (column, got) in cols {
            if got != n {
                return Err(Error::LengthMismatch { column, expected: n, got });
            }
        }
        Ok(())
    }
}

/// What the classification did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ClassifyStats {
    /// Particles of each kind afterwards, indexed by `FoamKind as usize`.
    pub by_kind: [usize; FoamKind::COUNT],
    /// Particles whose kind changed.
    pub changed: usize,
}

impl ClassifyStats {
    /// The stats of two disjoint particle ranges together.
    pub fn merge(self, o: Self) -> Self {
        let mut by_kind = self.by_kind;
        by_kind.iter_mut().zip(o.by_kind).for_each(|(a, b)| *a += b);
        Self { by_kind, changed: self.changed + o.changed }
    }
}

/// Thresholds of one frame, shared by the fast path and the reference.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClassifyConsts<R> {
    /// τ_hi².
    pub high2: R,
    /// τ_lo².
    pub low2: R,
    /// n_spray.
    pub spray_neighbors: u32,
    /// Read the foam's own velocity instead of the water's.
    pub by_foam_speed: bool,
}

impl<R: Real> ClassifyConsts<R> {
    /// Thresholds for speed scale `u` (from [`speed_scale`]).
    pub fn new(params: &Params, u: f32) -> Result<Self> {
        params.validate()?;
        if !(u.is_finite() && u > 0.0) {
            return Err(Error::InvalidParam {
                name: "speed scale U",
                value: u as f64,
                expected: "finite and > 0",
            });
        }
        let hi = R::from_f32(params.wave_speed_high) * R::from_f32(u);
        let lo = R::from_f32(params.wave_speed_low) * R::from_f32(u);
        Ok(Self {
            high2: hi * hi,
            low2: lo * lo,
            spray_neighbors: params.spray_neighbors,
            by_foam_speed: params.classify_by_foam_speed,
        })
    }

    /// The kind after this frame of a particle of kind `prev` (a valid [`FoamKind`]
    /// discriminant) seeing speed² `s2` and `neighbors` water neighbours.
    #[inline]
    pub fn decide(&self, prev: u8, s2: R, neighbors: u32) -> u8 {
        if neighbors < self.spray_neighbors {
            FoamKind::Spray as u8
        } else if s2 > self.high2 {
            FoamKind::Wave as u8
        } else if s2 < self.low2 {
            FoamKind::Surface as u8
        } else if prev == FoamKind::Spray as u8 {
            FoamKind::Wave as u8
        } else {
            prev
        }
    }
}

/// U for this frame (METHOD §7): `params.speed_scale`, or with `speed_from_percentile` ½ of
/// the 95th percentile of the water speed (non-finite velocities ignored; `speed_scale` when
/// no water moves).
pub fn speed_scale(params: &Params, water: &WaterView) -> f32 {
    if !params.speed_from_percentile {
        return params.speed_scale;
    }
    let p95 = speed_percentile([water.vx, water.vy, water.vz], 0.95);
    if p95 > 0.0 { 0.5 * p95 } else { params.speed_scale }
}

/// The `p`-quantile (0 ≤ p ≤ 1) of the speed |v| over the finite velocities, from a
/// [`SPEED_BINS`]-bin histogram of |v|² over [0, max |v|²] with linear interpolation inside
/// the bin: exact to within one bin width of |v|², without sorting. 0 when nothing is finite.
pub fn speed_percentile(v: [&[f32]; 3], p: f32) -> f32 {
    let n = v[0].len().min(v[1].len()).min(v[2].len());
    let s2 = |i: usize| v[0][i] * v[0][i] + v[1][i] * v[1][i] + v[2][i] * v[2][i];
    let max = (0..n).map(s2).filter(|x| x.is_finite()).fold(0.0f32, f32::max);
    if max <= 0.0 {
        return 0.0;
    }
    let mut bins = [0u32; SPEED_BINS];
    let scale = SPEED_BINS as f32 / max;
    let mut total = 0u64;
    for x in (0..n).map(s2).filter(|x| x.is_finite()) {
        bins[((x * scale) as usize).min(SPEED_BINS - 1)] += 1;
        total += 1;
    }
    let rank = p.clamp(0.0, 1.0) as f64 * total as f64;
    let mut below = 0u64;
    for (b, &c) in bins.iter().enumerate() {
        if (below + c as u64) as f64 >= rank && c > 0 {
            let frac = ((rank - below as f64) / c as f64).clamp(0.0, 1.0) as f32;
            return crate::real::sqrt_f32((b as f32 + frac) / scale);
        }
        below += c as u64;
    }
    crate::real::sqrt_f32(max)
}

/// Re-classifies every particle (`kind`, updated in place) with the fast path. `kind` must
/// hold valid [`FoamKind`] discriminants.
pub fn classify(
    params: &Params,
    u: f32,
    input: &ClassifyInput,
    kind: &mut [u8],
) -> Result<ClassifyStats> {
    input.check(kind.len())?;
    let k = ClassifyConsts::<f32>::new(params, u)?;
    let vel = if k.by_foam_speed { input.foam_vel } else { input.water_vel };
    let mut stats = ClassifyStats::default();
    let n = kind.len();
    let mut i = 0;
    while i + <Wide as Lane>::WIDTH <= n {
        lanes::<Wide>(&k, vel, input.neighbors, i, kind, &mut stats);
        i += <Wide as Lane>::WIDTH;
    }
    while i < n {
        lanes::<f32>(&k, vel, input.neighbors, i, kind, &mut stats);
        i += 1;
    }
    Ok(stats)
}

#[inline(always)]
fn lanes<L: Lane>(
    k: &ClassifyConsts<f32>,
    vel: [&[f32]; 3],
    neighbors: &[u32],
    i: usize,
    kind: &mut [u8],
    stats: &mut ClassifyStats,
) {
    let (x, y, z) = (L::load(&vel[0][i..]), L::load(&vel[1][i..]), L::load(&vel[2][i..]));
    let s2 = x * x + y * y + z * z;
    // ClassifyConsts::decide in lanes, without a branch per particle (kinds mix from one
    // particle to the next): kinds and the spray test as f32 lanes, the rule as selects.
    let (mut prev, mut few) = ([0.0f32; 8], [0.0f32; 8]);
    let (kind, neighbors) = (&mut kind[i..i + L::WIDTH], &neighbors[i..i + L::WIDTH]);
    for lane in 0..L::WIDTH {
        prev[lane] = f32::from(kind[lane]);
        few[lane] = f32::from(u8::from(neighbors[lane] < k.spray_neighbors));
    }
    let s = L::splat;
    let (prev, zero) = (L::load(&prev), s(0.0));
    let is = |v: L, kind: FoamKind| {
        let c = s(kind as u8 as f32);
        v.le(c) & v.ge(c)
    };
    let (wave, surface, spray) = [FoamKind::Wave, FoamKind::Surface, FoamKind::Spray]
        .map(|kind| s(kind as u8 as f32))
        .into();
    let keep = L::select(is(prev, FoamKind::Spray), wave, prev);
    let next = L::select(
        L::load(&few).gt(zero),
        spray,
        L::select(s2.gt(s(k.high2)), wave, L::select(s2.lt(s(k.low2)), surface, keep)),
    );
    let mut out = [0.0f32; 8];
    next.store(&mut out);
    for (kind, &v) in kind.iter_mut().zip(&out) {
        *kind = v as u8;
    }
    for c in [FoamKind::Surface, FoamKind::Wave, FoamKind::Spray] {
        stats.by_kind[c as usize] += L::bits(is(next, c)).count_ones() as usize;
    }
    let same = next.le(prev) & next.ge(prev);
    stats.changed += L::WIDTH - L::bits(same).count_ones() as usize;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentile_of_a_known_distribution() {
        // Speeds 0, 1, …, 999 along x: the 95th percentile is about 950.
        let vx: [f32; 1000] = core::array::from_fn(|i| i as f32);
        let zero = [0.0f32; 1000];
        let p = speed_percentile([&vx, &zero, &zero], 0.95);
        assert!((p - 950.0).abs() < 2.0, "{p}");
        assert_eq!(speed_percentile([&zero, &zero, &zero], 0.95), 0.0);
        let nan = [f32::NAN; 1000];
        assert_eq!(speed_percentile([&nan, &zero, &zero], 0.5), 0.0);
    }

    #[test]
    fn decisions_follow_the_hysteresis_rule() {
        let k = ClassifyConsts::<f32>::new(&Params::default(), 1.0).unwrap();
        let (s, w, p) = (FoamKind::Surface as u8, FoamKind::Wave as u8, FoamKind::Spray as u8);
        assert_eq!(k.decide(s, 1.21, 10), w);
        assert_eq!(k.decide(w, 0.25, 10), s);
        assert_eq!(k.decide(s, 0.64, 10), s);
        assert_eq!(k.decide(w, 0.64, 10), w);
        assert_eq!(k.decide(p, 0.64, 10), w);
        assert_eq!(k.decide(w, 4.0, 5), p);
        assert_eq!(k.decide(p, 0.1, 6), s);
    }
}
