//! The main job on the built-in scene: `froth demo`.

use crate::error::{Error, Result};
use crate::io::{Fade, FoamFormat};
use crate::picture;
use crate::render::{self, RenderOptions};
use crate::report::{RunSummary, StatsCsv};
use crate::scene::{Scene, SceneConfig};
use crate::sim::FoamSim;
use crate::water::WaterFrame;
use crate::writer::{FoamFile, Writer};
use froth_core::{Capacities, FrameStats, Params};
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
    /// Write the live foam as PLY every k-th frame (0: none); 41 bytes per particle.
    pub foam_every: u32,
    /// Most foam particles alive (the pool). The cost of the foam stages grows with it.
    pub foam_capacity: usize,
}

impl Default for DemoOptions {
    fn default() -> Self {
        Self {
            out: PathBuf::from("out"),
            frames: 120,
            particles: SceneConfig::default().particles,
            width: 1920,
            height: 1080,
            spacing: 2.0,
            threads: 0,
            picture_every: 10,
            foam_every: 20,
            foam_capacity: DEMO_FOAM,
        }
    }
}

/// Totals of a demo run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DemoSummary {
    /// Pictures written.
    pub pictures: usize,
    /// Foam files written.
    pub foam_files: usize,
    /// Counts and stage times over the run (also written to `summary.txt`).
    pub run: RunSummary,
}

/// Triangles the demo's workspace holds per frame.
pub const DEMO_TRIANGLES: usize = 1 << 19;
/// Foam particles the demo's workspace holds by default: 2¹⁸, enough that the density stage,
/// not the pool, bounds the visible foam on most frames, and small enough for a two-minute run.
pub const DEMO_FOAM: usize = 1 << 18;

/// Runs the built-in scene for `opts.frames` frames through [`FoamSim`] (every stage of
/// METHOD §0 on `opts.threads` threads) and writes into `opts.out`: one `stats.csv` row per
/// frame; every `picture_every` frames `foam_NNNN.png` (the water and the foam from the camera,
/// [`render::foam_picture`]), `depth_NNNN.png`, `accel_NNNN.png` and `sources_NNNN.png`
/// (candidates, coloured by curvature when the frame computed it); every `foam_every` frames the live foam as `foam_NNNN.ply`; and at the end
/// `summary.txt`. `on_frame` sees each frame's stats (the CLI prints them and advances its
/// progress bar).
pub fn run_demo(opts: &DemoOptions, mut on_frame: impl FnMut(&FrameStats)) -> Result<DemoSummary> {
    if opts.frames == 0 {
        return Err(Error::Setting { name: "frames", message: "must be at least 1".into() });
    }
    std::fs::create_dir_all(&opts.out).map_err(|e| Error::io(&opts.out, e))?;
    let scene =
        Scene::try_new(SceneConfig { particles: opts.particles, ..SceneConfig::default() })?;
    let params = Params::for_radius(scene.config().particle_radius());
    let camera = scene.default_camera(opts.width, opts.height, opts.spacing)?;
    let caps =
        Capacities { water: opts.particles, triangles: DEMO_TRIANGLES, foam: opts.foam_capacity };
    let mut sim =
        FoamSim::new(camera, params, caps, opts.threads)?.with_domain(scene.config().foam_domain());
    let dt = scene.config().frame_dt;
    let mut csv = StatsCsv::create(&opts.out.join("stats.csv"), &[])?;
    let mut water = WaterFrame::default();
    let mut summary = DemoSummary::default();
    let render_opts = RenderOptions::default();
    summary.run.workspace_bytes = sim.workspace_bytes();
    summary.run.threads = sim.runner().threads();
    // Pictures and foam files are written on their own thread while the next frame runs.
    let mut writer = Writer::new();
    let fade = Fade::from_params(&params);
    let ply = FoamFile { format: FoamFormat::Ply, fade, sync: true };
    for frame in 1..=opts.frames {
        let every = |k: u32| k > 0 && (frame - 1) % k == 0;
        scene.frame(frame, &mut water);
        let stats = sim.step(&water.view()?, dt)?;
        csv.row(&stats)?;
        summary.run.add(&stats);
        let ws = sim.workspace();
        if every(opts.picture_every) {
            let maps = ws.maps();
            let foam = render::foam_picture(&camera, &params, &maps, &ws.foam(), &render_opts)?;
            let kappa_ref = 1.0 / (4.0 * params.particle_radius);
            let curvature = stats.curvature.is_some().then(|| ws.curvature());
            let sources_img = picture::sources_image(&maps, &ws.candidates(), curvature, kappa_ref);
            for (name, img) in [
                ("foam", foam),
                ("depth", picture::depth_image(&maps)),
                ("accel", picture::accel_image(&maps, params.accel_threshold)),
                ("sources", sources_img),
            ] {
                writer.picture(opts.out.join(format!("{name}_{frame:04}.png")), img)?;
            }
        }
        if every(opts.foam_every) {
            writer.foam(opts.out.join(format!("foam_{frame:04}.ply")), &ws.foam(), ply)?;
        }
        on_frame(&stats);
    }
    let written = writer.finish()?;
    (summary.pictures, summary.foam_files) = (written.pictures, written.foam_files);
    csv.finish()?;
    summary.run.write(&opts.out.join("summary.txt"))?;
    Ok(summary)
}
