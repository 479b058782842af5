use crate::camera::Camera;
use crate::curvature::{CurvatureConsts, CurvatureStats};
use crate::error::{Error, Result};
use crate::params::Params;
use crate::real::Real;

/// Output of [`curvature`] in precision `R`, `grid.nodes()` entries each, row-major.
#[derive(Debug)]
pub struct RefCurvatureMut<'a, R> {
    /// H (1/eye-space length).
    pub curvature: &'a mut [R],
    /// View-space unit normal x.
    pub normal_x: &'a mut [R],
    /// Normal y.
    pub normal_y: &'a mut [R],
    /// Normal z.
    pub normal_z: &'a mut [R],
}

fn jump<R: Real>(d: R, zmax: R) -> bool {
    d > zmax || d < R::ZERO - zmax
}

/// Reference curvature (METHOD §2, see [`crate::curvature`]) of the depth map `depth` (z', +∞
/// where empty) at every node, no tiles. Returns `nodes_computed` = every node and
/// `nodes_defined`; the tile counts are 0.
pub fn curvature<R: Real>(
    camera: &Camera,
    params: &Params,
    depth: &[R],
    out: &mut RefCurvatureMut<R>,
) -> Result<CurvatureStats> {
    let k = CurvatureConsts::<R>::new(camera, params)?;
    let (nx, ny) = (k.grid.nx, k.grid.ny);
    let n = k.grid.nodes();
    let lens = [
        ("depth", depth.len()),
        ("curvature", out.curvature.len()),
        ("normal_x", out.normal_x.len()),
        ("normal_y", out.normal_y.len()),
        ("normal_z", out.normal_z.len()),
    ];
    for (buffer, got) in lens {
        if got < n {
            return Err(Error::BufferTooSmall { buffer, needed: n, got });
        }
    }
    let mut s = CurvatureStats { nodes_computed: n, ..CurvatureStats::default() };
    let (zero, zmax) = (R::ZERO, k.depth_jump);
    for j in 0..ny {
        for i in 0..nx {
            let c = j * nx + i;
            out.curvature[c] = zero;
            out.normal_x[c] = zero;
            out.normal_y[c] = zero;
            out.normal_z[c] = zero;
            if i == 0 || j == 0 || i + 1 == nx || j + 1 == ny {
                continue;
            }
            let z = |di: isize, dj: isize| {
                depth[(j as isize + dj) as usize * nx + (i as isize + di) as usize]
            };
            let (zc, zl, zr, zd, zu) = (z(0, 0), z(-1, 0), z(1, 0), z(0, -1), z(0, 1));
            let (zdl, zdr, zul, zur) = (z(-1, -1), z(1, -1), z(-1, 1), z(1, 1));
            if ![zc, zl, zr, zd, zu, zdl, zdr, zul, zur].iter().all(|v| v.is_finite()) {
                continue;
            }
            // Depth jumps, in z' units.
            let (dxp, dxm, dyp, dym) = (zr - zc, zc - zl, zu - zc, zc - zd);
            let jx = jump(dxp, zmax) || jump(dxm, zmax);
            let jy = jump(dyp, zmax) || jump(dym, zmax);
            let jxy = jump(zur - zc, zmax)
                || jump(zul - zc, zmax)
                || jump(zdr - zc, zmax)
                || jump(zdl - zc, zmax);
            // Derivatives of z_e = (z' − B)/A, zeroed across jumps.
            let zx = if jx { zero } else { (zr - zl) * k.half_inv_a };
            let zxx = if jx { zero } else { (dxp - dxm) * k.inv_a };
            let zy = if jy { zero } else { (zu - zd) * k.half_inv_a };
            let zyy = if jy { zero } else { (dyp - dym) * k.inv_a };
            let zxy = if jxy { zero } else { ((zur - zul) - (zdr - zdl)) * k.quarter_inv_a };
            let ze = k.eye_depth(zc);
            let w = k.w_slope * ze + k.w_offset;
            // Eye-space tangents ∂P/∂x = (C_x·w + W'_x·z_x, W'_y·z_x, z_x), ∂P/∂y likewise.
            let wx = R::from_usize(i) * k.gx + k.hx;
            let wy = R::from_usize(j) * k.gy + k.hy;
            let pux = k.cx * w + wx * zx;
            let puy = wy * zx;
            let pvx = wx * zy;
            let pvy = k.cy * w + wy * zy;
            // First fundamental form E, F, G.
            let e = pux * pux + puy * puy + zx * zx;
            let f = pux * pvx + puy * pvy + zx * zy;
            let g = pvx * pvx + pvy * pvy + zy * zy;
            // m = σ·(∂P/∂x × ∂P/∂y)/w, toward the camera; |m|² = (EG − F²)/w².
            let m_x = k.ncx * zx;
            let m_y = k.ncy * zy;
            let m_z = k.ncz * w + k.scy * wx * zx + k.scx * wy * zy;
            let len2 = m_x * m_x + m_y * m_y + m_z * m_z;
            let len = len2.sqrt();
            // H = −σ·(EN − 2FM + GL)/(2(EG − F²)) with L, M, N = C_x·C_y·q/|m|, q_xx = w·z_xx −
            // 2s·z_x² (q_xy, q_yy likewise), and E·q_yy − 2F·q_xy + G·q_xx =
            // w·(E·z_yy − 2F·z_xy + G·z_xx) − 2s·w²·(C_x²·z_y² + C_y²·z_x²).
            let t1 = e * zyy - R::from_f32(2.0) * f * zxy + g * zxx;
            let t2 = k.cx2 * zy * zy + k.cy2 * zx * zx;
            let h = k.kh * (t1 / w - k.two_s * t2) / (len2 * len);
            if !(w > zero && h.is_finite() && len.is_finite() && len > zero) {
                continue;
            }
            s.nodes_defined += 1;
            out.curvature[c] = h;
            out.normal_x[c] = m_x / len;
            out.normal_y[c] = m_y / len;
            out.normal_z[c] = m_z / len;
        }
    }
    Ok(s)
}
