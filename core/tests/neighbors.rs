//! Neighbour grid and water sampling (METHOD §7, §8, §9a, §13): fast path against
//! `reference::neighbor_grid` / `reference::sample_water` in f32 and f64 under the tolerance
//! contract of `froth_core::neighbors`, constant, linear and rotating fields in a lattice, the
//! fallback, and the max-cell clamp; η = ∇|ω| (METHOD §9a) against
//! `reference::vorticity_gradient` and on a lattice whose |ω| is linear.

mod common;

use common::{
    OMEGA, Scene, columns, config, interior_points, lattice, linear_field, linear_norm, rigid,
    sampler_water, scene,
};
use froth_core::neighbors::{
    AngularMut, CELL_MARGIN, GridLayout, GridStats, NeighborBuffers, NeighborGrid, NeighborParams,
    PAD, SampleStats, SamplesMut, WaterSample, valid_particle,
};
use froth_core::reference::{self, RefSample};
use froth_core::{Error, Real};
use proptest::prelude::*;

// ---------------------------------------------------------------------------------------------
// Helpers

/// Grid buffers copied out after a fast build.
#[derive(Debug)]
struct FastGrid {
    stats: GridStats,
    cells: usize,
    cell_start: Vec<u32>,
    order: Vec<u32>,
    cell_of: Vec<u32>,
    sorted: [Vec<f32>; 6],
}

fn with_grid<T>(
    params: &NeighborParams,
    water: &Scene,
    f: impl FnOnce(&NeighborGrid, GridStats) -> T,
) -> T {
    let layout = GridLayout::new(water.len(), params.max_cells);
    let (mut u, mut v) = (vec![7u32; layout.u32s()], vec![7.0f32; layout.f32s()]);
    let bufs = NeighborBuffers::carve(layout, &mut u, &mut v).expect("sized by the layout");
    let (grid, stats) = NeighborGrid::build(params, &water.view(), bufs).expect("valid build");
    f(&grid, stats)
}

fn fast_grid(params: &NeighborParams, water: &Scene) -> FastGrid {
    with_grid(params, water, |g, stats| FastGrid {
        stats,
        cells: g.geometry.cells(),
        cell_start: g.cell_start.to_vec(),
        order: g.order.to_vec(),
        cell_of: g.cell_of.to_vec(),
        sorted: g.sorted.map(|s| s.to_vec()),
    })
}

/// Owned outputs of the batch sampler.
#[derive(Clone, Debug, Default)]
struct Samples {
    vel: [Vec<f32>; 3],
    count: Vec<u32>,
    weight: Vec<f32>,
    vort: [Vec<f32>; 3],
    omega: [Vec<f32>; 3],
    offset: [Vec<f32>; 3],
    stats: SampleStats,
}

impl Samples {
    fn get(&self, i: usize) -> WaterSample {
        let at = |c: &[Vec<f32>; 3]| [c[0][i], c[1][i], c[2][i]];
        WaterSample {
            vel: at(&self.vel),
            count: self.count[i],
            weight: self.weight[i],
            vorticity: at(&self.vort),
            eta: [0.0; 3],
            omega_l: at(&self.omega),
            centre_offset: at(&self.offset),
        }
    }
}

/// The parameters, water and resolved query points of a proptest case on a grid of at most
/// `max_cells` cells.
fn case(
    r: f32,
    ps: &[([f32; 3], [f32; 3])],
    qs: &[Query],
    max_cells: u32,
    snap: usize,
) -> (NeighborParams, Scene, Vec<[f32; 3]>) {
    let params = NeighborParams { max_cells, ..NeighborParams::for_radius(r) };
    let w = scene(&scaled(ps, params.support(), snap));
    let points = resolve(qs, &w, params.support());
    (params, w, points)
}

fn sample_with(grid: &NeighborGrid, points: &[[f32; 3]], vort: bool, ang: bool) -> Samples {
    let n = points.len();
    let [px, py, pz] = columns(points);
    let z = || vec![f32::NAN; n];
    let mut s = Samples {
        vel: [z(), z(), z()],
        count: vec![u32::MAX; n],
        weight: z(),
        vort: [vec![0.0; n], vec![0.0; n], vec![0.0; n]],
        omega: [vec![0.0; n], vec![0.0; n], vec![0.0; n]],
        offset: [vec![0.0; n], vec![0.0; n], vec![0.0; n]],
        stats: SampleStats::default(),
    };
    let [vx, vy, vz] = &mut s.vel;
    let [wx, wy, wz] = &mut s.vort;
    let [ox, oy, oz] = &mut s.omega;
    let [cx, cy, cz] = &mut s.offset;
    let mut out = SamplesMut {
        vel: [vx, vy, vz],
        count: &mut s.count,
        weight: &mut s.weight,
        vorticity: vort.then_some([wx, wy, wz]),
        eta: None,
        angular: ang.then_some(AngularMut { omega: [ox, oy, oz], centre_offset: [cx, cy, cz] }),
    };
    s.stats = grid.sample([&px, &py, &pz], &mut out).expect("matching columns");
    s
}

fn sample_fast(params: &NeighborParams, water: &Scene, points: &[[f32; 3]]) -> Samples {
    with_grid(params, water, |g, _| sample_with(g, points, true, true))
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

fn f64s(v: [f32; 3]) -> [f64; 3] {
    v.map(|c| c as f64)
}

/// What the tolerance contract needs about one query, in f64 straight from the particles:
/// the counts without and with the band ||x − x_j|² − h²| ≤ 1e-5·h², and the largest velocity
/// component among the neighbours (band included).
struct Truth {
    strict: u32,
    wide: u32,
    vmax: f64,
}

/// The valid particles of `water` within `h` of `p` by the sampler's f32 test or in f64
/// (none for a non-finite `p`).
fn within(water: &Scene, p: [f32; 3], h: f32) -> Vec<usize> {
    if !p.iter().all(|c| c.is_finite()) {
        return Vec::new();
    }
    (0..water.len())
        .filter(|&j| {
            let pj = [water.x[j], water.y[j], water.z[j]];
            if !valid_particle(pj, [water.vx[j], water.vy[j], water.vz[j]]) {
                return false;
            }
            let d = [0, 1, 2].map(|a| pj[a] - p[a]);
            let d64: f64 = (0..3).map(|a| (pj[a] as f64 - p[a] as f64).powi(2)).sum();
            d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < h * h || d64 < (h as f64).powi(2)
        })
        .collect()
}

fn truth(params: &NeighborParams, water: &Scene, p: [f32; 3]) -> Truth {
    let h2 = (params.support() as f64).powi(2);
    let mut t = Truth { strict: 0, wide: 0, vmax: 0.0 };
    if !p.iter().all(|c| c.is_finite()) {
        return t;
    }
    for j in 0..water.len() {
        let (pj, vj) =
            ([water.x[j], water.y[j], water.z[j]], [water.vx[j], water.vy[j], water.vz[j]]);
        if !valid_particle(pj, vj) {
            continue;
        }
        let d = [0, 1, 2].map(|a| pj[a] as f64 - p[a] as f64);
        let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        if r2 < h2 * (1.0 - 1e-5) {
            t.strict += 1;
        }
        if r2 < h2 * (1.0 + 1e-5) {
            t.wide += 1;
            t.vmax = vj.iter().fold(t.vmax, |m, v| m.max(v.abs() as f64));
        }
    }
    t
}

/// Asserts the contract of `froth_core::neighbors` between the fast sample `f` and a
/// reference sample `r` at `p`.
fn assert_contract<R: Real>(
    params: &NeighborParams,
    t: &Truth,
    f: &WaterSample,
    r: &RefSample<R>,
    what: &str,
) {
    let h = params.support() as f64;
    assert!(
        (t.strict..=t.wide).contains(&f.count) && (t.strict..=t.wide).contains(&r.count),
        "{what}: count fast {} ref {} outside [{}, {}]",
        f.count,
        r.count,
        t.strict,
        t.wide
    );
    if t.strict == t.wide {
        assert_eq!(f.count, r.count, "{what}: count outside the band");
    }
    let all = [f.vel, f.vorticity, f.omega_l, f.centre_offset].concat();
    assert!(all.iter().all(|v| v.is_finite()) && f.weight.is_finite(), "{what}: non-finite {f:?}");
    let rw = r.weight.to_f64();
    if f.weight == 0.0 || rw == 0.0 {
        // Fallback (Σ W = 0): everything exactly 0. Both fall back unless only band particles
        // are neighbours.
        if f.weight == 0.0 {
            assert!(all.iter().all(|&v| v == 0.0), "{what}: fallback not zero {f:?}");
        }
        assert!(
            (f.weight == 0.0) == (rw == 0.0) || t.strict == 0,
            "{what}: fallback in one only (fast W {}, ref W {rw})",
            f.weight
        );
        return;
    }
    let w = (f.weight as f64).min(rw);
    let n = f.count.max(r.count) as f64;
    let scale = (1.0 + n) * (1.0 + 1.0 / w);
    let close = |a: f64, b: f64, tol: f64, name: &str| {
        assert!((a - b).abs() <= tol, "{what}: {name} fast {a:e} ref {b:e} > tol {tol:e} ({f:?})");
    };
    close(f.weight as f64, rw, 2f64.powi(-18) * (1.0 + n), "weight");
    let tv = 2f64.powi(-18) * scale * t.vmax + 1e-30;
    for a in 0..3 {
        close(f.vel[a] as f64, r.vel[a].to_f64(), tv, "vel");
        close(
            f.centre_offset[a] as f64,
            r.centre_offset[a].to_f64(),
            2f64.powi(-18) * scale * h,
            "x̄ − x",
        );
    }
    let kappa = params.particle_volume as f64 * 8.0 / (core::f64::consts::PI * h * h * h);
    let tw = 2f64.powi(-14) * scale * (1.0 + n) * kappa * t.vmax / h + 1e-30;
    for a in 0..3 {
        close(f.vorticity[a] as f64, r.vorticity[a].to_f64(), tw, "vorticity");
    }
    // ω_L: backward error. (I_ref + ε)·ω_fast − L_ref is within the errors of L and I.
    let [xx, yy, zz, xy, xz, yz] = r.inertia.map(|c| c.to_f64());
    let e = params.angular_regularisation as f64 * h * h;
    let o = f64s(f.omega_l);
    let res = [
        (xx + e) * o[0] + xy * o[1] + xz * o[2] - r.angular_momentum[0].to_f64(),
        xy * o[0] + (yy + e) * o[1] + yz * o[2] - r.angular_momentum[1].to_f64(),
        xz * o[0] + yz * o[1] + (zz + e) * o[2] - r.angular_momentum[2].to_f64(),
    ];
    let tl = 2f64.powi(-16) * scale * (h * t.vmax + h * h * norm(o)) + 1e-30;
    assert!(norm(res) <= tl, "{what}: ω_L residual {:e} > {tl:e} ({f:?}, {r:?})", norm(res));
}

// ---------------------------------------------------------------------------------------------
// Strategies

/// Radii: dyadic (so h_k and lattice offsets are exact and |x − x_j| = h_k happens exactly)
/// or random.
fn radius() -> impl Strategy<Value = f32> {
    prop_oneof![prop::sample::select(&[0.25f32, 0.125, 1.0][..]), 0.01f32..2.0]
}

/// A query: uniform, a particle's position plus h_k along an axis (exactly h_k away when
/// dyadic), a particle's position, far away, or non-finite.
#[derive(Clone, Debug)]
enum Query {
    At([f32; 3]),
    Offset(usize, usize, f32),
    Far,
    Bad(f32),
}

fn queries(max: usize) -> impl Strategy<Value = Vec<Query>> {
    let q = prop_oneof![
        3 => [-2.0f32..5.0, -2.0f32..5.0, -2.0f32..5.0].prop_map(Query::At),
        2 => (0usize..64, 0usize..3, prop::sample::select(&[1.0f32, -1.0, 0.0, 0.5][..]))
            .prop_map(|(j, a, s)| Query::Offset(j, a, s)),
        1 => Just(Query::Far),
        1 => prop::sample::select(&[f32::NAN, f32::INFINITY, -f32::INFINITY][..]).prop_map(Query::Bad),
    ];
    prop::collection::vec(q, 0..=max)
}

fn resolve(qs: &[Query], water: &Scene, h: f32) -> Vec<[f32; 3]> {
    qs.iter()
        .map(|q| match *q {
            Query::At(p) => p.map(|c| c * h),
            Query::Offset(j, a, s) if !water.x.is_empty() => {
                let j = j % water.len();
                let mut p = [water.x[j], water.y[j], water.z[j]];
                p[a] += s * h;
                p
            }
            Query::Offset(..) | Query::Far => [1e6 * h, -3e5 * h, 7e5 * h],
            Query::Bad(v) => [0.0, v, 0.0],
        })
        .collect()
}

/// Scales the ordinary coordinates by h_k, then puts the coordinates of every `snap`-th
/// particle on the nearest cell border of the (ungrown) grid, lo + k·s rounded to f32.
fn scaled(ps: &[([f32; 3], [f32; 3])], h: f32, snap: usize) -> Vec<([f32; 3], [f32; 3])> {
    let mut ps: Vec<_> =
        ps.iter().map(|&(p, v)| (p.map(|c| if c.abs() < 1e6 { c * h } else { c }), v)).collect();
    let valid: Vec<bool> = ps.iter().map(|&(p, v)| valid_particle(p, v)).collect();
    let lo = [0, 1, 2].map(|a| {
        ps.iter()
            .zip(&valid)
            .filter(|(_, ok)| **ok)
            .map(|(p, _)| p.0[a] as f64)
            .fold(f64::INFINITY, f64::min)
    });
    let s = h as f64 * CELL_MARGIN;
    for (j, (p, _)) in ps.iter_mut().enumerate() {
        if snap == 0 || j % snap != 1 || !valid[j] {
            continue;
        }
        for a in 0..3 {
            if (p[a] as f64 - lo[a]).abs() < 1e3 * s {
                p[a] = (lo[a] + ((p[a] as f64 - lo[a]) / s).round() * s) as f32;
            }
        }
    }
    ps
}

// ---------------------------------------------------------------------------------------------
// Grid against the references

/// Cell coordinate t = (x − origin)/s of `v` along `axis` in f64, and whether the f32
/// reference may round it into a neighbouring cell: t within 2⁻²⁰·(1 + |t|) of an integer,
/// or clamped at the grid's ends.
fn near_border(fg: &FastGrid, origin: [f64; 3], p: [f32; 3]) -> bool {
    (0..3).any(|a| {
        let t = (p[a] as f64 - origin[a]) / fg.stats.cell_size;
        let dims = fg.stats.dims[a] as f64;
        (t - t.round()).abs() <= 2f64.powi(-20) * (1.0 + t.abs()) || t < 0.0 || t >= dims - 1.0
    })
}

proptest! {
    #![proptest_config(config(384, 0x6e62_7231))]

    /// `rows_around` holds every valid particle within h_k of the query (brute force in f64,
    /// with the sampler's own f32 test too), in grown and ungrown grids.
    #[test]
    fn rows_around_holds_every_neighbour(
        r in radius(),
        ps in sampler_water(40),
        qs in queries(40),
        max_cells in prop_oneof![Just(1u32), 2u32..64, Just(1u32 << 21)],
        snap in 0usize..4,
    ) {
        let (params, w, points) = case(r, &ps, &qs, max_cells, snap);
        let h = params.support();
        with_grid(&params, &w, |g, _| {
            for &p in &points {
                let (rows, k) = g.rows_around(p);
                let inside: Vec<u32> = rows[..k].iter().flat_map(|r| g.order[r.clone()].to_vec()).collect();
                prop_assert_eq!(inside.len(), {
                    let mut u = inside.clone();
                    u.sort_unstable();
                    u.dedup();
                    u.len()
                }, "a range repeats a particle");
                for j in within(&w, p, h) {
                    prop_assert!(inside.contains(&(j as u32)), "particle {} of {:?} missing", j, p);
                }
            }
            Ok(())
        })?;
    }

    /// `cell_order` is the stable sort of the points by `cell_of` (a brute-force stable sort
    /// of the same keys), and reports an already sorted input instead of writing an order.
    #[test]
    fn cell_order_is_the_stable_sort_by_cell(
        r in radius(),
        ps in sampler_water(40),
        qs in queries(200),
        max_cells in prop_oneof![Just(1u32), 2u32..64, Just(1u32 << 21)],
    ) {
        let (params, w, points) = case(r, &ps, &qs, max_cells, 0);
        let n = points.len();
        let cols = columns(&points);
        let cols = [&cols[0][..], &cols[1], &cols[2]];
        with_grid(&params, &w, |g, _| {
            let (mut keys, mut order, mut tmp) = (vec![7; n], vec![u32::MAX; n], vec![7; 2 * n]);
            let wrote = g.cell_order(cols, &mut keys, &mut order, &mut tmp).unwrap();
            let cell: Vec<u32> = points.iter().map(|&p| g.geometry.cell_of::<f64>(p)).collect();
            let mut want: Vec<u32> = (0..n as u32).collect();
            want.sort_by_key(|&i| cell[i as usize]);
            prop_assert_eq!(wrote, want.iter().enumerate().any(|(i, &o)| o as usize != i));
            if wrote {
                prop_assert_eq!(&order, &want);
            } else {
                prop_assert!(order.iter().all(|&o| o == u32::MAX), "left unwritten");
            }
            let short = g.cell_order(cols, &mut keys, &mut order, &mut tmp[..n]);
            let short = matches!(short, Err(Error::BufferTooSmall { .. }));
            prop_assert!(n == 0 || short, "a short tmp is an error");
            Ok(())
        })?;
    }

    /// Fast grid = `neighbor_grid::<f64>` exactly (cells, offsets, stable order, sorted
    /// copies, stats); `::<f32>` agrees off the border band; every particle lies in its cell.
    #[test]
    fn grid_matches_references(
        r in radius(),
        ps in sampler_water(40),
        max_cells in prop_oneof![Just(1u32), 2u32..64, Just(1u32 << 21)],
        snap in 0usize..4,
    ) {
        let params = NeighborParams { max_cells, ..NeighborParams::for_radius(r) };
        let ps = scaled(&ps, params.support(), snap);
        let w = scene(&ps);
        let fg = fast_grid(&params, &w);
        let n = w.len();
        let (mut cell64, mut order64) = (vec![0u32; n], vec![0u32; n]);
        let mut start64 = vec![0u32; max_cells as usize + 1];
        let (geom, st64) = reference::neighbor_grid::<f64>(
            &params, &w.view(), &mut cell64, &mut start64, &mut order64,
        ).unwrap();
        prop_assert_eq!(fg.stats, st64);
        prop_assert_eq!(&fg.cell_of, &cell64);
        prop_assert_eq!(&fg.cell_start[..], &start64[..=fg.cells]);
        prop_assert_eq!(&fg.order[..], &order64[..st64.inserted]);
        prop_assert!(geom.cells() <= max_cells as usize);
        prop_assert_eq!(fg.stats.grown, geom.cell > params.support() as f64 * CELL_MARGIN);
        let cols = [&w.x, &w.y, &w.z, &w.vx, &w.vy, &w.vz];
        for (k, s) in fg.sorted.iter().enumerate() {
            prop_assert_eq!(s.len(), st64.inserted + PAD);
            for (at, &i) in fg.order.iter().enumerate() {
                prop_assert_eq!(s[at].to_bits(), cols[k][i as usize].to_bits(), "sorted column {}", k);
            }
        }
        // Stable order within a cell, and every valid particle in the cell containing it.
        for c in 0..fg.cells {
            let members = &fg.order[fg.cell_start[c] as usize..fg.cell_start[c + 1] as usize];
            prop_assert!(members.windows(2).all(|p| p[0] < p[1]), "cell {} not in index order", c);
            for &i in members {
                prop_assert_eq!(fg.cell_of[i as usize], c as u32);
            }
        }
        let dims = geom.dims.map(|d| d as i64);
        for i in 0..n {
            let p = [w.x[i], w.y[i], w.z[i]];
            let valid = valid_particle(p, [w.vx[i], w.vy[i], w.vz[i]]);
            prop_assert_eq!(valid, fg.cell_of[i] != u32::MAX);
            if valid {
                let c = fg.cell_of[i] as i64;
                let cc = [c % dims[0], c / dims[0] % dims[1], c / (dims[0] * dims[1])];
                for a in 0..3 {
                    let t = (p[a] as f64 - geom.origin[a]) * geom.inv_cell;
                    let ok = t >= cc[a] as f64 && (t < cc[a] as f64 + 1.0 || cc[a] == dims[a] - 1);
                    prop_assert!(ok, "particle {} axis {}: t = {} in cell coord {}", i, a, t, cc[a]);
                }
            }
        }
        let (mut cell32, mut order32) = (vec![0u32; n], vec![0u32; n]);
        let mut start32 = vec![0u32; max_cells as usize + 1];
        let (_, st32) = reference::neighbor_grid::<f32>(
            &params, &w.view(), &mut cell32, &mut start32, &mut order32,
        ).unwrap();
        prop_assert_eq!((st32.invalid, st32.inserted, st32.dims), (st64.invalid, st64.inserted, st64.dims));
        for i in 0..n {
            if cell32[i] != cell64[i] {
                let p = [w.x[i], w.y[i], w.z[i]];
                prop_assert!(near_border(&fg, geom.origin, p), "particle {} {:?}: f32 cell {} vs {}", i, p, cell32[i], cell64[i]);
            }
        }
    }

    /// Sampling: fast against `sample_water::<f32>` and `::<f64>` under the contract, query
    /// counts 0..=17 (lane tails are per range, so short batches matter less than short
    /// ranges, which the small random waters give) and larger; flags off give the same
    /// velocity, count and weight bit for bit.
    #[test]
    fn sampling_matches_references(
        r in radius(),
        ps in sampler_water(60),
        qs in prop_oneof![queries(17), queries(48)],
        max_cells in prop_oneof![3 => Just(1u32 << 21), 1 => 1u32..16],
        snap in 0usize..4,
    ) {
        let (params, w, points) = case(r, &ps, &qs, max_cells, snap);
        let (fast, plain) = with_grid(&params, &w, |g, _| {
            (sample_with(g, &points, true, true), sample_with(g, &points, false, false))
        });
        prop_assert_eq!(fast.stats.queries, points.len());
        let empty = (0..points.len()).filter(|&i| fast.weight[i] == 0.0).count();
        prop_assert_eq!(fast.stats.empty, empty);
        prop_assert_eq!(fast.stats.neighbors, fast.count.iter().map(|&c| c as usize).sum::<usize>());
        for (i, &p) in points.iter().enumerate() {
            let f = fast.get(i);
            let t = truth(&params, &w, p);
            let r32 = reference::sample_water::<f32>(&params, &w.view(), p);
            let r64 = reference::sample_water::<f64>(&params, &w.view(), p);
            assert_contract(&params, &t, &f, &r32, &format!("query {i} {p:?} vs f32"));
            assert_contract(&params, &t, &f, &r64, &format!("query {i} {p:?} vs f64"));
            let q = plain.get(i);
            prop_assert_eq!((q.vel.map(f32::to_bits), q.count, q.weight.to_bits()),
                (f.vel.map(f32::to_bits), f.count, f.weight.to_bits()));
            prop_assert_eq!(q.vorticity, [0.0; 3]);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Fields in a lattice

/// Grids of 41³ and 171³ cells need two and three radix passes (11 bits each); the order is
/// still the stable sort by cell.
#[test]
fn cell_order_over_every_radix_pass_count() {
    for (extent, max_cells) in [(40.0f32, 1u32 << 21), (170.0, 1 << 23)] {
        let params = NeighborParams { max_cells, ..NeighborParams::for_radius(0.25) };
        let h = params.support();
        let w = scene(&[([0.0; 3], [0.0; 3]), ([extent * h; 3], [0.0; 3])]);
        let mut seed = 0x2545_f491_u32;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 17;
            seed ^= seed << 5;
            (seed >> 8) as f32 / (1 << 24) as f32 * extent * h
        };
        let points: Vec<[f32; 3]> = (0..5000).map(|_| [next(), next(), next()]).collect();
        let cols = columns(&points);
        with_grid(&params, &w, |g, stats| {
            assert!(!stats.grown && g.geometry.cells() > 1 << 11, "{stats:?}");
            let n = points.len();
            let (mut keys, mut order, mut tmp) = (vec![0; n], vec![0; n], vec![0; 2 * n]);
            let cols = [&cols[0][..], &cols[1], &cols[2]];
            assert!(g.cell_order(cols, &mut keys, &mut order, &mut tmp).unwrap());
            let cell: Vec<u32> = points.iter().map(|&p| g.geometry.cell_of::<f64>(p)).collect();
            let mut want: Vec<u32> = (0..n as u32).collect();
            want.sort_by_key(|&i| cell[i as usize]);
            assert_eq!(order, want, "{} cells", g.geometry.cells());
        });
    }
}

#[test]
fn constant_field_is_reproduced() {
    // Random positions (not a lattice): Σŵv/Σŵ = v up to rounding, 2⁻²⁰·(1 + n)·|v|.
    let v = [1.5f32, -2.0, 0.25];
    let mut ps = Vec::new();
    for p in interior_points(500, 0.0, 1.0) {
        ps.push((p, v));
    }
    let w = scene(&ps);
    let params = NeighborParams::for_radius(0.05);
    let pts = interior_points(300, -0.4, 1.4);
    let s = sample_fast(&params, &w, &pts);
    let mut worst = 0f64;
    for i in 0..pts.len() {
        let f = s.get(i);
        if f.weight == 0.0 {
            continue;
        }
        for (got, want) in f.vel.into_iter().zip(v) {
            let err = (got - want).abs() as f64;
            worst = worst.max(err / (1.0 + f.count as f64));
            assert!(err <= 2f64.powi(-20) * (1.0 + f.count as f64) * 2.0, "query {i}: {f:?}");
        }
        // Curl and rotation of a constant field vanish (cancellation in the one-pass sums).
        assert!(norm(f64s(f.vorticity)) <= 1e-4 * 2.0 / params.support() as f64, "{f:?}");
        assert!(norm(f64s(f.omega_l)) <= 1e-2, "{f:?}");
    }
    assert!(s.stats.empty < pts.len() && s.stats.empty > 0, "{:?}", s.stats);
    eprintln!("constant field: worst |Δv|/(1+n) = {worst:e}");
}

/// Largest error over the interior points (at least h_k from the lattice boundary) of a
/// lattice of `n`³ particles, spacing 2r, r = 0.05.
fn lattice_error(
    v: impl Fn([f64; 3]) -> [f64; 3],
    err: impl Fn(&WaterSample, [f64; 3]) -> f64,
) -> f64 {
    let (r, n) = (0.05f32, 14);
    let w = lattice(r, n, v);
    let params = NeighborParams::for_radius(r);
    let h = params.support();
    let pts = interior_points(400, h, (n - 1) as f32 * 2.0 * r - h);
    let s = sample_fast(&params, &w, &pts);
    assert_eq!(s.stats.empty, 0);
    (0..pts.len()).map(|i| err(&s.get(i), f64s(pts[i]))).fold(0.0, f64::max)
}

#[test]
fn linear_field_inside_a_lattice() {
    // v = a + B x: the normalised interpolation gives a + B x̄_w, off by B (x̄_w − x); in a
    // full lattice neighbourhood |x̄_w − x| ≤ 0.06·h_k, so |Δv| ≤ 0.06·‖B‖·h_k (stated).
    let (field, bnorm) = (linear_field, linear_norm());
    let h = 0.2;
    let worst = lattice_error(field, |s, x| {
        let want = field(x);
        norm([0, 1, 2].map(|a| s.vel[a] as f64 - want[a]))
    });
    eprintln!("linear field: worst |Δv| = {:.4}·‖B‖·h_k", worst / (bnorm * h));
    assert!(worst <= 0.06 * bnorm * h, "worst {worst:e}");
}

#[test]
fn vorticity_of_a_rigid_rotation_is_twice_omega() {
    // SPH curl with V = (2r)³ on a lattice of spacing 2r: within 6 % of 2Ω (stated).
    let worst = lattice_error(rigid, |s, _| {
        norm([0, 1, 2].map(|a| s.vorticity[a] as f64 - 2.0 * OMEGA[a])) / (2.0 * norm(OMEGA))
    });
    eprintln!("rigid rotation: worst |ω − 2Ω|/|2Ω| = {worst:.4}");
    assert!(worst <= 0.06, "worst relative error {worst}");
}

#[test]
fn angular_momentum_of_a_rigid_rotation_is_omega() {
    // Inertia tensor form: exact for a rigid rotation up to the ε·h² regularisation
    // (bias ≤ 1e-4·h²/λ_min(I) ≈ 1e-3) and rounding: within 1 % of Ω (stated).
    let worst = lattice_error(rigid, |s, _| {
        norm([0, 1, 2].map(|a| s.omega_l[a] as f64 - OMEGA[a])) / norm(OMEGA)
    });
    eprintln!("rigid rotation: worst |ω_L − Ω|/|Ω| = {worst:.5}");
    assert!(worst <= 0.01, "worst relative error {worst}");
}

#[test]
fn angular_momentum_near_the_surface_is_omega_too() {
    // Half-space neighbourhoods (queries on the lattice's top face): the tensor still gives Ω.
    let (r, n) = (0.05f32, 10);
    let w = lattice(r, n, rigid);
    let params = NeighborParams::for_radius(r);
    let top = (n - 1) as f32 * 2.0 * r;
    let pts: Vec<[f32; 3]> =
        interior_points(100, 0.25, 0.6).into_iter().map(|p| [p[0], p[1], top]).collect();
    let s = sample_fast(&params, &w, &pts);
    for i in 0..pts.len() {
        let e = norm([0, 1, 2].map(|a| s.omega[a][i] as f64 - OMEGA[a])) / norm(OMEGA);
        assert!(e <= 0.01, "query {i}: relative error {e}");
    }
}

// ---------------------------------------------------------------------------------------------
// Fallback, clamp, errors

#[test]
fn points_outside_every_neighbourhood_get_the_fallback() {
    let w = lattice(0.05, 4, rigid);
    let params = NeighborParams::for_radius(0.05);
    let pts = [
        [10.0, 0.0, 0.0],
        [-1e30, 0.0, 0.0],
        [f32::NAN, 0.0, 0.0],
        [0.0, f32::INFINITY, 0.0],
        [0.15, 0.15, 0.15 + 0.2 + 0.3],
        [0.15, 0.15, 0.15],
    ];
    let s = sample_fast(&params, &w, &pts);
    for i in 0..5 {
        let f = s.get(i);
        assert_eq!(f, WaterSample::default(), "query {i}");
    }
    assert!(s.get(5).weight > 0.0 && s.get(5).count > 0);
    assert_eq!(s.stats.empty, 5);
    // Empty water, and water that is all invalid.
    for water in [
        scene(&[]),
        scene(&[([f32::NAN, 0.0, 0.0], [0.0; 3]), ([0.0; 3], [f32::INFINITY, 0.0, 0.0])]),
    ] {
        let (stats, s) = with_grid(&params, &water, |g, st| (st, sample_with(g, &pts, true, true)));
        assert_eq!((stats.inserted, stats.invalid, stats.dims), (0, water.len(), [1, 1, 1]));
        assert!((0..pts.len()).all(|i| s.get(i) == WaterSample::default()));
    }
}

#[test]
fn max_cell_clamp_gives_the_same_samples() {
    // An outlier far away makes the box huge: with a small max_cells the cells grow (flagged);
    // counts are identical (same per-pair distance test) and velocities agree to the
    // summation-order bound.
    let mut w = lattice(0.05, 8, rigid);
    w.push([20.0, -10.0, 5.0], [1.0, 2.0, 3.0], [0.0; 3], 0.0);
    let pts = interior_points(200, -0.1, 0.8);
    let base = NeighborParams::for_radius(0.05);
    let free = sample_fast(&base, &w, &pts);
    let fs = with_grid(&base, &w, |_, st| st);
    assert!(!fs.grown);
    for max_cells in [1u32, 7, 1000] {
        let p = NeighborParams { max_cells, ..base };
        let st = with_grid(&p, &w, |_, st| st);
        assert!(st.grown && st.dims.iter().product::<u32>() <= max_cells, "{st:?}");
        let s = sample_fast(&p, &w, &pts);
        assert_eq!(s.count, free.count, "max_cells {max_cells}");
        assert_eq!(s.stats.neighbors, free.stats.neighbors);
        assert!(s.stats.candidates >= free.stats.candidates);
        for i in 0..pts.len() {
            let (a, b) = (s.get(i), free.get(i));
            let tol =
                2f32.powi(-18) * (1.0 + a.count as f32) * (1.0 + 1.0 / a.weight.max(1e-30)) * 2.0;
            for k in 0..3 {
                assert!(
                    (a.vel[k] - b.vel[k]).abs() <= tol,
                    "max_cells {max_cells} query {i}: {a:?} {b:?}"
                );
            }
        }
    }
}

#[test]
fn bad_parameters_and_buffers_are_named() {
    let w = lattice(0.05, 2, rigid);
    let p = NeighborParams::for_radius(0.05);
    let named = |q: NeighborParams, name: &str| {
        let layout = GridLayout::new(w.len(), 4);
        let (mut u, mut v) = (vec![0u32; layout.u32s()], vec![0f32; layout.f32s()]);
        let bufs = NeighborBuffers::carve(layout, &mut u, &mut v).unwrap();
        let e = NeighborGrid::build(&q, &w.view(), bufs).map(|_| ()).unwrap_err();
        assert!(matches!(e, Error::InvalidParam { name: n, .. } if n == name), "{name}: {e:?}");
    };
    named(NeighborParams { particle_radius: f32::NAN, ..p }, "particle_radius");
    named(NeighborParams { support_factor: 0.0, ..p }, "support_factor");
    named(NeighborParams { particle_radius: 1e-9, ..p }, "support_factor·particle_radius");
    named(NeighborParams { max_cells: 0, ..p }, "max_cells");
    named(NeighborParams { particle_volume: -1.0, ..p }, "particle_volume");
    named(NeighborParams { angular_regularisation: 0.0, ..p }, "angular_regularisation");
    // Buffers for fewer particles or fewer cells than needed.
    let layout = GridLayout::new(w.len() - 1, p.max_cells);
    let (mut u, mut v) = (vec![0u32; layout.u32s()], vec![0f32; layout.f32s()]);
    let bufs = NeighborBuffers::carve(layout, &mut u, &mut v).unwrap();
    let e = NeighborGrid::build(&p, &w.view(), bufs).map(|_| ()).unwrap_err();
    assert!(matches!(e, Error::BufferTooSmall { .. }), "{e:?}");
    let layout = GridLayout::new(w.len(), 4);
    let (mut u, mut v) = (vec![0u32; layout.u32s() - 1], vec![0f32; layout.f32s()]);
    assert!(NeighborBuffers::carve(layout, &mut u, &mut v).is_err());
    assert_eq!(GridLayout::new(10, 100).u32s(), 101 + 20);
    assert_eq!(GridLayout::new(10, 100).f32s(), 6 * (10 + PAD));
    // Output columns of the wrong length.
    with_grid(&p, &w, |g, _| {
        let (x, mut v, mut c, mut wt) = ([0f32; 2], [[0f32; 2]; 3], [0u32; 1], [0f32; 2]);
        let [a, b, d] = &mut v;
        let mut out = SamplesMut {
            vel: [a, b, d],
            count: &mut c,
            weight: &mut wt,
            vorticity: None,
            eta: None,
            angular: None,
        };
        let e = g.sample([&x, &x, &x], &mut out).unwrap_err();
        assert_eq!(e, Error::LengthMismatch { column: "count", expected: 2, got: 1 });
    });
}

// ---------------------------------------------------------------------------------------------
// η = ∇|ω| (METHOD §9a)

/// Builds the grid of `water`, gives it its water vorticity (every particle, one call) and
/// runs `f` on it.
fn with_vorticity_grid<T>(
    params: &NeighborParams,
    water: &Scene,
    f: impl FnOnce(&NeighborGrid) -> T,
) -> T {
    with_grid(params, water, |g, _| {
        let mut omega = vec![0.0; g.len() + PAD];
        let st = g.water_vorticity(0, &mut omega[..g.len()], None).expect("the whole range");
        assert_eq!(st.queries, g.len());
        f(&g.with_water_vorticity(&omega).expect("finite"))
    })
}

/// η at `points` from `grid.sample` (with ω and the angular term too when `all`), and the
/// other outputs of that call.
fn eta_with(grid: &NeighborGrid, points: &[[f32; 3]], all: bool) -> (Vec<[f32; 3]>, Samples) {
    let n = points.len();
    let [px, py, pz] = columns(points);
    let mut e = [vec![f32::NAN; n], vec![f32::NAN; n], vec![f32::NAN; n]];
    let mut s = Samples {
        vel: [vec![0.0; n], vec![0.0; n], vec![0.0; n]],
        count: vec![0; n],
        weight: vec![0.0; n],
        vort: [vec![0.0; n], vec![0.0; n], vec![0.0; n]],
        omega: [vec![0.0; n], vec![0.0; n], vec![0.0; n]],
        offset: [vec![0.0; n], vec![0.0; n], vec![0.0; n]],
        stats: SampleStats::default(),
    };
    let [vx, vy, vz] = &mut s.vel;
    let [wx, wy, wz] = &mut s.vort;
    let [ox, oy, oz] = &mut s.omega;
    let [cx, cy, cz] = &mut s.offset;
    let [ex, ey, ez] = &mut e;
    let mut out = SamplesMut {
        vel: [vx, vy, vz],
        count: &mut s.count,
        weight: &mut s.weight,
        vorticity: all.then_some([wx, wy, wz]),
        eta: Some([ex, ey, ez]),
        angular: all.then_some(AngularMut { omega: [ox, oy, oz], centre_offset: [cx, cy, cz] }),
    };
    s.stats = grid.sample([&px, &py, &pz], &mut out).expect("matching columns");
    ((0..n).map(|i| [e[0][i], e[1][i], e[2][i]]).collect(), s)
}

/// |ω| in f64 of an f32 vorticity, as the fast path forms it.
fn mag(w: [f32; 3]) -> f64 {
    norm(f64s(w))
}

/// The sampling contract's bound on ‖ω_fast − ω_ref‖ at `q` (√3 × the per-component bound,
/// or ‖ω_fast‖ + ‖ω_ref‖ when only one of them fell back).
fn vorticity_bound(params: &NeighborParams, water: &Scene, q: [f32; 3], fast: &WaterSample) -> f64 {
    let h = params.support() as f64;
    let kappa = params.particle_volume as f64 * 8.0 / (core::f64::consts::PI * h.powi(3));
    let r = reference::sample_water::<f64>(params, &water.view(), q);
    let wmin = (fast.weight as f64).min(r.weight);
    if wmin > 0.0 {
        let n = fast.count.max(r.count) as f64;
        let t = truth(params, water, q);
        3f64.sqrt() * 2f64.powi(-14) * (1.0 + n).powi(2) * (1.0 + 1.0 / wmin) * kappa * t.vmax / h
    } else {
        mag(fast.vorticity) + norm(r.vorticity)
    }
}

proptest! {
    #![proptest_config(config(192, 0x6e62_7232))]

    /// The water vorticity column is |ω| of the sampler at each particle, bit for bit; fast η
    /// agrees with `reference::vorticity_gradient::<f32>` and `::<f64>` to the bound of the
    /// module docs; η is the same with and without the other optional outputs, and they do
    /// not change velocity, count or weight; never a non-finite value.
    #[test]
    fn vorticity_gradient_matches_references(
        r in radius(),
        ps in sampler_water(32),
        qs in queries(10),
        snap in 0usize..4,
    ) {
        let max_cells = NeighborParams::for_radius(r).max_cells;
        let (params, w, points) = case(r, &ps, &qs, max_cells, snap);
        let h = params.support();
        let water_pos: Vec<[f32; 3]> = (0..w.len()).map(|j| [w.x[j], w.y[j], w.z[j]]).collect();
        let (eta, eta_all, plain, omega, at_water) = with_vorticity_grid(&params, &w, |g| {
            let mut omega = vec![f32::NAN; w.len()];
            for (k, &j) in g.order.iter().enumerate() {
                omega[j as usize] = g.water_vorticity.unwrap()[k];
            }
            let (eta, only) = eta_with(g, &points, false);
            let (eta_all, all) = eta_with(g, &points, true);
            let plain = sample_with(g, &points, false, false);
            for i in 0..points.len() {
                assert_eq!(only.get(i).vel, plain.get(i).vel);
                assert_eq!((only.count[i], only.weight[i]), (plain.count[i], plain.weight[i]));
                assert_eq!(all.get(i).vel, plain.get(i).vel);
            }
            (eta, eta_all, all, omega, sample_with(g, &water_pos, true, false))
        });
        let kappa = params.particle_volume as f64 * 8.0 / (core::f64::consts::PI * (h as f64).powi(3));
        let mut bound = vec![0.0; w.len()];
        for (j, &pj) in water_pos.iter().enumerate() {
            if !omega[j].is_nan() {
                let f = at_water.get(j);
                prop_assert_eq!(omega[j].to_bits(), (mag(f.vorticity) as f32).to_bits());
                bound[j] = vorticity_bound(&params, &w, pj, &f);
            }
        }
        for (i, &p) in points.iter().enumerate() {
            let e = eta[i];
            prop_assert!(e.iter().all(|c| c.is_finite()), "query {} {:?}: η {:?}", i, p, e);
            prop_assert_eq!(e.map(f32::to_bits), eta_all[i].map(f32::to_bits));
            let r64 = reference::vorticity_gradient::<f64>(&params, &w.view(), p);
            let r32 = reference::vorticity_gradient::<f32>(&params, &w.view(), p);
            let fx = plain.get(i);
            let bx = vorticity_bound(&params, &w, p, &fx);
            let here = mag(fx.vorticity);
            let (mut sum, mut top, mut top_b, mut n) = (0.0, here, bx, 0.0);
            for (j, &pj) in water_pos.iter().enumerate() {
                let d2: f64 = (0..3).map(|a| (pj[a] as f64 - p[a] as f64).powi(2)).sum();
                if !omega[j].is_nan() && p.iter().all(|c| c.is_finite()) && d2 < (h as f64).powi(2) * (1.0 + 1e-5) {
                    sum += bound[j] + bx;
                    top = top.max(omega[j] as f64 + bound[j]);
                    top_b = top_b.max(bound[j]);
                    n += 1.0;
                }
            }
            let tol = 1.5 * kappa / h as f64 * sum
                + 2f64.powi(-14) * (1.0 + n) * (1.0 + n) * kappa / h as f64 * (top + top_b)
                + 1e-30;
            for a in 0..3 {
                for (rv, what) in [(r32[a].to_f64(), "f32"), (r64[a], "f64")] {
                    prop_assert!((e[a] as f64 - rv).abs() <= tol,
                        "query {} {:?} vs {}: η {:?} ref {:e} > tol {:e}", i, p, what, e, rv, tol);
                }
            }
        }
    }
}

proptest! {
    #![proptest_config(config(128, 0x6e62_7233))]

    /// `cells_near` marks the cell of every valid particle within h_k of a point, and η from
    /// a water vorticity restricted to the marked cells is bit-identical to η from the full
    /// one; the restricted column is the full one in marked cells and 0 elsewhere.
    #[test]
    fn vorticity_near_the_points_gives_the_same_eta(
        r in radius(),
        ps in sampler_water(40),
        qs in queries(12),
        max_cells in prop_oneof![Just(1u32), 2u32..64, Just(1u32 << 21)],
        snap in 0usize..4,
    ) {
        let (params, w, points) = case(r, &ps, &qs, max_cells, snap);
        let h = params.support();
        let cols = columns(&points);
        with_grid(&params, &w, |g, _| {
            let words = g.cell_words();
            let (mut seen, mut near) = (vec![7u32; words], vec![7u32; words]);
            let marked = g.cells_near([&cols[0], &cols[1], &cols[2]], &mut seen, &mut near).unwrap();
            let is_marked = |c: u32| near[c as usize / 32] >> (c % 32) & 1 == 1;
            prop_assert_eq!(marked, (0..g.geometry.cells() as u32).filter(|&c| is_marked(c)).count());
            for &p in &points {
                for j in within(&w, p, h) {
                    prop_assert!(is_marked(g.cell_of[j]), "particle {} near {:?} unmarked", j, p);
                }
            }
            let m = g.len();
            let (mut full, mut part) = (vec![0.0; m + PAD], vec![0.0; m + PAD]);
            g.water_vorticity(0, &mut full[..m], None).unwrap();
            let st = g.water_vorticity(0, &mut part[..m], Some(&near)).unwrap();
            let inside: Vec<bool> = g.order.iter().map(|&i| is_marked(g.cell_of[i as usize])).collect();
            prop_assert_eq!(st.queries, inside.iter().filter(|&&b| b).count());
            for k in 0..m {
                let want = if inside[k] { full[k] } else { 0.0 };
                prop_assert_eq!(part[k].to_bits(), want.to_bits());
            }
            let (a, _) = eta_with(&g.with_water_vorticity(&full).unwrap(), &points, false);
            let (b, _) = eta_with(&g.with_water_vorticity(&part).unwrap(), &points, false);
            prop_assert_eq!(a, b);
            Ok(())
        })?;
    }
}

#[test]
fn vorticity_gradient_of_a_linear_vorticity_magnitude() {
    // v = (0, 0, a·(y + y0)²): ω = ∇×v = (2a·(y + y0), 0, 0), so |ω| = 2a·(y + y0) and
    // η = (0, 2a, 0), at points at least 2h_k from the lattice boundary (full neighbourhoods
    // for the point and for every water particle it sums over). Stated bounds: the mean η
    // within 5 % of (0, 2a, 0) (measured 2.0 %), every point within 10 % (measured 5.6 %)
    // and 5° (measured 1.4°).
    let (a, y0) = (1.5, 0.2);
    let (r, n) = (0.05f32, 16);
    let w = lattice(r, n, |x| [0.0, 0.0, a * (x[1] + y0) * (x[1] + y0)]);
    let params = NeighborParams::for_radius(r);
    let reach = 2.0 * params.support();
    let pts = interior_points(300, reach, (n - 1) as f32 * 2.0 * r - reach);
    let eta = with_vorticity_grid(&params, &w, |g| eta_with(g, &pts, false).0);
    let want = [0.0, 2.0 * a, 0.0];
    let (mut worst_mag, mut worst_angle, mut mean) = (0f64, 0f64, [0f64; 3]);
    for e in &eta {
        let e = f64s(*e);
        let len = norm(e);
        worst_mag = worst_mag.max((len - want[1]).abs() / want[1]);
        worst_angle = worst_angle.max((e[1] / len).clamp(-1.0, 1.0).acos().to_degrees());
        for k in 0..3 {
            mean[k] += e[k] / eta.len() as f64;
        }
    }
    let mean_err = norm([0, 1, 2].map(|k| mean[k] - want[k])) / want[1];
    eprintln!(
        "linear |ω|: mean η error {mean_err:.4}, worst |η| error {worst_mag:.4}, \
         worst angle {worst_angle:.2}°"
    );
    assert!(mean_err <= 0.05, "mean η {mean:?}");
    assert!(worst_mag <= 0.1 && worst_angle <= 5.0, "|η| {worst_mag}, angle {worst_angle}°");
}

#[test]
fn vorticity_gradient_outside_the_water_is_zero() {
    // Points without a water neighbour, non-finite points, empty water: η = 0.
    let w = lattice(0.05, 6, rigid);
    let params = NeighborParams::for_radius(0.05);
    let top = 5.0 * 0.1;
    let h = params.support();
    let pts = [
        [0.25, 0.25, top + h + 1e-3],
        [-h - 1e-3, 0.25, 0.25],
        [10.0, -3.0, 4.0],
        [f32::NAN, 0.0, 0.0],
        [0.0, f32::INFINITY, 0.0],
    ];
    let eta = with_vorticity_grid(&params, &w, |g| eta_with(g, &pts, false).0);
    assert!(eta.iter().all(|e| *e == [0.0; 3]), "{eta:?}");
    let eta = with_vorticity_grid(&params, &scene(&[]), |g| eta_with(g, &pts, false).0);
    assert!(eta.iter().all(|e| *e == [0.0; 3]), "{eta:?}");
    // Just above and on the top face of a sheared block (|ω| = 6y inside): the SPH |ω_j| of
    // the outer layer is underestimated (no neighbours above), so η is finite and points
    // into the water, as the module docs say.
    let w = lattice(0.05, 6, |x| [0.0, 0.0, 3.0 * x[1] * x[1]]);
    let pts = [[0.25, top + 0.5 * h, 0.25], [0.25, top, 0.25]];
    let eta = with_vorticity_grid(&params, &w, |g| eta_with(g, &pts, false).0);
    assert!(eta.iter().flatten().all(|c| c.is_finite()), "{eta:?}");
    assert!(eta.iter().all(|e| e[1] < 0.0), "{eta:?}");
}

#[test]
fn water_vorticity_chunks_and_checks() {
    // Chunked water vorticity equals one call; bad ranges, short or non-finite columns and η
    // without a water vorticity are errors.
    let w = lattice(0.05, 8, rigid);
    let params = NeighborParams::for_radius(0.05);
    with_grid(&params, &w, |g, _| {
        let m = g.len();
        let mut whole = vec![0.0; m + PAD];
        g.water_vorticity(0, &mut whole[..m], None).unwrap();
        let mut parts = vec![0.0; m + PAD];
        let (a, b) = parts[..m].split_at_mut(100);
        g.water_vorticity(0, a, None).unwrap();
        g.water_vorticity(100, b, None).unwrap();
        assert_eq!(whole, parts);
        let e = g.water_vorticity(m - 1, &mut parts[..2], None).unwrap_err();
        assert!(matches!(e, Error::LengthMismatch { column: "water_vorticity", .. }), "{e:?}");
        let short = g.with_water_vorticity(&whole[..m]).map(|_| ()).unwrap_err();
        assert!(matches!(short, Error::BufferTooSmall { .. }), "{short:?}");
        whole[m + 3] = f32::NAN;
        assert!(g.with_water_vorticity(&whole).is_err());
        let x = [0.1f32];
        let (mut v, mut c, mut wt, mut e) = ([[0f32; 1]; 3], [0u32], [0f32], [[0f32; 1]; 3]);
        let [v0, v1, v2] = &mut v;
        let [e0, e1, e2] = &mut e;
        let mut out = SamplesMut {
            vel: [v0, v1, v2],
            count: &mut c,
            weight: &mut wt,
            vorticity: None,
            eta: Some([e0, e1, e2]),
            angular: None,
        };
        let err = g.sample([&x, &x, &x], &mut out).unwrap_err();
        assert!(matches!(err, Error::InvalidParam { name: "SamplesMut::eta", .. }), "{err:?}");
    });
}
