//! Advection (METHOD §8–9, §13): each foam type moves by its own rule over one frame of length
//! dt (clamped to `max_dt`, and counted, so a huge dt slows foam time instead of blowing up).
//!
//! - **Surface foam** follows the flow: v = v_w, plus the buoyancy −k_b·g·dt when it lies
//!   deeper than the visible surface (zp > Z(xp, yp) + ε_z), and x += dt·v + √(2·D_s·dt)·ξ
//!   with ξ a unit normal triple (Irwin–Hall sum of four hash uniforms per axis).
//! - **Wave foam** relaxes to the water, v += k_d·(v_w − v), then gets the velocity correction
//!   Δv = dt·(f_vc + f_κ + f_am) of METHOD §9a, §9b and §13, clamped to |Δv| ≤ U:
//!   - f_vc = ε_vc·h_k·(N × ω), N = η/(|η| + ε) with ε = 10⁻³·U/h_k² (so noise in a
//!     near-zero η does not become a unit vector), from the water vorticity ω and its gradient
//!     η = ∇|ω| at the particle (given by the neighbour stage);
//!   - f_κ = −α_κ·U·clamp(H/κ_ref, −1, 1)·n̂, with H and the view-space normal of the node
//!     under the particle (turned to world space by the view matrix); with froth's signs
//!     (H > 0 on a crest seen from the camera, n̂ toward the camera) it holds foam against
//!     convex skin and lifts it off concave skin;
//!   - f_am = α_L·(ω_L × v_w), from the angular velocity ω_L of the water around the particle.
//!
//!   Then x += dt·v, and the position correction of §9d: where the new position is farther
//!   than ε_z in depth from the visible surface Z, zp moves by β_pos·(Z − zp) and the point is
//!   back-projected (eq. 7–8).
//! - **Spray** is ballistic: x += dt·(v + ½·g·dt), v += g·dt (exact for any dt).
//!
//! A term whose strength is 0 (or whose input is absent) is not evaluated, so with ε_vc = α_κ =
//! α_L = β_pos = 0 wave foam is plain drag advection, bit for bit. A particle whose new state
//! would not be finite keeps its old state and is counted; nothing non-finite is written.
//! Speeds stay bounded: wave foam by max(|v₀|, max|v_w| + U/k_d), surface foam by
//! max|v_w| + k_b·|g|·dt, spray by |v₀| + |g|·age.
//!
//! **Tolerance contract**: the fast path runs the arithmetic in lanes with the operations of
//! [`crate::reference::advect`]`::<f32>` in the same order (only the map reads and the hash
//! go a lane at a time), so positions and velocities are bit-identical to it. Against
//! `reference::<f64>` they agree to a relative 2⁻¹⁸ of the frame's displacement scale away
//! from node-lookup ties.

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::foam::{FoamColumns, FoamKind};
use crate::grid::Maps;
use crate::lane::{Lane, Wide};
use crate::params::Params;
use crate::real::Real;
use crate::rng;

/// Stream domain of the surface-foam diffusion numbers; the stream id is the particle id.
pub const DOMAIN_DIFFUSE: u64 = 3;

/// The view-space shape of the visible surface: the curvature stage's H and normals.
#[derive(Clone, Copy, Debug)]
pub struct SurfaceShape<'a> {
    /// H per node.
    pub curvature: &'a [f32],
    /// View-space unit normal per node, [x, y, z].
    pub normal: [&'a [f32]; 3],
}

/// Per-foam-particle inputs of the advection, from the neighbour stage (METHOD §8, §9a, §13)
/// and the screen maps.
#[derive(Clone, Copy, Debug)]
pub struct AdvectInput<'a> {
    /// Water velocity v_w at each foam particle, [x, y, z].
    pub water_vel: [&'a [f32]; 3],
    /// Water vorticity ω at each foam particle (for f_vc).
    pub vorticity: Option<[&'a [f32]; 3]>,
    /// η = ∇|ω| at each foam particle (for f_vc).
    pub vorticity_gradient: Option<[&'a [f32]; 3]>,
    /// Angular velocity ω_L = L/(I + ε) of the water around each particle (for f_am).
    pub angular_velocity: Option<[&'a [f32]; 3]>,
    /// The screen maps (depth Z for the surface tests).
    pub maps: Maps<'a>,
    /// H and normals of the depth map (for f_κ).
    pub shape: Option<SurfaceShape<'a>>,
}

/// What the advection did. Counts include particles whose new state was then rejected as
/// non-finite.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct AdvectStats {
    /// Particles advected, per kind.
    pub by_kind: [usize; FoamKind::COUNT],
    /// Surface foam found below the visible surface (given buoyancy).
    pub submerged: usize,
    /// Wave foam moved toward the visible surface (§9d).
    pub corrected: usize,
    /// Wave-foam velocity corrections clamped to |Δv| ≤ U.
    pub clamped: usize,
    /// Particles left unchanged because their new state was not finite.
    pub non_finite: usize,
    /// Whether dt was clamped to `max_dt`.
    pub dt_clamped: bool,
}

impl AdvectStats {
    /// The stats of two disjoint particle ranges of one frame together.
    pub fn merge(self, o: Self) -> Self {
        let mut by_kind = self.by_kind;
        by_kind.iter_mut().zip(o.by_kind).for_each(|(a, b)| *a += b);
        Self {
            by_kind,
            submerged: self.submerged + o.submerged,
            corrected: self.corrected + o.corrected,
            clamped: self.clamped + o.clamped,
            non_finite: self.non_finite + o.non_finite,
            dt_clamped: self.dt_clamped | o.dt_clamped,
        }
    }
}

/// Per-frame constants of the advection in precision `R`, shared by the fast path and the
/// reference.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdvectConsts<R> {
    /// Rows of P.
    pub p: [[R; 4]; 4],
    /// Rows of Q = P⁻¹.
    pub q: [[R; 4]; 4],
    /// W, H and h.
    pub screen: [R; 3],
    /// Nodes per row and rows.
    pub nodes: (usize, usize),
    /// The clamped frame step.
    pub dt: R,
    /// k_d.
    pub drag: R,
    /// g·dt.
    pub g_dt: [R; 3],
    /// ½·g·dt.
    pub half_g_dt: [R; 3],
    /// −k_b·g·dt.
    pub buoyancy_dt: [R; 3],
    /// √(2·D_s·dt).
    pub diffusion: R,
    /// ε_vc·h_k.
    pub confinement: R,
    /// ε of N = η/(|η| + ε): 10⁻³·U/h_k².
    pub eta_epsilon: R,
    /// α_κ·U.
    pub curvature_force: R,
    /// 1/κ_ref.
    pub inv_curvature_ref: R,
    /// α_L.
    pub angular: R,
    /// U, the bound on |Δv|.
    pub max_dv: R,
    /// β_pos.
    pub blend: R,
    /// ε_z.
    pub tolerance: R,
    /// Columns j of the linear part of the view matrix's transpose (view-space normal →
    /// world), entry k the world component k; entry 3 is 0, so vectorised code that reads
    /// four lanes never meets a stray bit pattern (a denormal there cost a microcode assist
    /// per frame's particle under x86-64-v3).
    pub normal_to_world: [[R; 4]; 3],
    /// [`rng::frame_key`] of the diffusion numbers (seed, [`DOMAIN_DIFFUSE`], frame).
    pub diffusion_key: u64,
    /// Whether dt was clamped.
    pub dt_clamped: bool,
}

impl<R: Real> AdvectConsts<R> {
    /// Constants for a frame of `dt` seconds at speed scale `u`.
    pub fn new(camera: &Camera, params: &Params, u: f32, frame: u64, dt: f32) -> Result<Self> {
        params.validate()?;
        if !(dt.is_finite() && dt >= 0.0) {
            return Err(Error::InvalidParam {
                name: "dt",
                value: dt as f64,
                expected: "finite and >= 0",
            });
        }
        if !(u.is_finite() && u > 0.0) {
            return Err(Error::InvalidParam {
                name: "speed scale U",
                value: u as f64,
                expected: "finite and > 0",
            });
        }
        let f = R::from_f32;
        let rows = |m: glam::Mat4| {
            let mut r = [[R::ZERO; 4]; 4];
            for (k, row) in r.iter_mut().enumerate() {
                for (l, v) in row.iter_mut().enumerate() {
                    *v = f(m.col(l)[k]);
                }
            }
            r
        };
        let view = camera.view();
        let mut normal_to_world = [[R::ZERO; 4]; 3];
        for (j, col) in normal_to_world.iter_mut().enumerate() {
            for (k, v) in col.iter_mut().take(3).enumerate() {
                *v = f(view.col(k)[j]);
            }
        }
        let g = camera.grid();
        let dt_eff = dt.min(params.max_dt);
        let dtr = f(dt_eff);
        let gv = params.gravity.map(f);
        let half = f(0.5);
        let kb = f(params.buoyancy);
        let h_k = f(params.kernel_support) * f(params.particle_radius);
        Ok(Self {
            p: rows(camera.p()),
            q: rows(camera.q()),
            screen: [f(g.width), f(g.height), f(g.spacing)],
            nodes: (g.nx, g.ny),
            dt: dtr,
            drag: f(params.wave_drag),
            g_dt: gv.map(|c| c * dtr),
            half_g_dt: gv.map(|c| half * c * dtr),
            buoyancy_dt: gv.map(|c| -(kb * c * dtr)),
            diffusion: (f(2.0) * f(params.surface_diffusion) * dtr).sqrt(),
            confinement: f(params.vorticity_confinement) * h_k,
            eta_epsilon: f(1e-3) * f(u) / (h_k * h_k),
            curvature_force: f(params.curvature_force) * f(u),
            inv_curvature_ref: R::ONE / f(params.curvature_ref),
            angular: f(params.angular_momentum),
            max_dv: f(u),
            blend: f(params.position_blend),
            tolerance: f(params.surface_tolerance),
            normal_to_world,
            diffusion_key: rng::frame_key(params.seed, DOMAIN_DIFFUSE, frame),
            dt_clamped: dt_eff < dt,
        })
    }

    /// Eq. 1–2: (xp, yp, zp) of a world point, `None` behind the camera.
    #[inline]
    pub fn project(&self, x: [R; 3]) -> Option<[R; 3]> {
        let row = |r: [R; 4]| r[0] * x[0] + r[1] * x[1] + r[2] * x[2] + r[3];
        let (xc, yc, zc, w) = (row(self.p[0]), row(self.p[1]), row(self.p[2]), row(self.p[3]));
        if !(w > R::ZERO) {
            return None;
        }
        let (half, two_w) = (R::from_f32(0.5), R::from_f32(2.0) * w);
        Some([self.screen[0] * (half + xc / two_w), self.screen[1] * (half + yc / two_w), zc])
    }

    /// Eq. 7–8: the world point of (xp, yp, zp).
    #[inline]
    pub fn unproject(&self, s: [R; 3]) -> [R; 3] {
        let two = R::from_f32(2.0);
        let nx = R::ZERO - R::ONE + two * s[0] / self.screen[0];
        let ny = R::ZERO - R::ONE + two * s[1] / self.screen[1];
        let q = &self.q;
        let den = q[3][0] * nx + q[3][1] * ny + q[3][3];
        let w = (R::ONE - q[3][2] * s[2]) / den;
        let (a, b) = (nx * w, ny * w);
        core::array::from_fn(|c| q[c][0] * a + q[c][1] * b + q[c][2] * s[2] + q[c][3] * w)
    }

    /// The node nearest to screen point (xp, yp), (⌊xp/h + ½⌋, ⌊yp/h + ½⌋); `None` off the
    /// grid or for a NaN coordinate. The bounds are compared before rounding (t ≥ 0 and t < n
    /// are ⌊t⌋ ≥ 0 and ⌊t⌋ < n for an integer n), where the floor is the truncation.
    #[inline]
    pub fn node(&self, xp: R, yp: R) -> Option<usize> {
        let h = self.screen[2];
        let half = R::from_f32(0.5);
        let (ti, tj) = (xp / h + half, yp / h + half);
        let (nx, ny) = (R::from_usize(self.nodes.0), R::from_usize(self.nodes.1));
        (ti >= R::ZERO && tj >= R::ZERO && ti < nx && tj < ny)
            .then(|| tj.to_i64() as usize * self.nodes.0 + ti.to_i64() as usize)
    }

    /// A view-space normal in world space, unit length (zero stays zero).
    #[inline]
    pub fn normal_to_world(&self, n: [R; 3]) -> [R; 3] {
        let c = &self.normal_to_world;
        let w4: [R; 4] = core::array::from_fn(|k| c[0][k] * n[0] + c[1][k] * n[1] + c[2][k] * n[2]);
        let w = [w4[0], w4[1], w4[2]];
        let len = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
        if len > R::ZERO { w.map(|c| c / len) } else { [R::ZERO; 3] }
    }
}

/// The diffusion sample of particle `id`: per axis a unit-variance Irwin–Hall sum of four
/// 16-bit uniforms cut from one 64-bit hash, (u₁ + u₂ + u₃ + u₄ − 2)·√3 (one hash per axis
/// keeps it cheap; the sum is exact in f32 and f64 before the final scaling).
#[inline]
pub fn diffusion_sample(diffusion_key: u64, id: u32) -> [f32; 3] {
    let key = rng::stream_key(diffusion_key, id as u64);
    core::array::from_fn(|axis| {
        let b = rng::bits(key, axis as u64);
        let s = (b & 0xffff) + ((b >> 16) & 0xffff) + ((b >> 32) & 0xffff) + (b >> 48);
        (s as f32 * (1.0 / 65536.0) - 2.0) * 1.732_050_8
    })
}

/// Per-particle look-ups of one frame, made before the arithmetic: the surface foam's
/// buoyancy flag, the curvature force direction and the diffusion noise.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Lookups<R> {
    /// 1 if surface foam lies below the visible surface, else 0.
    pub submerged: R,
    /// −α_κ·U·clamp(H/κ_ref, −1, 1)·n̂ (world), zero when off or undefined.
    pub curvature_force: [R; 3],
    /// √(2·D_s·dt)·ξ.
    pub noise: [R; 3],
}

impl<R: Real> AdvectConsts<R> {
    /// The look-ups of a particle at world position `x` of kind `kind`.
    pub fn lookups(&self, input: &AdvectInput, x: [R; 3], kind: u8, id: u32) -> Lookups<R> {
        let node = if self.needs_node(input, kind) {
            self.project(x).and_then(|s| self.node(s[0], s[1]).map(|n| (n, s)))
        } else {
            None
        };
        self.lookups_at(input, node, kind, id)
    }

    /// Whether the look-ups of a particle of kind `kind` read the screen maps at its node.
    #[inline]
    pub fn needs_node(&self, input: &AdvectInput, kind: u8) -> bool {
        kind == FoamKind::Surface as u8
            || (kind == FoamKind::Wave as u8
                && self.curvature_force > R::ZERO
                && input.shape.is_some())
    }

    /// [`Self::lookups`] given the particle's node and screen point (`None` when it has none
    /// or [`Self::needs_node`] is false).
    #[inline]
    pub fn lookups_at(
        &self,
        input: &AdvectInput,
        node: Option<(usize, [R; 3])>,
        kind: u8,
        id: u32,
    ) -> Lookups<R> {
        let mut l =
            Lookups { submerged: R::ZERO, curvature_force: [R::ZERO; 3], noise: [R::ZERO; 3] };
        if kind == FoamKind::Surface as u8 {
            if let Some((n, s)) = node {
                let z = R::from_f32(input.maps.depth[n]);
                if z.is_finite() && s[2] > z + self.tolerance {
                    l.submerged = R::ONE;
                }
            }
            if self.diffusion > R::ZERO {
                l.noise = diffusion_sample(self.diffusion_key, id)
                    .map(|n| self.diffusion * R::from_f32(n));
            }
        } else if let (Some((n, _)), Some(shape)) = (node, input.shape) {
            let h = R::from_f32(shape.curvature[n]);
            let nv = [shape.normal[0][n], shape.normal[1][n], shape.normal[2][n]].map(R::from_f32);
            let ratio = h * self.inv_curvature_ref;
            let one = R::ONE;
            let c = if ratio > one {
                one
            } else if ratio < R::ZERO - one {
                R::ZERO - one
            } else {
                ratio
            };
            let k = R::ZERO - self.curvature_force * c;
            let nw = self.normal_to_world(nv);
            if h.is_finite() && nw.iter().all(|v| v.is_finite()) {
                l.curvature_force = nw.map(|v| k * v);
            }
        }
        l
    }
}

/// Advects every particle of `foam` (the live columns, [`crate::FoamPool::live_mut`]) with the
/// fast path.
#[allow(clippy::too_many_arguments)]
pub fn advect(
    camera: &Camera,
    params: &Params,
    u: f32,
    frame: u64,
    dt: f32,
    input: &AdvectInput,
    foam: &mut FoamColumns,
) -> Result<AdvectStats> {
    let len = foam.id.len();
    check(input, foam)?;
    let k = AdvectConsts::<f32>::new(camera, params, u, frame, dt)?;
    let mut stats = AdvectStats { dt_clamped: k.dt_clamped, ..AdvectStats::default() };
    let mut i = 0;
    while i + <Wide as Lane>::WIDTH <= len {
        lanes::<Wide>(&k, input, foam, i, &mut stats);
        i += <Wide as Lane>::WIDTH;
    }
    while i < len {
        lanes::<f32>(&k, input, foam, i, &mut stats);
        i += 1;
    }
    Ok(stats)
}

/// Errors unless every input column covers the particles of `foam`.
pub(crate) fn check(input: &AdvectInput, foam: &FoamColumns) -> Result<()> {
    let len = foam.id.len();
    let shortest = |c: [&[f32]; 3]| c.iter().map(|s| s.len()).min().unwrap_or(0);
    let w = input.water_vel;
    let columns = [
        ("water_vel.x", w[0].len()),
        ("water_vel.y", w[1].len()),
        ("water_vel.z", w[2].len()),
        ("vorticity", input.vorticity.map_or(len, shortest)),
        ("vorticity_gradient", input.vorticity_gradient.map_or(len, shortest)),
        ("angular_velocity", input.angular_velocity.map_or(len, shortest)),
    ];
    if let Some(&(column, got)) = columns.iter().find(|c| c.1 < len) {
        return Err(Error::LengthMismatch { column, expected: len, got });
    }
    let nodes = input.maps.grid.nodes();
    if input.maps.depth.len() < nodes {
        return Err(Error::BufferTooSmall {
            buffer: "maps.depth",
            needed: nodes,
            got: input.maps.depth.len(),
        });
    }
    if let Some(s) = input.shape {
        let shortest = s.normal.iter().map(|c| c.len()).min().unwrap_or(0).min(s.curvature.len());
        if shortest < nodes {
            return Err(Error::BufferTooSmall {
                buffer: "surface shape",
                needed: nodes,
                got: shortest,
            });
        }
    }
    Ok(())
}

/// The per-kind lane masks of `kind[i..i + L::WIDTH]`.
#[inline(always)]
fn kind_masks<L: Lane>(kind: &[u8], i: usize) -> [L::Mask; 3] {
    let mut buf = [0.0f32; 8];
    for (b, &kind) in buf.iter_mut().zip(&kind[i..i + L::WIDTH]) {
        *b = kind as f32;
    }
    let v = L::load(&buf);
    [FoamKind::Surface, FoamKind::Wave, FoamKind::Spray].map(|c| {
        let c = L::splat(c as u8 as f32);
        v.le(c) & v.ge(c)
    })
}

#[inline(always)]
fn cross<L: Lane>(a: [L; 3], b: [L; 3]) -> [L; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

#[inline(always)]
fn load3<L: Lane>(c: [&[f32]; 3], i: usize) -> [L; 3] {
    [L::load(&c[0][i..]), L::load(&c[1][i..]), L::load(&c[2][i..])]
}

#[inline(always)]
fn lanes<L: Lane>(
    k: &AdvectConsts<f32>,
    input: &AdvectInput,
    foam: &mut FoamColumns,
    i: usize,
    stats: &mut AdvectStats,
) {
    let s = L::splat;
    let x = [L::load(&foam.x[i..]), L::load(&foam.y[i..]), L::load(&foam.z[i..])];
    let v = [L::load(&foam.vx[i..]), L::load(&foam.vy[i..]), L::load(&foam.vz[i..])];
    let vw = load3::<L>(input.water_vel, i);
    let [is_surface, is_wave, is_spray] = kind_masks::<L>(foam.kind, i);

    // The screen points and nodes in lanes, the map reads and the hash per lane, the
    // look-ups' arithmetic ([`AdvectConsts::lookups_at`]'s operations) in lanes.
    let (sp, front) = project_lanes(k, x);
    let node = nodes_lanes(k, sp, front);
    let shape = input.shape.filter(|_| k.curvature_force > 0.0);
    let mut depth = [f32::NAN; 8];
    let mut curv = [f32::NAN; 8];
    let mut normal = [[0.0f32; 8]; 3];
    let mut noise = [[0.0f32; 8]; 3];
    // The group's kinds and ids sliced once: no check per lane.
    let (kinds, ids) = (&foam.kind[i..i + L::WIDTH], &foam.id[i..i + L::WIDTH]);
    for lane in 0..L::WIDTH {
        let (kind, n) = (kinds[lane], node[lane]);
        if kind == FoamKind::Surface as u8 {
            if n != NO_NODE {
                depth[lane] = input.maps.depth[n as usize];
            }
            if k.diffusion > 0.0 {
                let d = diffusion_sample(k.diffusion_key, ids[lane]);
                (0..3).for_each(|a| noise[a][lane] = d[a]);
            }
        } else if kind == FoamKind::Wave as u8
            && n != NO_NODE
            && let Some(shape) = shape
        {
            let n = n as usize;
            curv[lane] = shape.curvature[n];
            (0..3).for_each(|a| normal[a][lane] = shape.normal[a][n]);
        }
    }
    let (dt, zero) = (s(k.dt), s(0.0));

    // Surface foam: v = v_w (+ buoyancy), x += dt·v + noise.
    let z = L::load(&depth);
    let submerged = is_surface & z.finite() & sp[2].gt(z + s(k.tolerance));
    let vs: [L; 3] =
        core::array::from_fn(|a| L::select(submerged, vw[a] + s(k.buoyancy_dt[a]), vw[a]));
    // The reference always adds its noise (0 without diffusion), which turns −0 into +0:
    // `+ zero` keeps the bits.
    let xs: [L; 3] = core::array::from_fn(|a| {
        let step = x[a] + dt * vs[a];
        if k.diffusion > 0.0 { step + s(k.diffusion) * L::load(&noise[a]) } else { step + zero }
    });

    // Wave foam: drag, clamped correction, x += dt·v, position correction.
    let mut vd: [L; 3] = core::array::from_fn(|a| v[a] + s(k.drag) * (vw[a] - v[a]));
    let mut f = [zero; 3];
    if k.confinement > 0.0
        && let (Some(om), Some(eta)) = (input.vorticity, input.vorticity_gradient)
    {
        let (om, eta) = (load3::<L>(om, i), load3::<L>(eta, i));
        let len = (eta[0] * eta[0] + eta[1] * eta[1] + eta[2] * eta[2]).sqrt() + s(k.eta_epsilon);
        let n: [L; 3] = core::array::from_fn(|a| eta[a] / len);
        let c = cross(n, om);
        f = core::array::from_fn(|a| f[a] + s(k.confinement) * c[a]);
    }
    if shape.is_some() {
        let fk = curvature_lanes(k, L::load(&curv), normal.map(|c| L::load(&c)));
        f = core::array::from_fn(|a| f[a] + fk[a]);
    }
    if k.angular > 0.0
        && let Some(om) = input.angular_velocity
    {
        let c = cross(load3::<L>(om, i), vw);
        f = core::array::from_fn(|a| f[a] + s(k.angular) * c[a]);
    }
    let mut clamped = 0;
    if k.confinement > 0.0 || k.curvature_force > 0.0 || k.angular > 0.0 {
        let dv: [L; 3] = core::array::from_fn(|a| dt * f[a]);
        let len2 = dv[0] * dv[0] + dv[1] * dv[1] + dv[2] * dv[2];
        let over = len2.gt(s(k.max_dv * k.max_dv));
        let scale = L::select(over, s(k.max_dv) / len2.sqrt(), s(1.0));
        clamped = L::bits(over & is_wave);
        vd = core::array::from_fn(|a| vd[a] + L::select(over, dv[a] * scale, dv[a]));
    }
    let mut xw: [L; 3] = core::array::from_fn(|a| x[a] + dt * vd[a]);
    let mut corrected = 0;
    if k.blend > 0.0 && L::bits(is_wave) != 0 {
        let moved;
        (xw, moved) = correct_lanes(k, input, xw, is_wave);
        corrected = L::bits(moved).count_ones() as usize;
    }

    // Spray: ballistic.
    let xb: [L; 3] = core::array::from_fn(|a| x[a] + dt * (v[a] + s(k.half_g_dt[a])));
    let vb: [L; 3] = core::array::from_fn(|a| v[a] + s(k.g_dt[a]));

    let pick = |a: [L; 3], b: [L; 3], c: [L; 3], old: [L; 3]| -> [L; 3] {
        core::array::from_fn(|d| {
            L::select(is_surface, a[d], L::select(is_wave, b[d], L::select(is_spray, c[d], old[d])))
        })
    };
    let nx = pick(xs, xw, xb, x);
    let nv = pick(vs, vd, vb, v);
    let ok = nx[0].finite()
        & nx[1].finite()
        & nx[2].finite()
        & nv[0].finite()
        & nv[1].finite()
        & nv[2].finite();
    let nx: [L; 3] = core::array::from_fn(|a| L::select(ok, nx[a], x[a]));
    let nv: [L; 3] = core::array::from_fn(|a| L::select(ok, nv[a], v[a]));
    nx[0].store(&mut foam.x[i..]);
    nx[1].store(&mut foam.y[i..]);
    nx[2].store(&mut foam.z[i..]);
    nv[0].store(&mut foam.vx[i..]);
    nv[1].store(&mut foam.vy[i..]);
    nv[2].store(&mut foam.vz[i..]);

    let bad = !L::bits(ok) & lane_bits::<L>();
    stats.non_finite += bad.count_ones() as usize;
    stats.clamped += clamped.count_ones() as usize;
    stats.corrected += corrected;
    stats.submerged += L::bits(submerged & is_surface).count_ones() as usize;
    for (kind, m) in [is_surface, is_wave, is_spray].into_iter().enumerate() {
        stats.by_kind[kind] += L::bits(m).count_ones() as usize;
    }
}

/// f_κ of [`AdvectConsts::lookups_at`] in lanes from each lane's H and view-space normal
/// (H = NaN where a lane has none: the force is then zero).
#[inline(always)]
fn curvature_lanes<L: Lane>(k: &AdvectConsts<f32>, h: L, nv: [L; 3]) -> [L; 3] {
    let s = L::splat;
    let (one, zero) = (s(1.0), s(0.0));
    let ratio = h * s(k.inv_curvature_ref);
    let c = L::select(ratio.gt(one), one, L::select(ratio.lt(s(-1.0)), s(-1.0), ratio));
    let kf = zero - s(k.curvature_force) * c;
    let m = &k.normal_to_world;
    let w: [L; 3] =
        core::array::from_fn(|j| s(m[0][j]) * nv[0] + s(m[1][j]) * nv[1] + s(m[2][j]) * nv[2]);
    let len = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
    let unit = len.gt(zero);
    let nw = w.map(|c| L::select(unit, c / len, zero));
    let ok = h.finite() & nw[0].finite() & nw[1].finite() & nw[2].finite();
    nw.map(|c| L::select(ok, kf * c, zero))
}

fn lane_bits<L: Lane>() -> u32 {
    if L::WIDTH == 32 { u32::MAX } else { (1 << L::WIDTH) - 1 }
}

/// Eq. 1–2 in lanes, the same operations as [`AdvectConsts::project`]: (xp, yp, zp) and the
/// lanes in front of the camera (w > 0; the others hold garbage).
#[inline(always)]
fn project_lanes<L: Lane>(k: &AdvectConsts<f32>, x: [L; 3]) -> ([L; 3], L::Mask) {
    let s = L::splat;
    let row = |r: [f32; 4]| s(r[0]) * x[0] + s(r[1]) * x[1] + s(r[2]) * x[2] + s(r[3]);
    let (xc, yc, zc, w) = (row(k.p[0]), row(k.p[1]), row(k.p[2]), row(k.p[3]));
    let two_w = s(2.0) * w;
    let sp = [s(k.screen[0]) * (s(0.5) + xc / two_w), s(k.screen[1]) * (s(0.5) + yc / two_w), zc];
    (sp, w.gt(s(0.0)))
}

/// The entry of [`nodes_lanes`] for no node.
pub(crate) const NO_NODE: u32 = u32::MAX;

/// [`AdvectConsts::node`] of each lane's screen point, [`NO_NODE`] off the grid or for lanes
/// outside `front`, all in lanes.
#[inline(always)]
pub(crate) fn nodes_lanes<L: Lane>(k: &AdvectConsts<f32>, sp: [L; 3], front: L::Mask) -> [u32; 8] {
    let (h, half, zero) = (L::splat(k.screen[2]), L::splat(0.5), L::splat(0.0));
    let (ti, tj) = (sp[0] / h + half, sp[1] / h + half);
    let (nx, ny) = (L::splat(k.nodes.0 as f32), L::splat(k.nodes.1 as f32));
    let on = front & ti.ge(zero) & tj.ge(zero) & ti.lt(nx) & tj.lt(ny);
    // Where `on`, 0 ≤ t < n: the truncation is the floor, and the index is below the
    // camera's node limit (2²⁶).
    L::node_index(ti, tj, k.nodes.0 as u32, on)
}

/// §9d (the reference's `correct`) for the lanes of `wave`, in lanes: the positions (unmoved lanes keep theirs)
/// and the lanes that moved.
#[inline(always)]
fn correct_lanes<L: Lane>(
    k: &AdvectConsts<f32>,
    input: &AdvectInput,
    p: [L; 3],
    wave: L::Mask,
) -> ([L; 3], L::Mask) {
    let s = L::splat;
    let (sp, front) = project_lanes(k, p);
    let node = nodes_lanes(k, sp, front);
    let mut depth = [f32::NAN; 8];
    for (d, &n) in depth.iter_mut().zip(&node).take(L::WIDTH) {
        if n != NO_NODE {
            *d = input.maps.depth[n as usize];
        }
    }
    let z = L::load(&depth);
    let gap = z - sp[2];
    let far = gap.gt(s(k.tolerance)) | gap.lt(s(0.0 - k.tolerance));
    // No node: z = NaN, not finite.
    let ok = wave & z.finite() & far;
    let q = unproject_lanes(k, [sp[0], sp[1], sp[2] + s(k.blend) * gap]);
    let moved = ok & q[0].finite() & q[1].finite() & q[2].finite();
    (core::array::from_fn(|a| L::select(moved, q[a], p[a])), moved)
}

/// Eq. 7–8 in lanes, the same operations as [`AdvectConsts::unproject`].
#[inline(always)]
fn unproject_lanes<L: Lane>(k: &AdvectConsts<f32>, sp: [L; 3]) -> [L; 3] {
    let s = L::splat;
    let two = s(2.0);
    let nx = s(0.0 - 1.0) + two * sp[0] / s(k.screen[0]);
    let ny = s(0.0 - 1.0) + two * sp[1] / s(k.screen[1]);
    let q = &k.q;
    let den = s(q[3][0]) * nx + s(q[3][1]) * ny + s(q[3][3]);
    let w = (s(1.0) - s(q[3][2]) * sp[2]) / den;
    let (a, b) = (nx * w, ny * w);
    core::array::from_fn(|c| s(q[c][0]) * a + s(q[c][1]) * b + s(q[c][2]) * sp[2] + s(q[c][3]) * w)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lane::Wide;

    /// `node` rounds to the nearest node and refuses the grid's outside and NaN; the lanes
    /// give the same node for every lane, in both lane types.
    #[test]
    fn nodes_are_the_nearest_on_the_grid_and_agree_in_lanes() {
        let camera = Camera::look_at_perspective(
            glam::Vec3::new(0.0, 1.5, 5.0),
            glam::Vec3::ZERO,
            glam::Vec3::Y,
            0.8,
            0.1,
            20.0,
            64,
            32,
            2.0,
        )
        .unwrap();
        let k = AdvectConsts::<f32>::new(&camera, &Params::default(), 1.0, 0, 0.01).unwrap();
        let (nx, ny) = k.nodes;
        assert_eq!((nx, ny), (33, 17));
        let below = -1.0f32 - f32::EPSILON;
        let xs = [-1.0, below, 0.0, 0.99, 1.0, 3.2, 64.99, 65.0, 1e30, f32::INFINITY, f32::NAN];
        assert_eq!(k.node(-1.0, -1.0), Some(0));
        assert_eq!(k.node(below, 0.0), None);
        assert_eq!(k.node(0.99, 0.0), Some(0));
        assert_eq!(k.node(1.0, 0.0), Some(1));
        assert_eq!(k.node(64.99, 32.99), Some(16 * nx + 32));
        assert_eq!(k.node(65.0, 0.0), None);
        assert_eq!(k.node(0.0, 33.0), None);
        assert_eq!(k.node(f32::NAN, 0.0), None);
        assert_eq!(k.node(0.0, f32::NEG_INFINITY), None);
        let pairs: [(f32, f32); 121] = core::array::from_fn(|p| (xs[p / 11], xs[p % 11]));
        let width = <Wide as Lane>::WIDTH;
        for chunk in pairs.chunks(width).filter(|c| c.len() == width) {
            let px: [f32; 8] = core::array::from_fn(|l| chunk.get(l).map_or(0.0, |p| p.0));
            let py: [f32; 8] = core::array::from_fn(|l| chunk.get(l).map_or(0.0, |p| p.1));
            let front = <Wide as Lane>::splat(1.0).gt(<Wide as Lane>::splat(0.0));
            let sp = [Wide::load(&px), Wide::load(&py), Wide::splat(0.0)];
            let wide = nodes_lanes::<Wide>(&k, sp, front);
            for (l, &(x, y)) in chunk.iter().enumerate() {
                let want = k.node(x, y).map_or(NO_NODE, |n| n as u32);
                assert_eq!(wide[l], want, "({x}, {y}) in lane {l}");
                assert_eq!(nodes_lanes::<f32>(&k, [x, y, 0.0], true)[0], want, "({x}, {y})");
            }
        }
    }
}
