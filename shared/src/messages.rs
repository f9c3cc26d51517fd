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

/// How many motor channels one [`MotorSample`] can carry: two swerve modules, each a drive and
/// a steer motor (the reference robot), in the order module 0 drive, module 0 steer, module 1
/// drive, module 1 steer ([`MotorSample::robot_channel`]).
pub const MAX_MOTOR_CHANNELS: usize = 4;

/// What a motor of a [`MotorChannel`] does (its `role` byte).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum MotorRole {
    /// Turns a wheel (the only role of a single-motor drive).
    Drive = 0,
    /// Rotates a swerve module about its vertical axis.
    Steer = 1,
}

impl MotorRole {
    /// Both roles, in a module's channel order (drive, then steer).
    pub const ALL: [MotorRole; 2] = [MotorRole::Drive, MotorRole::Steer];

    /// Its name, as robot channels (`drive0_…`) and messages spell it.
    pub const fn name(self) -> &'static str {
        match self {
            MotorRole::Drive => "drive",
            MotorRole::Steer => "steer",
        }
    }

    /// The role of a `role` byte; `None` for a value no role has.
    pub const fn from_byte(byte: u8) -> Option<Self> {
        match byte {
            0 => Some(MotorRole::Drive),
            1 => Some(MotorRole::Steer),
            _ => None,
        }
    }
}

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
    /// The motor's drive runs field-oriented control (a PMSM from a battery, reporting Iq,
    /// bus current and bus voltage: ODrive, VESC, drive-sim's `foc` kind); clear for
    /// six-step commutation (drive-sim's reference drive). A model trained on one kind
    /// flags the other `OUT_OF_RANGE` ([`super::DriveKinds`]).
    pub const FIELD_ORIENTED: u32 = 1 << 4;
    /// The bits that make a sample's values untrustworthy ([`DRIVE_FAULT`], [`STALE`]): a
    /// recorded dataset keeps such a sample, flagged, for the trainer to mask.
    pub const UNTRUSTED: u32 = DRIVE_FAULT | STALE;
}

/// The kinds of drive seen on, or accepted for, each [`MotorRole`]: per role a set of
/// [`Self::SIX_STEP`] and [`Self::FIELD_ORIENTED`] bits (a channel's kind is its
/// [`motor_flags::FIELD_ORIENTED`] bit). A weight table records the kinds its training data
/// had; the estimator flags a sample `OUT_OF_RANGE` whose channels bring a kind the model
/// was not trained on for their role ([`Self::accepts`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct DriveKinds {
    /// The kinds of the drive motors.
    pub drive: u8,
    /// The kinds of the steer motors (0 for a single-motor drive).
    pub steer: u8,
}

impl DriveKinds {
    /// A six-step (trapezoidal, commutated) drive.
    pub const SIX_STEP: u8 = 1 << 0;
    /// A field-oriented drive ([`motor_flags::FIELD_ORIENTED`]).
    pub const FIELD_ORIENTED: u8 = 1 << 1;
    /// No kind for any role: nothing seen, or nothing to check.
    pub const NONE: Self = Self { drive: 0, steer: 0 };

    /// The kind bit of `channel`.
    pub const fn kind_of(channel: &MotorChannel) -> u8 {
        if channel.flags & motor_flags::FIELD_ORIENTED != 0 {
            Self::FIELD_ORIENTED
        } else {
            Self::SIX_STEP
        }
    }

    /// The kinds of the valid channels of `sample` (a channel whose role byte names no role
    /// adds nothing).
    pub fn of_sample(sample: &MotorSample) -> Self {
        let mut kinds = Self::NONE;
        for c in sample.valid_channels() {
            kinds.add(c);
        }
        kinds
    }

    /// Adds `channel`'s kind to its role's set.
    pub fn add(&mut self, channel: &MotorChannel) {
        match channel.role() {
            Some(MotorRole::Drive) => self.drive |= Self::kind_of(channel),
            Some(MotorRole::Steer) => self.steer |= Self::kind_of(channel),
            None => {}
        }
    }

    /// Both sets of `self` and `other`.
    pub const fn union(self, other: Self) -> Self {
        Self {
            drive: self.drive | other.drive,
            steer: self.steer | other.steer,
        }
    }

    /// Whether a model trained on `self` accepts drives of the kinds `seen`: for each role
    /// it was trained on, every kind seen is one it was trained on (a role it was not
    /// trained on is not checked).
    pub fn accepts(self, seen: Self) -> bool {
        let role = |trained: u8, seen: u8| trained == 0 || seen & !trained == 0;
        role(self.drive, seen.drive) && role(self.steer, seen.steer)
    }

    /// The kinds of one role as words (`six-step`, `field-oriented`, `six-step+field-oriented`,
    /// `none`).
    pub const fn names(set: u8) -> &'static str {
        match set & (Self::SIX_STEP | Self::FIELD_ORIENTED) {
            0 => "none",
            Self::SIX_STEP => "six-step",
            Self::FIELD_ORIENTED => "field-oriented",
            _ => "six-step+field-oriented",
        }
    }
}

/// What one motor's drive measured at one instant (or over one sample period).
///
/// The default is a drive motor of module 0 with every value 0 and no steer angle (NaN).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "iceoryx2", type_name("pushsense.MotorChannel.v2"))]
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
    /// The module's steer angle from its encoder in radians, robot frame (0 = forward,
    /// counter-clockwise positive, in `(-π, π]`); NaN when the channel has none (a drive
    /// motor, or a steer motor without an encoder).
    pub angle_rad: f32,
    /// [`motor_flags`] bits.
    pub flags: u32,
    /// [`MotorRole`] as a byte ([`Self::role`]).
    pub role: u8,
    /// Index of the swerve module the motor belongs to (0 for a single-motor drive).
    pub module: u8,
    /// Reserved, zero; keeps the layout explicit.
    pub reserved: [u8; 2],
}

impl Default for MotorChannel {
    fn default() -> Self {
        Self {
            dc_current_a: 0.0,
            dc_voltage_v: 0.0,
            speed_rpm: 0.0,
            motor_current_a: 0.0,
            angle_rad: f32::NAN,
            flags: 0,
            role: MotorRole::Drive as u8,
            module: 0,
            reserved: [0; 2],
        }
    }
}

impl MotorChannel {
    /// Whether the drive reports a fault for this motor ([`motor_flags::DRIVE_FAULT`]): its
    /// currents and speed are then not the motor's, and no estimator reads them.
    pub fn drive_fault(&self) -> bool {
        self.flags & motor_flags::DRIVE_FAULT != 0
    }

    /// The motor's role; `None` when the `role` byte names none (a newer or broken sender).
    pub fn role(&self) -> Option<MotorRole> {
        MotorRole::from_byte(self.role)
    }

    /// Whether two channels hold the same bits (unlike `==`, a NaN equals itself).
    pub fn same_bits(&self, other: &Self) -> bool {
        let f = |c: &Self| {
            [
                c.dc_current_a.to_bits(),
                c.dc_voltage_v.to_bits(),
                c.speed_rpm.to_bits(),
                c.motor_current_a.to_bits(),
                c.angle_rad.to_bits(),
                c.flags,
                u32::from_le_bytes([c.role, c.module, c.reserved[0], c.reserved[1]]),
            ]
        };
        f(self) == f(other)
    }
}

/// The robot's inertial measurement at a sample: the platform's acceleration and yaw rate
/// from an IMU fixed to it, in the robot frame (x forward, y left, z up; yaw
/// counter-clockwise). Every value NaN when the robot has none ([`Self::NONE`], the
/// default): a model that reads it then answers `INVALID_INPUT`.
///
/// The wheels cannot give the platform's acceleration while a module is still steering or
/// a tyre slides; an accelerometer can, and a robot model needs it to tell the robot's own
/// mass × acceleration from a push.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "iceoryx2", type_name("pushsense.Imu.v1"))]
#[repr(C)]
pub struct Imu {
    /// Horizontal acceleration along the robot's x axis (specific force, gravity removed),
    /// m/s².
    pub accel_x_m_s2: f32,
    /// Horizontal acceleration along the robot's y axis, m/s².
    pub accel_y_m_s2: f32,
    /// Yaw rate from the gyroscope, rad/s.
    pub yaw_rate_rad_s: f32,
    /// Reserved, zero; keeps the layout explicit.
    pub reserved: u32,
}

impl Imu {
    /// No IMU: every value NaN.
    pub const NONE: Self = Self {
        accel_x_m_s2: f32::NAN,
        accel_y_m_s2: f32::NAN,
        yaw_rate_rad_s: f32::NAN,
        reserved: 0,
    };

    /// Whether this is a reading: its accelerations and yaw rate all finite (a model that reads
    /// the IMU answers anything else `INVALID_INPUT`).
    pub fn is_reading(&self) -> bool {
        self.accel_x_m_s2.is_finite()
            && self.accel_y_m_s2.is_finite()
            && self.yaw_rate_rad_s.is_finite()
    }

    /// Whether two readings hold the same bits (unlike `==`, a NaN equals itself).
    pub fn same_bits(&self, other: &Self) -> bool {
        let f = |i: &Self| {
            [
                i.accel_x_m_s2.to_bits(),
                i.accel_y_m_s2.to_bits(),
                i.yaw_rate_rad_s.to_bits(),
                i.reserved,
            ]
        };
        f(self) == f(other)
    }
}

impl Default for Imu {
    fn default() -> Self {
        Self::NONE
    }
}

/// One reading of the robot's IMU on `pushsense/<robot>/imu`, from whatever reads the IMU
/// (`pushsense-ros2 --imu-in` from a ROS `sensor_msgs/Imu` topic) to the bridge, which puts
/// the latest one into the robot's samples (`pushsense-bridge can --robot … --imu`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "iceoryx2", type_name("pushsense.ImuReading.v1"))]
#[repr(C)]
pub struct ImuReading {
    /// Sequence number, +1 per reading.
    pub seq: u64,
    /// CLOCK_MONOTONIC time of the reading (when it reached this machine's pushsense), ns.
    pub timestamp_ns: u64,
    /// The reading, robot frame.
    pub imu: Imu,
}

/// One reading of a force sensor on the robot (a load cell or force/torque sensor at its
/// handle, the ground truth while one robot of a fleet carries one) on
/// `pushsense/<robot>/force_sensor`, from `pushsense-ros2 --force-sensor-in` (a ROS
/// `geometry_msgs/WrenchStamped`) to the bridge, which publishes it as the truth of the
/// robot's samples (`pushsense-bridge can --robot … --force-sensor`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "iceoryx2", type_name("pushsense.ForceReading.v1"))]
#[repr(C)]
pub struct ForceReading {
    /// Sequence number, +1 per reading.
    pub seq: u64,
    /// CLOCK_MONOTONIC time of the reading (when it reached this machine's pushsense), ns.
    pub timestamp_ns: u64,
    /// The push on the robot along its x axis (forward), N.
    pub force_x_n: f32,
    /// Along its y axis (left), N.
    pub force_y_n: f32,
    /// Its yaw torque about the robot's origin, N·m (NaN when the sensor does not give it).
    pub torque_z_nm: f32,
    /// Reserved, zero; keeps the layout explicit.
    pub reserved: u32,
}

/// One sample of the drive, published at the sample rate (1 kHz by default) on
/// `pushsense/<drive>/samples`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "iceoryx2", type_name("pushsense.MotorSample.v3"))]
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
    /// Per-motor measurements; entry 0 is the (first) drive motor. A robot's channels are in
    /// module order, drive before steer ([`Self::robot_channel`]).
    pub channels: [MotorChannel; MAX_MOTOR_CHANNELS],
    /// The robot's IMU at the same time ([`Imu::NONE`] without one, and for a single motor).
    pub imu: Imu,
}

/// Where the channel of `module`'s motor of `role` sits in [`MotorSample::channels`].
pub const fn robot_channel_index(module: usize, role: MotorRole) -> usize {
    2 * module + role as usize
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
            imu: Imu::NONE,
        }
    }

    /// A sample of a robot: `channels` in [`robot_channel_index`] order (at most
    /// [`MAX_MOTOR_CHANNELS`]; the rest stay default).
    pub fn robot(seq: u64, timestamp_ns: u64, channels: &[MotorChannel]) -> Self {
        let mut all = [MotorChannel::default(); MAX_MOTOR_CHANNELS];
        let n = channels.len().min(MAX_MOTOR_CHANNELS);
        all[..n].copy_from_slice(&channels[..n]);
        Self {
            seq,
            timestamp_ns,
            channel_count: n as u32,
            reserved: 0,
            channels: all,
            imu: Imu::NONE,
        }
    }

    /// This sample with the robot's IMU reading.
    pub fn with_imu(self, imu: Imu) -> Self {
        Self { imu, ..self }
    }

    /// A sample of a two-module robot whose channels `channel(module, role)` makes, in
    /// [`robot_channel_index`] order; the role and module are set here, and a drive
    /// motor's `angle_rad` is NaN (it has no steer angle).
    pub fn two_modules(
        seq: u64,
        timestamp_ns: u64,
        channel: impl Fn(u8, MotorRole) -> MotorChannel,
    ) -> Self {
        let make = |module: u8, role: MotorRole| MotorChannel {
            role: role as u8,
            module,
            angle_rad: if role == MotorRole::Steer {
                channel(module, role).angle_rad
            } else {
                f32::NAN
            },
            ..channel(module, role)
        };
        Self::robot(
            seq,
            timestamp_ns,
            &[
                make(0, MotorRole::Drive),
                make(0, MotorRole::Steer),
                make(1, MotorRole::Drive),
                make(1, MotorRole::Steer),
            ],
        )
    }

    /// The drive motor's channel (entry 0).
    pub fn drive(&self) -> &MotorChannel {
        &self.channels[0]
    }

    /// The valid channels (`channel_count` of them, at most [`MAX_MOTOR_CHANNELS`]).
    pub fn valid_channels(&self) -> &[MotorChannel] {
        &self.channels[..(self.channel_count as usize).min(MAX_MOTOR_CHANNELS)]
    }

    /// Whether a drive reports a fault on any valid channel ([`MotorChannel::drive_fault`]).
    pub fn drive_fault(&self) -> bool {
        self.valid_channels().iter().any(MotorChannel::drive_fault)
    }

    /// The channel of `module`'s motor of `role`, when the sample has it and it says so.
    pub fn robot_channel(&self, module: usize, role: MotorRole) -> Option<&MotorChannel> {
        self.valid_channels()
            .get(robot_channel_index(module, role))
            .filter(|c| c.role() == Some(role) && usize::from(c.module) == module)
    }
}

/// What really happened at a sample, published by the simulator (or a replay with a force
/// sensor) on `pushsense/<drive>/truth`, with the sequence number of the matching sample.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "iceoryx2", type_name("pushsense.GroundTruth.v2"))]
#[repr(C)]
pub struct GroundTruth {
    /// Sequence number of the [`MotorSample`] this truth belongs to.
    pub seq: u64,
    /// CLOCK_MONOTONIC time of that sample in nanoseconds.
    pub timestamp_ns: u64,
    /// External (push) force in newtons: along the wheel's direction of travel for a single
    /// motor, the magnitude of the push vector for a robot.
    pub external_force_n: f32,
    /// Total load torque on the shaft in newton-metres (push + friction + noise); for a robot,
    /// the sum over its drive motors.
    pub load_torque_nm: f32,
    /// The random noise torque part of the load in newton-metres.
    pub noise_torque_nm: f32,
    /// The training label in newtons (external force, plus noise torque / radius when the
    /// scenario labels noise).
    pub label_n: f32,
    /// The robot's push, motion and pose (NaN for a single motor).
    pub platform: PlatformTruth,
}

/// What really happened to a robot's platform at one sample, in the robot frame (x forward,
/// y left, z up; yaw counter-clockwise) except the pose, which is in the world frame of the
/// run's start. Velocity, pose and torque refer to the robot origin (the point commands and
/// odometry refer to), not the centre of mass. A single motor has no platform: every value
/// is NaN ([`Self::NONE`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "iceoryx2", type_name("pushsense.PlatformTruth.v1"))]
#[repr(C)]
pub struct PlatformTruth {
    /// Push force along the robot's x axis (forward), N.
    pub force_x_n: f32,
    /// Push force along the robot's y axis (left), N.
    pub force_y_n: f32,
    /// Yaw torque of the pushes about the robot origin, N·m (counter-clockwise positive).
    pub torque_z_nm: f32,
    /// Platform velocity along the robot's x axis, m/s.
    pub vel_x_m_s: f32,
    /// Platform velocity along the robot's y axis, m/s.
    pub vel_y_m_s: f32,
    /// Yaw rate, rad/s.
    pub yaw_rate_rad_s: f32,
    /// Position of the robot origin, world x, m.
    pub pose_x_m: f32,
    /// Position of the robot origin, world y, m.
    pub pose_y_m: f32,
    /// Heading, rad (unwrapped: it keeps counting past ±π).
    pub yaw_rad: f32,
    /// How much of the floor's grip the tyres used: the largest, over the modules and the
    /// sample's control ticks, of |tyre force| / (μ · normal load); 1 means a tyre slid, when
    /// the motors' currents no longer show the push.
    pub traction_used: f32,
}

impl PlatformTruth {
    /// No platform (a single motor): every value NaN.
    pub const NONE: Self = Self {
        force_x_n: f32::NAN,
        force_y_n: f32::NAN,
        torque_z_nm: f32::NAN,
        vel_x_m_s: f32::NAN,
        vel_y_m_s: f32::NAN,
        yaw_rate_rad_s: f32::NAN,
        pose_x_m: f32::NAN,
        pose_y_m: f32::NAN,
        yaw_rad: f32::NAN,
        traction_used: f32::NAN,
    };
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
    /// The message carrying a single motor's `truth` for sample `seq` taken at
    /// `timestamp_ns` (no platform).
    pub fn new(seq: u64, timestamp_ns: u64, truth: Truth) -> Self {
        Self::with_platform(seq, timestamp_ns, truth, PlatformTruth::NONE)
    }

    /// The message carrying a robot's `truth` and `platform` for sample `seq`.
    pub fn with_platform(
        seq: u64,
        timestamp_ns: u64,
        truth: Truth,
        platform: PlatformTruth,
    ) -> Self {
        Self {
            seq,
            timestamp_ns,
            external_force_n: truth.external_force_n,
            load_torque_nm: truth.load_torque_nm,
            noise_torque_nm: truth.noise_torque_nm,
            label_n: truth.label_n,
            platform,
        }
    }

    /// The values without sequence number, time and platform.
    pub fn truth(&self) -> Truth {
        Truth {
            external_force_n: self.external_force_n,
            load_torque_nm: self.load_torque_nm,
            noise_torque_nm: self.noise_torque_nm,
            label_n: self.label_n,
        }
    }
}

/// A platform velocity command in the robot frame, published by a controller (or a teleop)
/// on `pushsense/<robot>/cmd_vel` and obeyed by the robot's drives. A command is valid for a
/// bounded time: a robot that hears nothing newer for [`CMD_VEL_TIMEOUT_NS`] ramps to a stop.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "iceoryx2", type_name("pushsense.VelocityCommand.v1"))]
#[repr(C)]
pub struct VelocityCommand {
    /// Sequence number, +1 per command.
    pub seq: u64,
    /// CLOCK_MONOTONIC time the command was made, ns.
    pub timestamp_ns: u64,
    /// Velocity along the robot's x axis (forward), m/s.
    pub vel_x_m_s: f32,
    /// Velocity along the robot's y axis (left), m/s.
    pub vel_y_m_s: f32,
    /// Yaw rate, rad/s (counter-clockwise positive).
    pub yaw_rate_rad_s: f32,
    /// Reserved, zero; keeps the layout explicit.
    pub reserved: u32,
}

/// How long a [`VelocityCommand`] stays in force without a newer one, ns (200 ms: a
/// controller publishing at 50 Hz or faster may miss nine in a row).
pub const CMD_VEL_TIMEOUT_NS: u64 = 200_000_000;

impl VelocityCommand {
    /// Whether every component is finite (a command that is not is ignored).
    pub fn is_finite(&self) -> bool {
        self.vel_x_m_s.is_finite() && self.vel_y_m_s.is_finite() && self.yaw_rate_rad_s.is_finite()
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
    /// An input of this sample, or of one of the [`OUT_OF_RANGE_HOLD_SAMPLES`] before it, lay
    /// outside the range the model was trained on (the weight table's per-input bounds): the
    /// estimate is computed as usual but is an extrapolation — do not act on it. The hold
    /// covers the recurrent state's memory of the foreign input.
    pub const OUT_OF_RANGE: u32 = 1 << 6;
    /// Samples after the last out-of-range input that are still flagged [`OUT_OF_RANGE`]
    /// (200 ms at 1 kHz: the LSTM's state settles within it).
    pub const OUT_OF_RANGE_HOLD_SAMPLES: u16 = 200;
    /// The flags under which an estimate must not move a robot: no valid number, no fresh
    /// data, or an input outside the trained range.
    pub const UNTRUSTED: u32 = INVALID_INPUT | STALE | OUT_OF_RANGE | WARMING_UP;
}

/// The estimated push, published by the runtime on `pushsense/<drive>/force` for every sample
/// it answers (and as a stale heartbeat when samples stop).
///
/// A single-motor model gives a signed force along the motor's travel: `force_n` only, the
/// vector fields NaN. A robot model gives the push in the robot frame (x forward, y left,
/// z up; torque about the robot origin): `force_x_n`, `force_y_n`, their magnitude in
/// `force_n` and direction in `direction_rad`; `torque_z_nm` is NaN unless the model estimates
/// it. Everything is NaN under `INVALID_INPUT` or `STALE`; see
/// [`estimate_flags::UNTRUSTED`] for when not to act on a number.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[cfg_attr(feature = "iceoryx2", type_name("pushsense.ForceEstimate.v2"))]
#[repr(C)]
pub struct ForceEstimate {
    /// Sequence number of the answered [`MotorSample`].
    pub sample_seq: u64,
    /// Timestamp of the answered sample (CLOCK_MONOTONIC ns).
    pub sample_timestamp_ns: u64,
    /// When the estimate was made (CLOCK_MONOTONIC ns).
    pub estimate_timestamp_ns: u64,
    /// The force in newtons: signed along the motor for a single-motor model, the magnitude
    /// (≥ 0) of the push vector for a robot model.
    pub force_n: f32,
    /// The push's x component in the robot frame, N (NaN for a single-motor model).
    pub force_x_n: f32,
    /// The push's y component in the robot frame, N (NaN for a single-motor model).
    pub force_y_n: f32,
    /// The push's direction in the robot frame, `atan2(force_y_n, force_x_n)` in [−π, π]
    /// (NaN for a single-motor model). Meaningless for a push near 0 N.
    pub direction_rad: f32,
    /// The push's torque about the robot origin, N·m (NaN unless the model estimates it).
    pub torque_z_nm: f32,
    /// [`estimate_flags`] bits.
    pub flags: u32,
    /// Identifies the weight table that produced the estimate (its checksum).
    pub model_id: u32,
    /// Reserved, zero; keeps the layout explicit.
    pub reserved: u32,
}

/// One estimator's answer to one sample, before the session adds sequence and time: the
/// fields of [`ForceEstimate`] an estimator fills.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Push {
    /// [`ForceEstimate::force_n`].
    pub force_n: f32,
    /// [`ForceEstimate::force_x_n`].
    pub force_x_n: f32,
    /// [`ForceEstimate::force_y_n`].
    pub force_y_n: f32,
    /// [`ForceEstimate::torque_z_nm`].
    pub torque_z_nm: f32,
    /// [`estimate_flags`] bits.
    pub flags: u32,
}

impl Push {
    /// No number (every field NaN) with `flags`.
    pub const fn none(flags: u32) -> Self {
        Push {
            force_n: f32::NAN,
            force_x_n: f32::NAN,
            force_y_n: f32::NAN,
            torque_z_nm: f32::NAN,
            flags,
        }
    }

    /// A single motor's signed force.
    pub const fn along(force_n: f32, flags: u32) -> Self {
        Push {
            force_n,
            ..Push::none(flags)
        }
    }

    /// A push vector in the robot frame (magnitude computed here), torque NaN when unknown.
    pub fn vector(force_x_n: f32, force_y_n: f32, torque_z_nm: f32, flags: u32) -> Self {
        Push {
            force_n: hypot(force_x_n, force_y_n),
            force_x_n,
            force_y_n,
            torque_z_nm,
            flags,
        }
    }

    /// The direction `atan2(y, x)` in radians (micromath's, within 0.005 rad, the same bits on
    /// every target), NaN for a single motor's force.
    pub fn direction_rad(&self) -> f32 {
        micromath::F32Ext::atan2(self.force_y_n, self.force_x_n)
    }

    /// The message for the sample `(seq, timestamp)` answered at `now_ns`.
    pub fn message(
        &self,
        seq: u64,
        timestamp_ns: u64,
        now_ns: u64,
        model_id: u32,
    ) -> ForceEstimate {
        let vector = self.force_x_n.is_finite() && self.force_y_n.is_finite();
        ForceEstimate {
            sample_seq: seq,
            sample_timestamp_ns: timestamp_ns,
            estimate_timestamp_ns: now_ns,
            force_n: self.force_n,
            force_x_n: self.force_x_n,
            force_y_n: self.force_y_n,
            direction_rad: if vector {
                self.direction_rad()
            } else {
                f32::NAN
            },
            torque_z_nm: self.torque_z_nm,
            flags: self.flags,
            model_id,
            reserved: 0,
        }
    }
}

/// `√(x² + y²)` with the same bits on every target: micromath's estimate refined by three
/// Newton steps in f64 (IEEE arithmetic only, so no platform `sqrt` is involved), then
/// rounded to f32. 0 stays 0, ∞ and NaN pass through.
pub fn hypot(x: f32, y: f32) -> f32 {
    let s = x as f64 * x as f64 + y as f64 * y as f64;
    if s == 0.0 || !s.is_finite() {
        return s as f32;
    }
    let mut r = micromath::F32Ext::sqrt(s as f32) as f64;
    for _ in 0..3 {
        r = 0.5 * (r + s / r);
    }
    r as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_two_module_sample_has_each_channel_in_its_place() {
        let s = MotorSample::two_modules(3, 4, |module, role| MotorChannel {
            speed_rpm: f32::from(module) * 10.0 + role as u8 as f32,
            angle_rad: 0.5,
            ..MotorChannel::default()
        });
        assert_eq!((s.seq, s.timestamp_ns, s.channel_count), (3, 4, 4));
        for module in 0..2u8 {
            for role in MotorRole::ALL {
                let c = s.robot_channel(module.into(), role).unwrap();
                assert_eq!(c.speed_rpm, f32::from(module) * 10.0 + role as u8 as f32);
                assert_eq!(c.angle_rad.is_nan(), role == MotorRole::Drive);
            }
        }
    }

    #[test]
    fn messages_have_fixed_padding_free_sizes() {
        assert_eq!(core::mem::size_of::<MotorChannel>(), 28);
        assert_eq!(core::mem::size_of::<Imu>(), 16);
        assert_eq!(core::mem::size_of::<MotorSample>(), 24 + 4 * 28 + 16);
        assert_eq!(core::mem::size_of::<PlatformTruth>(), 40);
        assert_eq!(core::mem::size_of::<GroundTruth>(), 32 + 40);
        assert_eq!(core::mem::size_of::<ForceEstimate>(), 56);
        assert_eq!(core::mem::size_of::<VelocityCommand>(), 32);
    }

    #[test]
    fn push_vectors_carry_magnitude_and_direction() {
        let e = Push::vector(30.0, -40.0, f32::NAN, 0).message(5, 6, 7, 8);
        assert_eq!(e.force_n, 50.0);
        // micromath's atan2 is within 0.005 rad (0.3°): far inside R2's 10°.
        assert!((e.direction_rad - (-40f32).atan2(30.0)).abs() < 5e-3);
        assert!(e.torque_z_nm.is_nan());
        let single = Push::along(-12.5, 0).message(5, 6, 7, 8);
        assert_eq!(single.force_n, -12.5);
        assert!(single.force_x_n.is_nan() && single.direction_rad.is_nan());
        for (x, y) in [(3.0f32, 4.0f32), (1e-3, 2e-3), (150.0, 80.0), (-7.0, 0.0)] {
            let exact = (x as f64).hypot(y as f64);
            assert!(
                ((hypot(x, y) as f64 - exact) / exact).abs() < 1e-6,
                "{x} {y}"
            );
        }
        assert_eq!(hypot(0.0, 0.0), 0.0);
        assert!(hypot(f32::NAN, 1.0).is_nan());
        assert_eq!(hypot(f32::INFINITY, 1.0), f32::INFINITY);
    }

    #[test]
    fn single_fills_the_drive_channel_only() {
        let ch = MotorChannel {
            dc_current_a: 1.5,
            dc_voltage_v: 12.0,
            speed_rpm: 350.0,
            motor_current_a: f32::NAN,
            flags: motor_flags::SIMULATED,
            ..MotorChannel::default()
        };
        let s = MotorSample::single(7, 99, ch);
        assert_eq!(s.channel_count, 1);
        assert_eq!(s.drive().dc_voltage_v, 12.0);
        assert_eq!(s.valid_channels().len(), 1);
        assert!(s.channels[1].same_bits(&MotorChannel::default()));
        assert_eq!(
            s.robot_channel(0, MotorRole::Drive).map(|c| c.speed_rpm),
            Some(350.0)
        );
        assert!(s.robot_channel(0, MotorRole::Steer).is_none());
    }

    #[test]
    fn robot_channels_are_found_by_module_and_role() {
        let channel = |module: u8, role: MotorRole| MotorChannel {
            speed_rpm: f32::from(module) * 10.0 + role as u8 as f32,
            role: role as u8,
            module,
            ..MotorChannel::default()
        };
        let chans = [
            channel(0, MotorRole::Drive),
            channel(0, MotorRole::Steer),
            channel(1, MotorRole::Drive),
            channel(1, MotorRole::Steer),
        ];
        let s = MotorSample::robot(1, 2, &chans);
        assert_eq!(s.channel_count, 4);
        assert_eq!(
            s.robot_channel(1, MotorRole::Steer).unwrap().speed_rpm,
            11.0
        );
        assert_eq!(
            s.robot_channel(1, MotorRole::Drive).unwrap().speed_rpm,
            10.0
        );
        // A channel in the wrong slot (or with an unknown role) is not taken for another.
        let mut swapped = s;
        swapped.channels.swap(0, 1);
        assert!(swapped.robot_channel(0, MotorRole::Drive).is_none());
        swapped.channels[0].role = 7;
        assert_eq!(swapped.channels[0].role(), None);
        assert!(s.robot_channel(2, MotorRole::Drive).is_none());
    }

    #[test]
    fn single_motor_truth_has_no_platform() {
        let t = GroundTruth::new(3, 4, Truth::force(50.0));
        assert!(t.platform.force_x_n.is_nan() && t.platform.yaw_rad.is_nan());
        assert_eq!(t.truth().external_force_n, 50.0);
    }
}
