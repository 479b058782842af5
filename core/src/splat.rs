//! Splat stage (METHOD §1 eq. 4–5): every projected particle writes the nodes (i, j) with
//! (ih − xp)² + (jh − yp)² ≤ rp² a hemisphere depth z* = zp − rz·√(1 − q²/rp²), evaluated as
//! zp − (rz/rp)·√(rp² − q²) (one divide per particle, not per node); where z* is
//! in front of the stored depth, the node takes z*, the particle's d (map D) and its water
//! velocity. Particles are visited in index order and only a strictly nearer z* wins, so ties
//! go to the lower particle index whatever the thread count.
//!
//! Nodes tested per particle: the bounding box ⌊(xp − rp)/h⌋ − 1 ..= ⌈(xp + rp)/h⌉ + 1 (and
//! likewise in y), clipped to the screen, which contains every node inside the circle; the
//! fast path runs `f32x8` windows along each row of it. Each band first clears the tiles the
//! previous frame occupied and then sets the bit of every tile a footprint covers.
//!
//! **Tolerance contract**: bit-identical maps and counts to
//! [`crate::reference::splat`]`::<f32>` (same operations in the same order, no fusing).

use crate::camera::Camera;
use crate::error::Result;
use crate::grid::{MapsMut, ScreenGrid, TILE};
use crate::lane::{Half, Lane, Wide, ones};
use crate::params::Params;
use crate::project::ProjectConsts;
use crate::real::Real;
use crate::water::WaterView;
use crate::workspace::Projected;

/// What the splat stage did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SplatStats {
    /// Particles splatted (summed over bands, so a particle spanning two bands counts twice).
    pub particles: usize,
    /// (particle, node) pairs inside a footprint (eq. 4).
    pub node_hits: usize,
    /// Node writes that won the depth test (eq. 5).
    pub node_writes: usize,
    /// Tiles holding a covered node.
    pub tiles_occupied: usize,
}

impl SplatStats {
    /// Sums the counts of disjoint bands.
    pub fn merge(self, o: Self) -> Self {
        Self {
            particles: self.particles + o.particles,
            node_hits: self.node_hits + o.node_hits,
            node_writes: self.node_writes + o.node_writes,
            tiles_occupied: self.tiles_occupied + o.tiles_occupied,
        }
    }
}

/// Per-frame constants of eq. 4–5 in precision `R`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SplatConsts<R> {
    /// The node grid.
    pub grid: ScreenGrid,
    /// Node spacing h.
    pub spacing: R,
    /// rz of eq. 3.
    pub radius_z: R,
}

impl<R: Real> SplatConsts<R> {
    /// Constants for a camera and parameters.
    pub fn new(camera: &Camera, params: &Params) -> Result<Self> {
        let k = ProjectConsts::<R>::new(camera, params)?;
        let grid = camera.grid();
        Ok(Self { grid, spacing: R::from_f32(grid.spacing), radius_z: k.radius_z })
    }

    /// Inclusive node range of the bounding box of a footprint along one axis, clipped to
    /// `lo..=hi`; `None` when empty.
    #[inline]
    pub fn node_span(&self, centre: R, rp: R, lo: usize, hi: usize) -> Option<(usize, usize)> {
        let a = ((centre - rp) / self.spacing).floor_i64().saturating_sub(1);
        let b = ((centre + rp) / self.spacing).ceil_i64().saturating_add(1);
        let a = a.max(lo as i64);
        let b = b.min(hi as i64);
        (a <= b).then_some((a as usize, b as usize))
    }
}

impl SplatConsts<f32> {
    /// The nodes a footprint can hit, `((i0, i1), (j0, j1))` inclusive, within the whole
    /// screen: the bounding box of [`SplatConsts::node_span`] (the reference's loop), with the
    /// end columns i dropped where fl(fl(i·h − xp)²) > rp² and the end rows j where
    /// fl(fl(j·h − yp)²) > rp². Such a node is outside in every row (or column), because
    /// q² = fl(fl(dx²) + fl(dy²)) is at least either term, so the splat over the tightened box
    /// is the splat over the box, and every row left has fl(dy²) ≤ rp². `None` when no node
    /// can be hit.
    #[inline]
    pub fn footprint(&self, xp: f32, yp: f32, rp: f32) -> Option<((usize, usize), (usize, usize))> {
        let g = &self.grid;
        let x = self.node_span(xp, rp, 0, g.nx - 1)?;
        let y = self.node_span(yp, rp, 0, g.ny - 1)?;
        let (h, rp2) = (self.spacing, rp * rp);
        Some((tighten(xp, h, rp2, x)?, tighten(yp, h, rp2, y)?))
    }
}

/// Largest grid dimension for which [`footprints`] runs in lanes (node indices and the
/// clamped quotients stay below 2²², where adding and subtracting 1.5·2²³ rounds to an
/// integer exactly, and 2²³ + n carries n in its low mantissa bits).
const LANE_SPAN_MAX: usize = 1 << 21;

/// Calls `f` with the [`SplatParticle`] of every particle `i` of `range` whose footprint
/// ([`SplatConsts::footprint`], as inclusive node ranges) is not empty, in increasing `i`,
/// with `id` = i. Computes the footprints `WIDTH` particles at a time; the particles must be
/// projected ones (finite xp, yp and rp > 0), which is what [`crate::project`] writes.
pub fn footprints(
    k: &SplatConsts<f32>,
    proj: &Projected,
    range: core::ops::Range<usize>,
    mut f: impl FnMut(SplatParticle),
) {
    let g = &k.grid;
    let mut i = range.start;
    if g.nx <= LANE_SPAN_MAX && g.ny <= LANE_SPAN_MAX {
        while i + <Wide as Lane>::WIDTH <= range.end {
            footprint_lanes::<Wide>(k, proj, i, &mut f);
            i += <Wide as Lane>::WIDTH;
        }
        while i < range.end {
            footprint_lanes::<f32>(k, proj, i, &mut f);
            i += 1;
        }
    } else {
        for i in i..range.end {
            let (xp, yp, zp, rp) = (proj.xp[i], proj.yp[i], proj.zp[i], proj.rp[i]);
            if let Some(((i0, i1), (j0, j1))) = k.footprint(xp, yp, rp) {
                let (i0, i1, j0, j1) = (i0 as u32, i1 as u32, j0 as u32, j1 as u32);
                f(SplatParticle { xp, yp, zp, rp, id: i as u32, i0, i1, j0, j1 });
            }
        }
    }
}

/// [`SplatConsts::footprint`] of particles `i..i + L::WIDTH` in float lanes. Clamping the
/// quotients to [−2, hi + 2] first keeps every value exact and changes no result: below, the
/// span starts at 0 either way; above, it is empty either way.
#[inline(always)]
fn footprint_lanes<L: Lane>(
    k: &SplatConsts<f32>,
    proj: &Projected,
    i: usize,
    f: &mut impl FnMut(SplatParticle),
) {
    let (xp, yp, rp) = (L::load(&proj.xp[i..]), L::load(&proj.yp[i..]), L::load(&proj.rp[i..]));
    let (h, rp2, one, zero) = (L::splat(k.spacing), rp * rp, L::splat(1.0), L::splat(0.0));
    let min = |a: L, b: L| L::select(a.lt(b), a, b);
    let max = |a: L, b: L| L::select(a.gt(b), a, b);
    let out = |n: L, c: L| {
        let d = n * h - c;
        (d * d).gt(rp2)
    };
    let span = |c: L, last: usize| {
        let hi = L::splat(last as f32);
        let (lo2, hi2) = (L::splat(-2.0), L::splat(last as f32 + 2.0));
        let va = min(max((c - rp) / h, lo2), hi2);
        let vb = min(max((c + rp) / h, lo2), hi2);
        // v + 1.5·2²³ − 1.5·2²³ is v rounded to an integer, exactly, for |v| < 2²².
        let magic = L::splat(12_582_912.0);
        let (ra, rb) = ((va + magic) - magic, (vb + magic) - magic);
        let floor_a = L::select(ra.gt(va), ra - one, ra);
        let ceil_b = L::select(rb.lt(vb), rb + one, rb);
        let a = max(floor_a - one, zero);
        let b = min(ceil_b + one, hi);
        // Tighten (see `tighten`): advance a while it is out and short of b, then b.
        let mut a = a;
        loop {
            let m = out(a, c) & a.lt(b);
            if L::bits(m) == 0 {
                break;
            }
            a = L::select(m, a + one, a);
        }
        let mut b = b;
        loop {
            let m = out(b, c) & b.gt(a);
            if L::bits(m) == 0 {
                break;
            }
            b = L::select(m, b - one, b);
        }
        let empty = a.gt(b) | (a.ge(b) & out(a, c));
        (a, b, empty)
    };
    let (i0, i1, ex) = span(xp, k.grid.nx - 1);
    let (j0, j1, ey) = span(yp, k.grid.ny - 1);
    let mut bits = L::bits(!(ex | ey));
    // 2²³ + n holds n in its mantissa: the bits give the integer without a conversion.
    let bias = L::splat(8_388_608.0);
    // Once per lane group, so that the particles read arrays rather than spill vectors.
    let mut lanes = [[0.0f32; 8]; 8];
    let ends = [i0, i1, j0, j1].map(|v| v + bias);
    let zp = L::load(&proj.zp[i..]);
    for (v, e) in [xp, yp, zp, rp].into_iter().chain(ends).zip(&mut lanes) {
        v.store(e);
    }
    let [xp, yp, zp, rp, i0, i1, j0, j1] = &lanes;
    let int = |e: &[f32; 8], lane: usize| e[lane].to_bits() - 0x4b00_0000;
    while bits != 0 {
        let l = bits.trailing_zeros() as usize;
        bits &= bits - 1;
        f(SplatParticle {
            xp: xp[l],
            yp: yp[l],
            zp: zp[l],
            rp: rp[l],
            id: (i + l) as u32,
            i0: int(i0, l),
            i1: int(i1, l),
            j0: int(j0, l),
            j1: int(j1, l),
        });
    }
}

/// Drops the end nodes n of `a..=b` with fl(fl(n·h − c)²) > rp², down to the nodes with
/// fl(d²) ≤ rp²; `None` when there are none. Those form one interval (fl(n·h) − c is
/// non-decreasing in n), so the loops stop at it, and every dropped node is out in every row
/// (or column).
#[inline(always)]
fn tighten(c: f32, h: f32, rp2: f32, (mut a, mut b): (usize, usize)) -> Option<(usize, usize)> {
    let out = |n: usize| {
        let d = n as f32 * h - c;
        d * d > rp2
    };
    while out(a) && a < b {
        a += 1;
    }
    while out(b) && b > a {
        b -= 1;
    }
    (a < b || !out(a)).then_some((a, b))
}

/// One particle as the binned splat reads it: its projection and an id that the driver maps
/// back to its |Δv| and velocity after the splat (see [`splat_winners`] and
/// [`resolve_winners`]). Drivers that bin particles copy these into the bins so the splat
/// streams through memory whatever the input order.
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub struct SplatParticle {
    /// xp in pixels.
    pub xp: f32,
    /// yp in pixels.
    pub yp: f32,
    /// zp = z'.
    pub zp: f32,
    /// rp in pixels.
    pub rp: f32,
    /// The driver's id of the particle (anything but [`NO_WINNER`]).
    pub id: u32,
    /// Node columns `i0..=i1` and rows `j0..=j1` to visit: [`SplatConsts::footprint`].
    pub i0: u32,
    /// See `i0`.
    pub i1: u32,
    /// See `i0`.
    pub j0: u32,
    /// See `i0`.
    pub j1: u32,
}

/// The id of a node no particle won (the initial value of a winner map).
pub const NO_WINNER: u32 = u32::MAX;

/// Splats `order` (increasing indices into `proj`) into one band of the maps with the fast
/// path, after clearing the band's previously occupied tiles. `velocity` are the water velocity
/// columns `proj.src` indexes.
pub fn splat_band(
    k: &SplatConsts<f32>,
    proj: &Projected,
    velocity: [&[f32]; 3],
    order: impl Iterator<Item = usize>,
    maps: &mut MapsMut,
) -> SplatStats {
    maps.clear_occupied();
    let mut stats = SplatStats::default();
    if maps.rows > 0 {
        let band = (maps.row0, maps.row0 + maps.rows - 1);
        for p in order {
            stats.particles += 1;
            let (xp, yp, rp) = (proj.xp[p], proj.yp[p], proj.rp[p]);
            let Some((cols, rows)) = k.footprint(xp, yp, rp) else {
                continue;
            };
            let rows = (rows.0.max(band.0), rows.1.min(band.1));
            if rows.0 > rows.1 {
                continue;
            }
            let s = proj.src[p] as usize;
            let mut sink =
                Values { dv: proj.dv[p], vel: [velocity[0][s], velocity[1][s], velocity[2][s]] };
            let at = Footprint { xp, yp, zp: proj.zp[p], rp, cols, rows };
            dispatch(k, &at, maps, &mut sink, &mut stats);
        }
    } else {
        stats.particles = order.count();
    }
    stats.tiles_occupied = maps.occupied_tiles();
    stats
}

/// Splats `particles` in order into the depth map of one band and records in `winners` (the
/// band's nodes, row-major like `maps.depth`, [`NO_WINNER`] where no particle won yet) the id
/// of the particle each node's depth came from, adding to `stats` (`particles` counts the
/// slice). Leaves D and the velocity maps alone: [`resolve_winners`] fills them in once the
/// band has seen all its particles, so the inner loop blends two maps instead of five.
///
/// As long as every node sees its particles in the same order, splatting a band's particles
/// with this and then resolving gives the maps of [`splat_band`] bit for bit. Call
/// [`MapsMut::clear_occupied`] on the band first.
pub fn splat_winners(
    k: &SplatConsts<f32>,
    particles: &[SplatParticle],
    maps: &mut MapsMut,
    winners: &mut [u32],
    stats: &mut SplatStats,
) {
    stats.particles += particles.len();
    if maps.rows == 0 {
        return;
    }
    debug_assert_eq!(winners.len(), maps.depth.len());
    let mut sink = Winner { ids: bytemuck::cast_slice_mut(winners), id: 0.0 };
    let band = (maps.row0, maps.row0 + maps.rows - 1);
    for p in particles {
        if let Some(at) = Footprint::in_band(p, band) {
            sink.id = f32::from_bits(p.id);
            dispatch(k, &at, maps, &mut sink, stats);
        }
    }
}

/// Completes a band splatted with [`splat_winners`]: every node of an occupied tile whose
/// winner is some id takes D and the velocity `value(id)` returns (|Δv|, velocity), and its
/// winner is reset to [`NO_WINNER`], so the winner map is ready for the next frame without a
/// fill.
pub fn resolve_winners(
    maps: &mut MapsMut,
    winners: &mut [u32],
    mut value: impl FnMut(u32) -> (f32, [f32; 3]),
) {
    let nx = maps.grid.nx;
    let wpr = maps.grid.tile_words_per_row();
    for local_ty in 0..maps.rows.div_ceil(TILE) {
        let r0 = local_ty * TILE;
        let r1 = (r0 + TILE).min(maps.rows);
        for w in 0..wpr {
            let mut bits = maps.tiles[local_ty * wpr + w];
            while bits != 0 {
                let tx = w * 64 + bits.trailing_zeros() as usize;
                bits &= bits - 1;
                let i0 = tx * TILE;
                let i1 = (i0 + TILE).min(nx);
                for r in r0..r1 {
                    let row0 = r * nx + i0;
                    for (k, w) in winners[row0..r * nx + i1].iter_mut().enumerate() {
                        if *w != NO_WINNER {
                            let (d, v) = value(*w);
                            let n = row0 + k;
                            maps.accel[n] = d;
                            maps.vel_x[n] = v[0];
                            maps.vel_y[n] = v[1];
                            maps.vel_z[n] = v[2];
                            *w = NO_WINNER;
                        }
                    }
                }
            }
        }
    }
}

/// Splats every projected particle into the whole screen (fast path).
pub fn splat(
    camera: &Camera,
    params: &Params,
    proj: &Projected,
    water: &WaterView,
    maps: &mut MapsMut,
) -> Result<SplatStats> {
    water.check()?;
    let k = SplatConsts::<f32>::new(camera, params)?;
    let velocity = [water.vx, water.vy, water.vz];
    maps.clear_occupied();
    let mut stats = SplatStats { particles: proj.len(), ..SplatStats::default() };
    if maps.rows > 0 {
        // [`splat_band`] over every particle, with the footprints computed in lanes.
        let band = (maps.row0, maps.row0 + maps.rows - 1);
        footprints(&k, proj, 0..proj.len(), |e| {
            let Some(at) = Footprint::in_band(&e, band) else { return };
            let p = e.id as usize;
            let s = proj.src[p] as usize;
            let mut sink =
                Values { dv: proj.dv[p], vel: [velocity[0][s], velocity[1][s], velocity[2][s]] };
            dispatch(&k, &at, maps, &mut sink, &mut stats);
        });
    }
    stats.tiles_occupied = maps.occupied_tiles();
    Ok(stats)
}

/// What a node a particle wins takes besides its depth.
trait Sink {
    /// Whether to blend and store on every hit window rather than branch on a win: a branch
    /// on the end of the divide–square-root chain mispredicts often, and with two maps the
    /// stores are cheaper than the mispredictions.
    const ALWAYS_STORE: bool;
    /// Blends the particle's payload into the nodes `at..at + L::WIDTH` of the band where
    /// `win` is set.
    fn win<L: Lane>(&mut self, maps: &mut MapsMut, at: usize, win: L::Mask);
}

/// D and velocity written straight into the maps.
struct Values {
    dv: f32,
    vel: [f32; 3],
}

impl Sink for Values {
    const ALWAYS_STORE: bool = false;
    #[inline(always)]
    fn win<L: Lane>(&mut self, maps: &mut MapsMut, at: usize, win: L::Mask) {
        let [vx, vy, vz] = self.vel;
        L::splat(self.dv).merge_store(win, &mut maps.accel[at..]);
        L::splat(vx).merge_store(win, &mut maps.vel_x[at..]);
        L::splat(vy).merge_store(win, &mut maps.vel_y[at..]);
        L::splat(vz).merge_store(win, &mut maps.vel_z[at..]);
    }
}

/// The particle's id (its bits carried in an f32 lane; selects move bits, never round them)
/// written into a winner map.
struct Winner<'a> {
    ids: &'a mut [f32],
    id: f32,
}

impl Sink for Winner<'_> {
    const ALWAYS_STORE: bool = true;
    #[inline(always)]
    fn win<L: Lane>(&mut self, _maps: &mut MapsMut, at: usize, win: L::Mask) {
        L::splat(self.id).merge_store(win, &mut self.ids[at..]);
    }
}

/// A particle and the nodes to visit: columns `cols` and rows `rows` (inclusive, inside the
/// screen and the band, non-empty).
struct Footprint {
    xp: f32,
    yp: f32,
    zp: f32,
    rp: f32,
    cols: (usize, usize),
    rows: (usize, usize),
}

impl Footprint {
    /// A binned particle's footprint with its rows clipped to the band `rows` (inclusive);
    /// `None` when none is left.
    #[inline(always)]
    fn in_band(p: &SplatParticle, band: (usize, usize)) -> Option<Self> {
        let rows = ((p.j0 as usize).max(band.0), (p.j1 as usize).min(band.1));
        let cols = (p.i0 as usize, p.i1 as usize);
        (rows.0 <= rows.1).then_some(Self { xp: p.xp, yp: p.yp, zp: p.zp, rp: p.rp, cols, rows })
    }
}

/// A particle's hemisphere in lanes (eq. 4): z* = zp − slope·√(rp² − q²), slope = rz/rp.
#[derive(Clone, Copy)]
struct Hemisphere<L> {
    zp: L,
    slope: L,
    rp2: L,
}

impl<L: Lane> Hemisphere<L> {
    /// Eq. 5 on the window of nodes `at..at + L::WIDTH` of the band, whose q² are `q2`: the
    /// lanes `inside` the footprint whose z* is nearer than the stored depth take it and the
    /// sink's payload. Returns the number of nodes written.
    #[inline(always)]
    fn depth_test<S: Sink>(
        &self,
        maps: &mut MapsMut,
        sink: &mut S,
        at: usize,
        inside: L::Mask,
        q2: L,
    ) -> usize {
        let z_new = self.zp - self.slope * (self.rp2 - q2).sqrt();
        let z_old = L::load(&maps.depth[at..]);
        let win = inside & z_new.lt(z_old);
        let win_bits = L::bits(win);
        // Behind everything written so far: the other maps keep their values.
        if S::ALWAYS_STORE || win_bits != 0 {
            z_new.merge_store(win, &mut maps.depth[at..]);
            sink.win::<L>(maps, at, win);
        }
        ones(win_bits)
    }
}

/// Runs the kernel with 4-lane windows when a row's columns fit in one (without AVX, where
/// the 8-lane type is two SSE halves), else with the bulk lane type (scalar lanes on grids
/// narrower than a window).
#[inline(always)]
fn dispatch<S: Sink>(
    k: &SplatConsts<f32>,
    f: &Footprint,
    maps: &mut MapsMut,
    sink: &mut S,
    stats: &mut SplatStats,
) {
    let nx = k.grid.nx;
    let width = f.cols.1 - f.cols.0 + 1;
    // With AVX a full window costs what a half one does, and the branch would mispredict.
    let half = cfg!(not(target_feature = "avx")) && width <= <Half as Lane>::WIDTH;
    if half && nx >= <Half as Lane>::WIDTH {
        splat_particle::<Half, S>(k, f, maps, sink, stats);
    } else if nx >= <Wide as Lane>::WIDTH {
        splat_particle::<Wide, S>(k, f, maps, sink, stats);
    } else {
        splat_particle::<f32, S>(k, f, maps, sink, stats);
    }
}

/// The splat kernel: one particle into the band `maps`, in windows of `L::WIDTH` nodes along
/// each row of its footprint.
///
/// Along a row, fl(i·h) − xp is non-decreasing in i, so q² = fl(fl(dx²) + dy²) is
/// non-increasing then non-decreasing and the nodes with q² ≤ rp² form one interval; clipped
/// to the columns it stays one, so a window's hits are the lanes from its first to its last
/// set bit. Every non-empty row interval contains the column nearest xp, so the union over
/// the rows of one tile row is an interval too, and the occupancy bits are set once per tile
/// row from it.
#[inline(always)]
fn splat_particle<L: Lane, S: Sink>(
    k: &SplatConsts<f32>,
    f: &Footprint,
    maps: &mut MapsMut,
    sink: &mut S,
    stats: &mut SplatStats,
) {
    let nx = k.grid.nx;
    let Footprint { xp, yp, zp, rp, cols: (i_lo, i_hi), rows: (j_lo, j_hi) } = *f;
    let (h, rp2) = (k.spacing, rp * rp);
    let (lx, lh, lrp2, lhi) = (L::splat(xp), L::splat(h), L::splat(rp2), L::splat(i_hi as f32));
    let hemi = Hemisphere { zp: L::splat(zp), slope: L::splat(k.radius_z / rp), rp2: lrp2 };
    let (mut hits, mut writes) = (0usize, 0usize);
    let s = i_lo.min(nx - L::WIDTH);
    if i_hi < s + L::WIDTH {
        // One window holds every row's columns (most footprints): fl(dx²) and the column
        // mask are the same in every row, and the hit columns of a tile row are the union
        // of its rows' hit bits.
        let idx = L::ramp(s as f32);
        let dx = idx * lh - lx;
        let (dx2, cols) = (dx * dx, idx.ge(L::splat(i_lo as f32)) & idx.le(lhi));
        let mark = |maps: &mut MapsMut, j: usize, bits: u32| {
            maps.mark(
                j,
                s + bits.trailing_zeros() as usize,
                s + (31 - bits.leading_zeros()) as usize,
            )
        };
        let mut union = 0u32;
        for j in j_lo..j_hi + 1 {
            if j % TILE == 0 && union != 0 {
                mark(maps, j - 1, union);
                union = 0;
            }
            let dy = j as f32 * h - yp;
            let q2 = dx2 + L::splat(dy * dy);
            let inside = q2.le(lrp2) & cols;
            let inside_bits = L::bits(inside);
            if inside_bits == 0 {
                continue;
            }
            writes += hemi.depth_test(maps, sink, (j - maps.row0) * nx + s, inside, q2);
            hits += ones(inside_bits);
            union |= inside_bits;
        }
        if union != 0 {
            mark(maps, j_hi, union);
        }
        stats.node_hits += hits;
        stats.node_writes += writes;
        return;
    }
    // Union of the hit columns over the rows of the current tile row.
    let (mut lo, mut hi) = (usize::MAX, 0usize);
    for j in j_lo..j_hi + 1 {
        if j % TILE == 0 && lo <= hi {
            maps.mark(j - 1, lo, hi);
            (lo, hi) = (usize::MAX, 0);
        }
        let dy = j as f32 * h - yp;
        let dy2 = dy * dy;
        if dy2 > rp2 {
            continue;
        }
        let ldy2 = L::splat(dy2);
        let row = (j - maps.row0) * nx;
        let mut i = i_lo;
        while i <= i_hi {
            // Shift the last window left to stay inside the row; lanes before `i` are masked.
            let s = i.min(nx - L::WIDTH);
            let idx = L::ramp(s as f32);
            let dx = idx * lh - lx;
            let q2 = dx * dx + ldy2;
            let inside = q2.le(lrp2) & idx.ge(L::splat(i as f32)) & idx.le(lhi);
            let inside_bits = L::bits(inside);
            if inside_bits != 0 {
                writes += hemi.depth_test(maps, sink, row + s, inside, q2);
                let first = s + inside_bits.trailing_zeros() as usize;
                let last = s + (31 - inside_bits.leading_zeros()) as usize;
                hits += last + 1 - first;
                lo = lo.min(first);
                hi = hi.max(last);
            }
            i = s + L::WIDTH;
        }
    }
    if lo <= hi {
        maps.mark(j_hi, lo, hi);
    }
    stats.node_hits += hits;
    stats.node_writes += writes;
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use std::{vec, vec::Vec};

    /// The lane footprints equal the scalar ones, particle by particle, on edge values and
    /// every lane tail; the scalar ones lie in the reference's box and drop only nodes that
    /// are out in every row.
    #[test]
    fn footprints_in_lanes_equal_the_scalar_footprint() {
        let grid = ScreenGrid { width: 64.0, height: 40.0, spacing: 2.0, nx: 33, ny: 21 };
        let k = SplatConsts { grid, spacing: 2.0f32, radius_z: 0.1 };
        let pos = [
            -3e38, -1e7, -50.0, -3.3, -1.0, -0.0, 0.0, 0.5, 1.999, 2.0, 2.0001, 39.0, 40.0, 45.0,
            63.0, 64.0, 69.0, 1e7, 3e38,
        ];
        let radii = [1e-30, 1e-3, 0.5, 1.0, 1.9, 2.0, 2.1, 7.3, 1e5, 1e30, 3e38];
        let (mut xs, mut ys, mut rs) = (Vec::new(), Vec::new(), Vec::new());
        for (a, &x) in pos.iter().enumerate() {
            for (b, &r) in radii.iter().enumerate() {
                xs.push(x);
                ys.push(pos[(a * 7 + b * 3) % pos.len()]);
                rs.push(r);
            }
        }
        let n = xs.len();
        let zeros = vec![0.0f32; n];
        let src = vec![0u32; n];
        for len in (0..=17).chain([n]) {
            let proj = Projected {
                xp: &xs[..len],
                yp: &ys[..len],
                zp: &zeros[..len],
                rp: &rs[..len],
                dv: &zeros[..len],
                src: &src[..len],
            };
            let mut got = Vec::new();
            footprints(&k, &proj, 0..len, |e| {
                let i = e.id as usize;
                assert_eq!([e.xp, e.yp, e.zp, e.rp], [xs[i], ys[i], zeros[i], rs[i]]);
                got.push((i, [e.i0, e.i1, e.j0, e.j1]));
            });
            let want: Vec<_> = (0..len)
                .filter_map(|i| {
                    let ((i0, i1), (j0, j1)) = k.footprint(xs[i], ys[i], rs[i])?;
                    Some((i, [i0 as u32, i1 as u32, j0 as u32, j1 as u32]))
                })
                .collect();
            assert_eq!(got, want, "length {len}");
        }
        for i in 0..n {
            let (x, y, r) = (xs[i], ys[i], rs[i]);
            let bx = k.node_span(x, r, 0, grid.nx - 1);
            let by = k.node_span(y, r, 0, grid.ny - 1);
            let rp2 = r * r;
            let out = |n: usize, c: f32| {
                let d = n as f32 * 2.0 - c;
                d * d > rp2
            };
            match k.footprint(x, y, r) {
                Some(((i0, i1), (j0, j1))) => {
                    let ((a, b), (c, d)) = (bx.unwrap(), by.unwrap());
                    assert!(a <= i0 && i0 <= i1 && i1 <= b && c <= j0 && j0 <= j1 && j1 <= d);
                    assert!((a..i0).chain(i1 + 1..=b).all(|n| out(n, x)), "particle {i}");
                    assert!((c..j0).chain(j1 + 1..=d).all(|n| out(n, y)), "particle {i}");
                    assert!((j0..=j1).all(|n| !out(n, y)), "particle {i}");
                }
                None => {
                    let all_out = |s: Option<(usize, usize)>, c: f32| {
                        s.is_none_or(|(a, b)| (a..=b).all(|n| out(n, c)))
                    };
                    assert!(all_out(bx, x) || all_out(by, y), "particle {i}");
                }
            }
        }
    }
}
