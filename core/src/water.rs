//! Structure-of-arrays views of the water particles froth reads (DESIGN "Data layout").
//! Columns are plain `f32` slices, so an engine can hand over GPU-readback or mmapped memory
//! (cast with bytemuck) without a copy.

use crate::error::{Error, Result};

/// Where the per-particle acceleration d = |v^{t+Δt} − v^t| of METHOD §1 comes from.
#[derive(Clone, Copy, Debug)]
pub enum AccelSource<'a> {
    /// The previous frame's velocity of the same particle (same index); froth forms |Δv|.
    PrevVelocity {
        /// Previous velocity x.
        vx: &'a [f32],
        /// Previous velocity y.
        vy: &'a [f32],
        /// Previous velocity z.
        vz: &'a [f32],
    },
    /// |Δv| per particle, already formed by the caller (e.g. after matching ids, or from a
    /// solver's acceleration attribute multiplied by Δt). Not divided by Δt (METHOD §1).
    Magnitude(&'a [f32]),
}

/// One frame of water particles: positions, velocities (v^{t+Δt}) and the acceleration source.
#[derive(Clone, Copy, Debug)]
pub struct WaterView<'a> {
    /// Position x.
    pub x: &'a [f32],
    /// Position y.
    pub y: &'a [f32],
    /// Position z.
    pub z: &'a [f32],
    /// Velocity x.
    pub vx: &'a [f32],
    /// Velocity y.
    pub vy: &'a [f32],
    /// Velocity z.
    pub vz: &'a [f32],
    /// Source of |Δv|.
    pub accel: AccelSource<'a>,
}

impl<'a> WaterView<'a> {
    /// Bundles the columns; every column must have the length of `x`.
    pub fn new(pos: [&'a [f32]; 3], vel: [&'a [f32]; 3], accel: AccelSource<'a>) -> Result<Self> {
        let v = Self { x: pos[0], y: pos[1], z: pos[2], vx: vel[0], vy: vel[1], vz: vel[2], accel };
        v.check()?;
        Ok(v)
    }

    /// Errors with [`Error::LengthMismatch`] unless every column has the length of `x` (the
    /// stages call this, since the fields are public).
    pub fn check(&self) -> Result<()> {
        let v = self;
        let n = v.x.len();
        let mut cols: [(&'static str, usize); 8] = [
            ("y", v.y.len()),
            ("z", v.z.len()),
            ("vx", v.vx.len()),
            ("vy", v.vy.len()),
            ("vz", v.vz.len()),
            ("accel", n),
            ("prev_vy", n),
            ("prev_vz", n),
        ];
        match v.accel {
            AccelSource::PrevVelocity { vx, vy, vz } => {
                cols[5] = ("prev_vx", vx.len());
                cols[6].1 = vy.len();
                cols[7].1 = vz.len();
            }
            AccelSource::Magnitude(d) => cols[5].1 = d.len(),
        }
        for (column, got) in cols {
            if got != n {
                return Err(Error::LengthMismatch { column, expected: n, got });
            }
        }
        Ok(())
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether the view holds no particle.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mismatched_columns_are_named() {
        let a = [0.0f32; 3];
        let b = [0.0f32; 2];
        let e = WaterView::new([&a, &a, &a], [&a, &b, &a], AccelSource::Magnitude(&a)).unwrap_err();
        assert_eq!(e, Error::LengthMismatch { column: "vy", expected: 3, got: 2 });
        let e = WaterView::new(
            [&a, &a, &a],
            [&a, &a, &a],
            AccelSource::PrevVelocity { vx: &a, vy: &a, vz: &b },
        )
        .unwrap_err();
        assert_eq!(e, Error::LengthMismatch { column: "prev_vz", expected: 3, got: 2 });
        assert!(WaterView::new([&a, &a, &a], [&a, &a, &a], AccelSource::Magnitude(&a)).is_ok());
    }
}
