//! pushsense trainer: loads drive-sim datasets, trains a stacked LSTM force estimator
//! (forward, BPTT and Adam written here over `matrixmultiply`), quantises it with the
//! runtime's quantiser and scores float and fixed point with the shared metrics; identifies
//! the disturbance observer's friction model ([`identify`]) and compares the observer with the
//! LSTM on held-out data ([`compare`]); identifies the platform observer ([`platform`]).
#![deny(missing_docs)]

pub mod compare;
pub mod config;
pub mod data;
pub mod engine;
pub mod evaluate;
pub mod export;
pub mod identify;
pub mod layout;
pub mod lstm;
pub mod model;
pub mod platform;
pub mod report;
pub mod search;
pub mod train;
