//! Soak (issue 8 item 4): the built-in scene through `FoamSim` for 2,000 frames (10⁵ with
//! `FROTH_SOAK=1`): the invariants of `froth_core::invariants` after every frame, the balance
//! carried from frame to frame, the alive count bounded below the pool's capacity, live heap
//! memory constant after warm-up, and foam statistics (count, mean speed, kind fractions)
//! stationary over the second half: the third and fourth quarters' means agree within the
//! tolerances below.
//!
//! A counting global allocator wraps the system one, as in tests/alloc.rs; it needs the
//! allocator interface's `unsafe`. The binary holds a single test, so no other test allocates
//! meanwhile. Steps after warm-up are not allocation-free over long runs: each step enters
//! rayon's pool once, and crossbeam's injector queue allocates a new 1,520-byte block (and
//! frees the old one) every 63 entries, once per 63 frames; and the banded splat's bins grow
//! when a band first holds more particles than ever before. So this test bounds the live bytes (the memory) instead, and
//! prints the allocation count.

use froth::scene::{Scene, SceneConfig};
use froth::{FoamSim, WaterFrame};
use froth_core::invariants::check_frame;
use froth_core::{Capacities, FoamKind, Params};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);
/// Bytes allocated and not yet freed.
static LIVE: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call is forwarded unchanged to the system allocator.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        LIVE.fetch_add(layout.size(), Ordering::Relaxed);
        // SAFETY: the caller's contract is System's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
        // SAFETY: `ptr` came from `alloc` above, i.e. from System.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        LIVE.fetch_add(new_size, Ordering::Relaxed);
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
        // SAFETY: as for `alloc` and `dealloc`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Frames before the memory bound applies.
const WARM_UP: u32 = 50;
/// Most live heap bytes may grow after warm-up (a few injector blocks and bin high-water marks;
/// the workspace alone is several MB, so a leak of one buffer per frame would show).
const MAX_GROWTH: usize = 256 << 10;
/// Relative tolerance on the quarter means of the foam count and mean speed.
const REL_TOL: f64 = 0.05;
/// Absolute tolerance on the quarter means of each kind's fraction of the foam.
const FRACTION_TOL: f64 = 0.02;

/// One frame's foam statistics: alive, mean speed, fraction per kind.
#[derive(Clone, Copy, Debug, Default)]
struct Sample {
    alive: f64,
    speed: f64,
    fraction: [f64; FoamKind::COUNT],
}

impl Sample {
    fn mean(s: &[Sample]) -> Sample {
        let n = s.len() as f64;
        let mut m = Sample::default();
        for x in s {
            m.alive += x.alive / n;
            m.speed += x.speed / n;
            for k in 0..FoamKind::COUNT {
                m.fraction[k] += x.fraction[k] / n;
            }
        }
        m
    }
}

#[test]
fn the_built_in_scene_soaks_with_invariants_constant_memory_and_stationary_foam() {
    let frames: u32 =
        if std::env::var_os("FROTH_SOAK").is_some_and(|v| v == "1") { 100_000 } else { 2_000 };
    let scene = Scene::try_new(SceneConfig { particles: 6_000, ..SceneConfig::default() }).unwrap();
    let camera = scene.default_camera(160, 90, 2.0).unwrap();
    // Short lifetimes (the pool turns over every second, so the run reaches its steady state
    // early and each quarter holds many lifetimes) and a tenth of the default emission γ (the
    // steady state, ~200 born per frame times ~40 frames of life, stays well under the pool).
    let base = Params::for_radius(scene.config().particle_radius());
    let params = Params {
        lifetime_min: 0.3,
        lifetime_max: 1.0,
        weber_weight: 0.1 * base.weber_weight,
        ..base
    };
    let caps = Capacities { water: 6_000, triangles: 8_000, foam: 20_000 };
    let mut sim = FoamSim::new(camera, params, caps, 2).unwrap();
    let mut water = WaterFrame::default();
    let dt = scene.config().frame_dt;
    let (mut samples, mut allocations, mut peak, mut alive_before) = (vec![], 0, 0, 0);
    samples.reserve(frames as usize);
    let (mut live_warm, mut live_peak) = (0, 0);
    for f in 1..=frames {
        scene.frame(f, &mut water);
        let view = water.view().unwrap();
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        let st = sim.step(&view, dt).unwrap();
        let live = LIVE.load(Ordering::Relaxed);
        if f == WARM_UP {
            live_warm = live;
        } else if f > WARM_UP {
            allocations += ALLOCATIONS.load(Ordering::Relaxed) - before;
            live_peak = live_peak.max(live);
        }
        let mut ws = sim.workspace();
        if let Err(v) = check_frame(&mut ws, &st) {
            panic!("{v}");
        }
        assert_eq!(st.foam_before, alive_before, "frame {f}: the pool carried over");
        alive_before = st.foam_after();
        peak = peak.max(alive_before);
        let foam = ws.foam();
        let n = foam.len().max(1) as f64;
        let speed = (0..foam.len())
            .map(|i| {
                let v = [foam.vx[i], foam.vy[i], foam.vz[i]].map(|c| c as f64);
                (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
            })
            .sum::<f64>()
            / n;
        let fraction = st.foam_by_kind.map(|k| k as f64 / n);
        samples.push(Sample { alive: foam.len() as f64, speed, fraction });
    }
    let live_end = LIVE.load(Ordering::Relaxed);
    eprintln!(
        "live heap: {live_warm} B at frame {WARM_UP}, peak {live_peak} B, {live_end} B at the \
         end; {allocations} allocations in the steps after frame {WARM_UP}"
    );
    assert!(live_peak <= live_warm + MAX_GROWTH, "memory grows: {live_warm} -> {live_peak}");
    assert!(peak < caps.foam, "alive stays below the capacity (peak {peak} of {})", caps.foam);
    let q = frames as usize / 4;
    let (q3, q4) = (Sample::mean(&samples[2 * q..3 * q]), Sample::mean(&samples[3 * q..]));
    eprintln!("frames {frames}, peak alive {peak}\nthird quarter  {q3:?}\nfourth quarter {q4:?}");
    assert!(q3.alive > 100.0, "the scene keeps making foam: {q3:?}");
    let close = |a: f64, b: f64| (a - b).abs() <= REL_TOL * a.max(b);
    assert!(close(q3.alive, q4.alive), "alive drifts: {q3:?} vs {q4:?}");
    assert!(close(q3.speed, q4.speed), "mean speed drifts: {q3:?} vs {q4:?}");
    for k in 0..FoamKind::COUNT {
        let d = (q3.fraction[k] - q4.fraction[k]).abs();
        assert!(d <= FRACTION_TOL, "kind {k} fraction drifts by {d}: {q3:?} vs {q4:?}");
    }
    let second_half = &samples[2 * q..];
    let max_half = second_half.iter().map(|s| s.alive).fold(0.0, f64::max);
    let mean_half = Sample::mean(second_half).alive;
    assert!(max_half <= 2.0 * mean_half, "no blow-up: max {max_half} vs mean {mean_half}");
}
