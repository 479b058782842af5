//! Fuzz target `project_splat`: the body is `bodies::project_splat` (see fuzz/bodies.rs for what it asserts).
#![no_main]

// Each target runs one of the shared bodies; the others are compiled but unused here.
#[allow(dead_code)]
#[path = "../bodies.rs"]
mod bodies;

libfuzzer_sys::fuzz_target!(|data: &[u8]| bodies::project_splat(data));
