//! The workspace: every buffer a frame needs, carved from one caller-provided block
//! (DESIGN "Data layout"). The core never allocates: [`Layout::bytes`] says how much memory a
//! grid and capacities need, and [`Workspace::from_bytes`] (or [`Workspace::from_pod`] for any
//! `bytemuck::Pod` slice) carves it. Every region starts on a 64-byte boundary.
//!
//! The frame-to-frame state (how many particles were projected, how many triangles were made,
//! the foam pool's length and id counter) lives in a small header region inside the block, not
//! in the [`Workspace`] value, so a caller that keeps the block can drop the view and carve it
//! again each frame with [`Workspace::resume`] (which checks the live foam, O(foam)).

use crate::camera::Camera;
use crate::curvature::{CurvatureMut, CurvatureStats};
use crate::density::{DENSITY_F32_COLUMNS, DENSITY_U32_COLUMNS, DensityBuffers};
use crate::error::{Error, Result};
use crate::foam::{FoamColumns, FoamPool, FoamView};
use crate::grid::{Maps, MapsMut, ScreenGrid};
use crate::lifetime::{Domain, LifetimeStats};
use crate::neighbors::GridLayout;
use crate::params::{Capacities, Params, WaterSampler};
use crate::pipeline::sample_columns;
use crate::project::ProjectStats;
use crate::source::{
    CandidateMut, Candidates, SourceInput, SourceStats, TRIANGLE_F32_COLUMNS, Triangles,
    TrianglesMut,
};
use crate::splat::SplatStats;
use crate::water::WaterView;
use crate::water_grid::WaterGridLayout;
use bytemuck::Pod;

/// Alignment of every region (a cache line; also the widest SIMD load).
pub const REGION_ALIGN: usize = 64;

/// u64 words of the state header at the start of every block.
pub const HEADER_WORDS: usize = 8;
const MAGIC: u64 = u64::from_le_bytes(*b"froth\0ws");
const H_MAGIC: usize = 0;
const H_FINGERPRINT: usize = 1;
const H_PROJECTED: usize = 2;
const H_TRIANGLES: usize = 3;
const H_FOAM_LEN: usize = 4;
const H_FOAM_NEXT_ID: usize = 5;

/// Sizes of the workspace regions for one grid and set of capacities.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Layout {
    /// The node grid the maps cover.
    pub grid: ScreenGrid,
    /// The capacities.
    pub capacities: Capacities,
    /// The water sampler the foam dynamics' buffers are carved for (METHOD §8): the neighbour
    /// grid of [`WaterSampler::Particles`] or the node grid of [`WaterSampler::Grid`]. A
    /// pipeline whose [`Params::water_sampler`] differs refuses the workspace.
    pub sampler: WaterSampler,
    /// Most nodes of the grid sampler ([`crate::water_grid`]), when it is the sampler.
    pub water_grid_nodes: usize,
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

/// What a region's length counts.
#[derive(Clone, Copy)]
enum Count {
    Header,
    Water,
    Nodes,
    TileWords,
    Triangles,
    Foam,
    /// One per node when there is foam capacity (the density stage's grids).
    FoamNodes,
    /// One per foam slot and column of the sampler's water samples.
    SampleColumns,
    GridU32,
    GridF32,
    WaterGridU32,
    WaterGridF32,
}

/// Most cells of the workspace's neighbour grid ([`NeighborParams::max_cells`]): twice the
/// water capacity within [4096, 2²¹] (a larger box grows the cells, which stays exact).
fn grid_cells(water: usize) -> u32 {
    (2 * water).clamp(4096, 1 << 21) as u32
}

/// Every region in carving order: name, length unit, elements per unit, bytes per element.
const REGIONS: [(&str, Count, usize, usize); 36] = [
    ("header", Count::Header, 1, 8),
    ("projected.xp", Count::Water, 1, 4),
    ("projected.yp", Count::Water, 1, 4),
    ("projected.zp", Count::Water, 1, 4),
    ("projected.rp", Count::Water, 1, 4),
    ("projected.dv", Count::Water, 1, 4),
    ("projected.src", Count::Water, 1, 4),
    ("maps.depth", Count::Nodes, 1, 4),
    ("maps.accel", Count::Nodes, 1, 4),
    ("maps.vel_x", Count::Nodes, 1, 4),
    ("maps.vel_y", Count::Nodes, 1, 4),
    ("maps.vel_z", Count::Nodes, 1, 4),
    ("maps.tiles", Count::TileWords, 1, 8),
    ("curvature.h", Count::Nodes, 1, 4),
    ("curvature.normal_x", Count::Nodes, 1, 4),
    ("curvature.normal_y", Count::Nodes, 1, 4),
    ("curvature.normal_z", Count::Nodes, 1, 4),
    ("curvature.written", Count::TileWords, 1, 8),
    ("candidates.mask", Count::Nodes, 1, 1),
    ("candidates.tiles", Count::TileWords, 1, 8),
    ("triangles.f32", Count::Triangles, TRIANGLE_F32_COLUMNS, 4),
    ("triangles.id", Count::Triangles, 1, 4),
    ("foam.f32", Count::Foam, 8, 4),
    ("foam.kind", Count::Foam, 1, 1),
    ("foam.id", Count::Foam, 1, 4),
    ("neighbors.u32", Count::GridU32, 1, 4),
    ("neighbors.f32", Count::GridF32, 1, 4),
    ("water_grid.u32", Count::WaterGridU32, 1, 4),
    ("water_grid.f32", Count::WaterGridF32, 1, 4),
    ("samples.f32", Count::SampleColumns, 1, 4),
    ("samples.count", Count::Foam, 1, 4),
    ("density.f32", Count::Foam, DENSITY_F32_COLUMNS, 4),
    ("density.u32", Count::Foam, DENSITY_U32_COLUMNS, 4),
    ("density.rho", Count::FoamNodes, 2, 4),
    ("density.cell_start", Count::FoamNodes, 1, 4),
    ("end", Count::Header, 0, 1),
];

impl Layout {
    /// The layout for a grid (from [`crate::Camera::grid`]) and capacities, for the default
    /// water sampler ([`Layout::for_sampler`]).
    pub fn new(grid: ScreenGrid, capacities: Capacities) -> Self {
        Self { grid, capacities, sampler: WaterSampler::Particles, water_grid_nodes: 0 }
            .for_sampler(WaterSampler::default())
    }

    /// This layout with room for a grid sampler of `nodes` nodes (≥ 64;
    /// [`WaterGridLayout::default_nodes`] is froth's choice for a water capacity).
    pub fn with_water_grid_nodes(self, nodes: usize) -> Self {
        Self { water_grid_nodes: nodes, ..self }
    }

    /// The regions in carving order.
    pub fn regions(&self) -> impl Iterator<Item = Region> + '_ {
        REGIONS.iter().map(move |&(name, count, per, elem)| {
            let unit = match count {
                Count::Header => HEADER_WORDS,
                Count::Water => self.capacities.water,
                Count::Nodes => self.grid.nodes(),
                Count::TileWords => self.grid.tile_words(),
                Count::Triangles => self.capacities.triangles,
                Count::Foam => self.capacities.foam,
                Count::FoamNodes => (self.capacities.foam > 0) as usize * self.grid.nodes(),
                Count::SampleColumns => self.capacities.foam * sample_columns(self.sampler),
                Count::GridU32 => self.grid_layout().map_or(0, |g| g.u32s() + 2 * g.cell_words()),
                Count::GridF32 => self.grid_layout().map_or(0, |g| g.f32s() + g.vorticity_len()),
                Count::WaterGridU32 => self.water_grid_layout().map_or(0, |g| g.u32s()),
                Count::WaterGridF32 => self.water_grid_layout().map_or(0, |g| g.f32s()),
            };
            Region { name, len: unit * per, elem }
        })
    }

    /// The neighbour grid's buffer sizes, `None` without foam capacity or for the grid sampler
    /// (no neighbour grid is carved).
    pub fn grid_layout(&self) -> Option<GridLayout> {
        (self.capacities.foam > 0 && self.sampler == WaterSampler::Particles)
            .then(|| GridLayout::new(self.capacities.water, grid_cells(self.capacities.water)))
    }

    /// This layout carved for `sampler`: the neighbour grid for [`WaterSampler::Particles`],
    /// [`WaterGridLayout::default_nodes`] of the water capacity for [`WaterSampler::Grid`].
    pub fn for_sampler(self, sampler: WaterSampler) -> Self {
        let nodes = match sampler {
            WaterSampler::Particles => 0,
            WaterSampler::Grid => WaterGridLayout::default_nodes(self.capacities.water),
        };
        Self { sampler, ..self }.with_water_grid_nodes(nodes)
    }

    /// The grid sampler's buffer sizes, `None` without foam capacity or for the particle
    /// sampler.
    pub fn water_grid_layout(&self) -> Option<WaterGridLayout> {
        (self.capacities.foam > 0 && self.sampler == WaterSampler::Grid)
            .then(|| WaterGridLayout::new(self.capacities.water, self.water_grid_nodes))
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
            self.capacities.triangles as u64,
            self.capacities.foam as u64,
            self.sampler as u64,
            self.water_grid_nodes as u64,
        ];
        words.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, w| (h ^ w).wrapping_mul(0x0100_0000_01b3))
    }

    /// Bytes a block must have to be carved into this layout, whatever its alignment.
    pub fn bytes(&self) -> usize {
        REGION_ALIGN
            + self.regions().map(|r| (r.len * r.elem).next_multiple_of(REGION_ALIGN)).sum::<usize>()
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
            ProjectedMut { xp: xp0, yp: yp0, zp: zp0, rp: rp0, dv: dv0, src: s0 },
            ProjectedMut { xp: xp1, yp: yp1, zp: zp1, rp: rp1, dv: dv1, src: s1 },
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
    curvature: CurvatureMut<'a>,
    candidates: CandidateMut<'a>,
    triangles: TrianglesMut<'a>,
    foam: FoamPool<'a>,
    grid_u32: &'a mut [u32],
    grid_f32: &'a mut [f32],
    water_grid_u32: &'a mut [u32],
    water_grid_f32: &'a mut [f32],
    samples: &'a mut [f32],
    sample_count: &'a mut [u32],
    density_f32: &'a mut [f32],
    density_u32: &'a mut [u32],
    density_rho: &'a mut [f32],
    density_cell_start: &'a mut [u32],
}

impl<'a> Workspace<'a> {
    /// Carves a workspace for `layout` out of `bytes` and initialises every region to empty.
    /// Errors with [`Error::BufferTooSmall`] when `bytes` is shorter than [`Layout::bytes`].
    pub fn from_bytes(layout: Layout, bytes: &'a mut [u8]) -> Result<Self> {
        check_len(&layout, bytes.len())?;
        bytes.fill(0);
        let init = |h: &mut [u64]| {
            h[H_MAGIC] = MAGIC;
            h[H_FINGERPRINT] = layout.fingerprint();
            Ok(())
        };
        let mut ws = Self::carve(layout, bytes, init, false)?;
        ws.maps.clear_all();
        Ok(ws)
    }

    /// Carves a block that [`Workspace::from_bytes`] initialised earlier for the same layout,
    /// keeping its contents (maps, projected particles, triangles, foam), so an owner of the
    /// block can re-create the view every frame. Errors with [`Error::WorkspaceMismatch`] when
    /// the header does not carry this layout's fingerprint, and when the live foam holds a
    /// non-finite value or an unknown kind (memory written by someone else).
    pub fn resume(layout: Layout, bytes: &'a mut [u8]) -> Result<Self> {
        Self::resume_with(layout, bytes, true)
    }

    /// [`Workspace::resume`] without the scan of the live foam's eight f32 columns for
    /// non-finite values (about 3 ms per 10⁶ particles on one thread): for a block that only
    /// froth has written since it was last resumed, as the std adapter keeps its own. The
    /// header, the lengths and the kinds are still checked. Non-finite foam in such a block
    /// gives non-finite foam, not a panic.
    pub fn resume_trusted(layout: Layout, bytes: &'a mut [u8]) -> Result<Self> {
        Self::resume_with(layout, bytes, false)
    }

    fn resume_with(layout: Layout, bytes: &'a mut [u8], check_foam: bool) -> Result<Self> {
        check_len(&layout, bytes.len())?;
        let header_ok = |h: &mut [u64]| {
            if h[H_MAGIC] != MAGIC || h[H_FINGERPRINT] != layout.fingerprint() {
                return Err(Error::WorkspaceMismatch {
                    what: "layout (block was not initialised for it)",
                });
            }
            Ok(())
        };
        Self::carve(layout, bytes, header_ok, check_foam)
    }

    /// [`Workspace::from_bytes`] over any plain-old-data slice (e.g. `&mut [f32]` or
    /// `&mut [u64]` from an engine allocator).
    pub fn from_pod<T: Pod>(layout: Layout, memory: &'a mut [T]) -> Result<Self> {
        Self::from_bytes(layout, bytemuck::cast_slice_mut(memory))
    }

    fn carve(
        layout: Layout,
        bytes: &'a mut [u8],
        header_ok: impl FnOnce(&mut [u64]) -> Result<()>,
        check_foam: bool,
    ) -> Result<Self> {
        let mut c = Carver { rest: bytes, total: 0, needed: layout.bytes() };
        c.total = c.rest.len();
        let mut regions = layout.regions();
        let mut next = || regions.next().expect("layout lists every region");
        let header = c.take::<u64>(next())?;
        header_ok(header)?;
        let mut f = |c: &mut Carver<'a>| c.take::<f32>(next());
        let (xp, yp, zp, rp, dv) = (f(&mut c)?, f(&mut c)?, f(&mut c)?, f(&mut c)?, f(&mut c)?);
        let src = c.take::<u32>(next())?;
        let mut f = |c: &mut Carver<'a>| c.take::<f32>(next());
        let (depth, accel, vel_x, vel_y, vel_z) =
            (f(&mut c)?, f(&mut c)?, f(&mut c)?, f(&mut c)?, f(&mut c)?);
        let tiles = c.take::<u64>(next())?;
        let mut f = |c: &mut Carver<'a>| c.take::<f32>(next());
        let (h, nx, ny, nz) = (f(&mut c)?, f(&mut c)?, f(&mut c)?, f(&mut c)?);
        let written = c.take::<u64>(next())?;
        let mask = c.take::<u8>(next())?;
        let mask_tiles = c.take::<u64>(next())?;
        let tri_f32 = c.take::<f32>(next())?;
        let tri_id = c.take::<u32>(next())?;
        let foam_f32 = c.take::<f32>(next())?;
        let foam_kind = c.take::<u8>(next())?;
        let foam_id = c.take::<u32>(next())?;
        let grid_u32 = c.take::<u32>(next())?;
        let grid_f32 = c.take::<f32>(next())?;
        let water_grid_u32 = c.take::<u32>(next())?;
        let water_grid_f32 = c.take::<f32>(next())?;
        let samples = c.take::<f32>(next())?;
        let sample_count = c.take::<u32>(next())?;
        let density_f32 = c.take::<f32>(next())?;
        let density_u32 = c.take::<u32>(next())?;
        let density_rho = c.take::<f32>(next())?;
        let density_cell_start = c.take::<u32>(next())?;
        debug_assert_eq!(next().name, "end");
        let grid = layout.grid;
        let (n_tri, n_foam, next_id) = (
            header[H_TRIANGLES] as usize,
            header[H_FOAM_LEN] as usize,
            header[H_FOAM_NEXT_ID] as u32,
        );
        let cols = FoamColumns::carve(foam_f32, foam_kind, foam_id)?;
        let foam = FoamPool::resumed(cols, n_foam, next_id, check_foam)
            .map_err(|_| Error::WorkspaceMismatch { what: "foam pool (live foam is not valid)" })?;
        Ok(Self {
            layout,
            header,
            projected: ProjectedMut { xp, yp, zp, rp, dv, src },
            maps: MapsMut {
                grid,
                row0: 0,
                rows: grid.ny,
                depth,
                accel,
                vel_x,
                vel_y,
                vel_z,
                tiles,
            },
            curvature: CurvatureMut {
                curvature: h,
                normal_x: nx,
                normal_y: ny,
                normal_z: nz,
                written,
            },
            candidates: CandidateMut::resume(grid, mask, mask_tiles)?,
            triangles: TrianglesMut::resume(tri_f32, tri_id, n_tri)?,
            foam,
            grid_u32,
            grid_f32,
            water_grid_u32,
            water_grid_f32,
            samples,
            sample_count,
            density_f32,
            density_u32,
            density_rho,
            density_cell_start,
        })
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

    /// Mean curvature H of the last [`Workspace::sources`] run that computed it (0 elsewhere).
    pub fn curvature(&self) -> &[f32] {
        self.curvature.curvature
    }

    /// View-space normals of the depth map, `[x, y, z]`, next to [`Workspace::curvature`].
    pub fn normals(&self) -> [&[f32]; 3] {
        [self.curvature.normal_x, self.curvature.normal_y, self.curvature.normal_z]
    }

    /// The candidate mask of the last [`Workspace::sources`] run.
    pub fn candidates(&self) -> Candidates<'_> {
        self.candidates.view()
    }

    /// The triangles of the last [`Workspace::sources`] run.
    pub fn triangles(&self) -> Triangles<'_> {
        self.triangles.view()
    }

    /// The live foam.
    pub fn foam(&self) -> FoamView<'_> {
        self.foam.view()
    }

    /// Removes every foam particle (ids keep counting).
    pub fn clear_foam(&mut self) {
        self.foam.clear();
        self.header[H_FOAM_LEN] = 0;
    }

    /// Every region the threaded drivers write directly.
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
            return Err(Error::WorkspaceMismatch { what: "screen grid (camera size or spacing)" });
        }
        let capacity = self.layout.capacities.water;
        if particles > capacity {
            return Err(Error::TooManyParticles { count: particles, capacity });
        }
        Ok(())
    }

    /// Runs projection then splat over the whole screen on this thread with the fast path
    /// (METHOD §1); the std adapter's threaded driver gives bit-identical maps.
    pub fn project_and_splat(
        &mut self,
        camera: &Camera,
        params: &Params,
        water: &WaterView,
    ) -> Result<(ProjectStats, SplatStats)> {
        self.check(&camera.grid(), water.len())?;
        let ps = crate::project::project(camera, params, water, &mut self.projected)?;
        self.header[H_PROJECTED] = ps.kept as u64;
        let view = self.projected.view(ps.kept);
        let ss = crate::splat::splat(camera, params, &view, water, &mut self.maps)?;
        Ok((ps, ss))
    }

    /// Runs the source stages of METHOD §2–6 on the maps of the last splat: the curvature map
    /// when the candidate mask reads it (`curvature_threshold` > 0) or `want_curvature` asks
    /// for it, then the candidate mask, marching squares, back-projection and emission of
    /// frame `frame` into the foam pool. `control` is the optional user mask M of METHOD §13.
    pub fn sources(
        &mut self,
        camera: &Camera,
        params: &Params,
        frame: u64,
        control: Option<&[f32]>,
        want_curvature: bool,
    ) -> Result<(Option<CurvatureStats>, SourceStats)> {
        self.sources_with(&mut crate::Serial, camera, params, frame, control, want_curvature)
    }

    /// [`Workspace::sources`] with the emission cut into chunks through `runner`.
    pub(crate) fn sources_with<R: crate::Runner>(
        &mut self,
        runner: &mut R,
        camera: &Camera,
        params: &Params,
        frame: u64,
        control: Option<&[f32]>,
        want_curvature: bool,
    ) -> Result<(Option<CurvatureStats>, SourceStats)> {
        self.check(&camera.grid(), 0)?;
        let maps = self.maps.as_maps();
        let use_curvature = params.curvature_threshold > 0.0;
        let cs = if use_curvature || want_curvature {
            Some(crate::curvature::curvature(camera, params, &maps, &mut self.curvature)?)
        } else {
            None
        };
        let input = SourceInput {
            maps,
            curvature: use_curvature.then_some(&*self.curvature.curvature),
            control,
        };
        let result = crate::source::sources_with(
            runner,
            camera,
            params,
            frame,
            &input,
            &mut self.candidates,
            &mut self.triangles,
            &mut self.foam,
        );
        self.header[H_TRIANGLES] = self.triangles.len() as u64;
        self.header[H_FOAM_LEN] = self.foam.len() as u64;
        self.header[H_FOAM_NEXT_ID] = self.foam.next_id() as u64;
        Ok((cs, result?))
    }
}

impl<'a> Workspace<'a> {
    /// Every region the foam dynamics of [`crate::Pipeline`] read and write.
    pub(crate) fn dynamics_parts(&mut self) -> DynamicsParts<'_, 'a> {
        DynamicsParts {
            foam: &mut self.foam,
            grid_u32: self.grid_u32,
            grid_f32: self.grid_f32,
            water_grid_u32: self.water_grid_u32,
            water_grid_f32: self.water_grid_f32,
            samples: self.samples,
            sample_count: self.sample_count,
            maps: self.maps.as_maps(),
            curvature: &mut self.curvature,
        }
    }

    /// The density stage's scratch, the foam pool and the maps (METHOD §10).
    pub(crate) fn density_parts(
        &mut self,
    ) -> Result<(DensityBuffers<'_>, &mut FoamPool<'a>, Maps<'_>)> {
        let bufs = DensityBuffers::carve(
            &self.layout.grid,
            self.layout.capacities.foam,
            self.density_f32,
            self.density_u32,
            self.density_rho,
            self.density_cell_start,
        )?;
        Ok((bufs, &mut self.foam, self.maps.as_maps()))
    }

    /// Writes the foam pool's length to the header (after a stage that deleted foam).
    pub(crate) fn sync_foam_len(&mut self) {
        self.header[H_FOAM_LEN] = self.foam.len() as u64;
    }

    /// Empties the candidate mask and the triangle list, for a frame whose sources did not run.
    pub(crate) fn clear_sources(&mut self) {
        self.candidates.clear_all();
        self.triangles.set_len(0);
        self.header[H_TRIANGLES] = 0;
    }

    /// Ages the foam by `dt` and deletes the dead and the foam outside `domain` (METHOD §11,
    /// [`crate::lifetime::age`]).
    pub fn age(&mut self, params: &Params, dt: f32, domain: &Domain) -> Result<LifetimeStats> {
        let stats = crate::lifetime::age(params, dt, domain, &mut self.foam);
        self.header[H_FOAM_LEN] = self.foam.len() as u64;
        stats
    }
}

/// The regions of [`Workspace::dynamics_parts`].
pub(crate) struct DynamicsParts<'w, 'a> {
    pub(crate) foam: &'w mut FoamPool<'a>,
    pub(crate) grid_u32: &'w mut [u32],
    pub(crate) grid_f32: &'w mut [f32],
    pub(crate) water_grid_u32: &'w mut [u32],
    pub(crate) water_grid_f32: &'w mut [f32],
    pub(crate) samples: &'w mut [f32],
    pub(crate) sample_count: &'w mut [u32],
    pub(crate) maps: Maps<'w>,
    pub(crate) curvature: &'w mut CurvatureMut<'a>,
}

fn check_len(layout: &Layout, got: usize) -> Result<()> {
    // Whether a short block fits would otherwise depend on where it starts.
    if got < layout.bytes() {
        return Err(Error::BufferTooSmall { buffer: "workspace", needed: layout.bytes(), got });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layout() -> Layout {
        let grid = ScreenGrid { width: 64.0, height: 40.0, spacing: 2.0, nx: 33, ny: 21 };
        Layout::new(grid, Capacities::water_only(10))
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
        let other = Layout::new(l.grid, Capacities::water_only(11));
        assert!(Workspace::resume(other, bytemuck::cast_slice_mut(&mut *block)).is_err());
    }
}
