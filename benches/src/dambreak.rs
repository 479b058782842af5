//! The SPlisHSPlasH dam break of `../shared/data/dambreak` as froth input: its camera and its
//! frames as [`WaterFrame`]s, |Δv| formed by matching each particle's id with the previous
//! frame (the solver reorders particles between frames).

use froth::io::{ParticleFrame, read_frame};
use froth::{Result, WaterFrame};
use froth_core::Camera;
use glam::Vec3;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Seconds between the dam-break frames (exported at 50 frames per second).
pub const FRAME_DT: f32 = 0.02;

/// The data folder next to the workspace, when it holds the BGEO frames.
pub fn data_dir() -> Option<PathBuf> {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/dambreak/bgeo");
    d.join("ParticleData_Fluid_1.bgeo").is_file().then_some(d)
}

/// The camera of the data's README (eye (0, 1.5, 5), target (0, 0.9, 0), y up, 45° vertical
/// field of view, near 0.1, far 20) at `width` × `height` with node spacing `spacing`.
pub fn camera(width: u32, height: u32, spacing: f32) -> froth_core::Result<Camera> {
    Camera::look_at_perspective(
        Vec3::new(0.0, 1.5, 5.0),
        Vec3::new(0.0, 0.9, 0.0),
        Vec3::Y,
        45f32.to_radians(),
        0.1,
        20.0,
        width,
        height,
        spacing,
    )
}

/// Frames `first..=last` (first ≥ 2) of `dir`, each with the previous frame's velocity of the
/// same particle id (a particle missing from the previous frame gets its own velocity, d = 0).
pub fn frames(dir: &Path, first: u32, last: u32) -> Result<Vec<WaterFrame>> {
    let read = |k: u32, out: &mut ParticleFrame| {
        read_frame(&dir.join(format!("ParticleData_Fluid_{k}.bgeo")), out).map(|_| ())
    };
    let (mut prev, mut cur) = (ParticleFrame::default(), ParticleFrame::default());
    read(first.max(2) - 1, &mut prev)?;
    let mut out = Vec::new();
    for k in first.max(2)..=last {
        read(k, &mut cur)?;
        let index: HashMap<u32, usize> =
            prev.id.iter().enumerate().map(|(i, &id)| (id, i)).collect();
        let mut w = WaterFrame::default();
        w.resize(cur.len());
        for i in 0..cur.len() {
            let p = index.get(&cur.id[i]);
            w.x[i] = cur.x[i];
            w.y[i] = cur.y[i];
            w.z[i] = cur.z[i];
            w.vx[i] = cur.vx[i];
            w.vy[i] = cur.vy[i];
            w.vz[i] = cur.vz[i];
            w.prev_vx[i] = p.map_or(cur.vx[i], |&j| prev.vx[j]);
            w.prev_vy[i] = p.map_or(cur.vy[i], |&j| prev.vy[j]);
            w.prev_vz[i] = p.map_or(cur.vz[i], |&j| prev.vz[j]);
            w.id[i] = cur.id[i];
        }
        out.push(w);
        std::mem::swap(&mut prev, &mut cur);
    }
    Ok(out)
}
