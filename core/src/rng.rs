//! Counter-based random numbers (DESIGN "Determinism"): every random number is a pure hash of
//! (seed, stream domain, frame, stream id, counter), so results do not depend on thread count
//! or on the order in which work is done. There is no generator state to share.
//!
//! The hash is the splitmix64 finaliser (Steele, Lea, Flood 2014), applied once per key part;
//! [`unit()`] keeps the top 24 bits, so every value in [0, 1) it returns is an exact multiple of
//! 2⁻²⁴ (exact in f32 and f64 alike, which is what lets the reference and the fast path share
//! random numbers bit for bit).

/// splitmix64's increment (2⁶⁴/φ, odd).
const GAMMA: u64 = 0x9e37_79b9_7f4a_7c15;

/// Stream domain of per-triangle emission numbers (count rounding, sample positions, jitter,
/// lifetime); the stream id is the triangle id.
pub const DOMAIN_EMIT: u64 = 1;
/// Stream domain of the per-frame emission thinning offset; the stream id is 0.
pub const DOMAIN_THIN: u64 = 2;

/// The splitmix64 finaliser: a bijection on u64 with full avalanche.
#[inline]
pub const fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The key of one stream: a hash of (seed, domain, frame, stream id).
#[inline]
pub const fn key(seed: u64, domain: u64, frame: u64, stream: u64) -> u64 {
    stream_key(frame_key(seed, domain, frame), stream)
}

/// The part of [`key()`] that does not depend on the stream id (three of its four mixes), to
/// hoist out of a loop over streams: `key(s, d, f, id) == stream_key(frame_key(s, d, f), id)`.
#[inline]
pub const fn frame_key(seed: u64, domain: u64, frame: u64) -> u64 {
    let k = mix(seed ^ mix(domain.wrapping_mul(GAMMA)));
    mix(k.wrapping_add(frame.wrapping_mul(GAMMA)))
}

/// The key of stream `stream` under a [`frame_key`].
#[inline]
pub const fn stream_key(frame_key: u64, stream: u64) -> u64 {
    mix(frame_key ^ stream.wrapping_mul(GAMMA).wrapping_add(GAMMA))
}

/// The `counter`-th 64-bit number of stream `key`.
#[inline]
pub const fn bits(key: u64, counter: u64) -> u64 {
    mix(key.wrapping_add(counter.wrapping_add(1).wrapping_mul(GAMMA)))
}

/// The `counter`-th number of stream `key`, uniform in [0, 1) with a 24-bit mantissa.
#[inline]
pub fn unit(key: u64, counter: u64) -> f32 {
    (bits(key, counter) >> 40) as f32 * (1.0 / 16_777_216.0)
}

/// The `counter`-th number of stream `key`, uniform in `0..n` (multiply-shift; 0 when n = 0).
#[inline]
pub fn below(key: u64, counter: u64, n: u64) -> u64 {
    ((bits(key, counter) as u128 * n as u128) >> 64) as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unit_is_in_range_and_roughly_uniform() {
        let k = key(7, DOMAIN_EMIT, 3, 11);
        let n = 100_000;
        let mut sum = 0.0f64;
        let mut bins = [0u32; 10];
        for c in 0..n {
            let u = unit(k, c);
            assert!((0.0..1.0).contains(&u));
            assert_eq!(u, (u * 16_777_216.0).floor() / 16_777_216.0);
            sum += u as f64;
            bins[(u * 10.0) as usize] += 1;
        }
        // Mean of U[0,1): 1/2 with standard error 1/sqrt(12 n) ≈ 9e-4.
        assert!((sum / n as f64 - 0.5).abs() < 4.0 * 9.2e-4);
        for b in bins {
            // Expected 10 000 per bin, standard deviation ≈ 95.
            assert!((b as i64 - 10_000).abs() < 500, "{bins:?}");
        }
    }

    #[test]
    fn streams_differ_and_repeat() {
        let a = key(1, DOMAIN_EMIT, 0, 0);
        assert_eq!(a, key(1, DOMAIN_EMIT, 0, 0));
        for other in [
            key(2, DOMAIN_EMIT, 0, 0),
            key(1, DOMAIN_THIN, 0, 0),
            key(1, DOMAIN_EMIT, 1, 0),
            key(1, DOMAIN_EMIT, 0, 1),
        ] {
            assert_ne!(a, other);
            assert_ne!(bits(a, 0), bits(other, 0));
        }
        assert_ne!(bits(a, 0), bits(a, 1));
        assert_eq!(stream_key(frame_key(1, DOMAIN_EMIT, 0), 0), a);
        assert_eq!(below(a, 0, 0), 0);
        assert!((0..1000).all(|c| below(a, c, 7) < 7));
    }
}
