//! Foam dynamics throughput (METHOD §7–9, §9a, §13; issue 4 "Benchmarks") on the built-in
//! scene with 10⁶ water particles (`SceneConfig { particles: 10⁶, ..default }`, frame 30,
//! `Scene::default_camera(1920, 1080, 2.0)`), foam on its surface:
//!
//! - `grid_build`: `NeighborGrid::build` over the 10⁶ water particles (one thread; ns per
//!   water particle).
//! - For 10⁵ and 10⁶ foam particles, the stages of a dynamics frame in the order
//!   `Workspace::dynamics` runs them, each over a rayon pool of 1 or 2 threads, the foam range
//!   cut into chunks of [`CHUNK`] points whose outputs are disjoint slices: `sample`
//!   (velocity, count, weight, vorticity ω and η = ∇|ω|; the angular term is off by
//!   default), `classify`, `advect` (with the curvature force and the position correction),
//!   and `all` (the three back to back, the grid and its water vorticity prebuilt): ns per
//!   foam particle.
//! - `water_vorticity`: |ω_j| at every water particle, which η needs (1 or 2 threads; ns per
//!   water particle).
//! - `water_grid_build`, `grid_sample` and `grid_all`: the same with the grid sampler (the
//!   default, `WaterSampler::Grid`): its build over the 10⁶ water particles (one thread), its
//!   sampling, and sampling + classification + advection back to back (issue 4's target).
//! - `reference_f32`: `reference::sample_water::<f32>` (a brute force over every water
//!   particle, so measured on [`REF_POINTS`] foam points), and `reference::classify::<f32>` +
//!   `reference::advect::<f32>` over all the foam (one thread).
//!
//! Foam: 90 % at random (x, z) of the slab on the highest water particle of its 2r × 2r
//! column (the free surface), 10 % at splash particles, kinds and velocities warmed by one
//! frame of the pipeline; every timed iteration starts from that state (criterion's batched
//! setup restores it, untimed). Run under default flags and under
//! `RUSTFLAGS="-C target-cpu=x86-64-v3"`; results in `benches/results/dynamics.md`.

use criterion::{
    BatchSize, BenchmarkId, Criterion, SamplingMode, Throughput, criterion_group, criterion_main,
};
use froth::scene::{Scene, SceneConfig};
use froth::{OwnedWorkspace, WaterFrame};
use froth_core::advect::{AdvectInput, SurfaceShape};
use froth_core::classify::ClassifyInput;
use froth_core::neighbors::{
    GridLayout, NeighborBuffers, NeighborGrid, NeighborParams, SampleStats, SamplesMut,
};
use froth_core::water_grid::{WaterGrid, WaterGridBuffers, WaterGridLayout, WaterGridParams};
use froth_core::{
    Camera, Capacities, CurvatureMut, FoamColumns, FoamKind, Maps, Params, ScreenGrid, WaterView,
    reference,
};
use rayon::prelude::*;
use std::hint::black_box;
use std::time::Duration;

/// Water particles.
const WATER: usize = 1_000_000;
/// Foam counts of the matrix.
const FOAM: [usize; 2] = [100_000, 1_000_000];
/// Foam points per parallel job.
const CHUNK: usize = 8192;
/// Foam points of the brute-force reference sampling.
const REF_POINTS: usize = 16;
/// Frame of the scene and of the advection.
const FRAME: u32 = 30;

/// Owned screen maps and the curvature stage's output over them.
struct Screen {
    grid: ScreenGrid,
    depth: Vec<f32>,
    accel: Vec<f32>,
    vel: [Vec<f32>; 3],
    tiles: Vec<u64>,
    curvature: Vec<f32>,
    normal: [Vec<f32>; 3],
}

impl Screen {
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
    fn shape(&self) -> SurfaceShape<'_> {
        SurfaceShape {
            curvature: &self.curvature,
            normal: [&self.normal[0], &self.normal[1], &self.normal[2]],
        }
    }
}

/// Owned foam columns: x y z vx vy vz life age, kind, id.
#[derive(Clone)]
struct Foam {
    f: [Vec<f32>; 8],
    kind: Vec<u8>,
    id: Vec<u32>,
}

impl Foam {
    fn len(&self) -> usize {
        self.id.len()
    }
    fn pos(&self) -> [&[f32]; 3] {
        [&self.f[0], &self.f[1], &self.f[2]]
    }
    /// The columns cut into chunks of [`CHUNK`].
    fn chunks(&mut self) -> Vec<FoamColumns<'_>> {
        let [x, y, z, vx, vy, vz, life, age] = &mut self.f;
        let mut f = [x, y, z, vx, vy, vz, life, age].map(|c| c.chunks_mut(CHUNK));
        let mut kind = self.kind.chunks_mut(CHUNK);
        let mut out = Vec::new();
        for id in self.id.chunks_mut(CHUNK) {
            let [x, y, z, vx, vy, vz, life, age] = f.each_mut().map(|c| c.next().expect("chunk"));
            let kind = kind.next().expect("chunk");
            out.push(FoamColumns { x, y, z, vx, vy, vz, life, age, kind, id });
        }
        out
    }
}

/// Per-foam-particle outputs of the neighbour stage.
struct Samples {
    vel: [Vec<f32>; 3],
    count: Vec<u32>,
    weight: Vec<f32>,
    vort: [Vec<f32>; 3],
    eta: [Vec<f32>; 3],
}

impl Samples {
    fn new(n: usize) -> Self {
        let z3 = || [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
        Self { vel: z3(), count: vec![0; n], weight: vec![0.0; n], vort: z3(), eta: z3() }
    }
}

/// Everything a dynamics frame reads.
struct Setup {
    camera: Camera,
    params: Params,
    water: WaterFrame,
    screen: Screen,
    u: f32,
    dt: f32,
}

fn setup() -> Setup {
    let config = SceneConfig { particles: WATER, ..SceneConfig::default() };
    let dt = config.frame_dt;
    let params = Params::for_radius(config.particle_radius());
    let scene = Scene::new(config);
    let camera = scene.default_camera(1920, 1080, 2.0).expect("default camera");
    let mut water = WaterFrame::default();
    scene.frame(FRAME, &mut water);
    let view = water.view().expect("consistent columns");
    let mut owned =
        OwnedWorkspace::for_camera(&camera, Capacities::water_only(WATER)).expect("layout");
    let mut ws = owned.workspace();
    ws.project_and_splat(&camera, &params, &view).expect("project and splat");
    let m = ws.maps();
    let g = m.grid;
    let mut screen = Screen {
        grid: g,
        depth: m.depth.to_vec(),
        accel: m.accel.to_vec(),
        vel: [m.vel_x.to_vec(), m.vel_y.to_vec(), m.vel_z.to_vec()],
        tiles: m.tiles.to_vec(),
        curvature: vec![0.0; g.nodes()],
        normal: [vec![0.0; g.nodes()], vec![0.0; g.nodes()], vec![0.0; g.nodes()]],
    };
    let maps = screen.maps();
    let (mut h, mut nrm, mut written) = (
        vec![0.0; g.nodes()],
        [vec![0.0; g.nodes()], vec![0.0; g.nodes()], vec![0.0; g.nodes()]],
        vec![0u64; g.tile_words()],
    );
    {
        let [nx, ny, nz] = &mut nrm;
        let mut out = CurvatureMut {
            curvature: &mut h,
            normal_x: nx,
            normal_y: ny,
            normal_z: nz,
            written: &mut written,
        };
        froth_core::curvature::curvature(&camera, &params, &maps, &mut out).expect("curvature");
    }
    screen.curvature = h;
    screen.normal = nrm;
    let u = froth_core::classify::speed_scale(&params, &view);
    Setup { camera, params, water, screen, u, dt }
}

/// SplitMix64: the bench's own deterministic numbers.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

fn unit(k: u64) -> f32 {
    (mix(k) >> 40) as f32 / (1u64 << 24) as f32
}

/// `n` foam particles on the water (see the module docs), kinds and velocities not warmed.
fn foam_on_surface(s: &Setup, n: usize) -> Foam {
    let w = &s.water;
    let pops = SceneConfig { particles: WATER, ..SceneConfig::default() }.populations();
    let cell = 2.0 * s.params.particle_radius;
    let slab = pops.water.clone();
    let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
    for i in slab.clone() {
        for (a, c) in [w.x[i], w.z[i]].into_iter().enumerate() {
            lo[a] = lo[a].min(c);
            hi[a] = hi[a].max(c);
        }
    }
    let dims = [0, 1].map(|a| ((hi[a] - lo[a]) / cell) as usize + 1);
    let col = |x: f32, z: f32| {
        let i = (((x - lo[0]) / cell) as usize).min(dims[0] - 1);
        let k = (((z - lo[1]) / cell) as usize).min(dims[1] - 1);
        k * dims[0] + i
    };
    let mut top = vec![f32::NEG_INFINITY; dims[0] * dims[1]];
    for i in slab.clone() {
        let c = col(w.x[i], w.z[i]);
        top[c] = top[c].max(w.y[i]);
    }
    let mut f: [Vec<f32>; 8] = Default::default();
    for i in 0..n as u64 {
        let (x, y, z) = if i % 10 == 9 && !pops.splash.is_empty() {
            let j = pops.splash.start + (mix(i) % pops.splash.len() as u64) as usize;
            (w.x[j], w.y[j], w.z[j])
        } else {
            let j = slab.start + (mix(i) % slab.len() as u64) as usize;
            let x = w.x[j] + (unit(3 * i) - 0.5) * cell;
            let z = w.z[j] + (unit(3 * i + 1) - 0.5) * cell;
            (x, top[col(x, z)] + (unit(3 * i + 2) - 0.5) * cell, z)
        };
        for (c, v) in f.iter_mut().zip([x, y, z, 0.0, 0.0, 0.0, 5.0, 0.0]) {
            c.push(v);
        }
    }
    Foam { f, kind: vec![FoamKind::Surface as u8; n], id: (0..n as u32).collect() }
}

/// `foam` reordered by the grid cell of its position (what a driver that sorts its pool by
/// cell now and then would give the sampler: neighbouring queries share cache lines).
fn sorted_by_cell(grid: &NeighborGrid, foam: &Foam) -> Foam {
    let cell = |i: usize| grid.geometry.cell_of::<f64>([foam.f[0][i], foam.f[1][i], foam.f[2][i]]);
    let mut order: Vec<usize> = (0..foam.len()).collect();
    order.sort_by_key(|&i| cell(i));
    let f = foam.f.each_ref().map(|c| order.iter().map(|&i| c[i]).collect());
    let kind = order.iter().map(|&i| foam.kind[i]).collect();
    Foam { f, kind, id: (0..foam.len() as u32).collect() }
}

/// The neighbour parameters and grid buffers for the scene's water.
struct GridMem {
    np: NeighborParams,
    layout: GridLayout,
    u: Vec<u32>,
    f: Vec<f32>,
}

impl GridMem {
    fn new(params: &Params) -> Self {
        let np = NeighborParams::from_params(params, (2 * WATER).clamp(4096, 1 << 21) as u32);
        let layout = GridLayout::new(WATER, np.max_cells);
        Self { np, layout, u: vec![0; layout.u32s()], f: vec![0.0; layout.f32s()] }
    }
    fn build<'a>(&'a mut self, water: &WaterView) -> NeighborGrid<'a> {
        let bufs = NeighborBuffers::carve(self.layout, &mut self.u, &mut self.f).expect("buffers");
        NeighborGrid::build(&self.np, water, bufs).expect("grid").0
    }
}

/// |ω_j| of every water particle of `grid` into `omega` (len + PAD entries), in parallel.
fn water_vorticity(grid: &NeighborGrid, omega: &mut [f32]) -> SampleStats {
    let n = grid.len();
    omega[n..].fill(0.0);
    omega[..n]
        .par_chunks_mut(CHUNK)
        .enumerate()
        .map(|(k, out)| grid.water_vorticity(k * CHUNK, out, None).expect("water vorticity"))
        .reduce(SampleStats::default, SampleStats::merge)
}

/// The range `r` of three columns.
fn cut<'a>(c: &'a [Vec<f32>; 3], r: &std::ops::Range<usize>) -> [&'a [f32]; 3] {
    c.each_ref().map(|c| &c[r.clone()])
}

/// Index ranges of the chunks of `n` points.
fn ranges(n: usize) -> Vec<std::ops::Range<usize>> {
    (0..n).step_by(CHUNK).map(|a| a..(a + CHUNK).min(n)).collect()
}

/// A water sampler: the particle grid's or the node grid's `sample`.
trait Sampler: Sync {
    fn sample(&self, pos: [&[f32]; 3], out: &mut SamplesMut) -> froth_core::Result<SampleStats>;
}

impl Sampler for NeighborGrid<'_> {
    fn sample(&self, pos: [&[f32]; 3], out: &mut SamplesMut) -> froth_core::Result<SampleStats> {
        NeighborGrid::sample(self, pos, out)
    }
}

impl Sampler for WaterGrid<'_> {
    fn sample(&self, pos: [&[f32]; 3], out: &mut SamplesMut) -> froth_core::Result<SampleStats> {
        WaterGrid::sample(self, pos, out)
    }
}

fn sample(grid: &impl Sampler, pos: [&[f32]; 3], out: &mut Samples) -> SampleStats {
    let Samples { vel, count, weight, vort, eta } = out;
    let mut v = vel.each_mut().map(|c| c.chunks_mut(CHUNK));
    let mut w = vort.each_mut().map(|c| c.chunks_mut(CHUNK));
    let mut e = eta.each_mut().map(|c| c.chunks_mut(CHUNK));
    let (mut c, mut wt) = (count.chunks_mut(CHUNK), weight.chunks_mut(CHUNK));
    let jobs: Vec<_> = ranges(pos[0].len())
        .into_iter()
        .map(|r| {
            let vel = v.each_mut().map(|c| c.next().expect("chunk"));
            let vorticity = Some(w.each_mut().map(|c| c.next().expect("chunk")));
            let eta = Some(e.each_mut().map(|c| c.next().expect("chunk")));
            let (count, weight) = (c.next().expect("chunk"), wt.next().expect("chunk"));
            (r, SamplesMut { vel, count, weight, vorticity, eta, angular: None })
        })
        .collect();
    jobs.into_par_iter()
        .map(|(r, mut out)| {
            let p = pos.map(|c| &c[r.clone()]);
            grid.sample(p, &mut out).expect("sample")
        })
        .reduce(SampleStats::default, SampleStats::merge)
}

fn classify(s: &Setup, foam: &mut Foam, out: &Samples) -> usize {
    let jobs: Vec<_> = ranges(foam.len()).into_iter().zip(foam.chunks()).collect();
    jobs.into_par_iter()
        .map(|(r, cols)| {
            let input = ClassifyInput {
                water_vel: cut(&out.vel, &r),
                neighbors: &out.count[r.clone()],
                foam_vel: [&*cols.vx, &*cols.vy, &*cols.vz],
            };
            let st = froth_core::classify::classify(&s.params, s.u, &input, cols.kind)
                .expect("classify");
            st.by_kind[FoamKind::Wave as usize]
        })
        .sum()
}

fn advect(s: &Setup, foam: &mut Foam, out: &Samples) -> usize {
    let maps = s.screen.maps();
    let shape = s.screen.shape();
    let jobs: Vec<_> = ranges(foam.len()).into_iter().zip(foam.chunks()).collect();
    jobs.into_par_iter()
        .map(|(r, mut cols)| {
            let input = AdvectInput {
                water_vel: cut(&out.vel, &r),
                vorticity: Some(cut(&out.vort, &r)),
                vorticity_gradient: Some(cut(&out.eta, &r)),
                angular_velocity: None,
                maps,
                shape: Some(shape),
            };
            let st = froth_core::advect::advect(
                &s.camera,
                &s.params,
                s.u,
                FRAME as u64,
                s.dt,
                &input,
                &mut cols,
            )
            .expect("advect");
            st.corrected
        })
        .sum()
}

/// Foam given the water's velocity and its kinds (hysteresis) warmed by one frame.
fn warm(s: &Setup, grid: &impl Sampler, foam: &mut Foam, out: &mut Samples) {
    sample(grid, foam.pos(), out);
    for a in 0..3 {
        foam.f[3 + a].copy_from_slice(&out.vel[a]);
    }
    classify(s, foam, out);
    frame(s, grid, &mut foam.clone(), out);
}

/// One frame of the three stages (the grid and its water vorticity prebuilt).
fn frame(s: &Setup, grid: &impl Sampler, foam: &mut Foam, out: &mut Samples) {
    sample(grid, foam.pos(), out);
    classify(s, foam, out);
    advect(s, foam, out);
}

fn dynamics(c: &mut Criterion) {
    let s = setup();
    let view = s.water.view().expect("consistent columns");
    let mut mem = GridMem::new(&s.params);
    let mut g = c.benchmark_group("dynamics");
    g.sample_size(10)
        .sampling_mode(SamplingMode::Flat)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));

    g.throughput(Throughput::Elements(WATER as u64));
    g.bench_function(BenchmarkId::new("grid_build", WATER), |b| {
        b.iter(|| black_box(mem.build(&view).len()))
    });

    let mut omega = vec![0.0; mem.layout.vorticity_len()];
    let grid = mem.build(&view);
    let pools: Vec<_> = [1, 2]
        .map(|t| rayon::ThreadPoolBuilder::new().num_threads(t).build().expect("pool"))
        .into();
    for (t, pool) in pools.iter().enumerate() {
        g.bench_function(BenchmarkId::new(format!("water_vorticity_{}t", t + 1), WATER), |b| {
            b.iter(|| pool.install(|| black_box(water_vorticity(&grid, &mut omega))))
        });
    }
    let grid = grid.with_water_vorticity(&omega).expect("finite vorticity");
    for (n, order) in FOAM.into_iter().flat_map(|n| [(n, "random"), (n, "sorted")]) {
        let mut foam = foam_on_surface(&s, n);
        if order == "sorted" {
            foam = sorted_by_cell(&grid, &foam);
        }
        let id = |stage: &str, t: usize| BenchmarkId::new(format!("{stage}_{t}t_{order}"), n);
        let mut out = Samples::new(n);
        pools[1].install(|| warm(&s, &grid, &mut foam, &mut out));
        let waves = foam.kind.iter().filter(|&&k| k == FoamKind::Wave as u8).count();
        let spray = foam.kind.iter().filter(|&&k| k == FoamKind::Spray as u8).count();
        eprintln!("foam {n} {order}: {waves} wave, {spray} spray, {} surface", n - waves - spray);
        g.throughput(Throughput::Elements(n as u64));
        for (t, pool) in pools.iter().enumerate() {
            let t = t + 1;
            g.bench_function(id("sample", t), |b| {
                b.iter(|| pool.install(|| black_box(sample(&grid, foam.pos(), &mut out))))
            });
            // Classification reads only its particle's columns, so the order does not matter
            // to it; advection also reads the screen maps at each particle, so it is run in
            // both orders.
            if order == "random" {
                g.bench_function(id("classify", t), |b| {
                    b.iter_batched_ref(
                        || foam.clone(),
                        |f| pool.install(|| black_box(classify(&s, f, &out))),
                        BatchSize::LargeInput,
                    )
                });
            }
            g.bench_function(id("advect", t), |b| {
                b.iter_batched_ref(
                    || foam.clone(),
                    |f| pool.install(|| black_box(advect(&s, f, &out))),
                    BatchSize::LargeInput,
                )
            });
            g.bench_function(id("all", t), |b| {
                b.iter_batched_ref(
                    || foam.clone(),
                    |f| pool.install(|| frame(&s, &grid, f, &mut out)),
                    BatchSize::LargeInput,
                )
            });
        }
        if order == "sorted" {
            continue;
        }
        g.bench_function(BenchmarkId::new("reference_f32_classify_advect", n), |b| {
            b.iter_batched_ref(
                || foam.clone(),
                |f| {
                    let mut cols = f.chunks();
                    let mut k = 0;
                    for (r, cols) in ranges(n).into_iter().zip(cols.iter_mut()) {
                        let input = ClassifyInput {
                            water_vel: cut(&out.vel, &r),
                            neighbors: &out.count[r.clone()],
                            foam_vel: [&*cols.vx, &*cols.vy, &*cols.vz],
                        };
                        reference::classify::<f32>(&s.params, s.u, &input, cols.kind)
                            .expect("classify");
                        let input = AdvectInput {
                            water_vel: cut(&out.vel, &r),
                            vorticity: Some(cut(&out.vort, &r)),
                            vorticity_gradient: Some(cut(&out.eta, &r)),
                            angular_velocity: None,
                            maps: s.screen.maps(),
                            shape: Some(s.screen.shape()),
                        };
                        let st = reference::advect::<f32>(
                            &s.camera,
                            &s.params,
                            s.u,
                            FRAME as u64,
                            s.dt,
                            &input,
                            cols,
                        )
                        .expect("advect");
                        k += st.corrected;
                    }
                    black_box(k)
                },
                BatchSize::LargeInput,
            )
        });
    }
    // The grid sampler (`WaterSampler::Grid`): its build on one thread, its sampling, and the
    // three stages over it.
    let wp = WaterGridParams::from_params(&s.params, WaterGridLayout::default_nodes(WATER));
    let wl = WaterGridLayout::new(WATER, wp.max_nodes);
    let (mut wu, mut wf) = (vec![0u32; wl.u32s()], vec![0f32; wl.f32s()]);
    g.throughput(Throughput::Elements(WATER as u64));
    for (name, vorticity) in [("water_grid_build", false), ("water_grid_build_vorticity", true)] {
        g.bench_function(BenchmarkId::new(name, WATER), |b| {
            b.iter(|| {
                let bufs = WaterGridBuffers::carve(wl, &mut wu, &mut wf).expect("buffers");
                black_box(WaterGrid::build(&wp, &view, bufs, vorticity).expect("grid").1)
            })
        });
    }
    let bufs = WaterGridBuffers::carve(wl, &mut wu, &mut wf).expect("buffers");
    let (wgrid, wstats) = WaterGrid::build(&wp, &view, bufs, true).expect("grid");
    eprintln!("water grid: {wstats:?}");
    for (n, order) in FOAM.into_iter().flat_map(|n| [(n, "random"), (n, "sorted")]) {
        let mut foam = foam_on_surface(&s, n);
        if order == "sorted" {
            foam = sorted_by_cell(&grid, &foam);
        }
        let mut out = Samples::new(n);
        pools[1].install(|| warm(&s, &wgrid, &mut foam, &mut out));
        g.throughput(Throughput::Elements(n as u64));
        for (t, pool) in pools.iter().enumerate() {
            let id = BenchmarkId::new(format!("grid_sample_{}t_{order}", t + 1), n);
            g.bench_function(id, |b| {
                b.iter(|| pool.install(|| black_box(sample(&wgrid, foam.pos(), &mut out))))
            });
            let id = BenchmarkId::new(format!("grid_all_{}t_{order}", t + 1), n);
            g.bench_function(id, |b| {
                b.iter_batched_ref(
                    || foam.clone(),
                    |f| pool.install(|| frame(&s, &wgrid, f, &mut out)),
                    BatchSize::LargeInput,
                )
            });
        }
    }
    // Brute-force reference sampling: O(water) per point, so a few points stand for all.
    let foam = foam_on_surface(&s, REF_POINTS);
    g.throughput(Throughput::Elements(REF_POINTS as u64));
    g.bench_function(BenchmarkId::new("reference_f32_sample", REF_POINTS), |b| {
        b.iter(|| {
            let mut acc = 0.0f32;
            for i in 0..REF_POINTS {
                let p = [foam.f[0][i], foam.f[1][i], foam.f[2][i]];
                acc += reference::sample_water::<f32>(&mem.np, &view, p).weight;
            }
            black_box(acc)
        })
    });
    g.finish();
}

criterion_group!(benches, dynamics);
criterion_main!(benches);
