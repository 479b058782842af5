//! Sorts without comparisons or allocation: the LSD radix sort of (u32 key, u32 value) pairs
//! shared by the foam's reorder by cell ([`crate::neighbors::NeighborGrid::cell_order`]) and
//! the id check of [`crate::invariants`] (⌈bits/11⌉ passes), and the stable counting sort of
//! indices into buckets shared by the grid sampler's slab bins
//! ([`crate::water_grid::bin_chunk`]) and the density stage's bands
//! ([`crate::density::bin_bands`]).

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

/// The (index, bucket) pairs a [`counting_sort`] orders.
pub(crate) trait Buckets {
    /// Calls `f(i, b)` for every index i that has a bucket b, in increasing i; every call
    /// must give the same pairs.
    fn each(&self, f: impl FnMut(usize, usize));
}

/// Stable counting sort of indices into buckets: the pairs (i, b) of `pairs` (b <
/// `table.len()` − 1) go to `order` by bucket and, within one, in increasing i; on return
/// bucket b's indices are `order[table[b] − base..table[b + 1] − base]` (`table` holds
/// positions offset by `base`). Returns how many indices had a bucket. The pairs are visited
/// twice, so computing them should be cheap.
// Always inlined, so the visit inlines into both loops: when LLVM once chose a call instead
// (after an unrelated change to the grid sampler), the density stage's bins took 1.9× the
// instructions (callgrind).
#[inline(always)]
pub(crate) fn counting_sort(
    pairs: impl Buckets,
    table: &mut [u32],
    order: &mut [u32],
    base: u32,
) -> usize {
    let buckets = table.len() - 1;
    table.fill(0);
    let mut sorted = 0;
    pairs.each(|_, b| {
        table[b + 1] += 1;
        sorted += 1;
    });
    table[0] = base;
    for b in 0..buckets {
        table[b + 1] += table[b];
    }
    // table[b] is the next free entry of bucket b until the shift below.
    pairs.each(|i, b| {
        order[(table[b] - base) as usize] = i as u32;
        table[b] += 1;
    });
    for b in (1..=buckets).rev() {
        table[b] = table[b - 1];
    }
    table[0] = base;
    sorted
}
