//! Times `froth::render::foam_picture` on a 1920×1080 screen (node spacing 2 px) with 10⁶ foam
//! particles scattered over the visible water of frame 60 of the built-in scene (60 % wave,
//! 30 % surface, 10 % spray foam, ages and lives spread over the fade times), on 1 and 2
//! threads, and checks that both give the same picture. It prints the best wall time of 5 runs
//! and the process CPU time per run (from /proc/self/stat; on a shared machine the wall time
//! includes waiting for a core, the CPU time does not):
//!
//! ```sh
//! flock /tmp/froth-bench.lock cargo run --release -p froth --example render_speed
//! ```

use froth::render::{RenderOptions, Resolution, foam_picture, water_picture};
use froth::scene::{Scene, SceneConfig};
use froth::{OwnedWorkspace, WaterFrame};
use froth_core::{Capacities, FoamColumns, FoamKind, FoamParticle, FoamPool, Params};
use glam::Vec3;
use std::time::{Duration, Instant};

const FOAM: usize = 1_000_000;
const RUNS: usize = 5;

fn main() -> froth::Result<()> {
    let scene = Scene::try_new(SceneConfig::default())?;
    let params = Params::for_radius(scene.config().particle_radius());
    let camera = scene.default_camera(1920, 1080, 2.0)?;
    let mut owned = OwnedWorkspace::for_camera(&camera, Capacities::water_only(scene.len()))?;
    let mut water = WaterFrame::default();
    scene.frame(60, &mut water);
    let mut ws = owned.workspace();
    ws.project_and_splat(&camera, &params, &water.view()?)?;
    let maps = ws.maps();

    // Foam on the water: random covered nodes, jittered by a node, just above the surface.
    let g = maps.grid;
    let covered: Vec<usize> = (0..g.nodes()).filter(|&n| maps.depth[n].is_finite()).collect();
    let (mut f32s, mut kind, mut id) = (vec![0f32; 8 * FOAM], vec![0u8; FOAM], vec![0u32; FOAM]);
    let mut pool = FoamPool::new(FoamColumns::carve(&mut f32s, &mut kind, &mut id)?)?;
    let mut s = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 40) as f32 / (1u64 << 24) as f32
    };
    while pool.len() < FOAM {
        let n = covered[(next() * covered.len() as f32) as usize % covered.len()];
        let (i, j) = ((n % g.nx) as f32 + next() - 0.5, (n / g.nx) as f32 + next() - 0.5);
        let sp =
            Vec3::new(i * g.spacing, j * g.spacing, maps.depth[n] - 0.5 * params.surface_tolerance);
        let Some(pos) = camera.unproject_point(sp) else { continue };
        let k = next();
        let kind = if k < 0.6 {
            FoamKind::Wave
        } else if k < 0.9 {
            FoamKind::Surface
        } else {
            FoamKind::Spray
        };
        let (life, age) = (4.0 * next(), 0.3 * next());
        pool.push(FoamParticle { pos: pos.to_array(), vel: [0.0; 3], life, age, kind, id: 0 });
    }
    let foam = pool.view();

    // (best wall ms, CPU ms per run, the last picture)
    let time = |threads: usize, f: &(dyn Fn() -> froth::Result<froth::picture::Image> + Sync)| {
        let rayon = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        rayon.install(|| {
            let mut best = Duration::MAX;
            let mut img = None;
            let cpu0 = cpu_ms();
            for _ in 0..RUNS {
                let t = Instant::now();
                img = Some(f());
                best = best.min(t.elapsed());
            }
            let cpu = (cpu_ms() - cpu0) / RUNS as f64;
            (best.as_secs_f64() * 1e3, cpu, img.unwrap())
        })
    };
    for (name, opts) in [
        ("pixels, shaded", RenderOptions::default()),
        ("pixels, foam only", RenderOptions::foam_only()),
        ("nodes, shaded", RenderOptions { resolution: Resolution::Nodes, ..Default::default() }),
    ] {
        let (w1, wc, _) = time(1, &|| water_picture(&camera, &params, &maps, &opts));
        let (t1, c1, a) = time(1, &|| foam_picture(&camera, &params, &maps, &foam, &opts));
        let (t2, c2, b) = time(2, &|| foam_picture(&camera, &params, &maps, &foam, &opts));
        assert_eq!(a?.rgb, b?.rgb, "1 and 2 threads differ");
        println!(
            "{name}: water only {w1:.1} ms (CPU {wc:.0} ms); {FOAM} foam: 1 thread {t1:.1} ms \
             (CPU {c1:.0} ms), 2 threads {t2:.1} ms (CPU {c2:.0} ms); identical pictures"
        );
    }
    Ok(())
}

/// CPU time of the whole process so far in ms (user + system, in clock ticks of 10 ms).
fn cpu_ms() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let ticks: Vec<f64> =
        rest.split_whitespace().skip(11).take(2).filter_map(|t| t.parse().ok()).collect();
    ticks.iter().sum::<f64>() * 10.0
}
