//! The visual cost of the density removal (METHOD §10 step 6): the built-in scene over 100
//! frames with removal on and off, foam-only pictures every 25 frames compared by PSNR.
//!
//! Measured (10,000 water particles, 320×180, h = 2, the grid sampler of the water):
//!
//! - at the defaults (`RandomNewFirst`, METHOD's ρ_max = 4 and λ_ρ = 0.1) removal keeps
//!   97.9 % fewer particles alive over frames 51–100, and the pictures differ by 21.4 dB at
//!   frame 25 falling to 13.0 dB at frame 100 (21.4, 17.7, 14.7, 13.0 dB): the 35 dB
//!   is not met there. Inside the saturated foam the pictures agree; the difference is at the
//!   edges of the foam (fewer overlapping splats), in sparse foam that later drifts away from
//!   the dense regions removal thinned, and in the spreading, which moves the remaining foam
//!   by a ρ that removal changed;
//! - at ρ_max = 128 without spreading (λ_ρ = 0) removal keeps 62.3 % fewer particles alive and
//!   the pictures differ by 39.2 dB at worst (82.5, 49.0, 45.6, 39.2 dB): the target
//!   (≥ 40 % fewer at ≥ 35 dB) is met;
//! - `Random` (METHOD §10 step 4 as written) at the other defaults keeps 92.5 % fewer
//!   particles alive, and its pictures are further from the unthinned ones at every quarter
//!   (20.3, 16.8, 14.3, 12.6 dB).
//!
//! The bounds asserted below are these measurements, so a change that makes the removal
//! lossier fails. `benches/src/bin/thinning.rs` runs this comparison for other ρ_max,
//! spreading steps and screens (README "The cost of thinning").

use froth::picture::{Image, psnr};
use froth::render::{RenderOptions, foam_picture};
use froth::scene::{Scene, SceneConfig};
use froth::{FoamSim, WaterFrame};
use froth_core::{Capacities, DensityRemoval, Params};

const FRAMES: u32 = 100;

/// Removal by `params.density_removal` against off, with `params` otherwise: the fraction of
/// live foam it cuts over frames 51–100, and the PSNR of the foam pictures at frames 25, 50, 75 and 100.
fn removal_cost(scene: &Scene, params: Params) -> (f64, Vec<f64>) {
    let camera = scene.default_camera(320, 180, 2.0).unwrap();
    // Room for all foam without removal, so "off" is never thinned by a full pool.
    let caps = Capacities { water: 10_000, triangles: 1 << 17, foam: 1 << 21 };
    let run = |removal| -> (f64, Vec<Image>) {
        let params = Params { density_removal: removal, ..params };
        let mut sim = FoamSim::new(camera, params, caps, 2).unwrap();
        let mut water = WaterFrame::default();
        let (mut alive_sum, mut dropped) = (0usize, 0usize);
        let mut pictures = vec![];
        for f in 1..=FRAMES {
            scene.frame(f, &mut water);
            let s = sim.step(&water.view().unwrap(), scene.config().frame_dt).unwrap();
            dropped += s.dropped();
            if f > FRAMES / 2 {
                alive_sum += s.foam_after();
            }
            if f % 25 == 0 {
                let ws = sim.workspace();
                let opts = RenderOptions::foam_only();
                pictures
                    .push(foam_picture(&camera, &params, &ws.maps(), &ws.foam(), &opts).unwrap());
            }
        }
        assert_eq!(dropped, 0, "{removal:?}: the pool never fills");
        (alive_sum as f64 / f64::from(FRAMES / 2), pictures)
    };
    let (with, with_pictures) = run(params.density_removal);
    let (without, without_pictures) = run(DensityRemoval::Off);
    let db: Vec<f64> =
        with_pictures.iter().zip(&without_pictures).map(|(a, b)| psnr(a, b).unwrap()).collect();
    println!(
        "{:?}, ρ_max {}, λ_ρ {}: mean live foam over frames 51-100: {with:.0} with removal, \
         {without:.0} without ({:.1} % fewer); foam-picture PSNR at frames 25, 50, 75, 100: \
         {db:.1?} dB",
        params.density_removal,
        params.density_max,
        params.density_spread,
        100.0 * (1.0 - with / without)
    );
    (1.0 - with / without, db)
}

fn scene() -> Scene {
    Scene::try_new(SceneConfig { particles: 10_000, ..SceneConfig::default() }).unwrap()
}

/// `Random`'s PSNR per quarter at the defaults otherwise (the last test): the default rule
/// must stay at least this close to the unthinned pictures.
const RANDOM_DB: [f64; 4] = [20.3, 16.8, 14.3, 12.6];

#[test]
fn density_removal_at_the_defaults_cuts_foam_at_a_stated_visual_cost() {
    let scene = scene();
    let params = Params::for_radius(scene.config().particle_radius());
    assert_eq!(params.density_removal, DensityRemoval::RandomNewFirst);
    let (cut, db) = removal_cost(&scene, params);
    assert!(cut >= 0.97, "removal cuts {:.1} % of the foam", 100.0 * cut);
    assert!(db.iter().zip(RANDOM_DB).all(|(d, r)| *d >= r), "{db:.1?} dB against {RANDOM_DB:?}");
}

#[test]
fn density_removal_without_visible_loss_at_rho_max_128_without_spreading() {
    let scene = scene();
    let base = Params::for_radius(scene.config().particle_radius());
    let params = Params { density_max: 128.0, density_spread: 0.0, ..base };
    let (cut, db) = removal_cost(&scene, params);
    assert!(cut >= 0.40, "removal cuts {:.1} % of the foam", 100.0 * cut);
    let worst = db.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(worst >= 35.0, "foam pictures differ by {worst:.1} dB");
}

#[test]
fn random_removal_as_method_writes_it_cuts_less_foam_at_a_stated_visual_cost() {
    let scene = scene();
    let base = Params::for_radius(scene.config().particle_radius());
    let params = Params { density_removal: DensityRemoval::Random, ..base };
    let (cut, db) = removal_cost(&scene, params);
    assert!(cut >= 0.90, "removal cuts {:.1} % of the foam", 100.0 * cut);
    assert!(db[0] >= 20.0, "frame 25: {:.1} dB", db[0]);
    let worst = db.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(worst >= 11.0, "foam pictures differ by {worst:.1} dB");
}
