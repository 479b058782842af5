//! `froth demo` end to end on a small built-in scene: every promised file is written, the
//! pictures decode at the node-grid size, stats.csv has a row per frame, each foam file holds
//! exactly the foam alive after that frame, and foam lives across frames.

use froth::demo::{DemoOptions, run_demo};

#[test]
fn demo_writes_pictures_foam_and_stats() {
    let out = std::env::temp_dir().join(format!("froth-demo-test-{}", std::process::id()));
    let opts = DemoOptions {
        out: out.clone(),
        frames: 3,
        particles: 20_000,
        width: 320,
        height: 180,
        spacing: 2.0,
        threads: 2,
        picture_every: 2,
        foam_every: 2,
    };
    let mut reports = Vec::new();
    let summary = run_demo(&opts, |r| reports.push(*r)).unwrap();
    assert_eq!((summary.run.frames, summary.pictures, summary.foam_files), (3, 6, 2));
    assert_eq!(reports.len(), 3);
    assert!(reports.iter().all(|r| r.project.kept > 10_000 && r.emitted() > 0));
    assert_eq!(summary.run.emitted, reports.iter().map(|r| r.emitted() as u64).sum::<u64>());
    // Lifetimes are seconds and the run is 3 frames: foam accumulates and is advected.
    assert_eq!(reports[0].classify.unwrap().by_kind.iter().sum::<usize>(), reports[0].emitted());
    assert!(reports[2].foam_after() > reports[0].foam_after());
    assert!(reports.iter().all(|r| r.advect.is_some_and(|a| a.non_finite == 0)));
    assert!(reports.iter().all(|r| r.times_ns[froth::core::Timed::ProjectSplat as usize] > 0));
    let summary_txt = std::fs::read_to_string(out.join("summary.txt")).unwrap();
    assert!(summary_txt.contains("peak foam") && summary_txt.contains("project_splat"));

    let csv = std::fs::read_to_string(out.join("stats.csv")).unwrap();
    assert_eq!(csv.lines().count(), 4, "header and one row per frame");
    for frame in [1, 3] {
        for name in ["depth", "accel", "sources"] {
            let f = std::fs::File::open(out.join(format!("{name}_{frame:04}.png"))).unwrap();
            let info = png::Decoder::new(std::io::BufReader::new(f)).read_info().unwrap();
            assert_eq!((info.info().width, info.info().height), (161, 91), "{name}");
        }
        let ply = std::fs::read(out.join(format!("foam_{frame:04}.ply"))).unwrap();
        let alive = reports[frame - 1].foam_after();
        let header = froth::io::foam::ply_header(alive, false);
        assert!(ply.starts_with(header.as_bytes()));
        assert_eq!(ply.len() - header.len(), alive * froth::io::foam::PLY_RECORD_BYTES);
    }
    assert!(!out.join("depth_0002.png").exists());
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn bad_settings_are_errors_not_panics() {
    let out = std::env::temp_dir().join(format!("froth-demo-bad-{}", std::process::id()));
    let base = DemoOptions {
        out: out.clone(),
        frames: 1,
        particles: 1000,
        width: 64,
        height: 64,
        ..DemoOptions::default()
    };
    assert!(run_demo(&DemoOptions { frames: 0, ..base.clone() }, |_| {}).is_err());
    assert!(run_demo(&DemoOptions { particles: 0, ..base.clone() }, |_| {}).is_err());
    assert!(run_demo(&DemoOptions { spacing: 0.0, ..base.clone() }, |_| {}).is_err());
    let _ = std::fs::remove_dir_all(&out);
}
