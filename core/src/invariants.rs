//! The invariants every frame keeps (issue 8, DESIGN "Tests and benches"): checked after
//! [`crate::Pipeline::step`] on the workspace it wrote and the [`FrameStats`] it returned.
//!
//! [`check_frame`] is O(foam + nodes), allocates nothing and stops at the first violation. It
//! covers:
//!
//! - **Foam columns** (METHOD §5–11): every live x y z vx vy vz life age is finite; every kind
//!   byte is a [`FoamKind`]; age ≥ 0; life > 0 once the lifetime stage ran this frame (it
//!   deletes life ≤ 0, METHOD §11), life ≥ 0 otherwise (emission draws life from
//!   [lifetime_min, lifetime_max], and lifetime_min may be 0).
//! - **Ids**: strictly increasing along the pool modulo 2³², spanning fewer than 2³² values.
//!   The pool hands out ids in increasing order and compacts stably, so this O(n) test is
//!   equivalent to "every id unique" without a set.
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
    /// Ids are not strictly increasing (mod 2³²), so two may be equal.
    FoamIdOrder,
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
            Check::FoamIdOrder => "foam ids strictly increasing (unique)",
            Check::Capacity => "alive <= capacity",
            Check::KindCounts => "foam_by_kind matches the pool",
            Check::Balance => "foam_before + emitted - died = alive",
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
pub fn check_frame(ws: &Workspace, st: &FrameStats) -> Result<(), Violation> {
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
    let kinds = foam.count_by_kind();
    for k in 0..FoamKind::COUNT {
        count(Check::KindCounts, kinds[k], st.foam_by_kind[k])?;
    }
    // Emission adds at most what the pool can take, so the sum never underflows below.
    let expected = (st.foam_before + st.emitted()).checked_sub(st.died());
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
fn check_foam(ws: &Workspace, st: &FrameStats) -> Result<(), Violation> {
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
    // Strictly increasing modulo 2³² with a total span below 2³²: no id can repeat.
    let mut span = 0u64;
    for (i, w) in f.id.windows(2).enumerate() {
        let step = w[1].wrapping_sub(w[0]);
        span += step as u64;
        if step == 0 || span >= 1 << 32 {
            return Err(fail(Check::FoamIdOrder, i + 1, w[1] as f64));
        }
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
