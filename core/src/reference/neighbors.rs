//! Reference neighbour grid and water sampling (METHOD §7, §8, §9a, §13); see
//! [`crate::neighbors`]. The sampling is a brute force over every particle, with each quantity
//! written as METHOD writes it (two passes: v_w and x̄ first, then the differences).

use crate::error::Result;
use crate::neighbors::{
    CELL_MARGIN, GridGeometry, GridStats, NeighborParams, kernel_shape, kernel_shape_derivative,
    solve_sym3, valid_particle,
};
use crate::real::Real;
use crate::water::WaterView;

/// Reference grid: the bounding box of the valid particles, the shared [`GridGeometry`], the
/// cell of each particle computed in `R` (`u32::MAX` when invalid), the cell offsets
/// (`geometry.cells() + 1` entries of `cell_start`) and the stable order (index order within
/// a cell, by counting the earlier particles of the same cell). `cell_of` and `order` need
/// `water.len()` entries.
pub fn neighbor_grid<R: Real>(
    params: &NeighborParams,
    water: &WaterView,
    cell_of: &mut [u32],
    cell_start: &mut [u32],
    order: &mut [u32],
) -> Result<(GridGeometry, GridStats)> {
    params.validate()?;
    water.check()?;
    let n = water.len();
    let pos = |i: usize| [water.x[i], water.y[i], water.z[i]];
    let valid = |i: usize| valid_particle(pos(i), [water.vx[i], water.vy[i], water.vz[i]]);
    let g = GridGeometry::for_bounds(params, valid_bounds(water));
    let cells = g.cells();
    cell_start[..=cells].fill(0);
    let mut invalid = 0;
    for i in 0..n {
        if valid(i) {
            cell_of[i] = g.cell_of::<R>(pos(i));
            cell_start[cell_of[i] as usize + 1] += 1;
        } else {
            cell_of[i] = u32::MAX;
            invalid += 1;
        }
    }
    let max_per_cell = cell_start[1..=cells].iter().copied().max().unwrap_or(0);
    let sum_sq_per_cell = cell_start[1..=cells].iter().map(|&k| k as u64 * k as u64).sum();
    for c in 0..cells {
        cell_start[c + 1] += cell_start[c];
    }
    for i in 0..n {
        let c = cell_of[i];
        if c != u32::MAX {
            let before = (0..i).filter(|&j| cell_of[j] == c).count() as u32;
            order[(cell_start[c as usize] + before) as usize] = i as u32;
        }
    }
    let stats = GridStats {
        input: n,
        inserted: n - invalid,
        invalid,
        dims: g.dims,
        cell_size: g.cell,
        grown: g.cell > params.support() as f64 * CELL_MARGIN,
        max_per_cell,
        sum_sq_per_cell,
    };
    Ok((g, stats))
}

/// The box of the valid particles of `water` (`None` without one), by a plain scan.
pub(crate) fn valid_bounds(water: &WaterView) -> Option<([f32; 3], [f32; 3])> {
    let mut bounds: Option<([f32; 3], [f32; 3])> = None;
    for i in 0..water.len() {
        let p = [water.x[i], water.y[i], water.z[i]];
        if !valid_particle(p, [water.vx[i], water.vy[i], water.vz[i]]) {
            continue;
        }
        let (lo, hi) = bounds.get_or_insert((p, p));
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    bounds
}

/// What [`sample_water`] computes at one point, in precision `R` (see [`crate::neighbors::WaterSample`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefSample<R> {
    /// v_w(x) (0 on fallback).
    pub vel: [R; 3],
    /// Valid particles with |x − x_j|² < h_k².
    pub count: u32,
    /// Σ ŵ.
    pub weight: R,
    /// ω = Σ V ∇ₓW × (v_j − v_w).
    pub vorticity: [R; 3],
    /// ω_L = (I + ε h_k²)⁻¹ L.
    pub omega_l: [R; 3],
    /// x̄ − x.
    pub centre_offset: [R; 3],
    /// L = Σ W r × (v − v̄) / Σ W (METHOD §13).
    pub angular_momentum: [R; 3],
    /// I = Σ W (|r|² 1 − r rᵀ) / Σ W as [xx, yy, zz, xy, xz, yz], without ε.
    pub inertia: [R; 6],
}

/// Reference sample of the water at `p`, brute force over every valid particle of `water`
/// (parameters validated by the caller).
pub fn sample_water<R: Real>(
    params: &NeighborParams,
    water: &WaterView,
    p: [f32; 3],
) -> RefSample<R> {
    let zero3 = [R::ZERO; 3];
    let mut out = RefSample {
        vel: zero3,
        count: 0,
        weight: R::ZERO,
        vorticity: zero3,
        omega_l: zero3,
        centre_offset: zero3,
        angular_momentum: zero3,
        inertia: [R::ZERO; 6],
    };
    if !p.iter().all(|c| c.is_finite()) {
        return out;
    }
    let h = R::from_f32(params.support());
    let x = p.map(R::from_f32);
    // The neighbours: (x_j − x, v_j, |x_j − x|).
    let neighbour = |j: usize| -> Option<([R; 3], [R; 3], R)> {
        let pj = [water.x[j], water.y[j], water.z[j]];
        let vj = [water.vx[j], water.vy[j], water.vz[j]];
        if !valid_particle(pj, vj) {
            return None;
        }
        let d = [0, 1, 2].map(|a| R::from_f32(pj[a]) - x[a]);
        let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        (r2 < h * h).then(|| (d, vj.map(R::from_f32), r2.sqrt()))
    };
    let all = || (0..water.len()).filter_map(neighbour);

    // METHOD §8: v_w = Σ W v / Σ W.
    let (mut sw, mut sv, mut sx) = (R::ZERO, zero3, zero3);
    for (d, v, r) in all() {
        out.count += 1;
        let w = kernel_shape(r / h);
        sw = sw + w;
        for a in 0..3 {
            sv[a] = sv[a] + w * v[a];
            sx[a] = sx[a] + w * d[a];
        }
    }
    if !(sw > R::ZERO) {
        return out;
    }
    let vw = sv.map(|c| c / sw);
    let xb = sx.map(|c| c / sw); // x̄ − x
    out.vel = vw;
    out.weight = sw;
    out.centre_offset = xb;

    // METHOD §9a: ω = Σ V_j ∇ₓW(x − x_j) × (v_j − v_w), ∇ₓW = σ·W'(q)/h·(x − x_j)/|x − x_j|.
    let pi = R::from_f64(core::f64::consts::PI);
    let sigma = R::from_f32(8.0) / (pi * h * h * h);
    let vol = R::from_f32(params.particle_volume);
    let (mut l, mut inertia) = (zero3, [R::ZERO; 6]);
    for (d, v, r) in all() {
        if r > R::ZERO {
            let dw = sigma * kernel_shape_derivative(r / h) / h;
            let grad = d.map(|c| -(dw * c / r));
            let dv = [0, 1, 2].map(|a| v[a] - vw[a]);
            let c = cross(grad, dv);
            out.vorticity = [0, 1, 2].map(|a| out.vorticity[a] + vol * c[a]);
        }
        // METHOD §13: r_j = x_j − x̄, L = Σ W r × (v − v̄), I = Σ W (|r|² 1 − r rᵀ), over Σ W.
        let w = kernel_shape(r / h) / sw;
        let rj = [0, 1, 2].map(|a| d[a] - xb[a]);
        let c = cross(rj, [0, 1, 2].map(|a| v[a] - vw[a]));
        let r2 = rj[0] * rj[0] + rj[1] * rj[1] + rj[2] * rj[2];
        for a in 0..3 {
            l[a] = l[a] + w * c[a];
            inertia[a] = inertia[a] + w * (r2 - rj[a] * rj[a]);
        }
        inertia[3] = inertia[3] - w * rj[0] * rj[1];
        inertia[4] = inertia[4] - w * rj[0] * rj[2];
        inertia[5] = inertia[5] - w * rj[1] * rj[2];
    }
    let eps = R::from_f32(params.angular_regularisation) * h * h;
    out.omega_l = solve_sym3(inertia, eps, l);
    out.angular_momentum = l;
    out.inertia = inertia;
    out
}

/// Reference η = ∇|ω| at `p` (METHOD §9a; see the module docs of [`crate::neighbors`]):
/// η = Σ_j V (|ω_j| − |ω(p)|)·∇ₓW(p − x_j) over the valid particles within h_k, with ω_j the
/// [`sample_water`] vorticity at x_j and ω(p) the one at `p`, everything in `R` by brute
/// force (O(n²) per point; parameters validated by the caller). 0 when `p` has no neighbour.
pub fn vorticity_gradient<R: Real>(
    params: &NeighborParams,
    water: &WaterView,
    p: [f32; 3],
) -> [R; 3] {
    let mut eta = [R::ZERO; 3];
    if !p.iter().all(|c| c.is_finite()) {
        return eta;
    }
    let mag = |w: [R; 3]| (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
    let here = mag(sample_water::<R>(params, water, p).vorticity);
    let h = R::from_f32(params.support());
    let pi = R::from_f64(core::f64::consts::PI);
    let kappa = R::from_f32(params.particle_volume) * R::from_f32(8.0) / (pi * h * h * h);
    for j in 0..water.len() {
        let pj = [water.x[j], water.y[j], water.z[j]];
        if !valid_particle(pj, [water.vx[j], water.vy[j], water.vz[j]]) {
            continue;
        }
        let d = [0, 1, 2].map(|a| R::from_f32(pj[a]) - R::from_f32(p[a]));
        let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        let r = r2.sqrt();
        if !(r2 < h * h && r > R::ZERO) {
            continue;
        }
        let there = mag(sample_water::<R>(params, water, pj).vorticity);
        let dw = kappa * kernel_shape_derivative(r / h) / h;
        for a in 0..3 {
            eta[a] = eta[a] - (there - here) * dw * d[a] / r;
        }
    }
    eta
}

fn cross<R: Real>(a: [R; 3], b: [R; 3]) -> [R; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
