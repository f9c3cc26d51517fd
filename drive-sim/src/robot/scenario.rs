//! Robot scenario files: a scenario with a `[robot]` table. Numbers under `[robot]` that are
//! drawn per run (mass, centre of mass, floor, noise), under `[motion]` and under `[[push]]`
//! may be fixed or ranges `{ min, max }`; the robot's geometry and its drives are fixed. See
//! the crate README for the schema.
//!
//! # Drawing a run
//! Run `k` uses the stream [`rng::run_seed`]`(seed, k)`, one uniform per number whether
//! fixed or a range, in this order: `robot.mass_kg`, `com_x_m`, `com_y_m`,
//! `friction_coefficient`, `caster_rolling_resistance`, `wheel_rolling_resistance`,
//! `noise_std_nm`, `noise_bandwidth_hz`; `motion.speed_m_s`, `heading_deg`,
//! `yaw_rate_rad_s`; each `motion.change`'s `t_s`, `speed_m_s`, `heading_deg`,
//! `yaw_rate_rad_s`, `ramp_s`; each push's `start_s`, `duration_s`, `peak_n`, `rise_s`,
//! `angle_deg`, `point_x_m`, `point_y_m`, `torque_z_nm` and its occurrence; each person's
//! `start_s`, `duration_s`, `speed_m_s`, `ramp_s`, `angle_deg`, `turn_rate_rad_s`,
//! `max_force_n`, `stiffness_n_per_m`, `damping_n_s_per_m`, `point_x_m`, `point_y_m`; then per motor
//! (channel order) its resistance, flux and inertia scales (uniform in `1 ± motor_tolerance`)
//! and its initial electrical angle; last, only if the file sets it, `robot.state_of_charge`
//! (the FOC drives' battery). The simulation's noise continues on the same stream. The IMU
//! has streams of its own (`run_seed` of the run's seed and an IMU constant), so adding it
//! changed no other draw: its `robot.imu_noise_m_s2`, `imu_gyro_noise_rad_s`, `imu_bias_m_s2`
//! (the bound), then the bias along x and y (each uniform in `±` the bound); the simulation's
//! IMU noise on another.

use std::path::{Path, PathBuf};

use pushsense_shared::robot::{
    ImuDraw, MotorDraw, Person, PlatformVelocity, RobotRunParameters, VectorPush, VelocityStep,
};
use serde::{Deserialize, Serialize};

use crate::params::DriveParams;
use crate::rng::{self, DatasetRng};
use crate::robot::params::{Point, RobotParams, default_drive_motor, default_steer_motor};
use crate::robot::sim::{RobotRunConfig, RobotSimulation};
use crate::scenario::{
    Check, FamilyKeys, MAX_DURATION_S, MAX_PUSH_N, MAX_STEP_S, Scenario, ScenarioError, Value,
};
use crate::sim::{Fidelity, Sampling, SimError, check_periods};

/// Largest accepted platform speed, m/s (the drive motors' no-load speed is about 5 m/s).
pub const MAX_SPEED_M_S: f64 = 4.0;
/// Largest accepted yaw rate, rad/s.
pub const MAX_YAW_RATE_RAD_S: f64 = 3.0;
/// Default discarded settling time of a robot run, s (the tyres and the platform settle).
pub const DEFAULT_ROBOT_SETTLE_S: f64 = 0.2;

/// [`imu_stream`]'s stream for the run's IMU draws.
const IMU_DRAW: u64 = 0x494d_5544;
/// [`imu_stream`]'s stream for the simulated IMU's noise.
pub(crate) const IMU_NOISE: u64 = 0x494d_554e;

/// The random stream `stream` of the IMU of the run seeded `run_seed`, apart from the run's
/// own stream (so the IMU changes no other draw).
pub(crate) fn imu_stream(run_seed: u64, stream: u64) -> DatasetRng {
    DatasetRng::new(rng::run_seed(run_seed, stream))
}

fn fixed(x: f64) -> Value {
    Value::Fixed(x)
}

/// `[robot]`: per-run draws, the fixed robot, `[[robot.module]]`, `[[robot.caster]]` and
/// `[robot.drive]` / `[robot.steer]` overrides of the motor drives.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotSection {
    /// Platform mass, kg.
    pub mass_kg: Value,
    /// Centre of mass, robot x, m.
    pub com_x_m: Value,
    /// Centre of mass, robot y, m.
    pub com_y_m: Value,
    /// Tyre–floor friction coefficient.
    pub friction_coefficient: Value,
    /// Caster rolling resistance coefficient.
    pub caster_rolling_resistance: Value,
    /// Drive wheel rolling resistance coefficient.
    pub wheel_rolling_resistance: Value,
    /// Drive motor noise torque standard deviation, N·m.
    pub noise_std_nm: Value,
    /// Noise bandwidth, Hz.
    pub noise_bandwidth_hz: Value,
    /// Per-motor tolerance of resistance, flux and inertia: each drawn uniformly in
    /// `nominal · (1 ± motor_tolerance)`.
    pub motor_tolerance: f64,
    /// The FOC drives' battery state of charge (`[0, 1]`; unset: each drive's
    /// `foc.state_of_charge`).
    pub state_of_charge: Option<Value>,
    /// The IMU accelerometer's noise per sample and axis (standard deviation), m/s².
    pub imu_noise_m_s2: Value,
    /// The IMU gyroscope's noise per sample (standard deviation), rad/s.
    pub imu_gyro_noise_rad_s: Value,
    /// Bound of the accelerometer's bias per axis (each drawn uniformly in `±` it), m/s².
    pub imu_bias_m_s2: Value,
    /// Yaw radius of gyration, m.
    pub yaw_radius_of_gyration_m: f64,
    /// Tyre stiffness, N/m.
    pub tyre_stiffness_n_per_m: f64,
    /// Tyre damping, N·s/m.
    pub tyre_damping_n_s_per_m: f64,
    /// Caster trail of the swerve modules, m.
    pub trail_m: f64,
    /// Steer-bearing Coulomb friction, N·m.
    pub steer_friction_nm: f64,
    /// Steer-bearing stiction, N·m.
    pub steer_stiction_nm: f64,
    /// Stribeck speed of the steer bearing, rad/s.
    pub steer_stribeck_rad_s: f64,
    /// Friction smoothing speed of the steer bearing, rad/s.
    pub steer_friction_smoothing_rad_s: f64,
    /// Steer angle loop gain, 1/s.
    pub steer_angle_gain_per_s: f64,
    /// Steer rate limit, rad/s.
    pub steer_max_rate_rad_s: f64,
    /// Acceleration limit of the followed velocity command, m/s².
    pub max_accel_m_s2: f64,
    /// Yaw acceleration limit of the followed velocity command, rad/s².
    pub max_yaw_accel_rad_s2: f64,
    /// Swerve modules (steer axes).
    pub module: Vec<Point>,
    /// Casters.
    pub caster: Vec<Point>,
    /// Overrides of the drive motors' drive (keys of `[drive]`).
    pub drive: toml::Table,
    /// Overrides of the steer motors' drive.
    pub steer: toml::Table,
}

impl Default for RobotSection {
    fn default() -> Self {
        let p = RobotParams::default();
        Self {
            mass_kg: fixed(80.0),
            com_x_m: fixed(0.0),
            com_y_m: fixed(0.0),
            friction_coefficient: fixed(0.8),
            caster_rolling_resistance: fixed(0.02),
            wheel_rolling_resistance: fixed(0.01),
            noise_std_nm: fixed(0.02),
            noise_bandwidth_hz: fixed(100.0),
            motor_tolerance: 0.0,
            state_of_charge: None,
            // A MEMS IMU of the BMI088 class at 1 kHz (its noise densities over a 500 Hz
            // band); a bias of up to 0.1 m/s² is a 0.6° tilt's share of gravity.
            imu_noise_m_s2: fixed(0.04),
            imu_gyro_noise_rad_s: fixed(0.005),
            imu_bias_m_s2: fixed(0.1),
            yaw_radius_of_gyration_m: p.yaw_radius_of_gyration_m,
            tyre_stiffness_n_per_m: p.tyre_stiffness_n_per_m,
            tyre_damping_n_s_per_m: p.tyre_damping_n_s_per_m,
            trail_m: p.trail_m,
            steer_friction_nm: p.steer_friction_nm,
            steer_stiction_nm: p.steer_stiction_nm,
            steer_stribeck_rad_s: p.steer_stribeck_rad_s,
            steer_friction_smoothing_rad_s: p.steer_friction_smoothing_rad_s,
            steer_angle_gain_per_s: p.steer_angle_gain_per_s,
            steer_max_rate_rad_s: p.steer_max_rate_rad_s,
            max_accel_m_s2: p.max_accel_m_s2,
            max_yaw_accel_rad_s2: p.max_yaw_accel_rad_s2,
            module: p.modules,
            caster: p.casters,
            drive: toml::Table::new(),
            steer: toml::Table::new(),
        }
    }
}

/// `[motion]`: the initial velocity command and its changes, as speed, heading of travel
/// in the robot frame (0 = forward, 90 = left) and yaw rate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MotionSection {
    /// Initial speed of the robot origin, m/s.
    pub speed_m_s: Value,
    /// Initial direction of travel, degrees.
    pub heading_deg: Value,
    /// Initial yaw rate, rad/s.
    pub yaw_rate_rad_s: Value,
    /// Command changes.
    pub change: Vec<ChangeSection>,
}

impl Default for MotionSection {
    fn default() -> Self {
        Self {
            speed_m_s: fixed(0.0),
            heading_deg: fixed(0.0),
            yaw_rate_rad_s: fixed(0.0),
            change: Vec::new(),
        }
    }
}

/// One `[[motion.change]]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChangeSection {
    /// When, s.
    pub t_s: Value,
    /// New speed, m/s.
    pub speed_m_s: Value,
    /// New direction of travel, degrees.
    #[serde(default = "zero")]
    pub heading_deg: Value,
    /// New yaw rate, rad/s.
    #[serde(default = "zero")]
    pub yaw_rate_rad_s: Value,
    /// Ramp length, s (0: a step).
    #[serde(default = "zero")]
    pub ramp_s: Value,
}

fn zero() -> Value {
    fixed(0.0)
}

fn one() -> f64 {
    1.0
}

fn handle_x() -> Value {
    fixed(-0.45)
}

/// One robot `[[push]]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotPushSection {
    /// Start of the rise, s.
    pub start_s: Value,
    /// Rise + flat top + fall, s.
    pub duration_s: Value,
    /// Flat-top force, N.
    pub peak_n: Value,
    /// Each ramp's length, s.
    pub rise_s: Value,
    /// Direction in the robot frame, degrees (0 = forward, 90 = left).
    #[serde(default = "zero")]
    pub angle_deg: Value,
    /// Application point, robot x, m (default: the rear handle, −0.45 m).
    #[serde(default = "handle_x")]
    pub point_x_m: Value,
    /// Application point, robot y, m.
    #[serde(default = "zero")]
    pub point_y_m: Value,
    /// Yaw torque at the flat top, N·m.
    #[serde(default = "zero")]
    pub torque_z_nm: Value,
    /// Chance that the push happens in a run (else its peak is 0), in `[0, 1]`.
    #[serde(default = "one")]
    pub probability: f64,
}

/// One `[[person]]`: a hand that walks the robot ([`Person`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PersonSection {
    /// When the hand takes hold, s.
    pub start_s: Value,
    /// Length of the walk, s.
    pub duration_s: Value,
    /// Walking speed, m/s.
    pub speed_m_s: Value,
    /// Each speed ramp's length, s (default 0.5).
    #[serde(default = "person_ramp")]
    pub ramp_s: Value,
    /// Walking direction in the robot frame, degrees (0 = forward, 90 = left).
    #[serde(default = "zero")]
    pub angle_deg: Value,
    /// Turn rate of the walking direction, rad/s.
    #[serde(default = "zero")]
    pub turn_rate_rad_s: Value,
    /// Most force the person applies, N (default 200).
    #[serde(default = "person_max_force")]
    pub max_force_n: Value,
    /// Arm stiffness, N/m (default 1000).
    #[serde(default = "person_stiffness")]
    pub stiffness_n_per_m: Value,
    /// Arm damping, N·s/m (default 100).
    #[serde(default = "person_damping")]
    pub damping_n_s_per_m: Value,
    /// Where the hand holds, robot x, m (default: the rear handle, −0.45 m).
    #[serde(default = "handle_x")]
    pub point_x_m: Value,
    /// Where the hand holds, robot y, m.
    #[serde(default = "zero")]
    pub point_y_m: Value,
    /// Whether the hand grips (default true); an open hand only pushes.
    #[serde(default = "yes")]
    pub grip: bool,
    /// Letting go after the walk, s (default 0.2).
    #[serde(default = "person_release")]
    pub release_s: f64,
}

fn person_ramp() -> Value {
    fixed(0.5)
}

fn person_max_force() -> Value {
    fixed(200.0)
}

fn person_stiffness() -> Value {
    fixed(1000.0)
}

fn person_damping() -> Value {
    fixed(100.0)
}

fn person_release() -> f64 {
    0.2
}

fn yes() -> bool {
    true
}

/// A parsed robot scenario file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotScenarioFile {
    /// Run length, s.
    pub duration_s: f64,
    /// Samples per second.
    #[serde(default = "default_sample_rate")]
    pub sample_rate_hz: f64,
    /// Fidelity.
    #[serde(default)]
    pub fidelity: Fidelity,
    /// Family seed.
    #[serde(default)]
    pub seed: u64,
    /// Runs in the family.
    #[serde(default = "default_runs")]
    pub runs: usize,
    /// Integrator step, s (default per fidelity).
    #[serde(default)]
    pub step_s: Option<f64>,
    /// Discarded settling time, s.
    #[serde(default)]
    pub settle_s: Option<f64>,
    /// Sample representation.
    #[serde(default)]
    pub sampling: Sampling,
    /// The robot.
    pub robot: RobotSection,
    /// The velocity command.
    #[serde(default)]
    pub motion: MotionSection,
    /// Pushes.
    #[serde(default)]
    pub push: Vec<RobotPushSection>,
    /// People walking the robot.
    #[serde(default)]
    pub person: Vec<PersonSection>,
}

impl RobotScenarioFile {
    /// The top-level keys.
    pub fn family(&self) -> FamilyKeys {
        FamilyKeys {
            duration_s: self.duration_s,
            sample_rate_hz: self.sample_rate_hz,
            fidelity: self.fidelity,
            seed: self.seed,
            runs: self.runs,
            step_s: self.step_s,
            // The motors share one step: the six-step drive's default and bound.
            default_step_s: self.fidelity.default_step_s(),
            max_step_s: MAX_STEP_S,
            settle_s: self.settle_s,
            sampling: self.sampling,
        }
    }
}

fn default_sample_rate() -> f64 {
    1000.0
}

fn default_runs() -> usize {
    1
}

/// A validated robot scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotScenario {
    /// Where it came from.
    pub source: PathBuf,
    /// The file text.
    pub text: String,
    /// The parsed contents.
    pub file: RobotScenarioFile,
    /// The fixed robot the file describes.
    pub robot: RobotParams,
}

/// A scenario of either kind: `[robot]` makes a robot scenario.
#[derive(Debug, Clone, PartialEq)]
pub enum AnyScenario {
    /// A single motor.
    Motor(Box<Scenario>),
    /// A robot.
    Robot(Box<RobotScenario>),
}

impl AnyScenario {
    /// Reads a scenario file of either kind.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError::Read {
            file: path.to_owned(),
            reason: e.to_string(),
        })?;
        Self::parse(&text, path)
    }

    /// Parses `text` as a robot scenario if it has a `[robot]` table, else as a motor one.
    pub fn parse(text: &str, source: &Path) -> Result<Self, ScenarioError> {
        let table: toml::Table = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            file: source.to_owned(),
            message: e.to_string(),
        })?;
        if table.contains_key("robot") {
            RobotScenario::parse(text, source).map(|s| AnyScenario::Robot(Box::new(s)))
        } else {
            Scenario::parse(text, source).map(|s| AnyScenario::Motor(Box::new(s)))
        }
    }

    /// The family seed.
    pub fn seed_mut(&mut self) -> &mut u64 {
        match self {
            AnyScenario::Motor(s) => &mut s.file.seed,
            AnyScenario::Robot(s) => &mut s.file.seed,
        }
    }

    /// Replaces the fidelity.
    pub fn set_fidelity(&mut self, fidelity: Fidelity) {
        match self {
            AnyScenario::Motor(s) => s.set_fidelity(fidelity),
            AnyScenario::Robot(s) => s.file.fidelity = fidelity,
        }
    }
}

/// `base` with the keys of `overrides` replaced (the `[robot.drive]` tables; a nested table
/// such as `[robot.drive.foc]` replaces only the keys it names).
fn with_overrides(base: DriveParams, overrides: &toml::Table) -> Result<DriveParams, String> {
    fn merge(table: &mut toml::Table, overrides: &toml::Table) {
        for (k, v) in overrides {
            match (table.get_mut(k), v) {
                (Some(toml::Value::Table(inner)), toml::Value::Table(over)) => merge(inner, over),
                _ => {
                    table.insert(k.clone(), v.clone());
                }
            }
        }
    }
    let mut table = toml::Table::try_from(base).map_err(|e| e.to_string())?;
    merge(&mut table, overrides);
    table
        .try_into()
        .map_err(|e: toml::de::Error| e.message().to_owned())
}

impl RobotScenario {
    /// Reads and validates a robot scenario file.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        match AnyScenario::load(path)? {
            AnyScenario::Robot(s) => Ok(*s),
            AnyScenario::Motor(_) => {
                Err(Check(path).invalid("robot", "not a robot scenario (it has no [robot] table)"))
            }
        }
    }

    /// Parses and validates `text`; `source` names it in errors.
    pub fn parse(text: &str, source: &Path) -> Result<Self, ScenarioError> {
        let file: RobotScenarioFile = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            file: source.to_owned(),
            message: e.to_string(),
        })?;
        let check = Check(source);
        let r = &file.robot;
        let drive = with_overrides(default_drive_motor(), &r.drive)
            .map_err(|e| check.invalid("robot.drive", e))?;
        let steer = with_overrides(default_steer_motor(), &r.steer)
            .map_err(|e| check.invalid("robot.steer", e))?;
        let robot = RobotParams {
            modules: r.module.clone(),
            casters: r.caster.clone(),
            yaw_radius_of_gyration_m: r.yaw_radius_of_gyration_m,
            tyre_stiffness_n_per_m: r.tyre_stiffness_n_per_m,
            tyre_damping_n_s_per_m: r.tyre_damping_n_s_per_m,
            trail_m: r.trail_m,
            steer_friction_nm: r.steer_friction_nm,
            steer_stiction_nm: r.steer_stiction_nm,
            steer_stribeck_rad_s: r.steer_stribeck_rad_s,
            steer_friction_smoothing_rad_s: r.steer_friction_smoothing_rad_s,
            steer_angle_gain_per_s: r.steer_angle_gain_per_s,
            steer_max_rate_rad_s: r.steer_max_rate_rad_s,
            max_accel_m_s2: r.max_accel_m_s2,
            max_yaw_accel_rad_s2: r.max_yaw_accel_rad_s2,
            drive,
            steer,
        };
        let scenario = Self {
            source: source.to_owned(),
            text: text.to_owned(),
            file,
            robot,
        };
        scenario.validate()?;
        Ok(scenario)
    }

    fn check(&self) -> Check<'_> {
        Check(&self.source)
    }

    /// The integrator step in use.
    pub fn step_s(&self) -> f64 {
        self.file.family().step_s()
    }

    /// Samples per run.
    pub fn samples_per_run(&self) -> usize {
        self.file.family().samples_per_run()
    }

    /// The settling time in use.
    pub fn settle_s(&self) -> f64 {
        self.file.settle_s.unwrap_or(DEFAULT_ROBOT_SETTLE_S)
    }

    /// Checks every value; the error names the key and the file.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        let f = &self.file;
        f.family().validate(&self.check())?;
        self.robot
            .validate()
            .map_err(|(name, why)| self.check().invalid(format!("robot.{name}"), why))?;
        if self.robot.steer.control_hz != self.robot.drive.control_hz {
            return Err(self.check().invalid(
                "robot.steer.control_hz",
                "must equal robot.drive.control_hz (the motors share the control tick)",
            ));
        }
        for (name, d) in [
            ("robot.drive", &self.robot.drive),
            ("robot.steer", &self.robot.steer),
        ] {
            check_periods(d, self.step_s(), 1.0 / f.sample_rate_hz)
                .map_err(|e| self.check().invalid(name, e.to_string()))?;
        }
        let r = &f.robot;
        self.check()
            .value("robot.mass_kg", &r.mass_kg, 5.0, 1000.0)?;
        self.check().value("robot.com_x_m", &r.com_x_m, -2.0, 2.0)?;
        self.check().value("robot.com_y_m", &r.com_y_m, -2.0, 2.0)?;
        self.check().value(
            "robot.friction_coefficient",
            &r.friction_coefficient,
            0.05,
            2.0,
        )?;
        self.check().value(
            "robot.caster_rolling_resistance",
            &r.caster_rolling_resistance,
            0.0,
            0.2,
        )?;
        self.check().value(
            "robot.wheel_rolling_resistance",
            &r.wheel_rolling_resistance,
            0.0,
            0.2,
        )?;
        self.check()
            .value("robot.noise_std_nm", &r.noise_std_nm, 0.0, 2.0)?;
        self.check().value(
            "robot.noise_bandwidth_hz",
            &r.noise_bandwidth_hz,
            0.0,
            self.robot.drive.control_hz,
        )?;
        self.check()
            .fixed("robot.motor_tolerance", r.motor_tolerance, 0.0, 0.5)?;
        if let Some(soc) = &r.state_of_charge {
            self.check().value("robot.state_of_charge", soc, 0.0, 1.0)?;
        }
        self.check()
            .value("robot.imu_noise_m_s2", &r.imu_noise_m_s2, 0.0, 10.0)?;
        self.check().value(
            "robot.imu_gyro_noise_rad_s",
            &r.imu_gyro_noise_rad_s,
            0.0,
            1.0,
        )?;
        self.check()
            .value("robot.imu_bias_m_s2", &r.imu_bias_m_s2, 0.0, 10.0)?;
        let m = &f.motion;
        self.check()
            .value("motion.speed_m_s", &m.speed_m_s, 0.0, MAX_SPEED_M_S)?;
        self.check()
            .value("motion.heading_deg", &m.heading_deg, -360.0, 360.0)?;
        let yaw = MAX_YAW_RATE_RAD_S;
        self.check()
            .value("motion.yaw_rate_rad_s", &m.yaw_rate_rad_s, -yaw, yaw)?;
        for (n, c) in m.change.iter().enumerate() {
            let key = |k: &str| format!("motion.change[{n}].{k}");
            self.check().value(&key("t_s"), &c.t_s, 0.0, f.duration_s)?;
            self.check()
                .value(&key("speed_m_s"), &c.speed_m_s, 0.0, MAX_SPEED_M_S)?;
            self.check()
                .value(&key("heading_deg"), &c.heading_deg, -360.0, 360.0)?;
            self.check()
                .value(&key("yaw_rate_rad_s"), &c.yaw_rate_rad_s, -yaw, yaw)?;
            self.check()
                .value(&key("ramp_s"), &c.ramp_s, 0.0, MAX_DURATION_S)?;
        }
        for (n, p) in f.push.iter().enumerate() {
            let key = |k: &str| format!("push[{n}].{k}");
            self.check()
                .value(&key("start_s"), &p.start_s, 0.0, f.duration_s)?;
            self.check()
                .value(&key("duration_s"), &p.duration_s, 0.0, f.duration_s)?;
            if p.duration_s.lo() <= 0.0 {
                return Err(self.check().invalid(key("duration_s"), "must be > 0"));
            }
            self.check()
                .value(&key("peak_n"), &p.peak_n, 0.0, MAX_PUSH_N)?;
            self.check()
                .value(&key("rise_s"), &p.rise_s, 0.0, f.duration_s)?;
            self.check()
                .value(&key("angle_deg"), &p.angle_deg, -360.0, 360.0)?;
            self.check()
                .value(&key("point_x_m"), &p.point_x_m, -2.0, 2.0)?;
            self.check()
                .value(&key("point_y_m"), &p.point_y_m, -2.0, 2.0)?;
            self.check()
                .value(&key("torque_z_nm"), &p.torque_z_nm, -200.0, 200.0)?;
            self.check()
                .fixed(&key("probability"), p.probability, 0.0, 1.0)?;
            let end = p.start_s.hi() + p.duration_s.hi();
            if end > f.duration_s + 1e-9 {
                return Err(self.check().invalid(
                    key("duration_s"),
                    format!(
                        "the push can end at {end} s, after the run's duration_s = {} s",
                        f.duration_s
                    ),
                ));
            }
            if 2.0 * p.rise_s.hi() > p.duration_s.lo() + 1e-12 {
                return Err(self.check().invalid(
                    key("rise_s"),
                    "the up and down ramps (2 · rise_s) must fit in duration_s",
                ));
            }
        }
        for (n, p) in f.person.iter().enumerate() {
            self.validate_person(n, p)?;
        }
        // The support must carry every centre of mass the family can draw.
        for (x, y) in [
            (r.com_x_m.lo(), r.com_y_m.lo()),
            (r.com_x_m.hi(), r.com_y_m.hi()),
            (r.com_x_m.lo(), r.com_y_m.hi()),
            (r.com_x_m.hi(), r.com_y_m.lo()),
        ] {
            let contacts: Vec<[f64; 2]> = self
                .robot
                .modules
                .iter()
                .chain(&self.robot.casters)
                .map(|p| [p.x_m - x, p.y_m - y])
                .collect();
            if crate::robot::sim::normal_loads(&contacts, 1.0).is_none() {
                return Err(self.check().invalid(
                    "robot.com_x_m",
                    format!(
                        "a centre of mass at ({x}, {y}) m is outside the support of the modules \
                         and casters"
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Checks `[[person]]` number `n`.
    fn validate_person(&self, n: usize, p: &PersonSection) -> Result<(), ScenarioError> {
        let f = &self.file;
        let check = self.check();
        let key = |k: &str| format!("person[{n}].{k}");
        check.value(&key("start_s"), &p.start_s, 0.0, f.duration_s)?;
        check.value(&key("duration_s"), &p.duration_s, 0.0, f.duration_s)?;
        if p.duration_s.lo() <= 0.0 {
            return Err(check.invalid(key("duration_s"), "must be > 0"));
        }
        check.value(&key("speed_m_s"), &p.speed_m_s, 0.0, MAX_SPEED_M_S)?;
        check.value(&key("ramp_s"), &p.ramp_s, 0.0, f.duration_s)?;
        check.value(&key("angle_deg"), &p.angle_deg, -360.0, 360.0)?;
        let yaw = MAX_YAW_RATE_RAD_S;
        check.value(&key("turn_rate_rad_s"), &p.turn_rate_rad_s, -yaw, yaw)?;
        check.value(&key("max_force_n"), &p.max_force_n, 0.0, MAX_PUSH_N)?;
        check.value(&key("stiffness_n_per_m"), &p.stiffness_n_per_m, 1.0, 1e5)?;
        check.value(&key("damping_n_s_per_m"), &p.damping_n_s_per_m, 0.0, 1e4)?;
        check.value(&key("point_x_m"), &p.point_x_m, -2.0, 2.0)?;
        check.value(&key("point_y_m"), &p.point_y_m, -2.0, 2.0)?;
        check.fixed(&key("release_s"), p.release_s, 0.0, 5.0)?;
        let end = p.start_s.hi() + p.duration_s.hi() + p.release_s;
        if end > f.duration_s + 1e-9 {
            return Err(check.invalid(
                key("duration_s"),
                format!(
                    "the person can let go at {end} s, after the run's duration_s = {} s",
                    f.duration_s
                ),
            ));
        }
        if 2.0 * p.ramp_s.hi() > p.duration_s.lo() + 1e-12 {
            return Err(check.invalid(
                key("ramp_s"),
                "the speed-up and slow-down ramps (2 · ramp_s) must fit in duration_s",
            ));
        }
        Ok(())
    }

    /// Draws run `index` of the family: its parameters, and the RNG that continues its stream.
    pub fn draw_run(&self, index: usize) -> (RobotRunParameters, DatasetRng) {
        let f = &self.file;
        let seed = rng::run_seed(f.seed, index as u64);
        let mut r = DatasetRng::new(seed);
        let rb = &f.robot;
        let mass_kg = rb.mass_kg.draw(&mut r);
        let com_x_m = rb.com_x_m.draw(&mut r);
        let com_y_m = rb.com_y_m.draw(&mut r);
        let friction_coefficient = rb.friction_coefficient.draw(&mut r);
        let caster_rolling_resistance = rb.caster_rolling_resistance.draw(&mut r);
        let wheel_rolling_resistance = rb.wheel_rolling_resistance.draw(&mut r);
        let noise_std_nm = rb.noise_std_nm.draw(&mut r);
        let noise_bandwidth_hz = rb.noise_bandwidth_hz.draw(&mut r);
        let velocity = |speed: f64, heading_deg: f64, yaw: f64| {
            let (s, c) = heading_deg.to_radians().sin_cos();
            PlatformVelocity {
                vel_x_m_s: speed * c,
                vel_y_m_s: speed * s,
                yaw_rate_rad_s: yaw,
            }
        };
        let m = &f.motion;
        let speed = m.speed_m_s.draw(&mut r);
        let heading = m.heading_deg.draw(&mut r);
        let initial = velocity(speed, heading, m.yaw_rate_rad_s.draw(&mut r));
        let mut commands: Vec<VelocityStep> = m
            .change
            .iter()
            .map(|c| {
                let t_s = c.t_s.draw(&mut r);
                let speed = c.speed_m_s.draw(&mut r);
                let heading = c.heading_deg.draw(&mut r);
                let yaw = c.yaw_rate_rad_s.draw(&mut r);
                VelocityStep {
                    t_s,
                    velocity: velocity(speed, heading, yaw),
                    ramp_s: c.ramp_s.draw(&mut r),
                }
            })
            .collect();
        commands.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
        let pushes = f
            .push
            .iter()
            .map(|p| {
                let mut push = VectorPush {
                    start_s: p.start_s.draw(&mut r),
                    duration_s: p.duration_s.draw(&mut r),
                    peak_n: p.peak_n.draw(&mut r),
                    rise_s: p.rise_s.draw(&mut r),
                    angle_deg: p.angle_deg.draw(&mut r),
                    point_x_m: p.point_x_m.draw(&mut r),
                    point_y_m: p.point_y_m.draw(&mut r),
                    torque_z_nm: p.torque_z_nm.draw(&mut r),
                };
                if r.uniform() >= p.probability {
                    push.peak_n = 0.0;
                    push.torque_z_nm = 0.0;
                }
                push
            })
            .collect();
        let people = f
            .person
            .iter()
            .map(|p| Person {
                start_s: p.start_s.draw(&mut r),
                duration_s: p.duration_s.draw(&mut r),
                speed_m_s: p.speed_m_s.draw(&mut r),
                ramp_s: p.ramp_s.draw(&mut r),
                angle_deg: p.angle_deg.draw(&mut r),
                turn_rate_rad_s: p.turn_rate_rad_s.draw(&mut r),
                max_force_n: p.max_force_n.draw(&mut r),
                stiffness_n_per_m: p.stiffness_n_per_m.draw(&mut r),
                damping_n_s_per_m: p.damping_n_s_per_m.draw(&mut r),
                point_x_m: p.point_x_m.draw(&mut r),
                point_y_m: p.point_y_m.draw(&mut r),
                grip: p.grip,
                release_s: p.release_s,
            })
            .collect();
        let tol = rb.motor_tolerance;
        let scale = |r: &mut DatasetRng| 1.0 + tol * (2.0 * r.uniform() - 1.0);
        let motors = (0..2 * self.robot.modules.len())
            .map(|_| MotorDraw {
                resistance_scale: scale(&mut r),
                flux_scale: scale(&mut r),
                inertia_scale: scale(&mut r),
                initial_angle_turns: r.uniform(),
            })
            .collect();
        let state_of_charge = rb.state_of_charge.as_ref().map(|v| v.draw(&mut r));
        let mut ri = imu_stream(seed, IMU_DRAW);
        let accel_noise_m_s2 = rb.imu_noise_m_s2.draw(&mut ri);
        let gyro_noise_rad_s = rb.imu_gyro_noise_rad_s.draw(&mut ri);
        let bias = rb.imu_bias_m_s2.draw(&mut ri);
        let mut bias_axis = || bias * (2.0 * ri.uniform() - 1.0);
        let imu = ImuDraw {
            accel_noise_m_s2,
            accel_bias_x_m_s2: bias_axis(),
            accel_bias_y_m_s2: bias_axis(),
            gyro_noise_rad_s,
        };
        let k = self.robot.yaw_radius_of_gyration_m;
        let params = RobotRunParameters {
            index,
            seed,
            mass_kg,
            yaw_inertia_kg_m2: mass_kg * k * k,
            com_x_m,
            com_y_m,
            friction_coefficient,
            caster_rolling_resistance,
            wheel_rolling_resistance,
            noise_std_nm,
            noise_bandwidth_hz,
            initial,
            commands,
            pushes,
            people,
            motors,
            state_of_charge,
            imu,
        };
        (params, r)
    }

    /// The run configuration for explicit run parameters.
    pub fn config_for(&self, run: RobotRunParameters) -> RobotRunConfig {
        RobotRunConfig {
            robot: self.robot.clone(),
            fidelity: self.file.fidelity,
            step_s: self.step_s(),
            sample_rate_hz: self.file.sample_rate_hz,
            samples: self.samples_per_run(),
            settle_s: self.settle_s(),
            sampling: self.file.sampling,
            run,
        }
    }

    /// Sets up run `index` ready to produce samples.
    pub fn simulation(&self, index: usize) -> Result<RobotSimulation, SimError> {
        let (run, rng) = self.draw_run(index);
        RobotSimulation::new(&self.config_for(run), rng)
    }
}
