//! [`PcdError`]: every way a PCD file can be unreadable or unwritable, with the place.

use std::fmt;

use super::lzf::LzfError;

/// Where in a file an error was found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Location {
    /// The whole file (e.g. a header keyword that is missing altogether).
    File,
    /// A header line, 1-based.
    HeaderLine(usize),
    /// An ASCII data line (1-based, counted from the start of the file) and the 1-based
    /// byte column where the offending value starts.
    Line { line: usize, column: usize },
    /// A byte offset from the start of the file.
    Byte(u64),
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::File => Ok(()),
            Location::HeaderLine(l) => write!(f, "header line {l}: "),
            Location::Line { line, column } => write!(f, "line {line}, column {column}: "),
            Location::Byte(b) => write!(f, "byte offset {b}: "),
        }
    }
}

/// What is wrong.
#[derive(Debug, thiserror::Error)]
pub enum PcdErrorKind {
    #[error("{action}: {source}")]
    Io {
        action: &'static str,
        #[source]
        source: std::io::Error,
    },
    #[error("not text (invalid UTF-8): {0:?}; is this a PCD file?")]
    NotText(String),
    #[error("{keyword}: {what}")]
    BadValue { keyword: &'static str, what: String },
    #[error("field {field:?} has TYPE {type_char:?} with SIZE {size}: PCD knows I/U with size 1, 2, 4, 8 and F with size 4, 8")]
    UnknownFieldType {
        field: String,
        type_char: String,
        size: u64,
    },
    #[error("{0}")]
    BadXyz(String),
    #[error("no field {0:?} in FIELDS: maploc needs x, y and z")]
    MissingField(&'static str),
    #[error("POINTS {points} disagrees with WIDTH {width} x HEIGHT {height} = {product}", product = *width as u64 * *height as u64)]
    PointsMismatch {
        points: u64,
        width: u32,
        height: u32,
    },
    #[error("no DATA line: the header never ends")]
    NoData,
    #[error("unsupported DATA kind {0:?} (PCD has ascii, binary and binary_compressed)")]
    UnsupportedData(String),
    #[error("truncated data: {what} needs {needed} bytes, only {available} left")]
    Truncated {
        what: String,
        needed: u64,
        available: u64,
    },
    #[error("binary_compressed block: {0}")]
    Lzf(#[from] LzfError),
    #[error("binary_compressed block says {stored} bytes uncompressed, the header's fields need {expected} (POINTS x point size)")]
    UncompressedSizeMismatch { stored: u64, expected: u64 },
    #[error("value {value:?} (field {field}) is not a number")]
    NotANumber { value: String, field: String },
    #[error("{found} values on this line, the header's fields need {expected}")]
    WrongValueCount { expected: usize, found: usize },
    #[error("ascii data ends after {found} points, POINTS says {expected}")]
    TooFewLines { expected: u64, found: u64 },
    #[error("more ascii data lines than POINTS {0}")]
    TooManyLines(u64),
    #[error("cannot write this cloud: {0}")]
    InvalidCloud(String),
}

/// A PCD read or write error: the file, where in it, and what is wrong. Boxed, so results
/// carrying it stay small.
#[derive(Debug, thiserror::Error)]
#[error("{}: {}{}", .0.file, .0.at, .0.kind)]
pub struct PcdError(Box<Inner>);

#[derive(Debug)]
struct Inner {
    file: String,
    at: Location,
    kind: PcdErrorKind,
}

impl PcdError {
    pub(crate) fn new(file: &str, at: Location, kind: PcdErrorKind) -> Self {
        PcdError(Box::new(Inner {
            file: file.to_owned(),
            at,
            kind,
        }))
    }

    /// The file name (or the name given to a reader / writer).
    pub fn file(&self) -> &str {
        &self.0.file
    }

    pub fn location(&self) -> Location {
        self.0.at
    }

    // Not the error's `source()`: the message already includes it, and anyhow's `{:#}` would
    // repeat it.
    pub fn kind(&self) -> &PcdErrorKind {
        &self.0.kind
    }
}
