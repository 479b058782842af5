//! Projection and splat on arbitrary particle columns and cameras: no panic, every particle
//! accounted for, no non-finite value where a particle wrote.
#![no_main]

use froth_core::{AccelSource, Camera, Capacities, Layout, Params, WaterView, Workspace};
use glam::Vec3;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let floats: Vec<f32> = data.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect();
    if floats.len() < 8 {
        return;
    }
    let (cam, cols) = floats.split_at(8);
    let Ok(camera) = Camera::look_at_perspective(
        Vec3::new(cam[0], cam[1], cam[2]),
        Vec3::new(cam[3], cam[4], cam[5]),
        Vec3::Y,
        cam[6],
        0.1,
        cam[7],
        96,
        64,
        2.0,
    ) else {
        return;
    };
    let n = cols.len() / 7;
    let c = |k: usize| &cols[k * n..(k + 1) * n];
    let water = WaterView::new([c(0), c(1), c(2)], [c(3), c(4), c(5)], AccelSource::Magnitude(c(6))).unwrap();
    let layout = Layout::new(camera.grid(), Capacities { water: n });
    let mut block = vec![0u64; layout.bytes().div_ceil(8)];
    let mut ws = Workspace::from_pod(layout, &mut block).unwrap();
    let (p, s) = ws.project_and_splat(&camera, &Params::default(), &water).unwrap();
    assert_eq!(p.input, p.kept + p.culled());
    let maps = ws.maps();
    for (k, z) in maps.depth.iter().enumerate() {
        assert!(!z.is_nan() && *z != f32::NEG_INFINITY);
        if z.is_finite() {
            assert!(maps.accel[k].is_finite() && maps.vel_x[k].is_finite());
        }
    }
    assert!(s.node_writes <= s.node_hits);
});
