//! Errors of the std adapter: the core's typed errors plus I/O with the path at fault.

use std::fmt;
use std::path::PathBuf;

/// Result alias of the std adapter.
pub type Result<T> = std::result::Result<T, Error>;

/// What the std adapter can fail with.
#[derive(Debug)]
#[non_exhaustive]
pub enum Error {
    /// A configuration or buffer error from froth-core.
    Core(froth_core::Error),
    /// Reading or writing a file failed.
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A command-line or scene setting is out of range.
    Setting {
        /// Setting name.
        name: &'static str,
        /// What is wrong.
        message: String,
    },
}

impl Error {
    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io { path: path.into(), source }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Core(e) => e.fmt(f),
            Error::Io { path, source } => write!(f, "{}: {source}", path.display()),
            Error::Setting { name, message } => write!(f, "setting `{name}`: {message}"),
        }
    }
}

impl std::error::Error for Error {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Error::Core(e) => Some(e),
            Error::Io { source, .. } => Some(source),
            Error::Setting { .. } => None,
        }
    }
}

impl From<froth_core::Error> for Error {
    fn from(e: froth_core::Error) -> Self {
        Error::Core(e)
    }
}
