//! Emission (METHOD §6 eq. 9–10), scalar per triangle.
//!
//! Per triangle t (random numbers ξ from [`crate::rng`], stream (seed, frame, id of t)):
//!
//! - **Count**: e = γ·M̄·d̄·(A/A_ref), evaluated as ((γ·M̄)·d̄)·(A/A_ref), with A the screen
//!   area (pixels², A_ref = h_ref²/2) or the world area ½|(w₁ − w₀)×(w₂ − w₀)| (A_ref =
//!   `world_reference_area`); n = min(⌊e + ξ₀⌋, n_max), 0 when e is not > 0 (NaN included).
//!   Below the cap E[n] = e exactly (stochastic rounding is unbiased).
//! - **Thinning**: with R = Σn requested and F free slots in the pool, if R > F triangle t keeps
//!   ⌊(C_t·F + φ)/R⌋ − ⌊(C_{t−1}·F + φ)/R⌋ of its n_t, where C_t = n_1 + … + n_t and
//!   φ ∈ [0, R) is one random integer per frame (systematic sampling, exact integers). Every
//!   triangle keeps n_t·F/R on average, the total is exactly F, and no part of the screen is
//!   favoured (a per-triangle stochastic rounding followed by a clamp would favour the first
//!   triangles in row order).
//! - **Sample s** (counters 1 + 6s … 6 + 6s): position w₀ + u·(w₁ − w₀) + v·(w₂ − w₀) with
//!   u, v ~ U[0, 1) folded (u, v ← 1 − u, 1 − v) when u + v > 1, which is uniform on the
//!   triangle; velocity v̄ + ε_v·U·(2ξ − 1) per component (a jitter uniform in a cube); lifetime
//!   L0 = Lmin + clamp(d̄/d_ref, 0, 1)·ξ·(Lmax − Lmin); age 0; kind [`FoamKind::Wave`] iff
//!   |v̄|² ≥ (τ_hi·U)², else [`FoamKind::Surface`] (spray is decided later, by neighbour
//!   count). A sample with a non-finite value is not written and is counted.
//!
//! The particles of triangle t are appended after those of triangle t − 1, in sample order.

use super::{SourceConsts, Triangles};
use crate::error::Result;
use crate::foam::{FoamKind, FoamPool};
use crate::params::{EmissionArea, Params};
use crate::pipeline::{Chunks, MAX_CHUNKS, Runner};
use crate::rng;
use core::ops::Range;

/// What emission did. `requested = emitted + dropped()`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EmitStats {
    /// Triangles read.
    pub triangles: usize,
    /// Triangles whose count reached n_max.
    pub capped: usize,
    /// Σn over the triangles (after the n_max cap).
    pub requested: usize,
    /// Particles written to the pool.
    pub emitted: usize,
    /// Requested particles thinned away because the pool was full.
    pub dropped_capacity: usize,
    /// Particles not written because a value was not finite.
    pub dropped_non_finite: usize,
    /// Particles written per kind (indexed by `FoamKind as usize`).
    pub emitted_by_kind: [usize; FoamKind::COUNT],
    /// Requested particles not written, per the kind they would have had.
    pub dropped_by_kind: [usize; FoamKind::COUNT],
}

impl EmitStats {
    /// Requested particles not written.
    pub fn dropped(&self) -> usize {
        self.dropped_capacity + self.dropped_non_finite
    }

    /// Sums the counts of disjoint triangle ranges.
    pub fn merge(self, o: Self) -> Self {
        let add = |a: [usize; FoamKind::COUNT], b: [usize; FoamKind::COUNT]| {
            core::array::from_fn(|k| a[k] + b[k])
        };
        Self {
            triangles: self.triangles + o.triangles,
            capped: self.capped + o.capped,
            requested: self.requested + o.requested,
            emitted: self.emitted + o.emitted,
            dropped_capacity: self.dropped_capacity + o.dropped_capacity,
            dropped_non_finite: self.dropped_non_finite + o.dropped_non_finite,
            emitted_by_kind: add(self.emitted_by_kind, o.emitted_by_kind),
            dropped_by_kind: add(self.dropped_by_kind, o.dropped_by_kind),
        }
    }
}

/// The stream key of triangle `id` in frame `frame`.
#[inline]
pub(crate) fn triangle_key(seed: u64, frame: u64, id: u32) -> u64 {
    rng::key(seed, rng::DOMAIN_EMIT, frame, id as u64)
}

/// The per-frame thinning offset φ ∈ [0, requested).
#[inline]
pub(crate) fn thinning_offset(seed: u64, frame: u64, requested: u64) -> u64 {
    rng::below(rng::key(seed, rng::DOMAIN_THIN, frame, 0), 0, requested)
}

/// Particles kept by the triangle whose counts end at cumulative `c_prev`, `c`.
#[inline]
pub(crate) fn thinned(c_prev: u64, c: u64, free: u64, requested: u64, phi: u64) -> u64 {
    let at = |c: u64| (c as u128 * free as u128 + phi as u128) / requested as u128;
    (at(c) - at(c_prev)) as u64
}

/// Emits foam from the back-projected triangles of frame `frame` into `pool` (fast path; see
/// the module docs).
///
/// While the running request fits the pool (the usual case), each triangle is counted and
/// emitted in the same pass; as soon as it would not fit, the pool is rewound to where it was
/// and the thinned two-pass path runs instead. Both give exactly the particles of the rules
/// above.
pub fn emit<'t>(
    params: &Params,
    frame: u64,
    tris: &Triangles<'t>,
    pool: &mut FoamPool,
) -> Result<EmitStats> {
    // The spacing only matters to marching squares.
    let k = SourceConsts::<f32>::new(params, 1.0)?;
    let fk = rng::frame_key(k.seed, rng::DOMAIN_EMIT, frame);
    let n = tris.len();
    let tris = &resliced(tris);
    let free = pool.free() as u64;
    let mark = pool.mark();
    let mut stats = EmitStats { triangles: n, ..EmitStats::default() };
    let mut requested = 0u64;
    let mut fits = true;
    for i in 0..n {
        let key = rng::stream_key(fk, tris.id[i] as u64);
        let c = count(&k, key, tris, i);
        stats.capped += (c == k.max_per_triangle && c > 0) as usize;
        requested += c as u64;
        if requested > free {
            fits = false;
            break;
        }
        if c > 0 {
            let kind = kind_of(&k, tris, i);
            samples(&k, tris, i, key, c as u64, kind, pool, &mut stats);
        }
    }
    if fits {
        stats.requested = requested as usize;
        return Ok(stats);
    }
    pool.rewind(mark);
    let (requested, capped) = request(&k, fk, tris, 0..n);
    let thin = Thin { free, requested, phi: thinning_offset(k.seed, frame, requested) };
    let mut stats =
        EmitStats { triangles: n, capped, requested: requested as usize, ..EmitStats::default() };
    emit_range(&k, fk, tris, 0..n, 0, Some(thin), pool, &mut stats);
    Ok(stats)
}

/// A pool short of room: `free` slots for `requested` particles, thinning offset `phi`.
#[derive(Clone, Copy)]
struct Thin {
    free: u64,
    requested: u64,
    phi: u64,
}

impl Thin {
    /// Particles kept of those whose cumulative counts run from `c_prev` to `c`.
    fn share(&self, c_prev: u64, c: u64) -> u64 {
        thinned(c_prev, c, self.free, self.requested, self.phi)
    }
}

/// Σn and the number of capped triangles of `range`.
fn request(k: &SourceConsts<f32>, fk: u64, tris: &Triangles, range: Range<usize>) -> (u64, usize) {
    let (mut requested, mut capped) = (0u64, 0usize);
    for i in range {
        let c = count(k, rng::stream_key(fk, tris.id[i] as u64), tris, i);
        capped += (c == k.max_per_triangle && c > 0) as usize;
        requested += c as u64;
    }
    (requested, capped)
}

/// Emits the triangles `range`, whose request before them sums to `cum`, into `pool`: each
/// triangle's n, or under `thin` its share; adds the written, dropped and thinned counts to
/// `stats`.
#[allow(clippy::too_many_arguments)]
fn emit_range(
    k: &SourceConsts<f32>,
    fk: u64,
    tris: &Triangles,
    range: Range<usize>,
    mut cum: u64,
    thin: Option<Thin>,
    pool: &mut FoamPool,
    stats: &mut EmitStats,
) {
    for i in range {
        let key = rng::stream_key(fk, tris.id[i] as u64);
        let c = count(k, key, tris, i) as u64;
        let kind = kind_of(k, tris, i);
        let keep = thin.map_or(c, |t| t.share(cum, cum + c));
        cum += c;
        stats.dropped_capacity += (c - keep) as usize;
        stats.dropped_by_kind[kind as usize] += (c - keep) as usize;
        if keep > 0 {
            samples(k, tris, i, key, keep, kind, pool, stats);
        }
    }
}

/// Every column of `t` re-sliced to exactly its length, so indexing by i < len needs no
/// bounds checks.
fn resliced<'t>(t: &Triangles<'t>) -> Triangles<'t> {
    let n = t.len();
    let c = |s: &'t [f32]| &s[..n];
    let w3 = |v: &[&'t [f32]; 3]| [c(v[0]), c(v[1]), c(v[2])];
    Triangles {
        screen: [w3(&t.screen[0]), w3(&t.screen[1]), w3(&t.screen[2])],
        world: [w3(&t.world[0]), w3(&t.world[1]), w3(&t.world[2])],
        area: c(t.area),
        accel: c(t.accel),
        control: c(t.control),
        vel: w3(&t.vel),
        id: &t.id[..n],
    }
}

/// [`emit`] (METHOD §6 eq. 9–10) through `runner`: the same particles, ids, order and stats.
/// With one chunk it is [`emit`]; with more, the triangles are cut into chunks that first
/// count their request (Σn and the capped triangles), then, with every chunk's share of the
/// free slots known (its request, or when the pool is short its thinned share
/// ⌊(C_end·F + φ)/R⌋ − ⌊(C_start·F + φ)/R⌋, which is the sum of its triangles' shares), write
/// their samples into their own run of free slots; the runs are then closed up in order and
/// numbered. Each triangle's count (one hash) is drawn in both passes, as in [`emit`]'s
/// thinned path.
pub fn emit_with<R: Runner>(
    runner: &mut R,
    params: &Params,
    frame: u64,
    tris: &Triangles,
    pool: &mut FoamPool,
) -> Result<EmitStats> {
    let n = tris.len();
    let chunks = Chunks::new(n, runner.chunks());
    if chunks.used <= 1 {
        return emit(params, frame, tris, pool);
    }
    let k = SourceConsts::<f32>::new(params, 1.0)?;
    let fk = rng::frame_key(k.seed, rng::DOMAIN_EMIT, frame);
    let tris = &resliced(tris);
    let range = |c: usize| c * chunks.per..((c + 1) * chunks.per).min(n);
    let mut jobs: [EmitJob; MAX_CHUNKS] = core::array::from_fn(|c| EmitJob {
        range: if c < chunks.used { range(c) } else { 0..0 },
        ..EmitJob::default()
    });
    let jobs = &mut jobs[..chunks.used];
    runner.for_each(jobs, |j| (j.requested, j.capped) = request(&k, fk, tris, j.range.clone()));
    let requested: u64 = jobs.iter().map(|j| j.requested).sum();
    let free = pool.free() as u64;
    let thin = (requested > free).then(|| Thin {
        free,
        requested,
        phi: thinning_offset(k.seed, frame, requested),
    });
    let mut cum = 0u64;
    for j in jobs.iter_mut() {
        j.cum = cum;
        cum += j.requested;
        j.share = thin.map_or(j.requested, |t| t.share(j.cum, cum)) as usize;
    }
    let mut rest = pool.free_mut();
    let mut work: [(usize, Option<FoamPool>, EmitStats); MAX_CHUNKS] =
        core::array::from_fn(|c| (c, None, EmitStats::default()));
    for (j, w) in jobs.iter().zip(&mut work) {
        let (mine, r) = rest.split_at(j.share);
        rest = r;
        w.1 = Some(FoamPool::new(mine)?);
    }
    let shares = &*jobs;
    runner.for_each(&mut work[..chunks.used], |(c, w, stats)| {
        let (j, w) = (&shares[*c], w.as_mut().expect("one writer per chunk"));
        stats.triangles = j.range.len();
        stats.capped = j.capped;
        stats.requested = j.requested as usize;
        emit_range(&k, fk, tris, j.range.clone(), j.cum, thin, w, stats);
    });
    let mut segments = [(0usize, 0usize); MAX_CHUNKS];
    let mut at = 0;
    for (s, (j, (_, w, _))) in segments.iter_mut().zip(jobs.iter().zip(&work)) {
        *s = (at, w.as_ref().map_or(0, FoamPool::len));
        at += j.share;
    }
    let stats = work[..chunks.used].iter().fold(EmitStats::default(), |a, w| a.merge(w.2));
    pool.adopt(&segments[..chunks.used]);
    Ok(stats)
}

/// One chunk of [`emit_with`]: its triangles, request and share of the free slots.
#[derive(Default)]
struct EmitJob {
    range: Range<usize>,
    requested: u64,
    capped: usize,
    /// Σn of the triangles before the chunk.
    cum: u64,
    share: usize,
}

/// The kind of the foam triangle `i` emits.
#[inline(always)]
fn kind_of(k: &SourceConsts<f32>, tris: &Triangles, i: usize) -> FoamKind {
    let tv = [tris.vel[0][i], tris.vel[1][i], tris.vel[2][i]];
    let speed2 = tv[0] * tv[0] + tv[1] * tv[1] + tv[2] * tv[2];
    if speed2 >= k.wave_speed2 { FoamKind::Wave } else { FoamKind::Surface }
}

/// Samples 0..keep of triangle `i` (stream `key`) into the pool.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn samples(
    k: &SourceConsts<f32>,
    tris: &Triangles,
    i: usize,
    key: u64,
    keep: u64,
    kind: FoamKind,
    pool: &mut FoamPool,
    stats: &mut EmitStats,
) {
    let tv = [tris.vel[0][i], tris.vel[1][i], tris.vel[2][i]];
    let ratio = tris.accel[i] / k.lifetime_accel_ref;
    let ratio = if ratio > 1.0 {
        1.0
    } else if ratio > 0.0 {
        ratio
    } else {
        0.0
    };
    let w0 = [tris.world[0][0][i], tris.world[0][1][i], tris.world[0][2][i]];
    let w1 = [tris.world[1][0][i], tris.world[1][1][i], tris.world[1][2][i]];
    let w2 = [tris.world[2][0][i], tris.world[2][1][i], tris.world[2][2][i]];
    let e1 = [w1[0] - w0[0], w1[1] - w0[1], w1[2] - w0[2]];
    let e2 = [w2[0] - w0[0], w2[1] - w0[1], w2[2] - w0[2]];
    let (mut written, mut bad) = (0usize, 0usize);
    for s in 0..keep {
        let b = 1 + 6 * s;
        let (mut u, mut v) = (rng::unit(key, b), rng::unit(key, b + 1));
        if u + v > 1.0 {
            u = 1.0 - u;
            v = 1.0 - v;
        }
        let pos = [
            w0[0] + u * e1[0] + v * e2[0],
            w0[1] + u * e1[1] + v * e2[1],
            w0[2] + u * e1[2] + v * e2[2],
        ];
        let j = k.velocity_jitter;
        let vel = [
            tv[0] + j * (2.0 * rng::unit(key, b + 2) - 1.0),
            tv[1] + j * (2.0 * rng::unit(key, b + 3) - 1.0),
            tv[2] + j * (2.0 * rng::unit(key, b + 4) - 1.0),
        ];
        let life = k.lifetime_min + ratio * rng::unit(key, b + 5) * k.lifetime_span;
        if pool.push_new(pos, vel, life, kind) {
            written += 1;
        } else {
            bad += 1;
        }
    }
    stats.emitted += written;
    stats.emitted_by_kind[kind as usize] += written;
    stats.dropped_non_finite += bad;
    stats.dropped_by_kind[kind as usize] += bad;
}

/// n of triangle `i` with stream key `key` (after the cap).
#[inline(always)]
fn count(k: &SourceConsts<f32>, key: u64, t: &Triangles, i: usize) -> u32 {
    let area = match k.emission_area {
        EmissionArea::Screen => t.area[i],
        EmissionArea::World => {
            let w = |v: usize, c: usize| t.world[v][c][i];
            let e1 = [w(1, 0) - w(0, 0), w(1, 1) - w(0, 1), w(1, 2) - w(0, 2)];
            let e2 = [w(2, 0) - w(0, 0), w(2, 1) - w(0, 1), w(2, 2) - w(0, 2)];
            let cx = e1[1] * e2[2] - e1[2] * e2[1];
            let cy = e1[2] * e2[0] - e1[0] * e2[2];
            let cz = e1[0] * e2[1] - e1[1] * e2[0];
            0.5 * crate::real::sqrt_f32(cx * cx + cy * cy + cz * cz)
        }
    };
    let e = k.weber_weight * t.control[i] * t.accel[i] * (area / k.reference_area);
    let positive = e > 0.0;
    if !positive {
        return 0;
    }
    // ⌊y⌋ ≥ C ⇔ y ≥ C for the integer-valued C = n_max as f32, and below it y ≥ 0 truncates
    // to ⌊y⌋: the same count as floorf, without the libm call.
    let y = e + rng::unit(key, 0);
    if y >= k.max_per_triangle as f32 { k.max_per_triangle } else { y as u32 }
}
