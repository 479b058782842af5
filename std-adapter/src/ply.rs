//! Foam particles as binary little-endian PLY, readable by Houdini, Blender and ParaView.
//!
//! One `vertex` element per particle with the properties `x y z vx vy vz life age` (float),
//! `kind` (uchar: 0 surface, 1 wave, 2 spray) and `id` (uint).

use crate::error::{Error, Result};
use froth_core::FoamView;
use std::io::{BufWriter, Write};
use std::path::Path;

/// The PLY header for `n` foam particles.
pub fn foam_header(n: usize) -> String {
    let mut h =
        format!("ply\nformat binary_little_endian 1.0\ncomment froth foam\nelement vertex {n}\n");
    for p in ["x", "y", "z", "vx", "vy", "vz", "life", "age"] {
        h.push_str(&format!("property float {p}\n"));
    }
    h.push_str("property uchar kind\nproperty uint id\nend_header\n");
    h
}

/// Writes `foam` to `path` as PLY, to a temporary name first and then renamed, so a failed
/// write leaves no half file.
pub fn write_foam(path: &Path, foam: &FoamView) -> Result<()> {
    let tmp = path.with_extension("ply.tmp");
    let write = || -> std::io::Result<()> {
        let mut w = BufWriter::new(std::fs::File::create(&tmp)?);
        w.write_all(foam_header(foam.len()).as_bytes())?;
        for k in 0..foam.len() {
            for v in [
                foam.x[k],
                foam.y[k],
                foam.z[k],
                foam.vx[k],
                foam.vy[k],
                foam.vz[k],
                foam.life[k],
                foam.age[k],
            ] {
                w.write_all(&v.to_le_bytes())?;
            }
            w.write_all(&[foam.kind[k]])?;
            w.write_all(&foam.id[k].to_le_bytes())?;
        }
        w.into_inner().map_err(|e| e.into_error())?.sync_all()
    };
    write().map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(&tmp, e)
    })?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn foam_round_trips_through_the_binary_layout() {
        let (x, y, z) = ([1.0f32, -2.5], [0.5f32, 3.0], [0.0f32, 7.25]);
        let (vx, vy, vz) = ([0.1f32, 0.2], [0.3f32, 0.4], [0.5f32, 0.6]);
        let (life, age, kind, id) = ([2.0f32, 3.0], [0.0f32, 0.5], [1u8, 0], [7u32, 9]);
        let foam = FoamView {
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
        let dir = std::env::temp_dir().join(format!("froth-ply-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("f.ply");
        write_foam(&path, &foam).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let header = foam_header(2);
        assert!(bytes.starts_with(header.as_bytes()));
        let body = &bytes[header.len()..];
        assert_eq!(body.len(), 2 * (8 * 4 + 1 + 4));
        let rec = &body[37..74];
        let f = |k: usize| f32::from_le_bytes(rec[4 * k..4 * k + 4].try_into().unwrap());
        assert_eq!([f(0), f(1), f(2), f(6), f(7)], [-2.5, 3.0, 7.25, 3.0, 0.5]);
        assert_eq!(rec[32], 0);
        assert_eq!(u32::from_le_bytes(rec[33..37].try_into().unwrap()), 9);
        assert!(!path.with_extension("ply.tmp").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
