//! Screen-space foam density (METHOD §10, §15 test 8): the fast path against
//! `reference::density::<f32>` (bit-identical) and `::<f64>`; banded splat; removal keeps about
//! ρ_max visible particles and never counts or removes hidden ones; KeepLongest; λ_ρ = 0 and
//! Off leave the pool alone; spreading separates a clump; extreme inputs stay finite.

mod common;

use common::*;
use froth_core::density::{
    DENSITY_F32_COLUMNS, DENSITY_U32_COLUMNS, DensityBuffers, DensityColumns, DensityConsts,
    DensityStats, STATE_HIDDEN, STATE_NEW, band_particles, band_rows_min, bin_bands, density,
    is_counted, project_range, splat_rows,
};
use froth_core::{
    Camera, DensityRemoval, Error, FoamColumns, FoamKind, FoamParticle, FoamPool, Maps, Params,
    ScreenGrid, reference,
};
use glam::{Mat4, Vec3};
use proptest::prelude::*;

/// Owned pool columns and density scratch for one grid.
#[derive(Clone, Debug)]
struct Frame {
    grid: ScreenGrid,
    foam_f: Vec<f32>,
    kind: Vec<u8>,
    id: Vec<u32>,
    len: usize,
    next_id: u32,
    f32s: Vec<f32>,
    u32s: Vec<u32>,
    rho: Vec<f32>,
    cells: Vec<u32>,
    depth: Vec<f32>,
}

impl Frame {
    /// Particles `parts` (non-finite ones are refused by the pool and left out) over an empty
    /// depth map.
    fn new(camera: &Camera, parts: &[FoamParticle]) -> Self {
        let grid = camera.grid();
        let cap = parts.len();
        let mut f = Self {
            grid,
            foam_f: vec![0.0; 8 * cap],
            kind: vec![0; cap],
            id: vec![0; cap],
            len: 0,
            next_id: 0,
            f32s: vec![0.0; DENSITY_F32_COLUMNS * cap],
            u32s: vec![0; DENSITY_U32_COLUMNS * cap],
            rho: vec![0.0; 2 * grid.nodes()],
            cells: vec![0; grid.nodes()],
            depth: vec![f32::INFINITY; grid.nodes()],
        };
        let mut pool = FoamPool::new(
            FoamColumns::carve(&mut f.foam_f, &mut f.kind, &mut f.id).expect("columns"),
        )
        .expect("pool");
        for p in parts {
            pool.push(*p);
        }
        (f.len, f.next_id) = (pool.len(), pool.next_id());
        f
    }

    /// Runs `run` (the fast path or a reference) on the frame and keeps the pool's new state.
    fn run(
        &mut self,
        run: impl FnOnce(&Maps, &mut DensityBuffers, &mut FoamPool) -> froth_core::Result<DensityStats>,
    ) -> DensityStats {
        let cap = self.id.len();
        let maps = Maps {
            grid: self.grid,
            depth: &self.depth,
            accel: &[],
            vel_x: &[],
            vel_y: &[],
            vel_z: &[],
            tiles: &[],
        };
        let mut bufs = DensityBuffers::carve(
            &self.grid,
            cap,
            &mut self.f32s,
            &mut self.u32s,
            &mut self.rho,
            &mut self.cells,
        )
        .expect("buffers sized for the grid");
        let cols = FoamColumns::carve(&mut self.foam_f, &mut self.kind, &mut self.id).unwrap();
        let mut pool = FoamPool::with_state(cols, self.len, self.next_id).expect("valid pool");
        let stats = run(&maps, &mut bufs, &mut pool).expect("valid frame");
        self.len = pool.len();
        stats
    }

    fn fast(&mut self, camera: &Camera, params: &Params, frame: u64, dt: f32) -> DensityStats {
        self.run(|m, b, p| density(camera, params, frame, dt, m, b, p))
    }

    fn reference<R: froth_core::Real>(
        &mut self,
        camera: &Camera,
        params: &Params,
        frame: u64,
        dt: f32,
    ) -> DensityStats {
        self.run(|m, b, p| reference::density::density::<R>(camera, params, frame, dt, m, b, p))
    }

    /// The live particles, by value.
    fn live(&self) -> Vec<FoamParticle> {
        let cap = self.id.len();
        let col = |c: usize| &self.foam_f[c * cap..c * cap + self.len];
        (0..self.len)
            .map(|i| FoamParticle {
                pos: [col(0)[i], col(1)[i], col(2)[i]],
                vel: [col(3)[i], col(4)[i], col(5)[i]],
                life: col(6)[i],
                age: col(7)[i],
                kind: FoamKind::from_u8(self.kind[i]).unwrap(),
                id: self.id[i],
            })
            .collect()
    }

    /// Bit patterns of the live particles.
    fn live_bits(&self) -> Vec<[u32; 10]> {
        self.live()
            .iter()
            .map(|p| {
                let f = [p.pos[0], p.pos[1], p.pos[2], p.vel[0], p.vel[1], p.vel[2], p.life, p.age];
                let mut b = [0u32; 10];
                for (b, v) in b.iter_mut().zip(f) {
                    *b = v.to_bits();
                }
                [b[8], b[9]] = [p.kind as u32, p.id];
                b
            })
            .collect()
    }

    /// The state column of the last run.
    fn state(&self) -> &[u32] {
        &self.u32s[..self.id.len()]
    }
}

/// A camera whose world x, y are pixels (identity view, `orthographic_rh_gl(0, W, 0, H)`),
/// looking down −z; z = −1 is in front.
fn pixel_camera(w: u32, h: u32, spacing: f32) -> Camera {
    let proj = Mat4::orthographic_rh_gl(0.0, w as f32, 0.0, h as f32, 0.1, 20.0);
    Camera::new(Mat4::IDENTITY, proj, w, h, spacing).unwrap()
}

fn foam(pos: [f32; 3], life: f32) -> FoamParticle {
    FoamParticle { pos, vel: [0.5, -0.25, 0.125], life, age: 1.0, kind: FoamKind::Surface, id: 0 }
}

/// Removal, fade and spreading settings, with the edges of each.
fn density_params() -> impl Strategy<Value = Params> {
    let removal = prop_oneof![
        1 => Just(DensityRemoval::Off),
        2 => Just(DensityRemoval::Random),
        2 => Just(DensityRemoval::RandomNewFirst),
        1 => (1u32..5).prop_map(|per_node| DensityRemoval::KeepLongest { per_node }),
    ];
    (
        removal,
        any::<bool>(),
        prop::sample::select(&[0.0f32, 0.1, 1.0, 5.0][..]),
        prop::sample::select(&[0.0f32, 0.5][..]),
        prop::sample::select(&[1.0f32, 2.0, 7.0][..]),
        prop::sample::select(&[0.5f32, 1.0, 2.0, 3.7][..]),
        prop::sample::select(&[1.0f32, 4.0, 0.5][..]),
        any::<u64>(),
    )
        .prop_map(|(density_removal, removal_fade, spread, kv, hidden, radius, max, seed)| {
            Params {
                density_removal,
                removal_fade,
                density_spread: spread,
                density_velocity: kv,
                hidden_ageing: hidden,
                density_radius: radius,
                density_max: max,
                seed,
                ..Params::for_radius(0.05)
            }
        })
}

fn life() -> impl Strategy<Value = f32> {
    prop_oneof![4 => 0.0f32..5.0, 1 => prop::sample::select(&[0.3f32, 0.300_001, 0.0, 1e-30][..])]
}

/// Clumps of 1..24 particles around frustum points (a jitter of 0.5 % of the screen), plus
/// single particles anywhere (edge placements included), over a random camera.
fn scene(max: usize) -> impl Strategy<Value = (TestCamera, Vec<FoamParticle>, u64)> {
    let clump = (-1.1f64..1.1, -1.1f64..1.1, 0.0f64..1.0, 1usize..24, any::<u64>());
    let clumps = prop::collection::vec(clump, 0..4);
    let singles = prop::collection::vec((place(true), life()), 0..max);
    // Age 0 (emitted this frame) often: a removed particle of age 0 is deleted, not faded.
    let age = prop_oneof![1 => Just(0.0f32), 2 => 0.0f32..3.0];
    let ages = prop::collection::vec(age, 96);
    (camera_bounded(4096), clumps, singles, prop::collection::vec(life(), 96), ages, any::<u64>())
        .prop_map(|(cam, clumps, singles, lives, ages, depth_seed)| {
            let params = Params::for_radius(0.05);
            let mut parts = vec![];
            for (u, v, depth, n, seed) in clumps {
                for k in 0..n {
                    let j = |s: u64| {
                        ((seed.wrapping_mul(s + 2 * k as u64 + 1) >> 40) as f64 / 16_777_216.0
                            - 0.5)
                            * 0.01
                    };
                    let place = Place::Frustum { u: u + j(1), v: v + j(7), depth };
                    let p = world_position(&cam, &params, &place);
                    let at = k + parts.len();
                    let age = ages[at % ages.len()];
                    parts.push(FoamParticle { age, ..foam(p, lives[at % lives.len()]) });
                }
            }
            for (place, life) in singles {
                let age = ages[parts.len() % ages.len()];
                parts.push(FoamParticle {
                    age,
                    ..foam(world_position(&cam, &params, &place), life)
                });
            }
            (cam, parts, depth_seed)
        })
}

/// Covers some nodes with depths around the particles' zp (within ±ε_z), so some are hidden.
fn cover(frame: &mut Frame, camera: &Camera, params: &Params, seed: u64) {
    let zs: Vec<f32> = frame
        .live()
        .iter()
        .filter_map(|p| camera.project_point(Vec3::from(p.pos)).map(|s| s.z))
        .collect();
    if zs.is_empty() {
        return;
    }
    let eps = params.surface_tolerance;
    for (n, d) in frame.depth.iter_mut().enumerate() {
        let h = froth_core::rng::bits(seed, n as u64);
        if h & 1 == 1 {
            *d = zs[(h >> 8) as usize % zs.len()]
                + [-2.0 * eps, 0.0, eps, 3.0 * eps][(h >> 4) as usize % 4];
        }
    }
}

proptest! {
    #![proptest_config(config(200, 0xde_0001))]

    #[test]
    fn fast_path_is_bit_identical_to_reference_f32(
        (cam, parts, seed) in scene(17),
        params in density_params(),
        dt in prop::sample::select(&[0.0f32, 1.0 / 60.0, 0.05, 1.0][..]),
        frame_no in 0u64..4,
    ) {
        let cam = &cam.camera;
        let mut a = Frame::new(cam, &parts);
        cover(&mut a, cam, &params, seed);
        let mut b = a.clone();
        let sa = a.fast(cam, &params, frame_no, dt);
        let sb = b.reference::<f32>(cam, &params, frame_no, dt);
        prop_assert_eq!(sa, sb);
        prop_assert_eq!(a.live_bits(), b.live_bits());
        prop_assert_eq!(a.state(), b.state());
        // ρ and, under RandomNewFirst, ρ_new.
        prop_assert_eq!(bits(&a.rho), bits(&b.rho));
        prop_assert!(a.live().iter().all(|p| p.is_finite()));
        let n = parts.iter().filter(|p| p.is_finite()).count();
        prop_assert_eq!(sa.visible + sa.hidden + sa.outside, n);
        prop_assert_eq!(sa.fading + sa.counted, sa.visible);
        prop_assert!(sa.faded + sa.removed <= sa.counted);
        prop_assert_eq!(a.len, n - sa.removed);

        // The f64 reference keeps the pool finite too (its agreement is tested on a
        // well-conditioned scene below: edge placements here sit on rounding ties).
        let mut c = Frame::new(cam, &parts);
        cover(&mut c, cam, &params, seed);
        c.reference::<f64>(cam, &params, frame_no, dt);
        prop_assert!(c.live().iter().all(|p| p.is_finite()));
    }

    #[test]
    fn banded_splat_is_bit_identical_to_one_band(
        (cam, parts, _seed) in scene(64),
        params in density_params(),
        cuts in prop::collection::vec(0usize..64, 0..5),
    ) {
        let cam = &cam.camera;
        let g = cam.grid();
        let mut f = Frame::new(cam, &parts);
        let k = DensityConsts::<f32>::new(cam, &params, 0, 0.01).unwrap();
        let (foam_f, kind, id) = (&mut f.foam_f, &mut f.kind, &mut f.id);
        let pool = FoamPool::with_state(FoamColumns::carve(foam_f, kind, id).unwrap(), f.len, f.next_id).unwrap();
        let maps = Maps { grid: g, depth: &f.depth, accel: &[], vel_x: &[], vel_y: &[], vel_z: &[], tiles: &[] };
        let mut bufs = DensityBuffers::carve(&g, f.len, &mut f.f32s, &mut f.u32s, &mut f.rho, &mut f.cells).unwrap();
        // Project in two chunks, as a threaded driver would.
        let v = pool.view();
        let (mut c0, mut c1) = bufs.cols.prefix(f.len).split_at(f.len / 2);
        let mid = f.len / 2;
        let half = |lo: usize, hi: usize| froth_core::FoamView {
            x: &v.x[lo..hi], y: &v.y[lo..hi], z: &v.z[lo..hi], vx: &v.vx[lo..hi], vy: &v.vy[lo..hi],
            vz: &v.vz[lo..hi], life: &v.life[lo..hi], age: &v.age[lo..hi], kind: &v.kind[lo..hi], id: &v.id[lo..hi],
        };
        let s0 = project_range(&k, &maps, &half(0, mid), &mut c0);
        let s1 = project_range(&k, &maps, &half(mid, f.len), &mut c1);
        prop_assert_eq!(s0.merge(s1).visible + s0.hidden + s1.hidden + s0.outside + s1.outside, f.len);
        let cols = bufs.cols.view();
        let mut whole = vec![f32::NAN; 2 * g.nodes()];
        let (w_all, w_new) = whole.split_at_mut(g.nodes());
        splat_rows(&k, &cols, 0, w_all, w_new, 0..cols.state.len());
        let mut rows: Vec<usize> = cuts.iter().map(|c| c % (g.ny + 1)).collect();
        rows.push(0);
        rows.push(g.ny);
        rows.sort_unstable();
        let mut banded = vec![f32::NAN; 2 * g.nodes()];
        let (b_all, b_new) = banded.split_at_mut(g.nodes());
        for w in rows.windows(2) {
            let r = w[0] * g.nx..w[1] * g.nx;
            splat_rows(&k, &cols, w[0], &mut b_all[r.clone()], &mut b_new[r], 0..cols.state.len());
        }
        let new_first = params.density_removal == DensityRemoval::RandomNewFirst;
        let used = if new_first { 2 * g.nodes() } else { g.nodes() };
        prop_assert_eq!(bits(&whole[..used]), bits(&banded[..used]));
        // Bands of at least band_rows_min rows fed their own and the previous band's bins.
        let per = band_rows_min(&k) + cuts.len() % 3;
        let (mut band_start, mut order) = (vec![0u32; g.ny + 1], vec![0u32; cols.state.len()]);
        let bands = bin_bands(&k, &cols, 0, per, &mut band_start, &mut order).unwrap();
        prop_assert!(bin_bands(&k, &cols, 0, per, &mut band_start[..bands], &mut order).is_err());
        for thin in [0, band_rows_min(&k) - 1] {
            let e = bin_bands(&k, &cols, 0, thin, &mut band_start, &mut order);
            prop_assert!(matches!(e, Err(Error::InvalidParam { name: "band_rows", .. })), "{:?}", e);
        }
        // Every band fed band_particles of the tables, into ρ and ρ_new of the whole grid.
        let splat_bands = |order: &[u32], tables: &[Vec<u32>]| {
            let mut out = vec![f32::NAN; 2 * g.nodes()];
            let (all, new) = out.split_at_mut(g.nodes());
            for b in 0..bands {
                let r = b * per * g.nx..((b + 1) * per).min(g.ny) * g.nx;
                let particles = band_particles(order, tables, b);
                splat_rows(&k, &cols, b * per, &mut all[r.clone()], &mut new[r], particles);
            }
            out
        };
        let binned = splat_bands(&order, &[band_start[..bands + 1].to_vec()]);
        prop_assert_eq!(bits(&whole[..used]), bits(&binned[..used]));
        // Binned in two chunks, each into its part of `order` with its own table, and read
        // chunk by chunk: the same splat.
        let len = cols.state.len();
        let mid = cuts.first().map_or(0, |c| c % (len + 1));
        let chunk = |r: core::ops::Range<usize>| DensityColumns {
            xp: &cols.xp[r.clone()],
            yp: &cols.yp[r.clone()],
            zp: &cols.zp[r.clone()],
            rho_f: &cols.rho_f[r.clone()],
            state: &cols.state[r],
        };
        let mut tables = vec![vec![0u32; bands + 1]; 2];
        let (o0, o1) = order.split_at_mut(mid);
        let (t0, t1) = tables.split_at_mut(1);
        prop_assert_eq!(bin_bands(&k, &chunk(0..mid), 0, per, &mut t0[0], o0), Ok(bands));
        prop_assert_eq!(bin_bands(&k, &chunk(mid..len), mid, per, &mut t1[0], o1), Ok(bands));
        let chunked = splat_bands(&order, &tables);
        prop_assert_eq!(bits(&whole[..used]), bits(&chunked[..used]));
        // A counted particle well inside r_s of its nearest node puts density there.
        let r_s = params.density_radius as f64 * g.spacing as f64;
        for (f, &st) in cols.state.iter().enumerate().filter(|(_, s)| is_counted(**s)) {
            let node = (st & (STATE_NEW - 1)) as usize;
            let (x, y) = node_xy(&g, node);
            let d = (x - cols.xp[f] as f64).hypot(y - cols.yp[f] as f64);
            prop_assert!(d >= 0.9 * r_s || whole[node] > 0.0, "particle {}", f);
            // New foam puts density into ρ_new too, and only new foam does.
            if st & STATE_NEW != 0 {
                prop_assert!(d >= 0.9 * r_s || whole[g.nodes() + node] > 0.0, "particle {}", f);
            }
        }
    }
}

/// N visible particles on one node (ρ_f = N there).
fn spot(n: usize, at: [f32; 2], life: impl Fn(usize) -> f32) -> Vec<FoamParticle> {
    (0..n).map(|k| foam([at[0], at[1], -1.0], life(k))).collect()
}

#[test]
fn random_removal_leaves_about_rho_max_visible() {
    // METHOD §15 test 8. N on one node: ρ_f = N·(1 ± 1e-6), so each survives with probability
    // ρ_max/N independently; the survivors are Binomial(N, ρ_max/N), mean ρ_max and variance
    // ρ_max(1 − ρ_max/N) < ρ_max = 4. The mean over S = 100 seeds has standard deviation below
    // √(4/100) = 0.2, so |mean − ρ_max| < 1 is a 5σ bound.
    let cam = pixel_camera(64, 64, 2.0);
    for n in [8usize, 32, 200] {
        let mut total = 0;
        for seed in 0..100u64 {
            let params = Params { seed, ..Params::for_radius(0.05) };
            let mut f = Frame::new(&cam, &spot(n, [32.0, 32.0], |_| 3.0));
            let s = f.fast(&cam, &params, 5, 0.0);
            assert_eq!((s.counted, s.removed, s.spread), (n, 0, 0));
            assert!((s.max_density - n as f32).abs() < 1e-3 * n as f32, "{s:?}");
            let alive = f.live().iter().filter(|p| p.life > params.fade_out).count();
            assert_eq!(alive + s.faded, n);
            assert_eq!(f.len, n, "fading particles stay in the pool");
            total += alive;
        }
        let mean = total as f64 / 100.0;
        assert!((mean - 4.0).abs() < 1.0, "N = {n}: mean survivors {mean}");
    }
    // Without the fade the removed ones leave the pool, in order.
    let params = Params { removal_fade: false, ..Params::for_radius(0.05) };
    let mut f = Frame::new(&cam, &spot(50, [32.0, 32.0], |_| 3.0));
    let s = f.fast(&cam, &params, 1, 0.0);
    assert_eq!(f.len, 50 - s.removed);
    assert!(s.removed > 30 && s.faded == 0, "{s:?}");
    assert!(f.live().windows(2).all(|w| w[0].id < w[1].id));
}

#[test]
fn random_new_first_keeps_shown_foam_and_fills_up_to_rho_max_with_new() {
    // On one node: S shown particles (age 1) and N new ones (age 0). Below ρ_max the shown
    // ones all stay and the new survive with probability (ρ_max − S)/N each; above it the new
    // all go and the shown survive with probability ρ_max/S. Either way the mean survivors
    // are ρ_max = 4, as with Random: over 100 seeds each count is binomial with variance
    // below 4, so the mean's standard deviation is below 0.2 and |mean − 4| < 1 is 5σ.
    let cam = pixel_camera(64, 64, 2.0);
    for (shown, new) in [(2usize, 30usize), (0, 40), (8, 20), (4, 12)] {
        let mut parts = spot(shown + new, [32.0, 32.0], |_| 3.0);
        for p in &mut parts[..shown] {
            p.age = 1.0;
        }
        for p in &mut parts[shown..] {
            p.age = 0.0;
        }
        let (mut kept_shown, mut kept_new) = (0, 0);
        for seed in 0..100u64 {
            let params = Params {
                seed,
                density_removal: DensityRemoval::RandomNewFirst,
                ..Params::for_radius(0.05)
            };
            let mut f = Frame::new(&cam, &parts);
            let s = f.fast(&cam, &params, 5, 0.0);
            assert_eq!(s.counted, shown + new);
            let live = f.live();
            let alive = |age: f32| live.iter().filter(|p| p.age == age && p.life == 3.0).count();
            let (ks, kn) = (alive(1.0), alive(0.0));
            // Removed new foam is deleted unseen, removed shown foam fades.
            assert_eq!((s.unseen, s.faded), (new - kn, shown - ks), "{s:?}");
            if shown <= 4 {
                assert_eq!(ks, shown, "seed {seed}: shown foam below ρ_max stays");
            } else {
                assert_eq!(kn, 0, "seed {seed}: no room for new foam above ρ_max");
            }
            let mut g = Frame::new(&cam, &parts);
            assert_eq!(g.reference::<f32>(&cam, &params, 5, 0.0), s);
            assert_eq!(g.live_bits(), f.live_bits());
            (kept_shown, kept_new) = (kept_shown + ks, kept_new + kn);
        }
        let mean = (kept_shown + kept_new) as f64 / 100.0;
        assert!((mean - 4.0).abs() < 1.0, "{shown} shown + {new} new: mean survivors {mean}");
    }
}

#[test]
fn removed_foam_no_frame_has_shown_is_deleted_not_faded() {
    // 64 particles on one node, every other one emitted this frame (age 0, alpha 0): of the
    // removed ones, those of age 0 get life 0 (the lifetime stage deletes them), the others
    // fade from T_out. A fade of an age-0 particle would only show it as its fade-in rose.
    let cam = pixel_camera(64, 64, 2.0);
    let params = Params::for_radius(0.05);
    let parts: Vec<_> = spot(64, [32.0, 32.0], |_| 3.0)
        .into_iter()
        .enumerate()
        .map(|(k, p)| FoamParticle { age: (k % 2) as f32, ..p })
        .collect();
    let mut f = Frame::new(&cam, &parts);
    let s = f.fast(&cam, &params, 3, 0.0);
    let live = f.live();
    assert_eq!(live.len(), 64, "the density stage itself deletes nothing");
    let unseen = live.iter().filter(|p| p.life == 0.0).collect::<Vec<_>>();
    let faded = live.iter().filter(|p| p.life == params.fade_out).collect::<Vec<_>>();
    assert!(unseen.iter().all(|p| p.age == 0.0) && faded.iter().all(|p| p.age == 1.0));
    assert_eq!((s.unseen, s.faded), (unseen.len(), faded.len()), "{s:?}");
    // About 60 of 64 are removed, half of each age.
    assert!(s.unseen > 20 && s.faded > 20, "{s:?}");
    let kept = live.iter().filter(|p| p.life == 3.0).count();
    assert_eq!(kept + s.unseen + s.faded, 64);
    let mut g = Frame::new(&cam, &parts);
    assert_eq!(g.reference::<f32>(&cam, &params, 3, 0.0), s);
    assert_eq!(g.live_bits(), f.live_bits());
    // Without the fade both kinds leave the pool at once.
    let mut f = Frame::new(&cam, &parts);
    let s = f.fast(&cam, &Params { removal_fade: false, ..params }, 3, 0.0);
    assert_eq!((s.unseen, s.faded, f.len), (0, 0, 64 - s.removed), "{s:?}");
}

#[test]
fn hidden_particles_are_not_counted_nor_removed_and_the_count_never_grows() {
    let cam = pixel_camera(64, 64, 2.0);
    let params = Params::for_radius(0.05);
    let zp = cam.project_point(Vec3::new(32.0, 32.0, -1.0)).unwrap().z;
    let mut parts = spot(40, [32.0, 32.0], |_| 3.0);
    // 40 more at the same spot, farther away, under a surface between the two depths.
    parts.extend((0..40).map(|_| foam([32.0, 32.0, -5.0], 3.0)));
    let mut f = Frame::new(&cam, &parts);
    let node = 16 * f.grid.nx + 16;
    f.depth[node] = zp + 2.0 * params.surface_tolerance;
    let dt = 0.05;
    let mut before = f.len;
    for frame in 0..6 {
        let s = f.fast(&cam, &params, frame, dt);
        assert!(f.len <= before);
        before = f.len;
        if frame == 0 {
            assert_eq!((s.hidden, s.counted), (40, 40), "{s:?}");
            // Only the visible 40 make ρ: the hidden ones would double it.
            assert!((s.max_density - 40.0).abs() < 0.01, "{s:?}");
        }
        let live = f.live();
        let hidden: Vec<_> = live.iter().filter(|p| p.pos[2] == -5.0).collect();
        assert_eq!(hidden.len(), 40, "hidden foam is never removed");
        // Aged (λ_hidden − 1)·dt per frame, never faded to T_out.
        let expect = 3.0 - (frame + 1) as f32 * (params.hidden_ageing - 1.0) * dt;
        assert!(hidden.iter().all(|p| (p.life - expect).abs() < 1e-5), "{}", hidden[0].life);
        let st = f.state();
        assert_eq!(st.iter().filter(|&&s| s == STATE_HIDDEN).count(), 40);
    }
    let visible = f.live().iter().filter(|p| p.pos[2] == -1.0 && p.life > params.fade_out).count();
    assert!(visible <= 12, "{visible} visible survivors");
}

#[test]
fn keep_longest_keeps_exactly_n_per_node_and_the_longest_lived() {
    let cam = pixel_camera(64, 64, 2.0);
    for per_node in [1u32, 3, 5] {
        let params = Params {
            density_removal: DensityRemoval::KeepLongest { per_node },
            ..Params::for_radius(0.05)
        };
        // Two nodes: 12 particles near (10, 10) (nearest node (5, 5)), lives with ties; 2
        // near (40, 20).
        let lives = [1.0, 4.0, 2.0, 4.0, 0.5, 3.0, 3.0, 2.5, 4.0, 1.5, 0.9, 3.0];
        let mut parts: Vec<_> = lives
            .iter()
            .enumerate()
            .map(|(k, &l)| {
                foam([10.0 + 0.1 * (k % 3) as f32, 10.0 - 0.1 * (k % 2) as f32, -1.0], l)
            })
            .collect();
        parts.push(foam([40.0, 20.0, -1.0], 2.0));
        parts.push(foam([40.3, 20.2, -1.0], 2.0));
        for fade in [true, false] {
            let params = Params { removal_fade: fade, ..params };
            let mut f = Frame::new(&cam, &parts);
            let s = f.fast(&cam, &params, 0, 0.0);
            let kept: Vec<u32> = f
                .live()
                .iter()
                .filter(|p| p.pos[0] < 20.0 && p.life > params.fade_out)
                .map(|p| p.id)
                .collect();
            // By life descending, ties by lower id: 1, 3, 8 (4.0), 5, 6, 11 (3.0), 7 (2.5), ...
            let mut want = [1u32, 3, 8, 5, 6, 11, 7, 2, 9, 0, 10, 4][..per_node as usize].to_vec();
            want.sort_unstable();
            assert_eq!(kept, want, "per_node {per_node}, fade {fade}");
            let removed = 12 - (per_node as usize) + 2usize.saturating_sub(per_node as usize);
            assert_eq!(s.faded + s.removed, removed, "{s:?}");
            assert_eq!(f.len, 14 - s.removed);
            let mut g = Frame::new(&cam, &parts);
            assert_eq!(g.reference::<f32>(&cam, &params, 0, 0.0), s);
            assert_eq!(g.live_bits(), f.live_bits());
        }
    }
}

#[test]
fn zero_spread_and_no_removal_leave_the_pool_bit_identical() {
    let cam = dambreak_camera(160, 90, 2.0);
    let parts: Vec<_> = (0..300)
        .map(|k| {
            let t = k as f32 * 0.37;
            foam(
                [(t * 1.3).sin() * 0.8, 0.9 + (t * 0.7).cos() * 0.3, (t * 2.1).sin() * 0.5],
                0.2 + (k % 7) as f32,
            )
        })
        .collect();
    let params = Params {
        density_spread: 0.0,
        density_removal: DensityRemoval::Off,
        ..Params::for_radius(0.05)
    };
    let mut f = Frame::new(&cam, &parts);
    // Cover the lower half of the screen in front of everything, so some foam is hidden.
    let half = f.grid.nodes() / 2;
    f.depth[..half].fill(-1e3);
    let before = f.live();
    let s = f.fast(&cam, &Params { hidden_ageing: 1.0, ..params }, 0, 0.1);
    assert!(s.hidden > 0 && s.counted > 0, "{s:?}");
    assert_eq!((s.faded, s.removed, s.spread, s.guarded), (0, 0, 0, 0));
    assert_eq!(
        f.live_bits(),
        Frame::new(&cam, &parts).live_bits(),
        "λ_hidden = 1: nothing changes"
    );
    let s2 = f.fast(&cam, &params, 1, 0.1);
    let after = f.live();
    let states = f.state();
    for (k, (a, b)) in before.iter().zip(&after).enumerate() {
        let aged = if states[k] == STATE_HIDDEN { (a.life - 0.1).max(0.0) } else { a.life };
        assert_eq!(FoamParticle { life: aged, ..*a }, *b, "particle {k}");
    }
    assert_eq!(s2.hidden, s.hidden);
}

fn mean_pairwise_screen_distance(cam: &Camera, parts: &[FoamParticle]) -> f64 {
    let s: Vec<Vec3> =
        parts.iter().map(|p| cam.project_point(Vec3::from(p.pos)).unwrap()).collect();
    let mut sum = 0.0;
    let mut n = 0;
    for a in 0..s.len() {
        for b in a + 1..s.len() {
            sum += (s[a].truncate() - s[b].truncate()).length() as f64;
            n += 1;
        }
    }
    sum / n as f64
}

#[test]
fn spreading_moves_a_clump_apart() {
    let cam = dambreak_camera(160, 90, 2.0);
    let parts: Vec<_> = (0..20)
        .map(|k| {
            let a = k as f32 * 2.4;
            foam(
                [0.01 * a.cos() * (k as f32 / 20.0), 0.9 + 0.01 * a.sin() * (k as f32 / 20.0), 0.0],
                3.0,
            )
        })
        .collect();
    for (lambda, kv) in [(0.1f32, 0.0f32), (1.0, 0.5)] {
        let params = Params {
            density_spread: lambda,
            density_velocity: kv,
            density_removal: DensityRemoval::Off,
            ..Params::for_radius(0.05)
        };
        let mut f = Frame::new(&cam, &parts);
        let d0 = mean_pairwise_screen_distance(&cam, &f.live());
        let mut last = d0;
        for frame in 0..5 {
            let s = f.fast(&cam, &params, frame, 1.0 / 60.0);
            assert!(s.spread > 0 && s.guarded == 0, "{s:?}");
            let d = mean_pairwise_screen_distance(&cam, &f.live());
            assert!(d > last, "frame {frame}: {d} ≤ {last}");
            last = d;
        }
        // Moved across the view ray: the depth stays (to rounding).
        for (p, q) in parts.iter().zip(f.live()) {
            let (a, b) = (
                cam.project_point(Vec3::from(p.pos)).unwrap(),
                cam.project_point(Vec3::from(q.pos)).unwrap(),
            );
            assert!((a.z - b.z).abs() < 1e-4 * (1.0 + a.z.abs()));
            let moved = Vec3::from(q.pos) - Vec3::from(p.pos);
            let dv = Vec3::from(q.vel) - Vec3::from(p.vel);
            if kv == 0.0 {
                assert_eq!(q.vel, p.vel);
            } else {
                assert!(dv.length() > 0.0 && moved.length() > 0.0);
            }
        }
        assert!(last > (1.0 + lambda as f64) * d0, "λ = {lambda}: {d0} → {last}");
    }
}

/// Foam the stage deletes is not spread (nothing reads it again); the foam that stays is,
/// faded or not, and the reference agrees bit for bit.
#[test]
fn foam_the_stage_deletes_is_not_spread() {
    let cam = dambreak_camera(160, 90, 2.0);
    // 20 shown particles (age 1) and 40 new ones (age 0) in one clump: the shown foam alone
    // is above ρ_max, so no new one has room and every new one is deleted unseen.
    let parts: Vec<_> = (0..60)
        .map(|k| {
            let (a, r) = (k as f32 * 2.4, 0.01 * (k % 20) as f32 / 20.0);
            let age = if k < 20 { 1.0 } else { 0.0 };
            FoamParticle { age, ..foam([r * a.cos(), 0.9 + r * a.sin(), 0.0], 3.0) }
        })
        .collect();
    let params = Params {
        density_removal: DensityRemoval::RandomNewFirst,
        density_spread: 1.0,
        ..Params::for_radius(0.05)
    };
    let mut f = Frame::new(&cam, &parts);
    let s = f.fast(&cam, &params, 3, 1.0 / 60.0);
    assert_eq!((s.counted, s.unseen), (60, 40), "{s:?}");
    let live = f.live();
    for (p, q) in parts.iter().zip(&live) {
        if p.age == 0.0 {
            assert_eq!((q.life, q.pos, q.vel), (0.0, p.pos, p.vel), "deleted: left as it was");
        }
    }
    let moved = parts.iter().zip(&live).filter(|(p, q)| p.age == 1.0 && p.pos != q.pos).count();
    assert!(moved > 10 && s.spread == moved && s.faded > 0, "{moved} moved: {s:?}");
    let mut g = Frame::new(&cam, &parts);
    assert_eq!(g.reference::<f32>(&cam, &params, 3, 1.0 / 60.0), s);
    assert_eq!(g.live_bits(), f.live_bits());
}

#[test]
fn extreme_inputs_stay_finite() {
    let cam = dambreak_camera(160, 90, 2.0);
    let g = cam.grid();
    let q = |xp: f32, yp: f32| {
        let s = cam.project_point(Vec3::new(0.0, 0.9, 0.0)).unwrap();
        cam.unproject_point(Vec3::new(xp, yp, s.z)).unwrap().to_array()
    };
    let mut parts = vec![];
    for p in [
        [1e30, 0.0, 0.0],
        [-1e30, 1e30, 1e30],
        [f32::MAX, f32::MIN, f32::MAX],
        [0.0, 1.5, 6.0], // behind the camera
        [0.0, 1.5, 5.0], // at the eye
        [0.0, 1.5, 4.95],
    ] {
        parts.push(foam(p, 3.0));
    }
    for (xp, yp) in [
        (0.0, 0.0),
        (g.width, g.height),
        (-1.0, 45.0),
        (g.width + 0.99, 3.0),
        (80.0, g.height + 1.0),
    ] {
        for k in 0..10 {
            let mut p = q(xp + 0.01 * k as f32, yp);
            p[2] += 1e-4 * k as f32;
            parts.push(foam(p, 3.0));
        }
    }
    for params in [
        Params { density_spread: 1e30, density_velocity: 1e30, ..Params::for_radius(0.05) },
        Params {
            density_spread: 5.0,
            density_velocity: 1.0,
            density_radius: 1e15,
            ..Params::for_radius(0.05)
        },
        Params { density_radius: 1e-5, density_max: 1e-30, ..Params::for_radius(0.05) },
        Params {
            density_removal: DensityRemoval::KeepLongest { per_node: 1 },
            removal_fade: false,
            ..Params::for_radius(0.05)
        },
    ] {
        for dt in [0.0f32, 1e-30, 1.0 / 60.0, 1e30] {
            let mut f = Frame::new(&cam, &parts);
            f.depth[3] = -f32::MAX;
            f.depth[g.nodes() - 1] = f32::MAX;
            let s = f.fast(&cam, &params, 3, dt);
            if params.density_velocity == 1e30 && dt > 0.0 {
                assert!(s.guarded > 0, "the guard runs: {s:?}");
            }
            assert!(s.outside >= 5, "{s:?}");
            assert!(s.max_density.is_finite());
            assert!(f.live().iter().all(|p| p.is_finite()), "{params:?} dt {dt}");
            assert!(f.rho.iter().all(|r| r.is_finite() && *r >= 0.0));
            let mut r = Frame::new(&cam, &parts);
            r.depth = f.depth.clone();
            assert_eq!(r.reference::<f32>(&cam, &params, 3, dt), s);
            assert_eq!(r.live_bits(), f.live_bits());
        }
    }
}

#[test]
fn short_buffers_and_bad_settings_are_typed_errors() {
    let cam = pixel_camera(16, 8, 2.0);
    let g = cam.grid();
    let (mut f, mut u, mut rho, mut cells) =
        (vec![0.0; 4 * 3], vec![0; 2 * 3], vec![0.0; 2 * g.nodes()], vec![0; g.nodes()]);
    let short = |r: Result<DensityBuffers, Error>, name: &str| {
        assert!(matches!(r, Err(Error::BufferTooSmall { buffer, .. }) if buffer == name), "{name}");
    };
    short(DensityBuffers::carve(&g, 4, &mut f, &mut u, &mut rho, &mut cells), "density.f32");
    short(DensityBuffers::carve(&g, 3, &mut f, &mut u[..5], &mut rho, &mut cells), "density.u32");
    short(DensityBuffers::carve(&g, 3, &mut f, &mut u, &mut rho[1..], &mut cells), "density.rho");
    short(
        DensityBuffers::carve(&g, 3, &mut f, &mut u, &mut rho, &mut cells[1..]),
        "density.cell_start",
    );
    assert!(DensityBuffers::carve(&g, 3, &mut f, &mut u, &mut rho, &mut cells).is_ok());
    let p = Params::for_radius(0.05);
    let bad = |params: &Params, dt: f32| DensityConsts::<f32>::new(&cam, params, 0, dt).err();
    assert!(matches!(bad(&p, f32::NAN), Some(Error::InvalidParam { name: "dt", .. })));
    assert!(matches!(
        bad(&Params { density_radius: 1e-30, ..p }, 0.1),
        Some(Error::InvalidParam { name: "density_radius·spacing", .. })
    ));
    assert!(matches!(
        bad(&Params { hidden_ageing: 0.5, ..p }, 0.1),
        Some(Error::InvalidParam { .. })
    ));
    // A pool larger than the buffers, and maps of another grid.
    let mut fr = Frame::new(&cam, &spot(3, [4.0, 4.0], |_| 1.0));
    let other = pixel_camera(32, 8, 2.0);
    let (mut f2, mut u2) = (vec![0.0; 4 * 2], vec![0; 2 * 2]);
    let (mut rho2, mut cells2) = (vec![0.0; 2 * g.nodes()], vec![0; g.nodes()]);
    fr.run(|m, b, pool| {
        let e = density(&other, &p, 0, 0.1, m, b, pool);
        assert!(matches!(e, Err(Error::WorkspaceMismatch { .. })), "{e:?}");
        let mut small = DensityBuffers::carve(&g, 2, &mut f2, &mut u2, &mut rho2, &mut cells2)?;
        let e = density(&cam, &p, 0, 0.1, m, &mut small, pool);
        assert!(matches!(e, Err(Error::BufferTooSmall { buffer: "density.f32", .. })), "{e:?}");
        Ok(DensityStats::default())
    });
}

#[test]
fn reference_f64_agrees_on_a_well_conditioned_scene() {
    // Clumps in the middle of the dam-break screen, half of them under a surface 1 m in
    // front: no particle sits near a node edge, the screen border or Z + ε_z by more than
    // f32 rounding, so the states agree exactly and the removal decisions agree but for
    // particles whose u lies within 2⁻²⁰ of 1 − ρ_max/ρ_f (none here, with 400 draws).
    let cam = dambreak_camera(320, 180, 2.0);
    let mut parts = vec![];
    for c in 0..40 {
        let centre = Vec3::new(-0.8 + 0.04 * c as f32, 0.9, (c % 5) as f32 * 0.1);
        for k in 0..10 {
            let a = k as f32 * 2.4;
            parts.push(foam(
                (centre + 0.004 * Vec3::new(a.cos(), 0.0, a.sin())).to_array(),
                2.0 + 0.1 * k as f32,
            ));
        }
    }
    let rules = [
        DensityRemoval::RandomNewFirst,
        DensityRemoval::Random,
        DensityRemoval::KeepLongest { per_node: 2 },
    ];
    for removal in rules {
        let params = Params {
            density_removal: removal,
            density_spread: 1.0,
            density_velocity: 0.5,
            ..Params::for_radius(0.05)
        };
        let mut a = Frame::new(&cam, &parts);
        let zs: Vec<f32> =
            a.live().iter().map(|p| cam.project_point(Vec3::from(p.pos)).unwrap().z).collect();
        let zmin = zs.iter().cloned().fold(f32::INFINITY, f32::min);
        // Cover the right half of the screen with water 1 m nearer than any foam.
        let nx = a.grid.nx;
        for (n, d) in a.depth.iter_mut().enumerate() {
            if n % nx > nx / 2 {
                *d = zmin - 1.0;
            }
        }
        let mut b = a.clone();
        let sa = a.fast(&cam, &params, 2, 1.0 / 60.0);
        let sb = b.reference::<f64>(&cam, &params, 2, 1.0 / 60.0);
        assert!(sa.hidden > 50 && sa.counted > 50, "{sa:?}");
        assert_eq!(
            a.state().iter().map(|s| s & !froth_core::density::STATE_REMOVE).collect::<Vec<_>>(),
            b.state().iter().map(|s| s & !froth_core::density::STATE_REMOVE).collect::<Vec<_>>()
        );
        assert_eq!(
            (sa.visible, sa.hidden, sa.counted, sa.faded),
            (sb.visible, sb.hidden, sb.counted, sb.faded)
        );
        assert_approx_eq!(
            sa.max_density,
            sb.max_density,
            rel = 1.0 / (1u32 << 20) as f64,
            abs = 0.0
        );
        let eye = Vec3::new(0.0, 1.5, 5.0);
        let (mut worst_x, mut worst_v) = (0.0f32, 0.0f32);
        for (p, q) in a.live().iter().zip(b.live()) {
            assert_eq!(p.life, q.life);
            let dist = (Vec3::from(q.pos) - eye).length();
            worst_x = worst_x.max((Vec3::from(p.pos) - Vec3::from(q.pos)).length() / dist);
            worst_v = worst_v.max((Vec3::from(p.vel) - Vec3::from(q.vel)).length() / dist);
        }
        // Back-projection (eq. 7–8) in f32 carries about 2⁻²⁰ of the distance to the camera;
        // the velocity change is k_v/dt = 30 times the displacement.
        let bound = 1.0 / (1u32 << 18) as f32;
        assert!(worst_x < bound && worst_v < 30.0 * bound, "{worst_x:e} {worst_v:e}");
    }
}
