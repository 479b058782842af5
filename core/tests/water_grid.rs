//! The grid sampler (`froth_core::water_grid`, METHOD §8, §7, §9a): fast path against
//! `reference::water_grid` / `reference::sample_water_grid` in f32 under the module's tolerance
//! contract, the scatter split into any pieces, the fallback and the errors, and its accuracy
//! on lattice fields, measured against the exact fields and against the particle sampler.

mod common;

use common::{
    OMEGA, Reversed, Scene, columns, config, interior_points, lattice, linear_field, linear_norm,
    rigid, sampler_coord, sampler_water, scene,
};
use froth_core::neighbors::{
    GridLayout, NeighborBuffers, NeighborGrid, NeighborParams, SampleStats, SamplesMut, WaterSample,
};
use froth_core::reference::{self, RefGridSample};
use froth_core::water_grid::{
    BRICK, Columns, MIN_MASS, NODE_FLOATS, SLAB_PLANES, WaterGrid, WaterGridBuffers,
    WaterGridGeometry, WaterGridLayout, WaterGridParams, bin, brick_spans, mark_points, near_mask,
};
use froth_core::{Error, Params, Serial};
use proptest::prelude::*;

// ---------------------------------------------------------------------------------------------
// Helpers

fn params_for(r: f32, max_nodes: usize) -> WaterGridParams {
    WaterGridParams::from_params(&Params::for_radius(r), max_nodes)
}

/// A fast grid built on this thread, copied out.
struct Fast {
    geometry: WaterGridGeometry,
    nodes: Vec<f32>,
    omega: Vec<f32>,
    count: Vec<f32>,
}

fn with_grid<T>(
    params: &WaterGridParams,
    water: &Scene,
    vorticity: bool,
    f: impl FnOnce(&WaterGrid) -> T,
) -> T {
    let layout = WaterGridLayout::new(water.len(), params.max_nodes);
    let (mut u, mut v) = (vec![7u32; layout.u32s()], vec![7.0f32; layout.f32s()]);
    let bufs = WaterGridBuffers::carve(layout, &mut u, &mut v).expect("sized by the layout");
    let (grid, _) = WaterGrid::build(params, &water.view(), bufs, vorticity).expect("valid build");
    f(&grid)
}

fn fast(params: &WaterGridParams, water: &Scene) -> Fast {
    with_grid(params, water, true, |g| Fast {
        geometry: g.geometry,
        nodes: g.nodes.to_vec(),
        omega: g.omega.expect("asked for").to_vec(),
        count: g.count.to_vec(),
    })
}

/// Owned outputs of the batch sampler.
struct Samples {
    out: Vec<WaterSample>,
    stats: SampleStats,
}

fn sample_with(grid: &WaterGrid, points: &[[f32; 3]], vort: bool, eta: bool) -> Samples {
    collect(points, vort, eta, |p, out| grid.sample(p, out).expect("matching columns"))
}

/// Runs a sampler over `points` into fresh columns (ω and η only when asked; unwritten
/// entries start as NaN) and collects the samples.
fn collect(
    points: &[[f32; 3]],
    vort: bool,
    eta: bool,
    sample: impl FnOnce([&[f32]; 3], &mut SamplesMut) -> SampleStats,
) -> Samples {
    let n = points.len();
    let [px, py, pz] = columns(points);
    let z = || vec![f32::NAN; n];
    let (mut vel, mut count, mut weight) = ([z(), z(), z()], vec![u32::MAX; n], z());
    let (mut w, mut e) = ([z(), z(), z()], [z(), z(), z()]);
    let [vx, vy, vz] = &mut vel;
    let [wx, wy, wz] = &mut w;
    let [ex, ey, ez] = &mut e;
    let mut out = SamplesMut {
        vel: [vx, vy, vz],
        count: &mut count,
        weight: &mut weight,
        vorticity: vort.then_some([wx, wy, wz]),
        eta: eta.then_some([ex, ey, ez]),
        angular: None,
    };
    let stats = sample([&px, &py, &pz], &mut out);
    let at = |c: &[Vec<f32>; 3], i: usize| [c[0][i], c[1][i], c[2][i]];
    let out = (0..n)
        .map(|i| WaterSample {
            vel: at(&vel, i),
            count: count[i],
            weight: weight[i],
            vorticity: if vort { at(&w, i) } else { [0.0; 3] },
            eta: if eta { at(&e, i) } else { [0.0; 3] },
            ..WaterSample::default()
        })
        .collect();
    Samples { out, stats }
}

fn sample_fast(params: &WaterGridParams, water: &Scene, points: &[[f32; 3]]) -> Samples {
    with_grid(params, water, true, |g| sample_with(g, points, true, true))
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

fn f64s(v: [f32; 3]) -> [f64; 3] {
    v.map(|c| c as f64)
}

/// The scales of the tolerance contract at `p`: (u, G_M, G_m, G_A) from the reference nodes.
fn scales(g: &WaterGridGeometry, nodes: &[f32], omega: &[f32], p: [f32; 3]) -> [f64; 4] {
    let Some((b, f)) = g.locate(p) else { return [0.0; 4] };
    let inv = g.inv_spacing;
    let (mut u, mut gm_, mut gm, mut ga) = (0f64, 0f64, 0f64, 0f64);
    for dz in 0..2 {
        for dy in 0..2 {
            for dx in 0..2 {
                let d = [dx, dy, dz];
                let w = |a: usize| if d[a] == 1 { f[a] } else { 1.0 - f[a] };
                let grad = inv * (w(1) * w(2) + w(0) * w(2) + w(0) * w(1));
                let n = g.index(b[0] + dx, b[1] + dy, b[2] + dz);
                let c = &nodes[NODE_FLOATS * n..NODE_FLOATS * n + NODE_FLOATS];
                let big = c[..3].iter().fold(0f64, |m, &v| m.max(v.abs() as f64));
                if c[3] > 0.0 {
                    u = u.max(big / c[3] as f64);
                }
                gm_ += grad * big;
                gm += grad * c[3] as f64;
                ga += grad * omega[n].abs() as f64;
            }
        }
    }
    [u, gm_, gm, ga]
}

/// Checks one fast sample against the f32 reference under the module's contract.
fn assert_contract(
    params: &WaterGridParams,
    g: &WaterGridGeometry,
    nodes: &[f32],
    omega: &[f32],
    p: [f32; 3],
    fast: &WaterSample,
    want: &RefGridSample<f32>,
) -> Result<(), TestCaseError> {
    let [u, g_m3, g_m, g_a] = scales(g, nodes, omega, p);
    let m = want.weight as f64;
    if (m - MIN_MASS as f64).abs() <= 2f64.powi(-20) * m {
        return Ok(()); // on the fallback threshold: either side is right
    }
    prop_assert_eq!(fast.weight == 0.0, want.weight == 0.0, "fallback at {:?}", p);
    if want.weight == 0.0 {
        prop_assert_eq!(*fast, WaterSample::default());
        return Ok(());
    }
    prop_assert!((fast.weight as f64 - m).abs() <= 2f64.powi(-21) * m * 2.0, "m at {:?}", p);
    for a in 0..3 {
        let tol = 2f64.powi(-19) * u + 2f64.powi(-23) * (want.vel[a] as f64).abs();
        prop_assert!((fast.vel[a] - want.vel[a]).abs() as f64 <= tol, "v at {:?}", p);
    }
    prop_assert!(fast.count.abs_diff(want.count) <= 1, "count at {:?}", p);
    let kg = params.particle_volume as f64 / g.spacing.powi(3);
    let b_w = 2f64.powi(-16) * kg * (g_m3 + g_m * u);
    for a in 0..3 {
        prop_assert!(
            (fast.vorticity[a] - want.vorticity[a]).abs() as f64 <= b_w,
            "ω at {:?}: {:?} vs {:?} (bound {:e})",
            p,
            fast.vorticity,
            want.vorticity,
            b_w
        );
    }
    let wm = norm(f64s(want.vorticity));
    let b_e = 2f64.powi(-16) * kg * (g_a + g_m * (wm + 3f64.sqrt() * b_w / kg.max(1e-300)))
        + kg * g_m * 3f64.sqrt() * b_w;
    for a in 0..3 {
        prop_assert!(
            (fast.eta[a] - want.eta[a]).abs() as f64 <= b_e,
            "η at {:?}: {:?} vs {:?} (bound {:e})",
            p,
            fast.eta,
            want.eta,
            b_e
        );
    }
    Ok(())
}

/// Coordinates relative to h_k = 1 scaled by `h` (edge values kept as they are).
fn scaled(ps: &[([f32; 3], [f32; 3])], h: f32) -> Vec<([f32; 3], [f32; 3])> {
    ps.iter().map(|&(p, v)| (p.map(|c| if c.abs() < 1e6 { c * h } else { c }), v)).collect()
}

fn query() -> impl Strategy<Value = [f32; 3]> {
    prop_oneof![
        4 => [-2.0f32..5.0, -2.0f32..5.0, -2.0f32..5.0],
        1 => [sampler_coord(), sampler_coord(), sampler_coord()],
    ]
}

// ---------------------------------------------------------------------------------------------
// Fast path against the reference

proptest! {
    #![proptest_config(config(32, 0x7767_7233))]

    /// Dense water, so the scatter takes most particles through its eight-lane head (a slab's
    /// particles eight at a time) and few through the scalar tail: the nodes are bit-identical
    /// to `reference::water_grid::<f32>`, also with particles on the quarter-spacing lattice
    /// (offsets of exactly ±½, where the base node steps).
    #[test]
    fn dense_water_scatters_as_the_reference(
        ps in prop::collection::vec(
            ([0.0f32..3.0, 0.0f32..3.0, 0.0f32..3.0], [-2.0f32..2.0, -2.0f32..2.0, -2.0f32..2.0]),
            200..1500,
        ),
        snap in 1usize..5,
    ) {
        let params = params_for(0.25, 1 << 16);
        let quarter = 0.25 * params.spacing() as f32;
        let ps: Vec<_> = ps
            .iter()
            .enumerate()
            .map(|(i, &(p, v))| {
                (if i % snap == 0 { p.map(|c| (c / quarter).round() * quarter) } else { p }, v)
            })
            .collect();
        let w = scene(&ps);
        let f = fast(&params, &w);
        let count = f.geometry.nodes();
        let (mut nodes, mut boxed) = (vec![0f32; 4 * count], vec![0f32; count]);
        let view = w.view();
        let (g, _) = reference::water_grid::<f32>(&params, &view, &mut nodes, &mut boxed, None)
            .unwrap();
        prop_assert_eq!(g, f.geometry);
        prop_assert!(ps.len() / g.slabs() >= 16, "{} particles in {} slabs", ps.len(), g.slabs());
        let same = nodes.iter().zip(&f.nodes).all(|(a, b)| a.to_bits() == b.to_bits());
        prop_assert!(same, "nodes differ");
    }
}

proptest! {
    #![proptest_config(config(256, 0x7767_7231))]

    /// Nodes and A_n are bit-identical to `reference::water_grid::<f32>`; the samples meet the
    /// contract; the stats agree.
    #[test]
    fn fast_path_matches_the_reference(
        r in prop_oneof![Just(0.25f32), 0.01f32..2.0],
        ps in sampler_water(200),
        qs in prop::collection::vec(query(), 0..64),
        max_nodes in prop_oneof![Just(216usize), 217usize..2000, Just(1usize << 20)],
    ) {
        let params = params_for(r, max_nodes);
        let h = params.support;
        let w = scene(&scaled(&ps, h));
        let points: Vec<[f32; 3]> = qs.iter().map(|q| q.map(|c| if c.abs() < 1e6 { c * h } else { c })).collect();
        let f = fast(&params, &w);
        let count = f.geometry.nodes();
        let (mut nodes, mut omega, mut boxed) = (vec![0f32; 4 * count], vec![0f32; count], vec![0f32; count]);
        let (g, stats) = reference::water_grid::<f32>(&params, &w.view(), &mut nodes, &mut boxed, Some(&mut omega)).unwrap();
        prop_assert_eq!(g, f.geometry);
        prop_assert!(stats.dims.iter().all(|&d| d >= 6));
        prop_assert!(nodes.iter().zip(&f.nodes).all(|(a, b)| a.to_bits() == b.to_bits()), "nodes differ");
        prop_assert!(omega.iter().zip(&f.omega).all(|(a, b)| a.to_bits() == b.to_bits()), "A differs");
        prop_assert!(boxed.iter().zip(&f.count).all(|(a, b)| a.to_bits() == b.to_bits()), "C differs");
        prop_assert!(count <= max_nodes);
        let s = sample_fast(&params, &w, &points);
        prop_assert_eq!(s.stats.queries, points.len());
        for (i, &p) in points.iter().enumerate() {
            let want = reference::sample_water_grid(&params, &g, &nodes, &boxed, Some(&omega), p);
            assert_contract(&params, &g, &nodes, &omega, p, &s.out[i], &want)?;
            let fs = &s.out[i];
            let finite = fs.vel.iter().chain(&fs.vorticity).chain(&fs.eta).all(|c| c.is_finite());
            prop_assert!(finite && fs.weight.is_finite(), "non-finite sample {:?}", fs);
        }
    }

    /// The sampler takes points in groups of lanes and a scalar tail: each point's sample is
    /// bit-identical taken in a batch at any offset, taken alone, and with or without the ω
    /// and η columns, and the stats add up (the pipeline's chunks cut the batches anywhere).
    #[test]
    fn a_sample_does_not_depend_on_its_lane(
        ps in sampler_water(200),
        qs in prop::collection::vec(query(), 1..40),
        skip in 0usize..9,
    ) {
        let params = params_for(0.25, 1 << 16);
        let w = scene(&scaled(&ps, params.support));
        let points: Vec<[f32; 3]> = qs.iter().map(|q| q.map(|c| if c.abs() < 1e6 { c * params.support } else { c })).collect();
        let bits = |s: &WaterSample| {
            let f = s.vel.iter().chain(&s.vorticity).chain(&s.eta).chain([&s.weight]);
            (f.map(|c| c.to_bits()).collect::<Vec<_>>(), s.count)
        };
        with_grid(&params, &w, true, |g| {
            let all = sample_with(g, &points, true, true);
            let tail = sample_with(g, &points[skip.min(points.len())..], true, true);
            let bare = sample_with(g, &points, false, false);
            let mut empty = 0;
            for (i, &p) in points.iter().enumerate() {
                let one = sample_with(g, &[p], true, true);
                empty += one.stats.empty;
                prop_assert_eq!(bits(&all.out[i]), bits(&one.out[0]), "point {} alone", i);
                if i >= skip {
                    prop_assert_eq!(bits(&all.out[i]), bits(&tail.out[i - skip]), "point {} shifted", i);
                }
                let (a, b) = (&all.out[i], &bare.out[i]);
                prop_assert_eq!((a.vel.map(f32::to_bits), a.weight.to_bits(), a.count), (b.vel.map(f32::to_bits), b.weight.to_bits(), b.count));
            }
            prop_assert_eq!(all.stats.empty, empty);
            Ok(())
        })?;
    }

    /// Scattering the slabs in any grouping of pieces (the even slabs, then the odd ones, as the
    /// pipeline's threads do) gives the nodes of the one-thread build, bit for bit.
    #[test]
    fn scatter_in_pieces_is_bit_identical(
        ps in sampler_water(300),
        per in 1usize..4,
    ) {
        let params = params_for(0.25, 1 << 16);
        let w = scene(&scaled(&ps, params.support));
        let f = fast(&params, &w);
        let layout = WaterGridLayout::new(w.len(), params.max_nodes);
        let (mut slab_start, mut order) = (vec![0u32; layout.slab_starts()], vec![0u32; w.len()]);
        let (bins, _) = bin(&params, &w.view(), &mut slab_start, &mut order).unwrap();
        let g = bins.geometry;
        let plane = NODE_FLOATS * g.plane();
        let mut nodes = vec![0f32; NODE_FLOATS * g.nodes()];
        let slabs = g.slabs();
        for odd in [0, 1] {
            let offset = odd * SLAB_PLANES * plane;
            // Pieces of `per` slab pairs: pair q holds planes 2qP + odd·P .. 2(q+1)P + odd·P.
            for (k, piece) in nodes[offset..].chunks_mut(2 * per * SLAB_PLANES * plane).enumerate() {
                let first_pair = k * per;
                let mine = (first_pair..first_pair + per).map(|q| 2 * q + odd).filter(|&s| s < slabs);
                let first_plane = 2 * first_pair * SLAB_PLANES + odd * SLAB_PLANES;
                bins.scatter(&w.view(), mine, piece, first_plane).unwrap();
            }
        }
        prop_assert!(nodes.iter().zip(&f.nodes).all(|(a, b)| a.to_bits() == b.to_bits()));
        // The pipeline's driver, cut into 3·per chunks run last to first: the same nodes,
        // C_n and A_n.
        let (mut u, mut v) = (vec![7u32; layout.u32s()], vec![7.0f32; layout.f32s()]);
        let bufs = WaterGridBuffers::carve(layout, &mut u, &mut v).unwrap();
        let mut runner = Reversed(3 * per);
        let (grid, _) = WaterGrid::build_with(&mut runner, &params, &w.view(), bufs, true).unwrap();
        let same = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
        prop_assert!(same(grid.nodes, &f.nodes) && same(grid.count, &f.count));
        prop_assert!(same(grid.omega.unwrap(), &f.omega));
    }
}

/// The pipeline bins the water in up to `BIN_CHUNKS` index ranges at once; with invalid
/// particles scattered through the ranges (so every chunk leaves gaps in `order`), any number
/// of chunks gives the one-chunk grid bit for bit, and the same counts.
#[test]
fn binning_in_chunks_with_invalid_particles_is_bit_identical() {
    let params = params_for(0.05, 1 << 16);
    let l = lattice(0.05, 9, |p| [p[1], -p[0], 0.3]);
    let ps: Vec<_> = (0..l.len())
        .map(|i| {
            let (p, v) = ([l.x[i], l.y[i], l.z[i]], [l.vx[i], l.vy[i], l.vz[i]]);
            let p = if i % 7 == 3 { [f32::NAN, p[1], p[2]] } else { p };
            let v = if i % 11 == 5 { [f32::INFINITY, 0.0, 0.0] } else { v };
            (p, v)
        })
        .collect();
    let w = scene(&ps);
    let layout = WaterGridLayout::new(w.len(), params.max_nodes);
    let build = |chunks: usize| {
        let (mut u, mut v) = (vec![7u32; layout.u32s()], vec![7.0f32; layout.f32s()]);
        let bufs = WaterGridBuffers::carve(layout, &mut u, &mut v).unwrap();
        let mut runner = Reversed(chunks);
        let (g, stats) =
            WaterGrid::build_with(&mut runner, &params, &w.view(), bufs, true).unwrap();
        let bits = |c: &[f32]| c.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        (bits(g.nodes), bits(g.count), bits(g.omega.unwrap()), stats)
    };
    let one = build(1);
    assert!(one.3.invalid > 100 && one.3.inserted > 500, "{:?}", one.3);
    for chunks in [2, 3, 5, 8, 13, 64] {
        assert!(build(chunks) == one, "{chunks} chunks");
    }
}

/// Every f32 of a sample as bits, and its count.
fn sample_bits(s: &WaterSample) -> Vec<u32> {
    let mut v: Vec<u32> =
        [s.vel, s.vorticity, s.eta].iter().flatten().map(|x| x.to_bits()).collect();
    v.extend([s.weight.to_bits(), s.count]);
    v
}

/// Built for some query points only, the grid leaves out the water far from them
/// (`WaterGridStats::far`), clears and filters only the near bricks' rows, and gives exactly
/// those points the whole grid's samples, bit for bit, for any chunking: a cluster, points on
/// brick edges, a lone point at the far corner, and points outside the nodes or not finite.
#[test]
fn a_grid_built_near_its_points_samples_them_as_the_whole_grid() {
    let r = 0.05;
    let params = params_for(r, 1 << 18);
    let w = lattice(r, 24, |p| [(3.0 * p[1]).sin(), -p[0] * p[2], 0.3 * p[2] * p[2]]);
    let g = fast(&params, &w).geometry;
    let mut seed = 0x2545_f491_4f6c_dd1du64;
    let mut unit = || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (seed >> 40) as f32 / (1u64 << 24) as f32
    };
    let mut points: Vec<[f32; 3]> =
        (0..500).map(|_| [0.3 + 0.4 * unit(), 0.2 + 0.5 * unit(), 0.4 + 0.3 * unit()]).collect();
    // On brick edges along each axis (node coordinates a multiple of BRICK, and just below).
    let at = |n: [f64; 3]| n.map(|c| c as f32);
    for k in [BRICK, 2 * BRICK, 3 * BRICK] {
        for d in [-1e-3, 0.0, 1e-3] {
            let t = k as f64 + d;
            let node = |a: usize, t: f64| g.origin[a] + t * g.spacing;
            points.push(at([node(0, t), node(1, 6.0), node(2, 7.0)]));
            points.push(at([node(0, 9.0), node(1, t), node(2, 5.0)]));
            points.push(at([node(0, 5.0), node(1, 8.0), node(2, t)]));
        }
    }
    points.extend([[2.25, 2.2, 2.25], [50.0, 0.0, 0.0], [f32::NAN, 0.5, 0.5], [-3.0, 0.5, 0.5]]);
    let whole = sample_fast(&params, &w, &points);
    let layout = WaterGridLayout::new(w.len(), params.max_nodes);
    let [px, py, pz] = columns(&points);
    for chunks in [1, 2, 5] {
        let (mut u, mut v) = (vec![7u32; layout.u32s()], vec![7.0f32; layout.f32s()]);
        let bufs = WaterGridBuffers::carve(layout, &mut u, &mut v).unwrap();
        let mut runner = Reversed(chunks);
        let view = w.view();
        let (grid, stats) =
            WaterGrid::build_near_with(&mut runner, &params, &view, bufs, true, [&px, &py, &pz])
                .unwrap();
        assert!(stats.far > w.len() / 4 && stats.inserted > 1000, "{stats:?}");
        assert_eq!(stats.inserted + stats.far + stats.invalid, stats.input);
        // The passes ran over the near rows only: nodes far from them keep the buffers' fill.
        assert!(stats.near_rows, "{stats:?}");
        assert!(grid.nodes.contains(&7.0), "the whole grid was cleared");
        let near = sample_with(&grid, &points, true, true);
        for (i, (a, b)) in near.out.iter().zip(&whole.out).enumerate() {
            assert_eq!(
                sample_bits(a),
                sample_bits(b),
                "{chunks} chunks, point {i} {:?}",
                points[i]
            );
        }
        assert_eq!(near.stats, whole.stats);
    }
}

/// A few particles spread over a large grid leave too short an order buffer for the near
/// bricks' spans: the build falls back to the whole grid's passes, says so in its stats, and
/// samples the points as the whole grid does.
#[test]
fn a_near_build_without_room_for_its_spans_runs_the_whole_grid() {
    let params = params_for(0.05, 1 << 18);
    let v = [0.5, 0.0, -0.5];
    let w = scene(&[([0.0, 0.0, 0.0], v), ([1.5, 1.2, 1.4], v), ([0.1, 0.05, 0.0], v)]);
    let points = [[0.05f32, 0.02, 0.0], [1.5, 1.2, 1.35]];
    let layout = WaterGridLayout::new(w.len(), params.max_nodes);
    let (mut u, mut v) = (vec![7u32; layout.u32s()], vec![7.0f32; layout.f32s()]);
    let bufs = WaterGridBuffers::carve(layout, &mut u, &mut v).unwrap();
    let [px, py, pz] = columns(&points);
    let (grid, stats) =
        WaterGrid::build_near_with(&mut Serial, &params, &w.view(), bufs, true, [&px, &py, &pz])
            .unwrap();
    assert!(grid.geometry.brick_rows() > w.len(), "{:?}", grid.geometry);
    assert!(!stats.near_rows && !grid.nodes.contains(&7.0), "{stats:?}");
    let near = sample_with(&grid, &points, true, true);
    let whole = sample_fast(&params, &w, &points);
    for (a, b) in near.out.iter().zip(&whole.out) {
        assert_eq!(sample_bits(a), sample_bits(b));
    }
}

/// The near mask is the 3×3×3 bricks around the marked ones, and the marks are the bricks of
/// the points' cells, in lanes and in the tail.
#[test]
fn near_mask_is_the_bricks_around_the_marked_cells() {
    let params = params_for(0.05, 1 << 18);
    let g = fast(&params, &lattice(0.05, 20, |_| [0.0; 3])).geometry;
    let [bx, by, bz] = g.bricks();
    let points: Vec<[f32; 3]> = (0..23)
        .map(|i| {
            let t = i as f32 / 23.0;
            [0.1 + 1.7 * t, 0.9 - 0.8 * t * t, 0.05 + 1.9 * (1.0 - t)]
        })
        .chain([[f32::NAN, 0.0, 0.0], [-5.0, 0.5, 0.5]])
        .collect();
    let [px, py, pz] = columns(&points);
    let mut marks = vec![0u8; g.brick_count()];
    mark_points(&g, [&px, &py, &pz], &mut marks).unwrap();
    let expect: Vec<usize> =
        points.iter().filter_map(|&p| g.locate(p)).map(|(c, _)| g.brick_of(c)).collect();
    for (b, &m) in marks.iter().enumerate() {
        assert_eq!(m != 0, expect.contains(&b), "brick {b}");
    }
    let marked = marks.clone();
    let mut out = vec![9u8; g.brick_count()];
    near_mask(&g, &mut marks, &mut out).unwrap();
    let idx = |x: usize, y: usize, z: usize| (z * by + y) * bx + x;
    for (z, y, x) in
        (0..bz).flat_map(|z| (0..by).flat_map(move |y| (0..bx).map(move |x| (z, y, x))))
    {
        let around = |c: usize, n: usize| c.saturating_sub(1)..(c + 2).min(n);
        let any = around(z, bz)
            .any(|zz| around(y, by).any(|yy| around(x, bx).any(|xx| marked[idx(xx, yy, zz)] != 0)));
        assert_eq!(out[idx(x, y, z)] != 0, any, "brick ({x}, {y}, {z})");
    }
    let short = mark_points(&g, [&px, &py, &pz], &mut marks[..1]);
    assert!(matches!(short, Err(Error::BufferTooSmall { buffer: "brick marks", .. })));
}

/// A brick row's span runs from its first to past its last wanted brick, in nodes; widened, it
/// covers every brick within one of a wanted one, so every node such a particle writes.
#[test]
fn brick_spans_cover_the_wanted_bricks_and_widened_their_neighbours() {
    let params = params_for(0.05, 1 << 18);
    let g = fast(&params, &lattice(0.05, 20, |_| [0.0; 3])).geometry;
    let [bx, by, bz] = g.bricks();
    let nx = g.dims[0] as usize;
    let idx = |x: usize, y: usize, z: usize| (z * by + y) * bx + x;
    let mut mask = vec![0u8; g.brick_count()];
    for (x, y, z) in [(0, 0, 0), (bx - 1, 1, 2), (2, by - 1, bz - 1), (3, 2, 1), (1, 2, 1)] {
        mask[idx(x, y, z)] = 1;
    }
    let rows = by * bz;
    let (mut tight, mut wide) = (vec![9; 2 * rows], vec![9; 2 * rows]);
    brick_spans(&g, &mask, false, &mut tight).unwrap();
    brick_spans(&g, &mask, true, &mut wide).unwrap();
    let (tc, wc) = (Columns::spans(&g, &tight).unwrap(), Columns::spans(&g, &wide).unwrap());
    let near = |x: usize, y: usize, z: usize| {
        let around = |c: usize, n: usize| c.saturating_sub(1)..(c + 2).min(n);
        around(z, bz)
            .any(|zz| around(y, by).any(|yy| around(x, bx).any(|xx| mask[idx(xx, yy, zz)] != 0)))
    };
    for (z, y) in (0..bz).flat_map(|z| (0..by).map(move |y| (z, y))) {
        let wanted: Vec<usize> = (0..bx).filter(|&x| mask[idx(x, y, z)] != 0).collect();
        let t = tc.of(y * BRICK, z * BRICK);
        let expect = match (wanted.first(), wanted.last()) {
            (Some(&a), Some(&b)) => a * BRICK..((b + 1) * BRICK).min(nx),
            _ => 0..0,
        };
        assert_eq!(t, expect, "brick row ({y}, {z})");
        let w = wc.of(y * BRICK + BRICK - 1, z * BRICK + 1);
        assert!(w.end <= nx);
        for x in (0..bx).filter(|&x| near(x, y, z)) {
            let cols = x * BRICK..((x + 1) * BRICK).min(nx);
            assert!(w.start <= cols.start && cols.end <= w.end, "brick ({x}, {y}, {z}): {w:?}");
        }
    }
    let short = brick_spans(&g, &mask, true, &mut wide[..2 * rows - 1]);
    assert!(matches!(short, Err(Error::BufferTooSmall { buffer: "spans", .. })));
}

// ---------------------------------------------------------------------------------------------
// Fallback, errors, growth

#[test]
fn points_without_water_get_the_fallback() {
    let params = params_for(0.05, 1 << 16);
    let w = lattice(0.05, 4, |_| [1.0, 2.0, 3.0]);
    let far = [[50.0, 0.0, 0.0], [f32::NAN, 0.1, 0.1], [0.1, f32::INFINITY, 0.1], [-0.4, 0.1, 0.1]];
    let s = sample_fast(&params, &w, &far);
    assert_eq!(s.stats.empty, far.len());
    assert!(s.out.iter().all(|o| *o == WaterSample::default()));
    let none = scene(&[]);
    let s = sample_fast(&params, &none, &[[0.0; 3], [1.0, 2.0, 3.0]]);
    assert_eq!(s.stats.empty, 2);
    let invalid = scene(&[([f32::NAN, 0.0, 0.0], [1.0; 3]), ([0.0; 3], [f32::INFINITY, 0.0, 0.0])]);
    with_grid(&params, &invalid, false, |g| {
        assert_eq!(g.nodes.iter().filter(|&&v| v != 0.0).count(), 0)
    });
}

#[test]
fn bad_parameters_requests_and_buffers_are_named() {
    let w = lattice(0.05, 2, |_| [1.0, 0.0, 0.0]);
    let named = |p: WaterGridParams, name: &str| match p.validate() {
        Err(Error::InvalidParam { name: n, .. }) => assert_eq!(n, name),
        other => panic!("{other:?}"),
    };
    let ok = params_for(0.05, 4096);
    named(WaterGridParams { max_nodes: 215, ..ok }, "water_grid_nodes");
    named(WaterGridParams { support: f32::NAN, ..ok }, "kernel_support·particle_radius");
    named(WaterGridParams { particle_volume: 0.0, ..ok }, "particle_volume");
    let layout = WaterGridLayout::new(w.len(), ok.max_nodes);
    let (mut u, mut v) = (vec![0u32; layout.u32s() - 1], vec![0f32; layout.f32s()]);
    assert!(matches!(
        WaterGridBuffers::carve(layout, &mut u, &mut v),
        Err(Error::BufferTooSmall { buffer: "water grid u32s", .. })
    ));
    let small = WaterGridLayout::new(w.len() - 1, ok.max_nodes);
    let (mut u, mut v) = (vec![0u32; small.u32s()], vec![0f32; small.f32s()]);
    let bufs = WaterGridBuffers::carve(small, &mut u, &mut v).unwrap();
    assert!(matches!(
        WaterGrid::build(&ok, &w.view(), bufs, false),
        Err(Error::BufferTooSmall { buffer: "order", .. })
    ));
    with_grid(&ok, &w, false, |g| {
        let p = [vec![0.05f32], vec![0.05], vec![0.05]];
        let (mut vx, mut vy, mut vz, mut wt) = (vec![0.0], vec![0.0], vec![0.0], vec![0.0]);
        let (mut ex, mut ey, mut ez) = (vec![0.0], vec![0.0], vec![0.0]);
        let mut c = vec![0u32];
        let mut out = SamplesMut {
            vel: [&mut vx, &mut vy, &mut vz],
            count: &mut c,
            weight: &mut wt,
            vorticity: None,
            eta: Some([&mut ex, &mut ey, &mut ez]),
            angular: None,
        };
        let err = g.sample([&p[0], &p[1], &p[2]], &mut out);
        assert!(matches!(err, Err(Error::InvalidParam { name: "SamplesMut::eta", .. })), "{err:?}");
        out.eta = None;
        let short = vec![0.0f32; 2];
        let err = g.sample([&p[0], &short, &p[2]], &mut out);
        assert!(matches!(err, Err(Error::LengthMismatch { column: "points.y", .. })), "{err:?}");
    });
}

#[test]
fn a_box_larger_than_the_node_budget_grows_the_spacing() {
    // Two clusters far apart: at g = h_k/2 the box needs ~10⁹ nodes; the budget of 2¹² grows g
    // and every sample stays finite; a constant field stays exact.
    let v = [0.5f32, -1.0, 2.0];
    let mut ps: Vec<_> = interior_points(200, 0.0, 0.3).into_iter().map(|p| (p, v)).collect();
    ps.push(([40.0, 40.0, 40.0], v));
    let w = scene(&ps);
    let params = params_for(0.05, 1 << 12);
    let layout = WaterGridLayout::new(w.len(), params.max_nodes);
    let (mut u, mut f) = (vec![0u32; layout.u32s()], vec![0f32; layout.f32s()]);
    let bufs = WaterGridBuffers::carve(layout, &mut u, &mut f).unwrap();
    let (grid, stats) = WaterGrid::build(&params, &w.view(), bufs, true).unwrap();
    assert!(stats.grown && grid.geometry.nodes() <= 1 << 12, "{stats:?}");
    let s = sample_with(&grid, &interior_points(100, 0.0, 0.3), true, true);
    for o in s.out.iter().filter(|o| o.weight > 0.0) {
        for (got, want) in o.vel.into_iter().zip(v) {
            assert!((got - want).abs() <= 1e-5, "{o:?}");
        }
    }
    assert!(s.stats.empty < 100);
}

// ---------------------------------------------------------------------------------------------
// Accuracy on lattice fields, and against the particle sampler

/// The particle sampler's samples (velocity, count, ω, η) at `points`.
fn particle_samples(r: f32, water: &Scene, points: &[[f32; 3]]) -> Vec<WaterSample> {
    let params = NeighborParams::for_radius(r);
    let layout = GridLayout::new(water.len(), params.max_cells);
    let (mut u, mut v) = (vec![0u32; layout.u32s()], vec![0f32; layout.f32s()]);
    let bufs = NeighborBuffers::carve(layout, &mut u, &mut v).unwrap();
    let (grid, _) = NeighborGrid::build(&params, &water.view(), bufs).unwrap();
    let mut omega = vec![0f32; grid.len() + froth_core::neighbors::PAD];
    let m = grid.len();
    grid.water_vorticity(0, &mut omega[..m], None).unwrap();
    let grid = grid.with_water_vorticity(&omega).unwrap();
    collect(points, true, true, |p, out| grid.sample(p, out).unwrap()).out
}

#[test]
fn constant_field_is_reproduced() {
    // Random positions: M/m = v up to rounding (2⁻²⁰·|v| stated); ω and η of a constant field
    // vanish to rounding.
    let v = [1.5f32, -2.0, 0.25];
    let ps: Vec<_> = interior_points(500, 0.0, 1.0).into_iter().map(|p| (p, v)).collect();
    let w = scene(&ps);
    let params = params_for(0.05, 1 << 20);
    let pts = interior_points(300, -0.4, 1.4);
    let s = sample_fast(&params, &w, &pts);
    let mut worst = 0f32;
    for o in s.out.iter().filter(|o| o.weight > 0.0) {
        for (got, want) in o.vel.into_iter().zip(v) {
            worst = worst.max((got - want).abs());
        }
        assert!(norm(f64s(o.vorticity)) <= 1e-3, "{o:?}");
    }
    eprintln!("grid sampler, constant field: worst |Δv| = {worst:e}");
    assert!(worst as f64 <= 2f64.powi(-20) * 2.0 * 4.0, "worst {worst:e}");
    assert!(s.stats.empty > 0 && s.stats.empty < pts.len(), "{:?}", s.stats);
}

/// Interior points of a 14³ lattice (r = 0.05, h_k = 0.2, at least h_k from its boundary), the
/// lattice, and both samplers' samples there.
fn lattice_case(
    v: impl Fn([f64; 3]) -> [f64; 3],
) -> (Vec<[f32; 3]>, Vec<WaterSample>, Vec<WaterSample>) {
    let (r, n) = (0.05f32, 14);
    let w = lattice(r, n, v);
    let h = 4.0 * r;
    let pts = interior_points(400, h, (n - 1) as f32 * 2.0 * r - h);
    let grid = sample_fast(&params_for(r, 1 << 20), &w, &pts);
    assert_eq!(grid.stats.empty, 0);
    let sph = particle_samples(r, &w, &pts);
    (pts, grid.out, sph)
}

#[test]
fn linear_field_and_rigid_rotation_inside_a_lattice() {
    // v = a + B x: the interpolation's kernel is symmetric, so in a full neighbourhood the
    // error is the lattice's aliasing, stated ≤ 0.02·‖B‖·h_k; the rigid rotation's ω within
    // 5 % of 2Ω (central differences of the nodes are exact for the linear momentum, up to the
    // lattice's mass ripple); the count within 2 % of the density's (4π/3)·h_k³/(2r)³ = 33.5,
    // where the particle sampler's count of lattice points in the sphere swings by ±15 %.
    let (field, bnorm) = (linear_field, linear_norm());
    let h = 0.2;
    let (pts, grid, sph) = lattice_case(field);
    let err = |s: &WaterSample, x: [f32; 3]| {
        let want = field(f64s(x));
        norm([0, 1, 2].map(|a| s.vel[a] as f64 - want[a]))
    };
    let worst_grid = (0..pts.len()).map(|i| err(&grid[i], pts[i])).fold(0.0, f64::max);
    let worst_sph = (0..pts.len()).map(|i| err(&sph[i], pts[i])).fold(0.0, f64::max);
    let dense = 4.0 / 3.0 * std::f64::consts::PI * 8.0;
    let count_err = grid.iter().map(|s| (s.count as f64 - dense).abs() / dense).fold(0.0, f64::max);
    let sph_err = sph.iter().map(|s| (s.count as f64 - dense).abs() / dense).fold(0.0, f64::max);
    eprintln!(
        "linear field: worst |Δv| grid {:.4}·‖B‖·h_k, particles {:.4}·‖B‖·h_k; worst count \
         from 33.5: grid {count_err:.3}, particles {sph_err:.3}",
        worst_grid / (bnorm * h),
        worst_sph / (bnorm * h)
    );
    assert!(worst_grid <= 0.02 * bnorm * h, "worst {worst_grid:e}");
    assert!(count_err <= 0.02, "count {count_err}");

    let (_, grid, sph) = lattice_case(rigid);
    let rel = |s: &WaterSample| {
        norm([0, 1, 2].map(|a| s.vorticity[a] as f64 - 2.0 * OMEGA[a])) / (2.0 * norm(OMEGA))
    };
    let worst_grid = grid.iter().map(rel).fold(0.0, f64::max);
    let worst_sph = sph.iter().map(rel).fold(0.0, f64::max);
    eprintln!("rigid rotation: worst |ω − 2Ω|/|2Ω| grid {worst_grid:.4}, particles {worst_sph:.4}");
    assert!(worst_grid <= 0.05, "worst {worst_grid}");
}

#[test]
fn vorticity_gradient_of_a_linear_vorticity_magnitude() {
    // v = (0, 0, a·(y + y0)²): |ω| = 2a·(y + y0), η = (0, 2a, 0), at least 2h_k from the
    // lattice boundary. Stated: the mean η within 5 % of (0, 2a, 0), every point within 15 %
    // and 10°; the particle sampler's errors printed beside.
    let (a, y0) = (1.5, 0.2);
    let (r, n) = (0.05f32, 16);
    let w = lattice(r, n, |x| [0.0, 0.0, a * (x[1] + y0) * (x[1] + y0)]);
    let reach = 2.0 * 4.0 * r;
    let pts = interior_points(300, reach, (n - 1) as f32 * 2.0 * r - reach);
    let grid = sample_fast(&params_for(r, 1 << 20), &w, &pts).out;
    let sph = particle_samples(r, &w, &pts);
    let want = [0.0, 2.0 * a, 0.0];
    let errors = |s: &[WaterSample]| {
        let (mut worst_mag, mut worst_angle, mut mean) = (0f64, 0f64, [0f64; 3]);
        for o in s {
            let e = f64s(o.eta);
            let len = norm(e);
            worst_mag = worst_mag.max((len - want[1]).abs() / want[1]);
            worst_angle = worst_angle.max((e[1] / len).clamp(-1.0, 1.0).acos().to_degrees());
            for k in 0..3 {
                mean[k] += e[k] / s.len() as f64;
            }
        }
        (norm([0, 1, 2].map(|k| mean[k] - want[k])) / want[1], worst_mag, worst_angle)
    };
    let (g_mean, g_mag, g_angle) = errors(&grid);
    let (s_mean, s_mag, s_angle) = errors(&sph);
    eprintln!(
        "linear |ω|: grid mean {g_mean:.4}, worst {g_mag:.4}, {g_angle:.2}°; particles mean \
         {s_mean:.4}, worst {s_mag:.4}, {s_angle:.2}°"
    );
    assert!(g_mean <= 0.05, "mean {g_mean}");
    assert!(g_mag <= 0.15 && g_angle <= 10.0, "|η| {g_mag}, angle {g_angle}°");
}

#[test]
fn close_to_the_particle_sampler_at_a_free_surface() {
    // A lattice slab (free surface on top, its particles on nodes) with a sheared, rotating
    // flow, at points from h_k below the top layer to h_k above it:
    // - where both samplers see water, the grid's velocity is within 3 % of the flow's speed
    //   scale of the particle sampler's (measured: mean 0.2 %, worst 2.0 %, at the edge of
    //   the grid's reach);
    // - up to r above the top layer (where the emission puts foam, METHOD §6) neither calls a
    //   point spray (count < 6), and from h_k on both do;
    // - in between, the spray boundary (count < 6) of the grid (C_n, the 3×3×3 box sum of
    //   the node masses, standing in for the particle sampler's ball of radius h_k) lies
    //   within 0.1·h_k of the particle sampler's (measured: 0.79·h_k and 0.73·h_k above the top
    //   layer).
    let (r, n) = (0.05f32, 14);
    let flow = |x: [f64; 3]| [1.0 + 0.8 * x[1], 0.3 * (3.0 * x[0]).sin(), -0.5 * x[0] * x[1]];
    let w = lattice(r, n, flow);
    let top = (n - 1) as f32 * 2.0 * r;
    let h = 4.0 * r;
    let pts: Vec<[f32; 3]> = interior_points(600, h, top - h)
        .into_iter()
        .map(|p| [p[0], top - h + (p[1] - h) / (top - 2.0 * h) * 2.0 * h, p[2]])
        .collect();
    let grid = sample_fast(&params_for(r, 1 << 20), &w, &pts).out;
    let sph = particle_samples(r, &w, &pts);
    let scale = 2.0;
    let (mut worst, mut mean, mut used) = (0f64, 0f64, 0usize);
    let (mut grid_spray, mut sph_spray) = (f32::INFINITY, f32::INFINITY);
    for ((g, s), p) in grid.iter().zip(&sph).zip(&pts) {
        let d = p[1] - top;
        if d <= r {
            assert!(g.count >= 6 && s.count >= 6, "spray at {d}: {g:?} {s:?}");
        }
        if d >= h {
            assert!(g.count < 6 && s.count < 6, "not spray at {d}: {g:?} {s:?}");
        }
        if g.count < 6 {
            grid_spray = grid_spray.min(d / h);
        }
        if s.count < 6 {
            sph_spray = sph_spray.min(d / h);
        }
        if g.weight == 0.0 || s.weight == 0.0 {
            continue;
        }
        let e = norm([0, 1, 2].map(|a| (g.vel[a] - s.vel[a]) as f64)) / scale;
        worst = worst.max(e);
        mean += e;
        used += 1;
    }
    mean /= used.max(1) as f64;
    eprintln!(
        "free surface: grid vs particles |Δv|/U mean {mean:.4}, worst {worst:.4} over {used} \
         points; spray from {grid_spray:.2}·h_k (grid), {sph_spray:.2}·h_k (particles) above \
         the top layer"
    );
    assert!(worst <= 0.03, "worst {worst}");
    assert!((grid_spray - sph_spray).abs() <= 0.1, "spray from {grid_spray} vs {sph_spray}");
}
