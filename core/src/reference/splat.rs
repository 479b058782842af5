use crate::camera::Camera;
use crate::error::Result;
use crate::grid::ScreenGrid;
use crate::params::Params;
use crate::real::Real;
use crate::splat::{SplatConsts, SplatStats};
use crate::water::WaterView;

use super::RefProjected;

/// Screen maps in precision `R` (row-major, `grid.nodes()` entries each). Initialise depth to
/// +∞ and the rest to 0 before [`splat`].
#[derive(Debug)]
pub struct RefMaps<'a, R> {
    /// Grid dimensions.
    pub grid: ScreenGrid,
    /// Z.
    pub depth: &'a mut [R],
    /// D.
    pub accel: &'a mut [R],
    /// Velocity x of the front-most particle.
    pub vel_x: &'a mut [R],
    /// Velocity y.
    pub vel_y: &'a mut [R],
    /// Velocity z.
    pub vel_z: &'a mut [R],
}

/// Reference splat (METHOD eq. 4–5) of `particles` in order; see [`crate::splat`]. Returns the
/// counts (`tiles_occupied` is left 0: the reference has no tiles).
pub fn splat<R: Real>(
    camera: &Camera,
    params: &Params,
    particles: &[RefProjected<R>],
    water: &WaterView,
    maps: &mut RefMaps<R>,
) -> Result<SplatStats> {
    water.check()?;
    let k = SplatConsts::<R>::new(camera, params)?;
    let (nx, ny) = (maps.grid.nx, maps.grid.ny);
    let h = k.spacing;
    let mut s = SplatStats::default();
    for p in particles {
        s.particles += 1;
        let (Some((i0, i1)), Some((j0, j1))) =
            (k.node_span(p.xp, p.rp, 0, nx - 1), k.node_span(p.yp, p.rp, 0, ny - 1))
        else {
            continue;
        };
        let rp2 = p.rp * p.rp;
        let slope = k.radius_z / p.rp;
        let src = p.src as usize;
        for j in j0..=j1 {
            for i in i0..=i1 {
                let dx = R::from_usize(i) * h - p.xp;
                let dy = R::from_usize(j) * h - p.yp;
                let q2 = dx * dx + dy * dy;
                if !(q2 <= rp2) {
                    continue;
                }
                s.node_hits += 1;
                // Eq. 4 as rz·√(1 − q²/rp²) = (rz/rp)·√(rp² − q²): one divide per particle
                // instead of one per node; eq. 5: keep the front-most.
                let z = p.zp - slope * (rp2 - q2).sqrt();
                let n = j * nx + i;
                if z < maps.depth[n] {
                    s.node_writes += 1;
                    maps.depth[n] = z;
                    maps.accel[n] = p.dv;
                    maps.vel_x[n] = R::from_f32(water.vx[src]);
                    maps.vel_y[n] = R::from_f32(water.vy[src]);
                    maps.vel_z[n] = R::from_f32(water.vz[src]);
                }
            }
        }
    }
    Ok(s)
}
