//! Writers for foam frames: classic BGEO v5, PLY and legacy VTK.
//!
//! Every format stores one point per live foam particle with the attributes
//!
//! | attribute  | meaning                                          | BGEO           | PLY            | VTK                          |
//! | ---------- | ------------------------------------------------ | -------------- | -------------- | ---------------------------- |
//! | position   | x y z                                            | `P` (record)   | `x y z` float  | `POINTS float`               |
//! | `velocity` | vx vy vz (m/s)                                   | vector 3       | `vx vy vz` float | `VECTORS velocity float`   |
//! | `life`     | remaining lifetime (s, METHOD §11)               | float          | float          | `SCALARS life float`         |
//! | `age`      | time since emission (s, METHOD §11)              | float          | float          | `SCALARS age float`          |
//! | `alpha`    | fade alpha of METHOD §11, [`froth_core::lifetime::fade`] | float  | float          | `SCALARS alpha float`        |
//! | `kind`     | [`froth_core::FoamKind`]: 0 surface, 1 wave, 2 spray | int        | uchar          | `SCALARS kind unsigned_char` |
//! | `id`       | stable foam id                                   | int            | uint           | `SCALARS id unsigned_int`    |
//!
//! - **BGEO**: Houdini classic BGEO version 5 as partio writes it (the layout is in
//!   [`super::bgeo`]): no primitives, no groups, point attributes in the order `id kind
//!   velocity life age alpha` (records of 12 words), gzip-compressed when the file name ends in
//!   `.gz`. Houdini's ints are signed 32-bit: an id ≥ 2³¹ is stored as its two's-complement
//!   bit pattern and shows as negative there (foam ids are a wrapping u32 counter, so this
//!   takes 2³¹ emitted particles). Houdini's own velocity name is `v`: rename the attribute
//!   (Attribute Rename SOP) for motion blur.
//! - **PLY**: one `vertex` element, properties `x y z vx vy vz life age alpha` (float), `kind`
//!   (uchar), `id` (uint); binary little endian ([`FoamFormat::Ply`], [`PLY_RECORD_BYTES`]
//!   per particle) or ASCII ([`FoamFormat::PlyAscii`], shortest round-trip decimals).
//! - **VTK**: legacy `DataFile Version 3.0`, BINARY (big-endian), `DATASET POLYDATA` with one
//!   `VERTICES` cell per point (so ParaView draws them without a Glyph), the attributes as
//!   `POINT_DATA` arrays.
//!
//! froth's readers ([`super::read_frame`]) read every one of these files back (position,
//! velocity and id; the other attributes are skipped). [`write_foam`] writes to a temporary
//! name in the target directory and renames it ([`write_atomic`]), so a failed write leaves
//! no file with the final name and no temporary file.

use crate::error::{Error, Result};
use flate2::Compression;
use flate2::write::GzEncoder;
use froth_core::lifetime::fade;
use froth_core::{FoamView, Params};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

/// A foam file format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FoamFormat {
    /// Houdini classic BGEO version 5 (big-endian).
    Bgeo,
    /// PLY, binary little endian.
    Ply,
    /// PLY, ASCII.
    PlyAscii,
    /// Legacy VTK, BINARY (big-endian) POLYDATA.
    Vtk,
}

impl FoamFormat {
    /// The format for a file name's extension, ignoring a final `.gz` (case-insensitive):
    /// `.bgeo` and `.bhclassic` are BGEO, `.ply` binary PLY, `.vtk` VTK; `None` otherwise.
    /// ASCII PLY is never chosen by name.
    pub fn from_path(path: &Path) -> Option<FoamFormat> {
        let name = path.file_name()?.to_str()?.to_ascii_lowercase();
        let base = name.strip_suffix(".gz").unwrap_or(&name);
        let ext = Path::new(base).extension()?.to_str()?;
        match ext {
            "bgeo" | "bhclassic" => Some(FoamFormat::Bgeo),
            "ply" => Some(FoamFormat::Ply),
            "vtk" => Some(FoamFormat::Vtk),
            _ => None,
        }
    }

    /// The usual file extension (without the dot).
    pub fn extension(self) -> &'static str {
        match self {
            FoamFormat::Bgeo => "bgeo",
            FoamFormat::Ply | FoamFormat::PlyAscii => "ply",
            FoamFormat::Vtk => "vtk",
        }
    }
}

/// The fade times of the written alpha: T_in and T_out of METHOD §11 (s).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fade {
    /// T_in, the fade-in time after emission.
    pub fade_in: f32,
    /// T_out, the fade-out time before death.
    pub fade_out: f32,
}

impl Fade {
    /// The fade times of `params` (`fade_in`, `fade_out`).
    pub fn from_params(params: &Params) -> Self {
        Fade { fade_in: params.fade_in, fade_out: params.fade_out }
    }

    /// The alpha of a particle of this `age` and remaining `life` (METHOD §11).
    #[inline]
    pub fn alpha(self, age: f32, life: f32) -> f32 {
        fade(age, life, self.fade_in, self.fade_out)
    }
}

/// An owned copy of a frame's live foam, so the foam can be written on another thread while
/// the pipeline runs the next frame. [`FoamCopy::copy_from`] reuses the columns' allocations.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FoamCopy {
    f32s: [Vec<f32>; 8],
    kind: Vec<u8>,
    id: Vec<u32>,
}

impl FoamCopy {
    /// Makes this a copy of `foam` (which must have columns of one length, as a
    /// [`FoamView`] from a workspace has).
    pub fn copy_from(&mut self, foam: &FoamView) {
        let src = [foam.x, foam.y, foam.z, foam.vx, foam.vy, foam.vz, foam.life, foam.age];
        for (dst, src) in self.f32s.iter_mut().zip(src) {
            dst.clear();
            dst.extend_from_slice(src);
        }
        self.kind.clear();
        self.kind.extend_from_slice(foam.kind);
        self.id.clear();
        self.id.extend_from_slice(foam.id);
    }

    /// The copy as a view.
    pub fn view(&self) -> FoamView<'_> {
        let [x, y, z, vx, vy, vz, life, age] = &self.f32s;
        FoamView { x, y, z, vx, vy, vz, life, age, kind: &self.kind, id: &self.id }
    }
}

/// Bytes per particle of binary foam PLY: nine floats, a uchar and a uint.
pub const PLY_RECORD_BYTES: usize = 9 * 4 + 1 + 4;

/// The PLY header of a foam file of `n` particles, binary little endian or ASCII.
pub fn ply_header(n: usize, ascii: bool) -> String {
    let format = if ascii { "ascii" } else { "binary_little_endian" };
    let mut h = format!("ply\nformat {format} 1.0\ncomment froth foam\nelement vertex {n}\n");
    for p in ["x", "y", "z", "vx", "vy", "vz", "life", "age", "alpha"] {
        h.push_str(&format!("property float {p}\n"));
    }
    h.push_str("property uchar kind\nproperty uint id\nend_header\n");
    h
}

/// Writes `foam` to `path` in `format` (gzip-compressed when the name ends in `.gz`), with
/// the alpha of `fade`; see the module docs for the attributes.
///
/// The data goes to a temporary file in the same directory, which is renamed to `path` only
/// when everything is written and synced: on any error no file with the final name is
/// created (an existing one is left as it was) and the temporary file is removed.
pub fn write_foam(path: &Path, format: FoamFormat, foam: &FoamView, fade: Fade) -> Result<()> {
    write_foam_with(path, format, foam, fade, true)
}

/// [`write_foam`], with the temporary file synced to disk before the rename only when `sync`
/// (without it a power cut can leave a renamed file whose data never reached the disk; a
/// failed or killed run still leaves no half file).
pub fn write_foam_with(
    path: &Path,
    format: FoamFormat,
    foam: &FoamView,
    fade: Fade,
    sync: bool,
) -> Result<()> {
    check(foam)?;
    let gz = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("gz"));
    write_atomic_with(path, sync, |w| {
        if gz {
            // Level 1: foam frames are written every frame, and level 6 is several times
            // slower for files only slightly smaller.
            let mut e = GzEncoder::new(w, Compression::fast());
            write_foam_to(&mut e, format, foam, fade)?;
            e.finish().map(drop)
        } else {
            write_foam_to(w, format, foam, fade)
        }
    })
}

/// Writes `foam` in `format` (uncompressed) to a stream. Columns of different lengths are an
/// `InvalidInput` error before anything is written.
pub fn write_foam_to(
    w: impl Write,
    format: FoamFormat,
    foam: &FoamView,
    fade: Fade,
) -> io::Result<()> {
    check(foam).map_err(|e| io::Error::new(io::ErrorKind::InvalidInput, e.to_string()))?;
    let mut w = BufWriter::with_capacity(1 << 18, w);
    match format {
        FoamFormat::Bgeo => bgeo(&mut w, foam, fade)?,
        FoamFormat::Ply => ply_binary(&mut w, foam, fade)?,
        FoamFormat::PlyAscii => ply_ascii(&mut w, foam, fade)?,
        FoamFormat::Vtk => vtk(&mut w, foam, fade)?,
    }
    w.flush()
}

/// Creates `path` through a temporary file in the same directory: `write` fills it, then it is
/// synced and renamed to `path`. On any error (creating, writing, syncing, renaming) the
/// temporary file is removed, `path` is untouched, and the error names `path`.
pub fn write_atomic(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> io::Result<()>,
) -> Result<()> {
    write_atomic_with(path, true, write)
}

/// [`write_atomic`], syncing the temporary file before the rename only when `sync`.
pub fn write_atomic_with(
    path: &Path,
    sync: bool,
    write: impl FnOnce(&mut dyn Write) -> io::Result<()>,
) -> Result<()> {
    let tmp = temp_name(path).ok_or_else(|| {
        Error::io(path, io::Error::new(io::ErrorKind::InvalidInput, "not a file name"))
    })?;
    let file = std::fs::File::create(&tmp).map_err(|e| Error::io(path, e))?;
    let fill = || -> io::Result<()> {
        let mut file = file;
        write(&mut file)?;
        if sync { file.sync_all() } else { Ok(()) }
    };
    fill().and_then(|()| std::fs::rename(&tmp, path)).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(path, e)
    })
}

/// `.NAME.PID.tmp` beside `path`: hidden, and never matched by a sequence pattern ending in
/// the format's extension.
fn temp_name(path: &Path) -> Option<PathBuf> {
    let name = path.file_name()?.to_str()?;
    Some(path.with_file_name(format!(".{name}.{}.tmp", std::process::id())))
}

/// The particle count, or the first column whose length differs from `x`.
fn check(foam: &FoamView) -> froth_core::Result<usize> {
    let n = foam.len();
    for (column, got) in [
        ("foam.y", foam.y.len()),
        ("foam.z", foam.z.len()),
        ("foam.vx", foam.vx.len()),
        ("foam.vy", foam.vy.len()),
        ("foam.vz", foam.vz.len()),
        ("foam.life", foam.life.len()),
        ("foam.age", foam.age.len()),
        ("foam.kind", foam.kind.len()),
        ("foam.id", foam.id.len()),
    ] {
        if got != n {
            return Err(froth_core::Error::LengthMismatch { column, expected: n, got });
        }
    }
    Ok(n)
}

/// One BGEO point attribute definition with zero defaults (type 0 float, 1 int, 5 vector).
fn bgeo_attr(w: &mut impl Write, name: &str, comps: u16, ty: i32) -> io::Result<()> {
    w.write_all(&(name.len() as i16).to_be_bytes())?;
    w.write_all(name.as_bytes())?;
    w.write_all(&comps.to_be_bytes())?;
    w.write_all(&ty.to_be_bytes())?;
    w.write_all(&[0u8; 12][..4 * comps as usize])
}

fn bgeo(w: &mut impl Write, f: &FoamView, fade: Fade) -> io::Result<()> {
    let n = i32::try_from(f.len()).map_err(|_| {
        io::Error::new(io::ErrorKind::InvalidInput, "BGEO holds at most 2^31 - 1 points")
    })?;
    w.write_all(b"BgeoV")?;
    // version, points, primitives, point groups, primitive groups, point / vertex / primitive
    // / detail attributes.
    for word in [5, n, 0, 0, 0, 6, 0, 0, 0] {
        w.write_all(&i32::to_be_bytes(word))?;
    }
    for (name, comps, ty) in [
        ("id", 1, 1),
        ("kind", 1, 1),
        ("velocity", 3, 5),
        ("life", 1, 0),
        ("age", 1, 0),
        ("alpha", 1, 0),
    ] {
        bgeo_attr(w, name, comps, ty)?;
    }
    write_records(w, f.len(), |i, rec: &mut [u8; 48]| {
        let words = [
            f.x[i].to_bits(),
            f.y[i].to_bits(),
            f.z[i].to_bits(),
            1f32.to_bits(),
            f.id[i],
            f.kind[i] as u32,
            f.vx[i].to_bits(),
            f.vy[i].to_bits(),
            f.vz[i].to_bits(),
            f.life[i].to_bits(),
            f.age[i].to_bits(),
            fade.alpha(f.age[i], f.life[i]).to_bits(),
        ];
        put_be(rec, words);
    })?;
    w.write_all(&[0x00, 0xff])
}

/// Writes `n` records of `N` bytes, `record(i)` for i in 0..n, through a stack buffer: a few
/// large writes instead of a call and a copy per record (which took half of the BGEO
/// writer's time at 10⁶ particles).
fn write_records<const N: usize>(
    w: &mut impl Write,
    n: usize,
    mut record: impl FnMut(usize, &mut [u8; N]),
) -> io::Result<()> {
    const BYTES: usize = 1 << 16;
    let mut buf = [0u8; BYTES];
    let per = BYTES / N;
    for start in (0..n).step_by(per) {
        let end = (start + per).min(n);
        // Filled in place: a record built aside and copied in is read back by wide loads
        // from narrow stores, which stalled store forwarding.
        let (slots, _) = buf.as_chunks_mut::<N>();
        for (slot, i) in slots.iter_mut().zip(start..end) {
            record(i, slot);
        }
        w.write_all(&buf[..(end - start) * N])?;
    }
    Ok(())
}

/// Writes the words `v` big-endian into `rec`.
#[inline(always)]
fn put_be<const N: usize>(rec: &mut [u8], v: [u32; N]) {
    for (b, v) in rec.chunks_exact_mut(4).zip(v) {
        b.copy_from_slice(&v.to_be_bytes());
    }
}

/// The nine float properties of particle `i`, in PLY order.
fn ply_floats(f: &FoamView, fade: Fade, i: usize) -> [f32; 9] {
    let (life, age) = (f.life[i], f.age[i]);
    [f.x[i], f.y[i], f.z[i], f.vx[i], f.vy[i], f.vz[i], life, age, fade.alpha(age, life)]
}

fn ply_binary(w: &mut impl Write, f: &FoamView, fade: Fade) -> io::Result<()> {
    w.write_all(ply_header(f.len(), false).as_bytes())?;
    write_records(w, f.len(), |i, rec: &mut [u8; PLY_RECORD_BYTES]| {
        for (b, v) in rec.chunks_exact_mut(4).zip(ply_floats(f, fade, i)) {
            b.copy_from_slice(&v.to_le_bytes());
        }
        rec[36] = f.kind[i];
        rec[37..].copy_from_slice(&f.id[i].to_le_bytes());
    })
}

fn ply_ascii(w: &mut impl Write, f: &FoamView, fade: Fade) -> io::Result<()> {
    w.write_all(ply_header(f.len(), true).as_bytes())?;
    for i in 0..f.len() {
        for v in ply_floats(f, fade, i) {
            // `{}` prints the shortest decimal that reads back to the same f32.
            write!(w, "{v} ")?;
        }
        writeln!(w, "{} {}", f.kind[i], f.id[i])?;
    }
    Ok(())
}

/// Writes one big-endian f32 column of `n` values, `value(i)`.
fn vtk_floats(w: &mut impl Write, n: usize, value: impl Fn(usize) -> f32) -> io::Result<()> {
    write_records(w, n, |i, rec: &mut [u8; 4]| *rec = value(i).to_be_bytes())?;
    w.write_all(b"\n")
}

/// Writes one big-endian 3-vector column of `n` values, `value(i)`.
fn vtk_vectors(w: &mut impl Write, n: usize, value: impl Fn(usize) -> [f32; 3]) -> io::Result<()> {
    write_records(w, n, |i, rec: &mut [u8; 12]| put_be(rec, value(i).map(f32::to_bits)))?;
    w.write_all(b"\n")
}

fn vtk(w: &mut impl Write, f: &FoamView, fade: Fade) -> io::Result<()> {
    let n = f.len();
    if 2 * n as u64 > i32::MAX as u64 {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            "legacy VTK cell lists hold at most 2^31 - 1 values",
        ));
    }
    write!(w, "# vtk DataFile Version 3.0\nfroth foam\nBINARY\nDATASET POLYDATA\n")?;
    writeln!(w, "POINTS {n} float")?;
    vtk_vectors(w, n, |i| [f.x[i], f.y[i], f.z[i]])?;
    writeln!(w, "VERTICES {n} {}", 2 * n)?;
    write_records(w, n, |i, rec: &mut [u8; 8]| put_be(rec, [1, i as u32]))?;
    writeln!(w)?;
    writeln!(w, "POINT_DATA {n}")?;
    writeln!(w, "SCALARS id unsigned_int 1\nLOOKUP_TABLE default")?;
    write_records(w, n, |i, rec: &mut [u8; 4]| *rec = f.id[i].to_be_bytes())?;
    writeln!(w)?;
    writeln!(w, "SCALARS kind unsigned_char 1\nLOOKUP_TABLE default")?;
    w.write_all(f.kind)?;
    writeln!(w)?;
    writeln!(w, "VECTORS velocity float")?;
    vtk_vectors(w, n, |i| [f.vx[i], f.vy[i], f.vz[i]])?;
    writeln!(w, "SCALARS life float 1\nLOOKUP_TABLE default")?;
    vtk_floats(w, n, |i| f.life[i])?;
    writeln!(w, "SCALARS age float 1\nLOOKUP_TABLE default")?;
    vtk_floats(w, n, |i| f.age[i])?;
    writeln!(w, "SCALARS alpha float 1\nLOOKUP_TABLE default")?;
    vtk_floats(w, n, |i| fade.alpha(f.age[i], f.life[i]))
}
