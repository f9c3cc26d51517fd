//! Reading the observer table, shipped or from a file (feature `std`), with errors that name
//! the file. (A weight table is borrowed by `Model::from_bytes`; the runtime process reads its
//! file.)

use std::path::{Path, PathBuf};

use pushsense_shared::observer_table::ObserverTableError;

use crate::{DEFAULT_DOB, Dob};

/// What [`load_dob`] calls the embedded table in messages.
pub const EMBEDDED_DOB_NAME: &str = "<embedded default observer table>";

/// Why [`load_dob`] failed; the message names the file.
#[derive(Debug)]
pub enum LoadDobError {
    /// The table file could not be read.
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The table was read but refused.
    Invalid {
        /// The file, or `None` for the embedded table.
        path: Option<PathBuf>,
        /// Why it was refused.
        source: ObserverTableError,
    },
}

impl core::fmt::Display for LoadDobError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Read { path, source } => {
                write!(
                    f,
                    "cannot read the observer table {}: {source}",
                    path.display()
                )
            }
            Self::Invalid { path, source } => write!(
                f,
                "invalid observer table {}: {source}",
                path.as_deref()
                    .map_or(EMBEDDED_DOB_NAME.into(), |p| p.display().to_string())
            ),
        }
    }
}

impl core::error::Error for LoadDobError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            Self::Read { source, .. } => Some(source),
            Self::Invalid { source, .. } => Some(source),
        }
    }
}

/// The observer of the table file at `path`, or of the embedded [`DEFAULT_DOB`] when `None`.
pub fn load_dob(path: Option<&Path>) -> Result<Dob, LoadDobError> {
    let read;
    let bytes = match path {
        Some(p) => {
            read = std::fs::read(p).map_err(|source| LoadDobError::Read {
                path: p.to_owned(),
                source,
            })?;
            &read[..]
        }
        None => DEFAULT_DOB,
    };
    Dob::from_table(bytes).map_err(|source| LoadDobError::Invalid {
        path: path.map(Path::to_owned),
        source,
    })
}
