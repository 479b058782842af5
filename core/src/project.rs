//! Projection stage (METHOD §1 eq. 1–3): every water particle → (xp, yp, zp), d = |Δv| and the
//! projected radius rp, written compacted into [`ProjectedMut`].
//!
//! A particle is skipped, counted and never written when
//! - an input is not finite or the given |Δv| is negative (`invalid`);
//! - w ≤ 0 or it lies in front of the near plane, z' < −w (`behind`);
//! - xp, yp, zp or rp² is not finite, rp² underflows to 0, or zp − rz overflows
//!   (`degenerate`);
//! - it lies outside the screen by more than rp (`outside`).
//!
//! The categories are tested in that order.
//!
//! **Tolerance contract**: the fast path performs the same IEEE operations in the same order as
//! [`crate::reference::project`]`::<f32>` (no fused multiply-add, correctly rounded division and
//! square root), so its output and counts are bit-identical to it.

use crate::camera::Camera;
use crate::error::Result;
use crate::lane::{Lane, Wide, ones};
use crate::params::Params;
use crate::real::Real;
use crate::water::{AccelSource, WaterView};
use crate::workspace::ProjectedMut;
use core::ops::Range;

/// What the projection stage did (METHOD §1).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ProjectStats {
    /// Water particles given.
    pub input: usize,
    /// Particles written to the projected columns.
    pub kept: usize,
    /// Skipped: a non-finite input or a negative |Δv|.
    pub invalid: usize,
    /// Skipped: behind the camera or in front of the near plane.
    pub behind: usize,
    /// Skipped: projected values overflow or the footprint underflows.
    pub degenerate: usize,
    /// Skipped: outside the screen by more than rp.
    pub outside: usize,
}

impl ProjectStats {
    /// Particles skipped for any reason.
    pub fn culled(&self) -> usize {
        self.invalid + self.behind + self.degenerate + self.outside
    }

    /// Sums counts of disjoint particle ranges.
    pub fn merge(self, o: Self) -> Self {
        Self {
            input: self.input + o.input,
            kept: self.kept + o.kept,
            invalid: self.invalid + o.invalid,
            behind: self.behind + o.behind,
            degenerate: self.degenerate + o.degenerate,
            outside: self.outside + o.outside,
        }
    }
}

/// Per-frame constants of eq. 1–3 in precision `R`, shared by the fast path (`R = f32`) and the
/// reference so both start from identical numbers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProjectConsts<R> {
    /// Rows of P: `p[k][l]` = p_kl.
    pub p: [[R; 4]; 4],
    /// Screen width W.
    pub width: R,
    /// Screen height H.
    pub height: R,
    /// Numerator of eq. 3: rp = `radius_x` / w, with `radius_x` = r·W·f·|p₁·|, f = ½ when
    /// `radius_ndc_half`.
    pub radius_x: R,
    /// rz = r·|p₃·| of eq. 3 (independent of w).
    pub radius_z: R,
}

impl<R: Real> ProjectConsts<R> {
    /// Constants for a camera and parameters (validated).
    pub fn new(camera: &Camera, params: &Params) -> Result<Self> {
        params.validate()?;
        let mut p = [[R::ZERO; 4]; 4];
        for (k, row) in p.iter_mut().enumerate() {
            for (l, v) in row.iter_mut().enumerate() {
                *v = R::from_f32(camera.p_entry(k, l));
            }
        }
        let norm = |r: [R; 4]| (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
        let g = camera.grid();
        let r = R::from_f32(params.particle_radius);
        let w = R::from_f32(g.width);
        let f = if params.radius_ndc_half { R::from_f32(0.5) } else { R::ONE };
        Ok(Self {
            p,
            width: w,
            height: R::from_f32(g.height),
            radius_x: r * w * f * norm(p[0]),
            radius_z: r * norm(p[2]),
        })
    }
}

/// Projects water particles `range` into `out` (starting at `out[0]`) with the fast path and
/// returns the counts; `out` must hold `range.len()` entries. `src` gets the global index.
pub fn project_range(
    k: &ProjectConsts<f32>,
    water: &WaterView,
    range: Range<usize>,
    out: &mut ProjectedMut,
) -> ProjectStats {
    debug_assert!(out.capacity() >= range.len());
    let mut stats = ProjectStats { input: range.len(), ..ProjectStats::default() };
    let mut i = range.start;
    while i + <Wide as Lane>::WIDTH <= range.end {
        project_lanes::<Wide>(k, water, i, out, &mut stats);
        i += <Wide as Lane>::WIDTH;
    }
    while i < range.end {
        project_lanes::<f32>(k, water, i, out, &mut stats);
        i += 1;
    }
    stats
}

/// Projects every particle of `water` into `out` (fast path). Errors when `out` is too small
/// or the parameters are invalid.
pub fn project(
    camera: &Camera,
    params: &Params,
    water: &WaterView,
    out: &mut ProjectedMut,
) -> Result<ProjectStats> {
    water.check()?;
    if out.capacity() < water.len() {
        return Err(crate::Error::TooManyParticles {
            count: water.len(),
            capacity: out.capacity(),
        });
    }
    let k = ProjectConsts::<f32>::new(camera, params)?;
    Ok(project_range(&k, water, 0..water.len(), out))
}

#[inline(always)]
fn project_lanes<L: Lane>(
    k: &ProjectConsts<f32>,
    water: &WaterView,
    i: usize,
    out: &mut ProjectedMut,
    stats: &mut ProjectStats,
) {
    let (x, y, z) = (L::load(&water.x[i..]), L::load(&water.y[i..]), L::load(&water.z[i..]));
    let (vx, vy, vz) = (L::load(&water.vx[i..]), L::load(&water.vy[i..]), L::load(&water.vz[i..]));
    let dv = match water.accel {
        AccelSource::PrevVelocity { vx: px, vy: py, vz: pz } => {
            let (dx, dy, dz) =
                (vx - L::load(&px[i..]), vy - L::load(&py[i..]), vz - L::load(&pz[i..]));
            (dx * dx + dy * dy + dz * dz).sqrt()
        }
        AccelSource::Magnitude(d) => L::load(&d[i..]),
    };
    let valid = x.finite()
        & y.finite()
        & z.finite()
        & vx.finite()
        & vy.finite()
        & vz.finite()
        & dv.finite()
        & dv.ge(L::splat(0.0));
    let row =
        |r: [f32; 4]| L::splat(r[0]) * x + L::splat(r[1]) * y + L::splat(r[2]) * z + L::splat(r[3]);
    let (xc, yc, zc, w) = (row(k.p[0]), row(k.p[1]), row(k.p[2]), row(k.p[3]));
    let front = w.gt(L::splat(0.0)) & zc.ge(L::splat(0.0) - w);
    let two_w = L::splat(2.0) * w;
    let xp = L::splat(k.width) * (L::splat(0.5) + xc / two_w);
    let yp = L::splat(k.height) * (L::splat(0.5) + yc / two_w);
    let rp = L::splat(k.radius_x) / w;
    let rp2 = rp * rp;
    let sound = xp.finite()
        & yp.finite()
        & zc.finite()
        & rp2.finite()
        & rp2.gt(L::splat(0.0))
        & (zc - L::splat(k.radius_z)).finite();
    let inside = xp.ge(L::splat(0.0) - rp)
        & xp.le(L::splat(k.width) + rp)
        & yp.ge(L::splat(0.0) - rp)
        & yp.le(L::splat(k.height) + rp);
    let lanes = (1u32 << L::WIDTH) - 1;
    let valid = L::bits(valid);
    let front = valid & L::bits(front);
    let sound = front & L::bits(sound);
    let kept = sound & L::bits(inside);
    let n = stats.kept;
    if kept == lanes {
        // Every lane kept (the common case): whole-vector stores, no counts to update.
        xp.store(&mut out.xp[n..]);
        yp.store(&mut out.yp[n..]);
        zc.store(&mut out.zp[n..]);
        rp.store(&mut out.rp[n..]);
        dv.store(&mut out.dv[n..]);
        for (k, s) in out.src[n..n + L::WIDTH].iter_mut().enumerate() {
            *s = (i + k) as u32;
        }
        stats.kept = n + L::WIDTH;
        return;
    }
    stats.invalid += ones(lanes & !valid);
    stats.behind += ones(valid & !front);
    stats.degenerate += ones(front & !sound);
    stats.outside += ones(sound & !kept);
    let mut bits = kept;
    let mut n = n;
    while bits != 0 {
        let lane = bits.trailing_zeros() as usize;
        bits &= bits - 1;
        out.xp[n] = xp.lane(lane);
        out.yp[n] = yp.lane(lane);
        out.zp[n] = zc.lane(lane);
        out.rp[n] = rp.lane(lane);
        out.dv[n] = dv.lane(lane);
        out.src[n] = (i + lane) as u32;
        n += 1;
    }
    stats.kept = n;
}
