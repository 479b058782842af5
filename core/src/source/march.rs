//! Marching squares over the candidate mask (METHOD §4 "Recommended implementation"); the
//! rules (cases, saddles, rim cells, edge vertices, rejection, overflow) are in the
//! [module docs](super).
//!
//! Cells are visited in row-major order (j, then i), so the triangle order and ids are
//! deterministic. A cell is skipped without reading the mask when none of the tiles holding
//! its corners has a candidate; the skip is decided once per tile column and cell row, and
//! runs of 7 empty cells are skipped with one 8-byte test per mask row.
//!
//! Speed (the stage must stay bit-identical to the reference, so only the work per cell
//! changes, never an operation):
//!
//! - **Runs of full cells** (case 15, the bulk of any candidate region) go through
//!   `full_run`: `Wide` lanes over 8 consecutive cells compute both triangles of each (depth
//!   span, area, the corner means), and when none of the 16 is rejected and the buffer has
//!   room they are staged in one go; otherwise those cells run one at a time.
//! - **Other cases** run through `cell_case::<CASE>`, one instance per case, so the polygon
//!   table, the inside tests and every corner index are constants and the corner values live
//!   in registers (a `Cell` built with scalar stores and read back through variable indices
//!   stalled on store forwarding).
//! - **Output** is staged column-wise on the stack and copied to the triangle columns 64
//!   triangles at a time. Marching squares writes the screen vertices and attributes only;
//!   the world vertices are written by back-projection.
//! - **Threads** ([`march_with`]): the cell rows are cut into bands of about equal candidate
//!   work, each band marches into its own share of the buffer (as large as the case table's
//!   bound on its triangles, counted 8 cells at a time in the bytes of a u64) on its own task,
//!   and the shares are closed up in band order, which is row order. On 2 threads this took
//!   the built-in scene's march from 4.8–5.6 to 2.9–4.1 ms (criterion `sources_scene`,
//!   benches/RESULTS.md).

use super::candidate::{clamp_control, node_threshold};
use super::triangles::Triangle;
use super::{Candidates, SourceConsts, SourceInput, TrianglesMut};
use crate::error::{Error, Result};
use crate::grid::TILE;
use crate::lane::{Lane, Wide};
use crate::params::Params;
use crate::pipeline::{Runner, Serial};
use core::ops::Range;

/// What marching squares did. `generated = depth_rejected + made` and
/// `made = stored + overflowed`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct MarchStats {
    /// Cells whose case was read (cells of candidate-free tiles are skipped unread).
    pub cells_tested: usize,
    /// Triangles the case table produced.
    pub generated: usize,
    /// Rejected: vertex depths span more than z_max.
    pub depth_rejected: usize,
    /// Accepted triangles.
    pub made: usize,
    /// Accepted triangles stored in the buffer.
    pub stored: usize,
    /// Accepted triangles that did not fit (uniformly thinned, see the module docs).
    pub overflowed: usize,
}

impl MarchStats {
    /// Sums the counts of disjoint parts of the cells.
    pub fn merge(self, o: Self) -> Self {
        Self {
            cells_tested: self.cells_tested + o.cells_tested,
            generated: self.generated + o.generated,
            depth_rejected: self.depth_rejected + o.depth_rejected,
            made: self.made + o.made,
            stored: self.stored + o.stored,
            overflowed: self.overflowed + o.overflowed,
        }
    }
}

/// Corner offsets (di, dj) of c0..c3.
pub(crate) const CORNER: [(usize, usize); 4] = [(0, 0), (1, 0), (1, 1), (0, 1)];

/// Inside polygons per case: vertex slots 0–3 = corners c0–c3, 4–7 = edge vertices e0–e3
/// (e_k on c_k–c_{k+1}); `u8::MAX` pads. Saddles 5 and 10 list the joined hexagon.
const POLYGON: [[u8; 6]; 16] = {
    const X: u8 = u8::MAX;
    [
        [X, X, X, X, X, X],
        [0, 4, 7, X, X, X],
        [1, 5, 4, X, X, X],
        [0, 1, 5, 7, X, X],
        [2, 6, 5, X, X, X],
        [0, 4, 5, 2, 6, 7],
        [1, 2, 6, 4, X, X],
        [0, 1, 2, 6, 7, X],
        [3, 7, 6, X, X, X],
        [0, 4, 6, 3, X, X],
        [1, 5, 6, 3, 7, 4],
        [0, 1, 5, 6, 3, X],
        [2, 3, 7, 5, X, X],
        [0, 4, 5, 2, 3, X],
        [1, 2, 3, 7, 4, X],
        [0, 1, 2, 3, X, X],
    ]
};

/// Number of vertices of `POLYGON[case]`.
const fn poly_len(case: usize) -> usize {
    let mut n = 0;
    while n < 6 && POLYGON[case][n] != u8::MAX {
        n += 1;
    }
    n
}

/// One polygon vertex: (x, y, z') and the corner it is (4: an edge vertex).
#[derive(Clone, Copy)]
struct Vert {
    x: f32,
    y: f32,
    z: f32,
    corner: usize,
}

/// The four corners of a cell. Every kernel below is instantiated per case, so every index
/// into these arrays is a constant and the values live in registers (building them in memory
/// with scalar stores and reading them back wider stalled on store forwarding).
#[derive(Clone, Copy)]
struct Cell {
    x: [f32; 4],
    y: [f32; 4],
    z: [f32; 4],
    d: [f32; 4],
    f: [f32; 4],
    m: [f32; 4],
    v: [[f32; 3]; 4],
}

/// Triangles staged in a [`Sink`] before they are copied to the columns.
const CHUNK: usize = 64;

/// f32 columns a [`Sink`] stages: 9 screen coordinates, area, d̄, M̄ and 3 velocity.
const STAGED: usize = 15;

/// Where accepted triangles go: store while there is room (first pass) or keep the uniform
/// subsample of the second pass. Kept triangles are staged column-wise on the stack and copied
/// to the output [`CHUNK`] at a time (15 scattered bounds-checked stores per triangle into
/// separate columns cost more than the rest of a full cell).
struct Sink<'s, 'a> {
    out: &'s mut TrianglesMut<'a>,
    made: usize,
    stored: usize,
    plan: Option<(u128, u128)>,
    staged: usize,
    buf: [[f32; CHUNK]; STAGED],
}

impl<'s, 'a> Sink<'s, 'a> {
    fn new(out: &'s mut TrianglesMut<'a>, plan: Option<(u128, u128)>) -> Self {
        Self { out, made: 0, stored: 0, plan, staged: 0, buf: [[0.0; CHUNK]; STAGED] }
    }

    #[inline(always)]
    fn accept(&mut self, t: &Triangle) {
        let c = self.made;
        self.made += 1;
        let keep = match self.plan {
            None => self.stored < self.out.capacity(),
            Some((made, cap)) => {
                let c = c as u128;
                (c + 1) * cap / made > c * cap / made
            }
        };
        if keep {
            // `staged` < CHUNK always; the mask lets the compiler see it.
            let n = self.staged & (CHUNK - 1);
            let b = &mut self.buf;
            for k in 0..3 {
                for c in 0..3 {
                    b[3 * k + c][n] = t.screen[k][c];
                }
                b[12 + k][n] = t.vel[k];
            }
            b[9][n] = t.area;
            b[10][n] = t.accel;
            b[11][n] = t.control;
            self.staged = n + 1;
            self.stored += 1;
            if self.staged == CHUNK {
                self.flush();
            }
        }
    }

    /// Whether `n` more triangles can be staged without a capacity or thinning decision.
    #[inline(always)]
    fn can_take(&self, n: usize) -> bool {
        self.plan.is_none() && self.stored + n <= self.out.capacity()
    }

    /// Stages `L::WIDTH` cells' triangle pairs: lane k of `cols[c][0]` then of `cols[c][1]`.
    /// The caller checked [`Sink::can_take`].
    #[inline(always)]
    fn stage_pairs<L: Lane>(&mut self, cols: &[[L; 2]; STAGED]) {
        let w = L::WIDTH;
        if self.staged + 2 * w > CHUNK {
            self.flush();
        }
        let n = self.staged;
        let mut tmp = [[0.0f32; 8]; 2];
        for (c, pair) in cols.iter().enumerate() {
            pair[0].store(&mut tmp[0][..]);
            pair[1].store(&mut tmp[1][..]);
            let dst = &mut self.buf[c][n..n + 2 * w];
            for l in 0..w {
                dst[2 * l] = tmp[0][l];
                dst[2 * l + 1] = tmp[1][l];
            }
        }
        self.staged += 2 * w;
        self.stored += 2 * w;
        self.made += 2 * w;
        if self.staged == CHUNK {
            self.flush();
        }
    }

    /// Copies the staged triangles to their storage indices (ids = the indices).
    #[inline(never)]
    fn flush(&mut self) {
        let n = self.staged;
        let at = self.stored - n;
        let o = &mut *self.out;
        let b = &self.buf;
        for k in 0..3 {
            for c in 0..3 {
                o.screen[k][c][at..at + n].copy_from_slice(&b[3 * k + c][..n]);
            }
            o.vel[k][at..at + n].copy_from_slice(&b[12 + k][..n]);
        }
        o.area[at..at + n].copy_from_slice(&b[9][..n]);
        o.accel[at..at + n].copy_from_slice(&b[10][..n]);
        o.control[at..at + n].copy_from_slice(&b[11][..n]);
        for (r, id) in o.id[at..at + n].iter_mut().enumerate() {
            *id = (at + r) as u32;
        }
        self.staged = 0;
    }
}

/// Triangulates the candidate region (fast path; see the module docs). `candidates` must come
/// from [`super::candidate_mask`] on the same input and parameters.
pub fn march(
    params: &Params,
    input: &SourceInput,
    candidates: &Candidates,
    out: &mut TrianglesMut,
) -> Result<MarchStats> {
    march_with(&mut Serial, params, input, candidates, out)
}

/// Most bands [`march_with`] cuts the cell rows into.
const MAX_BANDS: usize = 8;

/// Row bands whose candidates [`march_bands`] counts to cut its bands at about equal work.
const FINE_BANDS: usize = 64;

/// [`march`] with the cell rows cut into up to 8 bands of about equal candidate work (one
/// per chunk of `runner`), one task each, every band marching into its own share of `out`,
/// as large as the case table's bound on the band's triangles. The bands' triangles are
/// closed up in band order, which is row order, so triangles, ids and counts are those of one
/// pass over the rows. When the case table's bound on the frame's triangles exceeds the
/// buffer, the march runs on one thread (where a frame that overflows is thinned as a
/// whole).
pub fn march_with<R: Runner>(
    runner: &mut R,
    params: &Params,
    input: &SourceInput,
    candidates: &Candidates,
    out: &mut TrianglesMut,
) -> Result<MarchStats> {
    let g = input.maps.grid;
    let k = SourceConsts::<f32>::new(params, g.spacing)?;
    k.check_input(input)?;
    if candidates.grid != g {
        return Err(Error::WorkspaceMismatch { what: "screen grid of the candidate mask" });
    }
    if out.capacity() > u32::MAX as usize {
        return Err(Error::InvalidParam {
            name: "triangle capacity",
            value: out.capacity() as f64,
            expected: "at most 2³² − 1 (triangle ids are u32)",
        });
    }
    let rows = g.ny.saturating_sub(1);
    let bands = runner.chunks().clamp(1, MAX_BANDS).min(rows);
    if bands > 1
        && let Some(stats) = march_bands(runner, &k, input, candidates, out, bands)
    {
        return Ok(stats);
    }
    let mut stats = MarchStats::default();
    let mut sink = Sink::new(out, None);
    march_cells(&k, input, candidates, 0..rows, &mut sink, &mut stats);
    sink.flush();
    let (made, cap) = (sink.made, sink.out.capacity());
    if made > cap {
        sink = Sink::new(sink.out, Some((made as u128, cap as u128)));
        march_cells(&k, input, candidates, 0..rows, &mut sink, &mut MarchStats::default());
        sink.flush();
        debug_assert_eq!((sink.made, sink.stored), (made, cap));
    }
    stats.made = made;
    stats.stored = sink.stored;
    stats.overflowed = made - sink.stored;
    sink.out.set_len(sink.stored);
    Ok(stats)
}

/// One band of [`march_with`]: its cell rows, output share and what it did.
struct Band<'a> {
    rows: Range<usize>,
    out: TrianglesMut<'a>,
    stats: MarchStats,
}

/// The banded pass of [`march_with`] over `bands` bands of cell rows, each writing into a
/// share of `out` as large as the most triangles its cells can make
/// ([`triangles_at_most`]), at the sum of the earlier bands' shares; then the shares are
/// closed up. `None`, leaving `out` to be overwritten, when the shares do not fit in `out`.
fn march_bands<R: Runner>(
    runner: &mut R,
    k: &SourceConsts<f32>,
    input: &SourceInput,
    cand: &Candidates,
    out: &mut TrianglesMut,
    bands: usize,
) -> Option<MarchStats> {
    // Bands of about equal candidate counts, cut between the fine bands of FINE_BANDS.
    let rows = input.maps.grid.ny - 1;
    let fine_rows = |f: usize| f * rows / FINE_BANDS..(f + 1) * rows / FINE_BANDS;
    let mut fine: [(Range<usize>, usize); FINE_BANDS] = core::array::from_fn(|f| (fine_rows(f), 0));
    runner.for_each(&mut fine, |(rows, n)| *n = triangles_at_most(cand, rows.clone()));
    let fine = fine.map(|(_, n)| n);
    let total: usize = fine.iter().sum();
    if total > out.capacity() {
        return None;
    }
    let (mut cut, mut share) = ([0usize; MAX_BANDS + 1], [0usize; MAX_BANDS]);
    let (mut b, mut sum) = (0, 0);
    for (f, &n) in fine.iter().enumerate() {
        if b + 1 < bands && f > cut[b] && sum * bands >= total * (b + 1) {
            b += 1;
            cut[b] = f;
        }
        share[b] += n;
        sum += n;
    }
    let bands = b + 1;
    cut[bands] = FINE_BANDS;
    let band_rows = |b: usize| cut[b] * rows / FINE_BANDS..cut[b + 1] * rows / FINE_BANDS;
    // Band b's triangles, at the sum of the earlier shares, move down to the sum of the
    // earlier bands' triangles.
    let mut moves: [(Range<usize>, usize); MAX_BANDS] = core::array::from_fn(|_| (0..0, 0));
    let mut stats = MarchStats::default();
    {
        let mut jobs: [Option<Band>; MAX_BANDS] = core::array::from_fn(|_| None);
        let mut rest = out.reborrow();
        for (b, job) in jobs.iter_mut().enumerate().take(bands) {
            let (mine, tail) = rest.split_at(share[b]);
            rest = tail;
            *job = Some(Band { rows: band_rows(b), out: mine, stats: MarchStats::default() });
        }
        runner.for_each(&mut jobs[..bands], |job| {
            if let Some(job) = job {
                let mut sink = Sink::new(&mut job.out, None);
                march_cells(k, input, cand, job.rows.clone(), &mut sink, &mut job.stats);
                sink.flush();
                (job.stats.made, job.stats.stored) = (sink.made, sink.stored);
            }
        });
        let mut from = 0;
        for ((job, &share), m) in jobs.iter().flatten().zip(&share).zip(&mut moves) {
            // Cannot happen (the shares bound what the cells make); if it did, the serial pass
            // would still give the right triangles.
            if job.stats.made > job.stats.stored {
                return None;
            }
            *m = (from..from + job.stats.made, stats.made);
            from += share;
            stats = stats.merge(job.stats);
        }
    }
    out.move_down(runner, &moves[1..bands], stats.stored);
    out.set_len(stats.stored);
    Some(stats)
}

/// Marching squares over the cell rows `rows` (cell row j has corners in node rows j, j + 1).
fn march_cells(
    k: &SourceConsts<f32>,
    input: &SourceInput,
    cand: &Candidates,
    rows: Range<usize>,
    sink: &mut Sink,
    stats: &mut MarchStats,
) {
    let g = input.maps.grid;
    if g.nx < 2 || g.ny < 2 {
        return;
    }
    let cells_x = g.nx - 1;
    let nx = g.nx;
    for j in rows {
        let (lo, hi, busy) = cell_row(cand, j);
        for tx in 0..g.tiles_x() {
            let (i0, i1) = (tx * TILE, ((tx + 1) * TILE).min(cells_x));
            if i0 >= i1 {
                continue;
            }
            let (a, b) = if busy(tx) {
                (i0, i1)
            } else if i1 == (tx + 1) * TILE && busy(tx + 1) {
                // Only the last cell has a corner in the next tile.
                (i1 - 1, i1)
            } else {
                continue;
            };
            stats.cells_tested += b - a;
            let mut i = a;
            while i < b {
                // Cells i..i + 7 (exclusive) have no candidate corner when nodes
                // i..=i + 7 of both rows are clear.
                if i + 8 <= b && i + 8 <= nx {
                    let w = |r: &[u8]| u64::from_le_bytes(r[i..i + 8].try_into().unwrap_or([1; 8]));
                    if w(lo) | w(hi) == 0 {
                        i += 7;
                        continue;
                    }
                }
                let case = cell_case_at(lo, hi, i);
                if case == 15 {
                    // A run of full cells: cell e is full while nodes e + 1 of both rows are.
                    let mut e = i + 1;
                    while e < b && lo[e + 1] != 0 && hi[e + 1] != 0 {
                        e += 1;
                    }
                    full_run(k, input, i, e, j, sink, stats);
                    i = e;
                } else {
                    march_cell(case, k, input, i, j, sink, stats);
                    i += 1;
                }
            }
        }
    }
}

/// Cell row j of the mask: its lower and upper node rows, and whether tile column tx of
/// either holds a candidate.
#[inline(always)]
fn cell_row<'a>(cand: &'a Candidates, j: usize) -> (&'a [u8], &'a [u8], impl Fn(usize) -> bool) {
    let (nx, ty0, ty1) = (cand.grid.nx, j / TILE, (j + 1) / TILE);
    let busy =
        move |tx: usize| cand.tile_has_candidate(tx, ty0) || cand.tile_has_candidate(tx, ty1);
    (&cand.mask[j * nx..(j + 1) * nx], &cand.mask[(j + 1) * nx..(j + 2) * nx], busy)
}

/// The case (bit q set iff corner c_q is a candidate) of cell i between the mask rows `lo`
/// (j) and `hi` (j + 1).
#[inline(always)]
fn cell_case_at(lo: &[u8], hi: &[u8], i: usize) -> usize {
    (lo[i] != 0) as usize
        | ((lo[i + 1] != 0) as usize) << 1
        | ((hi[i + 1] != 0) as usize) << 2
        | ((hi[i] != 0) as usize) << 3
}

/// The triangles the case table gives the cells of the cell rows `rows` (1, 2, 3 or 2 for 1,
/// 2 adjacent, 3 or 4 candidate corners, 4 for a saddle), counted 8 cells at a time in the
/// bytes of a u64 over the tiles that hold candidates: a bound on what marching squares
/// makes there (a separated saddle makes 2 of its 4, and the depth test rejects some), at a
/// small part of the march's cost.
fn triangles_at_most(cand: &Candidates, rows: Range<usize>) -> usize {
    const ONES: u64 = 0x0101_0101_0101_0101;
    let g = cand.grid;
    if g.nx < 2 || g.ny < 2 {
        return 0;
    }
    let (cells_x, nx) = (g.nx - 1, g.nx);
    // 1 in each byte of the 8 from i whose mask byte is not 0.
    let set = |r: &[u8], i: usize| {
        let w = u64::from_le_bytes(r[i..i + 8].try_into().unwrap_or([0; 8]));
        ((((w & (0x7f * ONES)) + 0x7f * ONES) | w) >> 7) & ONES
    };
    let mut n = 0;
    for j in rows {
        let (lo, hi, busy) = cell_row(cand, j);
        for tx in 0..g.tiles_x() {
            // Cells without a candidate corner count 0, so whole tile columns may be counted.
            if !(busy(tx) || busy(tx + 1)) {
                continue;
            }
            let (mut i, end) = (tx * TILE, ((tx + 1) * TILE).min(cells_x));
            while i + 8 <= end && i + 9 <= nx {
                let (a, b, c, d) = (set(lo, i), set(lo, i + 1), set(hi, i + 1), set(hi, i));
                // Bytes of at most 4: their sum is the top byte of the product.
                let corners = ((a + b + c + d).wrapping_mul(ONES) >> 56) as usize;
                let full = (a & b & c & d).count_ones() as usize;
                let saddles = ((a & c & !(b | d)) | (b & d & !(a | c))).count_ones() as usize;
                n += corners + 2 * saddles - 2 * full;
                i += 8;
            }
            for i in i..end {
                n += poly_len(cell_case_at(lo, hi, i)).saturating_sub(2);
            }
        }
    }
    n
}

/// One corner of a full cell: position, depth, d, M and velocity.
#[derive(Clone, Copy)]
struct Corner {
    x: f32,
    y: f32,
    z: f32,
    d: f32,
    m: f32,
    v: [f32; 3],
}

/// Cells `i0..i1` of row j, all of case 15 (every corner a candidate; the bulk of a candidate
/// region): triangles (c0, c1, c2) and (c0, c2, c3) of each, straight from the corners (no
/// edge vertices, so neither f nor δ_ij is needed), with the same operations as
/// [`cell_case`] in the same order. The right corners of a cell are the left ones of the next.
#[inline(never)]
fn full_run(
    k: &SourceConsts<f32>,
    input: &SourceInput,
    i0: usize,
    i1: usize,
    j: usize,
    sink: &mut Sink,
    stats: &mut MarchStats,
) {
    let m = &input.maps;
    let nx = m.grid.nx;
    let row = |j: usize| {
        let r = j * nx + i0..j * nx + i1 + 1;
        Row {
            z: &m.depth[r.clone()],
            d: &m.accel[r.clone()],
            vx: &m.vel_x[r.clone()],
            vy: &m.vel_y[r.clone()],
            vz: &m.vel_z[r.clone()],
            ctl: input.control.map(|c| &c[r]),
            y: j as f32 * k.spacing,
        }
    };
    let (lo, hi) = (row(j), row(j + 1));
    let cells = i1 - i0;
    let w = <Wide as Lane>::WIDTH;
    let mut q = 0;
    while q < cells {
        if q + w <= cells && sink.can_take(2 * w) && full_lanes::<Wide>(k, &lo, &hi, i0, q, sink) {
            stats.generated += 2 * w;
            q += w;
            continue;
        }
        // A lane was rejected, the sink is short of room, or this is the tail: one cell at a
        // time.
        let end = (q + w).min(cells);
        for c in q..end {
            let (xl, xr) = ((i0 + c) as f32 * k.spacing, (i0 + c + 1) as f32 * k.spacing);
            let (c0, c1) = (lo.corner(c, xl), lo.corner(c + 1, xr));
            let (c2, c3) = (hi.corner(c + 1, xr), hi.corner(c, xl));
            corner_triangle(k, [c0, c1, c2], sink, stats);
            corner_triangle(k, [c0, c2, c3], sink, stats);
        }
        q = end;
    }
}

/// `min` and `max` of three depths with the comparisons of [`emit_triangle`].
#[inline(always)]
fn span<L: Lane>(z0: L, z1: L, z2: L) -> L {
    let lo = L::select(z1.lt(z0), z1, z0);
    let lo = L::select(z2.lt(lo), z2, lo);
    let hi = L::select(z1.gt(z0), z1, z0);
    let hi = L::select(z2.gt(hi), z2, hi);
    hi - lo
}

/// The screen area of a triangle with the operations of [`emit_triangle`].
#[inline(always)]
fn area<L: Lane>(v: [[L; 2]; 3]) -> L {
    let cross =
        (v[1][0] - v[0][0]) * (v[2][1] - v[0][1]) - (v[2][0] - v[0][0]) * (v[1][1] - v[0][1]);
    let zero = L::splat(0.0);
    L::splat(0.5) * L::select(cross.lt(zero), zero - cross, cross)
}

/// Full cells `q..q + L::WIDTH` of a run (lane k = cell i0 + q + k): both triangles of every
/// cell, staged in cell order, with the operations of [`corner_triangle`]. Returns false, and
/// stages nothing, when a triangle is rejected (the caller then redoes the cells one by one).
#[inline(always)]
fn full_lanes<L: Lane>(
    k: &SourceConsts<f32>,
    lo: &Row,
    hi: &Row,
    i0: usize,
    q: usize,
    sink: &mut Sink,
) -> bool {
    let z0 = L::load(&lo.z[q..]);
    let z1 = L::load(&lo.z[q + 1..]);
    let z2 = L::load(&hi.z[q + 1..]);
    let z3 = L::load(&hi.z[q..]);
    let zmax = L::splat(k.depth_jump);
    let ok = span(z0, z1, z2).le(zmax) & span(z0, z2, z3).le(zmax);
    let all = if L::WIDTH == 32 { u32::MAX } else { (1u32 << L::WIDTH) - 1 };
    if L::bits(ok) != all {
        return false;
    }
    let h = L::splat(k.spacing);
    let xl = L::ramp((i0 + q) as f32) * h;
    let xr = L::ramp((i0 + q + 1) as f32) * h;
    let (y0, y1) = (L::splat(lo.y), L::splat(hi.y));
    let third = L::splat(3.0);
    let zero = L::splat(0.0);
    // (c0, c1, c2) and (c0, c2, c3) from corner values a, b, c, d.
    let mean =
        |a: L, b: L, c: L, d: L| [(((zero + a) + b) + c) / third, (((zero + a) + c) + d) / third];
    let at = |col: &[f32], o: usize| L::load(&col[q + o..]);
    let corners = |lc: &[f32], hc: &[f32]| mean(at(lc, 0), at(lc, 1), at(hc, 1), at(hc, 0));
    let one = L::splat(1.0);
    let ctl = |c: Option<&[f32]>, o: usize| c.map_or(one, |c| clamp_control(at(c, o)));
    let m = mean(ctl(lo.ctl, 0), ctl(lo.ctl, 1), ctl(hi.ctl, 1), ctl(hi.ctl, 0));
    let d = corners(lo.d, hi.d);
    let vx = corners(lo.vx, hi.vx);
    let vy = corners(lo.vy, hi.vy);
    let vz = corners(lo.vz, hi.vz);
    let area_a = area([[xl, y0], [xr, y0], [xr, y1]]);
    let area_b = area([[xl, y0], [xr, y1], [xl, y1]]);
    // Staged columns: screen (v0 x y z, v1 x y z, v2 x y z), area, d̄, M̄, v̄.
    let cols: [[L; 2]; STAGED] = [
        [xl, xl],
        [y0, y0],
        [z0, z0],
        [xr, xr],
        [y0, y1],
        [z1, z2],
        [xr, xl],
        [y1, y1],
        [z2, z3],
        [area_a, area_b],
        d,
        m,
        vx,
        vy,
        vz,
    ];
    sink.stage_pairs::<L>(&cols);
    true
}

/// The nodes of one row under a run of full cells.
struct Row<'r> {
    z: &'r [f32],
    d: &'r [f32],
    vx: &'r [f32],
    vy: &'r [f32],
    vz: &'r [f32],
    ctl: Option<&'r [f32]>,
    y: f32,
}

impl Row<'_> {
    #[inline(always)]
    fn corner(&self, q: usize, x: f32) -> Corner {
        let m = match self.ctl {
            Some(c) => clamp_control::<f32>(c[q]),
            None => 1.0,
        };
        Corner {
            x,
            y: self.y,
            z: self.z[q],
            d: self.d[q],
            m,
            v: [self.vx[q], self.vy[q], self.vz[q]],
        }
    }
}

/// A triangle of three candidate corners (see [`emit_triangle`]).
#[inline(always)]
fn corner_triangle(k: &SourceConsts<f32>, c: [Corner; 3], sink: &mut Sink, stats: &mut MarchStats) {
    let (z0, z1, z2) = (c[0].z, c[1].z, c[2].z);
    let lo = if z1 < z0 { z1 } else { z0 };
    let lo = if z2 < lo { z2 } else { lo };
    let hi = if z1 > z0 { z1 } else { z0 };
    let hi = if z2 > hi { z2 } else { hi };
    stats.generated += 1;
    if !(hi - lo <= k.depth_jump) {
        stats.depth_rejected += 1;
        return;
    }
    let cross = (c[1].x - c[0].x) * (c[2].y - c[0].y) - (c[2].x - c[0].x) * (c[1].y - c[0].y);
    let area = 0.5 * if cross < 0.0 { -cross } else { cross };
    let t = Triangle {
        screen: [[c[0].x, c[0].y, z0], [c[1].x, c[1].y, z1], [c[2].x, c[2].y, z2]],
        area,
        accel: (((0.0f32 + c[0].d) + c[1].d) + c[2].d) / 3.0,
        control: (((0.0f32 + c[0].m) + c[1].m) + c[2].m) / 3.0,
        vel: [
            (((0.0f32 + c[0].v[0]) + c[1].v[0]) + c[2].v[0]) / 3.0,
            (((0.0f32 + c[0].v[1]) + c[1].v[1]) + c[2].v[1]) / 3.0,
            (((0.0f32 + c[0].v[2]) + c[1].v[2]) + c[2].v[2]) / 3.0,
        ],
        ..Triangle::default()
    };
    sink.accept(&t);
}

/// Dispatches a non-empty case to its instance of [`cell_case`].
#[inline(always)]
fn march_cell(
    case: usize,
    k: &SourceConsts<f32>,
    input: &SourceInput,
    i: usize,
    j: usize,
    sink: &mut Sink,
    stats: &mut MarchStats,
) {
    macro_rules! dispatch {
        ($($c:literal)*) => {
            match case {
                $($c => cell_case::<$c>(k, input, i, j, sink, stats),)*
                _ => {}
            }
        };
    }
    dispatch!(1 2 3 4 5 6 7 8 9 10 11 12 13 14 15);
}

/// Cell (i, j) of case `CASE` (1..=15).
#[inline(never)]
fn cell_case<const CASE: usize>(
    k: &SourceConsts<f32>,
    input: &SourceInput,
    i: usize,
    j: usize,
    sink: &mut Sink,
    stats: &mut MarchStats,
) {
    let m = &input.maps;
    let nx = m.grid.nx;
    let base = j * nx + i;
    let idx = [base, base + 1, base + nx + 1, base + nx];
    let mut cell = Cell {
        x: [0.0; 4],
        y: [0.0; 4],
        z: [0.0; 4],
        d: [0.0; 4],
        f: [0.0; 4],
        m: [1.0; 4],
        v: [[0.0; 3]; 4],
    };
    for q in 0..4 {
        let n = idx[q];
        let (di, dj) = CORNER[q];
        cell.x[q] = (i + di) as f32 * k.spacing;
        cell.y[q] = (j + dj) as f32 * k.spacing;
        let (z, d) = (m.depth[n], m.accel[n]);
        let thr = match input.control {
            Some(c) => {
                let mc = c[n];
                cell.m[q] = clamp_control::<f32>(mc);
                node_threshold::<f32>(k, mc)
            }
            None => k.delta,
        };
        cell.z[q] = z;
        cell.d[q] = d;
        cell.f[q] = if z.is_finite() && d.is_finite() { d - thr } else { f32::NAN };
        if CASE >> q & 1 == 1 {
            cell.v[q] = [m.vel_x[n], m.vel_y[n], m.vel_z[n]];
        }
    }
    let c = &cell;
    let poly = &POLYGON[CASE];
    let saddle = CASE == 5 || CASE == 10;
    if !saddle || c.f[0] + c.f[1] + c.f[2] + c.f[3] > 0.0 {
        let n = const { poly_len(CASE) };
        let v0 = vert::<CASE>(c, poly[0]);
        for t in 1..n - 1 {
            emit_triangle(
                k,
                c,
                [v0, vert::<CASE>(c, poly[t]), vert::<CASE>(c, poly[t + 1])],
                sink,
                stats,
            );
        }
    } else {
        // Separated saddle: one corner triangle per candidate corner, in corner order.
        for q in 0..4 {
            if CASE >> q & 1 == 1 {
                let tri = POLYGON[1 << q];
                let v = [vert::<CASE>(c, tri[0]), vert::<CASE>(c, tri[1]), vert::<CASE>(c, tri[2])];
                emit_triangle(k, c, v, sink, stats);
            }
        }
    }
}

/// Polygon vertex `slot` of a cell of case `CASE`.
#[inline(always)]
fn vert<const CASE: usize>(c: &Cell, slot: u8) -> Vert {
    let s = slot as usize;
    if s < 4 {
        return Vert { x: c.x[s], y: c.y[s], z: c.z[s], corner: s };
    }
    let e = s - 4;
    let (a, b) = if CASE >> e & 1 == 1 { (e, (e + 1) % 4) } else { ((e + 1) % 4, e) };
    edge_vertex(c, a, b)
}

/// The edge vertex between candidate corner `a` and the other end `b`.
#[inline(always)]
fn edge_vertex(cell: &Cell, a: usize, b: usize) -> Vert {
    let (fa, fb) = (cell.f[a], cell.f[b]);
    let mut t = 0.5f32;
    if cell.z[b].is_finite() && fb <= 0.0 {
        let r = fa / (fa - fb);
        t = if r > 1.0 {
            1.0
        } else if r >= 0.0 {
            r
        } else {
            0.5
        };
    }
    let x = cell.x[a] + t * (cell.x[b] - cell.x[a]);
    let y = cell.y[a] + t * (cell.y[b] - cell.y[a]);
    let z = if cell.z[b] < cell.z[a] { cell.z[b] } else { cell.z[a] };
    Vert { x, y, z, corner: 4 }
}

#[inline(always)]
fn emit_triangle(
    k: &SourceConsts<f32>,
    cell: &Cell,
    v: [Vert; 3],
    sink: &mut Sink,
    stats: &mut MarchStats,
) {
    let (z0, z1, z2) = (v[0].z, v[1].z, v[2].z);
    let lo = if z1 < z0 { z1 } else { z0 };
    let lo = if z2 < lo { z2 } else { lo };
    let hi = if z1 > z0 { z1 } else { z0 };
    let hi = if z2 > hi { z2 } else { hi };
    let accepted = hi - lo <= k.depth_jump;
    stats.generated += 1;
    if !accepted {
        stats.depth_rejected += 1;
        return;
    }
    let cross = (v[1].x - v[0].x) * (v[2].y - v[0].y) - (v[2].x - v[0].x) * (v[1].y - v[0].y);
    let area = 0.5 * if cross < 0.0 { -cross } else { cross };
    let (mut n, mut d, mut m, mut vel) = (0usize, 0.0f32, 0.0f32, [0.0f32; 3]);
    for vk in &v {
        let q = vk.corner;
        if q < 4 {
            n += 1;
            d += cell.d[q];
            m += cell.m[q];
            for (s, v) in vel.iter_mut().zip(cell.v[q]) {
                *s += v;
            }
        }
    }
    let nf = n as f32;
    let t = Triangle {
        screen: [[v[0].x, v[0].y, v[0].z], [v[1].x, v[1].y, v[1].z], [v[2].x, v[2].y, v[2].z]],
        area,
        accel: d / nf,
        control: m / nf,
        vel: [vel[0] / nf, vel[1] / nf, vel[2] / nf],
        ..Triangle::default()
    };
    sink.accept(&t);
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::grid::ScreenGrid;
    use std::{vec, vec::Vec};

    /// The bound of [`triangles_at_most`] counted in bytes equals the case table summed cell by
    /// cell, on masks of every density with bytes other than 1 for candidates, and on row
    /// ranges of every length.
    #[test]
    fn the_triangle_bound_is_the_case_table_summed_over_the_cells() {
        let (nx, ny) = (83, 70);
        let grid = ScreenGrid { width: 164.0, height: 138.0, spacing: 2.0, nx, ny };
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        for density in [0u64, 3, 20, 50, 90, 100] {
            let mask: Vec<u8> = (0..nx * ny)
                .map(|_| {
                    seed ^= seed << 13;
                    seed ^= seed >> 7;
                    seed ^= seed << 17;
                    if seed % 100 < density { [1, 7, 255][(seed >> 32) as usize % 3] } else { 0 }
                })
                .collect();
            let mut tiles = vec![0u64; grid.tile_words()];
            for (n, &m) in mask.iter().enumerate() {
                let (tx, ty) = (n % nx / TILE, n / nx / TILE);
                tiles[ty * grid.tile_words_per_row() + tx / 64] |= ((m != 0) as u64) << (tx % 64);
            }
            let cand = Candidates { grid, mask: &mask, tiles: &tiles };
            let cells = |rows: Range<usize>| -> usize {
                let at = |i: usize, j: usize| (mask[j * nx + i] != 0) as usize;
                rows.flat_map(|j| (0..nx - 1).map(move |i| (i, j)))
                    .map(|(i, j)| {
                        let case = at(i, j)
                            | at(i + 1, j) << 1
                            | at(i + 1, j + 1) << 2
                            | at(i, j + 1) << 3;
                        poly_len(case).saturating_sub(2)
                    })
                    .sum()
            };
            for rows in [0..ny - 1, 0..1, 5..6, 31..33, 10..69, 40..40] {
                assert_eq!(
                    triangles_at_most(&cand, rows.clone()),
                    cells(rows.clone()),
                    "{density} % {rows:?}"
                );
            }
        }
    }
}
