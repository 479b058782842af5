//! Source stages (METHOD §2–6) at 1920×1080, h = 2 px: curvature, candidate mask, marching
//! squares, back-projection and emission, fast path beside `reference::<f32>`, on two inputs:
//!
//! - `scene`: the built-in scene (`SceneConfig::default()`, frame 30, `default_camera`),
//!   projected and splatted by `Workspace::project_and_splat`;
//! - `full`: a synthetic full-screen candidate mask (every node covered, d = 0.05 > δ, a
//!   gently varying depth), the worst case for marching squares and emission.
//!
//! Every stage reads the output of the previous one, computed once before the stage is timed;
//! `all_fast` runs the five stages back to back (what a frame costs). Run under default flags
//! and under `RUSTFLAGS="-C target-cpu=x86-64-v3"`; results in `benches/results/sources.md`.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use froth::OwnedWorkspace;
use froth::WaterFrame;
use froth::scene::{Scene, SceneConfig};
use froth_core::reference::{self, RefCurvatureMut, RefFoam, RefPool, RefTriangle};
use froth_core::source::{
    self, CandidateMut, SourceInput, TRIANGLE_F32_COLUMNS, Triangles, TrianglesMut,
};
use froth_core::{
    Camera, Capacities, CurvatureMut, FoamColumns, FoamKind, FoamPool, Maps, Params, ScreenGrid,
};
use std::hint::black_box;
use std::time::Duration;

/// Owned screen maps.
struct OwnedMaps {
    grid: ScreenGrid,
    depth: Vec<f32>,
    accel: Vec<f32>,
    vel: [Vec<f32>; 3],
    tiles: Vec<u64>,
}

impl OwnedMaps {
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
}

fn scene_input() -> (Camera, Params, OwnedMaps) {
    let config = SceneConfig::default();
    let params = Params::for_radius(config.particle_radius());
    let scene = Scene::new(config);
    let camera = scene.default_camera(1920, 1080, 2.0).expect("default camera");
    let mut water = WaterFrame::default();
    scene.frame(30, &mut water);
    let view = water.view().expect("consistent columns");
    let mut owned =
        OwnedWorkspace::for_camera(&camera, Capacities::water_only(view.len())).expect("layout");
    let mut ws = owned.workspace();
    ws.project_and_splat(&camera, &params, &view).expect("project and splat");
    let m = ws.maps();
    let maps = OwnedMaps {
        grid: m.grid,
        depth: m.depth.to_vec(),
        accel: m.accel.to_vec(),
        vel: [m.vel_x.to_vec(), m.vel_y.to_vec(), m.vel_z.to_vec()],
        tiles: m.tiles.to_vec(),
    };
    (camera, params, maps)
}

/// Every node covered by water at a depth near the scene's, d = 0.05 everywhere.
fn full_input() -> (Camera, Params, OwnedMaps) {
    let (camera, params, scene) = scene_input();
    let g = camera.grid();
    let z = scene.depth.iter().copied().filter(|z| z.is_finite()).fold(f32::INFINITY, f32::min);
    let z = if z.is_finite() { z } else { 0.9 };
    let mut depth = vec![0.0f32; g.nodes()];
    for j in 0..g.ny {
        for i in 0..g.nx {
            depth[j * g.nx + i] = z + 1e-4 * ((i * 7 + j * 13) % 17) as f32;
        }
    }
    let n = g.nodes();
    let maps = OwnedMaps {
        grid: g,
        depth,
        accel: vec![0.05; n],
        vel: [vec![0.5; n], vec![0.1; n], vec![-0.2; n]],
        tiles: vec![u64::MAX; g.tile_words()],
    };
    (camera, params, maps)
}

/// Triangle storage.
struct TriMem {
    f: Vec<f32>,
    id: Vec<u32>,
    len: usize,
}

impl TriMem {
    fn new(cap: usize) -> Self {
        Self { f: vec![0.0; TRIANGLE_F32_COLUMNS * cap], id: vec![0; cap], len: 0 }
    }
    fn carve(&mut self) -> TrianglesMut<'_> {
        TrianglesMut::resume(&mut self.f, &mut self.id, self.len).expect("triangles")
    }
}

/// Foam storage.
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
        FoamPool::new(FoamColumns::carve(&mut self.f, &mut self.kind, &mut self.id).expect("foam"))
            .expect("pool")
    }
}

fn ref_tris(t: &Triangles) -> Vec<RefTriangle<f32>> {
    (0..t.len())
        .map(|i| {
            let t = t.get(i);
            RefTriangle {
                screen: t.screen,
                world: t.world,
                area: t.area,
                accel: t.accel,
                control: t.control,
                vel: t.vel,
                id: t.id,
            }
        })
        .collect()
}

const TRIANGLES: usize = 1_100_000;
const FOAM: usize = 1 << 20;

fn bench_input(c: &mut Criterion, name: &str, (camera, params, m): (Camera, Params, OwnedMaps)) {
    let g = camera.grid();
    let n = g.nodes();
    let maps = m.maps();
    let input = SourceInput::new(maps);
    let mut group = c.benchmark_group(format!("sources_{name}"));
    group.sample_size(10).warm_up_time(Duration::from_secs(1));
    group.measurement_time(Duration::from_secs(3));

    // Curvature.
    let mut cv: Vec<Vec<f32>> = (0..4).map(|_| vec![0.0; n]).collect();
    let mut written = vec![0u64; g.tile_words()];
    group.throughput(Throughput::Elements(n as u64));
    group.bench_function(BenchmarkId::new("curvature_fast", n), |b| {
        b.iter(|| {
            let [h, x, y, z] = &mut cv[..] else { unreachable!() };
            let mut out = CurvatureMut {
                curvature: h,
                normal_x: x,
                normal_y: y,
                normal_z: z,
                written: &mut written,
            };
            black_box(froth_core::curvature::curvature(&camera, &params, &maps, &mut out))
        })
    });
    group.bench_function(BenchmarkId::new("curvature_ref", n), |b| {
        b.iter(|| {
            let [h, x, y, z] = &mut cv[..] else { unreachable!() };
            let mut out = RefCurvatureMut { curvature: h, normal_x: x, normal_y: y, normal_z: z };
            black_box(reference::curvature::<f32>(&camera, &params, &m.depth, &mut out))
        })
    });

    // Candidate mask.
    let (mut mask, mut mtiles) = (vec![0u8; n], vec![0u64; g.tile_words()]);
    let mut cand = CandidateMut::new(g, &mut mask, &mut mtiles).expect("mask");
    group.bench_function(BenchmarkId::new("mask_fast", n), |b| {
        b.iter(|| black_box(source::candidate_mask(&params, &input, &mut cand)))
    });
    let mut ref_mask = vec![0u8; n];
    group.bench_function(BenchmarkId::new("mask_ref", n), |b| {
        b.iter(|| black_box(reference::candidate_mask::<f32>(&params, &input, &mut ref_mask)))
    });
    source::candidate_mask(&params, &input, &mut cand).expect("mask");
    let cv_view = cand.view();

    // Marching squares (per node; the triangle count is in the results file).
    let mut tm = TriMem::new(TRIANGLES);
    group.bench_function(BenchmarkId::new("march_fast", n), |b| {
        b.iter(|| black_box(source::march(&params, &input, &cv_view, &mut tm.carve())))
    });
    for threads in [1, 2] {
        // The banded march of the pipeline (one band per chunk of the runner).
        let mut runner = froth::RayonRunner::new(threads).expect("pool");
        group.bench_function(BenchmarkId::new(format!("march_fast_{threads}t_bands"), n), |b| {
            b.iter(|| {
                let out = &mut tm.carve();
                black_box(source::march_with(&mut runner, &params, &input, &cv_view, out))
            })
        });
    }
    let ms = {
        let mut t = tm.carve();
        let s = source::march(&params, &input, &cv_view, &mut t).expect("march");
        tm.len = t.len();
        s
    };
    let mut ref_out = vec![RefTriangle::<f32>::default(); TRIANGLES];
    group.bench_function(BenchmarkId::new("march_ref", n), |b| {
        b.iter(|| black_box(reference::march::<f32>(&params, &input, cv_view.mask, &mut ref_out)))
    });

    // Back-projection (per triangle). Nothing is dropped on these inputs, so every iteration
    // back-projects the same triangles.
    let made = ms.stored;
    group.throughput(Throughput::Elements(made as u64));
    group.bench_function(BenchmarkId::new("back_project_fast", made), |b| {
        b.iter(|| black_box(source::back_project(&camera, &mut tm.carve())))
    });
    let bs = source::back_project(&camera, &mut tm.carve());
    assert_eq!(bs.kept, made, "back-projection dropped triangles");
    let rt = ref_tris(&tm.carve().view());
    let mut rt_work = rt.clone();
    group.bench_function(BenchmarkId::new("back_project_ref", made), |b| {
        b.iter(|| {
            rt_work.copy_from_slice(&rt);
            black_box(reference::back_project::<f32>(&camera, &mut rt_work))
        })
    });

    // Emission (per triangle).
    let mut fm = FoamMem::new(FOAM);
    group.bench_function(BenchmarkId::new("emit_fast", made), |b| {
        b.iter(|| {
            let mut pool = fm.pool();
            black_box(source::emit(&params, 30, &tm.carve().view(), &mut pool))
        })
    });
    let zero = RefFoam::<f32> {
        pos: [0.0; 3],
        vel: [0.0; 3],
        life: 0.0,
        age: 0.0,
        kind: FoamKind::Surface,
        id: 0,
    };
    let mut ref_pool = vec![zero; FOAM];
    group.bench_function(BenchmarkId::new("emit_ref", made), |b| {
        b.iter(|| {
            let mut pool = RefPool { particles: &mut ref_pool, len: 0, next_id: 0 };
            black_box(reference::emit::<f32>(&params, 30, &rt, &mut pool))
        })
    });

    // The whole source stage, per node.
    group.throughput(Throughput::Elements(n as u64));
    group.bench_function(BenchmarkId::new("all_fast", n), |b| {
        b.iter(|| {
            let [h, x, y, z] = &mut cv[..] else { unreachable!() };
            let mut out = CurvatureMut {
                curvature: h,
                normal_x: x,
                normal_y: y,
                normal_z: z,
                written: &mut written,
            };
            froth_core::curvature::curvature(&camera, &params, &maps, &mut out).expect("curv");
            source::candidate_mask(&params, &input, &mut cand).expect("mask");
            let mut t = tm.carve();
            source::march(&params, &input, &cand.view(), &mut t).expect("march");
            source::back_project(&camera, &mut t);
            let mut pool = fm.pool();
            black_box(source::emit(&params, 30, &t.view(), &mut pool).expect("emit"))
        })
    });
    group.finish();
}

fn sources(c: &mut Criterion) {
    bench_input(c, "scene", scene_input());
    bench_input(c, "full", full_input());
}

criterion_group!(benches, sources);
criterion_main!(benches);
