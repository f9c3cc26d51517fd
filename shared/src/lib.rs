//! Message types, service names and file schemas that every pushsense process agrees on.
//!
//! * [`messages`]: the `#[repr(C)]` IPC messages ([`MotorSample`], [`GroundTruth`],
//!   [`ForceEstimate`]), each with a versioned iceoryx2 type name.
//! * [`service`]: service names (`pushsense/<drive>/samples`, `…/truth`, `…/force`) built by one
//!   function, and the iceoryx2 service settings next to them.
//! * [`weight_table`]: the LSTM weight table the trainer writes and the runtime loads.
//! * [`table_frame`]: the versioned header + CRC-32 framing both binary tables share.
//! * [`observer_table`]: the disturbance observer's parameter table (mechanics, identified
//!   friction, filter), checksummed like the weight table.
//! * `ipc` (feature `iceoryx2`): the iceoryx2 config for a `--domain`, so parallel instances
//!   never see each other.
//! * `logging` (feature `logging`): the one `tracing` set-up every binary starts with.
//!
//! The crate is `no_std`; the iceoryx2 derives and config sit behind the `iceoryx2` feature.
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![deny(missing_docs)]

#[cfg(feature = "std")]
pub mod clock;
pub mod messages;
pub mod observer_table;
pub mod rng;
pub mod service;
pub mod table_frame;
pub mod weight_table;

#[cfg(feature = "std")]
pub mod dataset;
#[cfg(feature = "iceoryx2")]
pub mod ipc;
#[cfg(feature = "logging")]
pub mod logging;
#[cfg(feature = "std")]
pub mod metrics;

pub use messages::{
    ForceEstimate, GroundTruth, MAX_MOTOR_CHANNELS, MotorChannel, MotorSample, estimate_flags,
    motor_flags,
};
pub use service::{DriveId, ServiceError, ServiceNameBuf, ServiceSettings, Stream, service_name};
