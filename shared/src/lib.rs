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
//! * [`rng`]: SplitMix64, the one small seeded generator; [`names`]: enums parsed from their
//!   names (the command line lists them, library types do not depend on clap).
//! * `recording` (feature `std`): a drive's sample stream (live or a log) cut into a dataset's
//!   runs.
//! * `dataset` (feature `std`): the dataset manifest, its channel schema and the reader, with
//!   the one mapping of a dataset row onto a [`MotorChannel`] and a [`Truth`]; `npy`: its
//!   `.npy` arrays.
//! * `clock`, `pace` (feature `std`): CLOCK_MONOTONIC, and the one pacer (absolute deadlines,
//!   lateness, resync) of every periodic publisher; `realtime`: pinning, SCHED_FIFO, locked
//!   memory, and reading what a process runs with.
//! * `ipc` (feature `iceoryx2`): the iceoryx2 config for a `--domain` (so parallel instances
//!   never see each other), services and ports, and the one sample(+truth) publisher.
//! * `logging` (feature `logging`): the one `tracing` set-up every binary starts with;
//!   `cli` (feature `cli`): the command-line arguments and value parser every binary shares.
//!
//! Without features the crate is `no_std`: the contracts only.
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![deny(missing_docs)]

#[cfg(feature = "cli")]
pub mod cli;
#[cfg(feature = "std")]
pub mod clock;
pub mod messages;
pub mod names;
pub mod observer_table;
pub mod platform_table;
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
pub mod npy;
#[cfg(feature = "std")]
pub mod pace;
#[cfg(feature = "std")]
pub mod realtime;
#[cfg(feature = "std")]
pub mod recording;
#[cfg(feature = "std")]
pub mod robot;

pub use messages::{
    CMD_VEL_TIMEOUT_NS, DriveKinds, ForceEstimate, ForceReading, GroundTruth, Imu, ImuReading,
    MAX_MOTOR_CHANNELS, MotorChannel, MotorRole, MotorSample, PlatformTruth, Push, Truth,
    VelocityCommand, estimate_flags, hypot, motor_flags, robot_channel_index,
};
pub use names::{UnknownName, by_name};
pub use service::{
    DEFAULT_DOMAIN, DriveId, ServiceError, ServiceNameBuf, ServiceSettings, Stream, service_name,
};
