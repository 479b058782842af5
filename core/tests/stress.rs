//! Numerical stress cases for projection and splat (DESIGN "Tests and benches"): the near
//! plane, w → 0, behind the camera, ±1e30 and f32::MAX, NaN and ±∞ in every column, negative
//! and signed-zero magnitudes, zero and denormal radii, orthographic and extreme-fov cameras,
//! a 1×1 px screen, grids too large, degenerate matrices, workspace carving and capacities,
//! and long runs; then whole frames through `Pipeline::step` with every stage on: adversarial
//! cameras, world scales 1e-30..1e30, denormals, NaN and ±∞ in each water column, zero and
//! huge radii, dt of 0, 1e-9 and 10, and 10⁶ particles on one node or coincident (10⁷ with
//! `FROTH_SOAK=1`).
//!
//! Every frame here is checked for: no panic; every particle counted
//! (input == kept + invalid + behind + degenerate + outside); the fast path bit-identical to
//! `reference::<f32>`; the occupancy bitset exact; and map sanity (depth +∞ or finite, never
//! NaN or −∞; finite depth ⇒ finite D ≥ 0 and finite velocity; empty ⇒ D = v = 0).

mod common;

use common::*;
use froth_core::invariants::check_frame;
use froth_core::reference::RefProjected;
use froth_core::{
    AccelSource, Camera, Capacities, Error, FrameStats, Layout, Params, Pipeline, ProjectStats,
    ProjectedMut, WaterSampler, WaterView, Workspace,
};
use glam::{Mat4, Vec3, Vec4};
use proptest::prelude::*;

/// Runs one frame both ways and checks everything the module docs list.
fn check(camera: &Camera, params: &froth_core::Params, scene: &Scene) -> FastFrame {
    let fast = run_fast(camera, params, scene);
    let r = run_reference::<f32>(camera, params, scene);
    assert_bit_identical(&fast, &r);
    let s = fast.project;
    assert_eq!(s.input, scene.len());
    assert_eq!(s.input, s.kept + s.culled(), "every particle is kept or counted: {s:?}");
    assert_tiles_exact(&camera.grid(), &fast.maps.depth, &fast.tiles, fast.splat.tiles_occupied);
    let m = &fast.maps;
    assert_maps_sane(&m.depth, &m.accel, [&m.vel_x, &m.vel_y, &m.vel_z]);
    for k in 0..s.kept {
        for v in [fast.xp[k], fast.yp[k], fast.zp[k], fast.rp[k], fast.dv[k]] {
            assert!(v.is_finite(), "kept particle {k} has a non-finite projected value {v}");
        }
        assert!(fast.rp[k] > 0.0 && fast.dv[k] >= 0.0);
    }
    fast
}

/// A perspective camera at the origin looking down −z (view = identity), so eye-space depth
/// is exact and w = −z exactly.
fn origin_camera(near: f32, far: f32) -> Camera {
    let proj = Mat4::perspective_rh_gl(60f32.to_radians(), 64.0 / 36.0, near, far);
    Camera::new(Mat4::IDENTITY, proj, 64, 36, 2.0).unwrap()
}

fn one(pos: [f32; 3]) -> Scene {
    let mut s = Scene::default();
    s.push(pos, [1.0, 0.0, 0.0], [0.0; 3], 0.5);
    s
}

// ---------------------------------------------------------------------------------------------
// Near plane, w → 0, behind the camera.

#[test]
fn near_plane_and_the_space_before_it() {
    let cam = origin_camera(0.1, 20.0);
    let params = with_radius(0.05, true);
    let at = |d: f32| [0.0, 0.0, -d];
    // Strictly inside the near plane (w > 0 but z' < −w) and at or behind the eye.
    for d in [0.0999, 0.05, 1e-4, 1e-20, 0.0, -0.0, -1e-7, -1.0, -1e30] {
        let f = check(&cam, &params, &one(at(d)));
        assert_eq!((f.project.behind, f.project.kept), (1, 0), "eye depth {d}");
        assert_eq!(f.splat.node_hits, 0);
    }
    // On the near plane: z' = −w up to one rounding, either way but counted; just beyond it:
    // kept, with a large footprint.
    let f = check(&cam, &params, &one(at(0.1)));
    assert_eq!(f.project.kept + f.project.behind, 1);
    let f = check(&cam, &params, &one(at(0.1001)));
    assert_eq!(f.project.kept, 1);
    assert!(f.rp[0] > 5.0 && f.splat.node_writes > 10, "rp = {}", f.rp[0]);
    // Beyond the far plane: froth has no far clip; the particle is kept, small.
    let f = check(&cam, &params, &one(at(25.0)));
    assert_eq!(f.project.kept, 1);
}

#[test]
fn w_tending_to_zero_in_front_of_a_tiny_near_plane() {
    // near = 1e-20: particles 1e-19 .. 1e-3 in front of the eye are in front of the near plane.
    let cam = origin_camera(1e-20, 10.0);
    let params = with_radius(0.1, true);
    let grid = cam.grid();
    // rp = r·W·½·|p₁·|/w: w = 1e-19 gives rp ≈ 3e19, rp² overflows: degenerate.
    let f = check(&cam, &params, &one([0.0, 0.0, -1e-19]));
    assert_eq!(f.project.degenerate, 1, "{:?}", f.project);
    // w = 1e-17: rp ≈ 3e17, rp² finite: kept, covering the whole screen at depth ≈ zp − rz.
    let f = check(&cam, &params, &one([0.0, 0.0, -1e-17]));
    assert_eq!(f.project.kept, 1, "{:?}", f.project);
    assert_eq!(f.splat.node_writes, grid.nodes());
    assert_eq!(f.splat.tiles_occupied, grid.tiles_x() * grid.tiles_y());
    // A mix over every lane position: all counted, nothing non-finite written.
    let mut s = Scene::default();
    for (k, d) in [1e-19f32, 1e-17, 1e-12, 1e-6, 1e-3, 0.5, 2.0, -1e-19, 0.0, 3.0, 1e-18, 1e-16]
        .iter()
        .enumerate()
    {
        s.push([0.01 * k as f32 * d, -0.005 * d, -d], [k as f32, 1.0, 2.0], [0.0; 3], 0.25);
    }
    let f = check(&cam, &params, &s);
    assert!(
        f.project.degenerate >= 1 && f.project.behind >= 2 && f.project.kept >= 6,
        "{:?}",
        f.project
    );
}

#[test]
fn everything_behind_the_camera_leaves_the_maps_empty() {
    let cam = dambreak_camera(96, 54, 2.0);
    let params = with_radius(0.05, true);
    let mut s = Scene::default();
    for k in 0..37 {
        // Mirror points of the view volume through the eye (0, 1.5, 5): z > 5.
        let t = k as f32 / 37.0;
        s.push([t - 0.5, 1.5 + 0.3 * t, 5.5 + 10.0 * t], [1.0; 3], [0.0; 3], 0.5);
    }
    let f = check(&cam, &params, &s);
    assert_eq!((f.project.behind, f.project.kept), (37, 0));
    assert_eq!((f.splat.node_hits, f.splat.tiles_occupied), (0, 0));
    assert!(f.maps.depth.iter().all(|z| *z == f32::INFINITY));
}

// ---------------------------------------------------------------------------------------------
// Huge and non-finite values.

#[test]
fn huge_coordinates_are_culled_not_splatted() {
    let params = with_radius(0.05, true);
    for cam in [dambreak_camera(64, 36, 2.0), origin_camera(0.1, 20.0)] {
        let mut s = Scene::default();
        for big in [1e30f32, -1e30, f32::MAX, f32::MIN, 3e38, 1e20] {
            for axis in 0..3 {
                let mut p = [0.0, 0.9, 0.0];
                p[axis] = big;
                s.push(p, [1.0; 3], [0.0; 3], 0.5);
            }
            s.push([big, big, big], [1.0; 3], [0.0; 3], 0.5);
            s.push([big, -big, big], [1.0; 3], [0.0; 3], 0.5);
        }
        let f = check(&cam, &params, &s);
        // A point 1e20 or farther is either off the view volume, or in it with rp² underflowing.
        assert_eq!(f.project.kept, 0, "{:?}", f.project);
        assert_eq!(f.project.invalid, 0, "finite inputs are valid: {:?}", f.project);
    }
}

/// 17 valid particles in view of the dam-break camera (every lane position, plus the tail),
/// tagged by vy = 100 + index.
fn seventeen(prev: bool) -> Scene {
    let mut s = Scene { prev, ..Scene::default() };
    for i in 0..17 {
        // Spread along the view of the dam-break camera, tagged by vy = 100 + i.
        let t = i as f32 / 16.0;
        s.push(
            [t - 0.5, 0.9 + 0.2 * t, -0.3 * t],
            [0.5, 100.0 + i as f32, -0.5],
            [0.25, 99.0 + i as f32, 0.0],
            0.1 * t,
        );
    }
    s
}

/// [`seventeen`] with particle `k` poisoned in column `c` with `v`.
fn poisoned(prev: bool, c: usize, k: usize, v: f32) -> Scene {
    let mut s = seventeen(prev);
    s.column_mut(c)[k] = v;
    s
}

#[test]
fn nan_and_infinity_in_every_column_are_counted_as_invalid_and_never_written() {
    let cam = dambreak_camera(80, 45, 2.0);
    let params = with_radius(0.05, true);
    let baselines =
        [check(&cam, &params, &seventeen(false)), check(&cam, &params, &seventeen(true))];
    assert_eq!((baselines[0].project.kept, baselines[1].project.kept), (17, 17));
    let mut values = non_finite();
    // Finite inputs whose |Δv| overflows: (3e38 − (−3e38)) and 1e20² overflow to +∞.
    values.extend([3e38f32, -3e38, 1e20]);
    for prev in [true, false] {
        for c in 0..10 {
            // Is column c read with this source?
            let read = c < 6 || (prev && (6..9).contains(&c)) || (!prev && c == 9);
            for &v in &values {
                for k in [0usize, 7, 8, 16] {
                    let s = poisoned(prev, c, k, v);
                    let f = check(&cam, &params, &s);
                    // A finite 1e20 or ±3e38 is a valid position, velocity or |Δv|; it is invalid
                    // only where it feeds |v − v_prev|, whose square overflows.
                    let feeds_dv = prev && (3..9).contains(&c);
                    let negative_dv = !prev && c == 9 && v < 0.0;
                    let expect_invalid = read && (!v.is_finite() || feeds_dv || negative_dv);
                    let ctx = format!("column {c} = {v} at {k}, prev {prev}: {:?}", f.project);
                    if expect_invalid {
                        assert_eq!(f.project.invalid, 1, "{ctx}");
                        assert!(!f.src.contains(&(k as u32)), "{ctx}");
                        let tag = 100.0 + k as f32;
                        assert!(
                            !f.maps.vel_y.contains(&tag),
                            "the poisoned particle wrote the maps: {ctx}"
                        );
                    } else {
                        assert_eq!(f.project.invalid, 0, "{ctx}");
                    }
                    if !read {
                        let base = &baselines[prev as usize].maps;
                        assert_eq!(first_bit_difference(&f.maps.depth, &base.depth), None, "{ctx}");
                        assert_eq!(first_bit_difference(&f.maps.accel, &base.accel), None, "{ctx}");
                    }
                }
            }
        }
    }
}

#[test]
fn negative_magnitudes_are_invalid_and_signed_zero_is_kept() {
    let cam = dambreak_camera(64, 36, 2.0);
    let params = with_radius(0.05, true);
    for (m, valid) in [
        (-1.0f32, false),
        (-1e-40, false),
        (f32::NEG_INFINITY, false),
        (-f32::MIN_POSITIVE, false),
        (-0.0, true),
        (0.0, true),
        (1e-40, true),
        (3e38, true),
    ] {
        let s = poisoned(false, 9, 3, m);
        let f = check(&cam, &params, &s);
        assert_eq!(f.project.invalid, (!valid) as usize, "|Δv| = {m}");
        if valid {
            let at = f.src.iter().position(|&i| i == 3).unwrap();
            assert_eq!(f.dv[at].to_bits(), m.to_bits(), "d is passed through unchanged");
        }
    }
}

proptest! {
    #![proptest_config(config(2048, 0x5eed_2001))]

    /// Random edge values in random columns of random scenes on random cameras.
    #[test]
    fn random_poison_never_breaks_the_invariants(
        cam in camera(),
        params in params(true),
        (specs, prev) in particles(0..=33, true),
        extra in proptest::collection::vec((0usize..10, 0usize..33, prop::sample::select(EDGE_F32)), 0..8),
    ) {
        let mut scene = Scene::build(&cam, &params, &specs, prev, false);
        for (c, k, v) in extra {
            if k < scene.len() {
                scene.column_mut(c)[k] = v;
            }
        }
        check(&cam.camera, &params, &scene);
    }
}

// ---------------------------------------------------------------------------------------------
// Parameters and cameras.

#[test]
fn zero_negative_and_non_finite_radii_are_typed_errors_before_any_work() {
    let cam = dambreak_camera(64, 36, 2.0);
    let scene = seventeen(true);
    let (layout, mut block) = block_for(&cam, scene.len());
    let mut ws = Workspace::from_bytes(layout, &mut block).unwrap();
    let good = with_radius(0.05, true);
    let (p0, s0) = ws.project_and_splat(&cam, &good, &scene.view()).unwrap();
    let before = snapshot(&ws, p0, s0);
    assert!(before.splat.node_writes > 0);
    for r in [0.0f32, -0.0, -1.0, f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        let bad = with_radius(r, true);
        let expect = |e: Error| matches!(e, Error::InvalidParam { name: "particle_radius", .. });
        let e = ws.project_and_splat(&cam, &bad, &scene.view()).unwrap_err();
        assert!(expect(e), "r = {r}: {e:?}");
        assert!(e.to_string().contains("particle_radius"), "{e}");
        let mut out = vec![
            RefProjected { xp: 0.0f32, yp: 0.0, zp: 0.0, rp: 0.0, dv: 0.0, src: 0 };
            scene.len()
        ];
        assert!(expect(
            froth_core::reference::project::<f32>(&cam, &bad, &scene.view(), &mut out).unwrap_err()
        ));
        assert!(expect(
            froth_core::reference::project::<f64>(
                &cam,
                &bad,
                &scene.view(),
                &mut vec![
                    RefProjected { xp: 0.0f64, yp: 0.0, zp: 0.0, rp: 0.0, dv: 0.0, src: 0 };
                    scene.len()
                ]
            )
            .unwrap_err()
        ));
        // Nothing was touched: the previous frame's maps and projection are still there.
        let after = snapshot(&ws, p0, s0);
        assert_eq!(bits(&after.maps.depth), bits(&before.maps.depth));
        assert_eq!(after.tiles, before.tiles);
        assert_eq!(after.src, before.src);
    }
    // A denormal radius is valid; its footprint underflows: every particle degenerate.
    let f = check(&cam, &with_radius(1e-40, true), &scene);
    assert_eq!(f.project.degenerate, 17, "{:?}", f.project);
    // An enormous one: rp² overflows, degenerate too.
    let f = check(&cam, &with_radius(1e30, false), &scene);
    assert_eq!(f.project.degenerate, 17, "{:?}", f.project);
}

/// Orthographic, 179°, 1e-3 rad, straight-down and rolled cameras with random edge scenes.
fn special_camera() -> impl Strategy<Value = TestCamera> {
    let lens = prop_oneof![
        Just(Lens::Perspective { fov_y: 179f32.to_radians() }),
        Just(Lens::Perspective { fov_y: 1e-3 }),
        (0.5f32..20.0).prop_map(|half_height| Lens::Orthographic { half_height }),
    ];
    (camera_spec(), lens, any::<bool>()).prop_filter_map("valid", |(spec, lens, down)| {
        CameraSpec { lens, straight_down: down, ..spec }.build().ok()
    })
}

proptest! {
    #![proptest_config(config(1024, 0x5eed_2002))]

    #[test]
    fn orthographic_and_extreme_field_of_view_cameras(
        cam in special_camera(),
        params in params(true),
        (specs, prev) in particles(0..=25, true),
    ) {
        let scene = Scene::build(&cam, &params, &specs, prev, false);
        check(&cam.camera, &params, &scene);
    }
}

#[test]
fn a_179_degree_camera_still_splats_what_is_in_front() {
    let cam = Camera::look_at_perspective(
        Vec3::ZERO,
        Vec3::new(0.0, 0.0, -1.0),
        Vec3::Y,
        179f32.to_radians(),
        0.01,
        100.0,
        128,
        72,
        2.0,
    )
    .unwrap();
    let params = with_radius(0.5, true);
    let mut s = Scene::default();
    // On the axis, and far off-axis (tan 89.5° ≈ 115: x = 100·z is still inside).
    s.push([0.0, 0.0, -1.0], [1.0; 3], [0.0; 3], 0.5);
    s.push([60.0, 0.0, -1.0], [2.0; 3], [0.0; 3], 0.5);
    s.push([0.0, 0.0, 1.0], [3.0; 3], [0.0; 3], 0.5);
    let f = check(&cam, &params, &s);
    assert_eq!((f.project.kept, f.project.behind), (2, 1), "{:?}", f.project);
    assert!(f.splat.node_writes > 0);
}

#[test]
fn a_one_pixel_screen_works() {
    let params = with_radius(1.0, true);
    for (w, h, spacing) in
        [(1u32, 1u32, 1.0f32), (1, 1, 0.5), (2, 1, 1.0), (1, 3, 1.0), (9, 1, 1.0)]
    {
        let spec = CameraSpec {
            lens: Lens::PixelOrtho,
            eye: [0.0; 3],
            dir: [0.0, 0.0, -1.0],
            straight_down: false,
            roll: 0.0,
            target_dist: 1.0,
            near: 1.0,
            far: 100.0,
            width: w,
            height: h,
            spacing,
        };
        let cam = spec.build().unwrap().camera;
        let g = cam.grid();
        assert_eq!(
            (g.nx, g.ny),
            ((w as f32 / spacing) as usize + 1, (h as f32 / spacing) as usize + 1)
        );
        let mut s = Scene::default();
        let (wf, hf) = (w as f32, h as f32);
        for x in [-3.0, 0.0, 0.5 * wf, wf, wf + 3.0] {
            for y in [-3.0, 0.0, 0.5 * hf, hf, hf + 3.0] {
                s.push([x, y, -10.0 - x], [x, y, 1.0], [0.0; 3], 0.5);
            }
        }
        let f = check(&cam, &params, &s);
        assert_eq!((f.project.kept, f.project.outside), (9, 16), "{w}×{h}: {:?}", f.project);
        assert_eq!(f.splat.tiles_occupied, 1);
    }
    // The perspective variant: 1×1 px, h = 1.
    let cam = Camera::look_at_perspective(
        Vec3::new(0.0, 0.0, 3.0),
        Vec3::ZERO,
        Vec3::Y,
        1.0,
        0.1,
        10.0,
        1,
        1,
        1.0,
    )
    .unwrap();
    // rp = r·W·½·cot(½)/3 ≈ 0.92 px > √2/2: the centred particle covers all four corners.
    let f = check(&cam, &with_radius(3.0, true), &one([0.0, 0.0, 0.0]));
    assert_eq!((f.project.kept, f.splat.node_writes), (1, 4), "rp = {:?}", f.rp);
}

#[test]
fn grids_too_large_and_bad_screens_are_typed_errors() {
    let v = Mat4::IDENTITY;
    let p = Mat4::orthographic_rh_gl(-1.0, 1.0, -1.0, 1.0, 0.1, 10.0);
    assert_eq!(
        Camera::new(v, p, 20_000, 20_000, 1.0).unwrap_err(),
        Error::GridTooLarge { nodes: 20_001 * 20_001 }
    );
    let e = Camera::new(v, p, 20_000, 20_000, 1.0).unwrap_err().to_string();
    assert!(e.contains("400040001") && e.contains("spacing"), "{e}");
    // A tiny spacing: W/h overflows any integer; still GridTooLarge, never an overflow panic.
    for h in [1e-9f32, 1e-20, 1e-45] {
        assert!(matches!(Camera::new(v, p, 8, 8, h), Err(Error::GridTooLarge { .. })), "h = {h}");
    }
    // A row of more than 2²⁴ nodes (node indices would not be exact in f32) within the node
    // budget: rejected, naming the dimension.
    let wide = (1u32 << 24) + 64;
    assert!(matches!(
        Camera::new(v, p, wide, 1, 1.0),
        Err(Error::InvalidParam { name: "width", .. })
    ));
    assert!(matches!(
        Camera::new(v, p, 1, wide, 1.0),
        Err(Error::InvalidParam { name: "height", .. })
    ));
    let ok = Camera::new(v, p, (1 << 24) - 1, 1, 1.0).unwrap();
    assert_eq!(ok.grid().nx, 1 << 24);
    // Spacing larger than the screen, zero, NaN, ∞; zero sizes.
    for h in [2.0f32, 0.0, -1.0, f32::NAN, f32::INFINITY] {
        assert!(
            matches!(Camera::new(v, p, 1, 1, h), Err(Error::InvalidParam { name: "spacing", .. })),
            "h = {h}"
        );
    }
    assert!(matches!(Camera::new(v, p, 0, 1, 1.0), Err(Error::InvalidParam { name: "width", .. })));
    assert!(matches!(
        Camera::new(v, p, 1, 0, 1.0),
        Err(Error::InvalidParam { name: "height", .. })
    ));
}

#[test]
fn degenerate_matrices_are_typed_errors() {
    let singular = |view: Mat4, proj: Mat4| {
        matches!(Camera::new(view, proj, 16, 16, 1.0), Err(Error::SingularCamera { .. }))
    };
    let proj = Mat4::perspective_rh_gl(1.0, 1.0, 0.1, 10.0);
    assert!(singular(Mat4::ZERO, proj));
    assert!(singular(Mat4::IDENTITY, Mat4::from_cols(Vec4::X, Vec4::Y, Vec4::ZERO, Vec4::W)));
    assert!(singular(Mat4::IDENTITY, Mat4::from_diagonal(Vec4::new(1.0, f32::INFINITY, 1.0, 1.0))));
    // Up vector parallel to the viewing direction: look_at gives NaN.
    assert!(singular(Mat4::look_at_rh(Vec3::ZERO, Vec3::new(0.0, -1.0, 0.0), Vec3::Y), proj));
    // Zero field of view, near = far, eye = target.
    assert!(singular(Mat4::IDENTITY, Mat4::perspective_rh_gl(0.0, 1.0, 0.1, 10.0)));
    assert!(singular(Mat4::IDENTITY, Mat4::perspective_rh_gl(1.0, 1.0, 1.0, 1.0)));
    assert!(singular(Mat4::look_at_rh(Vec3::ONE, Vec3::ONE, Vec3::Y), proj));
    // Looking straight down with a non-parallel up vector is fine.
    let down = Mat4::look_at_rh(Vec3::new(0.0, 5.0, 0.0), Vec3::ZERO, Vec3::Z);
    let cam = Camera::new(down, proj, 32, 32, 1.0).unwrap();
    let f = check(&cam, &with_radius(0.2, true), &one([0.0, 0.0, 0.0]));
    assert_eq!(f.project.kept, 1);
}

// ---------------------------------------------------------------------------------------------
// Workspace carving and capacities.

#[test]
fn exactly_layout_bytes_works_at_every_alignment() {
    let cam = dambreak_camera(70, 40, 2.0);
    let scene = seventeen(true);
    let params = with_radius(0.05, true);
    let expected = run_fast(&cam, &params, &scene);
    for capacity in [17usize, 40] {
        let layout = Layout::new(cam.grid(), Capacities::water_only(capacity));
        let need = layout.bytes();
        let mut big = vec![0xA5u8; need + 64];
        for offset in 0..64 {
            big.fill(0xA5); // garbage: the carving must initialise the maps
            let mut ws = Workspace::from_bytes(layout, &mut big[offset..offset + need])
                .unwrap_or_else(|e| panic!("offset {offset}: {e}"));
            assert!(ws.maps().depth.iter().all(|z| *z == f32::INFINITY));
            assert!(ws.maps().tiles.iter().all(|w| *w == 0));
            let (p, s) = ws.project_and_splat(&cam, &params, &scene.view()).unwrap();
            let f = snapshot(&ws, p, s);
            assert_eq!(bits(&f.maps.depth), bits(&expected.maps.depth), "offset {offset}");
            assert_eq!(f.tiles, expected.tiles, "offset {offset}");
        }
    }
}

#[test]
fn buffers_well_short_of_the_layout_are_rejected_at_every_alignment() {
    let cam = dambreak_camera(70, 40, 2.0);
    let layout = Layout::new(cam.grid(), Capacities::water_only(17));
    let need = layout.bytes();
    let mut big = vec![0u8; need + 64];
    for offset in 0..64 {
        // Short by more than the alignment slack of any start address.
        for len in [0, 1, 63, 64, need / 2, need - 129] {
            let e = Workspace::from_bytes(layout, &mut big[offset..offset + len]).unwrap_err();
            assert!(
                matches!(e, Error::BufferTooSmall { needed, got, .. } if needed == need && got == len),
                "offset {offset}, {len} bytes: {e:?}"
            );
        }
    }
    // Typed memory too.
    let mut words = vec![0u64; need / 8 - 17];
    assert!(matches!(Workspace::from_pod(layout, &mut words), Err(Error::BufferTooSmall { .. })));
}

/// `layout.bytes()` is "the bytes a block must have", and `BufferTooSmall` reports it as
/// `needed`; a block one byte shorter must therefore be rejected whatever its address. Today
/// `Workspace::from_bytes` carves region by region and accepts blocks up to the alignment
/// slack (≥ 64 bytes) shorter when their start is aligned, so whether a given length works
/// depends on where the allocator put it. Ignored until from_bytes checks
/// `bytes.len() >= layout.bytes()` up front (workspace.rs).
#[test]
fn one_byte_short_of_layout_bytes_is_rejected_at_every_alignment() {
    let cam = dambreak_camera(70, 40, 2.0);
    let layout = Layout::new(cam.grid(), Capacities::water_only(17));
    let need = layout.bytes();
    let mut big = vec![0u8; need + 64];
    for offset in 0..64 {
        let e = Workspace::from_bytes(layout, &mut big[offset..offset + need - 1]).err();
        assert!(
            matches!(e, Some(Error::BufferTooSmall { needed, got, .. }) if needed == need && got == need - 1),
            "offset {offset}: {e:?}"
        );
    }
}

#[test]
fn too_many_particles_and_mismatched_inputs_are_typed_errors() {
    let cam = dambreak_camera(64, 36, 2.0);
    let params = with_radius(0.05, true);
    let scene = seventeen(true);
    let (layout, mut block) = block_for(&cam, 16);
    let mut ws = Workspace::from_bytes(layout, &mut block).unwrap();
    assert_eq!(
        ws.project_and_splat(&cam, &params, &scene.view()).unwrap_err(),
        Error::TooManyParticles { count: 17, capacity: 16 }
    );
    // The stage functions check their output capacity too.
    let mut cols = [vec![0.0f32; 16], vec![0.0; 16], vec![0.0; 16], vec![0.0; 16], vec![0.0; 16]];
    let mut src = vec![0u32; 16];
    let [xp, yp, zp, rp, dv] = &mut cols;
    let mut out = ProjectedMut { xp, yp, zp, rp, dv, src: &mut src };
    assert_eq!(
        froth_core::project::project(&cam, &params, &scene.view(), &mut out).unwrap_err(),
        Error::TooManyParticles { count: 17, capacity: 16 }
    );
    let mut short =
        vec![RefProjected { xp: 0.0f32, yp: 0.0, zp: 0.0, rp: 0.0, dv: 0.0, src: 0 }; 16];
    assert!(matches!(
        froth_core::reference::project::<f32>(&cam, &params, &scene.view(), &mut short),
        Err(Error::TooManyParticles { count: 17, capacity: 16 })
    ));
    // Another camera grid.
    let other = dambreak_camera(66, 36, 2.0);
    assert!(matches!(
        ws.project_and_splat(&other, &params, &one([0.0; 3]).view()),
        Err(Error::WorkspaceMismatch { .. })
    ));
    // Columns of different lengths, through the public fields (bypassing WaterView::new).
    let (layout, mut block) = block_for(&cam, 17);
    let mut ws = Workspace::from_bytes(layout, &mut block).unwrap();
    let s = &scene;
    let water = WaterView {
        x: &s.x,
        y: &s.y,
        z: &s.z[..16],
        vx: &s.vx,
        vy: &s.vy,
        vz: &s.vz,
        accel: AccelSource::Magnitude(&s.mag),
    };
    assert_eq!(
        ws.project_and_splat(&cam, &params, &water).unwrap_err(),
        Error::LengthMismatch { column: "z", expected: 17, got: 16 }
    );
    let water = WaterView {
        accel: AccelSource::PrevVelocity { vx: &s.pvx, vy: &s.pvy[..3], vz: &s.pvz },
        ..water
    };
    let water = WaterView { z: &s.z, ..water };
    assert!(matches!(
        ws.project_and_splat(&cam, &params, &water),
        Err(Error::LengthMismatch { column: "prev_vy", .. })
    ));
}

// ---------------------------------------------------------------------------------------------
// Long runs.

/// Sixty frames of changing scenes and radii through one workspace: every frame equals the
/// same frame in a fresh workspace, and the stats of all frames add up.
#[test]
fn a_long_run_in_one_workspace_matches_fresh_frames() {
    let cam = dambreak_camera(120, 68, 2.0);
    let (layout, mut block) = block_for(&cam, 300);
    let mut ws = Workspace::from_bytes(layout, &mut block).unwrap();
    let mut total = ProjectStats::default();
    let mut seed = 0x1234_5678u32;
    let mut next = || {
        seed ^= seed << 13;
        seed ^= seed >> 17;
        seed ^= seed << 5;
        seed as f32 / u32::MAX as f32
    };
    for frame in 0..60 {
        let n = (frame * 37) % 300;
        let params = with_radius(0.01 + 0.1 * next(), frame % 2 == 0);
        let mut s = Scene { prev: frame % 3 != 0, ..Scene::default() };
        for _ in 0..n {
            let p = [4.0 * next() - 2.0, 2.0 * next(), 6.0 * next() - 3.0];
            s.push(p, [next(), next(), next()], [next(), next(), next()], next());
        }
        let (p, sp) = ws.project_and_splat(&cam, &params, &s.view()).unwrap();
        total = total.merge(p);
        let f = snapshot(&ws, p, sp);
        let fresh = run_fast(&cam, &params, &s);
        assert_eq!(bits(&f.maps.depth), bits(&fresh.maps.depth), "frame {frame}");
        assert_eq!(bits(&f.maps.accel), bits(&fresh.maps.accel), "frame {frame}");
        assert_eq!(f.tiles, fresh.tiles, "frame {frame}");
    }
    assert_eq!(total.input, total.kept + total.culled());
    assert!(total.kept > 1000 && total.culled() > 100, "{total:?}");
}

// ---------------------------------------------------------------------------------------------
// Whole frames through `Pipeline::step` (issue 8 item 3): every stage on, the invariants of
// `froth_core::invariants` checked after every frame.

/// A blob of `n` water particles around `centre` (half-width `size`), with velocities of
/// magnitude ~`speed` whose change since the previous frame is ~`speed`: foam is born.
struct Blob {
    cols: [Vec<f32>; 9],
}

impl Blob {
    fn new(n: usize, centre: Vec3, size: f32, speed: f32) -> Self {
        let mut seed = 0x9e37_79b9u32;
        let mut next = move || {
            seed ^= seed << 13;
            seed ^= seed >> 17;
            seed ^= seed << 5;
            seed as f32 / u32::MAX as f32 - 0.5
        };
        let mut cols: [Vec<f32>; 9] = Default::default();
        for _ in 0..n {
            let v: [f32; 9] = core::array::from_fn(|k| match k {
                0..3 => centre[k] + 2.0 * size * next(),
                3..6 => speed * next(),
                _ => -speed * next(),
            });
            cols.iter_mut().zip(v).for_each(|(c, v)| c.push(v));
        }
        Self { cols }
    }

    fn view(&self) -> WaterView<'_> {
        let c = &self.cols;
        let accel = AccelSource::PrevVelocity { vx: &c[6], vy: &c[7], vz: &c[8] };
        WaterView::new([&c[0], &c[1], &c[2]], [&c[3], &c[4], &c[5]], accel).unwrap()
    }
}

/// Runs `frames` frames of `water` through a fresh workspace with every stage on, checking the
/// invariants after each; returns the stats. Panics with the violation's frame and index.
fn run_pipeline(
    camera: &Camera,
    params: Params,
    water: &WaterView,
    dt: f32,
    frames: usize,
) -> froth_core::Result<Vec<FrameStats>> {
    let caps = Capacities { water: water.len(), triangles: 4096, foam: 4096 };
    let layout = Layout::new(camera.grid(), caps).for_sampler(params.water_sampler);
    let mut block = vec![0u64; layout.bytes().div_ceil(8)];
    let mut ws = Workspace::from_pod(layout, &mut block).unwrap();
    let mut pipe = Pipeline::new(*camera, params)?;
    let mut out = Vec::with_capacity(frames);
    for _ in 0..frames {
        let st = pipe.step(&mut ws, water, dt)?;
        if let Err(v) = check_frame(&mut ws, &st) {
            panic!("{v}");
        }
        if let Some(prev) = out.last() {
            assert_eq!(st.foam_before, FrameStats::foam_after(prev));
        }
        out.push(st);
    }
    Ok(out)
}

fn look_at(eye: Vec3, target: Vec3, up: Vec3, fov: f32, near: f32, far: f32) -> Camera {
    Camera::look_at_perspective(eye, target, up, fov, near, far, 96, 64, 2.0).unwrap()
}

fn foam_params() -> Params {
    Params { lifetime_min: 0.05, lifetime_max: 0.2, ..Params::for_radius(0.05) }
}

#[test]
fn adversarial_cameras_run_whole_frames_and_keep_the_invariants() {
    let blob = Blob::new(400, Vec3::ZERO, 0.3, 1.0);
    let ortho = Camera::new(
        Mat4::look_at_rh(Vec3::new(0.0, 0.0, 5.0), Vec3::ZERO, Vec3::Y),
        Mat4::orthographic_rh_gl(-1.0, 1.0, -0.7, 0.7, 0.1, 20.0),
        96,
        64,
        2.0,
    )
    .unwrap();
    let z5 = Vec3::new(0.0, 0.0, 5.0);
    let cameras = [
        ("near 1e-6", look_at(z5, Vec3::ZERO, Vec3::Y, 0.8, 1e-6, 20.0)),
        ("far 1e9", look_at(z5, Vec3::ZERO, Vec3::Y, 0.8, 0.1, 1e9)),
        ("near 1e-6, far 1e9", look_at(z5, Vec3::ZERO, Vec3::Y, 0.8, 1e-6, 1e9)),
        // 1e-4 rad sees 5e-4 m at 5 m: the blob fills the screen with huge footprints.
        ("fov 1e-4", look_at(z5, Vec3::ZERO, Vec3::Y, 1e-4, 0.1, 20.0)),
        ("fov 179°", look_at(z5, Vec3::ZERO, Vec3::Y, 179f32.to_radians(), 0.1, 20.0)),
        ("orthographic", ortho),
        ("rolled 45°", look_at(z5, Vec3::ZERO, Vec3::new(1.0, 1.0, 0.0), 0.8, 0.1, 20.0)),
        ("straight down", look_at(Vec3::new(0.0, 5.0, 0.0), Vec3::ZERO, Vec3::Z, 0.8, 0.1, 20.0)),
    ];
    for (name, cam) in cameras {
        let stats = run_pipeline(&cam, foam_params(), &blob.view(), 1.0 / 60.0, 4).unwrap();
        let kept = stats[0].project.kept;
        assert!(kept > 0, "{name}: the blob is in view");
        assert!(stats.iter().any(|s| s.emitted() > 0), "{name}: foam is born: {:?}", stats[0]);
    }
    // Looking straight down with up = Y has no view matrix: a typed error, not a NaN camera.
    let down = Camera::look_at_perspective(
        Vec3::new(0.0, 5.0, 0.0),
        Vec3::ZERO,
        Vec3::Y,
        0.8,
        0.1,
        20.0,
        96,
        64,
        2.0,
    );
    assert!(matches!(down, Err(Error::SingularCamera { .. })), "{down:?}");
}

#[test]
fn magnitudes_from_1e_minus_30_to_1e30_are_typed_errors_or_keep_the_invariants() {
    let mut ran = 0;
    for e in (-30..=30).step_by(5) {
        let s = 10f32.powi(e);
        // The whole world scaled (scene, camera and radius) ...
        let blob = Blob::new(200, Vec3::ZERO, 0.3 * s, s);
        let cam = Camera::look_at_perspective(
            Vec3::new(0.0, 0.0, 5.0 * s),
            Vec3::ZERO,
            Vec3::Y,
            0.8,
            0.1 * s,
            20.0 * s,
            96,
            64,
            2.0,
        );
        let params = Params { depth_jump: f32::MAX, ..Params::for_radius(0.05 * s) };
        if let Ok(cam) = cam {
            match run_pipeline(&cam, params, &blob.view(), 1.0 / 60.0, 3) {
                Ok(_) => ran += 1,
                Err(err) => assert!(matches!(err, Error::InvalidParam { .. }), "1e{e}: {err}"),
            }
        }
        // ... and only the water speeds scaled, under a fixed camera: advection overflows.
        let fast = Blob::new(200, Vec3::ZERO, 0.3, s);
        let cam = look_at(Vec3::new(0.0, 0.0, 5.0), Vec3::ZERO, Vec3::Y, 0.8, 0.1, 20.0);
        let stats = run_pipeline(&cam, foam_params(), &fast.view(), 1.0 / 60.0, 3).unwrap();
        let p = stats[0].project;
        // |Δv|² overflows f32 past ~1e19: those particles are counted as invalid.
        assert_eq!(p.kept + p.invalid, 200, "speed 1e{e}: every particle is on screen: {p:?}");
        assert!(e > 15 || p.kept == 200, "speed 1e{e}: {p:?}");
    }
    // h_k = 0.2·s must lie in the neighbour grid's [1e-6, 1e12]: s = 1e-5 … 1e10 run, the
    // rest are rejected by `Pipeline::new` with a typed error.
    assert_eq!(ran, 4, "scales that run");
}

#[test]
fn denormals_in_every_column_keep_the_invariants() {
    let cam = look_at(Vec3::new(0.0, 0.0, 5.0), Vec3::ZERO, Vec3::Y, 0.8, 0.1, 20.0);
    let tiny = f32::MIN_POSITIVE / 8.0;
    assert!(tiny > 0.0 && !tiny.is_normal());
    for c in 0..9 {
        let mut blob = Blob::new(200, Vec3::ZERO, 0.3, 1.0);
        for (i, v) in blob.cols[c].iter_mut().enumerate() {
            *v = if i % 2 == 0 { tiny } else { -tiny };
        }
        let stats = run_pipeline(&cam, foam_params(), &blob.view(), 1.0 / 60.0, 3).unwrap();
        assert_eq!(stats[0].project.invalid, 0, "column {c}: denormals are valid numbers");
    }
    // Denormal magnitudes, radius and time step: valid, nothing foams.
    let mut blob = Blob::new(200, Vec3::ZERO, 0.3, tiny);
    blob.cols[6..].iter_mut().for_each(|c| c.fill(0.0));
    let params = Params::for_radius(tiny);
    match run_pipeline(&cam, params, &blob.view(), tiny, 3) {
        Ok(stats) => assert!(stats.iter().all(|s| s.emitted() == 0)),
        Err(err) => assert!(matches!(err, Error::InvalidParam { .. }), "{err}"),
    }
}

#[test]
fn nan_and_infinity_in_each_water_column_are_counted_and_never_reach_the_foam() {
    let cam = look_at(Vec3::new(0.0, 0.0, 5.0), Vec3::ZERO, Vec3::Y, 0.8, 0.1, 20.0);
    for c in 0..9 {
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            let mut blob = Blob::new(300, Vec3::ZERO, 0.3, 1.0);
            let poisoned = blob.cols[c].iter_mut().step_by(3).map(|v| *v = bad).count();
            let stats = run_pipeline(&cam, foam_params(), &blob.view(), 1.0 / 60.0, 3).unwrap();
            let p = stats[0].project;
            assert_eq!(p.invalid, poisoned, "column {c} = {bad}: {p:?}");
            assert_eq!(p.kept, 300 - poisoned, "column {c} = {bad}: {p:?}");
            assert!(stats.iter().any(|s| s.emitted() > 0), "column {c} = {bad}: the rest foams");
        }
    }
}

#[test]
fn zero_and_huge_radii_and_extreme_time_steps() {
    let cam = look_at(Vec3::new(0.0, 0.0, 5.0), Vec3::ZERO, Vec3::Y, 0.8, 0.1, 20.0);
    let blob = Blob::new(300, Vec3::ZERO, 0.3, 1.0);
    let err = run_pipeline(&cam, Params::for_radius(0.0), &blob.view(), 0.01, 1).unwrap_err();
    assert!(matches!(err, Error::InvalidParam { name: "particle_radius", .. }), "{err}");
    // A footprint larger than the screen, and one the size of the world.
    for r in [10.0, 1e30] {
        let params = Params { depth_jump: f32::MAX, ..Params::for_radius(r) };
        match run_pipeline(&cam, params, &blob.view(), 1.0 / 60.0, 3) {
            Ok(stats) => assert_eq!(stats[0].project.input, 300),
            Err(err) => assert!(matches!(err, Error::InvalidParam { .. }), "r = {r}: {err}"),
        }
    }
    for dt in [0.0, 1e-9, 10.0] {
        let stats = run_pipeline(&cam, foam_params(), &blob.view(), dt, 4).unwrap();
        let advected = stats.iter().filter_map(|s| s.advect).collect::<Vec<_>>();
        assert!(!advected.is_empty(), "dt = {dt}: foam was advected");
        assert!(advected.iter().all(|a| a.dt_clamped == (dt > foam_params().max_dt)), "dt = {dt}");
        if dt == 0.0 {
            assert!(stats.iter().all(|s| s.died() == 0), "nothing ages in zero time");
        }
        if dt == 10.0 {
            assert!(stats.iter().any(|s| s.died() > 0), "lifetimes under 10 s end");
        }
    }
}

/// `n` particles on the node at the screen centre, at distinct depths within 1 mm along the
/// ray (one neighbour cell), and `coincident` more at exactly one point with one velocity.
fn pile(n: usize, coincident: usize) -> Blob {
    let mut blob = Blob::new(n, Vec3::ZERO, 0.0, 1.0);
    for (i, z) in blob.cols[2].iter_mut().enumerate() {
        *z = -1e-3 * i as f32 / n as f32;
    }
    let one = Blob::new(1, Vec3::new(0.1, 0.1, 0.0), 0.0, 1.0);
    for (c, col) in blob.cols.iter_mut().enumerate() {
        col.extend(std::iter::repeat_n(one.cols[c][0], coincident));
    }
    blob
}

fn piles_keep_the_invariants(n: usize) {
    let cam = look_at(Vec3::new(0.0, 0.0, 5.0), Vec3::ZERO, Vec3::Y, 0.8, 0.1, 20.0);
    for sampler in [WaterSampler::Grid, WaterSampler::Particles] {
        for (on_node, coincident) in [(n, 0), (0, n), (n / 2, n / 2)] {
            let blob = pile(on_node, coincident);
            let params = Params { water_sampler: sampler, ..foam_params() };
            let stats = run_pipeline(&cam, params, &blob.view(), 1.0 / 60.0, 2).unwrap();
            let (p, s) = (stats[0].project, stats[0].splat);
            assert_eq!(p.kept, n, "{on_node} on one node, {coincident} coincident: {p:?}");
            assert!(s.node_writes <= s.node_hits && s.tiles_occupied <= 2, "{s:?}");
            let sampled = stats[1].samples.expect("foam samples the water");
            assert!(stats[0].emitted() > 0, "{:?}", stats[0]);
            if sampler == WaterSampler::Grid {
                // The pile's mass lands on a few nodes; every foam particle reads 8.
                assert!(stats[1].water_grid.is_some_and(|g| g.inserted == n), "{:?}", stats[1]);
                assert!(sampled.empty < sampled.queries, "{sampled:?}");
                continue;
            }
            // Foam is born in the pile and samples the one neighbour cell that holds all of it.
            assert!(stats[1].grid.is_some() && sampled.candidates >= n, "{sampled:?}");
            // |ω_j| at every particle of the pile would cost n²: the confinement is off instead.
            assert!(stats[1].vorticity_too_dense && stats[1].water_vorticity.is_none());
        }
    }
}

#[test]
fn a_million_particles_on_one_node_or_coincident() {
    piles_keep_the_invariants(1_000_000);
}

/// The 10⁷ (about 0.9 GB): behind `FROTH_SOAK=1`.
#[test]
fn ten_million_particles_on_one_node_or_coincident_under_froth_soak() {
    if std::env::var_os("FROTH_SOAK").is_some_and(|v| v == "1") {
        piles_keep_the_invariants(10_000_000);
    }
}

/// Found by the `pipeline` fuzz target: `Params::validate` asked only h_k = ζ·r > 0 (and
/// V > 0), while the neighbour grid of the first frame with foam asks h_k ∈ [1e-6, 1e12] and
/// κ finite (`NeighborParams::validate`), so a radius of 1e-26 passed `Pipeline::new` and the
/// frame failed half-way, after the sources wrote foam. `Pipeline::new` now runs the grid's
/// check too.
#[test]
fn params_the_neighbour_grid_rejects_are_rejected_by_pipeline_new() {
    let cam = look_at(Vec3::new(0.0, 0.0, 5.0), Vec3::ZERO, Vec3::Y, 0.8, 0.1, 20.0);
    let d = Params::for_radius(0.05);
    for p in [Params { particle_radius: 1e-26, ..d }, Params { kernel_support: 1e14, ..d }] {
        let h = p.kernel_support * p.particle_radius;
        assert!(matches!(Pipeline::new(cam, p), Err(Error::InvalidParam { .. })), "h_k = {h}");
    }
}
