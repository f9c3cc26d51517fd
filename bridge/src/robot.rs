//! A swerve robot on one CAN bus: every module's drive and steer motor, each an ODrive axis
//! or a VESC with its own node, decoded by the same [`Protocol`] as a single drive, each
//! resampled by its own [`Resampler`] (the same zero-order hold and staleness rules), and
//! assembled into one robot sample per tick in drive-sim's layout
//! ([`pushsense_shared::robot_channel_index`]: per module the drive, then the steer motor).
//!
//! A steer motor's encoder position becomes the module's steer angle:
//! `angle = 2π · (position − zero_rev) / gear_ratio`, wrapped to (−π, π] (0 = forward,
//! counter-clockwise, as the robot models were trained). A motor that is silent at a tick while
//! another one is heard publishes a channel of NaN flagged `STALE` (the runtime answers
//! `INVALID_INPUT`); when every motor is silent there is no sample. The robot's IMU is not on
//! the bus: its readings come beside it ([`RobotBus::with_imu`], held like a signal; the bridge
//! takes them from `pushsense/<robot>/imu`); without them samples carry [`Imu::NONE`], which
//! the runtime's default answers with its robot model that does not read one. A force
//! sensor's readings, held the same way ([`RobotBus::with_force_sensor`], from
//! `…/force_sensor`), are the samples' truth while a robot carries one.
//!
//! The robot is described by a TOML file ([`RobotConfig`], `bridge/config/robot.toml`).

use core::fmt;
use std::path::{Path, PathBuf};
use std::time::Duration;

use pushsense_shared::clock::monotonic_ns;
use pushsense_shared::ipc::{self, StreamSubscriber};
use pushsense_shared::robot::wrap_angle;
use pushsense_shared::service::Stream;
use pushsense_shared::{
    DriveId, ForceReading, Imu, ImuReading, MAX_MOTOR_CHANNELS, MotorChannel, MotorRole,
    PlatformTruth, Truth, motor_flags,
};
use serde::Deserialize;

use crate::can::{Bus, Drive, Published};
use crate::decode::{Decoded, Protocol, ProtocolError};
use crate::error::BridgeError;
use crate::frame::Frame;
use crate::replay::Output;
use crate::resample::Resampler;
use crate::signal::{Negate, Signal, SignalSet};

/// Most swerve modules a robot sample carries (two motors each).
pub const MAX_MODULES: usize = MAX_MOTOR_CHANNELS / 2;

/// A robot's drives, from its TOML file: `[[module]]` tables in the robot model's module
/// order, each with a `drive` and a `steer` motor.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    /// The swerve modules, in order.
    #[serde(default)]
    pub module: Vec<ModuleConfig>,
}

/// One swerve module.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModuleConfig {
    /// The motor that turns the wheel.
    pub drive: MotorConfig,
    /// The motor that turns the module about its vertical axis.
    pub steer: MotorConfig,
}

/// The drive protocol of a motor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ProtocolName {
    /// ODrive CANSimple.
    Odrive,
    /// VESC status messages.
    Vesc,
}

/// One motor of a module.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorConfig {
    /// `odrive` or `vesc`.
    pub protocol: ProtocolName,
    /// ODrive axis `can_node_id` (0–63) or VESC `controller_id` (0–255).
    pub node: u32,
    /// VESC: motor pole pairs (mechanical rpm = ERPM / pole pairs; position from the
    /// tachometer).
    pub pole_pairs: Option<f32>,
    /// Signals to negate (`dc-current`, `speed`, …) to match the model's convention.
    #[serde(default)]
    pub negate: Vec<String>,
    /// The signals the motor sends (default all four, and `position` for a steer motor);
    /// others are NaN and never make a sample stale.
    pub signals: Option<Vec<String>>,
    /// Steer: motor revolutions per module revolution (the steering gear; negative when a
    /// positive motor turn steers clockwise).
    pub gear_ratio: Option<f64>,
    /// Steer: the motor position, rev, at which the module points forward.
    pub zero_rev: Option<f64>,
    /// How the drive commutates: `foc` (default; ODrive always) or `six-step` (a VESC in its
    /// BLDC mode). A model trained on the other kind flags its estimates `OUT_OF_RANGE`.
    #[serde(default)]
    pub kind: MotorKind,
}

/// A motor drive's commutation, as its samples are flagged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MotorKind {
    /// Field-oriented control (flagged `FIELD_ORIENTED`).
    #[default]
    Foc,
    /// Six-step (trapezoidal) commutation.
    SixStep,
}

/// Why a robot file is refused; each names the file, and the module and motor at fault.
#[derive(Debug)]
pub enum RobotConfigError {
    /// The file cannot be read.
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Not TOML of the expected shape (the parser's message names the line and key).
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// No module, or more than a robot sample carries.
    Modules {
        /// The file.
        path: PathBuf,
        /// How many it has.
        found: usize,
    },
    /// One motor's settings are wrong.
    Motor {
        /// The file.
        path: PathBuf,
        /// `module[i].drive` or `module[i].steer`.
        motor: String,
        /// What is wrong.
        why: String,
    },
}

impl fmt::Display for RobotConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RobotConfigError::Io { path, source } => {
                write!(f, "robot file {}: {source}", path.display())
            }
            RobotConfigError::Parse { path, message } => {
                write!(f, "robot file {}: {message}", path.display())
            }
            RobotConfigError::Modules { path, found } => write!(
                f,
                "robot file {}: {found} [[module]] tables; a robot has 1 to {MAX_MODULES}",
                path.display()
            ),
            RobotConfigError::Motor { path, motor, why } => {
                write!(f, "robot file {}: {motor}: {why}", path.display())
            }
        }
    }
}

impl core::error::Error for RobotConfigError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            RobotConfigError::Io { source, .. } => Some(source),
            _ => None,
        }
    }
}

/// The module angle of a steer motor's encoder.
#[derive(Debug, Clone, Copy, PartialEq)]
struct SteerGear {
    gear_ratio: f64,
    zero_rev: f64,
}

impl SteerGear {
    fn angle_rad(self, position_rev: f32) -> f32 {
        let turns = (f64::from(position_rev) - self.zero_rev) / self.gear_ratio;
        wrap_angle(core::f64::consts::TAU * turns) as f32
    }
}

/// Where a motor sits on the robot: its module, its role and, for a steer motor, its gear.
#[derive(Debug, Clone, Copy, PartialEq)]
struct MotorPlace {
    module: u8,
    role: MotorRole,
    steer: Option<SteerGear>,
}

/// One motor on the bus, checked.
#[derive(Debug, Clone, PartialEq)]
struct BusMotor {
    place: MotorPlace,
    protocol: Protocol,
    /// The motor's own flags (`FIELD_ORIENTED` or none).
    kind_flags: u32,
    negate: Negate,
    provided: SignalSet,
}

/// A checked robot file: what [`RobotBus::new`] builds on.
#[derive(Debug, Clone, PartialEq)]
pub struct Robot {
    motors: Vec<BusMotor>,
}

fn signal_names(names: &[String]) -> Result<Vec<Signal>, String> {
    names
        .iter()
        .map(|n| {
            n.parse::<Signal>()
                .map_err(|_| format!("unknown signal '{n}' ({})", Signal::NAMES.join(", ")))
        })
        .collect()
}

impl MotorConfig {
    fn check(&self, module: usize, role: MotorRole) -> Result<BusMotor, String> {
        let protocol = match (self.protocol, self.pole_pairs) {
            (ProtocolName::Odrive, None) => Protocol::ODrive { node: self.node },
            (ProtocolName::Odrive, Some(_)) => {
                return Err("pole_pairs is for a VESC (an ODrive reports rev/s)".into());
            }
            (ProtocolName::Vesc, Some(pole_pairs)) => Protocol::Vesc {
                node: self.node,
                pole_pairs,
            },
            (ProtocolName::Vesc, None) => {
                return Err("a VESC needs pole_pairs (it reports electrical rpm)".into());
            }
        }
        .validate()
        .map_err(|e: ProtocolError| e.to_string())?;
        let kind_flags = match (self.kind, self.protocol) {
            (MotorKind::Foc, _) => motor_flags::FIELD_ORIENTED,
            (MotorKind::SixStep, ProtocolName::Vesc) => 0,
            (MotorKind::SixStep, ProtocolName::Odrive) => {
                return Err(
                    "an ODrive commutates field-oriented: kind six-step is for a VESC \
                            in BLDC mode"
                        .into(),
                );
            }
        };
        let steer = match (role, self.gear_ratio, self.zero_rev) {
            (MotorRole::Steer, Some(gear_ratio), zero_rev) => {
                if !(gear_ratio.is_finite() && gear_ratio != 0.0) {
                    return Err(format!("gear_ratio {gear_ratio} must be a non-zero number"));
                }
                let zero_rev = zero_rev.unwrap_or(0.0);
                if !zero_rev.is_finite() {
                    return Err(format!("zero_rev {zero_rev} must be a number"));
                }
                Some(SteerGear {
                    gear_ratio,
                    zero_rev,
                })
            }
            (MotorRole::Steer, None, _) => {
                return Err(
                    "a steer motor needs gear_ratio (motor revolutions per module revolution)"
                        .into(),
                );
            }
            (MotorRole::Drive, None, None) => None,
            (MotorRole::Drive, ..) => {
                return Err("gear_ratio and zero_rev are for a steer motor".into());
            }
        };
        let defaults: &[Signal] = match role {
            MotorRole::Drive => &Signal::CHANNEL,
            MotorRole::Steer => &Signal::MOTOR,
        };
        let signals = match &self.signals {
            Some(names) => signal_names(names)?,
            None => defaults.to_vec(),
        };
        if let Some(s) = signals.iter().find(|s| !defaults.contains(s)) {
            return Err(format!(
                "a {} motor does not send '{}'",
                role.name(),
                Signal::NAMES[s.index()]
            ));
        }
        if role == MotorRole::Steer && !signals.contains(&Signal::Position) {
            return Err("a steer motor must send its position (the module angle)".into());
        }
        Ok(BusMotor {
            place: MotorPlace {
                module: module as u8,
                role,
                steer,
            },
            protocol,
            kind_flags,
            negate: Negate(SignalSet::of(&signal_names(&self.negate)?)),
            provided: SignalSet::of(&signals),
        })
    }
}

impl Robot {
    /// Reads and checks the robot file at `path`.
    pub fn load(path: &Path) -> Result<Self, RobotConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| RobotConfigError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parses and checks the text of a robot file (`path` names it in errors).
    pub fn parse(text: &str, path: &Path) -> Result<Self, RobotConfigError> {
        let config: RobotConfig = toml::from_str(text).map_err(|e| RobotConfigError::Parse {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        Self::check(&config, path)
    }

    /// Checks `config` (read from `path`, named in errors): 1 to [`MAX_MODULES`] modules,
    /// each motor's protocol settings, steer gears, and no node used twice.
    pub fn check(config: &RobotConfig, path: &Path) -> Result<Self, RobotConfigError> {
        let n = config.module.len();
        if n == 0 || n > MAX_MODULES {
            return Err(RobotConfigError::Modules {
                path: path.to_owned(),
                found: n,
            });
        }
        let mut motors: Vec<BusMotor> = Vec::with_capacity(2 * n);
        for (m, module) in config.module.iter().enumerate() {
            for (role, motor) in MotorRole::ALL
                .into_iter()
                .zip([&module.drive, &module.steer])
            {
                let fail = |why: String| RobotConfigError::Motor {
                    path: path.to_owned(),
                    motor: format!("module[{m}].{}", role.name()),
                    why,
                };
                let checked = motor.check(m, role).map_err(fail)?;
                if let Some(other) = motors
                    .iter()
                    .find(|o| same_node(o.protocol, checked.protocol))
                {
                    return Err(fail(format!(
                        "node {} is module[{}].{}'s already",
                        motor.node,
                        other.place.module,
                        other.place.role.name()
                    )));
                }
                motors.push(checked);
            }
        }
        Ok(Self { motors })
    }

    /// How many modules.
    pub fn modules(&self) -> usize {
        self.motors.len() / 2
    }
}

/// Whether two motors would answer the same frames.
fn same_node(a: Protocol, b: Protocol) -> bool {
    match (a, b) {
        (Protocol::ODrive { node: x }, Protocol::ODrive { node: y }) => x == y,
        (Protocol::Vesc { node: x, .. }, Protocol::Vesc { node: y, .. }) => x == y,
        _ => false,
    }
}

/// The latest reading of a sensor beside the bus (the robot's IMU, a force sensor), held like
/// a motor signal: one older than the bound, or none yet, is unknown.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Held<T> {
    latest: Option<(T, u64)>,
    stale_after_ns: u64,
}

impl<T: Copy> Held<T> {
    /// Readings go stale after `stale_after_ns`.
    pub fn new(stale_after_ns: u64) -> Self {
        Self {
            latest: None,
            stale_after_ns,
        }
    }

    /// Holds `value`, read at `at_ns`.
    pub fn update(&mut self, value: T, at_ns: u64) {
        self.latest = Some((value, at_ns));
    }

    /// Whether a reading ever came.
    pub fn heard(&self) -> bool {
        self.latest.is_some()
    }

    /// The reading in force at `t_ns`, if any.
    pub fn at(&self, t_ns: u64) -> Option<T> {
        self.latest
            .filter(|&(_, at)| t_ns.saturating_sub(at) <= self.stale_after_ns)
            .map(|(value, _)| value)
    }

    /// The same, forgotten.
    fn cleared(self) -> Self {
        Self::new(self.stale_after_ns)
    }
}

/// A force sensor's push: the truth of a robot's sample (its magnitude as the motor truth's
/// force, the platform's velocity, pose and traction unknown).
fn truth_of(r: &ForceReading) -> (Truth, PlatformTruth) {
    let force = pushsense_shared::hypot(r.force_x_n, r.force_y_n);
    (
        Truth::force(force),
        PlatformTruth {
            force_x_n: r.force_x_n,
            force_y_n: r.force_y_n,
            torque_z_nm: r.torque_z_nm,
            ..PlatformTruth::NONE
        },
    )
}

/// The robot's motors with their held signals (and the readings of the sensors beside the
/// bus, when it takes them): frames in, one robot sample (and its truth) per tick out.
#[derive(Debug, Clone)]
pub struct RobotBus {
    motors: Vec<(MotorPlace, Drive)>,
    imu: Option<Held<Imu>>,
    force_sensor: Option<Held<ForceReading>>,
    samples_without_imu: u64,
    samples_without_truth: u64,
}

impl RobotBus {
    /// The bus of `robot`: each motor's signals go stale after `stale_after_ns`, its fault
    /// state after `fault_stale_after_ns`; every channel carries its kind's flag
    /// (`FIELD_ORIENTED` for `foc`) and `base_flags` besides.
    pub fn new(
        robot: &Robot,
        stale_after_ns: u64,
        fault_stale_after_ns: u64,
        base_flags: u32,
    ) -> Self {
        let motors = robot
            .motors
            .iter()
            .map(|m| {
                let resampler =
                    Resampler::new(m.provided, stale_after_ns, base_flags | m.kind_flags)
                        .with_fault_stale_after(fault_stale_after_ns);
                let drive = Drive {
                    protocol: m.protocol,
                    negate: m.negate,
                    resampler,
                };
                (m.place, drive)
            })
            .collect();
        Self {
            motors,
            imu: None,
            force_sensor: None,
            samples_without_imu: 0,
            samples_without_truth: 0,
        }
    }

    /// The same with the robot's IMU readings ([`Self::update_imu`]) held for
    /// `stale_after_ns` and put into its samples.
    pub fn with_imu(mut self, stale_after_ns: u64) -> Self {
        self.imu = Some(Held::new(stale_after_ns));
        self
    }

    /// The same with a force sensor's readings ([`Self::update_force_sensor`]) held for
    /// `stale_after_ns` and published as the samples' truth.
    pub fn with_force_sensor(mut self, stale_after_ns: u64) -> Self {
        self.force_sensor = Some(Held::new(stale_after_ns));
        self
    }

    /// Holds the IMU reading `imu`, read at `at_ns` (ignored without [`Self::with_imu`]).
    pub fn update_imu(&mut self, imu: Imu, at_ns: u64) {
        if let Some(hold) = &mut self.imu {
            hold.update(imu, at_ns);
        }
    }

    /// Holds the force sensor's `reading`, read at `at_ns` (ignored without
    /// [`Self::with_force_sensor`]).
    pub fn update_force_sensor(&mut self, reading: ForceReading, at_ns: u64) {
        if let Some(hold) = &mut self.force_sensor {
            hold.update(reading, at_ns);
        }
    }

    /// Whether every sensor beside the bus the bus takes has been heard.
    pub fn sensors_heard(&self) -> bool {
        self.imu.is_none_or(|h| h.heard()) && self.force_sensor.is_none_or(|h| h.heard())
    }

    /// The IMU reading of a sample at `t_ns` ([`Imu::NONE`] without an IMU or when stale),
    /// counted in [`Self::samples_without_imu`] when the bus takes readings and has none.
    pub fn imu_at(&mut self, t_ns: u64) -> Imu {
        let Some(hold) = self.imu else {
            return Imu::NONE;
        };
        let imu = hold.at(t_ns).unwrap_or(Imu::NONE);
        self.samples_without_imu += u64::from(!imu.is_reading());
        imu
    }

    /// The truth of a sample at `t_ns` from the force sensor (none without one or when
    /// stale: counted in [`Self::samples_without_truth`] when the bus takes readings).
    pub fn truth_at(&mut self, t_ns: u64) -> Option<(Truth, PlatformTruth)> {
        let hold = self.force_sensor?;
        let truth = hold.at(t_ns).map(|r| truth_of(&r));
        self.samples_without_truth += u64::from(truth.is_none());
        truth
    }

    /// Samples that should have carried an IMU reading and had none; `None` without an IMU.
    pub fn samples_without_imu(&self) -> Option<u64> {
        self.imu.map(|_| self.samples_without_imu)
    }

    /// Samples published without a truth for want of a fresh force reading; `None` without a
    /// force sensor.
    pub fn samples_without_truth(&self) -> Option<u64> {
        self.force_sensor.map(|_| self.samples_without_truth)
    }

    /// How many motors (two per module).
    pub fn motors(&self) -> usize {
        self.motors.len()
    }

    /// Applies `frame`, received at `at_ns`, to the motor whose node sent it. Returns how
    /// the frame decoded for that motor, [`Decoded::UnknownId`] when it is none of them.
    pub fn receive(&mut self, frame: &Frame, at_ns: u64) -> Decoded {
        self.motors
            .iter_mut()
            .map(|(_, drive)| drive.receive(frame, at_ns))
            .find(|d| *d != Decoded::UnknownId)
            .unwrap_or(Decoded::UnknownId)
    }

    /// The robot's channels at `t_ns` into `out` (its first [`Self::motors`] entries), or
    /// `false` when every motor is silent (no sample).
    pub fn sample(&self, t_ns: u64, out: &mut [MotorChannel; MAX_MOTOR_CHANNELS]) -> bool {
        let mut heard = false;
        for ((place, drive), slot) in self.motors.iter().zip(out.iter_mut()) {
            let resampler = &drive.resampler;
            let mut channel = match resampler.sample(t_ns) {
                Some(s) => {
                    heard = true;
                    let mut c = s.channel;
                    if let (Some(gear), Some(position)) = (place.steer, s.position_rev) {
                        c.angle_rad = gear.angle_rad(position);
                    }
                    c
                }
                None => MotorChannel {
                    dc_current_a: f32::NAN,
                    dc_voltage_v: f32::NAN,
                    speed_rpm: f32::NAN,
                    motor_current_a: f32::NAN,
                    flags: resampler.base_flags() | motor_flags::STALE,
                    ..MotorChannel::default()
                },
            };
            channel.role = place.role as u8;
            channel.module = place.module;
            *slot = channel;
        }
        heard
    }

    /// Forgets every held value.
    pub fn reset(&mut self) {
        for (_, drive) in &mut self.motors {
            drive.resampler.reset();
        }
        self.imu = self.imu.map(Held::cleared);
        self.force_sensor = self.force_sensor.map(Held::cleared);
    }
}

impl Bus for RobotBus {
    fn receive(&mut self, frame: &Frame, at_ns: u64) -> Decoded {
        RobotBus::receive(self, frame, at_ns)
    }

    fn publish(
        &mut self,
        index: u64,
        t_ns: u64,
        out: &mut Output,
    ) -> Result<Option<Published>, BridgeError> {
        let mut channels = [MotorChannel::default(); MAX_MOTOR_CHANNELS];
        if !self.sample(t_ns, &mut channels) {
            return Ok(None);
        }
        let channels = &channels[..self.motors()];
        let imu = self.imu_at(t_ns);
        let truth = self.truth_at(t_ns);
        out.publisher.publish_robot(index, channels, imu, truth)?;
        Ok(Some(Published {
            flags: channels.iter().fold(0, |f, c| f | c.flags),
            truth: truth.is_some() && out.publisher.has_truth(),
        }))
    }

    fn samples_without_imu(&self) -> Option<u64> {
        RobotBus::samples_without_imu(self)
    }

    fn samples_without_truth(&self) -> Option<u64> {
        RobotBus::samples_without_truth(self)
    }
}

/// A robot's bus fed the readings of the sensors beside it that it takes: its IMU's from
/// `pushsense/<robot>/imu`, a force sensor's from `…/force_sensor` (each held from its
/// timestamp, or from when it was taken if that is later).
pub struct RobotWithSensors {
    bus: RobotBus,
    imu: Option<StreamSubscriber<ImuReading>>,
    force_sensor: Option<StreamSubscriber<ForceReading>>,
}

impl RobotWithSensors {
    /// `bus` with the readings of robot `drive`'s IMU (held `imu_stale_ns` when given) and
    /// force sensor (`force_sensor_stale_ns`), subscribed on `out`'s node.
    pub fn new(
        bus: RobotBus,
        out: &Output,
        drive: &DriveId,
        imu_stale_ns: Option<u64>,
        force_sensor_stale_ns: Option<u64>,
    ) -> Result<Self, BridgeError> {
        let mut with = Self {
            bus,
            imu: None,
            force_sensor: None,
        };
        if let Some(stale_ns) = imu_stale_ns {
            with.bus = with.bus.with_imu(stale_ns);
            with.imu = Some(StreamSubscriber::create(&out.node, drive, Stream::Imu)?);
        }
        if let Some(stale_ns) = force_sensor_stale_ns {
            with.bus = with.bus.with_force_sensor(stale_ns);
            with.force_sensor = Some(StreamSubscriber::create(
                &out.node,
                drive,
                Stream::ForceSensor,
            )?);
        }
        Ok(with)
    }

    fn drain(&mut self) -> Result<(), BridgeError> {
        if let Some(s) = &self.imu {
            while let Some(r) = s.receive()? {
                self.bus
                    .update_imu(r.imu, r.timestamp_ns.min(monotonic_ns()));
            }
        }
        if let Some(s) = &self.force_sensor {
            while let Some(r) = s.receive()? {
                self.bus
                    .update_force_sensor(r, r.timestamp_ns.min(monotonic_ns()));
            }
        }
        Ok(())
    }

    /// Waits for each sensor's first reading (the runtime's robot default chooses its model
    /// by the first sample; a recording's first run needs its truth); at once without a
    /// sensor; `false` when a signal came first.
    pub fn wait_for_first_readings(&mut self, out: &Output) -> Result<bool, BridgeError> {
        if self.bus.sensors_heard() {
            return Ok(true);
        }
        tracing::info!("waiting for the first reading of each sensor beside the bus");
        loop {
            self.drain()?;
            if self.bus.sensors_heard() {
                return Ok(true);
            }
            if !ipc::linger(&out.node, Duration::from_millis(10)) {
                return Ok(false);
            }
        }
    }
}

impl Bus for RobotWithSensors {
    fn receive(&mut self, frame: &Frame, at_ns: u64) -> Decoded {
        self.bus.receive(frame, at_ns)
    }

    fn publish(
        &mut self,
        index: u64,
        t_ns: u64,
        out: &mut Output,
    ) -> Result<Option<Published>, BridgeError> {
        self.drain()?;
        Bus::publish(&mut self.bus, index, t_ns, out)
    }

    fn samples_without_imu(&self) -> Option<u64> {
        self.bus.samples_without_imu()
    }

    fn samples_without_truth(&self) -> Option<u64> {
        self.bus.samples_without_truth()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::decode::odrive;

    const MS: u64 = 1_000_000;

    fn config(text: &str) -> Result<Robot, RobotConfigError> {
        Robot::parse(text, Path::new("robot.toml"))
    }

    const TWO_ODRIVE_MODULES: &str = r#"
        [[module]]
        drive = { protocol = "odrive", node = 0 }
        steer = { protocol = "odrive", node = 1, gear_ratio = 10.0, zero_rev = 2.0 }
        [[module]]
        drive = { protocol = "odrive", node = 2, negate = ["speed", "motor-current"] }
        steer = { protocol = "vesc", node = 3, pole_pairs = 7, gear_ratio = -20.0, kind = "six-step" }
    "#;

    fn odrive(node: u32, cmd: u32, a: f32, b: f32) -> Frame {
        let mut d = [0u8; 8];
        d[..4].copy_from_slice(&a.to_le_bytes());
        d[4..].copy_from_slice(&b.to_le_bytes());
        Frame::data(node << 5 | cmd, false, &d).unwrap()
    }

    fn vesc_status_5(node: u32, tachometer: i32, volts_x10: i16) -> Frame {
        let mut d = [0u8; 8];
        d[..4].copy_from_slice(&tachometer.to_be_bytes());
        d[4..6].copy_from_slice(&volts_x10.to_be_bytes());
        Frame::data(27 << 8 | node, true, &d).unwrap()
    }

    #[test]
    fn a_robot_file_is_checked_motor_by_motor() {
        let robot = config(TWO_ODRIVE_MODULES).unwrap();
        assert_eq!(robot.modules(), 2);
        let err = |text: &str| config(text).unwrap_err().to_string();
        let module = |drive: &str, steer: &str| {
            format!("[[module]]\ndrive = {{ {drive} }}\nsteer = {{ {steer} }}\n")
        };
        let odrive_steer = r#"protocol = "odrive", node = 1, gear_ratio = 10.0"#;
        assert_eq!(
            err(&module(
                r#"protocol = "odrive", node = 0"#,
                r#"protocol = "odrive", node = 1"#
            )),
            "robot file robot.toml: module[0].steer: a steer motor needs gear_ratio (motor \
             revolutions per module revolution)"
        );
        assert_eq!(
            err(&module(r#"protocol = "vesc", node = 0"#, odrive_steer)),
            "robot file robot.toml: module[0].drive: a VESC needs pole_pairs (it reports \
             electrical rpm)"
        );
        assert_eq!(
            err(&module(r#"protocol = "odrive", node = 1"#, odrive_steer)),
            "robot file robot.toml: module[0].steer: node 1 is module[0].drive's already"
        );
        assert_eq!(
            err(&module(r#"protocol = "odrive", node = 64"#, odrive_steer)),
            "robot file robot.toml: module[0].drive: node id 64 does not fit the protocol \
             (0..=63)"
        );
        assert_eq!(
            err(&module(
                r#"protocol = "odrive", node = 0, gear_ratio = 2.0"#,
                odrive_steer
            )),
            "robot file robot.toml: module[0].drive: gear_ratio and zero_rev are for a steer \
             motor"
        );
        assert!(
            err(&module(
                r#"protocol = "odrive", node = 0, negate = ["sped"]"#,
                odrive_steer
            ))
            .ends_with(
                "module[0].drive: unknown signal 'sped' (dc-current, dc-voltage, speed, \
                        motor-current, force, position)"
            )
        );
        assert_eq!(
            err(&module(
                r#"protocol = "odrive", node = 0"#,
                r#"protocol = "odrive", node = 1, gear_ratio = 10.0, signals = ["speed"]"#
            )),
            "robot file robot.toml: module[0].steer: a steer motor must send its position (the \
             module angle)"
        );
        assert_eq!(
            err(&module(
                r#"protocol = "odrive", node = 0, signals = ["position"]"#,
                odrive_steer
            )),
            "robot file robot.toml: module[0].drive: a drive motor does not send 'position'"
        );
        assert_eq!(
            err(""),
            "robot file robot.toml: 0 [[module]] tables; a robot has 1 to 2"
        );
        assert_eq!(
            err(&module(r#"protocol = "odrive", node = 0"#, odrive_steer).repeat(3)),
            "robot file robot.toml: 3 [[module]] tables; a robot has 1 to 2"
        );
        assert_eq!(
            err(&module(
                r#"protocol = "odrive", node = 0, kind = "six-step""#,
                odrive_steer
            )),
            "robot file robot.toml: module[0].drive: an ODrive commutates field-oriented: kind \
             six-step is for a VESC in BLDC mode"
        );
        let unknown = err(&module(
            r#"protocol = "odrive", node = 0, nod = 3"#,
            odrive_steer,
        ));
        assert!(
            unknown.starts_with("robot file robot.toml: TOML parse error at line 2")
                && unknown.contains("unknown field `nod`"),
            "{unknown}"
        );
    }

    #[test]
    fn frames_of_four_nodes_make_one_robot_sample_with_steer_angles() {
        let robot = config(TWO_ODRIVE_MODULES).unwrap();
        let mut bus = RobotBus::new(&robot, 5 * MS, 300 * MS, motor_flags::REPLAYED);
        let mut out = [MotorChannel::default(); MAX_MOTOR_CHANNELS];
        assert!(!bus.sample(0, &mut out), "nothing heard yet: no sample");
        for node in 0..3 {
            let k = node as f32;
            for frame in [
                odrive(node, odrive::BUS_VOLTAGE_CURRENT, 24.0 + k, 1.0 + k),
                odrive(node, odrive::IQ, 0.0, 2.0 + k),
                odrive(node, odrive::ENCODER_ESTIMATES, 2.0 + 2.5 * k, 0.5 + k),
            ] {
                assert!(matches!(bus.receive(&frame, MS), Decoded::Signals(_)));
            }
        }
        // The VESC steer: 7 pole pairs, 42 steps per revolution; −5 revolutions of a −20:1
        // gear is a quarter turn counter-clockwise.
        assert!(matches!(
            bus.receive(&vesc_status_5(3, -5 * 42, 240), MS),
            Decoded::Signals(_)
        ));
        let other_node = odrive(9, odrive::IQ, 0.0, 1.0);
        assert_eq!(bus.receive(&other_node, MS), Decoded::UnknownId);
        assert!(bus.sample(2 * MS, &mut out));
        let [d0, s0, d1, s1] = out;
        assert_eq!(
            (d0.module, d0.role, s0.module, s0.role, d1.module, s1.role),
            (0, 0, 0, 1, 1, 1)
        );
        assert_eq!(
            (
                d0.dc_voltage_v,
                d0.dc_current_a,
                d0.motor_current_a,
                d0.speed_rpm
            ),
            (24.0, 1.0, 2.0, 30.0)
        );
        assert!(
            d0.angle_rad.is_nan() && d1.angle_rad.is_nan(),
            "drives have no angle"
        );
        // Module 0: (4.5 − 2) / 10 = a quarter turn.
        assert!((s0.angle_rad - core::f32::consts::FRAC_PI_2).abs() < 1e-6);
        // Module 1's drive is negated as configured.
        assert_eq!((d1.speed_rpm, d1.motor_current_a), (-150.0, -4.0));
        assert!((s1.angle_rad - core::f32::consts::FRAC_PI_2).abs() < 1e-6);
        assert_eq!(s1.dc_voltage_v, 24.0);
        // The VESC sent only its voltage and position: the rest stale, flagged.
        assert!(s1.speed_rpm.is_nan());
        assert_ne!(s1.flags & motor_flags::STALE, 0);
        assert_eq!(
            d0.flags,
            motor_flags::REPLAYED | motor_flags::FIELD_ORIENTED,
            "a fully heard motor is not stale; an ODrive is field-oriented"
        );
        assert_eq!(
            s1.flags & motor_flags::FIELD_ORIENTED,
            0,
            "the VESC steer in BLDC mode"
        );
        // Module 0's steer turns past half a turn, (8 − 2) / 10 = 0.6: the angle wraps.
        bus.receive(&odrive(1, odrive::ENCODER_ESTIMATES, 8.0, 0.0), 3 * MS);
        bus.sample(3 * MS, &mut out);
        assert!((out[1].angle_rad - (-0.8 * core::f32::consts::PI)).abs() < 1e-5);
    }

    #[test]
    fn imu_readings_are_held_until_stale_and_counted_when_missing() {
        let robot = config(TWO_ODRIVE_MODULES).unwrap();
        let mut plain = RobotBus::new(&robot, 5 * MS, 300 * MS, 0);
        plain.update_imu(reading(1.0), 0);
        assert!(!plain.imu_at(0).is_reading() && plain.samples_without_imu().is_none());
        let mut bus = RobotBus::new(&robot, 5 * MS, 300 * MS, 0).with_imu(3 * MS);
        assert!(!bus.sensors_heard() && !bus.imu_at(0).is_reading());
        bus.update_imu(reading(0.5), MS);
        assert!(bus.sensors_heard());
        assert_eq!(bus.imu_at(4 * MS), reading(0.5), "held 3 ms");
        assert!(!bus.imu_at(4 * MS + 1).is_reading(), "stale after");
        bus.update_imu(reading(0.7), 5 * MS);
        assert_eq!(bus.imu_at(5 * MS), reading(0.7));
        assert_eq!(bus.samples_without_imu(), Some(2));
        bus.reset();
        assert!(!bus.sensors_heard());
    }

    #[test]
    fn a_force_sensors_readings_are_the_truth_until_stale() {
        let robot = config(TWO_ODRIVE_MODULES).unwrap();
        let mut plain = RobotBus::new(&robot, 5 * MS, 300 * MS, 0);
        assert_eq!(plain.truth_at(0), None);
        assert_eq!(plain.samples_without_truth(), None);
        let mut bus = RobotBus::new(&robot, 5 * MS, 300 * MS, 0)
            .with_imu(3 * MS)
            .with_force_sensor(2 * MS);
        bus.update_imu(reading(0.5), 0);
        assert!(!bus.sensors_heard(), "the force sensor not yet");
        let push = ForceReading {
            seq: 0,
            timestamp_ns: 0,
            force_x_n: 30.0,
            force_y_n: -40.0,
            torque_z_nm: 2.5,
            reserved: 0,
        };
        bus.update_force_sensor(push, MS);
        assert!(bus.sensors_heard());
        let (truth, platform) = bus.truth_at(3 * MS).unwrap();
        assert_eq!((truth.external_force_n, truth.label_n), (50.0, 50.0));
        assert!(truth.load_torque_nm.is_nan(), "not measured, not invented");
        assert_eq!(
            (platform.force_x_n, platform.force_y_n, platform.torque_z_nm),
            (30.0, -40.0, 2.5)
        );
        assert!(platform.vel_x_m_s.is_nan() && platform.traction_used.is_nan());
        assert_eq!(bus.truth_at(3 * MS + 1), None, "stale after 2 ms");
        assert_eq!(bus.samples_without_truth(), Some(1));
    }

    fn reading(accel_x_m_s2: f32) -> Imu {
        Imu {
            accel_x_m_s2,
            accel_y_m_s2: -0.25,
            yaw_rate_rad_s: 0.125,
            reserved: 0,
        }
    }

    #[test]
    fn a_silent_motor_is_a_stale_channel_and_a_silent_bus_no_sample() {
        let robot = config(TWO_ODRIVE_MODULES).unwrap();
        let mut bus = RobotBus::new(&robot, 5 * MS, 300 * MS, 0);
        let mut out = [MotorChannel::default(); MAX_MOTOR_CHANNELS];
        bus.receive(&odrive(2, odrive::IQ, 0.0, 3.0), MS);
        assert!(bus.sample(MS, &mut out));
        assert_eq!(out[2].motor_current_a, -3.0);
        for silent in [0, 1, 3] {
            let c = out[silent];
            assert!(c.dc_current_a.is_nan() && c.speed_rpm.is_nan() && c.angle_rad.is_nan());
            assert_eq!(
                c.flags,
                motor_flags::STALE
                    | if silent == 3 {
                        0
                    } else {
                        motor_flags::FIELD_ORIENTED
                    },
                "motor {silent}"
            );
            assert_eq!(c.module as usize, silent / 2);
        }
        assert!(!bus.sample(7 * MS, &mut out), "all silent past the bound");
        bus.receive(&odrive(2, odrive::IQ, 0.0, 3.0), 7 * MS);
        bus.reset();
        assert!(!bus.sample(7 * MS, &mut out), "reset forgets");
    }
}
