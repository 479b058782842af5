//! The reference implementations: plain scalar transcriptions of METHOD.md, generic over
//! [`Real`](crate::Real) (f32 as the fast path's oracle, f64 as the accuracy yardstick). Short
//! and obvious, never optimised; each stage's docs state its tolerance contract against them.
//! Particles are plain structs here rather than columns, to keep the equations readable.

mod advect;
mod classify;
mod curvature;
pub mod density;
mod lifetime;
mod neighbors;
mod project;
mod source;
mod splat;
mod water_grid;

pub use advect::advect;
pub use classify::classify;
pub use curvature::{RefCurvatureMut, curvature};
pub use lifetime::age;
pub use neighbors::{RefSample, neighbor_grid, sample_water, vorticity_gradient};
pub use project::{RefProjected, project};
pub use source::{RefFoam, RefPool, RefTriangle, back_project, candidate_mask, emit, march};
pub use splat::{RefMaps, splat};
pub use water_grid::{RefGridSample, sample_water_grid, water_grid};
