//! Errors. Bad input (a flag, a config value, a file) exits with code 2; anything else with 1.

use std::fmt;

/// The crate's error type.
#[derive(Debug)]
pub enum Error {
    /// The user gave something invalid: names what, the value, and what is allowed.
    BadInput(String),
    /// Anything else (I/O, adapter, internal).
    Other(anyhow::Error),
}

/// Result alias.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// A bad-input error with a message.
    pub fn bad(msg: impl Into<String>) -> Self {
        Error::BadInput(msg.into())
    }

    /// A failed read or write of a file the user named (an output directory, a run file):
    /// the path and the system's reason, as bad input, since the fix is the user's (free
    /// space, a file where a directory should be, permissions).
    pub(crate) fn io(path: &std::path::Path, e: std::io::Error) -> Self {
        Error::BadInput(format!("{}: {e}", path.display()))
    }

    /// Whether this is a write to a closed pipe: the reader stopped reading (`| head`), which
    /// ends the command quietly rather than as a failure.
    pub fn is_broken_pipe(&self) -> bool {
        match self {
            Error::Other(e) => e.chain().any(|c| {
                c.downcast_ref::<std::io::Error>()
                    .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
            }),
            Error::BadInput(_) => false,
        }
    }

    /// Process exit code for this error.
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::BadInput(_) => 2,
            Error::Other(_) => 1,
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::BadInput(m) => write!(f, "{m}"),
            Error::Other(e) => write!(f, "{e:#}"),
        }
    }
}

impl std::error::Error for Error {}

impl From<anyhow::Error> for Error {
    fn from(e: anyhow::Error) -> Self {
        Error::Other(e)
    }
}

impl From<std::io::Error> for Error {
    fn from(e: std::io::Error) -> Self {
        Error::Other(e.into())
    }
}
