//! [`FoamSim`]: the whole frame pipeline on owned memory and a rayon pool (DESIGN "Threads").
//!
//! Projection and splat run through the banded driver of [`crate::par`]; water sampling,
//! classification and advection run as chunks of the foam pool on the pool's threads (the core
//! cuts the chunks so that the result does not depend on their number); the sources,
//! the neighbour-grid build and the lifetime compaction run on one thread. Every stage's wall
//! time lands in [`FrameStats::times_ns`]. The foam is bit-identical for every thread count and
//! every run. After the first frames froth allocates nothing; the frame enters the pool once,
//! and rayon's job injector allocates one small block per 63 entries (one per 63 frames).

use crate::error::{Error, Result};
use crate::owned::OwnedWorkspace;
use crate::par::ProjectSplat;
use froth_core::lifetime::Domain;
use froth_core::{
    Camera, Capacities, Frame, FrameStats, Layout, Params, Pipeline, ProjectStats, Runner,
    SplatStats, Stages, WaterView, Workspace,
};
use rayon::prelude::*;
use std::sync::Arc;
use std::time::Instant;

/// Chunks per thread, so a thread that finishes early takes another.
const CHUNKS_PER_THREAD: usize = 4;

/// The [`Runner`] of the std adapter: a rayon pool, the banded project+splat driver and a
/// clock.
#[derive(Debug)]
pub struct RayonRunner {
    pool: Arc<rayon::ThreadPool>,
    driver: ProjectSplat,
    origin: Instant,
}

impl RayonRunner {
    /// A runner on `threads` worker threads (0: one per core).
    pub fn new(threads: usize) -> Result<Self> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| Error::Setting { name: "threads", message: e.to_string() })?;
        Ok(Self { pool: Arc::new(pool), driver: ProjectSplat::new(), origin: Instant::now() })
    }

    /// Worker threads.
    pub fn threads(&self) -> usize {
        self.pool.current_num_threads()
    }

    /// The project+splat driver, with the split of its last run's time.
    pub fn project_splat(&self) -> &ProjectSplat {
        &self.driver
    }
}

impl RayonRunner {
    fn in_pool<T: Send>(&self, f: impl FnOnce() -> T + Send) -> T {
        in_pool(&self.pool, f)
    }
}

/// Runs `f` on `pool`: directly when this thread is one of its workers, else by injecting it
/// (rayon's injector allocates a block per 63 injected jobs, so a frame injects once).
fn in_pool<T: Send>(pool: &rayon::ThreadPool, f: impl FnOnce() -> T + Send) -> T {
    if pool.current_thread_index().is_some() { f() } else { pool.install(f) }
}

impl Runner for RayonRunner {
    fn chunks(&self) -> usize {
        // On one thread chunks balance nothing, and cutting (marching squares' bands, the
        // lifetime stage's per-chunk compactions) costs extra passes.
        match self.threads() {
            1 => 1,
            t => t * CHUNKS_PER_THREAD,
        }
    }

    fn for_each<T: Send, F: Fn(&mut T) + Sync>(&mut self, items: &mut [T], task: F) {
        let task = &task;
        // One task per item: rayon's adaptive split would hand a thread a run of items, and
        // the density bands are uneven (one can hold half the counted foam).
        self.in_pool(|| items.par_iter_mut().with_max_len(1).for_each(task));
    }

    fn now_ns(&self) -> Option<u64> {
        Some(self.origin.elapsed().as_nanos() as u64)
    }

    fn project_and_splat(
        &mut self,
        ws: &mut Workspace<'_>,
        camera: &Camera,
        params: &Params,
        water: &WaterView,
    ) -> froth_core::Result<(ProjectStats, SplatStats)> {
        let pool = Arc::clone(&self.pool);
        let driver = &mut self.driver;
        in_pool(&pool, || driver.run(ws, camera, params, water))
    }
}

/// The foam simulation of the std adapter: an owned workspace, the [`Pipeline`] and a
/// [`RayonRunner`]. One [`FoamSim::step`] per water frame.
#[derive(Debug)]
pub struct FoamSim {
    owned: OwnedWorkspace,
    pipeline: Pipeline,
    runner: RayonRunner,
}

impl FoamSim {
    /// A simulation for `camera`, `params` and `capacities` on `threads` threads (0: one per
    /// core), with every stage on and foam allowed everywhere. Errors on invalid parameters, a
    /// layout too large to allocate, or a pool that cannot start.
    pub fn new(
        camera: Camera,
        params: Params,
        capacities: Capacities,
        threads: usize,
    ) -> Result<Self> {
        let pipeline = Pipeline::new(camera, params)?;
        let layout = Layout::new(camera.grid(), capacities).for_sampler(params.water_sampler);
        let owned = OwnedWorkspace::new(layout)?;
        Ok(Self { owned, pipeline, runner: RayonRunner::new(threads)? })
    }

    /// Only these stages may run.
    pub fn with_stages(mut self, stages: Stages) -> Self {
        self.pipeline = self.pipeline.with_stages(stages);
        self
    }

    /// Foam leaving `domain` is deleted (METHOD §11).
    pub fn with_domain(mut self, domain: Domain) -> Self {
        self.pipeline = self.pipeline.with_domain(domain);
        self
    }

    /// Runs one frame of `dt` seconds over `water`.
    pub fn step(&mut self, water: &WaterView, dt: f32) -> Result<FrameStats> {
        self.step_frame(&Frame { water: *water, dt, control: None })
    }

    /// Runs one frame with a control mask (METHOD §13).
    pub fn step_frame(&mut self, frame: &Frame) -> Result<FrameStats> {
        let mut ws = self.owned.workspace();
        let (pipeline, runner) = (&mut self.pipeline, &mut self.runner);
        // One entry into the pool per frame; every stage inside runs on its workers.
        let pool = Arc::clone(&runner.pool);
        Ok(in_pool(&pool, || pipeline.step_with(runner, &mut ws, frame))?)
    }

    /// The workspace after the last step: maps, candidates, triangles, foam.
    pub fn workspace(&mut self) -> Workspace<'_> {
        self.owned.workspace()
    }

    /// The pipeline (camera, parameters, stages, frame counter).
    pub fn pipeline(&self) -> &Pipeline {
        &self.pipeline
    }

    /// The pipeline, to move the camera or change parameters between frames.
    pub fn pipeline_mut(&mut self) -> &mut Pipeline {
        &mut self.pipeline
    }

    /// The runner (thread count, the project+splat split of the last frame).
    pub fn runner(&self) -> &RayonRunner {
        &self.runner
    }

    /// Bytes of the workspace block.
    pub fn workspace_bytes(&self) -> usize {
        self.owned.bytes()
    }
}
