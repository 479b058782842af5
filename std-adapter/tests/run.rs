//! `froth run` on the dam break of ../shared/data (skipped with a line when absent): foam
//! frames, stats.csv and summary.txt are written; a frame missing inside the range is an error
//! naming it unless skipped; a frame too large for the workspace is an error naming the file.

use froth::Error;
use froth::config::Config;
use froth::io::{FoamFormat, FrameRange, ParticleFrame, read_frame};
use froth::run::{RunFrame, RunOptions, RunReport, run};
use std::path::{Path, PathBuf};

fn dambreak() -> Option<PathBuf> {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/dambreak/bgeo");
    if d.is_dir() {
        Some(d)
    } else {
        println!("skip: ../shared/data/dambreak not found");
        None
    }
}

/// A small screen and pool, so the test runs in seconds.
fn config() -> Config {
    let mut c = Config::default();
    c.screen.width = 320;
    c.screen.height = 180;
    c.capacities.foam = 40_000;
    c.capacities.triangles = 40_000;
    c.run.dt = 0.02;
    c
}

fn options(input: String, out: &Path, first: u32, last: u32) -> RunOptions {
    RunOptions {
        input,
        out: out.to_owned(),
        range: FrameRange::new(Some(first), Some(last), 1).unwrap(),
        skip_missing: false,
        threads: 2,
        foam_every: 2,
        format: FoamFormat::Bgeo,
        picture_every: 3,
        sync: true,
    }
}

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("froth-run-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn runs_the_dam_break_and_writes_every_output() {
    let Some(dir) = dambreak() else { return };
    let out = temp("ok");
    let input = format!("{}/ParticleData_Fluid_#.bgeo", dir.display());
    let mut frames = vec![];
    let report = run(&config(), &options(input, &out, 14, 19), |f| frames.push(*f)).unwrap();
    assert_eq!(frames.iter().map(|f| f.number).collect::<Vec<_>>(), (14..=19).collect::<Vec<_>>());
    assert_eq!(frames[0].unmatched, 59_319, "the first frame has no previous one");
    assert!(frames[1..].iter().all(|f| f.unmatched == 0), "ids match across frames");
    assert!(frames.iter().skip(1).all(|f| f.stats.emitted() > 0), "the splash makes foam");
    assert_eq!((report.foam_files, report.pictures, report.run.frames), (3, 2, 6));
    let mut foam = ParticleFrame::default();
    let last = frames[4];
    let info = read_frame(&out.join("foam_0018.bgeo"), &mut foam).unwrap();
    assert_eq!(info.count, last.stats.foam_after(), "the file holds the foam alive after frame 18");
    assert!(out.join("foam_0014.png").is_file() && out.join("foam_0017.png").is_file());
    let csv = std::fs::read_to_string(out.join("stats.csv")).unwrap();
    assert!(csv.starts_with("input_frame,unmatched,frame,"));
    assert_eq!(csv.lines().count(), 7);
    assert!(std::fs::read_to_string(out.join("summary.txt")).unwrap().contains("peak foam"));
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn a_missing_frame_is_an_error_unless_skipped_and_oversized_frames_name_their_file() {
    let Some(dir) = dambreak() else { return };
    let (src, out) = (temp("src"), temp("out"));
    std::fs::create_dir_all(&src).unwrap();
    for k in [1, 2, 4] {
        let name = format!("ParticleData_Fluid_{k}.bgeo");
        std::fs::copy(dir.join(&name), src.join(&name)).unwrap();
    }
    let input = format!("{}/ParticleData_Fluid_#.bgeo", src.display());
    let err = run(&config(), &options(input.clone(), &out, 1, 4), |_| {}).unwrap_err();
    assert!(err.to_string().contains("ParticleData_Fluid_3.bgeo"), "{err}");
    let skip = RunOptions { skip_missing: true, ..options(input.clone(), &out, 1, 4) };
    let mut numbers = vec![];
    run(&config(), &skip, |f| numbers.push((f.number, f.unmatched))).unwrap();
    assert_eq!(numbers.iter().map(|n| n.0).collect::<Vec<_>>(), [1, 2, 4]);
    assert_eq!(numbers[2].1, 59_319, "after a gap nothing is matched");

    let mut small = config();
    small.capacities.water = 1000;
    match run(&small, &options(input, &out, 1, 2), |_| {}) {
        Err(Error::Frame { path, frame: 1, .. }) => {
            assert!(path.ends_with("ParticleData_Fluid_1.bgeo"))
        }
        other => panic!("{other:?}"),
    }
    std::fs::remove_dir_all(&src).unwrap();
    let _ = std::fs::remove_dir_all(&out);
}

/// Frames 14–18 of the dam break with `config`, writing no foam or pictures, and the text of
/// its summary; `frame` sees each frame.
fn summary_of(config: &Config, name: &str, frame: impl FnMut(&RunFrame)) -> (RunReport, String) {
    let out = temp(name);
    let input = format!("{}/ParticleData_Fluid_#.bgeo", dambreak().unwrap().display());
    let opts = RunOptions { foam_every: 0, picture_every: 0, ..options(input, &out, 14, 18) };
    let report = run(config, &opts, frame).unwrap();
    let summary = std::fs::read_to_string(out.join("summary.txt")).unwrap();
    std::fs::remove_dir_all(&out).unwrap();
    (report, summary)
}

/// A pool too small for the splash drops emitted foam, and the summary says on how many
/// frames and what would keep it.
#[test]
fn the_summary_names_the_frames_whose_pool_was_full() {
    if dambreak().is_none() {
        return;
    }
    let mut small = config();
    small.capacities.foam = 500;
    let mut dropping = 0;
    let (report, summary) =
        summary_of(&small, "full", |f| dropping += (f.stats.dropped() > 0) as u64);
    assert!(dropping > 0, "500 slots cannot hold the splash's foam");
    assert_eq!(report.run.dropping_frames, dropping);
    let line = format!("(on {dropping} of 5 frames the pool was full: a larger foam capacity");
    assert!(summary.contains(&line), "{summary}");
}

/// Foam the density stage removes in the frame it was emitted is deleted by the lifetime
/// stage, so the summary counts it among the dead and says how many of them it was.
#[test]
fn the_summary_counts_the_foam_thinned_before_any_frame_showed_it() {
    if dambreak().is_none() {
        return;
    }
    let (mut unseen, mut died) = (0, 0);
    let (report, summary) = summary_of(&config(), "unseen", |f| {
        unseen += f.stats.density.map_or(0, |d| d.unseen) as u64;
        died += f.stats.died() as u64;
    });
    assert!(unseen > 0 && unseen <= died, "the splash emits into saturated foam: {unseen}");
    assert_eq!((report.run.unseen, report.run.died), (unseen, died));
    let line = format!("foam died         {died} ({unseen} of them thinned in the frame");
    assert!(summary.contains(&line), "{summary}");
}

/// A file the writer thread cannot write ends the run with an error naming it: the files
/// handed over before it are written, none after it, and no temporary file is left behind.
#[test]
fn a_failed_write_ends_the_run_naming_the_file() {
    let Some(dir) = dambreak() else { return };
    let out = temp("blocked");
    // A directory in the way of frame 16's foam: the rename onto it fails.
    std::fs::create_dir_all(out.join("foam_0016.bgeo/x")).unwrap();
    let input = format!("{}/ParticleData_Fluid_#.bgeo", dir.display());
    let err = run(&config(), &options(input, &out, 14, 22), |_| {}).unwrap_err();
    assert!(matches!(err, Error::Io { .. }) && err.to_string().contains("foam_0016.bgeo"), "{err}");
    assert!(out.join("foam_0014.bgeo").is_file() && out.join("foam_0014.png").is_file());
    assert!(!out.join("foam_0018.bgeo").exists(), "nothing is written after the failed file");
    let names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !n.ends_with(".tmp")), "{names:?}");
    std::fs::remove_dir_all(&out).unwrap();
}

/// Frames 1–50 with δ = 0.5 m/s per frame, above free fall's g·Δt ≈ 0.2, so foam marks
/// impacts: new foam near the right wall (x > 1.4; the tank's inside ends at x = 2) is born only
/// once the water's front reaches the wall, and within a few frames of it. (The front gets
/// there at frame 45 in these frames, not 15–20 as the data's README says; the collapsing
/// column's front foams earlier, away from the wall.) Every foam value is finite and inside
/// the tank plus a margin, and 1 and 2 threads give the same stats and foam files.
#[test]
fn the_dam_break_foams_where_and_when_the_water_hits_the_wall() {
    let Some(dir) = dambreak() else { return };
    let input = format!("{}/ParticleData_Fluid_#.bgeo", dir.display());
    let mut c = config();
    c.params.accel_threshold = 0.5;
    let mut runs = vec![];
    let mut at_wall = vec![];
    for threads in [1, 2] {
        let out = temp(&format!("wall-{threads}"));
        // The two-thread run also skips the per-file sync (`--no-sync`): same files.
        let sync = threads == 1;
        let opts =
            RunOptions { threads, foam_every: 1, sync, ..options(input.clone(), &out, 1, 50) };
        let mut emitted = vec![];
        run(&c, &opts, |f| emitted.push(f.stats.emitted())).unwrap();
        let mut files = vec![];
        let (mut foam, mut next_id) = (ParticleFrame::default(), 0);
        at_wall.clear();
        for k in 1..=50 {
            let path = out.join(format!("foam_{k:04}.bgeo"));
            files.push(std::fs::read(&path).unwrap());
            read_frame(&path, &mut foam).unwrap();
            let born = (0..foam.x.len()).filter(|&i| foam.id[i] >= next_id);
            at_wall.push(born.filter(|&i| foam.x[i] > 1.4).count());
            next_id = foam.id.iter().max().map_or(next_id, |m| next_id.max(m + 1));
            for i in 0..foam.x.len() {
                let p = [foam.x[i], foam.y[i], foam.z[i]];
                let v = [foam.vx[i], foam.vy[i], foam.vz[i]];
                assert!(p.iter().chain(&v).all(|c| c.is_finite()), "frame {k}: {p:?} {v:?}");
                let inside =
                    p[0].abs() <= 2.5 && (-0.5..=3.5).contains(&p[1]) && p[2].abs() <= 1.25;
                assert!(inside, "frame {k}: foam at {p:?}, outside the tank plus 0.5 m");
            }
        }
        std::fs::remove_dir_all(&out).unwrap();
        runs.push((emitted, files));
    }
    assert!(runs[0] == runs[1], "1 and 2 threads give the same foam");
    let mut water = ParticleFrame::default();
    let front: Vec<f32> = (1..=50)
        .map(|k| {
            read_frame(&dir.join(format!("ParticleData_Fluid_{k}.bgeo")), &mut water).unwrap();
            water.x.iter().copied().fold(f32::MIN, f32::max)
        })
        .collect();
    let arrives = front.iter().position(|&x| x > 1.9).map(|i| i + 1).expect("the front arrives");
    let first = at_wall.iter().position(|&n| n > 0).map(|i| i + 1).expect("the wall foams");
    println!("front reaches the wall in frame {arrives}; foam born there per frame: {at_wall:?}");
    assert!((arrives..=arrives + 3).contains(&first), "first foam at the wall in frame {first}");
    assert!(at_wall[first - 1..].iter().sum::<usize>() > 1000, "the impact foams: {at_wall:?}");
}
