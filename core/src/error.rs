//! Typed errors. Every error names the field or buffer at fault and the offending value, so the
//! `Display` text says what to change.

use core::fmt;

/// Result alias used throughout froth-core.
pub type Result<T> = core::result::Result<T, Error>;

/// Everything froth-core can reject. Returned before any work is done on a frame.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum Error {
    /// A configuration parameter is out of its valid range or not finite.
    InvalidParam {
        /// Parameter name as in [`crate::Params`] (METHOD §14 symbol in the docs).
        name: &'static str,
        /// The rejected value.
        value: f64,
        /// What the value must satisfy.
        expected: &'static str,
    },
    /// The view-projection matrix P has a non-finite entry or is not invertible (METHOD eq. 1, 7).
    SingularCamera {
        /// The determinant of P.
        determinant: f32,
    },
    /// The screen grid (W/h + 1) × (H/h + 1) nodes exceeds [`crate::MAX_NODES`].
    GridTooLarge {
        /// Nodes the camera would need.
        nodes: u64,
    },
    /// A caller-provided buffer is too small for the configuration.
    BufferTooSmall {
        /// Which buffer (workspace region or column).
        buffer: &'static str,
        /// Bytes or elements required.
        needed: usize,
        /// Bytes or elements given.
        got: usize,
    },
    /// Columns of one particle view differ in length.
    LengthMismatch {
        /// Name of the column whose length differs from `x`.
        column: &'static str,
        /// Length of the `x` column.
        expected: usize,
        /// Length of the named column.
        got: usize,
    },
    /// More water particles than the workspace was laid out for.
    TooManyParticles {
        /// Particles given.
        count: usize,
        /// Capacity of the workspace ([`crate::Capacities::water`]).
        capacity: usize,
    },
    /// The workspace was laid out for another camera grid or capacity than the one given.
    WorkspaceMismatch {
        /// What differs.
        what: &'static str,
    },
    /// A frame broke one of the invariants of [`crate::invariants`] (a froth bug, never bad
    /// input); returned when they are checked (debug builds, `check-invariants` feature). Unlike
    /// the other variants it comes after the frame's work, which is then not to be trusted.
    Invariant(crate::invariants::Violation),
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Error::InvalidParam { name, value, expected } => {
                write!(f, "parameter `{name}` = {value} is invalid: it must be {expected}")
            }
            Error::SingularCamera { determinant } => write!(
                f,
                "camera matrix P = projection·view is not invertible or not finite \
                 (det = {determinant}); check the view and projection matrices"
            ),
            Error::GridTooLarge { nodes } => write!(
                f,
                "screen grid needs {nodes} nodes, more than the limit {}; raise the node \
                 spacing h or lower the screen size",
                crate::MAX_NODES
            ),
            Error::BufferTooSmall { buffer, needed, got } => write!(
                f,
                "buffer `{buffer}` is too small: needs {needed}, got {got} (short by {})",
                needed - got.min(needed)
            ),
            Error::LengthMismatch { column, expected, got } => write!(
                f,
                "column `{column}` has {got} entries but `x` has {expected}; all columns of a \
                 particle view must have the same length"
            ),
            Error::TooManyParticles { count, capacity } => write!(
                f,
                "{count} water particles exceed the workspace capacity of {capacity}; lay out \
                 the workspace with a larger `Capacities::water`"
            ),
            Error::WorkspaceMismatch { what } => {
                write!(f, "workspace was laid out for a different {what}; rebuild it")
            }
            Error::Invariant(v) => write!(f, "{v} (a froth bug: please report it)"),
        }
    }
}

impl core::error::Error for Error {}
