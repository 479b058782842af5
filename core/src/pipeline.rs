//! The whole frame (DESIGN "Stages", METHOD §0): [`Pipeline::step`] runs project → splat →
//! curvature → sources → neighbours → classify → advect → density → lifetime over a
//! [`Workspace`], skipping every stage whose output nobody reads, and returns [`FrameStats`].
//!
//! The data-parallel loops (water sampling, classification, advection) run through a
//! [`Runner`]: [`Serial`] here, a thread pool in the std adapter. Particle ranges are cut into
//! chunks whose lengths are multiples of [`CHUNK_ALIGN`], so every particle meets the same lane
//! position and the same arithmetic for any chunk count: the result is bit-identical for any
//! runner. The core has no clock; a runner that has one fills in [`FrameStats::times_ns`].

use crate::advect::{AdvectInput, AdvectStats, SurfaceShape};
use crate::camera::Camera;
use crate::classify::{ClassifyInput, ClassifyStats};
use crate::curvature::CurvatureStats;
use crate::density::{DensityColumnsMut, DensityStats};
use crate::error::{Error, Result};
use crate::foam::{FoamColumns, FoamKind, FoamView};
use crate::lifetime::{Domain, LifetimeStats};
use crate::neighbors::{
    AngularMut, GridStats, NeighborBuffers, NeighborGrid, NeighborParams, PAD, SampleStats,
    SamplesMut,
};
use crate::params::{DensityRemoval, Params, WaterSampler};
use crate::project::ProjectStats;
use crate::source::SourceStats;
use crate::splat::SplatStats;
use crate::water::WaterView;
use crate::water_grid::{self as wg, WaterGrid, WaterGridBuffers, WaterGridParams};
use crate::workspace::Workspace;

/// The optional stages of a frame as a bit set (DESIGN "Stages"). Projection and splat always
/// run: every other stage reads their maps. A stage that is on still does not run when nothing
/// reads its output (curvature without a curvature threshold or wave force, wave forces
/// without wave foam, density below its budget); the frame's stats say what was skipped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Stages(u16);

impl Stages {
    /// Nothing optional: the frame only projects and splats.
    pub const NONE: Self = Self(0);
    /// Curvature map (METHOD §2), for the candidate mask's δ_κ and the wave-foam force.
    pub const CURVATURE: Self = Self(1 << 0);
    /// Candidate mask, marching squares, back-projection and emission (METHOD §3–6).
    pub const SOURCES: Self = Self(1 << 1);
    /// Surface / wave / spray classification (METHOD §7).
    pub const CLASSIFY: Self = Self(1 << 2);
    /// Advection of every kind (METHOD §8).
    pub const ADVECT: Self = Self(1 << 3);
    /// The wave-pattern velocity and position corrections of wave foam (METHOD §9).
    pub const WAVE_CORRECTION: Self = Self(1 << 4);
    /// The angular-momentum boost of wave foam (METHOD §13; also needs α_L > 0).
    pub const ANGULAR_MOMENTUM: Self = Self(1 << 5);
    /// The screen-space foam density: removal, spreading, hidden ageing (METHOD §10).
    pub const DENSITY: Self = Self(1 << 6);
    /// Ageing and deletion of dead and out-of-domain foam (METHOD §11).
    pub const LIFETIME: Self = Self(1 << 7);
    /// Reordering the foam pool by neighbour-grid cell before the water is sampled (cache
    /// locality for METHOD §8's queries; ids, and so removal and rendering, are unchanged).
    /// Off keeps the pool in emission order. The grid sampler ([`WaterSampler::Grid`]) skips it.
    pub const SORT_FOAM: Self = Self(1 << 8);
    /// Leaving out of the grid sampler's scatter the water far from every foam particle
    /// ([`crate::water_grid::near_mask`]; the samples, and so the foam, are the same bits).
    /// It runs while there are at most [`NEAR_FOAM_PER_WATER`] foam particles per water
    /// particle. Off scatters all the water.
    pub const NEAR_WATER: Self = Self(1 << 9);
    /// Every stage.
    pub const ALL: Self = Self((1 << 10) - 1);
    /// Every stage with its name, in pipeline order (for configs and reports).
    pub const NAMED: [(&'static str, Self); 10] = [
        ("curvature", Self::CURVATURE),
        ("sources", Self::SOURCES),
        ("classify", Self::CLASSIFY),
        ("advect", Self::ADVECT),
        ("wave_correction", Self::WAVE_CORRECTION),
        ("angular_momentum", Self::ANGULAR_MOMENTUM),
        ("density", Self::DENSITY),
        ("lifetime", Self::LIFETIME),
        ("sort_foam", Self::SORT_FOAM),
        ("near_water", Self::NEAR_WATER),
    ];

    /// Whether every stage of `other` is on.
    pub const fn contains(self, other: Self) -> bool {
        self.0 & other.0 == other.0
    }

    /// These stages and `other`.
    pub const fn with(self, other: Self) -> Self {
        Self(self.0 | other.0)
    }

    /// These stages without `other`.
    pub const fn without(self, other: Self) -> Self {
        Self(self.0 & !other.0)
    }

    /// The stages both sets have on.
    pub const fn and(self, other: Self) -> Self {
        Self(self.0 & other.0)
    }

    /// The raw bits (bit k is `NAMED[k]`).
    pub const fn bits(self) -> u16 {
        self.0
    }

    /// The stage called `name` in [`Stages::NAMED`], if there is one.
    pub fn named(name: &str) -> Option<Self> {
        Self::NAMED.iter().find(|(n, _)| *n == name).map(|&(_, bit)| bit)
    }

    /// The names of [`Stages::NAMED`] in order (for "unknown stage" messages).
    pub fn names() -> impl Iterator<Item = &'static str> {
        Self::NAMED.iter().map(|(n, _)| *n)
    }
}

impl Default for Stages {
    /// Every stage on.
    fn default() -> Self {
        Self::ALL
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_operations_and_names_cover_every_bit() {
        let all = Stages::NAMED.iter().fold(Stages::NONE, |s, &(_, b)| s.with(b));
        assert_eq!(all, Stages::ALL);
        let s = Stages::ALL.without(Stages::DENSITY);
        assert!(!s.contains(Stages::DENSITY) && s.contains(Stages::SOURCES));
        assert!(s.contains(Stages::NONE));
        assert_eq!(s.with(Stages::DENSITY), Stages::default());
        let pair = Stages::DENSITY.with(Stages::SOURCES);
        assert_eq!(s.and(pair), Stages::SOURCES);
        assert_eq!(Stages::ALL.and(pair), pair);
        assert_eq!(Stages::named("sort_foam"), Some(Stages::SORT_FOAM));
        assert_eq!(Stages::named("sorting"), None);
        assert_eq!(Stages::names().count(), Stages::NAMED.len());
    }
}

/// Most chunks a particle range is cut into.
pub const MAX_CHUNKS: usize = 64;
/// Chunk lengths are multiples of this (a multiple of every lane width), so lanes cover the
/// same particles whatever the chunk count.
pub const CHUNK_ALIGN: usize = 64;

/// How a [`Pipeline`] runs its data-parallel loops, and its clock.
pub trait Runner {
    /// How many chunks to cut a particle range into (clamped to 1..=[`MAX_CHUNKS`]).
    fn chunks(&self) -> usize {
        1
    }

    /// Calls `task` once on every item. Items are disjoint, so any order or parallelism gives
    /// the same result.
    fn for_each<T: Send, F: Fn(&mut T) + Sync>(&mut self, items: &mut [T], task: F) {
        items.iter_mut().for_each(task);
    }

    /// Nanoseconds since a fixed origin, for [`FrameStats::times_ns`]; `None` without a clock.
    fn now_ns(&self) -> Option<u64> {
        None
    }

    /// Projection and splat (METHOD §1). The default runs [`Workspace::project_and_splat`];
    /// a runner may substitute a driver that gives the same maps (the std adapter's banded
    /// splat).
    fn project_and_splat(
        &mut self,
        ws: &mut Workspace<'_>,
        camera: &Camera,
        params: &Params,
        water: &WaterView,
    ) -> Result<(ProjectStats, SplatStats)> {
        ws.project_and_splat(camera, params, water)
    }
}

/// The runner of the core: everything on the calling thread, no clock.
#[derive(Clone, Copy, Debug, Default)]
pub struct Serial;

impl Runner for Serial {}

/// A stage whose wall time [`FrameStats::times_ns`] records, in pipeline order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Timed {
    /// Projection and splat (METHOD §1).
    ProjectSplat,
    /// Curvature for the wave-foam force (METHOD §2; curvature for the mask counts as sources).
    Curvature,
    /// Candidate mask, marching squares, back-projection, emission (METHOD §3–6).
    Sources,
    /// Neighbour grid, the foam's reorder by cell ([`Stages::SORT_FOAM`]) and water sampling
    /// at the foam (METHOD §8, §9a, §13); with [`WaterSampler::Grid`] the node grid's bins and
    /// scatter and the sampling.
    Neighbors,
    /// Classification (METHOD §7).
    Classify,
    /// |ω_j| at the water particles within reach of foam, of which η = ∇|ω| for the vorticity
    /// confinement is the SPH gradient (METHOD §9a); with [`WaterSampler::Grid`], A_n = m_n·|ω_n|
    /// at the nodes.
    Vorticity,
    /// Advection (METHOD §8–9).
    Advect,
    /// Screen-space density (METHOD §10).
    Density,
    /// Lifetime (METHOD §11).
    Lifetime,
}

impl Timed {
    /// Number of timed stages.
    pub const COUNT: usize = 9;
    /// Every timed stage in order.
    pub const ALL: [Timed; Self::COUNT] = [
        Timed::ProjectSplat,
        Timed::Curvature,
        Timed::Sources,
        Timed::Neighbors,
        Timed::Classify,
        Timed::Vorticity,
        Timed::Advect,
        Timed::Density,
        Timed::Lifetime,
    ];

    /// Short name for reports and CSV headers.
    pub fn name(self) -> &'static str {
        const NAMES: [&str; Timed::COUNT] = [
            "project_splat",
            "curvature",
            "sources",
            "neighbors",
            "classify",
            "vorticity",
            "advect",
            "density",
            "lifetime",
        ];
        NAMES[self as usize]
    }
}

/// What one frame did (DESIGN "Stages"): every stage's counts (`None` when it did not run),
/// which optional stages ran and which were on but skipped because nothing needed them, the
/// foam before and after, and the time per stage.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameStats {
    /// Frame number (the random streams' frame).
    pub frame: u64,
    /// The frame step the caller passed, in seconds (the advection clamps it to `max_dt`).
    pub dt: f32,
    /// Water particles in and culled (METHOD §1).
    pub project: ProjectStats,
    /// Nodes and tiles touched (METHOD §1).
    pub splat: SplatStats,
    /// The curvature map, when it was computed (for the mask or the wave force).
    pub curvature: Option<CurvatureStats>,
    /// Candidates, triangles and emission (METHOD §3–6).
    pub sources: Option<SourceStats>,
    /// The neighbour grid over the water (METHOD §8), with the particle sampler.
    pub grid: Option<GridStats>,
    /// The node grid of the grid sampler ([`WaterSampler::Grid`]).
    pub water_grid: Option<wg::WaterGridStats>,
    /// Water sampling at the foam (METHOD §8).
    pub samples: Option<SampleStats>,
    /// |ω_j| at the water particles for η (METHOD §9a), when the confinement ran.
    pub water_vorticity: Option<SampleStats>,
    /// The vorticity confinement was off this frame because the water's neighbourhoods
    /// averaged more than [`MAX_MEAN_CANDIDATES`] candidates per particle
    /// ([`GridStats::mean_candidates`]: a pile, where |ω_j| at every water particle would
    /// cost the square of the pile's size).
    pub vorticity_too_dense: bool,
    /// U of this frame (METHOD §7); 0 when no foam needed it.
    pub speed_scale: f32,
    /// Classification (METHOD §7).
    pub classify: Option<ClassifyStats>,
    /// Advection (METHOD §8–9).
    pub advect: Option<AdvectStats>,
    /// Screen-space density: removal, spreading, hidden ageing (METHOD §10).
    pub density: Option<DensityStats>,
    /// Ageing and deletion (METHOD §11).
    pub lifetime: Option<LifetimeStats>,
    /// Optional stages that ran.
    pub ran: Stages,
    /// Optional stages that were on but did not run because nothing read their output.
    pub skipped: Stages,
    /// Foam alive when the frame started.
    pub foam_before: usize,
    /// Foam alive at the end, per kind.
    pub foam_by_kind: [usize; FoamKind::COUNT],
    /// Wall time per stage in ns, indexed by [`Timed`] (0 without a clock or when skipped).
    pub times_ns: [u64; Timed::COUNT],
}

impl FrameStats {
    /// The stats of frame `frame` before any stage ran.
    pub fn new(frame: u64, dt: f32, foam_before: usize) -> Self {
        Self {
            frame,
            dt,
            project: ProjectStats::default(),
            splat: SplatStats::default(),
            curvature: None,
            sources: None,
            grid: None,
            water_grid: None,
            samples: None,
            water_vorticity: None,
            vorticity_too_dense: false,
            speed_scale: 0.0,
            classify: None,
            advect: None,
            density: None,
            lifetime: None,
            ran: Stages::NONE,
            skipped: Stages::NONE,
            foam_before,
            foam_by_kind: [0; FoamKind::COUNT],
            times_ns: [0; Timed::COUNT],
        }
    }

    /// Foam alive at the end of the frame.
    pub fn foam_after(&self) -> usize {
        self.foam_by_kind.iter().sum()
    }

    /// Foam emitted this frame.
    pub fn emitted(&self) -> usize {
        self.sources.map_or(0, |s| s.emit.emitted)
    }

    /// Foam the sources wanted but could not store (pool full or non-finite).
    pub fn dropped(&self) -> usize {
        self.sources.map_or(0, |s| s.emit.dropped())
    }

    /// Foam the density stage deleted at once (`removal_fade` off; with the fade, removed foam
    /// dies in the lifetime stage once its fade is over).
    pub fn removed(&self) -> usize {
        self.density.map_or(0, |d| d.removed)
    }

    /// Foam deleted by the lifetime stage: life ran out or it left the domain.
    pub fn died(&self) -> usize {
        self.lifetime.map_or(0, |l| l.died.iter().sum::<usize>() + l.left_domain)
    }

    /// Wall time of the whole frame in ns (the sum over stages).
    pub fn total_ns(&self) -> u64 {
        self.times_ns.iter().sum()
    }
}

/// One frame's input: the water, the step and the optional user control mask (METHOD §13).
#[derive(Clone, Copy, Debug)]
pub struct Frame<'a> {
    /// The water particles of this frame.
    pub water: WaterView<'a>,
    /// Seconds since the previous frame (≥ 0; the advection clamps it to `max_dt`).
    pub dt: f32,
    /// M(i, j) per node, or `None` for 1 everywhere (METHOD §13).
    pub control: Option<&'a [f32]>,
}

/// The frame pipeline: camera, parameters, stages and domain, and the frame counter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pipeline {
    camera: Camera,
    params: Params,
    stages: Stages,
    domain: Domain,
    frame: u64,
}

impl Pipeline {
    /// A pipeline with every stage on, foam allowed everywhere and frame number 1. Errors with
    /// [`Error::InvalidParam`] when `params` does not validate (see [`check_params`]).
    pub fn new(camera: Camera, params: Params) -> Result<Self> {
        check_params(&params)?;
        Ok(Self { camera, params, stages: Stages::ALL, domain: Domain::EVERYWHERE, frame: 1 })
    }

    /// These stages instead of all.
    pub fn with_stages(self, stages: Stages) -> Self {
        Self { stages, ..self }
    }

    /// Foam leaving `domain` is deleted (METHOD §11).
    pub fn with_domain(self, domain: Domain) -> Self {
        Self { domain, ..self }
    }

    /// The next frame gets number `frame` (its random streams).
    pub fn with_frame(self, frame: u64) -> Self {
        Self { frame, ..self }
    }

    /// The camera.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// Moves the camera; its grid must stay the workspace's (checked by the next step).
    pub fn set_camera(&mut self, camera: Camera) {
        self.camera = camera;
    }

    /// The parameters.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// Replaces the parameters after validating them.
    pub fn set_params(&mut self, params: Params) -> Result<()> {
        check_params(&params)?;
        self.params = params;
        Ok(())
    }

    /// The stages that may run.
    pub fn stages(&self) -> Stages {
        self.stages
    }

    /// The number the next frame gets.
    pub fn frame(&self) -> u64 {
        self.frame
    }

    /// Runs one frame of `dt` seconds on this thread ([`Serial`]).
    ///
    /// Stack: a frame needs up to about 192 KiB of the calling thread's stack in release
    /// builds (measured on x86-64 for every build flavour; `core/tests/pipeline.rs` runs it on
    /// a 256 KiB thread). Most of it is the per-chunk job arrays of [`MAX_CHUNKS`] entries.
    pub fn step(&mut self, ws: &mut Workspace, water: &WaterView, dt: f32) -> Result<FrameStats> {
        self.step_with(&mut Serial, ws, &Frame { water: *water, dt, control: None })
    }

    /// Runs one frame through `runner` (the stack it needs: [`Pipeline::step`]). Nothing is
    /// written when the input is rejected (a grid other than the workspace's, a workspace with
    /// foam carved for another [`WaterSampler`], too many particles, bad columns, a negative
    /// or non-finite `dt`); after that, each stage checks its own buffers.
    pub fn step_with<R: Runner>(
        &mut self,
        runner: &mut R,
        ws: &mut Workspace,
        input: &Frame,
    ) -> Result<FrameStats> {
        let (water, dt) = (&input.water, input.dt);
        ws.check(&self.camera.grid(), water.len())?;
        if ws.layout().capacities.foam > 0 && ws.layout().sampler != self.params.water_sampler {
            return Err(SAMPLER_MISMATCH);
        }
        water.check()?;
        if !(dt >= 0.0 && dt.is_finite()) {
            return Err(Error::InvalidParam {
                name: "dt",
                value: dt as f64,
                expected: "finite and >= 0",
            });
        }
        let (camera, params, stages) = (&self.camera, &self.params, self.stages);
        let mut st = FrameStats::new(self.frame, dt, ws.foam().len());
        let mut timer = Timer::start(runner);

        (st.project, st.splat) = runner.project_and_splat(ws, camera, params, water)?;
        timer.lap(runner, &mut st, Timed::ProjectSplat);

        let caps = ws.layout().capacities;
        // δ_ij ≥ δ everywhere (METHOD §13 with M ≤ 1) and D only holds projected |Δv|, so no
        // node can be a candidate when no projected particle exceeds δ.
        let calm = !ws.projected().dv.iter().any(|&d| d > params.accel_threshold);
        if !stages.contains(Stages::SOURCES) {
            ws.clear_sources();
        } else if caps.triangles == 0 || caps.foam == 0 || calm {
            ws.clear_sources();
            st.skipped = st.skipped.with(Stages::SOURCES);
        } else {
            let mut p = *params;
            let mask_curvature = p.curvature_threshold > 0.0 && stages.contains(Stages::CURVATURE);
            if !mask_curvature {
                p.curvature_threshold = 0.0;
            }
            let (cs, ss) = ws.sources_with(runner, camera, &p, self.frame, input.control, false)?;
            st.curvature = cs;
            st.sources = Some(ss);
            st.ran = st.ran.with(Stages::SOURCES);
            timer.lap(runner, &mut st, Timed::Sources);
        }

        self.dynamics(runner, ws, water, dt, &mut st, &mut timer)?;

        let n = ws.foam().len();
        if !stages.contains(Stages::DENSITY) {
        } else if n == 0 || n <= params.density_budget as usize {
            st.skipped = st.skipped.with(Stages::DENSITY);
        } else {
            st.density = Some(self.density(runner, ws, dt)?);
            ws.sync_foam_len();
            st.ran = st.ran.with(Stages::DENSITY);
            timer.lap(runner, &mut st, Timed::Density);
        }

        if !stages.contains(Stages::LIFETIME) {
        } else if ws.foam().is_empty() {
            st.skipped = st.skipped.with(Stages::LIFETIME);
        } else {
            st.lifetime = Some(lifetime(runner, ws, params, dt, &self.domain)?);
            st.ran = st.ran.with(Stages::LIFETIME);
            timer.lap(runner, &mut st, Timed::Lifetime);
        }
        if st.curvature.is_some() {
            st.ran = st.ran.with(Stages::CURVATURE);
        }
        st.foam_by_kind = ws.foam().count_by_kind();
        // A typed error, not a panic: a host built with panic = "abort" can drop the frame.
        #[cfg(any(debug_assertions, feature = "check-invariants"))]
        crate::invariants::check_frame(ws, &st).map_err(Error::Invariant)?;
        self.frame += 1;
        Ok(st)
    }

    /// The screen-space density (METHOD §10): projection, band binning and adjustment in
    /// particle chunks, the density splat in row bands, the KeepLongest sort and the
    /// compaction on this thread.
    fn density<R: Runner>(
        &self,
        runner: &mut R,
        ws: &mut Workspace,
        dt: f32,
    ) -> Result<DensityStats> {
        use crate::density as d;
        let (camera, params) = (&self.camera, &self.params);
        let (mut bufs, pool, maps) = ws.density_parts()?;
        let k = d::DensityConsts::<f32>::new(camera, params, self.frame, dt)?;
        let n = pool.len();
        let chunks = Chunks::new(n, runner.chunks());
        let mut cols = bufs.cols.prefix(n);
        // Bands of whole node rows, each splatting the particles binned to it and to the
        // band before (`order` is free until KeepLongest below). Each chunk bins its own
        // particles into its part of `order`, with its own table.
        let (nx, rows) = (maps.grid.nx, maps.grid.ny);
        let want = runner.chunks().clamp(1, MAX_CHUNKS);
        let per = rows.div_ceil(want).max(d::band_rows_min(&k));
        let bands = d::band_count(&k, per);
        let mut tables = [[0u32; MAX_CHUNKS + 1]; MAX_CHUNKS];
        let stats = {
            let view = pool.view();
            let mut parts = split_density(cols.prefix(n), &chunks);
            let mut views = split_view(&view, &chunks);
            let mut orders = chunks.split(&mut bufs.order[..n]);
            let mut tabs = tables.iter_mut();
            let mut jobs: [Job<DensityChunk, DensityStats>; MAX_CHUNKS] =
                core::array::from_fn(|c| {
                    let table = tabs.next().expect("one table per chunk");
                    Job::new((
                        c * chunks.per,
                        take(&mut views),
                        take(&mut parts),
                        take(&mut orders),
                        table,
                    ))
                });
            let (k, maps) = (&k, &maps);
            run_jobs(
                runner,
                &mut jobs[..chunks.used],
                |(first, f, c, order, table)| {
                    let s = d::project_range(k, maps, f, c);
                    // One band (one chunk of the runner) splats every particle in index order.
                    if bands > 1 {
                        d::bin_bands(k, &c.view(), *first, per, &mut table[..bands + 1], order)?;
                    }
                    Ok(s)
                },
                DensityStats::merge,
            )?
        };
        {
            let view = cols.view();
            let band_chunks = Chunks { per: per * nx, used: bands };
            let mut rho = band_chunks.split(&mut *bufs.rho);
            let mut rho_new = band_chunks.split(&mut *bufs.rho_new);
            let mut jobs: [Job<BandRho, ()>; MAX_CHUNKS] =
                core::array::from_fn(|b| Job::new((b, take(&mut rho), take(&mut rho_new))));
            let (k, order, tables) = (&k, &*bufs.order, &tables[..chunks.used]);
            run_jobs(
                runner,
                &mut jobs[..bands],
                |(b, band, band_new)| {
                    if bands == 1 {
                        d::splat_rows(k, &view, 0, band, band_new, 0..n);
                    } else {
                        let particles = d::band_particles(order, tables, *b);
                        d::splat_rows(k, &view, *b * per, band, band_new, particles);
                    }
                    Ok(())
                },
                |_, _| (),
            )?;
        }
        if let DensityRemoval::KeepLongest { per_node } = params.density_removal {
            let v = pool.view();
            d::keep_longest(per_node, v.life, v.id, cols.state, bufs.cell_start, bufs.order);
        }
        let adjusted = {
            let rho = [&*bufs.rho, &*bufs.rho_new];
            let mut parts = split_density(cols.prefix(n), &chunks);
            let mut foam = split_foam(pool.live_mut(), &chunks);
            let mut jobs: [Job<(d::DensityColumnsMut, FoamColumns), DensityStats>; MAX_CHUNKS] =
                core::array::from_fn(|_| Job::new((take(&mut parts), take(&mut foam))));
            let k = &k;
            run_jobs(
                runner,
                &mut jobs[..chunks.used],
                |(c, f)| Ok(d::adjust_range(k, rho, c, f)),
                DensityStats::merge,
            )?
        };
        let mut stats = stats.merge(adjusted);
        stats.removed = d::compact(&k, cols.state, pool);
        Ok(stats)
    }

    /// Neighbours, classification and advection (METHOD §7–9).
    fn dynamics<R: Runner>(
        &self,
        runner: &mut R,
        ws: &mut Workspace,
        water: &WaterView,
        dt: f32,
        st: &mut FrameStats,
        timer: &mut Timer,
    ) -> Result<()> {
        let (camera, stages) = (&self.camera, self.stages);
        let wanted = stages.and(
            Stages::CLASSIFY
                .with(Stages::ADVECT)
                .with(Stages::WAVE_CORRECTION)
                .with(Stages::ANGULAR_MOMENTUM),
        );
        let n = ws.foam().len();
        let (grid_layout, water_grid_layout) =
            (ws.layout().grid_layout(), ws.layout().water_grid_layout());
        if !(n > 0 && (stages.contains(Stages::CLASSIFY) || stages.contains(Stages::ADVECT))) {
            let speed_only = stages.and(Stages::SORT_FOAM.with(Stages::NEAR_WATER));
            st.skipped = st.skipped.with(wanted).with(speed_only);
            return Ok(());
        }
        // The strengths of the stages that are off are zero, so advection skips their terms.
        let mut params = self.params;
        if !stages.contains(Stages::WAVE_CORRECTION) {
            params.vorticity_confinement = 0.0;
            params.curvature_force = 0.0;
            params.position_blend = 0.0;
        }
        if !stages.contains(Stages::ANGULAR_MOMENTUM) {
            params.angular_momentum = 0.0;
        }
        let angular = params.angular_momentum > 0.0;
        let confinement = params.vorticity_confinement > 0.0 && stages.contains(Stages::ADVECT);
        let parts = ws.dynamics_parts();
        let foam = parts.foam;
        // Live foam means foam capacity, and step_with checked that the layout was carved for
        // the parameters' sampler: its sample columns here, its grids below.
        let cap = parts.samples.len() / sample_columns(params.water_sampler);
        let (sampler, confinement) = match params.water_sampler {
            WaterSampler::Particles => {
                let grid_layout = grid_layout.ok_or(SAMPLER_MISMATCH)?;
                let np = NeighborParams::from_params(&params, grid_layout.max_cells as u32);
                let (grid_f32, omega) = parts.grid_f32.split_at_mut(grid_layout.f32s());
                let (grid_u32, marks) = parts.grid_u32.split_at_mut(grid_layout.u32s());
                let bufs = NeighborBuffers::carve(grid_layout, grid_u32, grid_f32)?;
                let (grid, grid_stats) = NeighborGrid::build(&np, water, bufs)?;
                st.grid = Some(grid_stats);
                if stages.contains(Stages::SORT_FOAM) {
                    // The sample columns are free until the sampling below writes them.
                    let scratch: &mut [u32] =
                        bytemuck::cast_slice_mut(&mut parts.samples[..5 * cap]);
                    let (keys, r) = scratch.split_at_mut(cap);
                    let (order, r) = r.split_at_mut(cap);
                    let (tmp, gather) = r.split_at_mut(2 * cap);
                    let v = foam.view();
                    if grid.cell_order([v.x, v.y, v.z], keys, order, tmp)? {
                        foam.apply_order(order, gather);
                        st.ran = st.ran.with(Stages::SORT_FOAM);
                    } else {
                        st.skipped = st.skipped.with(Stages::SORT_FOAM);
                    }
                }
                timer.lap(runner, st, Timed::Neighbors);
                // |ω_j| of the water, for η at the foam (METHOD §9a), in chunks of sorted
                // particles; not in a pile, where it would cost (particles in a cell)² (see
                // FrameStats).
                st.vorticity_too_dense =
                    confinement && grid_stats.mean_candidates() > MAX_MEAN_CANDIDATES;
                let confinement = confinement && !st.vorticity_too_dense;
                let grid = if confinement {
                    let m = grid.len();
                    let (body, pad) = omega[..m + PAD].split_at_mut(m);
                    pad.fill(0.0);
                    // Only the water within reach of some foam particle (METHOD §9a needs
                    // |ω_j| there).
                    let (seen, near) = marks.split_at_mut(marks.len() / 2);
                    let v = foam.view();
                    grid.cells_near([v.x, v.y, v.z], seen, near)?;
                    st.water_vorticity = Some(water_vorticity(runner, &grid, body, near)?);
                    timer.lap(runner, st, Timed::Vorticity);
                    grid.with_water_vorticity(&omega[..m + PAD])?
                } else {
                    grid
                };
                if stages.contains(Stages::NEAR_WATER) {
                    st.skipped = st.skipped.with(Stages::NEAR_WATER);
                }
                (Sampler::Particles(grid), confinement)
            }
            WaterSampler::Grid => {
                let layout = water_grid_layout.ok_or(SAMPLER_MISMATCH)?;
                let v = foam.view();
                let near = stages.contains(Stages::NEAR_WATER)
                    && n <= NEAR_FOAM_PER_WATER.saturating_mul(water.len());
                if near {
                    st.ran = st.ran.with(Stages::NEAR_WATER);
                } else if stages.contains(Stages::NEAR_WATER) {
                    st.skipped = st.skipped.with(Stages::NEAR_WATER);
                }
                let near = near.then_some([v.x, v.y, v.z]);
                let (grid, stats) = build_water_grid(
                    runner,
                    &WaterGridParams::from_params(&params, layout.max_nodes),
                    water,
                    WaterGridBuffers::carve(layout, parts.water_grid_u32, parts.water_grid_f32)?,
                    confinement,
                    near,
                    |r, stage| timer.lap(r, st, stage),
                )?;
                st.water_grid = Some(stats);
                if stages.contains(Stages::SORT_FOAM) {
                    // Measured: no gain for eight node reads per foam particle over a pool in
                    // emission order, ≈ 20 ms cost at 10⁶ foam (benches/RESULTS.md).
                    st.skipped = st.skipped.with(Stages::SORT_FOAM);
                }
                (Sampler::Grid(grid), confinement)
            }
        };
        let chunks = Chunks::new(n, runner.chunks());
        let mut cols = parts.samples.chunks_exact_mut(cap).map(|c| &mut c[..n]);
        let mut col = || cols.next().expect("the sampler's sample columns");
        let (vx, vy, vz, weight) = (col(), col(), col(), col());
        let (qx, qy, qz, ex, ey, ez) = (col(), col(), col(), col(), col(), col());
        // Empty for the grid sampler, whose parameters cannot ask for METHOD §13.
        let mut col = || cols.next().unwrap_or_default();
        let (ox, oy, oz, cx, cy, cz) = (col(), col(), col(), col(), col(), col());
        let count = &mut parts.sample_count[..n];
        {
            let view = foam.view();
            let [mut px, mut py, mut pz] = [view.x, view.y, view.z].map(|c| chunks.shared(c));
            let [mut vx, mut vy, mut vz, mut w] =
                [&mut *vx, &mut *vy, &mut *vz, &mut *weight].map(|c| chunks.split(c));
            let [mut ox, mut oy, mut oz, mut cx, mut cy, mut cz] =
                [&mut *ox, &mut *oy, &mut *oz, &mut *cx, &mut *cy, &mut *cz]
                    .map(|c| chunks.split(c));
            let [mut qx, mut qy, mut qz, mut ex, mut ey, mut ez] =
                [&mut *qx, &mut *qy, &mut *qz, &mut *ex, &mut *ey, &mut *ez]
                    .map(|c| chunks.split(c));
            let mut counts = chunks.split(&mut *count);
            let mut jobs: [Job<SampleJob, SampleStats>; MAX_CHUNKS] = core::array::from_fn(|_| {
                let angular_out = AngularMut {
                    omega: [take(&mut ox), take(&mut oy), take(&mut oz)],
                    centre_offset: [take(&mut cx), take(&mut cy), take(&mut cz)],
                };
                Job::new(SampleJob {
                    points: [take(&mut px), take(&mut py), take(&mut pz)],
                    out: SamplesMut {
                        vel: [take(&mut vx), take(&mut vy), take(&mut vz)],
                        count: take(&mut counts),
                        weight: take(&mut w),
                        vorticity: confinement
                            .then(|| [take(&mut qx), take(&mut qy), take(&mut qz)]),
                        eta: confinement.then(|| [take(&mut ex), take(&mut ey), take(&mut ez)]),
                        angular: angular.then_some(angular_out),
                    },
                })
            });
            let jobs = &mut jobs[..chunks.used];
            st.samples = Some(run_jobs(
                runner,
                jobs,
                |j| sampler.sample(j.points, &mut j.out),
                SampleStats::merge,
            )?);
        }
        timer.lap(runner, st, Timed::Neighbors);
        let water_vel = [&*vx, &*vy, &*vz];
        let u = crate::classify::speed_scale(&params, water);
        st.speed_scale = u;

        if stages.contains(Stages::CLASSIFY) {
            let cols = foam.live_mut();
            let [mut wx, mut wy, mut wz] = water_vel.map(|c| chunks.shared(c));
            let [mut fx, mut fy, mut fz] =
                [&*cols.vx, &*cols.vy, &*cols.vz].map(|c| chunks.shared(c));
            let mut nb = chunks.shared(&*count);
            let mut kinds = chunks.split(cols.kind);
            let mut jobs: [Job<ClassifyJob, ClassifyStats>; MAX_CHUNKS] =
                core::array::from_fn(|_| {
                    Job::new(ClassifyJob {
                        input: ClassifyInput {
                            water_vel: [take(&mut wx), take(&mut wy), take(&mut wz)],
                            neighbors: take(&mut nb),
                            foam_vel: [take(&mut fx), take(&mut fy), take(&mut fz)],
                        },
                        kind: take(&mut kinds),
                    })
                });
            let jobs = &mut jobs[..chunks.used];
            let p = &params;
            st.classify = Some(run_jobs(
                runner,
                jobs,
                |j| crate::classify::classify(p, u, &j.input, j.kind),
                ClassifyStats::merge,
            )?);
            st.ran = st.ran.with(Stages::CLASSIFY);
            timer.lap(runner, st, Timed::Classify);
        }

        if !stages.contains(Stages::ADVECT) {
            st.skipped = st.skipped.with(wanted.without(Stages::CLASSIFY));
            return Ok(());
        }
        let wave = FoamKind::Wave as u8;
        let wave_alive = match st.classify {
            Some(c) => c.by_kind[wave as usize] > 0,
            None => foam.view().kind.contains(&wave),
        };
        if !wave_alive {
            params.vorticity_confinement = 0.0;
            params.curvature_force = 0.0;
            params.position_blend = 0.0;
            params.angular_momentum = 0.0;
            st.skipped = st.skipped.with(wanted.without(Stages::CLASSIFY).without(Stages::ADVECT));
        } else {
            for s in [Stages::WAVE_CORRECTION, Stages::ANGULAR_MOMENTUM] {
                if wanted.contains(s) {
                    st.ran = st.ran.with(s);
                }
            }
        }
        // Curvature for the wave force; the sources may have made it this frame already.
        let curvature_force = params.curvature_force > 0.0 && stages.contains(Stages::CURVATURE);
        if !curvature_force {
            params.curvature_force = 0.0;
        } else if st.curvature.is_none() {
            let maps = parts.maps;
            st.curvature =
                Some(crate::curvature::curvature(camera, &params, &maps, parts.curvature)?);
            timer.lap(runner, st, Timed::Curvature);
        }
        let confinement = confinement && params.vorticity_confinement > 0.0;
        if !confinement {
            params.vorticity_confinement = 0.0;
        }
        let maps = parts.maps;
        let shape = curvature_force.then_some(SurfaceShape {
            curvature: &*parts.curvature.curvature,
            normal: [
                &*parts.curvature.normal_x,
                &*parts.curvature.normal_y,
                &*parts.curvature.normal_z,
            ],
        });
        let [mut wx, mut wy, mut wz] = water_vel.map(|c| chunks.shared(c));
        let [mut ax, mut ay, mut az] = [&*ox, &*oy, &*oz].map(|c| chunks.shared(c));
        let [mut qx, mut qy, mut qz, mut ex, mut ey, mut ez] =
            [&*qx, &*qy, &*qz, &*ex, &*ey, &*ez].map(|c| chunks.shared(c));
        let mut foam_chunks = split_foam(foam.live_mut(), &chunks);
        let mut jobs: [Job<AdvectJob, AdvectStats>; MAX_CHUNKS] = core::array::from_fn(|_| {
            let water_vel = [take(&mut wx), take(&mut wy), take(&mut wz)];
            let omega = [take(&mut ax), take(&mut ay), take(&mut az)];
            let vorticity = [take(&mut qx), take(&mut qy), take(&mut qz)];
            let eta = [take(&mut ex), take(&mut ey), take(&mut ez)];
            Job::new(AdvectJob {
                input: AdvectInput {
                    water_vel,
                    vorticity: confinement.then_some(vorticity),
                    vorticity_gradient: confinement.then_some(eta),
                    angular_velocity: angular.then_some(omega),
                    maps,
                    shape,
                },
                foam: take(&mut foam_chunks),
            })
        });
        let jobs = &mut jobs[..chunks.used];
        let (p, frame) = (&params, self.frame);
        st.advect = Some(run_jobs(
            runner,
            jobs,
            |j| crate::advect::advect(camera, p, u, frame, dt, &j.input, &mut j.foam),
            AdvectStats::merge,
        )?);
        st.ran = st.ran.with(Stages::ADVECT);
        timer.lap(runner, st, Timed::Advect);
        Ok(())
    }
}

/// A workspace carved for another water sampler than the parameters ask for.
const SAMPLER_MISMATCH: Error = Error::WorkspaceMismatch {
    what: "water sampler (lay the workspace out with Layout::for_sampler)",
};

/// Most foam particles per water particle for which the grid sampler's scatter leaves out the
/// water far from every foam particle ([`crate::water_grid::near_mask`]; the samples are the
/// same bits). Marking costs ≈ 43 instructions per foam particle and a water particle left
/// out saves ≈ 290 (callgrind): on the built-in scene with 10⁶ water and 6·10⁵ foam half the
/// water is far and a frame takes 5.3 % fewer instructions; on the dam break (10 foam per
/// water) marking would cost 1.4 % more.
pub const NEAR_FOAM_PER_WATER: usize = 2;

/// Most mean candidates per water particle ([`GridStats::mean_candidates`]) for which a frame
/// computes the water vorticity of η (METHOD §9a): 20× the ≈ 213 of water at rest spacing.
pub const MAX_MEAN_CANDIDATES: f64 = 4096.0;

/// f32 columns per foam particle of the workspace's water samples for `sampler`: velocity (3),
/// kernel weight, vorticity ω (3) and η = ∇|ω| (3), and for [`WaterSampler::Particles`] the
/// angular velocity ω_L (3) and centre offset (3) of METHOD §13, which the grid sampler does
/// not offer (so its workspace is 6 columns, 24 bytes per foam slot, smaller).
pub(crate) fn sample_columns(sampler: WaterSampler) -> usize {
    match sampler {
        WaterSampler::Particles => 16,
        WaterSampler::Grid => 10,
    }
}

/// [`Params::validate`] and the neighbour grid's own limits on h_k and its kernel constants
/// ([`NeighborParams::validate`]), so a frame with foam cannot fail half-way on them.
pub fn check_params(params: &Params) -> Result<()> {
    params.validate()?;
    NeighborParams::from_params(params, 1).validate()
}

/// Laps of the runner's clock.
struct Timer(Option<u64>);

impl Timer {
    fn start<R: Runner>(runner: &R) -> Self {
        Self(runner.now_ns())
    }

    fn lap<R: Runner>(&mut self, runner: &R, st: &mut FrameStats, stage: Timed) {
        let now = runner.now_ns();
        if let (Some(t0), Some(t1)) = (self.0, now) {
            st.times_ns[stage as usize] += t1.saturating_sub(t0);
        }
        self.0 = now;
    }
}

/// A chunk's input and, once run, its result.
struct Job<T, S> {
    input: T,
    out: Option<Result<S>>,
}

impl<T, S> Job<T, S> {
    fn new(input: T) -> Self {
        Self { input, out: None }
    }
}

/// Runs `f` on every job through `runner` and merges the results in chunk order (the first
/// error wins).
fn run_jobs<R: Runner, T: Send, S: Send + Default>(
    runner: &mut R,
    jobs: &mut [Job<T, S>],
    f: impl Fn(&mut T) -> Result<S> + Sync,
    merge: fn(S, S) -> S,
) -> Result<S> {
    runner.for_each(jobs, |j| j.out = Some(f(&mut j.input)));
    jobs.iter_mut()
        .try_fold(S::default(), |acc, j| Ok(merge(acc, j.out.take().expect("every job ran")?)))
}

/// Ageing and deletion (METHOD §11) in particle chunks through `runner`: each chunk ages and
/// compacts its own particles, then the survivors of the later chunks move down behind the
/// earlier ones, which is the order one compaction of the whole pool gives.
fn lifetime<R: Runner>(
    runner: &mut R,
    ws: &mut Workspace,
    params: &Params,
    dt: f32,
    domain: &Domain,
) -> Result<LifetimeStats> {
    let k = crate::lifetime::AgeConsts::<f32>::new(params, dt)?;
    let pool = ws.dynamics_parts().foam;
    let chunks = Chunks::new(pool.len(), runner.chunks());
    let mut kept = [(0, 0); MAX_CHUNKS];
    let mut stats = LifetimeStats::default();
    {
        let mut cols = split_foam(pool.live_mut(), &chunks);
        let mut jobs: [(FoamColumns, LifetimeStats); MAX_CHUNKS] =
            core::array::from_fn(|_| (take(&mut cols), LifetimeStats::default()));
        let jobs = &mut jobs[..chunks.used];
        runner.for_each(jobs, |(c, s)| *s = crate::lifetime::age_chunk(&k, domain, c));
        for (c, (_, s)) in jobs.iter().enumerate() {
            kept[c] = (c * chunks.per, s.alive);
            stats = stats.merge(*s);
        }
    }
    pool.join_chunks(runner, &kept[..chunks.used]);
    ws.sync_foam_len();
    Ok(stats)
}

/// |ω_j| of the sorted water particles into `out` (one entry each), those outside the cells
/// `near` marks 0, in chunks of sorted indices through `runner`.
fn water_vorticity<R: Runner>(
    runner: &mut R,
    grid: &NeighborGrid,
    out: &mut [f32],
    near: &[u32],
) -> Result<SampleStats> {
    let chunks = Chunks::new(out.len(), runner.chunks());
    let mut pieces = chunks.split(out);
    let mut jobs: [Job<(usize, &mut [f32]), SampleStats>; MAX_CHUNKS] =
        core::array::from_fn(|k| Job::new((k * chunks.per, take(&mut pieces))));
    run_jobs(
        runner,
        &mut jobs[..chunks.used],
        |(start, out)| grid.water_vorticity(*start, out, Some(near)),
        SampleStats::merge,
    )
}

/// The water sampler of a frame ([`WaterSampler`]).
enum Sampler<'a> {
    Particles(NeighborGrid<'a>),
    Grid(WaterGrid<'a>),
}

impl Sampler<'_> {
    fn sample(&self, points: [&[f32]; 3], out: &mut SamplesMut) -> Result<SampleStats> {
        match self {
            Sampler::Particles(g) => g.sample(points, out),
            Sampler::Grid(g) => g.sample(points, out),
        }
    }
}

/// The grid sampler's nodes (METHOD §8, [`crate::water_grid`]) through `runner`: the bins in
/// up to [`wg::BIN_CHUNKS`] index ranges, the even slabs in parallel (each job first clearing
/// its node planes), then the odd slabs, then C_n for the count and A_n for η when
/// `vorticity`, in z-plane chunks; with `near` points, over the near bricks' rows only (the
/// module docs of `water_grid`);
/// `lap(runner, stage)` after the count ([`Timed::Neighbors`]) and after A_n
/// ([`Timed::Vorticity`]). Any split gives the same bits (the module docs of `water_grid`).
/// [`WaterGrid::build_with`] is this without the laps.
pub(crate) fn build_water_grid<'b, R: Runner>(
    runner: &mut R,
    params: &WaterGridParams,
    water: &WaterView,
    bufs: WaterGridBuffers<'b>,
    vorticity: bool,
    near: Option<[&[f32]; 3]>,
    mut lap: impl FnMut(&R, Timed),
) -> Result<(WaterGrid<'b>, wg::WaterGridStats)> {
    let WaterGridBuffers { slab_start, order, nodes, omega, count } = bufs;
    let g = wg::bin_geometry(params, water)?;
    let small = |buffer, needed, got| Err(Error::BufferTooSmall { buffer, needed, got });
    if nodes.len() < wg::NODE_FLOATS * g.nodes() {
        return small("water grid nodes", wg::NODE_FLOATS * g.nodes(), nodes.len());
    }
    if omega.len().min(count.len()) < g.nodes() {
        return small("water grid omega and count", g.nodes(), omega.len().min(count.len()));
    }
    let n = water.len();
    // Near the query points only the rows of near bricks are cleared and filtered, which
    // needs the bricks' spans kept past the scatter in the bins' order buffer.
    let span_len = 2 * g.brick_rows();
    let restrict = near.is_some() && order.len() >= span_len;
    // The bricks near the query points and the spans to clear, in the C_n buffer (free until
    // the box filter).
    let (clear_spans, count_bytes) = {
        let (head, rest) = count.split_at_mut(if restrict { span_len } else { 0 });
        (bytemuck::cast_slice_mut::<f32, u32>(head), bytemuck::cast_slice_mut::<f32, u8>(rest))
    };
    let near = match near {
        Some(points) => Some(near_bricks(runner, &g, points, count_bytes)?),
        None => None,
    };
    let clear = match near {
        Some(mask) if restrict => {
            wg::brick_spans(&g, mask, true, clear_spans)?;
            wg::Columns::spans(&g, clear_spans)?
        }
        _ => wg::Columns::all(&g),
    };
    // The bins in up to BIN_CHUNKS index ranges at once, each with its own slab table.
    let chunks = Chunks::new(n, runner.chunks().min(wg::BIN_CHUNKS));
    let layout = wg::WaterGridLayout::new(n, params.max_nodes);
    wg::check_bins(&layout, chunks.used, slab_start.len(), order.len())?;
    let invalid = {
        let tables = Chunks { per: g.slabs() + 1, used: chunks.used };
        let mut orders = chunks.split(&mut order[..n]);
        let mut tabs = tables.split(slab_start);
        let mut jobs: [Job<BinJob, usize>; MAX_CHUNKS] = core::array::from_fn(|k| {
            Job::new(BinJob {
                start: k * chunks.per,
                table: take(&mut tabs),
                order: take(&mut orders),
            })
        });
        run_jobs(
            runner,
            &mut jobs[..chunks.used],
            |j| Ok(wg::bin_chunk(&g, water, j.start, j.table, j.order)),
            |a, b| a + b,
        )?
    };
    let mut stats = wg::WaterGridStats::new(params, &g, n, invalid);
    stats.near_rows = restrict;
    let bins = wg::WaterBins {
        params: *params,
        geometry: g,
        chunks: chunks.used,
        slab_start,
        order: &order[..n],
        near,
    };
    let nodes = &mut nodes[..wg::NODE_FLOATS * g.nodes()];
    let slabs = g.slabs();
    let pairs = slabs.div_ceil(2);
    let pair_len = 2 * wg::SLAB_PLANES * wg::NODE_FLOATS * g.plane();
    let per = pairs.div_ceil(runner.chunks().clamp(1, MAX_CHUNKS));
    let pieces = Chunks { per: per * pair_len, used: pairs.div_ceil(per) };
    for odd in [0, 1] {
        let offset = (odd * wg::SLAB_PLANES * wg::NODE_FLOATS * g.plane()).min(nodes.len());
        let mut split = pieces.split(&mut nodes[offset..]);
        let mut jobs: [Job<(usize, &mut [f32]), usize>; MAX_CHUNKS] =
            core::array::from_fn(|k| Job::new((k * per, take(&mut split))));
        stats.far += run_jobs(
            runner,
            &mut jobs[..pieces.used],
            |(first_pair, piece)| {
                let first_plane = (2 * *first_pair + odd) * wg::SLAB_PLANES;
                if odd == 0 {
                    wg::clear_nodes(&g, clear, piece, first_plane);
                }
                let mine =
                    (*first_pair..*first_pair + per).map(|q| 2 * q + odd).filter(|&s| s < slabs);
                bins.scatter(water, mine, piece, first_plane)
            },
            |a, b| a + b,
        )?;
    }
    stats.inserted -= stats.far;
    // The rows the samples read (`near_mask` says which): the near bricks' spans, moved out
    // of the C_n buffer before the box filter writes it.
    let cols = match near {
        Some(mask) if restrict => {
            let spans = &mut order[..span_len];
            wg::brick_spans(&g, mask, false, spans)?;
            wg::Columns::spans(&g, spans)?
        }
        _ => wg::Columns::all(&g),
    };
    let nodes = &*nodes;
    let (omega, count) = (&mut omega[..g.nodes()], &mut count[..g.nodes()]);
    // C_n: the box filter's passes along x, y, z, the middle one in the A_n buffer, which
    // A_n overwrites after.
    by_planes(runner, &g, count, |out, k| wg::mass_box_x(&g, nodes, out, k, cols))?;
    by_planes(runner, &g, omega, |out, k| wg::mass_box_y(&g, count, out, k, cols))?;
    by_planes(runner, &g, count, |out, k| wg::mass_box_z(&g, omega, out, k, cols))?;
    lap(runner, Timed::Neighbors);
    let omega = if vorticity {
        by_planes(runner, &g, omega, |out, k| wg::node_vorticity(params, &g, nodes, out, k, cols))?;
        lap(runner, Timed::Vorticity);
        Some(&*omega)
    } else {
        None
    };
    Ok((WaterGrid { params: *params, geometry: g, nodes, omega, count }, stats))
}

/// The near mask of `points` on `g` ([`wg::near_mask`]) in `bytes`: each chunk of points
/// marks its own bricks ([`wg::mark_points`]), the marks are merged and widened. With at least
/// 6 nodes per axis a brick count is at most nodes/27, so the 4·nodes bytes of the C_n buffer
/// hold the clearing spans (8 bytes per brick row), the mask and [`wg::BIN_CHUNKS`] marks.
fn near_bricks<'c, R: Runner>(
    runner: &mut R,
    g: &wg::WaterGridGeometry,
    points: [&[f32]; 3],
    bytes: &'c mut [u8],
) -> Result<&'c [u8]> {
    let bricks = g.brick_count();
    let (mask, marks) = bytes.split_at_mut(bricks);
    let chunks = Chunks::new(points[0].len(), runner.chunks().min(wg::BIN_CHUNKS));
    {
        let per_chunk = Chunks { per: bricks, used: chunks.used };
        let mut tables = per_chunk.split(&mut marks[..bricks * chunks.used]);
        let [mut px, mut py, mut pz] = points.map(|c| chunks.shared(c));
        let mut jobs: [Job<MarkJob, ()>; MAX_CHUNKS] = core::array::from_fn(|_| {
            Job::new(([take(&mut px), take(&mut py), take(&mut pz)], take(&mut tables)))
        });
        run_jobs(
            runner,
            &mut jobs[..chunks.used],
            |(p, marks)| {
                marks.fill(0);
                wg::mark_points(g, *p, marks)
            },
            |_, _| (),
        )?;
    }
    let (first, rest) = marks.split_at_mut(bricks);
    if chunks.used == 0 {
        first.fill(0);
    }
    for other in rest[..bricks * chunks.used.saturating_sub(1)].chunks_exact(bricks) {
        first.iter_mut().zip(other).for_each(|(a, &b)| *a |= b);
    }
    wg::near_mask(g, first, mask)?;
    Ok(mask)
}

/// One chunk of the near-foam marks: its query points and its bricks.
type MarkJob<'a> = ([&'a [f32]; 3], &'a mut [u8]);

/// One chunk of the grid sampler's bins: water `start..start + order.len()`.
struct BinJob<'a> {
    start: usize,
    table: &'a mut [u32],
    order: &'a mut [u32],
}

/// Runs `f(planes, first_plane)` over `out` (one value per node of `g`) cut into chunks of
/// whole z-planes, through `runner`.
fn by_planes<R: Runner>(
    runner: &mut R,
    g: &wg::WaterGridGeometry,
    out: &mut [f32],
    f: impl Fn(&mut [f32], usize) -> Result<()> + Sync,
) -> Result<()> {
    let plane = g.plane();
    let planes = g.dims[2] as usize;
    let per = planes.div_ceil(runner.chunks().clamp(1, MAX_CHUNKS));
    let bands = Chunks { per: per * plane, used: planes.div_ceil(per) };
    let mut split = bands.split(out);
    let mut jobs: [Job<(usize, &mut [f32]), ()>; MAX_CHUNKS] =
        core::array::from_fn(|k| Job::new((k * per, take(&mut split))));
    run_jobs(runner, &mut jobs[..bands.used], |(first, out)| f(out, *first), |_, _| ())
}

struct SampleJob<'a> {
    points: [&'a [f32]; 3],
    out: SamplesMut<'a>,
}

struct ClassifyJob<'a> {
    input: ClassifyInput<'a>,
    kind: &'a mut [u8],
}

struct AdvectJob<'a> {
    input: AdvectInput<'a>,
    foam: FoamColumns<'a>,
}

/// A cut of `0..n` into at most [`MAX_CHUNKS`] ranges of a multiple of [`CHUNK_ALIGN`].
#[derive(Clone, Copy, Debug)]
pub(crate) struct Chunks {
    pub(crate) per: usize,
    pub(crate) used: usize,
}

impl Chunks {
    pub(crate) fn new(n: usize, want: usize) -> Self {
        let per =
            n.div_ceil(want.clamp(1, MAX_CHUNKS)).next_multiple_of(CHUNK_ALIGN).max(CHUNK_ALIGN);
        Self { per, used: n.div_ceil(per) }
    }

    fn split<'a, T>(&self, s: &'a mut [T]) -> impl Iterator<Item = &'a mut [T]> + use<'a, T> {
        let (per, mut rest) = (self.per, s);
        core::iter::repeat_with(move || {
            let k = per.min(rest.len());
            let (a, b) = core::mem::take(&mut rest).split_at_mut(k);
            rest = b;
            a
        })
        .take(MAX_CHUNKS)
    }

    fn shared<'a, T>(&self, s: &'a [T]) -> impl Iterator<Item = &'a [T]> + use<'a, T> {
        let (per, mut rest) = (self.per, s);
        core::iter::repeat_with(move || {
            let (a, b) = rest.split_at(per.min(rest.len()));
            rest = b;
            a
        })
        .take(MAX_CHUNKS)
    }
}

/// A density band's index and its node rows of ρ and ρ_new.
type BandRho<'a> = (usize, &'a mut [f32], &'a mut [f32]);

/// A density projection job: the chunk's first particle index, its foam, its scratch
/// columns, its part of the band `order` and its band table.
type DensityChunk<'a> =
    (usize, FoamView<'a>, DensityColumnsMut<'a>, &'a mut [u32], &'a mut [u32; MAX_CHUNKS + 1]);

/// The density scratch columns cut into `chunks`.
fn split_density<'a>(
    c: DensityColumnsMut<'a>,
    chunks: &Chunks,
) -> impl Iterator<Item = DensityColumnsMut<'a>> {
    let [mut xp, mut yp, mut zp, mut rho_f] = [c.xp, c.yp, c.zp, c.rho_f].map(|c| chunks.split(c));
    let mut state = chunks.split(c.state);
    core::iter::from_fn(move || {
        Some(DensityColumnsMut {
            xp: xp.next()?,
            yp: yp.next()?,
            zp: zp.next()?,
            rho_f: rho_f.next()?,
            state: state.next()?,
        })
    })
}

/// A foam view cut into `chunks`.
fn split_view<'a>(v: &FoamView<'a>, chunks: &Chunks) -> impl Iterator<Item = FoamView<'a>> {
    let [mut x, mut y, mut z, mut vx, mut vy, mut vz, mut life, mut age] =
        [v.x, v.y, v.z, v.vx, v.vy, v.vz, v.life, v.age].map(|c| chunks.shared(c));
    let (mut kind, mut id) = (chunks.shared(v.kind), chunks.shared(v.id));
    core::iter::from_fn(move || {
        Some(FoamView {
            x: x.next()?,
            y: y.next()?,
            z: z.next()?,
            vx: vx.next()?,
            vy: vy.next()?,
            vz: vz.next()?,
            life: life.next()?,
            age: age.next()?,
            kind: kind.next()?,
            id: id.next()?,
        })
    })
}

/// The next chunk (every split has [`MAX_CHUNKS`]).
fn take<I: Iterator>(it: &mut I) -> I::Item {
    it.next().expect("MAX_CHUNKS chunks")
}

/// The live foam columns cut into `chunks`.
fn split_foam<'a>(c: FoamColumns<'a>, chunks: &Chunks) -> impl Iterator<Item = FoamColumns<'a>> {
    let per = chunks.per;
    let mut rest = Some(c);
    core::iter::from_fn(move || {
        let c = rest.take()?;
        let k = per.min(c.x.len());
        let (head, tail) = c.split_at(k);
        rest = Some(tail);
        Some(head)
    })
    .take(MAX_CHUNKS)
}
