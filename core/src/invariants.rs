//! The invariants every frame keeps (issue 8, DESIGN "Tests and benches"): checked after
//! [`crate::Pipeline::step`] on the workspace it wrote and the [`FrameStats`] it returned.
//!
//! [`check_frame`] is O(foam + nodes), allocates nothing (it sorts the ids in the
//! workspace's water-sample columns, which no one reads between frames) and stops at the
//! first violation. It covers:
//!
//! - **Foam columns** (METHOD §5–11): every live x y z vx vy vz life age is finite; every kind
//!   byte is a [`FoamKind`]; age ≥ 0; life > 0 once the lifetime stage ran this frame (it
//!   deletes life ≤ 0, METHOD §11), life ≥ 0 otherwise (emission draws life from
//!   [lifetime_min, lifetime_max], and lifetime_min may be 0).
//! - **Ids**: every live id is unique (a radix sort of the (id, index) pairs, then a look at
//!   neighbours; the pool is reordered by cell each frame, [`Stages::SORT_FOAM`], so the ids
//!   are in no particular order). The violation names the later of two particles that share
//!   an id.
//! - **Counts**: alive ≤ the foam capacity; the kind counts of [`FrameStats::foam_by_kind`]
//!   equal the pool's; the balance `foam_before + emitted − died = alive` (emitted counts only
//!   particles stored, so dropped ones never enter it); `requested = emitted + dropped`
//!   (METHOD §6); marching squares' `generated = depth_rejected + made` and
//!   `made = stored + overflowed` (METHOD §4); projection's `input = kept + culled`
//!   (METHOD §1); no stage both ran and was skipped.
//! - **Maps** (METHOD eq. 4–5): depth is finite or +∞ (never NaN or −∞); a covered node
//!   (finite depth) has finite D ≥ 0 and finite velocity and lies in an occupied tile; an empty
//!   node has D = v = 0.

use crate::foam::FoamKind;
use crate::pipeline::{FrameStats, Stages};
use crate::workspace::Workspace;
use core::fmt;

/// Which invariant failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Check {
    /// A live foam column holds a non-finite value (the column's name).
    FoamFinite(&'static str),
    /// A kind byte is not 0, 1 or 2.
    FoamKind,
    /// Life ≤ 0 after the lifetime stage, or < 0 without it.
    FoamLife,
    /// Age < 0.
    FoamAge,
    /// Two live particles share an id.
    FoamIdUnique,
    /// More foam alive than the pool's capacity.
    Capacity,
    /// `foam_by_kind` differs from the pool's kind counts.
    KindCounts,
    /// `foam_before + emitted − died ≠ alive`.
    Balance,
    /// `requested ≠ emitted + dropped` in the emission stats.
    EmitCounts,
    /// `generated ≠ depth_rejected + made` or `made ≠ stored + overflowed`.
    MarchCounts,
    /// `input ≠ kept + culled` in the projection stats.
    ProjectCounts,
    /// A stage is both in `ran` and `skipped`.
    Stages,
    /// A depth is NaN or −∞.
    Depth,
    /// A covered node's D is not finite and ≥ 0, or an empty node's D is not 0.
    Accel,
    /// A covered node's velocity is not finite, or an empty node's is not 0.
    Velocity,
    /// A covered node lies in a tile whose occupancy bit is clear.
    Occupancy,
}

impl Check {
    /// Short name for messages.
    pub fn name(self) -> &'static str {
        match self {
            Check::FoamFinite(_) => "foam column finite",
            Check::FoamKind => "foam kind valid",
            Check::FoamLife => "foam life positive",
            Check::FoamAge => "foam age non-negative",
            Check::FoamIdUnique => "foam ids unique",
            Check::Capacity => "alive <= capacity",
            Check::KindCounts => "foam_by_kind matches the pool",
            Check::Balance => "foam_before + emitted - removed - died = alive",
            Check::EmitCounts => "requested = emitted + dropped",
            Check::MarchCounts => "generated = rejected + made, made = stored + overflowed",
            Check::ProjectCounts => "input = kept + culled",
            Check::Stages => "no stage both ran and skipped",
            Check::Depth => "depth finite or +inf",
            Check::Accel => "D finite >= 0 where covered, 0 where empty",
            Check::Velocity => "velocity finite where covered, 0 where empty",
            Check::Occupancy => "covered node in an occupied tile",
        }
    }
}

/// Where a [`Check`] failed: the frame, and the particle or node index (or the count that was
/// expected, for the counting checks), with the offending value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Violation {
    /// The check that failed.
    pub check: Check,
    /// [`FrameStats::frame`].
    pub frame: u64,
    /// What `index` counts.
    pub at: At,
    /// The particle index, node index or expected count.
    pub index: usize,
    /// The offending value (as f64; a count for the counting checks).
    pub value: f64,
}

/// What [`Violation::index`] refers to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum At {
    /// A live foam particle (its position in the pool).
    Particle,
    /// A node of the screen grid (row-major, `j·nx + i`).
    Node,
    /// A count: `index` is the expected value, `value` the one found.
    Count,
}

impl fmt::Display for Violation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let Violation { check, frame, at, index, value } = *self;
        write!(f, "frame {frame}: invariant `{}` violated", check.name())?;
        if let Check::FoamFinite(column) = check {
            write!(f, " in column `{column}`")?;
        }
        match at {
            At::Particle => write!(f, " at foam particle {index} (value {value})"),
            At::Node => write!(f, " at node {index} (value {value})"),
            At::Count => write!(f, ": expected {index}, got {value}"),
        }
    }
}

/// Checks every invariant of the module docs on `ws` after the frame that returned `st`;
/// the first violation found is returned.
pub fn check_frame(ws: &mut Workspace, st: &FrameStats) -> Result<(), Violation> {
    let fail =
        |check, at, index, value: f64| Violation { check, frame: st.frame, at, index, value };
    let count = |check, expected: usize, got: usize| {
        if expected == got { Ok(()) } else { Err(fail(check, At::Count, expected, got as f64)) }
    };
    check_foam(ws, st)?;
    let foam = ws.foam();
    let cap = ws.layout().capacities.foam;
    if foam.len() > cap {
        return Err(fail(Check::Capacity, At::Count, cap, foam.len() as f64));
    }
    for (pool, stats) in foam.count_by_kind().into_iter().zip(st.foam_by_kind) {
        count(Check::KindCounts, pool, stats)?;
    }
    let expected = (st.foam_before + st.emitted()).checked_sub(st.died() + st.removed());
    count(Check::Balance, expected.unwrap_or(usize::MAX), foam.len())?;
    if let Some(s) = st.sources {
        count(Check::EmitCounts, s.emit.requested, s.emit.emitted + s.emit.dropped())?;
        let m = s.march;
        count(Check::MarchCounts, m.generated, m.depth_rejected + m.made)?;
        count(Check::MarchCounts, m.made, m.stored + m.overflowed)?;
    }
    count(Check::ProjectCounts, st.project.input, st.project.kept + st.project.culled())?;
    let both = st.ran.bits() & st.skipped.bits();
    count(Check::Stages, 0, both as usize)?;
    check_maps(ws, st.frame)
}

/// The per-particle checks.
fn check_foam(ws: &mut Workspace, st: &FrameStats) -> Result<(), Violation> {
    let f = ws.foam();
    let fail = |check, i: usize, value: f64| Violation {
        check,
        frame: st.frame,
        at: At::Particle,
        index: i,
        value,
    };
    let columns = [("x", f.x), ("y", f.y), ("z", f.z), ("vx", f.vx), ("vy", f.vy), ("vz", f.vz)];
    for (name, col) in columns.into_iter().chain([("life", f.life), ("age", f.age)]) {
        if let Some(i) = col.iter().position(|v| !v.is_finite()) {
            return Err(fail(Check::FoamFinite(name), i, col[i] as f64));
        }
    }
    if let Some(i) = f.kind.iter().position(|&k| FoamKind::from_u8(k).is_none()) {
        return Err(fail(Check::FoamKind, i, f.kind[i] as f64));
    }
    let aged = st.ran.contains(Stages::LIFETIME);
    let bad_life = |l: f32| if aged { !(l > 0.0) } else { !(l >= 0.0) };
    if let Some(i) = f.life.iter().position(|&l| bad_life(l)) {
        return Err(fail(Check::FoamLife, i, f.life[i] as f64));
    }
    if let Some(i) = f.age.iter().position(|&a| !(a >= 0.0)) {
        return Err(fail(Check::FoamAge, i, f.age[i] as f64));
    }
    let n = f.id.len();
    let parts = ws.dynamics_parts();
    let scratch: &mut [u32] = bytemuck::cast_slice_mut(&mut parts.samples[..]);
    let (ids, r) = scratch.split_at_mut(n);
    let (index, r) = r.split_at_mut(n);
    let (tmp_ids, r) = r.split_at_mut(n);
    ids.copy_from_slice(parts.foam.view().id);
    for (k, i) in index.iter_mut().enumerate() {
        *i = k as u32;
    }
    crate::sort::sort_pairs(u32::BITS, ids, index, tmp_ids, &mut r[..n]);
    if let Some(k) = (1..n).find(|&k| ids[k] == ids[k - 1]) {
        return Err(fail(Check::FoamIdUnique, index[k] as usize, ids[k] as f64));
    }
    Ok(())
}

/// The per-node checks.
fn check_maps(ws: &Workspace, frame: u64) -> Result<(), Violation> {
    let m = ws.maps();
    let g = m.grid;
    let fail = |check, k: usize, value: f32| Violation {
        check,
        frame,
        at: At::Node,
        index: k,
        value: value as f64,
    };
    for (k, &z) in m.depth[..g.nodes()].iter().enumerate() {
        let (d, v) = (m.accel[k], [m.vel_x[k], m.vel_y[k], m.vel_z[k]]);
        if z == f32::INFINITY {
            if d != 0.0 {
                return Err(fail(Check::Accel, k, d));
            }
            if let Some(&bad) = v.iter().find(|&&c| c != 0.0) {
                return Err(fail(Check::Velocity, k, bad));
            }
        } else if !z.is_finite() {
            return Err(fail(Check::Depth, k, z));
        } else {
            if !(d.is_finite() && d >= 0.0) {
                return Err(fail(Check::Accel, k, d));
            }
            if let Some(&bad) = v.iter().find(|c| !c.is_finite()) {
                return Err(fail(Check::Velocity, k, bad));
            }
            let (i, j) = (k % g.nx, k / g.nx);
            if !m.tile_occupied(i / crate::grid::TILE, j / crate::grid::TILE) {
                return Err(fail(Check::Occupancy, k, z));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{AccelSource, Camera, Capacities, Layout, Params, Pipeline, WaterView};
    use glam::Vec3;

    /// A frame of 256 particles in front of the camera, all above δ: foam of every stage.
    fn frame(block: &mut [u64]) -> (Layout, FrameStats) {
        let cam = Camera::look_at_perspective(
            Vec3::new(0.0, 0.0, 5.0),
            Vec3::ZERO,
            Vec3::Y,
            0.8,
            0.1,
            20.0,
            64,
            48,
            2.0,
        )
        .unwrap();
        let coord = |i: usize, k: u32| ((i as u32 * k) % 97) as f32 / 97.0 - 0.5;
        let pos: [[f32; 256]; 3] = core::array::from_fn(|a| {
            core::array::from_fn(|i| coord(i, [31, 57, 83][a]) * [1.0, 1.0, 0.2][a])
        });
        let vel: [[f32; 256]; 3] =
            core::array::from_fn(|a| core::array::from_fn(|i| coord(i, 11 + a as u32)));
        let dv = [1.0f32; 256];
        let water = WaterView::new(
            [&pos[0], &pos[1], &pos[2]],
            [&vel[0], &vel[1], &vel[2]],
            AccelSource::Magnitude(&dv),
        )
        .unwrap();
        let layout = Layout::new(cam.grid(), Capacities { water: 256, triangles: 512, foam: 512 });
        let mut ws = Workspace::from_pod(layout, &mut block[..layout.bytes().div_ceil(8)]).unwrap();
        let mut pipe = Pipeline::new(cam, Params::for_radius(0.05)).unwrap();
        let st = pipe.step(&mut ws, &water, 1.0 / 60.0).unwrap();
        (layout, st)
    }

    /// Runs `corrupt` on a copy of a good frame and returns the first violation.
    fn violation(corrupt: impl FnOnce(&mut Workspace, &mut FrameStats)) -> Violation {
        let mut block = [0u64; 40 * 1024];
        let (layout, mut st) = frame(&mut block);
        let mut ws = Workspace::resume(layout, bytemuck::cast_slice_mut(&mut block[..])).unwrap();
        assert_eq!(check_frame(&mut ws, &st), Ok(()), "the frame is good before corruption");
        assert!(ws.foam().len() > 8 && st.ran.contains(Stages::LIFETIME), "{st:?}");
        corrupt(&mut ws, &mut st);
        check_frame(&mut ws, &st).unwrap_err()
    }

    fn foam_case(corrupt: impl FnOnce(crate::foam::FoamColumns)) -> Violation {
        violation(|ws, _| corrupt(ws.dynamics_parts().foam.live_mut()))
    }

    #[test]
    fn every_particle_check_names_the_particle() {
        let v = foam_case(|c| c.vy[3] = f32::NAN);
        assert_eq!(
            (v.check, v.at, v.index, v.frame),
            (Check::FoamFinite("vy"), At::Particle, 3, 1)
        );
        assert_eq!(foam_case(|c| c.kind[2] = 7).check, Check::FoamKind);
        assert_eq!(foam_case(|c| c.life[1] = 0.0).index, 1);
        assert_eq!(foam_case(|c| c.age[4] = -1e-30).check, Check::FoamAge);
        let v = foam_case(|c| c.id[6] = c.id[5]);
        assert_eq!((v.check, v.index), (Check::FoamIdUnique, 6));
        let v = foam_case(|c| c.id[2] = c.id[7]);
        assert_eq!((v.check, v.index), (Check::FoamIdUnique, 7), "the later of the two");
    }

    #[test]
    fn ids_may_wrap_around_and_come_in_any_order() {
        let mut block = [0u64; 40 * 1024];
        let (layout, st) = frame(&mut block);
        let mut ws = Workspace::resume(layout, bytemuck::cast_slice_mut(&mut block[..])).unwrap();
        let c = ws.dynamics_parts().foam.live_mut();
        let n = c.id.len() as u32;
        for (k, id) in c.id.iter_mut().rev().enumerate() {
            *id = (k as u32).wrapping_sub(n / 2);
        }
        assert_eq!(check_frame(&mut ws, &st), Ok(()));
        let c = ws.dynamics_parts().foam.live_mut();
        c.id[0] = c.id[1];
        let v = check_frame(&mut ws, &st).unwrap_err();
        assert_eq!((v.check, v.index), (Check::FoamIdUnique, 1));
    }

    #[test]
    fn every_count_check_fires() {
        let v = violation(|_, st| st.foam_before += 1);
        assert_eq!((v.check, v.at), (Check::Balance, At::Count));
        assert_eq!(violation(|_, st| st.foam_by_kind[0] += 1).check, Check::KindCounts);
        assert_eq!(violation(|_, st| st.skipped = st.ran).check, Check::Stages);
        assert_eq!(violation(|_, st| st.project.kept += 1).check, Check::ProjectCounts);
        let emit = violation(|_, st| st.sources.as_mut().unwrap().emit.requested += 1);
        assert_eq!(emit.check, Check::EmitCounts);
        let march = violation(|_, st| st.sources.as_mut().unwrap().march.made += 1);
        assert_eq!(march.check, Check::MarchCounts);
    }

    #[test]
    fn every_map_check_names_the_node() {
        let covered = |ws: &Workspace| ws.maps().depth.iter().position(|z| z.is_finite()).unwrap();
        let empty = |ws: &Workspace| ws.maps().depth.iter().position(|z| !z.is_finite()).unwrap();
        let map = |pick: fn(&Workspace) -> usize, f: fn(&mut crate::MapsMut, usize)| {
            violation(|ws, _| {
                let k = pick(ws);
                f(&mut ws.parts_mut().maps, k);
            })
        };
        let v = map(covered, |m, k| m.depth[k] = f32::NAN);
        assert_eq!((v.check, v.at), (Check::Depth, At::Node));
        assert_eq!(map(covered, |m, k| m.depth[k] = f32::NEG_INFINITY).check, Check::Depth);
        assert_eq!(map(covered, |m, k| m.accel[k] = -1.0).check, Check::Accel);
        assert_eq!(map(covered, |m, k| m.vel_z[k] = f32::INFINITY).check, Check::Velocity);
        assert_eq!(map(empty, |m, k| m.accel[k] = 1.0).check, Check::Accel);
        assert_eq!(map(empty, |m, k| m.vel_x[k] = 1.0).check, Check::Velocity);
        let v = map(covered, |m, _| m.tiles.fill(0));
        assert_eq!(v.check, Check::Occupancy);
    }

    #[test]
    fn the_message_names_check_frame_and_index() {
        use core::fmt::Write;
        struct Buf([u8; 256], usize);
        impl Write for Buf {
            fn write_str(&mut self, s: &str) -> fmt::Result {
                let end = self.1 + s.len();
                self.0.get_mut(self.1..end).ok_or(fmt::Error)?.copy_from_slice(s.as_bytes());
                self.1 = end;
                Ok(())
            }
        }
        let mut b = Buf([0; 256], 0);
        write!(b, "{}", foam_case(|c| c.x[5] = f32::INFINITY)).unwrap();
        let msg = core::str::from_utf8(&b.0[..b.1]).unwrap();
        assert_eq!(
            msg,
            "frame 1: invariant `foam column finite` violated in column `x` at foam particle 5 \
             (value inf)"
        );
    }
}
