//! Threaded projection and splat (DESIGN "Threads") on the current rayon pool.
//!
//! Projection splits the particles into chunks with disjoint output ranges and then closes the
//! gaps column by column, keeping particle order. Splat bins the projected particles by screen
//! tile with a counting sort per particle chunk (a footprint crossing a tile edge goes into
//! every tile it touches), then splats each band of tile rows in one task: tile by tile, the
//! tile's particles in increasing index order, clipped to the tile. The tile's 32×32 nodes of
//! every map stay in cache while its particles are splatted, and each node sees its particles
//! in the same order as in the single-threaded core, so the maps are bit-identical to
//! [`Workspace::project_and_splat`] for every thread count.

use froth_core::project::{ProjectConsts, ProjectStats, project_range};
use froth_core::splat::{SplatConsts, SplatParticle, SplatStats, splat_clipped};
use froth_core::{
    Camera, MapsMut, Params, Projected, ProjectedMut, Result, TILE, WaterView, Workspace,
};
use rayon::prelude::*;
use std::ops::Range;
use std::time::{Duration, Instant};

/// Particles per projection chunk (a multiple of the lane width).
const CHUNK: usize = 1 << 15;

/// Wall time of the last run, per stage.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageTimes {
    /// Projection including gap closing.
    pub project: Duration,
    /// Tile binning (counting sort).
    pub bin: Duration,
    /// Splat of all bands.
    pub splat: Duration,
}

/// Tile bins of one chunk of projected particles: the particles of tile t are
/// `order[start[t]..start[t + 1]]`, in increasing index order, copied with their velocity so
/// the splat streams through them.
#[derive(Debug, Default)]
struct ChunkBins {
    start: Vec<u32>,
    cursor: Vec<u32>,
    order: Vec<SplatParticle>,
}

/// Reusable scratch of the threaded driver; after the first frames it no longer allocates.
#[derive(Debug, Default)]
pub struct ProjectSplat {
    /// Stage times of the last [`ProjectSplat::run`].
    pub times: StageTimes,
    chunk_stats: Vec<ProjectStats>,
    bins: Vec<ChunkBins>,
}

impl ProjectSplat {
    /// An empty driver.
    pub fn new() -> Self {
        Self::default()
    }

    /// Projects `water` and splats it into `ws`'s maps on the current rayon pool (use
    /// `ThreadPool::install` to choose the thread count). Same results as
    /// [`Workspace::project_and_splat`], bit for bit.
    pub fn run(
        &mut self,
        ws: &mut Workspace,
        camera: &Camera,
        params: &Params,
        water: &WaterView,
    ) -> Result<(ProjectStats, SplatStats)> {
        water.check()?;
        ws.check(&camera.grid(), water.len())?;
        let pk = ProjectConsts::<f32>::new(camera, params)?;
        let sk = SplatConsts::<f32>::new(camera, params)?;
        let parts = ws.parts_mut();
        let mut projected = parts.projected;
        let t0 = Instant::now();
        let ps = self.project(&pk, water, &mut projected);
        *parts.projected_len = ps.kept as u64;
        let view = projected.view(ps.kept);
        let t1 = Instant::now();
        self.bin(&sk, &view, [water.vx, water.vy, water.vz]);
        let t2 = Instant::now();
        let tiles_y = sk.grid.tiles_y();
        let mut ss = splat_bands(&sk, parts.maps, 0..tiles_y, &self.bins);
        ss.particles = view.len();
        self.times = StageTimes { project: t1 - t0, bin: t2 - t1, splat: t2.elapsed() };
        Ok((ps, ss))
    }

    fn project(
        &mut self,
        k: &ProjectConsts<f32>,
        water: &WaterView,
        out: &mut ProjectedMut,
    ) -> ProjectStats {
        let n = water.len();
        let o = out.reborrow();
        let (xp, yp, zp, rp, dv, src) = (
            &mut o.xp[..n],
            &mut o.yp[..n],
            &mut o.zp[..n],
            &mut o.rp[..n],
            &mut o.dv[..n],
            &mut o.src[..n],
        );
        xp.par_chunks_mut(CHUNK)
            .zip(yp.par_chunks_mut(CHUNK))
            .zip(zp.par_chunks_mut(CHUNK))
            .zip(rp.par_chunks_mut(CHUNK))
            .zip(dv.par_chunks_mut(CHUNK))
            .zip(src.par_chunks_mut(CHUNK))
            .enumerate()
            .map(|(c, (((((xp, yp), zp), rp), dv), src))| {
                let start = c * CHUNK;
                let range = start..start + xp.len();
                project_range(k, water, range, &mut ProjectedMut { xp, yp, zp, rp, dv, src })
            })
            .collect_into_vec(&mut self.chunk_stats);
        // Close the gaps left by culled particles, one column per task.
        let stats = &self.chunk_stats;
        let total = stats.iter().fold(ProjectStats::default(), |a, s| a.merge(*s));
        let compact = |col: &mut [f32]| compact_column(col, stats);
        let o = out.reborrow();
        rayon::join(
            || rayon::join(|| compact(o.xp), || compact(o.yp)),
            || {
                rayon::join(
                    || rayon::join(|| compact(o.zp), || compact(o.rp)),
                    || rayon::join(|| compact(o.dv), || compact_column(o.src, stats)),
                )
            },
        );
        total
    }

    fn bin(&mut self, k: &SplatConsts<f32>, p: &Projected, velocity: [&[f32]; 3]) {
        let chunks = p.len().div_ceil(CHUNK).max(1);
        self.bins.resize_with(chunks, ChunkBins::default);
        self.bins.truncate(chunks);
        self.bins.par_iter_mut().enumerate().for_each(|(c, bins)| {
            let range = c * CHUNK..((c + 1) * CHUNK).min(p.len());
            bin_chunk(k, p, velocity, range, bins);
        });
    }
}

/// The tiles a footprint's bounding box touches: (tx0..=tx1, ty0..=ty1).
#[inline]
fn tile_rect(
    k: &SplatConsts<f32>,
    p: &Projected,
    i: usize,
) -> Option<(usize, usize, usize, usize)> {
    let (i0, i1) = k.node_span(p.xp[i], p.rp[i], 0, k.grid.nx - 1)?;
    let (j0, j1) = k.node_span(p.yp[i], p.rp[i], 0, k.grid.ny - 1)?;
    Some((i0 / TILE, i1 / TILE, j0 / TILE, j1 / TILE))
}

fn bin_chunk(
    k: &SplatConsts<f32>,
    p: &Projected,
    velocity: [&[f32]; 3],
    range: Range<usize>,
    bins: &mut ChunkBins,
) {
    let tiles_x = k.grid.tiles_x();
    let tiles = tiles_x * k.grid.tiles_y();
    bins.start.clear();
    bins.start.resize(tiles + 1, 0);
    for i in range.clone() {
        if let Some((tx0, tx1, ty0, ty1)) = tile_rect(k, p, i) {
            for ty in ty0..=ty1 {
                for c in &mut bins.start[ty * tiles_x + tx0 + 1..=ty * tiles_x + tx1 + 1] {
                    *c += 1;
                }
            }
        }
    }
    for t in 0..tiles {
        bins.start[t + 1] += bins.start[t];
    }
    bins.cursor.clear();
    bins.cursor.extend_from_slice(&bins.start[..tiles]);
    bins.order.clear();
    bins.order.resize(bins.start[tiles] as usize, SplatParticle::default());
    for i in range {
        if let Some((tx0, tx1, ty0, ty1)) = tile_rect(k, p, i) {
            let particle = SplatParticle::gather(p, velocity, i);
            for ty in ty0..=ty1 {
                for n in &mut bins.cursor[ty * tiles_x + tx0..=ty * tiles_x + tx1] {
                    bins.order[*n as usize] = particle;
                    *n += 1;
                }
            }
        }
    }
}

fn compact_column<T: Copy>(col: &mut [T], chunks: &[ProjectStats]) {
    let mut to = 0;
    for (c, s) in chunks.iter().enumerate() {
        let from = c * CHUNK;
        if from != to {
            col.copy_within(from..from + s.kept, to);
        }
        to += s.kept;
    }
}

/// Splats tile rows `rows` (the band `maps` covers), halving the band into parallel tasks down
/// to one tile row each.
fn splat_bands(
    k: &SplatConsts<f32>,
    mut maps: MapsMut,
    rows: Range<usize>,
    bins: &[ChunkBins],
) -> SplatStats {
    if rows.len() > 1 {
        let mid = rows.start + rows.len() / 2;
        let (lo, hi) = maps.split_at_tile_row(mid - rows.start);
        let (a, b) = rayon::join(
            || splat_bands(k, lo, rows.start..mid, bins),
            || splat_bands(k, hi, mid..rows.end, bins),
        );
        return a.merge(b);
    }
    maps.clear_occupied();
    let mut stats = SplatStats::default();
    let tiles_x = k.grid.tiles_x();
    for tx in 0..tiles_x {
        let t = rows.start * tiles_x + tx;
        let cols = (tx * TILE, tx * TILE + TILE - 1);
        for b in bins {
            for particle in &b.order[b.start[t] as usize..b.start[t + 1] as usize] {
                splat_clipped(k, particle, cols, &mut maps, &mut stats);
            }
        }
    }
    stats.tiles_occupied = maps.occupied_tiles();
    stats
}
