//! Run time against error (issue 7): sweeps the knobs that trade speed for accuracy on the
//! built-in scene and on the dam break of `../shared/data/dambreak` (skipped with a line when
//! absent), and writes a CSV, a Markdown report and SVG plots into `--out`.
//!
//! Knobs, one at a time around the default (h = 2 px, the base screen, fast path, 1 sub-step,
//! 2 threads): node spacing h; screen size; fast path vs `reference::<f32>` vs
//! `reference::<f64>` (projection, splat and the source stages: the stages with a reference
//! driver here); density removal (METHOD §10) off or ρ_max, removed foam deleted at once
//! instead of faded out over T_out (METHOD §11), and the other removal rule (`Random` or
//! `RandomNewFirst`); advection sub-steps (the pipeline has none: a frame of k sub-steps calls
//! `step` k times with Δt/k on the same water, the sources only in the first); threads. The build is the one this binary was compiled in
//! (`build_name()`); CSVs of several builds concatenate (same header, a `build` column).
//!
//! Errors are against the most accurate setting, `reference::<f64>` at h = 1 on the same screen:
//! depth-map RMS and max over nodes covered in both (a coarse node (i, j) is compared with the
//! h = 1 node (i·h, j·h), the same pixel), candidate-mask IoU at those nodes, and the relative
//! error of the foam count the sources request (eq. 9, before pool thinning), summed over the
//! measured frames. The reference has no driver for the foam dynamics, so the two errors that
//! need foam are measured against fast-path yardsticks: the foam-picture PSNR (METHOD §10
//! step 6, `froth::render` foam-only pictures of the last frame) against the fast path at
//! h = 1 with the most sub-steps, and the foam drift, the mean distance between same-id foam
//! at the end of the run, against the fast path with the most sub-steps at the default h and
//! screen (ids are emission order, so only settings with the same emission and no pool
//! thinning are comparable). Times are the median and min–max over the measured frames of
//! one run per point, after the warm-up frames in which the foam builds up.
//!
//! `cargo run --release -p froth-benches --bin tradeoff -- --out DIR [--quick | --full]`

use clap::Parser;
use froth::picture::{Image, psnr};
use froth::render::{RenderOptions, foam_picture};
use froth::scene::{Scene, SceneConfig};
use froth::{FoamSim, WaterFrame};
use froth_benches::plot::{self, Series, TradePoint};
use froth_benches::stats::{Spread, log_log_slope, pareto_front, triad_gb_per_s};
use froth_benches::{build_name, dambreak};
use froth_core::reference::RefTriangle;
use froth_core::reference::{self, RefCurvatureMut, RefFoam, RefMaps, RefPool, RefProjected};
use froth_core::source::SourceInput;
use froth_core::{
    Camera, Capacities, DensityRemoval, FoamKind, Maps, Params, Real, ScreenGrid, Stages, TILE,
    Timed, WaterSampler,
};
use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Parser)]
struct Args {
    /// Folder for the CSVs, the report and the plots (created).
    #[arg(long)]
    out: PathBuf,
    /// The small sweep (under 2 minutes on 2 cores), as CI runs it.
    #[arg(long, conflicts_with = "full")]
    quick: bool,
    /// The default sweep plus 10⁷ water particles in the scaling run.
    #[arg(long)]
    full: bool,
}

/// What a run sweeps.
struct Plan {
    /// Water particles of the built-in scene.
    scene_particles: usize,
    /// The default screen (errors are measured on it).
    base: (u32, u32),
    /// Frames before measuring (the foam builds up), measured frames.
    warm_up: u32,
    measured: u32,
    /// Dam-break frames used (first ≥ 2, last ≤ 50) and how many of them warm up.
    dambreak: (u32, u32),
    dambreak_warm_up: u32,
    spacings: Vec<f32>,
    screens: Vec<(u32, u32)>,
    substeps: Vec<u32>,
    densities: Vec<Option<f32>>,
    /// Water counts of the scaling run, its warm-up and measured frames.
    water_counts: Vec<usize>,
    scaling_frames: (u32, u32),
    /// Bytes of each of the triad's three arrays.
    triad_bytes: usize,
    foam_capacity: usize,
}

impl Plan {
    fn new(a: &Args) -> Self {
        let screens = vec![(1280, 720), (1920, 1080), (2560, 1440), (3840, 2160)];
        if a.quick {
            return Self {
                scene_particles: 30_000,
                base: (1280, 720),
                warm_up: 2,
                measured: 2,
                dambreak: (16, 20),
                dambreak_warm_up: 2,
                spacings: vec![1.0, 2.0, 4.0, 8.0],
                screens: screens[..2].to_vec(),
                substeps: vec![1, 2],
                densities: vec![None, Some(1.0)],
                water_counts: vec![10_000, 30_000, 100_000],
                scaling_frames: (2, 2),
                triad_bytes: 64 << 20,
                foam_capacity: 1 << 20,
            };
        }
        let mut water_counts = vec![10_000, 30_000, 100_000, 300_000, 1_000_000, 3_000_000];
        if a.full {
            water_counts.push(10_000_000);
        }
        Self {
            scene_particles: 200_000,
            base: (1920, 1080),
            warm_up: 4,
            measured: 3,
            dambreak: (16, 30),
            dambreak_warm_up: 5,
            spacings: vec![1.0, 2.0, 4.0, 8.0],
            screens,
            substeps: vec![1, 2, 4],
            densities: vec![None, Some(8.0), Some(4.0), Some(2.0), Some(1.0)],
            water_counts,
            scaling_frames: (2, 2),
            triad_bytes: 256 << 20,
            foam_capacity: 1 << 22,
        }
    }
}

/// The implementation a point runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Engine {
    /// The f32x8 pipeline through `FoamSim` (every stage).
    Fast,
    /// `reference::<f32>` projection, splat and sources.
    Ref32,
    /// `reference::<f64>` projection, splat and sources.
    Ref64,
}

impl Engine {
    fn name(self) -> &'static str {
        ["fast", "ref_f32", "ref_f64"][self as usize]
    }
}

/// The knob a point moves away from the default.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Knob {
    Default,
    Spacing,
    Screen,
    Path,
    Density,
    SubSteps,
    Threads,
    Sampler,
}

impl Knob {
    fn name(self) -> &'static str {
        ["default", "spacing", "screen", "path", "density", "substeps", "threads", "sampler"]
            [self as usize]
    }
}

/// One point of the sweep.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Setting {
    knob: Knob,
    spacing: f32,
    screen: (u32, u32),
    path: Engine,
    /// ρ_max with the density stage on, or `None` for off.
    density: Option<f32>,
    /// Removed foam fades out over T_out (METHOD §11, the default) instead of being deleted.
    removal_fade: bool,
    /// The removal rule with the density stage on.
    removal: DensityRemoval,
    substeps: u32,
    threads: usize,
    sampler: WaterSampler,
}

impl Setting {
    /// The knob's value as text (with h when a yardstick moves it too).
    fn value(&self) -> String {
        let h = if self.spacing != 2.0 && !matches!(self.knob, Knob::Spacing | Knob::Path) {
            format!(" h={}", self.spacing)
        } else {
            String::new()
        };
        let v = match self.knob {
            Knob::Default => "-".into(),
            Knob::Spacing => format!("h={}", self.spacing),
            Knob::Screen => format!("{}x{}", self.screen.0, self.screen.1),
            Knob::Path => format!("{} h={}", self.path.name(), self.spacing),
            Knob::Density => match self.density {
                None => "off".into(),
                Some(r) => {
                    let rule = match self.removal {
                        _ if self.removal == Params::default().density_removal => "",
                        DensityRemoval::RandomNewFirst => " new_first",
                        _ => " random",
                    };
                    let delete = if self.removal_fade { "" } else { " delete" };
                    format!("rho_max={r}{rule}{delete}")
                }
            },
            Knob::SubSteps => format!("k={}", self.substeps),
            Knob::Threads => format!("{}t", self.threads),
            Knob::Sampler => match self.sampler {
                WaterSampler::Particles => "particles".into(),
                WaterSampler::Grid => "grid".into(),
            },
        };
        v + &h
    }

    fn label(&self) -> String {
        match self.knob {
            Knob::Default => "default".into(),
            _ => self.value(),
        }
    }
}

/// A water sequence with its camera, parameters and frame step.
struct Input {
    name: &'static str,
    frames: Vec<WaterFrame>,
    warm_up: usize,
    params: Params,
    dt: f32,
    camera: Box<dyn Fn(u32, u32, f32) -> froth::Result<Camera>>,
}

/// The errors of a point against the most accurate setting; `None` where not comparable.
#[derive(Clone, Copy, Debug, Default)]
struct Errors {
    depth_rms: Option<f64>,
    depth_max: Option<f64>,
    mask_iou: Option<f64>,
    emitted_rel: Option<f64>,
    psnr_db: Option<f64>,
    drift_m: Option<f64>,
}

/// An error metric of the report: its name, how to read it off [`Errors`] as a
/// smaller-is-better number, and the axis text.
struct Metric {
    name: &'static str,
    axis: &'static str,
    get: fn(&Errors) -> Option<f64>,
}

const METRICS: [Metric; 6] = [
    Metric { name: "depth_rms", axis: "depth-map RMS error (z')", get: |e| e.depth_rms },
    Metric { name: "depth_max", axis: "depth-map max error (z')", get: |e| e.depth_max },
    Metric {
        name: "mask_iou",
        axis: "1 - candidate-mask IoU",
        get: |e| e.mask_iou.map(|v| 1.0 - v),
    },
    Metric { name: "emitted", axis: "emitted-count relative error", get: |e| e.emitted_rel },
    Metric {
        name: "psnr",
        axis: "foam picture 10^(-PSNR/10)",
        get: |e| e.psnr_db.map(|p| 10f64.powf(-p / 10.0)),
    },
    Metric { name: "drift", axis: "foam drift after the run (m)", get: |e| e.drift_m },
];

/// One measured frame of the most accurate setting.
struct TruthFrame {
    depth: Vec<f64>,
    mask: Vec<u8>,
    requested: u64,
}

/// The most accurate setting's maps, per measured frame, on an h = 1 grid `nx` nodes wide.
struct Truth {
    nx: usize,
    screen: (u32, u32),
    frames: Vec<TruthFrame>,
}

/// Running sums of the map errors of a point.
#[derive(Default)]
struct ErrAcc {
    sq: f64,
    covered: u64,
    max: f64,
    inter: u64,
    union: u64,
    requested: u64,
    requested_truth: u64,
    frames: u64,
}

impl ErrAcc {
    /// Adds one frame: `depth(n)` and `mask[n]` at every node of `grid`, compared with the
    /// truth node at the same pixel.
    fn add(
        &mut self,
        truth: &Truth,
        t: &TruthFrame,
        grid: ScreenGrid,
        depth: impl Fn(usize) -> f64,
        mask: &[u8],
        requested: u64,
    ) {
        let h = grid.spacing as usize;
        for j in 0..grid.ny {
            for i in 0..grid.nx {
                let (n, m) = (j * grid.nx + i, j * h * truth.nx + i * h);
                let (z, zt) = (depth(n), t.depth[m]);
                if z.is_finite() && zt.is_finite() {
                    let d = (z - zt).abs();
                    self.sq += d * d;
                    self.covered += 1;
                    self.max = self.max.max(d);
                }
                let (a, b) = (mask[n] != 0, t.mask[m] != 0);
                self.inter += (a && b) as u64;
                self.union += (a || b) as u64;
            }
        }
        self.requested += requested;
        self.requested_truth += t.requested;
        self.frames += 1;
    }

    fn errors(&self) -> Errors {
        if self.frames == 0 {
            return Errors::default();
        }
        let rel = |a: u64, b: u64| {
            if b == 0 { (a != 0) as u8 as f64 } else { (a as f64 - b as f64).abs() / b as f64 }
        };
        Errors {
            depth_rms: (self.covered > 0).then(|| (self.sq / self.covered as f64).sqrt()),
            depth_max: Some(self.max),
            mask_iou: Some(if self.union == 0 {
                1.0
            } else {
                self.inter as f64 / self.union as f64
            }),
            emitted_rel: Some(rel(self.requested, self.requested_truth)),
            ..Errors::default()
        }
    }
}

/// What a point measured.
struct Point {
    input: &'static str,
    setting: Setting,
    water: usize,
    frames: usize,
    frame_ms: Spread,
    stage_ms: [Spread; Timed::COUNT],
    /// Which stages the frame time covers.
    timed: &'static str,
    peak_foam: usize,
    workspace_bytes: usize,
    dropped: usize,
    errors: Errors,
}

fn ms(ns: u64) -> f64 {
    ns as f64 * 1e-6
}

fn spreads(v: &[Vec<f64>]) -> [Spread; Timed::COUNT] {
    core::array::from_fn(|k| Spread::of(&v[k]))
}

/// Foam positions by id at the end of a fast run.
type Positions = HashMap<u32, [f32; 3]>;

/// What a fast run leaves for the errors that need a second run: the final foam positions by
/// id and the foam-only picture of the last frame.
struct FastEnd {
    positions: Positions,
    picture: Image,
}

/// Runs `s` on the fast path over every frame of `input`; compares the measured frames with
/// `truth` when it has the same screen.
fn run_fast(
    input: &Input,
    s: &Setting,
    truth: Option<&Truth>,
    foam_capacity: usize,
) -> froth::Result<(Point, FastEnd)> {
    let camera = (input.camera)(s.screen.0, s.screen.1, s.spacing)?;
    let water = input.frames.iter().map(WaterFrame::len).max().unwrap_or(0);
    let mut params = Params { water_sampler: s.sampler, ..input.params };
    let stages = match s.density {
        Some(rho) => {
            params.density_max = rho;
            params.removal_fade = s.removal_fade;
            params.density_removal = s.removal;
            Stages::ALL
        }
        None => Stages::ALL.without(Stages::DENSITY),
    };
    let caps = Capacities { water, triangles: TRIANGLES, foam: foam_capacity };
    let mut sim = FoamSim::new(camera, params, caps, s.threads)?;
    let truth = truth.filter(|t| t.screen == s.screen);
    let dt = input.dt / s.substeps as f32;
    let mut acc = ErrAcc::default();
    let (mut frame_ms, mut stage_ms) = (Vec::new(), vec![Vec::new(); Timed::COUNT]);
    let (mut peak, mut dropped) = (0, 0);
    for (f, w) in input.frames.iter().enumerate() {
        let view = w.view()?;
        let mut times = [0u64; Timed::COUNT];
        for sub in 0..s.substeps {
            // Sub-step 0 has the frame's own number (so its emission equals the one-step
            // run's); later sub-steps get distinct numbers for their advection noise.
            let number = (f as u64 + 1) | (u64::from(sub) << 40);
            let here = if sub == 0 { stages } else { stages.without(Stages::SOURCES) };
            let p = sim.pipeline_mut();
            *p = p.with_stages(here).with_frame(number);
            let st = sim.step(&view, dt)?;
            for (t, x) in times.iter_mut().zip(st.times_ns) {
                *t += x;
            }
            peak = peak.max(st.foam_after());
            dropped += st.dropped();
            if let (0, Some(t), true) = (sub, truth, f >= input.warm_up) {
                let ws = sim.workspace();
                let maps = ws.maps();
                let requested = st.sources.map_or(0, |x| x.emit.requested) as u64;
                let tf = &t.frames[f - input.warm_up];
                acc.add(
                    t,
                    tf,
                    maps.grid,
                    |n| f64::from(maps.depth[n]),
                    ws.candidates().mask,
                    requested,
                );
            }
        }
        if f >= input.warm_up {
            frame_ms.push(ms(times.iter().sum()));
            for (k, &t) in times.iter().enumerate() {
                stage_ms[k].push(ms(t));
            }
        }
    }
    let params = *sim.pipeline().params();
    let ws = sim.workspace();
    let foam = ws.foam();
    let positions =
        (0..foam.len()).map(|i| (foam.id[i], [foam.x[i], foam.y[i], foam.z[i]])).collect();
    let picture = foam_picture(&camera, &params, &ws.maps(), &foam, &RenderOptions::foam_only())?;
    let point = Point {
        input: input.name,
        setting: *s,
        water,
        frames: frame_ms.len(),
        frame_ms: Spread::of(&frame_ms),
        stage_ms: spreads(&stage_ms),
        timed: "all",
        peak_foam: peak,
        workspace_bytes: sim.workspace_bytes(),
        dropped,
        errors: acc.errors(),
    };
    Ok((point, FastEnd { positions, picture }))
}

/// Mean distance between the foam of `a` and `b` with the same id, over the ids in both.
fn drift(a: &Positions, b: &Positions) -> Option<f64> {
    let (mut sum, mut n) = (0.0, 0usize);
    for (id, p) in a {
        if let Some(q) = b.get(id) {
            let d2: f32 = (0..3).map(|c| (p[c] - q[c]) * (p[c] - q[c])).sum();
            sum += f64::from(d2.sqrt());
            n += 1;
        }
    }
    (n > 0).then(|| sum / n as f64)
}

/// Triangle room of every run, fast and reference: enough for h = 1 at 1920×1080 (about
/// 1.2 M triangles on the built-in scene), so no run thins its triangles and the emitted
/// counts compare.
const TRIANGLES: usize = 1 << 21;

/// Runs `s` through `reference::<R>` projection, splat and the source stages on the measured
/// frames of `input`; compares with `truth`, or returns the frames as the truth when `truth`
/// is `None`.
fn run_ref<R: Real>(
    input: &Input,
    s: &Setting,
    truth: Option<&Truth>,
    foam_capacity: usize,
) -> froth::Result<(Point, Option<Truth>)> {
    let camera = (input.camera)(s.screen.0, s.screen.1, s.spacing)?;
    let params = &input.params;
    let grid = camera.grid();
    let nodes = grid.nodes();
    let water = input.frames.iter().map(WaterFrame::len).max().unwrap_or(0);
    let zero =
        RefProjected { xp: R::ZERO, yp: R::ZERO, zp: R::ZERO, rp: R::ZERO, dv: R::ZERO, src: 0 };
    let mut proj = vec![zero; water];
    let mut maps: Vec<Vec<R>> = (0..5).map(|_| vec![R::ZERO; nodes]).collect();
    let mut maps32: Vec<Vec<f32>> = (0..5).map(|_| vec![0.0; nodes]).collect();
    let use_curvature = params.curvature_threshold > 0.0;
    let mut curv: Vec<Vec<R>> =
        (0..4).map(|_| vec![R::ZERO; if use_curvature { nodes } else { 0 }]).collect();
    let mut curv32 = vec![0.0f32; if use_curvature { nodes } else { 0 }];
    let tiles = vec![u64::MAX; grid.tile_words()];
    let mut mask = vec![0u8; nodes];
    let mut tris = vec![RefTriangle::<R>::default(); TRIANGLES];
    let foam0 = RefFoam {
        pos: [R::ZERO; 3],
        vel: [R::ZERO; 3],
        life: R::ZERO,
        age: R::ZERO,
        kind: FoamKind::Surface,
        id: 0,
    };
    let mut foam = vec![foam0; foam_capacity];
    let mut acc = ErrAcc::default();
    let mut out = Vec::new();
    let (mut frame_ms, mut stage_ms) = (Vec::new(), vec![Vec::new(); Timed::COUNT]);
    let mut peak = 0;
    for (f, w) in input.frames.iter().enumerate().skip(input.warm_up) {
        let view = w.view()?;
        let t0 = Instant::now();
        maps[0].fill(R::INFINITY);
        for m in &mut maps[1..] {
            m.fill(R::ZERO);
        }
        let ps = reference::project::<R>(&camera, params, &view, &mut proj)?;
        let [depth, accel, vel_x, vel_y, vel_z] = &mut maps[..] else { unreachable!() };
        let mut rm = RefMaps { grid, depth, accel, vel_x, vel_y, vel_z };
        reference::splat(&camera, params, &proj[..ps.kept], &view, &mut rm)?;
        let t1 = t0.elapsed();
        // The reference source stages read f32 maps (`SourceInput`); rounding them is not timed.
        for (a, b) in maps32.iter_mut().zip(&maps) {
            for (x, y) in a.iter_mut().zip(b) {
                *x = y.to_f32();
            }
        }
        let t2 = Instant::now();
        if use_curvature {
            let [h, x, y, z] = &mut curv[..] else { unreachable!() };
            let mut c = RefCurvatureMut { curvature: h, normal_x: x, normal_y: y, normal_z: z };
            reference::curvature::<R>(&camera, params, &maps[0], &mut c)?;
            for (a, b) in curv32.iter_mut().zip(&curv[0]) {
                *a = b.to_f32();
            }
        }
        let input_maps = Maps {
            grid,
            depth: &maps32[0],
            accel: &maps32[1],
            vel_x: &maps32[2],
            vel_y: &maps32[3],
            vel_z: &maps32[4],
            tiles: &tiles,
        };
        let si = SourceInput {
            maps: input_maps,
            curvature: use_curvature.then_some(&curv32[..]),
            control: None,
        };
        reference::candidate_mask::<R>(params, &si, &mut mask)?;
        let (stored, _) = reference::march::<R>(params, &si, &mask, &mut tris)?;
        let (kept, _) = reference::back_project::<R>(&camera, &mut tris[..stored]);
        let mut pool = RefPool { particles: &mut foam, len: 0, next_id: 0 };
        let es = reference::emit::<R>(params, f as u64 + 1, &tris[..kept], &mut pool)?;
        let t3 = t2.elapsed();
        peak = peak.max(pool.len);
        let (a, b) = (t1.as_secs_f64() * 1e3, t3.as_secs_f64() * 1e3);
        stage_ms[Timed::ProjectSplat as usize].push(a);
        stage_ms[Timed::Sources as usize].push(b);
        frame_ms.push(a + b);
        match truth {
            Some(t) if t.screen == s.screen => {
                let tf = &t.frames[f - input.warm_up];
                acc.add(t, tf, grid, |n| maps[0][n].to_f64(), &mask, es.requested as u64);
            }
            Some(_) => {}
            None => out.push(TruthFrame {
                depth: maps[0].iter().map(|z| z.to_f64()).collect(),
                mask: mask.clone(),
                requested: es.requested as u64,
            }),
        }
    }
    let r = std::mem::size_of::<R>();
    let bytes = water * std::mem::size_of::<RefProjected<R>>()
        + nodes * (5 * r + 5 * 4 + 1)
        + TRIANGLES * std::mem::size_of::<RefTriangle<R>>()
        + foam_capacity * std::mem::size_of::<RefFoam<R>>();
    let point = Point {
        input: input.name,
        setting: *s,
        water,
        frames: frame_ms.len(),
        frame_ms: Spread::of(&frame_ms),
        stage_ms: spreads(&stage_ms),
        timed: "project_splat+sources",
        peak_foam: peak,
        workspace_bytes: bytes,
        dropped: 0,
        errors: acc.errors(),
    };
    let truth = truth.is_none().then_some(Truth { nx: grid.nx, screen: s.screen, frames: out });
    Ok((point, truth))
}

/// The settings of one input: the default, then each knob moved alone.
fn settings(plan: &Plan, threads: usize) -> Vec<Setting> {
    let d = Setting {
        knob: Knob::Default,
        spacing: 2.0,
        screen: plan.base,
        path: Engine::Fast,
        density: Some(Params::default().density_max),
        removal_fade: Params::default().removal_fade,
        removal: Params::default().density_removal,
        substeps: 1,
        threads,
        sampler: Params::default().water_sampler,
    };
    let mut v = vec![d];
    v.extend(plan.spacings.iter().filter(|&&h| h != d.spacing).map(|&spacing| Setting {
        knob: Knob::Spacing,
        spacing,
        ..d
    }));
    v.extend(plan.screens.iter().filter(|&&s| s != d.screen).map(|&screen| Setting {
        knob: Knob::Screen,
        screen,
        ..d
    }));
    for path in [Engine::Ref32, Engine::Ref64] {
        v.push(Setting { knob: Knob::Path, path, ..d });
    }
    v.extend(plan.densities.iter().filter(|&&r| r != d.density).map(|&density| Setting {
        knob: Knob::Density,
        density,
        ..d
    }));
    v.push(Setting { knob: Knob::Density, removal_fade: !d.removal_fade, ..d });
    let other = match d.removal {
        DensityRemoval::RandomNewFirst => DensityRemoval::Random,
        _ => DensityRemoval::RandomNewFirst,
    };
    v.push(Setting { knob: Knob::Density, removal: other, ..d });
    v.extend(plan.substeps.iter().filter(|&&k| k != 1).map(|&substeps| Setting {
        knob: Knob::SubSteps,
        substeps,
        ..d
    }));
    v.push(Setting { knob: Knob::Threads, threads: 1, ..d });
    for sampler in [WaterSampler::Particles, WaterSampler::Grid] {
        if sampler != d.sampler {
            v.push(Setting { knob: Knob::Sampler, sampler, ..d });
        }
    }
    v
}

/// Runs every setting of `input`. First the yardsticks: the truth of the maps
/// (`reference::<f64>`, h = 1), the truth of the foam picture (the fast path at h = 1 with the
/// most sub-steps, the most accurate setting that runs every stage) and the truth of the drift
/// (the fast path at the default h with the most sub-steps: the same emission, so the same
/// ids); then the rest.
fn sweep(
    plan: &Plan,
    input: &Input,
    threads: usize,
    log: &mut String,
) -> froth::Result<Vec<Point>> {
    let list = settings(plan, threads);
    let d = list[0];
    let truth_setting = Setting { knob: Knob::Path, path: Engine::Ref64, spacing: 1.0, ..d };
    let (mut truth_point, truth) = run_ref::<f64>(input, &truth_setting, None, plan.foam_capacity)?;
    let truth = truth.expect("the truth run returns its frames");
    truth_point.errors = ErrAcc::default().errors();
    let kmax = plan.substeps.iter().copied().max().unwrap_or(1);
    let picture_setting = Setting { knob: Knob::SubSteps, spacing: 1.0, substeps: kmax, ..d };
    let (mut picture_point, picture_end) =
        run_fast(input, &picture_setting, Some(&truth), plan.foam_capacity)?;
    picture_point.errors.psnr_db = Some(f64::INFINITY);
    let yard_setting = Setting { knob: Knob::SubSteps, substeps: kmax, ..d };
    let mut points = vec![truth_point, picture_point];
    let mut yard: Option<Positions> = None;
    let mut rest = vec![yard_setting];
    rest.extend(list.iter().copied().filter(|s| *s != yard_setting && *s != picture_setting));
    for s in &rest {
        let p = match s.path {
            Engine::Fast => {
                let (mut p, end) = run_fast(input, s, Some(&truth), plan.foam_capacity)?;
                if s.screen == d.screen {
                    p.errors.psnr_db = psnr(&picture_end.picture, &end.picture).ok();
                }
                // Ids are emission order: equal only for the same emission and no thinning.
                if *s == yard_setting {
                    if p.dropped == 0 {
                        p.errors.drift_m = Some(0.0);
                        yard = Some(end.positions);
                    }
                } else if let (Some(y), true) =
                    (&yard, s.spacing == d.spacing && s.screen == d.screen && p.dropped == 0)
                {
                    p.errors.drift_m = drift(&end.positions, y);
                }
                p
            }
            Engine::Ref32 => run_ref::<f32>(input, s, Some(&truth), plan.foam_capacity)?.0,
            Engine::Ref64 => run_ref::<f64>(input, s, Some(&truth), plan.foam_capacity)?.0,
        };
        let _ = writeln!(
            log,
            "{} {} {}: {:.2} ms",
            input.name,
            s.knob.name(),
            s.value(),
            p.frame_ms.median
        );
        if p.dropped > 0 {
            let _ = writeln!(
                log,
                "  note: {} foam dropped (pool full): ids shift, no drift",
                p.dropped
            );
        }
        points.push(p);
    }
    Ok(points)
}

const CSV_HEADER: &str = "build,input,knob,value,path,spacing,width,height,density_max,density_removal,removal_fade,substeps,dt_step,threads,water,frames,timed,frame_ms_median,frame_ms_min,frame_ms_max";

fn opt(v: Option<f64>) -> String {
    v.map_or(String::new(), |x| format!("{x:.6e}"))
}

fn csv(points: &[Point], dts: &HashMap<&str, f32>) -> String {
    let mut s = String::from(CSV_HEADER);
    for t in Timed::ALL {
        let _ = write!(s, ",{}_ms", t.name());
    }
    s.push_str(",peak_foam,workspace_bytes,dropped,depth_rms,depth_max,mask_iou,emitted_rel_err,psnr_db,drift_m\n");
    let build = build_name().replace(',', ";");
    for p in points {
        let st = &p.setting;
        let _ = write!(
            s,
            "{build},{},{},{},{},{},{},{},{},{},{},{},{:.6},{},{},{},{},{:.4},{:.4},{:.4}",
            p.input,
            st.knob.name(),
            st.value(),
            st.path.name(),
            st.spacing,
            st.screen.0,
            st.screen.1,
            st.density.map_or("off".into(), |r| r.to_string()),
            st.removal.name(),
            st.removal_fade,
            st.substeps,
            dts[p.input] / st.substeps as f32,
            st.threads,
            p.water,
            p.frames,
            p.timed,
            p.frame_ms.median,
            p.frame_ms.min,
            p.frame_ms.max
        );
        for t in &p.stage_ms {
            let _ = write!(s, ",{:.4}", t.median);
        }
        let e = &p.errors;
        let _ = writeln!(
            s,
            ",{},{},{},{},{},{},{},{},{}",
            p.peak_foam,
            p.workspace_bytes,
            p.dropped,
            opt(e.depth_rms),
            opt(e.depth_max),
            opt(e.mask_iou),
            opt(e.emitted_rel),
            opt(e.psnr_db),
            opt(e.drift_m)
        );
    }
    s
}

fn cell(v: Option<f64>, f: impl Fn(f64) -> String) -> String {
    v.map_or("n/a".into(), f)
}

fn table(points: &[Point]) -> String {
    let mut s = String::from("| knob | value | ms/frame (min–max) |");
    for t in Timed::ALL {
        let _ = write!(s, " {} |", t.name());
    }
    s.push_str(" peak foam | workspace MiB | depth RMS | depth max | mask IoU | emit err | PSNR dB | drift m |\n");
    s.push_str(&format!("|{}\n", " --- |".repeat(11 + Timed::COUNT)));
    for p in points {
        let star = if p.timed == "all" { "" } else { " *" };
        let _ = write!(
            s,
            "| {} | {} | {:.2} ({:.2}–{:.2}){star} |",
            p.setting.knob.name(),
            p.setting.value(),
            p.frame_ms.median,
            p.frame_ms.min,
            p.frame_ms.max
        );
        for t in &p.stage_ms {
            let _ = write!(s, " {:.2} |", t.median);
        }
        let e = &p.errors;
        let _ = writeln!(
            s,
            " {} | {:.0} | {} | {} | {} | {} | {} | {} |",
            p.peak_foam,
            p.workspace_bytes as f64 / f64::from(1 << 20),
            cell(e.depth_rms, |v| format!("{v:.2e}")),
            cell(e.depth_max, |v| format!("{v:.2e}")),
            cell(e.mask_iou, |v| format!("{v:.6}")),
            cell(e.emitted_rel, |v| format!("{v:.2e}")),
            cell(e.psnr_db, |v| format!("{v:.1}")),
            cell(e.drift_m, |v| format!("{v:.2e}")),
        );
    }
    s.push_str("\n\\* reference points time projection, splat and the source stages only (no foam dynamics): a lower bound of their frame.\n");
    s
}

/// The time-against-error plots of one input; returns the front membership per metric.
fn trade_plots(
    out: &Path,
    input: &str,
    points: &[&Point],
    report: &mut String,
) -> Result<(), Box<dyn std::error::Error>> {
    for m in &METRICS {
        let with: Vec<(&Point, f64)> =
            points.iter().filter_map(|p| (m.get)(&p.errors).map(|e| (*p, e))).collect();
        if with.len() < 2 {
            continue;
        }
        let xy: Vec<(f64, f64)> = with.iter().map(|(p, e)| (p.frame_ms.median, *e)).collect();
        let front = pareto_front(&xy);
        let tp: Vec<TradePoint> = with
            .iter()
            .zip(&front)
            .map(|((p, e), &f)| TradePoint {
                label: p.setting.label(),
                error: *e,
                ms: p.frame_ms.median,
                default: p.setting.knob == Knob::Default,
                front: f,
            })
            .collect();
        let file = format!("{input}_time_vs_{}.svg", m.name);
        plot::trade_off(
            &out.join(&file),
            &format!("{input}: time against {} ({})", m.axis, build_name()),
            m.axis,
            &tp,
        )?;
        let on: Vec<String> = tp.iter().filter(|p| p.front).map(|p| p.label.clone()).collect();
        let _ = writeln!(report, "- `{file}`: Pareto front ({}): {}", m.name, on.join(", "));
    }
    Ok(())
}

/// One row of the scaling run.
struct ScalePoint {
    water: usize,
    threads: usize,
    frame_ms: f64,
    project_splat_ms: f64,
    /// Particles kept by the projection and nodes of the occupied tiles (for the byte count).
    kept: usize,
    occupied_nodes: usize,
}

/// The default setting on the built-in scene for each water count and 1 and 2 threads.
fn scaling(plan: &Plan, threads: usize) -> froth::Result<Vec<ScalePoint>> {
    let mut v = Vec::new();
    for &n in &plan.water_counts {
        let scene = Scene::try_new(SceneConfig { particles: n, ..SceneConfig::default() })?;
        let camera = scene.default_camera(plan.base.0, plan.base.1, 2.0)?;
        let params = Params::for_radius(scene.config().particle_radius());
        let (warm, meas) = plan.scaling_frames;
        let mut frames = Vec::new();
        for f in 1..=warm + meas {
            let mut w = WaterFrame::default();
            scene.frame(f, &mut w);
            frames.push(w);
        }
        for t in [1, threads] {
            let caps = Capacities { water: n, triangles: TRIANGLES, foam: plan.foam_capacity };
            let mut sim = FoamSim::new(camera, params, caps, t)?;
            let (mut fm, mut ps, mut kept, mut occ) = (Vec::new(), Vec::new(), 0, 0);
            for (i, w) in frames.iter().enumerate() {
                let st = sim.step(&w.view()?, scene.config().frame_dt)?;
                if i as u32 >= warm {
                    fm.push(ms(st.total_ns()));
                    ps.push(ms(st.times_ns[Timed::ProjectSplat as usize]));
                    kept = st.project.kept;
                    occ = st.splat.tiles_occupied * TILE * TILE;
                }
            }
            v.push(ScalePoint {
                water: n,
                threads: t,
                frame_ms: Spread::of(&fm).median,
                project_splat_ms: Spread::of(&ps).median,
                kept,
                occupied_nodes: occ,
            });
            eprintln!("scaling: {n} water, {t} threads: {:.2} ms", Spread::of(&fm).median);
        }
        drop(frames);
    }
    Ok(v)
}

/// Bytes projection + splat must move at least: 36 per input particle read (position,
/// velocity, previous velocity) and 20 per node of the occupied tiles written (Z, D, v).
fn compulsory_bytes(water: usize, occupied_nodes: usize) -> f64 {
    (36 * water + 20 * occupied_nodes) as f64
}

/// The bytes as implemented: also the projected columns (24 bytes per kept particle),
/// written by the projection and read back by the splat.
fn implemented_bytes(water: usize, kept: usize, occupied_nodes: usize) -> f64 {
    compulsory_bytes(water, occupied_nodes) + (48 * kept) as f64
}

fn scene_input(plan: &Plan) -> froth::Result<Input> {
    let scene =
        Scene::try_new(SceneConfig { particles: plan.scene_particles, ..SceneConfig::default() })?;
    let frames = (1..=plan.warm_up + plan.measured)
        .map(|f| {
            let mut w = WaterFrame::default();
            scene.frame(f, &mut w);
            w
        })
        .collect();
    let params = Params::for_radius(scene.config().particle_radius());
    let dt = scene.config().frame_dt;
    Ok(Input {
        name: "scene",
        frames,
        warm_up: plan.warm_up as usize,
        params,
        dt,
        camera: Box::new(move |w, h, s| Ok(scene.default_camera(w, h, s)?)),
    })
}

/// The 1, 5 and 15 minute load averages (Linux; empty elsewhere): the machine is shared.
fn load_average() -> String {
    let s = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    s.split_whitespace().take(3).collect::<Vec<_>>().join(" ")
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let started = Instant::now();
    let plan = Plan::new(&args);
    let threads = 2;
    std::fs::create_dir_all(&args.out)?;
    let mode = if args.quick {
        "--quick"
    } else if args.full {
        "--full"
    } else {
        "default"
    };
    let mut report = String::new();
    let mut log = String::new();
    let _ = writeln!(report, "# froth run time against error\n");
    let _ = writeln!(
        report,
        "build: {}; sweep: {mode}; threads for the default: {threads}; load average at the start: {}\n",
        build_name(),
        load_average()
    );

    let mut inputs = vec![scene_input(&plan)?];
    match dambreak::data_dir() {
        Some(dir) => {
            let frames = dambreak::frames(&dir, plan.dambreak.0, plan.dambreak.1)?;
            inputs.push(Input {
                name: "dambreak",
                frames,
                warm_up: plan.dambreak_warm_up as usize,
                params: Params::default(),
                dt: dambreak::FRAME_DT,
                camera: Box::new(|w, h, s| Ok(dambreak::camera(w, h, s)?)),
            });
        }
        None => {
            let line = "skip: ../shared/data/dambreak not found; the dam-break sweep is not run";
            println!("{line}");
            let _ = writeln!(report, "{line}\n");
        }
    }

    let mut all = Vec::new();
    let mut dts = HashMap::new();
    for input in &inputs {
        let t = Instant::now();
        let points = sweep(&plan, input, threads, &mut log)?;
        eprintln!("{}: {} points in {:.1} s", input.name, points.len(), t.elapsed().as_secs_f64());
        dts.insert(input.name, input.dt);
        let _ = writeln!(
            report,
            "## {} ({} water particles, {} frames warm-up, {} measured, Δt = {} s)\n",
            input.name,
            points[0].water,
            input.warm_up,
            input.frames.len() - input.warm_up,
            input.dt
        );
        report.push_str(&table(&points));
        report.push('\n');
        let refs: Vec<&Point> = points.iter().filter(|p| p.setting.screen == plan.base).collect();
        trade_plots(&args.out, input.name, &refs, &mut report)?;
        report.push('\n');
        all.extend(points);
    }
    std::fs::write(args.out.join("tradeoff.csv"), csv(&all, &dts))?;

    // Speed-up and cost against pixels, from the sweep.
    let _ = writeln!(report, "## Scaling\n");
    for input in &inputs {
        let pix: Vec<&Point> = all
            .iter()
            .filter(|p| {
                p.input == input.name
                    && p.setting.path == Engine::Fast
                    && p.setting.spacing == 2.0
                    && p.setting.substeps == 1
                    && p.setting.threads == threads
                    && matches!(p.setting.knob, Knob::Default | Knob::Screen)
            })
            .collect();
        let series = |f: fn(&Point) -> f64, name: &str| {
            let pts: Vec<(f64, f64)> = pix
                .iter()
                .map(|p| (f64::from(p.setting.screen.0 * p.setting.screen.1), f(p)))
                .collect();
            Series { name: name.into(), slope: log_log_slope(&pts), points: pts }
        };
        let s = [
            series(|p| p.frame_ms.median, "whole frame"),
            series(|p| p.stage_ms[Timed::ProjectSplat as usize].median, "project+splat"),
            series(|p| p.stage_ms[Timed::Sources as usize].median, "sources"),
        ];
        for x in &s {
            let _ = writeln!(
                report,
                "- {}: {} time against pixel count (h = 2): slope {}",
                input.name,
                x.name,
                cell(x.slope, |b| format!("{b:.2}"))
            );
        }
        plot::log_log(
            &args.out.join(format!("{}_scaling_pixels.svg", input.name)),
            &format!(
                "{}: ms against pixels, h = 2, {threads} threads ({})",
                input.name,
                build_name()
            ),
            "pixels",
            "ms per frame",
            &s,
        )?;
    }

    let t = Instant::now();
    let sc = scaling(&plan, threads)?;
    eprintln!("scaling: {:.1} s", t.elapsed().as_secs_f64());
    let on = |t: usize, f: fn(&ScalePoint) -> f64| -> Vec<(f64, f64)> {
        sc.iter().filter(|p| p.threads == t).map(|p| (p.water as f64, f(p))).collect()
    };
    let mut series = Vec::new();
    for t in [1, threads] {
        for (name, f) in [
            ("whole frame", (|p: &ScalePoint| p.frame_ms) as fn(&ScalePoint) -> f64),
            ("project+splat", |p: &ScalePoint| p.project_splat_ms),
        ] {
            let pts = on(t, f);
            series.push(Series {
                name: format!("{name}, {t}t"),
                slope: log_log_slope(&pts),
                points: pts,
            });
        }
    }
    for s in &series {
        let top = &s.points[s.points.len().saturating_sub(3)..];
        let _ = writeln!(
            report,
            "- scene: {} against water count: slope {} over all counts, {} over the largest three",
            s.name,
            cell(s.slope, |b| format!("{b:.2}")),
            cell(log_log_slope(top), |b| format!("{b:.2}"))
        );
    }
    plot::log_log(
        &args.out.join("scaling_water.svg"),
        &format!(
            "scene: ms against water particles at {}x{}, h = 2 ({})",
            plan.base.0,
            plan.base.1,
            build_name()
        ),
        "water particles",
        "ms per frame",
        &series,
    )?;
    let mut sp = Vec::new();
    let _ = writeln!(
        report,
        "\n| water | frame 1t ms | frame {threads}t ms | speed-up | project+splat 1t | {threads}t | speed-up |\n| --- | --- | --- | --- | --- | --- | --- |"
    );
    for n in &plan.water_counts {
        let get = |t: usize| sc.iter().find(|p| p.water == *n && p.threads == t);
        if let (Some(a), Some(b)) = (get(1), get(threads)) {
            let _ = writeln!(
                report,
                "| {n} | {:.2} | {:.2} | {:.2}× | {:.2} | {:.2} | {:.2}× |",
                a.frame_ms,
                b.frame_ms,
                a.frame_ms / b.frame_ms,
                a.project_splat_ms,
                b.project_splat_ms,
                a.project_splat_ms / b.project_splat_ms
            );
            sp.push((*n, a.frame_ms / b.frame_ms, a.project_splat_ms / b.project_splat_ms));
        }
    }
    let speed_series: Vec<Series> = sp
        .iter()
        .map(|&(n, f, _)| Series {
            name: format!("whole frame, {n} water"),
            points: vec![(1.0, 1.0), (threads as f64, f)],
            slope: None,
        })
        .collect();
    plot::speed_up(
        &args.out.join("speedup.svg"),
        &format!("speed-up against threads ({})", build_name()),
        &speed_series,
    )?;

    // The limit.
    let t = Instant::now();
    let gbs = triad_gb_per_s(plan.triad_bytes, 5);
    eprintln!("triad: {:.1} s", t.elapsed().as_secs_f64());
    let _ = writeln!(
        report,
        "\n## The limit\n\nSTREAM triad over 3 × {} MiB of f64 on {threads} threads (best of 5, 24 bytes per element): {gbs:.2} GB/s.\n",
        plan.triad_bytes >> 20
    );
    let _ = writeln!(
        report,
        "Bytes counted: compulsory = 36 B per water particle read (x, v, previous v as f32) + 20 B per node of the occupied tiles written (Z, D, v); as implemented = compulsory + 48 B per kept particle (the 24-byte projected columns written by the projection and read by the splat).\n"
    );
    let _ = writeln!(
        report,
        "| water | project+splat {threads}t ms | compulsory MB | at {gbs:.1} GB/s ms | fraction | as implemented MB | fraction |\n| --- | --- | --- | --- | --- | --- | --- |"
    );
    for p in sc.iter().filter(|p| p.threads == threads) {
        let (c, i) = (
            compulsory_bytes(p.water, p.occupied_nodes),
            implemented_bytes(p.water, p.kept, p.occupied_nodes),
        );
        let at = |b: f64| b / (gbs * 1e9) * 1e3;
        let _ = writeln!(
            report,
            "| {} | {:.2} | {:.1} | {:.2} | {:.0} % | {:.1} | {:.0} % |",
            p.water,
            p.project_splat_ms,
            c * 1e-6,
            at(c),
            100.0 * at(c) / p.project_splat_ms,
            i * 1e-6,
            100.0 * at(i) / p.project_splat_ms
        );
    }
    let mut sc_csv = String::from(
        "build,water,threads,frame_ms,project_splat_ms,kept,occupied_nodes,triad_gb_per_s\n",
    );
    let build = build_name().replace(',', ";");
    for p in &sc {
        let _ = writeln!(
            sc_csv,
            "{build},{},{},{:.4},{:.4},{},{},{gbs:.3}",
            p.water, p.threads, p.frame_ms, p.project_splat_ms, p.kept, p.occupied_nodes
        );
    }
    std::fs::write(args.out.join("scaling.csv"), sc_csv)?;

    // Targets.
    let _ = writeln!(report, "\n## Targets\n");
    for input in &inputs {
        if let Some(d) =
            all.iter().find(|p| p.input == input.name && p.setting.knob == Knob::Default)
        {
            let _ = writeln!(
                report,
                "- {}: default frame {:.2} ms on {threads} threads ({}) with up to {} foam alive: {:.2}× faster than 0.30 s (target ≥ 50×, < 6 ms: {}); its project+splat+curvature+sources alone {:.2} ms; foam-picture PSNR {} (target ≥ 40 dB)",
                input.name,
                d.frame_ms.median,
                build_name(),
                d.peak_foam,
                300.0 / d.frame_ms.median,
                if d.frame_ms.median < 6.0 { "met" } else { "not met" },
                [Timed::ProjectSplat, Timed::Curvature, Timed::Sources]
                    .iter()
                    .map(|&t| d.stage_ms[t as usize].median)
                    .sum::<f64>(),
                cell(d.errors.psnr_db, |v| format!("{v:.1} dB"))
            );
        }
    }
    let _ = writeln!(
        report,
        "\nLoad average at the end: {}. Whole report: {:.0} s.\n\n## Log\n\n```\n{log}```",
        load_average(),
        started.elapsed().as_secs_f64()
    );
    std::fs::write(args.out.join("report.md"), &report)?;
    println!("{report}");
    Ok(())
}
