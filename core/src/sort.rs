//! The LSD radix sort of (u32 key, u32 value) pairs shared by the foam's reorder by cell
//! ([`crate::neighbors::NeighborGrid::cell_order`]) and the id check of
//! [`crate::invariants`]: stable, no comparison, no allocation, ⌈bits/11⌉ passes.

use crate::error::{Error, Result};

/// The stable order of the points by `key` (every key < 2^`bits`): checks the buffers (`keys`
/// and `order` ≥ n, `tmp` ≥ 2n entries, the three point columns of one length n), writes
/// `key(p)` of every point into `keys` and returns `Ok(false)` when they are already
/// non-decreasing; otherwise sorts them with `order` = the point indices alongside and returns
/// `Ok(true)`.
pub(crate) fn order_points(
    points: [&[f32]; 3],
    bits: u32,
    key: impl Fn([f32; 3]) -> u32,
    keys: &mut [u32],
    order: &mut [u32],
    tmp: &mut [u32],
) -> Result<bool> {
    let n = points[0].len();
    let check = |column, got: usize, expected| match got >= expected {
        true => Ok(()),
        false => Err(Error::BufferTooSmall { buffer: column, needed: expected, got }),
    };
    if points[1].len() != n || points[2].len() != n {
        let got = points[1].len().min(points[2].len());
        return Err(Error::LengthMismatch { column: "points", expected: n, got });
    }
    check("cell_order keys", keys.len(), n)?;
    check("cell_order order", order.len(), n)?;
    check("cell_order tmp", tmp.len(), 2 * n)?;
    let mut sorted = true;
    let mut last = 0;
    for (i, k) in keys[..n].iter_mut().enumerate() {
        *k = key([points[0][i], points[1][i], points[2][i]]);
        sorted &= *k >= last;
        last = *k;
    }
    if sorted {
        return Ok(false);
    }
    let order = &mut order[..n];
    for (i, o) in order.iter_mut().enumerate() {
        *o = i as u32;
    }
    let (tmp_keys, tmp_order) = tmp[..2 * n].split_at_mut(n);
    sort_pairs(bits, &mut keys[..n], order, tmp_keys, tmp_order);
    Ok(true)
}

/// Digit width: 2¹¹ counters (8 KiB) stay in L1.
const RADIX_BITS: u32 = 11;

/// Sorts `keys` (every key < 2^`bits`) with `vals` alongside, stably, through `tmp_keys` and
/// `tmp_vals` (each at least as long as `keys`); the result is in `keys` and `vals`.
pub(crate) fn sort_pairs(
    bits: u32,
    keys: &mut [u32],
    vals: &mut [u32],
    tmp_keys: &mut [u32],
    tmp_vals: &mut [u32],
) {
    let n = keys.len();
    let mut src = (keys, &mut vals[..n]);
    let mut dst = (&mut tmp_keys[..n], &mut tmp_vals[..n]);
    let passes = bits.div_ceil(RADIX_BITS);
    for pass in 0..passes {
        let shift = pass * RADIX_BITS;
        let digit = |k: u32| ((k >> shift) & ((1 << RADIX_BITS) - 1)) as usize;
        let mut start = [0u32; 1 << RADIX_BITS];
        for &k in src.0.iter() {
            start[digit(k)] += 1;
        }
        let mut run = 0;
        for c in start.iter_mut() {
            (*c, run) = (run, run + *c);
        }
        for (&k, &v) in src.0.iter().zip(src.1.iter()) {
            let at = &mut start[digit(k)];
            (dst.0[*at as usize], dst.1[*at as usize]) = (k, v);
            *at += 1;
        }
        core::mem::swap(&mut src, &mut dst);
    }
    if passes % 2 == 1 {
        // The last pass wrote the scratch halves, which `src` names now.
        dst.0.copy_from_slice(src.0);
        dst.1.copy_from_slice(src.1);
    }
}
