use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::params::Params;
use crate::project::{ProjectConsts, ProjectStats};
use crate::real::Real;
use crate::water::{AccelSource, WaterView};

/// One projected water particle (METHOD eq. 2–3).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefProjected<R> {
    /// xp in pixels.
    pub xp: R,
    /// yp in pixels.
    pub yp: R,
    /// zp = z'.
    pub zp: R,
    /// rp in pixels.
    pub rp: R,
    /// d = |Δv|.
    pub dv: R,
    /// Index of the water particle.
    pub src: u32,
}

/// Reference projection (METHOD eq. 1–3): writes the kept particles to `out[..kept]` in
/// index order; culling rules as in [`crate::project`].
pub fn project<R: Real>(
    camera: &Camera,
    params: &Params,
    water: &WaterView,
    out: &mut [RefProjected<R>],
) -> Result<ProjectStats> {
    water.check()?;
    if out.len() < water.len() {
        return Err(Error::TooManyParticles { count: water.len(), capacity: out.len() });
    }
    let k = ProjectConsts::<R>::new(camera, params)?;
    let f = R::from_f32;
    let mut s = ProjectStats { input: water.len(), ..ProjectStats::default() };
    for i in 0..water.len() {
        let (x, y, z) = (f(water.x[i]), f(water.y[i]), f(water.z[i]));
        let v = [f(water.vx[i]), f(water.vy[i]), f(water.vz[i])];
        let dv = match water.accel {
            AccelSource::PrevVelocity { vx, vy, vz } => {
                let d = [v[0] - f(vx[i]), v[1] - f(vy[i]), v[2] - f(vz[i])];
                (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
            }
            AccelSource::Magnitude(d) => f(d[i]),
        };
        let finite = [x, y, z, v[0], v[1], v[2], dv].iter().all(|c| c.is_finite());
        if !finite || !(dv >= R::ZERO) {
            s.invalid += 1;
            continue;
        }
        // Eq. 1.
        let row = |r: [R; 4]| r[0] * x + r[1] * y + r[2] * z + r[3];
        let (xc, yc, zc, w) = (row(k.p[0]), row(k.p[1]), row(k.p[2]), row(k.p[3]));
        if !(w > R::ZERO && zc >= R::ZERO - w) {
            s.behind += 1;
            continue;
        }
        // Eq. 2 (no divide on z) and eq. 3.
        let half = R::from_f32(0.5);
        let two_w = R::from_f32(2.0) * w;
        let xp = k.width * (half + xc / two_w);
        let yp = k.height * (half + yc / two_w);
        let rp = k.radius_x / w;
        let rp2 = rp * rp;
        let sound = xp.is_finite()
            && yp.is_finite()
            && zc.is_finite()
            && rp2.is_finite()
            && rp2 > R::ZERO
            && (zc - k.radius_z).is_finite();
        if !sound {
            s.degenerate += 1;
            continue;
        }
        if !(xp >= R::ZERO - rp && xp <= k.width + rp && yp >= R::ZERO - rp && yp <= k.height + rp)
        {
            s.outside += 1;
            continue;
        }
        out[s.kept] = RefProjected { xp, yp, zp: zc, rp, dv, src: i as u32 };
        s.kept += 1;
    }
    Ok(s)
}
