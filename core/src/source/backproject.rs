//! Back-projection of triangle vertices (METHOD §5 eq. 7–8), `f32x8` lanes over triangles.
//!
//! For a screen vertex (xp, yp, zp): n_x = −1 + 2xp/W, n_y = −1 + 2yp/H,
//! w = (1 − q₄₃·zp) / (q₄₁·n_x + q₄₂·n_y + q₄₄) and (x, y, z) = the first three rows of
//! Q·(n_x·w, n_y·w, zp, w), each row summed left to right (the same operations as
//! [`crate::Camera::unproject_point`] spells out). A triangle is kept iff the denominator of
//! all three vertices is non-zero and all nine world coordinates are finite; the kept
//! triangles are compacted stably (ids unchanged).

use super::TrianglesMut;
use crate::camera::Camera;
use crate::lane::{Lane, Wide};

/// What back-projection did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BackProjectStats {
    /// Triangles in.
    pub input: usize,
    /// Triangles kept.
    pub kept: usize,
    /// Dropped: a vertex back-projects to a non-finite point.
    pub non_finite: usize,
}

/// The entries of Q, rows of four, in f32 (shared with the reference for R = f32).
pub(crate) fn q_rows(camera: &Camera) -> [[f32; 4]; 4] {
    let mut q = [[0.0; 4]; 4];
    for (k, row) in q.iter_mut().enumerate() {
        for (l, v) in row.iter_mut().enumerate() {
            *v = camera.q_entry(k, l);
        }
    }
    q
}

/// Back-projects every stored triangle (fast path) and drops the non-finite ones.
pub fn back_project(camera: &Camera, tris: &mut TrianglesMut) -> BackProjectStats {
    let q = q_rows(camera);
    let g = camera.grid();
    let n = tris.len();
    let mut kept = 0;
    let mut i = 0;
    while i + <Wide as Lane>::WIDTH <= n {
        kept = lanes::<Wide>(&q, g.width, g.height, tris, i, kept);
        i += <Wide as Lane>::WIDTH;
    }
    while i < n {
        kept = lanes::<f32>(&q, g.width, g.height, tris, i, kept);
        i += 1;
    }
    tris.set_len(kept);
    BackProjectStats { input: n, kept, non_finite: n - kept }
}

/// Back-projects triangles `i..i + WIDTH` and moves the kept ones to `kept..`; returns the new
/// kept count. Writing to index `kept + m ≤ i + lane` never clobbers a lane not yet read.
#[inline(always)]
fn lanes<L: Lane>(
    q: &[[f32; 4]; 4],
    width: f32,
    height: f32,
    t: &mut TrianglesMut,
    i: usize,
    mut kept: usize,
) -> usize {
    let s = L::splat;
    let mut world = [[s(0.0); 3]; 3];
    let mut ok = L::finite(s(0.0));
    for (k, wk) in world.iter_mut().enumerate() {
        let (xp, yp, zp) = (
            L::load(&t.screen[k][0][i..]),
            L::load(&t.screen[k][1][i..]),
            L::load(&t.screen[k][2][i..]),
        );
        let nx = s(-1.0) + s(2.0) * xp / s(width);
        let ny = s(-1.0) + s(2.0) * yp / s(height);
        let den = s(q[3][0]) * nx + s(q[3][1]) * ny + s(q[3][3]);
        let w = (s(1.0) - s(q[3][2]) * zp) / den;
        let (a, b) = (nx * w, ny * w);
        ok = ok & (den.lt(s(0.0)) | den.gt(s(0.0)));
        for (c, out) in wk.iter_mut().enumerate() {
            let r = q[c];
            *out = s(r[0]) * a + s(r[1]) * b + s(r[2]) * zp + s(r[3]) * w;
            ok = ok & out.finite();
        }
    }
    let mut bits = L::bits(ok);
    let all = if L::WIDTH == 32 { u32::MAX } else { (1 << L::WIDTH) - 1 };
    if bits == all && kept == i {
        // Nothing dropped so far: every column but the world vertices is already in place.
        for (k, wk) in world.iter().enumerate() {
            for (c, v) in wk.iter().enumerate() {
                v.store(&mut t.world[k][c][i..]);
            }
        }
        return kept + L::WIDTH;
    }
    while bits != 0 {
        let lane = bits.trailing_zeros() as usize;
        bits &= bits - 1;
        let (from, to) = (i + lane, kept);
        for (k, wk) in world.iter().enumerate() {
            for (c, v) in wk.iter().enumerate() {
                t.world[k][c][to] = v.lane(lane);
                t.screen[k][c][to] = t.screen[k][c][from];
            }
        }
        for c in 0..3 {
            t.vel[c][to] = t.vel[c][from];
        }
        t.area[to] = t.area[from];
        t.accel[to] = t.accel[from];
        t.control[to] = t.control[from];
        t.id[to] = t.id[from];
        kept += 1;
    }
    kept
}
