//! Frame patterns, frame lists, the sequence reader and |Δv| by id matching (METHOD §1).

use froth::io::{
    DvMatcher, DvSource, Fade, FoamFormat, FramePattern, FrameRange, OwnedFrame, ParticleFrame,
    Sequence, SequenceError, read_frame, write_foam,
};
use froth::{Error, core::FoamView};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::{Path, PathBuf};

// ---------------------------------------------------------------------------------------------
// Allocation counting (this thread only, so parallel tests do not disturb each other).
// ---------------------------------------------------------------------------------------------

struct Counting;

thread_local! {
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: every call is forwarded to the system allocator unchanged; the counter is a
// const-initialised thread-local Cell, which never allocates.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(p, l, new) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocs() -> u64 {
    ALLOCS.with(|c| c.get())
}

// ---------------------------------------------------------------------------------------------
// Helpers.
// ---------------------------------------------------------------------------------------------

/// A small deterministic generator.
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> u32 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (self.0 >> 33) as u32
    }
    fn f32(&mut self) -> f32 {
        self.next() as f32 / (1u64 << 31) as f32 * 2.0 - 1.0
    }
    fn shuffle<T>(&mut self, v: &mut [T]) {
        for i in (1..v.len()).rev() {
            v.swap(i, self.next() as usize % (i + 1));
        }
    }
}

/// A frame of `ids` with random positions and velocities.
fn frame(ids: &[u32], rng: &mut Lcg) -> ParticleFrame {
    let mut f = ParticleFrame::default();
    for &id in ids {
        f.x.push(rng.f32());
        f.y.push(rng.f32());
        f.z.push(rng.f32());
        f.vx.push(rng.f32() * 3.0);
        f.vy.push(rng.f32() * 3.0);
        f.vz.push(rng.f32() * 3.0);
        f.id.push(id);
    }
    f
}

/// `f` with its particles in the order `perm`.
fn permuted(f: &ParticleFrame, perm: &[usize]) -> ParticleFrame {
    let p = |c: &Vec<f32>| perm.iter().map(|&i| c[i]).collect::<Vec<_>>();
    ParticleFrame {
        x: p(&f.x),
        y: p(&f.y),
        z: p(&f.z),
        vx: p(&f.vx),
        vy: p(&f.vy),
        vz: p(&f.vz),
        id: perm.iter().map(|&i| f.id[i]).collect(),
        ax: if f.ax.is_empty() { vec![] } else { p(&f.ax) },
        ay: if f.ay.is_empty() { vec![] } else { p(&f.ay) },
        az: if f.az.is_empty() { vec![] } else { p(&f.az) },
    }
}

/// The reference |Δv| by id: both frames sorted by id, then differenced index by index in
/// the order froth-core uses for `AccelSource::PrevVelocity`. Ids missing from `prev` give
/// `None`.
fn reference_by_id(prev: &ParticleFrame, cur: &ParticleFrame) -> Vec<(u32, Option<f32>)> {
    let mut p: Vec<usize> = (0..prev.len()).collect();
    p.sort_by_key(|&i| prev.id[i]);
    let mut out: Vec<(u32, Option<f32>)> = (0..cur.len())
        .map(|i| {
            let id = cur.id[i];
            let d = p.binary_search_by_key(&id, |&j| prev.id[j]).ok().map(|k| {
                let j = p[k];
                let (dx, dy, dz) =
                    (cur.vx[i] - prev.vx[j], cur.vy[i] - prev.vy[j], cur.vz[i] - prev.vz[j]);
                (dx * dx + dy * dy + dz * dz).sqrt()
            });
            (id, d)
        })
        .collect();
    out.sort_by_key(|e| e.0);
    out
}

/// `dv` per id, sorted by id.
fn by_id(f: &ParticleFrame, dv: &[f32]) -> Vec<(u32, f32)> {
    let mut v: Vec<(u32, f32)> = f.id.iter().copied().zip(dv.iter().copied()).collect();
    v.sort_by_key(|e| e.0);
    v
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("froth-seq-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Writes `f` as a BGEO water frame (froth's foam BGEO has `id` and `velocity`).
fn write_water(path: &Path, f: &ParticleFrame) {
    let n = f.len();
    let (life, age, kind) = (vec![1.0f32; n], vec![0.5f32; n], vec![0u8; n]);
    let view = FoamView {
        x: &f.x,
        y: &f.y,
        z: &f.z,
        vx: &f.vx,
        vy: &f.vy,
        vz: &f.vz,
        life: &life,
        age: &age,
        kind: &kind,
        id: &f.id,
    };
    write_foam(path, FoamFormat::Bgeo, &view, Fade { fade_in: 0.1, fade_out: 0.3 }).unwrap();
}

fn dambreak() -> Option<PathBuf> {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/dambreak");
    if d.join("bgeo").is_dir() {
        Some(d)
    } else {
        println!("skip: ../shared/data/dambreak not found");
        None
    }
}

// ---------------------------------------------------------------------------------------------
// Patterns.
// ---------------------------------------------------------------------------------------------

#[test]
fn a_run_of_hashes_is_the_zero_padded_frame_number() {
    let p = FramePattern::parse("sim/ParticleData_Fluid_#.bgeo").unwrap();
    assert_eq!(p.width(), 1);
    assert_eq!(p.path(7), Path::new("sim/ParticleData_Fluid_7.bgeo"));
    assert_eq!(p.path(0), Path::new("sim/ParticleData_Fluid_0.bgeo"));
    assert_eq!(p.path(1234), Path::new("sim/ParticleData_Fluid_1234.bgeo"));
    assert_eq!(p.dir(), Path::new("sim/"));
    assert_eq!(p.to_string(), "sim/ParticleData_Fluid_#.bgeo");

    let p = FramePattern::parse("/abs/foam.####.ply.gz").unwrap();
    assert_eq!(p.width(), 4);
    assert_eq!(p.path(0), Path::new("/abs/foam.0000.ply.gz"));
    assert_eq!(p.path(7), Path::new("/abs/foam.0007.ply.gz"));
    assert_eq!(p.path(9999), Path::new("/abs/foam.9999.ply.gz"));
    // Wider than the run: written in full, never truncated.
    assert_eq!(p.path(12345), Path::new("/abs/foam.12345.ply.gz"));
    assert_eq!(p.path(u32::MAX), Path::new("/abs/foam.4294967295.ply.gz"));
    assert_eq!(p.dir(), Path::new("/abs/"));

    let p = FramePattern::parse("##").unwrap();
    assert_eq!((p.path(3), p.dir()), (PathBuf::from("03"), Path::new(".")));
}

#[test]
fn patterns_without_exactly_one_run_in_the_file_name_are_typed_errors() {
    assert_eq!(
        FramePattern::parse("sim/frame.bgeo"),
        Err(SequenceError::NoFrameNumber { pattern: "sim/frame.bgeo".into() })
    );
    assert!(matches!(FramePattern::parse(""), Err(SequenceError::NoFrameNumber { .. })));
    assert_eq!(
        FramePattern::parse("a_#_b_##.bgeo"),
        Err(SequenceError::SeveralRuns { pattern: "a_#_b_##.bgeo".into(), runs: 2 })
    );
    assert!(matches!(
        FramePattern::parse("#.#.#"),
        Err(SequenceError::SeveralRuns { runs: 3, .. })
    ));
    assert!(matches!(
        FramePattern::parse("run_###/particles.bgeo"),
        Err(SequenceError::NumberInDirectory { .. })
    ));
    let msg = FramePattern::parse("x.bgeo").unwrap_err().to_string();
    assert!(msg.contains("x.bgeo") && msg.contains("no `#`"), "{msg}");
}

#[test]
fn a_file_name_is_a_frame_exactly_when_the_pattern_writes_it() {
    let p = FramePattern::parse("dir/f_####.vtk").unwrap();
    assert_eq!(p.frame_of("f_0007.vtk"), Some(7));
    assert_eq!(p.frame_of("f_0000.vtk"), Some(0));
    assert_eq!(p.frame_of("f_12345.vtk"), Some(12345));
    assert_eq!(p.frame_of("f_4294967295.vtk"), Some(u32::MAX));
    for bad in [
        "f_007.vtk",        // too short for the width
        "f_01234.vtk",      // padded wider than needed
        "f_-007.vtk",       // negative
        "f_+007.vtk",       // signed
        "f_4294967296.vtk", // above u32::MAX
        "f_99999999999999999999999.vtk",
        "f_.vtk",         // no digits
        "f_00a7.vtk",     // not a number
        "f_0007.vtk.tmp", // another suffix
        "g_0007.vtk",     // another prefix
        "f_ 007.vtk",
    ] {
        assert_eq!(p.frame_of(bad), None, "{bad}");
    }
    let p = FramePattern::parse("f_#.bgeo").unwrap();
    assert_eq!(p.frame_of("f_0.bgeo"), Some(0));
    assert_eq!(p.frame_of("f_10.bgeo"), Some(10));
    assert_eq!(p.frame_of("f_010.bgeo"), None);
    assert_eq!(p.frame_of("f_00.bgeo"), None);
}

#[test]
fn frame_lists_name_the_missing_path_unless_skipping() {
    let d = temp_dir("list");
    let pattern = format!("{}/water_###.bgeo", d.display());
    let p = FramePattern::parse(&pattern).unwrap();
    let mut rng = Lcg(1);
    for k in [1, 2, 4, 5, 1000] {
        write_water(&p.path(k), &frame(&[0, 1], &mut rng));
    }
    // Not frames: another width, a temporary file, a directory with a frame's name.
    std::fs::write(d.join("water_03.bgeo"), b"x").unwrap();
    std::fs::write(d.join(".water_003.bgeo.1.tmp"), b"x").unwrap();
    std::fs::create_dir(d.join("water_006.bgeo")).unwrap();
    assert_eq!(p.scan().unwrap(), [1, 2, 4, 5, 1000]);

    let r = |a, b, s| FrameRange::new(a, b, s).unwrap();
    let e = p.frames(&r(Some(1), Some(5), 1), false).unwrap_err();
    match &e {
        Error::Io { path, source } => {
            assert_eq!(path, &p.path(3));
            assert!(source.to_string().contains("frame 3 of 1..=5 is missing"), "{source}");
        }
        e => panic!("{e}"),
    }
    assert!(e.to_string().contains("water_003.bgeo"), "{e}");
    assert_eq!(p.frames(&r(Some(1), Some(5), 1), true).unwrap(), [1, 2, 4, 5]);
    assert_eq!(p.frames(&r(Some(1), Some(5), 3), false).unwrap(), [1, 4]);
    assert!(p.frames(&r(Some(1), Some(5), 2), false).is_err(), "3 is missing");
    assert_eq!(p.frames(&r(Some(4), Some(5), 1), false).unwrap(), [4, 5]);
    // Open bounds: the first and last frames found.
    assert_eq!(p.frames(&r(None, Some(4), 1), true).unwrap(), [1, 2, 4]);
    assert_eq!(p.frames(&r(Some(5), None, 1), true).unwrap(), [5, 1000]);
    assert_eq!(p.frames(&FrameRange::all(), true).unwrap().len(), 5);
    assert!(p.frames(&r(Some(5), None, 1), false).is_err());
    // A missing end of an explicit range is missing too.
    assert!(p.frames(&r(Some(4), Some(6), 1), false).is_err());
    // A huge range costs what the directory holds, not what the range spans.
    let huge = r(Some(0), Some(u32::MAX), 1);
    assert_eq!(p.frames(&huge, true).unwrap(), [1, 2, 4, 5, 1000]);
    let e = p.frames(&huge, false).unwrap_err();
    assert!(e.to_string().contains("frame 0 of 0..=4294967295 is missing"), "{e}");
    let e = p.frames(&r(Some(1), Some(u32::MAX), 1), false).unwrap_err();
    assert!(e.to_string().contains("frame 3 of"), "{e}");
    // Nothing at all: an error even when skipping.
    assert!(p.frames(&r(Some(6), Some(9), 1), true).is_err());

    assert_eq!(FrameRange::new(Some(1), Some(5), 0), Err(SequenceError::ZeroStep));
    assert_eq!(
        FrameRange::new(Some(5), Some(1), 1),
        Err(SequenceError::Reversed { first: 5, last: 1 })
    );
    // A hand-built bad range is refused too, not looped over.
    let zero = FrameRange { first: Some(1), last: Some(2), step: 0 };
    assert!(matches!(p.frames(&zero, false), Err(Error::Setting { .. })));
    let rev = FrameRange { first: Some(1000), last: None, step: 1 };
    assert!(p.frames(&FrameRange { first: Some(1001), ..rev }, true).is_err());

    let none = FramePattern::parse(&format!("{}/missing_dir/w_#.bgeo", d.display())).unwrap();
    let e = none.frames(&FrameRange::all(), true).unwrap_err();
    assert!(e.to_string().contains("missing_dir"), "{e}");
    let none = FramePattern::parse(&format!("{}/nothing_#.bgeo", d.display())).unwrap();
    let e = none.frames(&FrameRange::all(), true).unwrap_err();
    assert!(e.to_string().contains("no file matches"), "{e}");
    std::fs::remove_dir_all(&d).unwrap();
}

// ---------------------------------------------------------------------------------------------
// Matching.
// ---------------------------------------------------------------------------------------------

#[test]
fn matching_a_shuffled_frame_gives_the_same_dv_per_id() {
    let mut rng = Lcg(7);
    let n = 1000;
    let ids: Vec<u32> = (0..n).collect();
    let prev = frame(&ids, &mut rng);
    let cur = frame(&ids, &mut rng);
    let mut perm: Vec<usize> = (0..n as usize).collect();
    rng.shuffle(&mut perm);
    let shuffled = permuted(&cur, &perm);
    rng.shuffle(&mut perm);
    let prev_shuffled = permuted(&prev, &perm);

    let reference = reference_by_id(&prev, &cur);
    assert!(reference.iter().all(|e| e.1.is_some()));
    let want: Vec<(u32, f32)> = reference.iter().map(|&(i, d)| (i, d.unwrap())).collect();
    for (p, c, what) in [
        (&prev, &cur, "in order"),
        (&prev, &shuffled, "current shuffled"),
        (&prev_shuffled, &shuffled, "both shuffled"),
    ] {
        let (mut m, mut dv) = (DvMatcher::new(), Vec::new());
        m.next(p, true, 0.02, &mut dv).unwrap();
        let s = m.next(c, true, 0.02, &mut dv).unwrap();
        assert_eq!((s.source, s.matched, s.unmatched), (DvSource::Ids, n as usize, 0), "{what}");
        let got = by_id(c, &dv);
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(&want) {
            assert!(g.0 == w.0 && g.1.to_bits() == w.1.to_bits(), "{what}: {g:?} vs {w:?}");
        }
    }
    // Without the ids the index order pairs the wrong particles.
    let (mut m, mut dv) = (DvMatcher::new(), Vec::new());
    m.next(&prev, false, 0.02, &mut dv).unwrap();
    assert_eq!(m.next(&shuffled, false, 0.02, &mut dv).unwrap().source, DvSource::Index);
    assert_ne!(by_id(&shuffled, &dv), want);
}

#[test]
fn particles_without_a_partner_get_zero_and_are_counted() {
    let mut rng = Lcg(3);
    let (mut m, mut dv) = (DvMatcher::new(), Vec::new());
    // The first frame has no previous one.
    let a = frame(&[0, 1, 2, 3, 4], &mut rng);
    let s = m.next(&a, true, 0.02, &mut dv).unwrap();
    assert_eq!((s.source, s.matched, s.unmatched), (DvSource::NoPrevious, 0, 5));
    assert_eq!(dv, [0.0; 5]);
    // Ids 1 and 3 left, 7 and 9 are new.
    let b = frame(&[9, 4, 0, 7, 2], &mut rng);
    let s = m.next(&b, true, 0.02, &mut dv).unwrap();
    assert_eq!((s.source, s.matched, s.unmatched), (DvSource::Ids, 3, 2));
    let reference = reference_by_id(&a, &b);
    for (g, w) in by_id(&b, &dv).iter().zip(&reference) {
        assert_eq!(g.1.to_bits(), w.1.unwrap_or(0.0).to_bits(), "id {}", g.0);
    }
    assert!(dv[1] > 0.0 && dv[0] == 0.0 && dv[3] == 0.0);
    // Sparse ids (far above 8n) take the hash map and pair the same way.
    let big: Vec<u32> = [9u32, 4, 0, 7, 2].iter().map(|k| k * 100_000_000).collect();
    let (mut ms, mut dvs) = (DvMatcher::new(), Vec::new());
    let a_big = ParticleFrame { id: a.id.iter().map(|k| k * 100_000_000).collect(), ..a.clone() };
    ms.next(&a_big, true, 0.02, &mut dvs).unwrap();
    let b_big = ParticleFrame { id: big, ..b.clone() };
    let s = ms.next(&b_big, true, 0.02, &mut dvs).unwrap();
    assert_eq!((s.matched, s.unmatched), (3, 2));
    assert_eq!(dvs, dv);
    // No ids: index order with the same count, nothing with another.
    let c = frame(&[0, 1, 2, 3, 4], &mut rng);
    let s = m.next(&c, false, 0.02, &mut dv).unwrap();
    assert_eq!((s.source, s.matched, s.unmatched), (DvSource::Index, 5, 0));
    let d = frame(&[0, 1, 2], &mut rng);
    let s = m.next(&d, false, 0.02, &mut dv).unwrap();
    assert_eq!((s.source, s.matched, s.unmatched), (DvSource::CountChanged, 0, 3));
    assert_eq!(dv, [0.0; 3]);
    // After a reset nothing is matched.
    m.reset();
    let s = m.next(&d, true, 0.02, &mut dv).unwrap();
    assert_eq!(s.source, DvSource::NoPrevious);
    // An empty frame, and a frame after an empty one.
    let e = frame(&[], &mut rng);
    assert_eq!(m.next(&e, true, 0.02, &mut dv).unwrap().unmatched, 0);
    let s = m.next(&d, true, 0.02, &mut dv).unwrap();
    assert_eq!((s.source, s.unmatched), (DvSource::Ids, 3));
}

#[test]
fn the_acceleration_attribute_times_dt_is_used_when_present() {
    let mut rng = Lcg(5);
    let mut f = frame(&[3, 1, 2], &mut rng);
    f.ax = vec![3.0, 0.0, f32::NAN];
    f.ay = vec![4.0, 0.0, 0.0];
    f.az = vec![0.0, -2.0, 0.0];
    let (mut m, mut dv) = (DvMatcher::new(), Vec::new());
    // Even for the first frame: no previous one is needed.
    let s = m.next(&f, true, 0.5, &mut dv).unwrap();
    assert_eq!((s.source, s.matched, s.unmatched), (DvSource::Acceleration, 3, 0));
    assert_eq!(&dv[..2], &[2.5, 1.0]);
    // NaN is data: the core skips and counts that particle.
    assert!(dv[2].is_nan());
    // Inconsistent columns are an error, not a panic.
    f.az.pop();
    assert!(m.next(&f, true, 0.5, &mut dv).is_err());
    f.ax.clear();
    f.ay.clear();
    f.az.clear();
    f.id.pop();
    let e = m.next(&f, true, 0.5, &mut dv).unwrap_err();
    assert!(e.to_string().contains("id"), "{e}");
}

#[test]
fn matching_allocates_nothing_after_warm_up() {
    for (what, scale) in [("dense", 1u32), ("sparse", 1 << 19)] {
        let mut rng = Lcg(11);
        let n = 5000usize;
        let ids: Vec<u32> = (0..n as u32).map(|k| k * scale).collect();
        let frames: Vec<ParticleFrame> = (0..4)
            .map(|_| {
                let mut f = frame(&ids, &mut rng);
                let mut perm: Vec<usize> = (0..n).collect();
                rng.shuffle(&mut perm);
                f = permuted(&f, &perm);
                f
            })
            .collect();
        let (mut m, mut dv) = (DvMatcher::new(), Vec::new());
        let start = allocs();
        m.next(&frames[0], true, 0.02, &mut dv).unwrap();
        m.next(&frames[1], true, 0.02, &mut dv).unwrap();
        let before = allocs();
        assert!(before > start, "{what}: the warm-up allocates, so the counter counts");
        for f in &frames[2..] {
            let s = m.next(f, true, 0.02, &mut dv).unwrap();
            assert_eq!(s.unmatched, 0, "{what}");
        }
        assert_eq!(allocs() - before, 0, "{what}: allocations after warm-up");
    }
}

// ---------------------------------------------------------------------------------------------
// The sequence reader.
// ---------------------------------------------------------------------------------------------

#[test]
fn a_sequence_reads_in_order_matches_ids_and_restarts_after_a_gap() {
    let d = temp_dir("seq");
    let p = FramePattern::parse(&format!("{}/w_##.bgeo.gz", d.display())).unwrap();
    let mut rng = Lcg(21);
    let n = 300u32;
    let ids: Vec<u32> = (0..n).collect();
    let mut written = Vec::new();
    for k in [1, 2, 3, 5, 6] {
        let mut perm: Vec<usize> = (0..n as usize).collect();
        rng.shuffle(&mut perm);
        let f = permuted(&frame(&ids, &mut rng), &perm);
        write_water(&p.path(k), &f);
        written.push(f);
    }
    assert!(Sequence::open(p.clone(), &FrameRange::all(), false, 0.02).is_err());
    assert!(Sequence::open(p.clone(), &FrameRange::all(), true, 0.0).is_err());
    let mut seq = Sequence::open(p.clone(), &FrameRange::all(), true, 0.02).unwrap();
    assert_eq!(seq.frames(), [1, 2, 3, 5, 6]);
    assert_eq!(seq.dt(), 0.02);
    let mut ptr = None;
    let mut k = 0;
    while let Some(f) = seq.next_frame().unwrap() {
        assert_eq!(f.path, p.path(f.number));
        assert!(f.info.has_ids && f.info.gzip);
        assert_eq!(f.particles.id, written[k].id);
        let want = match f.number {
            1 | 5 => DvSource::NoPrevious,
            _ => DvSource::Ids,
        };
        assert_eq!(f.matching.source, want, "frame {}", f.number);
        if want == DvSource::Ids {
            assert_eq!(f.matching.unmatched, 0);
            let reference = reference_by_id(&written[k - 1], &written[k]);
            for (g, w) in by_id(f.particles, f.dv).iter().zip(&reference) {
                assert_eq!(g.1.to_bits(), w.1.unwrap().to_bits());
            }
        } else {
            assert!(f.dv.iter().all(|&d| d == 0.0));
        }
        let view = f.view().unwrap();
        assert_eq!(view.len(), n as usize);
        // The columns are refilled in place from the second frame on.
        let p = (f.particles.x.as_ptr(), f.particles.id.as_ptr(), f.dv.as_ptr());
        if k > 0 {
            assert_eq!(*ptr.get_or_insert(p), p, "frame {} reallocated", f.number);
        }
        k += 1;
    }
    assert_eq!(k, 5);
    assert!(seq.next_frame().unwrap().is_none());

    // Step 2 over 1..=5 reads 1, 3, 5 and matches each with the one before.
    let r = FrameRange::new(Some(1), Some(5), 2).unwrap();
    let mut seq = Sequence::open(p.clone(), &r, false, 0.02).unwrap();
    assert_eq!(seq.dt(), 0.04);
    let mut sources = Vec::new();
    while let Some(f) = seq.next_frame().unwrap() {
        sources.push(f.matching.source);
    }
    assert_eq!(sources, [DvSource::NoPrevious, DvSource::Ids, DvSource::Ids]);

    // A frame that vanishes after opening is an error naming it; the retry fails the same.
    let mut seq = Sequence::open(p.clone(), &FrameRange::all(), true, 0.02).unwrap();
    std::fs::remove_file(p.path(2)).unwrap();
    seq.next_frame().unwrap();
    for _ in 0..2 {
        let e = seq.next_frame().unwrap_err();
        assert!(e.to_string().contains("w_02.bgeo.gz"), "{e}");
    }
    std::fs::remove_dir_all(&d).unwrap();
}

/// Frames 1..=`frames` of `n` particles with ids 0..n, each shuffled anew, as `w_#.bgeo` in
/// a fresh directory: the directory and the pattern.
fn shuffled_sequence(name: &str, seed: u64, n: u32, frames: u32) -> (PathBuf, FramePattern) {
    let d = temp_dir(name);
    let p = FramePattern::parse(&format!("{}/w_#.bgeo", d.display())).unwrap();
    let mut rng = Lcg(seed);
    let ids: Vec<u32> = (0..n).collect();
    for k in 1..=frames {
        let mut perm: Vec<usize> = (0..ids.len()).collect();
        rng.shuffle(&mut perm);
        write_water(&p.path(k), &permuted(&frame(&ids, &mut rng), &perm));
    }
    (d, p)
}

/// `next_frame_into` gives the frames `next_frame` gives, bit for bit, in buffers that rotate
/// between the sequence and two caller-owned frames (three allocations of each column in all),
/// and leaves its frame untouched after the last.
#[test]
fn reading_into_owned_frames_gives_the_same_frames_in_reused_buffers() {
    let (d, p) = shuffled_sequence("owned", 5, 200, 7);
    let mut plain = Sequence::open(p.clone(), &FrameRange::all(), false, 0.02).unwrap();
    let mut owned = Sequence::open(p, &FrameRange::all(), false, 0.02).unwrap();
    let mut bufs = [OwnedFrame::default(), OwnedFrame::default()];
    assert!(bufs[0].frame().is_none(), "an empty OwnedFrame holds no frame");
    let mut columns = std::collections::HashSet::new();
    let mut k = 0;
    while let Some(want) = plain.next_frame().unwrap() {
        let buf = &mut bufs[k % 2];
        assert!(owned.next_frame_into(buf).unwrap());
        let got = buf.frame().unwrap();
        assert_eq!(
            (got.number, got.path, got.info, got.matching),
            (want.number, want.path, want.info, want.matching)
        );
        assert_eq!(got.particles, want.particles);
        let bits = |dv: &[f32]| dv.iter().map(|d| d.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(got.dv), bits(want.dv), "frame {}", want.number);
        columns.insert((got.particles.x.as_ptr(), got.dv.as_ptr()));
        k += 1;
    }
    assert_eq!(k, 7);
    assert!(columns.len() <= 3, "{} allocations of the columns", columns.len());
    let last = bufs[0].frame().unwrap().number;
    assert!(!owned.next_frame_into(&mut bufs[0]).unwrap());
    assert_eq!(bufs[0].frame().unwrap().number, last, "after the last frame `out` is unchanged");
    std::fs::remove_dir_all(&d).unwrap();
}

/// A sequence read ahead on its own thread gives the frames `next_frame` gives, in order and
/// bit for bit, whether or not the caller recycles them; a frame that vanished after opening
/// comes as its error in its place, and nothing after it.
#[test]
fn reading_ahead_gives_the_same_frames_and_the_error_in_its_place() {
    let (d, p) = shuffled_sequence("ahead", 17, 150, 6);
    for recycle in [false, true] {
        let mut plain = Sequence::open(p.clone(), &FrameRange::all(), false, 0.02).unwrap();
        let mut ahead =
            Sequence::open(p.clone(), &FrameRange::all(), false, 0.02).unwrap().read_ahead();
        while let Some(want) = plain.next_frame().unwrap() {
            let owned = ahead.next_frame().unwrap().expect("as many frames");
            let got = owned.frame().unwrap();
            assert_eq!(
                (got.number, got.matching, got.particles),
                (want.number, want.matching, want.particles)
            );
            let bits = |dv: &[f32]| dv.iter().map(|d| d.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(got.dv), bits(want.dv), "frame {}", want.number);
            if recycle {
                ahead.recycle(owned);
            }
        }
        assert!(ahead.next_frame().unwrap().is_none());
        let (read_ns, _) = ahead.finish();
        assert!(read_ns > 0);
    }
    let ahead = Sequence::open(p.clone(), &FrameRange::all(), false, 0.02).unwrap();
    std::fs::remove_file(p.path(3)).unwrap();
    let mut ahead = ahead.read_ahead();
    assert_eq!(ahead.next_frame().unwrap().unwrap().frame().unwrap().number, 1);
    assert_eq!(ahead.next_frame().unwrap().unwrap().frame().unwrap().number, 2);
    let e = ahead.next_frame().unwrap_err();
    assert!(e.to_string().contains("w_3.bgeo"), "{e}");
    assert!(ahead.next_frame().unwrap().is_none(), "nothing after the error");
    // Dropped early, the reader stops without being drained.
    drop(
        Sequence::open(p, &FrameRange::new(Some(1), Some(2), 1).unwrap(), false, 0.02)
            .unwrap()
            .read_ahead(),
    );
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn real_dambreak_frames_match_every_particle_by_id() {
    let Some(d) = dambreak() else { return };
    let p =
        FramePattern::parse(&format!("{}/bgeo/ParticleData_Fluid_#.bgeo", d.display())).unwrap();
    let r = FrameRange::new(Some(1), Some(50), 1).unwrap();
    let mut seq = Sequence::open(p, &r, false, 0.02).unwrap();
    assert_eq!(seq.frames().len(), 50);
    let mut prev = ParticleFrame::default();
    let (mut max_dv, mut reordered) = (0f32, 0);
    // A second matcher sees every frame shuffled anew, as a reordering solver would write it.
    let (mut shuffled_m, mut shuffled_dv, mut rng) = (DvMatcher::new(), Vec::new(), Lcg(9));
    let mut perm: Vec<usize> = (0..59_319).collect();
    while let Some(f) = seq.next_frame().unwrap() {
        let s = f.matching;
        rng.shuffle(&mut perm);
        let shuffled = permuted(f.particles, &perm);
        let s2 = shuffled_m.next(&shuffled, true, 0.02, &mut shuffled_dv).unwrap();
        assert_eq!(s, s2, "frame {}", f.number);
        if f.number == 1 {
            assert_eq!((s.source, s.unmatched), (DvSource::NoPrevious, 59_319));
        } else {
            assert_eq!((s.source, s.matched, s.unmatched), (DvSource::Ids, 59_319, 0));
            // The same values as both frames sorted by id, however the frames are ordered.
            let reference = reference_by_id(&prev, f.particles);
            let shuffled_by_id = by_id(&shuffled, &shuffled_dv);
            for ((g, w), h) in by_id(f.particles, f.dv).iter().zip(&reference).zip(&shuffled_by_id)
            {
                let w = w.1.unwrap().to_bits();
                assert!(g.1.to_bits() == w && h.1.to_bits() == w, "frame {} id {}", f.number, g.0);
            }
            reordered += (f.particles.id != prev.id) as u32;
        }
        assert!(f.dv.iter().all(|d| d.is_finite() && *d >= 0.0));
        max_dv = f.dv.iter().fold(max_dv, |a, &b| a.max(b));
        f.view().unwrap();
        prev.clone_from(f.particles);
    }
    println!("dam break: {reordered} of 49 frames reordered; largest |dv| {max_dv} m/s");
    // The splash changes velocities by up to a few m/s per frame, and no particle's velocity
    // changes by more than twice the 7 m/s top speed.
    assert!(max_dv > 0.1 && max_dv < 14.0, "{max_dv}");
}

#[test]
fn a_real_frame_read_through_a_file_and_a_sequence_agree() {
    let Some(d) = dambreak() else { return };
    let path = d.join("vtk/ParticleData_Fluid_26.vtk");
    let mut direct = ParticleFrame::default();
    read_frame(&path, &mut direct).unwrap();
    let p = FramePattern::parse(&format!("{}/vtk/ParticleData_Fluid_#.vtk", d.display())).unwrap();
    assert_eq!(p.scan().unwrap(), [1, 26]);
    let mut seq = Sequence::open(p.clone(), &FrameRange::all(), true, 0.02).unwrap();
    assert!(Sequence::open(p, &FrameRange::all(), false, 0.02).is_err(), "2..=25 are missing");
    seq.next_frame().unwrap();
    let f = seq.next_frame().unwrap().unwrap();
    assert_eq!(f.number, 26);
    assert_eq!(f.particles, &direct);
    // 26 does not follow 1: no velocity difference across the gap.
    assert_eq!(f.matching.source, DvSource::NoPrevious);
}
