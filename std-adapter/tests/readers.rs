//! The particle readers (BGEO, VTK, PLY): the real dam-break frames, round trips through
//! test-only writers, and malformed inputs (truncation at every byte, wrong magic, huge and
//! negative counts, gzip bombs, NaN values).

use flate2::Compression;
use flate2::write::GzEncoder;
use froth::error::{Error, FormatError, Location};
use froth::io::{self, Encoding, Format, FrameInfo, ParticleFrame, read_frame, read_frame_bytes};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

// ---------------------------------------------------------------------------------------------
// Test frames and test-only writers.
// ---------------------------------------------------------------------------------------------

/// A frame to write, with optional ids and acceleration.
#[derive(Clone, Debug)]
struct Frame {
    cols: [Vec<f32>; 6],
    id: Option<Vec<u32>>,
    accel: Option<[Vec<f32>; 3]>,
}

impl Frame {
    fn len(&self) -> usize {
        self.cols[0].len()
    }
}

/// `n` particles of pseudo-random values, with edge values mixed in when `edges` is set
/// (NaN, ±inf, -0, a denormal, huge and tiny magnitudes).
fn sample(n: usize, seed: u32, edges: bool) -> Frame {
    let mut s = seed.wrapping_mul(0x9e37_79b9) | 1;
    let mut next = || {
        s ^= s << 13;
        s ^= s >> 17;
        s ^= s << 5;
        s
    };
    let special = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -0.0, 1.0e-40, 3.0e38, -1.0e-30];
    let mut col = |k: usize| -> Vec<f32> {
        (0..n)
            .map(|i| {
                let r = next();
                if edges && (i + k) % 5 == 1 {
                    special[(i + 3 * k) % special.len()]
                } else {
                    (r as f32 / u32::MAX as f32 - 0.5) * 4.0
                }
            })
            .collect()
    };
    let cols = [col(0), col(1), col(2), col(3), col(4), col(5)];
    let accel = Some([col(6), col(7), col(8)]);
    let id = Some((0..n as u32).map(|i| (i * 7919 + seed) % 1_000_003).collect());
    Frame { cols, id, accel }
}

fn be32(v: &mut Vec<u8>, x: u32) {
    v.extend_from_slice(&x.to_be_bytes());
}

fn bgeo_attr(v: &mut Vec<u8>, name: &str, comps: u16, ty: i32) {
    v.extend_from_slice(&(name.len() as i16).to_be_bytes());
    v.extend_from_slice(name.as_bytes());
    v.extend_from_slice(&comps.to_be_bytes());
    v.extend_from_slice(&ty.to_be_bytes());
    if ty == 4 {
        be32(v, 2);
        for s in ["a", "bb"] {
            v.extend_from_slice(&(s.len() as i16).to_be_bytes());
            v.extend_from_slice(s.as_bytes());
        }
    } else {
        for _ in 0..comps {
            be32(v, 0);
        }
    }
}

/// Classic BGEO v5 as partio writes it, with a density and an indexed-string attribute to
/// skip, optionally a particle-system primitive and a detail attribute.
fn write_bgeo(f: &Frame, vel_name: &str, prims: bool) -> Vec<u8> {
    let n = f.len();
    let mut v = b"BgeoV".to_vec();
    let n_attr = 3 + f.id.is_some() as i32 + f.accel.is_some() as i32;
    for w in [5, n as i32, prims as i32, 0, 0, n_attr, 0, 0, prims as i32] {
        v.extend_from_slice(&w.to_be_bytes());
    }
    if f.id.is_some() {
        bgeo_attr(&mut v, "id", 1, 1);
    }
    bgeo_attr(&mut v, "density", 1, 0);
    bgeo_attr(&mut v, "name", 1, 4);
    bgeo_attr(&mut v, vel_name, 3, 5);
    if f.accel.is_some() {
        bgeo_attr(&mut v, "a", 3, 0);
    }
    for i in 0..n {
        for c in 0..3 {
            be32(&mut v, f.cols[c][i].to_bits());
        }
        be32(&mut v, 1.0f32.to_bits());
        if let Some(id) = &f.id {
            be32(&mut v, id[i]);
        }
        be32(&mut v, 1000.0f32.to_bits());
        be32(&mut v, (i % 2) as u32);
        for c in 3..6 {
            be32(&mut v, f.cols[c][i].to_bits());
        }
        if let Some(a) = &f.accel {
            for c in a {
                be32(&mut v, c[i].to_bits());
            }
        }
    }
    if prims {
        be32(&mut v, 0x8000);
        be32(&mut v, n as u32);
        for i in 0..n {
            if n < 1 << 16 {
                v.extend_from_slice(&(i as u16).to_be_bytes());
            } else {
                be32(&mut v, i as u32);
            }
        }
        bgeo_attr(&mut v, "timestep", 1, 0);
        be32(&mut v, 0.02f32.to_bits());
    }
    v.extend_from_slice(&[0x00, 0xff]);
    v
}

fn gzip(data: &[u8]) -> Vec<u8> {
    let mut e = GzEncoder::new(Vec::new(), Compression::default());
    e.write_all(data).unwrap();
    e.finish().unwrap()
}

/// How a VTK file stores its velocity.
#[derive(Clone, Copy, Debug)]
enum VtkVel {
    Field,
    Vectors,
    Scalars3,
}

/// Legacy VTK, ASCII or BINARY, UNSTRUCTURED_GRID (with cells) or POLYDATA (with vertices),
/// with a CELL_DATA section and a density FIELD array to skip.
fn write_vtk(f: &Frame, binary: bool, poly: bool, vel: VtkVel, vel_name: &str) -> Vec<u8> {
    let n = f.len();
    let mut v = Vec::new();
    let enc = if binary { "BINARY" } else { "ASCII" };
    let ds = if poly { "POLYDATA" } else { "UNSTRUCTURED_GRID" };
    write!(v, "# vtk DataFile Version 4.1\nfroth test frame\n{enc}\nDATASET {ds}\n").unwrap();
    let floats = |v: &mut Vec<u8>, vals: &mut dyn Iterator<Item = f32>| {
        if binary {
            for x in vals {
                be32(v, x.to_bits());
            }
        } else {
            let s: Vec<String> = vals.map(|x| x.to_string()).collect();
            v.extend_from_slice(s.join(" ").as_bytes());
        }
        v.push(b'\n');
    };
    let ints = |v: &mut Vec<u8>, vals: &mut dyn Iterator<Item = u32>| {
        if binary {
            for x in vals {
                be32(v, x);
            }
        } else {
            let s: Vec<String> = vals.map(|x| x.to_string()).collect();
            v.extend_from_slice(s.join("\n").as_bytes());
        }
        v.push(b'\n');
    };
    let c = &f.cols;
    writeln!(v, "POINTS {n} float").unwrap();
    floats(&mut v, &mut (0..n).flat_map(|i| [c[0][i], c[1][i], c[2][i]]));
    let cells = if poly { "VERTICES" } else { "CELLS" };
    writeln!(v, "{cells} {n} {}", 2 * n).unwrap();
    ints(&mut v, &mut (0..n as u32).flat_map(|i| [1, i]));
    if !poly {
        writeln!(v, "CELL_TYPES {n}").unwrap();
        ints(&mut v, &mut (0..n).map(|_| 1));
    }
    write!(v, "CELL_DATA {n}\nSCALARS cellid int 1\nLOOKUP_TABLE default\n").unwrap();
    ints(&mut v, &mut (0..n as u32));
    writeln!(v, "POINT_DATA {n}").unwrap();
    if let Some(id) = &f.id {
        write!(v, "SCALARS id unsigned_int 1\nLOOKUP_TABLE id_table\n").unwrap();
        ints(&mut v, &mut id.iter().copied());
    }
    // Velocity last: legacy VTK has no end marker, so a file cut at a section boundary
    // is only detectably short while a required section is still missing.
    let vel3 = (0..n).flat_map(|i| [c[3][i], c[4][i], c[5][i]]);
    let fields = 1 + f.accel.is_some() as usize;
    write!(v, "FIELD FieldData {fields}\ndensity 1 {n} float\n").unwrap();
    floats(&mut v, &mut (0..n).map(|i| 1000.0 + i as f32));
    if let Some(a) = &f.accel {
        writeln!(v, "acceleration 3 {n} float").unwrap();
        floats(&mut v, &mut (0..n).flat_map(|i| [a[0][i], a[1][i], a[2][i]]));
    }
    match vel {
        VtkVel::Vectors => writeln!(v, "VECTORS {vel_name} float").unwrap(),
        VtkVel::Scalars3 => {
            write!(v, "SCALARS {vel_name} float 3\nLOOKUP_TABLE default\n").unwrap()
        }
        VtkVel::Field => write!(v, "FIELD Velocity 1\n{vel_name} 3 {n} float\n").unwrap(),
    }
    floats(&mut v, &mut vel3.clone());
    v
}

/// PLY in `enc` with a face element (lists) before the vertex element, velocity under the
/// property names `vel`, positions as doubles when `double`, and extra properties to skip.
fn write_ply(f: &Frame, enc: Encoding, vel: [&str; 3], double: bool) -> Vec<u8> {
    let n = f.len();
    let fmt = match enc {
        Encoding::Ascii => "ascii",
        Encoding::LittleEndian => "binary_little_endian",
        Encoding::BigEndian => "binary_big_endian",
    };
    let pt = if double { "double" } else { "float" };
    let mut v = Vec::new();
    write!(v, "ply\nformat {fmt} 1.0\ncomment froth test\nelement face 2\nproperty list uchar int vertex_indices\n")
        .unwrap();
    write!(v, "element vertex {n}\nproperty {pt} x\nproperty {pt} y\nproperty {pt} z\nproperty uchar kind\n")
        .unwrap();
    for p in vel {
        writeln!(v, "property float {p}").unwrap();
    }
    if f.id.is_some() {
        v.extend_from_slice(b"property uint id\n");
    }
    if f.accel.is_some() {
        v.extend_from_slice(b"property float ax\nproperty float ay\nproperty float az\n");
    }
    v.extend_from_slice(b"property short extra\nend_header\n");
    let le = enc == Encoding::LittleEndian;
    let put = |v: &mut Vec<u8>, b: &[u8]| {
        if le {
            v.extend(b.iter().rev());
        } else {
            v.extend_from_slice(b);
        }
    };
    // Faces: [3: 0 1 2], [1: 5].
    if enc == Encoding::Ascii {
        v.extend_from_slice(b"3 0 1 2\n1 5\n");
    } else {
        for face in [&[0i32, 1, 2][..], &[5]] {
            v.push(face.len() as u8);
            for &k in face {
                put(&mut v, &k.to_be_bytes());
            }
        }
    }
    for i in 0..n {
        let mut vals: Vec<(f64, bool, u8)> = Vec::new(); // (value, is double, type tag)
        for c in 0..3 {
            vals.push((f.cols[c][i] as f64, double, b'f'));
        }
        vals.push(((i % 3) as f64, false, b'u'));
        for c in 3..6 {
            vals.push((f.cols[c][i] as f64, false, b'f'));
        }
        if let Some(id) = &f.id {
            vals.push((id[i] as f64, false, b'i'));
        }
        if let Some(a) = &f.accel {
            for c in a {
                vals.push((c[i] as f64, false, b'f'));
            }
        }
        vals.push((-7.0, false, b's'));
        if enc == Encoding::Ascii {
            let s: Vec<String> = vals
                .iter()
                .map(|&(x, d, t)| match t {
                    b'f' if d => x.to_string(),
                    b'f' => (x as f32).to_string(),
                    _ => (x as i64).to_string(),
                })
                .collect();
            v.extend_from_slice(s.join(" ").as_bytes());
            v.push(b'\n');
        } else {
            for (x, d, t) in vals {
                match t {
                    b'f' if d => put(&mut v, &x.to_bits().to_be_bytes()),
                    b'f' => put(&mut v, &(x as f32).to_bits().to_be_bytes()),
                    b'u' => v.push(x as u8),
                    b'i' => put(&mut v, &(x as u32).to_be_bytes()),
                    _ => put(&mut v, &(x as i16).to_be_bytes()),
                }
            }
        }
    }
    v
}

// ---------------------------------------------------------------------------------------------
// Checks.
// ---------------------------------------------------------------------------------------------

fn read(data: &[u8]) -> Result<(ParticleFrame, FrameInfo), FormatError> {
    let mut out = ParticleFrame::default();
    read_frame_bytes(data, &mut out).map(|i| (out, i))
}

fn bits(c: &[f32]) -> Vec<u32> {
    c.iter().map(|x| x.to_bits()).collect()
}

/// Bit-identical (binary) or equal with NaN matching NaN (ASCII, which keeps no payload).
fn same_col(got: &[f32], want: &[f32], exact: bool, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    for (i, (a, b)) in got.iter().zip(want).enumerate() {
        let ok = if exact {
            a.to_bits() == b.to_bits()
        } else {
            (a.is_nan() && b.is_nan()) || a.to_bits() == b.to_bits()
        };
        assert!(ok, "{what}[{i}]: got {a:?} ({:#x}), want {b:?} ({:#x})", a.to_bits(), b.to_bits());
    }
}

fn check_frame(out: &ParticleFrame, info: &FrameInfo, f: &Frame, exact: bool, what: &str) {
    let got = [&out.x, &out.y, &out.z, &out.vx, &out.vy, &out.vz];
    for (c, (g, w)) in got.iter().zip(&f.cols).enumerate() {
        same_col(g, w, exact, &format!("{what} col {c}"));
    }
    assert_eq!(info.count, f.len(), "{what}");
    match &f.id {
        Some(id) => {
            assert!(info.has_ids, "{what}");
            assert_eq!(&out.id, id, "{what} ids");
        }
        None => {
            assert!(!info.has_ids, "{what}");
            assert_eq!(out.id, (0..f.len() as u32).collect::<Vec<_>>(), "{what} ids");
        }
    }
    match &f.accel {
        Some(a) => {
            assert!(info.has_acceleration && out.has_acceleration(), "{what}");
            for (c, (g, w)) in [&out.ax, &out.ay, &out.az].iter().zip(a).enumerate() {
                same_col(g, w, exact, &format!("{what} accel {c}"));
            }
        }
        None => assert!(!info.has_acceleration && out.ax.is_empty(), "{what}"),
    }
}

/// Every kind of file the writers make, with a label, whether values survive bit for bit,
/// and the format it is.
fn all_encodings(f: &Frame) -> Vec<(String, Vec<u8>, bool, Format)> {
    let mut v = Vec::new();
    for prims in [false, true] {
        for name in ["velocity", "v", "vel"] {
            let b = write_bgeo(f, name, prims);
            v.push((format!("bgeo {name} prims={prims}"), b.clone(), true, Format::Bgeo));
            v.push((format!("bgeo.gz {name} prims={prims}"), gzip(&b), true, Format::Bgeo));
        }
    }
    for binary in [true, false] {
        for poly in [false, true] {
            for vel in [VtkVel::Field, VtkVel::Vectors, VtkVel::Scalars3] {
                for name in ["velocity", "v"] {
                    let b = write_vtk(f, binary, poly, vel, name);
                    v.push((
                        format!("vtk binary={binary} poly={poly} {vel:?} {name}"),
                        b,
                        binary,
                        Format::Vtk,
                    ));
                }
            }
        }
    }
    for enc in [Encoding::Ascii, Encoding::LittleEndian, Encoding::BigEndian] {
        for names in
            [["vx", "vy", "vz"], ["velocity_x", "velocity_y", "velocity_z"], ["u", "v", "w"]]
        {
            for double in [false, true] {
                let b = write_ply(f, enc, names, double);
                let exact = enc != Encoding::Ascii;
                v.push((
                    format!("ply {enc:?} {} double={double}", names[0]),
                    b,
                    exact,
                    Format::Ply,
                ));
            }
        }
    }
    v
}

// ---------------------------------------------------------------------------------------------
// Real frames.
// ---------------------------------------------------------------------------------------------

fn dambreak() -> Option<PathBuf> {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/dambreak");
    if d.join("bgeo").is_dir() {
        Some(d)
    } else {
        println!("skip: ../shared/data/dambreak not found");
        None
    }
}

const DAMBREAK_N: usize = 59_319;

/// The dam-break invariants: the count, ids a permutation of 0..n, finite values, positions
/// inside the tank (with a margin of two particle radii).
fn check_dambreak(out: &ParticleFrame, what: &str) {
    assert_eq!(out.len(), DAMBREAK_N, "{what}");
    let mut seen = vec![false; DAMBREAK_N];
    for &i in &out.id {
        assert!(
            (i as usize) < DAMBREAK_N && !seen[i as usize],
            "{what}: id {i} repeated or out of range"
        );
        seen[i as usize] = true;
    }
    let m = 0.025;
    for i in 0..out.len() {
        let (x, y, z) = (out.x[i], out.y[i], out.z[i]);
        assert!((-2.0 - m..=2.0 + m).contains(&x), "{what}: x[{i}] = {x}");
        assert!((0.0 - m..=3.0 + m).contains(&y), "{what}: y[{i}] = {y}");
        assert!((-0.75 - m..=0.75 + m).contains(&z), "{what}: z[{i}] = {z}");
        let v = [out.vx[i], out.vy[i], out.vz[i]];
        assert!(v.iter().all(|c| c.is_finite() && c.abs() < 20.0), "{what}: v[{i}] = {v:?}");
    }
}

#[test]
fn real_bgeo_and_vtk_frames_are_bit_identical() {
    let Some(d) = dambreak() else { return };
    for k in [1, 26] {
        let (mut b, mut v) = (ParticleFrame::default(), ParticleFrame::default());
        let ib = read_frame(&d.join(format!("bgeo/ParticleData_Fluid_{k}.bgeo")), &mut b).unwrap();
        let iv = read_frame(&d.join(format!("vtk/ParticleData_Fluid_{k}.vtk")), &mut v).unwrap();
        assert_eq!(
            (ib.format, ib.encoding, ib.gzip, ib.has_ids),
            (Format::Bgeo, Encoding::BigEndian, true, true)
        );
        assert_eq!(
            (iv.format, iv.encoding, iv.gzip, iv.has_ids),
            (Format::Vtk, Encoding::BigEndian, false, true)
        );
        assert_eq!(ib.bytes, 2_135_588, "frame {k}: the whole gunzipped BGEO stream");
        check_dambreak(&b, &format!("bgeo {k}"));
        check_dambreak(&v, &format!("vtk {k}"));
        for (c, (cb, cv)) in [
            (&b.x, &v.x),
            (&b.y, &v.y),
            (&b.z, &v.z),
            (&b.vx, &v.vx),
            (&b.vy, &v.vy),
            (&b.vz, &v.vz),
        ]
        .into_iter()
        .enumerate()
        {
            assert_eq!(bits(cb), bits(cv), "frame {k}, column {c}");
        }
        assert_eq!(b.id, v.id, "frame {k}: ids");
        // Not all at rest: the frames really carry velocities.
        assert!(b.vy.iter().any(|&v| v != 0.0), "frame {k}");
    }
}

#[test]
fn real_bgeo_all_fifty_frames_read_and_reuse_the_columns() {
    let Some(d) = dambreak() else { return };
    let mut out = ParticleFrame::default();
    let mut ptr = None;
    let mut first_y = Vec::new();
    for k in 1..=50 {
        let path = d.join(format!("bgeo/ParticleData_Fluid_{k}.bgeo"));
        let info = read_frame(&path, &mut out).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(info.count, DAMBREAK_N);
        check_dambreak(&out, &format!("frame {k}"));
        // Same count every frame: the columns are refilled in place, never reallocated.
        let p = (out.x.as_ptr(), out.vz.as_ptr(), out.id.as_ptr());
        assert_eq!(*ptr.get_or_insert(p), p, "frame {k} reallocated a column");
        if k == 1 {
            first_y = out.y.clone();
        }
    }
    // The water moved: the splash reaches well above the initial 1.05 m.
    let top = out.y.iter().fold(f32::MIN, |a, &b| a.max(b));
    let top1 = first_y.iter().fold(f32::MIN, |a, &b| a.max(b));
    assert!(top1 < 1.1 && top > 1.1, "top at frame 1 {top1}, frame 50 {top}");
}

// ---------------------------------------------------------------------------------------------
// Round trips.
// ---------------------------------------------------------------------------------------------

#[test]
fn every_format_and_encoding_round_trips() {
    let full = sample(37, 1, true);
    let variants = [
        full.clone(),
        Frame { id: None, ..full.clone() },
        Frame { accel: None, ..full.clone() },
        Frame { id: None, accel: None, ..sample(1, 2, false) },
        Frame { cols: Default::default(), id: Some(vec![]), accel: None },
    ];
    let mut out = ParticleFrame::default();
    let mut cases = 0;
    for (vi, f) in variants.iter().enumerate() {
        for (label, data, exact, fmt) in all_encodings(f) {
            let what = format!("variant {vi}, {label}");
            let info = read_frame_bytes(&data, &mut out).unwrap_or_else(|e| panic!("{what}: {e}"));
            assert_eq!(info.format, fmt, "{what}");
            assert_eq!(info.gzip, label.contains(".gz"), "{what}");
            check_frame(&out, &info, f, exact, &what);
            cases += 1;
        }
    }
    assert!(cases > 150, "{cases}");
}

#[test]
fn per_format_entry_points_and_stream_reader_agree() {
    let f = sample(20, 3, true);
    let b = write_bgeo(&f, "velocity", true);
    let v = write_vtk(&f, true, false, VtkVel::Field, "velocity");
    let p = write_ply(&f, Encoding::LittleEndian, ["vx", "vy", "vz"], false);
    let mut out = ParticleFrame::default();
    let i = io::bgeo::read_bytes(&b, &mut out).unwrap();
    check_frame(&out, &i, &f, true, "bgeo::read_bytes");
    let i = io::bgeo::read(&gzip(&b)[..], &mut out).unwrap();
    check_frame(&out, &i, &f, true, "bgeo::read gz");
    let i = io::vtk::read(&v[..], &mut out).unwrap();
    check_frame(&out, &i, &f, true, "vtk::read");
    let i = io::ply::read_bytes(&p, &mut out).unwrap();
    check_frame(&out, &i, &f, true, "ply::read_bytes");
    let i = io::read_frame_from(&p[..], None, &mut out).unwrap();
    check_frame(&out, &i, &f, true, "read_frame_from");
    // A stream of another format given to a per-format reader is an error.
    let e = io::ply::read_bytes(&b, &mut out).unwrap_err();
    assert!(e.message.contains("Bgeo"), "{e}");
    let e = io::vtk::read_bytes(&p, &mut out).unwrap_err();
    assert!(e.message.contains("Ply"), "{e}");
}

#[test]
fn foam_ply_from_the_writer_reads_back() {
    let (x, y, z) = ([1.0f32, -2.5, f32::NAN], [0.5f32, 3.0, 1.0], [0.0f32, 7.25, -0.0]);
    let (vx, vy, vz) = ([0.1f32, 0.2, 0.3], [0.3f32, 0.4, 0.5], [0.5f32, 0.6, f32::INFINITY]);
    let (life, age, kind, id) =
        ([2.0f32, 3.0, 1.0], [0.0f32, 0.5, 0.1], [1u8, 0, 2], [7u32, 9, 4_000_000_000]);
    let foam = froth::core::FoamView {
        x: &x,
        y: &y,
        z: &z,
        vx: &vx,
        vy: &vy,
        vz: &vz,
        life: &life,
        age: &age,
        kind: &kind,
        id: &id,
    };
    let dir = std::env::temp_dir().join(format!("froth-readers-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("foam.ply");
    froth::io::write_foam(
        &path,
        io::FoamFormat::Ply,
        &foam,
        io::Fade { fade_in: 0.1, fade_out: 0.3 },
    )
    .unwrap();
    let mut out = ParticleFrame::default();
    let info = read_frame(&path, &mut out).unwrap();
    assert_eq!(
        (info.format, info.encoding, info.count, info.has_ids),
        (Format::Ply, Encoding::LittleEndian, 3, true)
    );
    for (g, w) in
        [(&out.x, &x), (&out.y, &y), (&out.z, &z), (&out.vx, &vx), (&out.vy, &vy), (&out.vz, &vz)]
    {
        assert_eq!(bits(g), bits(w));
    }
    assert_eq!(out.id, id);
    std::fs::remove_dir_all(&dir).unwrap();
}

// ---------------------------------------------------------------------------------------------
// Malformed inputs.
// ---------------------------------------------------------------------------------------------

/// Whether `at` is a plausible place for the end of `prefix`: a byte offset within it, or a
/// line no further than its last line.
fn located_within(at: Location, prefix: &[u8]) -> bool {
    match at {
        Location::Byte(b) | Location::DecompressedByte(b) => b <= prefix.len() as u64,
        Location::Line(l) => {
            l >= 1 && l <= 1 + prefix.iter().filter(|&&c| c == b'\n').count() as u64
        }
    }
}

/// Start of the last whitespace-separated token.
fn last_token_start(data: &[u8]) -> usize {
    let end = data.iter().rposition(|b| !b.is_ascii_whitespace()).unwrap();
    data[..end].iter().rposition(|b| b.is_ascii_whitespace()).map_or(0, |i| i + 1)
}

#[test]
fn truncated_at_every_byte_offset_is_an_error_naming_the_offset() {
    let f = sample(3, 4, true);
    let mut files: Vec<(String, Vec<u8>, bool)> = vec![
        ("bgeo".into(), write_bgeo(&f, "velocity", true), true),
        ("vtk binary".into(), write_vtk(&f, true, false, VtkVel::Field, "velocity"), true),
        ("vtk binary poly".into(), write_vtk(&f, true, true, VtkVel::Vectors, "v"), true),
        ("vtk ascii".into(), write_vtk(&f, false, false, VtkVel::Scalars3, "velocity"), false),
    ];
    for enc in [Encoding::Ascii, Encoding::LittleEndian, Encoding::BigEndian] {
        files.push((
            format!("ply {enc:?}"),
            write_ply(&f, enc, ["vx", "vy", "vz"], false),
            enc != Encoding::Ascii,
        ));
    }
    let mut checked = 0;
    for (label, data, binary) in &files {
        read(data).unwrap_or_else(|e| panic!("{label}: the whole file: {e}"));
        // ASCII data may be cut inside its last value and still parse; a binary VTK file
        // may lose its final newline.
        let ok_from = if label.starts_with("vtk binary") {
            data.len() - 1
        } else if *binary {
            data.len()
        } else {
            last_token_start(data) + 1
        };
        for len in 0..data.len() {
            let prefix = &data[..len];
            match read(prefix) {
                Err(e) => {
                    assert!(located_within(e.at, prefix), "{label} cut at {len}: {e}");
                    assert!(!e.message.is_empty());
                    // A binary stream cut inside its data names exactly where it ran out.
                    if *binary && label == "bgeo" && len >= 4 {
                        assert_eq!(e.at, Location::Byte(len as u64), "{label} cut at {len}: {e}");
                    }
                    checked += 1;
                }
                Ok(_) => assert!(
                    len >= ok_from,
                    "{label} cut at {len} of {} read without error",
                    data.len()
                ),
            }
        }
    }
    // The gzipped BGEO, cut at every compressed byte.
    let gz = gzip(&files[0].1);
    for len in 0..gz.len() {
        let e = read(&gz[..len]).expect_err(&format!("bgeo.gz cut at {len}"));
        assert!(!e.to_string().is_empty());
        checked += 1;
    }
    assert!(checked > 3000, "{checked}");
}

#[test]
fn binary_truncation_points_at_the_end_of_the_data() {
    // Cut inside the point records of each binary format: the error is at the cut.
    let f = sample(50, 5, false);
    for (label, data) in [
        ("bgeo", write_bgeo(&f, "velocity", false)),
        ("vtk", write_vtk(&f, true, false, VtkVel::Field, "velocity")),
        ("ply", write_ply(&f, Encoding::BigEndian, ["vx", "vy", "vz"], false)),
    ] {
        let cut = if label == "vtk" {
            find_bytes(&data, b"POINTS").unwrap() + 40
        } else {
            data.len() / 3
        };
        let e = read(&data[..cut]).unwrap_err();
        assert_eq!(e.at, Location::Byte(cut as u64), "{label}: {e}");
        assert!(e.message.contains("unexpected end of data"), "{label}: {e}");
    }
}

#[test]
fn errors_from_files_name_the_path_and_the_place() {
    let dir = std::env::temp_dir().join(format!("froth-readers-err-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = sample(4, 6, false);
    let ascii = write_vtk(&f, false, false, VtkVel::Vectors, "velocity");
    let text = String::from_utf8(ascii).unwrap().replacen(
        "POINT_DATA 4",
        "POINT_DATA 4\nVECTORS velocity flot",
        1,
    );
    let path = dir.join("bad.vtk");
    std::fs::write(&path, &text).unwrap();
    let mut out = ParticleFrame::default();
    let e = read_frame(&path, &mut out).unwrap_err();
    let line = 1 + text[..text.find("VECTORS velocity flot").unwrap()].matches('\n').count() as u64;
    match &e {
        Error::Format { path: p, error } => {
            assert_eq!(p, &path);
            assert_eq!(error.at, Location::Line(line), "{e}");
            assert!(error.message.contains("flot"), "{e}");
        }
        other => panic!("{other}"),
    }
    let s = e.to_string();
    assert!(s.contains("bad.vtk") && s.contains(&format!("line {line}")), "{s}");
    // A missing file is an I/O error with the path.
    let e = read_frame(&dir.join("none.bgeo"), &mut out).unwrap_err();
    assert!(matches!(e, Error::Io { .. }) && e.to_string().contains("none.bgeo"), "{e}");
    // A gzipped file's offsets are into the gunzipped data, and say so.
    let mut b = write_bgeo(&f, "velocity", false);
    b.truncate(b.len() - 10);
    let path = dir.join("cut.bgeo");
    std::fs::write(&path, gzip(&b)).unwrap();
    let e = read_frame(&path, &mut out).unwrap_err();
    assert!(e.to_string().contains(&format!("byte {} of the gunzipped data", b.len())), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn missing_position_or_velocity_is_named() {
    let f = sample(3, 7, false);
    let b = write_bgeo(&f, "speed", false);
    let e = read(&b).unwrap_err();
    assert!(e.message.contains("no velocity") && e.message.contains("speed"), "{e}");
    let v = write_vtk(&f, true, false, VtkVel::Field, "speed");
    let e = read(&v).unwrap_err();
    assert!(e.message.contains("no velocity") && e.message.contains("speed"), "{e}");
    assert_eq!(e.at, Location::Byte(v.len() as u64), "{e}");
    let p = write_ply(&f, Encoding::Ascii, ["vx", "vy", "vw"], false);
    let e = read(&p).unwrap_err();
    assert!(e.message.contains("no velocity") && e.message.contains("vw"), "{e}");
    let p = String::from_utf8(write_ply(&f, Encoding::Ascii, ["vx", "vy", "vz"], false)).unwrap();
    let e = read(p.replace("property float z\n", "property float q\n").as_bytes()).unwrap_err();
    assert!(e.message.contains("no `z`"), "{e}");
    let e = read(b"# vtk DataFile Version 3.0\nt\nASCII\nDATASET POLYDATA\n").unwrap_err();
    assert!(e.message.contains("no POINTS"), "{e}");
    // The wrong number of components under a velocity name.
    let v = String::from_utf8(write_vtk(&f, false, false, VtkVel::Scalars3, "velocity")).unwrap();
    let e = read(v.replace("SCALARS velocity float 3", "SCALARS velocity float 2").as_bytes())
        .unwrap_err();
    assert!(e.message.contains("2 components"), "{e}");
}

#[test]
fn wrong_magic_and_newer_bgeo_are_rejected_with_a_clear_message() {
    let f = sample(3, 8, false);
    let mut b = write_bgeo(&f, "velocity", false);
    let mut out = ParticleFrame::default();
    // Houdini's binary JSON (0x7f 'N' 'S' 'J') and ASCII JSON geometry, plain and gzipped,
    // through the generic and the BGEO reader.
    for json in [&b"\x7fNSJ\x00\x01\x02\x03"[..], b"[\"fileversion\",\"19.5\"]", b"  {\"a\": 1}"] {
        for data in [json.to_vec(), gzip(json)] {
            for e in [read(&data).unwrap_err(), io::bgeo::read_bytes(&data, &mut out).unwrap_err()]
            {
                assert!(e.message.contains("classic BGEO v5 only"), "{e}");
                assert!(e.message.contains(".bhclassic") && e.message.contains("partio"), "{e}");
                assert_eq!(e.at.byte(), Some(0), "{e}");
            }
        }
    }
    // A file named .bgeo without the magic says the same.
    let dir = std::env::temp_dir().join(format!("froth-readers-magic-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("x.bgeo");
    std::fs::write(&path, b"XXXXXXXXXXXXXXXXXX").unwrap();
    let e = read_frame(&path, &mut out).unwrap_err();
    assert!(
        e.to_string().contains("classic BGEO v5 only") && e.to_string().contains("x.bgeo"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
    // Unknown magic in general, and near misses.
    let e = read(b"hello world").unwrap_err();
    assert!(e.message.contains("not a particle file"), "{e}");
    b[3] = b'x';
    assert!(read(&b).unwrap_err().message.contains("not a particle file"));
    b[3] = b'o';
    b[4] = b'X';
    assert!(read(&b).unwrap_err().message.contains("expected `V`"));
    b[4] = b'V';
    b[8] = 4;
    let e = read(&b).unwrap_err();
    assert!(e.message.contains("version 4") && e.at == Location::Byte(5), "{e}");
    let e = read(b"# vtk DataFile Version 3.0\nt\nHEX\n").unwrap_err();
    assert_eq!(e.at, Location::Line(3), "{e}");
    let e = read(b"# vtk DataFile Version 3.0\nt\nASCII\nDATASET STRUCTURED_POINTS\n").unwrap_err();
    assert!(e.message.contains("STRUCTURED_POINTS") && e.at == Location::Line(4), "{e}");
    let e = read(b"ply\nformat binary_middle_endian 1.0\n").unwrap_err();
    assert!(e.message.contains("binary_middle_endian") && e.at == Location::Line(2), "{e}");
    assert!(read(b"").unwrap_err().message.contains("empty"));
    assert!(read(&[0x1f, 0x8b, 0x08, 0x00]).is_err());
}

/// A reader that counts the bytes taken from it.
struct Counting<'a> {
    data: &'a [u8],
    taken: usize,
}

impl Read for Counting<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let k = buf.len().min(self.data.len() - self.taken);
        buf[..k].copy_from_slice(&self.data[self.taken..self.taken + k]);
        self.taken += k;
        Ok(k)
    }
}

fn bgeo_header(n: i32, n_attr: i32) -> Vec<u8> {
    let mut v = b"BgeoV".to_vec();
    for w in [5, n, 0, 0, 0, n_attr, 0, 0, 0] {
        v.extend_from_slice(&w.to_be_bytes());
    }
    v
}

#[test]
fn huge_counts_fail_before_allocating() {
    let mut b = bgeo_header(1 << 30, 1);
    bgeo_attr(&mut b, "v", 3, 5);
    b.extend_from_slice(&[0; 100]);
    let vtk = b"# vtk DataFile Version 4.1\nt\nBINARY\nDATASET POLYDATA\nPOINTS 1073741824 float\n\0\0\0\0\0\0\0\0".to_vec();
    let ply = b"ply\nformat binary_little_endian 1.0\nelement vertex 1073741824\nproperty float x\nproperty float y\n\
                property float z\nproperty float vx\nproperty float vy\nproperty float vz\nend_header\n\0\0\0\0"
        .to_vec();
    for (label, data) in [("bgeo", &b), ("vtk", &vtk), ("ply", &ply)] {
        // Length known (a slice, a plain file): an error before any column is allocated.
        let mut out = ParticleFrame::default();
        let e = read_frame_bytes(data, &mut out).unwrap_err();
        assert!(e.message.contains("1073741824"), "{label}: {e}");
        assert_eq!(out.x.capacity() + out.vx.capacity() + out.id.capacity(), 0, "{label}");
        // Length unknown (a stream, a gzipped file): the columns grow only with the data.
        for input in [data.clone(), gzip(data)] {
            let mut out = ParticleFrame::default();
            let e = io::read_frame_from(&input[..], None, &mut out).unwrap_err();
            assert!(e.message.contains("unexpected end of data"), "{label}: {e}");
            assert!(out.x.capacity() <= 1 << 16, "{label}: {}", out.x.capacity());
        }
    }
    // Absurd counts are refused outright.
    let e = read(&bgeo_header(i32::MAX, 0)).unwrap_err();
    assert!(e.message.contains("no velocity"), "{e}");
    let e = read(b"ply\nformat ascii 1.0\nelement vertex 99999999999\n").unwrap_err();
    assert!(e.message.contains("exceeds the maximum") && e.at == Location::Line(3), "{e}");
    let e =
        read(b"# vtk DataFile Version 4.1\nt\nASCII\nDATASET POLYDATA\nPOINTS 99999999999 float\n")
            .unwrap_err();
    assert!(e.message.contains("99999999999") && e.at == Location::Line(5), "{e}");
}

fn find_bytes(v: &[u8], pat: &[u8]) -> Option<usize> {
    v.windows(pat.len()).position(|w| w == pat)
}

fn replace_bytes(v: &[u8], from: &[u8], to: &[u8]) -> Vec<u8> {
    let i = find_bytes(v, from).unwrap();
    [&v[..i], to, &v[i + from.len()..]].concat()
}

#[test]
fn negative_counts_and_lengths_are_errors() {
    let e = read(&bgeo_header(-1, 0)).unwrap_err();
    assert!(e.message.contains("negative point count -1") && e.at == Location::Byte(9), "{e}");
    let e = read(&bgeo_header(3, -2)).unwrap_err();
    assert!(
        e.message.contains("negative point attribute count -2") && e.at == Location::Byte(25),
        "{e}"
    );
    let mut b = bgeo_header(3, 1);
    b.extend_from_slice(&(-5i16).to_be_bytes());
    b.extend_from_slice(&[0; 64]);
    let e = read(&b).unwrap_err();
    assert!(e.message.contains("negative name length -5") && e.at == Location::Byte(41), "{e}");
    let mut b = bgeo_header(3, 1);
    b.extend_from_slice(&1i16.to_be_bytes());
    b.push(b's');
    b.extend_from_slice(&1u16.to_be_bytes());
    b.extend_from_slice(&4i32.to_be_bytes());
    b.extend_from_slice(&(-1i32).to_be_bytes());
    b.extend_from_slice(&[0; 64]);
    let e = read(&b).unwrap_err();
    assert!(e.message.contains("negative indexed string count -1"), "{e}");
    let e = read(b"# vtk DataFile Version 4.1\nt\nASCII\nDATASET POLYDATA\nPOINTS -5 float\n")
        .unwrap_err();
    assert!(e.message.contains("negative point count -5") && e.at == Location::Line(5), "{e}");
    let e = read(b"ply\nformat ascii 1.0\nelement vertex -3\n").unwrap_err();
    assert!(e.message.contains("negative element count -3") && e.at == Location::Line(3), "{e}");
    // A negative list length in a binary element before the vertices.
    let f = sample(2, 9, false);
    let p = write_ply(&f, Encoding::BigEndian, ["vx", "vy", "vz"], false);
    let mut p = replace_bytes(&p, b"list uchar int", b"list char int");
    let at = find_bytes(&p, b"end_header\n").unwrap() + "end_header\n".len();
    p[at] = 0xff; // the first face's length: -1 as a char
    let e = read(&p).unwrap_err();
    assert!(e.message.contains("negative list length"), "{e}");
    let e = read(b"# vtk DataFile Version 4.1\nt\nBINARY\nDATASET POLYDATA\nPOINTS 1 float\n\0\0\0\0\0\0\0\0\0\0\0\0\nPOINT_DATA 1\nFIELD f 1\nv 3 -1 float\n").unwrap_err();
    assert!(e.message.contains("negative tuple count -1"), "{e}");
}

/// `copies` concatenated gzip members of `chunk` zero bytes each (a multi-member stream, read
/// through in full by gzip tools), after the member `head`.
fn bomb(head: &[u8], chunk: usize, copies: usize) -> Vec<u8> {
    let mut v = gzip(head);
    let zeros = gzip(&vec![0u8; chunk]);
    for _ in 0..copies {
        v.extend_from_slice(&zeros);
    }
    v
}

#[test]
fn gzip_bombs_stop_at_what_the_header_implies() {
    let f = Frame { accel: None, ..sample(10, 10, false) };
    // 2 GiB of zeros after a valid 10-point BGEO, in about 2 MB of gzip.
    let b = write_bgeo(&f, "velocity", false);
    let data = bomb(&b, 16 << 20, 128);
    let mut r = Counting { data: &data, taken: 0 };
    let mut out = ParticleFrame::default();
    let e = io::read_frame_from(&mut r, None, &mut out).unwrap_err();
    assert!(e.message.contains("longer than its header implies"), "{e}");
    assert_eq!(e.at, Location::DecompressedByte(b.len() as u64), "{e}");
    assert!(r.taken < 200_000, "read {} of {} compressed bytes", r.taken, data.len());
    // A header claiming 10 points followed by zeros: the zeros are read as 10 records, and
    // the missing end marker stops it.
    let data = bomb(&b[..b.len() - 10 * 40 - 2], 16 << 20, 128);
    let mut r = Counting { data: &data, taken: 0 };
    let e = io::read_frame_from(&mut r, None, &mut out).unwrap_err();
    assert!(e.message.contains("end marker"), "{e}");
    assert!(r.taken < 200_000, "read {} compressed bytes", r.taken);
    // Whitespace after an ASCII VTK frame: refused past the budget.
    let v = write_vtk(&f, false, false, VtkVel::Vectors, "velocity");
    let mut data = gzip(&v);
    let spaces = gzip(&vec![b' '; 16 << 20]);
    for _ in 0..128 {
        data.extend_from_slice(&spaces);
    }
    let mut r = Counting { data: &data, taken: 0 };
    let e = io::read_frame_from(&mut r, None, &mut out).unwrap_err();
    assert!(e.message.contains("more than the header's counts imply"), "{e}");
    assert!(r.taken < 200_000, "read {} compressed bytes", r.taken);
    // Zeros after a binary VTK frame: an unknown keyword.
    let v = write_vtk(&f, true, false, VtkVel::Field, "velocity");
    let data = bomb(&v, 16 << 20, 128);
    let mut r = Counting { data: &data, taken: 0 };
    assert!(io::read_frame_from(&mut r, None, &mut out).is_err());
    assert!(r.taken < 200_000, "read {} compressed bytes", r.taken);
    // A PLY reader stops after the vertex element, so what follows is never decompressed.
    let p = write_ply(&f, Encoding::LittleEndian, ["vx", "vy", "vz"], false);
    let data = bomb(&p, 16 << 20, 128);
    let mut r = Counting { data: &data, taken: 0 };
    let info = io::read_frame_from(&mut r, None, &mut out).unwrap();
    assert_eq!(info.count, 10);
    assert!(r.taken < 200_000, "read {} compressed bytes", r.taken);
}

#[test]
fn nan_and_inf_are_read_as_data() {
    let mut f = sample(8, 11, false);
    for c in 0..6 {
        f.cols[c][c] = f32::NAN;
        f.cols[c][7 - c] = if c % 2 == 0 { f32::INFINITY } else { f32::NEG_INFINITY };
    }
    // A NaN with a payload survives the binary formats bit for bit.
    f.cols[4][2] = f32::from_bits(0x7fc0_1234);
    for (label, data, exact, _) in all_encodings(&f) {
        let (out, info) = read(&data).unwrap_or_else(|e| panic!("{label}: {e}"));
        check_frame(&out, &info, &f, exact, &label);
        assert!(out.x[0].is_nan() && out.vz[5].is_nan() && out.x[7] == f32::INFINITY, "{label}");
    }
    // ASCII spellings of NaN and infinity.
    let vtk = b"# vtk DataFile Version 4.1\nt\nASCII\nDATASET POLYDATA\nPOINTS 2 float\nnan -nan inf\n-inf NaN 1\n\
                POINT_DATA 2\nVECTORS v double\nInfinity 0 0 1e400 2 3\n";
    let (out, _) = read(vtk).unwrap();
    assert!(out.x[0].is_nan() && out.y[0].is_nan() && out.z[0] == f32::INFINITY);
    assert!(out.x[1] == f32::NEG_INFINITY && out.y[1].is_nan() && out.vx[1] == f32::INFINITY);
}

#[test]
fn bad_ids_and_values_are_located() {
    let f = Frame { accel: None, ..sample(3, 12, false) };
    let v = String::from_utf8(write_vtk(&f, false, false, VtkVel::Vectors, "velocity")).unwrap();
    let id_line = v.find("LOOKUP_TABLE id_table\n").unwrap() + "LOOKUP_TABLE id_table\n".len();
    let bad = format!("{}-4{}", &v[..id_line], &v[v[id_line..].find('\n').unwrap() + id_line..]);
    let e = read(bad.as_bytes()).unwrap_err();
    let line = 1 + bad[..id_line].matches('\n').count() as u64;
    assert!(e.message.contains("id -4") && e.at == Location::Line(line), "{e}");
    let bad = v.replacen("POINTS 3 float\n", "POINTS 3 float\n1.0 x2 ", 1);
    let e = read(bad.as_bytes()).unwrap_err();
    assert!(e.message.contains("`x2` is not a number") && e.at == Location::Line(6), "{e}");
    // A negative BGEO id, located at its byte.
    let mut b = write_bgeo(&f, "velocity", false);
    let first_record = b.len() - 2 - 3 * 40;
    b[first_record + 16..first_record + 20].copy_from_slice(&(-9i32).to_be_bytes());
    let e = read(&b).unwrap_err();
    assert!(e.message.contains("id -9") && e.at == Location::Byte(first_record as u64 + 16), "{e}");
    // Garbage after the BGEO end marker: tolerated up to 4 KiB, then an error.
    let mut b = write_bgeo(&f, "velocity", false);
    b.extend_from_slice(&[7; 4096]);
    read(&b).unwrap();
    b.push(7);
    assert!(read(&b).unwrap_err().message.contains("longer than its header implies"));
}

#[test]
fn vtk5_offsets_metadata_and_crlf_are_understood() {
    // VTK 5.1 cells (OFFSETS / CONNECTIVITY), METADATA blocks, doubles, CRLF line ends.
    let ascii = "# vtk DataFile Version 5.1\r\nvtk output\r\nASCII\r\nDATASET UNSTRUCTURED_GRID\r\n\
                 POINTS 2 double\r\n0.5 1.5 -2.5 3 4 5\r\nMETADATA\r\nINFORMATION 0\r\n\r\n\
                 CELLS 3 2\r\nOFFSETS vtktypeint64\r\n0 1 2\r\nCONNECTIVITY vtktypeint64\r\n0 1\r\n\
                 CELL_TYPES 2\r\n1 1\r\nPOINT_DATA 2\r\nFIELD FieldData 2\r\n\
                 v 3 2 double\r\n0.25 0 0 1 1 1\r\nMETADATA\r\nINFORMATION 1\r\nNAME L2_NORM_RANGE LOCATION vtkDataArray\r\n\
                 DATA 2 0 1.7\r\n\r\nid 1 2 vtktypeint64\r\n5 6\r\n";
    let (out, info) = read(ascii.as_bytes()).unwrap();
    assert_eq!((info.count, info.has_ids, info.encoding), (2, true, Encoding::Ascii));
    assert_eq!(
        (out.x.clone(), out.z.clone(), out.vx.clone(), out.id.clone()),
        (vec![0.5, 3.0], vec![-2.5, 5.0], vec![0.25, 1.0], vec![5, 6])
    );
    // The same cells in binary.
    let mut b = b"# vtk DataFile Version 5.1\nvtk output\nBINARY\nDATASET UNSTRUCTURED_GRID\nPOINTS 1 float\n".to_vec();
    for x in [1.0f32, 2.0, 3.0] {
        be32(&mut b, x.to_bits());
    }
    b.extend_from_slice(b"\nCELLS 2 1\nOFFSETS vtktypeint64\n");
    b.extend_from_slice(&[0; 16]);
    b.extend_from_slice(b"\nCONNECTIVITY vtktypeint64\n");
    b.extend_from_slice(&[0; 8]);
    b.extend_from_slice(b"\nPOINT_DATA 1\nVECTORS velocity double\n");
    for x in [0.5f64, -1.0, 2.0] {
        b.extend_from_slice(&x.to_bits().to_be_bytes());
    }
    b.push(b'\n');
    let (out, info) = read(&b).unwrap();
    assert_eq!((info.count, info.has_ids, out.id.clone()), (1, false, vec![0]));
    assert_eq!((out.y[0], out.vx[0], out.vy[0], out.vz[0]), (2.0, 0.5, -1.0, 2.0));
}
