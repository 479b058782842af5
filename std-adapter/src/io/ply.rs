//! Stanford PLY: `ascii`, `binary_little_endian` and `binary_big_endian`.
//!
//! - The `vertex` element must have `x y z` and a velocity as `vx vy vz`, `velocity_x
//!   velocity_y velocity_z` or `u v w` (in that order of preference); `ax ay az` or
//!   `acceleration_x acceleration_y acceleration_z` and `id` are read when present. Other
//!   properties are skipped (froth's own foam PLY, with `life age kind`, reads back as is).
//! - Elements before `vertex` are skipped (list properties included); elements after it are
//!   not read at all. List properties inside `vertex` are not supported.
//! - Types: `char uchar short ushort int uint float double` and their sized names `int8`
//!   … `float64`.
//! - Header errors are located by line; binary data by byte, ASCII data by line. A header may
//!   have at most 10,000 lines of at most 4 KiB.

use super::source::Src;
use super::{Encoding, Format, FrameInfo, MAX_ASCII_VALUE_BYTES, MAX_PARTICLES, ParticleFrame, Ty};
use crate::error::{FormatError, Location};
use std::io::Read;

/// Reads a PLY stream (gzipped or not) into `out`.
pub fn read(r: impl Read, out: &mut ParticleFrame) -> Result<FrameInfo, FormatError> {
    super::read_as(Format::Ply, r, None, out)
}

/// Reads a PLY byte slice (gzipped or not) into `out`.
pub fn read_bytes(data: &[u8], out: &mut ParticleFrame) -> Result<FrameInfo, FormatError> {
    super::read_as(Format::Ply, data, Some(data.len() as u64), out)
}

const MAX_LINE: usize = 4096;
const MAX_HEADER_LINES: u32 = 10_000;
const MAX_TOKEN: usize = 128;

/// Velocity property names, in order of preference.
const VELOCITY: [[&str; 3]; 3] =
    [["vx", "vy", "vz"], ["velocity_x", "velocity_y", "velocity_z"], ["u", "v", "w"]];
/// Acceleration property names, in order of preference.
const ACCEL: [[&str; 3]; 2] =
    [["ax", "ay", "az"], ["acceleration_x", "acceleration_y", "acceleration_z"]];

fn ty_of(name: &[u8]) -> Option<Ty> {
    Some(match name {
        b"char" | b"int8" => Ty::I8,
        b"uchar" | b"uint8" => Ty::U8,
        b"short" | b"int16" => Ty::I16,
        b"ushort" | b"uint16" => Ty::U16,
        b"int" | b"int32" => Ty::I32,
        b"uint" | b"uint32" => Ty::U32,
        b"float" | b"float32" => Ty::F32,
        b"double" | b"float64" => Ty::F64,
        _ => return None,
    })
}

/// One property of an element.
struct Prop {
    name: Vec<u8>,
    ty: Ty,
    /// For a list: the type of the length.
    list: Option<Ty>,
}

/// One element of the header.
struct Elem {
    name: Vec<u8>,
    count: u64,
    props: Vec<Prop>,
}

/// What a vertex property feeds.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Use {
    Skip,
    /// Column 0..9: x y z vx vy vz ax ay az.
    Col(usize),
    Id,
}

pub(crate) fn read_src<R: Read>(
    src: &mut Src<R>,
    out: &mut ParticleFrame,
) -> Result<FrameInfo, FormatError> {
    out.clear();
    src.set_text(true);
    let mut lines = 0u32;
    let mut enc = None;
    let mut elems: Vec<Elem> = Vec::new();
    let mut at;
    loop {
        lines += 1;
        if lines > MAX_HEADER_LINES {
            return Err(src.err(format!("a PLY header of more than {MAX_HEADER_LINES} lines")));
        }
        src.allow(MAX_LINE as u64);
        at = src.here();
        let Some(l) = src.line(MAX_LINE, "the PLY header")? else {
            return Err(src.err("unexpected end of data in the PLY header (no end_header)"));
        };
        let w: Vec<&[u8]> =
            l.split(|b| b.is_ascii_whitespace()).filter(|w| !w.is_empty()).collect();
        let e = |m: String| FormatError::new(at, m);
        if lines == 1 {
            if w != [b"ply"] {
                return Err(e("not a PLY file (the first line is not `ply`)".into()));
            }
            continue;
        }
        match w.first().copied() {
            None => {}
            Some(b"comment" | b"obj_info") => {}
            Some(b"format") => {
                enc = Some(match w.get(1).copied() {
                    Some(b"ascii") => Encoding::Ascii,
                    Some(b"binary_little_endian") => Encoding::LittleEndian,
                    Some(b"binary_big_endian") => Encoding::BigEndian,
                    _ => {
                        return Err(e(format!(
                            "unknown PLY format `{}`",
                            String::from_utf8_lossy(w.get(1).copied().unwrap_or(b""))
                        )));
                    }
                });
            }
            Some(b"element") => {
                let (Some(name), Some(c)) = (w.get(1), w.get(2)) else {
                    return Err(e("`element` needs a name and a count".into()));
                };
                let max = if *name == b"vertex" { MAX_PARTICLES } else { u64::MAX >> 8 };
                let count = super::parse_count(c, "element count", max).map_err(e)?;
                elems.push(Elem { name: name.to_vec(), count, props: Vec::new() });
            }
            Some(b"property") => {
                let Some(el) = elems.last_mut() else {
                    return Err(e("`property` before any `element`".into()));
                };
                let bad = |k: usize| {
                    e(format!(
                        "unknown property type `{}`",
                        String::from_utf8_lossy(w.get(k).copied().unwrap_or(b""))
                    ))
                };
                let prop = if w.get(1).copied() == Some(b"list") {
                    let (Some(ct), Some(it), Some(name)) = (w.get(2), w.get(3), w.get(4)) else {
                        return Err(e(
                            "`property list` needs a count type, an item type and a name".into(),
                        ));
                    };
                    let ct = ty_of(ct).ok_or_else(|| bad(2))?;
                    if matches!(ct, Ty::F32 | Ty::F64) {
                        return Err(e("a list count must be an integer type".into()));
                    }
                    Prop {
                        name: name.to_vec(),
                        ty: ty_of(it).ok_or_else(|| bad(3))?,
                        list: Some(ct),
                    }
                } else {
                    let (Some(t), Some(name)) = (w.get(1), w.get(2)) else {
                        return Err(e("`property` needs a type and a name".into()));
                    };
                    Prop { name: name.to_vec(), ty: ty_of(t).ok_or_else(|| bad(1))?, list: None }
                };
                el.props.push(prop);
            }
            Some(b"end_header") => break,
            Some(k) => {
                return Err(e(format!(
                    "unknown PLY header keyword `{}`",
                    String::from_utf8_lossy(k)
                )));
            }
        }
    }
    let Some(enc) = enc else {
        return Err(FormatError::new(at, "the PLY header has no `format` line"));
    };
    let Some(vi) = elems.iter().position(|e| e.name == b"vertex") else {
        return Err(FormatError::new(at, "the PLY file has no `vertex` element"));
    };

    // Map the vertex properties.
    let v = &elems[vi];
    let names = || {
        v.props
            .iter()
            .map(|p| String::from_utf8_lossy(&p.name).into_owned())
            .collect::<Vec<_>>()
            .join(" ")
    };
    let find = |n: &str| v.props.iter().position(|p| p.name == n.as_bytes());
    let mut uses = vec![Use::Skip; v.props.len()];
    for (c, n) in ["x", "y", "z"].iter().enumerate() {
        let k = find(n).ok_or_else(|| {
            FormatError::new(
                at,
                format!("the vertex element has no `{n}` (its properties: {})", names()),
            )
        })?;
        uses[k] = Use::Col(c);
    }
    let vel =
        VELOCITY.iter().find_map(|set| set.iter().map(|n| find(n)).collect::<Option<Vec<_>>>());
    let Some(vel) = vel else {
        return Err(FormatError::new(
            at,
            format!(
                "no velocity: the vertex element needs `vx vy vz` (or `velocity_x velocity_y \
                 velocity_z`, or `u v w`); its properties: {}",
                names()
            ),
        ));
    };
    for (c, k) in vel.into_iter().enumerate() {
        uses[k] = Use::Col(3 + c);
    }
    let accel =
        ACCEL.iter().find_map(|set| set.iter().map(|n| find(n)).collect::<Option<Vec<_>>>());
    let has_accel = accel.is_some();
    for (c, k) in accel.into_iter().flatten().enumerate() {
        uses[k] = Use::Col(6 + c);
    }
    let id = find("id");
    if let Some(k) = id {
        uses[k] = Use::Id;
    }
    if let Some(p) = v.props.iter().find(|p| p.list.is_some()) {
        return Err(FormatError::new(
            at,
            format!(
                "list property `{}` in the vertex element is not supported",
                String::from_utf8_lossy(&p.name)
            ),
        ));
    }

    let ascii = enc == Encoding::Ascii;
    src.set_text(ascii);
    let le = enc == Encoding::LittleEndian;
    for el in &elems[..vi] {
        skip_element(src, el, ascii, le)?;
    }
    let n = v.count;
    if ascii {
        src.allow(n.saturating_mul(v.props.len() as u64).saturating_mul(MAX_ASCII_VALUE_BYTES));
        for i in 0..n {
            for u in &uses {
                let t = src.value(MAX_TOKEN, "the PLY data")?;
                match *u {
                    Use::Skip => {}
                    Use::Col(c) => {
                        let x =
                            super::parse_f32(t).map_err(|m| src.err(format!("vertex {i}: {m}")))?;
                        column(out, c).push(x);
                    }
                    Use::Id => {
                        let x =
                            super::parse_id(t).map_err(|m| src.err(format!("vertex {i}: {m}")))?;
                        out.id.push(x);
                    }
                }
            }
        }
    } else {
        let mut offs = Vec::with_capacity(v.props.len());
        let mut rb = 0usize;
        for p in &v.props {
            offs.push(rb);
            rb += p.ty.size();
        }
        if rb == 0 || rb > super::source::MAX_TAKE {
            return Err(FormatError::new(
                at,
                format!("vertex records of {rb} bytes are not supported"),
            ));
        }
        let body = n * rb as u64;
        if let Some(left) = src.remaining_known()
            && body > left
        {
            return Err(src.short(format!(
                "unexpected end of data: the header claims {n} vertices of {rb} bytes ({body} bytes) \
             but only {left} bytes follow it"
            )));
        }
        src.allow(body);
        if src.remaining_known().is_some() {
            super::bgeo::reserve_all(out, n as usize, has_accel);
        }
        let gz = src.gunzipped();
        let mut left = n;
        while left > 0 {
            let at0 = src.offset();
            let chunk = src.take_units(rb, left, "the vertex data")?;
            let k = chunk.len() / rb;
            for (i, rec) in chunk.chunks_exact(rb).enumerate() {
                for ((p, u), &o) in v.props.iter().zip(&uses).zip(&offs) {
                    match *u {
                        Use::Skip => {}
                        Use::Col(c) => column(out, c).push(p.ty.f32(&rec[o..], le)),
                        Use::Id => {
                            let x = p.ty.id(&rec[o..], le).map_err(|m| {
                                let off = at0 + (i * rb + o) as u64;
                                let at = if gz {
                                    Location::DecompressedByte(off)
                                } else {
                                    Location::Byte(off)
                                };
                                FormatError::new(at, format!("vertex {}: {m}", n - left + i as u64))
                            })?;
                            out.id.push(x);
                        }
                    }
                }
            }
            left -= k as u64;
        }
    }
    out.finish(id.is_some(), has_accel);
    Ok(FrameInfo {
        format: Format::Ply,
        encoding: enc,
        gzip: src.gunzipped(),
        count: out.len(),
        has_ids: id.is_some(),
        has_acceleration: has_accel,
        bytes: src.offset(),
    })
}

fn column(out: &mut ParticleFrame, c: usize) -> &mut Vec<f32> {
    match c {
        0 => &mut out.x,
        1 => &mut out.y,
        2 => &mut out.z,
        3 => &mut out.vx,
        4 => &mut out.vy,
        5 => &mut out.vz,
        6 => &mut out.ax,
        7 => &mut out.ay,
        _ => &mut out.az,
    }
}

/// Skips every instance of an element before `vertex`.
fn skip_element<R: Read>(
    src: &mut Src<R>,
    el: &Elem,
    ascii: bool,
    le: bool,
) -> Result<(), FormatError> {
    let what = format!("element `{}`", String::from_utf8_lossy(&el.name));
    let fixed = el.props.iter().all(|p| p.list.is_none());
    if ascii {
        for _ in 0..el.count {
            src.allow(el.props.len() as u64 * MAX_ASCII_VALUE_BYTES);
            for p in &el.props {
                let t = src.value(MAX_TOKEN, "the PLY data")?;
                if p.list.is_some() {
                    let k = super::parse_count(t, "list length", u32::MAX as u64)
                        .map_err(|m| src.err(m))?;
                    src.allow(k * MAX_ASCII_VALUE_BYTES);
                    for _ in 0..k {
                        src.value(MAX_TOKEN, "the PLY data")?;
                    }
                }
            }
        }
    } else if fixed {
        let rb: u64 = el.props.iter().map(|p| p.ty.size() as u64).sum();
        let bytes =
            el.count.checked_mul(rb).ok_or_else(|| src.err(format!("{what} is too large")))?;
        src.allow(bytes);
        src.skip(bytes, &what)?;
    } else {
        for _ in 0..el.count {
            for p in &el.props {
                match p.list {
                    None => {
                        src.allow(8);
                        src.skip(p.ty.size() as u64, &what)?;
                    }
                    Some(ct) => {
                        src.allow(8);
                        let b = src.take(ct.size(), &what)?;
                        let k = ct
                            .count(b, le)
                            .ok_or_else(|| src.err(format!("{what}: a negative list length")))?;
                        let bytes = k.saturating_mul(p.ty.size() as u64);
                        src.allow(bytes);
                        src.skip(bytes, &what)?;
                    }
                }
            }
        }
    }
    Ok(())
}
