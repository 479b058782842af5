//! Fuzz target `read_bgeo`: the body is `bodies::read_bgeo` (see fuzz/bodies.rs for what it asserts).
#![no_main]

// Each target runs one of the shared bodies; the others are compiled but unused here.
#[allow(dead_code)]
#[path = "../bodies.rs"]
mod bodies;

libfuzzer_sys::fuzz_target!(|data: &[u8]| bodies::read_bgeo(data));
