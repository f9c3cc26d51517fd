//! The IPC messages. All are `#[repr(C)]`, `Copy` and fixed-size; every message carries a
//! sequence number and a CLOCK_MONOTONIC timestamp in nanoseconds, and every estimate carries
//! the sequence number and timestamp of the sample it answers, so latency and loss can be
//! measured by any consumer.
//!
//! Layout changes bump the version in the iceoryx2 type name (`pushsense.MotorSample.v1`):
//! iceoryx2 refuses to connect ports whose type names differ, so an old process can never
//! misread a new message.

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;

/// How many motor channels one [`MotorSample`] can carry: the drive motor and, later, a swerve
/// module's steering motor.
pub const MAX_MOTOR_CHANNELS: usize = 2;

/// Status bits of one [`MotorChannel`].
pub mod motor_flags {
    /// The drive reported a fault for this motor; its values must not be trusted.
    pub const DRIVE_FAULT: u32 = 1 << 0;
    /// At least one signal was not refreshed within its staleness bound; the bridge sends such
    /// a signal as NaN (never a held value), and the runtime answers `INVALID_INPUT`.
    pub const STALE: u32 = 1 << 1;
    /// The sample was replayed from a recording, not measured live.
    pub const REPLAYED: u32 = 1 << 2;
    /// The sample comes from the drive simulator.
    pub const SIMULATED: u32 = 1 << 3;
}

/// What one motor's drive measured at one instant (or over one sample period).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "iceoryx2", type_name("pushsense.MotorChannel.v1"))]
#[repr(C)]
pub struct MotorChannel {
    /// DC-link (total inverter input) current in amperes.
    pub dc_current_a: f32,
    /// DC-link voltage in volts.
    pub dc_voltage_v: f32,
    /// Mechanical rotor speed in revolutions per minute.
    pub speed_rpm: f32,
    /// Torque-producing motor current in amperes (phase current magnitude, or Iq on a FOC
    /// drive); NaN when the drive does not report it.
    pub motor_current_a: f32,
    /// [`motor_flags`] bits.
    pub flags: u32,
}

/// One sample of the drive, published at the sample rate (1 kHz by default) on
/// `pushsense/<drive>/samples`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "iceoryx2", type_name("pushsense.MotorSample.v1"))]
#[repr(C)]
pub struct MotorSample {
    /// Sequence number, +1 per sample; starts over at 0 when the publisher restarts.
    pub seq: u64,
    /// CLOCK_MONOTONIC time of the measurement in nanoseconds.
    pub timestamp_ns: u64,
    /// How many entries of `channels` are valid (1 for a drive motor alone).
    pub channel_count: u32,
    /// Reserved, zero; keeps the layout explicit.
    pub reserved: u32,
    /// Per-motor measurements; entry 0 is the drive motor.
    pub channels: [MotorChannel; MAX_MOTOR_CHANNELS],
}

impl MotorSample {
    /// A sample of a single drive motor.
    pub fn single(seq: u64, timestamp_ns: u64, channel: MotorChannel) -> Self {
        let mut channels = [MotorChannel::default(); MAX_MOTOR_CHANNELS];
        channels[0] = channel;
        Self {
            seq,
            timestamp_ns,
            channel_count: 1,
            reserved: 0,
            channels,
        }
    }

    /// The drive motor's channel (entry 0).
    pub fn drive(&self) -> &MotorChannel {
        &self.channels[0]
    }
}

/// What really happened at a sample, published by the simulator (or a replay with a force
/// sensor) on `pushsense/<drive>/truth`, with the sequence number of the matching sample.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "iceoryx2", type_name("pushsense.GroundTruth.v1"))]
#[repr(C)]
pub struct GroundTruth {
    /// Sequence number of the [`MotorSample`] this truth belongs to.
    pub seq: u64,
    /// CLOCK_MONOTONIC time of that sample in nanoseconds.
    pub timestamp_ns: u64,
    /// External (push) force in newtons along the wheel's direction of travel.
    pub external_force_n: f32,
    /// Total load torque on the shaft in newton-metres (push + friction + noise).
    pub load_torque_nm: f32,
    /// The random noise torque part of the load in newton-metres.
    pub noise_torque_nm: f32,
    /// The training label in newtons (external force, plus noise torque / radius when the
    /// scenario labels noise).
    pub label_n: f32,
}

/// What really happened at one sample, without the sample's sequence number and time: the
/// values of a [`GroundTruth`] (a simulator's sample, a dataset row, a force sensor's reading).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Truth {
    /// External (push) force in newtons along the wheel's direction of travel.
    pub external_force_n: f32,
    /// Total load torque on the shaft in newton-metres (NaN when not known).
    pub load_torque_nm: f32,
    /// The random noise torque part of the load in newton-metres (NaN when not known).
    pub noise_torque_nm: f32,
    /// The training label in newtons.
    pub label_n: f32,
}

impl Truth {
    /// A force sensor's truth: force and label, torques unknown (NaN).
    pub fn force(force_n: f32) -> Self {
        Self {
            external_force_n: force_n,
            load_torque_nm: f32::NAN,
            noise_torque_nm: f32::NAN,
            label_n: force_n,
        }
    }
}

impl GroundTruth {
    /// The message carrying `truth` for sample `seq` taken at `timestamp_ns`.
    pub fn new(seq: u64, timestamp_ns: u64, truth: Truth) -> Self {
        Self {
            seq,
            timestamp_ns,
            external_force_n: truth.external_force_n,
            load_torque_nm: truth.load_torque_nm,
            noise_torque_nm: truth.noise_torque_nm,
            label_n: truth.label_n,
        }
    }

    /// The values without sequence number and time.
    pub fn truth(&self) -> Truth {
        Truth {
            external_force_n: self.external_force_n,
            load_torque_nm: self.load_torque_nm,
            noise_torque_nm: self.noise_torque_nm,
            label_n: self.label_n,
        }
    }
}

/// Status bits of a [`ForceEstimate`].
pub mod estimate_flags {
    /// The input sample was not finite or out of range: `force_n` is NaN and the estimator
    /// state was left as it was before the sample.
    pub const INVALID_INPUT: u32 = 1 << 0;
    /// Samples were lost before this one (a sequence gap).
    pub const SEQUENCE_GAP: u32 = 1 << 1;
    /// The publisher restarted (sequence numbers started over); the state was reset.
    pub const PUBLISHER_RESTART: u32 = 1 << 2;
    /// The estimator has not yet seen enough samples since a reset to be trusted.
    pub const WARMING_UP: u32 = 1 << 3;
    /// No sample arrived within the deadline: this is a heartbeat, not an estimate.
    pub const STALE: u32 = 1 << 4;
    /// Window mode: this estimate closes a window and is that window's force.
    pub const WINDOW_END: u32 = 1 << 5;
}

/// The estimated push force, published by the runtime on `pushsense/<drive>/force` for every
/// sample it answers (and as a stale heartbeat when samples stop).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "iceoryx2", type_name("pushsense.ForceEstimate.v1"))]
#[repr(C)]
pub struct ForceEstimate {
    /// Sequence number of the answered [`MotorSample`].
    pub sample_seq: u64,
    /// Timestamp of the answered sample (CLOCK_MONOTONIC ns).
    pub sample_timestamp_ns: u64,
    /// When the estimate was made (CLOCK_MONOTONIC ns).
    pub estimate_timestamp_ns: u64,
    /// Estimated external force in newtons (NaN when `INVALID_INPUT` or `STALE`).
    pub force_n: f32,
    /// [`estimate_flags`] bits.
    pub flags: u32,
    /// Identifies the weight table that produced the estimate (its checksum).
    pub model_id: u32,
    /// Reserved, zero; keeps the layout explicit.
    pub reserved: u32,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_have_fixed_padding_free_sizes() {
        assert_eq!(core::mem::size_of::<MotorChannel>(), 20);
        assert_eq!(core::mem::size_of::<MotorSample>(), 24 + 2 * 20);
        assert_eq!(core::mem::size_of::<GroundTruth>(), 32);
        assert_eq!(core::mem::size_of::<ForceEstimate>(), 40);
    }

    #[test]
    fn single_fills_the_drive_channel_only() {
        let ch = MotorChannel {
            dc_current_a: 1.5,
            dc_voltage_v: 12.0,
            speed_rpm: 350.0,
            motor_current_a: f32::NAN,
            flags: motor_flags::SIMULATED,
        };
        let s = MotorSample::single(7, 99, ch);
        assert_eq!(s.channel_count, 1);
        assert_eq!(s.drive().dc_voltage_v, 12.0);
        assert_eq!(s.channels[1], MotorChannel::default());
    }
}
