//! Reference screen-space foam density (METHOD §10), one particle at a time in precision `R`
//! over the same buffers as the fast path (values are rounded to f32 where they are stored);
//! see [`crate::density`] for the method and the tolerance contract.

use crate::camera::Camera;
use crate::density::{
    DensityBuffers, DensityConsts, DensityStats, STATE_NEW, STATE_REMOVE, check, compact,
    count_state, is_counted,
};
use crate::error::Result;
use crate::foam::FoamPool;
use crate::grid::Maps;
use crate::params::{DensityRemoval, Params};
use crate::real::Real;

/// Reference density stage in precision `R`: projection and visibility, ρ, removal,
/// spreading, hidden ageing and compaction, as [`crate::density::density`] does them.
pub fn density<R: Real>(
    camera: &Camera,
    params: &Params,
    frame: u64,
    dt: f32,
    maps: &Maps,
    bufs: &mut DensityBuffers,
    pool: &mut FoamPool,
) -> Result<DensityStats> {
    let n = pool.len();
    check(camera, maps, bufs, n)?;
    let k = DensityConsts::<R>::new(camera, params, frame, dt)?;
    let f = R::from_f32;
    let c = &mut bufs.cols;
    let mut stats = DensityStats::default();

    // Steps 1–2: project, visibility gate, fading.
    let v = pool.view();
    for i in 0..n {
        let s = k.geom.project([f(v.x[i]), f(v.y[i]), f(v.z[i])]);
        if let Some(s) = s {
            [c.xp[i], c.yp[i], c.zp[i]] = s.map(R::to_f32);
        }
        let s = s.map(|s| s.map(|v| f(v.to_f32())));
        c.state[i] = k.classify(maps, s, f(v.life[i]), f(v.age[i]));
        count_state(c.state[i], &mut stats);
    }

    // Step 3: ρ_ij = Σ K(q) over the counted particles, and RandomNewFirst's ρ_new over the
    // new ones.
    let (nx, ny) = k.geom.nodes;
    let h = k.span.spacing;
    bufs.rho.fill(0.0);
    if k.removal == DensityRemoval::RandomNewFirst {
        bufs.rho_new.fill(0.0);
    }
    for i in (0..n).filter(|&i| is_counted(c.state[i])) {
        let (xp, yp) = (f(c.xp[i]), f(c.yp[i]));
        let (Some((i0, i1)), Some((j0, j1))) =
            (k.span.node_span(xp, k.radius, 0, nx - 1), k.span.node_span(yp, k.radius, 0, ny - 1))
        else {
            continue;
        };
        // STATE_NEW is set under RandomNewFirst only.
        let new = c.state[i] & STATE_NEW != 0;
        for row in j0..=j1 {
            for col in i0..=i1 {
                let w = k.kernel(R::from_usize(col) * h - xp, R::from_usize(row) * h - yp);
                let r = &mut bufs.rho[row * nx + col];
                *r = (f(*r) + w).to_f32();
                if new {
                    let r = &mut bufs.rho_new[row * nx + col];
                    *r = (f(*r) + w).to_f32();
                }
            }
        }
    }

    // Step 4, KeepLongest: sort the counted particles by (node, life desc, id), keep the
    // first N of each node.
    if let DensityRemoval::KeepLongest { per_node } = k.removal {
        let mut m = 0;
        for i in (0..n).filter(|&i| is_counted(c.state[i])) {
            bufs.order[m] = i as u32;
            m += 1;
        }
        let order = &mut bufs.order[..m];
        order.sort_unstable_by(|&a, &b| {
            let (a, b) = (a as usize, b as usize);
            (c.state[a].cmp(&c.state[b]))
                .then(v.life[b].total_cmp(&v.life[a]))
                .then(v.id[a].cmp(&v.id[b]))
        });
        let mut rank = 0;
        for r in 0..m {
            let node = |r: usize| c.state[order[r] as usize] & !STATE_REMOVE;
            let same = r > 0 && node(r) == node(r - 1);
            rank = if same { rank + 1 } else { 0 };
            if rank >= per_node as usize {
                c.state[order[r] as usize] |= STATE_REMOVE;
            }
        }
    }

    // Steps 4 (Random), 5 and 1's hidden ageing, particle by particle.
    let foam = pool.live_mut();
    for i in 0..n {
        let st = c.state[i];
        if is_counted(st) {
            let (xp, yp, zp) = (f(c.xp[i]), f(c.yp[i]), f(c.zp[i]));
            let [r, gx, gy] = k.sample(bufs.rho, xp, yp);
            c.rho_f[i] = r.to_f32();
            stats.max_density = stats.max_density.max(r.to_f32());
            if k.random_remove(st, foam.id[i], r, || k.bilinear(bufs.rho_new, xp, yp)) {
                c.state[i] = st | STATE_REMOVE;
            }
            // Δs = −λ_ρ·h·∇ρ/(ρ_f + 1); Δx = Q(s + Δs) − Q(s).
            let scale = R::ZERO - k.spread / (r + R::ONE);
            let ds = [gx * scale, gy * scale];
            let stays = !k.deletes(c.state[i], f(foam.age[i]));
            if k.spreads() && stays && (ds[0] != R::ZERO || ds[1] != R::ZERO) {
                let a = k.geom.unproject([xp + ds[0], yp + ds[1], zp]);
                let b = k.geom.unproject([xp, yp, zp]);
                let x = [f(foam.x[i]), f(foam.y[i]), f(foam.z[i])];
                let vel = [f(foam.vx[i]), f(foam.vy[i]), f(foam.vz[i])];
                let new_x: [f32; 3] = core::array::from_fn(|a_| (x[a_] + (a[a_] - b[a_])).to_f32());
                let new_v: [f32; 3] = if k.velocity > R::ZERO {
                    core::array::from_fn(|a_| (vel[a_] + k.velocity * (a[a_] - b[a_])).to_f32())
                } else {
                    vel.map(R::to_f32)
                };
                if new_x.iter().chain(&new_v).all(|v| v.is_finite()) {
                    [foam.x[i], foam.y[i], foam.z[i]] = new_x;
                    [foam.vx[i], foam.vy[i], foam.vz[i]] = new_v;
                    stats.spread += 1;
                } else {
                    stats.guarded += 1;
                }
            }
        }
        let (life, change) = k.age_or_fade(c.state[i], f(foam.life[i]), f(foam.age[i]));
        foam.life[i] = life.to_f32();
        stats.count(change);
    }

    // Deletion of the removed particles when they do not fade.
    stats.removed = compact(&k, &c.state[..n], pool);
    Ok(stats)
}
