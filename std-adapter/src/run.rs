//! `froth run`: the pipeline over a solver's particle sequence (issue "real solver data"):
//! read each frame ([`crate::io::Sequence`], |Δv| by id), step [`FoamSim`], write the foam
//! frames, pictures, `stats.csv` and `summary.txt`.

use crate::config::Config;
use crate::error::{Error, Result};
use crate::io::{Fade, FoamFormat, FramePattern, FrameRange, Sequence, write_foam_with};
use crate::render::{self, RenderOptions};
use crate::report::{RunSummary, StatsCsv};
use crate::sim::FoamSim;
use froth_core::FrameStats;
use std::path::PathBuf;
use std::time::Instant;

/// Settings of `froth run` beyond the [`Config`].
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// Input pattern, e.g. `sim/ParticleData_Fluid_#.bgeo` (a run of `#` is the zero-padded
    /// frame number).
    pub input: String,
    /// Output directory (created if missing).
    pub out: PathBuf,
    /// First, last frame and step.
    pub range: FrameRange,
    /// A missing frame inside the range is skipped instead of an error.
    pub skip_missing: bool,
    /// Worker threads (0: one per core).
    pub threads: usize,
    /// Write the foam every k-th frame read (0: none).
    pub foam_every: u32,
    /// Format of the foam files.
    pub format: FoamFormat,
    /// Write pictures every k-th frame read (0: none).
    pub picture_every: u32,
    /// Sync each foam file to disk before renaming it into place (survives a power cut; the
    /// sync is 15–25 ms of a 10⁶-particle BGEO frame's write).
    pub sync: bool,
}

/// What one frame of a run did: the pipeline's stats and how |Δv| was matched.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunFrame {
    /// The frame number of the input file.
    pub number: u32,
    /// The pipeline's stats.
    pub stats: FrameStats,
    /// Particles without a partner in the previous frame (|Δv| = 0 for them).
    pub unmatched: usize,
}

/// Totals of a run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunReport {
    /// Foam files written.
    pub foam_files: usize,
    /// Pictures written.
    pub pictures: usize,
    /// Particles without a partner in the previous frame, summed over frames.
    pub unmatched: u64,
    /// Wall time reading the frames and matching ids, ns.
    pub read_ns: u64,
    /// Wall time writing foam files and pictures, ns.
    pub write_ns: u64,
    /// Counts and stage times (also in `summary.txt`).
    pub run: RunSummary,
}

/// Runs `config` over the frames of `opts.input`. Errors name the file (and the byte offset
/// or line a reader reports) or the setting.
pub fn run(
    config: &Config,
    opts: &RunOptions,
    mut on_frame: impl FnMut(&RunFrame),
) -> Result<RunReport> {
    let pattern = FramePattern::parse(&opts.input)
        .map_err(|e| Error::Setting { name: "input", message: format!("{}: {e}", opts.input) })?;
    let mut seq = Sequence::open(pattern, &opts.range, opts.skip_missing, config.run.dt)?;
    std::fs::create_dir_all(&opts.out).map_err(|e| Error::io(&opts.out, e))?;
    let camera = config.camera()?;
    let params = config.params();
    let mut sim = FoamSim::new(camera, params, config.capacities(), opts.threads)?
        .with_stages(config.stages())
        .with_domain(config.domain());
    let mut csv = StatsCsv::create(&opts.out.join("stats.csv"), &["input_frame", "unmatched"])?;
    let fade = Fade::from_params(&params);
    let render_opts = RenderOptions::default();
    let mut report = RunReport::default();
    report.run.workspace_bytes = sim.workspace_bytes();
    report.run.threads = sim.runner().threads();
    let dt = seq.dt();
    let mut k = 0u32;
    loop {
        let t0 = Instant::now();
        let Some(frame) = seq.next_frame()? else { break };
        report.read_ns += t0.elapsed().as_nanos() as u64;
        let every = |n: u32| n > 0 && k.is_multiple_of(n);
        let view = frame.view()?;
        let stats = sim.step(&view, dt).map_err(|e| match e {
            Error::Core(error) => {
                Error::Frame { path: frame.path.to_owned(), frame: frame.number, error }
            }
            e => e,
        })?;
        let unmatched = frame.matching.unmatched;
        let number = frame.number;
        csv.row_with(&stats, &[number.to_string(), unmatched.to_string()])?;
        report.run.add(&stats);
        report.unmatched += unmatched as u64;
        let ws = sim.workspace();
        let t0 = Instant::now();
        if every(opts.picture_every) {
            let img = render::foam_picture(&camera, &params, &ws.maps(), &ws.foam(), &render_opts)?;
            let path = opts.out.join(format!("foam_{number:04}.png"));
            img.write_png(&path).map_err(|e| Error::io(&path, e))?;
            report.pictures += 1;
        }
        if every(opts.foam_every) {
            let path = opts.out.join(format!("foam_{number:04}.{}", opts.format.extension()));
            write_foam_with(&path, opts.format, &ws.foam(), fade, opts.sync)?;
            report.foam_files += 1;
        }
        report.write_ns += t0.elapsed().as_nanos() as u64;
        on_frame(&RunFrame { number, stats, unmatched });
        k += 1;
    }
    csv.finish()?;
    let per = |ns: u64| ns as f64 * 1e-6 / report.run.frames.max(1) as f64;
    let io = format!(
        "\nms per frame outside the pipeline\n  {:<15} {:8.3}\n  {:<15} {:8.3}\n",
        "read+match",
        per(report.read_ns),
        "write",
        per(report.write_ns)
    );
    let summary = opts.out.join("summary.txt");
    std::fs::write(&summary, report.run.text() + &io).map_err(|e| Error::io(&summary, e))?;
    Ok(report)
}
