//! Neighbour grid over the water particles and the water velocity at a point (METHOD §8, the
//! particle sampler [`crate::WaterSampler::Particles`]; the default samples a node grid,
//! [`crate::water_grid`]),
//! with the spray-test neighbour count (§7), the vorticity (§9a) and the angular-momentum
//! rotation rate (§13) and the vorticity gradient η = ∇|ω| of the vorticity-confinement force
//! (§9a), all from one visit of the 27 cells around each query point.
//!
//! ## The grid
//!
//! [`NeighborGrid::build`] sorts the valid water particles into uniform cells by a counting
//! sort into caller-provided buffers ([`GridLayout`] says how many `u32` and `f32` elements;
//! [`NeighborBuffers::carve`] cuts them). The grid covers the bounding box of the valid
//! particles, so no unbounded key is hashed:
//!
//! - A particle is **valid** when its six columns are finite and every velocity component has
//!   |v| ≤ [`MAX_SPEED`] (a value no solver produces; it keeps every sum finite);
//!   invalid ones are left out and counted in [`GridStats::invalid`].
//! - The cell size is s = h_k·(1 + 2⁻¹⁰) ([`CELL_MARGIN`]), h_k = `support_factor`·r (METHOD
//!   §8: 4·r). The margin is far larger than the rounding of the cell coordinates, so every
//!   particle within h_k of a query point lies in the 3×3×3 cells around the query's cell.
//! - The cell dimensions are ⌊extent/s⌋ + 1 per axis. **Fallback**: when their product exceeds
//!   [`NeighborParams::max_cells`] (a few particles far away, or a huge coordinate), s grows
//!   until the grid fits, and [`GridStats::grown`] says so. Queries stay exact (the distance
//!   test is against h_k, not s); only their cost grows with the number of candidates per cell.
//! - Cell coordinates are computed in f64, ⌊(x − origin)·(1/s)⌋ clamped to the grid
//!   ([`GridGeometry::cell_of`]); cells are numbered x fastest, so the three cells of an x-row
//!   of a query's neighbourhood are one contiguous range of the sorted arrays and a query
//!   streams 9 ranges ([`NeighborGrid::rows_around`]).
//! - Within a cell, particles keep their index order (the sort is stable), so the grid and
//!   everything computed from it does not depend on threads.
//! - Buffers: `cell_start` (cells + 1 offsets into the sorted arrays), `order` (original index
//!   of each sorted particle), `cell_of` (cell of each input particle, `u32::MAX` when invalid)
//!   and sorted copies of x y z vx vy vz (structure of arrays, padded by [`PAD`] entries so the
//!   lanes of a query can load past the end of a range).
//!
//! ## The quantities at a query point x
//!
//! Sums run over the valid neighbours j with |x − x_j| < h_k.
//!
//! With q = |x − x_j|/h_k and the cubic spline of support h_k (Monaghan's, as in \[I12\] and
//! SPlisHSPlasH) W = σ·ŵ(q), σ = 8/(π·h_k³), ŵ = 6(q³ − q²) + 1 for q ≤ ½, 2(1 − q)³ for
//! ½ < q < 1, 0 beyond:
//!
//! - **velocity** v_w(x) = Σ ŵ_j v_j / Σ ŵ_j (METHOD §8; σ cancels, so froth sums the shape ŵ
//!   ∈ [0, 1], which cannot overflow whatever h_k is);
//! - **count**: the number of neighbours with |x − x_j|² < h_k² (the spray test, §7);
//! - **weight** Σ ŵ_j. **Fallback**: weight 0 means no neighbour (Σ W = 0); then velocity,
//!   vorticity, ω_L and the centre offset are all 0 (never NaN) and the point is counted in
//!   [`SampleStats::empty`]. A non-finite query point gets the same fallback and count 0.
//! - **vorticity** (optional, METHOD §9a) ω = Σ_j V_j ∇_x W(x − x_j) × (v_j − v_w(x)), i.e.
//!   METHOD's Σ V_j (v_j − v_i) × ∇W_ij with ∇W_ij the gradient with respect to x_j. V_j is
//!   one volume for every particle, [`NeighborParams::particle_volume`], default (2r)³, which
//!   is m/ρ for particles on a lattice of spacing 2r. The sign is that of the curl: a rigid
//!   rotation v = Ω × x gives ω ≈ 2Ω. The sum is formed in one pass as
//!   ΣV∇W×v − (ΣV∇W)×v_w, v_w known only at the end.
//! - **angular momentum** (optional, METHOD §13): x̄ = Σ ŵ x_j / Σ ŵ, r_j = x_j − x̄,
//!   L = Σ ŵ r_j × (v_j − v̄) / Σ ŵ, and the rotation rate ω_L = (I + ε·h_k²·1)⁻¹ L with the
//!   inertia **tensor** I = Σ ŵ (|r_j|²·1 − r_j r_jᵀ) / Σ ŵ (uniform mass, which cancels).
//!   *Decision*: METHOD's scalar I = Σ m W |r|² is the moment of a planar distribution; in
//!   3D it gives ω_L = ⅔Ω for a rigid rotation in the bulk and less at the surface, while the
//!   tensor gives Ω for every rigid rotation and neighbourhood shape. ε =
//!   [`NeighborParams::angular_regularisation`] (default 10⁻⁴) keeps collinear or single
//!   neighbours finite. Also written: the centre offset x̄ − x (for v_am = α_L ω_L × (x − x̄)).
//!   The one-pass form uses the raw moments about the query point, Σŵd, Σŵddᵀ, Σŵd×v with
//!   d = x_j − x, which are small (|d| < h_k) whatever the coordinates.
//! - **η = ∇|ω|** (METHOD §9a, for wave foam): the SPH gradient of the vorticity magnitude
//!   of the water particles, η(x) = Σ_j V_j (|ω_j| − |ω(x)|) ∇ₓW(x − x_j), with ω_j the
//!   vorticity above at water particle j's own position ([`NeighborGrid::water_vorticity`],
//!   one pass over the water per frame) and ω(x) the one at the query point. The difference
//!   form gives η = 0 for a constant |ω_j| whatever the neighbourhood (up to rounding). At
//!   the free surface the SPH |ω_j| of the outer layer is underestimated (it lacks the
//!   neighbours above), so η there points into the water, as any SPH estimate of ∇|ω|
//!   does; far from the water (no neighbour) η = 0. Formed in one pass as −κ(Σ g d |ω_j| − |ω(x)|·Σ g d) with the Σ g d
//!   of the vorticity sum; [`NeighborGrid::with_water_vorticity`] hands the grid the |ω_j|
//!   column. *Decision*: METHOD says only η = ∇|ω|. This is the particle form of vorticity
//!   confinement (as position-based fluids use it); it replaces a four-point stencil of ω
//!   samples around each wave-foam particle, which cost four full neighbourhood visits per
//!   particle (two thirds of a frame) against one per water particle now.
//!   advect.rs turns η into N = η/|η| (0 when η = 0) and f_vc = ε_vc·h_k·(N × ω).
//!
//! ## Fast path
//!
//! Lanes run over the **neighbours** of one query point: each of its (up to) 9 row ranges is
//! loaded 8 sorted particles at a time (the padded buffers let the last load run past the
//! range; lanes past it are masked), the per-lane sums are reduced once per point and
//! finalised in f64. `const` generics drop the vorticity and angular sums when their outputs
//! are not asked for. With h_k = 4r over water of spacing 2r a point has ≈ 213 candidates in
//! its 27 cells and ≈ 33 neighbours.
//!
//! *Measured* (2-core machine under load, so wall times are ±30 %; instruction counts from
//! callgrind are stable): lanes over neighbours take ≈ 4.8k instructions per point (default
//! x86-64, f32x8 as two SSE halves) against ≈ 7.1k with `force-scalar`, and ≈ 470–520 ns per
//! point against ≈ 920 ns wall (velocity + count; + vorticity ≈ +20 %, + angular ≈ +50 %).
//! Lanes over 8 **query points** against each broadcast neighbour of the union of their
//! neighbourhoods (a prototype outside the crate) need 2× fewer instructions when the points
//! are dense and sorted by cell (one point per water particle), but 2.4× more when they are
//! sparse (one per ten particles) and are hopeless in random order (the union spans the grid).
//! So the neighbour lanes are the default; points sorted by cell run ≈ 2.5× faster than
//! random order (cache), which a caller can exploit by sorting foam by `cell_of` first.

//! ## Tolerance contract
//!
//! Against [`crate::reference::neighbor_grid`] and [`crate::reference::sample_water`] (a brute
//! force over all particles, in precision R = f32 or f64, written in METHOD's two-pass form).
//! Below n is the count, W = Σŵ (the smaller of fast and reference), v_max the largest |v_j|
//! component among the neighbours, κ = V·8/(π·h_k³), ε₃₂ = 2⁻²⁴.
//!
//! - **Grid**: cell of every particle, cell offsets, stable order, sorted copies and stats are
//!   identical to `neighbor_grid::<f64>` (the same f64 operations). Against
//!   `neighbor_grid::<f32>` the invalid and inserted counts and the dimensions are identical,
//!   and a particle's cell differs only when a coordinate t = (x − origin)/s lies within
//!   2⁻²⁰·(1 + |t|) of an integer or at the grid's ends (the f32 reference rounds t).
//! - **Count**: between the counts without and with the band ||x − x_j|² − h_k²| ≤
//!   10⁻⁵·h_k², against both references; identical when no particle is in the band (at exactly
//!   |x − x_j| = h_k neither counts: the test is strict).
//! - **Weight**: |ΔW| ≤ 2⁻¹⁸·(1 + n). **Velocity** per component: |Δv| ≤ 2⁻¹⁸·(1 + n)·
//!   (1 + 1/W)·v_max. The sums run in another order, and ŵ near the support edge has a large
//!   relative but a small absolute error (≤ ~8ε₃₂); dividing by a small W amplifies it.
//! - **Centre offset** x̄ − x: ≤ 2⁻¹⁸·(1 + n)(1 + 1/W)·h_k.
//! - **Vorticity** per component: ≤ 2⁻¹⁴·(1 + n)²(1 + 1/W)·κ·v_max/h_k (the one-pass form
//!   cancels Σ g d × v_j against (Σ g d) × v_w, each up to n·12·v_max/h_k).
//! - **ω_L**, as a backward error (the 3×3 solve can be ill-conditioned for a few collinear
//!   neighbours, so a forward bound would be meaningless): with the reference's L and I,
//!   ‖(I + ε·h_k²·1)·ω_L,fast − L‖ ≤ 2⁻¹⁶·(1 + n)(1 + 1/W)·(h_k·v_max + h_k²·‖ω_L,fast‖).
//! - **|ω_j|** at water particle j: the vorticity bound above, times √3, at x = x_j.
//! - **η** per component: |Δη| ≤ 1.5·κ/h_k·Σ_j (b_j + b_x) + 2⁻¹⁴·(1 + n)²·κ/h_k·(ω̄ + b̄), with
//!   b_j the |ω_j| bound, b_x the bound of |ω(x)|, ω̄ the largest |ω_j| and |ω(x)| and b̄ the
//!   largest b (|∇ŵ| ≤ 1.5/h_k, and the one-pass form cancels Σ g d |ω_j| against
//!   |ω(x)|·Σ g d). Both paths take |ω_j| from their own water vorticity.
//! - Fallback: W = 0 in the fast path ⇒ every output is exactly 0; fast and reference fall
//!   back together unless all neighbours lie in the band. No output is ever non-finite.
//! - Turning the optional outputs off leaves velocity, count and weight bit-identical.
//!
//! Bulk accuracy (fast path, lattice of spacing 2r, h_k = 4r, at least h_k from the boundary;
//! `core/tests/neighbors.rs`): constant field to 2⁻²⁰·(1 + n)·|v|; linear field to
//! 0.06·‖B‖·h_k (measured 0.002); curl of a rigid rotation within 6 % of 2Ω (measured 3.8 %);
//! ω_L within 1 % of Ω, in the bulk and on the free surface (measured 0.07 %); η of a
//! linear |ω| (v = (0, 0, a·(y + y₀)²), |ω| = 2a·(y + y₀), default s = h_k/2, at least h_k + s
//! from the boundary): see `core/tests/neighbors.rs` for the bounds and the measured errors.

use crate::error::{Error, Result};
use crate::lane::{Lane, Wide};
use crate::params::Params;
use crate::real::Real;
use crate::water::WaterView;
use core::ops::Range;

/// Largest |velocity component| of a valid water particle (units per second). Particles
/// beyond it are treated like non-finite ones, so the sums of a query can never overflow.
pub const MAX_SPEED: f32 = 1e20;

/// Cell size over kernel support, s = h_k·`CELL_MARGIN` (see the module docs).
pub const CELL_MARGIN: f64 = 1.0 + 1.0 / 1024.0;

/// Padding entries after the sorted copies, so a lane load may start at any sorted index.
pub const PAD: usize = 8;

/// Parameters of the neighbour grid and the interpolation (to be folded into
/// [`crate::Params`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NeighborParams {
    /// r_water, the water particle radius (METHOD §8, §14).
    pub particle_radius: f32,
    /// h_k / r: the kernel support h_k = `support_factor`·r (METHOD §8: 4, from \[I12\]).
    pub support_factor: f32,
    /// Most cells of the grid (≥ 1, < 2³²−1); the cell size grows beyond h_k when the bounding
    /// box would need more. Default 2²¹ (8 MiB of offsets).
    pub max_cells: u32,
    /// V_j = m_j/ρ_j of the vorticity sum (METHOD §9a), the same for every particle. Default
    /// (2r)³ (a lattice of spacing 2r).
    pub particle_volume: f32,
    /// ε of ω_L = (I + ε·h_k²)⁻¹ L (METHOD §13), relative to h_k². Default 10⁻⁴.
    pub angular_regularisation: f32,
}

impl NeighborParams {
    /// METHOD §8 defaults for water particles of radius `r`.
    pub fn for_radius(r: f32) -> Self {
        Self {
            particle_radius: r,
            support_factor: 4.0,
            max_cells: 1 << 21,
            particle_volume: 8.0 * r * r * r,
            angular_regularisation: 1e-4,
        }
    }

    /// The neighbour parameters of `params` (METHOD §8, §9a, §13) for a grid of at most
    /// `max_cells` cells.
    pub fn from_params(params: &Params, max_cells: u32) -> Self {
        Self {
            particle_radius: params.particle_radius,
            support_factor: params.kernel_support,
            max_cells,
            particle_volume: params.particle_volume,
            angular_regularisation: params.angular_regularisation,
        }
    }

    /// h_k = `support_factor`·r.
    pub fn support(&self) -> f32 {
        self.support_factor * self.particle_radius
    }

    /// Checks every field; the error names the first one out of range.
    pub fn validate(&self) -> Result<()> {
        let bad = |name, v: f64, expected| Err(Error::InvalidParam { name, value: v, expected });
        let pos = |v: f32| v.is_finite() && v > 0.0;
        if !pos(self.particle_radius) {
            return bad("particle_radius", self.particle_radius as f64, "finite and > 0");
        }
        if !pos(self.support_factor) {
            return bad("support_factor", self.support_factor as f64, "finite and > 0");
        }
        let h = self.support();
        if !(1e-6..=1e12).contains(&h) {
            return bad("support_factor·particle_radius", h as f64, "in [1e-6, 1e12]");
        }
        if self.max_cells == 0 || self.max_cells == u32::MAX {
            return bad("max_cells", self.max_cells as f64, "in [1, 2^32 - 2]");
        }
        if !pos(self.particle_volume) || !(self.kappa() as f32).is_finite() {
            return bad("particle_volume", self.particle_volume as f64, "> 0, V·8/(π·h_k³) finite");
        }
        let e = self.angular_regularisation;
        if !(pos(e) && e <= 1.0) {
            return bad("angular_regularisation", e as f64, "in (0, 1]");
        }
        Ok(())
    }

    /// κ = V·σ = V·8/(π·h_k³), the factor of the vorticity sum over ŵ.
    pub(crate) fn kappa(&self) -> f64 {
        let h = self.support() as f64;
        self.particle_volume as f64 * 8.0 / (core::f64::consts::PI * h * h * h)
    }
}

/// How many elements the grid buffers need.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GridLayout {
    /// Most water particles.
    pub capacity: usize,
    /// Most cells ([`NeighborParams::max_cells`]).
    pub max_cells: usize,
}

impl GridLayout {
    /// The layout for `capacity` water particles and at most `max_cells` cells.
    pub fn new(capacity: usize, max_cells: u32) -> Self {
        Self { capacity, max_cells: max_cells as usize }
    }
    /// `cell_start` entries: max_cells + 1.
    pub fn cell_starts(&self) -> usize {
        self.max_cells + 1
    }
    /// Entries of each sorted copy (x y z vx vy vz): capacity + [`PAD`].
    pub fn sorted_len(&self) -> usize {
        self.capacity + PAD
    }
    /// Total `u32` elements: `cell_start` + `order` + `cell_of` = max_cells + 1 + 2·capacity.
    pub fn u32s(&self) -> usize {
        self.cell_starts() + 2 * self.capacity
    }
    /// `f32` elements of [`NeighborBuffers`]: 6·(capacity + [`PAD`]).
    pub fn f32s(&self) -> usize {
        6 * self.sorted_len()
    }
    /// Entries of the water-vorticity column of [`NeighborGrid::with_water_vorticity`]:
    /// capacity + [`PAD`].
    pub fn vorticity_len(&self) -> usize {
        self.sorted_len()
    }
    /// `u32` words of one cell bitset of [`NeighborGrid::cells_near`] for up to `max_cells`
    /// cells: ⌈max_cells/32⌉.
    pub fn cell_words(&self) -> usize {
        self.max_cells.div_ceil(32)
    }
    /// Total bytes (4·(u32s + f32s + vorticity_len + two cell bitsets)).
    pub fn bytes(&self) -> usize {
        4 * (self.u32s() + self.f32s() + self.vorticity_len() + 2 * self.cell_words())
    }
}

/// The caller's memory for a grid (see [`GridLayout`]).
#[derive(Debug)]
pub struct NeighborBuffers<'a> {
    /// Cell offsets into the sorted arrays, ≥ max_cells + 1 entries.
    pub cell_start: &'a mut [u32],
    /// Original index of each sorted particle, ≥ capacity entries.
    pub order: &'a mut [u32],
    /// Cell of each input particle (`u32::MAX` when invalid), ≥ capacity entries.
    pub cell_of: &'a mut [u32],
    /// Sorted copies x y z vx vy vz, each ≥ capacity + [`PAD`] entries.
    pub sorted: [&'a mut [f32]; 6],
}

impl<'a> NeighborBuffers<'a> {
    /// Carves the buffers of `layout` out of one `u32` and one `f32` block.
    pub fn carve(layout: GridLayout, u32s: &'a mut [u32], f32s: &'a mut [f32]) -> Result<Self> {
        let too_small = |buffer, needed, got| Error::BufferTooSmall { buffer, needed, got };
        if u32s.len() < layout.u32s() {
            return Err(too_small("neighbour grid u32s", layout.u32s(), u32s.len()));
        }
        if f32s.len() < layout.f32s() {
            return Err(too_small("neighbour grid f32s", layout.f32s(), f32s.len()));
        }
        let (cell_start, r) = u32s.split_at_mut(layout.cell_starts());
        let (order, r) = r.split_at_mut(layout.capacity);
        let cell_of = &mut r[..layout.capacity];
        let n = layout.sorted_len();
        let (x, r) = f32s.split_at_mut(n);
        let (y, r) = r.split_at_mut(n);
        let (z, r) = r.split_at_mut(n);
        let (vx, r) = r.split_at_mut(n);
        let (vy, r) = r.split_at_mut(n);
        let vz = &mut r[..n];
        Ok(Self { cell_start, order, cell_of, sorted: [x, y, z, vx, vy, vz] })
    }
}

/// Where the cells are: shared by the fast path and the reference so both start from the
/// same numbers (like [`crate::ProjectConsts`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridGeometry {
    /// Corner of cell (0, 0, 0): the minimum of the valid positions.
    pub origin: [f64; 3],
    /// Cell size s ≥ h_k·[`CELL_MARGIN`].
    pub cell: f64,
    /// 1/s.
    pub inv_cell: f64,
    /// Cells per axis.
    pub dims: [u32; 3],
}

impl GridGeometry {
    /// The grid over the box `lo..=hi` (valid positions; `None` when there is none) for
    /// `params` (validated by the caller).
    pub fn for_bounds(params: &NeighborParams, bounds: Option<([f32; 3], [f32; 3])>) -> Self {
        let s0 = params.support() as f64 * CELL_MARGIN;
        let Some((lo, hi)) = bounds else {
            return Self { origin: [0.0; 3], cell: s0, inv_cell: 1.0 / s0, dims: [1; 3] };
        };
        let extent = [0, 1, 2].map(|a| hi[a] as f64 - lo[a] as f64);
        let s = fit_spacing(extent, s0, 1.0, params.max_cells as f64);
        let dims = extent.map(|e| (libm::floor(e / s) + 1.0) as u32);
        Self { origin: lo.map(|v| v as f64), cell: s, inv_cell: 1.0 / s, dims }
    }

    /// Number of cells.
    pub fn cells(&self) -> usize {
        self.dims.iter().map(|&d| d as usize).product()
    }

    /// Unclamped cell coordinate of `v` along `axis`, computed in `R`.
    #[inline]
    pub fn coord<R: Real>(&self, axis: usize, v: f32) -> i64 {
        let o = R::from_f64(self.origin[axis]);
        ((R::from_f32(v) - o) * R::from_f64(self.inv_cell)).floor_i64()
    }

    /// Cell index (x fastest) of a valid position, coordinates computed in `R` and clamped to
    /// the grid. The fast path uses `R = f64`.
    #[inline]
    pub fn cell_of<R: Real>(&self, p: [f32; 3]) -> u32 {
        let c = |a: usize| self.coord::<R>(a, p[a]).clamp(0, self.dims[a] as i64 - 1) as u32;
        (c(2) * self.dims[1] + c(1)) * self.dims[0] + c(0)
    }
}

/// The smallest spacing from `s0` up at which a box of `extent` needs at most `max` cells
/// (`max` ≥ (1 + `extra`)³), counting ⌊e/s⌋ + `extra` per axis: the grids' growth fallback.
pub(crate) fn fit_spacing(extent: [f64; 3], s0: f64, extra: f64, max: f64) -> f64 {
    let count = |s: f64| extent.iter().map(|e| libm::floor(e / s) + extra).product::<f64>();
    let mut s = s0;
    let mut tries = 0;
    while count(s) > max {
        tries += 1;
        s *= libm::cbrt(count(s) / max).max(CELL_MARGIN);
        if tries > 64 {
            // Cannot happen for finite extents; one cell holds everything.
            s = extent.iter().fold(s0, |m, &e| m.max(2.0 * e));
        }
    }
    s
}

/// Whether a water particle takes part (see the module docs).
#[inline]
pub fn valid_particle(p: [f32; 3], v: [f32; 3]) -> bool {
    p.iter().all(|c| c.is_finite()) && v.iter().all(|c| c.abs() <= MAX_SPEED)
}

/// What [`NeighborGrid::build`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GridStats {
    /// Water particles given.
    pub input: usize,
    /// Particles sorted into the grid.
    pub inserted: usize,
    /// Left out: a non-finite position or velocity, or |v| > [`MAX_SPEED`].
    pub invalid: usize,
    /// Cells per axis.
    pub dims: [u32; 3],
    /// Cell size s.
    pub cell_size: f64,
    /// The fallback of the module docs ran: s > h_k·[`CELL_MARGIN`] to fit `max_cells`.
    pub grown: bool,
    /// Most particles in one cell.
    pub max_per_cell: u32,
    /// Σ over cells of (particles in the cell)²: 27·this/inserted estimates the candidates a
    /// query at a water particle visits ([`GridStats::mean_candidates`]).
    pub sum_sq_per_cell: u64,
}

impl GridStats {
    /// The mean number of candidates a query at a water particle visits, estimated as
    /// 27·Σ n_c²/Σ n_c (≈ 213 for water of spacing 2r and h_k = 4r; 0 for an empty grid).
    pub fn mean_candidates(&self) -> f64 {
        if self.inserted == 0 {
            0.0
        } else {
            27.0 * self.sum_sq_per_cell as f64 / self.inserted as f64
        }
    }
}

/// The sorted water particles (borrowed from [`NeighborBuffers`]).
#[derive(Clone, Copy, Debug)]
pub struct NeighborGrid<'a> {
    /// The parameters it was built with.
    pub params: NeighborParams,
    /// Where the cells are.
    pub geometry: GridGeometry,
    /// Offsets: the particles of cell c are sorted entries `cell_start[c]..cell_start[c+1]`.
    pub cell_start: &'a [u32],
    /// Original index of each sorted particle.
    pub order: &'a [u32],
    /// Cell of each input particle, `u32::MAX` when invalid.
    pub cell_of: &'a [u32],
    /// Sorted copies x y z vx vy vz (`inserted` entries, then [`PAD`] padding).
    pub sorted: [&'a [f32]; 6],
    /// |ω_j| of each sorted particle, once [`NeighborGrid::with_water_vorticity`] gave it
    /// (η needs it).
    pub water_vorticity: Option<&'a [f32]>,
}

impl<'a> NeighborGrid<'a> {
    /// Sorts the valid particles of `water` into cells (fast path). Errors on invalid
    /// parameters, mismatched columns or buffers too small for `water` and `max_cells`.
    pub fn build(
        params: &NeighborParams,
        water: &WaterView,
        bufs: NeighborBuffers<'a>,
    ) -> Result<(Self, GridStats)> {
        params.validate()?;
        water.check()?;
        let n = water.len();
        if n >= u32::MAX as usize {
            return Err(Error::TooManyParticles { count: n, capacity: u32::MAX as usize - 1 });
        }
        let need = GridLayout::new(n, params.max_cells);
        let small = |buffer, needed, got| Err(Error::BufferTooSmall { buffer, needed, got });
        if bufs.cell_start.len() < need.cell_starts() {
            return small("cell_start", need.cell_starts(), bufs.cell_start.len());
        }
        if bufs.order.len() < n {
            return small("order", n, bufs.order.len());
        }
        if bufs.cell_of.len() < n {
            return small("cell_of", n, bufs.cell_of.len());
        }
        if let Some(s) = bufs.sorted.iter().find(|s| s.len() < need.sorted_len()) {
            return small("sorted", need.sorted_len(), s.len());
        }
        let bounds = bounds_lanes(water);
        let geometry = GridGeometry::for_bounds(params, bounds);
        let cells = geometry.cells();
        let NeighborBuffers { cell_start, order, cell_of, sorted } = bufs;
        let cell_start = &mut cell_start[..cells + 1];
        cell_start.fill(0);
        let mut invalid = 0;
        for (i, cell) in cell_of[..n].iter_mut().enumerate() {
            let p = [water.x[i], water.y[i], water.z[i]];
            if valid_particle(p, [water.vx[i], water.vy[i], water.vz[i]]) {
                *cell = geometry.cell_of::<f64>(p);
                cell_start[*cell as usize + 1] += 1;
            } else {
                *cell = u32::MAX;
                invalid += 1;
            }
        }
        // Exclusive prefix sum into cell_start[c] = first sorted index of cell c.
        let mut run = 0u32;
        let (mut max_per_cell, mut sum_sq_per_cell) = (0, 0u64);
        for c in 0..cells {
            let k = cell_start[c + 1];
            max_per_cell = max_per_cell.max(k);
            sum_sq_per_cell += k as u64 * k as u64;
            cell_start[c] = run;
            run += k;
        }
        let inserted = run as usize;
        let [sx, sy, sz, svx, svy, svz] = sorted;
        let cols = [water.x, water.y, water.z, water.vx, water.vy, water.vz];
        for i in 0..n {
            let c = cell_of[i];
            if c == u32::MAX {
                continue;
            }
            let at = cell_start[c as usize] as usize;
            cell_start[c as usize] += 1;
            order[at] = i as u32;
            sx[at] = cols[0][i];
            sy[at] = cols[1][i];
            sz[at] = cols[2][i];
            svx[at] = cols[3][i];
            svy[at] = cols[4][i];
            svz[at] = cols[5][i];
        }
        // cell_start[c] now holds the end of cell c: shift right by one.
        for c in (1..=cells).rev() {
            cell_start[c] = cell_start[c - 1];
        }
        cell_start[0] = 0;
        let m = inserted;
        for (k, s) in [&mut *sx, &mut *sy, &mut *sz].into_iter().enumerate() {
            // Padding: far from everything (NaN fails the distance test), velocities 0.
            s[m..m + PAD].fill(if k < 3 { f32::NAN } else { 0.0 });
        }
        for s in [&mut *svx, &mut *svy, &mut *svz] {
            s[m..m + PAD].fill(0.0);
        }
        let stats = GridStats {
            input: n,
            inserted,
            invalid,
            dims: geometry.dims,
            cell_size: geometry.cell,
            grown: geometry.cell > params.support() as f64 * CELL_MARGIN,
            max_per_cell,
            sum_sq_per_cell,
        };
        let grid = Self {
            params: *params,
            geometry,
            cell_start,
            order: &order[..m],
            cell_of: &cell_of[..n],
            sorted: [sx, sy, sz, svx, svy, svz].map(|s| &s[..m + PAD]),
            water_vorticity: None,
        };
        Ok((grid, stats))
    }

    /// Particles in the grid.
    pub fn len(&self) -> usize {
        self.order.len()
    }

    /// Whether no particle is in the grid.
    pub fn is_empty(&self) -> bool {
        self.order.is_empty()
    }

    /// The sorted-index ranges of the (up to 9) x-rows of cells (x−1..=x+1) around the cell
    /// of `p`, clipped to the grid; empty ranges are left out. Every particle within h_k of
    /// `p` is in one of them (and no range repeats a particle).
    pub fn rows_around(&self, p: [f32; 3]) -> ([Range<usize>; 9], usize) {
        let mut rows: [Range<usize>; 9] = Default::default();
        let mut k = 0;
        if !p.iter().all(|c| c.is_finite()) || self.is_empty() {
            return (rows, 0);
        }
        let g = &self.geometry;
        let span = |a: usize| {
            let c = g.coord::<f64>(a, p[a]);
            let lo = c.saturating_sub(1).max(0);
            let hi = c.saturating_add(1).min(g.dims[a] as i64 - 1);
            (lo, hi)
        };
        let ((x0, x1), (y0, y1), (z0, z1)) = (span(0), span(1), span(2));
        if x0 > x1 {
            return (rows, 0);
        }
        let (nx, ny) = (g.dims[0] as usize, g.dims[1] as usize);
        for cz in z0..=z1 {
            for cy in y0..=y1 {
                let base = (cz as usize * ny + cy as usize) * nx;
                let a = self.cell_start[base + x0 as usize] as usize;
                let b = self.cell_start[base + x1 as usize + 1] as usize;
                if a < b {
                    rows[k] = a..b;
                    k += 1;
                }
            }
        }
        (rows, k)
    }

    /// Samples the water at every query point `points` (x, y, z columns of equal length, e.g.
    /// a [`crate::FoamView`]'s positions) into `out` (fast path; see the module docs). The
    /// optional outputs are computed iff they are given; η needs the grid's
    /// [`NeighborGrid::water_vorticity`] column (an error otherwise). Chunk the points (and
    /// the outputs alike) to split the work between threads.
    pub fn sample(&self, points: [&[f32]; 3], out: &mut SamplesMut) -> Result<SampleStats> {
        let n = points[0].len();
        out.check(points)?;
        if out.eta.is_some() && self.water_vorticity.is_none() {
            return Err(Error::InvalidParam {
                name: "SamplesMut::eta",
                value: 0.0,
                expected: "a grid given its water vorticity (NeighborGrid::with_water_vorticity)",
            });
        }
        let k = Finish::new(&self.params);
        let mut stats = SampleStats { queries: n, ..SampleStats::default() };
        let (vort, ang, eta) = (out.vorticity.is_some(), out.angular.is_some(), out.eta.is_some());
        match (vort, ang, eta) {
            (false, false, false) => {
                self.sample_all::<false, false, false>(&k, points, out, &mut stats)
            }
            (true, false, false) => {
                self.sample_all::<true, false, false>(&k, points, out, &mut stats)
            }
            (false, true, false) => {
                self.sample_all::<false, true, false>(&k, points, out, &mut stats)
            }
            (true, true, false) => {
                self.sample_all::<true, true, false>(&k, points, out, &mut stats)
            }
            (false, false, true) => {
                self.sample_all::<false, false, true>(&k, points, out, &mut stats)
            }
            (true, false, true) => {
                self.sample_all::<true, false, true>(&k, points, out, &mut stats)
            }
            (false, true, true) => {
                self.sample_all::<false, true, true>(&k, points, out, &mut stats)
            }
            (true, true, true) => self.sample_all::<true, true, true>(&k, points, out, &mut stats),
        }
        Ok(stats)
    }

    fn sample_all<const VORT: bool, const ANG: bool, const ETA: bool>(
        &self,
        k: &Finish,
        points: [&[f32]; 3],
        out: &mut SamplesMut,
        stats: &mut SampleStats,
    ) {
        let [px, py, pz] = points;
        for (i, ((&x, &y), &z)) in px.iter().zip(py).zip(pz).enumerate() {
            let p = [x, y, z];
            let s = self.sample_point::<Wide, VORT, ANG, ETA>(k, p, stats);
            out.write(i, &s);
        }
    }

    /// |ω_j| (METHOD §9a, the vorticity of [`Self::sample`] at the particle's own position, in
    /// f64 then rounded) of the sorted water particles `start..start + out.len()`, into `out`:
    /// the column [`Self::with_water_vorticity`] takes, computed in chunks of sorted indices
    /// to split the work between threads. With `near` (a cell bitset from
    /// [`Self::cells_near`]) only the particles of marked cells are computed and the others get
    /// 0: no query point of that bitset can reach them. The stats count the computed ones.
    /// Errors when the range runs past the particles or `near` is shorter than
    /// [`Self::cell_words`].
    pub fn water_vorticity(
        &self,
        start: usize,
        out: &mut [f32],
        near: Option<&[u32]>,
    ) -> Result<SampleStats> {
        let end = start.checked_add(out.len()).filter(|&e| e <= self.len());
        if end.is_none() {
            return Err(Error::LengthMismatch {
                column: "water_vorticity",
                expected: self.len().saturating_sub(start),
                got: out.len(),
            });
        }
        if let Some(near) = near
            && near.len() < self.cell_words()
        {
            let got = near.len();
            return Err(Error::BufferTooSmall {
                buffer: "near cells",
                needed: self.cell_words(),
                got,
            });
        }
        let k = Finish::new(&self.params);
        let mut stats = SampleStats::default();
        let [sx, sy, sz, ..] = self.sorted;
        for (o, j) in out.iter_mut().zip(start..) {
            let wanted = near.is_none_or(|near| {
                let c = self.cell_of[self.order[j] as usize] as usize;
                near[c / 32] >> (c % 32) & 1 == 1
            });
            *o = if wanted {
                let p = [sx[j], sy[j], sz[j]];
                stats.queries += 1;
                magnitude(
                    self.sample_point::<Wide, true, false, false>(&k, p, &mut stats).vorticity,
                ) as f32
            } else {
                0.0
            };
        }
        Ok(stats)
    }

    /// `u32` words of a bitset over this grid's cells (one bit per cell).
    pub fn cell_words(&self) -> usize {
        self.geometry.cells().div_ceil(32)
    }

    /// Marks in `near` every cell that holds a particle within h_k of one of `points`, or
    /// may: the cells within one cell (per axis) of each point's cell, the same 27 cells a
    /// query there visits ([`Self::rows_around`]). `seen` is scratch. Both take
    /// [`Self::cell_words`] words. Non-finite points and points more than a cell outside the
    /// grid mark nothing. Returns how many cells are marked.
    pub fn cells_near(
        &self,
        points: [&[f32]; 3],
        seen: &mut [u32],
        near: &mut [u32],
    ) -> Result<usize> {
        let words = self.cell_words();
        if seen.len() < words || near.len() < words {
            let got = seen.len().min(near.len());
            return Err(Error::BufferTooSmall { buffer: "near cells", needed: words, got });
        }
        let n = points[0].len();
        if points[1].len() != n || points[2].len() != n {
            let got = points[1].len().min(points[2].len());
            return Err(Error::LengthMismatch { column: "points", expected: n, got });
        }
        let (seen, near) = (&mut seen[..words], &mut near[..words]);
        seen.fill(0);
        near.fill(0);
        let g = &self.geometry;
        let dims = g.dims.map(|d| d as i64);
        let [px, py, pz] = points;
        for ((&x, &y), &z) in px.iter().zip(py).zip(pz) {
            let p = [x, y, z];
            if !p.iter().all(|c| c.is_finite()) {
                continue;
            }
            let c = [0, 1, 2].map(|a| g.coord::<f64>(a, p[a]));
            if (0..3).any(|a| c[a] < -1 || c[a] > dims[a]) {
                continue;
            }
            // A point one cell outside reaches the edge cells; clamping it there marks a
            // superset of them.
            let c = [0, 1, 2].map(|a| c[a].clamp(0, dims[a] - 1) as usize);
            let cell = (c[2] * g.dims[1] as usize + c[1]) * g.dims[0] as usize + c[0];
            seen[cell / 32] |= 1 << (cell % 32);
        }
        let (nx, ny) = (g.dims[0] as usize, g.dims[1] as usize);
        let span = |c: usize, d: i64| c.saturating_sub(1)..=(c + 1).min(d as usize - 1);
        for (w, &word) in seen.iter().enumerate() {
            let mut bits = word;
            while bits != 0 {
                let cell = w * 32 + bits.trailing_zeros() as usize;
                bits &= bits - 1;
                let (cx, cy, cz) = (cell % nx, cell / nx % ny, cell / (nx * ny));
                for z in span(cz, dims[2]) {
                    for y in span(cy, dims[1]) {
                        for x in span(cx, dims[0]) {
                            let m = (z * ny + y) * nx + x;
                            near[m / 32] |= 1 << (m % 32);
                        }
                    }
                }
            }
        }
        Ok(near.iter().map(|w| w.count_ones() as usize).sum())
    }

    /// This grid with the |ω_j| column of [`Self::water_vorticity`] (≥ [`Self::len`] +
    /// [`PAD`] entries, finite; the padding is read under a mask and may hold any finite
    /// value), so [`Self::sample`] can give η.
    pub fn with_water_vorticity(mut self, omega: &'a [f32]) -> Result<Self> {
        let need = self.len() + PAD;
        if omega.len() < need {
            return Err(Error::BufferTooSmall {
                buffer: "water vorticity",
                needed: need,
                got: omega.len(),
            });
        }
        if let Some(j) = omega[..need].iter().position(|v| !v.is_finite()) {
            return Err(Error::InvalidParam {
                name: "water vorticity entry",
                value: j as f64,
                expected: "finite",
            });
        }
        self.water_vorticity = Some(&omega[..need]);
        Ok(self)
    }

    /// The stable order of the query points `points` by the grid cell each falls in
    /// ([`GridGeometry::cell_of`], clamped to the grid), so that sampling them in that order
    /// walks the sorted water particles nearly in sequence (points sorted by cell sample
    /// ≈ 2.5× faster than points in random order, see "Fast path" above). `order` (n
    /// entries) receives the permutation: entry i is the index of the i-th point in cell
    /// order. `keys` (n) and `tmp` (2·n) are scratch. Returns false, leaving `order`
    /// unwritten, when the points already are in cell order. An LSD radix sort of 11-bit digits: ⌈log₂(cells)/11⌉ ≤ 3 passes over the
    /// keys and no comparison, so its cost is a few memory passes whatever the order.
    pub fn cell_order(
        &self,
        points: [&[f32]; 3],
        keys: &mut [u32],
        order: &mut [u32],
        tmp: &mut [u32],
    ) -> Result<bool> {
        let n = points[0].len();
        let check = |column, got: usize, expected| match got >= expected {
            true => Ok(()),
            false => Err(Error::BufferTooSmall { buffer: column, needed: expected, got }),
        };
        if points[1].len() != n || points[2].len() != n {
            let got = points[1].len().min(points[2].len());
            return Err(Error::LengthMismatch { column: "points", expected: n, got });
        }
        check("cell_order keys", keys.len(), n)?;
        check("cell_order order", order.len(), n)?;
        check("cell_order tmp", tmp.len(), 2 * n)?;
        let g = &self.geometry;
        let mut sorted = true;
        let mut last = 0;
        for (i, key) in keys[..n].iter_mut().enumerate() {
            *key = g.cell_of::<f64>([points[0][i], points[1][i], points[2][i]]);
            sorted &= *key >= last;
            last = *key;
        }
        if sorted {
            return Ok(false);
        }
        let order = &mut order[..n];
        for (i, o) in order.iter_mut().enumerate() {
            *o = i as u32;
        }
        let (tmp_keys, tmp_order) = tmp[..2 * n].split_at_mut(n);
        let bits = u32::BITS - (g.cells().max(2) as u32 - 1).leading_zeros();
        crate::sort::sort_pairs(bits, &mut keys[..n], order, tmp_keys, tmp_order);
        Ok(true)
    }

    #[inline(always)]
    fn sample_point<L: Lane, const VORT: bool, const ANG: bool, const ETA: bool>(
        &self,
        k: &Finish,
        p: [f32; 3],
        stats: &mut SampleStats,
    ) -> WaterSample {
        let (rows, nrows) = self.rows_around(p);
        let mut acc = Sums::<L>::zero();
        let (qx, qy, qz) = (L::splat(p[0]), L::splat(p[1]), L::splat(p[2]));
        let h2 = L::splat(k.h * k.h);
        let inv_h = L::splat(1.0 / k.h);
        let inv_h2 = L::splat(1.0 / (k.h * k.h));
        let [sx, sy, sz, svx, svy, svz] = self.sorted;
        let omega = self.water_vorticity.unwrap_or(sx);
        for r in &rows[..nrows] {
            stats.candidates += r.len();
            let mut s = r.start;
            while s < r.end {
                let dx = L::load(&sx[s..]) - qx;
                let dy = L::load(&sy[s..]) - qy;
                let dz = L::load(&sz[s..]) - qz;
                let r2 = dx * dx + dy * dy + dz * dz;
                let m = r2.lt(h2) & L::ramp(0.0).lt(L::splat((r.end - s) as f32));
                if L::bits(m) != 0 {
                    let v = [L::load(&svx[s..]), L::load(&svy[s..]), L::load(&svz[s..])];
                    let om = if ETA { L::load(&omega[s..]) } else { L::splat(0.0) };
                    acc.add::<VORT, ANG, ETA>(m, [dx, dy, dz], r2, v, om, inv_h, inv_h2);
                }
                s += L::WIDTH;
            }
        }
        let sums = acc.reduce::<VORT, ANG, ETA>();
        stats.neighbors += sums[N] as usize;
        let s = k.finish::<VORT, ANG, ETA>(&sums);
        if s.weight == 0.0 {
            stats.empty += 1;
        }
        s
    }
}

/// Per-query results of the batch sampler.
#[derive(Debug)]
pub struct SamplesMut<'a> {
    /// v_w(x), METHOD §8 (0 on fallback).
    pub vel: [&'a mut [f32]; 3],
    /// Neighbours within h_k (spray test, METHOD §7).
    pub count: &'a mut [u32],
    /// Σ ŵ; 0 flags the fallback.
    pub weight: &'a mut [f32],
    /// ω (METHOD §9a), computed iff given.
    pub vorticity: Option<[&'a mut [f32]; 3]>,
    /// η = ∇|ω| (METHOD §9a), computed iff given (the grid needs its water vorticity).
    pub eta: Option<[&'a mut [f32]; 3]>,
    /// ω_L and x̄ − x (METHOD §13), computed iff given.
    pub angular: Option<AngularMut<'a>>,
}

/// The angular-momentum outputs.
#[derive(Debug)]
pub struct AngularMut<'a> {
    /// ω_L = (I + ε)⁻¹ L.
    pub omega: [&'a mut [f32]; 3],
    /// x̄ − x.
    pub centre_offset: [&'a mut [f32]; 3],
}

impl SamplesMut<'_> {
    /// Errors with [`Error::LengthMismatch`] unless every point column and every output column
    /// given has the length of `points[0]`.
    pub(crate) fn check(&self, points: [&[f32]; 3]) -> Result<()> {
        let n = points[0].len();
        let check = |column, got: usize| match got == n {
            true => Ok(()),
            false => Err(Error::LengthMismatch { column, expected: n, got }),
        };
        check("points.y", points[1].len())?;
        check("points.z", points[2].len())?;
        for (c, name) in self.vel.iter().zip(["vel.x", "vel.y", "vel.z"]) {
            check(name, c.len())?;
        }
        check("count", self.count.len())?;
        check("weight", self.weight.len())?;
        for c in self.vorticity.iter().flatten() {
            check("vorticity", c.len())?;
        }
        for c in self.eta.iter().flatten() {
            check("eta", c.len())?;
        }
        if let Some(a) = &self.angular {
            for c in a.omega.iter().chain(&a.centre_offset) {
                check("angular", c.len())?;
            }
        }
        Ok(())
    }

    #[inline]
    pub(crate) fn write(&mut self, i: usize, s: &WaterSample) {
        for a in 0..3 {
            self.vel[a][i] = s.vel[a];
        }
        self.count[i] = s.count;
        self.weight[i] = s.weight;
        if let Some(w) = &mut self.vorticity {
            for (c, v) in w.iter_mut().zip(s.vorticity) {
                c[i] = v;
            }
        }
        if let Some(e) = &mut self.eta {
            for (c, v) in e.iter_mut().zip(s.eta) {
                c[i] = v;
            }
        }
        if let Some(g) = &mut self.angular {
            for (c, v) in g.omega.iter_mut().zip(s.omega_l) {
                c[i] = v;
            }
            for (c, v) in g.centre_offset.iter_mut().zip(s.centre_offset) {
                c[i] = v;
            }
        }
    }
}

/// What [`NeighborGrid::sample`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SampleStats {
    /// Query points.
    pub queries: usize,
    /// Points that got the fallback (no neighbour, or a non-finite point).
    pub empty: usize,
    /// (point, particle) pairs in the visited cells.
    pub candidates: usize,
    /// Pairs within h_k.
    pub neighbors: usize,
}

impl SampleStats {
    /// Sums the counts of disjoint query ranges.
    pub fn merge(self, o: Self) -> Self {
        Self {
            queries: self.queries + o.queries,
            empty: self.empty + o.empty,
            candidates: self.candidates + o.candidates,
            neighbors: self.neighbors + o.neighbors,
        }
    }
}

/// Everything the sampler computes at one point (fields not asked for are 0).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WaterSample {
    /// v_w(x).
    pub vel: [f32; 3],
    /// Neighbours within h_k.
    pub count: u32,
    /// Σ ŵ (0: fallback).
    pub weight: f32,
    /// ω.
    pub vorticity: [f32; 3],
    /// η = ∇|ω|.
    pub eta: [f32; 3],
    /// ω_L.
    pub omega_l: [f32; 3],
    /// x̄ − x.
    pub centre_offset: [f32; 3],
}

/// |ω| in f64 of an f32 vorticity.
#[inline]
fn magnitude(w: [f32; 3]) -> f64 {
    let w = w.map(|c| c as f64);
    crate::real::sqrt_f64(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
}

/// ŵ(q) of the module docs for 0 ≤ q < 1, in any precision (the reference uses it too).
#[inline]
pub fn kernel_shape<R: Real>(q: R) -> R {
    let (one, two, six) = (R::ONE, R::from_f32(2.0), R::from_f32(6.0));
    if q <= R::from_f32(0.5) {
        six * q * q * (q - one) + one
    } else if q < one {
        let a = one - q;
        two * a * a * a
    } else {
        R::ZERO
    }
}

/// dŵ/dq of [`kernel_shape`].
#[inline]
pub fn kernel_shape_derivative<R: Real>(q: R) -> R {
    let (one, two, three, six) = (R::ONE, R::from_f32(2.0), R::from_f32(3.0), R::from_f32(6.0));
    if q <= R::from_f32(0.5) {
        six * q * (three * q - two)
    } else if q < one {
        let a = one - q;
        -(six * a * a)
    } else {
        R::ZERO
    }
}

/// Solves (I + e·1)·ω = l for the symmetric I = [xx, yy, zz, xy, xz, yz] by the adjugate;
/// returns 0 when the determinant is not positive and finite.
pub(crate) fn solve_sym3<R: Real>(i: [R; 6], e: R, l: [R; 3]) -> [R; 3] {
    let [a, b, c, d, f, g] = i;
    let (a, b, c) = (a + e, b + e, c + e);
    // [[a d f] [d b g] [f g c]]
    let c00 = b * c - g * g;
    let c01 = f * g - d * c;
    let c02 = d * g - b * f;
    let c11 = a * c - f * f;
    let c12 = d * f - a * g;
    let c22 = a * b - d * d;
    let det = a * c00 + d * c01 + f * c02;
    if !(det > R::ZERO && det.is_finite()) {
        return [R::ZERO; 3];
    }
    [
        (c00 * l[0] + c01 * l[1] + c02 * l[2]) / det,
        (c01 * l[0] + c11 * l[1] + c12 * l[2]) / det,
        (c02 * l[0] + c12 * l[1] + c22 * l[2]) / det,
    ]
}

pub(crate) fn bounds_lanes(water: &WaterView) -> Option<([f32; 3], [f32; 3])> {
    let n = water.len();
    let mut lo = [<Wide as Lane>::splat(f32::INFINITY); 3];
    let mut hi = [<Wide as Lane>::splat(f32::NEG_INFINITY); 3];
    let mut i = 0;
    while i + <Wide as Lane>::WIDTH <= n {
        bounds_step::<Wide>(water, i, &mut lo, &mut hi);
        i += <Wide as Lane>::WIDTH;
    }
    let mut lo1 = [f32::INFINITY; 3];
    let mut hi1 = [f32::NEG_INFINITY; 3];
    while i < n {
        bounds_step::<f32>(water, i, &mut lo1, &mut hi1);
        i += 1;
    }
    for a in 0..3 {
        for k in 0..<Wide as Lane>::WIDTH {
            lo1[a] = lo1[a].min(lo[a].lane(k));
            hi1[a] = hi1[a].max(hi[a].lane(k));
        }
    }
    (lo1[0] <= hi1[0]).then_some((lo1, hi1))
}

/// [`valid_particle`] of the particles `i..i + L::WIDTH`, and their positions.
#[inline(always)]
pub(crate) fn valid_lanes<L: Lane>(water: &WaterView, i: usize) -> (L::Mask, [L; 3]) {
    let p = [L::load(&water.x[i..]), L::load(&water.y[i..]), L::load(&water.z[i..])];
    let v = [L::load(&water.vx[i..]), L::load(&water.vy[i..]), L::load(&water.vz[i..])];
    let (vmax, vmin) = (L::splat(MAX_SPEED), L::splat(-MAX_SPEED));
    let mut ok = p[0].finite() & p[1].finite() & p[2].finite();
    // NaN fails both comparisons, as it fails `|c| ≤ MAX_SPEED`.
    for c in v {
        ok = ok & c.le(vmax) & c.ge(vmin);
    }
    (ok, p)
}

#[inline(always)]
fn bounds_step<L: Lane>(water: &WaterView, i: usize, lo: &mut [L; 3], hi: &mut [L; 3]) {
    let (ok, p) = valid_lanes::<L>(water, i);
    for a in 0..3 {
        lo[a] = L::select(ok & p[a].lt(lo[a]), p[a], lo[a]);
        hi[a] = L::select(ok & p[a].gt(hi[a]), p[a], hi[a]);
    }
}

// Indices of the reduced sums.
const N: usize = 0;
const S: usize = 1;
const V: usize = 2; // 3
const G: usize = 5; // Σ g d, 3
const A: usize = 8; // Σ g d × v, 3
const X: usize = 11; // Σ ŵ d, 3
const M: usize = 14; // Σ ŵ d dᵀ: xx yy zz xy xz yz
const C: usize = 20; // Σ ŵ d × v, 3
const E: usize = 23; // Σ g d |ω_j|, 3
const SUMS: usize = 26;

struct Sums<L> {
    s: [L; SUMS],
}

impl<L: Lane> Sums<L> {
    #[inline(always)]
    fn zero() -> Self {
        Self { s: [L::splat(0.0); SUMS] }
    }

    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn add<const VORT: bool, const ANG: bool, const ETA: bool>(
        &mut self,
        m: L::Mask,
        d: [L; 3],
        r2: L,
        v: [L; 3],
        omega: L,
        inv_h: L,
        inv_h2: L,
    ) {
        let zero = L::splat(0.0);
        let one = L::splat(1.0);
        let d = d.map(|c| L::select(m, c, zero));
        let r2 = L::select(m, r2, zero);
        let q = r2.sqrt() * inv_h;
        let inner = q.le(L::splat(0.5));
        let omq = one - q;
        let six = L::splat(6.0);
        let w = L::select(inner, six * q * q * (q - one) + one, L::splat(2.0) * omq * omq * omq);
        let w = L::select(m, w, zero);
        let s = &mut self.s;
        s[N] = s[N] + L::select(m, one, zero);
        s[S] = s[S] + w;
        for a in 0..3 {
            s[V + a] = s[V + a] + w * v[a];
        }
        let cross = |d: [L; 3]| {
            [d[1] * v[2] - d[2] * v[1], d[2] * v[0] - d[0] * v[2], d[0] * v[1] - d[1] * v[0]]
        };
        if VORT || ETA {
            // g = (dŵ/dq)/(q·h²): ∇ₓŵ = −g·d. Inner branch has no division (finite at q = 0).
            let g_in = six * (L::splat(3.0) * q - L::splat(2.0));
            let g_out = L::splat(0.0) - six * omq * omq / q;
            let g = L::select(m, L::select(inner, g_in, g_out) * inv_h2, zero);
            let gd = d.map(|c| g * c);
            let x = cross(gd);
            for a in 0..3 {
                s[G + a] = s[G + a] + gd[a];
                s[A + a] = s[A + a] + x[a];
            }
            if ETA {
                // Masked, so the padding past a range never enters, whatever it holds.
                let om = L::select(m, omega, zero);
                for a in 0..3 {
                    s[E + a] = s[E + a] + gd[a] * om;
                }
            }
        }
        if ANG {
            let wd = d.map(|c| w * c);
            let x = cross(wd);
            for a in 0..3 {
                s[X + a] = s[X + a] + wd[a];
                s[C + a] = s[C + a] + x[a];
            }
            s[M] = s[M] + wd[0] * d[0];
            s[M + 1] = s[M + 1] + wd[1] * d[1];
            s[M + 2] = s[M + 2] + wd[2] * d[2];
            s[M + 3] = s[M + 3] + wd[0] * d[1];
            s[M + 4] = s[M + 4] + wd[0] * d[2];
            s[M + 5] = s[M + 5] + wd[1] * d[2];
        }
    }

    /// Horizontal sums of the lanes (only of the sums in use; the rest stay 0).
    #[inline(always)]
    fn reduce<const VORT: bool, const ANG: bool, const ETA: bool>(&self) -> [f32; SUMS] {
        let mut out = [0.0; SUMS];
        for (k, (o, l)) in out.iter_mut().zip(&self.s).enumerate() {
            let used = k < G
                || ((VORT || ETA) && k < X)
                || (ANG && (X..E).contains(&k))
                || (ETA && k >= E);
            if used {
                for lane in 0..L::WIDTH {
                    *o += l.lane(lane);
                }
            }
        }
        out
    }
}

/// Per-batch constants of the finalisation.
struct Finish {
    h: f32,
    kappa: f64,
    eps: f64,
}

impl Finish {
    fn new(p: &NeighborParams) -> Self {
        let h = p.support();
        Self { h, kappa: p.kappa(), eps: p.angular_regularisation as f64 * (h as f64 * h as f64) }
    }

    #[inline]
    fn finish<const VORT: bool, const ANG: bool, const ETA: bool>(
        &self,
        s: &[f32; SUMS],
    ) -> WaterSample {
        let mut out = WaterSample { count: s[N] as u32, ..WaterSample::default() };
        if !(s[S] > 0.0) {
            return out;
        }
        let w = s[S] as f64;
        let v = [0, 1, 2].map(|a| s[V + a] as f64 / w);
        out.weight = s[S];
        out.vel = v.map(|c| c as f32);
        let cross = |a: [f64; 3], b: [f64; 3]| {
            [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
        };
        let get = |k: usize| [s[k] as f64, s[k + 1] as f64, s[k + 2] as f64];
        if VORT || ETA {
            // ω = Σ V ∇W × (v_j − v) = −κ (Σ g d × v_j − (Σ g d) × v).
            let g = get(G);
            let gv = cross(g, v);
            let a = get(A);
            let omega = [0, 1, 2].map(|k| -self.kappa * (a[k] - gv[k]));
            if VORT {
                out.vorticity = omega.map(|c| c as f32);
            }
            if ETA {
                // η = Σ V (|ω_j| − |ω|) ∇ₓW = −κ (Σ g d |ω_j| − |ω|·Σ g d).
                let mag = crate::real::sqrt_f64(
                    omega[0] * omega[0] + omega[1] * omega[1] + omega[2] * omega[2],
                );
                let e = get(E);
                out.eta = [0, 1, 2].map(|k| (-self.kappa * (e[k] - mag * g[k])) as f32);
            }
        }
        if ANG {
            let xb = get(X).map(|c| c / w);
            let c = get(C).map(|c| c / w);
            let xv = cross(xb, v);
            let l = [0, 1, 2].map(|k| c[k] - xv[k]);
            let m = [0, 1, 2, 3, 4, 5].map(|k| s[M + k] as f64 / w);
            let cov = [
                m[0] - xb[0] * xb[0],
                m[1] - xb[1] * xb[1],
                m[2] - xb[2] * xb[2],
                m[3] - xb[0] * xb[1],
                m[4] - xb[0] * xb[2],
                m[5] - xb[1] * xb[2],
            ];
            let tr = cov[0] + cov[1] + cov[2];
            let inertia = [tr - cov[0], tr - cov[1], tr - cov[2], -cov[3], -cov[4], -cov[5]];
            out.omega_l = solve_sym3(inertia, self.eps, l).map(|c| c as f32);
            out.centre_offset = xb.map(|c| c as f32);
        }
        out
    }
}
