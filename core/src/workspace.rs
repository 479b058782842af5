//! The workspace: every buffer a frame needs, carved from one caller-provided block
//! (DESIGN "Data layout"). The core never allocates: [`Layout::bytes`] says how much memory a
//! grid and capacities need, and [`Workspace::from_bytes`] (or [`Workspace::from_pod`] for any
//! `bytemuck::Pod` slice) carves it. Every region starts on a 64-byte boundary.
//!
//! The frame-to-frame state (how many particles were projected, and later the foam pool's
//! length and id counter) lives in a small header region inside the block, not in the
//! [`Workspace`] value, so a caller that keeps the block can drop the view and carve it again
//! each frame with [`Workspace::resume`] at no cost.

use crate::error::{Error, Result};
use crate::grid::{Maps, MapsMut, ScreenGrid};
use crate::params::Capacities;
use bytemuck::Pod;

/// Alignment of every region (a cache line; also the widest SIMD load).
pub const REGION_ALIGN: usize = 64;

/// u64 words of the state header at the start of every block.
pub const HEADER_WORDS: usize = 8;
const MAGIC: u64 = u64::from_le_bytes(*b"froth\0ws");
const H_MAGIC: usize = 0;
const H_FINGERPRINT: usize = 1;
const H_PROJECTED: usize = 2;

/// Sizes of the workspace regions for one grid and set of capacities.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Layout {
    /// The node grid the maps cover.
    pub grid: ScreenGrid,
    /// The capacities.
    pub capacities: Capacities,
}

/// One named region of a layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Region {
    /// Region name, as reported by [`Error::BufferTooSmall`].
    pub name: &'static str,
    /// Element count.
    pub len: usize,
    /// Bytes per element.
    pub elem: usize,
}

const PROJECTED_F32: [&str; 5] = [
    "projected.xp",
    "projected.yp",
    "projected.zp",
    "projected.rp",
    "projected.dv",
];
const MAP_F32: [&str; 5] = [
    "maps.depth",
    "maps.accel",
    "maps.vel_x",
    "maps.vel_y",
    "maps.vel_z",
];

impl Layout {
    /// The layout for a grid (from [`crate::Camera::grid`]) and capacities.
    pub fn new(grid: ScreenGrid, capacities: Capacities) -> Self {
        Self { grid, capacities }
    }

    /// The regions in carving order.
    pub fn regions(&self) -> impl Iterator<Item = Region> + '_ {
        let w = self.capacities.water;
        let n = self.grid.nodes();
        let f32_region = move |name, len| Region { name, len, elem: 4 };
        [Region {
            name: "header",
            len: HEADER_WORDS,
            elem: 8,
        }]
        .into_iter()
        .chain(
            PROJECTED_F32
                .into_iter()
                .map(move |name| f32_region(name, w)),
        )
        .chain([Region {
            name: "projected.src",
            len: w,
            elem: 4,
        }])
        .chain(MAP_F32.into_iter().map(move |name| f32_region(name, n)))
        .chain([Region {
            name: "maps.tiles",
            len: self.grid.tile_words(),
            elem: 8,
        }])
    }

    /// A fingerprint of the layout, stored in the header so [`Workspace::resume`] can tell a
    /// block carved for this layout from any other memory (FNV-1a over the sizes).
    pub fn fingerprint(&self) -> u64 {
        let g = &self.grid;
        let words = [
            g.width.to_bits() as u64,
            g.height.to_bits() as u64,
            g.spacing.to_bits() as u64,
            g.nx as u64,
            g.ny as u64,
            self.capacities.water as u64,
        ];
        words.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, w| {
            (h ^ w).wrapping_mul(0x0100_0000_01b3)
        })
    }

    /// Bytes a block must have to be carved into this layout, whatever its alignment.
    pub fn bytes(&self) -> usize {
        REGION_ALIGN
            + self
                .regions()
                .map(|r| (r.len * r.elem).next_multiple_of(REGION_ALIGN))
                .sum::<usize>()
    }
}

/// Splits a byte block into aligned typed regions.
struct Carver<'a> {
    rest: &'a mut [u8],
    total: usize,
    needed: usize,
}

impl<'a> Carver<'a> {
    fn take<T: Pod>(&mut self, r: Region) -> Result<&'a mut [T]> {
        debug_assert_eq!(r.elem, core::mem::size_of::<T>());
        let rest = core::mem::take(&mut self.rest);
        let pad = rest.as_ptr().align_offset(REGION_ALIGN);
        let bytes = r.len * r.elem;
        if pad.saturating_add(bytes) > rest.len() {
            return Err(Error::BufferTooSmall {
                buffer: r.name,
                needed: self.needed,
                got: self.total,
            });
        }
        let (_, rest) = rest.split_at_mut(pad);
        let (mine, rest) = rest.split_at_mut(bytes);
        self.rest = rest;
        Ok(bytemuck::cast_slice_mut(mine))
    }
}

/// Projected water particles (METHOD eq. 2–3), compacted: culled particles are never written.
/// `src` is the index of the particle in the [`crate::WaterView`], increasing, so depth ties
/// break by particle index.
#[derive(Clone, Copy, Debug)]
pub struct Projected<'a> {
    /// xp in pixels.
    pub xp: &'a [f32],
    /// yp in pixels.
    pub yp: &'a [f32],
    /// zp = z' (no perspective divide).
    pub zp: &'a [f32],
    /// Projected radius rp in pixels (eq. 3).
    pub rp: &'a [f32],
    /// d = |Δv|.
    pub dv: &'a [f32],
    /// Index of the source water particle.
    pub src: &'a [u32],
}

impl Projected<'_> {
    /// Number of projected particles.
    pub fn len(&self) -> usize {
        self.xp.len()
    }
    /// Whether no particle was projected.
    pub fn is_empty(&self) -> bool {
        self.xp.is_empty()
    }
}

/// Output columns of the projection stage, all of the same capacity.
#[derive(Debug)]
pub struct ProjectedMut<'a> {
    /// xp.
    pub xp: &'a mut [f32],
    /// yp.
    pub yp: &'a mut [f32],
    /// zp.
    pub zp: &'a mut [f32],
    /// rp.
    pub rp: &'a mut [f32],
    /// d.
    pub dv: &'a mut [f32],
    /// Source index.
    pub src: &'a mut [u32],
}

impl<'a> ProjectedMut<'a> {
    /// A shorter-lived handle on the same columns.
    pub fn reborrow(&mut self) -> ProjectedMut<'_> {
        ProjectedMut {
            xp: self.xp,
            yp: self.yp,
            zp: self.zp,
            rp: self.rp,
            dv: self.dv,
            src: self.src,
        }
    }

    /// Capacity of the columns.
    pub fn capacity(&self) -> usize {
        self.xp.len()
    }

    /// The first `len` entries, read-only.
    pub fn view(&self, len: usize) -> Projected<'_> {
        Projected {
            xp: &self.xp[..len],
            yp: &self.yp[..len],
            zp: &self.zp[..len],
            rp: &self.rp[..len],
            dv: &self.dv[..len],
            src: &self.src[..len],
        }
    }

    /// Splits the columns at `mid` (for disjoint per-thread output ranges).
    pub fn split_at(self, mid: usize) -> (ProjectedMut<'a>, ProjectedMut<'a>) {
        let (xp0, xp1) = self.xp.split_at_mut(mid);
        let (yp0, yp1) = self.yp.split_at_mut(mid);
        let (zp0, zp1) = self.zp.split_at_mut(mid);
        let (rp0, rp1) = self.rp.split_at_mut(mid);
        let (dv0, dv1) = self.dv.split_at_mut(mid);
        let (s0, s1) = self.src.split_at_mut(mid);
        (
            ProjectedMut {
                xp: xp0,
                yp: yp0,
                zp: zp0,
                rp: rp0,
                dv: dv0,
                src: s0,
            },
            ProjectedMut {
                xp: xp1,
                yp: yp1,
                zp: zp1,
                rp: rp1,
                dv: dv1,
                src: s1,
            },
        )
    }

    /// Moves entries `from..from + len` to `to..to + len` in every column (closing the gaps
    /// between per-thread output ranges).
    pub fn copy_within(&mut self, from: usize, len: usize, to: usize) {
        let r = from..from + len;
        self.xp.copy_within(r.clone(), to);
        self.yp.copy_within(r.clone(), to);
        self.zp.copy_within(r.clone(), to);
        self.rp.copy_within(r.clone(), to);
        self.dv.copy_within(r.clone(), to);
        self.src.copy_within(r, to);
    }
}

/// Mutable access to every region at once, for drivers (the std adapter) that run stages on
/// disjoint parts in parallel.
#[derive(Debug)]
pub struct WorkspaceParts<'w> {
    /// Projection output columns.
    pub projected: ProjectedMut<'w>,
    /// Number of valid entries in `projected` (stored in the block's header).
    pub projected_len: &'w mut u64,
    /// The whole-screen band of the maps.
    pub maps: MapsMut<'w>,
}

/// Every buffer of a frame, borrowed from the caller (see the module docs).
#[derive(Debug)]
pub struct Workspace<'a> {
    layout: Layout,
    header: &'a mut [u64],
    projected: ProjectedMut<'a>,
    maps: MapsMut<'a>,
}

impl<'a> Workspace<'a> {
    /// Carves a workspace for `layout` out of `bytes` and initialises the maps to empty.
    /// Errors with [`Error::BufferTooSmall`] naming the first region that does not fit, the
    /// bytes needed ([`Layout::bytes`]) and the bytes given.
    pub fn from_bytes(layout: Layout, bytes: &'a mut [u8]) -> Result<Self> {
        let mut ws = Self::carve(layout, bytes)?;
        ws.maps.clear_all();
        ws.header.fill(0);
        ws.header[H_MAGIC] = MAGIC;
        ws.header[H_FINGERPRINT] = layout.fingerprint();
        Ok(ws)
    }

    /// Carves a block that [`Workspace::from_bytes`] initialised earlier for the same layout,
    /// keeping its contents (maps, projected particles, header state), so an owner of the block
    /// can re-create the view every frame. Errors with [`Error::WorkspaceMismatch`] when the
    /// header does not carry this layout's fingerprint.
    pub fn resume(layout: Layout, bytes: &'a mut [u8]) -> Result<Self> {
        let ws = Self::carve(layout, bytes)?;
        if ws.header[H_MAGIC] != MAGIC || ws.header[H_FINGERPRINT] != layout.fingerprint() {
            return Err(Error::WorkspaceMismatch {
                what: "layout (block was not initialised for it)",
            });
        }
        Ok(ws)
    }

    fn carve(layout: Layout, bytes: &'a mut [u8]) -> Result<Self> {
        let total = bytes.len();
        // Whether a short block fits would otherwise depend on where it starts.
        if total < layout.bytes() {
            return Err(Error::BufferTooSmall {
                buffer: "workspace",
                needed: layout.bytes(),
                got: total,
            });
        }
        let mut c = Carver {
            rest: bytes,
            total,
            needed: layout.bytes(),
        };
        let mut regions = layout.regions();
        let mut next = || regions.next().expect("layout lists every region");
        let header = c.take::<u64>(next())?;
        let mut f32s = |c: &mut Carver<'a>| c.take::<f32>(next());
        let xp = f32s(&mut c)?;
        let yp = f32s(&mut c)?;
        let zp = f32s(&mut c)?;
        let rp = f32s(&mut c)?;
        let dv = f32s(&mut c)?;
        let src = c.take::<u32>(next())?;
        let depth = c.take::<f32>(next())?;
        let accel = c.take::<f32>(next())?;
        let vel_x = c.take::<f32>(next())?;
        let vel_y = c.take::<f32>(next())?;
        let vel_z = c.take::<f32>(next())?;
        let tiles = c.take::<u64>(next())?;
        let grid = layout.grid;
        let maps = MapsMut {
            grid,
            row0: 0,
            rows: grid.ny,
            depth,
            accel,
            vel_x,
            vel_y,
            vel_z,
            tiles,
        };
        Ok(Self {
            layout,
            header,
            projected: ProjectedMut {
                xp,
                yp,
                zp,
                rp,
                dv,
                src,
            },
            maps,
        })
    }

    /// [`Workspace::from_bytes`] over any plain-old-data slice (e.g. `&mut [f32]` or
    /// `&mut [u64]` from an engine allocator).
    pub fn from_pod<T: Pod>(layout: Layout, memory: &'a mut [T]) -> Result<Self> {
        Self::from_bytes(layout, bytemuck::cast_slice_mut(memory))
    }

    /// The layout this workspace was carved for.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// The screen maps of the last splat.
    pub fn maps(&self) -> Maps<'_> {
        self.maps.as_maps()
    }

    /// The particles of the last projection.
    pub fn projected(&self) -> Projected<'_> {
        self.projected.view(self.header[H_PROJECTED] as usize)
    }

    /// Every region at once (for parallel drivers).
    pub fn parts_mut(&mut self) -> WorkspaceParts<'_> {
        WorkspaceParts {
            projected: self.projected.reborrow(),
            projected_len: &mut self.header[H_PROJECTED],
            maps: self.maps.reborrow(),
        }
    }

    /// Errors unless this workspace fits `grid` and `particles` water particles.
    pub fn check(&self, grid: &ScreenGrid, particles: usize) -> Result<()> {
        if *grid != self.layout.grid {
            return Err(Error::WorkspaceMismatch {
                what: "screen grid (camera size or spacing)",
            });
        }
        let capacity = self.layout.capacities.water;
        if particles > capacity {
            return Err(Error::TooManyParticles {
                count: particles,
                capacity,
            });
        }
        Ok(())
    }
}

impl Workspace<'_> {
    /// Runs projection then splat over the whole screen on this thread with the fast path
    /// (METHOD §1); the std adapter's threaded driver gives bit-identical maps.
    pub fn project_and_splat(
        &mut self,
        camera: &crate::Camera,
        params: &crate::Params,
        water: &crate::WaterView,
    ) -> Result<(crate::ProjectStats, crate::SplatStats)> {
        self.check(&camera.grid(), water.len())?;
        let parts = self.parts_mut();
        let mut projected = parts.projected;
        let ps = crate::project::project(camera, params, water, &mut projected)?;
        *parts.projected_len = ps.kept as u64;
        let mut maps = parts.maps;
        let ss = crate::splat::splat(camera, params, &projected.view(ps.kept), water, &mut maps)?;
        Ok((ps, ss))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layout() -> Layout {
        let grid = ScreenGrid {
            width: 64.0,
            height: 40.0,
            spacing: 2.0,
            nx: 33,
            ny: 21,
        };
        Layout::new(grid, Capacities { water: 10 })
    }

    #[test]
    fn resume_keeps_state_and_rejects_foreign_memory() {
        let l = layout();
        let mut block = [0u64; 4096];
        let block = &mut block[..l.bytes().div_ceil(8)];
        assert!(matches!(
            Workspace::resume(l, bytemuck::cast_slice_mut(&mut *block)),
            Err(Error::WorkspaceMismatch { .. })
        ));
        {
            let mut ws = Workspace::from_pod(l, &mut *block).unwrap();
            *ws.parts_mut().projected_len = 3;
            ws.parts_mut().maps.depth[5] = 1.5;
        }
        let ws = Workspace::resume(l, bytemuck::cast_slice_mut(&mut *block)).unwrap();
        assert_eq!(ws.projected().len(), 3);
        assert_eq!(ws.maps().depth[5], 1.5);
        let other = Layout::new(l.grid, Capacities { water: 11 });
        assert!(Workspace::resume(other, bytemuck::cast_slice_mut(&mut *block)).is_err());
    }
}
