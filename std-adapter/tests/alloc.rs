//! After the first frames froth allocates nothing per `FoamSim` step (issue: "no allocation per
//! frame after the first"). The one allocation left is rayon's: each frame enters the thread
//! pool once, and its job injector allocates a block per 63 entries. A counting global
//! allocator wraps the system one; this test binary holds the only `unsafe` of the project,
//! which the allocator interface requires.

use froth::scene::{Scene, SceneConfig};
use froth::{FoamSim, WaterFrame};
use froth_core::{Capacities, Params};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);
static BYTES: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call is forwarded unchanged to the system allocator.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        BYTES.fetch_add(layout.size(), Ordering::Relaxed);
        // SAFETY: the caller's contract is System's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `alloc` above, i.e. from System.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        BYTES.fetch_add(new_size, Ordering::Relaxed);
        // SAFETY: as for `alloc` and `dealloc`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn froth_allocates_nothing_after_warm_up() {
    let scene =
        Scene::try_new(SceneConfig { particles: 20_000, ..SceneConfig::default() }).unwrap();
    let camera = scene.default_camera(320, 180, 2.0).unwrap();
    let params = Params::for_radius(scene.config().particle_radius());
    let caps = Capacities { water: 20_000, triangles: 40_000, foam: 40_000 };
    let mut sim = FoamSim::new(camera, params, caps, 2).unwrap();
    // The scene's frames are written into buffers made before counting starts.
    let mut frames: Vec<WaterFrame> = (1..=12).map(|_| WaterFrame::default()).collect();
    for (f, w) in frames.iter_mut().enumerate() {
        scene.frame(f as u32 + 1, w);
    }
    let dt = scene.config().frame_dt;
    for w in &frames[..4] {
        sim.step(&w.view().unwrap(), dt).unwrap();
    }
    let (before, bytes_before) =
        (ALLOCATIONS.load(Ordering::Relaxed), BYTES.load(Ordering::Relaxed));
    assert!(before > 0, "the counter sees the set-up allocations");
    let steps = 130;
    let mut alive = 0;
    for w in frames[4..].iter().cycle().take(steps) {
        alive = sim.step(&w.view().unwrap(), dt).unwrap().foam_after();
    }
    let during = ALLOCATIONS.load(Ordering::Relaxed) - before;
    let bytes = BYTES.load(Ordering::Relaxed) - bytes_before;
    assert!(alive > 0, "foam is alive, so every stage ran");
    let injector_blocks = steps.div_ceil(63);
    assert!(during <= injector_blocks, "{during} allocations in {steps} frames");
    assert!(bytes <= injector_blocks * 2048, "{bytes} bytes in {steps} frames");
}
