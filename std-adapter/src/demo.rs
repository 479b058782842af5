//! The main job on the built-in scene: `froth demo`.

use crate::error::{Error, Result};
use crate::par::{ProjectSplat, StageTimes};
use crate::picture;
use crate::scene::{Scene, SceneConfig};
use crate::{OwnedWorkspace, WaterFrame};
use froth_core::{Capacities, Params, ProjectStats, SplatStats};
use std::io::Write;
use std::path::PathBuf;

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
        }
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
    /// Wall time per stage.
    pub times: StageTimes,
}

impl FrameReport {
    /// One line: particles in, culled, nodes touched, ms per stage.
    pub fn summary(&self) -> String {
        let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3;
        format!(
            "frame {:4}: {} in, {} culled, {} nodes touched in {} tiles, project {:.2} ms, bin {:.2} ms, splat {:.2} ms",
            self.frame,
            self.project.input,
            self.project.culled(),
            self.splat.node_hits,
            self.splat.tiles_occupied,
            ms(self.times.project),
            ms(self.times.bin),
            ms(self.times.splat),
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
    /// Bytes of the workspace.
    pub workspace_bytes: usize,
    /// Summed stage times.
    pub times: StageTimes,
}

/// Runs the built-in scene for `opts.frames` frames, writing per frame `depth_NNNN.png` and
/// `accel_NNNN.png` (every `picture_every` frames) and one `stats.csv` row; `on_frame` sees
/// each frame's report (the CLI prints it and advances its progress bar).
pub fn run_demo(opts: &DemoOptions, mut on_frame: impl FnMut(&FrameReport)) -> Result<DemoSummary> {
    if opts.frames == 0 {
        return Err(Error::Setting {
            name: "frames",
            message: "must be at least 1".into(),
        });
    }
    std::fs::create_dir_all(&opts.out).map_err(|e| Error::io(&opts.out, e))?;
    let config = SceneConfig {
        particles: opts.particles,
        ..SceneConfig::default()
    };
    let scene = Scene::try_new(config)?;
    let params = Params::for_radius(scene.config().particle_radius());
    let camera = scene.default_camera(opts.width, opts.height, opts.spacing)?;
    let mut owned = OwnedWorkspace::for_camera(
        &camera,
        Capacities {
            water: opts.particles,
        },
    )?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(opts.threads)
        .build()
        .map_err(|e| Error::Setting {
            name: "threads",
            message: e.to_string(),
        })?;
    let csv_path = opts.out.join("stats.csv");
    let mut csv = std::io::BufWriter::new(
        std::fs::File::create(&csv_path).map_err(|e| Error::io(&csv_path, e))?,
    );
    let io = |e| Error::io(&csv_path, e);
    writeln!(csv, "frame,particles,kept,invalid,behind,degenerate,outside,node_hits,node_writes,tiles_occupied,project_ms,bin_ms,splat_ms").map_err(io)?;
    let mut driver = ProjectSplat::new();
    let mut water = WaterFrame::default();
    let mut summary = DemoSummary {
        workspace_bytes: owned.bytes(),
        ..DemoSummary::default()
    };
    for frame in 1..=opts.frames {
        scene.frame(frame, &mut water);
        let mut ws = owned.workspace();
        let view = water.view()?;
        let (project, splat) = pool.install(|| driver.run(&mut ws, &camera, &params, &view))?;
        let report = FrameReport {
            frame,
            project,
            splat,
            times: driver.times,
        };
        let p = &project;
        let t = &report.times;
        writeln!(
            csv,
            "{frame},{},{},{},{},{},{},{},{},{},{:.4},{:.4},{:.4}",
            p.input,
            p.kept,
            p.invalid,
            p.behind,
            p.degenerate,
            p.outside,
            splat.node_hits,
            splat.node_writes,
            splat.tiles_occupied,
            t.project.as_secs_f64() * 1e3,
            t.bin.as_secs_f64() * 1e3,
            t.splat.as_secs_f64() * 1e3
        )
        .map_err(io)?;
        summary.times.project += t.project;
        summary.times.bin += t.bin;
        summary.times.splat += t.splat;
        if opts.picture_every > 0 && (frame - 1) % opts.picture_every == 0 {
            let maps = ws.maps();
            for (name, img) in [
                ("depth", picture::depth_image(&maps)),
                ("accel", picture::accel_image(&maps, params.accel_threshold)),
            ] {
                let path = opts.out.join(format!("{name}_{frame:04}.png"));
                img.write_png(&path).map_err(|e| Error::io(&path, e))?;
                summary.pictures += 1;
            }
        }
        summary.frames = frame;
        on_frame(&report);
    }
    csv.flush().map_err(io)?;
    Ok(summary)
}
