//! The platform observer: the classical estimate of the push on the whole robot (the reference
//! work's approach 1, after Beumer), the baseline the robot LSTM is compared with.
//!
//! Per sample, in the robot frame (`base_link`, x forward, y left), from both swerve modules'
//! channels (steer angle θ, drive current and speed, steer current):
//!
//! ```text
//! wheel velocity    u_i = s_i·(cos θ_i, sin θ_i),   s_i = ω_rotor·r_w / G     (drive speed)
//! tyre force        F_i = k_d·I_drive·(cos θ_i, sin θ_i) + k_s·I_steer·(−sin θ_i, cos θ_i)
//! platform motion   (v, ω) = least squares of u_i = v + ω × r_i over the two modules
//! acceleration      a = v̇ + ω × v          (v̇, ω̇: derivatives filtered at velocity_filter_hz),
//!                   or the IMU's (MotorSample::imu) when the sample has one
//! push              F̂ = m·a − Σ F_i + c_r·m·g·v/|v| + c_v·v
//! yaw torque        τ̂ = m·ρ²·ω̇ − Σ (r_i × F_i)_z
//! ```
//!
//! then a first-order low-pass at `output_filter_hz`. The wheels give the platform's motion
//! only while every module rolls along its heading; an IMU's accelerometer measures a
//! directly, so a sample whose IMU acceleration is finite and within [`MAX_ABS_ACCEL_M_S2`]
//! takes it instead of the wheels' (one that is not: the wheels', as without an IMU). The
//! mass m is the robot's configured mass ([`PlatformObserver::with_robot_mass`], as for the
//! robot LSTM); k_d, k_s, c_r, c_v and ρ² are identified by least squares from push-free runs or runs with a measured push (`trainer identify-platform`).
//! f32, no allocation, `no_std`.
//!
//! Invalid input (a module channel missing, a value NaN or ±∞ or beyond [`MAX_ABS_RPM`],
//! [`MAX_ABS_CURRENT_A`], [`MAX_ABS_ANGLE_RAD`], no mass configured, or a result that is not
//! finite): the estimate is flagged `INVALID_INPUT` with NaN numbers and the state is left as
//! it was — one absurd sample never poisons the filters.
//! A sequence gap is taken as one sample period (the filters are not stretched).

use pushsense_shared::estimate_flags;
use pushsense_shared::platform_table::{self, PlatformParams, PlatformTableError};
use pushsense_shared::{MotorRole, MotorSample, Push};

/// Standard gravity, m/s².
const G: f32 = 9.806_65;
/// Below this speed (m/s) the rolling resistance fades linearly to 0 (no direction at rest).
const ROLLING_FADE_M_S: f32 = 0.05;
/// Largest drive speed taken, rpm (far above any robot's drive).
pub const MAX_ABS_RPM: f32 = 100_000.0;
/// Largest motor current taken, A.
pub const MAX_ABS_CURRENT_A: f32 = 10_000.0;
/// Largest IMU acceleration taken, m/s² (beyond: the wheels' acceleration is used).
pub const MAX_ABS_ACCEL_M_S2: f32 = 100.0;
/// Largest steer angle taken, rad (an encoder reports (−π, π]; a few turns are tolerated).
pub const MAX_ABS_ANGLE_RAD: f32 = 4.0 * core::f32::consts::PI;

/// The platform observer over a validated parameter table.
#[derive(Debug, Clone)]
pub struct PlatformObserver {
    params: PlatformParams,
    id: u32,
    mass_kg: f32,
    /// Low-passed platform velocity (vx, vy, ω).
    velocity: [f32; 3],
    /// Low-passed push (fx, fy, τ).
    output: [f32; 3],
    started: bool,
}

/// `cos θ`, `sin θ` with the same bits on every target.
fn cos_sin(theta: f32) -> (f32, f32) {
    (micromath::F32Ext::cos(theta), micromath::F32Ext::sin(theta))
}

impl PlatformObserver {
    /// An observer from a table's bytes (validated), identified by the table's checksum.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, PlatformTableError> {
        let table = platform_table::decode(bytes)?;
        Ok(Self::new(table.body.params, table.checksum))
    }

    /// An observer over `params` (assumed valid: [`platform_table::PlatformBody::validate`]),
    /// reporting `id` as its `model_id`; no mass configured yet.
    pub fn new(params: PlatformParams, id: u32) -> Self {
        PlatformObserver {
            params,
            id,
            mass_kg: f32::NAN,
            velocity: [0.0; 3],
            output: [0.0; 3],
            started: false,
        }
    }

    /// This observer configured with the robot's mass (kg); unset, every sample is invalid.
    pub fn with_robot_mass(mut self, kg: f32) -> Self {
        self.mass_kg = kg;
        self
    }

    /// The parameters.
    pub fn params(&self) -> &PlatformParams {
        &self.params
    }

    /// The table checksum reported as `model_id`.
    pub fn id(&self) -> u32 {
        self.id
    }

    /// Forgets the filters (a publisher restart).
    pub fn reset(&mut self) {
        self.velocity = [0.0; 3];
        self.output = [0.0; 3];
        self.started = false;
    }

    /// The platform velocity `(vx, vy, ω)` and the tyre forces' sum and moment
    /// `(Σ F_x, Σ F_y, Σ (r × F)_z)` of a sample; `None` if a module is missing or a value is
    /// not finite or beyond its bound.
    pub fn kinematics(&self, sample: &MotorSample) -> Option<([f32; 3], [f32; 3])> {
        let p = &self.params;
        let mut u = [[0f32; 2]; 2];
        let mut force = [0f32; 3];
        for (module, u) in u.iter_mut().enumerate() {
            let drive = sample.robot_channel(module, MotorRole::Drive)?;
            let steer = sample.robot_channel(module, MotorRole::Steer)?;
            let values = [
                steer.angle_rad,
                drive.speed_rpm,
                drive.motor_current_a,
                steer.motor_current_a,
            ];
            let bounds = [
                MAX_ABS_ANGLE_RAD,
                MAX_ABS_RPM,
                MAX_ABS_CURRENT_A,
                MAX_ABS_CURRENT_A,
            ];
            if values
                .iter()
                .zip(bounds)
                .any(|(v, b)| !v.is_finite() || v.abs() > b)
            {
                return None;
            }
            let (c, s) = cos_sin(steer.angle_rad);
            let speed = drive.speed_rpm * (core::f32::consts::TAU / 60.0) * p.wheel_radius_m
                / p.drive_gear_ratio;
            *u = [speed * c, speed * s];
            let along = p.drive_force_n_per_a * drive.motor_current_a;
            let across = p.steer_force_n_per_a * steer.motor_current_a;
            let f = [along * c - across * s, along * s + across * c];
            let r = p.modules_m[module];
            force[0] += f[0];
            force[1] += f[1];
            force[2] += r[0] * f[1] - r[1] * f[0];
        }
        // u_i = v + ω·(−y_i, x_i): ω from the difference, v from the mean.
        let (r0, r1) = (p.modules_m[0], p.modules_m[1]);
        let d = [-(r0[1] - r1[1]), r0[0] - r1[0]];
        let du = [u[0][0] - u[1][0], u[0][1] - u[1][1]];
        let omega = (du[0] * d[0] + du[1] * d[1]) / (d[0] * d[0] + d[1] * d[1]);
        let centre = [(r0[0] + r1[0]) / 2.0, (r0[1] + r1[1]) / 2.0];
        let mean = [(u[0][0] + u[1][0]) / 2.0, (u[0][1] + u[1][1]) / 2.0];
        let v = [mean[0] + omega * centre[1], mean[1] - omega * centre[0]];
        Some(([v[0], v[1], omega], force))
    }

    /// One sample: the push `(fx, fy)` and yaw torque, flags `INVALID_INPUT` when it cannot be
    /// estimated (state untouched): a signal missing or out of bounds, no mass, a channel
    /// flagged `DRIVE_FAULT`.
    pub fn push(&mut self, sample: &MotorSample) -> Push {
        let m = self.mass_kg;
        let Some((now, force)) = self
            .kinematics(sample)
            .filter(|_| m.is_finite() && m > 0.0 && !sample.drive_fault())
        else {
            return Push::none(estimate_flags::INVALID_INPUT);
        };
        let p = &self.params;
        let dt = 1.0 / p.sample_rate_hz;
        // The new state is computed aside and kept only if every number is finite.
        let mut velocity = if self.started { self.velocity } else { now };
        // Filtered derivative: rate = ω_c·(x − x_f); x_f += rate·dt.
        let wc = core::f32::consts::TAU * p.velocity_filter_hz;
        let mut rate = [0f32; 3];
        for ((r, f), x) in rate.iter_mut().zip(&mut velocity).zip(now) {
            *r = wc * (x - *f);
            *f += *r * dt;
        }
        let [vx, vy, omega] = velocity;
        let imu = [sample.imu.accel_x_m_s2, sample.imu.accel_y_m_s2];
        let accel = if imu.iter().all(|a| a.abs() <= MAX_ABS_ACCEL_M_S2) {
            imu
        } else {
            [rate[0] - omega * vy, rate[1] + omega * vx]
        };
        let speed = pushsense_shared::hypot(vx, vy);
        let rolling = p.rolling_coefficient * m * G * (speed / ROLLING_FADE_M_S).min(1.0);
        let dir = if speed > 0.0 {
            [vx / speed, vy / speed]
        } else {
            [0.0, 0.0]
        };
        let raw = [
            m * accel[0] - force[0] + rolling * dir[0] + p.viscous_n_s_per_m * vx,
            m * accel[1] - force[1] + rolling * dir[1] + p.viscous_n_s_per_m * vy,
            m * p.yaw_gyration_m2 * rate[2] - force[2],
        ];
        let alpha = p.output_alpha();
        let mut output = self.output;
        for (o, x) in output.iter_mut().zip(raw) {
            *o += alpha * (x - *o);
        }
        if !velocity.iter().chain(&output).all(|v| v.is_finite()) {
            return Push::none(estimate_flags::INVALID_INPUT);
        }
        (self.velocity, self.output, self.started) = (velocity, output, true);
        let [fx, fy, tz] = output;
        Push::vector(fx, fy, tz, 0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pushsense_shared::MotorChannel;

    fn params() -> PlatformParams {
        PlatformParams {
            modules_m: [[0.3, 0.2], [-0.3, -0.2]],
            wheel_radius_m: 0.075,
            drive_gear_ratio: 5.0,
            drive_force_n_per_a: 10.0,
            steer_force_n_per_a: -40.0,
            rolling_coefficient: 0.0,
            viscous_n_s_per_m: 0.0,
            yaw_gyration_m2: 0.09,
            velocity_filter_hz: 20.0,
            output_filter_hz: 50.0,
            sample_rate_hz: 1000.0,
        }
    }

    /// Both modules steered to `theta`, wheels at `rpm`, drive and steer currents as given.
    fn sample(theta: f32, rpm: f32, drive_a: f32, steer_a: f32) -> MotorSample {
        MotorSample::two_modules(0, 0, |_, role| {
            let drive = role == MotorRole::Drive;
            MotorChannel {
                speed_rpm: if drive { rpm } else { 0.0 },
                motor_current_a: if drive { drive_a } else { steer_a },
                angle_rad: theta,
                ..MotorChannel::default()
            }
        })
    }

    #[test]
    fn a_robot_held_still_reads_the_push_against_its_tyre_forces() {
        // Standing, wheels along +y: the tyres hold 2 × 5 A · 10 N/A = 100 N along the wheel
        // (+y) and 2 × 0.5 A · −40 N/A = −40 N across it (θ + 90° is −x, so +40 N along x).
        let mut o = PlatformObserver::new(params(), 7).with_robot_mass(80.0);
        let half_pi = core::f32::consts::FRAC_PI_2;
        let mut last = Push::none(0);
        for _ in 0..500 {
            last = o.push(&sample(half_pi, 0.0, 5.0, 0.5));
        }
        // Once the filters settle, the push balances them: (−40, −100).
        assert!((last.force_x_n + 40.0).abs() < 0.5, "{last:?}");
        assert!((last.force_y_n + 100.0).abs() < 0.5, "{last:?}");
        assert_eq!(last.flags, 0);
    }

    #[test]
    fn an_imus_acceleration_replaces_the_wheels_where_it_is_sound() {
        // The wheels stand still but the IMU reads 0.5 m/s² along x (the robot slides, say):
        // the push along x is m·a − Σ F = 80 · 0.5 − 40 = 0. An IMU value that is not finite or
        // beyond the bound leaves the wheels' acceleration (0 here).
        let half_pi = core::f32::consts::FRAC_PI_2;
        let imu = |ax: f32| pushsense_shared::Imu {
            accel_x_m_s2: ax,
            accel_y_m_s2: 0.0,
            ..pushsense_shared::Imu::NONE
        };
        for (ax, want_x) in [(0.5, 0.0), (f32::NAN, -40.0), (1e3, -40.0)] {
            let mut o = PlatformObserver::new(params(), 7).with_robot_mass(80.0);
            let mut last = Push::none(0);
            for _ in 0..500 {
                last = o.push(&sample(half_pi, 0.0, 5.0, 0.5).with_imu(imu(ax)));
            }
            assert!((last.force_x_n - want_x).abs() < 0.5, "IMU {ax}: {last:?}");
            assert!((last.force_y_n + 100.0).abs() < 0.5, "IMU {ax}: {last:?}");
            assert_eq!(last.flags, 0);
        }
    }

    #[test]
    fn an_absurd_but_finite_sample_is_refused_and_leaves_the_filters_alone() {
        // Regression (fuzzing/regressions/session-c4f5f641.bin): finite values whose products
        // overflow made the output NaN with no flag, and every later estimate NaN too.
        let mut o = PlatformObserver::new(params(), 7).with_robot_mass(80.0);
        let mut clean = o.clone();
        for _ in 0..50 {
            o.push(&sample(0.3, 600.0, 1.0, 0.2));
            clean.push(&sample(0.3, 600.0, 1.0, 0.2));
        }
        for bad in [
            sample(0.3, 3.0e38, 1.0, 0.2),
            sample(0.3, 600.0, 3.0e38, 0.2),
            sample(0.3, 600.0, 1.0, -3.0e38),
            sample(1.0e9, 600.0, 1.0, 0.2),
            sample(0.3, MAX_ABS_RPM * 1.01, 1.0, 0.2),
        ] {
            let e = o.push(&bad);
            assert_eq!(e.flags, estimate_flags::INVALID_INPUT, "{bad:?}");
            assert!(e.force_x_n.is_nan());
        }
        // Big currents within the bounds: an overflow-free, finite estimate.
        let mut big = PlatformObserver::new(params(), 7).with_robot_mass(80.0);
        let e = big.push(&sample(
            0.3,
            MAX_ABS_RPM,
            MAX_ABS_CURRENT_A,
            MAX_ABS_CURRENT_A,
        ));
        assert!(e.force_x_n.is_finite() && e.flags == 0, "{e:?}");
        let (a, b) = (
            o.push(&sample(0.3, 600.0, 1.0, 0.2)),
            clean.push(&sample(0.3, 600.0, 1.0, 0.2)),
        );
        assert_eq!(a, b, "the refused samples left the state as it was");
    }

    #[test]
    fn steady_driving_without_current_is_no_push_and_bad_input_or_a_fault_is_refused() {
        let mut o = PlatformObserver::new(params(), 7).with_robot_mass(80.0);
        for _ in 0..300 {
            let e = o.push(&sample(0.3, 600.0, 0.0, 0.0));
            assert!(e.force_n < 1e-3, "{e:?}");
        }
        let before = o.clone();
        let e = o.push(&sample(f32::NAN, 600.0, 0.0, 0.0));
        assert_eq!(e.flags, estimate_flags::INVALID_INPUT);
        assert_eq!(o.output, before.output);
        assert_eq!(o.velocity, before.velocity);
        let mut faulted = sample(0.3, 600.0, 0.0, 0.0);
        faulted.channels[1].flags |= pushsense_shared::motor_flags::DRIVE_FAULT;
        assert_eq!(o.push(&faulted).flags, estimate_flags::INVALID_INPUT);
        assert_eq!(o.velocity, before.velocity);
        let mut unset = PlatformObserver::new(params(), 7);
        assert_eq!(
            unset.push(&sample(0.0, 0.0, 0.0, 0.0)).flags,
            estimate_flags::INVALID_INPUT
        );
        let single = MotorSample::single(0, 0, MotorChannel::default());
        assert_eq!(o.push(&single).flags, estimate_flags::INVALID_INPUT);
    }

    #[test]
    fn kinematics_recover_a_turning_platform() {
        // v = (1, 0), ω = 0.5: module i moves at v + ω × r_i; wheels steered along it.
        let o = PlatformObserver::new(params(), 7);
        let p = params();
        let mut chans = [MotorChannel::default(); 4];
        for (i, r) in p.modules_m.iter().enumerate() {
            let u = [1.0 - 0.5 * r[1], 0.5 * r[0]];
            let speed = pushsense_shared::hypot(u[0], u[1]);
            let rpm = speed / p.wheel_radius_m * p.drive_gear_ratio * 60.0 / core::f32::consts::TAU;
            chans[2 * i] = MotorChannel {
                speed_rpm: rpm,
                motor_current_a: 0.0,
                role: MotorRole::Drive as u8,
                module: i as u8,
                ..MotorChannel::default()
            };
            chans[2 * i + 1] = MotorChannel {
                angle_rad: u[1].atan2(u[0]),
                motor_current_a: 0.0,
                role: MotorRole::Steer as u8,
                module: i as u8,
                ..MotorChannel::default()
            };
        }
        let (v, _) = o.kinematics(&MotorSample::robot(0, 0, &chans)).unwrap();
        assert!(
            (v[0] - 1.0).abs() < 2e-3 && v[1].abs() < 2e-3 && (v[2] - 0.5).abs() < 5e-3,
            "{v:?}"
        );
    }
}
