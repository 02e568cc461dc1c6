//! The crate's error type: one enum, one-line messages, no panics on user input.
//!
//! Every fallible operation in `wac` returns [`Result`]. Messages are written to be printed
//! on one line by `main` and name the file, key and value involved where there is one.

use std::fmt;
use std::io;
use std::path::Path;

/// Everything that can go wrong in `wac`.
#[derive(Debug)]
pub enum Error {
    /// A configuration value or file is invalid. The message names the file, key and value.
    Config(String),
    /// User-supplied data (a CSV file, a command-line value) is malformed.
    Input(String),
    /// An I/O operation failed; `context` says on what (usually a path).
    Io { context: String, source: io::Error },
    /// A model file (weights, checkpoint, run folder) is missing, corrupt or mismatched.
    Model(String),
    /// A training run produced a non-finite loss or weight.
    Diverged(String),
    /// A network or protocol operation failed.
    Link(String),
    /// Anything else, already phrased for the user.
    Other(String),
}

/// The most characters of a value an error message quotes.
pub const QUOTE_CHARS: usize = 60;

/// A value from user data as an error message quotes it: whole when short, else its first
/// [`QUOTE_CHARS`] characters and its length (a 5 MB CSV cell is not echoed whole).
pub fn quoted(raw: &str) -> String {
    match raw.char_indices().nth(QUOTE_CHARS) {
        None => raw.to_string(),
        Some((cut, _)) => format!("{}... ({} bytes)", &raw[..cut], raw.len()),
    }
}

/// The crate-wide result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// An I/O error on `path`.
    pub fn io(path: impl AsRef<Path>, source: io::Error) -> Self {
        Error::Io {
            context: path.as_ref().display().to_string(),
            source,
        }
    }

    /// The process exit code for this error: 2 for usage and input errors, 1 otherwise.
    pub fn exit_code(&self) -> u8 {
        match self {
            Error::Config(_) | Error::Input(_) => 2,
            _ => 1,
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Config(m) => write!(f, "config: {m}"),
            Error::Input(m) => write!(f, "input: {m}"),
            Error::Io { context, source } => write!(f, "{context}: {source}"),
            Error::Model(m) => write!(f, "model: {m}"),
            Error::Diverged(m) => write!(f, "diverged: {m}"),
            Error::Link(m) => write!(f, "link: {m}"),
            Error::Other(m) => write!(f, "{m}"),
        }
    }
}

impl std::error::Error for Error {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Error::Io { source, .. } => Some(source),
            _ => None,
        }
    }
}

#[cfg(test)]
mod quote_tests {
    use super::*;

    #[test]
    fn quoted_values_are_truncated_on_a_char_boundary() {
        assert_eq!(quoted("oops"), "oops");
        let long = "é".repeat(100);
        let q = quoted(&long);
        assert!(q.starts_with(&"é".repeat(QUOTE_CHARS)), "{q}");
        assert!(q.ends_with("... (200 bytes)"), "{q}");
        assert_eq!(quoted(&"a".repeat(QUOTE_CHARS)), "a".repeat(QUOTE_CHARS));
    }
}
