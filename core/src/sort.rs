//! The LSD radix sort of (u32 key, u32 value) pairs shared by the foam's reorder by cell
//! ([`crate::neighbors::NeighborGrid::cell_order`]) and the id check of
//! [`crate::invariants`]: stable, no comparison, no allocation, ⌈bits/11⌉ passes.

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
