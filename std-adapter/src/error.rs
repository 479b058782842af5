//! Errors of the std adapter: the core's typed errors, I/O with the path at fault, and
//! malformed input files with the path and the byte offset or line at fault.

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
    /// A particle file is malformed or unsupported: the path and where in it (see
    /// [`FormatError`]).
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong and where.
        error: FormatError,
    },
    /// A config file is malformed or has a value out of range (see [`crate::config`]).
    Config {
        /// The file.
        path: PathBuf,
        /// Line and column, both counted from 1, when the fault has a place in the file.
        at: Option<(usize, usize)>,
        /// The dotted key at fault (e.g. `params.weber_weight`), when known.
        key: Option<String>,
        /// What is wrong.
        message: String,
    },
    /// The pipeline rejected a frame read from a file (e.g. more particles than the workspace
    /// holds).
    Frame {
        /// The frame's file.
        path: PathBuf,
        /// The frame number.
        frame: u32,
        /// What the core said.
        error: froth_core::Error,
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

    /// A format error in the file `path`.
    pub fn format(path: impl Into<PathBuf>, error: FormatError) -> Self {
        Error::Format { path: path.into(), error }
    }
}

/// Where in an input file a [`FormatError`] was found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Location {
    /// Byte offset from the start of the file (binary data and binary headers).
    Byte(u64),
    /// Byte offset into the decompressed stream of a gzip-compressed file.
    DecompressedByte(u64),
    /// Line number, counted from 1 (ASCII data and text headers).
    Line(u64),
}

impl Location {
    /// The byte offset, for either byte location.
    pub fn byte(self) -> Option<u64> {
        match self {
            Location::Byte(b) | Location::DecompressedByte(b) => Some(b),
            Location::Line(_) => None,
        }
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::Byte(b) => write!(f, "byte {b}"),
            Location::DecompressedByte(b) => write!(f, "byte {b} of the gunzipped data"),
            Location::Line(l) => write!(f, "line {l}"),
        }
    }
}

/// A malformed or unsupported particle stream: where and what. The readers in
/// [`crate::io`] return it for streams without a name; [`Error::Format`] adds the path.
#[derive(Debug)]
pub struct FormatError {
    /// Where the problem was found (for a premature end: where the data ran out).
    pub at: Location,
    /// What is wrong, in words.
    pub message: String,
    /// The underlying read error (a failing disk, corrupt gzip data), if any.
    pub source: Option<std::io::Error>,
}

impl FormatError {
    /// A format error at `at`.
    pub fn new(at: Location, message: impl Into<String>) -> Self {
        FormatError { at, message: message.into(), source: None }
    }
}

impl fmt::Display for FormatError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.at, self.message)?;
        if let Some(e) = &self.source {
            write!(f, ": {e}")?;
        }
        Ok(())
    }
}

impl std::error::Error for FormatError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        self.source.as_ref().map(|e| e as _)
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Core(e) => e.fmt(f),
            Error::Io { path, source } => write!(f, "{}: {source}", path.display()),
            Error::Format { path, error } => write!(f, "{}: {error}", path.display()),
            Error::Config { path, at, key, message } => {
                write!(f, "{}", path.display())?;
                if let Some((line, column)) = at {
                    write!(f, ":{line}:{column}")?;
                }
                if let Some(key) = key {
                    write!(f, ": `{key}`")?;
                }
                write!(f, ": {message}")
            }
            Error::Frame { path, frame, error } => {
                write!(f, "{}: frame {frame}: {error}", path.display())
            }
            Error::Setting { name, message } => write!(f, "setting `{name}`: {message}"),
        }
    }
}

impl std::error::Error for Error {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Error::Core(e) | Error::Frame { error: e, .. } => Some(e),
            Error::Io { source, .. } => Some(source),
            Error::Format { error, .. } => Some(error),
            Error::Config { .. } | Error::Setting { .. } => None,
        }
    }
}

impl From<froth_core::Error> for Error {
    fn from(e: froth_core::Error) -> Self {
        Error::Core(e)
    }
}
