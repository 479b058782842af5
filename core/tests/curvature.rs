//! Curvature stage (METHOD §2): fast path against the reference (bit-identical to f32, bounded
//! against f64), METHOD §15 test 6 (sphere and planes), eye depth, tiles, holes and jumps.

use froth_core::curvature::{
    CurvatureConsts, CurvatureMut, CurvatureStats, curvature, curvature_band,
};
use froth_core::reference::{self, RefCurvatureMut};
use froth_core::{Camera, Maps, Params, ScreenGrid, TILE};
use glam::{DVec3, DVec4, Mat4, Vec3};
use proptest::prelude::*;

// ---------------------------------------------------------------------------------------------
// Helpers

/// Output buffers of the fast path.
struct Out {
    h: Vec<f32>,
    nx: Vec<f32>,
    ny: Vec<f32>,
    nz: Vec<f32>,
    written: Vec<u64>,
}

impl Out {
    fn new(g: &ScreenGrid) -> Self {
        let n = g.nodes();
        Self {
            h: vec![0.0; n],
            nx: vec![0.0; n],
            ny: vec![0.0; n],
            nz: vec![0.0; n],
            written: vec![0; g.tile_words()],
        }
    }
    fn view(&mut self) -> CurvatureMut<'_> {
        CurvatureMut {
            curvature: &mut self.h,
            normal_x: &mut self.nx,
            normal_y: &mut self.ny,
            normal_z: &mut self.nz,
            written: &mut self.written,
        }
    }
    fn normal(&self, n: usize) -> DVec3 {
        DVec3::new(self.nx[n] as f64, self.ny[n] as f64, self.nz[n] as f64)
    }
}

/// Reference outputs in precision R.
struct RefOut<R> {
    h: Vec<R>,
    nx: Vec<R>,
    ny: Vec<R>,
    nz: Vec<R>,
}

fn run_ref<R: froth_core::Real>(
    cam: &Camera,
    params: &Params,
    depth: &[f32],
) -> (RefOut<R>, CurvatureStats) {
    let n = depth.len();
    let d: Vec<R> = depth.iter().map(|&v| R::from_f32(v)).collect();
    let mut o = RefOut {
        h: vec![R::ZERO; n],
        nx: vec![R::ZERO; n],
        ny: vec![R::ZERO; n],
        nz: vec![R::ZERO; n],
    };
    let s = reference::curvature::<R>(
        cam,
        params,
        &d,
        &mut RefCurvatureMut {
            curvature: &mut o.h,
            normal_x: &mut o.nx,
            normal_y: &mut o.ny,
            normal_z: &mut o.nz,
        },
    )
    .unwrap();
    (o, s)
}

/// The occupancy bitset of a depth map: tiles holding a finite depth.
fn occupancy(g: &ScreenGrid, depth: &[f32]) -> Vec<u64> {
    let mut t = vec![0u64; g.tile_words()];
    for j in 0..g.ny {
        for i in 0..g.nx {
            if depth[j * g.nx + i].is_finite() {
                let (tx, ty) = (i / TILE, j / TILE);
                t[ty * g.tile_words_per_row() + tx / 64] |= 1 << (tx % 64);
            }
        }
    }
    t
}

/// Runs the fast path on `depth` with the given occupancy bits, into `out`.
fn run_fast(
    cam: &Camera,
    params: &Params,
    depth: &[f32],
    tiles: &[u64],
    out: &mut Out,
) -> CurvatureStats {
    let g = cam.grid();
    let zeros = vec![0.0f32; g.nodes()];
    let maps =
        Maps { grid: g, depth, accel: &zeros, vel_x: &zeros, vel_y: &zeros, vel_z: &zeros, tiles };
    curvature(cam, params, &maps, &mut out.view()).unwrap()
}

fn gl_camera(
    width: u32,
    height: u32,
    spacing: f32,
    eye: Vec3,
    target: Vec3,
    fov_deg: f32,
) -> Camera {
    Camera::look_at_perspective(
        eye,
        target,
        Vec3::Y,
        fov_deg.to_radians(),
        0.1,
        50.0,
        width,
        height,
        spacing,
    )
    .unwrap()
}

/// The kinds of camera the stage supports, all looking from `eye` at `target`.
fn camera_of_kind(
    kind: u8,
    width: u32,
    height: u32,
    spacing: f32,
    eye: Vec3,
    target: Vec3,
) -> Camera {
    let aspect = width as f32 / height as f32;
    let fov = 45f32.to_radians();
    let (view, proj) = match kind % 5 {
        0 => (
            Mat4::look_at_rh(eye, target, Vec3::Y),
            Mat4::perspective_rh_gl(fov, aspect, 0.1, 50.0),
        ),
        1 => (Mat4::look_at_rh(eye, target, Vec3::Y), Mat4::perspective_rh(fov, aspect, 0.1, 50.0)),
        2 => (Mat4::look_at_lh(eye, target, Vec3::Y), Mat4::perspective_lh(fov, aspect, 0.1, 50.0)),
        3 => (
            Mat4::look_at_rh(eye, target, Vec3::Y),
            Mat4::orthographic_rh_gl(-3.0 * aspect, 3.0 * aspect, -3.0, 3.0, 0.1, 50.0),
        ),
        _ => (
            Mat4::look_at_rh(eye, target, Vec3::Y),
            Mat4::frustum_rh_gl(-0.02, 0.06, -0.03, 0.04, 0.1, 50.0),
        ),
    };
    Camera::new(view, proj, width, height, spacing).unwrap()
}

/// Ray through node (i, j) in eye space (f64): origin and unit direction, away from the camera.
fn eye_ray(cam: &Camera, i: usize, j: usize) -> (DVec3, DVec3) {
    let g = cam.grid();
    let inv = cam.projection().as_dmat4().inverse();
    let ndc_x = -1.0 + 2.0 * i as f64 * g.spacing as f64 / g.width as f64;
    let ndc_y = -1.0 + 2.0 * j as f64 * g.spacing as f64 / g.height as f64;
    let at = |z: f64| {
        let p = inv * DVec4::new(ndc_x, ndc_y, z, 1.0);
        p.truncate() / p.w
    };
    let (a, b) = (at(0.0), at(0.5));
    (a, (b - a).normalize())
}

/// z' of an eye-space point (row 2 of the projection).
fn depth_of_eye_point(cam: &Camera, e: DVec3) -> f64 {
    let p = cam.projection().as_dmat4();
    (p * e.extend(1.0)).z
}

/// A sphere rendered analytically into Z: per node the depth z' (f32) and, where the ray hits,
/// the eye-space hit point, unit outward normal and the impact ratio ρ/R (0 at the centre of
/// the disc, 1 on the silhouette).
struct Rendered {
    depth: Vec<f32>,
    hit: Vec<Option<(DVec3, DVec3, f64)>>,
}

fn render_sphere(cam: &Camera, centre_world: Vec3, radius: f64) -> Rendered {
    render_sphere_side(cam, centre_world, radius, false)
}

/// The near (convex toward the camera) or, with `inside`, the far (concave, a bowl seen from
/// its open side) half of a sphere; the normal is the one facing the camera.
fn render_sphere_side(cam: &Camera, centre_world: Vec3, radius: f64, inside: bool) -> Rendered {
    let g = cam.grid();
    let c = cam.view().as_dmat4().transform_point3(centre_world.as_dvec3());
    let mut depth = vec![f32::INFINITY; g.nodes()];
    let mut hit = vec![None; g.nodes()];
    for j in 0..g.ny {
        for i in 0..g.nx {
            let (o, d) = eye_ray(cam, i, j);
            let oc = o - c;
            let b = oc.dot(d);
            let disc = b * b - (oc.length_squared() - radius * radius);
            if disc < 0.0 {
                continue;
            }
            let t = if inside { -b + disc.sqrt() } else { -b - disc.sqrt() };
            let e = o + t * d;
            let rho = (oc - b * d).length() / radius;
            let facing = if inside { (c - e) / radius } else { (e - c) / radius };
            depth[j * g.nx + i] = depth_of_eye_point(cam, e) as f32;
            hit[j * g.nx + i] = Some((e, facing, rho));
        }
    }
    Rendered { depth, hit }
}

/// A plane through `point` with normal `normal` (world), rendered into Z; per node the
/// eye-space hit point.
fn render_plane(cam: &Camera, point: Vec3, normal: Vec3) -> (Vec<f32>, Vec<Option<DVec3>>) {
    let g = cam.grid();
    let v = cam.view().as_dmat4();
    let p0 = v.transform_point3(point.as_dvec3());
    let n = v.transform_vector3(normal.as_dvec3()).normalize();
    let mut depth = vec![f32::INFINITY; g.nodes()];
    let mut hit = vec![None; g.nodes()];
    for j in 0..g.ny {
        for i in 0..g.nx {
            let (o, d) = eye_ray(cam, i, j);
            let den = n.dot(d);
            if den.abs() < 1e-9 {
                continue;
            }
            let e = o + n.dot(p0 - o) / den * d;
            // In front of the camera (w > 0; an orthographic ray's origin may lie beyond it).
            if (cam.projection().as_dmat4() * e.extend(1.0)).w <= 0.0 {
                continue;
            }
            depth[j * g.nx + i] = depth_of_eye_point(cam, e) as f32;
            hit[j * g.nx + i] = Some(e);
        }
    }
    (depth, hit)
}

fn angle_deg(a: DVec3, b: DVec3) -> f64 {
    a.normalize().dot(b.normalize()).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Direction from an eye-space point toward the camera, for any projection: toward decreasing
/// z'.
fn toward_camera(cam: &Camera, e: DVec3) -> DVec3 {
    let p = cam.projection().as_dmat4();
    if p.w_axis.w != 0.0 && p.z_axis.w == 0.0 {
        // Orthographic: along −sign(A)·z.
        DVec3::new(0.0, 0.0, -p.z_axis.z.signum())
    } else {
        -e
    }
}

/// Deterministic generator for the random maps (splitmix64).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn unit(&mut self) -> f32 {
        (self.next() >> 40) as f32 / (1u64 << 24) as f32
    }
}

/// A random depth map: a smooth surface plus, per node, noise of a random scale, +∞ holes and
/// (when `rough`) edge values and big jumps, and when `huge` values that overflow f32 inside
/// the formula (1e30, f32::MAX). Never NaN.
fn random_depth(g: &ScreenGrid, seed: u64, rough: bool, huge: bool, cam: &Camera) -> Vec<f32> {
    let mut r = Rng(seed);
    let k = CurvatureConsts::<f64>::new(cam, &Params::default()).unwrap();
    // Eye depth 2..8 in front of the camera, converted to z'.
    let toward = if k.inv_a < 0.0 { -1.0 } else { 1.0 };
    let base = 2.0 + 6.0 * r.unit() as f64;
    let (ax, ay, q) =
        (r.unit() as f64 - 0.5, r.unit() as f64 - 0.5, (r.unit() as f64 - 0.5) * 0.02);
    let noise_scale = [0.0, 1e-4, 1e-2, 0.1, 1.0][(r.next() % 5) as usize];
    let hole_rate = [0.0, 0.02, 0.2][(r.next() % 3) as usize];
    let mut d = vec![0.0f32; g.nodes()];
    for j in 0..g.ny {
        for i in 0..g.nx {
            let (x, y) = (i as f64 * 0.05, j as f64 * 0.05);
            let ze = -toward * (base + ax * x + ay * y + q * (x * x + y * y) * 20.0);
            let mut zp = (ze / k.inv_a + k.b) as f32;
            zp += noise_scale * (r.unit() - 0.5);
            let u = r.unit();
            if u < hole_rate {
                zp = f32::INFINITY;
            } else if rough && u < hole_rate + 0.08 {
                zp = match r.next() % 10 {
                    0 if huge => 1e30,
                    1 if huge => -1e30,
                    0 | 1 => zp + 1e4,
                    2 => 0.0,
                    3 => -0.0,
                    4 => 1e-40,
                    5 => f32::NEG_INFINITY,
                    6 => zp + 1e3,
                    7 => zp - 0.5,
                    8 if huge => f32::MAX,
                    8 => -zp,
                    _ => zp + 3.0,
                };
            }
            d[j * g.nx + i] = zp;
        }
    }
    d
}

fn grid_dims() -> impl Strategy<Value = (u32, u32)> {
    // Node rows nx = W + 1: 2..=18 covers every lane tail, the rest several tiles.
    (prop_oneof![1u32..=17, 18u32..=110], prop_oneof![1u32..=12, 13u32..=75])
}

fn same_bits(a: &[f32], b: &[f32]) -> Option<usize> {
    a.iter().zip(b).position(|(x, y)| x.to_bits() != y.to_bits())
}

// ---------------------------------------------------------------------------------------------
// Eye depth and cameras

#[test]
fn eye_depth_inverts_row_three_of_p_for_every_supported_camera() {
    let eye = Vec3::new(1.0, 2.0, 6.0);
    let target = Vec3::new(0.2, 0.5, -0.3);
    let mut r = Rng(7);
    for kind in 0..5 {
        let cam = camera_of_kind(kind, 320, 200, 2.0, eye, target);
        let k = CurvatureConsts::<f64>::new(&cam, &Params::default()).unwrap();
        let view = cam.view().as_dmat4();
        for _ in 0..200 {
            let x = target + Vec3::new(r.unit() - 0.5, r.unit() - 0.5, r.unit() - 0.5) * 4.0;
            // z' as the pipeline computes it: row 2 of P = projection·view.
            let zp = cam.p().as_dmat4() * x.as_dvec3().extend(1.0);
            let ze = view.transform_point3(x.as_dvec3()).z;
            let got = k.eye_depth(zp.z);
            assert!((got - ze).abs() <= 1e-5 * (1.0 + ze.abs()), "kind {kind}: {got} vs {ze}");
            // And w = s·z_e + t.
            assert!((k.w_slope * ze + k.w_offset - zp.w).abs() <= 1e-5 * (1.0 + zp.w.abs()));
        }
    }
}

#[test]
fn unsupported_projections_are_typed_errors() {
    let view = Mat4::look_at_rh(Vec3::new(0.0, 0.0, 5.0), Vec3::ZERO, Vec3::Y);
    let mut proj = Mat4::perspective_rh_gl(1.0, 1.0, 0.1, 10.0);
    // An oblique near-plane clip rewrites row 2 of the projection.
    proj.x_axis.z = 0.3;
    let cam = Camera::new(view, proj, 64, 64, 1.0).unwrap();
    let e = CurvatureConsts::<f32>::new(&cam, &Params::default()).unwrap_err();
    assert!(
        matches!(e, froth_core::Error::InvalidParam { name: "camera.projection[2][0]", .. }),
        "{e}"
    );
    let mut view2 = view;
    view2.x_axis.w = 0.1;
    let cam =
        Camera::new(view2, Mat4::perspective_rh_gl(1.0, 1.0, 0.1, 10.0), 64, 64, 1.0).unwrap();
    let e = CurvatureConsts::<f32>::new(&cam, &Params::default()).unwrap_err();
    assert!(matches!(e, froth_core::Error::InvalidParam { name: "camera.view[3]", .. }), "{e}");
}

#[test]
fn wrong_buffers_are_typed_errors() {
    let cam = gl_camera(64, 64, 1.0, Vec3::new(0.0, 0.0, 5.0), Vec3::ZERO, 45.0);
    let g = cam.grid();
    let depth = vec![f32::INFINITY; g.nodes()];
    let tiles = occupancy(&g, &depth);
    let zeros = vec![0.0f32; g.nodes()];
    let maps = Maps {
        grid: g,
        depth: &depth,
        accel: &zeros,
        vel_x: &zeros,
        vel_y: &zeros,
        vel_z: &zeros,
        tiles: &tiles,
    };
    let mut out = Out::new(&g);
    out.nz.pop();
    let e = curvature(&cam, &Params::default(), &maps, &mut out.view()).unwrap_err();
    assert!(matches!(e, froth_core::Error::BufferTooSmall { buffer: "normal_z", .. }), "{e}");
    let k = CurvatureConsts::<f32>::new(&cam, &Params::default()).unwrap();
    let mut out = Out::new(&g);
    let e = curvature_band(&k, &maps, 5, &mut out.view()).unwrap_err();
    assert!(matches!(e, froth_core::Error::InvalidParam { name: "row0", .. }), "{e}");
}

// ---------------------------------------------------------------------------------------------
// Fast path against the reference

fn check_against_f32(
    kind: u8,
    (w, h): (u32, u32),
    seed: u64,
    extra_tiles: u64,
    stale_seed: u64,
    blank: u64,
) {
    let cam = camera_of_kind(kind, w, h, 1.0, Vec3::new(0.3, 0.4, 6.0), Vec3::ZERO);
    let g = cam.grid();
    let params = Params { depth_jump: [0.05, 0.3, 2.0][(seed % 3) as usize], ..Params::default() };
    let mut depth = random_depth(&g, seed, true, true, &cam);
    // Blank whole tiles (bit t % 64 of `blank`), so tiles that held values become empty.
    for (n, z) in depth.iter_mut().enumerate() {
        let t = (n / g.nx / TILE) * g.tiles_x() + (n % g.nx) / TILE;
        if blank >> (t % 64) & 1 == 1 {
            *z = f32::INFINITY;
        }
    }
    let mut tiles = occupancy(&g, &depth);
    // A superset of the occupied tiles is allowed (those compute to zero).
    for (n, t) in tiles.iter_mut().enumerate() {
        *t |= extra_tiles.rotate_left(n as u32 * 7) & !(u64::MAX << g.tiles_x().min(63));
    }
    // Stale output from a previous frame with other content.
    let mut out = Out::new(&g);
    let stale = random_depth(&g, stale_seed, true, true, &cam);
    run_fast(&cam, &params, &stale, &occupancy(&g, &stale), &mut out);
    let fast = run_fast(&cam, &params, &depth, &tiles, &mut out);
    let (r, rs) = run_ref::<f32>(&cam, &params, &depth);
    for (name, a, b) in [
        ("H", &out.h, &r.h),
        ("nx", &out.nx, &r.nx),
        ("ny", &out.ny, &r.ny),
        ("nz", &out.nz, &r.nz),
    ] {
        if let Some(n) = same_bits(a, b) {
            panic!(
                "{name} differs at node ({}, {}) of {}x{}: {} vs {}",
                n % g.nx,
                n / g.nx,
                g.nx,
                g.ny,
                a[n],
                b[n]
            );
        }
    }
    assert_eq!(fast.nodes_defined, rs.nodes_defined);
    assert_eq!(
        fast.tiles_computed + fast.tiles_cleared + fast.tiles_skipped,
        g.tiles_x() * g.tiles_y()
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 192, failure_persistence: None, ..ProptestConfig::default() })]

    /// Tolerance contract: bit-identical to reference::<f32>, every camera kind, every lane
    /// tail, holes, huge values, jumps, stale output and extra occupancy bits.
    #[test]
    fn fast_path_is_bit_identical_to_reference_f32(
        kind in 0u8..5, dims in grid_dims(), seed in any::<u64>(), extra in any::<u64>(), stale in any::<u64>(),
        blank in prop_oneof![Just(0u64), any::<u64>()],
    ) {
        check_against_f32(kind, dims, seed, extra, stale, blank);
    }

    /// Tolerance contract against reference::<f64> (module docs), on smooth and rough maps
    /// with |z'| ≤ 1e9.
    #[test]
    fn fast_path_is_within_the_stated_bound_of_reference_f64(
        kind in 0u8..5, dims in grid_dims(), seed in any::<u64>(),
    ) {
        check_against_f64(kind, dims, seed);
    }
}

fn check_against_f64(kind: u8, (w, h): (u32, u32), seed: u64) {
    let cam = camera_of_kind(kind, w, h, 1.0, Vec3::new(0.3, 0.4, 6.0), Vec3::ZERO);
    let g = cam.grid();
    let params = Params { depth_jump: [0.05, 0.3, 2.0][(seed % 3) as usize], ..Params::default() };
    let depth = random_depth(&g, seed, seed.is_multiple_of(2), false, &cam);
    let mut out = Out::new(&g);
    run_fast(&cam, &params, &depth, &occupancy(&g, &depth), &mut out);
    let (r, _) = run_ref::<f64>(&cam, &params, &depth);
    let k = CurvatureConsts::<f64>::new(&cam, &params).unwrap();
    let zmax = params.depth_jump as f64;
    for j in 1..g.ny.saturating_sub(1) {
        for i in 1..g.nx.saturating_sub(1) {
            let n = j * g.nx + i;
            let z = |di: isize, dj: isize| {
                depth[(j as isize + dj) as usize * g.nx + (i as isize + di) as usize] as f64
            };
            // Skip nodes whose jump decisions sit within rounding of z_max.
            let pairs = [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, 1), (1, -1), (-1, -1)];
            let near = pairs.iter().any(|&(di, dj)| {
                let (a, b) = (z(di, dj), z(0, 0));
                ((a - b).abs() - zmax).abs() <= 2f64.powi(-20) * (a.abs() + b.abs())
            });
            if near {
                continue;
            }
            let defined64 = r.nx[n] != 0.0 || r.ny[n] != 0.0 || r.nz[n] != 0.0;
            let defined32 = out.nx[n] != 0.0 || out.ny[n] != 0.0 || out.nz[n] != 0.0;
            assert_eq!(defined32, defined64, "definedness at ({i}, {j})");
            if !defined64 {
                continue;
            }
            let w = k.w_slope * k.eye_depth(z(0, 0)) + k.w_offset;
            let p = k.cx.abs().min(k.cy.abs()) * w;
            let bound = 2f64.powi(-16) * (r.h[n].abs() + 1.0 / p);
            let err = (out.h[n] as f64 - r.h[n]).abs();
            assert!(
                err <= bound,
                "H at ({i}, {j}): {} vs {} (err {err:e} > {bound:e})",
                out.h[n],
                r.h[n]
            );
            for (a, b) in [(out.nx[n], r.nx[n]), (out.ny[n], r.ny[n]), (out.nz[n], r.nz[n])] {
                assert!((a as f64 - b).abs() <= 2f64.powi(-19), "normal at ({i}, {j}): {a} vs {b}");
            }
        }
    }
}

/// Hand-picked sizes through every lane tail and tile edge, so a regression shows up even if
/// proptest's sampling misses it.
#[test]
fn fast_path_matches_reference_at_every_small_width() {
    for w in 1..=40u32 {
        for kind in 0..5 {
            check_against_f32(kind, (w, 9 + w % 5), 1000 + w as u64, 0, 77 + w as u64, 0);
        }
    }
    check_against_f32(0, (200, 70), 5, u64::MAX, 6, 0);
    check_against_f32(0, (200, 70), 5, 0, 6, 0x5555_aaaa_1234_8765);
}

// ---------------------------------------------------------------------------------------------
// METHOD §15 test 6: sphere and planes

/// Checks H ≈ 1/R and the normals on the interior of a rendered sphere; returns the worst
/// relative H error and normal angle.
fn sphere_errors(cam: &Camera, centre: Vec3, radius: f64, interior: f64) -> (f64, f64, usize) {
    sphere_side_errors(cam, centre, radius, interior, false)
}

/// As [`sphere_errors`] for either side; the inside (a bowl) must read H = −1/R.
fn sphere_side_errors(
    cam: &Camera,
    centre: Vec3,
    radius: f64,
    interior: f64,
    inside: bool,
) -> (f64, f64, usize) {
    let g = cam.grid();
    let params = Params { depth_jump: 100.0, ..Params::for_radius(0.05) };
    let s = render_sphere_side(cam, centre, radius, inside);
    let sign = if inside { -1.0 } else { 1.0 };
    let mut out = Out::new(&g);
    run_fast(cam, &params, &s.depth, &occupancy(&g, &s.depth), &mut out);
    let (mut worst_h, mut worst_angle, mut count) = (0.0f64, 0.0f64, 0);
    for n in 0..g.nodes() {
        let Some((e, normal, rho)) = s.hit[n] else {
            continue;
        };
        if rho > interior {
            continue;
        }
        count += 1;
        let h = out.h[n] as f64;
        assert!(
            h * sign > 0.0,
            "H must be positive on a sphere bulging toward the camera, negative in a bowl: {h}"
        );
        worst_h = worst_h.max((sign * h * radius - 1.0).abs());
        let got = out.normal(n);
        assert!((got.length() - 1.0).abs() < 1e-5, "normal not unit: {got}");
        assert!(got.dot(toward_camera(cam, e)) > 0.0, "normal {got} does not face the camera");
        worst_angle = worst_angle.max(angle_deg(got, normal));
    }
    (worst_h, worst_angle, count)
}

#[test]
fn sphere_reads_plus_one_over_r_and_a_bowl_minus_one_over_r() {
    // 256×256 px, h = 1 px, 45° fov; R = 1 at distance 6 covers ~50 nodes of radius.
    let cam = gl_camera(256, 256, 1.0, Vec3::new(0.0, 0.0, 6.0), Vec3::ZERO, 45.0);
    let (h, angle, count) = sphere_errors(&cam, Vec3::ZERO, 1.0, 0.9);
    eprintln!("centred sphere: H rel err {h:.4}, normal angle {angle:.3} deg over {count} nodes");
    assert!(count > 5000);
    assert!(h <= 0.05, "H·R − 1 = {h}");
    assert!(angle <= 0.5, "normal angle {angle}°");
    // Farther from the silhouette the finite differences are better still.
    let (h, angle, _) = sphere_errors(&cam, Vec3::ZERO, 1.0, 0.75);
    assert!(h <= 0.01 && angle <= 0.1, "{h} {angle}");
    // The inside of a sphere (a bowl open toward the camera) has the opposite sign.
    let (h, angle, count) = sphere_side_errors(&cam, Vec3::ZERO, 1.0, 0.9, true);
    eprintln!("bowl: H rel err {h:.4}, normal angle {angle:.3} deg over {count} nodes");
    assert!(count > 5000 && h <= 0.05 && angle <= 0.5, "{h} {angle}");
}

#[test]
fn off_centre_and_orthographic_spheres() {
    let cam = gl_camera(256, 256, 1.0, Vec3::new(0.0, 0.0, 6.0), Vec3::ZERO, 45.0);
    let (h, angle, count) = sphere_errors(&cam, Vec3::new(1.2, 0.9, 0.0), 1.0, 0.9);
    eprintln!(
        "off-centre sphere: H rel err {h:.4}, normal angle {angle:.3} deg over {count} nodes"
    );
    assert!(count > 4000 && h <= 0.10 && angle <= 0.5, "{h} {angle}");
    let cam = camera_of_kind(3, 256, 256, 1.0, Vec3::new(0.0, 0.0, 6.0), Vec3::ZERO);
    let (h, angle, count) = sphere_errors(&cam, Vec3::new(0.5, -0.3, 0.0), 1.0, 0.9);
    eprintln!(
        "orthographic sphere: H rel err {h:.4}, normal angle {angle:.3} deg over {count} nodes"
    );
    assert!(count > 4000 && h <= 0.05 && angle <= 0.5, "{h} {angle}");
    for kind in [1, 2, 4] {
        let cam = camera_of_kind(kind, 256, 256, 1.0, Vec3::new(0.0, 0.0, 6.0), Vec3::ZERO);
        let centre = if kind == 4 { Vec3::new(0.4, 0.1, 0.0) } else { Vec3::ZERO };
        let (h, angle, count) = sphere_errors(&cam, centre, 1.0, 0.9);
        eprintln!(
            "camera kind {kind}: H rel err {h:.4}, normal angle {angle:.3} deg over {count} nodes"
        );
        assert!(count > 1000 && h <= 0.10 && angle <= 0.5, "kind {kind}: {h} {angle}");
    }
}

#[test]
fn planes_have_near_zero_curvature_and_analytic_normals() {
    // z_max large: this test is about the formula, not the silhouette rule.
    let params = Params { depth_jump: 100.0, ..Params::for_radius(0.05) };
    for (tilt_deg, kind) in
        [(0.0f32, 0u8), (30.0, 0), (60.0, 0), (75.0, 0), (45.0, 3), (60.0, 1), (50.0, 4)]
    {
        let cam = camera_of_kind(kind, 256, 256, 1.0, Vec3::new(0.0, 0.0, 6.0), Vec3::ZERO);
        let g = cam.grid();
        let t = tilt_deg.to_radians();
        let normal = Vec3::new(t.sin() * 0.6, t.sin() * 0.8, t.cos());
        let (depth, hit) = render_plane(&cam, Vec3::ZERO, normal);
        let mut out = Out::new(&g);
        run_fast(&cam, &params, &depth, &occupancy(&g, &depth), &mut out);
        let n_eye = cam.view().as_dmat4().transform_vector3(normal.as_dvec3()).normalize();
        let (mut worst_h, mut worst_angle, mut count) = (0.0f64, 0.0f64, 0);
        for (n, e) in hit.iter().enumerate() {
            let Some(e) = *e else { continue };
            if out.normal(n) == DVec3::ZERO || e.length() > 40.0 {
                continue;
            }
            count += 1;
            worst_h = worst_h.max((out.h[n] as f64).abs());
            let facing = if n_eye.dot(toward_camera(&cam, e)) > 0.0 { n_eye } else { -n_eye };
            worst_angle = worst_angle.max(angle_deg(out.normal(n), facing));
        }
        eprintln!(
            "plane tilt {tilt_deg}° camera {kind}: max |H| {worst_h:.5}, normal angle {worst_angle:.4}° ({count})"
        );
        assert!(count > 10_000, "{count}");
        // The f32 rounding of z' (≈ 6e-8·z') over the squared node pitch: ≪ 1/R = 1 of the
        // sphere tests.
        assert!(worst_h <= 0.01, "tilt {tilt_deg} camera {kind}: |H| = {worst_h}");
        assert!(worst_angle <= 0.05, "tilt {tilt_deg} camera {kind}: normal angle {worst_angle}");
        if tilt_deg == 0.0 && kind == 0 {
            assert_eq!(worst_h, 0.0, "a fronto-parallel plane has z_x = z_xx = 0 exactly");
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Tiles, holes, jumps, border

#[test]
fn empty_tiles_are_skipped_and_stale_tiles_cleared() {
    let cam = gl_camera(200, 100, 1.0, Vec3::new(0.0, 0.0, 6.0), Vec3::ZERO, 45.0);
    let g = cam.grid();
    let params = Params::for_radius(0.05);
    // Frame 1: a sphere on the left; frame 2: on the right.
    let left = render_sphere(&cam, Vec3::new(-1.5, 0.0, 0.0), 0.6);
    let right = render_sphere(&cam, Vec3::new(1.5, 0.0, 0.0), 0.6);
    let mut out = Out::new(&g);
    let s1 = run_fast(&cam, &params, &left.depth, &occupancy(&g, &left.depth), &mut out);
    assert!(s1.nodes_defined > 100 && s1.tiles_skipped > 0 && s1.tiles_cleared == 0);
    // An untouched empty tile keeps whatever it holds: the stage does not touch it at all.
    let far_tile = (g.tiles_x() - 1, g.tiles_y() - 1);
    assert!(!occupancy(&g, &right.depth).is_empty());
    let sentinel = g.nx * (g.ny - 1) + g.nx - 1;
    out.h[sentinel] = 42.0;
    let s2 = run_fast(&cam, &params, &right.depth, &occupancy(&g, &right.depth), &mut out);
    assert_eq!(out.h[sentinel], 42.0, "tile {far_tile:?} was written although empty and clean");
    out.h[sentinel] = 0.0;
    assert!(s2.tiles_cleared > 0, "{s2:?}");
    // The result equals a fresh run: no stale value survives.
    let mut fresh = Out::new(&g);
    run_fast(&cam, &params, &right.depth, &occupancy(&g, &right.depth), &mut fresh);
    assert_eq!(same_bits(&out.h, &fresh.h), None);
    assert_eq!(same_bits(&out.nz, &fresh.nz), None);
    assert_eq!(out.written, fresh.written);
    // And frame 3 with nothing at all leaves everything zero.
    let empty = vec![f32::INFINITY; g.nodes()];
    let s3 = run_fast(&cam, &params, &empty, &occupancy(&g, &empty), &mut out);
    assert_eq!(s3.tiles_computed, 0);
    assert!(out.h.iter().chain(&out.nx).chain(&out.ny).chain(&out.nz).all(|&v| v == 0.0));
    assert!(out.written.iter().all(|&w| w == 0));
}

#[test]
fn bands_give_the_whole_screen_result() {
    let cam = gl_camera(150, 140, 1.0, Vec3::new(0.0, 0.0, 6.0), Vec3::ZERO, 45.0);
    let g = cam.grid();
    let params = Params::for_radius(0.05);
    let s = render_sphere(&cam, Vec3::new(0.2, -0.1, 0.0), 1.5);
    let tiles = occupancy(&g, &s.depth);
    let mut whole = Out::new(&g);
    let sw = run_fast(&cam, &params, &s.depth, &tiles, &mut whole);
    let zeros = vec![0.0f32; g.nodes()];
    let maps = Maps {
        grid: g,
        depth: &s.depth,
        accel: &zeros,
        vel_x: &zeros,
        vel_y: &zeros,
        vel_z: &zeros,
        tiles: &tiles,
    };
    let k = CurvatureConsts::<f32>::new(&cam, &params).unwrap();
    let mut banded = Out::new(&g);
    let (a, rest) = banded.view().split_at_tile_row(&g, 1);
    let (b, c) = rest.split_at_tile_row(&g, 2);
    let mut total = CurvatureStats::default();
    for (row0, mut band) in [(0, a), (TILE, b), (3 * TILE, c)] {
        total = total.merge(curvature_band(&k, &maps, row0, &mut band).unwrap());
    }
    assert_eq!(total, sw);
    assert_eq!(same_bits(&whole.h, &banded.h), None);
    assert_eq!(same_bits(&whole.nx, &banded.nx), None);
    assert_eq!(whole.written, banded.written);
}

/// A plane facing the camera at the screen centre, depth z' = `zp` where `f` says so.
fn flat(g: &ScreenGrid, f: impl Fn(usize, usize) -> f32) -> Vec<f32> {
    (0..g.nodes()).map(|n| f(n % g.nx, n / g.nx)).collect()
}

#[test]
fn nodes_next_to_holes_and_on_the_border_are_undefined() {
    let cam = gl_camera(64, 64, 1.0, Vec3::new(0.0, 0.0, 6.0), Vec3::ZERO, 45.0);
    let g = cam.grid();
    let params = Params::for_radius(0.05);
    // A gently curved surface with one hole at (30, 30).
    let depth = flat(&g, |i, j| {
        if (i, j) == (30, 30) {
            f32::INFINITY
        } else {
            6.0 + 1e-3 * ((i as f32 - 20.0).powi(2) + (j as f32 - 25.0).powi(2))
        }
    });
    let mut out = Out::new(&g);
    let s = run_fast(&cam, &params, &depth, &occupancy(&g, &depth), &mut out);
    let at = |i: usize, j: usize| j * g.nx + i;
    for j in 0..g.ny {
        for i in 0..g.nx {
            let n = at(i, j);
            let border = i == 0 || j == 0 || i + 1 == g.nx || j + 1 == g.ny;
            let by_hole = i.abs_diff(30) <= 1 && j.abs_diff(30) <= 1;
            if border || by_hole {
                assert_eq!((out.h[n], out.normal(n)), (0.0, DVec3::ZERO), "node ({i}, {j})");
            } else {
                assert!((out.normal(n).length() - 1.0).abs() < 1e-5, "node ({i}, {j}) undefined");
                assert!(out.h[n] != 0.0, "node ({i}, {j})");
            }
        }
    }
    assert_eq!(s.nodes_defined, (g.nx - 2) * (g.ny - 2) - 9);
}

#[test]
fn depth_jumps_larger_than_z_max_zero_the_derivative() {
    let cam = gl_camera(64, 64, 1.0, Vec3::new(0.0, 0.0, 6.0), Vec3::ZERO, 45.0);
    let g = cam.grid();
    let params = Params { depth_jump: 0.1, ..Params::for_radius(0.05) };
    let at = |i: usize, j: usize| j * g.nx + i;
    // A fronto-parallel step at i = 32: left 6.0, right 6.0 + step.
    for (step, zeroed) in [(0.5f32, true), (0.05, false)] {
        let depth = flat(&g, |i, _| if i < 32 { 6.0 } else { 6.0 + step });
        let mut out = Out::new(&g);
        run_fast(&cam, &params, &depth, &occupancy(&g, &depth), &mut out);
        for i in [31, 32] {
            let n = at(i, 20);
            let normal = out.normal(n);
            assert!((normal.length() - 1.0).abs() < 1e-5);
            if zeroed {
                // z_x and z_xx zeroed: the flat-facing normal and H = 0, as on either side.
                assert_eq!(normal.x, 0.0, "step {step} node {i}");
                assert_eq!(out.h[n], 0.0, "step {step} node {i}");
            } else {
                assert!(
                    normal.x.abs() > 0.01 && out.h[n] != 0.0,
                    "step {step} node {i}: {normal} {}",
                    out.h[n]
                );
            }
        }
    }
}

/// The stage on maps made by the real splat (`Workspace::project_and_splat`) agrees with the
/// reference, and a splatted ball of particles reads positive curvature.
#[test]
fn curvature_of_splatted_maps() {
    use froth_core::{AccelSource, Capacities, Layout, WaterView, Workspace};
    let cam = gl_camera(160, 120, 1.0, Vec3::new(0.0, 0.0, 3.0), Vec3::ZERO, 45.0);
    let g = cam.grid();
    let params = Params::for_radius(0.4);
    let (x, y, z) = ([0.0f32, 0.3], [0.0f32, 0.1], [0.0f32, -0.2]);
    let zero = [0.0f32; 2];
    let water =
        WaterView::new([&x, &y, &z], [&zero, &zero, &zero], AccelSource::Magnitude(&zero)).unwrap();
    let layout = Layout::new(g, Capacities::water_only(2));
    let mut block = vec![0u64; layout.bytes().div_ceil(8)];
    let mut ws = Workspace::from_pod(layout, &mut block).unwrap();
    ws.project_and_splat(&cam, &params, &water).unwrap();
    let maps = ws.maps();
    let mut out = Out::new(&g);
    let s = curvature(&cam, &params, &maps, &mut out.view()).unwrap();
    let (r, rs) = run_ref::<f32>(&cam, &params, maps.depth);
    assert_eq!(same_bits(&out.h, &r.h), None);
    assert_eq!(s.nodes_defined, rs.nodes_defined);
    assert!(s.nodes_defined > 100);
    let centre = cam.project_point(Vec3::ZERO).unwrap();
    let n =
        (centre.y / g.spacing).round() as usize * g.nx + (centre.x / g.spacing).round() as usize;
    assert!(out.h[n] > 0.0, "splatted bump should read H > 0, got {}", out.h[n]);
}

/// With W' = 0 and s = 0 (symmetric orthographic camera, w ≡ 1) froth's H is METHOD §2's
/// formula, transcribed here letter for letter in f64, divided by the eye-space node pitch C.
#[test]
fn method_formula_is_the_orthographic_case() {
    let cam = camera_of_kind(3, 120, 90, 1.0, Vec3::new(0.3, 0.4, 6.0), Vec3::ZERO);
    let g = cam.grid();
    let params = Params { depth_jump: 1e6, ..Params::default() };
    let proj = cam.projection().as_dmat4();
    let (a, b) = (proj.z_axis.z, proj.w_axis.z);
    let (fx, fy) = (proj.x_axis.x, proj.y_axis.y);
    let (vx, vy) = (g.width as f64 / g.spacing as f64, g.height as f64 / g.spacing as f64);
    let (cx, cy) = (2.0 / (vx * fx), 2.0 / (vy * fy));
    assert!((cx - cy).abs() < 1e-6 * cx, "square nodes (up to the f32 projection entries)");
    let mut checked = 0;
    for seed in 0..20 {
        let depth = random_depth(&g, seed, false, false, &cam);
        let (r, _) = run_ref::<f64>(&cam, &params, &depth);
        let z = |i: usize, j: usize| (depth[j * g.nx + i] as f64 - b) / a;
        for j in 1..g.ny - 1 {
            for i in 1..g.nx - 1 {
                let n = j * g.nx + i;
                if r.nz[n] == 0.0 {
                    continue;
                }
                let zx = (z(i + 1, j) - z(i - 1, j)) / 2.0;
                let zy = (z(i, j + 1) - z(i, j - 1)) / 2.0;
                let zxx = z(i + 1, j) - 2.0 * z(i, j) + z(i - 1, j);
                let zyy = z(i, j + 1) - 2.0 * z(i, j) + z(i, j - 1);
                let zxy =
                    (z(i + 1, j + 1) - z(i + 1, j - 1) - z(i - 1, j + 1) + z(i - 1, j - 1)) / 4.0;
                // METHOD §2 with the z of D̃ (the w of P) equal to w = 1.
                let w = 1.0;
                let d = cy * cy * zx * zx + cx * cx * zy * zy + cx * cx * cy * cy * w * w;
                let ddx = 2.0 * cy * cy * zx * zxx + 2.0 * cx * cx * zy * zxy;
                let ddy = 2.0 * cy * cy * zx * zxy + 2.0 * cx * cx * zy * zyy;
                let ex = 0.5 * zx * ddx - zxx * d;
                let ey = 0.5 * zy * ddy - zyy * d;
                let h_method = (cy * ex + cx * ey) / (2.0 * d.powf(1.5));
                // Per length: each axis' divergence over its node pitch C·w; σ = +1 here.
                let expected = (cy * ex / cx + cx * ey / cy) / (2.0 * w * d.powf(1.5));
                assert!(
                    (expected - h_method / (cx * w)).abs() <= 1e-5 * (expected.abs() + 1.0 / cx)
                );
                let tol = 1e-9 * (expected.abs() + 1.0 / cx);
                assert!((r.h[n] - expected).abs() <= tol, "({i}, {j}): {} vs {expected}", r.h[n]);
                checked += 1;
            }
        }
    }
    assert!(checked > 50_000, "{checked}");
}
