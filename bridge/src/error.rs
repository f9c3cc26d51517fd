//! The bridge's errors: every source's, publishing's and the CAN interface's, each naming
//! the file, line, column or interface it concerns.

use std::fmt;

use pushsense_shared::dataset::DatasetError;
use pushsense_shared::ipc::IpcError;

use crate::candump::CandumpError;
use crate::csv::CsvError;

/// Why the live CAN path failed.
#[derive(Debug)]
pub enum CanError {
    /// The interface could not be opened or configured.
    Open {
        /// The interface.
        iface: String,
        /// The OS's reason.
        source: std::io::Error,
    },
    /// Reading failed with something other than "no frame queued".
    Read {
        /// The interface.
        iface: String,
        /// The OS's reason.
        source: std::io::Error,
    },
}

impl core::fmt::Display for CanError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            CanError::Open { iface, source } => {
                write!(f, "cannot open CAN interface '{iface}': {source}")
            }
            CanError::Read { iface, source } => write!(f, "reading '{iface}' failed: {source}"),
        }
    }
}

impl core::error::Error for CanError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            CanError::Open { source, .. } | CanError::Read { source, .. } => Some(source),
        }
    }
}

/// Why a bridge run (a replay or the live CAN path) failed.
#[derive(Debug)]
pub enum BridgeError {
    /// The CSV log.
    Csv(CsvError),
    /// The `candump` log.
    Candump(CandumpError),
    /// The dataset.
    Dataset(DatasetError),
    /// A dataset run index beyond its runs.
    Run {
        /// Asked for.
        run: usize,
        /// Runs in the dataset.
        runs: usize,
    },
    /// Publishing failed.
    Ipc(IpcError),
    /// The live CAN interface.
    Can(CanError),
    /// A `--loop` pass produced no tick (nothing to replay).
    Empty,
}

impl fmt::Display for BridgeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BridgeError::Csv(e) => write!(f, "{e}"),
            BridgeError::Candump(e) => write!(f, "{e}"),
            BridgeError::Dataset(e) => write!(f, "{e}"),
            BridgeError::Run { run, runs } => {
                write!(f, "--run {run}: the dataset has {runs} runs")
            }
            BridgeError::Ipc(e) => write!(f, "{e}"),
            BridgeError::Can(e) => write!(f, "{e}"),
            BridgeError::Empty => f.write_str("the log has no sample to replay"),
        }
    }
}

impl core::error::Error for BridgeError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            BridgeError::Csv(e) => Some(e),
            BridgeError::Candump(e) => Some(e),
            BridgeError::Dataset(e) => Some(e),
            BridgeError::Ipc(e) => Some(e),
            BridgeError::Can(e) => Some(e),
            BridgeError::Run { .. } | BridgeError::Empty => None,
        }
    }
}

impl From<CsvError> for BridgeError {
    fn from(e: CsvError) -> Self {
        BridgeError::Csv(e)
    }
}

impl From<CandumpError> for BridgeError {
    fn from(e: CandumpError) -> Self {
        BridgeError::Candump(e)
    }
}

impl From<IpcError> for BridgeError {
    fn from(e: IpcError) -> Self {
        BridgeError::Ipc(e)
    }
}

impl From<DatasetError> for BridgeError {
    fn from(e: DatasetError) -> Self {
        BridgeError::Dataset(e)
    }
}

impl From<CanError> for BridgeError {
    fn from(e: CanError) -> Self {
        BridgeError::Can(e)
    }
}
