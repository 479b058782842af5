//! The grid sampler of the water: METHOD §8's velocity, §7's neighbour count and §9a's ω and
//! η = ∇|ω| at the foam, from a node grid the water is splatted onto once per frame, instead of
//! one SPH neighbourhood query per foam particle ([`crate::neighbors`],
//! [`crate::WaterSampler::Particles`], which this sampler is measured against).
//! Chosen by [`crate::WaterSampler::Grid`], the default.
//!
//! *Decision* (METHOD §8 says SPH per foam particle): a query there visits ≈ 213 candidates for
//! ≈ 33 neighbours, ≈ 330–500 ns per foam particle per thread, which puts 10⁶ foam particles at
//! 0.3 s on two cores. Here the cost is 27 node writes per water particle and 8 node reads per
//! foam particle (≈ 31 ns with ω and η, one thread, in cell order), whatever the neighbourhood.
//!
//! ## The grid
//!
//! Nodes x_n = origin + g·(i, j, k) with spacing g = h_k/2 ([`WaterGridParams::spacing`]), over
//! the bounding box of the valid water particles (valid as in [`crate::neighbors`]) with two
//! layers of nodes on every side: origin = lo − 2g, dims = ⌊extent/g⌋ + 6 per axis, numbered
//! x fastest. Every particle writes to nodes 1..=dims−2 of each axis, so layers 0 and dims−1
//! stay empty, every node with mass has its six neighbours inside the grid, and a query outside
//! nodes 0..=dims−1 has no mass around it. **Fallback**: when the nodes would exceed
//! [`WaterGridParams::max_nodes`], g grows until they fit and [`WaterGridStats::grown`] says so;
//! the smoothing then widens with g.
//!
//! Each node stores the mass m_n = Σ_p w_np and the momentum M_n = Σ_p w_np v_p, with w_np the
//! quadratic B-spline weight of particle p at node n ([`spline_weights`] per axis over the 3
//! nodes around the particle's nearest node: 27 nodes, weights summing to 1), as
//! `[Mx, My, Mz, m]` (four f32, [`NODE_FLOATS`]). m_n/g³ is the number density at the node.
//! *Decision*: the quadratic spline (rather than trilinear weights over 8 nodes) lets the
//! water reach ≈ h_k beyond its outermost particles, as the particle sampler's kernel does;
//! with trilinear weights a particle sitting on a node reached only g = h_k/2.
//!
//! ## The quantities at a query point x
//!
//! m(x) = Σ_c w_c m_c and M(x) = Σ_c w_c M_c over the 8 corners c of x's cell, with trilinear
//! weights w_c, and their gradients from the gradients of w_c. With κ_g = V/g³ (V =
//! [`WaterGridParams::particle_volume`], as in the particle sampler):
//!
//! - **velocity** v_w(x) = M(x)/m(x): a normalised interpolation whose kernel (the particle's
//!   spline convolved with the query's tent, support ±2.5g per axis, standard deviation 0.65g
//!   = 0.32·h_k against 0.27·h_k for the particle sampler's cubic spline) plays the role of
//!   METHOD §8's W; constant and linear fields are reproduced to rounding in the bulk;
//! - **count** (spray test, §7): the particles a ball of radius h_k around x holds, estimated
//!   from C_n = Σ m over the 3×3×3 nodes around node n (a box of side 3g = 1.5·h_k, nearly the
//!   ball's volume; [`mass_box_x`], [`mass_box_y`], [`mass_box_z`]):
//!   round(C(x)·(4π/3)·(h_k/g)³/27), C(x)
//!   trilinear (33.5 in water of spacing 2r; at a flat free surface the count falls below 6 at
//!   0.79·h_k above the top layer against 0.73·h_k for the particle sampler);
//! - **weight** m(x). **Fallback**: m(x) ≤ [`MIN_MASS`], a non-finite x or x outside the grid
//!   give the empty sample (every output 0) and count in [`SampleStats::empty`];
//! - **vorticity** ω = κ_g·(∇×M − ∇m × v_w), the continuous form of the particle sampler's
//!   Σ_j V ∇W × (v_j − v_w) with Σ_j W v_j ↦ M/g³ (so the same underestimate at the surface);
//! - **η = ∇|ω|** = κ_g·(∇A − |ω(x)|·∇m) with A_n = m_n·|ω_n| the node values of
//!   [`node_vorticity`], ω_n from central differences of M and m at the node: the particle
//!   sampler's Σ_j V (|ω_j| − |ω(x)|) ∇W with Σ_j W |ω_j| ↦ A/g³.
//!
//! METHOD §13's angular momentum needs the particles themselves and is not offered here
//! (`Params::validate` rejects it with this sampler).
//!
//! ## Only the water near the foam
//!
//! A frame samples the grid at the foam only. [`WaterGrid::build_near_with`] (what the
//! pipeline runs while there are at most [`crate::pipeline::NEAR_FOAM_PER_WATER`] foam
//! particles per water particle) marks the bricks of [`BRICK`]³ nodes holding a query
//! point's cell ([`mark_points`]), widens the marks by one brick ([`near_mask`]) and leaves out
//! of the scatter the particles whose base node lies outside ([`WaterGridStats::far`]). The
//! samples at the query points are the whole grid's, bit for bit ([`near_mask`] says why);
//! nodes far from them are not defined. On the built-in scene with 10⁶ water particles half of
//! them are far. The node planes are then cleared only over each brick row's span of the
//! mask dilated once more (every node a scattered particle writes), and C_n and A_n computed
//! only over the spans of the mask ([`brick_spans`], [`Columns`]): the values the samples read
//! lie inside, and they read only cleared nodes.
//!
//! ## Threads
//!
//! The particles are binned by the z-plane of their base node into slabs of [`SLAB_PLANES`]
//! planes (a stable counting sort, [`bin_chunk`]; the pipeline bins up to [`BIN_CHUNKS`]
//! index ranges at once, each with its own slab table). Slab s writes planes
//! s·P..=(s+1)·P + 1 only, so the even slabs can be scattered at once, and then the odd ones
//! ([`WaterBins::scatter`]); every node receives its contributions in the same order (even
//! slab, then odd slab, each in index order) whatever the thread count, so the grid is
//! bit-identical for any split.
//!
//! ## Fast path and tolerance contract
//!
//! The scatter locates a slab's particles eight at a time (base nodes and offsets in f64
//! lanes, the operations of the scalar location) and adds w·[vx, vy, vz, 1] to the first two
//! nodes of each row of three as one full-width lane vector (`wide::f32x8`) and to the third
//! as a half-width one (`wide::f32x4`). The sampler takes eight query points at once, one
//! per lane: it copies their cells' corner values side by side (so the eight points' cache
//! misses overlap), then accumulates each corner with its four weights (value and gradient)
//! in lanes, every lane by the same operations as the scalar tail. Against
//! [`crate::reference::water_grid`] and [`crate::reference::sample_water_grid`] (plain loops in
//! R = f32 or f64):
//!
//! - geometry, bins, and (for R = f32) every node value, C_n and A_n are identical: the same
//!   f64 location and the same f32 operations in the same order;
//! - at a query point, each interpolated sum of the fast path adds the same 8 terms in another
//!   order: |Δ| ≤ 2⁻²¹·Σ_c |w_c·value_c| (and likewise with ∇w_c); so |Δm| ≤ 2⁻²¹·m, the velocity
//!   per component |Δv| ≤ 2⁻¹⁹·u, ω and η ≤ 2⁻¹⁶·κ_g·(G_M + G_m·u) and 2⁻¹⁶·κ_g·(G_A + G_m·|ω|),
//!   with u the largest |M_c|/m_c, G_M, G_m, G_A the sums Σ_c |∇w_c|·|M_c|, |m_c|, |A_c|
//!   (`core/tests/water_grid.rs` checks these bounds against `reference::<f32>`).
//!
//! Accuracy (water on a lattice of spacing 2r, h_k = 4r; `core/tests/water_grid.rs` states the
//! bounds): in the bulk a linear velocity field, the curl of a rigid rotation and η of a linear
//! |ω| come out exact to rounding (the particle sampler: 0.002·‖B‖·h_k, 3.8 %, 5.6 %), and the
//! count within 1.5 % of 33.5 (the particle sampler's count of lattice points swings by 19 %);
//! at a free surface the velocity is within 0.23 % (mean) and 2.1 % (worst) of the speed scale
//! of the particle sampler's.

use crate::error::{Error, Result};
use crate::lane::{Half, Lane, Wide};
use crate::neighbors::{
    SampleStats, SamplesMut, bounds_lanes, fit_spacing, valid_lanes, valid_particle,
};
use crate::params::Params;
use crate::pipeline::{Runner, Serial};
use crate::real::Real;
use crate::sort::{Buckets, counting_sort};
use crate::water::WaterView;
use core::ops::Range;
use wide::{f32x8, f64x4};

/// Node planes per slab of the scatter (see the module docs).
pub const SLAB_PLANES: usize = 4;
/// Nodes per edge of a brick of the near-foam mask ([`near_mask`]).
pub const BRICK: usize = 4;
/// f32 values per node: Mx, My, Mz, m (two nodes fill the eight lanes the sampler transposes).
pub const NODE_FLOATS: usize = 4;
/// Fewest nodes a grid can have (6 per axis: the empty layers, the spline's reach, one cell).
pub const MIN_NODES: usize = 216;
/// Interpolated mass at or below which a query point is empty (the smallest normal f32, so the
/// division by m cannot overflow).
pub const MIN_MASS: f32 = f32::MIN_POSITIVE;

/// Parameters of the grid sampler (METHOD §8, §9a).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WaterGridParams {
    /// h_k = `kernel_support`·r (METHOD §8): the node spacing is h_k/2.
    pub support: f32,
    /// V of the vorticity, as [`crate::Params::particle_volume`].
    pub particle_volume: f32,
    /// Most nodes (≥ [`MIN_NODES`], < 2³²); the spacing grows beyond h_k/2 when the water's box
    /// would need more.
    pub max_nodes: usize,
}

impl WaterGridParams {
    /// The grid-sampler parameters of `params` for at most `max_nodes` nodes.
    pub fn from_params(params: &Params, max_nodes: usize) -> Self {
        Self {
            support: params.kernel_support * params.particle_radius,
            particle_volume: params.particle_volume,
            max_nodes,
        }
    }

    /// The node spacing before any growth, g = h_k/2.
    pub fn spacing(&self) -> f64 {
        self.support as f64 / 2.0
    }

    /// Checks every field; the error names the first one out of range.
    pub fn validate(&self) -> Result<()> {
        let bad = |name, v: f64, expected| Err(Error::InvalidParam { name, value: v, expected });
        let h = self.support;
        if !(h.is_finite() && (1e-6..=1e12).contains(&h)) {
            return bad("kernel_support·particle_radius", h as f64, "in [1e-6, 1e12]");
        }
        let v = self.particle_volume;
        if !(v.is_finite() && v > 0.0 && (self.volume_factor(self.spacing()) as f32).is_finite()) {
            return bad("particle_volume", v as f64, "> 0, V·8/h_k³ finite");
        }
        if !(MIN_NODES..u32::MAX as usize).contains(&self.max_nodes) {
            return bad("water_grid_nodes", self.max_nodes as f64, "in [216, 2^32 - 1)");
        }
        Ok(())
    }

    /// κ_g = V/g³ for spacing g.
    pub(crate) fn volume_factor(&self, g: f64) -> f64 {
        self.particle_volume as f64 / (g * g * g)
    }
}

/// Where the nodes are: shared by the fast path and the reference.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WaterGridGeometry {
    /// Position of node (0, 0, 0): the water's minimum corner less two spacings.
    pub origin: [f64; 3],
    /// Node spacing g ≥ h_k/2.
    pub spacing: f64,
    /// 1/g.
    pub inv_spacing: f64,
    /// Nodes per axis (≥ 6).
    pub dims: [u32; 3],
}

impl WaterGridGeometry {
    /// The grid over the valid positions `lo..=hi` (`None`: no valid particle) for `params`
    /// (validated by the caller).
    pub fn for_bounds(params: &WaterGridParams, bounds: Option<([f32; 3], [f32; 3])>) -> Self {
        let g0 = params.spacing();
        let Some((lo, hi)) = bounds else {
            return Self { origin: [0.0; 3], spacing: g0, inv_spacing: 1.0 / g0, dims: [6; 3] };
        };
        let extent = [0, 1, 2].map(|a| hi[a] as f64 - lo[a] as f64);
        let g = fit_spacing(extent, g0, 6.0, params.max_nodes as f64);
        let dims = extent.map(|e| (libm::floor(e / g) + 6.0) as u32);
        let origin = [0, 1, 2].map(|a| lo[a] as f64 - 2.0 * g);
        Self { origin, spacing: g, inv_spacing: 1.0 / g, dims }
    }

    /// Number of nodes.
    pub fn nodes(&self) -> usize {
        self.dims.iter().map(|&d| d as usize).product()
    }

    /// Nodes per z-plane.
    pub fn plane(&self) -> usize {
        self.dims[0] as usize * self.dims[1] as usize
    }

    /// Bricks of [`BRICK`]³ nodes per axis.
    #[inline]
    pub fn bricks(&self) -> [usize; 3] {
        self.dims.map(|d| (d as usize).div_ceil(BRICK))
    }

    /// Number of bricks.
    pub fn brick_count(&self) -> usize {
        self.bricks().iter().product()
    }

    /// Number of brick rows (bricks along y times along z), each holding the bricks of one
    /// (y, z) along x: [`brick_spans`] keeps two entries per brick row.
    pub fn brick_rows(&self) -> usize {
        let [_, by, bz] = self.bricks();
        by * bz
    }

    /// Index of the brick holding node (i, j, k).
    #[inline(always)]
    pub fn brick_of(&self, node: [usize; 3]) -> usize {
        let [bx, by, _] = self.bricks();
        (node[2] / BRICK * by + node[1] / BRICK) * bx + node[0] / BRICK
    }

    /// Number of slabs of [`SLAB_PLANES`] planes.
    pub fn slabs(&self) -> usize {
        (self.dims[2] as usize).div_ceil(SLAB_PLANES)
    }

    /// The base node (clamped to 1..=dims−4 per axis) and the offsets δ ∈ [−½, ½] from the
    /// nearest node base + 1 (f64; the fast path rounds them to f32) of a valid particle
    /// position: the particle writes nodes base..=base+2 with [`spline_weights`].
    #[inline]
    pub fn scatter_base(&self, p: [f32; 3]) -> ([usize; 3], [f64; 3]) {
        let (i, fi) = self.scatter_axis(0, p[0]);
        let (j, fj) = self.scatter_axis(1, p[1]);
        let (k, fk) = self.scatter_axis(2, p[2]);
        ([i, j, k], [fi, fj, fk])
    }

    /// The base node coordinate and offset of [`Self::scatter_base`] along `axis`.
    #[inline(always)]
    fn scatter_axis(&self, axis: usize, v: f32) -> (usize, f64) {
        let t = (v as f64 - self.origin[axis]) * self.inv_spacing + 0.5;
        // The nearest node ⌊t + ½⌋ without a libm call: the saturating cast truncates, then
        // negatives step down.
        let i = t as i64;
        let i = if (i as f64) > t { i - 1 } else { i };
        let i = i.clamp(2, self.dims[axis] as i64 - 3);
        (i as usize - 1, (t - 0.5 - i as f64).clamp(-0.5, 0.5))
    }

    /// The slab of a valid particle at height `z` (its base node's plane / [`SLAB_PLANES`]).
    #[inline]
    pub fn slab_of(&self, z: f32) -> usize {
        self.scatter_axis(2, z).0 / SLAB_PLANES
    }

    /// [`Self::slab_of`] of eight heights of valid particles ([`Self::axis8`]).
    #[inline(always)]
    fn slabs8(&self, z: [f32; 8]) -> [u32; 8] {
        let (node, _) = self.axis8(2, z);
        core::array::from_fn(|l| node[l] / SLAB_PLANES as u32)
    }

    /// [`Self::scatter_axis`] of eight valid coordinates along `axis`, with the same
    /// operations in f64 lanes: the base nodes and the offsets rounded to f32.
    #[inline(always)]
    fn axis8(&self, axis: usize, v: [f32; 8]) -> ([u32; 8], [f32; 8]) {
        let (o, inv) = (f64x4::splat(self.origin[axis]), f64x4::splat(self.inv_spacing));
        let (lo, hi) = (f64x4::splat(2.0), f64x4::splat((self.dims[axis] as i64 - 3) as f64));
        let half = f64x4::splat(0.5);
        let (mut base, mut off) = ([0; 8], [0.0; 8]);
        for q in 0..2 {
            let x = f64x4::from(core::array::from_fn(|l| f64::from(v[4 * q + l])));
            let t = (x - o) * inv + half;
            // ⌊t⌋ is the truncation-and-step of `scatter_axis` (t is finite: the grid covers
            // every valid particle), and clamping the float first gives its integer clamp.
            let node = t.floor().fast_max(lo).fast_min(hi);
            let d = (t - half - node).fast_max(-half).fast_min(half).to_array();
            for (l, n) in node.to_array().into_iter().enumerate() {
                base[4 * q + l] = n as u32 - 1;
                off[4 * q + l] = d[l] as f32;
            }
        }
        (base, off)
    }

    /// The base node (0..=dims−2 per axis) and fractions (f64) of a query point, `None` when
    /// it is not finite or outside the nodes (where no node has mass).
    #[inline]
    pub fn locate(&self, p: [f32; 3]) -> Option<([usize; 3], [f64; 3])> {
        let mut base = [0; 3];
        let mut frac = [0.0; 3];
        for a in 0..3 {
            let t = (p[a] as f64 - self.origin[a]) * self.inv_spacing;
            // NaN fails both comparisons.
            if !(t >= 0.0 && t < (self.dims[a] - 1) as f64) {
                return None;
            }
            let i = t as usize;
            base[a] = i;
            frac[a] = t - i as f64;
        }
        Some((base, frac))
    }

    /// [`Self::locate`] of four points in f64 lanes, with the same operations (so the same
    /// cells and fractions): the base node's [`Self::index`] (0 where a point is outside), the
    /// fractions rounded to f32 (0 outside), and bit k set iff point k is inside.
    #[inline(always)]
    fn locate4(&self, p: [[f32; 4]; 3]) -> ([usize; 4], [[f32; 4]; 3], u32) {
        let zero = f64x4::splat(0.0);
        let (cell, frac, inside) = self.cells4(p);
        let bits = inside.to_bitmask();
        let [d0, d1] = [0, 1].map(|a| f64x4::splat(self.dims[a] as f64));
        // Exact in f64: below `nodes()` < 2³².
        let index = ((cell[2] * d1 + cell[1]) * d0 + cell[0]).to_array();
        let base =
            core::array::from_fn(|l| if bits >> l & 1 != 0 { index[l] as u32 as usize } else { 0 });
        let frac = frac.map(|f| inside.select(f, zero).to_array().map(|f| f as f32));
        (base, frac, bits)
    }

    /// The cells (base nodes, as integral f64), fractions and inside mask of four points: the
    /// operations of [`Self::locate`] in f64 lanes.
    #[inline(always)]
    fn cells4(&self, p: [[f32; 4]; 3]) -> ([f64x4; 3], [f64x4; 3], f64x4) {
        let zero = f64x4::splat(0.0);
        let mut inside = zero.simd_le(zero);
        let mut cell = [zero; 3];
        let mut frac = [zero; 3];
        for a in 0..3 {
            let x = f64x4::from(p[a].map(f64::from));
            let t = (x - f64x4::splat(self.origin[a])) * f64x4::splat(self.inv_spacing);
            let last = f64x4::splat((self.dims[a] - 1) as f64);
            inside = inside & t.simd_ge(zero) & t.simd_lt(last);
            // t ≥ 0 where inside, so truncation is the floor `t as usize` of `locate`.
            cell[a] = t.trunc();
            frac[a] = t - cell[a];
        }
        (cell, frac, inside)
    }

    /// [`Self::brick_of`] the cells of four points ([`Self::cells4`]), and bit k set iff point
    /// k is inside the nodes.
    #[inline(always)]
    fn bricks4(&self, p: [[f32; 4]; 3]) -> ([usize; 4], u32) {
        let (cell, _, inside) = self.cells4(p);
        let quarter = f64x4::splat(1.0 / BRICK as f64);
        let [bx, by, _] = self.bricks().map(|b| f64x4::splat(b as f64));
        // Exact in f64: cells are integers below 2³², and ⌊c/4⌋ of one is exact.
        let b = cell.map(|c| (c * quarter).floor());
        let index = ((b[2] * by + b[1]) * bx + b[0]).to_array();
        (index.map(|i| i as usize), inside.to_bitmask())
    }

    /// Index of node (i, j, k).
    #[inline]
    pub fn index(&self, i: usize, j: usize, k: usize) -> usize {
        (k * self.dims[1] as usize + j) * self.dims[0] as usize + i
    }
}

/// The quadratic B-spline weights of the nodes at offsets −1, 0, +1 from the nearest node of a
/// particle δ ∈ [−½, ½] spacings from it: ½(½ − δ)², ¾ − δ², ½(½ + δ)² (they sum to 1 and
/// reproduce a linear function).
#[inline(always)]
pub fn spline_weights<R: Real>(d: R) -> [R; 3] {
    let half = R::from_f32(0.5);
    let (a, b) = (half - d, half + d);
    [half * a * a, R::from_f32(0.75) - d * d, half * b * b]
}

/// ω = κ_g·(∇×M − ∇m × u) from `d(a, c)`, the derivative along axis a of node component c
/// (3 = m): the vorticity of the module docs, at a node (central differences) and at a query
/// point (weight gradients), in the fast path and the reference alike.
#[inline(always)]
pub(crate) fn grid_vorticity<R>(kg: R, d: impl Fn(usize, usize) -> R, u: [R; 3]) -> [R; 3]
where
    R: Copy + core::ops::Sub<Output = R> + core::ops::Mul<Output = R>,
{
    let curl = [d(1, 2) - d(2, 1), d(2, 0) - d(0, 2), d(0, 1) - d(1, 0)];
    let gm = [d(0, 3), d(1, 3), d(2, 3)];
    [
        kg * (curl[0] - (gm[1] * u[2] - gm[2] * u[1])),
        kg * (curl[1] - (gm[2] * u[0] - gm[0] * u[2])),
        kg * (curl[2] - (gm[0] * u[1] - gm[1] * u[0])),
    ]
}

/// How many elements the grid sampler's buffers need.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WaterGridLayout {
    /// Most water particles.
    pub capacity: usize,
    /// Most nodes ([`WaterGridParams::max_nodes`]).
    pub max_nodes: usize,
}

impl WaterGridLayout {
    /// The layout for `capacity` water particles and at most `max_nodes` nodes.
    pub fn new(capacity: usize, max_nodes: usize) -> Self {
        Self { capacity, max_nodes }
    }

    /// The node budget froth's adapters use for `capacity` water particles: 4 per particle
    /// within [2¹², 2²⁴] (water of spacing 2r has about one particle per node, so a box up to
    /// four times the water's volume keeps g = h_k/2).
    pub fn default_nodes(capacity: usize) -> usize {
        capacity.saturating_mul(4).clamp(1 << 12, 1 << 24)
    }

    /// Entries of one chunk's slab table: enough for any grid of `max_nodes` (planes hold at
    /// least 36 nodes; the bound counts 16).
    pub fn slab_table(&self) -> usize {
        self.max_nodes / (16 * SLAB_PLANES) + 2
    }

    /// `slab_start` entries: [`BIN_CHUNKS`] slab tables.
    pub fn slab_starts(&self) -> usize {
        BIN_CHUNKS * self.slab_table()
    }

    /// `u32` elements: `slab_start` and `order` (one per particle).
    pub fn u32s(&self) -> usize {
        self.slab_starts() + self.capacity
    }

    /// `f32` elements: the nodes ([`NODE_FLOATS`] each), A_n and C_n (one each).
    pub fn f32s(&self) -> usize {
        (NODE_FLOATS + 2) * self.max_nodes
    }

    /// Total bytes.
    pub fn bytes(&self) -> usize {
        4 * (self.u32s() + self.f32s())
    }
}

/// The caller's memory for a grid sampler (see [`WaterGridLayout`]).
#[derive(Debug)]
pub struct WaterGridBuffers<'a> {
    /// Slab offsets into `order`.
    pub slab_start: &'a mut [u32],
    /// Water indices sorted by slab.
    pub order: &'a mut [u32],
    /// `[Mx, My, Mz, m]` per node.
    pub nodes: &'a mut [f32],
    /// A_n = m_n·|ω_n| per node (η); the box filter's second pass before that.
    pub omega: &'a mut [f32],
    /// C_n, the mass of the 3×3×3 nodes around each node (the count).
    pub count: &'a mut [f32],
}

impl<'a> WaterGridBuffers<'a> {
    /// Carves the buffers of `layout` out of one `u32` and one `f32` block.
    pub fn carve(
        layout: WaterGridLayout,
        u32s: &'a mut [u32],
        f32s: &'a mut [f32],
    ) -> Result<Self> {
        let too_small = |buffer, needed, got| Error::BufferTooSmall { buffer, needed, got };
        if u32s.len() < layout.u32s() {
            return Err(too_small("water grid u32s", layout.u32s(), u32s.len()));
        }
        if f32s.len() < layout.f32s() {
            return Err(too_small("water grid f32s", layout.f32s(), f32s.len()));
        }
        let (slab_start, r) = u32s.split_at_mut(layout.slab_starts());
        let order = &mut r[..layout.capacity];
        let (nodes, r) = f32s.split_at_mut(NODE_FLOATS * layout.max_nodes);
        let (omega, r) = r.split_at_mut(layout.max_nodes);
        let count = &mut r[..layout.max_nodes];
        Ok(Self { slab_start, order, nodes, omega, count })
    }
}

/// What [`bin`] found.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WaterGridStats {
    /// Water particles given.
    pub input: usize,
    /// Particles splatted onto the grid.
    pub inserted: usize,
    /// Left out: a non-finite position or velocity, or |v| > [`crate::neighbors::MAX_SPEED`].
    pub invalid: usize,
    /// Valid particles left out because no query point was near them ([`near_mask`]): they
    /// could not change a sample.
    pub far: usize,
    /// Nodes per axis.
    pub dims: [u32; 3],
    /// Node spacing g.
    pub spacing: f64,
    /// The fallback of the module docs ran: g > h_k/2 to fit `max_nodes`.
    pub grown: bool,
    /// The clearing and the node passes ran over the rows of the bricks near the query
    /// points only ([`WaterGrid::build_near_with`]). False when they ran over the whole grid:
    /// no query points, or an order buffer with fewer than two entries per brick row to keep
    /// the rows' spans in (a few particles spread over a large grid). The samples at the
    /// points are the same either way; only the work differs.
    pub near_rows: bool,
}

/// Most chunks [`bin_chunk`] tables a layout holds: the pipeline bins the water in up to this
/// many index ranges at once.
pub const BIN_CHUNKS: usize = 8;

/// The water binned by slab: what the scatter reads.
///
/// The particles were binned in `chunks` consecutive index ranges, each on its own: chunk c's
/// table is `slab_start[c·(S + 1)..(c + 1)·(S + 1)]` (S = `geometry.slabs()`), and its
/// particles of slab s are `order[t[s]..t[s + 1]]`, by index. Visiting the chunks in order
/// gives a slab's particles in increasing index whatever the number of chunks, so the nodes
/// do not depend on it.
#[derive(Clone, Copy, Debug)]
pub struct WaterBins<'a> {
    /// The parameters.
    pub params: WaterGridParams,
    /// Where the nodes are.
    pub geometry: WaterGridGeometry,
    /// Number of chunk tables in `slab_start`.
    pub chunks: usize,
    /// The chunks' slab tables, S + 1 absolute offsets into `order` each.
    pub slab_start: &'a [u32],
    /// Valid water indices, chunk by chunk, by slab within a chunk and by index within a slab
    /// (a chunk's entries past its valid particles are unused).
    pub order: &'a [u32],
    /// The bricks near some query point ([`near_mask`]), when only those matter: the scatter
    /// leaves out the particles whose base node lies in another brick.
    pub near: Option<&'a [u8]>,
}

/// Marks in `marks` (one byte per brick of `geometry`, [`WaterGridGeometry::brick_of`]) the
/// brick of the cell of every query point inside the nodes ([`WaterGridGeometry::locate`]),
/// leaving the other entries as they are. Errors when `marks` is shorter than the bricks.
pub fn mark_points(
    geometry: &WaterGridGeometry,
    points: [&[f32]; 3],
    marks: &mut [u8],
) -> Result<()> {
    let bricks = geometry.brick_count();
    if marks.len() < bricks {
        return Err(Error::BufferTooSmall {
            buffer: "brick marks",
            needed: bricks,
            got: marks.len(),
        });
    }
    let n = points[0].len().min(points[1].len()).min(points[2].len());
    for start in (0..n).step_by(4) {
        // The last group is padded with NaN, which is outside.
        let at = |c: &[f32], l: usize| if start + l < n { c[start + l] } else { f32::NAN };
        let (bricks, mut inside) =
            geometry.bricks4(points.map(|c| core::array::from_fn(|l| at(c, l))));
        while inside != 0 {
            marks[bricks[inside.trailing_zeros() as usize]] = 1;
            inside &= inside - 1;
        }
    }
    Ok(())
}

/// The near mask of the marked bricks `marks` ([`mark_points`]): `out` (one byte per brick)
/// is nonzero exactly for the bricks within one brick (the 3×3×3 around) of a marked one.
/// `marks` is used as scratch. Errors when either is shorter than the bricks.
///
/// A grid whose scatter leaves out the particles outside this mask ([`WaterBins::near`])
/// gives the marked points the samples of the whole grid, bit for bit: a query in cell i
/// reads the nodes i..=i+1 per axis, and their C_n and A_n read the nodes i−1..=i+2; a
/// particle with base node b writes b..=b+2, so it reaches one of those only when
/// |b − i| ≤ 3 < [`BRICK`] per axis, which puts b's brick within one brick of i's. Each node
/// still sums the particles that reach it in the same order.
pub fn near_mask(geometry: &WaterGridGeometry, marks: &mut [u8], out: &mut [u8]) -> Result<()> {
    let bricks = geometry.brick_count();
    for (buffer, got) in [("brick marks", marks.len()), ("near mask", out.len())] {
        if got < bricks {
            return Err(Error::BufferTooSmall { buffer, needed: bricks, got });
        }
    }
    let [bx, by, bz] = geometry.bricks();
    let (marks, out) = (&mut marks[..bricks], &mut out[..bricks]);
    // One axis at a time: dst[c] = src[c − s] | src[c] | src[c + s] within the axis.
    let dilate = |src: &[u8], dst: &mut [u8], stride: usize, len: usize| {
        for (c, d) in dst.iter_mut().enumerate() {
            let at = c / stride % len;
            let lo = if at > 0 { src[c - stride] } else { 0 };
            let hi = if at + 1 < len { src[c + stride] } else { 0 };
            *d = lo | src[c] | hi;
        }
    };
    dilate(marks, out, 1, bx);
    dilate(out, marks, bx, by);
    dilate(marks, out, bx * by, bz);
    Ok(())
}

/// The node columns of each brick row that a brick mask asks for ([`near_mask`]'s, one byte
/// per brick, nonzero = wanted), for [`Columns::spans`]: `spans[2r]..spans[2r + 1]` runs from
/// the first to past the last wanted brick of brick row r = z·by + y (the brick coordinates
/// of [`WaterGridGeometry::bricks`]) in nodes, 0..0 when the row has none. With `widen` each
/// span also covers the wanted bricks of the brick rows next to its own (in y and z) and one
/// brick more on either side in x: it then holds the mask dilated by one brick, every node a
/// particle whose base node lies in a wanted brick writes. Errors when `mask` is shorter than
/// the bricks or `spans` than two entries per brick row.
pub fn brick_spans(
    geometry: &WaterGridGeometry,
    mask: &[u8],
    widen: bool,
    spans: &mut [u32],
) -> Result<()> {
    let [bx, by, bz] = geometry.bricks();
    let rows = geometry.brick_rows();
    for (buffer, got, needed) in
        [("brick mask", mask.len(), bx * rows), ("spans", spans.len(), 2 * rows)]
    {
        if got < needed {
            return Err(Error::BufferTooSmall { buffer, needed, got });
        }
    }
    // Brick units first; (u32::MAX, 0) is the empty span, which min/max leave alone.
    const EMPTY: (u32, u32) = (u32::MAX, 0);
    let get = |s: &[u32], r: usize| (s[2 * r], s[2 * r + 1]);
    let union = |a: (u32, u32), b: (u32, u32)| (a.0.min(b.0), a.1.max(b.1));
    for (r, row) in mask[..bx * rows].chunks_exact(bx).enumerate() {
        let span = match row.iter().position(|&m| m != 0) {
            Some(lo) => {
                (lo as u32, (bx - row.iter().rev().position(|&m| m != 0).unwrap_or(0)) as u32)
            }
            None => EMPTY,
        };
        (spans[2 * r], spans[2 * r + 1]) = span;
    }
    if widen {
        // Each span becomes the union of its neighbours' along y, then along z.
        let line = |spans: &mut [u32], start: usize, stride: usize, len: usize| {
            let mut prev = EMPTY;
            for t in 0..len {
                let r = start + t * stride;
                let cur = get(spans, r);
                let next = if t + 1 < len { get(spans, r + stride) } else { EMPTY };
                (spans[2 * r], spans[2 * r + 1]) = union(union(prev, cur), next);
                prev = cur;
            }
        };
        (0..bz).for_each(|z| line(spans, z * by, 1, by));
        (0..by).for_each(|y| line(spans, y, by, bz));
    }
    let nx = geometry.dims[0];
    for r in 0..rows {
        let (lo, hi) = get(spans, r);
        let (lo, hi) = match (lo < hi, widen) {
            (false, _) => (0, 0),
            (true, false) => (lo, hi),
            (true, true) => (lo.saturating_sub(1), (hi + 1).min(bx as u32)),
        };
        (spans[2 * r], spans[2 * r + 1]) =
            ((lo * BRICK as u32).min(nx), (hi * BRICK as u32).min(nx));
    }
    Ok(())
}

/// The node columns a pass over the grid visits in each node row: all of them, or the span of
/// the row's brick row ([`brick_spans`]).
#[derive(Clone, Copy, Debug)]
pub struct Columns<'a> {
    nx: usize,
    ny: usize,
    bricks_y: usize,
    spans: Option<&'a [u32]>,
}

impl<'a> Columns<'a> {
    /// Every node of every row.
    pub fn all(geometry: &WaterGridGeometry) -> Self {
        let [nx, ny] = [geometry.dims[0] as usize, geometry.dims[1] as usize];
        Self { nx, ny, bricks_y: geometry.bricks()[1], spans: None }
    }

    /// The spans of [`brick_spans`]; errors when `spans` has fewer than two per brick row.
    pub fn spans(geometry: &WaterGridGeometry, spans: &'a [u32]) -> Result<Self> {
        let needed = 2 * geometry.brick_rows();
        if spans.len() < needed {
            return Err(Error::BufferTooSmall { buffer: "brick spans", needed, got: spans.len() });
        }
        Ok(Self { spans: Some(spans), ..Self::all(geometry) })
    }

    /// Whether every node is visited.
    pub fn is_all(&self) -> bool {
        self.spans.is_none()
    }

    /// The columns of node row j of plane k.
    #[inline]
    pub fn of(&self, j: usize, k: usize) -> Range<usize> {
        match self.spans {
            None => 0..self.nx,
            Some(s) => {
                let r = 2 * (k / BRICK * self.bricks_y + j / BRICK);
                s[r] as usize..s[r + 1] as usize
            }
        }
    }

    /// The columns of node row `r` of the planes from `first_plane` on, counting rows plane
    /// by plane as a slice of whole planes holds them.
    #[inline]
    pub fn of_row(&self, r: usize, first_plane: usize) -> Range<usize> {
        self.of(r % self.ny, first_plane + r / self.ny)
    }
}

/// Sets the nodes of `columns` in the node planes `first_plane..` that `nodes` holds
/// ([`NODE_FLOATS`] floats per node, whole planes) to zero.
pub fn clear_nodes(
    geometry: &WaterGridGeometry,
    columns: Columns,
    nodes: &mut [f32],
    first_plane: usize,
) {
    if columns.is_all() {
        nodes.fill(0.0);
        return;
    }
    let nx = geometry.dims[0] as usize;
    for (r, row) in nodes.chunks_exact_mut(NODE_FLOATS * nx).enumerate() {
        let c = columns.of_row(r, first_plane);
        row[NODE_FLOATS * c.start..NODE_FLOATS * c.end].fill(0.0);
    }
}

/// Validates `params` and `water` and lays the grid over the water's valid positions: the
/// first step of [`bin`].
pub fn bin_geometry(params: &WaterGridParams, water: &WaterView) -> Result<WaterGridGeometry> {
    params.validate()?;
    water.check()?;
    if water.len() >= u32::MAX as usize {
        let capacity = u32::MAX as usize - 1;
        return Err(Error::TooManyParticles { count: water.len(), capacity });
    }
    Ok(WaterGridGeometry::for_bounds(params, bounds_lanes(water)))
}

/// Bins the valid particles `start..start + order.len()` of `water` by slab of `geometry`
/// (stable counting sort) into `order`, with their S + 1 offsets (absolute: `start` plus the
/// position in `order`) in `table`; returns how many were invalid. `water` must be the
/// checked view `geometry` was laid over, and `table` must hold S + 1 entries.
pub fn bin_chunk(
    geometry: &WaterGridGeometry,
    water: &WaterView,
    start: usize,
    table: &mut [u32],
    order: &mut [u32],
) -> usize {
    let table = &mut table[..geometry.slabs() + 1];
    let pairs = SlabPairs { geometry, water, range: start..start + order.len() };
    order.len() - counting_sort(pairs, table, order, start as u32)
}

/// The valid particles of `range` and their slabs ([`WaterGridGeometry::slab_of`]), eight at a
/// time in lanes where the build has them: the scalar test and slab cost ≈ 45 instructions
/// per particle, and a counting sort visits each particle twice.
struct SlabPairs<'a> {
    geometry: &'a WaterGridGeometry,
    water: &'a WaterView<'a>,
    range: Range<usize>,
}

impl Buckets for SlabPairs<'_> {
    #[inline(always)]
    fn each(&self, mut f: impl FnMut(usize, usize)) {
        let (g, w) = (self.geometry, self.water);
        let mut i = self.range.start;
        if <Wide as Lane>::WIDTH == 8 {
            while i + 8 <= self.range.end {
                let (ok, _) = valid_lanes::<Wide>(w, i);
                let slabs = g.slabs8(w.z[i..i + 8].try_into().expect("eight heights"));
                let mut bits = Wide::bits(ok);
                while bits != 0 {
                    let l = bits.trailing_zeros() as usize;
                    bits &= bits - 1;
                    f(i + l, slabs[l] as usize);
                }
                i += 8;
            }
        }
        for i in i..self.range.end {
            let p = [w.x[i], w.y[i], w.z[i]];
            if valid_particle(p, [w.vx[i], w.vy[i], w.vz[i]]) {
                f(i, g.slab_of(p[2]));
            }
        }
    }
}

/// Bins the valid particles of `water` by slab in one chunk (see [`WaterBins`]): the first
/// step of a grid. Errors on invalid parameters, mismatched columns or buffers too small for
/// `water`.
pub fn bin<'a>(
    params: &WaterGridParams,
    water: &WaterView,
    slab_start: &'a mut [u32],
    order: &'a mut [u32],
) -> Result<(WaterBins<'a>, WaterGridStats)> {
    let geometry = bin_geometry(params, water)?;
    let n = water.len();
    let need = WaterGridLayout::new(n, params.max_nodes);
    check_bins(&need, 1, slab_start.len(), order.len())?;
    let slabs = geometry.slabs();
    let order = &mut order[..n];
    let invalid = bin_chunk(&geometry, water, 0, &mut slab_start[..slabs + 1], order);
    let stats = WaterGridStats::new(params, &geometry, n, invalid);
    let bins = WaterBins { params: *params, geometry, chunks: 1, slab_start, order, near: None };
    Ok((bins, stats))
}

/// Errors unless `slab_start` holds `chunks` tables of the layout and `order` one entry per
/// water particle.
pub(crate) fn check_bins(
    layout: &WaterGridLayout,
    chunks: usize,
    slab_start: usize,
    order: usize,
) -> Result<()> {
    let small = |buffer, needed, got| Err(Error::BufferTooSmall { buffer, needed, got });
    if slab_start < chunks * layout.slab_table() {
        return small("slab_start", chunks * layout.slab_table(), slab_start);
    }
    if order < layout.capacity {
        return small("order", layout.capacity, order);
    }
    Ok(())
}

impl WaterGridStats {
    /// The stats of `input` particles of which `invalid` were left out.
    pub(crate) fn new(
        params: &WaterGridParams,
        geometry: &WaterGridGeometry,
        input: usize,
        invalid: usize,
    ) -> Self {
        Self {
            input,
            inserted: input - invalid,
            invalid,
            far: 0,
            dims: geometry.dims,
            spacing: geometry.spacing,
            grown: geometry.spacing > params.spacing(),
            near_rows: false,
        }
    }
}

impl WaterBins<'_> {
    /// Adds the spline weights and momenta of the particles of `slabs` to `nodes`, which holds
    /// the node planes `first_plane..` ([`NODE_FLOATS`] per node), leaving out those of bricks
    /// outside [`Self::near`] when it is given; returns how many it left out. Errors unless
    /// every slab exists and its planes s·P..=(s+1)·P + 1 (those inside the grid) lie in
    /// `nodes`, and when `near` is shorter than the bricks. Slabs whose planes overlap must be
    /// scattered one after the other (see the module docs).
    pub fn scatter(
        &self,
        water: &WaterView,
        slabs: impl Iterator<Item = usize> + Clone,
        nodes: &mut [f32],
        first_plane: usize,
    ) -> Result<usize> {
        let g = &self.geometry;
        if let Some(near) = self.near
            && near.len() < g.brick_count()
        {
            return Err(Error::BufferTooSmall {
                buffer: "near-foam bricks",
                needed: g.brick_count(),
                got: near.len(),
            });
        }
        let plane = g.plane();
        let planes = nodes.len() / (NODE_FLOATS * plane);
        let top = g.dims[2] as usize - 2;
        for s in slabs.clone() {
            let last = ((s + 1) * SLAB_PLANES + 1).min(top);
            if s >= g.slabs() || s * SLAB_PLANES < first_plane || last >= first_plane + planes {
                return Err(Error::InvalidParam {
                    name: "WaterBins::scatter slab",
                    value: s as f64,
                    expected: "a slab of the grid whose planes lie in the given nodes",
                });
            }
        }
        if water.len() < self.order.len() {
            return Err(Error::LengthMismatch {
                column: "water",
                expected: self.order.len(),
                got: water.len(),
            });
        }
        let table = g.slabs() + 1;
        let mut far = 0;
        for (s, c) in slabs.flat_map(|s| (0..self.chunks).map(move |c| (s, c))) {
            let t = &self.slab_start[c * table..(c + 1) * table];
            let ids = &self.order[t[s] as usize..t[s + 1] as usize];
            let lanes = if <Wide as Lane>::WIDTH == 8 { ids.len() / 8 * 8 } else { 0 };
            let (grouped, rest) = ids.split_at(lanes);
            // Eight base nodes and offsets at once: ≈ 100 fewer instructions a particle.
            for group in grouped.chunks_exact(8) {
                let at = |c: &[f32]| core::array::from_fn(|l| c[group[l] as usize]);
                let (x, y, z) =
                    (g.axis8(0, at(water.x)), g.axis8(1, at(water.y)), g.axis8(2, at(water.z)));
                for (l, &i) in group.iter().enumerate() {
                    let b = [x.0[l], y.0[l], z.0[l]].map(|b| b as usize);
                    let d = [x.1[l], y.1[l], z.1[l]];
                    far += self.add_particle(water, nodes, first_plane, i as usize, b, d);
                }
            }
            for &i in rest {
                let i = i as usize;
                let (b, d) = g.scatter_base([water.x[i], water.y[i], water.z[i]]);
                far += self.add_particle(water, nodes, first_plane, i, b, d.map(|d| d as f32));
            }
        }
        Ok(far)
    }

    /// Adds w·[vx, vy, vz, 1] of particle `i`, with base node `b` and offsets `d`, to its 27
    /// nodes in `nodes` (planes `first_plane..`); returns 1 when it is far instead (and
    /// adds nothing), else 0.
    #[inline(always)]
    fn add_particle(
        &self,
        water: &WaterView,
        nodes: &mut [f32],
        first_plane: usize,
        i: usize,
        b: [usize; 3],
        d: [f32; 3],
    ) -> usize {
        let g = &self.geometry;
        if let Some(near) = self.near
            && near[g.brick_of(b)] == 0
        {
            return 1;
        }
        let v = [water.vx[i], water.vy[i], water.vz[i], 1.0];
        let w = d.map(spline_weights);
        // The first two nodes of a row in lanes of `Wide` (eight floats), the third in lanes of
        // `Half`: the weights wx·wyz and products are those of one node at a time, so the sums
        // are too, in every build.
        let pair_v = [v[0], v[1], v[2], v[3], v[0], v[1], v[2], v[3]];
        let [w0, w1, w2] = w[0];
        let pair_w = [w0, w0, w0, w0, w1, w1, w1, w1];
        // The 27 nodes lie in base..base + span, in rows of three at offsets dz·plane + dy·row:
        // one slice and one node index per particle; each row's check is then a comparison
        // with bounds that are the same for every particle.
        let (row, plane) = (g.dims[0] as usize, g.plane());
        let span = 2 * plane + 2 * row + 3;
        let base = g.index(b[0], b[1], b[2] - first_plane);
        let cell = &mut nodes[NODE_FLOATS * base..][..NODE_FLOATS * span];
        for dz in 0..3 {
            for dy in 0..3 {
                let wyz = w[1][dy] * w[2][dz];
                let at = NODE_FLOATS * (dz * plane + dy * row);
                let three = &mut cell[at..][..3 * NODE_FLOATS];
                let (pair, last) = three.split_at_mut(2 * NODE_FLOATS);
                add_pair::<Wide>(pair, &pair_v, &pair_w, wyz);
                add_scaled::<Half>(last, &v, w2 * wyz);
            }
        }
        0
    }
}

/// Two nodes `nodes[..8]` += v·(w·s) per float, `L::WIDTH` at a time.
#[inline(always)]
fn add_pair<L: Lane>(nodes: &mut [f32], v: &[f32; 8], w: &[f32; 8], s: f32) {
    let s = L::splat(s);
    let mut c = 0;
    while c < 2 * NODE_FLOATS {
        let wc = L::load(&w[c..]) * s;
        (L::load(&nodes[c..]) + L::load(&v[c..]) * wc).store(&mut nodes[c..]);
        c += L::WIDTH;
    }
}

/// node += v·w over the [`NODE_FLOATS`] components, `L::WIDTH` at a time.
#[inline(always)]
fn add_scaled<L: Lane>(node: &mut [f32], v: &[f32; NODE_FLOATS], w: f32) {
    let w = L::splat(w);
    let mut c = 0;
    while c < NODE_FLOATS {
        (L::load(&node[c..]) + L::load(&v[c..]) * w).store(&mut node[c..]);
        c += L::WIDTH;
    }
}

/// A_n = m_n·|ω_n| of the nodes of planes `first_plane..` into `out` (one per node; 0 for nodes
/// without mass), ω_n = κ_g·(∇×M − ∇m × M_n/m_n) with central differences of the complete
/// node array `nodes` of a grid of `geometry`. Errors when `nodes` is not the whole grid or
/// `out` runs past its last plane.
pub fn node_vorticity(
    params: &WaterGridParams,
    geometry: &WaterGridGeometry,
    nodes: &[f32],
    out: &mut [f32],
    first_plane: usize,
    columns: Columns,
) -> Result<()> {
    let g = geometry;
    if nodes.len() != NODE_FLOATS * g.nodes() {
        return Err(Error::LengthMismatch {
            column: "nodes",
            expected: NODE_FLOATS * g.nodes(),
            got: nodes.len(),
        });
    }
    let plane = g.plane();
    if first_plane * plane + out.len() > g.nodes() {
        return Err(Error::LengthMismatch {
            column: "node vorticity",
            expected: g.nodes() - (first_plane * plane).min(g.nodes()),
            got: out.len(),
        });
    }
    let k = NodeVorticity {
        kg: params.volume_factor(g.spacing) as f32,
        half: (0.5 * g.inv_spacing) as f32,
        steps: [1, g.dims[0] as usize, plane],
    };
    let first = first_plane * plane;
    let run = |out: &mut [f32], range: Range<usize>| {
        let mut i = range.start;
        while i + <Wide as Lane>::WIDTH <= range.end {
            k.lanes::<Wide>(nodes, first + i, &mut out[i..]);
            i += <Wide as Lane>::WIDTH;
        }
        while i < range.end {
            k.lanes::<f32>(nodes, first + i, &mut out[i..]);
            i += 1;
        }
    };
    if columns.is_all() {
        // One run over whole planes: row by row, each row's last nodes would take the
        // scalar tail.
        run(out, 0..out.len());
        return Ok(());
    }
    let nx = g.dims[0] as usize;
    for r in 0..out.len() / nx {
        let c = columns.of_row(r, first_plane);
        run(out, r * nx + c.start..r * nx + c.end);
    }
    Ok(())
}

/// The constants of [`node_vorticity`]: κ_g, 1/(2g) and the index steps along x, y and z.
struct NodeVorticity {
    kg: f32,
    half: f32,
    steps: [usize; 3],
}

impl NodeVorticity {
    /// A_n of the nodes `n0..n0 + L::WIDTH` into `out`, one node per lane: the node and its six
    /// neighbours are read per lane (only for nodes with mass, which are never on the grid's
    /// outer layers, module docs), the arithmetic runs in lanes.
    #[inline(always)]
    fn lanes<L: Lane>(&self, nodes: &[f32], n0: usize, out: &mut [f32]) {
        // The lanes with mass first: most groups of an air or far region have none, and
        // they then skip zeroing the 896 bytes below.
        let mass_bits = (0..L::WIDTH)
            .fold(0u32, |b, l| b | ((!(nodes[NODE_FLOATS * (n0 + l) + 3] <= 0.0)) as u32) << l);
        if mass_bits == 0 {
            out[..L::WIDTH].fill(0.0);
            return;
        }
        // [node, +x, −x, +y, −y, +z, −z][Mx, My, Mz, m][lane]
        let mut v = [[[0.0f32; 8]; NODE_FLOATS]; 7];
        // A node's six neighbours lie in n − plane ..= n + plane, at offsets the same for
        // every node: one slice and its check per lane, and each neighbour's check is a
        // comparison with fixed bounds.
        let [sx, sy, sz] = self.steps;
        let at = [sz, sz + sx, sz - sx, sz + sy, sz - sy, 2 * sz, 0];
        for (lane, n) in (n0..n0 + L::WIDTH).enumerate() {
            if mass_bits >> lane & 1 == 0 {
                continue;
            }
            let around = &nodes[NODE_FLOATS * (n - sz)..][..NODE_FLOATS * (2 * sz + 1)];
            for (slot, &m) in at.iter().enumerate() {
                let node = &around[NODE_FLOATS * m..][..NODE_FLOATS];
                for (q, &x) in node.iter().enumerate() {
                    v[slot][q][lane] = x;
                }
            }
        }
        let s = L::splat;
        let c = v[0].map(|c| L::load(&c));
        let half = s(self.half);
        let d = |a: usize| -> [L; NODE_FLOATS] {
            core::array::from_fn(|q| (L::load(&v[1 + 2 * a][q]) - L::load(&v[2 + 2 * a][q])) * half)
        };
        let grad = [d(0), d(1), d(2)];
        let u = [c[0] / c[3], c[1] / c[3], c[2] / c[3]];
        let w = grid_vorticity(s(self.kg), |a, q| grad[a][q], u);
        let a = c[3] * (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
        let mass = !c[3].le(s(0.0));
        L::select(mass, a, s(0.0)).store(&mut out[..L::WIDTH]);
    }
}

/// The first pass of C_n (the count's box filter): Σ m over the 3 nodes around each node
/// along x (nodes off the grid count 0), for the node planes `first_plane..` into `out` (one
/// per node). Errors when `nodes` is not the whole grid or `out` runs past its last plane.
pub fn mass_box_x(
    geometry: &WaterGridGeometry,
    nodes: &[f32],
    out: &mut [f32],
    first_plane: usize,
    columns: Columns,
) -> Result<()> {
    let g = geometry;
    check_planes(g, nodes.len() / NODE_FLOATS, nodes.len() % NODE_FLOATS, out.len(), first_plane)?;
    let nx = g.dims[0] as usize;
    let m = &nodes[NODE_FLOATS * first_plane * g.plane()..];
    for (r, row) in out.chunks_mut(nx).enumerate() {
        let c = columns.of_row(r, first_plane);
        if c.is_empty() {
            continue;
        }
        let at = |i: usize| m[NODE_FLOATS * (r * nx + i) + 3];
        // Rows have at least 6 nodes; the ends lack one neighbour.
        if c.start == 0 {
            row[0] = at(0) + at(1);
        }
        for (i, o) in row.iter_mut().enumerate().take(c.end.min(nx - 1)).skip(c.start.max(1)) {
            *o = at(i - 1) + at(i) + at(i + 1);
        }
        if c.end == nx {
            row[nx - 1] = at(nx - 2) + at(nx - 1);
        }
    }
    Ok(())
}

/// The second pass of C_n: Σ over the 3 nodes around each node along y of the
/// [`mass_box_x`] sums `x_sums` (the whole grid), for the node planes `first_plane..` into
/// `out`.
pub fn mass_box_y(
    geometry: &WaterGridGeometry,
    x_sums: &[f32],
    out: &mut [f32],
    first_plane: usize,
    columns: Columns,
) -> Result<()> {
    let g = geometry;
    check_planes(g, x_sums.len(), 0, out.len(), first_plane)?;
    let [nx, ny] = [g.dims[0] as usize, g.dims[1] as usize];
    for (k, plane) in out.chunks_mut(nx * ny).enumerate() {
        let src = &x_sums[(first_plane + k) * nx * ny..][..nx * ny];
        for (j, row) in plane.chunks_mut(nx).enumerate() {
            let c = columns.of(j, first_plane + k);
            let row = &mut row[c.clone()];
            row.fill(0.0);
            for jj in j.saturating_sub(1)..(j + 2).min(ny) {
                for (o, &v) in row.iter_mut().zip(&src[jj * nx..(jj + 1) * nx][c.clone()]) {
                    *o += v;
                }
            }
        }
    }
    Ok(())
}

/// The last pass of C_n: xy_k + xy_{k−1} + xy_{k+1} of the [`mass_box_y`] sums `xy` (the
/// whole grid) along z, for the node planes `first_plane..` into `out`. In the bulk of water
/// of spacing g, C = 27; the count at a point is C interpolated times (4π/3)(h_k/g)³/27.
pub fn mass_box_z(
    geometry: &WaterGridGeometry,
    xy: &[f32],
    out: &mut [f32],
    first_plane: usize,
    columns: Columns,
) -> Result<()> {
    let g = geometry;
    check_planes(g, xy.len(), 0, out.len(), first_plane)?;
    let plane = g.plane();
    let [nx, nz] = [g.dims[0] as usize, g.dims[2] as usize];
    for (k, o) in out.chunks_mut(plane).enumerate() {
        let k = first_plane + k;
        for (j, o) in o.chunks_mut(nx).enumerate() {
            let c = columns.of(j, k);
            let o = &mut o[c.clone()];
            let src = |kk: usize| &xy[kk * plane + j * nx..][c.clone()];
            o.copy_from_slice(src(k));
            for kk in [k.wrapping_sub(1), k + 1].into_iter().filter(|&kk| kk < nz) {
                for (o, &v) in o.iter_mut().zip(src(kk)) {
                    *o += v;
                }
            }
        }
    }
    Ok(())
}

/// Errors unless `whole` values (with `rest` left over) are one per node of the grid and
/// `out` holds whole planes from `first_plane` within it.
fn check_planes(
    g: &WaterGridGeometry,
    whole: usize,
    rest: usize,
    out: usize,
    first_plane: usize,
) -> Result<()> {
    if whole != g.nodes() || rest != 0 {
        return Err(Error::LengthMismatch { column: "nodes", expected: g.nodes(), got: whole });
    }
    let room = g.nodes().saturating_sub(first_plane * g.plane());
    if out > room || !out.is_multiple_of(g.plane()) {
        return Err(Error::LengthMismatch {
            column: "box filter planes",
            expected: room,
            got: out,
        });
    }
    Ok(())
}

/// A complete grid: the nodes after every slab was scattered, C_n, and A_n once
/// [`node_vorticity`] ran.
#[derive(Clone, Copy, Debug)]
pub struct WaterGrid<'a> {
    /// The parameters.
    pub params: WaterGridParams,
    /// Where the nodes are.
    pub geometry: WaterGridGeometry,
    /// `[Mx, My, Mz, m]` per node.
    pub nodes: &'a [f32],
    /// A_n = m_n·|ω_n| per node, for η.
    pub omega: Option<&'a [f32]>,
    /// C_n = Σ m over the 3×3×3 nodes around node n, for the count.
    pub count: &'a [f32],
}

impl<'a> WaterGrid<'a> {
    /// Builds the whole grid on this thread ([`Self::build_with`] and [`crate::Serial`]).
    pub fn build(
        params: &WaterGridParams,
        water: &WaterView,
        bufs: WaterGridBuffers<'a>,
        vorticity: bool,
    ) -> Result<(Self, WaterGridStats)> {
        Self::build_with(&mut Serial, params, water, bufs, vorticity)
    }

    /// Builds the whole grid through `runner`, as the pipeline does: the bins ([`bin_chunk`]
    /// over up to [`BIN_CHUNKS`] index ranges), the even slabs, then the odd slabs
    /// ([`WaterBins::scatter`]), C_n ([`mass_box_x`] into the C_n buffer, [`mass_box_y`] into
    /// the A_n buffer, then [`mass_box_z`]) and A_n when `vorticity` (needed for η), each in
    /// z-plane chunks. The grid is the same bits for any runner. Errors as [`bin`] does, and
    /// when the node buffers are short for the grid.
    pub fn build_with<R: Runner>(
        runner: &mut R,
        params: &WaterGridParams,
        water: &WaterView,
        bufs: WaterGridBuffers<'a>,
        vorticity: bool,
    ) -> Result<(Self, WaterGridStats)> {
        crate::pipeline::build_water_grid(runner, params, water, bufs, vorticity, None, |_, _| {})
    }

    /// [`Self::build_with`] for sampling at `points` only, as the pipeline builds it when that
    /// pays: the particles outside the [`near_mask`] of the points are left out of the scatter
    /// ([`WaterGridStats::far`]), so the samples at `points` are the whole grid's, bit for bit,
    /// and samples elsewhere are not defined. The mask is made in the C_n buffer before the box
    /// filter needs it.
    pub fn build_near_with<R: Runner>(
        runner: &mut R,
        params: &WaterGridParams,
        water: &WaterView,
        bufs: WaterGridBuffers<'a>,
        vorticity: bool,
        points: [&[f32]; 3],
    ) -> Result<(Self, WaterGridStats)> {
        let near = Some(points);
        crate::pipeline::build_water_grid(runner, params, water, bufs, vorticity, near, |_, _| {})
    }

    /// The water at each point (METHOD §8, §7, §9a; see the module docs) into `out`; ω when
    /// `out.vorticity` is given, η when `out.eta` is (which needs [`Self::omega`]). Errors on
    /// mismatched lengths, on `out.angular` (METHOD §13 needs the particle sampler) and on η
    /// without A_n.
    pub fn sample(&self, points: [&[f32]; 3], out: &mut SamplesMut) -> Result<SampleStats> {
        out.check(points)?;
        if out.angular.is_some() {
            return Err(Error::InvalidParam {
                name: "SamplesMut::angular",
                value: 0.0,
                expected: "None with the grid sampler (METHOD §13 needs the particle sampler)",
            });
        }
        if out.eta.is_some() && self.omega.is_none() {
            return Err(Error::InvalidParam {
                name: "SamplesMut::eta",
                value: 0.0,
                expected: "a grid with its node vorticity (WaterGrid::build with vorticity)",
            });
        }
        match (out.vorticity.is_some(), out.eta.is_some()) {
            (false, false) => Ok(self.sample_all::<false, false>(points, out)),
            (true, false) => Ok(self.sample_all::<true, false>(points, out)),
            (false, true) => Ok(self.sample_all::<false, true>(points, out)),
            (true, true) => Ok(self.sample_all::<true, true>(points, out)),
        }
    }

    fn sample_all<const VORT: bool, const ETA: bool>(
        &self,
        points: [&[f32]; 3],
        out: &mut SamplesMut,
    ) -> SampleStats {
        let k = Finish::new(self);
        let mut stats = SampleStats { queries: points[0].len(), ..SampleStats::default() };
        let n = points[0].len();
        let mut i = 0;
        while i + <Wide as Lane>::WIDTH <= n {
            self.sample_lanes::<Wide, VORT, ETA>(&k, points, i, out, &mut stats);
            i += <Wide as Lane>::WIDTH;
        }
        for i in i..n {
            self.sample_lanes::<f32, VORT, ETA>(&k, points, i, out, &mut stats);
        }
        stats
    }

    /// Points `i..i + L::WIDTH`, one per lane. The corners of every lane's cell are read in
    /// pairs along x; each pair's values are copied side by side (a transposed gather: the
    /// eight points' cache misses overlap instead of queueing behind each point's arithmetic)
    /// and interpolated in lanes: per corner in the order (z, y, x), `[value, ∂x, ∂y, ∂z]` of
    /// `[Mx, My, Mz, m, A]` and C, the same operations per lane whatever `L`, so a point's
    /// sample does not depend on which lane or tail it falls in.
    #[inline(always)]
    fn sample_lanes<L: Lane, const VORT: bool, const ETA: bool>(
        &self,
        k: &Finish,
        points: [&[f32]; 3],
        i: usize,
        out: &mut SamplesMut,
        stats: &mut SampleStats,
    ) {
        let g = &self.geometry;
        // Lanes outside the nodes read the cell at node 0 (always there) and are masked.
        let mut base = [0usize; 8];
        let mut frac = [[0.0f32; 8]; 3];
        let mut inside = [0.0f32; 8];
        if L::WIDTH == 8 {
            for half in 0..2 {
                let at = i + 4 * half;
                let p = points.map(|c| <[f32; 4]>::try_from(&c[at..at + 4]).expect("four points"));
                let (b, f, bits) = g.locate4(p);
                for l in 0..4 {
                    let lane = 4 * half + l;
                    base[lane] = b[l];
                    (0..3).for_each(|a| frac[a][lane] = f[a][l]);
                    inside[lane] = (bits >> l & 1) as f32;
                }
            }
        } else {
            for lane in 0..L::WIDTH {
                let p = points.map(|c| c[i + lane]);
                if let Some((b, f)) = g.locate(p) {
                    base[lane] = g.index(b[0], b[1], b[2]);
                    for a in 0..3 {
                        frac[a][lane] = f[a] as f32;
                    }
                    inside[lane] = 1.0;
                }
            }
        }
        let (row, plane) = (g.dims[0] as usize, g.plane());
        let om = self.omega.unwrap_or(&[]);
        // A cell's corners lie in nodes b..b + span of its base node b, in pairs along x at
        // offsets 0, row, plane and plane + row: one slice per lane and array, bounds-checked
        // once, and the pairs' checks against span do not depend on the lane, so the compiler
        // can make them once per group instead of once per lane and pair.
        let span = plane + row + 2;
        // Per lane: [nodes, C, A] from the cell's base node.
        let mut cells = [[&[][..]; 3]; 8];
        for (cell, &b) in cells.iter_mut().zip(&base).take(L::WIDTH) {
            *cell = [
                &self.nodes[NODE_FLOATS * b..][..NODE_FLOATS * span],
                &self.count[b..][..span],
                if ETA { &om[b..][..span] } else { &[][..] },
            ];
        }
        let s = L::splat;
        let zero = s(0.0);
        let f = frac.map(|f| L::load(&f));
        let w = f.map(|f| [s(1.0) - f, f]);
        let inv = g.inv_spacing as f32;
        let dw = [s(-inv), s(inv)];
        let mut acc = [[zero; NODE_FLOATS + 1]; 4];
        let mut count = zero;
        // Pair = 2·dz + dy, read and interpolated before the next: no array of all eight
        // corners to zero first (1.5 KB per group of eight points).
        for pair in 0..4 {
            let (dz, dy) = (pair >> 1, pair & 1);
            let offset = dz * plane + dy * row;
            let pair_at = |lane: usize| -> &[f32; 2 * NODE_FLOATS] {
                let [nodes, _, _] = cells[lane];
                nodes[NODE_FLOATS * offset..][..2 * NODE_FLOATS].try_into().expect("pair")
            };
            // [NODE_FLOATS·dx + q][lane]. Without AVX wide's transpose is per element, slower
            // than the moves of the other branch.
            let mut nodes = [[0.0f32; 8]; 2 * NODE_FLOATS];
            if L::WIDTH == 8 && cfg!(target_feature = "avx") {
                // Eight lanes' pairs [Mx, My, Mz, m] × 2 transposed in registers.
                let t = f32x8::transpose(core::array::from_fn(|l| f32x8::from(*pair_at(l))));
                for (n, t) in nodes.iter_mut().zip(t) {
                    *n = t.to_array();
                }
            } else {
                for lane in 0..L::WIDTH {
                    for (n, &v) in nodes.iter_mut().zip(pair_at(lane)) {
                        n[lane] = v;
                    }
                }
            }
            // [C at dx = 0, 1; A at dx = 0, 1][lane].
            let mut extra = [[0.0f32; 8]; 4];
            for (lane, [_, count, om]) in cells.iter().enumerate().take(L::WIDTH) {
                let count: &[f32; 2] = count[offset..][..2].try_into().expect("pair");
                (0..2).for_each(|dx| extra[dx][lane] = count[dx]);
                if ETA {
                    let om: &[f32; 2] = om[offset..][..2].try_into().expect("pair");
                    (0..2).for_each(|dx| extra[2 + dx][lane] = om[dx]);
                }
            }
            let (yz, dyz, ydz) = (w[1][dy] * w[2][dz], dw[dy] * w[2][dz], w[1][dy] * dw[dz]);
            for dx in 0..2 {
                // Weights of the corner's value and of its gradient along x, y and z.
                let kq = [w[0][dx] * yz, dw[dx] * yz, w[0][dx] * dyz, w[0][dx] * ydz];
                for c in 0..NODE_FLOATS {
                    let vc = L::load(&nodes[NODE_FLOATS * dx + c]);
                    for q in 0..4 {
                        acc[q][c] = acc[q][c] + vc * kq[q];
                    }
                }
                count = count + kq[0] * L::load(&extra[dx]);
                if ETA {
                    let an = L::load(&extra[2 + dx]);
                    for q in 0..4 {
                        acc[q][NODE_FLOATS] = acc[q][NODE_FLOATS] + kq[q] * an;
                    }
                }
            }
        }

        let [val, gx, gy, gz] = acc;
        let m = val[3];
        let located = L::load(&inside).gt(zero);
        let ok = located & m.gt(s(MIN_MASS));
        let keep = |x: L| L::select(ok, x, zero);
        let vel = [val[0] / m, val[1] / m, val[2] / m];
        for (col, v) in out.vel.iter_mut().zip(vel) {
            keep(v).store(&mut col[i..]);
        }
        keep(m).store(&mut out.weight[i..]);
        let bits = L::bits(ok);
        let per_box = count * s(k.count_per_box);
        for lane in 0..L::WIDTH {
            let has_mass = bits >> lane & 1 != 0;
            out.count[i + lane] = if has_mass { round_count(per_box.lane(lane)) } else { 0 };
        }
        if VORT || ETA {
            let kg = s(k.kg);
            let grad = [gx, gy, gz];
            let wv = grid_vorticity(kg, |a, q| grad[a][q], vel);
            if VORT && let Some(cols) = &mut out.vorticity {
                for (col, v) in cols.iter_mut().zip(wv) {
                    keep(v).store(&mut col[i..]);
                }
            }
            if ETA && let Some(cols) = &mut out.eta {
                let wm = (wv[0] * wv[0] + wv[1] * wv[1] + wv[2] * wv[2]).sqrt();
                let eta = [
                    kg * (gx[4] - wm * gx[3]),
                    kg * (gy[4] - wm * gy[3]),
                    kg * (gz[4] - wm * gz[3]),
                ];
                for (col, v) in cols.iter_mut().zip(eta) {
                    keep(v).store(&mut col[i..]);
                }
            }
        }
        stats.candidates += 8 * L::bits(located).count_ones() as usize;
        stats.empty += L::WIDTH - bits.count_ones() as usize;
    }
}

/// `libm::roundf(x) as u32` (half away from zero, saturating, NaN → 0) without the call:
/// for 0 ≤ x < 2²⁴ the fraction x − ⌊x⌋ is exact, and above every f32 is an integer.
#[inline(always)]
fn round_count(x: f32) -> u32 {
    let t = x as u32;
    t.saturating_add((x - t as f32 >= 0.5) as u32)
}

/// The constants of the finishing step.
struct Finish {
    /// κ_g = V/g³.
    kg: f32,
    /// Particles within h_k per unit of interpolated C, (4π/3)(h_k/g)³/27.
    count_per_box: f32,
}

impl Finish {
    fn new(grid: &WaterGrid) -> Self {
        let g = grid.geometry.spacing;
        let h = grid.params.support as f64 / g;
        Self {
            kg: grid.params.volume_factor(g) as f32,
            count_per_box: (4.0 / 3.0 * core::f64::consts::PI * h * h * h / 27.0) as f32,
        }
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::{WaterGridGeometry, round_count};
    use std::vec::Vec;

    /// `slabs8` gives `slab_of` for every height of a valid particle: on the half-node planes
    /// where the nearest node changes and one ulp either side, and below the second node and
    /// above the third-last (the clamps; a valid particle lies inside the grid).
    #[test]
    fn slabs8_is_slab_of_in_every_lane() {
        let g = WaterGridGeometry {
            origin: [0.0, 0.0, -1.5],
            spacing: 0.25,
            inv_spacing: 4.0,
            dims: [6, 6, 23],
        };
        let mut z = Vec::new();
        for k in -3..=27 {
            let c = (g.origin[2] + 0.25 * (k as f64 - 0.5)) as f32;
            let up =
                |x: f32| f32::from_bits(if x > 0.0 { x.to_bits() + 1 } else { x.to_bits() - 1 });
            let down = |x: f32| -up(-x);
            z.extend([c, up(c), down(c), c + 0.1]);
        }
        z.extend([-100.0, 100.0, -0.0, 0.0, f32::MIN_POSITIVE]);
        while z.len() % 8 != 0 {
            z.push(0.3);
        }
        for c in z.chunks_exact(8) {
            let got = g.slabs8(c.try_into().expect("eight"));
            for (l, &h) in c.iter().enumerate() {
                assert_eq!(got[l] as usize, g.slab_of(h), "z = {h}");
            }
        }
    }

    /// `locate4` gives `locate`'s cell index, fractions and inside bit for every point,
    /// including points exactly on the first and last node planes and one ulp either side.
    #[test]
    fn locate4_is_locate_in_every_lane() {
        let g = WaterGridGeometry {
            origin: [-1.0, 0.5, 2.0],
            spacing: 0.25,
            inv_spacing: 4.0,
            dims: [7, 9, 12],
        };
        let mut coords: [[f32; 12]; 3] = [[0.0; 12]; 3];
        for (a, c) in coords.iter_mut().enumerate() {
            let (lo, hi) =
                (g.origin[a] as f32, (g.origin[a] + 0.25 * (g.dims[a] - 1) as f64) as f32);
            let step = |x: f32, up: bool| {
                f32::from_bits(if (x > 0.0) == up { x.to_bits() + 1 } else { x.to_bits() - 1 })
            };
            *c = [
                lo,
                step(lo, false),
                step(lo, true),
                hi,
                step(hi, false),
                step(hi, true),
                (lo + hi) / 2.0,
                f32::NAN,
                f32::INFINITY,
                f32::NEG_INFINITY,
                1e30,
                lo + 0.3,
            ];
        }
        let n = coords[0].len();
        for p in 0..n * n * n {
            let q = [p % n, p / n % n, p / (n * n)];
            let pts: [[f32; 4]; 3] = core::array::from_fn(|a| {
                core::array::from_fn(|l| coords[a][(q[a] + 5 * l * (a + 1)) % n])
            });
            let (base, frac, bits) = g.locate4(pts);
            for l in 0..4 {
                let one = [pts[0][l], pts[1][l], pts[2][l]];
                match g.locate(one) {
                    Some((b, f)) => {
                        assert_eq!(bits >> l & 1, 1, "{one:?}");
                        assert_eq!(base[l], g.index(b[0], b[1], b[2]), "{one:?}");
                        for a in 0..3 {
                            assert_eq!(frac[a][l].to_bits(), (f[a] as f32).to_bits(), "{one:?}");
                        }
                    }
                    None => assert_eq!((bits >> l & 1, base[l]), (0, 0), "{one:?}"),
                }
            }
        }
    }

    /// `round_count` is `libm::roundf(x) as u32` on edge values and every 2¹¹-th bit pattern.
    #[test]
    fn round_count_is_roundf_cast() {
        let edges = [0.0f32, -0.0, 0.5, 0.499_999_97, 1.5, 2.5, 8_388_607.5, 16_777_215.0];
        let more = [4_294_967_040.0, 4_294_967_296.0, 1e30, f32::INFINITY, f32::NAN, -0.7, -3e9];
        let bits = (0..=u32::MAX).step_by(1 << 11).map(f32::from_bits);
        for x in edges.into_iter().chain(more).chain(bits) {
            assert_eq!(round_count(x), libm::roundf(x) as u32, "{x:e}");
        }
    }
}
