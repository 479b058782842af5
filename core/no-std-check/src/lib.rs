// The check is the `no-std` profile (panic = "abort"); under unwinding profiles (`cargo test`,
// clippy) a no_std staticlib cannot link, so there it is an ordinary std crate.
#![cfg_attr(panic = "abort", no_std)]
#![forbid(unsafe_code)]
//! Links froth-core into a `#![no_std]` staticlib with its own panic handler. If anything in
//! froth-core's dependency tree pulls in std, this fails to build with a duplicate
//! `panic_impl` lang item. Build: `cargo build -p froth-no-std-check --profile no-std`.

use froth_core::{AccelSource, Camera, Capacities, Layout, Params, WaterView, Workspace};
use glam::Vec3;

#[cfg(panic = "abort")]
#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    loop {}
}

/// Projects and splats `n` particles of a static scene into a workspace carved from `block`,
/// returning the nodes written, so every stage is linked in.
pub fn project_and_splat_into(block: &mut [u64], x: &[f32], y: &[f32], z: &[f32]) -> usize {
    let Ok(camera) = Camera::look_at_perspective(
        Vec3::Z * 3.0,
        Vec3::ZERO,
        Vec3::Y,
        0.8,
        0.1,
        10.0,
        64,
        64,
        2.0,
    ) else {
        return 0;
    };
    let layout = Layout::new(camera.grid(), Capacities::water_only(x.len()));
    let (Ok(mut ws), Ok(water)) = (
        Workspace::from_pod(layout, block),
        WaterView::new([x, y, z], [x, y, z], AccelSource::Magnitude(x)),
    ) else {
        return 0;
    };
    ws.project_and_splat(&camera, &Params::default(), &water).map_or(0, |(_, s)| s.node_writes)
}
