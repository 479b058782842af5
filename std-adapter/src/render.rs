//! Foam pictures: the water shaded from the depth map Z, and the live foam composited over it
//! with the rendered alpha of METHOD §11, foam under the water surface culled by the visibility
//! gate of METHOD §10 step 1.
//!
//! These pictures are for looking at the method's output and for the "no visual loss" measure
//! of METHOD §10 step 6, which compares foam-only pictures ([`RenderOptions::foam_only`]) by
//! [`crate::picture::psnr`]; they are not a production renderer.
//!
//! **Foam as optical depth.** A particle of alpha α and footprint profile k(q) (q = distance
//! from its projected centre over its splat radius) adds τ = −ln(1 − α)·k(q) to each pixel it
//! covers; a pixel then shows foam coverage 1 − e^(−Στ) in the τ-weighted mean colour of the
//! kinds over it. An isolated particle has alpha α at its centre (up to the fixed-point
//! rounding), overlapping particles saturate as 1 − Π(1 − αᵢ), and the sums are kept per pixel in 16.16 fixed point, so they
//! are exactly commutative: the picture depends neither on the order of the pool nor on the
//! thread count.
//!
//! **Threads.** The foam is projected in parallel chunks, binned by band of
//! [`BAND_ROWS`] picture rows, and each band is shaded, splatted and composited by one rayon
//! task; every pixel is computed from the same inputs by the same operations whatever the
//! thread count.

use crate::error::{Error, Result};
use crate::picture::Image;
use froth_core::lifetime::fade;
use froth_core::{Camera, FoamKind, FoamView, Maps, Params, ProjectConsts};
use glam::{Mat4, Vec3};
use rayon::prelude::*;

/// Picture rows per rayon task.
pub const BAND_ROWS: usize = 16;

/// Fixed-point units per unit of optical depth τ (16.16).
const TAU_ONE: f32 = 65536.0;

/// Largest alpha a particle is drawn with: keeps −ln(1 − α) finite.
const MAX_ALPHA: f32 = 0.999;

/// Foam particles projected per parallel chunk.
const FOAM_CHUNK: usize = 1 << 15;

/// The water's body colour, lit by the sun (display RGB in [0, 1]).
const WATER_DEEP: Vec3 = Vec3::new(0.03, 0.17, 0.32);
/// Share of the body colour seen without direct sun.
const WATER_AMBIENT: f32 = 0.35;
/// The sky the water reflects at grazing angles.
const SKY: Vec3 = Vec3::new(0.55, 0.68, 0.80);
/// Strength of the sun's highlight (kept weak, so it does not read as foam).
const SPECULAR: f32 = 0.25;
/// Blinn–Phong exponent of the highlight.
const SHININESS: i32 = 64;
/// Fresnel reflectance of water at normal incidence.
const FRESNEL_F0: f32 = 0.02;
/// Where no water covers the screen (Z = +∞).
const BACKGROUND: Vec3 = Vec3::new(0.05, 0.06, 0.08);

/// The sampling of the picture.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Resolution {
    /// One picture pixel per screen pixel, W × H (the default): foam particles are often smaller
    /// than a node, so only the screen's own pixels show their size and shape; the smooth water
    /// shading is interpolated bilinearly between nodes.
    #[default]
    Pixels,
    /// One picture pixel per node of the grid, nx × ny (METHOD §1), row 0 of the grid at the
    /// bottom like the map pictures of [`crate::picture`]: cheap, and exactly the resolution of
    /// Z.
    Nodes,
}

/// How a foam particle's opacity falls off from its projected centre, as a function of
/// q² = (distance / splat radius)².
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Profile {
    /// k = min(1, 2·(1 − q²)): a flat disc out to q = 1/√2 with a short edge, a crisp fleck.
    Sharp,
    /// k = (1 − q²)²: a soft blob whose edges blend with its neighbours, a cloud.
    Soft,
}

impl Profile {
    #[inline]
    fn weight(self, q2: f32) -> f32 {
        let t = 1.0 - q2;
        match self {
            Profile::Sharp => (2.0 * t).min(1.0),
            Profile::Soft => t * t,
        }
    }
}

/// How one kind of foam (METHOD §7) is drawn.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FoamStyle {
    /// Display RGB in [0, 1] (foam-only pictures draw every kind white).
    pub colour: [f32; 3],
    /// Alpha of a fully faded-in particle, in [0, 1]; the drawn alpha is this times the fade
    /// of METHOD §11.
    pub opacity: f32,
    /// Splat radius in units of r_s = `density_radius`·h screen pixels, the footprint the
    /// density stage counts (METHOD §10: "r_s = rp of a foam particle"). Foam is a screen-space
    /// sprite of fixed size, so ρ_max overlapping splats saturate wherever the density stage
    /// removed foam, which is what lets it remove foam without visible loss.
    pub radius: f32,
    /// Opacity profile over the splat.
    pub profile: Profile,
}

/// Settings of a foam picture.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderOptions {
    /// Screen pixels or grid nodes.
    pub resolution: Resolution,
    /// Black background and white foam coverage only (the visual-loss measure of METHOD §10
    /// step 6); foam under the water is still hidden.
    pub foam_only: bool,
    /// Style per kind, indexed by `FoamKind as usize`.
    pub styles: [FoamStyle; FoamKind::COUNT],
    /// Smallest splat radius in picture pixels. At least √2/2 makes every particle on the
    /// picture reach a pixel centre; a particle projected smaller keeps its optical depth by
    /// area, τ·(r/r_min)², so distant foam gets fainter rather than fatter.
    pub min_radius: f32,
    /// Largest splat radius in picture pixels (bounds the cost of foam right at the lens).
    pub max_radius: f32,
    /// Direction towards the sun, in world space (need not be unit length).
    pub sun: [f32; 3],
}

impl Default for RenderOptions {
    /// Wave foam pure white, crisp and small (½ r_s, alpha 0.9); surface foam creamy, soft and
    /// wider (r_s, alpha 0.6, so it reads as a cloudy layer); spray light blue-grey points
    /// (⅜ r_s, alpha 0.7); splats of 1 to 32 pixels; the sun high behind the viewer's left.
    fn default() -> Self {
        let mut styles =
            [FoamStyle { colour: [1.0; 3], opacity: 0.9, radius: 0.5, profile: Profile::Sharp };
                FoamKind::COUNT];
        styles[FoamKind::Surface as usize] = FoamStyle {
            colour: [0.95, 0.93, 0.86],
            opacity: 0.6,
            radius: 1.0,
            profile: Profile::Soft,
        };
        styles[FoamKind::Spray as usize] = FoamStyle {
            colour: [0.72, 0.79, 0.86],
            opacity: 0.7,
            radius: 0.375,
            profile: Profile::Sharp,
        };
        Self {
            resolution: Resolution::Pixels,
            foam_only: false,
            styles,
            min_radius: 1.0,
            max_radius: 32.0,
            sun: [-0.3, 1.0, 0.4],
        }
    }
}

impl RenderOptions {
    /// The defaults with a black background and white foam coverage.
    pub fn foam_only() -> Self {
        Self { foam_only: true, ..Self::default() }
    }

    fn validate(&self) -> Result<()> {
        let bad = |name, message: String| Err(Error::Setting { name, message });
        if !(self.min_radius.is_finite() && self.min_radius > 0.0) {
            return bad("min_radius", format!("{} must be finite and > 0", self.min_radius));
        }
        if !(self.max_radius.is_finite() && self.max_radius >= self.min_radius) {
            return bad(
                "max_radius",
                format!("{} must be finite and >= min_radius", self.max_radius),
            );
        }
        let sun = Vec3::from(self.sun);
        if !(sun.is_finite() && sun.length_squared() > 0.0) {
            return bad("sun", format!("{:?} must be finite and not zero", self.sun));
        }
        for s in &self.styles {
            if !(0.0..=1.0).contains(&s.opacity) {
                return bad("styles.opacity", format!("{} must be in [0, 1]", s.opacity));
            }
            if !(s.radius.is_finite() && s.radius >= 0.0) {
                return bad("styles.radius", format!("{} must be finite and >= 0", s.radius));
            }
            if !s.colour.iter().all(|c| (0.0..=1.0).contains(c)) {
                return bad("styles.colour", format!("{:?} must be in [0, 1]", s.colour));
            }
        }
        Ok(())
    }
}

/// The water alone: [`foam_picture`] of an empty pool.
///
/// Errors as [`foam_picture`].
pub fn water_picture(
    camera: &Camera,
    params: &Params,
    maps: &Maps,
    opts: &RenderOptions,
) -> Result<Image> {
    let scene = Scene::new(camera, params, maps, opts)?;
    Ok(scene.draw(&Bins::default()))
}

/// A picture of the water and the live foam from `camera` (see the module docs).
///
/// Water: nodes with finite Z are shaded from normals that this function computes itself by
/// central differences of the view-space points unprojected from Z (METHOD eq. 7–8), one-sided
/// where a neighbour is empty or more than z_max = `params.depth_jump` away (METHOD §2
/// silhouettes): a Lambert term on a deep-water blue, a weak highlight and a Fresnel mix
/// towards the sky at grazing angles. Nodes with Z = +∞ are background.
///
/// Foam: every particle is projected by eq. 1–2 and drawn as a screen-space splat of its kind's
/// style radius times r_s = `density_radius`·h (the footprint METHOD §10 counts), with
/// alpha = style opacity · `fade(age, life, fade_in, fade_out)` (METHOD §11) and skipped at
/// pixels where it lies under the water surface, zp > Z + ε_z with ε_z =
/// `params.surface_tolerance` (METHOD §10 step 1); particles behind the camera, off the picture,
/// of alpha 0 or with an unknown kind draw nothing.
///
/// Errors: invalid `params` or `opts`, maps of another grid than the camera's, or foam columns
/// of different lengths.
pub fn foam_picture(
    camera: &Camera,
    params: &Params,
    maps: &Maps,
    foam: &FoamView,
    opts: &RenderOptions,
) -> Result<Image> {
    let scene = Scene::new(camera, params, maps, opts)?;
    let n = foam.len();
    for (column, got) in [
        ("foam.y", foam.y.len()),
        ("foam.z", foam.z.len()),
        ("foam.life", foam.life.len()),
        ("foam.age", foam.age.len()),
        ("foam.kind", foam.kind.len()),
    ] {
        if got != n {
            return Err(froth_core::Error::LengthMismatch { column, expected: n, got }.into());
        }
    }
    let chunks: Vec<Vec<Sprite>> = (0..n.div_ceil(FOAM_CHUNK))
        .into_par_iter()
        .map(|c| {
            let range = c * FOAM_CHUNK..((c + 1) * FOAM_CHUNK).min(n);
            range.filter_map(|k| scene.sprite(foam, k)).collect()
        })
        .collect();
    let bins = Bins::new(&chunks, scene.rows);
    Ok(scene.draw(&bins))
}

/// A foam particle on the picture: centre (u, v) in picture pixels (u to the right, v down from
/// the top row, pixel centres at integers), depth zp, splat radius r in picture pixels, optical
/// depth at its centre in fixed point, kind.
#[derive(Clone, Copy, Debug, Default)]
struct Sprite {
    u: f32,
    v: f32,
    z: f32,
    r: f32,
    tau: f32,
    kind: u8,
}

impl Sprite {
    /// First and last picture row the splat reaches (may lie outside the picture).
    fn rows(&self) -> (i64, i64) {
        (ceil(self.v - self.r), floor(self.v + self.r))
    }
}

/// The sprites of each band, stored band after band so a band reads its sprites in sequence:
/// band b holds `sprites[start[b]..start[b + 1]]`, a sprite reaching several bands is in each.
#[derive(Debug, Default)]
struct Bins {
    start: Vec<usize>,
    sprites: Vec<Sprite>,
}

impl Bins {
    /// Sorts the sprites, chunk after chunk, into the bands of a picture of `rows` rows (a
    /// counting sort, stable).
    fn new(chunks: &[Vec<Sprite>], rows: usize) -> Self {
        let sprites = || chunks.iter().flatten();
        let bands = rows.div_ceil(BAND_ROWS);
        let span = |s: &Sprite| {
            let (lo, hi) = s.rows();
            let last = rows as i64 - 1;
            (lo.clamp(0, last) as usize / BAND_ROWS, hi.clamp(0, last) as usize / BAND_ROWS)
        };
        let mut start = vec![0usize; bands + 1];
        for s in sprites() {
            let (b0, b1) = span(s);
            for c in &mut start[b0 + 1..=b1 + 1] {
                *c += 1;
            }
        }
        for b in 0..bands {
            start[b + 1] += start[b];
        }
        let mut fill = start.clone();
        let mut sorted = vec![Sprite::default(); start[bands]];
        for s in sprites() {
            let (b0, b1) = span(s);
            for f in &mut fill[b0..=b1] {
                sorted[*f] = *s;
                *f += 1;
            }
        }
        Self { start, sprites: sorted }
    }

    fn band(&self, b: usize) -> &[Sprite] {
        match (self.start.get(b), self.start.get(b + 1)) {
            (Some(&s), Some(&e)) => &self.sprites[s..e],
            _ => &[],
        }
    }
}

/// Everything a band needs: the picture's sampling, node colours and the foam's constants.
struct Scene<'a> {
    maps: &'a Maps<'a>,
    opts: &'a RenderOptions,
    cols: usize,
    rows: usize,
    /// Picture pixel (c, r) samples screen point (c·step + offset, (rows − 1 − r)·step + offset).
    step: f32,
    offset: f32,
    depth_jump: f32,
    surface_tolerance: f32,
    /// P = projection·view (eq. 1).
    p: Mat4,
    /// r_s in picture pixels: a style of radius k splats k·`splat_radius` pixels.
    splat_radius: f32,
    fade_in: f32,
    fade_out: f32,
    /// Shaded colour per node (empty in foam-only pictures).
    node_colour: Vec<Vec3>,
}

impl<'a> Scene<'a> {
    fn new(
        camera: &Camera,
        params: &Params,
        maps: &'a Maps<'a>,
        opts: &'a RenderOptions,
    ) -> Result<Self> {
        // The checks projection makes of the camera and parameters.
        ProjectConsts::<f32>::new(camera, params)?;
        opts.validate()?;
        let g = camera.grid();
        if maps.grid != g {
            return Err(
                froth_core::Error::WorkspaceMismatch { what: "screen grid of the maps" }.into()
            );
        }
        if maps.depth.len() != g.nodes() {
            return Err(froth_core::Error::BufferTooSmall {
                buffer: "maps.depth",
                needed: g.nodes(),
                got: maps.depth.len(),
            }
            .into());
        }
        let (cols, rows, step, offset) = match opts.resolution {
            Resolution::Pixels => (g.width as usize, g.height as usize, 1.0, 0.5),
            Resolution::Nodes => (g.nx, g.ny, g.spacing, 0.0),
        };
        let mut scene = Self {
            maps,
            opts,
            cols,
            rows,
            step,
            offset,
            depth_jump: params.depth_jump,
            surface_tolerance: params.surface_tolerance,
            p: camera.p(),
            splat_radius: params.density_radius * g.spacing / step,
            fade_in: params.fade_in,
            fade_out: params.fade_out,
            node_colour: Vec::new(),
        };
        if !opts.foam_only {
            scene.node_colour = scene.shade_nodes(camera);
        }
        Ok(scene)
    }

    /// Lambert + highlight + Fresnel colour of every node (background where Z = +∞).
    fn shade_nodes(&self, camera: &Camera) -> Vec<Vec3> {
        let g = self.maps.grid;
        let z = self.maps.depth;
        let view = camera.view();
        let sun = view.transform_vector3(Vec3::from(self.opts.sun)).normalize();
        // View-space point of every covered node (NaN where empty or not unprojectable).
        let mut points = vec![Vec3::NAN; g.nodes()];
        points.par_chunks_mut(g.nx).enumerate().for_each(|(j, row)| {
            for (i, p) in row.iter_mut().enumerate() {
                let zp = z[j * g.nx + i];
                if zp.is_finite() {
                    let s = Vec3::new(i as f32 * g.spacing, j as f32 * g.spacing, zp);
                    if let Some(w) = camera.unproject_point(s) {
                        *p = view.transform_point3(w);
                    }
                }
            }
        });
        let mut colour = vec![BACKGROUND; g.nodes()];
        colour.par_chunks_mut(g.nx).enumerate().for_each(|(j, row)| {
            for (i, c) in row.iter_mut().enumerate() {
                let n = j * g.nx + i;
                let p = points[n];
                if !p.is_finite() {
                    continue;
                }
                // A neighbour counts when it is covered and on the same side of a silhouette.
                let near = |m: usize| {
                    let q = points[m];
                    (q.is_finite() && (z[m] - z[n]).abs() <= self.depth_jump).then_some(q)
                };
                let diff = |lo: Option<Vec3>, hi: Option<Vec3>| match (lo, hi) {
                    (Some(a), Some(b)) => Some(b - a),
                    (None, Some(b)) => Some(b - p),
                    (Some(a), None) => Some(p - a),
                    (None, None) => None,
                };
                let dx = diff(
                    (i > 0).then(|| near(n - 1)).flatten(),
                    (i + 1 < g.nx).then(|| near(n + 1)).flatten(),
                );
                let dy = diff(
                    (j > 0).then(|| near(n - g.nx)).flatten(),
                    (j + 1 < g.ny).then(|| near(n + g.nx)).flatten(),
                );
                let to_eye = (-p).normalize_or_zero();
                let normal = match (dx, dy) {
                    (Some(dx), Some(dy)) => dx.cross(dy).normalize_or_zero(),
                    _ => Vec3::ZERO,
                };
                // Nodes without a tangent plane (isolated, or on a thin sliver) face the eye.
                let normal = if normal == Vec3::ZERO { to_eye } else { normal };
                let normal = if normal.dot(to_eye) < 0.0 { -normal } else { normal };
                *c = shade(normal, to_eye, sun);
            }
        });
        colour
    }

    /// Water colour and depth at picture pixel (c, r).
    #[inline]
    fn water_at(&self, c: usize, r: usize) -> (Vec3, f32) {
        let g = self.maps.grid;
        let z = self.maps.depth;
        let node = |n: usize| {
            let colour = if self.opts.foam_only { Vec3::ZERO } else { self.node_colour[n] };
            (colour, z[n])
        };
        match self.opts.resolution {
            Resolution::Nodes => node((self.rows - 1 - r) * g.nx + c),
            Resolution::Pixels => {
                let u = ((c as f32 * self.step + self.offset) / g.spacing)
                    .clamp(0.0, (g.nx - 1) as f32);
                let v = ((((self.rows - 1 - r) as f32) * self.step + self.offset) / g.spacing)
                    .clamp(0.0, (g.ny - 1) as f32);
                let (i0, j0) = ((u as usize).min(g.nx - 2), (v as usize).min(g.ny - 2));
                let (fx, fy) = (u - i0 as f32, v - j0 as f32);
                let n00 = j0 * g.nx + i0;
                let corners = [n00, n00 + 1, n00 + g.nx, n00 + g.nx + 1];
                let (lo, hi) =
                    corners.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &n| {
                        (a.min(z[n]), b.max(z[n]))
                    });
                if hi.is_finite() && hi - lo <= self.depth_jump {
                    let w = [(1.0 - fx) * (1.0 - fy), fx * (1.0 - fy), (1.0 - fx) * fy, fx * fy];
                    let mut colour = Vec3::ZERO;
                    let mut depth = 0.0;
                    for (&n, &w) in corners.iter().zip(&w) {
                        colour += node(n).0 * w;
                        depth += z[n] * w;
                    }
                    (colour, depth)
                } else {
                    // Across a silhouette or an edge of the water: the nearest node.
                    let (i, j) = ((u + 0.5) as usize, (v + 0.5) as usize);
                    node(j.min(g.ny - 1) * g.nx + i.min(g.nx - 1))
                }
            }
        }
    }

    /// Projects foam particle `k` (eq. 1–2) to a sprite; `None` when it draws nothing.
    fn sprite(&self, foam: &FoamView, k: usize) -> Option<Sprite> {
        let kind = FoamKind::from_u8(foam.kind[k])?;
        let style = &self.opts.styles[kind as usize];
        let alpha = (style.opacity * fade(foam.age[k], foam.life[k], self.fade_in, self.fade_out))
            .min(MAX_ALPHA);
        if alpha.is_nan() || alpha <= 0.0 {
            return None;
        }
        let c = self.p * Vec3::new(foam.x[k], foam.y[k], foam.z[k]).extend(1.0);
        if c.w.is_nan() || c.w <= 0.0 {
            return None;
        }
        let g = self.maps.grid;
        let (xp, yp) = (g.width * (0.5 + c.x / (2.0 * c.w)), g.height * (0.5 + c.y / (2.0 * c.w)));
        let r = self.splat_radius * style.radius;
        let u = (xp - self.offset) / self.step;
        let v = (self.rows - 1) as f32 - (yp - self.offset) / self.step;
        let mut tau = -(-alpha).ln_1p() * TAU_ONE;
        let r = if r < self.opts.min_radius {
            tau *= (r / self.opts.min_radius).powi(2);
            self.opts.min_radius
        } else {
            r.min(self.opts.max_radius)
        };
        let on_picture = u + r >= 0.0
            && u - r <= (self.cols - 1) as f32
            && v + r >= 0.0
            && v - r <= (self.rows - 1) as f32;
        let finite = u.is_finite() && v.is_finite() && c.z.is_finite() && r.is_finite();
        (finite && on_picture && tau >= 0.5).then_some(Sprite {
            u,
            v,
            z: c.z,
            r,
            tau,
            kind: kind as u8,
        })
    }

    /// Shades, splats and composites every band.
    fn draw(&self, bins: &Bins) -> Image {
        let mut img = Image::new(self.cols, self.rows);
        img.rgb.par_chunks_mut(BAND_ROWS * self.cols * 3).enumerate().for_each(|(b, out)| {
            self.draw_band(b * BAND_ROWS, out, bins.band(b));
        });
        img
    }

    fn draw_band(&self, r0: usize, out: &mut [u8], band: &[Sprite]) {
        let cols = self.cols;
        let rows = out.len() / (3 * cols);
        let (mut water, mut depth) =
            (Vec::with_capacity(rows * cols), Vec::with_capacity(rows * cols));
        for r in r0..r0 + rows {
            for c in 0..cols {
                let (w, z) = self.water_at(c, r);
                water.push(w);
                depth.push(z);
            }
        }
        let mut tau = vec![[0u32; FoamKind::COUNT]; rows * cols];
        for s in band {
            let eps = self.surface_tolerance;
            match self.opts.styles[s.kind as usize].profile {
                Profile::Sharp => {
                    splat(s, r0, cols, &depth, eps, &mut tau, |q2| Profile::Sharp.weight(q2))
                }
                Profile::Soft => {
                    splat(s, r0, cols, &depth, eps, &mut tau, |q2| Profile::Soft.weight(q2))
                }
            }
        }
        let styles = &self.opts.styles;
        for ((px, &w), t) in out.chunks_exact_mut(3).zip(&water).zip(&tau) {
            let mut colour = w;
            if t.iter().any(|&t| t > 0) {
                let mut total = 0.0;
                let mut foam = Vec3::ZERO;
                for (kind, &t) in t.iter().enumerate() {
                    let t = t as f32 / TAU_ONE;
                    total += t;
                    let c = if self.opts.foam_only {
                        Vec3::ONE
                    } else {
                        Vec3::from(styles[kind].colour)
                    };
                    foam += c * t;
                }
                let cover = -(-total).exp_m1();
                colour = w + (foam / total - w) * cover;
            }
            for (o, c) in px.iter_mut().zip(colour.to_array()) {
                *o = (c.clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
            }
        }
    }
}

/// Adds sprite `s`'s optical depth, `weight(q²)` of it at each pixel, to the pixels of the band
/// starting at picture row `r0` that it covers and is not under the water at (`depth` + `eps`).
/// Generic over the profile so each profile gets its own loop.
#[inline(always)]
fn splat(
    s: &Sprite,
    r0: usize,
    cols: usize,
    depth: &[f32],
    eps: f32,
    tau: &mut [[u32; FoamKind::COUNT]],
    weight: impl Fn(f32) -> f32,
) {
    let rows = depth.len() / cols;
    let (lo, hi) = s.rows();
    let (lo, hi) = (lo.max(r0 as i64), hi.min((r0 + rows) as i64 - 1));
    let (r2, inv_r2, kind) = (s.r * s.r, 1.0 / (s.r * s.r), s.kind as usize);
    for r in lo..=hi {
        let dy = r as f32 - s.v;
        // Only the chord of the disc on this row.
        let half = (r2 - dy * dy).max(0.0).sqrt();
        let c0 = ceil(s.u - half).max(0) as usize;
        let c1 = (floor(s.u + half) + 1).clamp(0, cols as i64) as usize;
        let line = (r as usize - r0) * cols;
        let dy2 = dy * dy;
        for c in c0..c1 {
            let dx = c as f32 - s.u;
            let q2 = (dx * dx + dy2) * inv_r2;
            let p = line + c;
            if q2 < 1.0 && s.z <= depth[p] + eps {
                let t = &mut tau[p][kind];
                *t = t.saturating_add((s.tau * weight(q2) + 0.5) as u32);
            }
        }
    }
}

/// ⌊x⌋ for the picture's coordinates (saturating far outside i64), without the libm call that
/// `f32::floor` is on baseline x86-64.
#[inline(always)]
fn floor(x: f32) -> i64 {
    let t = x as i64;
    t - ((t as f32) > x) as i64
}

/// ⌈x⌉, as [`floor`].
#[inline(always)]
fn ceil(x: f32) -> i64 {
    let t = x as i64;
    t + ((t as f32) < x) as i64
}

/// Water colour for unit `normal`, unit direction `to_eye` and unit direction `sun`, all in
/// view space: the body colour lit by Lambert over an ambient floor, a weak Blinn–Phong
/// highlight, mixed towards the sky by Schlick's Fresnel term.
fn shade(normal: Vec3, to_eye: Vec3, sun: Vec3) -> Vec3 {
    let lambert = normal.dot(sun).max(0.0);
    let body = WATER_DEEP * (WATER_AMBIENT + (1.0 - WATER_AMBIENT) * lambert);
    let half = (sun + to_eye).normalize_or_zero();
    let highlight = SPECULAR * normal.dot(half).max(0.0).powi(SHININESS);
    let fresnel = FRESNEL_F0 + (1.0 - FRESNEL_F0) * (1.0 - normal.dot(to_eye).max(0.0)).powi(5);
    body * (1.0 - fresnel) + SKY * fresnel + Vec3::splat(highlight)
}
