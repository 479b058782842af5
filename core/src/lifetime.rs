//! Lifetime (METHOD §11): ageing per type, deletion of dead and out-of-domain foam by stable
//! in-place compaction of the pool, and the fade-in/fade-out alpha for rendering.
//!
//! Every frame of dt (clamped to `max_dt`, as the advection clamps it) a particle's age grows
//! by dt and its remaining life shrinks by dt, or by λ_w·dt for wave foam (wave foam fades
//! sooner). A particle is deleted when its life is ≤ 0 or it lies outside the domain box (or
//! its position is not finite). Survivors keep their order and every column stays in step.
//!
//! **Tolerance contract**: ageing is the same two IEEE operations per particle in the fast path
//! and in [`crate::reference::age`]`::<f32>`, so life and age are bit-identical to it, and so is
//! the set of deleted particles.

use crate::error::{Error, Result};
use crate::foam::{FoamColumns, FoamKind, FoamPool};
use crate::lane::{Lane, Wide};
use crate::params::Params;
use crate::real::Real;

/// An axis-aligned box foam must stay in (METHOD §11 "domain box").
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Domain {
    /// Lower corner.
    pub min: [f32; 3],
    /// Upper corner.
    pub max: [f32; 3],
}

impl Domain {
    /// A box that contains every finite point.
    pub const EVERYWHERE: Domain = Domain { min: [f32::MIN; 3], max: [f32::MAX; 3] };

    /// Whether `p` lies inside (boundary included); false for non-finite points.
    #[inline]
    pub fn contains(&self, p: [f32; 3]) -> bool {
        (0..3).all(|a| p[a] >= self.min[a] && p[a] <= self.max[a])
    }
}

/// What the lifetime stage did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LifetimeStats {
    /// Particles whose life ran out, per kind.
    pub died: [usize; FoamKind::COUNT],
    /// Particles deleted for leaving the domain (or a non-finite position).
    pub left_domain: usize,
    /// Particles alive afterwards.
    pub alive: usize,
}

impl LifetimeStats {
    /// Sums the counts of disjoint particle ranges.
    pub fn merge(self, o: Self) -> Self {
        let mut died = self.died;
        died.iter_mut().zip(o.died).for_each(|(d, n)| *d += n);
        Self { died, left_domain: self.left_domain + o.left_domain, alive: self.alive + o.alive }
    }
}

/// The ageing rates of one frame: (dt for age, dt for surface/spray life, λ_w·dt for wave life).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AgeConsts<R> {
    /// dt (clamped to `max_dt`).
    pub dt: R,
    /// λ_w·dt.
    pub wave_dt: R,
}

impl<R: Real> AgeConsts<R> {
    /// The rates for a frame of `dt` seconds.
    pub fn new(params: &Params, dt: f32) -> Result<Self> {
        params.validate()?;
        if !(dt.is_finite() && dt >= 0.0) {
            return Err(Error::InvalidParam {
                name: "dt",
                value: dt as f64,
                expected: "finite and >= 0",
            });
        }
        let d = R::from_f32(dt.min(params.max_dt));
        Ok(Self { dt: d, wave_dt: R::from_f32(params.wave_decay) * d })
    }
}

/// Ages every particle of `pool`, then deletes the dead and those outside `domain` (fast path).
pub fn age(
    params: &Params,
    dt: f32,
    domain: &Domain,
    pool: &mut FoamPool,
) -> Result<LifetimeStats> {
    let k = AgeConsts::<f32>::new(params, dt)?;
    let stats = age_chunk(&k, domain, &mut pool.live_mut());
    pool.join_chunks(&mut crate::pipeline::Serial, &[(0, stats.alive)]);
    Ok(stats)
}

/// [`age`] over one chunk of live particles: ages them and compacts the survivors to the
/// chunk's front (`alive` of them; [`FoamPool::join_chunks`] then joins the chunks).
pub(crate) fn age_chunk(k: &AgeConsts<f32>, domain: &Domain, c: &mut FoamColumns) -> LifetimeStats {
    let n = c.id.len();
    let mut stats = LifetimeStats::default();
    // One pass: each lane group is aged and judged while in cache.
    stats.alive = c.retain_groups(n, |c, at, len| {
        let (mut bits, mut i) = (0, at);
        while i + <Wide as Lane>::WIDTH <= at + len {
            bits |= age_group::<Wide>(k, domain, &mut stats, c, i) << (i - at);
            i += <Wide as Lane>::WIDTH;
        }
        for i in i..at + len {
            bits |= age_group::<f32>(k, domain, &mut stats, c, i) << (i - at);
        }
        bits
    });
    stats
}

/// Ages particles `i .. i + L::WIDTH` and returns their verdicts (bit l for particle i + l).
/// A group whose particles all stay (most of them) is judged in lanes; any other one by one,
/// which counts the dead.
#[inline(always)]
fn age_group<L: Lane>(
    k: &AgeConsts<f32>,
    domain: &Domain,
    stats: &mut LifetimeStats,
    c: &mut FoamColumns,
    i: usize,
) -> u64 {
    // Each column sliced to the group once: no bounds checks per lane.
    let end = i + L::WIDTH;
    age_lanes::<L>(k, &c.kind[i..end], &mut c.life[i..end], &mut c.age[i..end]);
    let pos = [&c.x[i..end], &c.y[i..end], &c.z[i..end]];
    let stays = stays_lanes::<L>(domain, &c.life[i..end], pos) as u64;
    if stays == (1 << L::WIDTH) - 1 {
        return stays;
    }
    (0..L::WIDTH).fold(0, |b, l| b | (keep(domain, stats, c, i + l) as u64) << l)
}

/// [`keep`]'s verdict in lanes for the particles of one lane group (`life` and the position
/// columns sliced to it; bit l for lane l), without its counts: life > 0 and the position
/// inside the domain, the same ordered comparisons, so NaN leaves too.
#[inline(always)]
fn stays_lanes<L: Lane>(domain: &Domain, life: &[f32], pos: [&[f32]; 3]) -> u32 {
    let s = L::splat;
    let mut m = L::load(life).gt(s(0.0));
    for (a, col) in pos.into_iter().enumerate() {
        let v = L::load(col);
        m = m & v.ge(s(domain.min[a])) & v.le(s(domain.max[a]));
    }
    L::bits(m)
}

/// Whether particle `i` survives: alive and inside `domain`; counts the others in `stats`.
#[inline(always)]
fn keep(domain: &Domain, stats: &mut LifetimeStats, c: &FoamColumns, i: usize) -> bool {
    if !(c.life[i] > 0.0) {
        stats.died[(c.kind[i] as usize).min(FoamKind::COUNT - 1)] += 1;
        false
    } else if !domain.contains([c.x[i], c.y[i], c.z[i]]) {
        stats.left_domain += 1;
        false
    } else {
        true
    }
}

/// One lane group's ageing (the columns sliced to it): life −= dt (λ_w·dt for wave foam),
/// age += dt.
#[inline(always)]
fn age_lanes<L: Lane>(k: &AgeConsts<f32>, kind: &[u8], life: &mut [f32], age: &mut [f32]) {
    let mut rate = [0.0f32; 8];
    for (r, &kind) in rate.iter_mut().zip(kind) {
        *r = if kind == FoamKind::Wave as u8 { k.wave_dt } else { k.dt };
    }
    (L::load(life) - L::load(&rate)).store(life);
    (L::load(age) + L::splat(k.dt)).store(age);
}

/// Deletes dead and out-of-domain particles by stable compaction and counts them.
pub(crate) fn remove(domain: &Domain, pool: &mut FoamPool) -> LifetimeStats {
    let mut stats = LifetimeStats::default();
    pool.retain(|c, i| keep(domain, &mut stats, c, i));
    stats.alive = pool.len();
    stats
}

/// The rendered alpha (or size factor) of a particle, METHOD §11:
/// smoothstep(0, T_in, age)·smoothstep(0, T_out, life). A zero fade time means no fade.
#[inline]
pub fn fade(age: f32, life: f32, fade_in: f32, fade_out: f32) -> f32 {
    smoothstep(age, fade_in) * smoothstep(life, fade_out)
}

#[inline]
fn smoothstep(x: f32, edge: f32) -> f32 {
    if !(edge > 0.0) {
        return if x > 0.0 { 1.0 } else { 0.0 };
    }
    let t = (x / edge).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fade_rises_and_falls() {
        assert_eq!(fade(0.0, 1.0, 0.1, 0.3), 0.0);
        assert_eq!(fade(0.05, 1.0, 0.1, 0.3), 0.5);
        assert_eq!(fade(1.0, 1.0, 0.1, 0.3), 1.0);
        assert_eq!(fade(1.0, 0.15, 0.1, 0.3), 0.5);
        assert_eq!(fade(1.0, 0.0, 0.1, 0.3), 0.0);
        assert_eq!(fade(0.0, 1.0, 0.0, 0.0), 0.0);
        assert_eq!(fade(0.01, 1.0, 0.0, 0.0), 1.0);
    }
}
