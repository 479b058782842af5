//! The per-particle acceleration d = |v^{t+Δt} − v^t| of METHOD §1 for frames read from files,
//! where the solver may reorder its particles between frames.
//!
//! [`DvMatcher::next`] takes one frame after the other and forms each particle's |Δv|:
//!
//! 1. **From the file's acceleration** when the frame has one: |a|·Δt
//!    ([`DvSource::Acceleration`]); no previous frame is needed.
//! 2. **By id** when this frame and the previous one both have ids ([`DvSource::Ids`]):
//!    particle i is matched with the previous particle of the same id. Ids are usually dense
//!    (0..n), so the previous frame's ids index a direct table (`slot[id]` = index in the
//!    previous frame, checked against the stored id, so the table is never cleared); when the
//!    largest id is more than `8n + 65536` a hash map takes its place. Either way O(n), and
//!    no allocation once the buffers have reached the largest frame.
//! 3. **By index** when a frame has no ids and the particle count is unchanged
//!    ([`DvSource::Index`]): particle i is the previous particle i. With no ids and a changed
//!    count nothing can be matched ([`DvSource::CountChanged`]).
//!
//! A particle with no partner (no previous frame, a new id, a changed count) gets |Δv| = 0
//! and is counted in [`MatchStats::unmatched`]. 0 means "this particle emits no foam this
//! frame": below every threshold δ > 0 of eq. 6, it adds nothing to the acceleration map,
//! which is safe (no spurious burst of foam where particles appear), where any guess of the
//! missing velocity could be arbitrarily wrong. Ids should be unique; when the previous frame
//! repeats an id, its last particle with that id is the partner.
//!
//! The difference is computed as `(dx·dx + dy·dy + dz·dz).sqrt()` in f32, exactly as
//! froth-core forms it from [`froth_core::AccelSource::PrevVelocity`], so matched values are
//! bit-identical to those of the same frames sorted by id.

use super::ParticleFrame;
use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

/// How a frame's |Δv| was formed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DvSource {
    /// The file's acceleration attribute times Δt.
    Acceleration,
    /// Velocity differences of the particles matched by id with the previous frame.
    Ids,
    /// Velocity differences by index: no ids, and the count is the previous frame's.
    Index,
    /// No previous frame (the first frame, or the first after [`DvMatcher::reset`]): every
    /// |Δv| is 0.
    NoPrevious,
    /// No ids and the particle count changed: every |Δv| is 0.
    CountChanged,
}

/// What [`DvMatcher::next`] did for one frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MatchStats {
    /// How |Δv| was formed.
    pub source: DvSource,
    /// Particles with a partner in the previous frame (or an acceleration).
    pub matched: usize,
    /// Particles without one: their |Δv| is 0.
    pub unmatched: usize,
}

/// The largest id the direct table serves for a previous frame of `n` particles.
fn dense_limit(n: usize) -> u64 {
    8 * n as u64 + 65_536
}

/// Forms |Δv| for a sequence of frames, remembering the previous frame's ids and velocities.
///
/// All buffers are reused: after the largest frame (and, for sparse ids, the largest id set)
/// has been seen once, [`DvMatcher::next`] allocates nothing.
#[derive(Clone, Debug, Default)]
pub struct DvMatcher {
    /// The previous frame, in its own order (empty before the first frame).
    prev_id: Vec<u32>,
    prev_vx: Vec<f32>,
    prev_vy: Vec<f32>,
    prev_vz: Vec<f32>,
    /// Whether there is a previous frame, and whether it had ids.
    prev: Option<bool>,
    /// Dense lookup: `slot[id]` is the previous index of `id` when `prev_id[slot[id]] == id`.
    slot: Vec<u32>,
    /// Sparse lookup, id → previous index, used when the ids are too large for `slot`.
    sparse: HashMap<u32, u32, BuildHasherDefault<IdHasher>>,
}

impl DvMatcher {
    /// A matcher with no previous frame.
    pub fn new() -> Self {
        Self::default()
    }

    /// Forgets the previous frame: the next frame without an acceleration gets |Δv| = 0
    /// everywhere (used after a missing frame, whose velocity change would span two steps).
    pub fn reset(&mut self) {
        self.prev = None;
    }

    /// Fills `dv` (resized to the frame's length) with each particle's |Δv| against the
    /// previous frame given to `next`, then remembers `frame` as the previous one.
    ///
    /// `has_ids` says whether `frame.id` came from the file ([`super::FrameInfo::has_ids`]);
    /// `dt` is the time between this frame and the previous one, used only with an
    /// acceleration attribute (METHOD §1: d is a velocity change, never divided by Δt).
    /// Columns of different lengths are an error ([`ParticleFrame::check`]), and then nothing
    /// changes.
    pub fn next(
        &mut self,
        frame: &ParticleFrame,
        has_ids: bool,
        dt: f32,
        dv: &mut Vec<f32>,
    ) -> froth_core::Result<MatchStats> {
        frame.check()?;
        let n = frame.len();
        dv.clear();
        dv.resize(n, 0.0);
        let stats = if frame.has_acceleration() {
            let a = frame.ax.iter().zip(&frame.ay).zip(&frame.az);
            for (d, ((&x, &y), &z)) in dv.iter_mut().zip(a) {
                *d = (x * x + y * y + z * z).sqrt() * dt;
            }
            MatchStats { source: DvSource::Acceleration, matched: n, unmatched: 0 }
        } else {
            match self.prev {
                None => MatchStats { source: DvSource::NoPrevious, matched: 0, unmatched: n },
                Some(true) if has_ids => self.by_id(frame, dv),
                Some(_) if n == self.prev_id.len() => {
                    for (i, d) in dv.iter_mut().enumerate() {
                        *d = self.diff(frame, i, i);
                    }
                    MatchStats { source: DvSource::Index, matched: n, unmatched: 0 }
                }
                Some(_) => MatchStats { source: DvSource::CountChanged, matched: 0, unmatched: n },
            }
        };
        self.remember(frame, has_ids);
        Ok(stats)
    }

    /// |v_i − v_prev[j]|, in the order froth-core computes it.
    fn diff(&self, f: &ParticleFrame, i: usize, j: usize) -> f32 {
        let (dx, dy, dz) =
            (f.vx[i] - self.prev_vx[j], f.vy[i] - self.prev_vy[j], f.vz[i] - self.prev_vz[j]);
        (dx * dx + dy * dy + dz * dz).sqrt()
    }

    fn by_id(&mut self, f: &ParticleFrame, dv: &mut [f32]) -> MatchStats {
        let pn = self.prev_id.len();
        let max = self.prev_id.iter().copied().max().map_or(0, |m| m as u64);
        let mut matched = 0;
        if max < dense_limit(pn) {
            let len = if pn == 0 { 0 } else { max as usize + 1 };
            if self.slot.len() < len {
                self.slot.resize(len, 0);
            }
            for (j, &id) in self.prev_id.iter().enumerate() {
                self.slot[id as usize] = j as u32;
            }
            for (i, &id) in f.id.iter().enumerate() {
                let j = self.slot.get(id as usize).map_or(usize::MAX, |&j| j as usize);
                if j < pn && self.prev_id[j] == id {
                    dv[i] = self.diff(f, i, j);
                    matched += 1;
                }
            }
        } else {
            self.sparse.clear();
            self.sparse.extend(self.prev_id.iter().enumerate().map(|(j, &id)| (id, j as u32)));
            for (i, id) in f.id.iter().enumerate() {
                if let Some(&j) = self.sparse.get(id) {
                    dv[i] = self.diff(f, i, j as usize);
                    matched += 1;
                }
            }
        }
        MatchStats { source: DvSource::Ids, matched, unmatched: f.len() - matched }
    }

    fn remember(&mut self, f: &ParticleFrame, has_ids: bool) {
        for (dst, src) in
            [(&mut self.prev_vx, &f.vx), (&mut self.prev_vy, &f.vy), (&mut self.prev_vz, &f.vz)]
        {
            dst.clear();
            dst.extend_from_slice(src);
        }
        self.prev_id.clear();
        self.prev_id.extend_from_slice(&f.id);
        self.prev = Some(has_ids);
    }
}

/// A fast hash of a u32 key (the murmur3 finaliser, which mixes every bit into the low bits
/// the table indexes with). Not resistant to chosen keys; ids come from a solver.
#[derive(Clone, Copy, Debug, Default)]
struct IdHasher(u64);

impl Hasher for IdHasher {
    fn finish(&self) -> u64 {
        let mut h = self.0;
        h ^= h >> 33;
        h = h.wrapping_mul(0xff51_afd7_ed55_8ccd);
        h ^= h >> 33;
        h = h.wrapping_mul(0xc4ce_b9fe_1a85_ec53);
        h ^ (h >> 33)
    }

    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 << 8) | b as u64;
        }
    }

    fn write_u32(&mut self, v: u32) {
        self.0 = v as u64;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(id: &[u32], vx: &[f32]) -> ParticleFrame {
        let n = id.len();
        ParticleFrame {
            x: vec![0.0; n],
            y: vec![0.0; n],
            z: vec![0.0; n],
            vx: vx.to_vec(),
            vy: vec![0.0; n],
            vz: vec![0.0; n],
            id: id.to_vec(),
            ..ParticleFrame::default()
        }
    }

    #[test]
    fn dense_and_sparse_ids_match_the_same_partners() {
        for base in [0u32, 3_000_000_000] {
            let mut m = DvMatcher::new();
            let mut dv = Vec::new();
            let ids = |k: &[u32]| k.iter().map(|&k| base + k).collect::<Vec<_>>();
            let s = m.next(&frame(&ids(&[0, 1, 2]), &[1.0, 2.0, 3.0]), true, 0.1, &mut dv).unwrap();
            assert_eq!((s.source, s.unmatched, &dv[..]), (DvSource::NoPrevious, 3, &[0.0; 3][..]));
            let s =
                m.next(&frame(&ids(&[2, 7, 0]), &[3.5, 9.0, -1.0]), true, 0.1, &mut dv).unwrap();
            assert_eq!((s.source, s.matched, s.unmatched), (DvSource::Ids, 2, 1), "base {base}");
            assert_eq!(dv, [0.5, 0.0, 2.0], "base {base}");
        }
    }

    #[test]
    fn the_id_hash_spreads_multiples_of_powers_of_two() {
        let low = |k: u32| {
            let mut h = IdHasher::default();
            h.write_u32(k << 20);
            h.finish() & 1023
        };
        let distinct: std::collections::HashSet<u64> = (0..1024).map(low).collect();
        assert!(distinct.len() > 600, "{}", distinct.len());
    }
}
