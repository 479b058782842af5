//! The `froth` command-line tool.

use clap::{ArgGroup, Parser, Subcommand};
use froth::config::Config;
use froth::demo::{DemoOptions, run_demo};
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
        #[arg(long, default_value = "out")]
        out: PathBuf,
        /// Frames to run.
        #[arg(long, default_value_t = DemoOptions::default().frames)]
        frames: u32,
        /// Water particles.
        #[arg(long, default_value_t = DemoOptions::default().particles)]
        particles: usize,
        /// Screen width in pixels.
        #[arg(long, default_value_t = 1920)]
        width: u32,
        /// Screen height in pixels.
        #[arg(long, default_value_t = 1080)]
        height: u32,
        /// Node spacing h in pixels.
        #[arg(long, default_value_t = 2.0)]
        spacing: f32,
        /// Worker threads (0: one per core).
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Write pictures every k-th frame (0: none).
        #[arg(long, default_value_t = 1)]
        picture_every: u32,
        /// Write the live foam as PLY every k-th frame (0: none; a full pool of 2²⁰ is 41 MiB).
        #[arg(long, default_value_t = 10)]
        foam_every: u32,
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
            quiet,
        } => {
            let opts = DemoOptions {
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
