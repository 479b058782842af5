//! Foam sources (METHOD §3–6): the candidate mask (eq. 6), marching squares over it (§4),
//! back-projection of the triangles (eq. 7–8) and emission (eq. 9–10).
//!
//! The four stages, in order, each a function over caller-provided views that returns counts:
//!
//! 1. [`candidate_mask`]: node (i, j) is a candidate iff its depth is finite, its d = D_ij is
//!    finite and d > δ_ij (eq. 6), with δ_ij = δ / max(M_ij, ε) under a control mask M
//!    (METHOD §13; δ_ij = δ without one), and optionally |H_ij| > δ_κ (METHOD §3). Output: one
//!    byte per node plus a bitset of the tiles holding a candidate. `f32x8` lanes along node
//!    rows of the occupied tiles.
//! 2. [`march`]: 16-case marching squares on the mask (METHOD §4 "Recommended
//!    implementation"); triangles whose vertex depths span more than z_max are rejected.
//!    `f32x8` lanes over runs of full cells (the bulk of a candidate region), one instance per
//!    case for the other cells; cells with no candidate corner tile are skipped a tile row at
//!    a time (details in `march.rs`). Writes the screen vertices and attributes; the world
//!    vertices are left to back-projection.
//! 3. [`back_project`]: eq. 7–8 for the three vertices of every triangle, `f32x8` lanes over
//!    triangles; triangles with a non-finite world vertex are dropped (stable compaction).
//! 4. [`emit`]: n = ⌊γ·M̄·d̄·A/A_ref + ξ⌋ (eq. 9–10 with METHOD §6 "Resolution independence"),
//!    capped by n_max; uniform positions in the world triangle; thinned uniformly when the
//!    pool is short of space. Scalar per triangle (dominated by the hash and by data-dependent
//!    counts); when the whole request fits the pool (the usual case) each triangle is counted
//!    and emitted in one pass.
//!
//! [`sources`] runs all four. Random numbers come from [`crate::rng`], keyed by (seed, frame,
//! triangle id, sample index), so the output does not depend on the thread count or order.
//!
//! ## Marching-squares rules
//!
//! Corners of cell (i, j): c0 = (i, j), c1 = (i+1, j), c2 = (i+1, j+1), c3 = (i, j+1)
//! (counter-clockwise on screen, y up); case index = Σ 2^k over the candidate corners c_k.
//! Edge e_k joins c_k and c_{k+1 mod 4}. The inside polygon of a cell is its boundary walked
//! counter-clockwise from c0 (c0, e0, c1, e1, c2, e2, c3, e3), keeping candidate corners and
//! the edge vertices of edges with exactly one candidate end, rotated to start at its first
//! candidate corner and fanned from there: a polygon of n vertices gives n − 2 triangles, and
//! every triangle has at least one candidate corner.
//!
//! - **Full cells** (case 15) give exactly 2 triangles, (c0, c1, c2) and (c0, c2, c3), so a
//!   uniform block of a × b candidate cells gives 2ab full-cell triangles.
//! - **Rim cells** (partial cells at the border of a candidate region) give the fan of the
//!   part inside: 1 candidate corner → 1 triangle, 2 adjacent → 2, 3 → 3. A uniform candidate
//!   block of (a+1) × (b+1) nodes away from the grid border therefore gives
//!   2ab + 4(a + b) + 4 triangles: 2·2 per side cell and 1 per corner cell of the surrounding
//!   ring; rim cells that would lie outside the grid do not exist.
//! - **Saddles** (cases 5 and 10, two opposite candidate corners): with f = d − δ_ij at the four
//!   corners (f of a corner whose depth or d is not finite is NaN), the corners are *joined*
//!   iff f0 + f1 + f2 + f3 > 0 (the cell-centre average of f is positive; NaN → separated).
//!   Joined: one hexagon, 4 triangles. Separated: one corner triangle per candidate corner,
//!   in corner order (2 triangles).
//! - **Edge vertices**: from the candidate end a toward the other end b,
//!   p = p_a + t·(p_b − p_a) with t = f_a / (f_a − f_b) clamped to [0, 1] when both ends are
//!   covered by water (finite depth), f_b ≤ 0 and t is finite; otherwise the midpoint
//!   t = ½ (an end without water carries no d worth interpolating). The vertex depth is that of
//!   the nearer (smaller z') end; a NaN depth counts as farthest.
//! - **Rejection**: a triangle whose vertex depths span more than z_max (or whose span is not
//!   finite) is rejected and counted, so no triangle bridges a front and a back surface.
//! - **Attributes**: screen area in pixels² (|cross|/2), d̄ = the mean d, M̄ = the mean clamped
//!   control value and v̄ = the mean water velocity of the triangle's *candidate corners*
//!   (1 to 3 of its vertices).
//! - **Overflow**: when more triangles pass than the buffer holds, the stage makes a second
//!   pass and keeps triangle c of the `made` ones iff ⌊(c+1)·C/made⌋ > ⌊c·C/made⌋ (C the
//!   capacity): exactly C triangles, spread uniformly over the screen instead of the first C
//!   in row order. Triangle ids are the storage indices, in row-major cell order.
//!
//! ## Tolerance contracts (fast path against `reference::<f32>`)
//!
//! - Candidate mask: bit-identical. Both evaluate the same IEEE operations (one division for
//!   δ_ij, comparisons, a select-based clamp of M and |H|); the fast path also keeps the tile
//!   bitset, which the reference does not have.
//! - Marching squares: identical triangle count, order, ids and stats, and bit-identical
//!   vertices and attributes (same operations in the same order; the fast path reads the case
//!   from a table, the reference walks the cell boundary).
//! - Back-projection: bit-identical world vertices and the same kept set (eq. 7–8 evaluated
//!   left to right in both, no fused multiply-add).
//! - Emission: identical counts and stats, bit-identical particles (the same random numbers,
//!   exact multiples of 2⁻²⁴, and the same operations).
//!
//! Against `reference::<f64>` (what the benches measure) the decisions agree outside an ε band
//! around each threshold (d − δ_ij, the saddle sum, the depth span against z_max, and the
//! emission count ⌊e + ξ⌋ near an integer): inside the band a node, triangle or particle may
//! flip, and only there. Continuous outputs differ by f32 rounding (a few ULP per operation).

mod backproject;
mod candidate;
pub(crate) mod emit;
mod march;
mod triangles;

pub use backproject::{BackProjectStats, back_project};
pub use candidate::{CandidateMut, CandidateStats, Candidates, candidate_mask};
pub use emit::{EmitStats, emit, emit_with};
pub use march::{MarchStats, march, march_with};
pub use triangles::{TRIANGLE_F32_COLUMNS, Triangle, Triangles, TrianglesMut};

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::foam::FoamPool;
use crate::grid::Maps;
use crate::params::{EmissionArea, Params};
use crate::pipeline::{Runner, Serial};
use crate::real::Real;

/// The inputs of the source stages: the screen maps of the splat (whole screen) and the
/// optional per-node curvature H (METHOD §2; 0 where undefined) and control mask M
/// (METHOD §13; values are clamped to [0, 1], NaN counts as 0). Every grid is row-major with
/// at least `maps.grid.nodes()` entries.
///
/// Precondition: every node with a finite depth lies in a tile whose occupancy bit is set (the
/// splat guarantees it); nodes of unoccupied tiles are never candidates.
#[derive(Clone, Copy, Debug)]
pub struct SourceInput<'a> {
    /// Z, D, the velocity maps and the tile occupancy of the splat.
    pub maps: Maps<'a>,
    /// H per node, read only when δ_κ > 0.
    pub curvature: Option<&'a [f32]>,
    /// M per node.
    pub control: Option<&'a [f32]>,
}

impl<'a> SourceInput<'a> {
    /// Maps alone: no curvature, no control mask.
    pub fn new(maps: Maps<'a>) -> Self {
        Self { maps, curvature: None, control: None }
    }

    /// Errors when a grid is smaller than the node grid or the tile bitset is short.
    pub fn check(&self) -> Result<()> {
        let g = self.maps.grid;
        let n = g.nodes();
        let m = &self.maps;
        let grids = [
            ("maps.depth", m.depth.len()),
            ("maps.accel", m.accel.len()),
            ("maps.vel_x", m.vel_x.len()),
            ("maps.vel_y", m.vel_y.len()),
            ("maps.vel_z", m.vel_z.len()),
            ("curvature", self.curvature.map_or(n, <[f32]>::len)),
            ("control mask", self.control.map_or(n, <[f32]>::len)),
        ];
        for (buffer, got) in grids {
            if got < n {
                return Err(Error::BufferTooSmall { buffer, needed: n, got });
            }
        }
        if m.tiles.len() < g.tile_words() {
            return Err(Error::BufferTooSmall {
                buffer: "maps.tiles",
                needed: g.tile_words(),
                got: m.tiles.len(),
            });
        }
        Ok(())
    }
}

/// Per-frame constants of the source stages in precision `R`, shared by the fast path
/// (`R = f32`) and the reference so both start from identical numbers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SourceConsts<R> {
    /// δ (eq. 6).
    pub delta: R,
    /// ε of δ_ij = δ / max(M, ε).
    pub control_epsilon: R,
    /// δ_κ.
    pub curvature_threshold: R,
    /// Whether the curvature test runs (δ_κ > 0).
    pub use_curvature: bool,
    /// z_max.
    pub depth_jump: R,
    /// Node spacing h in pixels.
    pub spacing: R,
    /// γ.
    pub weber_weight: R,
    /// n_max.
    pub max_per_triangle: u32,
    /// Which area scales the count.
    pub emission_area: EmissionArea,
    /// A_ref: h_ref²/2 (screen) or the world reference area.
    pub reference_area: R,
    /// ε_v·U, the half-width of each velocity jitter component.
    pub velocity_jitter: R,
    /// (τ_hi·U)²: emitted foam is wave foam iff its water speed² is ≥ this.
    pub wave_speed2: R,
    /// Lmin.
    pub lifetime_min: R,
    /// Lmax − Lmin.
    pub lifetime_span: R,
    /// d_ref.
    pub lifetime_accel_ref: R,
    /// Seed of the random numbers.
    pub seed: u64,
}

impl<R: Real> SourceConsts<R> {
    /// Constants for parameters (validated) and node spacing h.
    pub fn new(params: &Params, spacing: f32) -> Result<Self> {
        params.validate()?;
        let f = R::from_f32;
        let (area, reference_area) = match params.emission_area {
            EmissionArea::Screen => {
                let h = f(params.reference_spacing);
                (EmissionArea::Screen, f(0.5) * h * h)
            }
            EmissionArea::World => (EmissionArea::World, f(params.world_reference_area)),
        };
        let tau = f(params.wave_speed_high) * f(params.speed_scale);
        Ok(Self {
            delta: f(params.accel_threshold),
            control_epsilon: f(params.control_epsilon),
            curvature_threshold: f(params.curvature_threshold),
            use_curvature: params.curvature_threshold > 0.0,
            depth_jump: f(params.depth_jump),
            spacing: f(spacing),
            weber_weight: f(params.weber_weight),
            max_per_triangle: params.max_per_triangle,
            emission_area: area,
            reference_area,
            velocity_jitter: f(params.velocity_jitter) * f(params.speed_scale),
            wave_speed2: tau * tau,
            lifetime_min: f(params.lifetime_min),
            lifetime_span: f(params.lifetime_max) - f(params.lifetime_min),
            lifetime_accel_ref: f(params.lifetime_accel_ref),
            seed: params.seed,
        })
    }

    /// Errors when δ_κ > 0 but no curvature map is given.
    pub fn check_input(&self, input: &SourceInput) -> Result<()> {
        input.check()?;
        if self.use_curvature && input.curvature.is_none() {
            return Err(Error::InvalidParam {
                name: "curvature_threshold",
                value: self.curvature_threshold.to_f64(),
                expected: "0 when no curvature map is given",
            });
        }
        Ok(())
    }
}

/// What the four source stages did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SourceStats {
    /// Candidate mask.
    pub candidates: CandidateStats,
    /// Marching squares.
    pub march: MarchStats,
    /// Back-projection.
    pub back_project: BackProjectStats,
    /// Emission.
    pub emit: EmitStats,
}

/// Runs the four source stages for frame number `frame` (fast path): the candidate mask into
/// `candidates`, triangles into `triangles`, foam appended to `pool`.
pub fn sources(
    camera: &Camera,
    params: &Params,
    frame: u64,
    input: &SourceInput,
    candidates: &mut CandidateMut,
    triangles: &mut TrianglesMut,
    pool: &mut FoamPool,
) -> Result<SourceStats> {
    sources_with(&mut Serial, camera, params, frame, input, candidates, triangles, pool)
}

/// [`sources`] with marching squares cut into row bands and the emission into chunks through
/// `runner` (same output).
#[allow(clippy::too_many_arguments)]
pub(crate) fn sources_with<R: Runner>(
    runner: &mut R,
    camera: &Camera,
    params: &Params,
    frame: u64,
    input: &SourceInput,
    candidates: &mut CandidateMut,
    triangles: &mut TrianglesMut,
    pool: &mut FoamPool,
) -> Result<SourceStats> {
    if input.maps.grid != camera.grid() {
        return Err(Error::WorkspaceMismatch {
            what: "screen grid of the maps (camera size or spacing)",
        });
    }
    let c = candidate_mask(params, input, candidates)?;
    let m = march_with(runner, params, input, &candidates.view(), triangles)?;
    let b = back_project(camera, triangles);
    let e = emit::emit_with(runner, params, frame, &triangles.view(), pool)?;
    Ok(SourceStats { candidates: c, march: m, back_project: b, emit: e })
}
