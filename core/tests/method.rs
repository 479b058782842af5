//! METHOD §15 consistency tests 1–3 (projection, back-projection and the splat).
//!
//! 1. **Round trip** (eq. 2, 7, 8): `Camera::unproject_point(project_point(x))` recovers x.
//!    Norm: ‖x̂ − x‖₂ ≤ 1e-5 · max(‖x‖₂, ‖x − eye‖₂) for points with |u|, |v| ≤ 1 in NDC at
//!    moderate eye depth d ∈ [1.5·near, min(0.9·far, 50·near)], on cameras of the dam-break
//!    class: eye within ±5 of the origin, near ∈ [0.1, 1], far/near ≤ 200, perspective with a
//!    20°–120° field of view or orthographic. For every other random camera (fov 1e-3 rad and
//!    179°, near down to 1e-3, far/near up to 1e4, eye up to 35 from the origin) the error
//!    scales with the conditioning of P: ‖x̂ − x‖₂ ≤ 4·2⁻²⁴·κ_F(P)·max(‖x‖₂, 1), where
//!    κ_F(P) = ‖P‖_F·‖P⁻¹‖_F.
//! 2. **One particle**: at every node with q < rp (q = distance to (xp, yp)), Z equals the
//!    hemisphere zp − rz·√(1 − q²/rp²) (rz from eq. 3 in f64) within the rounding of the f32
//!    splat; the node at the centre of a particle sitting exactly on a node has Z = zp − rz
//!    exactly (f32); no node with q > rp is written; D is the particle's d and the velocity
//!    map its velocity, bit for bit; rp and rz match eq. 3 evaluated in f64 from P.
//! 3. **Two overlapping particles**: with depths separated by more than rz (no hemisphere
//!    pokes through the other), D and the velocity map take the front particle's values on
//!    every node both cover and each particle's own values where only it covers, for both
//!    input orders (and the maps are bit-identical across orders); with equal depths, the
//!    lower index wins each tied node.

mod common;

use common::*;
use froth_core::splat::SplatConsts;
use froth_core::{Params, Workspace};
use glam::{DMat4, DVec3, Vec3};
use proptest::prelude::*;

// ---------------------------------------------------------------------------------------------
// 1. Round trip.

/// Camera of the dam-break class (see the module docs).
fn moderate_camera() -> impl Strategy<Value = TestCamera> {
    let lens = prop_oneof![
        3 => (20f32..120.0).prop_map(|deg| Lens::Perspective { fov_y: deg.to_radians() }),
        1 => (0.5f32..20.0).prop_map(|half_height| Lens::Orthographic { half_height }),
        1 => Just(Lens::PixelOrtho),
    ];
    (camera_spec(), lens, -1.0f32..0.0, 1.0f32..2.3).prop_filter_map(
        "valid camera",
        |(spec, lens, near, ratio)| {
            let near = libm::powf(10.0, near);
            CameraSpec {
                lens,
                eye: spec.eye.map(|c| c / 4.0),
                near,
                far: near * libm::powf(10.0, ratio),
                ..spec
            }
            .build()
            .ok()
        },
    )
}

/// Eye depth fraction of `place` for an eye depth d (inverse of the scene builder's map).
fn depth_fraction(spec: &CameraSpec, d: f64) -> f64 {
    let (n, f) = (spec.near as f64, spec.far as f64);
    match spec.lens {
        Lens::Perspective { .. } => (d / n).ln() / (f / n).ln(),
        _ => (d - n) / (f - n),
    }
}

/// A world point at NDC (u, v) and moderate eye depth: s ∈ [0, 1] maps log-uniformly onto
/// [1.5·near, min(0.9·far, `depth_cap`·near)].
fn frustum_point(cam: &TestCamera, u: f64, v: f64, s: f64, depth_cap: f64) -> Vec3 {
    let (n, f) = (cam.spec.near as f64, cam.spec.far as f64);
    let (lo, hi) = (1.5 * n, (0.9 * f).min(depth_cap * n));
    let d = lo * (hi / lo).powf(s);
    let place = Place::Frustum { u, v, depth: depth_fraction(&cam.spec, d) };
    Vec3::from(world_position(cam, &Params::default(), &place))
}

fn frobenius(m: DMat4) -> f64 {
    m.to_cols_array().iter().map(|v| v * v).sum::<f64>().sqrt()
}

proptest! {
    #![proptest_config(config(2048, 0x5eed_1001))]

    #[test]
    fn project_then_unproject_recovers_the_point_to_1e_5(
        cam in moderate_camera(),
        u in -1.0f64..=1.0,
        v in -1.0f64..=1.0,
        s in 0.0f64..=1.0,
    ) {
        let x = frustum_point(&cam, u, v, s, 50.0);
        let screen = cam.camera.project_point(x).expect("in front of the camera");
        let back = cam.camera.unproject_point(screen).expect("eq. 8 denominator non-zero");
        let eye = cam.camera.view().inverse().w_axis.truncate();
        let err = (back - x).as_dvec3().length();
        let scale = x.as_dvec3().length().max((x - eye).as_dvec3().length());
        prop_assert!(err <= 1e-5 * scale, "|x̂ − x| = {err:e} > 1e-5·{scale}: x = {x}, x̂ = {back}");
    }

    #[test]
    fn project_then_unproject_error_is_bounded_by_the_conditioning_of_p(
        cam in camera(),
        u in -1.0f64..=1.0,
        v in -1.0f64..=1.0,
        s in 0.0f64..=1.0,
    ) {
        let x = frustum_point(&cam, u, v, s, 1000.0);
        let screen = cam.camera.project_point(x).expect("in front of the camera");
        let back = cam.camera.unproject_point(screen).expect("eq. 8 denominator non-zero");
        let p = cam.camera.p().as_dmat4();
        let kappa = frobenius(p) * frobenius(p.inverse());
        let err = (back - x).as_dvec3().length();
        let bound = 4.0 * EPS32 * kappa * x.as_dvec3().length().max(1.0);
        prop_assert!(err <= bound, "|x̂ − x| = {err:e} > {bound:e} (κ = {kappa:e}): x = {x}, x̂ = {back}");
    }
}

/// Eq. 2 and 8 by hand on a camera whose numbers are exact: the pixel orthographic camera maps
/// world (x, y) to pixels (x, y), and back.
#[test]
fn round_trip_is_exact_on_the_pixel_camera() {
    let cam = pixel_camera(64, 32, 2.0);
    for (x, y, z) in
        [(0.0, 0.0, -1.5), (64.0, 32.0, -99.0), (17.25, 3.5, -10.0), (-3.0, 40.0, -50.0)]
    {
        let s = cam.camera.project_point(Vec3::new(x, y, z)).unwrap();
        assert_eq!((s.x, s.y), (x, y));
        let back = cam.camera.unproject_point(s).unwrap();
        assert_approx_eq!(back.x, x, rel = 1e-6, abs = 1e-5);
        assert_approx_eq!(back.y, y, rel = 1e-6, abs = 1e-5);
        assert_approx_eq!(back.z, z, rel = 1e-6, abs = 1e-5);
    }
    // Behind the eye of a perspective camera: no projection.
    let persp = dambreak_camera(64, 36, 2.0);
    assert!(persp.project_point(Vec3::new(0.0, 1.5, 6.0)).is_none());
}

fn pixel_camera(width: u32, height: u32, spacing: f32) -> TestCamera {
    CameraSpec {
        lens: Lens::PixelOrtho,
        eye: [0.0; 3],
        dir: [0.0, 0.0, -1.0],
        straight_down: false,
        roll: 0.0,
        target_dist: 1.0,
        near: 1.0,
        far: 100.0,
        width,
        height,
        spacing,
    }
    .build()
    .unwrap()
}

// ---------------------------------------------------------------------------------------------
// 2. One particle.

/// One frame of `scene` in a fresh workspace.
fn frame(cam: &froth_core::Camera, params: &Params, scene: &Scene) -> FastFrame {
    let (layout, mut block) = block_for(cam, scene.len());
    let mut ws = Workspace::from_bytes(layout, &mut block).unwrap();
    let (p, s) = ws.project_and_splat(cam, params, &scene.view()).unwrap();
    snapshot(&ws, p, s)
}

/// The particle radius r that gives a footprint of `rp` px at world point `x` (eq. 3).
fn radius_for_rp(cam: &froth_core::Camera, half: bool, x: Vec3, rp: f64) -> f32 {
    let p = cam.p().as_dmat4();
    let w = p.row(3).dot(x.as_dvec3().extend(1.0));
    let f = if half { 0.5 } else { 1.0 };
    (rp * w / (cam.grid().width as f64 * f * p.row(0).truncate().length())) as f32
}

/// Rounding bound of the f32 splat's depth at a node with t = 1 − q²/rp² (f64 from the same
/// f32 xp, yp, rp): dx and dy are exact up to one rounding each (node coordinates i·h are
/// exact for the spacings used), so t errs by at most δt = 8ε, and
/// Δz ≤ ε|zp| + ε·rz + rz·Δh + ε|z| with Δh = δt/(√t + √(t − δt)) for t > δt, else √(t + δt).
fn splat_rounding(zp: f64, rz: f64, t: f64) -> f64 {
    let e = EPS32;
    let dt = 8.0 * e;
    let dh = if t > dt { dt / (t.sqrt() + (t - dt).sqrt()) } else { (t.max(0.0) + dt).sqrt() };
    let z = zp - rz * t.max(0.0).sqrt();
    2.0 * (e * zp.abs() + 8.0 * e * rz + rz * dh + e * z.abs())
}

/// Checks one splatted particle against eq. 3–5 evaluated in f64.
fn check_hemisphere(cam: &froth_core::Camera, params: &Params, scene: &Scene, f: &FastFrame) {
    assert_eq!(f.project.kept, 1, "the particle is kept: {:?}", f.project);
    let g = cam.grid();
    let (xp, yp, zp, rp) = (f.xp[0] as f64, f.yp[0] as f64, f.zp[0] as f64, f.rp[0] as f64);
    // Eq. 3 from the entries of P, in f64.
    let (radius_x, rz) = radii_f64(cam, params);
    let p = cam.p().as_dmat4();
    let xw = DVec3::new(scene.x[0] as f64, scene.y[0] as f64, scene.z[0] as f64).extend(1.0);
    let w = p.row(3).dot(xw);
    let s3: f64 = (0..4).map(|l| (p.row(3)[l] * xw[l]).abs()).sum();
    assert_approx_eq!(
        rp,
        radius_x / w,
        rel = 16.0 * EPS32 * (1.0 + s3 / w.abs()),
        abs = 0.0,
        "rp, eq. 3"
    );
    let rz32 = SplatConsts::<f32>::new(cam, params).unwrap().radius_z as f64;
    assert_approx_eq!(rz32, rz, rel = 8.0 * EPS32, abs = 0.0, "rz, eq. 3");
    // d of the particle.
    let d = if scene.prev {
        let dv =
            [scene.vx[0] - scene.pvx[0], scene.vy[0] - scene.pvy[0], scene.vz[0] - scene.pvz[0]];
        (dv.iter().map(|c| (*c as f64).powi(2)).sum::<f64>()).sqrt()
    } else {
        scene.mag[0] as f64
    };
    assert_approx_eq!(f.dv[0], d, rel = 8.0 * EPS32, abs = 1e-37, "d");
    let mut written = 0;
    for n in 0..g.nodes() {
        let (ih, jh) = node_xy(&g, n);
        let q2 = (ih - xp).powi(2) + (jh - yp).powi(2);
        let z = f.maps.depth[n];
        if q2 > rp * rp * (1.0 + 1e-6) {
            assert_eq!(
                z,
                f32::INFINITY,
                "node ({ih}, {jh}) at q = {} > rp = {rp} was written",
                q2.sqrt()
            );
            continue;
        }
        if z.is_finite() {
            written += 1;
            assert_eq!(f.maps.accel[n].to_bits(), f.dv[0].to_bits(), "D = d at ({ih}, {jh})");
            let v = [f.maps.vel_x[n], f.maps.vel_y[n], f.maps.vel_z[n]];
            assert_eq!(
                bits(&v),
                bits(&[scene.vx[0], scene.vy[0], scene.vz[0]]),
                "velocity at ({ih}, {jh})"
            );
        }
        if q2 >= rp * rp * (1.0 - 1e-6) {
            continue; // on the rim within rounding: either way
        }
        let t = 1.0 - q2 / (rp * rp);
        let expect = zp - rz * t.sqrt();
        let tol = splat_rounding(zp, rz, t);
        assert_approx_eq!(
            z,
            expect,
            rel = 0.0,
            abs = tol,
            "hemisphere at ({ih}, {jh}), q/rp = {}",
            (q2.sqrt() / rp)
        );
    }
    assert_eq!(written, f.splat.node_writes);
    assert_eq!(f.splat.node_hits, f.splat.node_writes, "one particle wins every node it hits");
    let deepest = f.maps.depth.iter().fold(f32::INFINITY, |m, z| m.min(*z)) as f64;
    assert!(deepest >= zp - rz - splat_rounding(zp, rz, 1.0), "no node dips deeper than rz");
}

proptest! {
    #![proptest_config(config(1024, 0x5eed_1002))]

    /// A single particle at a random place and rp ∈ [0.6, 14] px on any camera.
    #[test]
    fn one_particle_splats_a_hemisphere_of_depth_rz_and_nothing_beyond_rp(
        cam in camera_bounded(40_000),
        u in -0.9f64..0.9,
        v in -0.9f64..0.9,
        s in 0.0f64..=1.0,
        rp in prop_oneof![0.6f64..3.0, 3.0f64..14.0],
        half in any::<bool>(),
        vel in [-4.0f32..4.0, -4.0f32..4.0, -4.0f32..4.0],
        prev in [-4.0f32..4.0, -4.0f32..4.0, -4.0f32..4.0],
        mag in 0.0f32..2.0,
        use_prev in any::<bool>(),
    ) {
        let x = frustum_point(&cam, u, v, s, 50.0);
        let params = with_radius(radius_for_rp(&cam.camera, half, x, rp), half);
        prop_assume!(params.validate().is_ok());
        let mut scene = Scene { prev: use_prev, ..Scene::default() };
        scene.push(x.into(), vel, prev, mag);
        let f = frame(&cam.camera, &params, &scene);
        prop_assume!(f.project.kept == 1); // far-plane and conditioning corner cases aside
        check_hemisphere(&cam.camera, &params, &scene, &f);
    }
}

/// A particle exactly on a node: the centre node has Z = zp − rz exactly (in f32), the map is
/// symmetric about it bit for bit, and the centre is the deepest point.
#[test]
fn particle_on_a_node_dips_exactly_rz_at_the_centre() {
    for (spacing, r, half) in
        [(1.0, 3.0, true), (2.0, 5.0, true), (2.5, 7.5, false), (0.75, 2.0, true)]
    {
        let cam = pixel_camera(64, 48, spacing);
        let params = with_radius(r, half);
        let (ci, cj) = (12usize, 9usize);
        let (cx, cy) = (ci as f32 * spacing, cj as f32 * spacing);
        let mut scene = Scene::default();
        scene.push([cx, cy, -30.0], [0.5, -1.0, 2.0], [0.0; 3], 0.125);
        let f = frame(&cam.camera, &params, &scene);
        assert_eq!((f.xp[0], f.yp[0]), (cx, cy), "the pixel camera projects exactly");
        check_hemisphere(&cam.camera, &params, &scene, &f);
        let g = cam.camera.grid();
        let rz = SplatConsts::<f32>::new(&cam.camera, &params).unwrap().radius_z;
        let centre = cj * g.nx + ci;
        assert_eq!(
            f.maps.depth[centre].to_bits(),
            (f.zp[0] - rz).to_bits(),
            "Z = zp − rz at the centre"
        );
        assert_eq!(f.maps.depth.iter().fold(f32::INFINITY, |m, z| m.min(*z)), f.zp[0] - rz);
        let reach = (f.rp[0] / spacing) as usize + 2;
        for dj in 0..=reach {
            for di in 0..=reach {
                let at = |si: isize, sj: isize| {
                    let (i, j) = (ci as isize + si * di as isize, cj as isize + sj * dj as isize);
                    f.maps.depth[j as usize * g.nx + i as usize].to_bits()
                };
                let z = at(1, 1);
                assert!(
                    at(-1, 1) == z && at(1, -1) == z && at(-1, -1) == z,
                    "symmetric at ({di}, {dj})"
                );
                if di != dj {
                    // Swapping the axes gives the same q² too.
                    let swapped = f.maps.depth[(cj + di) * g.nx + ci + dj].to_bits();
                    assert_eq!(swapped, z, "symmetric under swapping ({di}, {dj})");
                }
            }
        }
        // Every node with q ≤ rp exactly (integer offsets, exact arithmetic) is written.
        for n in 0..g.nodes() {
            let (ih, jh) = node_xy(&g, n);
            let q2 = (ih - cx as f64).powi(2) + (jh - cy as f64).powi(2);
            let r2 = (f.rp[0] as f64).powi(2);
            assert_eq!(
                f.maps.depth[n].is_finite(),
                q2 <= r2,
                "coverage at ({ih}, {jh}), q² {q2}, rp² {r2}"
            );
        }
    }
}

/// The same on a perspective camera looking down −z at a particle on its axis: x' = y' = 0,
/// so (xp, yp) = (W/2, H/2), a node when W/(2h) and H/(2h) are integers.
#[test]
fn particle_on_the_axis_of_a_perspective_camera_dips_rz_at_the_centre() {
    let cam = froth_core::Camera::look_at_perspective(
        Vec3::new(0.0, 0.0, 5.0),
        Vec3::ZERO,
        Vec3::Y,
        50f32.to_radians(),
        0.1,
        20.0,
        96,
        64,
        2.0,
    )
    .unwrap();
    let params = with_radius(0.4, true);
    let mut scene = Scene { prev: true, ..Scene::default() };
    scene.push([0.0, 0.0, 0.0], [1.0, 2.0, 2.0], [0.0, 0.0, 0.0], 0.0);
    let f = frame(&cam, &params, &scene);
    assert_eq!((f.xp[0], f.yp[0]), (48.0, 32.0));
    assert_eq!(f.dv[0], 3.0, "d = |v − v_prev| = |(1, 2, 2)|");
    check_hemisphere(&cam, &params, &scene, &f);
    let rz = SplatConsts::<f32>::new(&cam, &params).unwrap().radius_z;
    assert_eq!(f.maps.depth[16 * cam.grid().nx + 24], f.zp[0] - rz);
    assert!(f.rp[0] > 4.0, "footprint spans several nodes: rp = {}", f.rp[0]);
}

// ---------------------------------------------------------------------------------------------
// 3. Two overlapping particles.

/// Node ownership from geometry (f64 from the f32 projection), with a margin so that rounding
/// at the rim cannot change the answer: Some(true) inside, Some(false) outside, None on the
/// rim.
fn inside(f: &FastFrame, k: usize, ih: f64, jh: f64) -> Option<bool> {
    let (xp, yp, rp) = (f.xp[k] as f64, f.yp[k] as f64, f.rp[k] as f64);
    let q2 = (ih - xp).powi(2) + (jh - yp).powi(2);
    if q2 < rp * rp * (1.0 - 1e-5) {
        Some(true)
    } else if q2 > rp * rp * (1.0 + 1e-5) {
        Some(false)
    } else {
        None
    }
}

/// Asserts the values at node `n` are particle `k`'s (of `scene`).
fn assert_owner(f: &FastFrame, scene: &Scene, n: usize, k: usize, what: &str) {
    let src = f.src.iter().position(|s| *s as usize == k).expect("particle kept");
    assert_eq!(f.maps.accel[n].to_bits(), f.dv[src].to_bits(), "D of {what} at node {n}");
    let v = [f.maps.vel_x[n], f.maps.vel_y[n], f.maps.vel_z[n]];
    assert_eq!(
        bits(&v),
        bits(&[scene.vx[k], scene.vy[k], scene.vz[k]]),
        "velocity of {what} at node {n}"
    );
}

fn reversed(s: &Scene) -> Scene {
    let r = |v: &Vec<f32>| v.iter().rev().copied().collect::<Vec<f32>>();
    Scene {
        x: r(&s.x),
        y: r(&s.y),
        z: r(&s.z),
        vx: r(&s.vx),
        vy: r(&s.vy),
        vz: r(&s.vz),
        pvx: r(&s.pvx),
        pvy: r(&s.pvy),
        pvz: r(&s.pvz),
        mag: r(&s.mag),
        prev: s.prev,
    }
}

proptest! {
    #![proptest_config(config(1024, 0x5eed_1003))]

    /// A front particle and a back one whose zp is larger by more than rz, footprints
    /// overlapping, in both input orders.
    #[test]
    fn the_front_particle_owns_every_overlapping_node_in_both_orders(
        cam in camera_bounded(40_000).prop_filter("moderate", |c| {
            !matches!(c.spec.lens, Lens::Perspective { fov_y } if !(0.01..=3.0).contains(&fov_y))
        }),
        u in -0.7f64..0.7,
        v in -0.7f64..0.7,
        s in 0.0f64..0.6,
        rp in 2.0f64..10.0,
        shift in (-1.0f64..1.0, -1.0f64..1.0),
        gap in 1.2f64..4.0,
        half in any::<bool>(),
        use_prev in any::<bool>(),
    ) {
        let front = frustum_point(&cam, u, v, s, 50.0);
        let params = with_radius(radius_for_rp(&cam.camera, half, front, rp), half);
        prop_assume!(params.validate().is_ok());
        // The back particle: `gap`·r farther along the view direction, shifted on screen by
        // up to rp.
        let view = cam.spec.view().as_dmat4();
        let fv = view.transform_point3(front.as_dvec3());
        let r = params.particle_radius as f64;
        let g = cam.camera.grid();
        let px_per_unit = |p: DVec3| {
            // Screen pixels per view-space unit at view point p (x direction).
            let a = cam.camera.project_point(view.inverse().transform_point3(p).as_vec3()).map(|s| s.x as f64);
            let b = cam.camera.project_point(view.inverse().transform_point3(p + DVec3::X * 1e-3).as_vec3()).map(|s| s.x as f64);
            a.zip(b).map(|(a, b)| ((b - a) / 1e-3).abs()).unwrap_or(0.0)
        };
        let back_v = DVec3::new(fv.x, fv.y, fv.z - gap * r);
        let ppu = px_per_unit(back_v);
        prop_assume!(ppu > 0.0);
        let back_v = back_v + DVec3::new(shift.0 * rp / ppu, shift.1 * rp / ppu, 0.0);
        let back = view.inverse().transform_point3(back_v).as_vec3();
        let mut scene = Scene { prev: use_prev, ..Scene::default() };
        scene.push(front.into(), [1.0, 2.0, 3.0], [0.5, 0.0, -1.0], 0.75);
        scene.push(back.into(), [-4.0, -5.0, -6.0], [0.0, 0.25, 0.0], 0.125);
        let f = frame(&cam.camera, &params, &scene);
        prop_assume!(f.project.kept == 2);
        let rz = SplatConsts::<f32>::new(&cam.camera, &params).unwrap().radius_z as f64;
        let (z_front, z_back) = (f.zp[0] as f64, f.zp[1] as f64);
        prop_assume!(z_back - rz > z_front + 1e-4 * (z_front.abs() + rz));
        let f_rev = frame(&cam.camera, &params, &reversed(&scene));
        for (frame, front_k, back_k) in [(&f, 0usize, 1usize), (&f_rev, 1, 0)] {
            let sc = if front_k == 0 { scene.clone() } else { reversed(&scene) };
            // `src` maps projected entries to scene indices.
            for n in 0..g.nodes() {
                let (ih, jh) = node_xy(&g, n);
                let kf = frame.src.iter().position(|s| *s as usize == front_k).unwrap();
                let kb = frame.src.iter().position(|s| *s as usize == back_k).unwrap();
                match (inside(frame, kf, ih, jh), inside(frame, kb, ih, jh)) {
                    (Some(true), _) => assert_owner(frame, &sc, n, front_k, "the front particle"),
                    (Some(false), Some(true)) => assert_owner(frame, &sc, n, back_k, "the back particle"),
                    (Some(false), Some(false)) => assert_eq!(frame.maps.depth[n], f32::INFINITY),
                    _ => {}
                }
            }
        }
        prop_assert_eq!(
            [bits(&f.maps.depth), bits(&f.maps.accel), bits(&f.maps.vel_x), bits(&f.maps.vel_y), bits(&f.maps.vel_z)],
            [bits(&f_rev.maps.depth), bits(&f_rev.maps.accel), bits(&f_rev.maps.vel_x), bits(&f_rev.maps.vel_y), bits(&f_rev.maps.vel_z)],
            "the input order does not matter without ties"
        );
    }
}

/// Deterministic overlap on the pixel camera: front at z = −10, back at z = −20 (zp larger by
/// far more than rz), footprints of radius 6 px overlapping on a lens-shaped region.
#[test]
fn front_particle_wins_on_the_pixel_camera() {
    let cam = pixel_camera(64, 48, 1.0);
    let params = with_radius(6.0, true);
    let mut scene = Scene::default();
    scene.push([30.0, 24.0, -10.0], [1.0, 0.0, 0.0], [0.0; 3], 0.5);
    scene.push([36.0, 24.0, -20.0], [0.0, 1.0, 0.0], [0.0; 3], 0.25);
    for s in [scene.clone(), reversed(&scene)] {
        let f = frame(&cam.camera, &params, &s);
        let g = cam.camera.grid();
        let front = (0..2).find(|&k| s.z[k] == -10.0).unwrap();
        let back = 1 - front;
        let mut overlap = 0;
        for n in 0..g.nodes() {
            let (ih, jh) = node_xy(&g, n);
            let inside =
                |k: usize| (ih - s.x[k] as f64).powi(2) + (jh - s.y[k] as f64).powi(2) <= 36.0;
            match (inside(front), inside(back)) {
                (true, b) => {
                    assert_owner(&f, &s, n, front, "front");
                    overlap += b as usize;
                }
                (false, true) => assert_owner(&f, &s, n, back, "back"),
                (false, false) => assert_eq!(f.maps.depth[n], f32::INFINITY),
            }
        }
        assert!(overlap > 20, "the footprints overlap on {overlap} nodes");
    }
}

/// Equal depths: two particles at the same z mirrored about the node column x = 32 tie on
/// that column (bit-identical z*), and the lower index wins there in both orders; off the
/// column the nearer centre (higher hemisphere) wins whatever the order. Two particles at the
/// very same place tie everywhere: index 0 wins every node.
#[test]
fn equal_depths_go_to_the_lower_index() {
    let cam = pixel_camera(64, 48, 1.0);
    let params = with_radius(5.0, true);
    let mut scene = Scene::default();
    scene.push([29.5, 24.0, -10.0], [1.0, 0.0, 0.0], [0.0; 3], 0.5);
    scene.push([34.5, 24.0, -10.0], [0.0, 1.0, 0.0], [0.0; 3], 0.25);
    let g = cam.camera.grid();
    for s in [scene.clone(), reversed(&scene)] {
        let f = frame(&cam.camera, &params, &s);
        let mut ties = 0;
        for n in 0..g.nodes() {
            let (ih, jh) = node_xy(&g, n);
            let q2 = |k: usize| (ih - s.x[k] as f64).powi(2) + (jh - s.y[k] as f64).powi(2);
            let (a, b) = (q2(0) <= 25.0, q2(1) <= 25.0);
            if a && b && ih == 32.0 {
                ties += 1;
                assert_owner(&f, &s, n, 0, "index 0 on a tie");
            } else if a && (!b || q2(0) < q2(1)) {
                assert_owner(&f, &s, n, 0, "the nearer centre");
            } else if b {
                assert_owner(&f, &s, n, 1, "the nearer centre");
            }
        }
        assert!(ties >= 5, "the column x = 32 has {ties} tied nodes");
        assert!(f.splat.node_hits > f.splat.node_writes, "ties do not rewrite");
    }
    let mut same = Scene::default();
    same.push([20.0, 20.0, -10.0], [1.0, 0.0, 0.0], [0.0; 3], 0.5);
    same.push([20.0, 20.0, -10.0], [0.0, 1.0, 0.0], [0.0; 3], 0.25);
    let f = frame(&cam.camera, &params, &same);
    for n in 0..g.nodes() {
        if f.maps.depth[n].is_finite() {
            assert_owner(&f, &same, n, 0, "index 0");
        }
    }
    assert_eq!(f.splat.node_hits, 2 * f.splat.node_writes);
}
