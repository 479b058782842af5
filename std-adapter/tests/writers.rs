//! Foam writers: every format reads back through froth's readers with identical columns, the
//! extra attributes (kind, life, age, fade alpha of METHOD §11) are where the layout says,
//! and a failed write leaves no file.

use flate2::read::MultiGzDecoder;
use froth::core::FoamView;
use froth::core::lifetime::fade;
use froth::io::foam::{PLY_RECORD_BYTES, ply_header, write_foam_to};
use froth::io::{
    Encoding, Fade, FoamCopy, FoamFormat, Format, ParticleFrame, read_frame, write_atomic,
    write_atomic_with, write_foam, write_foam_with,
};
use froth::picture::Image;
use froth::writer::{FoamFile, Writer};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

const FADE: Fade = Fade { fade_in: 0.1, fade_out: 0.3 };

/// Owned foam columns.
#[derive(Clone, Debug, Default)]
struct Foam {
    f: [Vec<f32>; 8],
    kind: Vec<u8>,
    id: Vec<u32>,
}

impl Foam {
    fn view(&self) -> FoamView<'_> {
        let [x, y, z, vx, vy, vz, life, age] = &self.f;
        FoamView { x, y, z, vx, vy, vz, life, age, kind: &self.kind, id: &self.id }
    }

    fn alpha(&self) -> Vec<f32> {
        self.f[7]
            .iter()
            .zip(&self.f[6])
            .map(|(&a, &l)| fade(a, l, FADE.fade_in, FADE.fade_out))
            .collect()
    }
}

/// `n` particles with awkward values: -0, denormals, huge and tiny magnitudes, ages and
/// lives on both sides of the fade times, every kind, large ids (below 2³¹ for BGEO).
fn sample(n: usize) -> Foam {
    let mut s = 0x2545_f491_4f6c_dd1du64;
    let mut next = || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        s
    };
    let special = [0.0f32, -0.0, 1e-40, -3.0e38, 1.0e-7, 0.1, 0.3, 2.0];
    let mut foam = Foam::default();
    for i in 0..n {
        for (c, col) in foam.f.iter_mut().enumerate() {
            let r = next();
            let v = if r % 5 == 0 {
                special[(r >> 8) as usize % special.len()]
            } else {
                (r >> 11) as f32 / (1u64 << 53) as f32 * 8.0 - 4.0
            };
            // life and age are non-negative in a live pool.
            col.push(if c >= 6 { v.abs() } else { v });
        }
        foam.kind.push((i % 3) as u8);
        foam.id.push(if i == 1 { i32::MAX as u32 } else { (next() % (1 << 31)) as u32 });
    }
    foam
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("froth-writers-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn bits(c: &[f32]) -> Vec<u32> {
    c.iter().map(|v| v.to_bits()).collect()
}

/// The file's bytes, gunzipped when it is gzip.
fn contents(path: &Path) -> Vec<u8> {
    let raw = std::fs::read(path).unwrap();
    if raw.starts_with(&[0x1f, 0x8b]) {
        let mut out = Vec::new();
        MultiGzDecoder::new(&raw[..]).read_to_end(&mut out).unwrap();
        out
    } else {
        raw
    }
}

fn be(b: &[u8], o: usize) -> u32 {
    u32::from_be_bytes(b[o..o + 4].try_into().unwrap())
}

/// The extra attributes as stored: (kind, life, age, alpha) columns.
type Extras = (Vec<u8>, Vec<f32>, Vec<f32>, Vec<f32>);

/// Parses froth's BGEO point attribute table and returns the extra columns, checking the
/// names, component counts and types the module docs promise.
fn bgeo_extras(b: &[u8], n: usize) -> Extras {
    assert_eq!(&b[..5], b"BgeoV");
    let word = |k: usize| be(b, 5 + 4 * k) as i32;
    assert_eq!([word(0), word(1), word(2), word(5), word(8)], [5, n as i32, 0, 6, 0]);
    let mut o = 41;
    let mut offs = Vec::new();
    let mut w = 4;
    for (name, comps, ty) in [
        ("id", 1, 1),
        ("kind", 1, 1),
        ("velocity", 3, 5),
        ("life", 1, 0),
        ("age", 1, 0),
        ("alpha", 1, 0),
    ] {
        let len = u16::from_be_bytes([b[o], b[o + 1]]) as usize;
        assert_eq!(&b[o + 2..o + 2 + len], name.as_bytes());
        o += 2 + len;
        assert_eq!(u16::from_be_bytes([b[o], b[o + 1]]), comps, "{name}");
        assert_eq!(be(b, o + 2) as i32, ty, "{name}");
        o += 6 + 4 * comps as usize;
        offs.push(w * 4);
        w += comps as usize;
    }
    assert_eq!(w, 12);
    assert_eq!(b.len(), o + n * 48 + 2);
    assert_eq!(&b[b.len() - 2..], &[0x00, 0xff]);
    let rec = |i: usize, k: usize| be(b, o + i * 48 + offs[k]);
    let f = |k: usize| (0..n).map(|i| f32::from_bits(rec(i, k))).collect::<Vec<_>>();
    for i in 0..n {
        assert_eq!(f32::from_bits(be(b, o + i * 48 + 12)), 1.0, "w");
    }
    ((0..n).map(|i| rec(i, 1) as u8).collect(), f(3), f(4), f(5))
}

fn ply_binary_extras(b: &[u8], n: usize) -> Extras {
    let h = ply_header(n, false);
    assert!(b.starts_with(h.as_bytes()));
    let body = &b[h.len()..];
    assert_eq!(body.len(), n * PLY_RECORD_BYTES);
    let f = |i: usize, k: usize| {
        f32::from_le_bytes(body[i * PLY_RECORD_BYTES + 4 * k..][..4].try_into().unwrap())
    };
    (
        (0..n).map(|i| body[i * PLY_RECORD_BYTES + 36]).collect(),
        (0..n).map(|i| f(i, 6)).collect(),
        (0..n).map(|i| f(i, 7)).collect(),
        (0..n).map(|i| f(i, 8)).collect(),
    )
}

fn ply_ascii_extras(b: &[u8], n: usize) -> Extras {
    let text = std::str::from_utf8(b).unwrap();
    let h = ply_header(n, true);
    let rows: Vec<Vec<&str>> = text
        .strip_prefix(h.as_str())
        .unwrap()
        .lines()
        .map(|l| l.split_whitespace().collect())
        .collect();
    assert_eq!(rows.len(), n);
    let f = |k: usize| rows.iter().map(|r| r[k].parse::<f32>().unwrap()).collect::<Vec<_>>();
    (rows.iter().map(|r| r[9].parse().unwrap()).collect(), f(6), f(7), f(8))
}

/// The values of the binary VTK point-data array declared by `decl` (a whole line).
fn vtk_array<'a>(b: &'a [u8], decl: &str) -> &'a [u8] {
    let key = format!("{decl}\nLOOKUP_TABLE default\n");
    let at =
        b.windows(key.len()).position(|w| w == key.as_bytes()).unwrap_or_else(|| panic!("{decl}"));
    &b[at + key.len()..]
}

fn vtk_extras(b: &[u8], n: usize) -> Extras {
    assert!(b.starts_with(b"# vtk DataFile Version 3.0\nfroth foam\nBINARY\nDATASET POLYDATA\n"));
    let cells = format!("VERTICES {n} {}\n", 2 * n);
    let at = b.windows(cells.len()).position(|w| w == cells.as_bytes()).unwrap() + cells.len();
    for i in 0..n {
        assert_eq!([be(b, at + 8 * i), be(b, at + 8 * i + 4)], [1, i as u32]);
    }
    let f = |name: &str| {
        let a = vtk_array(b, &format!("SCALARS {name} float 1"));
        (0..n).map(|i| f32::from_bits(be(a, 4 * i))).collect::<Vec<_>>()
    };
    (vtk_array(b, "SCALARS kind unsigned_char 1")[..n].to_vec(), f("life"), f("age"), f("alpha"))
}

const FILES: [(&str, FoamFormat, Format, Encoding); 7] = [
    ("foam.bgeo", FoamFormat::Bgeo, Format::Bgeo, Encoding::BigEndian),
    ("foam.bgeo.gz", FoamFormat::Bgeo, Format::Bgeo, Encoding::BigEndian),
    ("foam.ply", FoamFormat::Ply, Format::Ply, Encoding::LittleEndian),
    ("foam_ascii.ply", FoamFormat::PlyAscii, Format::Ply, Encoding::Ascii),
    ("foam.ply.gz", FoamFormat::Ply, Format::Ply, Encoding::LittleEndian),
    ("foam.vtk", FoamFormat::Vtk, Format::Vtk, Encoding::BigEndian),
    ("foam.vtk.gz", FoamFormat::Vtk, Format::Vtk, Encoding::BigEndian),
];

/// Writes `foam` in every format and checks what froth's readers and the layout give back.
fn round_trip(foam: &Foam, dir: &Path) {
    let n = foam.id.len();
    let mut out = ParticleFrame::default();
    for (name, format, read_as, enc) in FILES {
        let path = dir.join(name);
        write_foam(&path, format, &foam.view(), FADE).unwrap_or_else(|e| panic!("{name}: {e}"));
        let info = read_frame(&path, &mut out).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(
            (info.format, info.encoding, info.gzip, info.count, info.has_ids),
            (read_as, enc, name.ends_with(".gz"), n, true),
            "{name}"
        );
        for (c, got) in [&out.x, &out.y, &out.z, &out.vx, &out.vy, &out.vz].into_iter().enumerate()
        {
            assert_eq!(bits(got), bits(&foam.f[c]), "{name}: column {c}");
        }
        assert_eq!(out.id, foam.id, "{name}: ids");
        assert!(!out.has_acceleration(), "{name}");
        let b = contents(&path);
        let (kind, life, age, alpha) = match format {
            FoamFormat::Bgeo => bgeo_extras(&b, n),
            FoamFormat::Ply => ply_binary_extras(&b, n),
            FoamFormat::PlyAscii => ply_ascii_extras(&b, n),
            FoamFormat::Vtk => vtk_extras(&b, n),
        };
        assert_eq!(kind, foam.kind, "{name}: kind");
        assert_eq!(bits(&life), bits(&foam.f[6]), "{name}: life");
        assert_eq!(bits(&age), bits(&foam.f[7]), "{name}: age");
        assert_eq!(bits(&alpha), bits(&foam.alpha()), "{name}: alpha");
        // Nothing else is left in the directory: no temporary file.
        let left: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .filter(|f| f.ends_with(".tmp"))
            .collect();
        assert!(left.is_empty(), "{name}: {left:?}");
    }
}

#[test]
fn foam_in_every_format_reads_back_with_identical_columns() {
    let d = temp_dir("round");
    let foam = sample(257);
    // The fade is not trivial on these values: some particles fade in, some out, some not.
    let alpha = foam.alpha();
    assert!(alpha.contains(&1.0) && alpha.iter().any(|&a| a > 0.0 && a < 1.0));
    round_trip(&foam, &d);
    round_trip(&sample(1), &d);
    round_trip(&Foam::default(), &d);
    std::fs::remove_dir_all(&d).unwrap();
}

/// A `FoamCopy` holds every column bit for bit, and a smaller pool copied into it later
/// reuses its allocations.
#[test]
fn a_foam_copy_is_the_foam_bit_for_bit_and_reuses_its_columns() {
    let (big, small) = (sample(1000), sample(37));
    let mut copy = FoamCopy::default();
    for foam in [&big, &small] {
        copy.copy_from(&foam.view());
        let (v, w) = (copy.view(), foam.view());
        for (got, want) in [v.x, v.y, v.z, v.vx, v.vy, v.vz, v.life, v.age]
            .into_iter()
            .zip([w.x, w.y, w.z, w.vx, w.vy, w.vz, w.life, w.age])
        {
            assert_eq!(bits(got), bits(want));
        }
        assert_eq!((v.kind, v.id), (w.kind, w.id));
    }
    let x = copy.view().x.as_ptr();
    copy.copy_from(&big.view());
    assert_eq!(copy.view().x.as_ptr(), x, "the columns grew only for the first copy");
}

#[test]
fn ids_above_two_to_the_31_survive_in_ply_and_vtk() {
    let d = temp_dir("ids");
    let mut foam = sample(3);
    foam.id = vec![u32::MAX, 1 << 31, 4_000_000_000];
    let mut out = ParticleFrame::default();
    for name in ["a.ply", "a.vtk"] {
        let path = d.join(name);
        write_foam(&path, FoamFormat::from_path(&path).unwrap(), &foam.view(), FADE).unwrap();
        read_frame(&path, &mut out).unwrap();
        assert_eq!(out.id, foam.id, "{name}");
    }
    // BGEO ints are signed: the bit pattern is kept, and Houdini shows it as negative.
    let path = d.join("a.bgeo");
    write_foam(&path, FoamFormat::Bgeo, &foam.view(), FADE).unwrap();
    let b = std::fs::read(&path).unwrap();
    let rec = b.len() - 2 - 3 * 48;
    assert_eq!(be(&b, rec + 16) as i32, -1);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn real_dambreak_water_written_as_foam_reads_back_bit_identical() {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/dambreak");
    if !d.join("bgeo").is_dir() {
        println!("skip: ../shared/data/dambreak not found");
        return;
    }
    let mut water = ParticleFrame::default();
    read_frame(&d.join("bgeo/ParticleData_Fluid_26.bgeo"), &mut water).unwrap();
    let n = water.len();
    let foam = Foam {
        f: [
            water.x.clone(),
            water.y.clone(),
            water.z.clone(),
            water.vx.clone(),
            water.vy.clone(),
            water.vz.clone(),
            (0..n).map(|i| (i % 97) as f32 * 0.01).collect(),
            (0..n).map(|i| (i % 89) as f32 * 0.005).collect(),
        ],
        kind: (0..n).map(|i| (i % 3) as u8).collect(),
        id: water.id.clone(),
    };
    let dir = temp_dir("real");
    round_trip(&foam, &dir);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn formats_are_chosen_by_extension() {
    let f = |p: &str| FoamFormat::from_path(Path::new(p));
    assert_eq!(f("out/foam_0001.bgeo"), Some(FoamFormat::Bgeo));
    assert_eq!(f("out/foam_0001.BGEO.GZ"), Some(FoamFormat::Bgeo));
    assert_eq!(f("foam.bhclassic"), Some(FoamFormat::Bgeo));
    assert_eq!(f("foam.ply"), Some(FoamFormat::Ply));
    assert_eq!(f("foam.ply.gz"), Some(FoamFormat::Ply));
    assert_eq!(f("foam.vtk"), Some(FoamFormat::Vtk));
    for none in ["foam", "foam.gz", "foam.csv", "foam.bgeo.tmp", ""] {
        assert_eq!(f(none), None, "{none}");
    }
    assert_eq!(FoamFormat::PlyAscii.extension(), "ply");
    assert_eq!(FoamFormat::Bgeo.extension(), "bgeo");
}

/// A stream that fails after `left` bytes, as a full disk would.
struct FailAfter<W> {
    inner: W,
    left: usize,
}

impl<W: Write> Write for FailAfter<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if self.left == 0 {
            return Err(std::io::Error::other("simulated full disk"));
        }
        let k = buf.len().min(self.left);
        self.left -= k;
        self.inner.write(&buf[..k])
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    v.sort();
    v
}

#[test]
fn a_failed_write_leaves_no_file() {
    let d = temp_dir("fail");
    let foam = sample(5000);
    // Into a missing directory: an error naming it, nothing created.
    let missing = d.join("no/such/dir/foam.bgeo");
    let e = write_foam(&missing, FoamFormat::Bgeo, &foam.view(), FADE).unwrap_err();
    assert!(e.to_string().contains("no/such/dir"), "{e}");
    assert!(names(&d).is_empty());

    // A failure in the middle of the data (a full disk after 100 KB): no file with the final
    // name, no temporary file, and an existing file of that name is left as it was.
    for (k, format) in [FoamFormat::Bgeo, FoamFormat::Ply, FoamFormat::PlyAscii, FoamFormat::Vtk]
        .into_iter()
        .enumerate()
    {
        let path = d.join(format!("foam_{k}.{}", format.extension()));
        let e = write_atomic(&path, |w| {
            write_foam_to(FailAfter { inner: w, left: 100_000 }, format, &foam.view(), FADE)
        })
        .unwrap_err();
        assert!(e.to_string().contains("simulated full disk"), "{e}");
        assert!(names(&d).is_empty(), "{format:?}: {:?}", names(&d));
    }
    let path = d.join("keep.ply");
    std::fs::write(&path, b"old").unwrap();
    let e = write_atomic(&path, |w| {
        w.write_all(b"new, half")?;
        Err(std::io::Error::other("stop"))
    });
    assert!(e.is_err());
    assert_eq!(std::fs::read(&path).unwrap(), b"old");
    assert_eq!(names(&d), ["keep.ply"]);
    std::fs::remove_file(&path).unwrap();

    // Columns of different lengths: an error before any file is made.
    let mut bad = foam.clone();
    bad.id.pop();
    let e = write_foam(&d.join("bad.vtk"), FoamFormat::Vtk, &bad.view(), FADE).unwrap_err();
    assert!(e.to_string().contains("foam.id"), "{e}");
    assert!(write_foam_to(Vec::new(), FoamFormat::Ply, &bad.view(), FADE).is_err());
    assert!(names(&d).is_empty());

    // A read-only directory (skipped when running as root, who may write there anyway).
    let ro = d.join("ro");
    std::fs::create_dir(&ro).unwrap();
    let mut perm = std::fs::metadata(&ro).unwrap().permissions();
    perm.set_readonly(true);
    std::fs::set_permissions(&ro, perm.clone()).unwrap();
    if std::fs::File::create(ro.join("probe")).is_ok() {
        println!("skip: the read-only directory is writable (running as root)");
        std::fs::remove_file(ro.join("probe")).unwrap();
    } else {
        let e = write_foam(&ro.join("foam.ply"), FoamFormat::Ply, &foam.view(), FADE).unwrap_err();
        assert!(e.to_string().contains("ro"), "{e}");
        assert!(names(&ro).is_empty());
    }
    #[allow(clippy::permissions_set_readonly_false)]
    perm.set_readonly(false);
    std::fs::set_permissions(&ro, perm).unwrap();
    std::fs::remove_dir_all(&d).unwrap();
}

/// Without the sync (`froth run --no-sync`) the file is the same, gzip included, and a failed
/// write still leaves no file.
#[test]
fn an_unsynced_write_gives_the_same_file_and_no_half_file() {
    let d = temp_dir("nosync");
    let foam = sample(3000);
    for name in ["a.bgeo", "a.bgeo.gz", "a.ply", "a.vtk"] {
        let format = FoamFormat::from_path(Path::new(name)).unwrap();
        let (synced, unsynced) = (d.join(format!("s_{name}")), d.join(format!("u_{name}")));
        write_foam(&synced, format, &foam.view(), FADE).unwrap();
        write_foam_with(&unsynced, format, &foam.view(), FADE, false).unwrap();
        assert_eq!(std::fs::read(&synced).unwrap(), std::fs::read(&unsynced).unwrap(), "{name}");
    }
    let path = d.join("half.ply");
    let e = write_atomic_with(&path, false, |w| {
        w.write_all(b"half")?;
        Err(std::io::Error::other("stop"))
    });
    assert!(e.is_err() && !path.exists());
    assert_eq!(names(&d).len(), 8, "{:?}", names(&d));
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn the_binary_ply_record_layout_is_as_documented() {
    let mut foam = sample(2);
    foam.f[0] = vec![1.0, -2.5];
    foam.f[6] = vec![2.0, 0.15];
    foam.f[7] = vec![0.0, 0.5];
    foam.kind = vec![1, 0];
    foam.id = vec![7, 9];
    let mut b = Vec::new();
    write_foam_to(&mut b, FoamFormat::Ply, &foam.view(), FADE).unwrap();
    let rec = &b[ply_header(2, false).len() + PLY_RECORD_BYTES..];
    let f = |k: usize| f32::from_le_bytes(rec[4 * k..4 * k + 4].try_into().unwrap());
    // x, life, age, and alpha = fade(0.5, 0.15) = 1 · smoothstep(0.15 / 0.3) = 0.5.
    assert_eq!([f(0), f(6), f(7), f(8)], [-2.5, 0.15, 0.5, 0.5]);
    assert_eq!(rec[36], 0);
    assert_eq!(u32::from_le_bytes(rec[37..41].try_into().unwrap()), 9);
    assert_eq!(rec.len(), PLY_RECORD_BYTES);
}

/// The writer thread writes what it is handed, in order and byte for byte as a direct write
/// would; after a file it cannot write, the error (naming the file) comes back at the next
/// hand-over or at `finish`, and nothing handed over after it is written.
#[test]
fn the_writer_thread_writes_in_order_and_stops_at_the_first_error() {
    let d = temp_dir("thread");
    let (a, b) = (sample(3000), sample(40));
    let file = FoamFile { format: FoamFormat::Bgeo, fade: FADE, sync: false };
    let img = Image { width: 3, height: 2, rgb: (0..18).collect() };
    let mut w = Writer::new();
    w.foam(d.join("a.bgeo"), &a.view(), file).unwrap();
    w.picture(d.join("p.png"), img.clone()).unwrap();
    w.foam(d.join("b.bgeo"), &b.view(), FoamFile { format: FoamFormat::Vtk, ..file }).unwrap();
    let written = w.finish().unwrap();
    assert_eq!((written.foam_files, written.pictures), (2, 1));
    assert!(written.write_ns > 0);
    write_foam_with(&d.join("direct.bgeo"), FoamFormat::Bgeo, &a.view(), FADE, false).unwrap();
    assert_eq!(contents(&d.join("a.bgeo")), contents(&d.join("direct.bgeo")));
    let mut vtk = ParticleFrame::default();
    read_frame(&d.join("b.bgeo"), &mut vtk).unwrap();
    assert_eq!(bits(&vtk.x), bits(&b.f[0]), "the second copy holds the second pool");
    assert!(d.join("p.png").is_file());

    // A directory where the second file should go: its rename fails.
    std::fs::create_dir_all(d.join("blocked.bgeo/x")).unwrap();
    let mut w = Writer::new();
    w.foam(d.join("first.bgeo"), &b.view(), file).unwrap();
    w.foam(d.join("blocked.bgeo"), &b.view(), file).unwrap();
    let mut err = None;
    for k in 0..50 {
        if let Err(e) = w.foam(d.join(format!("later_{k}.bgeo")), &b.view(), file) {
            err = Some(e);
            break;
        }
    }
    let err = match err {
        Some(e) => e,
        None => w.finish().unwrap_err(),
    };
    assert!(err.to_string().contains("blocked.bgeo"), "{err}");
    let names = names(&d);
    assert!(names.contains(&"first.bgeo".to_string()), "{names:?}");
    assert!(names.iter().all(|n| !n.starts_with("later_") && !n.ends_with(".tmp")), "{names:?}");
    std::fs::remove_dir_all(&d).unwrap();
}
