//! Robot datasets (feature `std`): the channel schema of a swerve robot's samples and the
//! parameters each robot run was drawn with. A robot dataset is a dataset
//! ([`crate::dataset`]) whose manifest has a `robot` section ([`RobotManifest`]); its
//! `inputs.npy` holds [`robot_input_channels`] and its `truth.npy` [`ROBOT_TRUTH_CHANNELS`].

use serde::{Deserialize, Serialize};

use crate::dataset::{ChannelSpec, INPUT_CHANNELS, NamedValue};
use crate::messages::{Imu, MotorChannel, MotorRole, PlatformTruth};

/// The per-motor input channels of a robot, in order, after the `drive<m>_` or `steer<m>_`
/// prefix: the fields of a [`MotorChannel`]. Steer motors add [`STEER_ANGLE_CHANNEL`].
pub const ROBOT_MOTOR_CHANNELS: [ChannelSpec; 4] = [
    INPUT_CHANNELS[0],
    INPUT_CHANNELS[1],
    ChannelSpec {
        name: "speed_rpm",
        unit: "rpm",
        description: "rotor speed, signed",
    },
    ChannelSpec {
        name: "motor_current_a",
        unit: "A",
        description: "motor current: the conducting pair's current, signed as the torque it \
                      makes (positive: forward)",
    },
];

/// The steer motor's extra channel: the module angle from its encoder.
pub const STEER_ANGLE_CHANNEL: ChannelSpec = ChannelSpec {
    name: "angle_rad",
    unit: "rad",
    description: "module steer angle, robot frame (0 = forward, counter-clockwise), at the end \
                  of the sample",
};

/// The commanded platform velocity, the last input channels of a robot (what the robot's own
/// controller asked for, known to any estimator on the robot).
pub const ROBOT_COMMAND_CHANNELS: [ChannelSpec; 3] = [
    ChannelSpec {
        name: "cmd_vel_x_m_s",
        unit: "m/s",
        description: "commanded platform velocity, robot x (forward)",
    },
    ChannelSpec {
        name: "cmd_vel_y_m_s",
        unit: "m/s",
        description: "commanded platform velocity, robot y (left)",
    },
    ChannelSpec {
        name: "cmd_yaw_rate_rad_s",
        unit: "rad/s",
        description: "commanded yaw rate",
    },
];

/// The robot's IMU, the input channels after the command: the fields of an [`Imu`]. A
/// dataset written before the IMU was modelled ends with the command; it reads as a robot
/// without an IMU ([`Imu::NONE`]).
pub const ROBOT_IMU_CHANNELS: [ChannelSpec; 3] = [
    ChannelSpec {
        name: "imu_accel_x_m_s2",
        unit: "m/s^2",
        description: "IMU acceleration, robot x (forward), gravity removed",
    },
    ChannelSpec {
        name: "imu_accel_y_m_s2",
        unit: "m/s^2",
        description: "IMU acceleration, robot y (left), gravity removed",
    },
    ChannelSpec {
        name: "imu_yaw_rate_rad_s",
        unit: "rad/s",
        description: "IMU gyroscope yaw rate",
    },
];

/// The ground-truth channels of a robot (`truth.npy`), in order: the fields of a
/// [`PlatformTruth`].
pub const ROBOT_TRUTH_CHANNELS: [ChannelSpec; 10] = [
    ChannelSpec {
        name: "force_x_n",
        unit: "N",
        description: "push force, robot x (forward)",
    },
    ChannelSpec {
        name: "force_y_n",
        unit: "N",
        description: "push force, robot y (left)",
    },
    ChannelSpec {
        name: "torque_z_nm",
        unit: "N*m",
        description: "yaw torque of the pushes about the robot origin",
    },
    ChannelSpec {
        name: "vel_x_m_s",
        unit: "m/s",
        description: "velocity of the robot origin, robot x",
    },
    ChannelSpec {
        name: "vel_y_m_s",
        unit: "m/s",
        description: "velocity of the robot origin, robot y",
    },
    ChannelSpec {
        name: "yaw_rate_rad_s",
        unit: "rad/s",
        description: "yaw rate",
    },
    ChannelSpec {
        name: "pose_x_m",
        unit: "m",
        description: "robot origin, world x (the run's start frame)",
    },
    ChannelSpec {
        name: "pose_y_m",
        unit: "m",
        description: "robot origin, world y",
    },
    ChannelSpec {
        name: "yaw_rad",
        unit: "rad",
        description: "heading, unwrapped",
    },
    ChannelSpec {
        name: "traction_used",
        unit: "1",
        description: "largest |tyre force| / (mu * normal load) over the modules and the sample \
                      (1: a tyre slid)",
    },
];

/// `x` wrapped to `(-π, π]`: a steer angle as robot samples carry it.
pub fn wrap_angle(x: f64) -> f64 {
    let tau = core::f64::consts::TAU;
    let y = x - tau * (x / tau).round();
    if y <= -core::f64::consts::PI {
        y + tau
    } else {
        y
    }
}

/// One input channel of a robot: name, unit and description.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotChannel {
    /// `drive0_dc_current_a`, `steer1_angle_rad`, `cmd_vel_x_m_s`, ….
    pub name: String,
    /// SI unit symbol.
    pub unit: &'static str,
    /// What it is.
    pub description: &'static str,
}

impl RobotChannel {
    /// The manifest entry of this channel.
    pub fn to_channel(self) -> crate::dataset::Channel {
        crate::dataset::Channel {
            name: self.name,
            unit: self.unit.into(),
            description: self.description.into(),
        }
    }
}

/// The input channels of a robot with `modules` swerve modules, in order: per module, the
/// drive motor's [`ROBOT_MOTOR_CHANNELS`], then the steer motor's and its
/// [`STEER_ANGLE_CHANNEL`]; then the [`ROBOT_COMMAND_CHANNELS`] and the
/// [`ROBOT_IMU_CHANNELS`].
pub fn robot_input_channels(modules: usize) -> Vec<RobotChannel> {
    let mut out = robot_input_channels_without_imu(modules);
    out.extend(ROBOT_IMU_CHANNELS.iter().map(|c| robot_channel("", c)));
    out
}

/// The robot channel `c` named with `prefix`.
fn robot_channel(prefix: &str, c: &ChannelSpec) -> RobotChannel {
    RobotChannel {
        name: format!("{prefix}{}", c.name),
        unit: c.unit,
        description: c.description,
    }
}

/// [`robot_input_channels`] as datasets had them before the IMU: up to the command.
pub fn robot_input_channels_without_imu(modules: usize) -> Vec<RobotChannel> {
    let mut out = Vec::new();
    for m in 0..modules {
        for c in &ROBOT_MOTOR_CHANNELS {
            out.push(robot_channel(
                &format!("{}{m}_", MotorRole::Drive.name()),
                c,
            ));
        }
        for c in ROBOT_MOTOR_CHANNELS.iter().chain([&STEER_ANGLE_CHANNEL]) {
            out.push(robot_channel(
                &format!("{}{m}_", MotorRole::Steer.name()),
                c,
            ));
        }
    }
    out.extend(ROBOT_COMMAND_CHANNELS.iter().map(|c| robot_channel("", c)));
    out
}

/// The channels of a recorded robot dataset's [`crate::dataset::FLAGS_FILE`]: each motor's
/// [`MotorChannel::flags`] (`drive<m>_motor_flags`, `steer<m>_motor_flags`), in
/// [`crate::messages::robot_channel_index`] order.
pub fn robot_flags_channels(modules: usize) -> Vec<RobotChannel> {
    let [flags] = &crate::dataset::FLAGS_CHANNELS;
    (0..modules)
        .flat_map(|m| {
            MotorRole::ALL.map(|role| robot_channel(&format!("{}{m}_", role.name()), flags))
        })
        .collect()
}

/// Inputs per module: the drive's four channels and the steer's five.
pub const INPUTS_PER_MODULE: usize = 2 * ROBOT_MOTOR_CHANNELS.len() + 1;

/// The inputs row of a robot sample: `channels` in
/// [`crate::messages::robot_channel_index`] order (drive, steer per module), then the command
/// and the IMU.
pub fn robot_input_row(
    channels: &[MotorChannel],
    command: [f32; 3],
    imu: &Imu,
    row: &mut Vec<f32>,
) {
    row.clear();
    for c in channels {
        row.extend([
            c.dc_current_a,
            c.dc_voltage_v,
            c.speed_rpm,
            c.motor_current_a,
        ]);
        if c.role() == Some(MotorRole::Steer) {
            row.push(c.angle_rad);
        }
    }
    row.extend(command);
    row.extend([imu.accel_x_m_s2, imu.accel_y_m_s2, imu.yaw_rate_rad_s]);
}

/// The IMU of an inputs row of `modules` modules ([`robot_input_channels`] order); the
/// inverse of [`robot_input_row`]'s last channels. [`Imu::NONE`] for a row without them.
pub fn imu_of_row(row: &[f32], modules: usize) -> Imu {
    let at = modules * INPUTS_PER_MODULE + ROBOT_COMMAND_CHANNELS.len();
    match row.get(at..at + ROBOT_IMU_CHANNELS.len()) {
        Some(&[accel_x_m_s2, accel_y_m_s2, yaw_rate_rad_s]) => Imu {
            accel_x_m_s2,
            accel_y_m_s2,
            yaw_rate_rad_s,
            reserved: 0,
        },
        _ => Imu::NONE,
    }
}

/// The channels of module `module` in an inputs row ([`robot_input_channels`] order), as the
/// drive's and the steer's [`MotorChannel`] (flags 0); the inverse of [`robot_input_row`].
pub fn module_channels_of_row(row: &[f32], module: usize) -> [MotorChannel; 2] {
    let x = &row[module * INPUTS_PER_MODULE..][..INPUTS_PER_MODULE];
    let motor = |x: &[f32], role: MotorRole, angle: f32| MotorChannel {
        dc_current_a: x[0],
        dc_voltage_v: x[1],
        speed_rpm: x[2],
        motor_current_a: x[3],
        angle_rad: angle,
        role: role as u8,
        module: module as u8,
        ..MotorChannel::default()
    };
    [
        motor(&x[..4], MotorRole::Drive, f32::NAN),
        motor(&x[4..8], MotorRole::Steer, x[8]),
    ]
}

/// The truth row of a robot sample ([`ROBOT_TRUTH_CHANNELS`] order).
pub fn robot_truth_row(t: &PlatformTruth) -> [f32; ROBOT_TRUTH_CHANNELS.len()] {
    [
        t.force_x_n,
        t.force_y_n,
        t.torque_z_nm,
        t.vel_x_m_s,
        t.vel_y_m_s,
        t.yaw_rate_rad_s,
        t.pose_x_m,
        t.pose_y_m,
        t.yaw_rad,
        t.traction_used,
    ]
}

/// A truth row as a [`PlatformTruth`]; the inverse of [`robot_truth_row`].
pub fn platform_truth_of_row(y: &[f32]) -> PlatformTruth {
    PlatformTruth {
        force_x_n: y[0],
        force_y_n: y[1],
        torque_z_nm: y[2],
        vel_x_m_s: y[3],
        vel_y_m_s: y[4],
        yaw_rate_rad_s: y[5],
        pose_x_m: y[6],
        pose_y_m: y[7],
        yaw_rad: y[8],
        traction_used: y[9],
    }
}

/// A platform velocity (robot frame).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlatformVelocity {
    /// Along robot x (forward), m/s.
    pub vel_x_m_s: f64,
    /// Along robot y (left), m/s.
    pub vel_y_m_s: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate_rad_s: f64,
}

/// A change of the velocity command: a step, or a linear ramp when `ramp_s` > 0.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VelocityStep {
    /// When the command starts to change, seconds from sample 0.
    pub t_s: f64,
    /// The new command.
    pub velocity: PlatformVelocity,
    /// How long it takes to get there, s (0: a step).
    pub ramp_s: f64,
}

/// A push on the robot: a trapezoid in time of a force in a fixed direction of the robot
/// frame, applied at a point of the robot, with an optional yaw torque on the same trapezoid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VectorPush {
    /// Start of the rising ramp, seconds from sample 0.
    pub start_s: f64,
    /// From the start of the rise to the end of the fall, seconds.
    pub duration_s: f64,
    /// Force of the flat top, N (≥ 0 for a push; 0 when the push did not happen this run).
    pub peak_n: f64,
    /// Length of each ramp, seconds.
    pub rise_s: f64,
    /// Direction of the force in the robot frame, degrees (0 = forward, 90 = left).
    pub angle_deg: f64,
    /// Where it is applied (a handle), robot x, m.
    pub point_x_m: f64,
    /// Where it is applied, robot y, m.
    pub point_y_m: f64,
    /// Extra yaw torque at the flat top, N·m (a twist of the handle).
    pub torque_z_nm: f64,
}

/// A person's hand on the robot: it takes hold of a point of the robot at `start_s` and walks
/// a profile — speed ramped up to `speed_m_s` over `ramp_s`, held, ramped down to 0 by the end
/// of `duration_s` — in a direction (robot frame at `start_s`) that turns at `turn_rate_rad_s`
/// while walking; the arm between the person and the robot is a spring-damper whose force
/// saturates at `max_force_n`. After the walk the hand lets go over `release_s`. Unlike a
/// [`VectorPush`], the force depends on how the robot moves: a robot that follows feels light,
/// one that lags is pushed harder, up to the person's maximum.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Person {
    /// When the hand takes hold, seconds from sample 0.
    pub start_s: f64,
    /// Length of the walk (both ramps included), s.
    pub duration_s: f64,
    /// Walking speed, m/s.
    pub speed_m_s: f64,
    /// Length of each speed ramp, s.
    pub ramp_s: f64,
    /// Direction of walking in the robot frame at `start_s`, degrees (0 = forward, 90 = left).
    pub angle_deg: f64,
    /// How fast the walking direction turns, rad/s (counter-clockwise positive).
    pub turn_rate_rad_s: f64,
    /// Most force the person applies, N.
    pub max_force_n: f64,
    /// Stiffness of the arm, N/m.
    pub stiffness_n_per_m: f64,
    /// Damping of the arm, N·s/m.
    pub damping_n_s_per_m: f64,
    /// Where the hand holds, robot x, m.
    pub point_x_m: f64,
    /// Where the hand holds, robot y, m.
    pub point_y_m: f64,
    /// Whether the hand grips (it can pull); an open hand only pushes along the walking
    /// direction and loses contact when the robot runs ahead of it.
    pub grip: bool,
    /// How long letting go takes after the walk, s (the force fades linearly).
    pub release_s: f64,
}

/// The robot's IMU as drawn for one run: white noise on each sample and a constant bias
/// (a mounting tilt's share of gravity, a calibration's residue) per axis.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImuDraw {
    /// Standard deviation of the accelerometer's noise per sample and axis, m/s².
    pub accel_noise_m_s2: f64,
    /// Accelerometer bias along robot x, m/s².
    pub accel_bias_x_m_s2: f64,
    /// Accelerometer bias along robot y, m/s².
    pub accel_bias_y_m_s2: f64,
    /// Standard deviation of the gyroscope's noise per sample, rad/s.
    pub gyro_noise_rad_s: f64,
}

/// What was drawn for one motor of a robot run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorDraw {
    /// Phase resistance as a multiple of the nominal.
    pub resistance_scale: f64,
    /// Flux linkage (torque constant) as a multiple of the nominal.
    pub flux_scale: f64,
    /// Rotor inertia as a multiple of the nominal.
    pub inertia_scale: f64,
    /// Initial electrical rotor angle in turns.
    pub initial_angle_turns: f64,
}

/// Everything drawn for one robot run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotRunParameters {
    /// Run index in the family.
    pub index: usize,
    /// The run's seed.
    pub seed: u64,
    /// Platform mass (a bed attached included), kg.
    pub mass_kg: f64,
    /// Yaw inertia about the centre of mass, kg·m².
    pub yaw_inertia_kg_m2: f64,
    /// Centre of mass, robot x, m.
    pub com_x_m: f64,
    /// Centre of mass, robot y, m.
    pub com_y_m: f64,
    /// Tyre–floor friction coefficient μ.
    pub friction_coefficient: f64,
    /// Rolling resistance coefficient of the casters.
    pub caster_rolling_resistance: f64,
    /// Rolling resistance coefficient of the drive wheels.
    pub wheel_rolling_resistance: f64,
    /// Standard deviation of each drive motor's noise torque (floor and gear), N·m.
    pub noise_std_nm: f64,
    /// Bandwidth of the noise's first-order low-pass, Hz.
    pub noise_bandwidth_hz: f64,
    /// The command (and the platform's velocity) at the start.
    pub initial: PlatformVelocity,
    /// Command changes, sorted by time.
    pub commands: Vec<VelocityStep>,
    /// Pushes (they add up).
    pub pushes: Vec<VectorPush>,
    /// People's hands (they add to the pushes; absent from manifests without any).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub people: Vec<Person>,
    /// Per motor, in channel order (drive, steer per module).
    pub motors: Vec<MotorDraw>,
    /// The FOC drives' battery state of charge, if drawn (absent from manifests without).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub state_of_charge: Option<f64>,
    /// The IMU's noise and bias (zero in manifests written before the IMU was modelled).
    #[serde(default)]
    pub imu: ImuDraw,
}

/// The `robot` section of a robot dataset's manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotManifest {
    /// Number of swerve modules.
    pub modules: usize,
    /// Every robot parameter by name (geometry, tyre, steering, both motors' drives), with
    /// its unit in the name.
    pub parameters: Vec<NamedValue>,
    /// The parameters each run was simulated with, in run order (empty for a recording,
    /// whose runs were not simulated).
    pub runs: Vec<RobotRunParameters>,
    /// A recording's robot mass (platform and payload), kg: what its estimators are run with
    /// in place of the runs' drawn masses. Absent from simulated datasets.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mass_kg: Option<f64>,
    /// What commanded the simulated robot in place of its scenario's command timeline
    /// (`pushsense closed-loop --out`: the estimator and the controller in the loop). Absent
    /// when the timeline did.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub driven_by: Option<String>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angles_wrap_into_the_half_open_interval() {
        use core::f64::consts::PI;
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(0.5) - 0.5).abs() < 1e-12);
        assert!((wrap_angle(-7.0) - (-7.0 + 2.0 * PI)).abs() < 1e-12);
    }

    #[test]
    fn channels_are_named_per_module_and_role() {
        let names: Vec<String> = robot_input_channels(2)
            .into_iter()
            .map(|c| c.name)
            .collect();
        assert_eq!(names.len(), 2 * INPUTS_PER_MODULE + 3 + 3);
        assert_eq!(names[0], "drive0_dc_current_a");
        assert_eq!(names[4], "steer0_dc_current_a");
        assert_eq!(names[8], "steer0_angle_rad");
        assert_eq!(names[9], "drive1_dc_current_a");
        assert_eq!(names[18], "cmd_vel_x_m_s");
        assert_eq!(names[21], "imu_accel_x_m_s2");
    }

    #[test]
    fn rows_round_trip_through_the_channels() {
        let mk = |module: u8, role: MotorRole, base: f32| MotorChannel {
            dc_current_a: base,
            dc_voltage_v: base + 1.0,
            speed_rpm: base + 2.0,
            motor_current_a: base + 3.0,
            angle_rad: if role == MotorRole::Steer {
                base + 4.0
            } else {
                f32::NAN
            },
            role: role as u8,
            module,
            ..MotorChannel::default()
        };
        let chans = [
            mk(0, MotorRole::Drive, 0.0),
            mk(0, MotorRole::Steer, 10.0),
            mk(1, MotorRole::Drive, 20.0),
            mk(1, MotorRole::Steer, 30.0),
        ];
        let imu = Imu {
            accel_x_m_s2: 0.5,
            accel_y_m_s2: -0.25,
            yaw_rate_rad_s: 0.125,
            reserved: 0,
        };
        let mut row = Vec::new();
        robot_input_row(&chans, [1.0, 2.0, 3.0], &imu, &mut row);
        assert_eq!(row.len(), robot_input_channels(2).len());
        for m in 0..2 {
            let [d, s] = module_channels_of_row(&row, m);
            assert!(d.same_bits(&chans[2 * m]));
            assert!(s.same_bits(&chans[2 * m + 1]));
        }
        assert_eq!(&row[18..21], &[1.0, 2.0, 3.0]);
        assert!(imu_of_row(&row, 2).same_bits(&imu));
        // A row written before the IMU was modelled: no IMU.
        let older = &row[..robot_input_channels_without_imu(2).len()];
        assert!(imu_of_row(older, 2).same_bits(&Imu::NONE));
    }
}
