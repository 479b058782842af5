//! `froth run`: the pipeline over a solver's particle sequence (issue "real solver data"):
//! read each frame ([`crate::io::Sequence`], |Δv| by id), step [`FoamSim`], write the foam
//! frames, pictures, `stats.csv` and `summary.txt`.

use crate::config::Config;
use crate::error::{Error, Result};
use crate::io::{Fade, FoamFormat, FramePattern, FrameRange, Sequence};
use crate::render::{self, RenderOptions};
use crate::report::{RunSummary, StatsCsv};
use crate::sim::FoamSim;
use crate::writer::{FoamFile, Writer};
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
    /// Worker threads of the pipeline (0: one per core); [`run`] adds a reader and a writer.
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
    /// Time reading the frames and matching ids, ns, on the reader thread (it reads the
    /// next frame while the pipeline runs this one).
    pub read_ns: u64,
    /// Time writing foam files and pictures, ns, on the writer thread (it writes a frame
    /// while the pipeline runs the next one).
    pub write_ns: u64,
    /// Time the pipeline's thread waited for a frame to be read or for the writer to take
    /// the last frame's files, ns.
    pub wait_ns: u64,
    /// Wall time of the whole run, ns.
    pub wall_ns: u64,
    /// Counts and stage times (also in `summary.txt`).
    pub run: RunSummary,
}

impl RunReport {
    /// The I/O lines of `summary.txt` (ms per frame).
    pub fn io_text(&self) -> String {
        let per = |ns: u64| ns as f64 * 1e-6 / self.run.frames.max(1) as f64;
        format!(
            "\nms per frame outside the pipeline\n  {:<15} {:8.3}   (reader thread)\n  \
             {:<15} {:8.3}   (writer thread)\n  {:<15} {:8.3}   (the pipeline waiting for them)\n  \
             {:<15} {:8.3}\n",
            "read+match",
            per(self.read_ns),
            "write",
            per(self.write_ns),
            "waited",
            per(self.wait_ns),
            "wall",
            per(self.wall_ns),
        )
    }
}

/// Runs `config` over the frames of `opts.input`. Errors name the file (and the byte offset
/// or line a reader reports) or the setting.
///
/// Three threads besides the pipeline's `opts.threads` workers share the work, so that the
/// files cost the pipeline almost nothing: this one steps the pipeline, a reader reads and
/// matches the next frame meanwhile, and a writer writes the previous frame's foam (a copy
/// of the pool) and picture. Output is the same as written in turn; each file is still
/// written to a temporary name and renamed, and the first error (of any of the three) ends
/// the run after the files already handed to the writer are written.
pub fn run(
    config: &Config,
    opts: &RunOptions,
    mut on_frame: impl FnMut(&RunFrame),
) -> Result<RunReport> {
    let started = Instant::now();
    let pattern = FramePattern::parse(&opts.input)
        .map_err(|e| Error::Setting { name: "input", message: format!("{}: {e}", opts.input) })?;
    let seq = Sequence::open(pattern, &opts.range, opts.skip_missing, config.run.dt)?;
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
    let file = FoamFile { format: opts.format, fade, sync: opts.sync };
    let mut writer = Writer::new();
    let mut frames = seq.read_ahead();
    let mut k = 0u32;
    let stepped = (|| -> Result<()> {
        loop {
            let Some(owned) = frames.next_frame()? else { return Ok(()) };
            let frame = owned.frame().expect("the reader sends only frames it read");
            let every = |n: u32| n > 0 && k.is_multiple_of(n);
            let stats = frame.view().map_err(Error::Core).and_then(|v| sim.step(&v, dt));
            let stats = stats.map_err(|e| match e {
                Error::Core(error) => {
                    Error::Frame { path: frame.path.to_owned(), frame: frame.number, error }
                }
                e => e,
            })?;
            let (number, unmatched) = (frame.number, frame.matching.unmatched);
            csv.row_with(&stats, &[number.to_string(), unmatched.to_string()])?;
            report.run.add(&stats);
            report.unmatched += unmatched as u64;
            let ws = sim.workspace();
            if every(opts.picture_every) {
                let img =
                    render::foam_picture(&camera, &params, &ws.maps(), &ws.foam(), &render_opts)?;
                writer.picture(opts.out.join(format!("foam_{number:04}.png")), img)?;
            }
            if every(opts.foam_every) {
                let path = opts.out.join(format!("foam_{number:04}.{}", opts.format.extension()));
                writer.foam(path, &ws.foam(), file)?;
            }
            on_frame(&RunFrame { number, stats, unmatched });
            frames.recycle(owned);
            k += 1;
        }
    })();
    let (read_ns, read_wait_ns) = frames.finish();
    let written = writer.finish();
    stepped?;
    let written = written?;
    csv.finish()?;
    report.read_ns = read_ns;
    report.write_ns = written.write_ns;
    report.wait_ns = read_wait_ns + written.wait_ns;
    report.foam_files = written.foam_files;
    report.pictures = written.pictures;
    report.wall_ns = started.elapsed().as_nanos() as u64;
    let summary = opts.out.join("summary.txt");
    std::fs::write(&summary, report.run.text() + &report.io_text())
        .map_err(|e| Error::io(&summary, e))?;
    Ok(report)
}
