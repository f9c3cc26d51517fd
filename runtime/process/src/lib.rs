//! The pushsense runtime process: the live iceoryx2 loop ([`live`]) around any estimator of
//! `pushsense-core` (the fixed-point LSTM or the disturbance observer). The
//! `pushsense-runtime` binary is a thin clap front end over it, and over `pushsense-eval` for
//! `pushsense-runtime eval`.
#![deny(missing_docs)]

pub mod live;
