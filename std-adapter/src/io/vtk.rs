//! Legacy VTK (`# vtk DataFile Version 2.0` to `5.1`), ASCII or BINARY (big-endian), with
//! `DATASET UNSTRUCTURED_GRID` or `POLYDATA`.
//!
//! - Position: the `POINTS n type` section.
//! - Velocity: a 3-component point-data array (`SCALARS name type 3`, `VECTORS`, `NORMALS` or
//!   a `FIELD` array) named `velocity`, `v` or `vel` (in that order of preference);
//!   acceleration likewise under `acceleration`, `a`, `accel`; id: a 1-component array `id`
//!   of an integer type (or integral floats).
//! - Everything else (cells, cell types, cell data, lookup tables, other arrays, VTK 5
//!   `OFFSETS`/`CONNECTIVITY` and `METADATA` blocks) is skipped without being stored.
//! - Types: `char`, `unsigned_char`, `short`, `unsigned_short`, `int`, `unsigned_int`,
//!   `long` and `unsigned_long` (8 bytes, as VTK writes them on 64-bit Linux and macOS),
//!   `vtktypeint64`, `vtktypeuint64`, `float` and `double`. `bit` and `string` arrays are
//!   errors.
//! - Errors are located by byte in BINARY files and by line in ASCII files (and in the first
//!   three lines of either). A file may have at most 65,536 keyword lines.

use super::source::Src;
use super::{
    Encoding, Format, FrameInfo, MAX_ASCII_VALUE_BYTES, MAX_PARTICLES, ParticleFrame, Role, Ty,
};
use crate::error::{FormatError, Location};
use std::io::Read;

/// Reads a legacy VTK stream (gzipped or not) into `out`.
pub fn read(r: impl Read, out: &mut ParticleFrame) -> Result<FrameInfo, FormatError> {
    super::read_as(Format::Vtk, r, None, out)
}

/// Reads a legacy VTK byte slice (gzipped or not) into `out`.
pub fn read_bytes(data: &[u8], out: &mut ParticleFrame) -> Result<FrameInfo, FormatError> {
    super::read_as(Format::Vtk, data, Some(data.len() as u64), out)
}

/// Longest keyword or header line.
const MAX_LINE: usize = 4096;
/// Longest ASCII value token.
const MAX_TOKEN: usize = 128;
/// Most keyword lines in a file.
const MAX_SECTIONS: u32 = 1 << 16;

fn ty_of(name: &[u8]) -> Result<Ty, String> {
    Ok(match name.to_ascii_lowercase().as_slice() {
        b"char" => Ty::I8,
        b"unsigned_char" => Ty::U8,
        b"short" => Ty::I16,
        b"unsigned_short" => Ty::U16,
        b"int" => Ty::I32,
        b"unsigned_int" => Ty::U32,
        b"long" | b"vtktypeint64" | b"vtkidtype" => Ty::I64,
        b"unsigned_long" | b"vtktypeuint64" => Ty::U64,
        b"float" => Ty::F32,
        b"double" => Ty::F64,
        b"bit" | b"string" | b"utf8_string" | b"variant" => {
            return Err(format!("`{}` arrays are not supported", String::from_utf8_lossy(name)));
        }
        _ => return Err(format!("unknown data type `{}`", String::from_utf8_lossy(name))),
    })
}

/// Where an array's values go.
enum Dest<'a> {
    Skip,
    Vec3([&'a mut Vec<f32>; 3]),
    Id(&'a mut Vec<u32>),
}

/// The parser state.
struct Vtk<'s, R> {
    src: &'s mut Src<R>,
    binary: bool,
    /// The current keyword line, copied.
    line: Vec<u8>,
    /// Where the current keyword line starts.
    at: Location,
    sections: u32,
}

impl<R: Read> Vtk<'_, R> {
    /// Reads the next keyword line into `self.line`; `false` at the end of the stream.
    fn next_line(&mut self, what: &str) -> Result<bool, FormatError> {
        if !self.src.skip_ws()? {
            return Ok(false);
        }
        self.sections += 1;
        if self.sections > MAX_SECTIONS {
            return Err(self.src.err(format!("more than {MAX_SECTIONS} keyword lines")));
        }
        self.at = self.src.here();
        let l = self.src.line(MAX_LINE, what)?.unwrap_or_default();
        self.line.clear();
        self.line.extend_from_slice(l);
        Ok(true)
    }

    /// An error about the current keyword line.
    fn lerr(&self, message: impl Into<String>) -> FormatError {
        FormatError::new(self.at, message)
    }

    /// The whitespace-separated words of the current line.
    fn words(&self) -> Vec<&[u8]> {
        self.line.split(|b| b.is_ascii_whitespace()).filter(|w| !w.is_empty()).collect()
    }

    /// Whether the data right here starts with `kw` (ASCII: after whitespace).
    fn peek_keyword(&mut self, kw: &[u8]) -> Result<bool, FormatError> {
        if !self.binary && !self.src.skip_ws()? {
            return Ok(false);
        }
        let head = self.src.peek_n(kw.len() + 1)?;
        Ok(head.len() > kw.len()
            && head[..kw.len()].eq_ignore_ascii_case(kw)
            && head[kw.len()].is_ascii_whitespace())
    }

    /// Skips a METADATA block: lines up to an empty one.
    fn skip_metadata(&mut self) -> Result<(), FormatError> {
        loop {
            self.sections += 1;
            if self.sections > MAX_SECTIONS {
                return Err(self.src.err(format!("more than {MAX_SECTIONS} keyword lines")));
            }
            match self.src.line(MAX_LINE, "a METADATA block")? {
                None => return Ok(()),
                Some(l) if l.iter().all(|b| b.is_ascii_whitespace()) => return Ok(()),
                Some(_) => {}
            }
        }
    }

    /// Reads `tuples × comps` values of type `ty` into `dest` (which for `Vec3` needs
    /// `comps == 3`, for `Id` `comps == 1`).
    fn array(
        &mut self,
        tuples: u64,
        comps: u64,
        ty: Ty,
        dest: Dest<'_>,
        what: &str,
    ) -> Result<(), FormatError> {
        let values =
            tuples.checked_mul(comps).filter(|v| *v <= MAX_PARTICLES * 16).ok_or_else(|| {
                self.src.err(format!("{what}: {tuples} tuples of {comps} components is too large"))
            })?;
        let src = &mut *self.src;
        if self.binary {
            let size = ty.size() as u64;
            let bytes = values * size;
            if let Some(left) = src.remaining_known()
                && bytes > left
            {
                return Err(src.short(format!(
                    "unexpected end of data: {what} (at byte {}) claims {tuples} tuples of \
                     {comps} × {size} bytes ({bytes} bytes) but only {left} bytes follow",
                    src.offset()
                )));
            }
            src.allow(bytes);
            let known = src.remaining_known().is_some();
            match dest {
                Dest::Skip => src.skip(bytes, what)?,
                Dest::Vec3(cols) => {
                    let [x, y, z] = cols;
                    if known {
                        for c in [&mut *x, &mut *y, &mut *z] {
                            c.reserve(tuples as usize);
                        }
                    }
                    let unit = 3 * ty.size();
                    let mut left = tuples;
                    while left > 0 {
                        let chunk = src.take_units(unit, left, what)?;
                        let k = chunk.len() / unit;
                        if ty == Ty::F32 {
                            for t in chunk.chunks_exact(12) {
                                x.push(f32::from_be_bytes([t[0], t[1], t[2], t[3]]));
                                y.push(f32::from_be_bytes([t[4], t[5], t[6], t[7]]));
                                z.push(f32::from_be_bytes([t[8], t[9], t[10], t[11]]));
                            }
                        } else {
                            let s = ty.size();
                            for t in chunk.chunks_exact(unit) {
                                x.push(ty.f32(t, false));
                                y.push(ty.f32(&t[s..], false));
                                z.push(ty.f32(&t[2 * s..], false));
                            }
                        }
                        left -= k as u64;
                    }
                }
                Dest::Id(ids) => {
                    if known {
                        ids.reserve(tuples as usize);
                    }
                    let unit = ty.size();
                    let mut left = tuples;
                    let gz = src.gunzipped();
                    while left > 0 {
                        let at0 = src.offset();
                        let chunk = src.take_units(unit, left, what)?;
                        let k = chunk.len() / unit;
                        for (i, t) in chunk.chunks_exact(unit).enumerate() {
                            let v = ty.id(t, false).map_err(|m| {
                                let off = at0 + (i * unit) as u64;
                                let at = if gz {
                                    Location::DecompressedByte(off)
                                } else {
                                    Location::Byte(off)
                                };
                                FormatError::new(at, format!("{what}: {m}"))
                            })?;
                            ids.push(v);
                        }
                        left -= k as u64;
                    }
                }
            }
        } else {
            src.allow(values.saturating_mul(MAX_ASCII_VALUE_BYTES));
            match dest {
                Dest::Skip => {
                    for _ in 0..values {
                        src.value(MAX_TOKEN, what)?;
                    }
                }
                Dest::Vec3(mut cols) => {
                    for _ in 0..tuples {
                        for col in cols.iter_mut() {
                            let t = src.value(MAX_TOKEN, what)?;
                            let v =
                                super::parse_f32(t).map_err(|m| src.err(format!("{what}: {m}")))?;
                            col.push(v);
                        }
                    }
                }
                Dest::Id(ids) => {
                    for _ in 0..tuples {
                        let t = src.value(MAX_TOKEN, what)?;
                        let v = super::parse_id(t).map_err(|m| src.err(format!("{what}: {m}")))?;
                        ids.push(v);
                    }
                }
            }
        }
        Ok(())
    }
}

/// The best-ranked array read so far for each role.
#[derive(Default)]
struct Found {
    vel: Option<usize>,
    id: Option<usize>,
    accel: Option<usize>,
    /// Point-data array names seen, for the message when velocity is missing.
    names: String,
}

pub(crate) fn read_src<R: Read>(
    src: &mut Src<R>,
    out: &mut ParticleFrame,
) -> Result<FrameInfo, FormatError> {
    out.clear();
    src.set_text(true);
    let l = src.line(MAX_LINE, "the VTK header")?.unwrap_or_default();
    if !l.to_ascii_lowercase().starts_with(b"# vtk datafile") {
        return Err(FormatError::new(
            Location::Line(1),
            "not a legacy VTK file (the first line is not `# vtk DataFile Version ...`)",
        ));
    }
    if src.line(MAX_LINE, "the VTK title line")?.is_none() {
        return Err(src.err("unexpected end of data: no title line"));
    }
    let Some(enc) = src.line(MAX_LINE, "the VTK header")? else {
        return Err(src.err("unexpected end of data: no ASCII or BINARY line"));
    };
    let enc = enc.trim_ascii().to_ascii_uppercase();
    let binary = match enc.as_slice() {
        b"BINARY" => true,
        b"ASCII" => false,
        _ => {
            return Err(FormatError::new(
                Location::Line(3),
                format!(
                    "line 3 must be ASCII or BINARY, found `{}`",
                    String::from_utf8_lossy(&enc)
                ),
            ));
        }
    };
    src.set_text(!binary);
    let at = src.here();
    let mut p = Vtk { src, binary, line: Vec::with_capacity(256), at, sections: 0 };

    if !p.next_line("the DATASET line")? {
        return Err(p.src.err("unexpected end of data: no DATASET line"));
    }
    {
        let w = p.words();
        if w.len() < 2 || !w[0].eq_ignore_ascii_case(b"DATASET") {
            return Err(p.lerr("expected `DATASET UNSTRUCTURED_GRID` or `DATASET POLYDATA`"));
        }
        let ds = w[1].to_ascii_uppercase();
        if ds != b"UNSTRUCTURED_GRID" && ds != b"POLYDATA" {
            return Err(p.lerr(format!(
                "DATASET {}: froth reads particles from UNSTRUCTURED_GRID or POLYDATA only",
                String::from_utf8_lossy(&ds)
            )));
        }
    }

    let mut n_points: Option<u64> = None;
    // The count of the current POINT_DATA (Some(n), is_point) or CELL_DATA section.
    let mut data: Option<(u64, bool)> = None;
    let mut found = Found::default();

    while p.next_line("a keyword line")? {
        let w: Vec<Vec<u8>> = p.words().iter().map(|w| w.to_vec()).collect();
        let kw = w[0].to_ascii_uppercase();
        let num = |p: &Vtk<'_, R>, k: usize, what: &str| -> Result<u64, FormatError> {
            let t = w.get(k).ok_or_else(|| {
                p.lerr(format!("{} is missing its {what}", String::from_utf8_lossy(&kw)))
            })?;
            super::parse_count(t, what, MAX_PARTICLES * 16).map_err(|m| p.lerr(m))
        };
        let ty = |p: &Vtk<'_, R>, k: usize| -> Result<Ty, FormatError> {
            let t = w.get(k).ok_or_else(|| {
                p.lerr(format!("{} is missing its data type", String::from_utf8_lossy(&kw)))
            })?;
            ty_of(t).map_err(|m| p.lerr(m))
        };
        match kw.as_slice() {
            b"POINTS" => {
                if n_points.is_some() {
                    return Err(p.lerr("a second POINTS section"));
                }
                let n = num(&p, 1, "point count")?;
                if n > MAX_PARTICLES {
                    return Err(
                        p.lerr(format!("{n} points: more than froth reads ({MAX_PARTICLES})"))
                    );
                }
                let t = ty(&p, 2)?;
                p.array(n, 3, t, Dest::Vec3([&mut out.x, &mut out.y, &mut out.z]), "POINTS")?;
                n_points = Some(n);
            }
            b"CELLS" | b"VERTICES" | b"LINES" | b"POLYGONS" | b"TRIANGLE_STRIPS" => {
                let a = num(&p, 1, "cell count")?;
                let b = num(&p, 2, "size")?;
                if p.peek_keyword(b"OFFSETS")? {
                    // VTK 5: OFFSETS type, a values; CONNECTIVITY type, b values.
                    for (name, k) in [(&b"OFFSETS"[..], a), (&b"CONNECTIVITY"[..], b)] {
                        p.next_line("an OFFSETS or CONNECTIVITY line")?;
                        let w2: Vec<Vec<u8>> = p.words().iter().map(|w| w.to_vec()).collect();
                        if w2.len() < 2 || !w2[0].eq_ignore_ascii_case(name) {
                            return Err(
                                p.lerr(format!("expected {}", String::from_utf8_lossy(name)))
                            );
                        }
                        let t = ty_of(&w2[1]).map_err(|m| p.lerr(m))?;
                        p.array(k, 1, t, Dest::Skip, "cell connectivity")?;
                    }
                } else {
                    p.array(b, 1, Ty::I32, Dest::Skip, "cells")?;
                }
            }
            b"CELL_TYPES" => {
                let n = num(&p, 1, "cell count")?;
                p.array(n, 1, Ty::I32, Dest::Skip, "CELL_TYPES")?;
            }
            b"POINT_DATA" => {
                let n = num(&p, 1, "point count")?;
                match n_points {
                    None => return Err(p.lerr("POINT_DATA before POINTS")),
                    Some(m) if m != n => {
                        return Err(p.lerr(format!("POINT_DATA {n} but the file has {m} points")));
                    }
                    Some(_) => data = Some((n, true)),
                }
            }
            b"CELL_DATA" => data = Some((num(&p, 1, "cell count")?, false)),
            b"METADATA" => p.skip_metadata()?,
            b"FIELD" => {
                let arrays = num(&p, 2, "array count")?;
                for _ in 0..arrays {
                    if !p.next_line("a FIELD array line")? {
                        return Err(p.src.err("unexpected end of data in a FIELD"));
                    }
                    let mut a: Vec<Vec<u8>> = p.words().iter().map(|w| w.to_vec()).collect();
                    if a[0].eq_ignore_ascii_case(b"METADATA") {
                        p.skip_metadata()?;
                        if !p.next_line("a FIELD array line")? {
                            return Err(p.src.err("unexpected end of data in a FIELD"));
                        }
                        a = p.words().iter().map(|w| w.to_vec()).collect();
                    }
                    if a[0].eq_ignore_ascii_case(b"NULL_ARRAY") {
                        continue;
                    }
                    if a.len() < 4 {
                        return Err(p.lerr("a FIELD array line needs: name components tuples type"));
                    }
                    let comps = super::parse_count(&a[1], "component count", 1 << 16)
                        .map_err(|m| p.lerr(m))?;
                    let tuples = super::parse_count(&a[2], "tuple count", MAX_PARTICLES * 16)
                        .map_err(|m| p.lerr(m))?;
                    let t = ty_of(&a[3]).map_err(|m| p.lerr(m))?;
                    let point = match data {
                        Some((n, true)) => Some(n),
                        _ => None,
                    };
                    point_array(&mut p, out, &mut found, point, &a[0], comps, tuples, t)?;
                }
            }
            b"SCALARS"
            | b"VECTORS"
            | b"NORMALS"
            | b"TEXTURE_COORDINATES"
            | b"TENSORS"
            | b"TENSORS6" => {
                let Some((n, is_point)) = data else {
                    return Err(p.lerr(format!(
                        "{} outside POINT_DATA or CELL_DATA",
                        String::from_utf8_lossy(&kw)
                    )));
                };
                let name = w.get(1).ok_or_else(|| p.lerr("an attribute without a name"))?.clone();
                let (comps, t) = match kw.as_slice() {
                    b"SCALARS" => {
                        let t = ty(&p, 2)?;
                        let c = if w.len() > 3 { num(&p, 3, "component count")? } else { 1 };
                        if c == 0 || c > 1 << 16 {
                            return Err(p.lerr(format!("SCALARS with {c} components")));
                        }
                        if p.peek_keyword(b"LOOKUP_TABLE")? {
                            p.next_line("the LOOKUP_TABLE line")?;
                        }
                        (c, t)
                    }
                    b"TEXTURE_COORDINATES" => {
                        let c = num(&p, 2, "dimension")?;
                        if c == 0 || c > 3 {
                            return Err(p.lerr(format!("TEXTURE_COORDINATES of dimension {c}")));
                        }
                        (c, ty(&p, 3)?)
                    }
                    b"TENSORS" => (9, ty(&p, 2)?),
                    b"TENSORS6" => (6, ty(&p, 2)?),
                    _ => (3, ty(&p, 2)?),
                };
                let point = if is_point { Some(n) } else { None };
                point_array(&mut p, out, &mut found, point, &name, comps, n, t)?;
            }
            b"COLOR_SCALARS" => {
                let Some((n, _)) = data else {
                    return Err(p.lerr("COLOR_SCALARS outside POINT_DATA or CELL_DATA"));
                };
                let c = num(&p, 2, "component count")?;
                let t = if binary { Ty::U8 } else { Ty::F32 };
                p.array(n, c, t, Dest::Skip, "COLOR_SCALARS")?;
            }
            b"LOOKUP_TABLE" => {
                let k = num(&p, 2, "table size")?;
                let t = if binary { Ty::U8 } else { Ty::F32 };
                p.array(k, 4, t, Dest::Skip, "LOOKUP_TABLE")?;
            }
            _ => {
                return Err(p.lerr(format!(
                    "unknown or unsupported keyword `{}`",
                    String::from_utf8_lossy(&w[0])
                )));
            }
        }
    }

    let Some(_) = n_points else {
        return Err(p.src.err("no POINTS section"));
    };
    if found.vel.is_none() {
        return Err(p.src.err(format!(
            "no velocity: froth needs a 3-component point-data array named `velocity`, `v` or \
             `vel` (point-data arrays in this file: {})",
            if found.names.is_empty() { "none" } else { &found.names }
        )));
    }
    let bytes = p.src.offset();
    let gzip = p.src.gunzipped();
    out.finish(found.id.is_some(), found.accel.is_some());
    Ok(FrameInfo {
        format: Format::Vtk,
        encoding: if binary { Encoding::BigEndian } else { Encoding::Ascii },
        gzip,
        count: out.len(),
        has_ids: found.id.is_some(),
        has_acceleration: found.accel.is_some(),
        bytes,
    })
}

/// Reads or skips one attribute array; `point` is the point count inside POINT_DATA.
#[allow(clippy::too_many_arguments)]
fn point_array<R: Read>(
    p: &mut Vtk<'_, R>,
    out: &mut ParticleFrame,
    found: &mut Found,
    point: Option<u64>,
    name: &[u8],
    comps: u64,
    tuples: u64,
    t: Ty,
) -> Result<(), FormatError> {
    let what = format!("array `{}`", String::from_utf8_lossy(name));
    let Some(n) = point else {
        return p.array(tuples, comps, t, Dest::Skip, &what);
    };
    if found.names.len() < 200 {
        if !found.names.is_empty() {
            found.names.push_str(", ");
        }
        found.names.push_str(&String::from_utf8_lossy(name));
    }
    let role = super::vector_role(name);
    let Some((role, rank)) = role else {
        return p.array(tuples, comps, t, Dest::Skip, &what);
    };
    let slot = match role {
        Role::Velocity => &mut found.vel,
        Role::Id => &mut found.id,
        Role::Accel => &mut found.accel,
    };
    if slot.is_some_and(|r| r <= rank) {
        return p.array(tuples, comps, t, Dest::Skip, &what);
    }
    let need = if role == Role::Id { 1 } else { 3 };
    if comps != need {
        return Err(p.lerr(format!("{what} has {comps} components; froth needs {need}")));
    }
    if tuples != n {
        return Err(p.lerr(format!("{what} has {tuples} tuples but the file has {n} points")));
    }
    *slot = Some(rank);
    match role {
        Role::Velocity => {
            for c in [&mut out.vx, &mut out.vy, &mut out.vz] {
                c.clear();
            }
            p.array(n, 3, t, Dest::Vec3([&mut out.vx, &mut out.vy, &mut out.vz]), &what)
        }
        Role::Accel => {
            for c in [&mut out.ax, &mut out.ay, &mut out.az] {
                c.clear();
            }
            p.array(n, 3, t, Dest::Vec3([&mut out.ax, &mut out.ay, &mut out.az]), &what)
        }
        Role::Id => {
            out.id.clear();
            p.array(n, 1, t, Dest::Id(&mut out.id), &what)
        }
    }
}
