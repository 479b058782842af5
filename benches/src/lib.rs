//! Shared pieces of the froth benchmarks and report binaries.
