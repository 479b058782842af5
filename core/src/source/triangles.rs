//! The fixed-capacity triangle buffer of the source stages (structure of arrays).

use crate::error::{Error, Result};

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
