//! The whole frame: `Pipeline::step` over a moving scene — determinism under any chunking and
//! order, stage skipping (asserted through `FrameStats`), the foam balance of every frame, and
//! rejected input that leaves the workspace untouched.

mod common;

use common::Reversed;
use froth_core::lifetime::Domain;
use froth_core::{
    AccelSource, Camera, Capacities, DensityRemoval, Error, FoamKind, Frame, FrameStats, Layout,
    Params, Pipeline, Runner, Serial, Stages, WaterSampler, WaterView, Workspace,
};
use glam::Vec3;

/// A travelling wave, its height growing along z, over a 60 × 60 sheet of water four layers
/// deep (or `layers`), with exact velocities from the closed form, so |Δv| comes from the
/// previous frame's velocities.
struct Wave {
    pos: [Vec<f32>; 3],
    vel: [Vec<f32>; 3],
    prev: [Vec<f32>; 3],
    layers: usize,
}

const SPACING: f32 = 0.04;

impl Wave {
    fn new() -> Self {
        Self::deep(4)
    }

    fn deep(layers: usize) -> Self {
        let (pos, vel, prev) = Default::default();
        Self { pos, vel, prev, layers }
    }

    /// Frame `f` at 60 Hz; `amplitude` 0 is still water.
    fn frame(&mut self, f: u32, amplitude: f32) {
        let t = f as f32 / 60.0;
        let (k, w) = (4.0f32, 5.0f32);
        let state = |x0: f32, y0: f32, z0: f32, t: f32| {
            // Calm at one end, fast at the other: all three kinds of foam.
            let a = amplitude * (1.0 + 0.8 * (2.0 * z0).sin()) * (k * y0).exp();
            let ph = k * x0 - w * t + 0.5 * z0;
            let p = [x0 - a * ph.sin(), y0 + a * ph.cos(), z0];
            let v = [a * w * ph.cos(), a * w * ph.sin(), 0.0];
            (p, v)
        };
        for c in self.pos.iter_mut().chain(&mut self.vel).chain(&mut self.prev) {
            c.clear();
        }
        for i in 0..60 {
            for j in 0..60 {
                for l in 0..self.layers {
                    let (x0, z0) = (-1.2 + i as f32 * SPACING, -1.2 + j as f32 * SPACING);
                    let y0 = -(l as f32) * SPACING;
                    let (p, v) = state(x0, y0, z0, t);
                    let (_, v_prev) = state(x0, y0, z0, t - 1.0 / 60.0);
                    for a in 0..3 {
                        self.pos[a].push(p[a]);
                        self.vel[a].push(v[a]);
                        self.prev[a].push(v_prev[a]);
                    }
                }
            }
        }
    }

    fn view(&self) -> WaterView<'_> {
        let [x, y, z] = &self.pos;
        let [vx, vy, vz] = &self.vel;
        let [px, py, pz] = &self.prev;
        WaterView::new(
            [x, y, z],
            [vx, vy, vz],
            AccelSource::PrevVelocity { vx: px, vy: py, vz: pz },
        )
        .unwrap()
    }
}

fn camera() -> Camera {
    Camera::look_at_perspective(
        Vec3::new(0.0, 1.6, 2.6),
        Vec3::new(0.0, 0.0, 0.0),
        Vec3::Y,
        50f32.to_radians(),
        0.1,
        20.0,
        320,
        200,
        2.0,
    )
    .unwrap()
}

fn params() -> Params {
    Params { speed_scale: 0.25, lifetime_min: 0.3, lifetime_max: 0.8, ..Params::for_radius(0.02) }
}

fn block(water: usize) -> (Layout, Vec<u64>) {
    block_for(water, WaterSampler::default())
}

fn block_for(water: usize, sampler: WaterSampler) -> (Layout, Vec<u64>) {
    block_with(water, sampler, 40_000)
}

fn block_with(water: usize, sampler: WaterSampler, triangles: usize) -> (Layout, Vec<u64>) {
    let caps = Capacities { water, triangles, foam: 30_000 };
    let layout = Layout::new(camera().grid(), caps).for_sampler(sampler);
    (layout, vec![0u64; layout.bytes().div_ceil(8)])
}

fn run<R: Runner>(runner: &mut R, frames: u32) -> (Vec<u64>, Vec<FrameStats>) {
    run_with(runner, frames, params())
}

fn run_with<R: Runner>(runner: &mut R, frames: u32, params: Params) -> (Vec<u64>, Vec<FrameStats>) {
    run_triangles(runner, frames, params, 40_000)
}

/// [`run_with`] with a triangle buffer of `triangles`.
fn run_triangles<R: Runner>(
    runner: &mut R,
    frames: u32,
    params: Params,
    triangles: usize,
) -> (Vec<u64>, Vec<FrameStats>) {
    let mut wave = Wave::new();
    wave.frame(0, 0.05);
    let (layout, mut mem) = block_with(wave.pos[0].len(), params.water_sampler, triangles);
    let mut ws = Workspace::from_pod(layout, &mut mem).unwrap();
    let domain = Domain { min: [-3.0; 3], max: [3.0; 3] };
    let mut pipe = Pipeline::new(camera(), params).unwrap().with_domain(domain);
    let (mut hashes, mut stats) = (vec![], vec![]);
    for f in 1..=frames {
        wave.frame(f, 0.05);
        let frame = Frame { water: wave.view(), dt: 1.0 / 60.0, control: None };
        stats.push(pipe.step_with(runner, &mut ws, &frame).unwrap());
        hashes.push(ws.foam().fingerprint());
    }
    (hashes, stats)
}

#[test]
fn any_chunking_and_order_give_bit_identical_foam() {
    let (serial, s_stats) = run(&mut Serial, 40);
    let (reversed, r_stats) = run(&mut Reversed(7), 40);
    assert_eq!(serial, reversed);
    assert_eq!(s_stats, r_stats);
    let peak = s_stats.iter().map(|s| s.foam_after()).max().unwrap();
    assert!(peak > 1000, "the wave makes foam: peak {peak}");
    let kinds = s_stats.iter().fold([0; FoamKind::COUNT], |mut k, s| {
        k.iter_mut().zip(s.foam_by_kind).for_each(|(a, b)| *a += b);
        k
    });
    assert!(kinds.iter().all(|&k| k > 0), "every kind appears: {kinds:?}");
    let faded: usize = s_stats.iter().filter_map(|s| s.density).map(|d| d.faded).sum();
    assert!(faded > 0, "the density stage thins the foam");
    // Foam dies, so the lifetime stage's per-chunk compactions and their join are exercised.
    assert!(s_stats.iter().map(|s| s.died()).sum::<usize>() > 1000, "foam dies");
    // Deleting at once (compaction), the other random rule and keeping the longest-lived per
    // node: the same.
    let rules = [
        DensityRemoval::RandomNewFirst,
        DensityRemoval::Random,
        DensityRemoval::KeepLongest { per_node: 2 },
    ];
    for removal in rules {
        let p = Params { removal_fade: false, density_removal: removal, ..params() };
        let (serial, s_stats) = run_with(&mut Serial, 25, p);
        assert_eq!(run_with(&mut Reversed(7), 25, p), (serial, s_stats.clone()), "{removal:?}");
        assert!(s_stats.iter().map(|s| s.removed()).sum::<usize>() > 0, "{removal:?}");
    }
}

#[test]
fn every_frame_balances_emitted_removed_and_died_against_the_change_in_alive() {
    let (_, stats) = run(&mut Serial, 60);
    assert!(stats.iter().any(|s| s.died() > 0), "lifetimes under 1 s end within 60 frames");
    for s in &stats {
        let expected = s.foam_before + s.emitted() - s.removed() - s.died();
        assert_eq!(s.foam_after(), expected, "frame {}: {s:?}", s.frame);
        assert!(s.ran.contains(Stages::SOURCES) || s.skipped.contains(Stages::SOURCES));
    }
    for pair in stats.windows(2) {
        assert_eq!(pair[1].foam_before, pair[0].foam_after());
        assert_eq!(pair[1].frame, pair[0].frame + 1);
    }
}

#[test]
fn still_water_runs_no_source_neighbour_or_wave_stage() {
    let mut wave = Wave::new();
    wave.frame(1, 0.0);
    let (layout, mut mem) = block(wave.pos[0].len());
    let mut ws = Workspace::from_pod(layout, &mut mem).unwrap();
    let mut pipe = Pipeline::new(camera(), params()).unwrap();
    for _ in 0..3 {
        let s = pipe.step(&mut ws, &wave.view(), 1.0 / 60.0).unwrap();
        assert!(s.project.kept > 0 && s.splat.node_writes > 0, "the water is on screen");
        assert_eq!(s.ran, Stages::NONE, "{s:?}");
        let idle = Stages::SOURCES.with(Stages::CLASSIFY).with(Stages::ADVECT);
        assert!(s.skipped.contains(idle.with(Stages::WAVE_CORRECTION).with(Stages::LIFETIME)));
        assert!(s.sources.is_none() && s.grid.is_none() && s.samples.is_none());
        assert!(s.water_grid.is_none());
        assert_eq!((s.emitted(), s.foam_after()), (0, 0));
    }
    assert!(ws.triangles().is_empty());
}

#[test]
fn wave_forces_are_skipped_when_no_wave_foam_is_alive() {
    let mut wave = Wave::new();
    wave.frame(4, 0.05);
    let (layout, mut mem) = block(wave.pos[0].len());
    let mut ws = Workspace::from_pod(layout, &mut mem).unwrap();
    // Nothing is ever fast enough to be wave foam.
    let slow = Params { wave_speed_high: 1e3, wave_speed_low: 1e3, ..params() };
    let s = Pipeline::new(camera(), slow).unwrap().step(&mut ws, &wave.view(), 0.01).unwrap();
    assert!(s.emitted() > 0 && s.ran.contains(Stages::ADVECT), "{s:?}");
    assert_eq!(s.foam_by_kind[FoamKind::Wave as usize], 0);
    assert!(
        s.skipped.contains(Stages::WAVE_CORRECTION) && !s.ran.contains(Stages::WAVE_CORRECTION)
    );
    assert!(s.curvature.is_none(), "no wave force, no curvature threshold: no curvature map");
}

#[test]
fn a_stage_turned_off_does_not_run() {
    let mut wave = Wave::new();
    let (layout, mut mem) = block(60 * 60 * 4);
    for off in
        [Stages::CLASSIFY, Stages::ADVECT, Stages::DENSITY, Stages::LIFETIME, Stages::SOURCES]
    {
        let mut ws = Workspace::from_pod(layout, &mut mem).unwrap();
        let mut pipe = Pipeline::new(camera(), params()).unwrap();
        // A first frame with every stage on gives foam to work on.
        wave.frame(1, 0.05);
        pipe.step(&mut ws, &wave.view(), 0.01).unwrap();
        let before = ws.foam().fingerprint();
        assert!(!ws.foam().is_empty());
        let mut pipe = pipe.with_stages(Stages::ALL.without(off).without(Stages::SOURCES));
        wave.frame(2, 0.05);
        let s = pipe.step(&mut ws, &wave.view(), 0.01).unwrap();
        assert!(!s.ran.contains(off) && !s.skipped.contains(off), "{off:?}: {s:?}");
        match off {
            Stages::CLASSIFY => assert!(s.classify.is_none() && s.advect.is_some()),
            Stages::ADVECT => assert!(s.advect.is_none() && s.classify.is_some()),
            Stages::DENSITY => assert!(s.density.is_none() && s.lifetime.is_some()),
            Stages::LIFETIME => {
                assert!(s.lifetime.is_none());
                assert!(ws.foam().age.iter().all(|&a| a == 0.01), "nothing aged");
            }
            _ => assert!(s.sources.is_none() && s.emitted() == 0),
        }
        if off == Stages::SOURCES {
            assert_ne!(ws.foam().fingerprint(), before, "the rest still runs");
        }
    }
    // With classification, advection and lifetime all off the foam does not change at all.
    let mut ws = Workspace::from_pod(layout, &mut mem).unwrap();
    let mut pipe = Pipeline::new(camera(), params()).unwrap();
    wave.frame(1, 0.05);
    pipe.step(&mut ws, &wave.view(), 0.01).unwrap();
    let before = ws.foam().fingerprint();
    let mut frozen = pipe.with_stages(Stages::CURVATURE);
    let s = frozen.step(&mut ws, &wave.view(), 0.01).unwrap();
    assert_eq!(ws.foam().fingerprint(), before);
    assert!(s.water_grid.is_none(), "nobody reads the water grid: it is not built");
}

#[test]
fn rejected_input_leaves_the_workspace_untouched() {
    let mut wave = Wave::new();
    wave.frame(3, 0.05);
    let (layout, mut mem) = block(wave.pos[0].len());
    let mut ws = Workspace::from_pod(layout, &mut mem).unwrap();
    let mut pipe = Pipeline::new(camera(), params()).unwrap();
    pipe.step(&mut ws, &wave.view(), 0.01).unwrap();
    let before = ws.foam().fingerprint();
    for dt in [f32::NAN, -0.01, f32::INFINITY] {
        let err = pipe.step(&mut ws, &wave.view(), dt).unwrap_err();
        assert!(matches!(err, Error::InvalidParam { name: "dt", .. }), "{err:?}");
    }
    let other = Camera::look_at_perspective(
        Vec3::new(0.0, 1.6, 2.6),
        Vec3::ZERO,
        Vec3::Y,
        0.8,
        0.1,
        20.0,
        400,
        200,
        2.0,
    )
    .unwrap();
    pipe.set_camera(other);
    assert!(matches!(pipe.step(&mut ws, &wave.view(), 0.01), Err(Error::WorkspaceMismatch { .. })));
    assert_eq!(ws.foam().fingerprint(), before);
    assert_eq!(pipe.frame(), 2, "rejected frames do not count");
    let bad = Params { density_max: -1.0, ..params() };
    assert!(matches!(pipe.set_params(bad), Err(Error::InvalidParam { name: "density_max", .. })));
}

#[test]
fn vorticity_confinement_reaches_the_wave_foam() {
    for sampler in [WaterSampler::Grid, WaterSampler::Particles] {
        let p = Params { water_sampler: sampler, ..params() };
        let (with, stats) = run_with(&mut Serial, 12, p);
        let (without, _) = run_with(&mut Serial, 12, Params { vorticity_confinement: 0.0, ..p });
        assert!(stats.iter().any(|s| s.ran.contains(Stages::WAVE_CORRECTION)));
        assert!(stats.iter().all(|s| !s.vorticity_too_dense), "water at rest spacing is no pile");
        if sampler == WaterSampler::Particles {
            assert!(stats.iter().any(|s| s.water_vorticity.is_some_and(|w| w.queries > 0)));
        }
        let first_wave =
            stats.iter().position(|s| s.foam_by_kind[FoamKind::Wave as usize] > 0).unwrap();
        assert_eq!(
            with[..first_wave],
            without[..first_wave],
            "{sampler:?}: no wave foam, no force"
        );
        assert_ne!(
            with.last(),
            without.last(),
            "{sampler:?}: f_vc = ε_vc·h_k·(N × ω) moves the wave foam"
        );
    }
}

#[test]
fn a_workspace_for_another_sampler_is_refused() {
    let mut wave = Wave::new();
    wave.frame(1, 0.05);
    let (layout, mut mem) = block_for(wave.pos[0].len(), WaterSampler::Particles);
    let mut ws = Workspace::from_pod(layout, &mut mem).unwrap();
    let mut pipe = Pipeline::new(camera(), params()).unwrap();
    let err = pipe.step(&mut ws, &wave.view(), 0.01).unwrap_err();
    assert!(matches!(err, Error::WorkspaceMismatch { .. }), "{err:?}");
    assert_eq!(pipe.frame(), 1, "nothing ran");
    let mut particles =
        Pipeline::new(camera(), Params { water_sampler: WaterSampler::Particles, ..params() })
            .unwrap();
    assert!(particles.step(&mut ws, &wave.view(), 0.01).is_ok());
}

/// The foam of a fixed 40-frame run, as one number, with each water sampler. The fast path
/// uses no fused multiply-add and the core takes its functions from libm, so the default (SSE2)
/// and x86-64-v3 (AVX2) builds give the same bits. With the grid sampler (the default)
/// force-scalar gives them too (its lanes add each node component on its own); with the
/// particle sampler it differs within the neighbour stage's stated bound: f32x8 sums the water
/// neighbours in eight interleaved partial sums, the scalar lane in one. CI runs all three
/// builds. The values were
/// recorded on x86-64; other targets run the test only when asked (`--ignored`), since their
/// SIMD backends need not sum in the same order.
const FOAM_AFTER_40_FRAMES: [(WaterSampler, u64); 2] = [
    (WaterSampler::Grid, 0x313e_730c_a71e_f546),
    (
        WaterSampler::Particles,
        if cfg!(feature = "force-scalar") { 0xf279_dabc_05e1_3717 } else { 0x3095_f64d_66f8_be9b },
    ),
];

#[test]
#[cfg_attr(not(target_arch = "x86_64"), ignore = "golden value recorded on x86-64")]
fn every_build_gives_the_same_foam() {
    for (sampler, golden) in FOAM_AFTER_40_FRAMES {
        let (hashes, _) = run_with(&mut Serial, 40, Params { water_sampler: sampler, ..params() });
        assert_eq!(hashes[39], golden, "{sampler:?}: {:#018x}", hashes[39]);
    }
}

/// Marching squares in row bands (a runner with chunks) store the triangles, ids and counts
/// of one pass over the rows, both where every frame's case-table bound fits in the buffer
/// (the bands write their shares and close them up) and where it does not (the march runs on
/// one thread and thins the overflow).
#[test]
fn banded_marching_squares_equal_one_pass_whatever_the_buffer() {
    let generated = |stats: &[FrameStats]| {
        stats.iter().filter_map(|s| s.sources).map(|s| s.march.generated).collect::<Vec<_>>()
    };
    for triangles in [40_000, 300] {
        let (serial, s_stats) = run_triangles(&mut Serial, 20, params(), triangles);
        let (banded, b_stats) = run_triangles(&mut Reversed(7), 20, params(), triangles);
        assert_eq!(serial, banded, "{triangles} triangles");
        assert_eq!(s_stats, b_stats, "{triangles} triangles");
        let g = generated(&s_stats);
        match triangles {
            // The bound the bands are cut by is at most twice the triangles generated.
            40_000 => assert!(g.iter().all(|&n| 2 * n <= triangles) && g.iter().any(|&n| n > 1000)),
            _ => assert!(s_stats.iter().any(|s| s.sources.is_some_and(|s| s.march.overflowed > 0))),
        }
    }
}

/// Leaving out of the grid sampler's scatter the water far from the foam
/// (`Stages::NEAR_WATER`) changes no bit of the foam: a wave 16 layers deep, where the bottom
/// water is far from the foam, run with it and without.
#[test]
fn leaving_out_the_water_far_from_the_foam_changes_no_bit() {
    let run = |stages: Stages| {
        let mut wave = Wave::deep(16);
        wave.frame(0, 0.05);
        let (layout, mut mem) = block(wave.pos[0].len());
        let mut ws = Workspace::from_pod(layout, &mut mem).unwrap();
        let mut pipe = Pipeline::new(camera(), params()).unwrap().with_stages(stages);
        let (mut hashes, mut stats) = (vec![], vec![]);
        for f in 1..=30 {
            wave.frame(f, 0.05);
            stats.push(pipe.step(&mut ws, &wave.view(), 1.0 / 60.0).unwrap());
            hashes.push(ws.foam().fingerprint());
        }
        (hashes, stats)
    };
    let (near, near_stats) = run(Stages::ALL);
    let (all, all_stats) = run(Stages::ALL.without(Stages::NEAR_WATER));
    assert_eq!(near, all);
    let far = |s: &FrameStats| s.water_grid.map_or(0, |g| g.far);
    let left_out = near_stats.iter().filter(|s| s.ran.contains(Stages::NEAR_WATER) && far(s) > 0);
    assert!(left_out.count() > 20, "{:?}", near_stats.iter().map(far).collect::<Vec<_>>());
    assert!(all_stats.iter().all(|s| far(s) == 0 && !s.ran.contains(Stages::NEAR_WATER)));
    let peak = near_stats.iter().map(|s| s.foam_after()).max().unwrap();
    assert!(peak > 1000, "the wave makes foam: peak {peak}");
}

/// The stack the documentation promises (see [`Pipeline::step`]): both samplers run frames
/// on a thread with a 256 KiB stack. At the time of writing a release build needed 161–192
/// KiB under every build flavour and a debug build less than 160 KiB; an overflow aborts the
/// test binary.
#[test]
fn a_frame_runs_on_a_256_kib_stack() {
    for sampler in [WaterSampler::Grid, WaterSampler::Particles] {
        let run = std::thread::Builder::new()
            .stack_size(256 * 1024)
            .spawn(move || run_with(&mut Serial, 12, Params { water_sampler: sampler, ..params() }))
            .unwrap();
        let (hashes, stats) = run.join().unwrap();
        assert_eq!(hashes.len(), 12);
        assert!(stats.iter().any(|s| s.density.is_some()), "{sampler:?}: the density stage ran");
    }
}
