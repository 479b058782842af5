//! The workspace wires the stages to its regions: `Workspace::sources` equals running the
//! curvature and source stages on buffers of one's own, and the frame state (projected count,
//! triangles, foam pool and its id counter) survives dropping the view and resuming the block.

use froth_core::curvature::{CurvatureMut, curvature};
use froth_core::source::{CandidateMut, SourceInput, TRIANGLE_F32_COLUMNS, TrianglesMut, sources};
use froth_core::{
    AccelSource, Camera, Capacities, FoamColumns, FoamPool, Layout, Params, Pipeline, Stages,
    WaterSampler, WaterView, Workspace,
};
use glam::Vec3;

struct Scene {
    x: Vec<f32>,
    y: Vec<f32>,
    z: Vec<f32>,
    v: Vec<f32>,
    dv: Vec<f32>,
}

/// A wavy sheet of water with a fast, curved patch in the middle.
fn scene() -> Scene {
    let mut s = Scene { x: vec![], y: vec![], z: vec![], v: vec![], dv: vec![] };
    for a in 0..48 {
        for b in 0..48 {
            let (x, z) = (-1.2 + a as f32 * 0.05, -1.2 + b as f32 * 0.05);
            s.x.push(x);
            s.z.push(z);
            s.y.push(0.9 + 0.08 * (4.0 * x).sin() * (3.0 * z).cos());
            s.v.push(0.5 * x);
            s.dv.push(if x.abs() < 0.6 && z.abs() < 0.6 { 0.04 } else { 0.0 });
        }
    }
    s
}

impl Scene {
    /// The columns as water, the one velocity column for all three components.
    fn view(&self) -> WaterView<'_> {
        let v = [&self.v[..], &self.v, &self.v];
        WaterView::new([&self.x, &self.y, &self.z], v, AccelSource::Magnitude(&self.dv)).unwrap()
    }
}

/// A layout for `water` particles, room for 50k triangles and `foam` foam, and its block.
fn block_for(cam: &Camera, water: usize, foam: usize) -> (Layout, Vec<u64>) {
    let layout = Layout::new(cam.grid(), Capacities { water, triangles: 50_000, foam });
    (layout, vec![0u64; layout.bytes().div_ceil(8)])
}

fn camera() -> Camera {
    Camera::look_at_perspective(
        Vec3::new(0.0, 2.5, 4.0),
        Vec3::new(0.0, 0.9, 0.0),
        Vec3::Y,
        45f32.to_radians(),
        0.1,
        20.0,
        320,
        180,
        2.0,
    )
    .unwrap()
}

#[test]
fn workspace_sources_equal_the_stages_on_own_buffers() {
    let (cam, s) = (camera(), scene());
    let n = s.x.len();
    let water = s.view();
    let mut counts = Vec::new();
    for curvature_threshold in [0.0, 2.0] {
        let params = Params { curvature_threshold, ..Params::for_radius(0.05) };
        let (layout, mut block) = block_for(&cam, n, 50_000);
        let caps = layout.capacities;
        let mut ws = Workspace::from_pod(layout, &mut block).unwrap();
        ws.project_and_splat(&cam, &params, &water).unwrap();
        let (cs, got) = ws.sources(&cam, &params, 7, None, false).unwrap();
        assert_eq!(cs.is_some(), curvature_threshold > 0.0, "curvature runs only when read");
        assert!(got.emit.emitted > 100, "{got:?}");

        // The same stages on buffers of our own.
        let g = cam.grid();
        let maps = ws.maps();
        let (mut h, mut nx, mut ny, mut nz) = (
            vec![0.0; g.nodes()],
            vec![0.0; g.nodes()],
            vec![0.0; g.nodes()],
            vec![0.0; g.nodes()],
        );
        let mut written = vec![0u64; g.tile_words()];
        let mut cm = CurvatureMut {
            curvature: &mut h,
            normal_x: &mut nx,
            normal_y: &mut ny,
            normal_z: &mut nz,
            written: &mut written,
        };
        curvature(&cam, &params, &maps, &mut cm).unwrap();
        let input = SourceInput {
            maps,
            curvature: (curvature_threshold > 0.0).then_some(&h[..]),
            control: None,
        };
        let (mut mask, mut mtiles) = (vec![0u8; g.nodes()], vec![0u64; g.tile_words()]);
        let mut cand = CandidateMut::new(g, &mut mask, &mut mtiles).unwrap();
        let (mut tf, mut tid) =
            (vec![0.0f32; TRIANGLE_F32_COLUMNS * caps.triangles], vec![0u32; caps.triangles]);
        let mut tris = TrianglesMut::carve(&mut tf, &mut tid).unwrap();
        let (mut ff, mut fk, mut fid) =
            (vec![0.0f32; 8 * caps.foam], vec![0u8; caps.foam], vec![0u32; caps.foam]);
        let mut pool =
            FoamPool::new(FoamColumns::carve(&mut ff, &mut fk, &mut fid).unwrap()).unwrap();
        let want = sources(&cam, &params, 7, &input, &mut cand, &mut tris, &mut pool).unwrap();
        assert_eq!(got, want);
        let (a, b) = (ws.foam(), pool.view());
        assert_eq!(a.len(), b.len());
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(a.x), bits(b.x));
        assert_eq!(bits(a.life), bits(b.life));
        assert_eq!(a.id, b.id);
        assert_eq!(ws.candidates().mask, &mask[..]);
        counts.push(got.candidates.candidates);
    }
    assert!(counts[1] < counts[0], "|H| > δ_κ must remove candidates: {counts:?}");
}

#[test]
fn frame_state_survives_resume_and_ids_keep_counting() {
    let (cam, s) = (camera(), scene());
    let params = Params::for_radius(0.05);
    let n = s.x.len();
    let water = s.view();
    let (layout, mut block) = block_for(&cam, n, 100_000);
    let first = {
        let mut ws = Workspace::from_pod(layout, &mut block).unwrap();
        ws.project_and_splat(&cam, &params, &water).unwrap();
        ws.sources(&cam, &params, 1, None, false).unwrap().1
    };
    let bytes: &mut [u8] = bytemuck::cast_slice_mut(&mut block);
    let mut ws = Workspace::resume(layout, bytes).unwrap();
    assert_eq!(ws.projected().len(), n);
    assert_eq!(ws.triangles().len(), first.march.stored);
    assert_eq!(ws.foam().len(), first.emit.emitted);
    assert!(ws.foam().id.iter().enumerate().all(|(k, &id)| id == k as u32));
    let second = ws.sources(&cam, &params, 2, None, false).unwrap().1;
    let foam = ws.foam();
    assert_eq!(foam.len(), first.emit.emitted + second.emit.emitted);
    assert!(
        foam.id.iter().enumerate().all(|(k, &id)| id == k as u32),
        "ids continue across frames"
    );
    ws.clear_foam();
    assert!(ws.foam().is_empty());
    let bytes: &mut [u8] = bytemuck::cast_slice_mut(&mut block);
    assert!(Workspace::resume(layout, bytes).unwrap().foam().is_empty());
}

#[test]
fn pipeline_moves_ages_and_removes_foam_and_skips_what_nobody_reads() {
    let (cam, s) = (camera(), scene());
    let params = Params { lifetime_min: 0.05, lifetime_max: 0.1, ..Params::for_radius(0.05) };
    let n = s.x.len();
    let water = s.view();
    let (layout, mut block) = block_for(&cam, n, 50_000);
    let mut ws = Workspace::from_pod(layout, &mut block).unwrap();
    let domain = froth_core::lifetime::Domain { min: [-5.0; 3], max: [5.0; 3] };
    let pipe = Pipeline::new(cam, params).unwrap().with_domain(domain);
    let no_sources = Stages::ALL.without(Stages::SOURCES);
    let quiet = pipe.with_stages(no_sources).step(&mut ws, &water, 0.01).unwrap();
    assert_eq!(quiet.ran, Stages::NONE, "no foam alive and none born: nothing runs");
    assert!(quiet.skipped.contains(Stages::CLASSIFY.with(Stages::ADVECT).with(Stages::LIFETIME)));
    assert!(quiet.water_grid.is_none() && quiet.sources.is_none() && quiet.project.kept == n);

    let mut pipe = pipe.with_frame(1);
    let first = pipe.step(&mut ws, &water, 0.01).unwrap();
    let emitted = first.emitted();
    assert!(emitted > 100);
    assert!(first.ran.contains(Stages::SOURCES.with(Stages::CLASSIFY).with(Stages::ADVECT)));
    let grid = first.water_grid.unwrap();
    assert_eq!(grid.inserted + grid.far, n, "the water far from the foam is left out: {grid:?}");
    assert_eq!(first.samples.unwrap().queries, emitted);
    assert!(first.samples.unwrap().empty < emitted / 10, "foam sits in the water: {first:?}");
    assert_eq!(first.classify.unwrap().by_kind.iter().sum::<usize>(), emitted);
    assert_eq!((ws.foam().len(), first.foam_after()), (emitted, emitted), "none died in 0.01 s");
    assert!(ws.foam().age.iter().all(|&a| a == 0.01));
    let before: Vec<f32> = ws.foam().x.to_vec();
    let mut pipe = pipe.with_stages(no_sources);
    let second = pipe.step(&mut ws, &water, 0.01).unwrap();
    assert_eq!((second.frame, second.foam_before, second.emitted()), (2, emitted, 0));
    assert!(ws.foam().x.iter().zip(&before).any(|(a, b)| a != b), "foam moved");
    // Lifetimes are at most 0.1 s: ten more frames of 0.01 s remove every particle.
    for _ in 0..12 {
        pipe.step(&mut ws, &water, 0.01).unwrap();
    }
    assert!(ws.foam().is_empty());
    let bytes: &mut [u8] = bytemuck::cast_slice_mut(&mut block);
    assert!(Workspace::resume(layout, bytes).unwrap().foam().is_empty(), "the header follows");
}

/// `resume` refuses a block whose live foam holds a non-finite value; `resume_trusted` skips
/// that scan (not the kinds), and the pipeline then runs on such foam without a panic.
#[test]
fn a_trusted_resume_skips_the_finite_scan_and_the_pipeline_survives_bad_foam() {
    let (cam, s) = (camera(), scene());
    let params = Params::for_radius(0.05);
    let n = s.x.len();
    let water = s.view();
    let (layout, mut block) = block_for(&cam, n, 50_000);
    let mut pipe = Pipeline::new(cam, params).unwrap();
    let x: Vec<f32> = {
        let mut ws = Workspace::from_pod(layout, &mut block).unwrap();
        for _ in 0..3 {
            pipe.step(&mut ws, &water, 0.01).unwrap();
        }
        ws.foam().x.to_vec()
    };
    assert!(x.len() > 100);
    // The x column in the raw block; y..age follow it at the capacity's stride.
    let f32s: &mut [f32] = bytemuck::cast_slice_mut(&mut block);
    let at = (0..f32s.len() - x.len()).find(|&i| f32s[i..i + x.len()] == x[..]).unwrap();
    f32s[at + 7] = f32::NAN;
    f32s[at + 3 * 50_000 + 11] = f32::INFINITY;
    f32s[at + 6 * 50_000 + 13] = f32::NEG_INFINITY;
    let bytes: &mut [u8] = bytemuck::cast_slice_mut(&mut block);
    assert!(Workspace::resume(layout, bytes).is_err());
    let bytes: &mut [u8] = bytemuck::cast_slice_mut(&mut block);
    let mut ws = Workspace::resume_trusted(layout, bytes).unwrap();
    assert!(ws.foam().x[7].is_nan());
    for _ in 0..5 {
        let _ = pipe.step(&mut ws, &water, 0.01);
    }
}

#[test]
fn the_grid_sampler_carves_no_sample_columns_for_angular_momentum() {
    let cam = camera();
    let caps = Capacities { water: 4096, triangles: 50_000, foam: 3000 };
    let samples = |sampler| {
        let layout = Layout::new(cam.grid(), caps).for_sampler(sampler);
        layout.regions().find(|r| r.name == "samples.f32").expect("a sample region").len
    };
    // Velocity, weight, ω and η; the particle sampler also ω_L and the centre offset.
    assert_eq!(samples(WaterSampler::Grid), 10 * caps.foam);
    assert_eq!(samples(WaterSampler::Particles), 16 * caps.foam);
    // The particle sampler's layout still runs METHOD §13 (its columns are carved).
    let s = scene();
    let params = Params {
        water_sampler: WaterSampler::Particles,
        angular_momentum: 0.5,
        // Slow enough a scale that the foam is wave foam, which METHOD §13 moves.
        speed_scale: 0.01,
        speed_from_percentile: false,
        ..Params::for_radius(0.05)
    };
    let layout = Layout::new(cam.grid(), Capacities { water: s.x.len(), ..caps })
        .for_sampler(WaterSampler::Particles);
    let mut block = vec![0u64; layout.bytes().div_ceil(8)];
    let mut ws = Workspace::from_pod(layout, &mut block).unwrap();
    let mut pipe = Pipeline::new(cam, params).unwrap();
    let ran = (0..4).any(|_| {
        let st = pipe.step(&mut ws, &s.view(), 0.02).unwrap();
        st.ran.contains(Stages::ANGULAR_MOMENTUM)
    });
    assert!(ran, "angular momentum never ran");
}
