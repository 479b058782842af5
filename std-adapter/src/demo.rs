//! The main job on the built-in scene: `froth demo`.

use crate::error::{Error, Result};
use crate::par::{ProjectSplat, StageTimes};
use crate::picture;
use crate::scene::{Scene, SceneConfig};
use crate::{OwnedWorkspace, WaterFrame};
use froth_core::lifetime::Domain;
use froth_core::{
    Capacities, DynamicsStats, FoamKind, Params, ProjectStats, SourceStats, SplatStats,
};
use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Settings of a demo run.
#[derive(Clone, Debug)]
pub struct DemoOptions {
    /// Output directory (created if missing).
    pub out: PathBuf,
    /// Frames to run.
    pub frames: u32,
    /// Water particles of the built-in scene.
    pub particles: usize,
    /// Screen width W in pixels.
    pub width: u32,
    /// Screen height H in pixels.
    pub height: u32,
    /// Node spacing h in pixels.
    pub spacing: f32,
    /// Worker threads (0: one per core).
    pub threads: usize,
    /// Write pictures every k-th frame (0: none).
    pub picture_every: u32,
    /// Write the live foam as PLY every k-th frame (0: none). A full pool is 37 MiB a file.
    pub foam_every: u32,
}

impl Default for DemoOptions {
    fn default() -> Self {
        Self {
            out: PathBuf::from("out"),
            frames: 60,
            particles: SceneConfig::default().particles,
            width: 1920,
            height: 1080,
            spacing: 2.0,
            threads: 0,
            picture_every: 1,
            foam_every: 10,
        }
    }
}

/// Wall time of one frame's stages.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FrameTimes {
    /// Projection, binning and splat (threaded).
    pub project_splat: StageTimes,
    /// Curvature (on picture frames) and the source stages: mask, marching squares,
    /// back-projection, emission.
    pub sources: Duration,
    /// Neighbour grid, water sampling, classification, advection and lifetime.
    pub dynamics: Duration,
}

impl FrameTimes {
    /// Sum of every stage.
    pub fn total(&self) -> Duration {
        let p = &self.project_splat;
        p.project + p.compact + p.splat + self.sources + self.dynamics
    }

    fn add(&mut self, o: &FrameTimes) {
        self.project_splat.project += o.project_splat.project;
        self.project_splat.compact += o.project_splat.compact;
        self.project_splat.splat += o.project_splat.splat;
        self.sources += o.sources;
        self.dynamics += o.dynamics;
    }
}

/// What one frame did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameReport {
    /// Frame number.
    pub frame: u32,
    /// Projection counts.
    pub project: ProjectStats,
    /// Splat counts.
    pub splat: SplatStats,
    /// Source counts: candidates, triangles, emitted foam.
    pub sources: SourceStats,
    /// Foam dynamics: classification, advection, deaths.
    pub dynamics: DynamicsStats,
    /// Foam alive at the end of the frame.
    pub alive: usize,
    /// Wall time per stage.
    pub times: FrameTimes,
}

impl FrameReport {
    /// One line: particles in, culled, nodes touched, candidates, triangles, foam, ms per stage.
    pub fn summary(&self) -> String {
        let ms = |d: Duration| d.as_secs_f64() * 1e3;
        let (s, t) = (&self.sources, &self.times.project_splat);
        let k = &self.dynamics.classify.by_kind;
        format!(
            "frame {:4}: {} in, {} culled, {} nodes touched in {} tiles, {} candidates, {} triangles, \
             {} foam emitted ({} dropped), {} alive ({} wave, {} surface, {} spray); \
             project+bin {:.2} ms, compact {:.2} ms, splat {:.2} ms, sources {:.2} ms, dynamics {:.2} ms",
            self.frame,
            self.project.input,
            self.project.culled(),
            self.splat.node_hits,
            self.splat.tiles_occupied,
            s.candidates.candidates,
            s.march.stored,
            s.emit.emitted,
            s.emit.dropped(),
            self.alive,
            k[FoamKind::Wave as usize],
            k[FoamKind::Surface as usize],
            k[FoamKind::Spray as usize],
            ms(t.project),
            ms(t.compact),
            ms(t.splat),
            ms(self.times.sources),
            ms(self.times.dynamics),
        )
    }
}

/// Totals of a demo run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DemoSummary {
    /// Frames run.
    pub frames: u32,
    /// Pictures written.
    pub pictures: usize,
    /// Foam files written.
    pub foam_files: usize,
    /// Foam particles emitted over the run.
    pub emitted: usize,
    /// Bytes of the workspace.
    pub workspace_bytes: usize,
    /// Summed stage times.
    pub times: FrameTimes,
}

/// Triangles the demo's workspace holds per frame.
pub const DEMO_TRIANGLES: usize = 1 << 19;
/// Foam particles the demo's workspace holds.
pub const DEMO_FOAM: usize = 1 << 20;

/// The box foam must stay in: the scene's water with a 1 m margin, up to 5 m above rest level.
fn scene_domain(c: &SceneConfig) -> Domain {
    let (hx, hz) = (0.5 * c.domain[0] + 1.0, 0.5 * c.domain[1] + 1.0);
    Domain { min: [-hx, -c.depth - 1.0, -hz], max: [hx, 5.0, hz] }
}

/// Runs the built-in scene for `opts.frames` frames. Every frame it projects and splats the
/// water (threaded), then runs the source stages (METHOD §2–6) and writes one `stats.csv`
/// row; every `picture_every` frames it writes `depth_NNNN.png` (with the frame's foam drawn
/// on it), `accel_NNNN.png` and `sources_NNNN.png` (candidates coloured by curvature), and
/// every `foam_every` frames the live foam as `foam_NNNN.ply`. Foam lives across frames: after emission it is classified,
/// advected and aged (METHOD §7–11) inside the scene's domain. `on_frame` sees each frame's
/// report (the CLI prints it and advances its progress bar).
pub fn run_demo(opts: &DemoOptions, mut on_frame: impl FnMut(&FrameReport)) -> Result<DemoSummary> {
    if opts.frames == 0 {
        return Err(Error::Setting { name: "frames", message: "must be at least 1".into() });
    }
    std::fs::create_dir_all(&opts.out).map_err(|e| Error::io(&opts.out, e))?;
    let scene =
        Scene::try_new(SceneConfig { particles: opts.particles, ..SceneConfig::default() })?;
    let params = Params::for_radius(scene.config().particle_radius());
    let camera = scene.default_camera(opts.width, opts.height, opts.spacing)?;
    let caps = Capacities { water: opts.particles, triangles: DEMO_TRIANGLES, foam: DEMO_FOAM };
    let mut owned = OwnedWorkspace::for_camera(&camera, caps)?;
    let dt = scene.config().frame_dt;
    let domain = scene_domain(scene.config());
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(opts.threads)
        .build()
        .map_err(|e| Error::Setting { name: "threads", message: e.to_string() })?;
    let csv_path = opts.out.join("stats.csv");
    let mut csv = std::io::BufWriter::new(
        std::fs::File::create(&csv_path).map_err(|e| Error::io(&csv_path, e))?,
    );
    let io = |e| Error::io(&csv_path, e);
    writeln!(
        csv,
        "frame,particles,kept,invalid,behind,degenerate,outside,node_hits,node_writes,tiles_occupied,\
         candidates,triangles,triangles_rejected,triangles_overflowed,foam_requested,foam_emitted,foam_dropped,\
         foam_alive,wave,surface,spray,died,left_domain,project_bin_ms,compact_ms,splat_ms,sources_ms,dynamics_ms"
    )
    .map_err(io)?;
    let mut driver = ProjectSplat::new();
    let mut water = WaterFrame::default();
    let mut summary = DemoSummary { workspace_bytes: owned.bytes(), ..DemoSummary::default() };
    for frame in 1..=opts.frames {
        let every = |k: u32| k > 0 && (frame - 1) % k == 0;
        let (pictures, foam_file) = (every(opts.picture_every), every(opts.foam_every));
        scene.frame(frame, &mut water);
        let mut ws = owned.workspace();
        let view = water.view()?;
        let (project, splat) = pool.install(|| driver.run(&mut ws, &camera, &params, &view))?;
        let t0 = Instant::now();
        let (_, sources) = ws.sources(&camera, &params, frame as u64, None, pictures)?;
        let t1 = Instant::now();
        let dynamics = ws.dynamics(&camera, &params, &view, frame as u64, dt, &domain)?;
        let times =
            FrameTimes { project_splat: driver.times, sources: t1 - t0, dynamics: t1.elapsed() };
        let alive = ws.foam().len();
        let report = FrameReport { frame, project, splat, sources, dynamics, alive, times };
        let (p, t, s) = (&project, &times.project_splat, &sources);
        let ms = |d: Duration| d.as_secs_f64() * 1e3;
        writeln!(
            csv,
            "{frame},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{:.4},{:.4},{:.4},{:.4},{:.4}",
            p.input,
            p.kept,
            p.invalid,
            p.behind,
            p.degenerate,
            p.outside,
            splat.node_hits,
            splat.node_writes,
            splat.tiles_occupied,
            s.candidates.candidates,
            s.march.stored,
            s.march.depth_rejected,
            s.march.overflowed,
            s.emit.requested,
            s.emit.emitted,
            s.emit.dropped(),
            alive,
            dynamics.classify.by_kind[FoamKind::Wave as usize],
            dynamics.classify.by_kind[FoamKind::Surface as usize],
            dynamics.classify.by_kind[FoamKind::Spray as usize],
            dynamics.lifetime.died.iter().sum::<usize>(),
            dynamics.lifetime.left_domain,
            ms(t.project),
            ms(t.compact),
            ms(t.splat),
            ms(times.sources),
            ms(times.dynamics),
        )
        .map_err(io)?;
        summary.times.add(&times);
        summary.emitted += s.emit.emitted;
        if pictures {
            let maps = ws.maps();
            let foam = ws.foam();
            let mut depth = picture::depth_image(&maps);
            picture::overlay_foam(&mut depth, &camera, &foam);
            let kappa_ref = 1.0 / (4.0 * params.particle_radius);
            let sources_img =
                picture::sources_image(&maps, &ws.candidates(), Some(ws.curvature()), kappa_ref);
            for (name, img) in [
                ("depth", depth),
                ("accel", picture::accel_image(&maps, params.accel_threshold)),
                ("sources", sources_img),
            ] {
                let path = opts.out.join(format!("{name}_{frame:04}.png"));
                img.write_png(&path).map_err(|e| Error::io(&path, e))?;
                summary.pictures += 1;
            }
        }
        if foam_file {
            let path = opts.out.join(format!("foam_{frame:04}.ply"));
            let fade = crate::io::Fade::from_params(&params);
            crate::io::write_foam(&path, crate::io::FoamFormat::Ply, &ws.foam(), fade)?;
            summary.foam_files += 1;
        }
        summary.frames = frame;
        on_frame(&report);
    }
    csv.flush().map_err(io)?;
    Ok(summary)
}
