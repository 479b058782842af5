//! Marching squares over the candidate mask (METHOD §4 "Recommended implementation"); the
//! rules (cases, saddles, rim cells, edge vertices, rejection, overflow) are in the
//! [module docs](super).
//!
//! Cells are visited in row-major order (j, then i), so the triangle order and ids are
//! deterministic. A cell is skipped without reading the mask when none of the tiles holding
//! its corners has a candidate; the skip is decided once per tile column and cell row.

use super::candidate::{clamp_control, node_threshold};
use super::triangles::Triangle;
use super::{Candidates, SourceConsts, SourceInput, TrianglesMut};
use crate::error::{Error, Result};
use crate::grid::TILE;
use crate::params::Params;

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

/// One polygon vertex: (x, y, z') and the corner it is, if any.
#[derive(Clone, Copy, Default)]
struct Vert {
    p: [f32; 3],
    corner: Option<usize>,
}

/// The four corners of a cell.
struct Cell {
    pos: [[f32; 2]; 4],
    z: [f32; 4],
    d: [f32; 4],
    f: [f32; 4],
    m: [f32; 4],
    v: [[f32; 3]; 4],
}

/// Where accepted triangles go: store while there is room (first pass) or keep the uniform
/// subsample of the second pass.
struct Sink<'s, 'a> {
    out: &'s mut TrianglesMut<'a>,
    made: usize,
    stored: usize,
    plan: Option<(u128, u128)>,
}

impl Sink<'_, '_> {
    fn accept(&mut self, t: &mut Triangle) {
        let c = self.made as u128;
        self.made += 1;
        let keep = match self.plan {
            None => self.stored < self.out.capacity(),
            Some((made, cap)) => (c + 1) * cap / made > c * cap / made,
        };
        if keep {
            t.id = self.stored as u32;
            self.out.write(self.stored, t);
            self.stored += 1;
        }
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
    let mut stats = MarchStats::default();
    let mut sink = Sink { out, made: 0, stored: 0, plan: None };
    march_cells(&k, input, candidates, &mut sink, Some(&mut stats));
    let (made, cap) = (sink.made, sink.out.capacity());
    if made > cap {
        sink = Sink { out: sink.out, made: 0, stored: 0, plan: Some((made as u128, cap as u128)) };
        march_cells(&k, input, candidates, &mut sink, None);
        debug_assert_eq!((sink.made, sink.stored), (made, cap));
    }
    stats.made = made;
    stats.stored = sink.stored;
    stats.overflowed = made - sink.stored;
    sink.out.set_len(sink.stored);
    Ok(stats)
}

fn march_cells(
    k: &SourceConsts<f32>,
    input: &SourceInput,
    cand: &Candidates,
    sink: &mut Sink,
    mut stats: Option<&mut MarchStats>,
) {
    let g = input.maps.grid;
    if g.nx < 2 || g.ny < 2 {
        return;
    }
    let cells_x = g.nx - 1;
    for j in 0..g.ny - 1 {
        let (ty0, ty1) = (j / TILE, (j + 1) / TILE);
        let busy = |tx: usize| cand.tile_has_candidate(tx, ty0) || cand.tile_has_candidate(tx, ty1);
        for tx in 0..g.tiles_x() {
            let (i0, i1) = (tx * TILE, ((tx + 1) * TILE).min(cells_x));
            if i0 >= i1 {
                continue;
            }
            let range = if busy(tx) {
                i0..i1
            } else if i1 == (tx + 1) * TILE && busy(tx + 1) {
                // Only the last cell has a corner in the next tile.
                i1 - 1..i1
            } else {
                continue;
            };
            for i in range {
                if let Some(s) = stats.as_deref_mut() {
                    s.cells_tested += 1;
                }
                march_cell(k, input, cand.mask, i, j, sink, stats.as_deref_mut());
            }
        }
    }
}

#[inline]
fn march_cell(
    k: &SourceConsts<f32>,
    input: &SourceInput,
    mask: &[u8],
    i: usize,
    j: usize,
    sink: &mut Sink,
    mut stats: Option<&mut MarchStats>,
) {
    let nx = input.maps.grid.nx;
    let idx = [j * nx + i, j * nx + i + 1, (j + 1) * nx + i + 1, (j + 1) * nx + i];
    let case = (0..4).fold(0usize, |c, q| c | ((mask[idx[q]] != 0) as usize) << q);
    if case == 0 {
        return;
    }
    let m = &input.maps;
    let mut cell = Cell {
        pos: [[0.0; 2]; 4],
        z: [0.0; 4],
        d: [0.0; 4],
        f: [0.0; 4],
        m: [1.0; 4],
        v: [[0.0; 3]; 4],
    };
    for q in 0..4 {
        let n = idx[q];
        let (di, dj) = CORNER[q];
        cell.pos[q] = [(i + di) as f32 * k.spacing, (j + dj) as f32 * k.spacing];
        let (z, d) = (m.depth[n], m.accel[n]);
        let mc = input.control.map(|c| c[n]);
        let thr = mc.map_or(k.delta, |mc| node_threshold::<f32>(k, mc));
        if let Some(mc) = mc {
            cell.m[q] = clamp_control::<f32>(mc);
        }
        cell.z[q] = z;
        cell.d[q] = d;
        cell.f[q] = if z.is_finite() && d.is_finite() { d - thr } else { f32::NAN };
        cell.v[q] = [m.vel_x[n], m.vel_y[n], m.vel_z[n]];
    }
    let inside = |q: usize| case >> q & 1 == 1;
    let vert = |slot: u8| -> Vert {
        let s = slot as usize;
        if s < 4 {
            let [x, y] = cell.pos[s];
            return Vert { p: [x, y, cell.z[s]], corner: Some(s) };
        }
        let e = s - 4;
        let (a, b) = if inside(e) { (e, (e + 1) % 4) } else { ((e + 1) % 4, e) };
        edge_vertex(&cell, a, b)
    };
    let poly = &POLYGON[case];
    let joined = !(case == 5 || case == 10) || cell.f[0] + cell.f[1] + cell.f[2] + cell.f[3] > 0.0;
    if joined {
        let n = poly.iter().take_while(|&&s| s != u8::MAX).count();
        let v0 = vert(poly[0]);
        for t in 1..n - 1 {
            emit_triangle(
                k,
                &cell,
                [v0, vert(poly[t]), vert(poly[t + 1])],
                sink,
                stats.as_deref_mut(),
            );
        }
    } else {
        // Separated saddle: one corner triangle per candidate corner, in corner order.
        for q in 0..4 {
            if inside(q) {
                let tri = POLYGON[1 << q];
                emit_triangle(
                    k,
                    &cell,
                    [vert(tri[0]), vert(tri[1]), vert(tri[2])],
                    sink,
                    stats.as_deref_mut(),
                );
            }
        }
    }
}

/// The edge vertex between candidate corner `a` and the other end `b`.
#[inline]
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
    let (pa, pb) = (cell.pos[a], cell.pos[b]);
    let x = pa[0] + t * (pb[0] - pa[0]);
    let y = pa[1] + t * (pb[1] - pa[1]);
    let z = if cell.z[b] < cell.z[a] { cell.z[b] } else { cell.z[a] };
    Vert { p: [x, y, z], corner: None }
}

#[inline]
fn emit_triangle(
    k: &SourceConsts<f32>,
    cell: &Cell,
    v: [Vert; 3],
    sink: &mut Sink,
    stats: Option<&mut MarchStats>,
) {
    let (z0, z1, z2) = (v[0].p[2], v[1].p[2], v[2].p[2]);
    let lo = if z1 < z0 { z1 } else { z0 };
    let lo = if z2 < lo { z2 } else { lo };
    let hi = if z1 > z0 { z1 } else { z0 };
    let hi = if z2 > hi { z2 } else { hi };
    let accepted = hi - lo <= k.depth_jump;
    if let Some(s) = stats {
        s.generated += 1;
        if !accepted {
            s.depth_rejected += 1;
        }
    }
    if !accepted {
        return;
    }
    let [x0, y0, _] = v[0].p;
    let [x1, y1, _] = v[1].p;
    let [x2, y2, _] = v[2].p;
    let cross = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0);
    let area = 0.5 * if cross < 0.0 { -cross } else { cross };
    let (mut n, mut d, mut m, mut vel) = (0usize, 0.0f32, 0.0f32, [0.0f32; 3]);
    for q in v.iter().filter_map(|v| v.corner) {
        n += 1;
        d += cell.d[q];
        m += cell.m[q];
        for (s, v) in vel.iter_mut().zip(cell.v[q]) {
            *s += v;
        }
    }
    let nf = n as f32;
    let mut t = Triangle {
        screen: [v[0].p, v[1].p, v[2].p],
        area,
        accel: d / nf,
        control: m / nf,
        vel: [vel[0] / nf, vel[1] / nf, vel[2] / nf],
        ..Triangle::default()
    };
    sink.accept(&mut t);
}
