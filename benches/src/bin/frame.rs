//! The whole frame on the built-in scene (issue 5 "Benchmarks"): `FoamSim::step` at 1920×1080,
//! h = 2 px, for each water particle count and thread count asked for; the median and spread
//! of ms per stage over the measured frames, peak foam, workspace bytes and the process's peak
//! resident memory. Prints a Markdown table.
//!
//! `cargo run --release -p froth-benches --bin frame -- --particles 100000,1000000 --threads 1,2`
//! (add `RUSTFLAGS="-C target-cpu=x86-64-v3"` for AVX2; the table names the build; `--sampler
//! particles` for the particle sampler of the water instead of the default grid; `--removal
//! random` for METHOD's removal rule instead of the default `random_new_first`).

use clap::Parser;
use froth::scene::{Scene, SceneConfig};
use froth::{FoamSim, WaterFrame};
use froth_core::{Capacities, DensityRemoval, Params, Stages, Timed, WaterSampler};

#[derive(Parser)]
struct Args {
    /// Water particle counts, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "100000,1000000")]
    particles: Vec<usize>,
    /// Thread counts, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    threads: Vec<usize>,
    /// Frames run before measuring (the foam builds up).
    #[arg(long, default_value_t = 30)]
    warm_up: u32,
    /// Frames measured.
    #[arg(long, default_value_t = 20)]
    frames: u32,
    /// Screen width and height.
    #[arg(long, default_value_t = 1920)]
    width: u32,
    #[arg(long, default_value_t = 1080)]
    height: u32,
    /// Foam pool capacity.
    #[arg(long, default_value_t = 1 << 20)]
    foam: usize,
    /// Stages to turn off, comma-separated names of `Stages::NAMED` (e.g. `sort_foam`).
    #[arg(long, value_delimiter = ',')]
    without: Vec<String>,
    /// The water sampler: `grid` (the default of `Params`) or `particles` (SPH per foam
    /// particle).
    #[arg(long, default_value = "grid", value_parser = ["grid", "particles"])]
    sampler: String,
    /// The density removal rule (`density_removal`): `random` or `random_new_first`; the
    /// default of `Params` when not given.
    #[arg(long, value_parser = froth_benches::removal_rule)]
    removal: Option<DensityRemoval>,
}

/// Peak resident set of this process in MiB (Linux; 0 elsewhere).
fn peak_rss_mib() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let kib = status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok());
    kib.unwrap_or(0.0) / 1024.0
}

fn median_and_spread(mut v: Vec<f64>) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[v.len() / 2], v[0], v[v.len() - 1])
}

fn main() -> froth::Result<()> {
    let args = Args::parse();
    let mut stages = Stages::ALL;
    for name in &args.without {
        let Some(bit) = Stages::named(name) else {
            let known: Vec<_> = Stages::names().collect();
            eprintln!("unknown stage `{name}`; the stages are {}", known.join(", "));
            std::process::exit(2);
        };
        stages = stages.without(bit);
    }
    let sampler = match args.sampler.as_str() {
        "particles" => WaterSampler::Particles,
        _ => WaterSampler::Grid,
    };
    let removal = args.removal.unwrap_or(Params::default().density_removal);
    println!(
        "build: {}; water sampler: {}; density removal: {}",
        froth_benches::build_name(),
        args.sampler,
        removal.name()
    );
    if !args.without.is_empty() {
        println!("without: {}", args.without.join(", "));
    }
    print!("| water | threads | foam alive | ");
    for t in Timed::ALL {
        print!("{} | ", t.name());
    }
    println!("total ms (min–max) | workspace MiB | peak RSS MiB |");
    println!("|{}", " --- |".repeat(Timed::COUNT + 6));
    for &n in &args.particles {
        let scene = Scene::try_new(SceneConfig { particles: n, ..SceneConfig::default() })?;
        let camera = scene.default_camera(args.width, args.height, 2.0)?;
        let params = Params {
            water_sampler: sampler,
            density_removal: removal,
            ..Params::for_radius(scene.config().particle_radius())
        };
        let total = args.warm_up + args.frames;
        let mut frames: Vec<WaterFrame> = Vec::with_capacity(total as usize);
        for f in 1..=total {
            let mut w = WaterFrame::default();
            scene.frame(f, &mut w);
            frames.push(w);
        }
        for &threads in &args.threads {
            let caps = Capacities { water: n, triangles: 1 << 19, foam: args.foam };
            let mut sim = FoamSim::new(camera, params, caps, threads)?.with_stages(stages);
            let (mut per_stage, mut totals, mut alive) =
                (vec![Vec::new(); Timed::COUNT], Vec::new(), 0);
            for (i, w) in frames.iter().enumerate() {
                let s = sim.step(&w.view()?, scene.config().frame_dt)?;
                if i as u32 >= args.warm_up {
                    for (k, &ns) in s.times_ns.iter().enumerate() {
                        per_stage[k].push(ns as f64 * 1e-6);
                    }
                    totals.push(s.total_ns() as f64 * 1e-6);
                    alive = alive.max(s.foam_after());
                }
            }
            print!("| {n} | {threads} | {alive} | ");
            for v in per_stage {
                print!("{:.2} | ", median_and_spread(v).0);
            }
            let (m, lo, hi) = median_and_spread(totals);
            println!(
                "{m:.1} ({lo:.1}–{hi:.1}) | {:.0} | {:.0} |",
                sim.workspace_bytes() as f64 / f64::from(1 << 20),
                peak_rss_mib()
            );
        }
    }
    Ok(())
}
