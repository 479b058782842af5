//! Owned water particle frames: the Vec-backed columns behind a [`WaterView`].
//!
//! Two owned forms exist because the two sources of water differ: a generator that knows
//! both velocities of every particle in the same order (the built-in scene, an engine) fills
//! a [`WaterFrame`] and froth-core forms |Δv| itself; a solver's files hold one velocity per
//! frame in an order that changes, so they are read into a [`crate::io::ParticleFrame`] and
//! |Δv| is formed by matching ids ([`crate::io::DvMatcher`], [`crate::io::Sequence`]).

use froth_core::{AccelSource, Result, WaterView};

/// One frame of water particles in owned structure-of-arrays columns, with the previous
/// frame's velocity of the same particle (same index) so froth forms |Δv| (METHOD §1).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct WaterFrame {
    /// Position x.
    pub x: Vec<f32>,
    /// Position y.
    pub y: Vec<f32>,
    /// Position z.
    pub z: Vec<f32>,
    /// Velocity x at this frame.
    pub vx: Vec<f32>,
    /// Velocity y at this frame.
    pub vy: Vec<f32>,
    /// Velocity z at this frame.
    pub vz: Vec<f32>,
    /// Velocity x of the same particle one frame earlier.
    pub prev_vx: Vec<f32>,
    /// Velocity y one frame earlier.
    pub prev_vy: Vec<f32>,
    /// Velocity z one frame earlier.
    pub prev_vz: Vec<f32>,
    /// Stable particle id.
    pub id: Vec<u32>,
}

impl WaterFrame {
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether the frame holds no particle.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Sets every column to `n` entries (new entries are 0); keeps the allocations when `n`
    /// does not grow.
    pub fn resize(&mut self, n: usize) {
        for c in [
            &mut self.x,
            &mut self.y,
            &mut self.z,
            &mut self.vx,
            &mut self.vy,
            &mut self.vz,
            &mut self.prev_vx,
            &mut self.prev_vy,
            &mut self.prev_vz,
        ] {
            c.resize(n, 0.0);
        }
        self.id.resize(n, 0);
    }

    /// The core's view of this frame, with |Δv| formed from the previous velocities.
    pub fn view(&self) -> Result<WaterView<'_>> {
        WaterView::new(
            [&self.x, &self.y, &self.z],
            [&self.vx, &self.vy, &self.vz],
            AccelSource::PrevVelocity { vx: &self.prev_vx, vy: &self.prev_vy, vz: &self.prev_vz },
        )
    }
}
