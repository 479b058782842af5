//! `FoamSim` on the built-in scene: the foam is bit-identical for 1, 2 and 8 threads and across
//! runs, and every frame's counts balance.

use froth::scene::{Scene, SceneConfig};
use froth::{FoamSim, WaterFrame};
use froth_core::{Capacities, FrameStats, Params, WaterSampler};

/// Hash of the foam after each of `frames` frames, and the frame stats without their times.
fn run(threads: usize, frames: u32) -> (Vec<u64>, Vec<FrameStats>) {
    run_with(threads, frames, WaterSampler::Particles)
}

fn run_with(threads: usize, frames: u32, sampler: WaterSampler) -> (Vec<u64>, Vec<FrameStats>) {
    let scene =
        Scene::try_new(SceneConfig { particles: 30_000, ..SceneConfig::default() }).unwrap();
    let camera = scene.default_camera(480, 270, 2.0).unwrap();
    let params =
        Params { water_sampler: sampler, ..Params::for_radius(scene.config().particle_radius()) };
    let caps = Capacities { water: 30_000, triangles: 60_000, foam: 60_000 };
    let mut sim = FoamSim::new(camera, params, caps, threads).unwrap();
    let mut water = WaterFrame::default();
    let (mut hashes, mut stats) = (vec![], vec![]);
    for f in 1..=frames {
        scene.frame(f, &mut water);
        let mut s = sim.step(&water.view().unwrap(), scene.config().frame_dt).unwrap();
        s.times_ns = Default::default();
        stats.push(s);
        hashes.push(sim.workspace().foam().fingerprint());
    }
    (hashes, stats)
}

#[test]
fn foam_is_bit_identical_for_every_thread_count_and_run() {
    let (one, one_stats) = run(1, 12);
    assert!(one_stats.last().unwrap().foam_after() > 1000, "the scene makes foam");
    for threads in [2, 8, 2] {
        let (h, s) = run(threads, 12);
        assert_eq!(h, one, "{threads} threads");
        assert_eq!(s, one_stats, "{threads} threads");
    }
}

#[test]
fn grid_sampler_foam_is_bit_identical_for_every_thread_count() {
    let (one, one_stats) = run_with(1, 12, WaterSampler::Grid);
    let last = one_stats.last().unwrap();
    assert!(last.foam_after() > 1000, "the scene makes foam");
    assert!(last.water_grid.is_some() && last.grid.is_none(), "{last:?}");
    for threads in [2, 8] {
        let (h, s) = run_with(threads, 12, WaterSampler::Grid);
        assert_eq!(h, one, "{threads} threads");
        assert_eq!(s, one_stats, "{threads} threads");
    }
}

#[test]
fn every_frame_balances() {
    let (_, stats) = run(2, 12);
    for s in &stats {
        assert_eq!(
            s.foam_after(),
            s.foam_before + s.emitted() - s.removed() - s.died(),
            "frame {}",
            s.frame
        );
    }
}
