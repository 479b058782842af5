//! The fixed-capacity triangle buffer of the source stages (structure of arrays).

use crate::error::{Error, Result};
use crate::pipeline::Runner;
use core::ops::Range;

/// f32 columns per triangle: 9 screen, 9 world coordinates, area, d̄, M̄ and 3 velocity.
pub const TRIANGLE_F32_COLUMNS: usize = 24;

/// One triangle by value (see [`TrianglesMut`] for the meaning of the fields).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Triangle {
    /// `screen[k]` = (x, y, z') of vertex k (pixels, pixels, depth-map units).
    pub screen: [[f32; 3]; 3],
    /// `world[k]` = back-projected vertex k (eq. 7–8).
    pub world: [[f32; 3]; 3],
    /// Screen area (pixels²).
    pub area: f32,
    /// d̄: mean d of the candidate corners.
    pub accel: f32,
    /// M̄: mean clamped control value of the candidate corners (1 without a control mask).
    pub control: f32,
    /// Mean water velocity of the candidate corners.
    pub vel: [f32; 3],
    /// The triangle id: its storage index after marching squares (kept by back-projection).
    pub id: u32,
}

/// Triangle columns of one capacity, and the number of triangles stored. `screen[k][c]` is
/// coordinate c (x, y, z') of vertex k; `world[k][c]` its back-projection, valid after
/// [`super::back_project`].
#[derive(Debug)]
pub struct TrianglesMut<'a> {
    /// Screen vertices: `screen[vertex][coordinate]`.
    pub screen: [[&'a mut [f32]; 3]; 3],
    /// World vertices: `world[vertex][coordinate]`.
    pub world: [[&'a mut [f32]; 3]; 3],
    /// Screen area (pixels²).
    pub area: &'a mut [f32],
    /// d̄.
    pub accel: &'a mut [f32],
    /// M̄.
    pub control: &'a mut [f32],
    /// Mean water velocity x, y, z.
    pub vel: [&'a mut [f32]; 3],
    /// Triangle id.
    pub id: &'a mut [u32],
    len: usize,
}

/// Read-only view of the stored triangles (every column has [`Triangles::len`] entries).
#[derive(Clone, Copy, Debug)]
pub struct Triangles<'a> {
    /// Screen vertices.
    pub screen: [[&'a [f32]; 3]; 3],
    /// World vertices.
    pub world: [[&'a [f32]; 3]; 3],
    /// Screen area.
    pub area: &'a [f32],
    /// d̄.
    pub accel: &'a [f32],
    /// M̄.
    pub control: &'a [f32],
    /// Mean water velocity.
    pub vel: [&'a [f32]; 3],
    /// Triangle id.
    pub id: &'a [u32],
}

fn split3(r: &mut [f32], cap: usize) -> ([&mut [f32]; 3], &mut [f32]) {
    let (a, r) = r.split_at_mut(cap);
    let (b, r) = r.split_at_mut(cap);
    let (c, r) = r.split_at_mut(cap);
    ([a, b, c], r)
}

impl<'a> TrianglesMut<'a> {
    /// Carves an empty buffer of capacity `id.len()` from `f32s` (at least
    /// [`TRIANGLE_F32_COLUMNS`]·capacity entries) and `id`.
    pub fn carve(f32s: &'a mut [f32], id: &'a mut [u32]) -> Result<Self> {
        let cap = id.len();
        let needed = TRIANGLE_F32_COLUMNS * cap;
        if f32s.len() < needed {
            return Err(Error::BufferTooSmall {
                buffer: "triangle f32 columns",
                needed,
                got: f32s.len(),
            });
        }
        let (s0, r) = split3(f32s, cap);
        let (s1, r) = split3(r, cap);
        let (s2, r) = split3(r, cap);
        let (w0, r) = split3(r, cap);
        let (w1, r) = split3(r, cap);
        let (w2, r) = split3(r, cap);
        let (area, r) = r.split_at_mut(cap);
        let (accel, r) = r.split_at_mut(cap);
        let (control, r) = r.split_at_mut(cap);
        let (vel, _) = split3(r, cap);
        Ok(Self {
            screen: [s0, s1, s2],
            world: [w0, w1, w2],
            area,
            accel,
            control,
            vel,
            id,
            len: 0,
        })
    }

    /// [`TrianglesMut::carve`] over memory whose first `len` triangles are kept (to keep the
    /// buffer in memory between stages when the view cannot be kept); `len` is clamped to the
    /// capacity.
    pub fn resume(f32s: &'a mut [f32], id: &'a mut [u32], len: usize) -> Result<Self> {
        let mut t = Self::carve(f32s, id)?;
        t.len = len.min(t.capacity());
        Ok(t)
    }

    /// Most triangles the buffer holds.
    pub fn capacity(&self) -> usize {
        self.id.len()
    }
    /// Triangles stored.
    pub fn len(&self) -> usize {
        self.len
    }
    /// Whether none is stored.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    pub(crate) fn set_len(&mut self, len: usize) {
        debug_assert!(len <= self.capacity());
        self.len = len;
    }

    /// The same columns for a shorter borrow, with the same length.
    pub(crate) fn reborrow(&mut self) -> TrianglesMut<'_> {
        fn three<'b>(c: &'b mut [&mut [f32]; 3]) -> [&'b mut [f32]; 3] {
            let [a, b, c] = c;
            [&mut **a, &mut **b, &mut **c]
        }
        let [s0, s1, s2] = &mut self.screen;
        let [w0, w1, w2] = &mut self.world;
        TrianglesMut {
            screen: [three(s0), three(s1), three(s2)],
            world: [three(w0), three(w1), three(w2)],
            area: &mut *self.area,
            accel: &mut *self.accel,
            control: &mut *self.control,
            vel: three(&mut self.vel),
            id: &mut *self.id,
            len: self.len,
        }
    }

    /// Empty buffers over the entries before `mid` and from it (the output regions of the
    /// banded marching squares).
    pub(crate) fn split_at(self, mid: usize) -> (TrianglesMut<'a>, TrianglesMut<'a>) {
        type Three<'b> = [&'b mut [f32]; 3];
        fn cut3(c: Three<'_>, mid: usize) -> (Three<'_>, Three<'_>) {
            let [a, b, c] = c;
            let ((a0, a1), (b0, b1), (c0, c1)) =
                (a.split_at_mut(mid), b.split_at_mut(mid), c.split_at_mut(mid));
            ([a0, b0, c0], [a1, b1, c1])
        }
        fn empty<'b>(
            screen: [Three<'b>; 3],
            world: [Three<'b>; 3],
            [area, accel, control]: Three<'b>,
            vel: Three<'b>,
            id: &'b mut [u32],
        ) -> TrianglesMut<'b> {
            TrianglesMut { screen, world, area, accel, control, vel, id, len: 0 }
        }
        let [s0, s1, s2] = self.screen;
        let ((sa0, sb0), (sa1, sb1), (sa2, sb2)) = (cut3(s0, mid), cut3(s1, mid), cut3(s2, mid));
        let [w0, w1, w2] = self.world;
        let ((wa0, wb0), (wa1, wb1), (wa2, wb2)) = (cut3(w0, mid), cut3(w1, mid), cut3(w2, mid));
        let (means0, means1) = cut3([self.area, self.accel, self.control], mid);
        let (vel0, vel1) = cut3(self.vel, mid);
        let (id0, id1) = self.id.split_at_mut(mid);
        (
            empty([sa0, sa1, sa2], [wa0, wa1, wa2], means0, vel0, id0),
            empty([sb0, sb1, sb2], [wb0, wb1, wb2], means1, vel1, id1),
        )
    }

    /// Moves the triangles of each `(from, to)` of `moves` (in increasing order, to ≤
    /// from.start) down to start at `to` in the columns marching squares writes, one task per
    /// column through `runner` when some move is one, and numbers every id by its index up to
    /// `len`.
    pub(crate) fn move_down<R: Runner>(
        &mut self,
        runner: &mut R,
        moves: &[(Range<usize>, usize)],
        len: usize,
    ) {
        if moves.iter().any(|(from, to)| from.start != *to) {
            // The 15 f32 columns besides the world vertices (back-projection writes those).
            let area = [&mut self.area, &mut self.accel, &mut self.control];
            let mut c = self.screen.iter_mut().flatten().chain(&mut self.vel).chain(area);
            let mut cols: [&mut [f32]; 15] =
                core::array::from_fn(|_| &mut **c.next().expect("15 columns"));
            runner.for_each(&mut cols, |c| {
                for (from, to) in moves {
                    c.copy_within(from.clone(), *to);
                }
            });
        }
        for (k, id) in self.id[..len].iter_mut().enumerate() {
            *id = k as u32;
        }
    }

    /// Read-only view of the stored triangles.
    pub fn view(&self) -> Triangles<'_> {
        let n = self.len;
        let s = &self.screen;
        let w = &self.world;
        Triangles {
            screen: [
                [&s[0][0][..n], &s[0][1][..n], &s[0][2][..n]],
                [&s[1][0][..n], &s[1][1][..n], &s[1][2][..n]],
                [&s[2][0][..n], &s[2][1][..n], &s[2][2][..n]],
            ],
            world: [
                [&w[0][0][..n], &w[0][1][..n], &w[0][2][..n]],
                [&w[1][0][..n], &w[1][1][..n], &w[1][2][..n]],
                [&w[2][0][..n], &w[2][1][..n], &w[2][2][..n]],
            ],
            area: &self.area[..n],
            accel: &self.accel[..n],
            control: &self.control[..n],
            vel: [&self.vel[0][..n], &self.vel[1][..n], &self.vel[2][..n]],
            id: &self.id[..n],
        }
    }
}

impl Triangles<'_> {
    /// Triangles stored.
    pub fn len(&self) -> usize {
        self.id.len()
    }
    /// Whether none is stored.
    pub fn is_empty(&self) -> bool {
        self.id.is_empty()
    }
    /// Triangle `i` by value.
    pub fn get(&self, i: usize) -> Triangle {
        let mut t = Triangle {
            area: self.area[i],
            accel: self.accel[i],
            control: self.control[i],
            id: self.id[i],
            ..Triangle::default()
        };
        for k in 0..3 {
            for c in 0..3 {
                t.screen[k][c] = self.screen[k][c][i];
                t.world[k][c] = self.world[k][c][i];
            }
            t.vel[k] = self.vel[k][i];
        }
        t
    }
}
