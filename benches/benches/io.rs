//! Reading, |Δv| matching and foam writing on the SPlisHSPlasH dam break
//! (`../shared/data/dambreak`, 59,319 particles a frame; skipped when it is absent):
//!
//! - `gunzip`: the gzip decoder alone on frame 26's BGEO, the floor for reading it;
//! - `read_bgeo_gz`, `read_vtk`: `read_frame` of frame 26 into reused columns (throughput in
//!   bytes of the uncompressed stream);
//! - `match`: one `DvMatcher::next`, frames 25 and 26 alternating, as written and with
//!   frame 26 shuffled;
//! - `read_and_match`: one step of a `Sequence` (read + match), frames 25 and 26 alternating;
//! - `write_*`: frame 26 written as foam through `write_foam` (temporary file, sync, rename).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use flate2::read::MultiGzDecoder;
use froth::core::FoamView;
use froth::io::{DvMatcher, Fade, FoamFormat, ParticleFrame, read_frame, write_foam};
use std::hint::black_box;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::time::Duration;

fn data() -> Option<PathBuf> {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/dambreak");
    d.join("bgeo").is_dir().then_some(d)
}

fn read(path: &Path) -> ParticleFrame {
    let mut f = ParticleFrame::default();
    read_frame(path, &mut f).expect("a dam-break frame");
    f
}

fn io(c: &mut Criterion) {
    let Some(d) = data() else {
        println!("skip: ../shared/data/dambreak not found");
        return;
    };
    let bgeo = |k: u32| d.join(format!("bgeo/ParticleData_Fluid_{k}.bgeo"));
    let vtk = d.join("vtk/ParticleData_Fluid_26.vtk");
    let gz = std::fs::read(bgeo(26)).expect("frame 26");
    let mut plain = Vec::new();
    MultiGzDecoder::new(&gz[..]).read_to_end(&mut plain).expect("gzip");

    let mut group = c.benchmark_group("io");
    group.sample_size(20).warm_up_time(Duration::from_secs(1));
    group.measurement_time(Duration::from_secs(3));

    group.throughput(Throughput::Bytes(plain.len() as u64));
    let mut buf = Vec::with_capacity(plain.len());
    group.bench_function("gunzip", |b| {
        b.iter(|| {
            buf.clear();
            MultiGzDecoder::new(&gz[..]).read_to_end(&mut buf).expect("gzip");
            black_box(buf.len())
        })
    });
    let mut frame = ParticleFrame::default();
    group.bench_function("read_bgeo_gz", |b| {
        b.iter(|| black_box(read_frame(&bgeo(26), &mut frame).expect("read")))
    });
    group.throughput(Throughput::Bytes(std::fs::metadata(&vtk).expect("vtk").len()));
    group.bench_function("read_vtk", |b| {
        b.iter(|| black_box(read_frame(&vtk, &mut frame).expect("read")))
    });

    let (f25, f26) = (read(&bgeo(25)), read(&bgeo(26)));
    let n = f26.len();
    // A fixed shuffle of frame 26 (a reordering solver), by a multiplicative permutation.
    let perm: Vec<usize> = (0..n).map(|i| (i * 7919) % n).collect();
    let p = |c: &Vec<f32>| perm.iter().map(|&i| c[i]).collect::<Vec<_>>();
    let shuffled = ParticleFrame {
        x: p(&f26.x),
        y: p(&f26.y),
        z: p(&f26.z),
        vx: p(&f26.vx),
        vy: p(&f26.vy),
        vz: p(&f26.vz),
        id: perm.iter().map(|&i| f26.id[i]).collect(),
        ..ParticleFrame::default()
    };
    group.throughput(Throughput::Elements(n as u64));
    for (name, cur) in [("match", &f26), ("match_shuffled", &shuffled)] {
        // One frame per iteration, each matched against the other one.
        let (mut m, mut dv, mut odd) = (DvMatcher::new(), Vec::new(), false);
        group.bench_function(name, |b| {
            b.iter(|| {
                odd = !odd;
                let f = if odd { &f25 } else { cur };
                black_box(m.next(f, true, 0.02, &mut dv).expect("match"))
            })
        });
    }
    let (mut m, mut dv, mut k) = (DvMatcher::new(), Vec::new(), 25);
    group.bench_function("read_and_match", |b| {
        b.iter(|| {
            k = 51 - k;
            let info = read_frame(&bgeo(k), &mut frame).expect("read");
            black_box(m.next(&frame, info.has_ids, 0.02, &mut dv).expect("match"))
        })
    });

    let (life, age, kind) = (vec![1.0f32; n], vec![0.05f32; n], vec![1u8; n]);
    let foam = FoamView {
        x: &f26.x,
        y: &f26.y,
        z: &f26.z,
        vx: &f26.vx,
        vy: &f26.vy,
        vz: &f26.vz,
        life: &life,
        age: &age,
        kind: &kind,
        id: &f26.id,
    };
    let out = std::env::temp_dir().join(format!("froth-bench-io-{}", std::process::id()));
    std::fs::create_dir_all(&out).expect("temp dir");
    let fade = Fade { fade_in: 0.1, fade_out: 0.3 };
    for (name, file) in [
        ("write_bgeo", "f.bgeo"),
        ("write_bgeo_gz", "f.bgeo.gz"),
        ("write_ply", "f.ply"),
        ("write_vtk", "f.vtk"),
    ] {
        let path = out.join(file);
        let format = FoamFormat::from_path(&path).expect("format");
        group.bench_function(name, |b| {
            b.iter(|| write_foam(&path, format, &foam, fade).expect("write"))
        });
    }
    group.finish();
    let _ = std::fs::remove_dir_all(&out);
}

criterion_group!(benches, io);
criterion_main!(benches);
