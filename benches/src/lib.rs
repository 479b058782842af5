//! Shared pieces of the froth benchmarks and report binaries.

pub mod dambreak;
pub mod plot;
pub mod stats;

use froth_core::DensityRemoval;

/// The removal rules the report binaries take on their command lines (`--removal`).
pub const REMOVAL_RULES: [DensityRemoval; 2] =
    [DensityRemoval::Random, DensityRemoval::RandomNewFirst];

/// A `--removal` value: one of [`REMOVAL_RULES`] by its config name
/// ([`DensityRemoval::name`]).
pub fn removal_rule(s: &str) -> Result<DensityRemoval, String> {
    REMOVAL_RULES.into_iter().find(|r| r.name() == s).ok_or_else(|| {
        let names: Vec<_> = REMOVAL_RULES.iter().map(|r| format!("`{}`", r.name())).collect();
        format!("`{s}` is not one of {}", names.join(", "))
    })
}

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
