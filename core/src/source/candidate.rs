//! Candidate mask (METHOD §3 eq. 6, §13): see the [module docs](super).
//!
//! Only occupied tiles are computed. Stale values cannot survive: the stage writes every node
//! of every occupied tile, and clears the nodes of each tile whose candidate bit (kept in the
//! output's own bitset) was set by an earlier frame but whose occupancy bit is now off.
//! Invariant between frames: a tile whose candidate bit is clear has an all-zero mask, so a
//! mask and bitset zeroed once ([`CandidateMut::clear_all`]) stay exact frame after frame.

use super::{SourceConsts, SourceInput};
use crate::error::{Error, Result};
use crate::grid::{ScreenGrid, TILE};
use crate::lane::{Lane, Wide};
use crate::params::Params;

/// What the candidate stage did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CandidateStats {
    /// Candidate nodes.
    pub candidates: usize,
    /// Nodes tested (the nodes of the occupied tiles).
    pub nodes_tested: usize,
    /// Occupied tiles computed.
    pub tiles_computed: usize,
    /// Tiles skipped as empty.
    pub tiles_skipped: usize,
    /// Stale tiles (candidates last frame, empty now) cleared.
    pub tiles_cleared: usize,
    /// Tiles holding at least one candidate.
    pub candidate_tiles: usize,
}

/// The candidate mask: one byte per node (1 = candidate, 0 = not), row-major, and a bitset of
/// the tiles holding a candidate (layout of [`crate::Maps::tiles`]).
#[derive(Debug)]
pub struct CandidateMut<'a> {
    grid: ScreenGrid,
    /// The mask, `grid.nodes()` bytes.
    pub mask: &'a mut [u8],
    /// The candidate-tile bitset, `grid.tile_words()` words.
    pub tiles: &'a mut [u64],
}

/// Read-only view of a candidate mask.
#[derive(Clone, Copy, Debug)]
pub struct Candidates<'a> {
    /// The grid.
    pub grid: ScreenGrid,
    /// One byte per node (1 = candidate).
    pub mask: &'a [u8],
    /// Bit of tile (tx, ty) set iff it holds a candidate.
    pub tiles: &'a [u64],
}

impl Candidates<'_> {
    /// Whether tile (tx, ty) holds a candidate (false outside the grid).
    #[inline]
    pub fn tile_has_candidate(&self, tx: usize, ty: usize) -> bool {
        tx < self.grid.tiles_x()
            && ty < self.grid.tiles_y()
            && self.tiles[ty * self.grid.tile_words_per_row() + tx / 64] >> (tx % 64) & 1 == 1
    }
}

impl<'a> CandidateMut<'a> {
    /// A candidate mask over `mask` (≥ `grid.nodes()` bytes) and `tiles` (≥
    /// `grid.tile_words()` words), zeroed. Keep it across frames (see the module docs).
    pub fn new(grid: ScreenGrid, mask: &'a mut [u8], tiles: &'a mut [u64]) -> Result<Self> {
        let mut c = Self::resume(grid, mask, tiles)?;
        c.clear_all();
        Ok(c)
    }

    /// A candidate mask over buffers that already hold this stage's output of an earlier frame
    /// (or zeros), without clearing them: the way to keep the mask in memory across frames when
    /// the view itself cannot be kept. Any other content breaks the stale-tile invariant of the
    /// module docs.
    pub fn resume(grid: ScreenGrid, mask: &'a mut [u8], tiles: &'a mut [u64]) -> Result<Self> {
        let (n, w) = (grid.nodes(), grid.tile_words());
        if mask.len() < n {
            return Err(Error::BufferTooSmall {
                buffer: "candidate mask",
                needed: n,
                got: mask.len(),
            });
        }
        if tiles.len() < w {
            return Err(Error::BufferTooSmall {
                buffer: "candidate tiles",
                needed: w,
                got: tiles.len(),
            });
        }
        Ok(Self { grid, mask: &mut mask[..n], tiles: &mut tiles[..w] })
    }

    /// A shorter-lived handle on the same buffers.
    pub fn reborrow(&mut self) -> CandidateMut<'_> {
        CandidateMut { grid: self.grid, mask: self.mask, tiles: self.tiles }
    }

    /// The grid.
    pub fn grid(&self) -> ScreenGrid {
        self.grid
    }

    /// Zeroes the mask and the bitset.
    pub fn clear_all(&mut self) {
        self.mask.fill(0);
        self.tiles.fill(0);
    }

    /// Read-only view.
    pub fn view(&self) -> Candidates<'_> {
        Candidates { grid: self.grid, mask: self.mask, tiles: self.tiles }
    }
}

/// `clamp(M, 0, 1)` per lane, NaN → 0 (METHOD §13).
#[inline(always)]
pub(crate) fn clamp_control<L: Lane>(m: L) -> L {
    let (zero, one) = (L::splat(0.0), L::splat(1.0));
    let m = L::select(m.gt(zero), m, zero);
    L::select(m.gt(one), one, m)
}

/// δ_ij = δ / max(clamp(M, 0, 1), ε) per lane.
#[inline(always)]
pub(crate) fn node_threshold<L: Lane>(k: &SourceConsts<f32>, m: L) -> L {
    let m = clamp_control(m);
    let eps = L::splat(k.control_epsilon);
    L::splat(k.delta) / L::select(m.gt(eps), m, eps)
}

/// Computes the candidate mask of METHOD eq. 6 (fast path; see the module docs).
pub fn candidate_mask(
    params: &Params,
    input: &SourceInput,
    out: &mut CandidateMut,
) -> Result<CandidateStats> {
    let g = input.maps.grid;
    let k = SourceConsts::<f32>::new(params, g.spacing)?;
    k.check_input(input)?;
    if out.grid != g {
        return Err(Error::WorkspaceMismatch { what: "screen grid of the candidate mask" });
    }
    let mut stats = CandidateStats::default();
    let wpr = g.tile_words_per_row();
    for ty in 0..g.tiles_y() {
        for tx in 0..g.tiles_x() {
            let (word, bit) = (ty * wpr + tx / 64, 1u64 << (tx % 64));
            let was = out.tiles[word] & bit != 0;
            let (i0, i1) = (tx * TILE, ((tx + 1) * TILE).min(g.nx));
            let (j0, j1) = (ty * TILE, ((ty + 1) * TILE).min(g.ny));
            if input.maps.tile_occupied(tx, ty) {
                let mut n = 0;
                for j in j0..j1 {
                    n += mask_row(&k, input, j * g.nx + i0, j * g.nx + i1, out.mask);
                }
                stats.tiles_computed += 1;
                stats.nodes_tested += (i1 - i0) * (j1 - j0);
                stats.candidates += n;
                if n > 0 {
                    out.tiles[word] |= bit;
                    stats.candidate_tiles += 1;
                } else {
                    out.tiles[word] &= !bit;
                }
            } else {
                stats.tiles_skipped += 1;
                if was {
                    for j in j0..j1 {
                        out.mask[j * g.nx + i0..j * g.nx + i1].fill(0);
                    }
                    out.tiles[word] &= !bit;
                    stats.tiles_cleared += 1;
                }
            }
        }
    }
    Ok(stats)
}

/// Masks nodes `a..b` (one tile row span); returns the candidates.
fn mask_row(
    k: &SourceConsts<f32>,
    input: &SourceInput,
    a: usize,
    b: usize,
    mask: &mut [u8],
) -> usize {
    let mut n = 0;
    let mut i = a;
    while i + <Wide as Lane>::WIDTH <= b {
        n += mask_lanes::<Wide>(k, input, i, mask);
        i += <Wide as Lane>::WIDTH;
    }
    while i < b {
        n += mask_lanes::<f32>(k, input, i, mask);
        i += 1;
    }
    n
}

#[inline(always)]
fn mask_lanes<L: Lane>(
    k: &SourceConsts<f32>,
    input: &SourceInput,
    at: usize,
    mask: &mut [u8],
) -> usize {
    let z = L::load(&input.maps.depth[at..]);
    let d = L::load(&input.maps.accel[at..]);
    let thr = match input.control {
        Some(m) => node_threshold(k, L::load(&m[at..])),
        None => L::splat(k.delta),
    };
    let mut c = z.finite() & d.finite() & d.gt(thr);
    if k.use_curvature {
        // check_input guarantees the map when δ_κ > 0.
        let h = L::load(&input.curvature.unwrap_or(&[])[at..]);
        let zero = L::splat(0.0);
        let abs = L::select(h.lt(zero), zero - h, h);
        c = c & abs.gt(L::splat(k.curvature_threshold));
    }
    let bits = L::bits(c);
    for (lane, m) in mask[at..at + L::WIDTH].iter_mut().enumerate() {
        *m = (bits >> lane & 1) as u8;
    }
    bits.count_ones() as usize
}
