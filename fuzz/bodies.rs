//! The bodies of the fuzz targets, shared by the cargo-fuzz binaries (`fuzz_targets/*.rs`) and
//! the stable replay of the committed corpus (`std-adapter/tests/fuzz_corpus.rs`), which both
//! include this file with `#[path]`. Each body decodes its input, runs one entry point that
//! takes outside data, and panics on a broken contract: a panic inside froth, an invariant of
//! `froth_core::invariants` failing, a count that does not add up, or an error that is not the
//! typed rejection the API documents for that input.

use froth::config::Config;
use froth::io::{self, Format, FrameInfo, ParticleFrame};
use froth_core::invariants::check_frame;
use froth_core::pipeline::check_params;
use froth_core::reference::{self, RefTriangle};
use froth_core::source::{
    CandidateMut, SourceInput, TRIANGLE_F32_COLUMNS, TrianglesMut, march_with,
};
use froth_core::{
    AccelSource, Camera, Capacities, Error, Layout, Maps, Params, Pipeline, ScreenGrid, Stages,
    TILE, WaterSampler, WaterView, Workspace,
};
use glam::{Mat4, Vec3};

/// A target's body.
pub type Body = fn(&[u8]);

/// Every target, by the name of its binary and corpus directory.
pub const TARGETS: [(&str, Body); 7] = [
    ("pipeline", pipeline),
    ("project_splat", project_splat),
    ("march", march),
    ("read_bgeo", read_bgeo),
    ("read_vtk", read_vtk),
    ("read_ply", read_ply),
    ("config", config),
];

/// Reads little-endian numbers off the input; past its end every read gives 0.
pub struct Bytes<'a>(pub &'a [u8]);

impl Bytes<'_> {
    fn u8(&mut self) -> u8 {
        let (&b, rest) = self.0.split_first().unwrap_or((&0, &[]));
        self.0 = rest;
        b
    }
    fn u16(&mut self) -> u16 {
        u16::from_le_bytes([self.u8(), self.u8()])
    }
    fn f32(&mut self) -> f32 {
        f32::from_le_bytes([self.u8(), self.u8(), self.u8(), self.u8()])
    }
    fn vec3(&mut self) -> Vec3 {
        Vec3::new(self.f32(), self.f32(), self.f32())
    }
    /// A small fixed-point value in [−2, 2) (one byte): keeps water on screen.
    fn near(&mut self) -> f32 {
        (self.u8() as i8) as f32 / 64.0
    }
    fn left(&self) -> usize {
        self.0.len()
    }
}

/// A camera from the input: a look-at perspective, an orthographic box or raw matrices, every
/// number arbitrary; `None` where the constructor rejects it (a typed error by its signature).
fn camera(b: &mut Bytes, width: u32, height: u32, spacing: f32) -> Option<Camera> {
    let cam = match b.u8() % 4 {
        0 => Camera::look_at_perspective(
            b.vec3(),
            b.vec3(),
            [Vec3::Y, Vec3::X, Vec3::Z, Vec3::NEG_Y][b.u8() as usize % 4],
            b.f32(),
            b.f32(),
            b.f32(),
            width,
            height,
            spacing,
        ),
        1 => {
            let view = Mat4::look_at_rh(b.vec3(), b.vec3(), Vec3::Y);
            let [l, r, bo, t, n, f] = core::array::from_fn(|_| b.f32());
            Camera::new(view, Mat4::orthographic_rh_gl(l, r, bo, t, n, f), width, height, spacing)
        }
        2 => {
            let [v, p]: [[f32; 16]; 2] =
                core::array::from_fn(|_| core::array::from_fn(|_| b.f32()));
            Camera::new(
                Mat4::from_cols_array(&v),
                Mat4::from_cols_array(&p),
                width,
                height,
                spacing,
            )
        }
        // The dam-break view with a field of view and near plane from the input.
        _ => Camera::look_at_perspective(
            Vec3::new(0.0, 1.5, 5.0),
            Vec3::new(0.0, 0.5, 0.0),
            Vec3::Y,
            (b.u8() as f32 + 1.0) * (std::f32::consts::PI / 257.0),
            1e-6 + b.u8() as f32 / 64.0,
            1e9,
            width,
            height,
            spacing,
        ),
    };
    cam.ok()
}

/// The `f32` fields of `p` the pipeline target may overwrite, by index.
fn param_field(p: &mut Params, k: usize) -> &mut f32 {
    let fields = [
        &mut p.particle_radius,
        &mut p.depth_jump,
        &mut p.accel_threshold,
        &mut p.curvature_threshold,
        &mut p.weber_weight,
        &mut p.velocity_jitter,
        &mut p.speed_scale,
        &mut p.wave_speed_high,
        &mut p.wave_speed_low,
        &mut p.lifetime_min,
        &mut p.lifetime_max,
        &mut p.kernel_support,
        &mut p.wave_drag,
        &mut p.surface_diffusion,
        &mut p.buoyancy,
        &mut p.curvature_force,
        &mut p.position_blend,
        &mut p.angular_momentum,
        &mut p.wave_decay,
        &mut p.max_dt,
    ];
    let n = fields.len();
    fields.into_iter().nth(k % n).expect("k % n < n")
}

/// The stages whose bits are set in `bits`.
fn stages(bits: u16) -> Stages {
    Stages::NAMED.iter().fold(
        Stages::NONE,
        |s, &(_, st)| {
            if bits & st.bits() != 0 { s.with(st) } else { s }
        },
    )
}

/// Water columns `x y z vx vy vz pvx pvy pvz dv` of `n` particles.
struct Water([Vec<f32>; 10]);

impl Water {
    fn view(&self, magnitude: bool) -> WaterView<'_> {
        let c = &self.0;
        let accel = if magnitude {
            AccelSource::Magnitude(&c[9])
        } else {
            AccelSource::PrevVelocity { vx: &c[6], vy: &c[7], vz: &c[8] }
        };
        WaterView::new([&c[0], &c[1], &c[2]], [&c[3], &c[4], &c[5]], accel)
            .expect("equal column lengths")
    }
}

/// Runs one frame and checks it: a valid `dt` must give a frame that keeps every invariant,
/// an invalid one the typed `dt` error.
fn step_checked(pipe: &mut Pipeline, ws: &mut Workspace, water: &WaterView, dt: f32) {
    let frame = pipe.frame();
    match pipe.step(ws, water, dt) {
        Ok(st) => {
            assert!(dt >= 0.0 && dt.is_finite(), "dt = {dt} was accepted");
            assert_eq!((st.frame, st.project.input), (frame, water.len()));
            if let Err(v) = check_frame(ws, &st) {
                panic!("{v}");
            }
        }
        Err(Error::InvalidParam { name: "dt", .. }) if !(dt >= 0.0 && dt.is_finite()) => {}
        Err(e) => panic!("frame {frame} with dt = {dt} rejected: {e}"),
    }
}

/// The whole `Pipeline::step` on an arbitrary screen, camera, parameters, stages, capacities
/// and water, for up to four frames.
pub fn pipeline(data: &[u8]) {
    let mut b = Bytes(data);
    let (width, height) = (1 + b.u8() as u32 % 96, 1 + b.u8() as u32 % 64);
    let spacing = match b.u8() % 8 {
        7 => b.f32(),
        k => [1.0, 2.0, 3.0, 4.0, 0.5, 1.5, 8.0][k as usize],
    };
    let Some(camera) = camera(&mut b, width, height, spacing) else { return };
    // The radius byte's top bit picks the water sampler.
    let r = b.u8();
    let sampler = if r & 0x80 == 0 { WaterSampler::Grid } else { WaterSampler::Particles };
    let mut params =
        Params { water_sampler: sampler, ..Params::for_radius(0.05 * (1 + r % 8) as f32) };
    for _ in 0..b.u8() % 6 {
        let k = b.u8() as usize;
        *param_field(&mut params, k) = b.f32();
    }
    let pipe = Pipeline::new(camera, params);
    let Ok(pipe) = pipe else {
        assert!(check_params(&params).is_err(), "Pipeline::new rejected valid params");
        return;
    };
    let mut pipe = pipe.with_stages(stages(b.u16()));
    let n = (b.u8() as usize).min(b.left() / 4);
    let caps = Capacities { water: n, triangles: b.u8() as usize * 4, foam: b.u8() as usize * 4 };
    let layout = Layout::new(camera.grid(), caps).for_sampler(params.water_sampler);
    // A spacing of 1/128 px is a valid grid of 65 M nodes, and its workspace 2.3 GB: more
    // than a fuzzer's memory, not a bug.
    if layout.bytes() > 64 << 20 {
        return;
    }
    let mut block = vec![0u64; layout.bytes().div_ceil(8)];
    let mut ws = Workspace::from_pod(layout, &mut block).expect("a block of layout.bytes()");
    // Raw floats reach the culling paths; bytes around the dam-break target reach the sources.
    let raw = b.u8() % 4 == 0;
    let mut water = Water(core::array::from_fn(|_| Vec::with_capacity(n)));
    for _ in 0..n {
        for (c, col) in water.0.iter_mut().enumerate() {
            let v = match (raw, c) {
                (true, _) => b.f32(),
                (false, 1) => 0.5 + b.near() * 0.5,
                (false, 9) => b.u8() as f32 / 16.0,
                (false, _) => b.near(),
            };
            col.push(v);
        }
    }
    let magnitude = b.u8() & 1 == 1;
    for f in 0..1 + b.u8() % 4 {
        let dt = match b.u8() % 4 {
            0 => b.f32(),
            1 => 0.0,
            _ => 1.0 / 60.0,
        };
        step_checked(&mut pipe, &mut ws, &water.view(magnitude), dt);
        // The water moves on; the old velocity is the previous frame's.
        let [x, y, z, vx, vy, vz, pvx, pvy, pvz, _] = &mut water.0;
        for i in 0..n {
            (pvx[i], pvy[i], pvz[i]) = (vx[i], vy[i], vz[i]);
            vx[i] += 0.1 * f as f32;
            (x[i], y[i], z[i]) = (x[i] + vx[i] / 60.0, y[i] + vy[i] / 60.0, z[i] + vz[i] / 60.0);
        }
    }
}

/// Projection and splat on arbitrary particle columns and cameras: every particle accounted
/// for, no non-finite value where a particle wrote.
pub fn project_splat(data: &[u8]) {
    let floats: Vec<f32> =
        data.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect();
    if floats.len() < 8 {
        return;
    }
    let (cam, cols) = floats.split_at(8);
    let Ok(camera) = Camera::look_at_perspective(
        Vec3::new(cam[0], cam[1], cam[2]),
        Vec3::new(cam[3], cam[4], cam[5]),
        Vec3::Y,
        cam[6],
        0.1,
        cam[7],
        96,
        64,
        2.0,
    ) else {
        return;
    };
    let n = cols.len() / 7;
    let c = |k: usize| &cols[k * n..(k + 1) * n];
    let water =
        WaterView::new([c(0), c(1), c(2)], [c(3), c(4), c(5)], AccelSource::Magnitude(c(6)))
            .unwrap();
    let layout = Layout::new(camera.grid(), Capacities::water_only(n));
    let mut block = vec![0u64; layout.bytes().div_ceil(8)];
    let mut ws = Workspace::from_pod(layout, &mut block).unwrap();
    let (p, s) = ws.project_and_splat(&camera, &Params::default(), &water).unwrap();
    assert_eq!(p.input, p.kept + p.culled());
    let maps = ws.maps();
    for (k, z) in maps.depth.iter().enumerate() {
        assert!(!z.is_nan() && *z != f32::NEG_INFINITY);
        if z.is_finite() {
            assert!(maps.accel[k].is_finite() && maps.vel_x[k].is_finite());
        }
    }
    assert!(s.node_writes <= s.node_hits);
}

/// Candidate mask and marching squares (fast path) on arbitrary maps, against the reference
/// on the same mask; the reference also marches an arbitrary mask.
pub fn march(data: &[u8]) {
    let mut b = Bytes(data);
    let (nx, ny) = (1 + b.u8() as usize % 40, 1 + b.u8() as usize % 40);
    let spacing = [1.0, 2.0, 0.5, 3.0][b.u8() as usize % 4];
    let grid = ScreenGrid {
        width: (nx - 1) as f32 * spacing,
        height: (ny - 1) as f32 * spacing,
        spacing,
        nx,
        ny,
    };
    let mut params = Params::for_radius(0.05);
    params.depth_jump = b.f32().abs();
    params.accel_threshold = b.u8() as f32 / 64.0;
    params.max_per_triangle = b.u8() as u32 % 9;
    if params.validate().is_err() {
        return;
    }
    let nodes = grid.nodes();
    // Depth is finite or +∞ (the splat's contract: empty nodes are +∞); D and v arbitrary.
    let mut maps: [Vec<f32>; 5] = core::array::from_fn(|_| Vec::with_capacity(nodes));
    let raw = b.u8() & 1 == 1;
    for _ in 0..nodes {
        let z = if raw { b.f32() } else { 1.0 + b.near() };
        let z = if z.is_finite() { z } else { f32::INFINITY };
        let d = if raw { b.f32() } else { b.u8() as f32 / 64.0 };
        maps[0].push(z);
        maps[1].push(if z.is_finite() { d } else { 0.0 });
        for col in &mut maps[2..] {
            col.push(if z.is_finite() { b.near() } else { 0.0 });
        }
    }
    let mut tiles = vec![0u64; grid.tile_words()];
    for (k, z) in maps[0].iter().enumerate() {
        if z.is_finite() {
            let (tx, ty) = (k % nx / TILE, k / nx / TILE);
            tiles[ty * grid.tile_words_per_row() + tx / 64] |= 1 << (tx % 64);
        }
    }
    let input = SourceInput::new(Maps {
        grid,
        depth: &maps[0],
        accel: &maps[1],
        vel_x: &maps[2],
        vel_y: &maps[3],
        vel_z: &maps[4],
        tiles: &tiles,
    });
    let cap = [0, 1, 7, 64, 4096][b.u8() as usize % 5];
    let (mut mask, mut mask_tiles) = (vec![0u8; nodes], vec![0u64; grid.tile_words()]);
    let mut cand = CandidateMut::new(grid, &mut mask, &mut mask_tiles).unwrap();
    froth_core::source::candidate_mask(&params, &input, &mut cand).unwrap();
    let (mut tf, mut tid) = (vec![0f32; TRIANGLE_F32_COLUMNS * cap], vec![0u32; cap]);
    let mut tris = TrianglesMut::carve(&mut tf, &mut tid).unwrap();
    let s = froth_core::source::march(&params, &input, &cand.view(), &mut tris).unwrap();
    assert_eq!(s.generated, s.depth_rejected + s.made);
    assert_eq!(s.made, s.stored + s.overflowed);
    assert!(s.stored <= cap && tris.len() == s.stored);
    let v = tris.view();
    let (w, h) = (grid.width, grid.height);
    for i in 0..v.len() {
        let t = v.get(i);
        assert_eq!(t.id as usize, i);
        assert!(t.area.is_finite() && t.area >= 0.0, "triangle {i}: area {}", t.area);
        for p in t.screen {
            assert!((0.0..=w).contains(&p[0]) && (0.0..=h).contains(&p[1]), "triangle {i}: {p:?}");
        }
    }
    // In row bands (the pipeline's threaded march), on a runner that runs its tasks last to
    // first: the same triangles, ids and counts.
    let mut bands = Reversed(1 + b.u8() as usize % 9);
    let (mut bf, mut bid) = (vec![0f32; TRIANGLE_F32_COLUMNS * cap], vec![0u32; cap]);
    let mut banded = TrianglesMut::carve(&mut bf, &mut bid).unwrap();
    let bs = march_with(&mut bands, &params, &input, &cand.view(), &mut banded).unwrap();
    assert_eq!(bs, s, "banded and serial counts differ");
    let bv = banded.view();
    assert_eq!(bv.id, v.id);
    let same =
        |x: &[f32], y: &[f32]| x.iter().map(|v| v.to_bits()).eq(y.iter().map(|v| v.to_bits()));
    let (cols, serial_cols) = ([bv.area, bv.accel, bv.control], [v.area, v.accel, v.control]);
    assert!(cols.iter().zip(serial_cols).all(|(x, y)| same(x, y)), "banded triangles differ");
    let (screen, serial_screen) = (bv.screen.iter().flatten(), v.screen.iter().flatten());
    let (all, serial_all) = (screen.chain(&bv.vel), serial_screen.chain(&v.vel));
    assert!(all.zip(serial_all).all(|(x, y)| same(x, y)), "banded triangles differ");
    let mut want = vec![RefTriangle::<f32>::default(); cap];
    let (n, r) = reference::march::<f32>(&params, &input, &mask, &mut want).unwrap();
    // `cells_tested` is the fast path's own count (it skips candidate-free tiles unread).
    let counts = |m: froth_core::source::MarchStats| {
        (m.generated, m.depth_rejected, m.made, m.stored, m.overflowed)
    };
    assert_eq!((n, counts(r)), (s.stored, counts(s)), "fast and reference differ");
    for (i, w) in want[..n].iter().enumerate() {
        let f = v.get(i);
        let bits = |x: &[[f32; 3]; 3]| x.map(|p| p.map(f32::to_bits));
        assert_eq!(bits(&f.screen), bits(&w.screen), "triangle {i}");
        assert_eq!(
            [f.area, f.accel, f.control].map(f32::to_bits),
            [w.area, w.accel, w.control].map(f32::to_bits)
        );
    }
    // An arbitrary mask (not from the candidate test) must not break the reference either.
    for m in &mut mask {
        *m = b.u8() & 1;
    }
    let (n, r) = reference::march::<f32>(&params, &input, &mask, &mut want).unwrap();
    assert!(n == r.stored && r.made == r.stored + r.overflowed && n <= cap);
}

/// A runner of `.0` chunks that runs its tasks last to first, as no thread count does.
struct Reversed(usize);

impl froth_core::Runner for Reversed {
    fn chunks(&self) -> usize {
        self.0
    }

    fn for_each<T: Send, F: Fn(&mut T) + Sync>(&mut self, items: &mut [T], task: F) {
        items.iter_mut().rev().for_each(task);
    }
}

/// What every reader promises of a frame it returns.
fn check_read(f: &ParticleFrame, info: &FrameInfo, input: usize) {
    let n = info.count;
    for c in [&f.x, &f.y, &f.z, &f.vx, &f.vy, &f.vz] {
        assert_eq!(c.len(), n);
    }
    assert_eq!(f.id.len(), n);
    let accel = if info.has_acceleration { n } else { 0 };
    for c in [&f.ax, &f.ay, &f.az] {
        assert_eq!(c.len(), accel);
    }
    if !info.gzip {
        assert!(info.bytes <= input as u64, "read {} bytes of {input}", info.bytes);
    }
}

/// Runs a frame a reader returned (its first 4096 particles) through the pipeline.
fn step_read(f: &ParticleFrame) {
    let n = f.len().min(4096);
    let camera = Camera::look_at_perspective(
        Vec3::new(0.0, 1.5, 5.0),
        Vec3::new(0.0, 0.5, 0.0),
        Vec3::Y,
        0.8,
        0.1,
        20.0,
        64,
        48,
        2.0,
    )
    .unwrap();
    let dv: Vec<f32> = (0..n)
        .map(|i| if f.has_acceleration() { (f.ax[i].abs() + f.ay[i].abs()) / 60.0 } else { 0.5 })
        .collect();
    let water = WaterView::new(
        [&f.x[..n], &f.y[..n], &f.z[..n]],
        [&f.vx[..n], &f.vy[..n], &f.vz[..n]],
        AccelSource::Magnitude(&dv),
    )
    .unwrap();
    let layout = Layout::new(camera.grid(), Capacities { water: n, triangles: 512, foam: 512 });
    let mut block = vec![0u64; layout.bytes().div_ceil(8)];
    let mut ws = Workspace::from_pod(layout, &mut block).unwrap();
    let mut pipe = Pipeline::new(camera, Params::for_radius(0.05)).unwrap();
    step_checked(&mut pipe, &mut ws, &water, 1.0 / 60.0);
}

/// One reader on arbitrary bytes, and the detecting reader on the same bytes: no panic; a frame
/// returned keeps the reader contract and runs through the pipeline; both agree when the
/// detecting reader finds this format uncompressed.
fn read(data: &[u8], format: Format, reader: fn(&[u8], &mut ParticleFrame) -> ReadResult) {
    let mut one = ParticleFrame::default();
    let direct = reader(data, &mut one);
    if let Ok(info) = &direct {
        assert_eq!(info.format, format);
        check_read(&one, info, data.len());
        step_read(&one);
    } else if let Err(e) = &direct {
        let _ = e.to_string();
    }
    let mut any = ParticleFrame::default();
    match io::read_frame_bytes(data, &mut any) {
        Ok(info) => {
            check_read(&any, &info, data.len());
            if info.format == format && !info.gzip {
                assert_eq!(direct.as_ref().ok(), Some(&info));
                assert!(frames_equal(&one, &any));
            }
        }
        Err(e) => {
            let _ = e.to_string();
        }
    }
}

type ReadResult = Result<FrameInfo, froth::error::FormatError>;

/// Bitwise equality (NaN payloads included).
fn frames_equal(a: &ParticleFrame, b: &ParticleFrame) -> bool {
    let bits = |v: &Vec<f32>| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    let cols =
        |f: &ParticleFrame| [&f.x, &f.y, &f.z, &f.vx, &f.vy, &f.vz, &f.ax, &f.ay, &f.az].map(bits);
    cols(a) == cols(b) && a.id == b.id
}

/// `froth::io::bgeo::read_bytes` (and detection) on arbitrary bytes.
pub fn read_bgeo(data: &[u8]) {
    read(data, Format::Bgeo, io::bgeo::read_bytes);
}

/// `froth::io::vtk::read_bytes` (and detection) on arbitrary bytes.
pub fn read_vtk(data: &[u8]) {
    read(data, Format::Vtk, io::vtk::read_bytes);
}

/// `froth::io::ply::read_bytes` (and detection) on arbitrary bytes.
pub fn read_ply(data: &[u8]) {
    read(data, Format::Ply, io::ply::read_bytes);
}

/// `Config::from_toml_str` on arbitrary text: an accepted config gives a camera, valid params,
/// a pipeline and a summary, and (when its workspace is small) a frame that keeps the
/// invariants.
pub fn config(data: &[u8]) {
    let Ok(src) = std::str::from_utf8(data) else { return };
    let config = match Config::from_toml_str(src, "fuzz.toml".as_ref()) {
        Ok(c) => c,
        Err(e) => {
            let _ = e.to_string();
            return;
        }
    };
    let camera = config.camera().expect("an accepted config has a valid camera");
    config.params().validate().expect("an accepted config has valid params");
    config.summary().expect("an accepted config has a summary");
    let mut pipe = Pipeline::new(camera, config.params())
        .expect("valid params")
        .with_stages(config.stages())
        .with_domain(config.domain());
    let layout =
        Layout::new(camera.grid(), config.capacities()).for_sampler(config.params().water_sampler);
    if layout.bytes() > 8 << 20 {
        return;
    }
    let mut block = vec![0u64; layout.bytes().div_ceil(8)];
    let mut ws = Workspace::from_pod(layout, &mut block).unwrap();
    let none: [&[f32]; 3] = [&[], &[], &[]];
    let water = WaterView::new(none, none, AccelSource::Magnitude(&[])).unwrap();
    step_checked(&mut pipe, &mut ws, &water, config.run.dt);
}
