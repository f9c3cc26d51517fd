//! pushsense bridge: publishes real drives' measurements — live from CAN (ODrive CANSimple,
//! VESC) or replayed from recordings (CSV, `candump -l` logs, drive-sim datasets) — as
//! [`pushsense_shared::MotorSample`]s on the same iceoryx2 services as drive-sim, so the
//! runtime cannot tell the difference.
//!
//! * [`signal`]: the signals, their updates and sign flips.
//! * [`frame`]: CAN frames and the `candump -l` line parser.
//! * [`decode`]: ODrive and VESC frame decoding (shared by the live and the log path) and
//!   the frame counters.
//! * [`resample`]: zero-order hold onto the sample grid, staleness, no fabricated values.
//! * [`timeline`]: timed log events onto the grid, pass by pass.
//! * [`csv`], [`candump`]: the log readers.
//! * [`replay`]: replay sources (logs, datasets), the [`replay::Output`] (the shared sample
//!   publisher) and the paced replay loop.
//! * [`can`]: the live SocketCAN path (one drive, or a robot; a robot's `candump` log too).
//! * [`robot`]: a swerve robot's motors on one bus: its file, its samples, the sensors beside it.
//! * [`report`]: the run's counters; [`error`]: every way a run fails.
//!
//! Pacing, publishing and the dataset reader are `pushsense_shared`'s (`pace`, `ipc`,
//! `dataset`), the same as drive-sim's.
#![deny(missing_docs)]

pub mod can;
pub mod candump;
pub mod csv;
pub mod decode;
pub mod error;
pub mod frame;
pub mod replay;
pub mod report;
pub mod resample;
pub mod robot;
pub mod signal;
pub mod timeline;
