//! Foam dynamics (METHOD §7–9, §11, §13, §15 test 7): classification, advection and lifetime.
//! Fast paths against `reference::<f32>` (bit-identical, per the stage docs) and `::<f64>`;
//! hysteresis; all strengths zero ⇒ plain advection; exact ballistic spray; diffusion variance;
//! the position correction; long runs with dt from 1e-4 to 10 s; stable compaction.

mod common;

use common::*;
use froth_core::advect::{AdvectInput, SurfaceShape, advect};
use froth_core::classify::{ClassifyInput, classify, speed_percentile};
use froth_core::lifetime::{Domain, age};
use froth_core::{
    AccelSource, Capacities, FoamColumns, FoamKind, FoamParticle, FoamPool, Layout, Params,
    WaterSampler, WaterView, Workspace, reference,
};
use proptest::prelude::*;

/// Owned foam columns.
#[derive(Clone, Debug, Default)]
struct Foam {
    f: Vec<f32>,
    kind: Vec<u8>,
    id: Vec<u32>,
}

impl Foam {
    fn with_capacity(n: usize) -> Self {
        Self { f: vec![0.0; 8 * n], kind: vec![0; n], id: vec![0; n] }
    }
    fn pool(&mut self, len: usize) -> FoamPool<'_> {
        let next = len as u32;
        FoamPool::with_state(
            FoamColumns::carve(&mut self.f, &mut self.kind, &mut self.id).unwrap(),
            len,
            next,
        )
        .unwrap()
    }
    fn bits(&self) -> (Vec<u32>, Vec<u8>, Vec<u32>) {
        (self.f.iter().map(|v| v.to_bits()).collect(), self.kind.clone(), self.id.clone())
    }
}

/// A pool of `parts`, ids 0.. in order.
fn foam_of(parts: &[FoamParticle]) -> Foam {
    let mut f = Foam::with_capacity(parts.len());
    {
        let mut pool = f.pool(0);
        for p in parts {
            pool.push(*p).expect("finite particle");
        }
    }
    f
}

/// A wavy water sheet at y ≈ 0.9 seen by the dam-break camera, splatted, with curvature.
struct Sheet {
    block: Vec<u64>,
    layout: Layout,
    camera: froth_core::Camera,
}

impl Sheet {
    fn new() -> Self {
        let camera = dambreak_camera(160, 90, 2.0);
        let (mut x, mut y, mut z) = (vec![], vec![], vec![]);
        for a in 0..60 {
            for b in 0..40 {
                let (px, pz) = (-1.5 + a as f32 * 0.05, -1.0 + b as f32 * 0.05);
                x.push(px);
                z.push(pz);
                y.push(0.9 + 0.05 * (3.0 * px).sin());
            }
        }
        let n = x.len();
        let v = vec![0.3f32; n];
        let dv = vec![0.02f32; n];
        let water =
            WaterView::new([&x, &y, &z], [&v, &v, &v], AccelSource::Magnitude(&dv)).unwrap();
        let layout = Layout::new(camera.grid(), Capacities { water: n, triangles: 0, foam: 0 });
        let mut block = vec![0u64; layout.bytes().div_ceil(8)];
        {
            let params = Params::for_radius(0.04);
            let mut ws = Workspace::from_pod(layout, &mut block).unwrap();
            ws.project_and_splat(&camera, &params, &water).unwrap();
            ws.sources(&camera, &params, 0, None, true).unwrap();
        }
        Self { block, layout, camera }
    }

    fn ws(&mut self) -> Workspace<'_> {
        Workspace::resume(self.layout, bytemuck::cast_slice_mut(&mut self.block)).unwrap()
    }
}

/// Advection inputs with only the water velocity and the maps.
fn plain_input<'a>(water_vel: [&'a [f32]; 3], maps: froth_core::Maps<'a>) -> AdvectInput<'a> {
    AdvectInput {
        water_vel,
        vorticity: None,
        vorticity_gradient: None,
        angular_velocity: None,
        maps,
        shape: None,
    }
}

fn kind_of(k: u8) -> FoamKind {
    FoamKind::from_u8(k % 3).unwrap()
}

fn particle_strategy() -> impl Strategy<Value = FoamParticle> {
    (
        prop::array::uniform3(-2.0f32..2.0),
        prop::array::uniform3(-3.0f32..3.0),
        0.0f32..5.0,
        0.0f32..3.0,
        0u8..3,
    )
        .prop_map(|(mut pos, vel, life, age, k)| {
            pos[1] = 0.9 + pos[1] * 0.1;
            FoamParticle { pos, vel, life, age, kind: kind_of(k), id: 0 }
        })
}

#[derive(Clone, Debug)]
struct Fields {
    water: [Vec<f32>; 3],
    omega: [Vec<f32>; 3],
    eta: [Vec<f32>; 3],
    spin: [Vec<f32>; 3],
    neighbors: Vec<u32>,
}

fn fields(n: usize) -> impl Strategy<Value = Fields> {
    let col = move |r: f32| prop::collection::vec(-r..r, n);
    (
        [col(3.0), col(3.0), col(3.0)],
        [col(20.0), col(20.0), col(20.0)],
        [col(50.0), col(50.0), col(50.0)],
        [col(5.0), col(5.0), col(5.0)],
        prop::collection::vec(0u32..12, n),
    )
        .prop_map(|(water, omega, eta, spin, neighbors)| Fields {
            water,
            omega,
            eta,
            spin,
            neighbors,
        })
}

fn refs(c: &[Vec<f32>; 3]) -> [&[f32]; 3] {
    [&c[0], &c[1], &c[2]]
}

fn scene_strategy() -> impl Strategy<Value = (Vec<FoamParticle>, Fields, Params, f32)> {
    prop_oneof![0usize..=17, 150usize..200]
        .prop_flat_map(|n| {
            (
                prop::collection::vec(particle_strategy(), n),
                fields(n),
                (
                    prop_oneof![Just(0.0f32), 0.0f32..0.5],
                    prop_oneof![Just(0.0f32), 0.0f32..1.0],
                    prop_oneof![Just(0.0f32), 0.0f32..1.0],
                    prop_oneof![Just(0.0f32), 0.0f32..1.0],
                    prop_oneof![Just(0.0f32), 0.0f32..1e-3],
                    0.05f32..1.0,
                ),
                prop_oneof![
                    Just(0.0f32),
                    Just(1e-4f32),
                    1e-3f32..0.05,
                    Just(0.1f32),
                    Just(10.0f32)
                ],
            )
        })
        .prop_map(|(parts, f, (vc, ck, am, blend, ds, drag), dt)| {
            let params = Params {
                vorticity_confinement: vc,
                curvature_force: ck,
                angular_momentum: am,
                position_blend: blend,
                surface_diffusion: ds,
                wave_drag: drag,
                // The angular term needs the particle sampler's ω_L (METHOD §13).
                water_sampler: WaterSampler::Particles,
                ..Params::for_radius(0.04)
            };
            (parts, f, params, dt)
        })
}

proptest! {
    #![proptest_config(config(160, 0xd1_0001))]

    #[test]
    fn advect_fast_path_is_bit_identical_to_reference_f32((parts, f, params, dt) in scene_strategy()) {
        let mut sheet = Sheet::new();
        let cam = sheet.camera;
        let ws = sheet.ws();
        let shape = SurfaceShape { curvature: ws.curvature(), normal: ws.normals() };
        let input = AdvectInput {
            water_vel: refs(&f.water),
            vorticity: Some(refs(&f.omega)),
            vorticity_gradient: Some(refs(&f.eta)),
            angular_velocity: Some(refs(&f.spin)),
            maps: ws.maps(),
            shape: Some(shape),
        };
        let (mut a, mut b) = (foam_of(&parts), foam_of(&parts));
        let n = parts.len();
        let sa = advect(&cam, &params, 1.0, 9, dt, &input, &mut a.pool(n).live_mut()).unwrap();
        let sb = reference::advect::<f32>(&cam, &params, 1.0, 9, dt, &input, &mut b.pool(n).live_mut()).unwrap();
        prop_assert_eq!(sa, sb);
        prop_assert!(a.bits() == b.bits(), "columns differ");
        prop_assert!(a.f.iter().all(|v| v.is_finite()));

        // Against f64: positions within a relative 2⁻¹⁸ of the frame's displacement scale,
        // except where the f32 and f64 node look-ups may differ (the surface decisions).
        let mut c = foam_of(&parts);
        reference::advect::<f64>(&cam, &params, 1.0, 9, dt, &input, &mut c.pool(n).live_mut()).unwrap();
        if params.position_blend == 0.0 && params.curvature_force == 0.0 && params.surface_diffusion == 0.0 {
            let scale = 1.0 + dt.min(params.max_dt) as f64 * 10.0;
            for k in 0..8 * n {
                let (x, y) = (a.f[k] as f64, c.f[k] as f64);
                prop_assert!((x - y).abs() <= scale * 4e-6 * (1.0 + x.abs()), "column entry {}: {} vs {}", k, x, y);
            }
        }
    }

    #[test]
    fn classify_fast_path_is_identical_to_reference((parts, f, params, _dt) in scene_strategy(), by_foam in any::<bool>()) {
        let params = Params { classify_by_foam_speed: by_foam, ..params };
        let n = parts.len();
        let foam_vel: [Vec<f32>; 3] = core::array::from_fn(|a| parts.iter().map(|p| p.vel[a]).collect());
        let input = ClassifyInput { water_vel: refs(&f.water), neighbors: &f.neighbors, foam_vel: refs(&foam_vel) };
        let mut ka: Vec<u8> = parts.iter().map(|p| p.kind as u8).collect();
        let mut kb = ka.clone();
        let mut kc = ka.clone();
        let sa = classify(&params, 1.3, &input, &mut ka).unwrap();
        let sb = reference::classify::<f32>(&params, 1.3, &input, &mut kb).unwrap();
        reference::classify::<f64>(&params, 1.3, &input, &mut kc).unwrap();
        prop_assert_eq!(sa, sb);
        prop_assert_eq!(&ka, &kb);
        prop_assert_eq!(sa.by_kind.iter().sum::<usize>(), n);
        for i in 0..n {
            let v = if by_foam { parts[i].vel } else { [f.water[0][i], f.water[1][i], f.water[2][i]] };
            let s2 = v.iter().map(|c| (*c as f64) * (*c as f64)).sum::<f64>();
            let (hi2, lo2) = ((1.3f64).powi(2), (0.7f64 * 1.3).powi(2));
            let near = (s2 - hi2).abs() <= hi2 * 1e-6 || (s2 - lo2).abs() <= lo2 * 1e-6;
            prop_assert!(near || ka[i] == kc[i], "particle {}: f32 {} vs f64 {}", i, ka[i], kc[i]);
        }
    }

    #[test]
    fn lifetime_fast_path_is_bit_identical_and_compaction_keeps_columns_in_step(
        (parts, _f, params, dt) in scene_strategy(),
        lo in -3.0f32..0.0,
        hi in 0.0f32..3.0,
    ) {
        let domain = Domain { min: [lo; 3], max: [hi, 3.0, hi] };
        let n = parts.len();
        let (mut a, mut b) = (foam_of(&parts), foam_of(&parts));
        let before = a.pool(n).view().count_by_kind();
        let (sa, sb);
        {
            let mut pa = a.pool(n);
            sa = age(&params, dt, &domain, &mut pa).unwrap();
            let mut pb = b.pool(n);
            sb = reference::age::<f32>(&params, dt, &domain, &mut pb).unwrap();
            prop_assert_eq!(pa.len(), sa.alive);
            prop_assert_eq!(pb.len(), sb.alive);
        }
        prop_assert_eq!(sa, sb);
        prop_assert_eq!(sa.alive + sa.left_domain + sa.died.iter().sum::<usize>(), n);
        prop_assert!(before.iter().sum::<usize>() == n);
        prop_assert!(a.bits() == b.bits());
        // Survivors keep their order, ids and every column in step.
        let pool = a.pool(sa.alive);
        let v = pool.view();
        let d = dt.min(params.max_dt);
        let mut last = None;
        for k in 0..v.len() {
            let id = v.id[k] as usize;
            prop_assert!(last.is_none_or(|l| id > l), "order");
            last = Some(id);
            let p = &parts[id];
            prop_assert_eq!(v.x[k], p.pos[0]);
            prop_assert_eq!(v.vz[k], p.vel[2]);
            prop_assert_eq!(v.kind[k], p.kind as u8);
            prop_assert_eq!(v.age[k], p.age + d);
            let rate = if p.kind == FoamKind::Wave { params.wave_decay * d } else { d };
            prop_assert_eq!(v.life[k], p.life - rate);
            prop_assert!(v.life[k] > 0.0);
        }
    }
}

#[test]
fn hysteresis_never_flips_inside_the_band() {
    // METHOD §15 test 7: a speed oscillating inside [τ_lo, τ_hi] keeps the type.
    let params = Params::default();
    let u = 2.0;
    for start in [FoamKind::Wave, FoamKind::Surface] {
        let mut kind = vec![start as u8; 64];
        for frame in 0..1000 {
            let s = u * (0.7005 + 0.299 * (0.5 + 0.5 * (frame as f32 * 0.37).sin()));
            let water: [Vec<f32>; 3] = [vec![s; 64], vec![0.0; 64], vec![0.0; 64]];
            let zero = [vec![0.0f32; 64], vec![0.0; 64], vec![0.0; 64]];
            let nb = vec![20u32; 64];
            let input =
                ClassifyInput { water_vel: refs(&water), neighbors: &nb, foam_vel: refs(&zero) };
            let stats = classify(&params, u, &input, &mut kind).unwrap();
            assert_eq!(stats.changed, 0, "frame {frame}, speed {s}");
        }
        assert!(kind.iter().all(|&k| k == start as u8));
    }
    // Leaving the band does flip it, and few neighbours make spray.
    let water = [vec![2.01f32, 1.39, 0.5], vec![0.0; 3], vec![0.0; 3]];
    let zero = [vec![0.0f32; 3], vec![0.0; 3], vec![0.0; 3]];
    let mut kind = vec![FoamKind::Surface as u8, FoamKind::Wave as u8, FoamKind::Wave as u8];
    let input =
        ClassifyInput { water_vel: refs(&water), neighbors: &[10, 10, 2], foam_vel: refs(&zero) };
    classify(&params, 2.0, &input, &mut kind).unwrap();
    assert_eq!(kind, [FoamKind::Wave as u8, FoamKind::Surface as u8, FoamKind::Spray as u8]);
}

#[test]
fn percentile_speed_scale_is_half_the_95th_percentile() {
    let n = 10_000;
    let vx: Vec<f32> = (0..n).map(|i| (i as f32 / n as f32) * 4.0).collect();
    let zero = vec![0.0f32; n];
    let p = speed_percentile([&vx, &zero, &zero], 0.95);
    assert!((p - 3.8).abs() < 0.01, "{p}");
    let params = Params { speed_from_percentile: true, ..Params::default() };
    let water =
        WaterView::new([&zero, &zero, &zero], [&vx, &zero, &zero], AccelSource::Magnitude(&zero))
            .unwrap();
    let u = froth_core::classify::speed_scale(&params, &water);
    assert!((u - 1.9).abs() < 0.005, "{u}");
}

#[test]
fn zero_strengths_reduce_wave_foam_to_plain_drag_advection() {
    let mut sheet = Sheet::new();
    let cam = sheet.camera;
    let ws = sheet.ws();
    let params = Params {
        vorticity_confinement: 0.0,
        curvature_force: 0.0,
        angular_momentum: 0.0,
        position_blend: 0.0,
        ..Params::for_radius(0.04)
    };
    let parts: Vec<FoamParticle> = (0..37)
        .map(|i| FoamParticle {
            pos: [-1.0 + 0.05 * i as f32, 0.9, 0.1],
            vel: [0.1 * i as f32, -0.2, 0.3],
            life: 2.0,
            age: 0.0,
            kind: FoamKind::Wave,
            id: 0,
        })
        .collect();
    let water = [vec![1.0f32; 37], vec![0.5; 37], vec![-0.25; 37]];
    let big = [vec![1e3f32; 37], vec![-1e3; 37], vec![7.0; 37]];
    let shape = SurfaceShape { curvature: ws.curvature(), normal: ws.normals() };
    let input = AdvectInput {
        water_vel: refs(&water),
        vorticity: Some(refs(&big)),
        vorticity_gradient: Some(refs(&big)),
        angular_velocity: Some(refs(&big)),
        maps: ws.maps(),
        shape: Some(shape),
    };
    let mut f = foam_of(&parts);
    let dt = 1.0 / 60.0;
    let s = advect(&cam, &params, 1.0, 1, dt, &input, &mut f.pool(37).live_mut()).unwrap();
    assert_eq!((s.corrected, s.clamped, s.non_finite), (0, 0, 0));
    let pool = f.pool(37);
    let v = pool.view();
    for (i, p) in parts.iter().enumerate() {
        let w = [1.0f32, 0.5, -0.25];
        let nv: [f32; 3] = core::array::from_fn(|a| p.vel[a] + 0.8 * (w[a] - p.vel[a]));
        let nx: [f32; 3] = core::array::from_fn(|a| p.pos[a] + dt * nv[a]);
        assert_eq!([v.vx[i], v.vy[i], v.vz[i]], nv, "velocity {i}");
        assert_eq!([v.x[i], v.y[i], v.z[i]], nx, "position {i}");
    }
}

#[test]
fn spray_is_exactly_ballistic_and_surface_foam_follows_the_flow() {
    let mut sheet = Sheet::new();
    let cam = sheet.camera;
    let ws = sheet.ws();
    let params = Params { surface_diffusion: 0.0, buoyancy: 0.0, ..Params::for_radius(0.04) };
    let p0 = FoamParticle {
        pos: [0.0, 2.0, 0.0],
        vel: [1.0, 3.0, 0.0],
        life: 9.0,
        age: 0.0,
        kind: FoamKind::Spray,
        id: 0,
    };
    let s0 = FoamParticle { kind: FoamKind::Surface, pos: [0.3, 0.9, 0.2], ..p0 };
    let water = [vec![0.5f32; 2], vec![0.0; 2], vec![-0.5; 2]];
    let input = plain_input(refs(&water), ws.maps());
    let mut f = foam_of(&[p0, s0]);
    let (dt, frames) = (0.02f32, 50);
    for frame in 0..frames {
        advect(&cam, &params, 1.0, frame, dt, &input, &mut f.pool(2).live_mut()).unwrap();
    }
    let pool = f.pool(2);
    let v = pool.view();
    let t = (dt * frames as f32) as f64;
    let want = [1.0 * t, 2.0 + 3.0 * t - 0.5 * 9.81 * t * t, 0.0];
    for (a, w) in want.iter().enumerate() {
        let got = [v.x[0], v.y[0], v.z[0]][a] as f64;
        assert!((got - w).abs() < 1e-4, "axis {a}: {got} vs {w}");
    }
    assert!((v.vy[0] as f64 - (3.0 - 9.81 * t)).abs() < 1e-4);
    assert!(
        (v.x[1] as f64 - (0.3 + 0.5 * t)).abs() < 1e-5
            && (v.z[1] as f64 - (0.2 - 0.5 * t)).abs() < 1e-5
    );
    assert_eq!([v.vx[1], v.vy[1], v.vz[1]], [0.5, 0.0, -0.5]);
}

#[test]
fn surface_diffusion_has_the_stated_variance() {
    let mut sheet = Sheet::new();
    let cam = sheet.camera;
    let ws = sheet.ws();
    let d_s = 1e-3f32;
    let params = Params { surface_diffusion: d_s, buoyancy: 0.0, ..Params::for_radius(0.04) };
    let n = 20_000;
    let parts: Vec<FoamParticle> = (0..n)
        .map(|_| FoamParticle {
            pos: [0.0, 0.9, 0.0],
            vel: [0.0; 3],
            life: 9.0,
            age: 0.0,
            kind: FoamKind::Surface,
            id: 0,
        })
        .collect();
    let zero = [vec![0.0f32; n], vec![0.0; n], vec![0.0; n]];
    let input = plain_input(refs(&zero), ws.maps());
    let mut f = foam_of(&parts);
    let dt = 0.05f32;
    advect(&cam, &params, 1.0, 3, dt, &input, &mut f.pool(n).live_mut()).unwrap();
    let pool = f.pool(n);
    let v = pool.view();
    let var = v.x.iter().map(|x| (*x as f64).powi(2)).sum::<f64>() / n as f64;
    let want = 2.0 * d_s as f64 * dt as f64;
    // The sample variance of n normals has relative standard error √(2/n) ≈ 1 %; allow 5 %.
    assert!((var / want - 1.0).abs() < 0.05, "{var} vs {want}");
}

#[test]
fn position_correction_pulls_wave_foam_toward_the_visible_surface() {
    let mut sheet = Sheet::new();
    let cam = sheet.camera;
    let ws = sheet.ws();
    let params = Params {
        vorticity_confinement: 0.0,
        curvature_force: 0.0,
        position_blend: 0.5,
        ..Params::for_radius(0.04)
    };
    // Wave foam 0.1 below the sheet (seen through it from the camera), at rest in still water.
    let parts: Vec<FoamParticle> = (0..20)
        .map(|i| FoamParticle {
            pos: [-0.5 + 0.05 * i as f32, 0.8, -0.5],
            vel: [0.0; 3],
            life: 9.0,
            age: 0.0,
            kind: FoamKind::Wave,
            id: 0,
        })
        .collect();
    let zero = [vec![0.0f32; 20], vec![0.0; 20], vec![0.0; 20]];
    let input = plain_input(refs(&zero), ws.maps());
    let depth_gap = |f: &mut Foam| -> f64 {
        let pool = f.pool(20);
        let v = pool.view();
        let m = ws.maps();
        (0..20)
            .map(|k| {
                let s = cam.project_point(glam::Vec3::new(v.x[k], v.y[k], v.z[k])).unwrap();
                let (i, j) = ((s.x / 2.0).round() as usize, (s.y / 2.0).round() as usize);
                (m.depth[j * m.grid.nx + i] - s.z).abs() as f64
            })
            .sum::<f64>()
    };
    let mut f = foam_of(&parts);
    let before = depth_gap(&mut f);
    let s = advect(&cam, &params, 1.0, 1, 0.01, &input, &mut f.pool(20).live_mut()).unwrap();
    assert_eq!(s.corrected, 20);
    let after = depth_gap(&mut f);
    assert!(after < 0.6 * before, "{before} → {after}");
}

#[test]
fn long_runs_stay_finite_bounded_and_within_capacity() {
    let mut sheet = Sheet::new();
    let cam = sheet.camera;
    let ws = sheet.ws();
    let n = 64;
    let shape = SurfaceShape { curvature: ws.curvature(), normal: ws.normals() };
    let water: [Vec<f32>; 3] = core::array::from_fn(|a| {
        (0..n).map(|i| ((i * 7 + a * 3) % 11) as f32 * 0.2 - 1.0).collect()
    });
    let omega: [Vec<f32>; 3] =
        core::array::from_fn(|a| (0..n).map(|i| ((i + a) % 5) as f32 * 40.0 - 80.0).collect());
    let vmax = 1.0f32 * 3f32.sqrt();
    for &dt in &[1e-4f32, 1.0 / 60.0, 0.1, 10.0] {
        let params = Params::for_radius(0.04);
        let parts: Vec<FoamParticle> = (0..n)
            .map(|i| FoamParticle {
                pos: [-1.0 + 0.03 * i as f32, 0.9, 0.0],
                vel: [0.0; 3],
                life: f32::MAX,
                age: 0.0,
                kind: kind_of(i as u8),
                id: 0,
            })
            .collect();
        let mut f = foam_of(&parts);
        let mut len = n;
        let input = AdvectInput {
            water_vel: refs(&water),
            vorticity: Some(refs(&omega)),
            vorticity_gradient: Some(refs(&omega)),
            angular_velocity: Some(refs(&omega)),
            maps: ws.maps(),
            shape: Some(shape),
        };
        let domain = Domain { min: [-50.0; 3], max: [50.0; 3] };
        for frame in 0..10_000u64 {
            let mut pool = f.pool(len);
            let s = advect(&cam, &params, 1.0, frame, dt, &input, &mut pool.live_mut()).unwrap();
            assert_eq!(s.dt_clamped, dt > params.max_dt);
            age(&params, dt, &domain, &mut pool).unwrap();
            len = pool.len();
            let v = pool.view();
            for k in 0..len {
                let speed = (v.vx[k].powi(2) + v.vy[k].powi(2) + v.vz[k].powi(2)).sqrt();
                assert!(v.x[k].is_finite() && v.vx[k].is_finite() && v.life[k] > 0.0);
                if v.kind[k] == FoamKind::Wave as u8 {
                    // |v| ≤ max|v_w| + U/k_d.
                    assert!(
                        speed <= vmax + 1.0 / params.wave_drag + 1e-3,
                        "dt {dt} frame {frame}: {speed}"
                    );
                } else if v.kind[k] == FoamKind::Surface as u8 {
                    assert!(speed <= vmax + params.buoyancy * 9.81 * dt.min(params.max_dt) + 1e-3);
                }
            }
            if len == 0 {
                break;
            }
        }
    }
}

#[test]
fn bad_dt_and_short_columns_are_typed_errors() {
    let mut sheet = Sheet::new();
    let cam = sheet.camera;
    let ws = sheet.ws();
    let zero = [vec![0.0f32; 1], vec![0.0; 1], vec![0.0; 1]];
    let input = plain_input(refs(&zero), ws.maps());
    let p = FoamParticle {
        pos: [0.0; 3],
        vel: [0.0; 3],
        life: 1.0,
        age: 0.0,
        kind: FoamKind::Wave,
        id: 0,
    };
    let mut f = foam_of(&[p, p]);
    let params = Params::default();
    for dt in [f32::NAN, -1.0, f32::INFINITY] {
        assert!(advect(&cam, &params, 1.0, 0, dt, &input, &mut f.pool(1).live_mut()).is_err());
        assert!(age(&params, dt, &Domain::EVERYWHERE, &mut f.pool(1)).is_err());
    }
    assert!(matches!(
        advect(&cam, &params, 1.0, 0, 0.01, &input, &mut f.pool(2).live_mut()),
        Err(froth_core::Error::LengthMismatch { column: "water_vel.x", .. })
    ));
}
