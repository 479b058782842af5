//! Reference source stages (METHOD §3–6): plain transcriptions of the rules stated in
//! [`crate::source`], over every node and cell (no tiles), with the polygon of a cell found by
//! walking its boundary rather than from a table.

use crate::camera::Camera;
use crate::error::Result;
use crate::foam::FoamKind;
use crate::params::{EmissionArea, Params};
use crate::real::Real;
use crate::rng;
use crate::source::emit::{thinned, thinning_offset, triangle_key};
use crate::source::{
    BackProjectStats, CandidateStats, EmitStats, MarchStats, SourceConsts, SourceInput,
};

/// One triangle in precision `R` (fields as [`crate::source::Triangle`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefTriangle<R> {
    /// `screen[k]` = (x, y, z') of vertex k.
    pub screen: [[R; 3]; 3],
    /// `world[k]` = back-projected vertex k.
    pub world: [[R; 3]; 3],
    /// Screen area.
    pub area: R,
    /// d̄.
    pub accel: R,
    /// M̄.
    pub control: R,
    /// Mean water velocity.
    pub vel: [R; 3],
    /// Triangle id.
    pub id: u32,
}

impl<R: Real> Default for RefTriangle<R> {
    fn default() -> Self {
        let z = R::ZERO;
        Self {
            screen: [[z; 3]; 3],
            world: [[z; 3]; 3],
            area: z,
            accel: z,
            control: z,
            vel: [z; 3],
            id: 0,
        }
    }
}

/// One foam particle in precision `R`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefFoam<R> {
    /// Position.
    pub pos: [R; 3],
    /// Velocity.
    pub vel: [R; 3],
    /// Remaining lifetime.
    pub life: R,
    /// Age.
    pub age: R,
    /// Type.
    pub kind: FoamKind,
    /// Stable id.
    pub id: u32,
}

/// A foam pool in precision `R`: `particles[..len]` are alive.
#[derive(Debug)]
pub struct RefPool<'a, R> {
    /// Storage; its length is the capacity.
    pub particles: &'a mut [RefFoam<R>],
    /// Live particles.
    pub len: usize,
    /// Id of the next particle.
    pub next_id: u32,
}

fn clamp_control<R: Real>(m: R) -> R {
    let m = if m > R::ZERO { m } else { R::ZERO };
    if m > R::ONE { R::ONE } else { m }
}

fn threshold<R: Real>(k: &SourceConsts<R>, input: &SourceInput, n: usize) -> R {
    match input.control {
        None => k.delta,
        Some(c) => {
            let m = clamp_control(R::from_f32(c[n]));
            k.delta / if m > k.control_epsilon { m } else { k.control_epsilon }
        }
    }
}

/// Reference candidate mask (eq. 6): `mask[n]` for every node. Only `candidates` and
/// `nodes_tested` of the stats are filled.
pub fn candidate_mask<R: Real>(
    params: &Params,
    input: &SourceInput,
    mask: &mut [u8],
) -> Result<CandidateStats> {
    let g = input.maps.grid;
    let k = SourceConsts::<R>::new(params, g.spacing)?;
    k.check_input(input)?;
    let mut s = CandidateStats { nodes_tested: g.nodes(), ..CandidateStats::default() };
    for (n, out) in mask.iter_mut().enumerate().take(g.nodes()) {
        let z = R::from_f32(input.maps.depth[n]);
        let d = R::from_f32(input.maps.accel[n]);
        let mut c = z.is_finite() && d.is_finite() && d > threshold(&k, input, n);
        if k.use_curvature {
            let h = R::from_f32(input.curvature.unwrap_or(&[])[n]);
            let abs = if h < R::ZERO { R::ZERO - h } else { h };
            c = c && abs > k.curvature_threshold;
        }
        *out = c as u8;
        s.candidates += c as usize;
    }
    Ok(s)
}

#[derive(Clone, Copy)]
struct Vert<R> {
    p: [R; 3],
    corner: Option<usize>,
}

/// Reference marching squares over `mask` (every cell, row-major) into `out` (its length is the
/// capacity); returns the number stored and the stats (`cells_tested` counts every cell).
pub fn march<R: Real>(
    params: &Params,
    input: &SourceInput,
    mask: &[u8],
    out: &mut [RefTriangle<R>],
) -> Result<(usize, MarchStats)> {
    let g = input.maps.grid;
    let k = SourceConsts::<R>::new(params, g.spacing)?;
    k.check_input(input)?;
    let mut stats = MarchStats::default();
    // Pass 1 counts the accepted triangles; pass 2 stores them, thinned if they do not fit.
    let mut made = 0usize;
    each_triangle(&k, input, mask, &mut stats, &mut |_| made += 1);
    let cap = out.len();
    let (mut c, mut stored) = (0u128, 0usize);
    each_triangle(&k, input, mask, &mut MarchStats::default(), &mut |mut t| {
        let keep =
            made <= cap || (c + 1) * cap as u128 / made as u128 > c * cap as u128 / made as u128;
        c += 1;
        if keep {
            t.id = stored as u32;
            out[stored] = t;
            stored += 1;
        }
    });
    stats.made = made;
    stats.stored = stored;
    stats.overflowed = made - stored;
    Ok((stored, stats))
}

fn each_triangle<R: Real>(
    k: &SourceConsts<R>,
    input: &SourceInput,
    mask: &[u8],
    stats: &mut MarchStats,
    sink: &mut dyn FnMut(RefTriangle<R>),
) {
    let g = input.maps.grid;
    let m = &input.maps;
    let f = R::from_f32;
    const CORNER: [(usize, usize); 4] = [(0, 0), (1, 0), (1, 1), (0, 1)];
    for j in 0..g.ny.saturating_sub(1) {
        for i in 0..g.nx.saturating_sub(1) {
            stats.cells_tested += 1;
            let node = |q: usize| (j + CORNER[q].1) * g.nx + i + CORNER[q].0;
            let inside = |q: usize| mask[node(q)] != 0;
            if !(0..4).any(inside) {
                continue;
            }
            let pos = |q: usize| {
                [
                    R::from_usize(i + CORNER[q].0) * k.spacing,
                    R::from_usize(j + CORNER[q].1) * k.spacing,
                ]
            };
            let z = |q: usize| f(m.depth[node(q)]);
            let d = |q: usize| f(m.accel[node(q)]);
            let fval = |q: usize| {
                if z(q).is_finite() && d(q).is_finite() {
                    d(q) - threshold(k, input, node(q))
                } else {
                    f(f32::NAN)
                }
            };
            let mval = |q: usize| input.control.map_or(R::ONE, |c| clamp_control(f(c[node(q)])));
            let corner = |q: usize| {
                let [x, y] = pos(q);
                Vert { p: [x, y, z(q)], corner: Some(q) }
            };
            // Edge vertex of edge e (corners e and e + 1): from the candidate end a to b.
            let edge = |e: usize| {
                let (a, b) = if inside(e) { (e, (e + 1) % 4) } else { ((e + 1) % 4, e) };
                let (fa, fb) = (fval(a), fval(b));
                let mut t = f(0.5);
                if z(b).is_finite() && fb <= R::ZERO {
                    let r = fa / (fa - fb);
                    t = if r > R::ONE {
                        R::ONE
                    } else if r >= R::ZERO {
                        r
                    } else {
                        f(0.5)
                    };
                }
                let (pa, pb) = (pos(a), pos(b));
                let zv = if z(b) < z(a) { z(b) } else { z(a) };
                Vert {
                    p: [pa[0] + t * (pb[0] - pa[0]), pa[1] + t * (pb[1] - pa[1]), zv],
                    corner: None,
                }
            };
            let mut emit = |v: [Vert<R>; 3]| {
                stats.generated += 1;
                let (z0, z1, z2) = (v[0].p[2], v[1].p[2], v[2].p[2]);
                let lo = if z1 < z0 { z1 } else { z0 };
                let lo = if z2 < lo { z2 } else { lo };
                let hi = if z1 > z0 { z1 } else { z0 };
                let hi = if z2 > hi { z2 } else { hi };
                let accepted = hi - lo <= k.depth_jump;
                if !accepted {
                    stats.depth_rejected += 1;
                    return;
                }
                let cross = (v[1].p[0] - v[0].p[0]) * (v[2].p[1] - v[0].p[1])
                    - (v[2].p[0] - v[0].p[0]) * (v[1].p[1] - v[0].p[1]);
                let mut t = RefTriangle::<R> {
                    screen: [v[0].p, v[1].p, v[2].p],
                    area: f(0.5) * if cross < R::ZERO { -cross } else { cross },
                    ..RefTriangle::default()
                };
                let (mut n, mut ds, mut ms, mut vs) = (0usize, R::ZERO, R::ZERO, [R::ZERO; 3]);
                for q in v.iter().filter_map(|v| v.corner) {
                    n += 1;
                    ds = ds + d(q);
                    ms = ms + mval(q);
                    let nv = [m.vel_x[node(q)], m.vel_y[node(q)], m.vel_z[node(q)]];
                    for c in 0..3 {
                        vs[c] = vs[c] + f(nv[c]);
                    }
                }
                let nr = R::from_usize(n);
                t.accel = ds / nr;
                t.control = ms / nr;
                t.vel = [vs[0] / nr, vs[1] / nr, vs[2] / nr];
                sink(t);
            };
            let saddle = inside(0) == inside(2) && inside(1) == inside(3) && inside(0) != inside(1);
            let joined = !saddle || fval(0) + fval(1) + fval(2) + fval(3) > R::ZERO;
            if joined {
                // Walk the boundary counter-clockwise from c0, rotate to the first corner, fan.
                let mut poly = [corner(0); 8];
                let mut n = 0;
                for q in 0..4 {
                    if inside(q) {
                        poly[n] = corner(q);
                        n += 1;
                    }
                    if inside(q) != inside((q + 1) % 4) {
                        poly[n] = edge(q);
                        n += 1;
                    }
                }
                let first = (0..n).find(|&p| poly[p].corner.is_some()).unwrap_or(0);
                poly[..n].rotate_left(first);
                for t in 1..n - 1 {
                    emit([poly[0], poly[t], poly[t + 1]]);
                }
            } else {
                for q in 0..4 {
                    if inside(q) {
                        emit([corner(q), edge(q), edge((q + 3) % 4)]);
                    }
                }
            }
        }
    }
}

/// Reference back-projection (eq. 7–8) of `tris`, compacting the kept ones to the front;
/// returns how many were kept.
pub fn back_project<R: Real>(
    camera: &Camera,
    tris: &mut [RefTriangle<R>],
) -> (usize, BackProjectStats) {
    let q = |k: usize, l: usize| R::from_f32(camera.q_entry(k, l));
    let g = camera.grid();
    let (width, height) = (R::from_f32(g.width), R::from_f32(g.height));
    let (one, two) = (R::ONE, R::from_f32(2.0));
    let mut kept = 0;
    for i in 0..tris.len() {
        let mut t = tris[i];
        let mut ok = true;
        for v in 0..3 {
            let [xp, yp, zp] = t.screen[v];
            // Eq. 8 for w, then eq. 7.
            let nx = -one + two * xp / width;
            let ny = -one + two * yp / height;
            let den = q(3, 0) * nx + q(3, 1) * ny + q(3, 3);
            let w = (one - q(3, 2) * zp) / den;
            ok &= den != R::ZERO;
            for c in 0..3 {
                t.world[v][c] =
                    q(c, 0) * (nx * w) + q(c, 1) * (ny * w) + q(c, 2) * zp + q(c, 3) * w;
                ok &= t.world[v][c].is_finite();
            }
        }
        if ok {
            tris[kept] = t;
            kept += 1;
        }
    }
    (kept, BackProjectStats { input: tris.len(), kept, non_finite: tris.len() - kept })
}

fn count<R: Real>(k: &SourceConsts<R>, frame: u64, t: &RefTriangle<R>) -> u64 {
    let area = match k.emission_area {
        EmissionArea::Screen => t.area,
        EmissionArea::World => {
            let e = |v: usize| {
                [
                    t.world[v][0] - t.world[0][0],
                    t.world[v][1] - t.world[0][1],
                    t.world[v][2] - t.world[0][2],
                ]
            };
            let (a, b) = (e(1), e(2));
            let c =
                [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
            R::from_f32(0.5) * (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt()
        }
    };
    let e = k.weber_weight * t.control * t.accel * (area / k.reference_area);
    let positive = e > R::ZERO;
    if !positive {
        return 0;
    }
    let xi = R::from_f32(rng::unit(triangle_key(k.seed, frame, t.id), 0));
    let x = (e + xi).floor();
    let cap = k.max_per_triangle;
    if x >= R::from_f64(cap as f64) { cap as u64 } else { x.to_i64() as u64 }
}

/// Reference emission (eq. 9–10, METHOD §6) of frame `frame` into `pool`.
pub fn emit<R: Real>(
    params: &Params,
    frame: u64,
    tris: &[RefTriangle<R>],
    pool: &mut RefPool<R>,
) -> Result<EmitStats> {
    let k = SourceConsts::<R>::new(params, 1.0)?;
    let mut s = EmitStats { triangles: tris.len(), ..EmitStats::default() };
    let counts = |t: &RefTriangle<R>| count(&k, frame, t);
    let requested: u64 = tris.iter().map(counts).sum();
    s.capped = tris
        .iter()
        .filter(|t| counts(t) == k.max_per_triangle as u64 && k.max_per_triangle > 0)
        .count();
    s.requested = requested as usize;
    let free = (pool.particles.len() - pool.len) as u64;
    let phi = if requested > free { thinning_offset(k.seed, frame, requested) } else { 0 };
    let f = R::from_f32;
    let mut cum = 0;
    for t in tris {
        let n = counts(t);
        let keep = if requested > free { thinned(cum, cum + n, free, requested, phi) } else { n };
        cum += n;
        let key = triangle_key(k.seed, frame, t.id);
        let xi = |c: u64| f(rng::unit(key, c));
        let v = t.vel;
        let kind = if v[0] * v[0] + v[1] * v[1] + v[2] * v[2] >= k.wave_speed2 {
            FoamKind::Wave
        } else {
            FoamKind::Surface
        };
        s.dropped_capacity += (n - keep) as usize;
        s.dropped_by_kind[kind as usize] += (n - keep) as usize;
        let ratio = t.accel / k.lifetime_accel_ref;
        let ratio = if ratio > R::ONE {
            R::ONE
        } else if ratio > R::ZERO {
            ratio
        } else {
            R::ZERO
        };
        for smp in 0..keep {
            let b = 1 + 6 * smp;
            let (mut u, mut w) = (xi(b), xi(b + 1));
            if u + w > R::ONE {
                u = R::ONE - u;
                w = R::ONE - w;
            }
            let x = t.world;
            let mut p = RefFoam {
                pos: [R::ZERO; 3],
                vel: [R::ZERO; 3],
                life: R::ZERO,
                age: R::ZERO,
                kind,
                id: 0,
            };
            for c in 0..3 {
                p.pos[c] = x[0][c] + u * (x[1][c] - x[0][c]) + w * (x[2][c] - x[0][c]);
                p.vel[c] = v[c] + k.velocity_jitter * (f(2.0) * xi(b + 2 + c as u64) - R::ONE);
            }
            p.life = k.lifetime_min + ratio * xi(b + 5) * k.lifetime_span;
            let finite = p.pos.iter().chain(&p.vel).all(|c| c.is_finite()) && p.life.is_finite();
            if finite && pool.len < pool.particles.len() {
                p.id = pool.next_id;
                pool.next_id = pool.next_id.wrapping_add(1);
                pool.particles[pool.len] = p;
                pool.len += 1;
                s.emitted += 1;
                s.emitted_by_kind[kind as usize] += 1;
            } else {
                s.dropped_non_finite += 1;
                s.dropped_by_kind[kind as usize] += 1;
            }
        }
    }
    Ok(s)
}
