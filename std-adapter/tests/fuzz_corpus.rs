//! Replays every committed fuzz corpus file (fuzz/corpus/<target>/*) through the same body the
//! cargo-fuzz target runs (fuzz/bodies.rs), on stable: a crash the fuzzer once found stays
//! fixed, and the seeds keep exercising every entry point that takes outside data.

#[path = "../../fuzz/bodies.rs"]
mod bodies;

use std::path::Path;

#[test]
fn every_corpus_file_passes_its_target() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz/corpus");
    for (name, body) in bodies::TARGETS {
        let dir = root.join(name);
        let mut files: Vec<_> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        assert!(files.len() >= 3, "target {name} has {} seeds", files.len());
        for path in files {
            let data = std::fs::read(&path).unwrap();
            let run = std::panic::catch_unwind(|| body(&data));
            assert!(
                run.is_ok(),
                "fuzz/corpus/{name}/{} fails",
                path.file_name().unwrap().display()
            );
        }
    }
}
