#![forbid(unsafe_code)]
#![deny(missing_docs)]
//! # froth
//!
//! The std adapter of [`froth_core`]: owned buffers, rayon threads, the built-in scene,
//! pictures and the `froth` command-line tool. Every stage's math lives in `froth-core`; this
//! crate only drives it.

pub mod config;
pub mod demo;
pub mod error;
pub mod io;
pub mod owned;
pub mod par;
pub mod picture;
pub mod render;
pub mod report;
pub mod run;
pub mod scene;
pub mod sim;
pub mod water;
pub mod writer;

pub use error::{Error, Result};
pub use froth_core as core;
pub use owned::OwnedWorkspace;
pub use par::{ProjectSplat, StageTimes};
pub use sim::{FoamSim, RayonRunner};
pub use water::WaterFrame;
