//! Shared pieces of the froth benchmarks and report binaries.

pub mod dambreak;
pub mod plot;
pub mod stats;

/// The build the numbers come from: SIMD width of `wide` as compiled, FMA, and force-scalar.
pub fn build_name() -> String {
    let avx2 = cfg!(target_feature = "avx2");
    let fma = cfg!(target_feature = "fma");
    let scalar = cfg!(feature = "force-scalar");
    format!(
        "{}{}{}",
        if scalar {
            "force-scalar"
        } else if avx2 {
            "x86-64-v3 (AVX2)"
        } else {
            "default (SSE2)"
        },
        if fma { ", FMA" } else { "" },
        if cfg!(debug_assertions) { ", DEBUG build" } else { "" }
    )
}
