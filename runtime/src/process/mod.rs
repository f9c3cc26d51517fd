//! The runtime process (feature `std`): the live iceoryx2 loop ([`live`]) and the offline
//! evaluation over a drive-sim dataset ([`eval`]), for either estimator (the LSTM or the
//! disturbance observer). The `pushsense-runtime` binary is a thin clap front end over these.

pub mod eval;
pub mod live;

/// The shipped default model (`models/default.pstable`), embedded in the binary.
pub const DEFAULT_MODEL: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../models/default.pstable"
));

/// The shipped default disturbance-observer table (`models/dob/default.psdob`, written by
/// `trainer identify`), embedded in the binary.
pub const DEFAULT_DOB: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../models/dob/default.psdob"
));
