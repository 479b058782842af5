//! Projection and splat (METHOD §1 eq. 1–5): the fast path against the references.
//!
//! # Tolerance contract
//!
//! **Fast path vs `reference::<f32>`: bit-identical.** Both perform the same IEEE-754
//! operations in the same order with no fused multiply-add and correctly rounded division and
//! square root, so for every input (edge values included) these agree exactly, compared by
//! `to_bits`: the projected columns xp, yp, zp, rp, d and src, every count of
//! [`ProjectStats`], the depth, acceleration and velocity maps, and the [`SplatStats`] counts
//! `particles`, `node_hits` and `node_writes`. The occupancy bitset is exact: the bit of a tile
//! is set iff some node of the tile has a finite depth, padding bits are clear and
//! `tiles_occupied` counts the bits. This holds with the default flags, with
//! `--features force-scalar` and with `-C target-cpu=x86-64-v3`.
//!
//! **`reference::<f32>` vs `reference::<f64>`: an a-priori rounding-error bound.** ε = 2⁻²⁴.
//! For a particle at world position x with homogeneous x̄ = (x, 1), let c_k = p_k·x̄ be the
//! clip coordinates (x', y', z', w) and S_k = Σ_l |p_kl x̄_l| their condition sums; f32
//! evaluation errs by at most e_k = 5ε·S_k (γ₄ plus margin). With u = x'/w:
//!
//! - Δu = (e₀ + |u|·e₃)/(w − e₃) + ε|u|, Δxp = W·Δu/2 + 2ε|xp| (likewise y with H),
//!   Δzp = e₂, Δrp = rp·(8ε + e₃/(w − e₃)), Δrz = 5ε·rz, and |Δd| ≤ 8ε·d + 1e-37.
//! - At node (i, j): dx = ih − xp, Δdx = Δxp + ε(ih + |dx|) (likewise y),
//!   Δq² = 2|dx|Δdx + 2|dy|Δdy + Δdx² + Δdy² + 3ε q², Δrp² = 2rp Δrp + Δrp² + ε rp².
//! - **The ε band of a footprint**: the ring of nodes with |q² − rp²| ≤ β, β = 2·(Δq² + Δrp²),
//!   about β/(2rp) px wide around the rim. The test asserts that this stated band is at most
//!   0.15 px wide for every footprint with 1 ≤ rp ≤ 200 px and clip condition number
//!   κ = max_k S_k/|w| ≤ 1e3. It also asserts a fixed band: every node that only one
//!   precision covers lies within 0.01 px of the rim of the nearest footprint,
//!   |q − rp| ≤ 0.01 px, when that particle has κ ≤ 1e3 (over 2000 random scenes the farthest
//!   was 0.003 px). Particles with κ > 1e3, e.g. on the rim of a 179° frustum or 1e-3 from
//!   the eye with the world 20 units away, get only the β band.
//! - Depth: t = 1 − q²/rp², Δt = (Δq² + (q²/rp²)Δrp²)/(rp² − Δrp²) + 2ε, Δh = Δt/(√t + √(t − Δt))
//!   + ε·h when t > Δt, else √(t⁺ + Δt) + ε·h, and Δz = Δzp + Δrz·h + rz·Δh + ε(rz·h + |z|).
//!
//! The checks: projected columns of particles kept by both agree within 2Δ; a particle is
//! kept by one precision only when it lies within its error bound of a culling threshold
//! (near plane, screen edge ± rp, w = 0); a node is covered in one precision only inside the ε
//! band of some footprint (or the footprint of a particle with an ambiguous culling decision);
//! on nodes both cover outside every band, |Z₃₂ − Z₆₄| ≤ 2·max(Δz_a, Δz_b) where a and b won the
//! node in f32 and f64 (identified by a velocity tag), a ≠ b only when their f64 depths are
//! within 2(Δz_a + Δz_b) of each other (a tie), and where a = b, D agrees within its bound and
//! the velocity is identical.
//!
//! Also here: the tile clear across frames (A then B in one workspace equals B in a fresh
//! one), and the band / chunk drivers (`splat_band` and the binned `splat_winners` +
//! `resolve_winners` over `split_at_tile_row` bands, `project_range` over chunks) equal the
//! whole-screen calls.

mod common;

use common::*;
use froth_core::project::{ProjectConsts, project_range};
use froth_core::splat::{
    NO_WINNER, SplatConsts, footprints, resolve_winners, splat_band, splat_winners,
};
use froth_core::{Camera, Params, ProjectStats, Projected, ProjectedMut, Workspace};
use proptest::prelude::*;

/// Runs the fast path and `reference::<f32>` and asserts the whole bit-identical contract.
fn check_fast_against_reference(cam: &TestCamera, params: &Params, scene: &Scene) -> FastFrame {
    let fast = run_fast(&cam.camera, params, scene);
    let r = run_reference::<f32>(&cam.camera, params, scene);
    assert_bit_identical(&fast, &r);
    let s = fast.project;
    assert_eq!(s.input, scene.len());
    assert_eq!(s.input, s.kept + s.culled(), "every particle is kept or counted as culled");
    let g = cam.camera.grid();
    assert_tiles_exact(&g, &fast.maps.depth, &fast.tiles, fast.splat.tiles_occupied);
    let m = &fast.maps;
    assert_maps_sane(&m.depth, &m.accel, [&m.vel_x, &m.vel_y, &m.vel_z]);
    assert_eq!(fast.splat.particles, s.kept);
    assert!(fast.splat.node_writes <= fast.splat.node_hits);
    fast
}

proptest! {
    #![proptest_config(config(8192, 0x5eed_0001))]

    /// Every lane tail (0..=17 particles), edge values and placements, both sources.
    #[test]
    fn fast_path_is_bit_identical_to_reference_f32_on_every_lane_tail(
        cam in camera(),
        params in params(true),
        (specs, prev) in particles(0..=17, true),
    ) {
        let scene = Scene::build(&cam, &params, &specs, prev, false);
        check_fast_against_reference(&cam, &params, &scene);
    }
}

proptest! {
    #![proptest_config(config(96, 0x5eed_0002))]

    /// About a thousand particles (whole f32x8 blocks plus a tail) on screens of at most
    /// 12k nodes.
    #[test]
    fn fast_path_is_bit_identical_to_reference_f32_on_large_scenes(
        cam in camera_bounded(12_000),
        params in params(false),
        (specs, prev) in particles(990..=1010, true),
    ) {
        let scene = Scene::build(&cam, &params, &specs, prev, false);
        let fast = check_fast_against_reference(&cam, &params, &scene);
        // Edge placements are a minority: most of a large scene is kept.
        prop_assert!(fast.project.kept * 2 > fast.project.input, "{:?}", fast.project);
    }
}

// ---------------------------------------------------------------------------------------------
// Drivers: chunked projection and banded splat equal the whole-screen calls.

/// Owned projection columns.
struct OwnedProjected {
    xp: Vec<f32>,
    yp: Vec<f32>,
    zp: Vec<f32>,
    rp: Vec<f32>,
    dv: Vec<f32>,
    src: Vec<u32>,
}

impl OwnedProjected {
    fn new(n: usize) -> Self {
        let z = vec![f32::NAN; n];
        Self {
            xp: z.clone(),
            yp: z.clone(),
            zp: z.clone(),
            rp: z.clone(),
            dv: z,
            src: vec![u32::MAX; n],
        }
    }
    fn as_mut(&mut self) -> ProjectedMut<'_> {
        ProjectedMut {
            xp: &mut self.xp,
            yp: &mut self.yp,
            zp: &mut self.zp,
            rp: &mut self.rp,
            dv: &mut self.dv,
            src: &mut self.src,
        }
    }
}

/// Projects in chunks of `chunk` particles into disjoint output ranges and compacts them, then
/// splats band by band (`band_tile_rows` tile rows each), as a threaded driver does; both must
/// equal the single-call fast path bit for bit, and so must `project::project` and
/// `splat::splat` called directly on caller-owned columns.
fn check_drivers(
    cam: &TestCamera,
    params: &Params,
    scene: &Scene,
    chunk: usize,
    band_tile_rows: usize,
) {
    let whole = run_fast(&cam.camera, params, scene);
    let water = scene.view();
    let n = scene.len();
    let grid = cam.camera.grid();

    // project::project and splat::splat on caller-owned memory.
    let mut cols = OwnedProjected::new(n);
    let mut out = cols.as_mut();
    let ps = froth_core::project::project(&cam.camera, params, &water, &mut out).unwrap();
    assert_eq!(ps, whole.project);
    let mut maps = OwnedMaps::<f32>::empty(grid);
    let mut tiles = vec![0u64; grid.tile_words()];
    let ss = froth_core::splat::splat(
        &cam.camera,
        params,
        &out.view(ps.kept),
        &water,
        &mut maps_mut(&mut maps, &mut tiles),
    )
    .unwrap();
    assert_eq!(ss, whole.splat);
    assert_eq!(maps_bits(&maps), maps_bits(&whole.maps));
    assert_eq!(tiles, whole.tiles);

    // Chunked projection with disjoint output ranges, then compaction.
    let kp = ProjectConsts::<f32>::new(&cam.camera, params).unwrap();
    let mut cols = OwnedProjected::new(n);
    let mut out = cols.as_mut();
    let mut stats = ProjectStats::default();
    let mut ranges = Vec::new();
    {
        let mut rest = out.reborrow();
        let mut start = 0;
        while start < n {
            let end = (start + chunk).min(n);
            let (mut mine, tail) = rest.split_at(end - start);
            let s = project_range(&kp, &water, start..end, &mut mine);
            assert_eq!(s.input, end - start);
            ranges.push((start, s.kept));
            stats = stats.merge(s);
            rest = tail;
            start = end;
        }
    }
    let mut to = 0;
    for (from, len) in ranges {
        out.copy_within(from, len, to);
        to += len;
    }
    assert_eq!(stats, whole.project, "merged chunk stats");
    let view: Projected = out.view(stats.kept);
    assert_eq!(bits(view.xp), bits(&whole.xp));
    assert_eq!(bits(view.yp), bits(&whole.yp));
    assert_eq!(bits(view.zp), bits(&whole.zp));
    assert_eq!(bits(view.rp), bits(&whole.rp));
    assert_eq!(bits(view.dv), bits(&whole.dv));
    assert_eq!(view.src, &whole.src[..]);

    // Banded splat: every band gets every particle, in order.
    let ks = SplatConsts::<f32>::new(&cam.camera, params).unwrap();
    let mut maps = OwnedMaps::<f32>::empty(grid);
    let mut tiles = vec![0u64; grid.tile_words()];
    let mut band = maps_mut(&mut maps, &mut tiles);
    let mut total = froth_core::SplatStats::default();
    let mut bands = 0;
    loop {
        let (mut first, rest) = band.split_at_tile_row(band_tile_rows);
        assert_eq!(first.row0 % froth_core::TILE, 0);
        total = total.merge(splat_band(
            &ks,
            &view,
            [water.vx, water.vy, water.vz],
            0..view.len(),
            &mut first,
        ));
        bands += 1;
        if rest.rows == 0 {
            break;
        }
        band = rest;
    }
    assert_eq!(bands, grid.tiles_y().div_ceil(band_tile_rows));
    assert_eq!(maps_bits(&maps), maps_bits(&whole.maps), "banded maps");
    assert_eq!(tiles, whole.tiles, "banded tiles");
    assert_eq!(
        (total.node_hits, total.node_writes, total.tiles_occupied, total.particles),
        (
            whole.splat.node_hits,
            whole.splat.node_writes,
            whole.splat.tiles_occupied,
            whole.project.kept * bands
        ),
    );

    // The same bands through the binned driver's kernel (the std adapter's): the footprints
    // in lanes, `splat_winners` over every particle, then `resolve_winners`.
    let mut particles = Vec::new();
    footprints(&ks, &view, 0..view.len(), |p| particles.push(p));
    let mut maps = OwnedMaps::<f32>::empty(grid);
    let mut tiles = vec![0u64; grid.tile_words()];
    let mut winners = vec![NO_WINNER; grid.nodes()];
    let mut band = maps_mut(&mut maps, &mut tiles);
    let mut band_winners = &mut winners[..];
    let mut total = froth_core::SplatStats::default();
    loop {
        let (mut first, rest) = band.split_at_tile_row(band_tile_rows);
        let (w, rest_winners) =
            std::mem::take(&mut band_winners).split_at_mut(first.rows * grid.nx);
        splat_winners(&ks, &particles, &mut first, w, &mut total);
        resolve_winners(&mut first, w, |id| {
            let s = view.src[id as usize] as usize;
            (view.dv[id as usize], [water.vx[s], water.vy[s], water.vz[s]])
        });
        total.tiles_occupied += first.occupied_tiles();
        if rest.rows == 0 {
            break;
        }
        (band, band_winners) = (rest, rest_winners);
    }
    assert_eq!(maps_bits(&maps), maps_bits(&whole.maps), "winner maps");
    assert_eq!(tiles, whole.tiles, "winner tiles");
    assert_eq!(
        (total.node_hits, total.node_writes, total.tiles_occupied),
        (whole.splat.node_hits, whole.splat.node_writes, whole.splat.tiles_occupied),
    );
    assert!(winners.iter().all(|&w| w == NO_WINNER), "resolved winners reset");
}

fn maps_bits(m: &OwnedMaps<f32>) -> [Vec<u32>; 5] {
    [bits(&m.depth), bits(&m.accel), bits(&m.vel_x), bits(&m.vel_y), bits(&m.vel_z)]
}

proptest! {
    #![proptest_config(config(1024, 0x5eed_0003))]

    #[test]
    fn chunked_projection_and_banded_splat_equal_the_whole_screen_calls(
        cam in camera(),
        params in params(true),
        (specs, prev) in particles(0..=40, true),
        chunk in prop_oneof![Just(1usize), Just(7), Just(8), Just(9), 1usize..40],
        band_tile_rows in 1usize..4,
    ) {
        let scene = Scene::build(&cam, &params, &specs, prev, false);
        check_drivers(&cam, &params, &scene, chunk, band_tile_rows);
    }
}

// ---------------------------------------------------------------------------------------------
// Tile clearing across frames.

proptest! {
    #![proptest_config(config(1024, 0x5eed_0004))]

    /// Frame A then frame B in one workspace equals B in a fresh workspace (maps, tiles,
    /// projection and stats); an empty frame C then leaves every map empty.
    #[test]
    fn splat_b_after_a_equals_b_in_a_fresh_workspace(
        cam in camera(),
        params_a in params(true),
        params_b in params(true),
        (specs_a, prev_a) in particles(0..=60, true),
        (specs_b, prev_b) in particles(0..=60, true),
    ) {
        let a = Scene::build(&cam, &params_a, &specs_a, prev_a, false);
        let b = Scene::build(&cam, &params_b, &specs_b, prev_b, false);
        let (layout, mut block) = block_for(&cam.camera, 60);
        let mut ws = Workspace::from_bytes(layout, &mut block).unwrap();
        let (pa, sa) = ws.project_and_splat(&cam.camera, &params_a, &a.view()).unwrap();
        let after_a = snapshot(&ws, pa, sa);
        let (pb, sb) = ws.project_and_splat(&cam.camera, &params_b, &b.view()).unwrap();
        let after_b = snapshot(&ws, pb, sb);
        let fresh_b = run_fast(&cam.camera, &params_b, &b);
        prop_assert_eq!(after_b.project, fresh_b.project);
        prop_assert_eq!(after_b.splat, fresh_b.splat);
        prop_assert_eq!(maps_bits(&after_b.maps), maps_bits(&fresh_b.maps));
        prop_assert_eq!(&after_b.tiles, &fresh_b.tiles);
        prop_assert_eq!(bits(&after_b.zp), bits(&fresh_b.zp));
        prop_assert_eq!(&after_b.src, &fresh_b.src);
        let fresh_a = run_fast(&cam.camera, &params_a, &a);
        prop_assert_eq!(maps_bits(&after_a.maps), maps_bits(&fresh_a.maps));
        prop_assert_eq!(&after_a.tiles, &fresh_a.tiles);
        let empty = Scene { prev: prev_b, ..Scene::default() };
        let (pc, sc) = ws.project_and_splat(&cam.camera, &params_b, &empty.view()).unwrap();
        prop_assert_eq!((pc.input, sc.node_hits, sc.tiles_occupied), (0, 0, 0));
        let m = ws.maps();
        prop_assert!(m.depth.iter().all(|z| *z == f32::INFINITY));
        prop_assert!(m.accel.iter().chain(m.vel_x).chain(m.vel_y).chain(m.vel_z).all(|v| v.to_bits() == 0));
        prop_assert!(m.tiles.iter().all(|w| *w == 0));
    }
}

/// The cross-frame test is only meaningful when frame A covers tiles that B does not: a
/// deterministic case where A covers the whole screen and B one corner.
#[test]
fn tiles_a_frame_covered_are_cleared_by_the_next() {
    let spec = CameraSpec {
        lens: Lens::PixelOrtho,
        eye: [0.0; 3],
        dir: [0.0, 0.0, -1.0],
        straight_down: false,
        roll: 0.0,
        target_dist: 1.0,
        near: 1.0,
        far: 100.0,
        width: 160,
        height: 96,
        spacing: 1.0,
    };
    let cam = spec.build().unwrap();
    let params = with_radius(3.0, true);
    let mut a = Scene::default();
    for j in 0..=12 {
        for i in 0..=20 {
            a.push([i as f32 * 8.0, j as f32 * 8.0, -10.0], [1.0, 2.0, 3.0], [0.0; 3], 0.5);
        }
    }
    let mut b = Scene::default();
    b.push([2.0, 2.0, -20.0], [4.0, 5.0, 6.0], [0.0; 3], 0.25);
    let (layout, mut block) = block_for(&cam.camera, a.len());
    let mut ws = Workspace::from_bytes(layout, &mut block).unwrap();
    let (_, sa) = ws.project_and_splat(&cam.camera, &params, &a.view()).unwrap();
    assert_eq!(sa.tiles_occupied, cam.camera.grid().tiles_x() * cam.camera.grid().tiles_y());
    let (pb, sb) = ws.project_and_splat(&cam.camera, &params, &b.view()).unwrap();
    assert_eq!(sb.tiles_occupied, 1);
    let after = snapshot(&ws, pb, sb);
    let fresh = run_fast(&cam.camera, &params, &b);
    assert_eq!(maps_bits(&after.maps), maps_bits(&fresh.maps));
    assert_eq!(after.tiles, fresh.tiles);
    assert_eq!(after.maps.depth.iter().filter(|z| z.is_finite()).count(), sb.node_writes);
}

// ---------------------------------------------------------------------------------------------
// reference::<f32> against reference::<f64>, with the error model of the module docs.

/// One particle in f64 with the a-priori bounds of its f32 projection (module docs).
#[derive(Clone, Copy, Debug)]
struct Bound {
    xp: f64,
    yp: f64,
    zp: f64,
    rp: f64,
    rz: f64,
    d: f64,
    dxp: f64,
    dyp: f64,
    dzp: f64,
    drp: f64,
    drz: f64,
    /// Near a culling threshold within the error bound: f32 and f64 may decide differently.
    ambiguous: bool,
    /// w is within the error of its own evaluation: nothing can be said.
    ill_conditioned: bool,
    /// Condition number of the clip coordinates, max_k S_k / |w|.
    kappa: f64,
}

/// The error of the f32 splat at node (ih, jh) for particle `b`: (β of the ε band, z in f64
/// with t clamped at 0, Δz, q², rp²).
struct NodeError {
    beta: f64,
    z: f64,
    dz: f64,
    q2: f64,
    rp2: f64,
}

fn node_error(b: &Bound, ih: f64, jh: f64) -> NodeError {
    let e = EPS32;
    let (dx, dy) = (ih - b.xp, jh - b.yp);
    let ddx = b.dxp + e * (ih + dx.abs());
    let ddy = b.dyp + e * (jh + dy.abs());
    let q2 = dx * dx + dy * dy;
    let rp2 = b.rp * b.rp;
    let dq2 = 2.0 * dx.abs() * ddx + 2.0 * dy.abs() * ddy + ddx * ddx + ddy * ddy + 3.0 * e * q2;
    let drp2 = 2.0 * b.rp * b.drp + b.drp * b.drp + e * rp2;
    let beta = 2.0 * (dq2 + drp2);
    let rho = q2 / rp2;
    let dt = (dq2 + rho * drp2) / (rp2 - drp2).max(f64::MIN_POSITIVE) + 2.0 * e;
    let t = 1.0 - rho;
    let h = t.max(0.0).sqrt();
    let dh =
        if t > dt { dt / (t.sqrt() + (t - dt).sqrt()) } else { (t.max(0.0) + dt).sqrt() } + e * h;
    let z = b.zp - b.rz * h;
    let dz = b.dzp + b.drz * h + b.rz * dh + e * (b.rz * h + z.abs());
    NodeError { beta, z, dz, q2, rp2 }
}

/// Eq. 1–3 in f64 (the same operations as `reference::<f64>`) with the bounds of the module
/// docs; `None` for a particle `reference` rejects as invalid.
fn bound(cam: &Camera, params: &Params, scene: &Scene, k: usize) -> Option<Bound> {
    let e = EPS32;
    let kc = ProjectConsts::<f64>::new(cam, params).unwrap();
    let pos = [scene.x[k] as f64, scene.y[k] as f64, scene.z[k] as f64];
    let v = [scene.vx[k] as f64, scene.vy[k] as f64, scene.vz[k] as f64];
    let d = if scene.prev {
        let dd =
            [v[0] - scene.pvx[k] as f64, v[1] - scene.pvy[k] as f64, v[2] - scene.pvz[k] as f64];
        (dd[0] * dd[0] + dd[1] * dd[1] + dd[2] * dd[2]).sqrt()
    } else {
        scene.mag[k] as f64
    };
    if !(pos.iter().chain(&v).all(|c| c.is_finite()) && d.is_finite() && d >= 0.0) {
        return None;
    }
    let row = |r: [f64; 4]| r[0] * pos[0] + r[1] * pos[1] + r[2] * pos[2] + r[3];
    let sum = |r: [f64; 4]| {
        (r[0] * pos[0]).abs() + (r[1] * pos[1]).abs() + (r[2] * pos[2]).abs() + r[3].abs()
    };
    let c: [f64; 4] = core::array::from_fn(|i| row(kc.p[i]));
    let err: [f64; 4] = core::array::from_fn(|i| 5.0 * e * sum(kc.p[i]));
    let (w, ew) = (c[3], err[3]);
    let (width, height) = (kc.width, kc.height);
    let two_w = 2.0 * w;
    let xp = width * (0.5 + c[0] / two_w);
    let yp = height * (0.5 + c[1] / two_w);
    let rp = kc.radius_x / w;
    let ill_conditioned = w.abs() <= 4.0 * ew || w.is_nan();
    let du = |ck: f64, ek: f64| {
        let u = ck / w;
        (ek + u.abs() * ew) / (w.abs() - ew).max(f64::MIN_POSITIVE) + e * u.abs()
    };
    let dxp = width * du(c[0], err[0]) / 2.0 + 2.0 * e * xp.abs();
    let dyp = height * du(c[1], err[1]) / 2.0 + 2.0 * e * yp.abs();
    let drp = rp.abs() * (8.0 * e + ew / (w.abs() - ew).max(f64::MIN_POSITIVE));
    let dzp = err[2];
    let near = (c[2] + w).abs() <= 2.0 * (err[2] + ew) + 4.0 * e * w.abs();
    let edge = |p: f64, dp: f64, lim: f64| {
        let m = 2.0 * (dp + drp) + 4.0 * e * (lim + rp.abs());
        (p + rp).abs() <= m || (p - lim - rp).abs() <= m
    };
    let ambiguous = ill_conditioned || near || edge(xp, dxp, width) || edge(yp, dyp, height);
    Some(Bound {
        xp,
        yp,
        zp: c[2],
        rp,
        rz: kc.radius_z,
        d,
        dxp,
        dyp,
        dzp,
        drp,
        drz: 5.0 * e * kc.radius_z,
        ambiguous,
        ill_conditioned,
        kappa: err.iter().fold(0.0f64, |m, e| m.max(*e)) / (5.0 * e * w.abs()),
    })
}

/// What the f32–f64 comparison met.
#[derive(Clone, Copy, Debug, Default)]
struct Widths {
    /// Widest ε band β/(2rp) (px) of a footprint with 1 ≤ rp ≤ 200 px and κ ≤ 1e3.
    band_px: f64,
    /// Farthest node from a rim, |q − rp| (px, f64), that one precision covered and the other
    /// did not (rim flips only, nearest particle with κ ≤ 1e3).
    flipped_px: f64,
    /// Nodes covered by one precision only.
    flipped: usize,
    /// Nodes both cover, outside every band, compared.
    compared: usize,
}

/// Runs both references and checks the error model of the module docs.
fn check_against_f64(cam: &TestCamera, params: &Params, scene: &Scene) -> Widths {
    let camera = &cam.camera;
    let r32 = run_reference::<f32>(camera, params, scene);
    let r64 = run_reference::<f64>(camera, params, scene);
    let n = scene.len();
    let bounds: Vec<Option<Bound>> = (0..n).map(|k| bound(camera, params, scene, k)).collect();

    // Projection: the transcription is the reference's; kept sets differ only on ambiguous
    // particles; kept-by-both columns agree within the bounds.
    let kept32: Vec<u32> = r32.projected.iter().map(|p| p.src).collect();
    let kept64: Vec<u32> = r64.projected.iter().map(|p| p.src).collect();
    for p in &r64.projected {
        let b = bounds[p.src as usize].expect("kept particles are valid");
        assert_eq!(
            (p.xp.to_bits(), p.yp.to_bits(), p.rp.to_bits()),
            (b.xp.to_bits(), b.yp.to_bits(), b.rp.to_bits())
        );
    }
    for k in 0..n as u32 {
        let (a, b) = (kept32.contains(&k), kept64.contains(&k));
        if a != b {
            let bd = bounds[k as usize].expect("kept by one precision, so valid");
            assert!(
                bd.ambiguous,
                "particle {k} kept by f32 {a} / f64 {b} but not near a threshold: {bd:?}"
            );
        }
    }
    let (s32, s64) = (r32.project, r64.project);
    assert_eq!(s32.invalid, s64.invalid, "validity is decided on the same values");
    assert_eq!(s32.input, s64.input);
    for p in &r32.projected {
        let Some(q) = r64.projected.iter().find(|q| q.src == p.src) else {
            continue;
        };
        let b = bounds[p.src as usize].unwrap();
        if b.ill_conditioned {
            continue;
        }
        let ctx = format!("particle {} {b:?}", p.src);
        assert_approx_eq!(p.xp, q.xp, rel = 0.0, abs = 2.0 * b.dxp, "{ctx}");
        assert_approx_eq!(p.yp, q.yp, rel = 0.0, abs = 2.0 * b.dyp, "{ctx}");
        assert_approx_eq!(p.zp, q.zp, rel = 0.0, abs = 2.0 * b.dzp, "{ctx}");
        assert_approx_eq!(p.rp, q.rp, rel = 0.0, abs = 2.0 * b.drp, "{ctx}");
        assert_approx_eq!(p.dv, q.dv, rel = 8.0 * EPS32, abs = 1e-37, "{ctx}");
    }

    // The ε bands (and whole footprints of particles kept by one precision only).
    let g = camera.grid();
    let h = g.spacing as f64;
    // Per node: RIM (inside the ε band of a footprint), WHOLE (inside the footprint of a
    // particle kept by one precision only, or of an ill-conditioned one).
    const RIM: u8 = 1;
    const WHOLE: u8 = 2;
    let mut band = vec![0u8; g.nodes()];
    let mut widths = Widths::default();
    for k in 0..n as u32 {
        let (a, b64) = (kept32.contains(&k), kept64.contains(&k));
        if !a && !b64 {
            continue;
        }
        let b = bounds[k as usize].unwrap();
        if b.ill_conditioned {
            band.iter_mut().for_each(|m| *m |= WHOLE);
            continue;
        }
        let whole = a != b64;
        let reach = b.rp + 2.0 * (b.dxp + b.dyp + b.drp) + 2.0 * h;
        let span = |c: f64, hi: usize| {
            let lo = ((c - reach) / h).floor().max(0.0) as usize;
            let top = ((c + reach) / h).ceil().min(hi as f64);
            (lo, top)
        };
        let (i0, i1) = span(b.xp, g.nx - 1);
        let (j0, j1) = span(b.yp, g.ny - 1);
        if i1 < i0 as f64 || j1 < j0 as f64 {
            continue;
        }
        for j in j0..=j1 as usize {
            for i in i0..=i1 as usize {
                let ne = node_error(&b, i as f64 * h, j as f64 * h);
                let edge = (ne.q2 - ne.rp2).abs() <= ne.beta;
                if edge {
                    band[j * g.nx + i] |= RIM;
                }
                if whole && ne.q2 <= ne.rp2 + ne.beta {
                    band[j * g.nx + i] |= WHOLE;
                }
                if edge && !whole && b.rp <= 200.0 && b.rp >= 1.0 && b.kappa <= 1e3 {
                    widths.band_px = widths.band_px.max(ne.beta / (2.0 * b.rp));
                }
            }
        }
    }

    // Node by node.
    let (m32, m64) = (&r32.maps, &r64.maps);
    #[allow(clippy::needless_range_loop)] // node indexes five maps, the bands and the grid
    for node in 0..g.nodes() {
        let (z32, z64) = (m32.depth[node], m64.depth[node]);
        let (c32, c64) = (z32.is_finite(), z64.is_finite());
        let (ih, jh) = node_xy(&g, node);
        if c32 != c64 {
            assert!(
                band[node] != 0,
                "node {node} ({ih}, {jh}) covered by f32 {c32} / f64 {c64} outside every ε band"
            );
            widths.flipped += 1;
            if band[node] != RIM {
                continue;
            }
            // Distance to the nearest rim among the particles kept by either precision.
            let (rim, kappa) = r32
                .projected
                .iter()
                .map(|p| p.src)
                .chain(r64.projected.iter().map(|p| p.src))
                .filter_map(|k| bounds[k as usize])
                .map(|b| {
                    ((((ih - b.xp).powi(2) + (jh - b.yp).powi(2)).sqrt() - b.rp).abs(), b.kappa)
                })
                .fold((f64::INFINITY, 0.0), |m, x| if x.0 < m.0 { x } else { m });
            if kappa > 1e3 {
                continue;
            }
            widths.flipped_px = widths.flipped_px.max(rim);
            continue;
        }
        if !c32 || band[node] != 0 {
            continue;
        }
        let (a, b) = (m32.vel_x[node] as usize, m64.vel_x[node] as usize);
        let (ba, bb) = (bounds[a].unwrap(), bounds[b].unwrap());
        let (ea, eb) = (node_error(&ba, ih, jh), node_error(&bb, ih, jh));
        widths.compared += 1;
        let ctx = format!("node {node} ({ih}, {jh}): f32 winner {a} {ba:?}, f64 winner {b} {bb:?}");
        assert_approx_eq!(z32, z64, rel = 0.0, abs = 2.0 * ea.dz.max(eb.dz), "{ctx}");
        assert_eq!(m64.accel[node], bb.d, "the f64 map holds its winner's d: {ctx}");
        if a == b {
            assert_approx_eq!(
                m32.accel[node],
                m64.accel[node],
                rel = 8.0 * EPS32,
                abs = 1e-37,
                "{ctx}"
            );
            assert_eq!(m32.vel_y[node] as f64, m64.vel_y[node], "{ctx}");
            assert_eq!(m32.vel_z[node] as f64, m64.vel_z[node], "{ctx}");
        } else {
            assert_approx_eq!(ea.z, eb.z, rel = 0.0, abs = 2.0 * (ea.dz + eb.dz), "tie: {ctx}");
        }
    }
    widths
}

proptest! {
    #![proptest_config(config(1024, 0x5eed_0005))]

    /// f32 against f64 on scenes without poisoned columns (behind-camera, border and on-node
    /// placements included), 1..=40 particles with velocity tags.
    #[test]
    fn reference_f32_agrees_with_f64_within_the_stated_bounds(
        cam in camera(),
        params in params(false),
        (specs, prev) in particles(1..=40, false),
    ) {
        let scene = Scene::build(&cam, &params, &specs, prev, true);
        let w = check_against_f64(&cam, &params, &scene);
        prop_assert!(w.band_px <= 0.15, "ε band wider than 0.15 px: {w:?}");
        prop_assert!(w.flipped_px <= 0.01, "a node 0.01 px or more from every rim flipped: {w:?}");
    }
}
