use crate::advect::{AdvectConsts, AdvectInput, AdvectStats, check};
use crate::camera::Camera;
use crate::error::Result;
use crate::foam::{FoamColumns, FoamKind};
use crate::params::Params;
use crate::real::Real;

/// Reference advection (METHOD §8–9, §13) of every particle of `foam`, one particle
/// at a time in precision `R` (the columns are rounded back to f32); see [`crate::advect`].
#[allow(clippy::too_many_arguments)]
pub fn advect<R: Real>(
    camera: &Camera,
    params: &Params,
    u: f32,
    frame: u64,
    dt: f32,
    input: &AdvectInput,
    foam: &mut FoamColumns,
) -> Result<AdvectStats> {
    let len = foam.id.len();
    check(input, foam)?;
    let k = AdvectConsts::<R>::new(camera, params, u, frame, dt)?;
    let f = R::from_f32;
    let z = R::ZERO;
    let mut stats = AdvectStats { dt_clamped: k.dt_clamped, ..AdvectStats::default() };
    for i in 0..len {
        let x = [f(foam.x[i]), f(foam.y[i]), f(foam.z[i])];
        let v = [f(foam.vx[i]), f(foam.vy[i]), f(foam.vz[i])];
        let vw = [0, 1, 2].map(|a| f(input.water_vel[a][i]));
        let kind = foam.kind[i];
        let l = k.lookups(input, x, kind, foam.id[i]);
        let (nx, nv) = match FoamKind::from_u8(kind) {
            Some(FoamKind::Surface) => {
                // v = v_w, plus buoyancy below the visible surface; x += dt·v + noise.
                let sub = l.submerged > z;
                stats.submerged += sub as usize;
                let vs: [R; 3] =
                    core::array::from_fn(|a| if sub { vw[a] + k.buoyancy_dt[a] } else { vw[a] });
                (core::array::from_fn(|a| x[a] + k.dt * vs[a] + l.noise[a]), vs)
            }
            Some(FoamKind::Wave) => {
                // Drag toward the water, then the clamped §9 / §13 correction.
                let mut vd: [R; 3] = core::array::from_fn(|a| v[a] + k.drag * (vw[a] - v[a]));
                let mut force = [z; 3];
                if k.confinement > z
                    && let (Some(om), Some(eta)) = (input.vorticity, input.vorticity_gradient)
                {
                    let om = [0, 1, 2].map(|a| f(om[a][i]));
                    let eta = [0, 1, 2].map(|a| f(eta[a][i]));
                    let len = (eta[0] * eta[0] + eta[1] * eta[1] + eta[2] * eta[2]).sqrt()
                        + k.eta_epsilon;
                    let n = eta.map(|c| c / len);
                    let c = cross(n, om);
                    force = core::array::from_fn(|a| force[a] + k.confinement * c[a]);
                }
                if k.curvature_force > z && input.shape.is_some() {
                    force = core::array::from_fn(|a| force[a] + l.curvature_force[a]);
                }
                if k.angular > z
                    && let Some(om) = input.angular_velocity
                {
                    let c = cross([0, 1, 2].map(|a| f(om[a][i])), vw);
                    force = core::array::from_fn(|a| force[a] + k.angular * c[a]);
                }
                if k.confinement > z || k.curvature_force > z || k.angular > z {
                    let dv = force.map(|c| k.dt * c);
                    let len2 = dv[0] * dv[0] + dv[1] * dv[1] + dv[2] * dv[2];
                    let over = len2 > k.max_dv * k.max_dv;
                    stats.clamped += over as usize;
                    let scale = k.max_dv / len2.sqrt();
                    vd = core::array::from_fn(|a| vd[a] + if over { dv[a] * scale } else { dv[a] });
                }
                let mut xw: [R; 3] = core::array::from_fn(|a| x[a] + k.dt * vd[a]);
                if k.blend > z {
                    let (q, moved) = correct(&k, input, xw);
                    stats.corrected += moved as usize;
                    xw = q;
                }
                (xw, vd)
            }
            Some(FoamKind::Spray) => (
                core::array::from_fn(|a| x[a] + k.dt * (v[a] + k.half_g_dt[a])),
                core::array::from_fn(|a| v[a] + k.g_dt[a]),
            ),
            None => (x, v),
        };
        if let Some(kind) = FoamKind::from_u8(kind) {
            stats.by_kind[kind as usize] += 1;
        }
        let (nx, nv) = (nx.map(R::to_f32), nv.map(R::to_f32));
        if nx.iter().chain(&nv).all(|c| c.is_finite()) {
            [foam.x[i], foam.y[i], foam.z[i]] = nx;
            [foam.vx[i], foam.vy[i], foam.vz[i]] = nv;
        } else {
            stats.non_finite += 1;
        }
    }
    Ok(stats)
}

fn cross<R: Real>(a: [R; 3], b: [R; 3]) -> [R; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// §9d for one wave-foam position: blend its depth toward the visible surface and
/// back-project. Returns the position and whether it moved.
#[inline]
fn correct<R: Real>(k: &AdvectConsts<R>, input: &AdvectInput, p: [R; 3]) -> ([R; 3], bool) {
    let Some(sp) = k.project(p) else { return (p, false) };
    let Some(n) = k.node(sp[0], sp[1]) else { return (p, false) };
    let z = R::from_f32(input.maps.depth[n]);
    let gap = z - sp[2];
    let far = gap > k.tolerance || gap < R::ZERO - k.tolerance;
    if !(z.is_finite() && far) {
        return (p, false);
    }
    let q = k.unproject([sp[0], sp[1], sp[2] + k.blend * gap]);
    if q.iter().all(|c| c.is_finite()) { (q, true) } else { (p, false) }
}
