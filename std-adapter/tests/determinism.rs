//! The threaded project+splat gives bit-identical maps and projected columns to the
//! single-threaded core, for 1, 2 and 8 threads, across frames that reuse the workspace.

use froth::{OwnedWorkspace, ProjectSplat, WaterFrame};
use froth_core::{Camera, Capacities, Params};
use glam::Vec3;

/// Deterministic pseudo-random scene: a slab of water in front of the camera, a few particles
/// behind it, off screen and non-finite, and clusters at equal depth to exercise ties.
fn scene(n: usize, frame: u64) -> WaterFrame {
    let mut s = 0x9e37_79b9_7f4a_7c15u64 ^ frame.wrapping_mul(0x2545_f491_4f6c_dd1d);
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 40) as f32 / (1u64 << 24) as f32
    };
    let mut w = WaterFrame::default();
    w.resize(n);
    for i in 0..n {
        let (a, b, c) = (next(), next(), next());
        w.x[i] = -2.5 + 5.0 * a;
        w.y[i] = 0.2 * b + 0.1 * (3.0 * w.x[i]).sin();
        w.z[i] = -1.5 + 3.0 * c;
        if i % 97 == 0 {
            // Ties: same position as the previous particle.
            w.x[i] = w.x[i.saturating_sub(1)];
            w.y[i] = w.y[i.saturating_sub(1)];
            w.z[i] = w.z[i.saturating_sub(1)];
        }
        if i % 1013 == 5 {
            w.z[i] = 9.0;
        }
        if i % 2003 == 7 {
            w.y[i] = f32::NAN;
        }
        w.vx[i] = next() - 0.5;
        w.vy[i] = next() - 0.5;
        w.vz[i] = next() - 0.5;
        w.prev_vx[i] = w.vx[i] * 0.99;
        w.prev_vy[i] = w.vy[i];
        w.prev_vz[i] = w.vz[i] + 1e-4 * next();
        w.id[i] = i as u32;
    }
    w
}

fn camera() -> Camera {
    Camera::look_at_perspective(
        Vec3::new(0.0, 1.5, 5.0),
        Vec3::new(0.0, 0.0, 0.0),
        Vec3::Y,
        50f32.to_radians(),
        0.1,
        20.0,
        640,
        360,
        2.0,
    )
    .unwrap()
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn maps_are_bit_identical_for_every_thread_count() {
    let cam = camera();
    let params = Params::for_radius(0.02);
    let n = 150_000;
    let frames: Vec<WaterFrame> = (0..3).map(|f| scene(n, f)).collect();
    let caps = Capacities::water_only(n);

    let mut reference = OwnedWorkspace::for_camera(&cam, caps).unwrap();
    let mut expected = Vec::new();
    for f in &frames {
        let mut ws = reference.workspace();
        let stats = ws.project_and_splat(&cam, &params, &f.view().unwrap()).unwrap();
        let m = ws.maps();
        let p = ws.projected();
        expected.push((
            stats,
            [bits(m.depth), bits(m.accel), bits(m.vel_x), bits(m.vel_y), bits(m.vel_z)],
            m.tiles.to_vec(),
            (bits(p.xp), bits(p.yp), bits(p.zp), bits(p.rp), bits(p.dv), p.src.to_vec()),
        ));
    }
    assert!(expected[0].0.0.kept > n / 2, "the scene must mostly be on screen");
    assert!(expected[0].0.0.culled() > 0, "the scene must exercise culling");

    for threads in [1, 2, 8] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let mut owned = OwnedWorkspace::for_camera(&cam, caps).unwrap();
        let mut driver = ProjectSplat::new();
        for (f, exp) in frames.iter().zip(&expected) {
            let mut ws = owned.workspace();
            let (ps, ss) =
                pool.install(|| driver.run(&mut ws, &cam, &params, &f.view().unwrap())).unwrap();
            assert_eq!(ps, exp.0.0, "{threads} threads: projection counts");
            assert_eq!(ss, exp.0.1, "{threads} threads: splat counts");
            let m = ws.maps();
            let got = [bits(m.depth), bits(m.accel), bits(m.vel_x), bits(m.vel_y), bits(m.vel_z)];
            for (k, (g, e)) in got.iter().zip(&exp.1).enumerate() {
                assert!(g == e, "{threads} threads: map {k} differs");
            }
            assert_eq!(m.tiles, &exp.2[..], "{threads} threads: occupancy");
            let p = ws.projected();
            let got = (bits(p.xp), bits(p.yp), bits(p.zp), bits(p.rp), bits(p.dv), p.src.to_vec());
            assert!(got == exp.3, "{threads} threads: projected columns differ");
        }
    }
}
