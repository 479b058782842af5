//! Shared support for the froth-core integration tests: one approximate-equality helper,
//! proptest configuration with a fixed seed, strategies that favour edge values, random
//! cameras and water scenes, and runners for the fast path and the references.
//!
//! Edge values (0, −0, denormals, ±∞, NaN, ±1e30, f32::MAX, 2²³+1, NaN payloads) and edge
//! placements (behind the camera, on the near plane, just in front of the eye, on the screen
//! border, just touching it with the footprint, exactly on a node) are drawn far more often
//! than chance: every strategy here mixes them in with weights of 1 in 3 to 1 in 6.

#![allow(dead_code)]

use froth_core::reference::{RefMaps, RefProjected};
use froth_core::{
    AccelSource, Camera, Capacities, Layout, MapsMut, Params, ProjectStats, Real, Runner,
    ScreenGrid, SplatStats, TILE, WaterView, Workspace, reference,
};
use glam::{DMat4, DVec3, DVec4, Mat4, Quat, Vec3};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

// ---------------------------------------------------------------------------------------------
// A runner that changes the split.

/// Cuts work into `.0` chunks and runs them last to first: results that depend on the chunk
/// count or order show up against [`froth_core::Serial`].
pub struct Reversed(pub usize);

impl Runner for Reversed {
    fn chunks(&self) -> usize {
        self.0
    }

    fn for_each<T: Send, F: Fn(&mut T) + Sync>(&mut self, items: &mut [T], task: F) {
        items.iter_mut().rev().for_each(task);
    }
}

// ---------------------------------------------------------------------------------------------
// Approximate equality.

/// `|a − b| ≤ abs + rel·max(|a|, |b|)`; equal infinities and two NaNs compare equal.
pub fn approx_eq(a: f64, b: f64, rel: f64, abs: f64) -> bool {
    if a == b || (a.is_nan() && b.is_nan()) {
        return true;
    }
    (a - b).abs() <= abs + rel * a.abs().max(b.abs())
}

/// Panics unless `approx_eq(a, b, rel, abs)`; the message shows both values, the difference
/// and the tolerance, plus an optional context (`format!` arguments after the tolerances).
#[macro_export]
macro_rules! assert_approx_eq {
    ($a:expr, $b:expr, rel = $rel:expr, abs = $abs:expr $(,)?) => {
        $crate::assert_approx_eq!($a, $b, rel = $rel, abs = $abs, "")
    };
    ($a:expr, $b:expr, rel = $rel:expr, abs = $abs:expr, $($ctx:tt)+) => {{
        let (a, b, rel, abs): (f64, f64, f64, f64) = ($a as f64, $b as f64, $rel as f64, $abs as f64);
        if !$crate::common::approx_eq(a, b, rel, abs) {
            panic!(
                "assert_approx_eq failed: {} = {a:e}, {} = {b:e}, |diff| = {:e} > {:e} \
                 (rel {rel:e}, abs {abs:e}) {}",
                stringify!($a),
                stringify!($b),
                (a - b).abs(),
                abs + rel * a.abs().max(b.abs()),
                format!($($ctx)+),
            );
        }
    }};
}

/// The unit roundoff of f32, 2⁻²⁴.
pub const EPS32: f64 = 1.0 / 16_777_216.0;

// ---------------------------------------------------------------------------------------------
// Proptest configuration.

/// `cases` cases from a fixed seed (override with `PROPTEST_RNG_SEED`, `PROPTEST_CASES`), no
/// regression files: a failure prints the shrunk input, and the fixed seed reproduces it.
pub fn config(cases: u32, seed: u64) -> Config {
    let base = Config::default();
    let from_env = |k: &str| std::env::var_os(k).is_some();
    Config {
        cases: if from_env("PROPTEST_CASES") { base.cases } else { cases },
        rng_seed: if from_env("PROPTEST_RNG_SEED") { base.rng_seed } else { RngSeed::Fixed(seed) },
        failure_persistence: None,
        max_shrink_iters: 2048,
        ..base
    }
}

// ---------------------------------------------------------------------------------------------
// Edge values.

/// Values that break naive float code: signed zeros, denormals, the smallest normal, ±∞,
/// NaNs (quiet, with a payload, all ones), ±1e30, ±f32::MAX, 2²³ + 1 and 2²⁴ + 1 (not
/// representable: rounds to 2²⁴), ±1 and f32::EPSILON.
pub const EDGE_F32: &[f32] = &[
    0.0,
    -0.0,
    1e-40,
    -1e-40,
    f32::MIN_POSITIVE,
    -f32::MIN_POSITIVE,
    f32::INFINITY,
    f32::NEG_INFINITY,
    f32::NAN,
    -f32::NAN,
    1e30,
    -1e30,
    f32::MAX,
    f32::MIN,
    8_388_609.0,
    16_777_217.0,
    1.0,
    -1.0,
    f32::EPSILON,
];

/// The non-finite values of [`EDGE_F32`] plus NaNs with payloads.
pub fn non_finite() -> Vec<f32> {
    vec![
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::NAN,
        -f32::NAN,
        f32::from_bits(0x7fc0_0001),
        f32::from_bits(u32::MAX),
    ]
}

/// An edge value (one in four) or a value of `normal`.
pub fn edgy(normal: core::ops::Range<f32>) -> impl Strategy<Value = f32> + Clone {
    prop_oneof![3 => normal, 1 => prop::sample::select(EDGE_F32)]
}

/// A finite value that stresses arithmetic but not validity: 0, −0, denormals, tiny or a
/// value of `normal`.
pub fn benign(normal: core::ops::Range<f32>) -> impl Strategy<Value = f32> + Clone {
    prop_oneof![
        6 => normal,
        1 => prop::sample::select(&[0.0f32, -0.0, 1e-40, -1e-40, 1e-20, f32::MIN_POSITIVE][..]),
    ]
}

// ---------------------------------------------------------------------------------------------
// Cameras.

/// How the camera projects.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Lens {
    /// `Mat4::perspective_rh_gl` with this vertical field of view (radians).
    Perspective {
        /// Vertical field of view.
        fov_y: f32,
    },
    /// `Mat4::orthographic_rh_gl` with this half height (world units), width by aspect.
    Orthographic {
        /// Half the view-volume height.
        half_height: f32,
    },
    /// Identity view and `orthographic_rh_gl(0, W, 0, H, near, far)`: world x, y are pixels,
    /// so particles can be put exactly on nodes, exactly on the border, or exactly rp outside.
    PixelOrtho,
}

/// Everything a test camera is built from (printed by proptest on failure).
#[derive(Clone, Debug, PartialEq)]
pub struct CameraSpec {
    /// The projection.
    pub lens: Lens,
    /// Eye position.
    pub eye: [f32; 3],
    /// Viewing direction (normalised when built); ignored when `straight_down`.
    pub dir: [f32; 3],
    /// Look straight down (−Y) with a horizontal up vector at angle `roll`.
    pub straight_down: bool,
    /// Roll of the up vector about the viewing direction (radians).
    pub roll: f32,
    /// Distance of the look-at target.
    pub target_dist: f32,
    /// Near plane distance.
    pub near: f32,
    /// Far plane distance.
    pub far: f32,
    /// Screen width W (px).
    pub width: u32,
    /// Screen height H (px).
    pub height: u32,
    /// Node spacing h (px).
    pub spacing: f32,
}

/// A camera and the spec it came from.
#[derive(Clone, Debug)]
pub struct TestCamera {
    /// How it was built.
    pub spec: CameraSpec,
    /// The validated camera.
    pub camera: Camera,
}

impl CameraSpec {
    /// The view matrix.
    pub fn view(&self) -> Mat4 {
        if self.lens == Lens::PixelOrtho {
            return Mat4::IDENTITY;
        }
        let eye = Vec3::from(self.eye);
        let (fwd, up0) = if self.straight_down {
            (-Vec3::Y, Vec3::new(libm::cosf(self.roll), 0.0, libm::sinf(self.roll)))
        } else {
            let f = Vec3::from(self.dir).normalize();
            let up = if f.y.abs() > 0.9 { Vec3::Z } else { Vec3::Y };
            (f, Quat::from_axis_angle(f, self.roll) * up)
        };
        Mat4::look_at_rh(eye, eye + fwd * self.target_dist, up0)
    }

    /// The projection matrix.
    pub fn projection(&self) -> Mat4 {
        let (w, h) = (self.width as f32, self.height as f32);
        let aspect = w / h;
        match self.lens {
            Lens::Perspective { fov_y } => {
                Mat4::perspective_rh_gl(fov_y, aspect, self.near, self.far)
            }
            Lens::Orthographic { half_height: hh } => {
                Mat4::orthographic_rh_gl(-hh * aspect, hh * aspect, -hh, hh, self.near, self.far)
            }
            Lens::PixelOrtho => Mat4::orthographic_rh_gl(0.0, w, 0.0, h, self.near, self.far),
        }
    }

    /// The camera, or the typed error `Camera::new` gives.
    pub fn build(&self) -> froth_core::Result<TestCamera> {
        let camera =
            Camera::new(self.view(), self.projection(), self.width, self.height, self.spacing)?;
        Ok(TestCamera { spec: self.clone(), camera })
    }
}

/// Screen sizes: mostly small, often powers of two, sometimes 1 px wide or high.
pub fn screen() -> impl Strategy<Value = (u32, u32)> + Clone {
    // Powers of two make the pixel camera's arithmetic exact (2/W), so footprints land
    // exactly on nodes and rims exactly through them.
    let pow2 = || prop::sample::select(&[8u32, 16, 32, 64, 128][..]);
    prop_oneof![
        4 => (1u32..=160, 1u32..=120),
        2 => (pow2(), pow2()),
        1 => (prop::sample::select(&[1u32, 2, 7, 8, 9, 31, 32, 33][..]), 1u32..=64),
        1 => (1u32..=64, prop::sample::select(&[1u32, 2, 31, 32, 33, 65][..])),
    ]
}

/// Node spacings, clipped later to the smaller screen side.
pub fn spacing() -> impl Strategy<Value = f32> + Clone {
    prop::sample::select(&[0.75f32, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 7.0][..])
}

/// Vertical fields of view, with the extremes 1e-3 rad and 179° often.
pub fn fov() -> impl Strategy<Value = f32> + Clone {
    prop_oneof![
        4 => 0.2f32..2.2,
        1 => Just(1e-3f32),
        1 => Just(179f32.to_radians()),
    ]
}

/// Random cameras: perspective (random eye, direction, roll, fov incl. 1e-3 rad and 179°,
/// near, far), orthographic, looking straight down with a horizontal up vector, and the pixel
/// orthographic camera; screens from 1×1 px.
pub fn camera_spec() -> impl Strategy<Value = CameraSpec> {
    let lens = prop_oneof![
        5 => fov().prop_map(|fov_y| Lens::Perspective { fov_y }),
        2 => (0.5f32..20.0).prop_map(|half_height| Lens::Orthographic { half_height }),
        2 => Just(Lens::PixelOrtho),
    ];
    let dir = prop_oneof![
        4 => [-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0],
        1 => prop::sample::select(&[[0.0f32, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.3, -1.0, 0.2]][..])
            .prop_map(|d| [d[0], d[1], d[2]]),
    ]
    .prop_filter("non-zero direction", |d| Vec3::from(*d).length() > 0.1);
    let eye = prop_oneof![
        4 => [-20.0f32..20.0, -20.0f32..20.0, -20.0f32..20.0],
        1 => Just([0.0f32, 0.0, 0.0]),
    ];
    let near_far = prop_oneof![
        3 => (-3.0f32..0.0, 1.0f32..4.0).prop_map(|(n, r)| {
            let near = libm::powf(10.0, n);
            (near, near * libm::powf(10.0, r))
        }),
        1 => Just((0.1f32, 20.0f32)),
    ];
    (lens, eye, dir, any::<bool>(), -3.2f32..3.2, 1.0f32..20.0, near_far, screen(), spacing())
        .prop_map(|(lens, eye, dir, down, roll, target_dist, (near, far), (width, height), h)| {
            let spacing = h.min(width.min(height) as f32);
            CameraSpec {
                lens,
                eye,
                dir,
                straight_down: down && lens != Lens::PixelOrtho,
                roll,
                target_dist,
                near,
                far,
                width,
                height,
                spacing,
            }
        })
}

/// A valid random camera (specs `Camera::new` rejects are filtered out; they are rare).
pub fn camera() -> impl Strategy<Value = TestCamera> {
    camera_spec().prop_filter_map("camera must be valid", |s| s.build().ok())
}

/// Cameras whose screen is small enough for thousand-particle scenes.
pub fn camera_bounded(max_nodes: usize) -> impl Strategy<Value = TestCamera> {
    camera().prop_filter("grid small enough", move |c| c.camera.grid().nodes() <= max_nodes)
}

// ---------------------------------------------------------------------------------------------
// Parameters.

/// Particle radii: mostly moderate (log-uniform 0.005..0.5, or whole pixels for the pixel
/// camera), sometimes extreme: denormal, 1e-20 (rp² underflows), 1e18 (rp² overflows), 1e30.
pub fn radius(extremes: bool) -> BoxedStrategy<f32> {
    let moderate = prop_oneof![
        3 => (-2.3f32..-0.3).prop_map(|e| libm::powf(10.0, e)),
        1 => prop::sample::select(&[0.25f32, 0.5, 1.0, 2.0, 2.5, 4.0, 7.5][..]),
    ];
    if !extremes {
        return moderate.boxed();
    }
    let extreme = prop::sample::select(&[1e-40f32, 1e-20, 1e18, 1e30, 50.0][..]);
    prop_oneof![8 => moderate, 1 => extreme].boxed()
}

/// Parameters with a random radius and `radius_ndc_half` either way; every other field keeps
/// its default (the stages under test read only these two).
pub fn params(extremes: bool) -> impl Strategy<Value = Params> {
    (radius(extremes), any::<bool>()).prop_map(|(r, half)| with_radius(r, half))
}

/// The default parameters with radius `r` and the given `radius_ndc_half`.
pub fn with_radius(r: f32, radius_ndc_half: bool) -> Params {
    Params { particle_radius: r, radius_ndc_half, ..Params::default() }
}

// ---------------------------------------------------------------------------------------------
// Water scenes.

/// Where a particle is put, relative to the camera. u, v are NDC (−1..1 spans the screen),
/// `depth` ∈ [0, 1] maps log-uniformly (perspective) or linearly (orthographic) onto
/// [near, far].
#[derive(Clone, Debug, PartialEq)]
pub enum Place {
    /// Inside (or a little outside) the view volume.
    Frustum { u: f64, v: f64, depth: f64 },
    /// On the node (i, j) = fractions of the grid, at a random depth.
    OnNode { i: f64, j: f64, depth: f64 },
    /// On a screen edge (`side` 0..4: left, right, bottom, top), with the centre pushed
    /// `outside` × rp beyond it (0: on the edge; 1: the footprint just touches the screen).
    Border { side: u8, along: f64, depth: f64, outside: f64 },
    /// Mirrored through the eye: behind the camera.
    Behind { u: f64, v: f64, depth: f64 },
    /// Exactly on the near plane (in exact arithmetic).
    NearPlane { u: f64, v: f64 },
    /// Between the eye and the near plane, `frac` × near in front of the eye (w → 0).
    NearEye { u: f64, v: f64, frac: f64 },
    /// A raw world position.
    World([f32; 3]),
}

/// One particle of a scene.
#[derive(Clone, Debug, PartialEq)]
pub struct ParticleSpec {
    /// Where it is.
    pub place: Place,
    /// Velocity v^{t+Δt}.
    pub vel: [f32; 3],
    /// Previous velocity v^t (for `AccelSource::PrevVelocity`).
    pub prev: [f32; 3],
    /// Given |Δv| (for `AccelSource::Magnitude`).
    pub mag: f32,
    /// Column (0..10: x y z vx vy vz pvx pvy pvz mag) overwritten with an edge value.
    pub poison: Option<(usize, f32)>,
}

fn unit() -> impl Strategy<Value = f64> + Clone {
    prop_oneof![4 => 0.0f64..=1.0, 1 => prop::sample::select(&[0.0f64, 1.0, 0.5][..])]
}

fn ndc() -> impl Strategy<Value = f64> + Clone {
    prop_oneof![5 => -1.0f64..=1.0, 1 => -1.3f64..1.3, 1 => prop::sample::select(&[-1.0f64, 0.0, 1.0][..])]
}

/// Edge placements a third of the time; `edges = false` gives only frustum, node and border
/// placements (and a few behind the camera), for tests that compare with f64.
pub fn place(edges: bool) -> BoxedStrategy<Place> {
    let frustum = (ndc(), ndc(), unit()).prop_map(|(u, v, depth)| Place::Frustum { u, v, depth });
    let on_node = (unit(), unit(), unit()).prop_map(|(i, j, depth)| Place::OnNode { i, j, depth });
    let border = (
        0u8..4,
        unit(),
        unit(),
        prop::sample::select(&[0.0f64, 1.0, 0.999_999, 1.000_001, 0.5][..]),
    )
        .prop_map(|(side, along, depth, outside)| Place::Border {
            side,
            along,
            depth,
            outside,
        });
    let behind = (ndc(), ndc(), unit()).prop_map(|(u, v, depth)| Place::Behind { u, v, depth });
    if !edges {
        return prop_oneof![8 => frustum, 2 => on_node, 2 => border, 1 => behind].boxed();
    }
    let near_plane = (ndc(), ndc()).prop_map(|(u, v)| Place::NearPlane { u, v });
    let near_eye = (ndc(), ndc(), prop::sample::select(&[0.5f64, 1e-3, 1e-7, 0.0][..]))
        .prop_map(|(u, v, frac)| Place::NearEye { u, v, frac });
    let world = [edgy(-30.0..30.0), edgy(-30.0..30.0), edgy(-30.0..30.0)].prop_map(Place::World);
    prop_oneof![
        8 => frustum,
        2 => on_node,
        2 => border,
        1 => behind,
        1 => near_plane,
        1 => near_eye,
        1 => world,
    ]
    .boxed()
}

/// A particle; with `edges`, one in four has a column poisoned with an edge value, and
/// velocities and magnitudes include edge values.
pub fn particle(edges: bool) -> impl Strategy<Value = ParticleSpec> {
    let vel = [benign(-4.0..4.0), benign(-4.0..4.0), benign(-4.0..4.0)];
    let prev = [benign(-4.0..4.0), benign(-4.0..4.0), benign(-4.0..4.0)];
    let mag =
        prop_oneof![4 => 0.0f32..2.0, 1 => prop::sample::select(&[0.0f32, -0.0, 1e-40, 1e-5][..])];
    let poison = if edges {
        prop_oneof![3 => Just(None), 1 => (0usize..10, prop::sample::select(EDGE_F32)).prop_map(Some)].boxed()
    } else {
        Just(None).boxed()
    };
    (place(edges), vel, prev, mag, poison)
        .prop_map(|(place, vel, prev, mag, poison)| ParticleSpec { place, vel, prev, mag, poison })
}

/// A scene of `len` particles (see [`particle`]) and which acceleration source it uses.
pub fn particles(
    len: impl Into<proptest::collection::SizeRange>,
    edges: bool,
) -> impl Strategy<Value = (Vec<ParticleSpec>, bool)> {
    (proptest::collection::vec(particle(edges), len), any::<bool>())
}

/// Water columns (SoA), as an engine would hand them over.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Scene {
    pub x: Vec<f32>,
    pub y: Vec<f32>,
    pub z: Vec<f32>,
    pub vx: Vec<f32>,
    pub vy: Vec<f32>,
    pub vz: Vec<f32>,
    pub pvx: Vec<f32>,
    pub pvy: Vec<f32>,
    pub pvz: Vec<f32>,
    pub mag: Vec<f32>,
    /// Use `AccelSource::PrevVelocity` (else `Magnitude`).
    pub prev: bool,
}

impl Scene {
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// The water view over the columns.
    pub fn view(&self) -> WaterView<'_> {
        let accel = if self.prev {
            AccelSource::PrevVelocity { vx: &self.pvx, vy: &self.pvy, vz: &self.pvz }
        } else {
            AccelSource::Magnitude(&self.mag)
        };
        WaterView::new([&self.x, &self.y, &self.z], [&self.vx, &self.vy, &self.vz], accel)
            .expect("columns of equal length")
    }

    /// Appends one particle.
    pub fn push(&mut self, pos: [f32; 3], vel: [f32; 3], prev: [f32; 3], mag: f32) {
        self.x.push(pos[0]);
        self.y.push(pos[1]);
        self.z.push(pos[2]);
        self.vx.push(vel[0]);
        self.vy.push(vel[1]);
        self.vz.push(vel[2]);
        self.pvx.push(prev[0]);
        self.pvy.push(prev[1]);
        self.pvz.push(prev[2]);
        self.mag.push(mag);
    }

    /// Column `c` (0..10: x y z vx vy vz pvx pvy pvz mag).
    pub fn column_mut(&mut self, c: usize) -> &mut Vec<f32> {
        match c {
            0 => &mut self.x,
            1 => &mut self.y,
            2 => &mut self.z,
            3 => &mut self.vx,
            4 => &mut self.vy,
            5 => &mut self.vz,
            6 => &mut self.pvx,
            7 => &mut self.pvy,
            8 => &mut self.pvz,
            _ => &mut self.mag,
        }
    }

    /// Builds the columns for `cam`. With `tagged`, vx of particle k is k (so the particle
    /// that won a node can be read back from the velocity map).
    pub fn build(
        cam: &TestCamera,
        params: &Params,
        specs: &[ParticleSpec],
        prev: bool,
        tagged: bool,
    ) -> Self {
        let mut s = Scene { prev, ..Scene::default() };
        for (k, p) in specs.iter().enumerate() {
            let pos = world_position(cam, params, &p.place);
            let mut vel = p.vel;
            if tagged {
                vel[0] = k as f32;
            }
            s.push(pos, vel, p.prev, p.mag);
            if let Some((c, v)) = p.poison {
                *s.column_mut(c).last_mut().expect("just pushed") = v;
            }
        }
        s
    }
}

/// The eye-space depth of `depth` ∈ [0, 1].
fn eye_depth(spec: &CameraSpec, depth: f64) -> f64 {
    let (n, f) = (spec.near as f64, spec.far as f64);
    match spec.lens {
        Lens::Perspective { .. } => n * (f / n).powf(depth),
        _ => n + depth * (f - n),
    }
}

/// View-space point at NDC (u, v) and eye depth d (> 0 in front), in f64.
fn view_point(cam: &TestCamera, u: f64, v: f64, d: f64) -> DVec3 {
    let proj = cam.spec.projection().as_dmat4();
    let zv = DVec4::new(0.0, 0.0, -d, 1.0);
    let (zc, wc) = (proj.row(2).dot(zv), proj.row(3).dot(zv));
    let c = proj.inverse() * DVec4::new(u * wc, v * wc, zc, wc);
    c.truncate() / c.w
}

/// World point of a view-space point, in f64.
fn to_world(cam: &TestCamera, p: DVec3) -> [f32; 3] {
    let inv: DMat4 = cam.spec.view().as_dmat4().inverse();
    let w = inv * p.extend(1.0);
    [w.x as f32, w.y as f32, w.z as f32]
}

/// The world position of a placement (pixel-exact for [`Lens::PixelOrtho`]).
pub fn world_position(cam: &TestCamera, params: &Params, place: &Place) -> [f32; 3] {
    let g = cam.camera.grid();
    let (w, h) = (g.width as f64, g.height as f64);
    let pixel = cam.spec.lens == Lens::PixelOrtho;
    let at = |u: f64, v: f64, d: f64| -> [f32; 3] {
        if pixel {
            [(w * (0.5 + u / 2.0)) as f32, (h * (0.5 + v / 2.0)) as f32, -d as f32]
        } else {
            to_world(cam, view_point(cam, u, v, d))
        }
    };
    match *place {
        Place::Frustum { u, v, depth } => at(u, v, eye_depth(&cam.spec, depth)),
        Place::OnNode { i, j, depth } => {
            let (ni, nj) = ((i * (g.nx - 1) as f64).round(), (j * (g.ny - 1) as f64).round());
            let (xp, yp) = (ni * g.spacing as f64, nj * g.spacing as f64);
            at(2.0 * xp / w - 1.0, 2.0 * yp / h - 1.0, eye_depth(&cam.spec, depth))
        }
        Place::Border { side, along, depth, outside } => {
            let d = eye_depth(&cam.spec, depth);
            // rp at this depth: eq. 3 with w from the camera.
            let probe = at(0.0, 0.0, d);
            let pm = cam.camera.p().as_dmat4();
            let pw = pm.row(3).dot(DVec3::from(probe.map(|c| c as f64)).extend(1.0));
            let r0 = pm.row(0).truncate().length();
            let f = if params.radius_ndc_half { 0.5 } else { 1.0 };
            let rp = params.particle_radius as f64 * w * f * r0 / pw;
            let (du, dv) = (2.0 * rp * outside / w, 2.0 * rp * outside / h);
            let a = 2.0 * along - 1.0;
            match side {
                0 => at(-1.0 - du, a, d),
                1 => at(1.0 + du, a, d),
                2 => at(a, -1.0 - dv, d),
                _ => at(a, 1.0 + dv, d),
            }
        }
        Place::Behind { u, v, depth } => {
            if pixel {
                let p = at(u, v, eye_depth(&cam.spec, depth));
                [p[0], p[1], -p[2]]
            } else {
                to_world(cam, -view_point(cam, u, v, eye_depth(&cam.spec, depth)))
            }
        }
        Place::NearPlane { u, v } => at(u, v, cam.spec.near as f64),
        Place::NearEye { u, v, frac } => at(u, v, cam.spec.near as f64 * frac),
        Place::World(p) => p,
    }
}

// ---------------------------------------------------------------------------------------------
// Runners.

/// Everything the fast path produced for one frame.
#[derive(Clone, Debug)]
pub struct FastFrame {
    pub project: ProjectStats,
    pub splat: SplatStats,
    pub xp: Vec<f32>,
    pub yp: Vec<f32>,
    pub zp: Vec<f32>,
    pub rp: Vec<f32>,
    pub dv: Vec<f32>,
    pub src: Vec<u32>,
    pub maps: OwnedMaps<f32>,
    pub tiles: Vec<u64>,
}

/// Screen maps in precision `R`, owned.
#[derive(Clone, Debug, PartialEq)]
pub struct OwnedMaps<R> {
    pub grid: ScreenGrid,
    pub depth: Vec<R>,
    pub accel: Vec<R>,
    pub vel_x: Vec<R>,
    pub vel_y: Vec<R>,
    pub vel_z: Vec<R>,
}

impl<R: Real> OwnedMaps<R> {
    /// Empty maps (Z = +∞, the rest 0).
    pub fn empty(grid: ScreenGrid) -> Self {
        let n = grid.nodes();
        Self {
            grid,
            depth: vec![R::INFINITY; n],
            accel: vec![R::ZERO; n],
            vel_x: vec![R::ZERO; n],
            vel_y: vec![R::ZERO; n],
            vel_z: vec![R::ZERO; n],
        }
    }

    /// The reference's mutable view.
    pub fn as_ref_maps(&mut self) -> RefMaps<'_, R> {
        RefMaps {
            grid: self.grid,
            depth: &mut self.depth,
            accel: &mut self.accel,
            vel_x: &mut self.vel_x,
            vel_y: &mut self.vel_y,
            vel_z: &mut self.vel_z,
        }
    }
}

/// A workspace block for `camera` and `capacity` particles.
pub fn block_for(camera: &Camera, capacity: usize) -> (Layout, Vec<u8>) {
    let layout = Layout::new(camera.grid(), Capacities::water_only(capacity));
    (layout, vec![0u8; layout.bytes()])
}

/// Copies the workspace's projection and maps out.
pub fn snapshot(ws: &Workspace, project: ProjectStats, splat: SplatStats) -> FastFrame {
    let p = ws.projected();
    let m = ws.maps();
    FastFrame {
        project,
        splat,
        xp: p.xp.to_vec(),
        yp: p.yp.to_vec(),
        zp: p.zp.to_vec(),
        rp: p.rp.to_vec(),
        dv: p.dv.to_vec(),
        src: p.src.to_vec(),
        maps: OwnedMaps {
            grid: m.grid,
            depth: m.depth.to_vec(),
            accel: m.accel.to_vec(),
            vel_x: m.vel_x.to_vec(),
            vel_y: m.vel_y.to_vec(),
            vel_z: m.vel_z.to_vec(),
        },
        tiles: m.tiles.to_vec(),
    }
}

/// One frame through `Workspace::project_and_splat` in a fresh workspace.
pub fn run_fast(camera: &Camera, params: &Params, scene: &Scene) -> FastFrame {
    let (layout, mut block) = block_for(camera, scene.len());
    let mut ws = Workspace::from_bytes(layout, &mut block).expect("block sized by the layout");
    let (p, s) = ws.project_and_splat(camera, params, &scene.view()).expect("valid frame");
    snapshot(&ws, p, s)
}

/// Everything a reference produced for one frame.
#[derive(Clone, Debug)]
pub struct RefFrame<R> {
    pub project: ProjectStats,
    pub splat: SplatStats,
    pub projected: Vec<RefProjected<R>>,
    pub maps: OwnedMaps<R>,
}

/// One frame through `reference::project::<R>` and `reference::splat::<R>`.
pub fn run_reference<R: Real>(camera: &Camera, params: &Params, scene: &Scene) -> RefFrame<R> {
    let water = scene.view();
    let blank =
        RefProjected { xp: R::ZERO, yp: R::ZERO, zp: R::ZERO, rp: R::ZERO, dv: R::ZERO, src: 0 };
    let mut projected = vec![blank; scene.len()];
    let project =
        reference::project::<R>(camera, params, &water, &mut projected).expect("valid frame");
    projected.truncate(project.kept);
    let mut maps = OwnedMaps::<R>::empty(camera.grid());
    let splat = reference::splat::<R>(camera, params, &projected, &water, &mut maps.as_ref_maps())
        .expect("valid frame");
    RefFrame { project, splat, projected, maps }
}

/// Bit patterns of a column, for exact comparison (NaN payloads and signed zeros included).
pub fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// The first index where two f32 columns differ bitwise, with both values.
pub fn first_bit_difference(a: &[f32], b: &[f32]) -> Option<(usize, f32, f32)> {
    if a.len() != b.len() {
        return Some((a.len().min(b.len()), f32::NAN, f32::NAN));
    }
    a.iter()
        .zip(b)
        .enumerate()
        .find(|(_, (x, y))| x.to_bits() != y.to_bits())
        .map(|(k, (x, y))| (k, *x, *y))
}

/// Asserts the fast frame is bit-identical to `reference::<f32>`: stats, projected columns,
/// maps, and the splat counts (`tiles_occupied` aside: the reference has no tiles).
pub fn assert_bit_identical(fast: &FastFrame, r: &RefFrame<f32>) {
    assert_eq!(fast.project, r.project, "ProjectStats differ");
    let col = |f: fn(&RefProjected<f32>) -> f32| r.projected.iter().map(f).collect::<Vec<f32>>();
    for (name, a, b) in [
        ("xp", &fast.xp, col(|p| p.xp)),
        ("yp", &fast.yp, col(|p| p.yp)),
        ("zp", &fast.zp, col(|p| p.zp)),
        ("rp", &fast.rp, col(|p| p.rp)),
        ("dv", &fast.dv, col(|p| p.dv)),
    ] {
        assert_eq!(
            first_bit_difference(a, &b),
            None,
            "projected.{name} differs (index, fast, reference)"
        );
    }
    assert_eq!(
        fast.src,
        r.projected.iter().map(|p| p.src).collect::<Vec<_>>(),
        "projected.src differs"
    );
    let (m, rm) = (&fast.maps, &r.maps);
    for (name, a, b) in [
        ("depth", &m.depth, &rm.depth),
        ("accel", &m.accel, &rm.accel),
        ("vel_x", &m.vel_x, &rm.vel_x),
        ("vel_y", &m.vel_y, &rm.vel_y),
        ("vel_z", &m.vel_z, &rm.vel_z),
    ] {
        assert_eq!(first_bit_difference(a, b), None, "map {name} differs (node, fast, reference)");
    }
    assert_eq!(
        (fast.splat.particles, fast.splat.node_hits, fast.splat.node_writes),
        (r.splat.particles, r.splat.node_hits, r.splat.node_writes),
        "SplatStats (particles, node_hits, node_writes) differ"
    );
}

/// Asserts the occupancy bitset is exact: bit of tile (tx, ty) set iff some node of the tile
/// has a finite depth; padding bits beyond the last tile of a row are clear; and
/// `tiles_occupied` counts the set bits.
pub fn assert_tiles_exact(grid: &ScreenGrid, depth: &[f32], tiles: &[u64], tiles_occupied: usize) {
    assert_eq!(tiles.len(), grid.tile_words(), "bitset length");
    let wpr = grid.tile_words_per_row();
    let mut set = 0;
    for ty in 0..grid.tiles_y() {
        for word in 0..wpr {
            for b in 0..64 {
                let tx = word * 64 + b;
                let bit = tiles[ty * wpr + word] >> b & 1 == 1;
                if tx >= grid.tiles_x() {
                    assert!(!bit, "padding bit of tile ({tx}, {ty}) is set");
                    continue;
                }
                let covered = (ty * TILE..((ty + 1) * TILE).min(grid.ny)).any(|j| {
                    (tx * TILE..((tx + 1) * TILE).min(grid.nx))
                        .any(|i| depth[j * grid.nx + i].is_finite())
                });
                assert_eq!(bit, covered, "tile ({tx}, {ty}): bit {bit} but covered {covered}");
                set += bit as usize;
            }
        }
    }
    assert_eq!(set, tiles_occupied, "tiles_occupied");
}

/// Asserts the map invariants every frame keeps whatever the input: depth is +∞ or finite
/// (never NaN or −∞); where depth is finite, D and the velocity are finite; where it is +∞,
/// they are 0 (never written).
pub fn assert_maps_sane(depth: &[f32], accel: &[f32], vel: [&[f32]; 3]) {
    for n in 0..depth.len() {
        let z = depth[n];
        assert!(z.is_finite() || z == f32::INFINITY, "node {n}: depth {z}");
        let rest = [accel[n], vel[0][n], vel[1][n], vel[2][n]];
        if z.is_finite() {
            assert!(rest.iter().all(|v| v.is_finite()), "node {n}: depth {z} but D, v = {rest:?}");
            assert!(accel[n] >= 0.0, "node {n}: negative D {}", accel[n]);
        } else {
            assert!(rest.iter().all(|v| v.to_bits() == 0), "node {n}: empty but D, v = {rest:?}");
        }
    }
}

/// Builds a mutable whole-screen band over owned columns (for calling the stage functions
/// directly rather than through a workspace).
pub fn maps_mut<'a>(m: &'a mut OwnedMaps<f32>, tiles: &'a mut [u64]) -> MapsMut<'a> {
    MapsMut {
        grid: m.grid,
        row0: 0,
        rows: m.grid.ny,
        depth: &mut m.depth,
        accel: &mut m.accel,
        vel_x: &mut m.vel_x,
        vel_y: &mut m.vel_y,
        vel_z: &mut m.vel_z,
        tiles,
    }
}

/// Node coordinates (ih, jh) in f64 of node index `n`.
pub fn node_xy(grid: &ScreenGrid, n: usize) -> (f64, f64) {
    let h = grid.spacing as f64;
    ((n % grid.nx) as f64 * h, (n / grid.nx) as f64 * h)
}

/// Eq. 3 in f64, straight from the entries of P: (r·W·f·|p₁·|, r·|p₃·|), the numerator of rp
/// and rz.
pub fn radii_f64(camera: &Camera, params: &Params) -> (f64, f64) {
    let p = camera.p().as_dmat4();
    let norm3 = |k: usize| p.row(k).truncate().length();
    let r = params.particle_radius as f64;
    let f = if params.radius_ndc_half { 0.5 } else { 1.0 };
    (r * camera.grid().width as f64 * f * norm3(0), r * norm3(2))
}

/// The dam-break camera of ../shared/data/dambreak/README.md (eye (0, 1.5, 5) looking at
/// (0, 0.9, 0), 45° vertical field of view, near 0.1, far 20) on a `width × height` screen.
pub fn dambreak_camera(width: u32, height: u32, spacing: f32) -> froth_core::Camera {
    froth_core::Camera::look_at_perspective(
        glam::Vec3::new(0.0, 1.5, 5.0),
        glam::Vec3::new(0.0, 0.9, 0.0),
        glam::Vec3::Y,
        45f32.to_radians(),
        0.1,
        20.0,
        width,
        height,
        spacing,
    )
    .expect("the dam-break camera is valid")
}

// ---------------------------------------------------------------------------------------------
// Water on a lattice, query points (the samplers' tests).

/// A scene of particles at rest acceleration (velocity `v`, previous velocity 0).
pub fn scene(particles: &[([f32; 3], [f32; 3])]) -> Scene {
    let mut s = Scene::default();
    for &(p, v) in particles {
        s.push(p, v, [0.0; 3], 0.0);
    }
    s
}

/// The x, y, z columns of `points`.
pub fn columns(points: &[[f32; 3]]) -> [Vec<f32>; 3] {
    core::array::from_fn(|a| points.iter().map(|p| p[a]).collect())
}

/// A cubic lattice of spacing 2r with `n` particles per side from the origin, velocity `v(x)`.
pub fn lattice(r: f32, n: usize, v: impl Fn([f64; 3]) -> [f64; 3]) -> Scene {
    let mut ps = Vec::new();
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let p = [i, j, k].map(|c| c as f32 * 2.0 * r);
                ps.push((p, v(p.map(f64::from)).map(|c| c as f32)));
            }
        }
    }
    scene(&ps)
}

/// `m` deterministic points in the cube [lo, hi]³ (a fixed low-discrepancy sequence).
pub fn interior_points(m: usize, lo: f32, hi: f32) -> Vec<[f32; 3]> {
    let frac = |x: f64| x - x.floor();
    (0..m)
        .map(|k| {
            let k = k as f64 + 0.5;
            [0.618_033_988_7, 0.754_877_666_2, 0.569_840_290_9]
                .map(|a| lo + (hi - lo) * frac(k * a) as f32)
        })
        .collect()
}

/// B of the linear test field [`linear_field`].
pub const LINEAR_B: [[f64; 3]; 3] = [[0.3, -1.2, 0.5], [2.0, 0.1, -0.7], [-0.4, 0.9, 1.1]];

/// v = a + B x with a = (−1, −½, 0) and B = [`LINEAR_B`].
pub fn linear_field(x: [f64; 3]) -> [f64; 3] {
    let b = LINEAR_B;
    [0, 1, 2].map(|k| 0.5 * k as f64 - 1.0 + b[k][0] * x[0] + b[k][1] * x[1] + b[k][2] * x[2])
}

/// ‖B‖ (Frobenius) of [`LINEAR_B`].
pub fn linear_norm() -> f64 {
    LINEAR_B.iter().flatten().map(|c| c * c).sum::<f64>().sqrt()
}

/// Ω of the rigid test rotation [`rigid`].
pub const OMEGA: [f64; 3] = [0.7, -1.3, 0.4];

/// Ω × (x − c) about the lattice centre c = (0.65, 0.65, 0.65), plus a drift.
pub fn rigid(x: [f64; 3]) -> [f64; 3] {
    let c = 0.65;
    let d = x.map(|v| v - c);
    [
        OMEGA[1] * d[2] - OMEGA[2] * d[1] + 0.3,
        OMEGA[2] * d[0] - OMEGA[0] * d[2],
        OMEGA[0] * d[1] - OMEGA[1] * d[0] - 0.2,
    ]
}

/// One coordinate of the samplers' tests, relative to h_k = 1 (scaled by the test): dyadic eighths (cell borders
/// and exact h_k distances), uniform, or an edge value.
pub fn sampler_coord() -> impl Strategy<Value = f32> {
    prop_oneof![
        3 => (-16i32..=40).prop_map(|k| k as f32 / 8.0),
        3 => -2.0f32..5.0,
        1 => prop::sample::select(EDGE_F32),
    ]
}

/// A velocity component: uniform, or an edge value (invalid ones included).
pub fn sampler_velocity() -> impl Strategy<Value = f32> {
    prop_oneof![
        6 => -3.0f32..3.0,
        1 => prop::sample::select(&[0.0f32, -0.0, 1e-40, 1e19, -1e19, 1e30, f32::NAN, f32::INFINITY][..]),
    ]
}

/// Up to `max` water particles of [`sampler_coord`] positions and [`sampler_velocity`]
/// velocities.
pub fn sampler_water(max: usize) -> impl Strategy<Value = Vec<([f32; 3], [f32; 3])>> {
    prop::collection::vec(
        (
            [sampler_coord(), sampler_coord(), sampler_coord()],
            [sampler_velocity(), sampler_velocity(), sampler_velocity()],
        ),
        0..=max,
    )
}
