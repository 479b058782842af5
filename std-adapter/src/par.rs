//! Threaded projection and splat (DESIGN "Threads") on the current rayon pool.
//!
//! Projection splits the particles into chunks with disjoint output ranges; each chunk task
//! projects its particles and, while they are still in cache, bins the kept ones by tile row
//! (a band of [`TILE`] node rows; a footprint crossing a band edge goes into both), copying
//! the four floats the splat reads. The gaps culled particles leave between chunks are then
//! closed column by column, keeping particle order. Splat runs one task per tile row: the
//! band's particles chunk by chunk, so in increasing index order, into the band's depth map
//! and a winner map of particle ids; D and velocity are filled in from the winners once the
//! band is done (see `froth_core::splat::splat_winners`). The band's maps stay in cache while
//! its particles are splatted, and each node sees its particles in the same order as in the
//! single-threaded core, so the maps are bit-identical to [`Workspace::project_and_splat`]
//! for every thread count.

use froth_core::project::{ProjectConsts, ProjectStats, project_range};
use froth_core::splat::{
    NO_WINNER, SplatConsts, SplatParticle, SplatStats, footprints, resolve_winners, splat_winners,
};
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
    /// Projection and tile-row binning (one fused pass per particle chunk).
    pub project: Duration,
    /// Closing the gaps culled particles left between the chunks' outputs.
    pub compact: Duration,
    /// Splat of all bands, including filling D and velocity in from the winner maps.
    pub splat: Duration,
}

/// Tile-row bins of one chunk of projected particles: `rows[ty]` holds, in increasing index
/// order, the particles whose footprint reaches tile row `ty`, with id = chunk × [`CHUNK`] +
/// the particle's position in the chunk's output.
#[derive(Debug, Default)]
struct ChunkBins {
    rows: Vec<Vec<SplatParticle>>,
}

/// Reusable scratch of the threaded driver; after the first frames it no longer allocates.
#[derive(Debug, Default)]
pub struct ProjectSplat {
    /// Stage times of the last [`ProjectSplat::run`].
    pub times: StageTimes,
    chunk_stats: Vec<ProjectStats>,
    bins: Vec<ChunkBins>,
    /// Compacted index of each chunk's first kept particle.
    chunk_start: Vec<usize>,
    /// Winner ids per node, [`NO_WINNER`] between frames.
    winners: Vec<u32>,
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
        self.project_and_bin(&pk, &sk, water, &mut projected);
        let t1 = Instant::now();
        let ps = self.compact(&mut projected);
        *parts.projected_len = ps.kept as u64;
        let view = projected.view(ps.kept);
        let t2 = Instant::now();
        let nodes = sk.grid.nodes();
        if self.winners.len() != nodes {
            self.winners.clear();
            self.winners.resize(nodes, NO_WINNER);
        }
        let tiles_y = sk.grid.tiles_y();
        let velocity = [water.vx, water.vy, water.vz];
        let band =
            Band { k: &sk, bins: &self.bins, chunk_start: &self.chunk_start, view, velocity };
        let mut ss = band.splat(parts.maps, &mut self.winners, 0..tiles_y);
        ss.particles = view.len();
        self.times = StageTimes { project: t1 - t0, compact: t2 - t1, splat: t2.elapsed() };
        Ok((ps, ss))
    }

    fn project_and_bin(
        &mut self,
        k: &ProjectConsts<f32>,
        sk: &SplatConsts<f32>,
        water: &WaterView,
        out: &mut ProjectedMut,
    ) {
        let n = water.len();
        let chunks = n.div_ceil(CHUNK);
        self.bins.resize_with(chunks, ChunkBins::default);
        self.bins.truncate(chunks);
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
            .zip(self.bins.par_iter_mut())
            .enumerate()
            .map(|(c, ((((((xp, yp), zp), rp), dv), src), bins))| {
                let start = c * CHUNK;
                let range = start..start + xp.len();
                let mut chunk = ProjectedMut { xp, yp, zp, rp, dv, src };
                let s = project_range(k, water, range, &mut chunk);
                bin_chunk(sk, &chunk.view(s.kept), (c * CHUNK) as u32, bins);
                s
            })
            .collect_into_vec(&mut self.chunk_stats);
    }

    /// Closes the gaps between the chunks' outputs, one column per task.
    fn compact(&mut self, out: &mut ProjectedMut) -> ProjectStats {
        let stats = &self.chunk_stats;
        self.chunk_start.clear();
        let mut total = ProjectStats::default();
        for s in stats {
            self.chunk_start.push(total.kept);
            total = total.merge(*s);
        }
        if stats.iter().rev().skip(1).all(|s| s.kept == CHUNK) {
            // Nothing culled before the last chunk: no gaps.
            return total;
        }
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
}

/// Bins the kept particles `p` of one chunk by tile row; `id0` is the id of `p`'s first.
fn bin_chunk(k: &SplatConsts<f32>, p: &Projected, id0: u32, bins: &mut ChunkBins) {
    let tiles_y = k.grid.tiles_y();
    bins.rows.resize_with(tiles_y, Vec::new);
    bins.rows.truncate(tiles_y);
    for r in &mut bins.rows {
        r.clear();
    }
    footprints(k, p, 0..p.len(), |e| {
        let e = SplatParticle { id: id0 + e.id, ..e };
        for row in &mut bins.rows[e.j0 as usize / TILE..=e.j1 as usize / TILE] {
            row.push(e);
        }
    });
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

/// What every band task reads.
#[derive(Clone, Copy)]
struct Band<'a> {
    k: &'a SplatConsts<f32>,
    bins: &'a [ChunkBins],
    chunk_start: &'a [usize],
    view: Projected<'a>,
    velocity: [&'a [f32]; 3],
}

impl Band<'_> {
    /// Splats tile rows `rows` (the band `maps` and `winners` cover), halving the band into
    /// parallel tasks down to one tile row each.
    fn splat(&self, mut maps: MapsMut, winners: &mut [u32], rows: Range<usize>) -> SplatStats {
        if rows.len() > 1 {
            let mid = rows.start + rows.len() / 2;
            let (lo, hi) = maps.split_at_tile_row(mid - rows.start);
            let (wlo, whi) = winners.split_at_mut(lo.rows * self.k.grid.nx);
            let (a, b) = rayon::join(
                || self.splat(lo, wlo, rows.start..mid),
                || self.splat(hi, whi, mid..rows.end),
            );
            return a.merge(b);
        }
        maps.clear_occupied();
        let mut stats = SplatStats::default();
        for b in self.bins {
            if let Some(row) = b.rows.get(rows.start) {
                splat_winners(self.k, row, &mut maps, winners, &mut stats);
            }
        }
        let (view, [vx, vy, vz]) = (self.view, self.velocity);
        resolve_winners(&mut maps, winners, |id| {
            let id = id as usize;
            let p = self.chunk_start[id / CHUNK] + id % CHUNK;
            let s = view.src[p] as usize;
            (view.dv[p], [vx[s], vy[s], vz[s]])
        });
        stats.tiles_occupied = maps.occupied_tiles();
        stats
    }
}
