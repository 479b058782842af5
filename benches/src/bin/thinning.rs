//! The visual cost of the density removal (METHOD §10 steps 4–6, issue 5 "No visible loss")
//! across its knobs: the built-in scene with removal on and off, for each removal rule
//! (`density_removal`: `random_new_first`, the default, or `random`), ρ_max (`density_max`),
//! clump-spreading step λ_ρ (`density_spread`) and screen size asked for, everything else at
//! its default. Per point: how many fewer foam particles are alive over the
//! second half of the run, and the PSNR of the foam-only pictures (on against off) every
//! quarter of it. `std-adapter/tests/visual_loss.rs` is the default point of this sweep.
//! Prints a Markdown table.
//!
//! `cargo run --release -p froth-benches --bin thinning -- --rho-max 4,32,128 --spread 0.1,0
//! --screen 320x180` (≈ 3 min on 2 cores; 640×360 points take ≈ 1.5 min each). The foam pool
//! grows with the screen (2²¹ at 320×180) so the run without removal is not thinned by it.

use clap::Parser;
use froth::picture::psnr;
use froth::render::{RenderOptions, foam_picture};
use froth::scene::{Scene, SceneConfig};
use froth::{FoamSim, WaterFrame};
use froth_core::{Capacities, DensityRemoval, Params};

#[derive(Parser)]
struct Args {
    /// Removal rules, comma-separated: `random_new_first` or `random`.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "random_new_first",
        value_parser = froth_benches::removal_rule
    )]
    removal: Vec<DensityRemoval>,
    /// ρ_max values, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "4,16,64,128")]
    rho_max: Vec<f32>,
    /// λ_ρ values, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "0.1,0")]
    spread: Vec<f32>,
    /// Screen sizes as WIDTHxHEIGHT, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "320x180,640x360")]
    screen: Vec<String>,
    /// Water particles of the built-in scene.
    #[arg(long, default_value_t = 10_000)]
    particles: usize,
    /// Frames run (pictures every quarter).
    #[arg(long, default_value_t = 100)]
    frames: u32,
    /// Also write every compared picture pair to this directory as PNG
    /// (`WxH_rho<ρ_max>_spread<λ_ρ>_f<frame>_{on,off}.png`), to see where they differ.
    #[arg(long)]
    pictures: Option<std::path::PathBuf>,
}

/// Mean live foam over the second half and the foam-only pictures of each quarter.
struct Run {
    mean_alive: f64,
    pictures: Vec<froth::picture::Image>,
}

fn run(
    scene: &Scene,
    camera: froth_core::Camera,
    params: Params,
    frames: u32,
) -> froth::Result<Run> {
    let n = scene.config().particles;
    // Room for all foam without removal (the emission grows with the screen's area), so "off"
    // is not thinned by a full pool; a warning says when it was.
    let pixels = camera.grid().nodes() as f64 / (161.0 * 91.0);
    let foam = ((1u64 << 21) as f64 * pixels.max(1.0)) as usize;
    let caps = Capacities { water: n, triangles: 1 << 19, foam: foam.next_power_of_two() };
    let mut sim = FoamSim::new(camera, params, caps, 2)?;
    let mut water = WaterFrame::default();
    let (mut alive, mut pictures, mut full) = (0usize, Vec::new(), None);
    for f in 1..=frames {
        scene.frame(f, &mut water);
        let s = sim.step(&water.view()?, scene.config().frame_dt)?;
        if s.dropped() > 0 && full.is_none() {
            full = Some(f);
        }
        if f > frames / 2 {
            alive += s.foam_after();
        }
        if f % (frames / 4).max(1) == 0 {
            let ws = sim.workspace();
            let opts = RenderOptions::foam_only();
            pictures.push(foam_picture(&camera, &params, &ws.maps(), &ws.foam(), &opts)?);
        }
    }
    if let Some(f) = full {
        eprintln!("warning: the pool ({} foam) filled at frame {f}", caps.foam);
    }
    Ok(Run { mean_alive: alive as f64 / f64::from(frames - frames / 2), pictures })
}

fn main() -> froth::Result<()> {
    let args = Args::parse();
    let scene =
        Scene::try_new(SceneConfig { particles: args.particles, ..SceneConfig::default() })?;
    println!("build: {}", froth_benches::build_name());
    println!(
        "| screen | removal | ρ_max | λ_ρ | fewer foam alive | PSNR per quarter (dB) | worst dB |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- |");
    for screen in &args.screen {
        let (w, h) = screen
            .split_once('x')
            .and_then(|(w, h)| Some((w.parse::<u32>().ok()?, h.parse::<u32>().ok()?)))
            .unwrap_or_else(|| {
                eprintln!("--screen wants WIDTHxHEIGHT, got `{screen}`");
                std::process::exit(2)
            });
        let camera = scene.default_camera(w, h, 2.0)?;
        for &spread in &args.spread {
            for &rho in &args.rho_max {
                let base = Params {
                    density_max: rho,
                    density_spread: spread,
                    ..Params::for_radius(scene.config().particle_radius())
                };
                let off_params = Params { density_removal: DensityRemoval::Off, ..base };
                let off = run(&scene, camera, off_params, args.frames)?;
                for &density_removal in &args.removal {
                    let params = Params { density_removal, ..base };
                    let on = run(&scene, camera, params, args.frames)?;
                    let rule = density_removal.name();
                    let db: Vec<f64> = on
                        .pictures
                        .iter()
                        .zip(&off.pictures)
                        .map(|(a, b)| psnr(a, b).expect("one camera, one picture size"))
                        .collect();
                    if let Some(dir) = &args.pictures {
                        std::fs::create_dir_all(dir).map_err(|e| froth::Error::io(dir, e))?;
                        let quarter = (args.frames / 4).max(1);
                        for (q, (a, b)) in on.pictures.iter().zip(&off.pictures).enumerate() {
                            let stem = format!(
                                "{w}x{h}_{rule}_rho{rho}_spread{spread}_f{}",
                                quarter * (q as u32 + 1)
                            );
                            let path = dir.join(format!("{stem}_on.png"));
                            a.write_png(&path).map_err(|e| froth::Error::io(&path, e))?;
                            let path = dir.join(format!("{stem}_off.png"));
                            b.write_png(&path).map_err(|e| froth::Error::io(&path, e))?;
                        }
                    }
                    let worst = db.iter().copied().fold(f64::INFINITY, f64::min);
                    let quarters: Vec<String> = db.iter().map(|d| format!("{d:.1}")).collect();
                    println!(
                        "| {w}×{h} | {rule} | {rho} | {spread} | {:.1} % | {} | {worst:.1} |",
                        100.0 * (1.0 - on.mean_alive / off.mean_alive),
                        quarters.join(" / ")
                    );
                }
            }
        }
    }
    Ok(())
}
