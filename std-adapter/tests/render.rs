//! Foam pictures (`froth::render`) on the built-in scene: water-only and empty-pool pictures
//! agree, one particle draws only around its projection and only when it is above the water
//! and faded in, the kinds look different, the picture does not depend on the pool order or
//! the thread count, and PSNR behaves.

use froth::picture::{Image, psnr};
use froth::render::{RenderOptions, Resolution, foam_picture, water_picture};
use froth::scene::{Scene, SceneConfig};
use froth::{FoamSim, WaterFrame};
use froth_core::{Camera, Capacities, FoamKind, FoamView, Maps, Params, ScreenGrid};
use glam::Vec3;
use std::sync::OnceLock;

/// The maps and live foam of a few frames of a small built-in scene, copied out of the
/// workspace.
struct Frame {
    camera: Camera,
    params: Params,
    grid: ScreenGrid,
    depth: Vec<f32>,
    accel: Vec<f32>,
    vel: [Vec<f32>; 3],
    tiles: Vec<u64>,
    foam: Foam,
}

/// Owned foam columns.
#[derive(Clone, Default)]
struct Foam {
    x: Vec<f32>,
    y: Vec<f32>,
    z: Vec<f32>,
    v: Vec<f32>,
    life: Vec<f32>,
    age: Vec<f32>,
    kind: Vec<u8>,
    id: Vec<u32>,
}

impl Foam {
    fn push(&mut self, p: Vec3, life: f32, age: f32, kind: FoamKind) {
        self.x.push(p.x);
        self.y.push(p.y);
        self.z.push(p.z);
        self.v.push(0.0);
        self.life.push(life);
        self.age.push(age);
        self.kind.push(kind as u8);
        self.id.push(self.id.len() as u32);
    }

    fn view(&self) -> FoamView<'_> {
        FoamView {
            x: &self.x,
            y: &self.y,
            z: &self.z,
            vx: &self.v,
            vy: &self.v,
            vz: &self.v,
            life: &self.life,
            age: &self.age,
            kind: &self.kind,
            id: &self.id,
        }
    }

    /// The same particles in reverse order.
    fn reversed(&self) -> Foam {
        let rev = |v: &[f32]| v.iter().rev().copied().collect::<Vec<_>>();
        Foam {
            x: rev(&self.x),
            y: rev(&self.y),
            z: rev(&self.z),
            v: rev(&self.v),
            life: rev(&self.life),
            age: rev(&self.age),
            kind: self.kind.iter().rev().copied().collect(),
            id: self.id.iter().rev().copied().collect(),
        }
    }
}

impl Frame {
    fn maps(&self) -> Maps<'_> {
        Maps {
            grid: self.grid,
            depth: &self.depth,
            accel: &self.accel,
            vel_x: &self.vel[0],
            vel_y: &self.vel[1],
            vel_z: &self.vel[2],
            tiles: &self.tiles,
        }
    }

    fn picture(&self, foam: &Foam, opts: &RenderOptions) -> Image {
        foam_picture(&self.camera, &self.params, &self.maps(), &foam.view(), opts).unwrap()
    }

    fn water(&self, opts: &RenderOptions) -> Image {
        water_picture(&self.camera, &self.params, &self.maps(), opts).unwrap()
    }

    /// A covered node near the middle of the screen, away from silhouettes, and its
    /// screen point (xp, yp, Z).
    fn surface_point(&self) -> Vec3 {
        let g = self.grid;
        let z = &self.depth;
        let flat = |i: usize, j: usize| {
            let c = z[j * g.nx + i];
            c.is_finite()
                && (j - 4..=j + 4).all(|b| {
                    (i - 4..=i + 4).all(|a| (z[b * g.nx + a] - c).abs() < self.params.depth_jump)
                })
        };
        let (i, j) = (0..g.ny / 2 - 5)
            .flat_map(|d| [(g.nx / 2, g.ny / 2 + d), (g.nx / 2, g.ny / 2 - d)])
            .find(|&(i, j)| flat(i, j))
            .expect("water near the middle of the screen");
        Vec3::new(i as f32 * g.spacing, j as f32 * g.spacing, z[j * g.nx + i])
    }

    /// One faded-in particle of `kind` at screen point `s` (xp, yp, zp).
    /// The deepest Z over the 9 × 9 nodes around screen point `s` (a splat of r_s = 2h reaches
    /// only the nearer ones).
    fn deepest_around(&self, s: Vec3) -> f32 {
        let g = self.grid;
        let (i, j) = ((s.x / g.spacing) as usize, (s.y / g.spacing) as usize);
        (j - 4..=j + 4)
            .flat_map(|b| (i - 4..=i + 4).map(move |a| (a, b)))
            .map(|(a, b)| self.depth[b * g.nx + a])
            .fold(f32::MIN, f32::max)
    }

    fn single(&self, s: Vec3, kind: FoamKind) -> Foam {
        let mut f = Foam::default();
        f.push(self.camera.unproject_point(s).unwrap(), 3.0, 1.0, kind);
        f
    }
}

fn frame() -> &'static Frame {
    static FRAME: OnceLock<Frame> = OnceLock::new();
    FRAME.get_or_init(|| {
        let scene =
            Scene::try_new(SceneConfig { particles: 20_000, ..SceneConfig::default() }).unwrap();
        let params = Params::for_radius(scene.config().particle_radius());
        let camera = scene.default_camera(320, 180, 2.0).unwrap();
        let caps = Capacities { water: scene.len(), triangles: 1 << 16, foam: 1 << 17 };
        let mut sim = FoamSim::new(camera, params, caps, 1).unwrap();
        let mut water = WaterFrame::default();
        for k in 1..=12 {
            scene.frame(k, &mut water);
            sim.step(&water.view().unwrap(), scene.config().frame_dt).unwrap();
        }
        let ws = sim.workspace();
        let (m, f) = (ws.maps(), ws.foam());
        let foam = Foam {
            x: f.x.to_vec(),
            y: f.y.to_vec(),
            z: f.z.to_vec(),
            v: f.vx.to_vec(),
            life: f.life.to_vec(),
            age: f.age.to_vec(),
            kind: f.kind.to_vec(),
            id: f.id.to_vec(),
        };
        Frame {
            camera,
            params,
            grid: m.grid,
            depth: m.depth.to_vec(),
            accel: m.accel.to_vec(),
            vel: [m.vel_x.to_vec(), m.vel_y.to_vec(), m.vel_z.to_vec()],
            tiles: m.tiles.to_vec(),
            foam,
        }
    })
}

/// Pixels (x, y from the top) where two pictures differ.
fn changed(a: &Image, b: &Image) -> Vec<(usize, usize)> {
    assert_eq!((a.width, a.height), (b.width, b.height));
    (0..a.width * a.height)
        .filter(|p| a.rgb[3 * p..3 * p + 3] != b.rgb[3 * p..3 * p + 3])
        .map(|p| (p % a.width, p / a.width))
        .collect()
}

fn luma(img: &Image, (x, y): (usize, usize)) -> u32 {
    img.rgb[3 * (y * img.width + x)..][..3].iter().map(|&c| c as u32).sum()
}

#[test]
fn the_scene_has_water_and_every_kind_of_foam() {
    let f = frame();
    let counts = f.foam.view().count_by_kind();
    assert!(counts.iter().all(|&n| n > 0), "{counts:?}");
    let water = f.water(&RenderOptions::default());
    assert_eq!((water.width, water.height), (320, 180));
    let nodes = f.water(&RenderOptions { resolution: Resolution::Nodes, ..Default::default() });
    assert_eq!((nodes.width, nodes.height), (f.grid.nx, f.grid.ny));
    // Water and background are both on the picture.
    let distinct: std::collections::HashSet<&[u8]> = water.rgb.chunks(3).collect();
    assert!(distinct.len() > 100, "{} colours", distinct.len());
}

#[test]
fn an_empty_pool_renders_the_water_only_picture() {
    let f = frame();
    for resolution in [Resolution::Pixels, Resolution::Nodes] {
        let opts = RenderOptions { resolution, ..Default::default() };
        assert_eq!(f.picture(&Foam::default(), &opts), f.water(&opts));
        let only = RenderOptions { resolution, ..RenderOptions::foam_only() };
        let black = f.picture(&Foam::default(), &only);
        assert!(black.rgb.iter().all(|&c| c == 0));
    }
}

#[test]
fn the_scene_foam_shows_on_the_water() {
    let f = frame();
    for opts in [RenderOptions::default(), RenderOptions::foam_only()] {
        let foamy = f.picture(&f.foam, &opts);
        let n = changed(&foamy, &f.water(&opts)).len();
        assert!(n > 500, "{n} pixels changed");
    }
}

#[test]
fn one_particle_brightens_only_around_its_projection() {
    let f = frame();
    let opts = RenderOptions::default();
    let s = f.surface_point();
    let eps = f.params.surface_tolerance;
    let water = f.water(&opts);
    let lit = f.picture(&f.single(s - Vec3::Z * 0.5 * eps, FoamKind::Wave), &opts);
    let diff = changed(&lit, &water);
    assert!(!diff.is_empty());
    // Picture pixel (x, y) samples screen point (x + ½, H − y − ½).
    let (cx, cy) = (s.x - 0.5, 179.5 - s.y);
    for &p in &diff {
        let d = ((p.0 as f32 - cx).powi(2) + (p.1 as f32 - cy).powi(2)).sqrt();
        // A wave-foam splat here is a few pixels wide; the picture is 320 px.
        assert!(d <= 8.0, "pixel {p:?} changed, {d} px from the particle");
        assert!(luma(&lit, p) > luma(&water, p), "pixel {p:?} got darker");
    }
    let centre = (cx.round() as usize, cy.round() as usize);
    assert!(diff.contains(&centre));
}

#[test]
fn a_particle_under_the_surface_is_invisible() {
    let f = frame();
    let s = f.surface_point();
    let eps = f.params.surface_tolerance;
    for opts in [RenderOptions::default(), RenderOptions::foam_only()] {
        let water = f.water(&opts);
        // Below the surface at every pixel of its splat, by more than ε_z.
        let below = Vec3::new(s.x, s.y, f.deepest_around(s) + 2.0 * eps);
        let hidden = f.single(below, FoamKind::Wave);
        assert_eq!(f.picture(&hidden, &opts), water);
        let above = f.single(s - Vec3::Z * 0.5 * eps, FoamKind::Wave);
        assert_ne!(f.picture(&above, &opts), water);
    }
}

#[test]
fn foam_that_has_not_faded_in_draws_nothing() {
    let f = frame();
    assert!(f.params.fade_in > 0.0);
    let opts = RenderOptions::default();
    let mut foam = f.single(f.surface_point(), FoamKind::Wave);
    foam.age[0] = 0.0;
    assert_eq!(f.picture(&foam, &opts), f.water(&opts));
    foam.age[0] = 0.5 * f.params.fade_in;
    assert_ne!(f.picture(&foam, &opts), f.water(&opts));
    // A dead particle (life 0) has faded out.
    foam.age[0] = 1.0;
    foam.life[0] = 0.0;
    assert_eq!(f.picture(&foam, &opts), f.water(&opts));
}

#[test]
fn wave_surface_and_spray_foam_look_different() {
    let f = frame();
    let s = f.surface_point();
    let opts = RenderOptions::default();
    let s = s - Vec3::Z * 0.5 * f.params.surface_tolerance;
    let [wave, surface, spray] = [FoamKind::Wave, FoamKind::Surface, FoamKind::Spray]
        .map(|k| f.picture(&f.single(s, k), &opts));
    assert_ne!(wave, surface);
    assert_ne!(wave, spray);
    assert_ne!(surface, spray);
    // Surface foam is larger and softer: more pixels change, none as bright as wave foam.
    let water = f.water(&opts);
    let (dw, ds) = (changed(&wave, &water), changed(&surface, &water));
    assert!(ds.len() > dw.len(), "{} vs {}", ds.len(), dw.len());
    let peak = |img: &Image, d: &[(usize, usize)]| d.iter().map(|&p| luma(img, p)).max().unwrap();
    assert!(peak(&wave, &dw) > peak(&surface, &ds));
}

#[test]
fn the_picture_does_not_depend_on_pool_order_or_threads() {
    let f = frame();
    for opts in [
        RenderOptions::default(),
        RenderOptions::foam_only(),
        RenderOptions { resolution: Resolution::Nodes, ..Default::default() },
    ] {
        let forward = f.picture(&f.foam, &opts);
        assert_eq!(f.picture(&f.foam.reversed(), &opts), forward);
        for threads in [1, 2, 3] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            assert_eq!(pool.install(|| f.picture(&f.foam, &opts)), forward, "{threads} threads");
        }
    }
}

#[test]
fn psnr_is_infinite_for_identical_images_and_falls_with_noise() {
    let f = frame();
    let clean = f.picture(&f.foam, &RenderOptions::foam_only());
    assert_eq!(psnr(&clean, &clean), Ok(f64::INFINITY));
    assert_eq!(clean.mean_abs_diff(&clean), Ok(0.0));
    let mut s = 0x2545_f491_4f6c_dd1du64;
    let mut noisy = |amp: i32| {
        let mut img = clean.clone();
        for c in &mut img.rgb {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            *c = (*c as i32 + (s % (2 * amp as u64 + 1)) as i32 - amp).clamp(0, 255) as u8;
        }
        img
    };
    let scores: Vec<f64> = [2, 8, 32].map(|a| psnr(&clean, &noisy(a)).unwrap()).to_vec();
    assert!(scores[0].is_finite() && scores.windows(2).all(|w| w[0] > w[1]), "{scores:?}");
    let other = Image::new(clean.width, clean.height + 1);
    assert!(psnr(&clean, &other).is_err() && clean.mean_abs_diff(&other).is_err());
}

#[test]
fn bad_options_and_foam_columns_are_errors() {
    let f = frame();
    let maps = f.maps();
    let bad = RenderOptions { min_radius: 0.0, ..Default::default() };
    assert!(water_picture(&f.camera, &f.params, &maps, &bad).is_err());
    let mut foam = f.foam.clone();
    foam.kind.pop();
    let r = foam_picture(&f.camera, &f.params, &maps, &foam.view(), &RenderOptions::default());
    assert!(r.is_err());
}
