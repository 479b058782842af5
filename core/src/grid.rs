//! The screen node grid (METHOD §1) and its tiling (DESIGN "Data layout").
//!
//! Node (i, j) sits at pixel (i·h, j·h); j grows upward like yp of eq. 2. Maps are row-major
//! `nx × ny` f32 grids split into [`TILE`]×[`TILE`]-node tiles with one occupancy bit each, so
//! stages skip empty screen.

/// Tile edge in nodes.
pub const TILE: usize = 32;

/// Largest number of nodes a grid may have (keeps node coordinates exact in f32 and indices in
/// u32).
pub const MAX_NODES: u64 = 1 << 26;

/// Dimensions of the node grid and its tiling.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScreenGrid {
    /// Screen width W in pixels.
    pub width: f32,
    /// Screen height H in pixels.
    pub height: f32,
    /// Node spacing h in pixels.
    pub spacing: f32,
    /// Nodes per row: ⌊W/h⌋ + 1 (nodes i = 0..=W/h).
    pub nx: usize,
    /// Node rows: ⌊H/h⌋ + 1.
    pub ny: usize,
}

impl ScreenGrid {
    /// Nodes in the whole grid.
    pub fn nodes(&self) -> usize {
        self.nx * self.ny
    }
    /// Tiles per row.
    pub fn tiles_x(&self) -> usize {
        self.nx.div_ceil(TILE)
    }
    /// Tile rows.
    pub fn tiles_y(&self) -> usize {
        self.ny.div_ceil(TILE)
    }
    /// u64 words of occupancy bits per tile row (rows are padded to whole words so a band of
    /// tile rows owns a contiguous, disjoint slice of the bitset).
    pub fn tile_words_per_row(&self) -> usize {
        self.tiles_x().div_ceil(64)
    }
    /// u64 words of the whole occupancy bitset.
    pub fn tile_words(&self) -> usize {
        self.tile_words_per_row() * self.tiles_y()
    }
}

/// Read-only view of the screen maps (METHOD §1 eq. 4–5): depth Z (+∞ where empty), acceleration
/// D and the water velocity of the front-most particle (0 where empty).
#[derive(Clone, Copy, Debug)]
pub struct Maps<'a> {
    /// Grid dimensions.
    pub grid: ScreenGrid,
    /// Z: depth z' of the front-most splat (METHOD eq. 4–5).
    pub depth: &'a [f32],
    /// D: |Δv| of the front-most particle.
    pub accel: &'a [f32],
    /// Water velocity x of the front-most particle.
    pub vel_x: &'a [f32],
    /// Water velocity y of the front-most particle.
    pub vel_y: &'a [f32],
    /// Water velocity z of the front-most particle.
    pub vel_z: &'a [f32],
    /// Occupancy bitset: bit `tx % 64` of word `ty·words_per_row + tx / 64` is set iff tile
    /// (tx, ty) holds a covered node.
    pub tiles: &'a [u64],
}

impl Maps<'_> {
    /// Whether tile (tx, ty) holds at least one covered node.
    pub fn tile_occupied(&self, tx: usize, ty: usize) -> bool {
        tile_bit(self.tiles, self.grid.tile_words_per_row(), tx, ty)
    }
    /// Number of occupied tiles.
    pub fn occupied_tiles(&self) -> usize {
        self.tiles.iter().map(|w| w.count_ones() as usize).sum()
    }
}

fn tile_bit(tiles: &[u64], words_per_row: usize, tx: usize, ty: usize) -> bool {
    tiles[ty * words_per_row + tx / 64] >> (tx % 64) & 1 == 1
}

/// Mutable view of a horizontal band of the screen maps: node rows `row0 .. row0 + rows`, where
/// `row0` is a multiple of [`TILE`]. The whole screen is one band; the std adapter splits it
/// into disjoint bands with [`MapsMut::split_at_tile_row`], one per thread task.
#[derive(Debug)]
pub struct MapsMut<'a> {
    /// Dimensions of the whole grid.
    pub grid: ScreenGrid,
    /// First node row of this band.
    pub row0: usize,
    /// Node rows in this band.
    pub rows: usize,
    /// Z of the band's rows (see [`Maps::depth`]).
    pub depth: &'a mut [f32],
    /// D of the band's rows.
    pub accel: &'a mut [f32],
    /// Velocity x of the band's rows.
    pub vel_x: &'a mut [f32],
    /// Velocity y of the band's rows.
    pub vel_y: &'a mut [f32],
    /// Velocity z of the band's rows.
    pub vel_z: &'a mut [f32],
    /// Occupancy words of the band's tile rows.
    pub tiles: &'a mut [u64],
}

impl<'a> MapsMut<'a> {
    /// Splits off the band's first `tile_rows` tile rows; the second band starts where the first
    /// ends. `tile_rows` is clamped to the band.
    pub fn split_at_tile_row(self, tile_rows: usize) -> (MapsMut<'a>, MapsMut<'a>) {
        let rows = (tile_rows * TILE).min(self.rows);
        let nodes = rows * self.grid.nx;
        let words = rows.div_ceil(TILE) * self.grid.tile_words_per_row();
        let (d0, d1) = self.depth.split_at_mut(nodes);
        let (a0, a1) = self.accel.split_at_mut(nodes);
        let (x0, x1) = self.vel_x.split_at_mut(nodes);
        let (y0, y1) = self.vel_y.split_at_mut(nodes);
        let (z0, z1) = self.vel_z.split_at_mut(nodes);
        let (t0, t1) = self.tiles.split_at_mut(words);
        let g = self.grid;
        (
            MapsMut {
                grid: g,
                row0: self.row0,
                rows,
                depth: d0,
                accel: a0,
                vel_x: x0,
                vel_y: y0,
                vel_z: z0,
                tiles: t0,
            },
            MapsMut {
                grid: g,
                row0: self.row0 + rows,
                rows: self.rows - rows,
                depth: d1,
                accel: a1,
                vel_x: x1,
                vel_y: y1,
                vel_z: z1,
                tiles: t1,
            },
        )
    }

    /// A shorter-lived handle on the same band.
    pub fn reborrow(&mut self) -> MapsMut<'_> {
        MapsMut {
            grid: self.grid,
            row0: self.row0,
            rows: self.rows,
            depth: self.depth,
            accel: self.accel,
            vel_x: self.vel_x,
            vel_y: self.vel_y,
            vel_z: self.vel_z,
            tiles: self.tiles,
        }
    }

    /// Resets the nodes of every occupied tile to empty (Z = +∞, D = v = 0) and clears the bits,
    /// so clearing costs what the previous frame covered, not the whole screen.
    pub fn clear_occupied(&mut self) {
        let wpr = self.grid.tile_words_per_row();
        let tx_n = self.grid.tiles_x();
        for local_ty in 0..self.rows.div_ceil(TILE) {
            for tx in 0..tx_n {
                if tile_bit(self.tiles, wpr, tx, local_ty) {
                    self.clear_tile(tx, local_ty);
                }
            }
        }
        self.tiles.fill(0);
    }

    /// Resets every node and bit (used once when a workspace is carved from raw memory).
    pub fn clear_all(&mut self) {
        self.depth.fill(f32::INFINITY);
        self.accel.fill(0.0);
        self.vel_x.fill(0.0);
        self.vel_y.fill(0.0);
        self.vel_z.fill(0.0);
        self.tiles.fill(0);
    }

    fn clear_tile(&mut self, tx: usize, local_ty: usize) {
        let nx = self.grid.nx;
        let i0 = tx * TILE;
        let i1 = (i0 + TILE).min(nx);
        let r0 = local_ty * TILE;
        for r in r0..(r0 + TILE).min(self.rows) {
            let span = r * nx + i0..r * nx + i1;
            self.depth[span.clone()].fill(f32::INFINITY);
            self.accel[span.clone()].fill(0.0);
            self.vel_x[span.clone()].fill(0.0);
            self.vel_y[span.clone()].fill(0.0);
            self.vel_z[span].fill(0.0);
        }
    }

    /// Marks the tiles holding nodes `i_first..=i_last` of global row `j` as occupied.
    #[inline]
    pub(crate) fn mark(&mut self, j: usize, i_first: usize, i_last: usize) {
        let wpr = self.grid.tile_words_per_row();
        let local_ty = (j - self.row0) / TILE;
        for tx in i_first / TILE..=i_last / TILE {
            self.tiles[local_ty * wpr + tx / 64] |= 1 << (tx % 64);
        }
    }

    /// Number of occupied tiles in this band.
    pub fn occupied_tiles(&self) -> usize {
        self.tiles.iter().map(|w| w.count_ones() as usize).sum()
    }

    /// Read-only view of this band (the whole screen when this is the whole-screen band).
    pub fn as_maps(&self) -> Maps<'_> {
        Maps {
            grid: self.grid,
            depth: self.depth,
            accel: self.accel,
            vel_x: self.vel_x,
            vel_y: self.vel_y,
            vel_z: self.vel_z,
            tiles: self.tiles,
        }
    }
}
