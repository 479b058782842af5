//! Project + splat throughput (METHOD §1) on the built-in scene at 1920×1080, h = 2 px
//! (`Scene::default_camera(1920, 1080, 2.0)`, frame 30), for 10⁴, 10⁵ and 10⁶ water particles:
//! the threaded fast path (`ProjectSplat`) on 1 and 2 threads, the single-threaded core
//! (`Workspace::project_and_splat`) and `reference::<f32>` (with its whole-map clear, which is
//! part of a reference frame). Throughput is per particle, so criterion's `thrpt` is
//! particles/s and time/N is ns/particle. Run under default flags and under
//! `RUSTFLAGS="-C target-cpu=x86-64-v3"`; results and commands are in
//! `benches/results/project_splat.md`. Flat sampling, 10 samples, 1 s warm-up and 3 s of
//! measurement per case keep a run of the whole matrix near a minute and a half.

use criterion::{
    BenchmarkId, Criterion, SamplingMode, Throughput, criterion_group, criterion_main,
};
use froth::scene::{Scene, SceneConfig};
use froth::{OwnedWorkspace, ProjectSplat, WaterFrame};
use froth_core::reference::{self, RefMaps, RefProjected};
use froth_core::{Camera, Capacities, Params};
use std::hint::black_box;
use std::time::Duration;

/// Particle counts of the matrix.
const COUNTS: [usize; 3] = [10_000, 100_000, 1_000_000];

fn setup(n: usize) -> (Camera, Params, WaterFrame) {
    let config = SceneConfig { particles: n, ..SceneConfig::default() };
    let params = Params::for_radius(config.particle_radius());
    let scene = Scene::new(config);
    let camera = scene.default_camera(1920, 1080, 2.0).expect("default camera");
    let mut water = WaterFrame::default();
    scene.frame(30, &mut water);
    (camera, params, water)
}

fn project_splat(c: &mut Criterion) {
    let mut g = c.benchmark_group("project_splat");
    g.sample_size(10)
        .sampling_mode(SamplingMode::Flat)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));
    for n in COUNTS {
        let (camera, params, water) = setup(n);
        let view = water.view().expect("consistent columns");
        g.throughput(Throughput::Elements(n as u64));
        let mut owned =
            OwnedWorkspace::for_camera(&camera, Capacities::water_only(n)).expect("layout");
        for threads in [1, 2] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
            let mut driver = ProjectSplat::new();
            g.bench_with_input(BenchmarkId::new(format!("fast_{threads}t"), n), &n, |b, _| {
                b.iter(|| {
                    let mut ws = owned.workspace();
                    black_box(
                        pool.install(|| driver.run(&mut ws, &camera, &params, &view)).expect("run"),
                    )
                })
            });
        }
        g.bench_with_input(BenchmarkId::new("core_1t", n), &n, |b, _| {
            b.iter(|| {
                black_box(
                    owned.workspace().project_and_splat(&camera, &params, &view).expect("run"),
                )
            })
        });
        let grid = camera.grid();
        let mut proj =
            vec![RefProjected::<f32> { xp: 0.0, yp: 0.0, zp: 0.0, rp: 0.0, dv: 0.0, src: 0 }; n];
        let mut maps: Vec<Vec<f32>> = (0..5).map(|_| vec![0.0; grid.nodes()]).collect();
        g.bench_with_input(BenchmarkId::new("reference_f32", n), &n, |b, _| {
            b.iter(|| {
                maps[0].fill(f32::INFINITY);
                for m in &mut maps[1..] {
                    m.fill(0.0);
                }
                let ps =
                    reference::project::<f32>(&camera, &params, &view, &mut proj).expect("project");
                let [depth, accel, vel_x, vel_y, vel_z] = &mut maps[..] else { unreachable!() };
                let mut m = RefMaps { grid, depth, accel, vel_x, vel_y, vel_z };
                black_box(
                    reference::splat(&camera, &params, &proj[..ps.kept], &view, &mut m)
                        .expect("splat"),
                )
            })
        });
    }
    g.finish();
}

criterion_group!(benches, project_splat);
criterion_main!(benches);
