//! Source stages (METHOD §3–6): fast path against `reference::<f32>` per the tolerance
//! contracts of `froth_core::source` (bit-identical masks, triangles, world vertices and foam),
//! the METHOD §15 tests 4–5, the back-projection round trip and stress cases.

mod common;

use common::Reversed;
use froth_core::reference::{self, RefFoam, RefPool, RefTriangle};
use froth_core::source::{
    CandidateMut, EmitStats, MarchStats, SourceInput, Triangle, TrianglesMut, back_project,
    candidate_mask, emit, emit_with, march, sources,
};
use froth_core::{
    AccelSource, Camera, Capacities, EmissionArea, Error, FoamColumns, FoamKind, FoamParticle,
    FoamPool, Layout, Maps, Params, ScreenGrid, TILE, WaterView, Workspace,
};
use glam::Vec3;
use proptest::prelude::*;

// ---------------------------------------------------------------------------------------------
// Owned buffers

#[derive(Clone, Debug)]
struct Node {
    depth: f32,
    accel: f32,
    vel: [f32; 3],
    control: f32,
    curvature: f32,
}

#[derive(Clone, Debug)]
struct OwnedMaps {
    grid: ScreenGrid,
    depth: Vec<f32>,
    accel: Vec<f32>,
    vel: [Vec<f32>; 3],
    tiles: Vec<u64>,
    control: Vec<f32>,
    curvature: Vec<f32>,
}

fn grid(nx: usize, ny: usize, h: f32) -> ScreenGrid {
    ScreenGrid {
        width: (nx.max(2) - 1) as f32 * h,
        height: (ny.max(2) - 1) as f32 * h,
        spacing: h,
        nx,
        ny,
    }
}

impl OwnedMaps {
    /// Maps from nodes; tile bits for every tile holding a finite depth, plus the tiles whose
    /// index bit (mod 64) is set in `extra_tiles`.
    fn new(grid: ScreenGrid, nodes: &[Node], extra_tiles: u64) -> Self {
        assert_eq!(nodes.len(), grid.nodes());
        let mut m = OwnedMaps {
            grid,
            depth: nodes.iter().map(|v| v.depth).collect(),
            accel: nodes.iter().map(|v| v.accel).collect(),
            vel: core::array::from_fn(|c| nodes.iter().map(|v| v.vel[c]).collect()),
            tiles: vec![0; grid.tile_words()],
            control: nodes.iter().map(|v| v.control).collect(),
            curvature: nodes.iter().map(|v| v.curvature).collect(),
        };
        let wpr = grid.tile_words_per_row();
        for j in 0..grid.ny {
            for i in 0..grid.nx {
                let (tx, ty) = (i / TILE, j / TILE);
                let extra = extra_tiles >> ((ty * grid.tiles_x() + tx) % 64) & 1 == 1;
                if m.depth[j * grid.nx + i].is_finite() || extra {
                    m.tiles[ty * wpr + tx / 64] |= 1 << (tx % 64);
                }
            }
        }
        m
    }

    fn uniform(grid: ScreenGrid, depth: f32, accel: f32) -> Self {
        let node = Node { depth, accel, vel: [0.5, 0.0, 0.0], control: 1.0, curvature: 0.0 };
        Self::new(grid, &vec![node; grid.nodes()], 0)
    }

    fn maps(&self) -> Maps<'_> {
        Maps {
            grid: self.grid,
            depth: &self.depth,
            accel: &self.accel,
            vel_x: &self.vel[0],
            vel_y: &self.vel[1],
            vel_z: &self.vel[2],
            tiles: &self.tiles,
        }
    }

    fn input(&self, control: bool, curvature: bool) -> SourceInput<'_> {
        SourceInput {
            maps: self.maps(),
            control: control.then_some(&self.control[..]),
            curvature: curvature.then_some(&self.curvature[..]),
        }
    }
}

/// Triangle storage of capacity `cap`.
struct TriMem {
    f: Vec<f32>,
    id: Vec<u32>,
}

impl TriMem {
    fn new(cap: usize) -> Self {
        Self { f: vec![0.0; froth_core::source::TRIANGLE_F32_COLUMNS * cap], id: vec![0; cap] }
    }
    fn carve(&mut self) -> TrianglesMut<'_> {
        TrianglesMut::carve(&mut self.f, &mut self.id).unwrap()
    }
}

/// Foam storage of capacity `cap`.
struct FoamMem {
    f: Vec<f32>,
    kind: Vec<u8>,
    id: Vec<u32>,
}

impl FoamMem {
    fn new(cap: usize) -> Self {
        Self { f: vec![0.0; 8 * cap], kind: vec![0; cap], id: vec![0; cap] }
    }
    fn pool(&mut self) -> FoamPool<'_> {
        FoamPool::new(FoamColumns::carve(&mut self.f, &mut self.kind, &mut self.id).unwrap())
            .unwrap()
    }
}

fn to_ref(t: &Triangle) -> RefTriangle<f32> {
    RefTriangle {
        screen: t.screen,
        world: t.world,
        area: t.area,
        accel: t.accel,
        control: t.control,
        vel: t.vel,
        id: t.id,
    }
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn tri_bits(t: &RefTriangle<f32>) -> Vec<u32> {
    let mut v: Vec<f32> = t.screen.iter().chain(&t.world).flatten().copied().collect();
    v.extend([t.area, t.accel, t.control]);
    v.extend(t.vel);
    let mut b = bits(&v);
    b.push(t.id);
    b
}

fn foam_bits(p: &RefFoam<f32>) -> Vec<u32> {
    let mut b = bits(&[p.pos, p.vel].concat());
    b.extend([p.life.to_bits(), p.age.to_bits(), p.kind as u32, p.id]);
    b
}

/// Fast candidate mask + marching squares on a fresh mask; returns the triangles (with zero
/// world vertices) and the stats.
fn fast_march(
    params: &Params,
    input: &SourceInput,
    cap: usize,
) -> (Vec<u8>, Vec<Triangle>, MarchStats) {
    let g = input.maps.grid;
    let (mut mask, mut tiles) = (vec![0u8; g.nodes()], vec![0u64; g.tile_words()]);
    let mut cand = CandidateMut::new(g, &mut mask, &mut tiles).unwrap();
    candidate_mask(params, input, &mut cand).unwrap();
    let mut mem = TriMem::new(cap);
    let mut tris = mem.carve();
    let stats = march(params, input, &cand.view(), &mut tris).unwrap();
    let v = tris.view();
    let out = (0..v.len()).map(|i| v.get(i)).collect();
    (mask, out, stats)
}

/// The candidate mask, marching squares and back-projection of `input` into `mem` (fast
/// path): the triangles emission reads.
fn source_triangles<'m>(
    cam: &Camera,
    params: &Params,
    input: &SourceInput,
    mem: &'m mut TriMem,
) -> TrianglesMut<'m> {
    let g = input.maps.grid;
    let (mut mask, mut tiles) = (vec![0u8; g.nodes()], vec![0u64; g.tile_words()]);
    let mut cand = CandidateMut::new(g, &mut mask, &mut tiles).unwrap();
    candidate_mask(params, input, &mut cand).unwrap();
    let mut tris = mem.carve();
    march(params, input, &cand.view(), &mut tris).unwrap();
    back_project(cam, &mut tris);
    tris
}

/// `p` as the reference's particle.
fn ref_foam(p: FoamParticle) -> RefFoam<f32> {
    RefFoam { pos: p.pos, vel: p.vel, life: p.life, age: p.age, kind: p.kind, id: p.id }
}

/// A live particle to fill a pool with before emission.
const DUMMY: FoamParticle = FoamParticle {
    pos: [1.0; 3],
    vel: [0.0; 3],
    life: 1.0,
    age: 0.5,
    kind: FoamKind::Spray,
    id: 0,
};

fn camera(w: u32, h: u32, spacing: f32) -> Camera {
    Camera::look_at_perspective(
        Vec3::new(0.0, 1.5, 5.0),
        Vec3::new(0.0, 0.9, 0.0),
        Vec3::Y,
        45f32.to_radians(),
        0.1,
        20.0,
        w,
        h,
        spacing,
    )
    .unwrap()
}

// ---------------------------------------------------------------------------------------------
// Strategies favouring edge values

const DELTA: f32 = 1e-5;

fn depth_s() -> impl Strategy<Value = f32> {
    prop_oneof![
        8 => 0.5f32..0.9,
        3 => Just(f32::INFINITY),
        1 => Just(f32::NAN),
        1 => Just(f32::NEG_INFINITY),
        1 => prop_oneof![Just(1e30f32), Just(-0.0), Just(0.0), Just(1e-40), Just(-1e30)],
    ]
}

fn accel_s() -> impl Strategy<Value = f32> {
    prop_oneof![
        4 => 0.0f32..3e-5,
        2 => Just(DELTA),
        1 => Just(f32::from_bits(DELTA.to_bits() + 1)),
        1 => Just(f32::from_bits(DELTA.to_bits() - 1)),
        1 => prop_oneof![Just(0.0f32), Just(-0.0), Just(1e-40), Just(-1.0)],
        1 => prop_oneof![Just(f32::NAN), Just(f32::INFINITY), Just(f32::NEG_INFINITY), Just(f32::MAX)],
        3 => 0.0f32..0.5,
    ]
}

fn unit_s() -> impl Strategy<Value = f32> {
    prop_oneof![
        4 => 0.0f32..1.0,
        1 => prop_oneof![Just(0.0f32), Just(1.0), Just(-0.0), Just(0.5), Just(1e-3), Just(1e-40)],
        1 => prop_oneof![Just(f32::NAN), Just(-1.0), Just(2.0), Just(f32::INFINITY)],
    ]
}

fn vel_s() -> impl Strategy<Value = f32> {
    prop_oneof![8 => -2.0f32..2.0, 1 => Just(f32::NAN), 1 => Just(f32::INFINITY), 1 => Just(-0.0f32)]
}

fn node_s() -> impl Strategy<Value = Node> {
    (
        depth_s(),
        accel_s(),
        [vel_s(), vel_s(), vel_s()],
        unit_s(),
        prop_oneof![-1.0f32..1.0, Just(0.0), Just(f32::NAN)],
    )
        .prop_map(|(depth, accel, vel, control, curvature)| Node {
            depth,
            accel,
            vel,
            control,
            curvature,
        })
}

fn dims_s() -> impl Strategy<Value = (usize, usize)> {
    (
        prop_oneof![3 => 1usize..=17, 1 => 18usize..=70],
        prop_oneof![3 => 1usize..=17, 1 => 18usize..=40],
    )
}

/// Grid dimensions, two frames of nodes and extra tile bits.
fn frames_s() -> impl Strategy<Value = (usize, usize, Vec<Node>, Vec<Node>, u64)> {
    dims_s().prop_flat_map(|(nx, ny)| {
        let n = nx * ny;
        (
            Just(nx),
            Just(ny),
            prop::collection::vec(node_s(), n),
            prop::collection::vec(node_s(), n),
            any::<u64>(),
        )
    })
}

fn params_s() -> impl Strategy<Value = (Params, bool, bool)> {
    (
        prop_oneof![Just(0.0f32), 0.0f32..0.5],
        prop_oneof![Just(1e-3f32), 1e-3f32..1.0],
        prop_oneof![Just(0.1875f32), 0.01f32..0.5],
        any::<bool>(),
    )
        .prop_map(|(kappa, eps, zmax, control)| {
            let p = Params {
                curvature_threshold: kappa,
                control_epsilon: eps,
                depth_jump: zmax,
                ..Params::default()
            };
            (p, control, kappa > 0.0)
        })
}

// ---------------------------------------------------------------------------------------------
// Fast path against reference::<f32>

proptest! {
    #![proptest_config(ProptestConfig { cases: 384, ..ProptestConfig::default() })]

    /// Contract: the mask is bit-identical to the reference, the candidate-tile bitset holds
    /// exactly the tiles with a candidate, and a second frame leaves nothing stale.
    #[test]
    fn candidate_mask_matches_reference(
        (nx, ny, a, b, extra) in frames_s(),
        (params, use_control, use_curv) in params_s(),
    ) {
        let g = grid(nx, ny, 2.0);
        let (mut mask, mut tiles) = (vec![0u8; g.nodes()], vec![0u64; g.tile_words()]);
        let mut cand = CandidateMut::new(g, &mut mask, &mut tiles).unwrap();
        for (frame, nodes) in [a, b].iter().enumerate() {
            let m = OwnedMaps::new(g, nodes, if frame == 0 { extra } else { extra.rotate_left(7) });
            let input = m.input(use_control, use_curv);
            let s = candidate_mask(&params, &input, &mut cand).unwrap();
            let mut want = vec![7u8; g.nodes()];
            let r = reference::candidate_mask::<f32>(&params, &input, &mut want).unwrap();
            prop_assert_eq!(&cand.mask[..], &want[..], "frame {}", frame);
            prop_assert_eq!(s.candidates, r.candidates);
            let v = cand.view();
            for ty in 0..g.tiles_y() {
                for tx in 0..g.tiles_x() {
                    let any = (ty * TILE..((ty + 1) * TILE).min(ny))
                        .any(|j| (tx * TILE..((tx + 1) * TILE).min(nx)).any(|i| want[j * nx + i] == 1));
                    prop_assert_eq!(v.tile_has_candidate(tx, ty), any, "tile {} {}", tx, ty);
                }
            }
        }
    }

    /// Contract against reference::<f64>: the masks agree except at nodes whose d lies within
    /// a relative 2⁻²² of δ_ij (the f32 rounding of δ/max(M, ε) is at most 2⁻²⁴ relative).
    #[test]
    fn candidate_mask_agrees_with_f64_outside_the_band(
        (nx, ny, a, _b, extra) in frames_s(),
        (params, use_control, use_curv) in params_s(),
    ) {
        let g = grid(nx, ny, 2.0);
        let m = OwnedMaps::new(g, &a, extra);
        let input = m.input(use_control, use_curv);
        let (mut m32, mut m64) = (vec![0u8; g.nodes()], vec![0u8; g.nodes()]);
        reference::candidate_mask::<f32>(&params, &input, &mut m32).unwrap();
        reference::candidate_mask::<f64>(&params, &input, &mut m64).unwrap();
        for n in 0..g.nodes() {
            if m32[n] != m64[n] {
                let c = if use_control { m.control[n] as f64 } else { 1.0 };
                let c = if c > 0.0 { c.min(1.0) } else { 0.0 };
                let thr = params.accel_threshold as f64 / c.max(params.control_epsilon as f64);
                let d = m.accel[n] as f64;
                prop_assert!((d - thr).abs() <= thr * 2f64.powi(-22), "node {}: d {} thr {}", n, d, thr);
            }
        }
    }

    /// Contract: identical triangle count, order, ids and stats; bit-identical vertices and
    /// attributes (including the thinned second pass when the buffer overflows).
    #[test]
    fn march_matches_reference(
        (nx, ny, a, _b, extra) in frames_s(),
        (params, use_control, use_curv) in params_s(),
        cap in prop_oneof![Just(0usize), 1usize..40, Just(100_000)],
    ) {
        let g = grid(nx, ny, 2.0);
        let m = OwnedMaps::new(g, &a, extra);
        let input = m.input(use_control, use_curv);
        let (mask, fast, s) = fast_march(&params, &input, cap);
        let mut want = vec![RefTriangle::<f32>::default(); cap];
        let (n, r) = reference::march::<f32>(&params, &input, &mask, &mut want).unwrap();
        prop_assert_eq!(
            (s.generated, s.depth_rejected, s.made, s.stored, s.overflowed),
            (r.generated, r.depth_rejected, r.made, r.stored, r.overflowed)
        );
        prop_assert_eq!(s.generated, s.depth_rejected + s.made);
        prop_assert_eq!(s.made, s.stored + s.overflowed);
        prop_assert_eq!(fast.len(), n);
        for (i, (f, w)) in fast.iter().zip(&want).enumerate() {
            prop_assert_eq!(tri_bits(&to_ref(f)), tri_bits(w), "triangle {}", i);
            prop_assert_eq!(f.id as usize, i);
            let (lo, hi) = f.screen.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), v| (l.min(v[2]), h.max(v[2])));
            prop_assert!(hi - lo <= params.depth_jump);
        }
    }

    /// Contract: bit-identical world vertices, the same kept set and order.
    #[test]
    fn back_project_matches_reference(
        (nx, ny, a, _b, extra) in frames_s(),
        far in any::<bool>(),
    ) {
        prop_assume!(nx >= 2 && ny >= 2);
        let cam = camera((nx - 1) as u32 * 2, (ny - 1) as u32 * 2, 2.0);
        let g = cam.grid();
        prop_assert_eq!((g.nx, g.ny), (nx, ny));
        let mut nodes = a;
        if far {
            // Depths beyond the far plane and huge ones: some vertices back-project badly.
            for (k, n) in nodes.iter_mut().enumerate() {
                if k % 3 == 0 && n.depth.is_finite() { n.depth *= 1e37; }
            }
        }
        let m = OwnedMaps::new(g, &nodes, extra);
        let params = Params { depth_jump: f32::MAX, ..Params::default() };
        let input = m.input(false, false);
        let (_, fast, _) = fast_march(&params, &input, 100_000);
        let mut mem = TriMem::new(fast.len());
        let mut tris = mem.carve();
        let mut want: Vec<RefTriangle<f32>> = fast.iter().map(to_ref).collect();
        // Fill the fast buffer with the same triangles through a marching pass.
        let mut cmask = vec![0u8; g.nodes()];
        let mut ctiles = vec![0u64; g.tile_words()];
        let mut cand = CandidateMut::new(g, &mut cmask, &mut ctiles).unwrap();
        candidate_mask(&params, &input, &mut cand).unwrap();
        march(&params, &input, &cand.view(), &mut tris).unwrap();
        let s = back_project(&cam, &mut tris);
        let (kept, r) = reference::back_project::<f32>(&cam, &mut want);
        prop_assert_eq!(s, r);
        prop_assert_eq!(tris.len(), kept);
        let v = tris.view();
        for (i, w) in want.iter().enumerate().take(kept) {
            prop_assert_eq!(tri_bits(&to_ref(&v.get(i))), tri_bits(w), "triangle {}", i);
            prop_assert!(v.get(i).world.iter().flatten().all(|c| c.is_finite()));
        }
    }

    /// Contract: identical counts and stats, bit-identical particles (ids included), with and
    /// without thinning, in both emission-area modes.
    #[test]
    fn emit_matches_reference(
        (nx, ny, a, _b, extra) in frames_s(),
        (params, use_control, use_curv) in params_s(),
        frame in any::<u64>(),
        cap in prop_oneof![Just(0usize), 1usize..64, Just(50_000)],
        prefill in 0usize..8,
        n_max in prop_oneof![Just(32u32), 0u32..4, Just(u32::MAX)],
        weber in prop_oneof![Just(12.0f32), 0.0f32..1e4],
        world in any::<bool>(),
        seed in any::<u64>(),
    ) {
        prop_assume!(nx >= 2 && ny >= 2);
        let cam = camera((nx - 1) as u32 * 2, (ny - 1) as u32 * 2, 2.0);
        let g = cam.grid();
        let m = OwnedMaps::new(g, &a, extra);
        let params = Params {
            max_per_triangle: n_max,
            weber_weight: weber,
            emission_area: if world { EmissionArea::World } else { EmissionArea::Screen },
            seed,
            ..params
        };
        let input = m.input(use_control, use_curv);
        let mut tmem = TriMem::new(10_000);
        let tris = source_triangles(&cam, &params, &input, &mut tmem);
        let view = tris.view();
        let ref_tris: Vec<RefTriangle<f32>> = (0..view.len()).map(|i| to_ref(&view.get(i))).collect();

        let cap = cap.max(prefill);
        let mut fmem = FoamMem::new(cap);
        let mut pool = fmem.pool();
        let mut ref_store = vec![ref_foam(DUMMY); cap];
        for (k, r) in ref_store.iter_mut().enumerate().take(prefill) {
            pool.push(DUMMY);
            r.id = k as u32;
        }
        let s = emit(&params, frame, &view, &mut pool).unwrap();
        let mut rpool = RefPool { particles: &mut ref_store, len: prefill, next_id: prefill as u32 };
        let r = reference::emit::<f32>(&params, frame, &ref_tris, &mut rpool).unwrap();
        prop_assert_eq!(s, r);
        prop_assert_eq!(s.requested, s.emitted + s.dropped());
        prop_assert_eq!(pool.len(), rpool.len);
        prop_assert_eq!(pool.next_id(), rpool.next_id);
        prop_assert!(s.dropped_capacity == 0 || pool.len() + s.dropped_non_finite == pool.capacity());
        let pv = pool.view();
        for i in 0..pool.len() {
            let p = pv.get(i);
            prop_assert!(p.is_finite());
            prop_assert_eq!(foam_bits(&ref_foam(p)), foam_bits(&rpool.particles[i]), "particle {}", i);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// METHOD §15 tests 4–5 and the marching-squares rules

#[test]
fn all_below_threshold_gives_no_triangles() {
    let g = grid(70, 40, 2.0);
    for d in [0.0, DELTA, 0.5 * DELTA, f32::from_bits(DELTA.to_bits() - 1)] {
        let m = OwnedMaps::uniform(g, 0.7, d);
        let (mask, tris, s) = fast_march(&Params::default(), &m.input(false, false), 1000);
        assert!(mask.iter().all(|&c| c == 0));
        assert!(tris.is_empty());
        assert_eq!(s.generated, 0);
    }
}

/// Uniform a×b cell block (nodes (a+1)×(b+1)) at node (i0, j0) of a grid, d inside and 0 out.
fn block(g: ScreenGrid, i0: usize, j0: usize, a: usize, b: usize, d: f32) -> OwnedMaps {
    let mut m = OwnedMaps::uniform(g, 0.7, 0.0);
    for j in j0..=j0 + b {
        for i in i0..=i0 + a {
            m.accel[j * g.nx + i] = d;
        }
    }
    m
}

#[test]
fn uniform_block_gives_2ab_full_cell_triangles_plus_the_rim() {
    let h = 2.0;
    let g = grid(80, 50, h);
    for (a, b) in [(1, 1), (3, 2), (31, 5), (40, 33)] {
        // Away from the border: 2ab full-cell triangles, 2 per side cell, 1 per corner cell.
        let m = block(g, 5, 7, a, b, 0.01);
        let (_, tris, s) = fast_march(&Params::default(), &m.input(false, false), 100_000);
        let full = tris
            .iter()
            .filter(|t| {
                t.area == 0.5 * h * h && t.screen.iter().all(|v| v[0] % h == 0.0 && v[1] % h == 0.0)
            })
            .count();
        assert_eq!(full, 2 * a * b, "{a}×{b}");
        assert_eq!(tris.len(), 2 * a * b + 4 * (a + b) + 4, "{a}×{b}");
        assert_eq!((s.depth_rejected, s.overflowed), (0, 0));
        // Every triangle lies in the block grown by one cell, and has a candidate corner.
        for t in &tris {
            assert!(t.accel == 0.01);
            for v in t.screen {
                assert!(
                    v[0] >= 4.0 * h
                        && v[0] <= (6 + a) as f32 * h
                        && v[1] >= 6.0 * h
                        && v[1] <= (8 + b) as f32 * h
                );
            }
        }
        // At the grid corner the rim exists only on the top and right sides.
        let m = block(g, 0, 0, a, b, 0.01);
        let (_, tris, _) = fast_march(&Params::default(), &m.input(false, false), 100_000);
        assert_eq!(tris.len(), 2 * a * b + 2 * (a + b) + 1, "{a}×{b} at the corner");
    }
    // The whole grid: exactly 2ab.
    let m = OwnedMaps::uniform(g, 0.7, 0.01);
    let (_, tris, _) = fast_march(&Params::default(), &m.input(false, false), 100_000);
    assert_eq!(tris.len(), 2 * 79 * 49);
}

#[test]
fn saddles_join_by_the_cell_centre_sum() {
    let g = grid(2, 2, 2.0);
    // Corners c0 = node 0, c1 = node 1, c2 = node 3, c3 = node 2.
    for (inside, joined_d, split_d) in
        [([0, 3], 3.0 * DELTA, 1.5 * DELTA), ([1, 2], 3.0 * DELTA, 1.5 * DELTA)]
    {
        for (d, want) in [(joined_d, 4), (split_d, 2)] {
            let mut m = OwnedMaps::uniform(g, 0.7, 0.0);
            for n in inside {
                m.accel[n] = d;
            }
            let (_, tris, _) = fast_march(&Params::default(), &m.input(false, false), 10);
            assert_eq!(tris.len(), want, "corners {inside:?}, d = {d}");
        }
    }
    // Edge vertices interpolate d − δ: f_a = 3δ, f_b = −δ → t = 3/4.
    let mut m = OwnedMaps::uniform(g, 0.7, 0.0);
    m.accel[0] = 4.0 * DELTA;
    let (_, tris, _) = fast_march(&Params::default(), &m.input(false, false), 10);
    assert_eq!(tris.len(), 1);
    let xs: Vec<f32> = tris[0].screen.iter().map(|v| v[0]).collect();
    assert!((xs[1] - 1.5).abs() < 1e-5, "{xs:?}");
    // Without water at the other end: the midpoint.
    m.depth[1] = f32::INFINITY;
    let (_, tris, _) = fast_march(&Params::default(), &m.input(false, false), 10);
    assert_eq!(tris[0].screen[1][0], 1.0);
}

#[test]
fn depth_jumps_are_rejected_and_holes_are_not_candidates() {
    let g = grid(40, 40, 2.0);
    let mut m = OwnedMaps::uniform(g, 0.7, 0.01);
    let params = Params::default();
    for j in 0..40 {
        for i in 20..40 {
            m.depth[j * 40 + i] = 0.7 + 10.0 * params.depth_jump;
        }
        m.depth[j * 40 + 5] = f32::INFINITY;
    }
    let (mask, tris, s) = fast_march(&params, &m.input(false, false), 100_000);
    assert!((0..40).all(|j| mask[j * 40 + 5] == 0));
    // The column of cells between i = 19 and 20 bridges the jump: 2 triangles per cell rejected.
    assert_eq!(s.depth_rejected, 2 * 39);
    for t in &tris {
        let z: Vec<f32> = t.screen.iter().map(|v| v[2]).collect();
        assert!(z.iter().all(|&a| z.iter().all(|&b| (a - b).abs() <= params.depth_jump)));
    }
}

#[test]
fn control_mask_raises_the_threshold_and_scales_the_count() {
    let g = grid(40, 40, 2.0);
    let mut m = OwnedMaps::uniform(g, 0.7, 5e-3);
    for n in 0..g.nodes() {
        m.control[n] = if n % 40 < 20 { 1.0 } else { 0.0 };
    }
    let params = Params::default();
    let (mask, tris, _) = fast_march(&params, &m.input(true, false), 100_000);
    // δ/ε = 1e-2 > d where M = 0.
    assert!((0..g.nodes()).all(|n| (mask[n] == 1) == (n % 40 < 20)));
    assert!(tris.iter().all(|t| t.control == 1.0));
    // δ_κ > 0 needs a curvature map.
    let p = Params { curvature_threshold: 0.1, ..params };
    let (mut cm, mut ct) = (vec![0u8; g.nodes()], vec![0u64; g.tile_words()]);
    let mut cand = CandidateMut::new(g, &mut cm, &mut ct).unwrap();
    let e = candidate_mask(&p, &m.input(true, false), &mut cand).unwrap_err();
    assert!(matches!(e, Error::InvalidParam { name: "curvature_threshold", .. }));
}

#[test]
fn stale_tiles_are_cleared() {
    let g = grid(100, 70, 2.0);
    let (mut cm, mut ct) = (vec![0u8; g.nodes()], vec![0u64; g.tile_words()]);
    let mut cand = CandidateMut::new(g, &mut cm, &mut ct).unwrap();
    let all = OwnedMaps::uniform(g, 0.7, 0.01);
    let s = candidate_mask(&Params::default(), &all.input(false, false), &mut cand).unwrap();
    assert_eq!(s.candidates, g.nodes());
    let none = OwnedMaps::uniform(g, f32::INFINITY, 0.0);
    let s = candidate_mask(&Params::default(), &none.input(false, false), &mut cand).unwrap();
    assert_eq!(
        (s.candidates, s.tiles_cleared, s.tiles_computed),
        (0, g.tiles_x() * g.tiles_y(), 0)
    );
    assert!(cand.mask.iter().all(|&c| c == 0) && cand.tiles.iter().all(|&w| w == 0));
}

/// `emit_with` in 2 to 64 chunks run last to first gives `emit`'s particles, ids and stats:
/// with room for everything, with a pool short of room (the thinned shares) and with
/// triangles whose samples overflow (non-finite, so chunks leave gaps to close).
#[test]
fn emission_in_chunks_equals_emit() {
    let g = grid(120, 90, 2.0);
    let cam = camera(238, 178, 2.0);
    let mut m = block(g, 3, 4, 110, 80, 0.3);
    // Velocities whose triangle means overflow: every sample there is dropped.
    for i in (0..g.nodes()).filter(|i| i % 97 < 3) {
        m.vel[0][i] = 3e38;
    }
    let params = Params::for_radius(0.05);
    let mut tmem = TriMem::new(40_000);
    let tris = source_triangles(&cam, &params, &m.input(false, false), &mut tmem);
    let view = tris.view();
    assert!(view.len() > 10_000, "{} triangles", view.len());
    let run = |cap: usize, chunks: Option<usize>| {
        let mut fmem = FoamMem::new(cap);
        let mut pool = fmem.pool();
        for _ in 0..cap.min(5) {
            pool.push(DUMMY);
        }
        let s = match chunks {
            None => emit(&params, 9, &view, &mut pool).unwrap(),
            Some(c) => emit_with(&mut Reversed(c), &params, 9, &view, &mut pool).unwrap(),
        };
        let v = pool.view();
        let cols = [v.x, v.y, v.z, v.vx, v.vy, v.vz, v.life, v.age].map(bits);
        (s, cols, v.kind.to_vec(), v.id.to_vec(), pool.next_id())
    };
    let all = run(1 << 20, None).0;
    assert!(all.dropped_non_finite > 100 && all.emitted > 10_000, "{all:?}");
    for cap in [1 << 20, all.emitted / 3, 7, 0] {
        let one = run(cap, None);
        for chunks in [2, 3, 8, 64] {
            assert!(run(cap, Some(chunks)) == one, "capacity {cap}, {chunks} chunks");
        }
    }
}

/// Σ γ·M̄·d̄·A/A_ref over the triangles and the variance of the stochastic rounding.
fn expectation(params: &Params, tris: &[Triangle]) -> (f64, f64) {
    let a_ref = 0.5 * (params.reference_spacing as f64).powi(2);
    tris.iter().fold((0.0, 0.0), |(m, v), t| {
        let e =
            params.weber_weight as f64 * t.control as f64 * t.accel as f64 * t.area as f64 / a_ref;
        assert!(e < params.max_per_triangle as f64);
        let frac = e - e.floor();
        (m + e, v + frac * (1.0 - frac))
    })
}

#[test]
fn mean_emitted_count_equals_gamma_d_area_over_reference_area() {
    let h = 2.0;
    let cam = camera(120, 80, h);
    let g = cam.grid();
    let params = Params::default();
    for d in [0.025f32, 0.3] {
        let m = block(g, 10, 8, 25, 17, d);
        let mut tmem = TriMem::new(10_000);
        let tris = source_triangles(&cam, &params, &m.input(false, false), &mut tmem);
        let v = tris.view();
        let all: Vec<Triangle> = (0..v.len()).map(|i| v.get(i)).collect();
        let (mean, var) = expectation(&params, &all);
        // Full cells: A/A_ref = 1 at h = h_ref, so e = γ·d exactly.
        let full = all.iter().filter(|t| t.area == 2.0).count();
        assert_eq!(full, 2 * 25 * 17);
        let frames = 400u64;
        let mut fmem = FoamMem::new(200_000);
        let mut total = 0usize;
        for frame in 0..frames {
            let mut pool = fmem.pool();
            let s = emit(&params, frame, &v, &mut pool).unwrap();
            assert_eq!((s.emitted, s.dropped()), (s.requested, 0));
            total += s.emitted;
        }
        let got = total as f64 / frames as f64;
        let se = (var / frames as f64).sqrt();
        assert!((got - mean).abs() <= 4.0 * se, "d = {d}: mean {got} vs {mean} ± {se}");
    }
}

#[test]
fn foam_density_on_screen_does_not_depend_on_the_spacing() {
    // The same screen region at h = 1, 2, 4: the expected count is the same (METHOD §6).
    let params = Params::default();
    let mut expected = vec![];
    for h in [1.0f32, 2.0, 4.0] {
        let nx = (160.0 / h) as usize + 1;
        let g = grid(nx, nx, h);
        let k = (40.0 / h) as usize;
        let m = block(g, k, k, 2 * k, 2 * k, 0.02);
        let (_, tris, _) = fast_march(&params, &m.input(false, false), 1_000_000);
        let full: Vec<Triangle> = tris
            .into_iter()
            .filter(|t| t.screen.iter().all(|v| v[0] % h == 0.0 && v[1] % h == 0.0))
            .collect();
        expected.push(expectation(&params, &full).0);
    }
    for e in &expected {
        assert!((e / expected[0] - 1.0).abs() < 1e-4, "{expected:?}");
    }
}

// ---------------------------------------------------------------------------------------------
// Back-projection round trip (METHOD §5) on a real projected scene

#[test]
fn back_projected_vertices_reproject_to_their_screen_vertices() {
    let cam = camera(320, 180, 2.0);
    let params = Params::for_radius(0.05);
    // A sheet of water particles on y = 0.9 with a fast patch.
    let (mut x, mut y, mut z, mut dv) = (vec![], vec![], vec![], vec![]);
    for a in 0..40 {
        for b in 0..40 {
            x.push(-1.0 + a as f32 * 0.05);
            z.push(-1.0 + b as f32 * 0.05);
            y.push(0.9 + 0.02 * (a as f32 * 0.3).sin());
            dv.push(if (a / 8 + b / 8) % 2 == 0 { 0.05 } else { 0.0 });
        }
    }
    let n = x.len();
    let (vx, vy, vz) = (vec![1.5f32; n], vec![0.0f32; n], vec![0.2f32; n]);
    let water = WaterView::new([&x, &y, &z], [&vx, &vy, &vz], AccelSource::Magnitude(&dv)).unwrap();
    let layout = Layout::new(cam.grid(), Capacities::water_only(n));
    let mut block = vec![0u64; layout.bytes().div_ceil(8)];
    let mut ws = Workspace::from_pod(layout, &mut block).unwrap();
    ws.project_and_splat(&cam, &params, &water).unwrap();
    let maps = ws.maps();
    let input = SourceInput::new(maps);
    let g = cam.grid();
    let (mut cm, mut ct) = (vec![0u8; g.nodes()], vec![0u64; g.tile_words()]);
    let mut cand = CandidateMut::new(g, &mut cm, &mut ct).unwrap();
    let mut tmem = TriMem::new(100_000);
    let mut tris = tmem.carve();
    let mut fmem = FoamMem::new(100_000);
    let mut pool = fmem.pool();
    let s = sources(&cam, &params, 3, &input, &mut cand, &mut tris, &mut pool).unwrap();
    assert!(s.march.stored > 100, "{s:?}");
    assert_eq!(s.back_project.non_finite, 0);
    assert!(
        s.emit.emitted > 0 && s.emit.emitted_by_kind[FoamKind::Wave as usize] == s.emit.emitted,
        "{s:?}"
    );
    let v = tris.view();
    let mut worst = [0.0f32; 2];
    for i in 0..v.len() {
        let t = v.get(i);
        for k in 0..3 {
            let back = cam.project_point(Vec3::from(t.world[k])).expect("in front of the camera");
            let s = Vec3::from(t.screen[k]);
            worst[0] = worst[0].max((back.x - s.x).abs().max((back.y - s.y).abs()));
            worst[1] = worst[1].max((back.z - s.z).abs() / s.z.abs().max(1.0));
        }
    }
    // Bound: 1e-3 px in x, y (f32 on a 320×180 screen) and 1e-5 relative in z'.
    assert!(worst[0] <= 1e-3 && worst[1] <= 1e-5, "{worst:?}");
    // Emitted foam lies on the water sheet and inside the screen.
    let f = pool.view();
    for i in 0..f.len() {
        let p = f.get(i);
        assert!((p.pos[1] - 0.9).abs() < 0.2, "{p:?}");
        assert!(p.life >= params.lifetime_min && p.life <= params.lifetime_max && p.age == 0.0);
        let sp = cam.project_point(Vec3::from(p.pos)).unwrap();
        assert!(sp.x >= -1.0 && sp.x <= 321.0 && sp.y >= -1.0 && sp.y <= 181.0);
    }
}

// ---------------------------------------------------------------------------------------------
// Stress

fn check_consistent(s: &froth_core::SourceStats, pool_len_before: usize, pool_len: usize) {
    let m = s.march;
    assert_eq!(m.generated, m.depth_rejected + m.made);
    assert_eq!(m.made, m.stored + m.overflowed);
    assert_eq!(s.back_project.input, m.stored);
    assert_eq!(s.back_project.kept + s.back_project.non_finite, m.stored);
    assert_eq!(s.emit.triangles, s.back_project.kept);
    let e: EmitStats = s.emit;
    assert_eq!(e.requested, e.emitted + e.dropped());
    assert_eq!(e.emitted, e.emitted_by_kind.iter().sum::<usize>());
    assert_eq!(e.dropped(), e.dropped_by_kind.iter().sum::<usize>());
    assert_eq!(pool_len, pool_len_before + e.emitted);
}

fn depth_at(cam: &Camera, d: f32) -> f32 {
    cam.project_point(Vec3::new(0.0, 0.9, 5.0 - d)).unwrap().z
}

#[test]
fn stress_4k_all_candidates_tiny_capacities_counts_stay_exact() {
    let cam = camera(3840, 2160, 2.0);
    let g = cam.grid();
    assert_eq!((g.nx, g.ny), (1921, 1081));
    let m = OwnedMaps::uniform(g, depth_at(&cam, 5.0), 0.05);
    let params = Params::default();
    let (mut cm, mut ct) = (vec![0u8; g.nodes()], vec![0u64; g.tile_words()]);
    let mut cand = CandidateMut::new(g, &mut cm, &mut ct).unwrap();
    let mut tmem = TriMem::new(7);
    let mut tris = tmem.carve();
    let mut fmem = FoamMem::new(3);
    let mut pool = fmem.pool();
    let s =
        sources(&cam, &params, 0, &m.input(false, false), &mut cand, &mut tris, &mut pool).unwrap();
    check_consistent(&s, 0, pool.len());
    assert_eq!(s.candidates.candidates, g.nodes());
    assert_eq!((s.march.made, s.march.stored), (2 * 1920 * 1080, 7));
    assert_eq!(pool.len(), 3);
    // Thinning kept exactly the free space.
    assert_eq!(s.emit.dropped_capacity, s.emit.requested - 3);
    // The next frame with a full pool drops everything.
    let mut tris = tmem.carve();
    let s2 =
        sources(&cam, &params, 1, &m.input(false, false), &mut cand, &mut tris, &mut pool).unwrap();
    check_consistent(&s2, 3, pool.len());
    assert_eq!(s2.emit.emitted, 0);
}

#[test]
fn stress_4k_thinning_is_uniform_over_the_screen() {
    let cam = camera(3840, 2160, 2.0);
    let g = cam.grid();
    let m = OwnedMaps::uniform(g, depth_at(&cam, 5.0), 0.05);
    let params = Params::default();
    let (mut cm, mut ct) = (vec![0u8; g.nodes()], vec![0u64; g.tile_words()]);
    let mut cand = CandidateMut::new(g, &mut cm, &mut ct).unwrap();
    let mut tmem = TriMem::new(100_000);
    let mut tris = tmem.carve();
    let cap = 20_000;
    let mut fmem = FoamMem::new(cap);
    let mut pool = fmem.pool();
    let s =
        sources(&cam, &params, 0, &m.input(false, false), &mut cand, &mut tris, &mut pool).unwrap();
    check_consistent(&s, 0, pool.len());
    assert_eq!((s.march.stored, pool.len()), (100_000, cap));
    // Stored triangles are spread evenly (deterministic subsample): halves within 0.5%.
    let v = tris.view();
    let top_tris = (0..v.len()).filter(|&i| v.get(i).screen[0][1] >= 1080.0).count();
    assert!((top_tris as f64 / v.len() as f64 - 0.5).abs() < 5e-3, "{top_tris}");
    // Foam: top and bottom halves of the screen hold the same share. Both are ≈ 10 000; the
    // systematic thinning is tighter than Poisson, so 4·sqrt(N) ≈ 570 is a loose bound.
    let f = pool.view();
    let top = (0..f.len())
        .filter(|&i| cam.project_point(Vec3::from(f.get(i).pos)).unwrap().y >= 1080.0)
        .count();
    let bottom = f.len() - top;
    assert!(
        (top as f64 - bottom as f64).abs() <= 4.0 * (f.len() as f64).sqrt(),
        "{top} vs {bottom}"
    );
}

#[test]
fn stress_holes_jumps_nan_and_inf() {
    let cam = camera(1280, 720, 2.0);
    let g = cam.grid();
    let z0 = depth_at(&cam, 4.0);
    let mut m = OwnedMaps::uniform(g, z0, 0.05);
    let mut state = 0x1234_5678u64;
    let mut next = || {
        state = froth_core::rng::mix(state.wrapping_add(0x9e37_79b9_7f4a_7c15));
        state
    };
    for n in 0..g.nodes() {
        let r = next();
        m.depth[n] = match r % 10 {
            0 => f32::INFINITY,
            1 => z0 + 1e3,
            2 => 3e38,
            _ => z0 + (r >> 32) as f32 * 1e-12,
        };
        m.accel[n] = match (r >> 8) % 12 {
            0 => f32::NAN,
            1 => f32::INFINITY,
            2 => f32::NEG_INFINITY,
            3 => f32::MAX,
            4 => 0.0,
            _ => ((r >> 16) % 1000) as f32 * 1e-4,
        };
        if (r >> 20) % 50 == 0 {
            m.vel[0][n] = f32::NAN;
        }
    }
    let m = OwnedMaps::new(
        g,
        &(0..g.nodes())
            .map(|n| Node {
                depth: m.depth[n],
                accel: m.accel[n],
                vel: [m.vel[0][n], 0.0, 0.0],
                control: 1.0,
                curvature: 0.0,
            })
            .collect::<Vec<_>>(),
        0,
    );
    let params = Params::default();
    let (mut cm, mut ct) = (vec![0u8; g.nodes()], vec![0u64; g.tile_words()]);
    let mut cand = CandidateMut::new(g, &mut cm, &mut ct).unwrap();
    let mut tmem = TriMem::new(2_000_000);
    let mut fmem = FoamMem::new(300_000);
    let mut pool = fmem.pool();
    for frame in 0..3 {
        let before = pool.len();
        let mut tris = tmem.carve();
        let s =
            sources(&cam, &params, frame, &m.input(false, false), &mut cand, &mut tris, &mut pool)
                .unwrap();
        check_consistent(&s, before, pool.len());
        assert!(s.march.depth_rejected > 0 && s.emit.emitted > 0, "{s:?}");
        assert!(s.emit.dropped_non_finite > 0, "NaN velocities must be dropped: {s:?}");
        for n in 0..g.nodes() {
            if !(m.accel[n].is_finite() && m.depth[n].is_finite()) {
                assert_eq!(cand.mask[n], 0);
            }
        }
        let v = tris.view();
        for i in 0..v.len() {
            let t = v.get(i);
            // d̄ of corners near f32::MAX may round to +∞ (then the count is n_max); never NaN.
            assert!(!t.accel.is_nan() && t.world.iter().flatten().all(|c| c.is_finite()));
        }
    }
    let f = pool.view();
    assert!((0..f.len()).all(|i| f.get(i).is_finite()));
}
