//! Houdini classic BGEO version 5, as partio and SPlisHSPlasH write it (big-endian, plain or
//! gzipped).
//!
//! Layout (after gunzip): a 41-byte header (`Bgeo`, `V`, version 5, then the counts of points,
//! primitives, point groups, primitive groups, point, vertex, primitive and detail
//! attributes), the point attribute definitions, one record per point (`x y z w` then each
//! attribute's components in definition order, 4 bytes each), the primitive attribute
//! definitions and primitives (particle systems, type `0x8000`, are skipped), the detail
//! attribute definitions and values, and the end marker `0x00 0xff`.
//!
//! - Velocity: a 3-component float or vector point attribute named `velocity`, `v` or `vel`
//!   (in that order of preference). Acceleration likewise under `acceleration`, `a`, `accel`.
//! - Id: a 1-component int (or integral float) point attribute `id`.
//! - Not supported (clear errors): point or primitive groups, vertex attributes, primitives
//!   other than particle systems, `string` attributes, and Houdini's newer JSON-based
//!   `.bgeo` (re-export it as classic: `.bhclassic`, or through partio).
//! - At most [`super::BGEO_MAX_TRAILING`] bytes may follow the end marker; a record may be
//!   at most 1 MiB.

use super::source::{MAX_TAKE, Src};
use super::{Encoding, Format, FrameInfo, MAX_PARTICLES, ParticleFrame, Role};
use crate::error::{FormatError, Location};
use std::io::Read;

/// Reads a classic BGEO v5 stream (gzipped or not) into `out`.
pub fn read(r: impl Read, out: &mut ParticleFrame) -> Result<FrameInfo, FormatError> {
    super::read_as(Format::Bgeo, r, None, out)
}

/// Reads a classic BGEO v5 byte slice (gzipped or not) into `out`.
pub fn read_bytes(data: &[u8], out: &mut ParticleFrame) -> Result<FrameInfo, FormatError> {
    super::read_as(Format::Bgeo, data, Some(data.len() as u64), out)
}

/// Largest primitive count accepted (particle files hold one or a few particle systems).
const MAX_PRIMS: i32 = 1 << 20;

/// The big-endian word at byte `o` (one bounds check and one load, inlined: it runs for
/// every word of every record).
#[inline(always)]
fn be_u32(b: &[u8], o: usize) -> u32 {
    let w: [u8; 4] = b[o..o + 4].try_into().expect("a 4-byte slice");
    u32::from_be_bytes(w)
}

fn loc(gz: bool, off: u64) -> Location {
    if gz { Location::DecompressedByte(off) } else { Location::Byte(off) }
}

/// Reads one big-endian i32.
fn i32_at<R: Read>(src: &mut Src<R>, what: &str) -> Result<i32, FormatError> {
    let b = src.take(4, what)?;
    Ok(i32::from_be_bytes([b[0], b[1], b[2], b[3]]))
}

/// Reads one big-endian i16.
fn i16_at<R: Read>(src: &mut Src<R>, what: &str) -> Result<i16, FormatError> {
    let b = src.take(2, what)?;
    Ok(i16::from_be_bytes([b[0], b[1]]))
}

/// A non-negative count from the header.
fn count(src: &Src<impl Read>, v: i32, at: u64, what: &str) -> Result<u64, FormatError> {
    if v < 0 {
        return Err(FormatError::new(src.at_byte(at), format!("negative {what} count {v}")));
    }
    Ok(v as u64)
}

/// Where one needed quantity sits in a record.
#[derive(Clone, Copy)]
struct Slot {
    /// Byte offset in the record.
    off: usize,
    /// Preference rank of the name (lower is better).
    rank: usize,
    /// Whether the values are ints (ids only).
    int: bool,
}

/// What the point attribute definitions say.
#[derive(Default)]
struct Attrs {
    /// Words (4 bytes) per record.
    words: u64,
    vel: Option<Slot>,
    id: Option<Slot>,
    accel: Option<Slot>,
    /// Names seen, for the message when velocity is missing (at most a few).
    names: String,
}

/// Reads `n` attribute definitions; the first record word of the first one is `first_word`.
/// Roles are recorded only when `roles` is set (point attributes).
fn read_defs<R: Read>(
    src: &mut Src<R>,
    n: u64,
    first_word: u64,
    roles: bool,
    what: &str,
) -> Result<Attrs, FormatError> {
    let mut a = Attrs { words: first_word, ..Attrs::default() };
    for _ in 0..n {
        let at = src.offset();
        src.allow(16);
        let len = i16_at(src, what)?;
        if len < 0 {
            return Err(FormatError::new(
                src.at_byte(at),
                format!("negative name length {len} in {what}"),
            ));
        }
        src.allow(len as u64 + 6);
        let name = src.take(len as usize, what)?;
        let role = if roles { super::vector_role(name) } else { None };
        if roles && a.names.len() < 200 {
            if !a.names.is_empty() {
                a.names.push_str(", ");
            }
            a.names.push_str(&String::from_utf8_lossy(name));
        }
        let type_at = src.offset();
        let b = src.take(6, what)?;
        let comps = u16::from_be_bytes([b[0], b[1]]) as u64;
        let ty = i32::from_be_bytes([b[2], b[3], b[4], b[5]]);
        match ty {
            0 | 1 | 5 => {
                src.allow(comps * 4);
                src.skip(comps * 4, what)?;
            }
            4 => {
                let k = i32_at(src, what)?;
                let k = count(src, k, src.offset() - 4, "indexed string")?;
                for _ in 0..k {
                    src.allow(2);
                    let l = i16_at(src, what)?;
                    if l < 0 {
                        return Err(src.err(format!("negative string length {l} in {what}")));
                    }
                    src.allow(l as u64);
                    src.skip(l as u64, what)?;
                }
            }
            2 => {
                return Err(FormatError::new(
                    src.at_byte(type_at),
                    format!(
                        "{what}: `string` attributes are not supported (partio cannot read them either)"
                    ),
                ));
            }
            t => {
                return Err(FormatError::new(
                    src.at_byte(type_at),
                    format!("{what}: unknown attribute type {t}"),
                ));
            }
        }
        if let Some((role, rank)) = role {
            let slot = Slot { off: (a.words * 4) as usize, rank, int: ty == 1 };
            let bad = |need: &str| {
                FormatError::new(
                    src.at_byte(type_at),
                    format!(
                        "point attribute `{}` has {comps} component(s) of type {ty}; {need}",
                        a.names.rsplit(", ").next().unwrap_or("")
                    ),
                )
            };
            let (place, ok, need) = match role {
                Role::Velocity => {
                    (&mut a.vel, comps == 3 && (ty == 0 || ty == 5), "a velocity needs 3 floats")
                }
                Role::Accel => (
                    &mut a.accel,
                    comps == 3 && (ty == 0 || ty == 5),
                    "an acceleration needs 3 floats",
                ),
                Role::Id => (&mut a.id, comps == 1 && (ty == 0 || ty == 1), "an id needs 1 int"),
            };
            if place.is_none_or(|p| rank < p.rank) {
                if !ok {
                    return Err(bad(need));
                }
                *place = Some(slot);
            }
        }
        a.words += comps;
        if a.words * 4 > MAX_TAKE as u64 {
            return Err(FormatError::new(
                src.at_byte(type_at),
                format!("{what}: records of more than {MAX_TAKE} bytes are not supported"),
            ));
        }
    }
    Ok(a)
}

pub(crate) fn read_src<R: Read>(
    src: &mut Src<R>,
    out: &mut ParticleFrame,
) -> Result<FrameInfo, FormatError> {
    src.set_text(false);
    out.clear();
    let mut h = [0u8; 41];
    h.copy_from_slice(src.take(41, "the BGEO header")?);
    if &h[0..4] != b"Bgeo" {
        return Err(FormatError::new(src.at_byte(0), "not a classic BGEO file (no `Bgeo` magic)"));
    }
    if h[4] != b'V' {
        return Err(FormatError::new(
            src.at_byte(4),
            format!("expected `V` after `Bgeo`, found 0x{:02x}", h[4]),
        ));
    }
    let word =
        |k: usize| i32::from_be_bytes([h[5 + 4 * k], h[6 + 4 * k], h[7 + 4 * k], h[8 + 4 * k]]);
    let version = word(0);
    if version != 5 {
        return Err(FormatError::new(
            src.at_byte(5),
            format!("BGEO version {version}: froth reads classic BGEO version 5 only"),
        ));
    }
    let field = |k: usize| 5 + 4 * k as u64;
    let n = count(src, word(1), field(1), "point")?;
    let n_prims = word(2);
    count(src, n_prims, field(2), "primitive")?;
    if n_prims > MAX_PRIMS {
        return Err(FormatError::new(
            src.at_byte(field(2)),
            format!("{n_prims} primitives: froth reads particle files with at most {MAX_PRIMS}"),
        ));
    }
    let n_prims = n_prims as u64;
    for (k, what) in [(3, "point group"), (4, "primitive group"), (6, "vertex attribute")] {
        let v = count(src, word(k), field(k), what)?;
        if v != 0 {
            return Err(FormatError::new(
                src.at_byte(field(k)),
                format!(
                    "{v} {what}s: not supported (froth reads particle BGEO without groups or \
                     vertex attributes, as partio writes it); delete them before export"
                ),
            ));
        }
    }
    let n_point_attr = count(src, word(5), field(5), "point attribute")?;
    let n_prim_attr = count(src, word(7), field(7), "primitive attribute")?;
    let n_detail_attr = count(src, word(8), field(8), "detail attribute")?;

    let attrs = read_defs(src, n_point_attr, 4, true, "the point attribute definitions")?;
    let Some(vel) = attrs.vel else {
        return Err(src.err(format!(
            "no velocity: froth needs a 3-component float or vector point attribute named \
             `velocity`, `v` or `vel` (this file has: {})",
            if attrs.names.is_empty() { "position only" } else { &attrs.names }
        )));
    };
    let rb = (attrs.words * 4) as usize;
    let body = n.checked_mul(rb as u64).filter(|_| n <= MAX_PARTICLES).ok_or_else(|| {
        src.err(format!("{n} points of {rb} bytes: more than froth reads ({MAX_PARTICLES} points)"))
    })?;
    if let Some(left) = src.remaining_known()
        && body.saturating_add(2) > left
    {
        return Err(src.short(format!(
            "unexpected end of data: the header claims {n} points of {rb} bytes ({body} bytes) \
             but only {left} bytes follow the attribute definitions"
        )));
    }
    src.allow(body + 2);
    let (id, accel) = (attrs.id, attrs.accel);
    let reserve = if src.remaining_known().is_some() { n as usize } else { 0 };
    reserve_all(out, reserve, accel.is_some());
    let gz = src.gunzipped();
    let mut left = n;
    while left > 0 {
        let at0 = src.offset();
        let chunk = src.take_units(rb, left, "the point records")?;
        let k = chunk.len() / rb;
        for (i, rec) in chunk.chunks_exact(rb).enumerate() {
            out.x.push(f32::from_bits(be_u32(rec, 0)));
            out.y.push(f32::from_bits(be_u32(rec, 4)));
            out.z.push(f32::from_bits(be_u32(rec, 8)));
            out.vx.push(f32::from_bits(be_u32(rec, vel.off)));
            out.vy.push(f32::from_bits(be_u32(rec, vel.off + 4)));
            out.vz.push(f32::from_bits(be_u32(rec, vel.off + 8)));
            if let Some(s) = id {
                let w = be_u32(rec, s.off);
                let v = if s.int {
                    super::id_from_i64(w as i32 as i64)
                } else {
                    super::id_from_f64(f32::from_bits(w) as f64)
                };
                let v = v.map_err(|m| {
                    FormatError::new(
                        loc(gz, at0 + (i * rb + s.off) as u64),
                        format!("point {}: {m}", n - left + i as u64),
                    )
                })?;
                out.id.push(v);
            }
            if let Some(s) = accel {
                out.ax.push(f32::from_bits(be_u32(rec, s.off)));
                out.ay.push(f32::from_bits(be_u32(rec, s.off + 4)));
                out.az.push(f32::from_bits(be_u32(rec, s.off + 8)));
            }
        }
        left -= k as u64;
    }

    // Primitives: particle systems only, skipped.
    let prim = read_defs(src, n_prim_attr, 0, false, "the primitive attribute definitions")?;
    let idx = if n >= 1 << 16 { 4 } else { 2 };
    for _ in 0..n_prims {
        src.allow(8);
        let at = src.offset();
        let ty = i32_at(src, "the primitives")?;
        if ty != 0x8000 {
            return Err(FormatError::new(
                src.at_byte(at),
                format!("primitive type 0x{ty:x}: froth reads particle systems (0x8000) only"),
            ));
        }
        let size = i32_at(src, "the primitives")?;
        let size = count(src, size, at + 4, "particle-system vertex")?;
        if size > n {
            return Err(FormatError::new(
                src.at_byte(at + 4),
                format!("a particle system of {size} vertices in a file of {n} points"),
            ));
        }
        let bytes = size * idx + prim.words * 4;
        src.allow(bytes);
        src.skip(bytes, "the primitives")?;
    }

    // Detail attributes: one record, skipped.
    let detail = read_defs(src, n_detail_attr, 0, false, "the detail attribute definitions")?;
    src.allow(detail.words * 4 + 2);
    src.skip(detail.words * 4, "the detail attributes")?;

    let at = src.offset();
    let b = src.take(2, "the end marker")?;
    let end = [b[0], b[1]];
    if end != [0x00, 0xff] {
        return Err(FormatError::new(
            src.at_byte(at),
            format!("expected the end marker 00 ff, found {:02x} {:02x}", end[0], end[1]),
        ));
    }
    let bytes = src.offset();
    if src.trailing(super::BGEO_MAX_TRAILING)?.is_none() {
        return Err(FormatError::new(
            src.at_byte(bytes),
            format!(
                "more than {} bytes follow the end marker: the stream is longer than its \
                 header implies (a gzip bomb or concatenated files?)",
                super::BGEO_MAX_TRAILING
            ),
        ));
    }
    out.finish(id.is_some(), accel.is_some());
    Ok(FrameInfo {
        format: Format::Bgeo,
        encoding: Encoding::BigEndian,
        gzip: gz,
        count: out.len(),
        has_ids: id.is_some(),
        has_acceleration: accel.is_some(),
        bytes,
    })
}

/// Reserves `n` more entries in the columns that will be filled.
pub(crate) fn reserve_all(out: &mut ParticleFrame, n: usize, accel: bool) {
    if n == 0 {
        return;
    }
    for c in [&mut out.x, &mut out.y, &mut out.z, &mut out.vx, &mut out.vy, &mut out.vz] {
        c.reserve(n);
    }
    out.id.reserve(n);
    if accel {
        for c in [&mut out.ax, &mut out.ay, &mut out.az] {
            c.reserve(n);
        }
    }
}
