#![no_std]
#![forbid(unsafe_code)]
#![deny(missing_docs)]
// `!(x > 0.0)` is how the stages say "reject NaN too"; partial_cmp would hide that.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
//! # froth-core
//!
//! Screen-space foam for particle water, after Jong-Hyun Kim, "Massive Fluid Simulation Using
//! a Responsive Interaction Between Surface and Wave Foams" (KCGS 2017). `#![no_std]`, no
//! allocation, no threads: every buffer is borrowed from the caller through a [`Workspace`].
//!
//! ## The frame, stage by stage
//!
//! 1. [`camera`]: P = projection·view and Q = P⁻¹ (METHOD eq. 1, 7).
//! 2. [`project`]: water particles → screen (xp, yp, zp), |Δv| and projected radius rp
//!    (eq. 1–3), culling what the camera cannot see.
//! 3. [`splat`]: depth map Z, acceleration map D and a velocity map of the front-most
//!    particle (eq. 4–5), on tiles with an occupancy bitset so later stages skip empty screen.
//! 4. [`curvature`]: mean curvature H and view-space normals of the depth map (§2), on
//!    occupied tiles only.
//! 5. [`source`]: the candidate mask (eq. 6), marching squares over it (§4), back-projection of
//!    the triangles (eq. 7–8) and emission into the [`foam`] pool (eq. 9–10), with random
//!    numbers from the counter-based hash in [`rng`].
//!
//! Each stage has a fast path (`wide::f32x8` lanes over structure-of-arrays columns; `f32`
//! lanes with the `force-scalar` feature) and a plain transcription in [`mod@reference`],
//! generic over f32 and f64. Each stage's docs state how closely the two agree.
//!
//! ## Using it without std
//!
//! ```
//! use froth_core::{AccelSource, Camera, Capacities, Layout, Params, WaterView, Workspace};
//! use glam::Vec3;
//!
//! let camera = Camera::look_at_perspective(
//!     Vec3::new(0.0, 1.5, 5.0), Vec3::new(0.0, 0.9, 0.0), Vec3::Y,
//!     45f32.to_radians(), 0.1, 20.0, 160, 90, 2.0,
//! )?;
//! let params = Params::for_radius(0.1);
//! let layout = Layout::new(camera.grid(), Capacities { water: 2, triangles: 256, foam: 256 });
//! // Any memory will do: a static, an engine arena, a GPU readback buffer.
//! let mut block = [0u64; 48 * 1024];
//! let mut ws = Workspace::from_pod(layout, &mut block[..layout.bytes().div_ceil(8)])?;
//!
//! let (x, y, z) = ([0.0f32, 0.1], [0.9f32, 0.9], [0.0f32, 0.0]);
//! let (vx, vy, vz) = ([1.0f32, 0.0], [0.0f32; 2], [0.0f32; 2]);
//! let dv = [0.5f32, 0.0];
//! let water = WaterView::new([&x, &y, &z], [&vx, &vy, &vz], AccelSource::Magnitude(&dv))?;
//! let (p, s) = ws.project_and_splat(&camera, &params, &water)?;
//! assert_eq!(p.kept, 2);
//! assert!(s.node_writes > 0 && ws.maps().occupied_tiles() > 0);
//!
//! // Foam is born where the first particle's d = 0.5 exceeds δ (eq. 6, 10).
//! let (_, sources) = ws.sources(&camera, &params, 1, None, false)?;
//! assert!(sources.march.made > 0);
//! assert_eq!(ws.foam().len(), sources.emit.emitted);
//! # Ok::<(), froth_core::Error>(())
//! ```

pub mod advect;
pub mod camera;
pub mod classify;
pub mod curvature;
pub mod density;
pub mod error;
pub mod foam;
pub mod grid;
pub mod invariants;
mod lane;
pub mod lifetime;
pub mod neighbors;
pub mod params;
pub mod pipeline;
pub mod project;
pub mod real;
pub mod reference;
pub mod rng;
mod sort;
pub mod source;
pub mod splat;
pub mod water;
pub mod water_grid;
pub mod workspace;

pub use camera::Camera;
pub use curvature::{CurvatureConsts, CurvatureMut, CurvatureStats};
pub use error::{Error, Result};
pub use foam::{FoamColumns, FoamKind, FoamParticle, FoamPool, FoamView};
pub use grid::{MAX_NODES, Maps, MapsMut, ScreenGrid, TILE};
pub use params::{Capacities, DensityRemoval, EmissionArea, Params, WaterSampler};
pub use pipeline::{Frame, FrameStats, Pipeline, Runner, Serial, Stages, Timed};
pub use project::{ProjectConsts, ProjectStats};
pub use real::Real;
pub use source::{
    CandidateMut, Candidates, SourceInput, SourceStats, Triangles, TrianglesMut, sources,
};
pub use splat::{SplatConsts, SplatStats};
pub use water::{AccelSource, WaterView};
pub use workspace::{Layout, Projected, ProjectedMut, Workspace, WorkspaceParts};
