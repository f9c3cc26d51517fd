//! The robot's fixed parameters: geometry, tyres, steering, and the two motor drives.
//!
//! Every field carries its unit in its name. The defaults are a 60–100 kg hospital robot with
//! two swerve modules on a diagonal (front-left and rear-right, as on the reference robot)
//! and two passive casters on the other diagonal, 0.6 m × 0.4 m between contacts.

use serde::{Deserialize, Serialize};

use crate::params::DriveParams;

/// A point of the robot frame (x forward, y left), m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Point {
    /// Robot x, m.
    pub x_m: f64,
    /// Robot y, m.
    pub y_m: f64,
}

/// The drive motor's drive: the single-motor default with a 0.075 m wheel behind a 5:1 gear
/// (3 m/s ≈ 1900 rpm), the wheel's and gear's inertia folded into the rotor's, and speed PI
/// gains for the robot's mass on the wheel.
pub fn default_drive_motor() -> DriveParams {
    DriveParams {
        rotor_inertia_kg_m2: 7e-4,
        wheel_radius_m: 0.075,
        gear_ratio: 5.0,
        speed_kp_v_per_rpm: 0.2,
        speed_ki_v_per_rpm_s: 4.0,
        voltage_kp_per_v: 0.1,
        voltage_ki_per_v_s: 20.0,
        voltage_filter_s: 0.001,
        ..DriveParams::default()
    }
}

/// The steer motor's drive: a smaller BLDC (K_t ≈ 0.1 N·m/A) behind a 20:1 gear, the
/// module's yaw inertia folded into the rotor's; `wheel_radius_m` is unused.
pub fn default_steer_motor() -> DriveParams {
    DriveParams {
        phase_resistance_ohm: 0.3,
        phase_self_inductance_h: 2e-4,
        phase_mutual_inductance_h: 2e-5,
        flux_linkage_wb: 0.0125,
        rotor_inertia_kg_m2: 1.5e-4,
        gear_ratio: 20.0,
        speed_kp_v_per_rpm: 0.02,
        speed_ki_v_per_rpm_s: 1.0,
        voltage_kp_per_v: 0.1,
        voltage_ki_per_v_s: 20.0,
        voltage_filter_s: 0.001,
        ..DriveParams::default()
    }
}

/// The robot's fixed parameters (the `[robot]` table's fixed keys).
#[derive(Debug, Clone, PartialEq)]
pub struct RobotParams {
    /// Steer axes of the swerve modules (1 or 2).
    pub modules: Vec<Point>,
    /// Passive casters (support points with rolling resistance, free to swivel).
    pub casters: Vec<Point>,
    /// Yaw radius of gyration: the yaw inertia is `mass · k²`, m.
    pub yaw_radius_of_gyration_m: f64,
    /// Tyre stiffness against slip displacement, longitudinal and lateral, N/m.
    pub tyre_stiffness_n_per_m: f64,
    /// Tyre damping of the slip velocity, N·s/m.
    pub tyre_damping_n_s_per_m: f64,
    /// Caster trail: the contact point is this far behind the steer axis, m.
    pub trail_m: f64,
    /// Steer-bearing Coulomb friction at the module, N·m.
    pub steer_friction_nm: f64,
    /// Steer-bearing breakaway (stiction) torque at the module, N·m.
    pub steer_stiction_nm: f64,
    /// Module rate below which stiction dominates (Stribeck speed), rad/s.
    pub steer_stribeck_rad_s: f64,
    /// Module rate over which friction is smoothed through zero, rad/s.
    pub steer_friction_smoothing_rad_s: f64,
    /// Steer angle loop gain: module rate reference per rad of error, 1/s.
    pub steer_angle_gain_per_s: f64,
    /// Largest module rate the angle loop asks for, rad/s.
    pub steer_max_rate_rad_s: f64,
    /// The motion controller's acceleration limit: the velocity command the modules follow
    /// moves toward the requested one at most this fast, m/s².
    pub max_accel_m_s2: f64,
    /// The same for the yaw rate, rad/s².
    pub max_yaw_accel_rad_s2: f64,
    /// Drive motors (wheel radius and gear included).
    pub drive: DriveParams,
    /// Steer motors (its `gear_ratio` is the steering gear).
    pub steer: DriveParams,
}

impl Default for RobotParams {
    fn default() -> Self {
        Self {
            modules: vec![
                Point { x_m: 0.3, y_m: 0.2 },
                Point {
                    x_m: -0.3,
                    y_m: -0.2,
                },
            ],
            casters: vec![
                Point {
                    x_m: 0.3,
                    y_m: -0.2,
                },
                Point {
                    x_m: -0.3,
                    y_m: 0.2,
                },
            ],
            yaw_radius_of_gyration_m: 0.3,
            tyre_stiffness_n_per_m: 1e5,
            tyre_damping_n_s_per_m: 500.0,
            trail_m: 0.03,
            steer_friction_nm: 0.2,
            steer_stiction_nm: 0.4,
            steer_stribeck_rad_s: 0.05,
            steer_friction_smoothing_rad_s: 0.01,
            steer_angle_gain_per_s: 10.0,
            steer_max_rate_rad_s: 4.0,
            max_accel_m_s2: 1.5,
            max_yaw_accel_rad_s2: 3.0,
            drive: default_drive_motor(),
            steer: default_steer_motor(),
        }
    }
}

impl RobotParams {
    /// The scalar parameters by name, for the manifest (the drives' with a `drive.` or
    /// `steer.` prefix, the points as `module0.x_m`, `caster1.y_m`, …).
    pub fn named_values(&self) -> Vec<(String, f64)> {
        let mut out = Vec::new();
        for (kind, points) in [("module", &self.modules), ("caster", &self.casters)] {
            for (k, p) in points.iter().enumerate() {
                out.push((format!("{kind}{k}.x_m"), p.x_m));
                out.push((format!("{kind}{k}.y_m"), p.y_m));
            }
        }
        for (name, value) in self.scalars() {
            out.push((name.to_owned(), value));
        }
        for (prefix, d) in [("drive", &self.drive), ("steer", &self.steer)] {
            for (name, value) in d.named_values() {
                out.push((format!("{prefix}.{name}"), value));
            }
        }
        out
    }

    fn scalars(&self) -> [(&'static str, f64); 14] {
        [
            ("yaw_radius_of_gyration_m", self.yaw_radius_of_gyration_m),
            ("tyre_stiffness_n_per_m", self.tyre_stiffness_n_per_m),
            ("tyre_damping_n_s_per_m", self.tyre_damping_n_s_per_m),
            ("trail_m", self.trail_m),
            ("steer_friction_nm", self.steer_friction_nm),
            ("steer_stiction_nm", self.steer_stiction_nm),
            ("steer_stribeck_rad_s", self.steer_stribeck_rad_s),
            (
                "steer_friction_smoothing_rad_s",
                self.steer_friction_smoothing_rad_s,
            ),
            ("steer_angle_gain_per_s", self.steer_angle_gain_per_s),
            ("steer_max_rate_rad_s", self.steer_max_rate_rad_s),
            ("max_accel_m_s2", self.max_accel_m_s2),
            ("max_yaw_accel_rad_s2", self.max_yaw_accel_rad_s2),
            ("drive_wheel_radius_m", self.drive.wheel_radius_m),
            ("steer_gear_ratio", self.steer.gear_ratio),
        ]
    }

    /// Checks every parameter; the error names the offending one (`robot.` prefix omitted).
    pub fn validate(&self) -> Result<(), (String, String)> {
        if !(1..=crate::robot::MAX_MODULES).contains(&self.modules.len()) {
            return Err((
                "module".into(),
                format!(
                    "{} modules; a robot has 1 to {} (the message capacity)",
                    self.modules.len(),
                    crate::robot::MAX_MODULES
                ),
            ));
        }
        for (name, value) in self.named_values() {
            if !value.is_finite() {
                return Err((name, format!("not a finite number ({value})")));
            }
        }
        for (name, value) in self.scalars() {
            let may_be_zero = matches!(
                name,
                "trail_m" | "steer_friction_nm" | "steer_stiction_nm" | "tyre_damping_n_s_per_m"
            );
            if value < 0.0 || (!may_be_zero && value == 0.0) {
                return Err((name.into(), format!("must be > 0, got {value}")));
            }
        }
        if self.steer_stiction_nm < self.steer_friction_nm {
            return Err((
                "steer_stiction_nm".into(),
                "must be at least steer_friction_nm".into(),
            ));
        }
        for (prefix, d) in [("drive", &self.drive), ("steer", &self.steer)] {
            d.validate()
                .map_err(|(name, why)| (format!("{prefix}.{name}"), why))?;
            if d.reflected_mass_kg != 0.0 {
                return Err((
                    format!("{prefix}.reflected_mass_kg"),
                    "must be 0 on a robot: the platform's mass acts through the tyres".into(),
                ));
            }
        }
        Ok(())
    }
}
