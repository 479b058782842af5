//! Runs the built-in scene for 60 frames on a 960×540 screen and writes the last frame's water
//! and live foam (`froth::render::foam_picture`, default options) to `docs/foam_frame.png`, or
//! to the path given as the first argument:
//!
//! ```sh
//! cargo run --release -p froth --example render_frame
//! ```

use froth::render::{RenderOptions, foam_picture};
use froth::scene::{Scene, SceneConfig};
use froth::{FoamSim, WaterFrame};
use froth_core::{Capacities, Params};
use std::path::PathBuf;
use std::time::Instant;

fn main() -> froth::Result<()> {
    let out =
        std::env::args().nth(1).map_or_else(|| PathBuf::from("docs/foam_frame.png"), PathBuf::from);
    let scene = Scene::try_new(SceneConfig::default())?;
    let c = scene.config();
    let params = Params::for_radius(c.particle_radius());
    // Node spacing 1 px: the same 961×541 nodes as the demo's 1920×1080 screen at 2 px.
    let camera = scene.default_camera(960, 540, 1.0)?;
    let caps = Capacities { water: scene.len(), triangles: 1 << 19, foam: 1 << 20 };
    let mut sim = FoamSim::new(camera, params, caps, 0)?.with_domain(c.foam_domain());
    let mut water = WaterFrame::default();
    for frame in 1..=60 {
        scene.frame(frame, &mut water);
        sim.step(&water.view()?, c.frame_dt)?;
    }
    let ws = sim.workspace();
    let foam = ws.foam();
    let t = Instant::now();
    let img = foam_picture(&camera, &params, &ws.maps(), &foam, &RenderOptions::default())?;
    let ms = t.elapsed().as_secs_f64() * 1e3;
    img.write_png(&out).map_err(|e| froth::Error::io(&out, e))?;
    let [surface, wave, spray] = foam.count_by_kind();
    println!(
        "{}: {}×{}, {} foam ({wave} wave, {surface} surface, {spray} spray), rendered in {ms:.1} ms",
        out.display(),
        img.width,
        img.height,
        foam.len()
    );
    Ok(())
}
