//! Splat stage (METHOD §1 eq. 4–5): every projected particle writes the nodes (i, j) with
//! (ih − xp)² + (jh − yp)² ≤ rp² a hemisphere depth z* = zp − rz·√(1 − q²/rp²); where z* is
//! in front of the stored depth, the node takes z*, the particle's d (map D) and its water
//! velocity. Particles are visited in index order and only a strictly nearer z* wins, so ties
//! go to the lower particle index whatever the thread count.
//!
//! Nodes tested per particle: the bounding box ⌊(xp − rp)/h⌋ − 1 ..= ⌈(xp + rp)/h⌉ + 1 (and
//! likewise in y), clipped to the screen, which contains every node inside the circle; the
//! fast path runs `f32x8` windows along each row of it. Each band first clears the tiles the
//! previous frame occupied and then sets the bit of every tile a footprint covers.
//!
//! **Tolerance contract**: bit-identical maps and counts to
//! [`crate::reference::splat`]`::<f32>` (same operations in the same order, no fusing).

use crate::camera::Camera;
use crate::error::Result;
use crate::grid::{MapsMut, ScreenGrid};
use crate::lane::{Lane, Wide};
use crate::params::Params;
use crate::project::ProjectConsts;
use crate::real::Real;
use crate::water::WaterView;
use crate::workspace::Projected;

/// What the splat stage did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SplatStats {
    /// Particles splatted (summed over bands, so a particle spanning two bands counts twice).
    pub particles: usize,
    /// (particle, node) pairs inside a footprint (eq. 4).
    pub node_hits: usize,
    /// Node writes that won the depth test (eq. 5).
    pub node_writes: usize,
    /// Tiles holding a covered node.
    pub tiles_occupied: usize,
}

impl SplatStats {
    /// Sums the counts of disjoint bands.
    pub fn merge(self, o: Self) -> Self {
        Self {
            particles: self.particles + o.particles,
            node_hits: self.node_hits + o.node_hits,
            node_writes: self.node_writes + o.node_writes,
            tiles_occupied: self.tiles_occupied + o.tiles_occupied,
        }
    }
}

/// Per-frame constants of eq. 4–5 in precision `R`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SplatConsts<R> {
    /// The node grid.
    pub grid: ScreenGrid,
    /// Node spacing h.
    pub spacing: R,
    /// rz of eq. 3.
    pub radius_z: R,
}

impl<R: Real> SplatConsts<R> {
    /// Constants for a camera and parameters.
    pub fn new(camera: &Camera, params: &Params) -> Result<Self> {
        let k = ProjectConsts::<R>::new(camera, params)?;
        let grid = camera.grid();
        Ok(Self { grid, spacing: R::from_f32(grid.spacing), radius_z: k.radius_z })
    }

    /// Inclusive node range of the bounding box of a footprint along one axis, clipped to
    /// `lo..=hi`; `None` when empty.
    #[inline]
    pub fn node_span(&self, centre: R, rp: R, lo: usize, hi: usize) -> Option<(usize, usize)> {
        let a = ((centre - rp) / self.spacing).floor_i64().saturating_sub(1);
        let b = ((centre + rp) / self.spacing).ceil_i64().saturating_add(1);
        let a = a.max(lo as i64);
        let b = b.min(hi as i64);
        (a <= b).then_some((a as usize, b as usize))
    }
}

/// One particle as the splat reads it: its projection and its water velocity. Drivers that bin
/// particles copy these into the bins so the splat streams through memory whatever the input
/// order.
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub struct SplatParticle {
    /// xp in pixels.
    pub xp: f32,
    /// yp in pixels.
    pub yp: f32,
    /// zp = z'.
    pub zp: f32,
    /// rp in pixels.
    pub rp: f32,
    /// d = |Δv|.
    pub dv: f32,
    /// Water velocity.
    pub vel: [f32; 3],
}

impl SplatParticle {
    /// Projected particle `p` with the velocity of its source water particle.
    #[inline]
    pub fn gather(proj: &Projected, velocity: [&[f32]; 3], p: usize) -> Self {
        let s = proj.src[p] as usize;
        Self {
            xp: proj.xp[p],
            yp: proj.yp[p],
            zp: proj.zp[p],
            rp: proj.rp[p],
            dv: proj.dv[p],
            vel: [velocity[0][s], velocity[1][s], velocity[2][s]],
        }
    }
}

/// Splats `order` (increasing indices into `proj`) into one band of the maps with the fast
/// path, after clearing the band's previously occupied tiles. `velocity` are the water velocity
/// columns `proj.src` indexes.
pub fn splat_band(
    k: &SplatConsts<f32>,
    proj: &Projected,
    velocity: [&[f32]; 3],
    order: impl Iterator<Item = usize>,
    maps: &mut MapsMut,
) -> SplatStats {
    maps.clear_occupied();
    let mut stats = SplatStats::default();
    for p in order {
        let particle = SplatParticle::gather(proj, velocity, p);
        splat_clipped(k, &particle, (0, usize::MAX), maps, &mut stats);
    }
    stats.tiles_occupied = maps.occupied_tiles();
    stats
}

/// Splats `particle` into the nodes of `maps`' rows whose column lies in `cols` (inclusive),
/// adding to `stats`. The building block of [`splat_band`] and of drivers that bin particles
/// by tile for cache locality: as long as every node sees its particles in increasing index
/// order, any partition of the screen gives the maps of [`splat_band`] bit for bit. Call
/// [`MapsMut::clear_occupied`] on the band first.
#[inline]
pub fn splat_clipped(
    k: &SplatConsts<f32>,
    particle: &SplatParticle,
    cols: (usize, usize),
    maps: &mut MapsMut,
    stats: &mut SplatStats,
) {
    stats.particles += 1;
    if maps.rows == 0 {
        return;
    }
    if k.grid.nx >= <Wide as Lane>::WIDTH {
        splat_particle::<Wide>(k, particle, cols, maps, stats);
    } else {
        splat_particle::<f32>(k, particle, cols, maps, stats);
    }
}

/// Splats every projected particle into the whole screen (fast path).
pub fn splat(
    camera: &Camera,
    params: &Params,
    proj: &Projected,
    water: &WaterView,
    maps: &mut MapsMut,
) -> Result<SplatStats> {
    water.check()?;
    let k = SplatConsts::<f32>::new(camera, params)?;
    Ok(splat_band(&k, proj, [water.vx, water.vy, water.vz], 0..proj.len(), maps))
}

#[inline(always)]
fn splat_particle<L: Lane>(
    k: &SplatConsts<f32>,
    particle: &SplatParticle,
    cols: (usize, usize),
    maps: &mut MapsMut,
    stats: &mut SplatStats,
) {
    let SplatParticle { xp, yp, zp, rp, dv, vel } = *particle;
    let nx = k.grid.nx;
    let Some((i_lo, i_hi)) = k.node_span(xp, rp, cols.0, cols.1.min(nx - 1)) else {
        return;
    };
    let Some((j_lo, j_hi)) = k.node_span(yp, rp, maps.row0, maps.row0 + maps.rows - 1) else {
        return;
    };
    let (vx, vy, vz) = (L::splat(vel[0]), L::splat(vel[1]), L::splat(vel[2]));
    let (h, rp2) = (k.spacing, rp * rp);
    let (lx, lzp, lrz, ld) = (L::splat(xp), L::splat(zp), L::splat(k.radius_z), L::splat(dv));
    let (lh, lrp2, one, lhi) = (L::splat(h), L::splat(rp2), L::splat(1.0), L::splat(i_hi as f32));
    for j in j_lo..=j_hi {
        let dy = j as f32 * h - yp;
        let dy2 = dy * dy;
        if dy2 > rp2 {
            continue;
        }
        let row = (j - maps.row0) * nx;
        let mut i = i_lo;
        while i <= i_hi {
            // Shift the last window left to stay inside the row; lanes before `i` are masked.
            let s = i.min(nx - L::WIDTH);
            let idx = L::ramp(s as f32);
            let dx = idx * lh - lx;
            let q2 = dx * dx + L::splat(dy2);
            let inside = q2.le(lrp2) & idx.ge(L::splat(i as f32)) & idx.le(lhi);
            let inside_bits = L::bits(inside);
            if inside_bits != 0 {
                let z_new = lzp - lrz * (one - q2 / lrp2).sqrt();
                let at = row + s;
                let z_old = L::load(&maps.depth[at..]);
                let win = inside & z_new.lt(z_old);
                let win_bits = L::bits(win);
                // Behind everything written so far: the other maps keep their values.
                if win_bits != 0 {
                    L::select(win, z_new, z_old).store(&mut maps.depth[at..]);
                    L::select(win, ld, L::load(&maps.accel[at..])).store(&mut maps.accel[at..]);
                    L::select(win, vx, L::load(&maps.vel_x[at..])).store(&mut maps.vel_x[at..]);
                    L::select(win, vy, L::load(&maps.vel_y[at..])).store(&mut maps.vel_y[at..]);
                    L::select(win, vz, L::load(&maps.vel_z[at..])).store(&mut maps.vel_z[at..]);
                }
                stats.node_hits += inside_bits.count_ones() as usize;
                stats.node_writes += win_bits.count_ones() as usize;
                let first = s + inside_bits.trailing_zeros() as usize;
                let final_lane = s + 31 - inside_bits.leading_zeros() as usize;
                maps.mark(j, first, final_lane);
            }
            i = s + L::WIDTH;
        }
    }
}
