//! The foam pool (DESIGN "Data layout"): fixed-capacity structure-of-arrays columns
//! `x y z vx vy vz life age: f32`, `kind: u8` ([`FoamKind`]) and `id: u32`, borrowed from the
//! caller. Every column is `bytemuck::Pod`, so an engine can hand over its own memory. The pool
//! keeps the number of live particles and a running counter of stable ids; particles
//! `0..len()` are alive, in emission order (stages that remove particles compact stably with
//! [`FoamPool::retain`]).
//!
//! The pool never holds a non-finite value: [`FoamPool::push`] refuses one.

use crate::error::{Error, Result};
use crate::pipeline::Runner;

/// The type of a foam particle (METHOD §7), stored as its `u8` discriminant in the `kind`
/// column.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum FoamKind {
    /// Surface foam: slow, laminar water; follows the flow, long-lived.
    Surface = 0,
    /// Wave foam: fast, turbulent water; drag-advected with the wave-pattern correction.
    Wave = 1,
    /// Airborne spray: few water neighbours; ballistic.
    Spray = 2,
}

impl FoamKind {
    /// Number of kinds (the length of per-kind statistics arrays, indexed by `kind as usize`).
    pub const COUNT: usize = 3;

    /// The kind with discriminant `v`, `None` for any other byte.
    pub fn from_u8(v: u8) -> Option<Self> {
        match v {
            0 => Some(Self::Surface),
            1 => Some(Self::Wave),
            2 => Some(Self::Spray),
            _ => None,
        }
    }
}

/// One foam particle, by value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FoamParticle {
    /// Position (world).
    pub pos: [f32; 3],
    /// Velocity (world units per second).
    pub vel: [f32; 3],
    /// Remaining lifetime in seconds.
    pub life: f32,
    /// Age in seconds.
    pub age: f32,
    /// Type.
    pub kind: FoamKind,
    /// Stable id (assigned by the pool on [`FoamPool::push`]).
    pub id: u32,
}

impl FoamParticle {
    /// Whether every f32 field is finite (the pool stores only such particles).
    pub fn is_finite(&self) -> bool {
        self.pos.iter().chain(&self.vel).all(|v| v.is_finite())
            && self.life.is_finite()
            && self.age.is_finite()
    }
}

/// The caller's memory for a pool: every column of the same length (the capacity).
#[derive(Debug)]
pub struct FoamColumns<'a> {
    /// Position x.
    pub x: &'a mut [f32],
    /// Position y.
    pub y: &'a mut [f32],
    /// Position z.
    pub z: &'a mut [f32],
    /// Velocity x.
    pub vx: &'a mut [f32],
    /// Velocity y.
    pub vy: &'a mut [f32],
    /// Velocity z.
    pub vz: &'a mut [f32],
    /// Remaining lifetime (s).
    pub life: &'a mut [f32],
    /// Age (s).
    pub age: &'a mut [f32],
    /// [`FoamKind`] discriminant.
    pub kind: &'a mut [u8],
    /// Stable id.
    pub id: &'a mut [u32],
}

/// One column of a pool, for work split by column.
enum ColumnMut<'a> {
    F32(&'a mut [f32]),
    Kind(&'a mut [u8]),
    Id(&'a mut [u32]),
}

impl ColumnMut<'_> {
    /// `copy_within` on the column.
    fn copy_within(&mut self, from: core::ops::Range<usize>, to: usize) {
        match self {
            Self::F32(c) => c.copy_within(from, to),
            Self::Kind(c) => c.copy_within(from, to),
            Self::Id(c) => c.copy_within(from, to),
        }
    }

    /// Moves the runs (start, length) of `segments` (relative to `base`, increasing and
    /// disjoint) down to follow each other from `base`.
    fn close_gaps(&mut self, base: usize, segments: &[(usize, usize)]) {
        let mut to = base;
        for &(at, len) in segments {
            debug_assert!(base + at >= to);
            if base + at != to {
                self.copy_within(base + at..base + at + len, to);
            }
            to += len;
        }
    }
}

/// Entries per verdict of [`FoamColumns::retain_groups`] (the bits of a `u64`).
pub(crate) const RETAIN_GROUP: usize = 64;

impl<'a> FoamColumns<'a> {
    /// Carves the ten columns of capacity `ids.len()` out of one f32 block of at least
    /// 8·capacity entries, a kind column and an id column.
    pub fn carve(f32s: &'a mut [f32], kind: &'a mut [u8], id: &'a mut [u32]) -> Result<Self> {
        let cap = id.len();
        if f32s.len() < 8 * cap {
            return Err(Error::BufferTooSmall {
                buffer: "foam f32 columns",
                needed: 8 * cap,
                got: f32s.len(),
            });
        }
        if kind.len() < cap {
            return Err(Error::BufferTooSmall {
                buffer: "foam.kind",
                needed: cap,
                got: kind.len(),
            });
        }
        let (x, r) = f32s.split_at_mut(cap);
        let (y, r) = r.split_at_mut(cap);
        let (z, r) = r.split_at_mut(cap);
        let (vx, r) = r.split_at_mut(cap);
        let (vy, r) = r.split_at_mut(cap);
        let (vz, r) = r.split_at_mut(cap);
        let (life, r) = r.split_at_mut(cap);
        let age = &mut r[..cap];
        Ok(Self { x, y, z, vx, vy, vz, life, age, kind: &mut kind[..cap], id })
    }

    /// The stable compaction of [`FoamPool::retain`] over entries `0..n`: the kept ones end
    /// up in order at `0..kept`, and `kept` is returned; entries from `kept` to `n` are stale.
    pub(crate) fn retain_prefix(
        &mut self,
        n: usize,
        mut keep: impl FnMut(&FoamColumns, usize) -> bool,
    ) -> usize {
        self.retain_groups(n, |c, at, len| {
            (0..len).fold(0, |bits, k| bits | (keep(c, at + k) as u64) << k)
        })
    }

    /// [`FoamColumns::retain_prefix`] with the verdicts [`RETAIN_GROUP`] entries at a time:
    /// `kept(columns, at, len)` returns bit k set when entry `at + k` stays, for `at` = 0,
    /// [`RETAIN_GROUP`], 2·[`RETAIN_GROUP`], … in turn (`len` is [`RETAIN_GROUP`] but for the
    /// last group), before any entry from `at` on has moved; it may change those entries.
    pub(crate) fn retain_groups(
        &mut self,
        n: usize,
        mut kept: impl FnMut(&mut FoamColumns, usize, usize) -> u64,
    ) -> usize {
        // Kept particles move in runs (one block copy per column between two removed ones),
        // not one by one; a run already in place does not move.
        let (mut w, mut run) = (0, 0);
        for at in (0..n).step_by(RETAIN_GROUP) {
            let len = (n - at).min(RETAIN_GROUP);
            let mut dropped = !kept(self, at, len) & (u64::MAX >> (RETAIN_GROUP - len));
            while dropped != 0 {
                let r = at + dropped.trailing_zeros() as usize;
                dropped &= dropped - 1;
                if r > run {
                    self.move_run(run..r, w);
                }
                w += r - run;
                run = r + 1;
            }
        }
        self.move_run(run..n, w);
        w + n - run
    }

    /// Moves the entries `from` to start at `to` (≤ from.start) in every column.
    fn move_run(&mut self, from: core::ops::Range<usize>, to: usize) {
        if from.start == to || from.is_empty() {
            return;
        }
        // The columns written out rather than through `columns()`: over the dam break's 0.33 M
        // runs in 30 frames the enum's dispatch cost the lifetime stage 61 M instructions (11 %).
        for col in [&mut self.x, &mut self.y, &mut self.z, &mut self.vx, &mut self.vy, &mut self.vz]
        {
            col.copy_within(from.clone(), to);
        }
        self.life.copy_within(from.clone(), to);
        self.age.copy_within(from.clone(), to);
        self.kind.copy_within(from.clone(), to);
        self.id.copy_within(from, to);
    }

    /// The ten columns, for work split by column.
    fn columns(&mut self) -> [ColumnMut<'_>; 10] {
        use ColumnMut::{F32, Id, Kind};
        let Self { x, y, z, vx, vy, vz, life, age, kind, id } = self;
        [F32(x), F32(y), F32(z), F32(vx), F32(vy), F32(vz), F32(life), F32(age), Kind(kind), Id(id)]
    }

    /// Every column cut at `k` (≤ the length): entries `..k` and `k..`.
    pub(crate) fn split_at(self, k: usize) -> (Self, Self) {
        let (x, x2) = self.x.split_at_mut(k);
        let (y, y2) = self.y.split_at_mut(k);
        let (z, z2) = self.z.split_at_mut(k);
        let (vx, vx2) = self.vx.split_at_mut(k);
        let (vy, vy2) = self.vy.split_at_mut(k);
        let (vz, vz2) = self.vz.split_at_mut(k);
        let (life, life2) = self.life.split_at_mut(k);
        let (age, age2) = self.age.split_at_mut(k);
        let (kind, kind2) = self.kind.split_at_mut(k);
        let (id, id2) = self.id.split_at_mut(k);
        (
            Self { x, y, z, vx, vy, vz, life, age, kind, id },
            Self {
                x: x2,
                y: y2,
                z: z2,
                vx: vx2,
                vy: vy2,
                vz: vz2,
                life: life2,
                age: age2,
                kind: kind2,
                id: id2,
            },
        )
    }

    fn check(&self) -> Result<usize> {
        let n = self.x.len();
        let lens = [
            ("foam.y", self.y.len()),
            ("foam.z", self.z.len()),
            ("foam.vx", self.vx.len()),
            ("foam.vy", self.vy.len()),
            ("foam.vz", self.vz.len()),
            ("foam.life", self.life.len()),
            ("foam.age", self.age.len()),
            ("foam.kind", self.kind.len()),
            ("foam.id", self.id.len()),
        ];
        for (column, got) in lens {
            if got != n {
                return Err(Error::LengthMismatch { column, expected: n, got });
            }
        }
        Ok(n)
    }
}

/// Read-only view of the live particles (every column has [`FoamView::len`] entries).
#[derive(Clone, Copy, Debug)]
pub struct FoamView<'a> {
    /// Position x.
    pub x: &'a [f32],
    /// Position y.
    pub y: &'a [f32],
    /// Position z.
    pub z: &'a [f32],
    /// Velocity x.
    pub vx: &'a [f32],
    /// Velocity y.
    pub vy: &'a [f32],
    /// Velocity z.
    pub vz: &'a [f32],
    /// Remaining lifetime (s).
    pub life: &'a [f32],
    /// Age (s).
    pub age: &'a [f32],
    /// [`FoamKind`] discriminant.
    pub kind: &'a [u8],
    /// Stable id.
    pub id: &'a [u32],
}

impl FoamView<'_> {
    /// Live particles.
    pub fn len(&self) -> usize {
        self.x.len()
    }
    /// Whether no particle is alive.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }
    /// Particle `i` by value.
    pub fn get(&self, i: usize) -> FoamParticle {
        FoamParticle {
            pos: [self.x[i], self.y[i], self.z[i]],
            vel: [self.vx[i], self.vy[i], self.vz[i]],
            life: self.life[i],
            age: self.age[i],
            kind: FoamKind::from_u8(self.kind[i]).unwrap_or(FoamKind::Surface),
            id: self.id[i],
        }
    }
    /// Live particles of each kind, indexed by `kind as usize`.
    pub fn count_by_kind(&self) -> [usize; FoamKind::COUNT] {
        let mut n = [0; FoamKind::COUNT];
        for &k in self.kind {
            n[(k as usize).min(FoamKind::COUNT - 1)] += 1;
        }
        n
    }

    /// FNV-1a over the bytes of every live column in a fixed order: equal for bit-identical
    /// foam, so runs (thread counts, builds, machines) can be compared by one number.
    pub fn fingerprint(&self) -> u64 {
        let mut h = 0xcbf2_9ce4_8422_2325u64;
        let mut eat = |bytes: &[u8]| {
            for &b in bytes {
                h = (h ^ b as u64).wrapping_mul(0x100_0000_01b3);
            }
        };
        for c in [self.x, self.y, self.z, self.vx, self.vy, self.vz, self.life, self.age] {
            eat(bytemuck::cast_slice(c));
        }
        eat(self.kind);
        eat(bytemuck::cast_slice(self.id));
        h
    }
}

/// The fixed-capacity foam pool over caller-provided columns (see the module docs).
#[derive(Debug)]
pub struct FoamPool<'a> {
    cols: FoamColumns<'a>,
    len: usize,
    next_id: u32,
}

impl<'a> FoamPool<'a> {
    /// An empty pool whose first id will be 0. Errors when the columns differ in length.
    pub fn new(cols: FoamColumns<'a>) -> Result<Self> {
        Self::with_state(cols, 0, 0)
    }

    /// A pool whose first `len` entries are alive and whose next id is `next_id` (to resume a
    /// pool kept in memory across frames). Errors when the columns differ in length, `len`
    /// exceeds the capacity or a live entry is not finite or has an unknown kind.
    pub fn with_state(cols: FoamColumns<'a>, len: usize, next_id: u32) -> Result<Self> {
        Self::resumed(cols, len, next_id, true)
    }

    /// [`FoamPool::with_state`]; without `check` it tests the lengths and the kinds (one byte
    /// per particle) but not that the eight f32 columns are finite, for columns only froth has
    /// written ([`crate::Workspace::resume_trusted`]).
    pub(crate) fn resumed(
        cols: FoamColumns<'a>,
        len: usize,
        next_id: u32,
        check: bool,
    ) -> Result<Self> {
        let cap = cols.check()?;
        if len > cap {
            return Err(Error::BufferTooSmall { buffer: "foam pool", needed: len, got: cap });
        }
        let pool = Self { cols, len, next_id };
        let v = pool.view();
        // Column by column first (this runs every time a kept block is carved again); the
        // particle scan only names the first bad entry.
        let finite = !check
            || [v.x, v.y, v.z, v.vx, v.vy, v.vz, v.life, v.age]
                .iter()
                .all(|c| c.iter().fold(true, |ok, x| ok & x.is_finite()));
        let kinds = v.kind.iter().fold(true, |ok, &k| ok & (k < FoamKind::COUNT as u8));
        if finite && kinds {
            return Ok(pool);
        }
        let bad = (0..len)
            .find(|&i| FoamKind::from_u8(v.kind[i]).is_none() || (check && !v.get(i).is_finite()))
            .unwrap_or(0);
        Err(Error::InvalidParam {
            name: "foam pool entry",
            value: bad as f64,
            expected: "finite, with kind 0, 1 or 2",
        })
    }

    /// Most particles the pool holds.
    pub fn capacity(&self) -> usize {
        self.cols.x.len()
    }
    /// Live particles.
    pub fn len(&self) -> usize {
        self.len
    }
    /// Whether no particle is alive.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// Free slots.
    pub fn free(&self) -> usize {
        self.capacity() - self.len
    }
    /// The id the next pushed particle gets (ids wrap around after 2³² particles).
    pub fn next_id(&self) -> u32 {
        self.next_id
    }

    /// Read-only view of the live particles.
    pub fn view(&self) -> FoamView<'_> {
        let n = self.len;
        let c = &self.cols;
        FoamView {
            x: &c.x[..n],
            y: &c.y[..n],
            z: &c.z[..n],
            vx: &c.vx[..n],
            vy: &c.vy[..n],
            vz: &c.vz[..n],
            life: &c.life[..n],
            age: &c.age[..n],
            kind: &c.kind[..n],
            id: &c.id[..n],
        }
    }

    /// Mutable columns of the live particles (for the advection and lifetime stages). Stages
    /// writing through it must keep every value finite and every kind valid.
    pub fn live_mut(&mut self) -> FoamColumns<'_> {
        let n = self.len;
        let c = &mut self.cols;
        FoamColumns {
            x: &mut c.x[..n],
            y: &mut c.y[..n],
            z: &mut c.z[..n],
            vx: &mut c.vx[..n],
            vy: &mut c.vy[..n],
            vz: &mut c.vz[..n],
            life: &mut c.life[..n],
            age: &mut c.age[..n],
            kind: &mut c.kind[..n],
            id: &mut c.id[..n],
        }
    }

    /// Appends `p` with the next id and returns that id; `None` (nothing written, no id used)
    /// when the pool is full or `p` is not finite. `p.id` is ignored.
    pub fn push(&mut self, p: FoamParticle) -> Option<u32> {
        if self.len == self.capacity() || !p.is_finite() {
            return None;
        }
        let (i, id) = (self.len, self.next_id);
        self.write(i, FoamParticle { id, ..p });
        self.len += 1;
        self.next_id = id.wrapping_add(1);
        Some(id)
    }

    /// Appends a particle of age 0 from its parts, like [`FoamPool::push`] (false, nothing
    /// written, when the pool is full or a value is not finite), without building a
    /// [`FoamParticle`] (the emission loop).
    #[inline(always)]
    pub(crate) fn push_new(
        &mut self,
        pos: [f32; 3],
        vel: [f32; 3],
        life: f32,
        kind: FoamKind,
    ) -> bool {
        let finite = pos[0].is_finite()
            & pos[1].is_finite()
            & pos[2].is_finite()
            & vel[0].is_finite()
            & vel[1].is_finite()
            & vel[2].is_finite()
            & life.is_finite();
        let i = self.len;
        if !finite || i >= self.cols.x.len() {
            return false;
        }
        let c = &mut self.cols;
        [c.x[i], c.y[i], c.z[i]] = pos;
        [c.vx[i], c.vy[i], c.vz[i]] = vel;
        c.life[i] = life;
        c.age[i] = 0.0;
        c.kind[i] = kind as u8;
        c.id[i] = self.next_id;
        self.len += 1;
        self.next_id = self.next_id.wrapping_add(1);
        true
    }

    /// Columns of the free slots `len..capacity`, to be filled (finite values, valid kinds) by
    /// several writers at once and then made live with [`FoamPool::adopt`].
    pub(crate) fn free_mut(&mut self) -> FoamColumns<'_> {
        let n = self.len;
        let c = &mut self.cols;
        FoamColumns {
            x: &mut c.x[n..],
            y: &mut c.y[n..],
            z: &mut c.z[n..],
            vx: &mut c.vx[n..],
            vy: &mut c.vy[n..],
            vz: &mut c.vz[n..],
            life: &mut c.life[n..],
            age: &mut c.age[n..],
            kind: &mut c.kind[n..],
            id: &mut c.id[n..],
        }
    }

    /// Makes live the particles written through [`FoamPool::free_mut`] at `segments`
    /// ((start, length) relative to the first free slot, in increasing order, disjoint): they
    /// are appended in that order, the gaps closed, with the ids [`FoamPool::push`] would
    /// have given them one at a time.
    pub(crate) fn adopt(&mut self, segments: &[(usize, usize)]) {
        let start = self.len;
        for c in &mut self.cols.columns() {
            c.close_gaps(start, segments);
        }
        let to = start + segments.iter().map(|s| s.1).sum::<usize>();
        for id in &mut self.cols.id[start..to] {
            *id = self.next_id;
            self.next_id = self.next_id.wrapping_add(1);
        }
        self.len = to;
    }

    /// The (length, next id) state, for [`FoamPool::rewind`].
    pub(crate) fn mark(&self) -> (usize, u32) {
        (self.len, self.next_id)
    }

    /// Forgets the particles appended since [`FoamPool::mark`] returned `mark`.
    pub(crate) fn rewind(&mut self, mark: (usize, u32)) {
        debug_assert!(mark.0 <= self.len);
        (self.len, self.next_id) = mark;
    }

    fn write(&mut self, i: usize, p: FoamParticle) {
        let c = &mut self.cols;
        [c.x[i], c.y[i], c.z[i]] = p.pos;
        [c.vx[i], c.vy[i], c.vz[i]] = p.vel;
        c.life[i] = p.life;
        c.age[i] = p.age;
        c.kind[i] = p.kind as u8;
        c.id[i] = p.id;
    }

    /// Keeps the particles i for which `keep(columns, i)` is true (the columns as they were
    /// before the call: entries from i on have not moved yet), in order (a stable compaction);
    /// returns how many were removed. Ids are kept.
    pub fn retain(&mut self, keep: impl FnMut(&FoamColumns, usize) -> bool) -> usize {
        let kept = self.cols.retain_prefix(self.len, keep);
        let removed = self.len - kept;
        self.len = kept;
        removed
    }

    /// Joins the survivors of chunks compacted each on its own
    /// ([`FoamColumns::retain_prefix`] on consecutive ranges of the live particles): chunk c
    /// starts at `chunks[c].0` and kept its first `chunks[c].1` entries. The survivors move
    /// down in order, so the result is that of one [`FoamPool::retain`] over the whole pool.
    /// One task per column through `runner`: each chunk's move must wait for the one before
    /// it, so the columns are what can go in parallel.
    pub(crate) fn join_chunks<R: Runner>(&mut self, runner: &mut R, chunks: &[(usize, usize)]) {
        runner.for_each(&mut self.cols.columns(), |c| c.close_gaps(0, chunks));
        self.len = chunks.iter().map(|c| c.1).sum();
    }

    /// Reorders the live particles so that entry i becomes the old entry `order[i]` (`order`
    /// a permutation of 0..len, e.g. from [`crate::neighbors::NeighborGrid::cell_order`]);
    /// `scratch` (≥ len entries) holds one column at a time. Ids and every column move
    /// together. Errors, changing nothing, when a buffer is short or `order` is not a
    /// permutation of the live entries.
    pub fn permute(&mut self, order: &[u32], scratch: &mut [u32]) -> Result<()> {
        let n = self.len;
        if order.len() < n || scratch.len() < n {
            let got = order.len().min(scratch.len());
            return Err(Error::BufferTooSmall { buffer: "permute order/scratch", needed: n, got });
        }
        let order = &order[..n];
        let seen = &mut scratch[..n];
        seen.fill(0);
        for &o in order {
            match seen.get_mut(o as usize) {
                Some(s) if *s == 0 => *s = 1,
                _ => {
                    return Err(Error::InvalidParam {
                        name: "permute order entry",
                        value: o as f64,
                        expected: "each of 0..len exactly once",
                    });
                }
            }
        }
        self.apply_order(order, scratch);
        Ok(())
    }

    /// [`FoamPool::permute`] without its checks, for an `order` that is a permutation of the
    /// live entries by construction (the pipeline's cell order): the per-frame path skips the
    /// extra pass over the pool. `order` and `scratch` need ≥ len entries.
    pub(crate) fn apply_order(&mut self, order: &[u32], scratch: &mut [u32]) {
        let n = self.len;
        let (order, c) = (&order[..n], &mut self.cols);
        let f32s = [
            &mut c.x,
            &mut c.y,
            &mut c.z,
            &mut c.vx,
            &mut c.vy,
            &mut c.vz,
            &mut c.life,
            &mut c.age,
        ];
        for col in f32s {
            gather(bytemuck::cast_slice_mut(&mut col[..n]), order, scratch);
        }
        gather(&mut c.id[..n], order, scratch);
        gather(&mut c.kind[..n], order, bytemuck::cast_slice_mut(scratch));
    }

    /// Removes every particle (ids keep counting).
    pub fn clear(&mut self) {
        self.len = 0;
    }
}

/// `col[i] = col[order[i]]` for every i, through `scratch`.
fn gather<T: Copy>(col: &mut [T], order: &[u32], scratch: &mut [T]) {
    let scratch = &mut scratch[..col.len()];
    for (s, &o) in scratch.iter_mut().zip(order) {
        *s = col[o as usize];
    }
    col.copy_from_slice(scratch);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn push_view_retain() {
        let (mut f, mut k, mut id) = ([0f32; 24], [0u8; 3], [0u32; 3]);
        let mut pool = FoamPool::new(FoamColumns::carve(&mut f, &mut k, &mut id).unwrap()).unwrap();
        let p = |x: f32, kind| FoamParticle {
            pos: [x, 0.0, 0.0],
            vel: [0.0; 3],
            life: 1.0,
            age: 0.0,
            kind,
            id: 99,
        };
        assert_eq!(pool.push(p(f32::NAN, FoamKind::Wave)), None);
        assert_eq!(pool.push(p(1.0, FoamKind::Wave)), Some(0));
        assert_eq!(pool.push(p(2.0, FoamKind::Surface)), Some(1));
        assert_eq!(pool.push(p(3.0, FoamKind::Wave)), Some(2));
        assert_eq!(pool.push(p(4.0, FoamKind::Wave)), None);
        assert_eq!(pool.view().count_by_kind(), [1, 2, 0]);
        assert_eq!(pool.retain(|c, i| c.x[i] != 2.0), 1);
        let v = pool.view();
        assert_eq!((v.len(), v.x, v.id), (2, &[1.0, 3.0][..], &[0, 2][..]));
        assert_eq!(pool.push(p(5.0, FoamKind::Spray)).map(|i| (i, pool.len())), Some((3, 3)));
        assert_eq!(FoamKind::from_u8(2), Some(FoamKind::Spray));
        assert_eq!(FoamKind::from_u8(3), None);
    }

    /// Removal patterns over a few hundred particles: everything kept or removed, removals at
    /// both ends and at multiples of 64, a removed run, every third removed, each also with
    /// random removals mixed in. Every column must hold exactly the survivors, in order, and
    /// no entry may move before its verdict.
    #[test]
    fn retain_keeps_the_survivors_in_order_in_every_column() {
        const CAP: usize = 300;
        let (mut f, mut k, mut id) = ([0f32; 8 * CAP], [0u8; CAP], [0u32; CAP]);
        let mut seed = 0x9e37_79b9u32;
        let patterns: [&dyn Fn(usize) -> bool; 6] = [
            &|_| true,
            &|_| false,
            &|i| i != 0 && i != 63 && i != 64 && i != 299,
            &|i| !(64..128).contains(&i) && i != 5,
            &|i| i % 3 != 1,
            &|i| i < 200 || i % 2 == 0,
        ];
        let particle = |i: usize| {
            let v = i as f32;
            FoamParticle {
                pos: [v, v + 0.25, v + 0.5],
                vel: [-v, v * 2.0, v * 3.0],
                life: v + 1.0,
                age: v * 0.5,
                kind: FoamKind::from_u8((i % 3) as u8).unwrap(),
                id: 0,
            }
        };
        for n in [0, 1, 63, 64, 65, 130, 300] {
            for (p, pattern) in patterns.iter().enumerate() {
                for random in [false, true] {
                    let cols = FoamColumns::carve(&mut f, &mut k, &mut id).unwrap();
                    let mut pool = FoamPool::new(cols).unwrap();
                    let mut keep = [false; CAP];
                    for (i, kp) in keep.iter_mut().enumerate().take(n) {
                        pool.push(particle(i)).unwrap();
                        seed ^= seed << 13;
                        seed ^= seed >> 17;
                        seed ^= seed << 5;
                        *kp = pattern(i) && !(random && seed.is_multiple_of(7));
                    }
                    let removed = pool.retain(|c, i| {
                        assert_eq!(c.id[i], i as u32, "entry {i} moved before its verdict");
                        keep[i]
                    });
                    let survivors = (0..n).filter(|&i| keep[i]);
                    assert_eq!(removed, n - pool.len(), "n {n} pattern {p}");
                    let mut got = (0..pool.len()).map(|j| pool.view().get(j));
                    let want = survivors.map(|i| FoamParticle { id: i as u32, ..particle(i) });
                    assert!(want.eq(&mut got), "n {n} pattern {p} random {random}");
                }
            }
        }
    }

    #[test]
    fn permute_moves_every_column_together() {
        let (mut f, mut k, mut id) = ([0f32; 32], [0u8; 4], [0u32; 4]);
        let mut pool = FoamPool::new(FoamColumns::carve(&mut f, &mut k, &mut id).unwrap()).unwrap();
        let kinds = [FoamKind::Wave, FoamKind::Surface, FoamKind::Spray];
        for (i, &kind) in kinds.iter().enumerate() {
            let v = i as f32;
            let p = FoamParticle {
                pos: [v, v + 10.0, v + 20.0],
                vel: [v + 30.0, v + 40.0, v + 50.0],
                life: v + 60.0,
                age: v + 70.0,
                kind,
                id: 0,
            };
            pool.push(p).unwrap();
        }
        let before: [FoamParticle; 3] = core::array::from_fn(|i| pool.view().get(i));
        let mut scratch = [7u32; 3];
        for bad in [&[0, 0, 1][..], &[0, 1, 3], &[0, 1]] {
            assert!(pool.permute(bad, &mut scratch).is_err(), "{bad:?}");
        }
        assert_eq!(pool.view().get(2), before[2], "a rejected order changes nothing");
        pool.permute(&[2, 0, 1], &mut scratch).unwrap();
        let after: [FoamParticle; 3] = core::array::from_fn(|i| pool.view().get(i));
        assert_eq!(after, [before[2], before[0], before[1]]);
    }

    #[test]
    fn bad_columns_and_state_are_errors() {
        let (mut f, mut k, mut id) = ([0f32; 15], [0u8; 2], [0u32; 2]);
        assert!(FoamColumns::carve(&mut f, &mut k, &mut id).is_err());
        let (mut f, mut k, mut id) = ([f32::NAN; 16], [0u8; 2], [0u32; 2]);
        let c = FoamColumns::carve(&mut f, &mut k, &mut id).unwrap();
        assert!(FoamPool::with_state(c, 1, 0).is_err());
    }
}
