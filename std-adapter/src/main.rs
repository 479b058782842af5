//! The `froth` command-line tool.

use clap::{ArgGroup, Parser, Subcommand};
use froth::config::Config;
use froth::demo::{DemoOptions, run_demo};
use froth::io::{FoamFormat, FrameRange};
use froth::run::RunOptions;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "froth", version, about = "Screen-space foam for particle water (Kim, KCGS 2017)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the built-in breaking-wave scene: screen maps, foam sources and emitted foam of every
    /// frame as PNG pictures and PLY foam files, plus stats.csv.
    Demo {
        /// Output directory.
        #[arg(long, default_value_os_t = DemoOptions::default().out)]
        out: PathBuf,
        /// Frames to run.
        #[arg(long, default_value_t = DemoOptions::default().frames)]
        frames: u32,
        /// Water particles.
        #[arg(long, default_value_t = DemoOptions::default().particles)]
        particles: usize,
        /// Screen width in pixels.
        #[arg(long, default_value_t = DemoOptions::default().width)]
        width: u32,
        /// Screen height in pixels.
        #[arg(long, default_value_t = DemoOptions::default().height)]
        height: u32,
        /// Node spacing h in pixels.
        #[arg(long, default_value_t = DemoOptions::default().spacing)]
        spacing: f32,
        /// Worker threads (0: one per core).
        #[arg(long, default_value_t = DemoOptions::default().threads)]
        threads: usize,
        /// Write pictures every k-th frame (0: none).
        #[arg(long, default_value_t = DemoOptions::default().picture_every)]
        picture_every: u32,
        /// Write the live foam as PLY every k-th frame (0: none; 41 bytes per particle).
        #[arg(long, default_value_t = DemoOptions::default().foam_every)]
        foam_every: u32,
        /// Most foam particles alive.
        #[arg(long, default_value_t = DemoOptions::default().foam_capacity)]
        foam_capacity: usize,
        /// Print no per-frame lines.
        #[arg(long)]
        quiet: bool,
    },
    /// Run froth over a solver's particle sequence (BGEO, VTK or PLY frames): foam frames,
    /// pictures, stats.csv and summary.txt.
    Run {
        /// Input pattern: a run of `#` is the frame number, zero-padded to its width
        /// (e.g. `sim/ParticleData_Fluid_#.bgeo`).
        #[arg(long)]
        input: String,
        /// Config file (`froth config --print-default` writes one); the dam-break defaults
        /// without it.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Output directory.
        #[arg(long, default_value = "out")]
        out: PathBuf,
        /// First frame (default: the first file found).
        #[arg(long)]
        first: Option<u32>,
        /// Last frame (default: the last file found).
        #[arg(long)]
        last: Option<u32>,
        /// Read every k-th frame.
        #[arg(long, default_value_t = 1)]
        step: u32,
        /// Skip frames missing inside the range instead of stopping.
        #[arg(long)]
        skip_missing: bool,
        /// Worker threads of the pipeline (0: one per core); a reader and a writer thread
        /// overlap the files with it.
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Foam file format: bgeo, ply or vtk.
        #[arg(long, default_value = "bgeo", value_parser = parse_format)]
        format: FoamFormat,
        /// Write the foam every k-th frame read (0: none).
        #[arg(long, default_value_t = 1)]
        foam_every: u32,
        /// Write a picture every k-th frame read (0: none).
        #[arg(long, default_value_t = 10)]
        picture_every: u32,
        /// Do not sync each foam file to disk before renaming it into place (faster; a killed
        /// run still leaves no half file, a power cut may).
        #[arg(long)]
        no_sync: bool,
        /// Print no per-frame lines.
        #[arg(long)]
        quiet: bool,
    },
    /// Write the default config file, or check one and print what it resolves to.
    #[command(group(ArgGroup::new("action").required(true).args(["print_default", "check"])))]
    Config {
        /// Write the full default config (every key, with a comment each) to stdout.
        #[arg(long)]
        print_default: bool,
        /// Validate this config file and print its camera, screen grid, stages and capacities.
        #[arg(long, value_name = "FILE")]
        check: Option<PathBuf>,
    },
}

fn main() -> ExitCode {
    match Cli::parse().command {
        Command::Demo {
            out,
            frames,
            particles,
            width,
            height,
            spacing,
            threads,
            picture_every,
            foam_every,
            foam_capacity,
            quiet,
        } => {
            let opts = DemoOptions {
                foam_capacity,
                out,
                frames,
                particles,
                width,
                height,
                spacing,
                threads,
                picture_every,
                foam_every,
            };
            demo(&opts, quiet)
        }
        Command::Config { print_default, check } => config(print_default, check),
        Command::Run {
            input,
            config,
            out,
            first,
            last,
            step,
            skip_missing,
            threads,
            format,
            foam_every,
            picture_every,
            no_sync,
            quiet,
        } => {
            let range = match FrameRange::new(first, last, step) {
                Ok(r) => r,
                Err(e) => return fail(&format!("frame range: {e}")),
            };
            let opts = RunOptions {
                input,
                out,
                range,
                skip_missing,
                threads,
                foam_every,
                format,
                picture_every,
                sync: !no_sync,
            };
            run(config, &opts, quiet)
        }
    }
}

/// `froth demo`: the built-in scene with a progress bar and a final summary.
fn demo(opts: &DemoOptions, quiet: bool) -> ExitCode {
    let frames = opts.frames;
    let bar = ProgressBar::new(frames as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} frames, {msg} [{elapsed_precise}]")
            .expect("valid progress template"),
    );
    let result = run_demo(opts, |s| {
        bar.set_message(format!(
            "{} foam, {:.1} ms/frame",
            s.foam_after(),
            s.total_ns() as f64 * 1e-6
        ));
        if !quiet {
            let line = froth::report::frame_line(s);
            // A hidden bar (stderr is not a terminal) prints nothing, so print directly.
            if bar.is_hidden() { println!("{line}") } else { bar.println(line) }
        }
        bar.inc(1);
    });
    bar.finish_and_clear();
    match result {
        Ok(s) => {
            println!(
                "{} pictures and {} foam files in {}\n\n{}",
                s.pictures,
                s.foam_files,
                opts.out.display(),
                s.run.text()
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("froth: {e}");
            ExitCode::FAILURE
        }
    }
}

fn parse_format(s: &str) -> Result<FoamFormat, String> {
    FoamFormat::from_path(std::path::Path::new(&format!("x.{s}")))
        .ok_or_else(|| format!("`{s}`: expected bgeo, ply or vtk"))
}

fn fail(message: &str) -> ExitCode {
    eprintln!("froth: {message}");
    ExitCode::FAILURE
}

/// `froth run`: a progress bar (frames, foam alive, ms per frame), then the summary.
fn run(config: Option<PathBuf>, opts: &RunOptions, quiet: bool) -> ExitCode {
    let config = match config.map_or_else(|| Ok(Config::default()), Config::load) {
        Ok(c) => c,
        Err(e) => return fail(&e.to_string()),
    };
    let bar = ProgressBar::no_length();
    bar.set_style(
        ProgressStyle::with_template("{pos} frames, {msg} [{elapsed_precise}]")
            .expect("valid progress template"),
    );
    let result = froth::run::run(&config, opts, |f| {
        let s = &f.stats;
        bar.set_message(format!(
            "{} foam alive, {:.1} ms/frame",
            s.foam_after(),
            s.total_ns() as f64 * 1e-6
        ));
        if !quiet {
            let line = format!(
                "{} ({} unmatched)",
                froth::report::frame_line(s).replacen(
                    &format!("frame {:4}", s.frame),
                    &format!("input frame {:4}", f.number),
                    1
                ),
                f.unmatched
            );
            if bar.is_hidden() { println!("{line}") } else { bar.println(line) }
        }
        bar.inc(1);
    });
    bar.finish_and_clear();
    match result {
        Ok(r) => {
            println!(
                "{} foam files and {} pictures in {}; {} particles without a partner in the previous frame\n\n{}{}",
                r.foam_files,
                r.pictures,
                opts.out.display(),
                r.unmatched,
                r.run.text(),
                r.io_text()
            );
            ExitCode::SUCCESS
        }
        Err(e) => fail(&e.to_string()),
    }
}

/// `froth config`: `--print-default` or `--check FILE` (clap requires exactly one).
fn config(print_default: bool, check: Option<PathBuf>) -> ExitCode {
    if print_default {
        print!("{}", Config::default_toml());
        return ExitCode::SUCCESS;
    }
    let path = check.expect("clap requires --print-default or --check");
    match Config::load(&path).and_then(|c| c.summary()) {
        Ok(summary) => {
            println!("{}: valid\n{summary}", path.display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("froth: {e}");
            ExitCode::FAILURE
        }
    }
}
