//! Screen-space foam density (METHOD §10): hidden ageing, redundancy removal and clump
//! spreading, from the number of foam particles projected onto the node grid.
//!
//! Every frame, for each live foam particle f:
//!
//! 1. **Project** f (eq. 1–2) to (xp, yp, zp). It is *outside* when it is behind the camera,
//!    a projected value is not finite or its nearest node is off the grid; otherwise it is
//!    *visible* when zp ≤ Z + ε_z, with Z the depth at its nearest node (the surface test of
//!    [`crate::advect`]; an empty node has Z = +∞), and *hidden* when not. Hidden foam ages
//!    faster: life −= (λ_hidden − 1)·dt, never below 0 (the lifetime stage deletes life ≤ 0).
//!    Outside foam is left alone: it is not under the water, and the camera may turn to it.
//! 2. A visible particle with life ≤ T_out (`fade_out`) is already **fading**: it neither
//!    counts nor is tested. Otherwise particles removed with a fade keep counting during their
//!    fade and make the stage remove their neighbours too (over-removal): with ρ_max = 4 and a
//!    clump of 8, half fade, and next frame the 4 survivors would still see ρ_f ≈ 8. The
//!    visible, non-fading particles are *counted*.
//! 3. **Density** ρ_ij = Σ_f K(q) over counted f, q = |(ih, jh) − (xp, yp)|/r_s,
//!    K(q) = (1 − q²)³ for q < 1, r_s = `density_radius`·h, so one isolated particle gives
//!    ρ = 1 on its centre. ρ_f is the bilinear read of ρ at (xp, yp) (nodes clamped to the
//!    grid).
//! 4. **Removal** of counted particles ([`DensityRemoval`]): `Random` removes f with
//!    probability 1 − ρ_max/ρ_f (when ρ_f > ρ_max) from the hash of (seed, frame, id);
//!    `RandomNewFirst` splats the counted particles of age 0 (no frame has shown them) into a
//!    second grid ρ_new as well and reads it back bilinearly (ρ_shown = ρ_f − ρ_new): a new
//!    particle is removed with probability 1 − max(ρ_max − ρ_shown, 0)/ρ_new, a shown one with
//!    1 − ρ_max/ρ_shown (when ρ_shown > ρ_max), from the same hash, so the expected density
//!    left is ρ_max as with `Random` but foam that has appeared keeps its place;
//!    `KeepLongest { per_node: N }` keeps, among the counted particles whose nearest node is
//!    the same, the N with the longest remaining life (ties: lower id) and removes the rest.
//!    "Remove" fades (life ← min(life, T_out), counted as `faded`) when `removal_fade`, else
//!    deletes the particle from the pool by stable compaction (`removed`). A removed particle
//!    of age 0 (emitted this frame) does not fade: no picture or file has shown it, its
//!    fade-in alpha is 0, and a fade of T_out would only make it appear as its fade-in
//!    rises. Its life is set to 0 (`unseen`) and the lifetime stage deletes it.
//! 5. **Spreading** of the counted particles that stay (not those step 4 deletes at once or
//!    as unseen: nothing reads their positions again, and at the defaults they are most of
//!    the counted foam, whose ∇ρ and back-projections this saves): Δs = −λ_ρ·h·∇ρ/(ρ_f + 1)
//!    in pixels, ∇ρ per pixel by central differences of the bilinear field one node spacing
//!    either side; the world
//!    displacement is Δx = Q(xp + Δsx, yp + Δsy, zp) − Q(xp, yp, zp) (eq. 7–8, the difference
//!    of two back-projections, so there is no round-trip drift); x += Δx and, when k_v > 0 and
//!    dt > 0, v += (k_v/dt)·Δx. A particle whose Δs is 0 is not written, so λ_ρ = 0 leaves
//!    positions and velocities bit-identical.
//! 6. Nothing non-finite is written: a particle whose new position or velocity is not finite
//!    keeps its old one and is counted in [`DensityStats::guarded`].
//!
//! dt is clamped to `max_dt` as in the other foam stages.
//!
//! ## Phases
//!
//! [`density`] runs everything on one thread. A threaded driver runs the same phases:
//! [`project_range`] over disjoint particle ranges, [`splat_rows`] over disjoint row bands
//! (each band visits every counted particle in index order and writes only its rows, so every
//! node sums its particles in index order whatever the banding), [`keep_longest`] (one
//! task), [`adjust_range`] over disjoint particle ranges (ρ is read-only there) and
//! [`compact`]; any split gives the bits of [`density`].
//!
//! ## Tolerance contract
//!
//! The fast path performs the operations of [`crate::reference::density::density`]`::<f32>` in the
//! same order (the projection, the ρ and ∇ρ read-back where three or more of eight particles
//! are counted, and the spreading arithmetic in lanes; the grid reads and the hash per lane;
//! ρ summed per node in particle index order), so the pool, the scratch
//! columns, ρ and the stats are bit-identical to it, for any particle chunking and row
//! banding. Against `reference::<f64>` (which rounds to f32 where it stores, so its xp, yp, zp
//! and ρ columns are f32 too): ρ_f agrees to a relative 2⁻²⁰; states agree except for
//! particles on a rounding tie of the node look-up, the screen edge or zp = Z + ε_z; removal
//! decisions agree except for those ties and for Random draws u within 2⁻²⁰ of
//! 1 − ρ_max/ρ_f; and moved positions agree to 2⁻¹⁸ of the distance to the camera (the f32
//! back-projection of eq. 7–8 carries about 2⁻²⁰ of it), velocities to k_v/dt times that.

use crate::advect::{AdvectConsts, NO_NODE, nodes_lanes};
use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::foam::{FoamColumns, FoamPool, FoamView};
use crate::grid::{Maps, ScreenGrid};
use crate::lane::{Lane, Wide, ones};
use crate::params::{DensityRemoval, Params};
use crate::real::Real;
use crate::rng;
use crate::splat::SplatConsts;

/// Stream domain of the removal numbers (METHOD §10 step 4); the stream id is the particle id.
pub const DOMAIN_DENSITY: u64 = 4;

/// f32 scratch columns per foam particle: xp, yp, zp and ρ_f.
pub const DENSITY_F32_COLUMNS: usize = 4;
/// u32 scratch columns per foam particle: the state and the KeepLongest order.
pub const DENSITY_U32_COLUMNS: usize = 2;

/// State of a particle outside the screen or behind the camera.
pub const STATE_OUTSIDE: u32 = u32::MAX;
/// State of a particle hidden under the visible water surface.
pub const STATE_HIDDEN: u32 = u32::MAX - 1;
/// State of a visible particle that is already fading (life ≤ T_out).
pub const STATE_FADING: u32 = u32::MAX - 2;
/// Bit set in the state of a counted particle chosen for removal.
pub const STATE_REMOVE: u32 = 1 << 30;
/// Bit set, under [`DensityRemoval::RandomNewFirst`] only, in the state of a counted particle
/// no frame has shown yet (age 0): it is splatted into ρ_new as well.
pub const STATE_NEW: u32 = 1 << 29;
/// A state below this is a counted particle: its nearest node index (< [`crate::MAX_NODES`]),
/// possibly with [`STATE_REMOVE`] and [`STATE_NEW`].
pub const STATE_COUNTED_BELOW: u32 = 1 << 31;

/// Whether `state` is that of a counted particle.
#[inline]
pub fn is_counted(state: u32) -> bool {
    state < STATE_COUNTED_BELOW
}

/// What the density stage did (METHOD §10). Counts are particles; sums over disjoint
/// particle ranges with [`DensityStats::merge`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DensityStats {
    /// Visible particles (zp ≤ Z + ε_z), fading ones included.
    pub visible: usize,
    /// Particles hidden under the visible surface (aged λ_hidden times faster).
    pub hidden: usize,
    /// Particles behind the camera, off the grid or with a non-finite projection.
    pub outside: usize,
    /// Visible particles already fading (life ≤ T_out): not counted, not tested.
    pub fading: usize,
    /// Visible, non-fading particles: they make ρ and are tested, and those that stay spread.
    pub counted: usize,
    /// Removed particles that were set to fade out (life ← T_out).
    pub faded: usize,
    /// Removed particles no frame had shown yet (age 0), set to life 0 instead of fading
    /// (`removal_fade` on): the lifetime stage deletes them and counts them among the dead.
    pub unseen: usize,
    /// Removed particles deleted from the pool (`removal_fade` off).
    pub removed: usize,
    /// Counted particles that stay and were moved by the spreading (Δs ≠ 0).
    pub spread: usize,
    /// Particles whose new position or velocity was not finite and were left unchanged.
    pub guarded: usize,
    /// Largest ρ_f over the counted particles (0 when none).
    pub max_density: f32,
}

impl DensityStats {
    /// Sums counts of disjoint particle ranges (the maximum of `max_density`).
    pub fn merge(self, o: Self) -> Self {
        Self {
            visible: self.visible + o.visible,
            hidden: self.hidden + o.hidden,
            outside: self.outside + o.outside,
            fading: self.fading + o.fading,
            counted: self.counted + o.counted,
            faded: self.faded + o.faded,
            unseen: self.unseen + o.unseen,
            removed: self.removed + o.removed,
            spread: self.spread + o.spread,
            guarded: self.guarded + o.guarded,
            max_density: self.max_density.max(o.max_density),
        }
    }

    /// Counts one particle's [`LifeChange`].
    #[inline]
    pub fn count(&mut self, change: LifeChange) {
        self.faded += (change == LifeChange::Faded) as usize;
        self.unseen += (change == LifeChange::Unseen) as usize;
    }
}

/// The per-particle scratch columns of the stage, all of the same length.
#[derive(Debug)]
pub struct DensityColumnsMut<'a> {
    /// xp (pixels).
    pub xp: &'a mut [f32],
    /// yp (pixels).
    pub yp: &'a mut [f32],
    /// zp = z'.
    pub zp: &'a mut [f32],
    /// ρ_f, the bilinear density at (xp, yp) (counted particles only).
    pub rho_f: &'a mut [f32],
    /// The state: a node index for counted particles, else a `STATE_*` code.
    pub state: &'a mut [u32],
}

impl<'a> DensityColumnsMut<'a> {
    /// Length of the columns.
    pub fn len(&self) -> usize {
        self.state.len()
    }

    /// Whether the columns are empty.
    pub fn is_empty(&self) -> bool {
        self.state.is_empty()
    }

    /// The first `len` entries (at most the length).
    pub fn prefix(&mut self, len: usize) -> DensityColumnsMut<'_> {
        DensityColumnsMut {
            xp: &mut self.xp[..len],
            yp: &mut self.yp[..len],
            zp: &mut self.zp[..len],
            rho_f: &mut self.rho_f[..len],
            state: &mut self.state[..len],
        }
    }

    /// Splits the columns at `mid` (for disjoint per-thread particle ranges).
    pub fn split_at(self, mid: usize) -> (DensityColumnsMut<'a>, DensityColumnsMut<'a>) {
        let (xp0, xp1) = self.xp.split_at_mut(mid);
        let (yp0, yp1) = self.yp.split_at_mut(mid);
        let (zp0, zp1) = self.zp.split_at_mut(mid);
        let (r0, r1) = self.rho_f.split_at_mut(mid);
        let (s0, s1) = self.state.split_at_mut(mid);
        (
            DensityColumnsMut { xp: xp0, yp: yp0, zp: zp0, rho_f: r0, state: s0 },
            DensityColumnsMut { xp: xp1, yp: yp1, zp: zp1, rho_f: r1, state: s1 },
        )
    }

    /// Read-only view of the columns.
    pub fn view(&self) -> DensityColumns<'_> {
        DensityColumns {
            xp: self.xp,
            yp: self.yp,
            zp: self.zp,
            rho_f: self.rho_f,
            state: self.state,
        }
    }
}

/// Read-only view of [`DensityColumnsMut`].
#[derive(Clone, Copy, Debug)]
pub struct DensityColumns<'a> {
    /// xp (pixels).
    pub xp: &'a [f32],
    /// yp (pixels).
    pub yp: &'a [f32],
    /// zp = z'.
    pub zp: &'a [f32],
    /// ρ_f.
    pub rho_f: &'a [f32],
    /// The state.
    pub state: &'a [u32],
}

/// The caller's scratch memory for the stage (see [`DensityBuffers::carve`]).
#[derive(Debug)]
pub struct DensityBuffers<'a> {
    /// The grid the buffers were carved for.
    pub grid: ScreenGrid,
    /// ρ per node, row-major nx × ny.
    pub rho: &'a mut [f32],
    /// `RandomNewFirst`: ρ_new, the part of ρ from foam no frame has shown yet, per node.
    pub rho_new: &'a mut [f32],
    /// Per-particle columns, each of the foam capacity.
    pub cols: DensityColumnsMut<'a>,
    /// KeepLongest: per-node counters of the counting sort, one per node.
    pub cell_start: &'a mut [u32],
    /// KeepLongest: counted particle indices sorted by node, of the foam capacity.
    pub order: &'a mut [u32],
}

impl<'a> DensityBuffers<'a> {
    /// Carves the buffers for `grid` and `foam_capacity` particles: `f32_block` holds
    /// [`DENSITY_F32_COLUMNS`]·capacity entries, `u32_block` [`DENSITY_U32_COLUMNS`]·capacity,
    /// `rho` two entries per node (ρ and ρ_new), `cell_start` one. Longer slices are cut.
    /// Errors with [`Error::BufferTooSmall`] naming the short buffer.
    pub fn carve(
        grid: &ScreenGrid,
        foam_capacity: usize,
        f32_block: &'a mut [f32],
        u32_block: &'a mut [u32],
        rho: &'a mut [f32],
        cell_start: &'a mut [u32],
    ) -> Result<Self> {
        let cap = foam_capacity;
        let nodes = grid.nodes();
        for (buffer, needed, got) in [
            ("density.f32", DENSITY_F32_COLUMNS * cap, f32_block.len()),
            ("density.u32", DENSITY_U32_COLUMNS * cap, u32_block.len()),
            ("density.rho", 2 * nodes, rho.len()),
            ("density.cell_start", nodes, cell_start.len()),
        ] {
            if got < needed {
                return Err(Error::BufferTooSmall { buffer, needed, got });
            }
        }
        let (xp, r) = f32_block.split_at_mut(cap);
        let (yp, r) = r.split_at_mut(cap);
        let (zp, r) = r.split_at_mut(cap);
        let rho_f = &mut r[..cap];
        let (state, r) = u32_block.split_at_mut(cap);
        let order = &mut r[..cap];
        let (rho, rho_new) = rho[..2 * nodes].split_at_mut(nodes);
        Ok(Self {
            grid: *grid,
            rho,
            rho_new,
            cols: DensityColumnsMut { xp, yp, zp, rho_f, state },
            cell_start: &mut cell_start[..nodes],
            order,
        })
    }

    /// Foam particles the buffers hold.
    pub fn capacity(&self) -> usize {
        self.cols.len()
    }
}

/// Per-frame constants of the stage in precision `R`, shared by the fast path and the
/// reference.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DensityConsts<R> {
    /// Projection, back-projection and nearest-node look-up (those of the advection).
    pub geom: AdvectConsts<R>,
    /// The footprint ranges (those of the splat).
    pub span: SplatConsts<R>,
    /// r_s = `density_radius`·h in pixels.
    pub radius: R,
    /// 1/r_s².
    pub inv_radius2: R,
    /// 1/(2h), the central-difference factor.
    pub inv_two_h: R,
    /// ρ_max.
    pub max: R,
    /// λ_ρ·h, pixels.
    pub spread: R,
    /// k_v/dt (0 when k_v = 0 or dt = 0).
    pub velocity: R,
    /// (λ_hidden − 1)·dt.
    pub hidden_extra: R,
    /// T_out.
    pub fade_out: R,
    /// The removal rule.
    pub removal: DensityRemoval,
    /// Removal fades instead of deleting.
    pub removal_fade: bool,
    /// [`rng::frame_key`] of the removal numbers.
    pub frame_key: u64,
}

impl<R: Real> DensityConsts<R> {
    /// Constants for frame `frame` of `dt` seconds. Errors on invalid parameters, a bad dt,
    /// or an r_s whose square over- or underflows.
    pub fn new(camera: &Camera, params: &Params, frame: u64, dt: f32) -> Result<Self> {
        let geom = AdvectConsts::<R>::new(camera, params, params.speed_scale, frame, dt)?;
        let g = camera.grid();
        let f = R::from_f32;
        let h = f(g.spacing);
        let radius = f(params.density_radius) * h;
        let inv_radius2 = R::ONE / (radius * radius);
        if !(inv_radius2.is_finite() && inv_radius2 > R::ZERO) {
            return Err(Error::InvalidParam {
                name: "density_radius·spacing",
                value: params.density_radius as f64 * g.spacing as f64,
                expected: "a radius whose square is a normal f32 (about 1e-19 to 1e19 px)",
            });
        }
        let dt = geom.dt;
        let kv = f(params.density_velocity);
        Ok(Self {
            geom,
            span: SplatConsts { grid: g, spacing: h, radius_z: R::ZERO },
            radius,
            inv_radius2,
            inv_two_h: R::ONE / (f(2.0) * h),
            max: f(params.density_max),
            spread: f(params.density_spread) * h,
            velocity: if kv > R::ZERO && dt > R::ZERO { kv / dt } else { R::ZERO },
            hidden_extra: (f(params.hidden_ageing) - R::ONE) * dt,
            fade_out: f(params.fade_out),
            removal: params.density_removal,
            removal_fade: params.removal_fade,
            frame_key: rng::frame_key(params.seed, DOMAIN_DENSITY, frame),
        })
    }

    /// Steps 1–2: the state of a particle of remaining life `life` and age `age` projected to
    /// `s` (`None` behind the camera).
    #[inline]
    pub fn classify(&self, maps: &Maps, s: Option<[R; 3]>, life: R, age: R) -> u32 {
        let Some([xp, yp, zp]) = s else { return STATE_OUTSIDE };
        if !(xp.is_finite() && yp.is_finite() && zp.is_finite()) {
            return STATE_OUTSIDE;
        }
        let Some(n) = self.geom.node(xp, yp) else { return STATE_OUTSIDE };
        self.state_at(maps, n, zp, life, age)
    }

    /// Step 1–2's state of a particle at depth `zp`, of life `life` and age `age`, whose
    /// nearest node is `n`.
    #[inline]
    pub fn state_at(&self, maps: &Maps, n: usize, zp: R, life: R, age: R) -> u32 {
        if !(zp <= R::from_f32(maps.depth[n]) + self.geom.tolerance) {
            STATE_HIDDEN
        } else if life <= self.fade_out {
            STATE_FADING
        } else if self.removal == DensityRemoval::RandomNewFirst && !(age > R::ZERO) {
            n as u32 | STATE_NEW
        } else {
            n as u32
        }
    }

    /// K(q) of a node `(dx, dy)` pixels from a particle: (1 − q²)³ for q < 1, else 0.
    #[inline]
    pub fn kernel(&self, dx: R, dy: R) -> R {
        let q2 = (dx * dx + dy * dy) * self.inv_radius2;
        if q2 < R::ONE {
            let t = R::ONE - q2;
            t * t * t
        } else {
            R::ZERO
        }
    }

    /// The bilinear read of `rho` (nx × ny nodes) at pixel (x, y), clamped to the grid.
    #[inline]
    pub fn bilinear(&self, rho: &[f32], x: R, y: R) -> R {
        let (nx, ny) = self.geom.nodes;
        let h = self.geom.screen[2];
        let axis = |v: R, n: usize| {
            let top = R::from_usize(n - 1);
            let u = v / h;
            let u = if u > top {
                top
            } else if u > R::ZERO {
                u
            } else {
                R::ZERO
            };
            let i = (u.floor_i64() as usize).min(n.saturating_sub(2));
            let t = u - R::from_usize(i);
            (i, (i + 1).min(n - 1), t)
        };
        let (i0, i1, tx) = axis(x, nx);
        let (j0, j1, ty) = axis(y, ny);
        let at = |i: usize, j: usize| R::from_f32(rho[j * nx + i]);
        let one = R::ONE;
        let lo = (one - tx) * at(i0, j0) + tx * at(i1, j0);
        let hi = (one - tx) * at(i0, j1) + tx * at(i1, j1);
        (one - ty) * lo + ty * hi
    }

    /// Steps 3 and 5's inputs: ρ_f and ∇ρ (per pixel) at (xp, yp).
    #[inline]
    pub fn sample(&self, rho: &[f32], xp: R, yp: R) -> [R; 3] {
        let [gx, gy] = self.gradient(rho, xp, yp);
        [self.bilinear(rho, xp, yp), gx, gy]
    }

    /// Step 5's ∇ρ (per pixel) at (xp, yp): central differences of the bilinear field one
    /// node spacing either side.
    #[inline]
    pub fn gradient(&self, rho: &[f32], xp: R, yp: R) -> [R; 2] {
        let h = self.geom.screen[2];
        let b = |x, y| self.bilinear(rho, x, y);
        let gx = (b(xp + h, yp) - b(xp - h, yp)) * self.inv_two_h;
        let gy = (b(xp, yp + h) - b(xp, yp - h)) * self.inv_two_h;
        [gx, gy]
    }

    /// Whether this stage deletes the particle of state `st` and age `age`: counted, removed,
    /// and either deleted at once (`removal_fade` off, by [`compact`]) or never shown (age 0,
    /// [`LifeChange::Unseen`]). Step 5 does not spread it: nothing reads its position again.
    #[inline]
    pub fn deletes(&self, st: u32, age: R) -> bool {
        is_counted(st) && st & STATE_REMOVE != 0 && !(self.removal_fade && age > R::ZERO)
    }

    /// Step 4's random rules: whether the counted particle of state `st`, id `id` and density
    /// `rho_f` is removed. `Random` removes it with probability 1 − ρ_max/ρ_f; `RandomNewFirst`
    /// reads ρ_new (`rho_new`, only then) and removes new foam with probability
    /// 1 − max(ρ_max − ρ_shown, 0)/ρ_new and shown foam with 1 − ρ_max/ρ_shown,
    /// ρ_shown = ρ_f − ρ_new (see [`DensityRemoval::RandomNewFirst`]). The other rules remove
    /// nothing here.
    #[inline]
    pub fn random_remove(&self, st: u32, id: u32, rho_f: R, rho_new: impl FnOnce() -> R) -> bool {
        match self.removal {
            DensityRemoval::Random => self.thin(id, self.max, rho_f),
            DensityRemoval::RandomNewFirst => {
                let rho_new = rho_new();
                let shown = rho_f - rho_new;
                if st & STATE_NEW != 0 {
                    let room = if self.max > shown { self.max - shown } else { R::ZERO };
                    self.thin(id, room, rho_new)
                } else {
                    self.thin(id, self.max, shown)
                }
            }
            _ => false,
        }
    }

    /// Whether particle `id` goes when `keep` of a density `of` may stay: with probability
    /// 1 − keep/of from the hash of (seed, frame, id), never when `of` ≤ `keep`.
    #[inline]
    fn thin(&self, id: u32, keep: R, of: R) -> bool {
        if !(of > keep) {
            return false;
        }
        if keep == R::ZERO {
            // p = 1 − 0/of = 1 exceeds every u in [0, 1): no draw needed. This is new foam
            // where the shown foam alone reaches ρ_max, most of what RandomNewFirst removes.
            return true;
        }
        let p = R::ONE - keep / of;
        let u = R::from_f32(rng::unit(rng::stream_key(self.frame_key, id as u64), 0));
        u < p
    }

    /// Whether the spreading runs (λ_ρ > 0).
    #[inline]
    pub fn spreads(&self) -> bool {
        self.spread > R::ZERO
    }

    /// Step 1's hidden ageing, or step 4's fade of a removed particle: the new life of a
    /// particle of state `st`, life `life` and age `age`, and what was done to it.
    #[inline]
    pub fn age_or_fade(&self, st: u32, life: R, age: R) -> (R, LifeChange) {
        if st == STATE_HIDDEN && self.hidden_extra > R::ZERO {
            let l = life - self.hidden_extra;
            (if l > R::ZERO { l } else { R::ZERO }, LifeChange::Kept)
        } else if is_counted(st) && st & STATE_REMOVE != 0 && self.removal_fade {
            if age > R::ZERO {
                (if life < self.fade_out { life } else { self.fade_out }, LifeChange::Faded)
            } else {
                (R::ZERO, LifeChange::Unseen)
            }
        } else {
            (life, LifeChange::Kept)
        }
    }
}

/// What [`DensityConsts::age_or_fade`] did to a particle's life.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LifeChange {
    /// Nothing, or the faster ageing of hidden foam.
    Kept,
    /// Removed, and set to fade out: life ← min(life, T_out).
    Faded,
    /// Removed before any frame showed it (age 0, where the fade-in alpha is 0): life ← 0,
    /// so the lifetime stage deletes it. A fade could only make it appear.
    Unseen,
}

/// Errors unless `maps` and `bufs` fit `camera` and `bufs` holds `len` particles.
pub(crate) fn check(camera: &Camera, maps: &Maps, bufs: &DensityBuffers, len: usize) -> Result<()> {
    let grid = camera.grid();
    if maps.grid != grid || bufs.grid != grid {
        return Err(Error::WorkspaceMismatch {
            what: "screen grid of the density buffers or maps",
        });
    }
    if maps.depth.len() < grid.nodes() {
        return Err(Error::BufferTooSmall {
            buffer: "maps.depth",
            needed: grid.nodes(),
            got: maps.depth.len(),
        });
    }
    if bufs.capacity() < len {
        return Err(Error::BufferTooSmall {
            buffer: "density.f32",
            needed: DENSITY_F32_COLUMNS * len,
            got: DENSITY_F32_COLUMNS * bufs.capacity(),
        });
    }
    Ok(())
}

/// Runs every phase of the stage on one thread with the fast path (see the module docs) on
/// the live foam of `pool`, against the depth map of `maps`.
pub fn density(
    camera: &Camera,
    params: &Params,
    frame: u64,
    dt: f32,
    maps: &Maps,
    bufs: &mut DensityBuffers,
    pool: &mut FoamPool,
) -> Result<DensityStats> {
    let n = pool.len();
    check(camera, maps, bufs, n)?;
    let k = DensityConsts::<f32>::new(camera, params, frame, dt)?;
    let mut cols = bufs.cols.prefix(n);
    let mut stats = project_range(&k, maps, &pool.view(), &mut cols);
    splat_rows(&k, &cols.view(), 0, bufs.rho, bufs.rho_new, 0..n);
    if let DensityRemoval::KeepLongest { per_node } = k.removal {
        let v = pool.view();
        keep_longest(per_node, v.life, v.id, cols.state, bufs.cell_start, bufs.order);
    }
    let rho = [&*bufs.rho, &*bufs.rho_new];
    stats = stats.merge(adjust_range(&k, rho, &mut cols, &mut pool.live_mut()));
    stats.removed = compact(&k, cols.state, pool);
    Ok(stats)
}

/// Phase 1: projects the particles of `foam` and writes xp, yp, zp and the state of each
/// into `out` (of the same length); returns the visible / hidden / outside / fading /
/// counted counts.
pub fn project_range(
    k: &DensityConsts<f32>,
    maps: &Maps,
    foam: &FoamView,
    out: &mut DensityColumnsMut,
) -> DensityStats {
    debug_assert_eq!(out.len(), foam.len());
    let mut stats = DensityStats::default();
    let len = foam.len();
    let mut i = 0;
    while i + <Wide as Lane>::WIDTH <= len {
        project_lanes::<Wide>(k, maps, foam, out, i, &mut stats);
        i += <Wide as Lane>::WIDTH;
    }
    while i < len {
        project_lanes::<f32>(k, maps, foam, out, i, &mut stats);
        i += 1;
    }
    stats
}

#[inline(always)]
fn project_lanes<L: Lane>(
    k: &DensityConsts<f32>,
    maps: &Maps,
    foam: &FoamView,
    out: &mut DensityColumnsMut,
    i: usize,
    stats: &mut DensityStats,
) {
    let s = L::splat;
    let (x, y, z) = (L::load(&foam.x[i..]), L::load(&foam.y[i..]), L::load(&foam.z[i..]));
    // The arithmetic of AdvectConsts::project, in lanes.
    let row = |r: [f32; 4]| s(r[0]) * x + s(r[1]) * y + s(r[2]) * z + s(r[3]);
    let p = &k.geom.p;
    let (xc, yc, zc, w) = (row(p[0]), row(p[1]), row(p[2]), row(p[3]));
    let two_w = s(2.0) * w;
    let xp = s(k.geom.screen[0]) * (s(0.5) + xc / two_w);
    let yp = s(k.geom.screen[1]) * (s(0.5) + yc / two_w);
    xp.store(&mut out.xp[i..]);
    yp.store(&mut out.yp[i..]);
    zc.store(&mut out.zp[i..]);
    // DensityConsts::classify: the node in lanes, the depth test per lane.
    let on = w.gt(s(0.0)) & xp.finite() & yp.finite() & zc.finite();
    let node = nodes_lanes(&k.geom, [xp, yp, zc], on);
    // The group's part of each column, sliced once: the per-lane reads need no checks.
    let width = L::WIDTH;
    let (zp, state) = (&out.zp[i..i + width], &mut out.state[i..i + width]);
    let (life, age) = (&foam.life[i..i + width], &foam.age[i..i + width]);
    for (lane, &n) in node.iter().enumerate().take(L::WIDTH) {
        let st = if n == NO_NODE {
            STATE_OUTSIDE
        } else {
            k.state_at(maps, n as usize, zp[lane], life[lane], age[lane])
        };
        state[lane] = st;
        count_state(st, stats);
    }
}

/// Adds a particle of state `st` to the phase-1 counts.
#[inline]
pub(crate) fn count_state(st: u32, stats: &mut DensityStats) {
    match st {
        STATE_OUTSIDE => stats.outside += 1,
        STATE_HIDDEN => stats.hidden += 1,
        STATE_FADING => {
            stats.visible += 1;
            stats.fading += 1;
        }
        _ => {
            stats.visible += 1;
            stats.counted += 1;
        }
    }
}

/// Phase 2: ρ over node rows `row0 .. row0 + rho.len()/nx` (`rho` holds exactly those rows),
/// from the counted particles of `cols` among `particles` (indices in increasing order; every
/// counted particle whose kernel reaches these rows must be among them, e.g. `0..n`, or
/// [`band_particles`]), and under `RandomNewFirst` ρ_new over the same rows into
/// `rho_new` from the particles with [`STATE_NEW`] (left alone otherwise). Per particle, the
/// rows of its footprint that the kernel reaches, each in lanes of consecutive nodes (2.3×
/// fewer instructions than a scalar loop over the footprint at r_s = 2h).
pub fn splat_rows(
    k: &DensityConsts<f32>,
    cols: &DensityColumns,
    row0: usize,
    rho: &mut [f32],
    rho_new: &mut [f32],
    particles: impl Iterator<Item = usize>,
) {
    let nx = k.geom.nodes.0;
    let rows = rho.len() / nx;
    rho.fill(0.0);
    if k.removal == DensityRemoval::RandomNewFirst {
        rho_new[..rho.len()].fill(0.0);
    }
    if rows == 0 {
        return;
    }
    let h = k.span.spacing;
    let reach = |n| kernel_reach(k.radius, h, n);
    let (reach_x, reach_y) = (reach(nx), reach(k.geom.nodes.1));
    // A band also reads the band above's particles, most of which end above it: when
    // fl(yp + r_s) < fl((row0 − 4)·h), no row of the band is within r_s (the roundings move
    // the distance by far less than a row); this comparison skips them before the spans
    // (cheaper than filing them apart in bin_bands, which was tried: benches/RESULTS.md).
    let above = (row0 as f32 - 4.0) * h;
    let last_row = (row0 + rows - 1) as i64;
    for f in particles {
        if !is_counted(cols.state[f]) {
            continue;
        }
        let (xp, yp) = (cols.xp[f], cols.yp[f]);
        if yp + k.radius < above {
            continue;
        }
        // The nearest node, which the state of a counted particle holds.
        let node = cols.state[f] & (STATE_NEW - 1);
        let (jc, ic) = ((node / nx as u32) as i64, (node % nx as u32) as i64);
        let (j0, j1) = ((jc - reach_y).max(row0 as i64), (jc + reach_y).min(last_row));
        let (i0, i1) = ((ic - reach_x).max(0), (ic + reach_x).min(nx as i64 - 1));
        if j0 > j1 || i0 > i1 {
            continue;
        }
        let (j0, j1, i0, i1) = (j0 as usize, j1 as usize, i0 as usize, i1 as usize);
        // STATE_NEW is set under RandomNewFirst only, whose ρ_new was cleared above.
        let new = cols.state[f] & STATE_NEW != 0;
        // Every q² of row j is at least fl(fl(dy²)·(1/r_s²)) (rounding is monotonic), so a row
        // where that is ≥ 1 gets only zeros: the rows with some weight and their dy.
        let rows_hit = (j0..j1 + 1).filter_map(|j| {
            let dy = j as f32 * h - yp;
            (dy * dy * k.inv_radius2 < 1.0).then_some((j, dy))
        });
        let width = <Wide as Lane>::WIDTH;
        if i1 - i0 < width && i0 + width <= nx {
            // One lane group at i0 covers every row (splat_line's first and only step), and
            // its fl(dx²) is the same in every row: computed once.
            let dx = Wide::ramp(i0 as f32) * Wide::splat(h) - Wide::splat(xp);
            let dx2 = dx * dx;
            for (j, dy) in rows_hit {
                let w = kernel_lanes(k, dx2, dy);
                let at = (j - row0) * nx + i0;
                add_lanes(&mut rho[at..at + width], w);
                if new {
                    add_lanes(&mut rho_new[at..at + width], w);
                }
            }
            continue;
        }
        for (j, dy) in rows_hit {
            let at = (j - row0) * nx;
            if new {
                let lines = [&mut rho[at..][..nx], &mut rho_new[at..][..nx]];
                splat_line(k, lines, i0, i1, xp, dy);
            } else {
                splat_line(k, [&mut rho[at..][..nx]], i0, i1, xp, dy);
            }
        }
    }
}

/// How many nodes either side of a counted particle's nearest node (the one its state holds,
/// ⌊fl(fl(c/h) + 1/2)⌋ per axis, [`AdvectConsts::node`]), on an axis of `n` nodes of spacing
/// `h`, a density kernel of radius `radius` (r_s) can give weight: ⌈r_s/h + 1/2 + ε⌉ − 1. A
/// node with weight has q² < 1, so fl(fl(d²)·(1/r_s²)) < 1 for its distance
/// d = fl(fl(i·h) − c) along the axis, so |i − c/h| < r_s/h·(1 + 2⁻²¹) + |i|·2⁻²⁴ (the
/// roundings of fl(i·h), the difference and the square), and the nearest node is within
/// 1/2 + (|c/h| + 1)·3·2⁻²⁴ of c/h; ε = (n + 2r_s/h + 4)·2⁻²⁰ bounds both error terms with
/// room to spare. So the window holds every node the reference's [`SplatConsts::node_span`]
/// box gives weight to, and the splat over it has the same bits (the nodes outside get +0).
/// At r_s = 2h it is 5 nodes where the box has 7 or 8, and it needs no floating-point
/// division.
fn kernel_reach(radius: f32, h: f32, n: usize) -> i64 {
    let reach = radius as f64 / h as f64;
    let eps = (n as f64 + 2.0 * reach + 4.0) / (1u64 << 20) as f64;
    // At most 2³¹, so a window's ends fit an i64 without saturating arithmetic.
    (libm::ceil(reach + 0.5 + eps) as i64 - 1).min(1 << 31)
}

/// One row of a particle's kernel, nodes `i0..=i1`, added to each of `lines` (ρ, and ρ_new
/// for new foam, which takes the same weights), in lanes where they fit.
#[inline(always)]
fn splat_line<const N: usize>(
    k: &DensityConsts<f32>,
    mut lines: [&mut [f32]; N],
    i0: usize,
    i1: usize,
    xp: f32,
    dy: f32,
) {
    let nx = lines[0].len();
    let mut i = i0;
    while i <= i1 {
        if i + <Wide as Lane>::WIDTH <= nx {
            splat_lanes::<Wide, N>(k, &mut lines, i, xp, dy);
            i += <Wide as Lane>::WIDTH;
        } else {
            splat_lanes::<f32, N>(k, &mut lines, i, xp, dy);
            i += 1;
        }
    }
}

/// The fewest node rows a band of [`bin_bands`] may have: more than the rows a kernel gives
/// weight to (within r_s of yp, fewer than 2r_s/h + 1 of them) reach past the row
/// [`bin_bands`] files it under (up to 4 rows early), so a particle reaches at most the band
/// after its own (the rows of its [`splat_rows`] window beyond that get no weight).
pub fn band_rows_min(k: &DensityConsts<f32>) -> usize {
    libm::ceilf(2.0 * k.radius / k.span.spacing) as usize + 8
}

/// Phase 2's binning for banded splats: the counted particles of `cols` by the band
/// (`band_rows` ≥ [`band_rows_min`] node rows each) of the first row their kernel can reach,
/// taken three or four rows early (⌊(yp − r_s)/h⌋ − 3 by a multiply, which cannot land after
/// the first row the kernel gives weight to), in index order (a stable counting sort
/// into `order`, ≥ the particle count). `cols` may be one chunk of the particles, the first
/// of which has index `first`: the indices written are `first + i`, and `band_start` holds
/// positions offset by `first`, so with `order` the chunk's part of an index buffer that
/// starts at particle 0, band b's are `order_all[band_start[b]..band_start[b + 1]]`. A band's
/// splat reads its own list and the previous band's ([`splat_rows`]) from every chunk in
/// turn, instead of every particle. Returns the number of bands, ⌈rows/band_rows⌉; errors
/// when `band_rows` is below [`band_rows_min`] (a particle could then reach past the next
/// band), when `band_start` has fewer than that plus one entries or `order` fewer than the
/// particles.
pub fn bin_bands(
    k: &DensityConsts<f32>,
    cols: &DensityColumns,
    first: usize,
    band_rows: usize,
    band_start: &mut [u32],
    order: &mut [u32],
) -> Result<usize> {
    if band_rows < band_rows_min(k) {
        return Err(Error::InvalidParam {
            name: "band_rows",
            value: band_rows as f64,
            expected: "at least band_rows_min: more rows than a kernel footprint spans",
        });
    }
    let (ny, bands) = (k.geom.nodes.1, band_count(k, band_rows));
    let small = |buffer, needed, got| Err(Error::BufferTooSmall { buffer, needed, got });
    if band_start.len() <= bands {
        return small("band_start", bands + 1, band_start.len());
    }
    if order.len() < cols.state.len() {
        return small("order", cols.state.len(), order.len());
    }
    let pairs = BandPairs { k, cols, first, inv_h: 1.0 / k.span.spacing, ny, band_rows, bands };
    crate::sort::counting_sort(pairs, &mut band_start[..bands + 1], order, first as u32);
    Ok(bands)
}

/// The number of bands of `band_rows` node rows on the grid of `k`, ⌈rows/band_rows⌉ (what
/// [`bin_bands`] returns).
pub fn band_count(k: &DensityConsts<f32>, band_rows: usize) -> usize {
    k.geom.nodes.1.div_ceil(band_rows)
}

/// The particles band `b` splats ([`splat_rows`]) once [`bin_bands`] has filled one table per
/// chunk of `order`: from each chunk in turn, the band's own list merged with the previous
/// band's, so in increasing index order.
pub fn band_particles<'a, T: AsRef<[u32]>>(
    order: &'a [u32],
    tables: &'a [T],
    b: usize,
) -> impl Iterator<Item = usize> + 'a {
    tables.iter().flat_map(move |t| {
        let t = t.as_ref();
        let list = move |b: usize| &order[t[b] as usize..t[b + 1] as usize];
        merged(if b > 0 { list(b - 1) } else { &[] }, list(b))
    })
}

/// The counted particles of [`bin_bands`] and their bands.
struct BandPairs<'a> {
    k: &'a DensityConsts<f32>,
    cols: &'a DensityColumns<'a>,
    first: usize,
    inv_h: f32,
    ny: usize,
    band_rows: usize,
    bands: usize,
}

impl crate::sort::Buckets for BandPairs<'_> {
    #[inline(always)]
    fn each(&self, mut f: impl FnMut(usize, usize)) {
        let (cols, ny) = (self.cols, self.ny as i64);
        for (i, (&state, &yp)) in cols.state.iter().zip(&cols.yp[..cols.state.len()]).enumerate() {
            if is_counted(state) {
                // Saturating casts: NaN → 0, ±∞ → the ends.
                let j0 = (((yp - self.k.radius) * self.inv_h) as i64 - 3).clamp(0, ny - 1);
                f(self.first + i, (j0 as usize / self.band_rows).min(self.bands - 1));
            }
        }
    }
}

/// The union of two increasing index lists, in increasing order.
fn merged<'a>(a: &'a [u32], b: &'a [u32]) -> impl Iterator<Item = usize> + 'a {
    let (mut i, mut j) = (0, 0);
    core::iter::from_fn(move || {
        let next = match (a.get(i), b.get(j)) {
            (Some(&x), Some(&y)) if x <= y => {
                i += 1;
                x
            }
            (_, Some(&y)) => {
                j += 1;
                y
            }
            (Some(&x), None) => {
                i += 1;
                x
            }
            (None, None) => return None,
        };
        Some(next as usize)
    })
}

/// Adds K of the nodes `i .. i + WIDTH` of one row to each of `lines`:
/// [`DensityConsts::kernel`] in lanes. Nodes past the footprint's span get K = 0 (they are
/// farther than r_s), and r + 0 = r, so covering them changes nothing.
#[inline(always)]
fn splat_lanes<L: Lane, const N: usize>(
    k: &DensityConsts<f32>,
    lines: &mut [&mut [f32]; N],
    i: usize,
    xp: f32,
    dy: f32,
) {
    let dx = L::ramp(i as f32) * L::splat(k.span.spacing) - L::splat(xp);
    let w = kernel_lanes(k, dx * dx, dy);
    for line in lines.iter_mut() {
        add_lanes(&mut line[i..i + L::WIDTH], w);
    }
}

/// Adds `w` to the lane group `s` (sliced to it: one bounds check for the load and the store).
#[inline(always)]
fn add_lanes<L: Lane>(s: &mut [f32], w: L) {
    (L::load(s) + w).store(s);
}

/// [`DensityConsts::kernel`] in lanes from fl(dx²) per lane and the row's dy.
#[inline(always)]
fn kernel_lanes<L: Lane>(k: &DensityConsts<f32>, dx2: L, dy: f32) -> L {
    let s = L::splat;
    let dy = s(dy);
    let q2 = (dx2 + dy * dy) * s(k.inv_radius2);
    let t = s(1.0) - q2;
    L::select(q2.lt(s(1.0)), t * t * t, s(0.0))
}

/// Phase 3, `KeepLongest { per_node }`: among the counted particles with the same nearest
/// node, keeps the `per_node` with the longest `life` (ties: lower `id`) and sets
/// [`STATE_REMOVE`] on the rest. A counting sort by node into `order` (stable, so each node's
/// particles stay in index order), then each node's run is ordered by (life desc, id asc).
/// `cell_start` has one entry per node, `order` one per particle. Returns the number marked.
pub fn keep_longest(
    per_node: u32,
    life: &[f32],
    id: &[u32],
    state: &mut [u32],
    cell_start: &mut [u32],
    order: &mut [u32],
) -> usize {
    cell_start.fill(0);
    for &st in state.iter() {
        if is_counted(st) {
            cell_start[(st & !STATE_REMOVE) as usize] += 1;
        }
    }
    let mut total = 0;
    for c in cell_start.iter_mut() {
        (*c, total) = (total, total + *c);
    }
    for (f, &st) in state.iter().enumerate() {
        if is_counted(st) {
            let c = &mut cell_start[(st & !STATE_REMOVE) as usize];
            order[*c as usize] = f as u32;
            *c += 1;
        }
    }
    // cell_start[n] is now the end of node n's run; the runs are contiguous in node order.
    let order = &mut order[..total as usize];
    let mut marked = 0;
    let mut start = 0;
    while start < order.len() {
        let node_of = |f: u32| state[f as usize] & !STATE_REMOVE;
        let node = node_of(order[start]);
        let end = start + order[start..].iter().take_while(|&&f| node_of(f) == node).count();
        let run = &mut order[start..end];
        if run.len() > per_node as usize {
            run.sort_unstable_by(|&a, &b| {
                let (a, b) = (a as usize, b as usize);
                life[b].total_cmp(&life[a]).then(id[a].cmp(&id[b]))
            });
            for &f in &run[per_node as usize..] {
                state[f as usize] |= STATE_REMOVE;
                marked += 1;
            }
        }
        start = end;
    }
    marked
}

/// Phase 4 over a particle range: ρ_f, the `Random` and `RandomNewFirst` removal decisions,
/// the spreading, hidden ageing and the fade of removed particles (`rho` is the whole ρ and
/// ρ_new grids, `cols` and `foam` the same particles). Counts `faded`, `unseen`, `spread`,
/// `guarded` and `max_density`.
pub fn adjust_range(
    k: &DensityConsts<f32>,
    rho: [&[f32]; 2],
    cols: &mut DensityColumnsMut,
    foam: &mut FoamColumns,
) -> DensityStats {
    debug_assert_eq!(cols.len(), foam.id.len());
    let mut stats = DensityStats::default();
    let len = cols.len();
    let mut i = 0;
    while i + <Wide as Lane>::WIDTH <= len {
        adjust_lanes::<Wide>(k, rho, cols, foam, i, &mut stats);
        i += <Wide as Lane>::WIDTH;
    }
    while i < len {
        adjust_lanes::<f32>(k, rho, cols, foam, i, &mut stats);
        i += 1;
    }
    stats
}

/// Fewest particles of a lane group for which ρ (or ∇ρ) is read in lanes rather than per
/// lane: the lanes cost about what two or three scalar reads do (callgrind), and most of a
/// pool can be fading foam that is not counted, or foam this stage deletes, which needs no ∇ρ.
const LANE_SAMPLE_MIN: usize = 3;

/// [`DensityConsts::gradient`] in lanes: the same operations per lane, on grids of at least
/// 2 × 2 nodes.
#[inline(always)]
fn gradient_lanes<L: Lane>(k: &DensityConsts<f32>, rho: &[f32], xp: L, yp: L) -> [L; 2] {
    let (h, inv_two_h) = (L::splat(k.geom.screen[2]), L::splat(k.inv_two_h));
    let b = |x, y| bilinear_lanes(k, rho, x, y);
    let gx = (b(xp + h, yp) - b(xp - h, yp)) * inv_two_h;
    let gy = (b(xp, yp + h) - b(xp, yp - h)) * inv_two_h;
    [gx, gy]
}

/// [`DensityConsts::bilinear`] in lanes, on grids of at least 2 × 2 nodes (where a cell's
/// right and lower nodes are i + 1 and j + 1); the four nodes are read per lane.
#[inline(always)]
fn bilinear_lanes<L: Lane>(k: &DensityConsts<f32>, rho: &[f32], x: L, y: L) -> L {
    let (nx, ny) = k.geom.nodes;
    let (h, zero, one) = (L::splat(k.geom.screen[2]), L::splat(0.0), L::splat(1.0));
    let axis = |v: L, n: usize| {
        let top = L::splat((n - 1) as f32);
        let u = v / h;
        // NaN goes to 0, as in the scalar clamp.
        let u = L::select(u.gt(top), top, L::select(u.gt(zero), u, zero));
        let (f, last) = (u.floor(), L::splat((n - 2) as f32));
        let i = L::select(f.gt(last), last, f);
        (i, u - i)
    };
    let (i, tx) = axis(x, nx);
    let (j, ty) = axis(y, ny);
    let at = L::node_index(i, j, nx as u32, zero.le(zero));
    let mut c = [[0.0f32; 8]; 4];
    for (lane, &n) in at.iter().enumerate().take(L::WIDTH) {
        // The cell's two rows in one slice: one bounds check instead of four.
        let cell = &rho[n as usize..n as usize + nx + 2];
        [c[0][lane], c[1][lane], c[2][lane], c[3][lane]] =
            [cell[0], cell[1], cell[nx], cell[nx + 1]];
    }
    let [a00, a10, a01, a11] = c.map(|c| L::load(&c));
    let lo = (one - tx) * a00 + tx * a10;
    let hi = (one - tx) * a01 + tx * a11;
    (one - ty) * lo + ty * hi
}

/// Eq. 7–8 in lanes: the arithmetic of [`AdvectConsts::unproject`].
#[inline(always)]
fn unproject_lanes<L: Lane>(k: &AdvectConsts<f32>, s: [L; 3]) -> [L; 3] {
    let c = L::splat;
    let nx = c(0.0) - c(1.0) + c(2.0) * s[0] / c(k.screen[0]);
    let ny = c(0.0) - c(1.0) + c(2.0) * s[1] / c(k.screen[1]);
    let q = &k.q;
    let den = c(q[3][0]) * nx + c(q[3][1]) * ny + c(q[3][3]);
    let w = (c(1.0) - c(q[3][2]) * s[2]) / den;
    let (a, b) = (nx * w, ny * w);
    core::array::from_fn(|r| c(q[r][0]) * a + c(q[r][1]) * b + c(q[r][2]) * s[2] + c(q[r][3]) * w)
}

#[inline(always)]
fn adjust_lanes<L: Lane>(
    k: &DensityConsts<f32>,
    [rho, rho_new]: [&[f32]; 2],
    cols: &mut DensityColumnsMut,
    foam: &mut FoamColumns,
    i: usize,
    stats: &mut DensityStats,
) {
    // ρ (and RandomNewFirst's ρ_new) of the counted lanes, then ∇ρ of those that stay: in
    // lanes where enough of them are (on grids of 2 × 2 nodes or more), else per lane. The
    // decisions go per lane.
    let (nx, ny) = k.geom.nodes;
    let lanes = |n: u32| nx >= 2 && ny >= 2 && ones(n) >= LANE_SAMPLE_MIN;
    // The group's part of each column, sliced once: the per-lane reads below need no checks.
    let width = L::WIDTH;
    let (state, rho_f) = (&mut cols.state[i..i + width], &mut cols.rho_f[i..i + width]);
    let (xs, ys) = (&cols.xp[i..i + width], &cols.yp[i..i + width]);
    let (id, age) = (&foam.id[i..i + width], &foam.age[i..i + width]);
    let counted_bits =
        state.iter().enumerate().fold(0u32, |b, (l, &st)| b | (is_counted(st) as u32) << l);
    let mut dens = [0.0f32; 8];
    let mut new_rho = None;
    let (xp, yp) = (L::load(xs), L::load(ys));
    if lanes(counted_bits) {
        bilinear_lanes(k, rho, xp, yp).store(&mut dens);
        if k.removal == DensityRemoval::RandomNewFirst {
            let mut v = [0.0f32; 8];
            bilinear_lanes(k, rho_new, xp, yp).store(&mut v);
            new_rho = Some(v);
        }
    } else {
        for lane in (0..L::WIDTH).filter(|l| counted_bits >> l & 1 != 0) {
            dens[lane] = k.bilinear(rho, xs[lane], ys[lane]);
        }
    }
    let mut staying = counted_bits;
    for lane in (0..L::WIDTH).filter(|l| counted_bits >> l & 1 != 0) {
        let r = dens[lane];
        rho_f[lane] = r;
        stats.max_density = stats.max_density.max(r);
        let rho_new =
            || new_rho.map_or_else(|| k.bilinear(rho_new, xs[lane], ys[lane]), |v| v[lane]);
        if k.random_remove(state[lane], id[lane], r, rho_new) {
            state[lane] |= STATE_REMOVE;
        }
        if k.deletes(state[lane], age[lane]) {
            staying &= !(1 << lane);
        }
    }
    if k.spreads() && staying != 0 {
        let mut grad = [[0.0f32; 8]; 2];
        if lanes(staying) {
            for (out, v) in grad.iter_mut().zip(gradient_lanes(k, rho, xp, yp)) {
                v.store(out);
            }
        } else {
            for lane in (0..L::WIDTH).filter(|l| staying >> l & 1 != 0) {
                let g = k.gradient(rho, xs[lane], ys[lane]);
                (0..2).for_each(|c| grad[c][lane] = g[c]);
            }
        }
        let s = L::splat;
        let zero = s(0.0);
        // The lanes that do not stay hold a finite value or 0 and are masked out.
        let mut stay = [0.0f32; 8];
        (0..L::WIDTH).filter(|l| staying >> l & 1 != 0).for_each(|l| stay[l] = 1.0);
        let stay = L::load(&stay).gt(zero);
        let [gx, gy] = grad.map(|c| L::load(&c));
        let dens = L::load(&dens);
        let scale = s(0.0) - s(k.spread) / (dens + s(1.0));
        let ds = [gx * scale, gy * scale];
        let nonzero = |v: L| !(v.le(zero) & v.ge(zero));
        let moving = stay & (nonzero(ds[0]) | nonzero(ds[1]));
        if L::bits(moving) != 0 {
            let sp = [xp, yp, L::load(&cols.zp[i..])];
            let a = unproject_lanes(&k.geom, [sp[0] + ds[0], sp[1] + ds[1], sp[2]]);
            let b = unproject_lanes(&k.geom, sp);
            let d: [L; 3] = core::array::from_fn(|c| a[c] - b[c]);
            let FoamColumns { x, y, z, vx, vy, vz, .. } = foam;
            let mut out = [x, y, z, vx, vy, vz];
            let old: [L; 6] = core::array::from_fn(|c| L::load(&out[c][i..]));
            // Position x + Δx, then velocity v + (k_v/dt)·Δx.
            let new: [L; 6] = core::array::from_fn(|c| match c {
                0..3 => old[c] + d[c],
                _ if k.velocity > 0.0 => old[c] + s(k.velocity) * d[c - 3],
                _ => old[c],
            });
            let write = new.iter().fold(moving, |m, c| m & c.finite());
            stats.spread += L::bits(write).count_ones() as usize;
            stats.guarded += L::bits(moving & !write).count_ones() as usize;
            for (c, col) in out.iter_mut().enumerate() {
                L::select(write, new[c], old[c]).store(&mut col[i..]);
            }
        }
    }
    for ((life, &age), &st) in foam.life[i..i + width].iter_mut().zip(age).zip(&*state) {
        let (l, change) = k.age_or_fade(st, *life, age);
        *life = l;
        stats.count(change);
    }
}

/// Phase 5: when removal deletes (`removal_fade` off), deletes the particles whose state
/// carries [`STATE_REMOVE`] by stable compaction of `pool` (whose live particles match
/// `state`); returns how many.
pub fn compact<R: Real>(k: &DensityConsts<R>, state: &[u32], pool: &mut FoamPool) -> usize {
    if k.removal_fade || k.removal == DensityRemoval::Off {
        return 0;
    }
    debug_assert_eq!(state.len(), pool.len());
    pool.retain(|_, i| !(is_counted(state[i]) && state[i] & STATE_REMOVE != 0))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every node whose distance alone keeps q² below 1 (a necessary condition for weight,
    /// computed as [`splat_rows`] computes it) is within [`kernel_reach`] of the nearest node
    /// (computed as [`AdvectConsts::node`] computes it per axis), on axes of up to 2²³ nodes,
    /// for centres anywhere on the axis and on the rounding ties (half-way between nodes, at
    /// r_s from a node, one ulp either side).
    #[test]
    fn the_kernel_window_holds_every_node_the_kernel_can_reach() {
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed
        };
        let ulps =
            |c: f32| [c, f32::from_bits(c.to_bits() + 1), f32::from_bits(c.to_bits().max(1) - 1)];
        for n in [2usize, 100, 4097, 1 << 20, 1 << 23] {
            for h in [0.5f32, 1.0, 2.0, 3.0] {
                for nodes in [0.5f32, 1.0, 2.0, 2.5, 3.7, 7.0] {
                    let r = nodes * h;
                    let (inv_r2, reach) = (1.0 / (r * r), kernel_reach(r, h, n));
                    for _ in 0..200 {
                        let k = (next() % n as u64) as f32;
                        let frac = (next() >> 40) as f32 / (1u64 << 24) as f32;
                        for c in [(k + frac) * h, (k + 0.5) * h, k * h + r, k * h - r]
                            .into_iter()
                            .flat_map(ulps)
                            .filter(|&c| c >= -0.5 * h && c <= (n as f32 - 0.5) * h)
                        {
                            let near = (c / h + 0.5) as i64;
                            let lo = (near - reach - 40).max(0);
                            let hi = (near + reach + 40).min(n as i64 - 1);
                            for i in lo..=hi {
                                let d = i as f32 * h - c;
                                if d * d * inv_r2 < 1.0 {
                                    assert!(
                                        (i - near).abs() <= reach,
                                        "node {i}, nearest {near}, reach {reach}: c {c}, h {h}, r {r}, n {n}"
                                    );
                                }
                            }
                        }
                    }
                }
            }
        }
    }
}
