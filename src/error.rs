//! The library's one error type. Every variant carries what a user needs to fix the input: the
//! key and its valid range, the file with line and column, the frame index.

use std::fmt;
use std::path::PathBuf;

/// A valid range of a numeric key, printed in interval notation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Range {
    /// Lower bound.
    pub min: f64,
    /// Whether `min` itself is allowed.
    pub min_inclusive: bool,
    /// Upper bound.
    pub max: f64,
}

impl Range {
    /// [min, max].
    pub const fn closed(min: f64, max: f64) -> Self {
        Self {
            min,
            min_inclusive: true,
            max,
        }
    }
    /// (min, max].
    pub const fn open_min(min: f64, max: f64) -> Self {
        Self {
            min,
            min_inclusive: false,
            max,
        }
    }
    /// Whether `v` lies in the range (NaN never does).
    pub fn contains(&self, v: f64) -> bool {
        let above = if self.min_inclusive {
            v >= self.min
        } else {
            v > self.min
        };
        above && v <= self.max
    }
}

impl fmt::Display for Range {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let open = if self.min_inclusive { '[' } else { '(' };
        write!(f, "{open}{}, {}]", self.min, self.max)
    }
}

/// Everything that can go wrong in starplate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A numeric value outside its valid range (NaN and infinities included).
    #[error("`{key}` = {value} is out of range: valid values are {range}")]
    OutOfRange {
        /// Dotted config key, e.g. `detector.exposure_s`.
        key: String,
        /// The offending value.
        value: f64,
        /// Its valid range.
        range: Range,
    },
    /// A value that is not numeric-range but still invalid.
    #[error("`{key}`: {message}")]
    Invalid {
        /// Dotted config key.
        key: String,
        /// What is wrong.
        message: String,
    },
    /// A configuration file that does not parse or has wrong keys or types.
    #[error("{}:{line}:{column}: {}{message}", path.display(), key.as_deref().map(|k| format!("key `{k}`: ")).unwrap_or_default())]
    Config {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// Dotted key at fault, when known.
        key: Option<String>,
        /// The parser's message.
        message: String,
    },
    /// No GPU adapter for the requested backend.
    #[error("no GPU adapter found for backend `{backend}`: {message}")]
    NoAdapter {
        /// The backend that was asked for.
        backend: String,
        /// What wgpu said.
        message: String,
    },
    /// A shader that failed to compile or validate.
    #[error("shader `{name}`: {message}")]
    Shader {
        /// Stage name, e.g. `starplate.star`.
        name: String,
        /// The validator's message.
        message: String,
    },
    /// A GPU error while rendering a frame (validation, out of memory, device lost).
    #[error("GPU error in frame {frame}: {message}")]
    Gpu {
        /// Frame index.
        frame: u32,
        /// What wgpu said.
        message: String,
    },
    /// A worker thread of the library (a batch's writer or syncer) panicked: a bug, not bad
    /// input.
    #[error("the batch's {thread} thread panicked")]
    ThreadPanicked {
        /// Which thread.
        thread: &'static str,
    },
    /// A file that could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// An image writer's own error (FITS, PNG, EXR).
    #[error("{}: {message}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What the writer said.
        message: String,
    },
}

/// Result with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Checks `value` against `range`, naming `key` on failure.
pub fn check_range(key: &str, value: f64, range: Range) -> Result<()> {
    if range.contains(value) {
        Ok(())
    } else {
        Err(Error::OutOfRange {
            key: key.to_owned(),
            value,
            range,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_reject_nan_and_bounds() {
        let r = Range::open_min(0.0, 1.0);
        assert!(!r.contains(f64::NAN));
        assert!(!r.contains(0.0));
        assert!(r.contains(1.0));
        assert!(!r.contains(f64::INFINITY));
        assert!(Range::closed(0.0, 1.0).contains(0.0));
        let e = check_range("a.b", -1.0, r).unwrap_err().to_string();
        assert_eq!(e, "`a.b` = -1 is out of range: valid values are (0, 1]");
    }
}
