//! froth-core embedded as an engine would: no std adapter, one memory block from the engine's
//! own allocator (here a bump arena over a buffer the "engine" owns), and one
//! `Pipeline::step` per frame. Run with `cargo run --release -p froth-core --example engine`.
//!
//! The core itself is `#![no_std]` and never allocates; only this example's `main` (printing,
//! the engine buffer) uses std.

use froth_core::{AccelSource, FoamKind};
use froth_core::{Camera, Capacities, Layout, Params, Pipeline, WaterView, Workspace};
use glam::Vec3;

/// A bump allocator over a caller-owned buffer: hands out aligned blocks, never frees.
struct BumpArena<'a> {
    rest: &'a mut [u8],
}

impl<'a> BumpArena<'a> {
    fn new(memory: &'a mut [u8]) -> Self {
        Self { rest: memory }
    }

    /// `bytes` bytes aligned to `align`, or `None` when the arena is exhausted.
    fn alloc(&mut self, bytes: usize, align: usize) -> Option<&'a mut [u8]> {
        let pad = self.rest.as_ptr().align_offset(align);
        if pad.checked_add(bytes)? > self.rest.len() {
            return None;
        }
        let (_, rest) = std::mem::take(&mut self.rest).split_at_mut(pad);
        let (block, rest) = rest.split_at_mut(bytes);
        self.rest = rest;
        Some(block)
    }
}

/// The engine's water: a 96 × 96 × 3 lattice under a travelling swell, written into
/// structure-of-arrays columns the engine owns (positions, velocities, previous velocities).
struct Water {
    cols: [Vec<f32>; 9],
}

impl Water {
    const SIDE: usize = 96;
    const SPACING: f32 = 0.03;

    fn new() -> Self {
        Self { cols: std::array::from_fn(|_| vec![0.0; Self::SIDE * Self::SIDE * 3]) }
    }

    fn velocity(x: f32, y: f32, z: f32, t: f32) -> [f32; 3] {
        let a = 0.2 * (1.0 + (1.5 * z).sin()) * (5.0 * y).exp();
        let ph = 5.0 * x - 6.0 * t;
        [a * ph.cos(), a * ph.sin(), 0.1 * a * ph.cos()]
    }

    fn update(&mut self, frame: u32, dt: f32) {
        let t = frame as f32 * dt;
        let [x, y, z, vx, vy, vz, px, py, pz] = &mut self.cols;
        let mut i = 0;
        for a in 0..Self::SIDE {
            for b in 0..Self::SIDE {
                for layer in 0..3 {
                    let x0 = -1.4 + a as f32 * Self::SPACING;
                    let z0 = -1.4 + b as f32 * Self::SPACING;
                    let y0 = -(layer as f32) * Self::SPACING;
                    let v = Self::velocity(x0, y0, z0, t);
                    let p = Self::velocity(x0, y0, z0, t - dt);
                    x[i] = x0 + v[1] / 6.0;
                    y[i] = y0 - v[0] / 6.0;
                    z[i] = z0;
                    (vx[i], vy[i], vz[i]) = (v[0], v[1], v[2]);
                    (px[i], py[i], pz[i]) = (p[0], p[1], p[2]);
                    i += 1;
                }
            }
        }
    }

    fn view(&self) -> WaterView<'_> {
        let [x, y, z, vx, vy, vz, px, py, pz] = &self.cols;
        let prev = AccelSource::PrevVelocity { vx: px, vy: py, vz: pz };
        WaterView::new([x, y, z], [vx, vy, vz], prev).expect("columns of one length")
    }
}

fn main() -> Result<(), froth_core::Error> {
    let camera = Camera::look_at_perspective(
        Vec3::new(0.0, 1.8, 3.0),
        Vec3::ZERO,
        Vec3::Y,
        50f32.to_radians(),
        0.1,
        30.0,
        640,
        360,
        2.0,
    )?;
    // Only the crests (|Δv| above 0.03 m/s per frame) make foam in this swell.
    let params = Params { speed_scale: 0.3, accel_threshold: 0.03, ..Params::for_radius(0.015) };
    let mut water = Water::new();
    let caps = Capacities { water: water.cols[0].len(), triangles: 1 << 16, foam: 1 << 17 };
    let layout = Layout::new(camera.grid(), caps);

    // The engine hands froth one block from its own allocator, once.
    let mut engine_memory = vec![0u8; layout.bytes() + 4096];
    let mut arena = BumpArena::new(&mut engine_memory);
    let block = arena.alloc(layout.bytes(), 64).expect("the engine reserved enough");
    let mut ws = Workspace::from_bytes(layout, block)?;
    println!(
        "workspace: {:.1} MiB carved from the engine's arena",
        layout.bytes() as f64 / 1048576.0
    );

    let dt = 1.0 / 60.0;
    let mut pipeline = Pipeline::new(camera, params)?;
    let mut peak = 0;
    for frame in 1..=90 {
        water.update(frame, dt);
        let stats = pipeline.step(&mut ws, &water.view(), dt)?;
        peak = peak.max(stats.foam_after());
        if frame % 15 == 0 {
            let k = stats.foam_by_kind;
            println!(
                "frame {frame:3}: +{:5} foam, {:6} alive ({} wave, {} surface, {} spray)",
                stats.emitted(),
                stats.foam_after(),
                k[FoamKind::Wave as usize],
                k[FoamKind::Surface as usize],
                k[FoamKind::Spray as usize],
            );
        }
    }
    assert!(peak > 0, "the swell makes foam");
    println!("peak foam {peak}; no allocation by froth, no std adapter");
    Ok(())
}
