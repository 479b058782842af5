//! Solver data in and foam out: readers for water particle frames (Houdini classic BGEO v5,
//! legacy VTK and PLY), numbered sequences of them with |Δv| per particle (METHOD §1), and
//! writers for foam frames.
//!
//! - Reading one frame: [`read_frame`] (below).
//! - Sequences: [`FramePattern`] (`sim/ParticleData_Fluid_#.bgeo`), [`FrameRange`] and
//!   [`Sequence`], which reads the frames in order and forms |Δv| with a [`DvMatcher`]
//!   (matching particles by id, since solvers reorder them); [`SequenceFrame::view`] is the
//!   core's [`WaterView`] with [`AccelSource::Magnitude`].
//! - Writing foam: [`write_foam`] in the [`FoamFormat`] chosen by [`FoamFormat::from_path`],
//!   through a temporary file and a rename ([`write_atomic`]); see [`foam`].
//!
//! [`read_frame`] opens a file, gunzips it (every gzip member) when it starts with the gzip
//! magic bytes (any format may be gzipped), recognises the format by its content (the extension only improves
//! the message when the content is not recognised) and reads the frame into a
//! [`ParticleFrame`], reusing its columns' allocations. [`read_frame_from`] and
//! [`read_frame_bytes`] do the same for any stream or byte slice, and [`bgeo`], [`vtk`] and
//! [`ply`] each have `read` / `read_bytes` for one format.
//!
//! # What is read
//!
//! - Position (required) and velocity (required, 3 components; the names each format accepts
//!   are listed in its module), the stable id when present (otherwise ids are `0..n` and
//!   [`FrameInfo::has_ids`] is false), and an acceleration when present. Every other
//!   attribute is skipped without being stored.
//! - Values are stored as f32 (doubles are rounded); ids as u32 (negative or larger ids, and
//!   non-integral float ids, are errors).
//! - **NaN and infinite values are data, not errors**: they are stored as read. froth's core
//!   skips and counts particles with a non-finite position or velocity, so such a particle
//!   never reaches the foam.
//!
//! # Errors and limits
//!
//! Every error is a [`FormatError`] with the byte offset (binary data; for a gzipped file, the
//! offset into the gunzipped data) or the line (ASCII data and text headers), and
//! [`read_frame`] adds the path. A stream that ends early names where the data ran out. No
//! input makes a reader panic or allocate without bound:
//!
//! - counts are checked (negative counts are errors, at most [`MAX_PARTICLES`] particles,
//!   sizes computed with checked arithmetic);
//! - the columns grow only as data actually arrives (a header claiming 2³⁰ points in a
//!   small stream fails at its end having allocated about as much as the data there), and
//!   when the length is known (a plain file, a slice) a count that does not fit in it is an error before any allocation;
//! - every reader reads no further than the header's counts justify plus 64 KiB of slack per
//!   section (plus [`MAX_ASCII_VALUE_BYTES`] per ASCII value): a stream that goes on longer (a
//!   gzip bomb) is an error, and decompression stops there;
//! - a BGEO stream may have at most [`BGEO_MAX_TRAILING`] bytes after its end marker.

pub mod bgeo;
pub mod foam;
pub mod matcher;
pub mod ply;
pub mod sequence;
mod source;
pub mod vtk;

pub use foam::{
    Fade, FoamCopy, FoamFormat, write_atomic, write_atomic_with, write_foam, write_foam_with,
};
pub use matcher::{DvMatcher, DvSource, MatchStats};
pub use sequence::{FramePattern, FrameRange, OwnedFrame, Sequence, SequenceError, SequenceFrame};

use crate::error::{Error, FormatError, Location, Result};
use flate2::read::MultiGzDecoder;
use froth_core::{AccelSource, WaterView};
use source::Src;
use std::io::Read;
use std::path::Path;

/// The most particles a frame may have (2³¹ − 1, the largest count BGEO can state).
pub const MAX_PARTICLES: u64 = i32::MAX as u64;

/// Bytes an ASCII value (with the whitespace around it) may take on average; bounds how far
/// an ASCII reader reads for a given count.
pub const MAX_ASCII_VALUE_BYTES: u64 = 128;

/// Bytes a BGEO stream may hold after its end marker (`0x00 0xff`) before it is an error.
pub const BGEO_MAX_TRAILING: u64 = 4096;

/// One frame of water particles as read from a file, in structure-of-arrays columns.
///
/// The readers clear and refill the columns, so reading a sequence into one `ParticleFrame`
/// allocates only while the particle count grows. After an error its contents are
/// unspecified (partly filled), never unbounded.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ParticleFrame {
    /// Position x.
    pub x: Vec<f32>,
    /// Position y.
    pub y: Vec<f32>,
    /// Position z.
    pub z: Vec<f32>,
    /// Velocity x.
    pub vx: Vec<f32>,
    /// Velocity y.
    pub vy: Vec<f32>,
    /// Velocity z.
    pub vz: Vec<f32>,
    /// Stable particle id from the file, or the index when the file has none.
    pub id: Vec<u32>,
    /// Acceleration x, when the file has one (otherwise empty, as are `ay` and `az`).
    pub ax: Vec<f32>,
    /// Acceleration y, when present.
    pub ay: Vec<f32>,
    /// Acceleration z, when present.
    pub az: Vec<f32>,
}

impl ParticleFrame {
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether the frame holds no particle.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Whether the acceleration columns are filled.
    pub fn has_acceleration(&self) -> bool {
        !self.ax.is_empty()
    }

    /// Errors with [`froth_core::Error::LengthMismatch`] naming the first column whose length
    /// differs from `x` (the acceleration columns may also all be empty). The readers always
    /// produce consistent frames; this guards frames built by hand.
    pub fn check(&self) -> froth_core::Result<()> {
        let n = self.len();
        let a = if self.has_acceleration() { n } else { 0 };
        for (column, want, got) in [
            ("y", n, self.y.len()),
            ("z", n, self.z.len()),
            ("vx", n, self.vx.len()),
            ("vy", n, self.vy.len()),
            ("vz", n, self.vz.len()),
            ("id", n, self.id.len()),
            ("ax", a, self.ax.len()),
            ("ay", a, self.ay.len()),
            ("az", a, self.az.len()),
        ] {
            if got != want {
                return Err(froth_core::Error::LengthMismatch { column, expected: want, got });
            }
        }
        Ok(())
    }

    /// The core's view of this frame with the per-particle |Δv| `dv` (from a
    /// [`DvMatcher`] or a [`Sequence`]) as the acceleration source of METHOD §1.
    pub fn view<'a>(&'a self, dv: &'a [f32]) -> froth_core::Result<WaterView<'a>> {
        WaterView::new(
            [&self.x, &self.y, &self.z],
            [&self.vx, &self.vy, &self.vz],
            AccelSource::Magnitude(dv),
        )
    }

    /// Empties every column, keeping the allocations.
    pub fn clear(&mut self) {
        for c in self.f32_columns_mut() {
            c.clear();
        }
        self.id.clear();
    }

    fn f32_columns_mut(&mut self) -> [&mut Vec<f32>; 9] {
        [
            &mut self.x,
            &mut self.y,
            &mut self.z,
            &mut self.vx,
            &mut self.vy,
            &mut self.vz,
            &mut self.ax,
            &mut self.ay,
            &mut self.az,
        ]
    }

    /// Fills `id` with `0..n` when the file had no ids, and checks that every column present
    /// has `n` entries (a reader bug otherwise).
    fn finish(&mut self, has_ids: bool, has_accel: bool) {
        let n = self.x.len();
        if !has_ids {
            self.id.clear();
            self.id.extend(0..n as u32);
        }
        if !has_accel {
            self.ax.clear();
            self.ay.clear();
            self.az.clear();
        }
        debug_assert!(
            [&self.y, &self.z, &self.vx, &self.vy, &self.vz].iter().all(|c| c.len() == n)
        );
        debug_assert_eq!(self.id.len(), n);
        debug_assert!(!has_accel || [&self.ax, &self.ay, &self.az].iter().all(|c| c.len() == n));
    }
}

/// A particle file format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// Houdini classic BGEO version 5.
    Bgeo,
    /// Legacy VTK (`# vtk DataFile`).
    Vtk,
    /// Stanford PLY.
    Ply,
}

/// How the values of a file are encoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Encoding {
    /// Text.
    Ascii,
    /// Binary, most significant byte first.
    BigEndian,
    /// Binary, least significant byte first.
    LittleEndian,
}

/// What a reader found, besides the particles.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameInfo {
    /// The file's format.
    pub format: Format,
    /// The value encoding.
    pub encoding: Encoding,
    /// Whether the file was gzip-compressed.
    pub gzip: bool,
    /// Number of particles read.
    pub count: usize,
    /// Whether the file had an id attribute (otherwise the ids are `0..count`).
    pub has_ids: bool,
    /// Whether the file had an acceleration attribute (then `ax ay az` are filled).
    pub has_acceleration: bool,
    /// Bytes consumed from the (gunzipped) stream.
    pub bytes: u64,
}

/// Reads the particle file at `path` into `out` (whose allocations are reused), gunzipping
/// it when it starts with the gzip magic and recognising the format by its content.
///
/// Errors name the path and the byte offset or line.
pub fn read_frame(path: &Path, out: &mut ParticleFrame) -> Result<FrameInfo> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let len = file.metadata().ok().filter(|m| m.is_file()).map(|m| m.len());
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
    read_any(file, len, name, out).map_err(|e| Error::format(path, e))
}

/// Reads one particle frame of any supported format from a stream (gzipped or not) into
/// `out`. `known_len` is the stream's length when known: a count that cannot fit in it is
/// then an error before anything is allocated.
pub fn read_frame_from(
    r: impl Read,
    known_len: Option<u64>,
    out: &mut ParticleFrame,
) -> std::result::Result<FrameInfo, FormatError> {
    read_any(r, known_len, "", out)
}

/// Reads one particle frame of any supported format (gzipped or not) from a byte slice.
pub fn read_frame_bytes(
    data: &[u8],
    out: &mut ParticleFrame,
) -> std::result::Result<FrameInfo, FormatError> {
    read_any(data, Some(data.len() as u64), "", out)
}

fn read_any(
    r: impl Read,
    known_len: Option<u64>,
    name: &str,
    out: &mut ParticleFrame,
) -> std::result::Result<FrameInfo, FormatError> {
    let mut src = open(r, known_len)?;
    match detect(&mut src, name)? {
        Format::Bgeo => bgeo::read_src(&mut src, out),
        Format::Vtk => vtk::read_src(&mut src, out),
        Format::Ply => ply::read_src(&mut src, out),
    }
}

/// Reads with the reader of `want`, after gunzipping; a stream of another format is an error.
fn read_as(
    want: Format,
    r: impl Read,
    known_len: Option<u64>,
    out: &mut ParticleFrame,
) -> std::result::Result<FrameInfo, FormatError> {
    let mut src = open(r, known_len)?;
    let hint = match want {
        Format::Bgeo => "x.bgeo",
        Format::Vtk => "x.vtk",
        Format::Ply => "x.ply",
    };
    let got = detect(&mut src, hint)?;
    if got != want {
        return Err(src.err(format!("this is a {got:?} stream, not {want:?}")));
    }
    match want {
        Format::Bgeo => bgeo::read_src(&mut src, out),
        Format::Vtk => vtk::read_src(&mut src, out),
        Format::Ply => ply::read_src(&mut src, out),
    }
}

/// The first bytes of a stream, put back in front of the rest.
type Prefixed<R> = std::io::Chain<std::io::Take<std::io::Cursor<[u8; 2]>>, R>;

/// A plain or gunzipped stream.
enum Input<R: Read> {
    Plain(Prefixed<R>),
    Gz(Box<MultiGzDecoder<Prefixed<R>>>),
}

impl<R: Read> Read for Input<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        match self {
            Input::Plain(r) => r.read(buf),
            Input::Gz(r) => r.read(buf),
        }
    }
}

/// Opens `r` as a source, through a gzip decoder when it starts with the gzip magic.
fn open<R: Read>(
    mut r: R,
    known_len: Option<u64>,
) -> std::result::Result<Src<Input<R>>, FormatError> {
    let mut head = [0u8; 2];
    let mut k = 0;
    while k < 2 {
        match r.read(&mut head[k..]) {
            Ok(0) => break,
            Ok(n) => k += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => {
                return Err(FormatError {
                    at: Location::Byte(k as u64),
                    message: "cannot read the data".into(),
                    source: Some(e),
                });
            }
        }
    }
    let prefixed = std::io::Cursor::new(head).take(k as u64).chain(r);
    Ok(if k == 2 && head == [0x1f, 0x8b] {
        Src::new(Input::Gz(Box::new(MultiGzDecoder::new(prefixed))), None, true)
    } else {
        Src::new(Input::Plain(prefixed), known_len, false)
    })
}

/// Recognises the format from the first bytes; `name` (a file name, possibly empty) only
/// shapes the message when they are not recognised.
fn detect<R: Read>(src: &mut Src<R>, name: &str) -> std::result::Result<Format, FormatError> {
    let head = src.peek_n(16)?;
    let lower = head.to_ascii_lowercase();
    if head.starts_with(b"Bgeo") {
        return Ok(Format::Bgeo);
    }
    if lower.starts_with(b"# vtk") {
        return Ok(Format::Vtk);
    }
    if head.starts_with(b"ply\n") || head.starts_with(b"ply\r\n") {
        return Ok(Format::Ply);
    }
    let name = name.to_ascii_lowercase();
    let base = name.strip_suffix(".gz").unwrap_or(&name);
    let bgeo_name = [".bgeo", ".geo", ".bhclassic", ".hclassic"].iter().any(|e| base.ends_with(e));
    let first = head.iter().copied().find(|b| !b.is_ascii_whitespace());
    let msg = if head.starts_with(b"PGEOMETRY") {
        "this is an ASCII classic Houdini geometry (PGEOMETRY); froth reads binary classic \
         BGEO v5 only: save it with the `.bhclassic` extension (or `gconvert in.geo \
         out.bhclassic`) and read that file"
            .to_string()
    } else if head.starts_with(&[0x7f, b'N']) || matches!(first, Some(b'{' | b'[')) {
        format!("{} {JSON_BGEO}", describe(head))
    } else if base.ends_with(".sc") {
        format!(
            "{}: Blosc-compressed `.sc` geometry is not supported; save as `.bgeo` or \
             `.bgeo.gz` ({JSON_BGEO})",
            describe(head)
        )
    } else if bgeo_name {
        format!("{}: not a classic BGEO v5 file (no `Bgeo` magic); {JSON_BGEO}", describe(head))
    } else if head.is_empty() {
        "the file is empty".to_string()
    } else {
        format!(
            "{}: not a particle file froth can read (it reads classic BGEO v5 starting \
             `Bgeo`, legacy VTK starting `# vtk`, and PLY starting `ply`, each optionally gzipped)",
            describe(head)
        )
    };
    Err(src.err(msg))
}

/// The message for Houdini's newer JSON-based geometry.
const JSON_BGEO: &str = "this looks like Houdini's newer JSON-based geometry (binary JSON \
    starts with 0x7f 'N', ASCII JSON with `[` or `{`), and froth reads classic BGEO v5 only: \
    re-export it in the classic format, e.g. with Houdini's `gconvert in.bgeo out.bhclassic` \
    or a Geometry ROP writing `.bhclassic`, or write the particles with partio (its BGEO \
    writer is classic v5), and read that file";

/// The first bytes, for a message.
fn describe(head: &[u8]) -> String {
    let shown: Vec<String> = head.iter().take(8).map(|b| format!("{b:02x}")).collect();
    format!("first bytes {}", shown.join(" "))
}

/// Which optional or required quantity an attribute holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Role {
    Velocity,
    Id,
    Accel,
}

/// Names of a 3-component velocity attribute, in order of preference.
pub(crate) const VELOCITY_NAMES: [&str; 3] = ["velocity", "v", "vel"];
/// Names of a 3-component acceleration attribute, in order of preference.
pub(crate) const ACCEL_NAMES: [&str; 3] = ["acceleration", "a", "accel"];

/// The role and preference rank (lower is better) of a whole-vector attribute name.
pub(crate) fn vector_role(name: &[u8]) -> Option<(Role, usize)> {
    if name == b"id" {
        return Some((Role::Id, 0));
    }
    if let Some(k) = VELOCITY_NAMES.iter().position(|n| n.as_bytes() == name) {
        return Some((Role::Velocity, k));
    }
    ACCEL_NAMES.iter().position(|n| n.as_bytes() == name).map(|k| (Role::Accel, k))
}

/// A u32 id from an integer value, or an error message.
pub(crate) fn id_from_i64(v: i64) -> std::result::Result<u32, String> {
    u32::try_from(v).map_err(|_| format!("id {v} is outside 0..=4294967295"))
}

/// A u32 id from a float value (it must be integral and in range), or an error message.
pub(crate) fn id_from_f64(v: f64) -> std::result::Result<u32, String> {
    if v.fract() == 0.0 && (0.0..=u32::MAX as f64).contains(&v) {
        Ok(v as u32)
    } else {
        Err(format!("id {v} is not an integer in 0..=4294967295"))
    }
}

/// Parses an ASCII number token as f32 (`nan` and `inf` included).
pub(crate) fn parse_f32(tok: &[u8]) -> std::result::Result<f32, String> {
    std::str::from_utf8(tok)
        .ok()
        .and_then(|s| s.parse::<f32>().ok())
        .ok_or_else(|| format!("`{}` is not a number", String::from_utf8_lossy(tok)))
}

/// Parses an ASCII id token: an integer, or an integral float.
pub(crate) fn parse_id(tok: &[u8]) -> std::result::Result<u32, String> {
    let s = std::str::from_utf8(tok).map_err(|_| "an id is not text".to_string())?;
    if let Ok(v) = s.parse::<i64>() {
        return id_from_i64(v);
    }
    match s.parse::<f64>() {
        Ok(v) => id_from_f64(v),
        Err(_) => Err(format!("`{s}` is not an id")),
    }
}

/// Parses a count token (decimal, non-negative, at most `max`).
pub(crate) fn parse_count(tok: &[u8], what: &str, max: u64) -> std::result::Result<u64, String> {
    let s = std::str::from_utf8(tok).unwrap_or("");
    match s.parse::<i128>() {
        Ok(v) if v < 0 => Err(format!("negative {what} {v}")),
        Ok(v) if v > max as i128 => Err(format!("{what} {v} exceeds the maximum {max}")),
        Ok(v) => Ok(v as u64),
        Err(_) => Err(format!("{what} `{}` is not a count", String::from_utf8_lossy(tok))),
    }
}

/// A binary scalar type of VTK and PLY.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Ty {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
}

impl Ty {
    /// Bytes per value.
    pub(crate) fn size(self) -> usize {
        match self {
            Ty::I8 | Ty::U8 => 1,
            Ty::I16 | Ty::U16 => 2,
            Ty::I32 | Ty::U32 | Ty::F32 => 4,
            Ty::I64 | Ty::U64 | Ty::F64 => 8,
        }
    }

    fn raw(b: &[u8], le: bool) -> u64 {
        let mut v = 0u64;
        if le {
            for &x in b.iter().rev() {
                v = (v << 8) | x as u64;
            }
        } else {
            for &x in b {
                v = (v << 8) | x as u64;
            }
        }
        v
    }

    /// The value at the start of `b` (at least `size()` bytes) as f32 (doubles and integers
    /// are rounded to the nearest f32).
    pub(crate) fn f32(self, b: &[u8], le: bool) -> f32 {
        match self {
            Ty::F32 => {
                let w = [b[0], b[1], b[2], b[3]];
                f32::from_bits(if le { u32::from_le_bytes(w) } else { u32::from_be_bytes(w) })
            }
            Ty::F64 => f64::from_bits(Ty::raw(&b[..8], le)) as f32,
            _ => match self.int(b, le) {
                Ok(v) => v as f32,
                Err(v) => v as f32,
            },
        }
    }

    /// The integer at the start of `b`: `Ok` as i64 or, for a u64 above `i64::MAX`, `Err`
    /// with the value. Floats are not integers (callers use [`Ty::id`]).
    fn int(self, b: &[u8], le: bool) -> std::result::Result<i64, u64> {
        let n = self.size();
        let r = Ty::raw(&b[..n], le);
        Ok(match self {
            Ty::I8 => r as u8 as i8 as i64,
            Ty::I16 => r as u16 as i16 as i64,
            Ty::I32 => r as u32 as i32 as i64,
            Ty::I64 => r as i64,
            Ty::U64 if r > i64::MAX as u64 => return Err(r),
            _ => r as i64,
        })
    }

    /// The value at the start of `b` as an id, or an error message.
    pub(crate) fn id(self, b: &[u8], le: bool) -> std::result::Result<u32, String> {
        match self {
            Ty::F32 | Ty::F64 => {
                let v = if self == Ty::F32 {
                    self.f32(b, le) as f64
                } else {
                    f64::from_bits(Ty::raw(&b[..8], le))
                };
                id_from_f64(v)
            }
            _ => match self.int(b, le) {
                Ok(v) => id_from_i64(v),
                Err(v) => Err(format!("id {v} is outside 0..=4294967295")),
            },
        }
    }

    /// The integer at the start of `b` as a non-negative count (list lengths), or `None`.
    pub(crate) fn count(self, b: &[u8], le: bool) -> Option<u64> {
        match self {
            Ty::F32 | Ty::F64 => None,
            _ => match self.int(b, le) {
                Ok(v) => u64::try_from(v).ok(),
                Err(v) => Some(v),
            },
        }
    }
}
