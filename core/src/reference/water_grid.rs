//! Reference grid sampler (METHOD §8, §7, §9a); see [`crate::water_grid`]. Plain loops in R:
//! the particles in slab order by a scan of every particle per slab, the node vorticity and
//! the interpolation over the 8 corners written out.

use crate::error::{Error, Result};
use crate::neighbors::valid_particle;
use crate::real::Real;
use crate::reference::neighbors::valid_bounds;
use crate::water::WaterView;
use crate::water_grid::{
    MIN_MASS, NODE_FLOATS, SLAB_PLANES, WaterGridGeometry, WaterGridParams, WaterGridStats,
    grid_vorticity, spline_weights,
};

/// The reference grid: the shared [`WaterGridGeometry`] of the valid particles' box, and
/// `[Mx, My, Mz, m]` per node in `nodes` (≥ 4·nodes entries), scattered in the fast path's
/// order (even slabs, then odd slabs, each in index order); C_n, the sum of m over the 3×3×3
/// nodes around each node (in the fast path's order: along x, then y, then the
/// three planes) into `count` (≥ nodes entries); then A_n = m_n·|ω_n| into `omega` when given
/// (≥ nodes entries).
pub fn water_grid<R: Real>(
    params: &WaterGridParams,
    water: &WaterView,
    nodes: &mut [R],
    count: &mut [R],
    omega: Option<&mut [R]>,
) -> Result<(WaterGridGeometry, WaterGridStats)> {
    params.validate()?;
    water.check()?;
    let n = water.len();
    let pos = |i: usize| [water.x[i], water.y[i], water.z[i]];
    let valid = |i: usize| valid_particle(pos(i), [water.vx[i], water.vy[i], water.vz[i]]);
    let g = WaterGridGeometry::for_bounds(params, valid_bounds(water));
    let total = g.nodes();
    if nodes.len() < NODE_FLOATS * total {
        return Err(Error::BufferTooSmall {
            buffer: "reference nodes",
            needed: NODE_FLOATS * total,
            got: nodes.len(),
        });
    }
    let nodes = &mut nodes[..NODE_FLOATS * total];
    nodes.fill(R::ZERO);
    let slabs = g.slabs();
    for s in (0..slabs).step_by(2).chain((1..slabs).step_by(2)) {
        for i in (0..n).filter(|&i| valid(i)) {
            let (b, d) = g.scatter_base(pos(i));
            if b[2] / SLAB_PLANES != s {
                continue;
            }
            let w = d.map(|d| spline_weights(R::from_f64(d)));
            let v = [water.vx[i], water.vy[i], water.vz[i], 1.0].map(R::from_f32);
            for dz in 0..3 {
                for dy in 0..3 {
                    for dx in 0..3 {
                        let wt = w[0][dx] * (w[1][dy] * w[2][dz]);
                        let at = NODE_FLOATS * g.index(b[0] + dx, b[1] + dy, b[2] + dz);
                        for c in 0..NODE_FLOATS {
                            nodes[at + c] = nodes[at + c] + v[c] * wt;
                        }
                    }
                }
            }
        }
    }
    box_sum(&g, nodes, count)?;
    if let Some(omega) = omega {
        node_vorticity(params, &g, nodes, omega)?;
    }
    let invalid = (0..n).filter(|&i| !valid(i)).count();
    let stats = WaterGridStats {
        input: n,
        inserted: n - invalid,
        invalid,
        far: 0,
        dims: g.dims,
        spacing: g.spacing,
        grown: g.spacing > params.spacing(),
        near_rows: false,
    };
    Ok((g, stats))
}

/// C_n = Σ_{planes k, k−1, k+1} Σ_{rows j−1..=j+1} (Σ_{i−1..=i+1} m), nodes off the grid 0,
/// summed in that order (the fast path's three passes).
fn box_sum<R: Real>(g: &WaterGridGeometry, nodes: &[R], count: &mut [R]) -> Result<()> {
    if count.len() < g.nodes() {
        return Err(Error::BufferTooSmall {
            buffer: "reference count",
            needed: g.nodes(),
            got: count.len(),
        });
    }
    let [nx, ny, nz] = g.dims.map(|d| d as usize);
    let near = |c: usize, n: usize| c.saturating_sub(1)..(c + 2).min(n);
    let x = |i: usize, j: usize, k: usize| {
        let mut sum = R::ZERO;
        for ii in near(i, nx) {
            sum = sum + nodes[NODE_FLOATS * g.index(ii, j, k) + 3];
        }
        sum
    };
    let xy = |i: usize, j: usize, k: usize| {
        let mut sum = R::ZERO;
        for jj in near(j, ny) {
            sum = sum + x(i, jj, k);
        }
        sum
    };
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let mut c = xy(i, j, k);
                for kk in [k.wrapping_sub(1), k + 1].into_iter().filter(|&kk| kk < nz) {
                    c = c + xy(i, j, kk);
                }
                count[g.index(i, j, k)] = c;
            }
        }
    }
    Ok(())
}

/// A_n = m_n·|ω_n| with ω_n = κ_g·(∇×M − ∇m × M_n/m_n) by central differences, 0 without mass.
fn node_vorticity<R: Real>(
    params: &WaterGridParams,
    g: &WaterGridGeometry,
    nodes: &[R],
    omega: &mut [R],
) -> Result<()> {
    if omega.len() < g.nodes() {
        return Err(Error::BufferTooSmall {
            buffer: "reference omega",
            needed: g.nodes(),
            got: omega.len(),
        });
    }
    let kg = R::from_f64(params.particle_volume as f64 / (g.spacing * g.spacing * g.spacing));
    let half = R::from_f64(0.5 * g.inv_spacing);
    let [nx, ny, nz] = g.dims.map(|d| d as usize);
    let val = |n: usize, c: usize| nodes[NODE_FLOATS * n + c];
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let n = g.index(i, j, k);
                omega[n] = R::ZERO;
                let m = val(n, 3);
                if !(m > R::ZERO) {
                    continue;
                }
                // ∂_a of component c by central differences.
                let step = [1, nx, nx * ny];
                let d = |a: usize, c: usize| (val(n + step[a], c) - val(n - step[a], c)) * half;
                let u = [val(n, 0) / m, val(n, 1) / m, val(n, 2) / m];
                let w = grid_vorticity(kg, d, u);
                omega[n] = m * (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
            }
        }
    }
    Ok(())
}

/// What [`sample_water_grid`] computes at one point, in precision `R`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefGridSample<R> {
    /// v_w(x) = M(x)/m(x) (0 on fallback).
    pub vel: [R; 3],
    /// round(C(x)·(4π/3)(h_k/g)³/27), C(x) the trilinear interpolation of C_n.
    pub count: u32,
    /// m(x) (0: fallback).
    pub weight: R,
    /// ω = κ_g·(∇×M − ∇m × v_w).
    pub vorticity: [R; 3],
    /// η = κ_g·(∇A − |ω|·∇m), when A_n was given.
    pub eta: [R; 3],
}

/// The grid sampler at `p` over the reference `nodes`, C_n `count` (and A_n `omega`, for η)
/// of geometry `g`: the 8 corners' trilinear weights and weight gradients, summed in corner
/// order.
pub fn sample_water_grid<R: Real>(
    params: &WaterGridParams,
    g: &WaterGridGeometry,
    nodes: &[R],
    count: &[R],
    omega: Option<&[R]>,
    p: [f32; 3],
) -> RefGridSample<R> {
    let empty = RefGridSample {
        vel: [R::ZERO; 3],
        count: 0,
        weight: R::ZERO,
        vorticity: [R::ZERO; 3],
        eta: [R::ZERO; 3],
    };
    let Some((b, f)) = g.locate(p) else {
        return empty;
    };
    let f = f.map(R::from_f64);
    let inv = R::from_f64(g.inv_spacing);
    // sum[a][c]: a = 0 the value, 1..=3 the gradient along x, y, z; c = Mx My Mz m A.
    let mut sum = [[R::ZERO; 5]; 4];
    let mut c = R::ZERO;
    for dz in 0..2 {
        for dy in 0..2 {
            for dx in 0..2 {
                let d = [dx, dy, dz];
                let w = |a: usize| if d[a] == 1 { f[a] } else { R::ONE - f[a] };
                let dw = |a: usize| if d[a] == 1 { inv } else { -inv };
                let weights = [
                    w(0) * w(1) * w(2),
                    dw(0) * w(1) * w(2),
                    w(0) * dw(1) * w(2),
                    w(0) * w(1) * dw(2),
                ];
                let n = g.index(b[0] + dx, b[1] + dy, b[2] + dz);
                let mut vals = [R::ZERO; 5];
                for c in 0..NODE_FLOATS {
                    vals[c] = nodes[NODE_FLOATS * n + c];
                }
                vals[4] = omega.map_or(R::ZERO, |o| o[n]);
                c = c + weights[0] * count[n];
                for a in 0..4 {
                    for c in 0..5 {
                        sum[a][c] = sum[a][c] + weights[a] * vals[c];
                    }
                }
            }
        }
    }
    let m = sum[0][3];
    if !(m > R::from_f32(MIN_MASS)) {
        return empty;
    }
    let vel = [sum[0][0] / m, sum[0][1] / m, sum[0][2] / m];
    let gs = g.spacing;
    let h = params.support as f64 / gs;
    let count_per_box = R::from_f64(4.0 / 3.0 * core::f64::consts::PI * h * h * h / 27.0);
    let count = (c * count_per_box + R::from_f64(0.5)).floor().to_i64().max(0) as u32;
    let kg = R::from_f64(params.particle_volume as f64 / (gs * gs * gs));
    let vorticity = grid_vorticity(kg, |a, c| sum[a + 1][c], vel);
    let wm =
        (vorticity[0] * vorticity[0] + vorticity[1] * vorticity[1] + vorticity[2] * vorticity[2])
            .sqrt();
    let eta = [0, 1, 2].map(|a| kg * (sum[a + 1][4] - wm * sum[a + 1][3]));
    RefGridSample { vel, count, weight: m, vorticity, eta }
}
