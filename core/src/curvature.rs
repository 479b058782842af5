//! Curvature stage (METHOD §2, after van der Laan, Green and Sainz 2009 \[VDL09\]): the mean
//! curvature H and the view-space unit normal of the water surface at every node, from the
//! depth map Z of the splat.
//!
//! ## Eye-space depth
//!
//! Z stores z' = row 2 (zero-based; "row 3" of METHOD) of P = projection·view applied to the
//! world point. With eye-space point e = view·x (the view matrix maps world to eye space, and
//! its last row must be (0, 0, 0, 1) so e_w = 1), z' = proj₂₀·e_x + proj₂₁·e_y + proj₂₂·e_z +
//! proj₂₃. Every perspective and orthographic projection (symmetric or off-centre, OpenGL's
//! −1..1 or Direct3D's 0..1 depth range, right- or left-handed) has proj₂₀ = proj₂₁ = 0, so
//!
//! > z' = A·z_e + B with **A = proj₂₂, B = proj₂₃** (entries of [`Camera::projection`]),
//! > hence **z_e = (z' − B)·(1/A)**,
//!
//! whatever the view. The stage rejects projections for which this does not hold (e.g. an
//! oblique near-plane clip, which rewrites row 2) with [`Error::InvalidParam`] naming the entry.
//! Likewise w = s·z_e + t with s = proj₃₂, t = proj₃₃ (perspective: s = ∓1, t = 0; ortho: s =
//! 0, t = 1), needing proj₃₀ = proj₃₁ = 0. Derivatives of z_e are differences of z' times 1/A.
//!
//! ## The formula: METHOD §2 (van der Laan et al.) without its small-angle drop
//!
//! Node (i, j) has NDC x = −1 + 2ih/W, so one node step is 2/V_x in NDC with **V_x = W/h**
//! (the viewport in node spacings, not the node count ⌊W/h⌋ + 1; V_y = H/h), and C_x =
//! 2/(V_x·F_x), C_y = 2/(V_y·F_y) with the focal terms F_x = proj₀₀, F_y = proj₁₁ (the sign
//! follows the camera). With z = z_e, derivatives per node as METHOD §2 writes them:
//! z_x = (z_{i+1} − z_{i−1})/2, z_xx = (z_{i+1} − z) − (z − z_{i−1}), z_y, z_yy likewise,
//! z_xy = ((z_{++} − z_{−+}) − (z_{+−} − z_{−−}))/4.
//!
//! VDL09 write the eye-space position of a node as P = (W_x·w, W_y·w, z_e) (W = NDC/F) and
//! keep only the leading term of its derivatives, ∂P/∂x ≈ (C_x·w, 0, z_x); METHOD's D̃, E_x,
//! E_y and H = (C_y·E_x + C_x·E_y)/(2·D̃^{3/2}) follow from that. The dropped term is the ray
//! obliquity times the slope, and it is not small: on a sphere of radius 1 seen from 6 units
//! (45° field of view, ~50 nodes of radius) METHOD's H (converted to 1/length, below) is off
//! by up to 18 % at 80 % of the disc radius, by 56 % when the sphere sits half-way to the
//! screen corner, and a tilted plane reads a²/(2d(1 + a²)^{3/2}) instead of 0. So froth keeps
//! the terms. Exactly, for the camera above (off-centre frustums included):
//!
//! - W'_x = (NDC_x·s − proj₀₂)/proj₀₀, W'_y = (NDC_y·s − proj₁₂)/proj₁₁ (the obliquity of the
//!   node's ray; 0 for a symmetric orthographic camera);
//! - ∂P/∂x = (C_x·w + W'_x·z_x, W'_y·z_x, z_x), ∂P/∂y = (W'_x·z_y, C_y·w + W'_y·z_y, z_y), and
//!   E, F, G their dot products (the first fundamental form);
//! - m = (∂P/∂x × ∂P/∂y)/w = (−C_y·z_x, −C_x·z_y, C_x·C_y·w + C_y·W'_x·z_x + C_x·W'_y·z_y),
//!   whose |m|² is METHOD's D̃ plus the obliquity terms;
//! - the second derivatives of P reduce to L, M, N = C_x·C_y·q/|m| with q_xx = w·z_xx −
//!   2s·z_x², q_xy = w·z_xy − 2s·z_x·z_y, q_yy = w·z_yy − 2s·z_y² (for a perspective camera q is
//!   −w³/s times the second derivative of 1/w, which is affine in NDC on a plane: planes read
//!   0);
//! - **H = −σ·C_x·C_y·(E·q_yy − 2F·q_xy + G·q_xx) / (2·w²·|m|³)**, the mean curvature
//!   ½(κ₁ + κ₂) = (EN − 2FM + GL)/(2(EG − F²)) of the finite-difference surface, in 1/eye-space
//!   length (world units when the view is rigid).
//!
//! The kernel evaluates it as H = k_h·(t₁/w − 2s·t₂)/|m|³ with k_h = −σ·C_x·C_y/2, t₁ =
//! E·z_yy − 2F·z_xy + G·z_xx and t₂ = C_x²·z_y² + C_y²·z_x², using the identity
//! E·z_y² − 2F·z_x·z_y + G·z_x² = w²·t₂ (the W' terms cancel exactly). Evaluated literally,
//! that sum cancels terms of size z_x²·z_y² on steep surfaces (6 % errors in f32 on near-eye
//! test maps); with the identity the f32 result stays within about 2⁻²⁰·(|H| + 1/p) of f64 on
//! random maps (see the contract below).
//!
//! With W' = 0 and s = 0 (a symmetric orthographic camera, w = 1) this *is* METHOD's formula
//! (its z in D̃, which is the w of P, set to w = 1), divided by the eye-space node pitch C·w to
//! turn VDL's per-node divergence into 1/length:
//! E·q_yy − 2F·q_xy + G·q_xx = −(C_y·E_x/C_x + C_x·E_y/C_y)/(C_x·C_y) with D̃ = |m|², so H =
//! σ·(C_y·E_x/C_x + C_x·E_y/C_y)/(2·w·D̃^{3/2}) = σ·H_METHOD/(C·w) for square nodes (the test
//! `method_formula_is_the_orthographic_case` checks this). VDL09 use H as the speed of a
//! curvature flow, where the per-node unit is absorbed in the time step; froth needs 1/length
//! (METHOD §15 test 6: ≈ 1/R; §3 and §9 compare H with δ_κ and κ_ref = 1/(4r)).
//!
//! Accuracy (tests): on the sphere above H = 1/R within 0.3 % up to 80 % of the disc radius
//! and 2.6 % up to 90 %, for perspective (centred, off-centre, off-centre frustum, Direct3D
//! depth range, left-handed) and orthographic cameras; tilted planes read |H| ≤ 0.005 (f32
//! depth rounding), a fronto-parallel one exactly 0.
//!
//! ## Normal
//!
//! n̂ = σ·m/|m|: the unit normal of the same finite-difference surface (the exact cross
//! product of the eye-space position derivatives, as VDL09 form normals, without their drop),
//! in the eye (view) space of [`Camera::view`]. Rotate it by the inverse view rotation for
//! world space. On the sphere it is within 0.2° of the analytic normal up to 90 % of the
//! radius.
//!
//! ## Sign convention
//!
//! The normal points toward the camera, i.e. toward decreasing z' (the side the splat's depth
//! test calls nearer): its z component has the sign of −A (+z for OpenGL-style eye space).
//! H = ½ div of that normal (surface divergence), so **a sphere bulging toward the camera has
//! H = +1/R** (a crest seen from above is positive, a trough negative, a saddle in between).
//! σ = −sign(A)·sign(C_x·C_y) makes both hold for left-handed and mirrored cameras too.
//!
//! ## Silhouettes, holes, border
//!
//! - A derivative is zeroed when its stencil crosses a depth jump: z_x and z_xx when |z'_{i+1} −
//!   z'_i| or |z'_i − z'_{i−1}| exceeds z_max ([`Params::depth_jump`], compared **in z' units**,
//!   the units of Z, before the conversion to eye depth); z_y, z_yy likewise; z_xy when a corner
//!   differs from the centre by more than z_max.
//! - A node is *defined* when it and its 8 neighbours have finite depth (so not on the grid
//!   border), w > 0, and H and |n| come out finite with |n| > 0. Undefined nodes get H = 0 and
//!   n = (0, 0, 0); defined nodes a unit n.
//!
//! ## Tiles and stale output
//!
//! A node can only be defined inside an occupied tile of [`Maps::tiles`] (the bitset must cover
//! every tile holding a finite depth, as the splat's does). Occupied tiles are computed, every
//! node written. The output keeps its own bitset [`CurvatureMut::written`] of the tiles that may
//! hold non-zero values; a tile that is empty this frame is zeroed only when its bit is set
//! (it was computed last frame and held a defined node), then the bit is cleared. So the cost
//! is the occupied area of this frame plus the area that just emptied, never the whole screen,
//! and no value survives from a previous frame. Zero the output and its bitset once when the
//! buffers are created ([`CurvatureMut::clear_all`]).
//!
//! ## Tolerance contract
//!
//! - Against [`crate::reference::curvature`]`::<f32>`: **bit-identical** H and normals (same
//!   IEEE operations in the same order, no fused multiply-add, correctly rounded division and
//!   square root; lanes only change how many nodes run at once), and the same `nodes_defined`.
//! - Against [`crate::reference::curvature`]`::<f64>` on the same f32 depths, for maps with
//!   |z'| ≤ 10⁹ (no f32 overflow inside the formula): the same nodes are defined, except where
//!   a depth-jump decision |Δz'| > z_max is within 2⁻²⁰·(|z'_a| + |z'_b|) of the threshold (f32
//!   rounds Δz'), and there |H − H₆₄| ≤ **2⁻¹⁶·(|H₆₄| + 1/p)**, with p = min(|C_x|, |C_y|)·w the
//!   eye-space node pitch (1/p is the curvature of a one-node feature, the scale of the terms
//!   that cancel), and each normal component is within **2⁻¹⁹** (1.9e-6) of the f64 one.
//!   Measured over ~10⁶ defined nodes of random maps (holes, noise up to 1 z' unit per node,
//!   edge values, near-eye depths, every camera kind): 2⁻¹⁹·⁸ and 2.3e-7.
//!
//! The "curvature difference" |K^t − K^{t−1}| of METHOD §2 is not computed here.

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::grid::{Maps, ScreenGrid, TILE};
use crate::lane::{Lane, Wide};
use crate::params::Params;
use crate::real::Real;

/// What the curvature stage did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CurvatureStats {
    /// Occupied tiles, computed node by node.
    pub tiles_computed: usize,
    /// Empty tiles zeroed because they held values from a previous call.
    pub tiles_cleared: usize,
    /// Empty tiles left untouched (already zero).
    pub tiles_skipped: usize,
    /// Nodes written by the formula (the nodes of the computed tiles; every node in the
    /// reference).
    pub nodes_computed: usize,
    /// Nodes where H and n are defined (see the module docs).
    pub nodes_defined: usize,
}

impl CurvatureStats {
    /// Sums the counts of disjoint bands.
    pub fn merge(self, o: Self) -> Self {
        Self {
            tiles_computed: self.tiles_computed + o.tiles_computed,
            tiles_cleared: self.tiles_cleared + o.tiles_cleared,
            tiles_skipped: self.tiles_skipped + o.tiles_skipped,
            nodes_computed: self.nodes_computed + o.nodes_computed,
            nodes_defined: self.nodes_defined + o.nodes_defined,
        }
    }
}

/// Output of the curvature stage over node rows `row0 .. row0 + rows` of the grid (the whole
/// grid, or one band of whole tile rows), row-major like the maps.
#[derive(Debug)]
pub struct CurvatureMut<'a> {
    /// H, mean curvature in 1/eye-space length (0 where undefined).
    pub curvature: &'a mut [f32],
    /// View-space unit normal x (0 where undefined).
    pub normal_x: &'a mut [f32],
    /// View-space unit normal y.
    pub normal_y: &'a mut [f32],
    /// View-space unit normal z.
    pub normal_z: &'a mut [f32],
    /// Tiles that may hold non-zero values, laid out like [`Maps::tiles`] for the band's tile
    /// rows. Kept by the caller between frames; see the module docs.
    pub written: &'a mut [u64],
}

impl<'a> CurvatureMut<'a> {
    /// Splits off the first `tile_rows` tile rows (clamped); the second band starts where the
    /// first ends.
    pub fn split_at_tile_row(
        self,
        grid: &ScreenGrid,
        tile_rows: usize,
    ) -> (CurvatureMut<'a>, CurvatureMut<'a>) {
        let rows = (tile_rows * TILE).min(self.curvature.len() / grid.nx.max(1));
        let nodes = rows * grid.nx;
        let words = (rows.div_ceil(TILE) * grid.tile_words_per_row()).min(self.written.len());
        let (h0, h1) = self.curvature.split_at_mut(nodes);
        let (x0, x1) = self.normal_x.split_at_mut(nodes);
        let (y0, y1) = self.normal_y.split_at_mut(nodes);
        let (z0, z1) = self.normal_z.split_at_mut(nodes);
        let (w0, w1) = self.written.split_at_mut(words);
        (
            CurvatureMut { curvature: h0, normal_x: x0, normal_y: y0, normal_z: z0, written: w0 },
            CurvatureMut { curvature: h1, normal_x: x1, normal_y: y1, normal_z: z1, written: w1 },
        )
    }

    /// A shorter-lived handle on the same buffers.
    pub fn reborrow(&mut self) -> CurvatureMut<'_> {
        CurvatureMut {
            curvature: self.curvature,
            normal_x: self.normal_x,
            normal_y: self.normal_y,
            normal_z: self.normal_z,
            written: self.written,
        }
    }

    /// Zeroes every value and bit (once, when the buffers are created).
    pub fn clear_all(&mut self) {
        self.curvature.fill(0.0);
        self.normal_x.fill(0.0);
        self.normal_y.fill(0.0);
        self.normal_z.fill(0.0);
        self.written.fill(0);
    }
}

/// Per-frame constants of the curvature formula in precision `R` (see the module docs for the
/// symbols), shared by the fast path (`R = f32`) and the reference so both start from identical
/// numbers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CurvatureConsts<R> {
    /// The node grid.
    pub grid: ScreenGrid,
    /// B = proj₂₃.
    pub b: R,
    /// 1/A, A = proj₂₂.
    pub inv_a: R,
    /// ½/A (central first differences).
    pub half_inv_a: R,
    /// ¼/A (cross difference).
    pub quarter_inv_a: R,
    /// s = proj₃₂ in w = s·z_e + t.
    pub w_slope: R,
    /// t = proj₃₃.
    pub w_offset: R,
    /// z_max in z' units.
    pub depth_jump: R,
    /// C_x = 2/(V_x·F_x), V_x = W/h, F_x = proj₀₀.
    pub cx: R,
    /// C_y = 2/(V_y·F_y).
    pub cy: R,
    /// Slope of W'_x = (NDC_x·s − proj₀₂)/proj₀₀ per node column: W'_x(i) = i·`gx` + `hx`.
    pub gx: R,
    /// W'_x at column 0.
    pub hx: R,
    /// Slope of W'_y = (NDC_y·s − proj₁₂)/proj₁₁ per node row.
    pub gy: R,
    /// W'_y at row 0.
    pub hy: R,
    /// 2·s.
    pub two_s: R,
    /// C_x².
    pub cx2: R,
    /// C_y².
    pub cy2: R,
    /// −σ·C_x·C_y/2, the factor of H.
    pub kh: R,
    /// σ = ±1, the sign convention.
    pub sigma: R,
    /// m_x = `ncx`·z_x (= −σ·C_y·z_x).
    pub ncx: R,
    /// m_y = `ncy`·z_y (= −σ·C_x·z_y).
    pub ncy: R,
    /// m_z = `ncz`·w + `scy`·W'_x·z_x + `scx`·W'_y·z_y.
    pub ncz: R,
    /// σ·C_x.
    pub scx: R,
    /// σ·C_y.
    pub scy: R,
}

impl<R: Real> CurvatureConsts<R> {
    /// Constants for a camera and parameters. Errors when the parameters are invalid or the
    /// projection is not of the form the module docs require.
    pub fn new(camera: &Camera, params: &Params) -> Result<Self> {
        params.validate()?;
        let proj = camera.projection();
        let e = |k: usize, l: usize| proj.col(l)[k];
        let must_be_zero: [(&'static str, f32); 6] = [
            ("camera.projection[2][0]", e(2, 0)),
            ("camera.projection[2][1]", e(2, 1)),
            ("camera.projection[3][0]", e(3, 0)),
            ("camera.projection[3][1]", e(3, 1)),
            ("camera.projection[0][1]", e(0, 1)),
            ("camera.projection[1][0]", e(1, 0)),
        ];
        for (name, value) in must_be_zero {
            if value != 0.0 {
                return Err(Error::InvalidParam {
                    name,
                    value: value as f64,
                    expected: "0 (z' and w must depend on eye depth only, x' on eye x, y' on eye y)",
                });
            }
        }
        let must_be_nonzero: [(&'static str, f32); 3] = [
            ("camera.projection[0][0]", e(0, 0)),
            ("camera.projection[1][1]", e(1, 1)),
            ("camera.projection[2][2]", e(2, 2)),
        ];
        for (name, value) in must_be_nonzero {
            if value == 0.0 {
                return Err(Error::InvalidParam { name, value: 0.0, expected: "non-zero" });
            }
        }
        let view = camera.view();
        let view_row3 = [view.col(0)[3], view.col(1)[3], view.col(2)[3], view.col(3)[3]];
        if view_row3 != [0.0, 0.0, 0.0, 1.0] {
            let bad = view_row3.iter().zip([0.0, 0.0, 0.0, 1.0]).find(|(v, w)| **v != *w);
            return Err(Error::InvalidParam {
                name: "camera.view[3]",
                value: bad.map_or(f64::NAN, |(v, _)| *v as f64),
                expected: "the affine last row (0, 0, 0, 1)",
            });
        }
        let f = |k, l| R::from_f32(e(k, l));
        let grid = camera.grid();
        let (one, two, half) = (R::ONE, R::from_f32(2.0), R::from_f32(0.5));
        let h = R::from_f32(grid.spacing);
        let (a, b, s, t) = (f(2, 2), f(2, 3), f(3, 2), f(3, 3));
        let (fx, fy) = (f(0, 0), f(1, 1));
        let ndc_dx = two * h / R::from_f32(grid.width);
        let ndc_dy = two * h / R::from_f32(grid.height);
        let cx = ndc_dx / fx;
        let cy = ndc_dy / fy;
        let inv_a = one / a;
        let sigma = if (R::ZERO - a) * (cx * cy) > R::ZERO { one } else { -one };
        // W'_x(i) = (NDC_x(i)·s − proj₀₂)/proj₀₀ with NDC_x(i) = i·ndc_dx − 1.
        let (gx, hx) = (ndc_dx * s / fx, (R::ZERO - s - f(0, 2)) / fx);
        let (gy, hy) = (ndc_dy * s / fy, (R::ZERO - s - f(1, 2)) / fy);
        Ok(Self {
            grid,
            b,
            inv_a,
            half_inv_a: half * inv_a,
            quarter_inv_a: R::from_f32(0.25) * inv_a,
            w_slope: s,
            w_offset: t,
            depth_jump: R::from_f32(params.depth_jump),
            cx,
            cy,
            gx,
            hx,
            gy,
            hy,
            two_s: two * s,
            cx2: cx * cx,
            cy2: cy * cy,
            kh: R::ZERO - sigma * cx * cy * half,
            sigma,
            ncx: R::ZERO - sigma * cy,
            ncy: R::ZERO - sigma * cx,
            ncz: sigma * cx * cy,
            scx: sigma * cx,
            scy: sigma * cy,
        })
    }

    /// Eye-space depth z_e = (z' − B)·(1/A) of a depth-map value (the conversion the kernel
    /// uses).
    #[inline]
    pub fn eye_depth(&self, zp: R) -> R {
        (zp - self.b) * self.inv_a
    }
}

/// Curvature and normals of the whole grid (fast path). `out` covers every node; see the module
/// docs for what is computed, zeroed and skipped.
pub fn curvature(
    camera: &Camera,
    params: &Params,
    maps: &Maps,
    out: &mut CurvatureMut,
) -> Result<CurvatureStats> {
    let k = CurvatureConsts::<f32>::new(camera, params)?;
    curvature_band(&k, maps, 0, out)
}

/// Curvature of one horizontal band (fast path): node rows `row0 .. row0 + rows`, where `row0`
/// is a multiple of [`TILE`] and `rows` = `out.curvature.len() / nx`. The whole `maps` is read
/// (the band's rows and one halo row on either side); only the band's rows of `out` are
/// written, so disjoint bands can run on different threads.
pub fn curvature_band(
    k: &CurvatureConsts<f32>,
    maps: &Maps,
    row0: usize,
    out: &mut CurvatureMut,
) -> Result<CurvatureStats> {
    let g = k.grid;
    check_band(&g, maps, row0, out)?;
    let nx = g.nx;
    let rows = out.curvature.len() / nx;
    let wpr = g.tile_words_per_row();
    let mut stats = CurvatureStats::default();
    for local_ty in 0..rows.div_ceil(TILE) {
        let ty = row0 / TILE + local_ty;
        let r0 = local_ty * TILE;
        let r1 = (r0 + TILE).min(rows);
        for tx in 0..g.tiles_x() {
            let (i0, i1) = (tx * TILE, (tx * TILE + TILE).min(nx));
            let word = local_ty * wpr + tx / 64;
            let bit = 1u64 << (tx % 64);
            if maps.tile_occupied(tx, ty) {
                stats.tiles_computed += 1;
                stats.nodes_computed += (r1 - r0) * (i1 - i0);
                let mut defined = 0;
                for r in r0..r1 {
                    defined += tile_row(k, maps.depth, row0 + r, i0, i1, r * nx, out);
                }
                stats.nodes_defined += defined;
                if defined > 0 {
                    out.written[word] |= bit;
                } else {
                    out.written[word] &= !bit;
                }
            } else if out.written[word] & bit != 0 {
                stats.tiles_cleared += 1;
                for r in r0..r1 {
                    zero(out, r * nx + i0, r * nx + i1);
                }
                out.written[word] &= !bit;
            } else {
                stats.tiles_skipped += 1;
            }
        }
    }
    Ok(stats)
}

fn check_band(g: &ScreenGrid, maps: &Maps, row0: usize, out: &CurvatureMut) -> Result<()> {
    if maps.grid != *g {
        return Err(Error::WorkspaceMismatch {
            what: "screen grid of the maps (camera size or spacing)",
        });
    }
    let nodes = g.nodes();
    if maps.depth.len() < nodes {
        return Err(Error::BufferTooSmall {
            buffer: "maps.depth",
            needed: nodes,
            got: maps.depth.len(),
        });
    }
    if maps.tiles.len() < g.tile_words() {
        return Err(Error::BufferTooSmall {
            buffer: "maps.tiles",
            needed: g.tile_words(),
            got: maps.tiles.len(),
        });
    }
    if !row0.is_multiple_of(TILE) || row0 > g.ny {
        return Err(Error::InvalidParam {
            name: "row0",
            value: row0 as f64,
            expected: "a multiple of TILE within the grid",
        });
    }
    let n = out.curvature.len();
    let max_nodes = (g.ny - row0) * g.nx;
    if !n.is_multiple_of(g.nx) || n > max_nodes {
        return Err(Error::BufferTooSmall { buffer: "curvature", needed: max_nodes, got: n });
    }
    let cols: [(&'static str, usize); 3] = [
        ("normal_x", out.normal_x.len()),
        ("normal_y", out.normal_y.len()),
        ("normal_z", out.normal_z.len()),
    ];
    for (buffer, got) in cols {
        if got != n {
            return Err(Error::BufferTooSmall { buffer, needed: n, got });
        }
    }
    let words = (n / g.nx).div_ceil(TILE) * g.tile_words_per_row();
    if out.written.len() < words {
        return Err(Error::BufferTooSmall {
            buffer: "curvature.written",
            needed: words,
            got: out.written.len(),
        });
    }
    Ok(())
}

fn zero(out: &mut CurvatureMut, a: usize, b: usize) {
    out.curvature[a..b].fill(0.0);
    out.normal_x[a..b].fill(0.0);
    out.normal_y[a..b].fill(0.0);
    out.normal_z[a..b].fill(0.0);
}

/// Nodes `i0..i1` of global row `j` (output offset `at_row`); returns the defined count.
fn tile_row(
    k: &CurvatureConsts<f32>,
    depth: &[f32],
    j: usize,
    i0: usize,
    i1: usize,
    at_row: usize,
    out: &mut CurvatureMut,
) -> usize {
    let (nx, ny) = (k.grid.nx, k.grid.ny);
    if j == 0 || j + 1 >= ny {
        zero(out, at_row + i0, at_row + i1);
        return 0;
    }
    let a = i0.max(1);
    let b = i1.min(nx - 1);
    if i0 < a {
        zero(out, at_row + i0, at_row + a);
    }
    if b < i1 {
        zero(out, at_row + b.max(i0), at_row + i1);
    }
    if a >= b {
        return 0;
    }
    let w = <Wide as Lane>::WIDTH;
    let mut defined = 0;
    if b - a >= w {
        // Windows of `w` nodes; the last one is shifted left to end at `b`, recomputing (with
        // identical results) the nodes it shares with the previous one.
        let mut next = a;
        while next < b {
            let s = next.min(b - w);
            let bits = nodes::<Wide>(k, depth, j, s, at_row, out);
            defined += (bits >> (next - s)).count_ones() as usize;
            next = s + w;
        }
    } else {
        for i in a..b {
            defined += nodes::<f32>(k, depth, j, i, at_row, out) as usize;
        }
    }
    defined
}

#[inline(always)]
fn jump<L: Lane>(d: L, zmax: L, neg_zmax: L) -> L::Mask {
    d.gt(zmax) | d.lt(neg_zmax)
}

/// `L::WIDTH` interior nodes i..i + WIDTH of row j; returns the defined bits.
#[inline(always)]
fn nodes<L: Lane>(
    k: &CurvatureConsts<f32>,
    depth: &[f32],
    j: usize,
    i: usize,
    at_row: usize,
    out: &mut CurvatureMut,
) -> u32 {
    let nx = k.grid.nx;
    let c = j * nx + i;
    let (dn, up) = (c - nx, c + nx);
    let zc = L::load(&depth[c..]);
    let zl = L::load(&depth[c - 1..]);
    let zr = L::load(&depth[c + 1..]);
    let zd = L::load(&depth[dn..]);
    let zu = L::load(&depth[up..]);
    let zdl = L::load(&depth[dn - 1..]);
    let zdr = L::load(&depth[dn + 1..]);
    let zul = L::load(&depth[up - 1..]);
    let zur = L::load(&depth[up + 1..]);
    let finite = zc.finite()
        & zl.finite()
        & zr.finite()
        & zd.finite()
        & zu.finite()
        & zdl.finite()
        & zdr.finite()
        & zul.finite()
        & zur.finite();
    let zero = L::splat(0.0);
    let (zmax, neg_zmax) = (L::splat(k.depth_jump), L::splat(0.0 - k.depth_jump));
    let (dxp, dxm, dyp, dym) = (zr - zc, zc - zl, zu - zc, zc - zd);
    let jx = jump(dxp, zmax, neg_zmax) | jump(dxm, zmax, neg_zmax);
    let jy = jump(dyp, zmax, neg_zmax) | jump(dym, zmax, neg_zmax);
    let jxy = jump(zur - zc, zmax, neg_zmax)
        | jump(zul - zc, zmax, neg_zmax)
        | jump(zdr - zc, zmax, neg_zmax)
        | jump(zdl - zc, zmax, neg_zmax);
    let (inv_a, half_inv_a) = (L::splat(k.inv_a), L::splat(k.half_inv_a));
    let zx = L::select(jx, zero, (zr - zl) * half_inv_a);
    let zxx = L::select(jx, zero, (dxp - dxm) * inv_a);
    let zy = L::select(jy, zero, (zu - zd) * half_inv_a);
    let zyy = L::select(jy, zero, (dyp - dym) * inv_a);
    let zxy = L::select(jxy, zero, ((zur - zul) - (zdr - zdl)) * L::splat(k.quarter_inv_a));
    let ze = (zc - L::splat(k.b)) * inv_a;
    let w = L::splat(k.w_slope) * ze + L::splat(k.w_offset);
    // Obliquity W'_x of the node column and W'_y of the row.
    let wx = L::ramp(i as f32) * L::splat(k.gx) + L::splat(k.hx);
    let wy = L::splat(j as f32 * k.gy + k.hy);
    // Tangents ∂P/∂x, ∂P/∂y and the first fundamental form.
    let pux = L::splat(k.cx) * w + wx * zx;
    let puy = wy * zx;
    let pvx = wx * zy;
    let pvy = L::splat(k.cy) * w + wy * zy;
    let e = pux * pux + puy * puy + zx * zx;
    let f = pux * pvx + puy * pvy + zx * zy;
    let g = pvx * pvx + pvy * pvy + zy * zy;
    // m = σ·(∂P/∂x × ∂P/∂y)/w, toward the camera.
    let m_x = L::splat(k.ncx) * zx;
    let m_y = L::splat(k.ncy) * zy;
    let m_z = L::splat(k.ncz) * w + L::splat(k.scy) * wx * zx + L::splat(k.scx) * wy * zy;
    let len2 = m_x * m_x + m_y * m_y + m_z * m_z;
    let len = len2.sqrt();
    // E·q_yy − 2F·q_xy + G·q_xx = w·(E·z_yy − 2F·z_xy + G·z_xx) − 2s·w²·(C_x²·z_y² + C_y²·z_x²).
    let t1 = e * zyy - L::splat(2.0) * f * zxy + g * zxx;
    let t2 = L::splat(k.cx2) * zy * zy + L::splat(k.cy2) * zx * zx;
    let h = L::splat(k.kh) * (t1 / w - L::splat(k.two_s) * t2) / (len2 * len);
    let defined = finite & w.gt(zero) & h.finite() & len.finite() & len.gt(zero);
    let at = at_row + i;
    L::select(defined, h, zero).store(&mut out.curvature[at..]);
    L::select(defined, m_x / len, zero).store(&mut out.normal_x[at..]);
    L::select(defined, m_y / len, zero).store(&mut out.normal_y[at..]);
    L::select(defined, m_z / len, zero).store(&mut out.normal_z[at..]);
    L::bits(defined)
}
