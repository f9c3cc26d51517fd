//! One robot run: the platform, its swerve modules' four motor drives, tyres, casters,
//! pushes and velocity command, sampled at the sample rate. See [`crate::robot`] for the
//! model.

use pushsense_shared::robot::{
    MotorDraw, PlatformVelocity, RobotRunParameters, VectorPush, wrap_angle,
};
use pushsense_shared::{Imu, MotorChannel, MotorRole, PlatformTruth, motor_flags};

use crate::drive::{Drive, DriveStart, DriveTick, RAD_S_TO_RPM, StepSums};
use crate::params::DriveParams;
use crate::rng::DatasetRng;
use crate::robot::params::{Point, RobotParams};
use crate::robot::person::Hand;
use crate::robot::scenario::{IMU_NOISE, imu_stream};
use crate::sim::{Fidelity, Sampling, SimError, check_periods};

/// Standard gravity, m/s².
const GRAVITY_M_S2: f64 = 9.81;
/// Speed over which rolling resistance is smoothed through zero, m/s.
const ROLLING_SMOOTHING_M_S: f64 = 0.01;
/// Module speed below which inverse kinematics keeps the module's angle (standing), m/s.
const STANDING_M_S: f64 = 1e-3;

/// Everything one robot run needs.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotRunConfig {
    /// The robot.
    pub robot: RobotParams,
    /// Fidelity.
    pub fidelity: Fidelity,
    /// Integrator step, s.
    pub step_s: f64,
    /// Samples per second.
    pub sample_rate_hz: f64,
    /// Samples to produce.
    pub samples: usize,
    /// Discarded settling time before sample 0, s.
    pub settle_s: f64,
    /// Sample representation.
    pub sampling: Sampling,
    /// The run's drawn parameters.
    pub run: RobotRunParameters,
}

/// One sample of a robot run (f64; datasets and messages store f32).
#[derive(Debug, Clone, PartialEq)]
pub struct RobotSample {
    /// Per motor in channel order (module 0 drive, module 0 steer, …): what its drive
    /// measured, with role, module and (steer) encoder angle. The motor current is the
    /// conducting pair's, signed as the torque it makes (positive: turning the motor
    /// forward).
    pub channels: Vec<MotorChannel>,
    /// The velocity command in force (mean over the sample).
    pub command: PlatformVelocity,
    /// The push, motion and pose (mean over the sample; pose at its end).
    pub platform: PlatformTruth,
    /// Per motor, the mean load torque on its shaft from the robot (tyre, trail, bearing,
    /// rolling resistance, noise; without the drive's own friction), N·m.
    pub load_nm: Vec<f64>,
    /// Per module, the mean tyre force on the platform in the robot frame, N.
    pub tyre_force_n: Vec<[f64; 2]>,
    /// Sum of every external force on the platform (tyres, casters, pushes) over the sample,
    /// world frame, N·s.
    pub impulse_n_s: [f64; 2],
    /// Sum of every external yaw torque about the centre of mass over the sample, N·m·s.
    pub angular_impulse_nm_s: f64,
    /// The robot's IMU.
    pub imu: Imu,
}

impl RobotSample {
    /// The motor channels with `flags` added to each.
    pub fn channels_with(&self, flags: u32) -> Vec<MotorChannel> {
        self.channels
            .iter()
            .map(|c| MotorChannel {
                flags: c.flags | flags,
                ..*c
            })
            .collect()
    }

    /// The truth of the sample: its push vector's magnitude as the external force and
    /// label, the drive motors' summed load torque.
    pub fn truth(&self) -> pushsense_shared::Truth {
        let p = &self.platform;
        let force = p.force_x_n.hypot(p.force_y_n);
        let load: f64 = self.load_nm.iter().step_by(2).sum();
        pushsense_shared::Truth {
            external_force_n: force,
            load_torque_nm: load as f32,
            noise_torque_nm: f32::NAN,
            label_n: force,
        }
    }
}

/// The platform: a rigid body in the plane, integrated in the world frame.
#[derive(Debug, Clone, Copy)]
struct Body {
    /// Centre of mass, world, m.
    pos: [f64; 2],
    /// Heading, rad.
    yaw: f64,
    /// Velocity of the centre of mass, world, m/s.
    vel: [f64; 2],
    /// Yaw rate, rad/s.
    yaw_rate: f64,
    /// `(sin, cos)` of `yaw`.
    sin_cos: (f64, f64),
}

impl Default for Body {
    fn default() -> Self {
        Self {
            pos: [0.0; 2],
            yaw: 0.0,
            vel: [0.0; 2],
            yaw_rate: 0.0,
            sin_cos: (0.0, 1.0),
        }
    }
}

impl Body {
    fn set_yaw(&mut self, yaw: f64) {
        self.yaw = yaw;
        self.sin_cos = yaw.sin_cos();
    }

    /// Turns the heading by `d` (one tick's yaw), updating its sine and cosine by rotation.
    fn turn(&mut self, d: f64) {
        self.yaw += d;
        self.sin_cos = rotated(self.sin_cos, d, self.yaw);
    }

    /// World → robot frame rotation of `v`.
    fn world_to_body(&self, v: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.sin_cos;
        [c * v[0] + s * v[1], -s * v[0] + c * v[1]]
    }

    /// Robot → world frame rotation of `v`.
    fn body_to_world(&self, v: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.sin_cos;
        [c * v[0] - s * v[1], s * v[0] + c * v[1]]
    }
}

/// One swerve module's state besides its motors.
#[derive(Debug, Clone, Copy, Default)]
struct Module {
    /// Steer axis relative to the centre of mass, robot frame, m.
    axis: [f64; 2],
    /// Normal load, N.
    normal_n: f64,
    /// Module angle (unwrapped), rad.
    angle: f64,
    /// The wheel's heading and its left at `angle` (robot frame unit vectors).
    e_w: [f64; 2],
    e_l: [f64; 2],
    /// The unit vector of `target`.
    target_dir: [f64; 2],
    /// The signed wheel (ground) speed the inverse kinematics asks for, m/s.
    wheel_speed: f64,
    /// The angle the inverse kinematics last asked for (unwrapped), rad.
    target: f64,
    /// Tyre slip displacement (longitudinal, lateral), m.
    slip_m: [f64; 2],
}

/// The unit vectors of the wheel's heading and its left at module angle `angle`.
fn heading(angle: f64) -> ([f64; 2], [f64; 2]) {
    let (s, c) = angle.sin_cos();
    ([c, s], [-s, c])
}

/// `(sin, cos)` of `angle`, from `(sin, cos)` of `angle − d`: rotated by the 5th-order
/// Taylor sine and cosine of `d` and renormalised (exact to ~1e-16 for the per-tick turns
/// here, |d| ≤ 0.01 rad; larger turns take `sin_cos` of `angle`).
fn rotated((s, c): (f64, f64), d: f64, angle: f64) -> (f64, f64) {
    if d.abs() > 0.01 {
        return angle.sin_cos();
    }
    let d2 = d * d;
    let sd = d * (1.0 - d2 * (1.0 / 6.0) * (1.0 - d2 * (1.0 / 20.0)));
    let cd = 1.0 - d2 * 0.5 * (1.0 - d2 * (1.0 / 12.0));
    let (s1, c1) = (s * cd + c * sd, c * cd - s * sd);
    let k = 1.5 - 0.5 * (s1 * s1 + c1 * c1);
    (k * s1, k * c1)
}

/// A smooth sign: `x / √(1 + x²)`, odd, ±1 at ±∞, slope 1 at 0 (cheaper than `tanh`).
fn smooth_sign(x: f64) -> f64 {
    x / (1.0 + x * x).sqrt()
}

fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

/// `ω ẑ × r`.
fn cross_z(w: f64, r: [f64; 2]) -> [f64; 2] {
    [-w * r[1], w * r[0]]
}

/// `r × f` (z component).
fn moment(r: [f64; 2], f: [f64; 2]) -> f64 {
    r[0] * f[1] - r[1] * f[0]
}

/// The trapezoid factor (0..1) of a push at time `t`.
fn push_ramp(p: &VectorPush, t: f64) -> f64 {
    let end = p.start_s + p.duration_s;
    if p.rise_s > 0.0 {
        ((t - p.start_s).min(end - t) / p.rise_s).clamp(0.0, 1.0)
    } else if t >= p.start_s && t < end {
        1.0
    } else {
        0.0
    }
}

/// The pushes at time `t` (each with the `(sin, cos)` of its angle): force (robot frame)
/// and the points' moments, summed, as `(force, torque about the robot origin, torque about
/// the centre of mass com)`.
fn push_load(pushes: &[(VectorPush, (f64, f64))], t: f64, com: [f64; 2]) -> ([f64; 2], f64, f64) {
    let (mut f, mut tau_origin, mut tau_com) = ([0.0; 2], 0.0, 0.0);
    for &(ref p, (s, c)) in pushes {
        let k = push_ramp(p, t);
        if k == 0.0 {
            continue;
        }
        let fp = [k * p.peak_n * c, k * p.peak_n * s];
        let at = [p.point_x_m, p.point_y_m];
        f[0] += fp[0];
        f[1] += fp[1];
        tau_origin += moment(at, fp) + k * p.torque_z_nm;
        tau_com += moment([at[0] - com[0], at[1] - com[1]], fp) + k * p.torque_z_nm;
    }
    (f, tau_origin, tau_com)
}

/// The velocity command at time `t` from `initial` and its changes (steps or ramps).
pub fn command_at(run: &RobotRunParameters, t: f64) -> PlatformVelocity {
    let lerp = |a: PlatformVelocity, b: PlatformVelocity, k: f64| PlatformVelocity {
        vel_x_m_s: a.vel_x_m_s + (b.vel_x_m_s - a.vel_x_m_s) * k,
        vel_y_m_s: a.vel_y_m_s + (b.vel_y_m_s - a.vel_y_m_s) * k,
        yaw_rate_rad_s: a.yaw_rate_rad_s + (b.yaw_rate_rad_s - a.yaw_rate_rad_s) * k,
    };
    let at = |from: PlatformVelocity, s: &pushsense_shared::robot::VelocityStep, t: f64| {
        if s.ramp_s > 0.0 {
            lerp(from, s.velocity, ((t - s.t_s) / s.ramp_s).clamp(0.0, 1.0))
        } else {
            s.velocity
        }
    };
    let mut current = run.initial;
    let mut last: Option<&pushsense_shared::robot::VelocityStep> = None;
    for s in run.commands.iter().take_while(|s| s.t_s <= t) {
        if let Some(prev) = last {
            current = at(current, prev, s.t_s);
        }
        last = Some(s);
    }
    last.map_or(current, |s| at(current, s, t))
}

/// Static normal loads of the contacts `points` (relative to the centre of mass) carrying
/// `weight_n`: the minimum-norm loads with force and moment balance. `None` if a contact
/// would have to pull (the centre of mass is outside the support) or the points are
/// collinear.
pub fn normal_loads(points: &[[f64; 2]], weight_n: f64) -> Option<Vec<f64>> {
    // A = [1; x; y] (3 × n); N = Aᵀ (A Aᵀ)⁻¹ (W, 0, 0).
    let mut m = [[0.0; 3]; 3];
    for p in points {
        let a = [1.0, p[0], p[1]];
        for i in 0..3 {
            for j in 0..3 {
                m[i][j] += a[i] * a[j];
            }
        }
    }
    let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    if det.abs() < 1e-12 {
        return None;
    }
    // First column of the inverse (b = W·e₀).
    let col = [
        (m[1][1] * m[2][2] - m[1][2] * m[2][1]) / det,
        -(m[1][0] * m[2][2] - m[1][2] * m[2][0]) / det,
        (m[1][0] * m[2][1] - m[1][1] * m[2][0]) / det,
    ];
    let loads: Vec<f64> = points
        .iter()
        .map(|p| weight_n * (col[0] + col[1] * p[0] + col[2] * p[1]))
        .collect();
    loads.iter().all(|&n| n > 0.0).then_some(loads)
}

/// Reciprocals used every tick (multiplying is cheaper than dividing).
#[derive(Debug, Clone, Copy)]
struct Reciprocals {
    gear: f64,
    steer_gear: f64,
    radius: f64,
    mass: f64,
    yaw_inertia: f64,
    stribeck: f64,
    smoothing: f64,
}

/// Per-sample sums.
#[derive(Debug, Clone, Default)]
struct SampleSums {
    motors: Vec<StepSums>,
    load: Vec<f64>,
    tyre: Vec<[f64; 2]>,
    command: [f64; 3],
    force: [f64; 3],
    velocity: [f64; 3],
    impulse: [f64; 2],
    /// Every external force on the platform over the sample in the (turning) robot frame,
    /// N·s: the IMU's acceleration × mass × sample period.
    body_impulse: [f64; 2],
    angular_impulse: f64,
    traction: f64,
}

/// A robot run in progress: call [`RobotSimulation::next_sample`] until it returns `None`.
#[derive(Debug, Clone)]
pub struct RobotSimulation {
    drives: Vec<Drive>,
    params: RobotParams,
    run: RobotRunParameters,
    /// The run's pushes with the `(sin, cos)` of their angles.
    pushes: Vec<(VectorPush, (f64, f64))>,
    /// The run's people's hands.
    hands: Vec<Hand>,
    rng: DatasetRng,
    /// The IMU's noise ([`crate::robot::scenario::imu_stream`]).
    imu_rng: DatasetRng,
    switching: bool,
    sampling: Sampling,
    ticks_per_sample: usize,
    samples: usize,
    produced: usize,
    tick: i64,
    period_s: f64,
    body: Body,
    modules: Vec<Module>,
    casters: Vec<([f64; 2], f64)>,
    com: [f64; 2],
    mass: f64,
    yaw_inertia: f64,
    inv: Reciprocals,
    noise_a: f64,
    noise_b: f64,
    noise_nm: Vec<f64>,
    external: Option<PlatformVelocity>,
    command: PlatformVelocity,
    /// The command the modules' targets were computed for.
    ik_command: Option<PlatformVelocity>,
    sums: SampleSums,
    last_load: Vec<f64>,
    /// Wall time spent in the motors' plant steps, when timed ([`Self::time_motor_steps`]).
    motor_step_time: Option<std::time::Duration>,
}

/// A motor's drive parameters with its drawn tolerances and the run's battery charge.
fn with_draw(p: &DriveParams, d: &MotorDraw, state_of_charge: Option<f64>) -> DriveParams {
    DriveParams {
        phase_resistance_ohm: p.phase_resistance_ohm * d.resistance_scale,
        flux_linkage_wb: p.flux_linkage_wb * d.flux_scale,
        rotor_inertia_kg_m2: p.rotor_inertia_kg_m2 * d.inertia_scale,
        foc: crate::foc::FocParams {
            state_of_charge: state_of_charge.unwrap_or(p.foc.state_of_charge),
            ..p.foc
        },
        ..*p
    }
}

impl RobotSimulation {
    /// Sets up a run at the steady state of its initial command and simulates (and
    /// discards) the settling time; `rng` continues the run's stream.
    pub fn new(config: &RobotRunConfig, rng: DatasetRng) -> Result<Self, SimError> {
        let robot = &config.robot;
        robot
            .validate()
            .map_err(|(name, why)| SimError::Robot(name, why))?;
        let run = config.run.clone();
        let n = robot.modules.len();
        if run.motors.len() != 2 * n {
            return Err(SimError::Robot(
                "motors".into(),
                format!("{} motor draws for {n} modules", run.motors.len()),
            ));
        }
        let com = [run.com_x_m, run.com_y_m];
        let rel = |p: &Point| [p.x_m - com[0], p.y_m - com[1]];
        let contacts: Vec<[f64; 2]> = robot
            .modules
            .iter()
            .chain(&robot.casters)
            .map(rel)
            .collect();
        let weight = run.mass_kg * GRAVITY_M_S2;
        let loads = normal_loads(&contacts, weight).ok_or_else(|| {
            SimError::Robot(
                "com_x_m".into(),
                "the centre of mass is outside the support of the wheels and casters".into(),
            )
        })?;
        let h = config.step_s;
        let sample_s = 1.0 / config.sample_rate_hz;
        let mut drives = Vec::with_capacity(2 * n);
        let mut modules = Vec::with_capacity(n);
        let mut steps = None;
        let initial = run.initial;
        for (k, axis) in robot.modules.iter().enumerate() {
            let m_axis = rel(axis);
            let v = module_velocity(initial, [axis.x_m, axis.y_m]);
            let speed = v[0].hypot(v[1]);
            let angle = if speed > STANDING_M_S {
                v[1].atan2(v[0])
            } else {
                0.0
            };
            let normal = loads[k];
            for (role, base) in [(0, &robot.drive), (1, &robot.steer)] {
                let p = with_draw(base, &run.motors[2 * k + role], run.state_of_charge);
                let (per_tick, per_pwm, ticks) = check_periods(&p, h, sample_s)?;
                steps = Some((per_tick, ticks));
                let (w0, load0) = if role == 0 {
                    let wheel = speed / p.wheel_radius_m;
                    let rolling =
                        run.wheel_rolling_resistance * normal * p.wheel_radius_m / p.gear_ratio;
                    (wheel * p.gear_ratio, rolling)
                } else {
                    (0.0, 0.0)
                };
                let start = DriveStart {
                    step_s: h,
                    steps_per_tick: per_tick,
                    steps_per_pwm: per_pwm,
                    units_per_step: 1,
                    friction: (0.0, 0.0),
                    speed_rad_s: w0,
                    angle_turns: run.motors[2 * k + role].initial_angle_turns,
                    load_nm: load0,
                };
                drives.push(Drive::new(&p, &start, true));
            }
            let (e_w, e_l) = heading(angle);
            modules.push(Module {
                axis: m_axis,
                normal_n: normal,
                angle,
                e_w,
                e_l,
                target: angle,
                target_dir: e_w,
                wheel_speed: 0.0,
                slip_m: [0.0; 2],
            });
        }
        let (_, ticks_per_sample) = steps.unwrap_or((1, 1));
        let casters = robot
            .casters
            .iter()
            .zip(&loads[n..])
            .map(|(p, &load)| (rel(p), load))
            .collect();
        let period_s = 1.0 / robot.drive.control_hz;
        let noise_a = if run.noise_bandwidth_hz > 0.0 {
            (-core::f64::consts::TAU * run.noise_bandwidth_hz * period_s).exp()
        } else {
            0.0
        };
        let noise_b = run.noise_std_nm * (1.0 - noise_a * noise_a).sqrt();
        let mut rng = rng;
        let noise_nm = (0..n).map(|_| run.noise_std_nm * rng.gaussian()).collect();
        // The centre of mass moves with the origin's velocity plus ω × com.
        let v0 = [initial.vel_x_m_s, initial.vel_y_m_s];
        let w0 = cross_z(initial.yaw_rate_rad_s, com);
        let body = Body {
            vel: [v0[0] + w0[0], v0[1] + w0[1]],
            yaw_rate: initial.yaw_rate_rad_s,
            ..Body::default()
        };
        let motors = 2 * n;
        let mut sim = Self {
            drives,
            params: robot.clone(),
            rng,
            imu_rng: imu_stream(run.seed, IMU_NOISE),
            switching: config.fidelity == Fidelity::Switching,
            sampling: config.sampling,
            ticks_per_sample,
            samples: config.samples,
            produced: 0,
            tick: -((config.settle_s / period_s).round() as i64),
            period_s,
            body,
            modules,
            casters,
            com,
            mass: run.mass_kg,
            yaw_inertia: run.yaw_inertia_kg_m2,
            inv: Reciprocals {
                gear: 1.0 / robot.drive.gear_ratio,
                steer_gear: 1.0 / robot.steer.gear_ratio,
                radius: 1.0 / robot.drive.wheel_radius_m,
                mass: 1.0 / run.mass_kg,
                yaw_inertia: 1.0 / run.yaw_inertia_kg_m2,
                stribeck: 1.0 / robot.steer_stribeck_rad_s,
                smoothing: 1.0 / robot.steer_friction_smoothing_rad_s,
            },
            noise_a,
            noise_b,
            noise_nm,
            external: None,
            command: initial,
            ik_command: None,
            sums: SampleSums {
                motors: vec![StepSums::default(); motors],
                load: vec![0.0; motors],
                tyre: vec![[0.0; 2]; n],
                ..SampleSums::default()
            },
            last_load: vec![0.0; motors],
            motor_step_time: None,
            pushes: run
                .pushes
                .iter()
                .map(|p| (*p, p.angle_deg.to_radians().sin_cos()))
                .collect(),
            hands: run.people.iter().copied().map(Hand::new).collect(),
            run,
        };
        while sim.tick < 0 {
            sim.control_tick();
        }
        // Sample 0 starts at the world origin, heading 0.
        sim.body.vel = sim.body.world_to_body(sim.body.vel);
        sim.body.set_yaw(0.0);
        sim.body.pos = sim.com; // the robot origin at the world origin
        sim.reset_sums();
        Ok(sim)
    }

    /// Replaces the scenario's command timeline by `command` from now on (a live
    /// `cmd_vel`); `None` returns to the timeline.
    pub fn set_external_command(&mut self, command: Option<PlatformVelocity>) {
        self.external = command;
    }

    /// Starts timing the motors' plant steps (for the benchmark's per-component cost; the
    /// clock reads cost a little).
    pub fn time_motor_steps(&mut self) {
        self.motor_step_time = Some(std::time::Duration::ZERO);
    }

    /// Time spent in the motors' plant steps since [`Self::time_motor_steps`], s.
    pub fn motor_step_s(&self) -> f64 {
        self.motor_step_time.map_or(0.0, |d| d.as_secs_f64())
    }

    /// What was drawn for this run.
    pub fn run_parameters(&self) -> &RobotRunParameters {
        &self.run
    }

    /// Number of swerve modules.
    pub fn modules(&self) -> usize {
        self.modules.len()
    }

    /// Platform mass, kg.
    pub fn mass_kg(&self) -> f64 {
        self.mass
    }

    /// Yaw inertia about the centre of mass, kg·m².
    pub fn yaw_inertia_kg_m2(&self) -> f64 {
        self.yaw_inertia
    }

    /// Velocity of the centre of mass (world frame) and yaw rate now.
    pub fn com_velocity(&self) -> ([f64; 2], f64) {
        (self.body.vel, self.body.yaw_rate)
    }

    fn reset_sums(&mut self) {
        let s = &mut self.sums;
        s.motors.iter_mut().for_each(|m| *m = StepSums::default());
        s.load.iter_mut().for_each(|x| *x = 0.0);
        s.tyre.iter_mut().for_each(|x| *x = [0.0; 2]);
        s.command = [0.0; 3];
        s.force = [0.0; 3];
        s.velocity = [0.0; 3];
        s.impulse = [0.0; 2];
        s.body_impulse = [0.0; 2];
        s.angular_impulse = 0.0;
        s.traction = 0.0;
    }

    /// Simulates one sample period and returns its sample, or `None` after the last.
    pub fn next_sample(&mut self) -> Option<RobotSample> {
        if self.produced == self.samples {
            return None;
        }
        self.reset_sums();
        for _ in 0..self.ticks_per_sample {
            self.control_tick();
        }
        self.produced += 1;
        let imu = self.imu_reading();
        Some(self.finish_sample(imu))
    }

    /// The IMU's reading of the sample just simulated: the centre of mass's mean acceleration
    /// in the robot frame (an accelerometer there; gravity removed, the floor level) and the
    /// mean yaw rate, each with the run's noise and the accelerometer's bias.
    fn imu_reading(&mut self) -> Imu {
        let s = &self.sums;
        let period = self.ticks_per_sample as f64 * self.period_s;
        let a = s.body_impulse.map(|j| j * self.inv.mass / period);
        let w = s.velocity[2] / self.ticks_per_sample as f64;
        let d = self.run.imu;
        let rng = &mut self.imu_rng;
        let accel_x = a[0] + d.accel_bias_x_m_s2 + d.accel_noise_m_s2 * rng.gaussian();
        let accel_y = a[1] + d.accel_bias_y_m_s2 + d.accel_noise_m_s2 * rng.gaussian();
        let yaw_rate = w + d.gyro_noise_rad_s * rng.gaussian();
        Imu {
            accel_x_m_s2: accel_x as f32,
            accel_y_m_s2: accel_y as f32,
            yaw_rate_rad_s: yaw_rate as f32,
            reserved: 0,
        }
    }

    fn finish_sample(&self, imu: Imu) -> RobotSample {
        let s = &self.sums;
        let ticks = self.ticks_per_sample as f64;
        let steps = ticks * self.drives[0].steps_per_tick() as f64;
        let mean = self.sampling == Sampling::Mean;
        let channels = self
            .drives
            .iter()
            .zip(&s.motors)
            .enumerate()
            .map(|(k, (d, m))| {
                let module = k / 2;
                let steer = k % 2 == 1;
                let (i_dc, v_dc, w, i_m) = if mean {
                    (
                        m.dc_current / steps,
                        m.dc_voltage / steps,
                        d.reported_speed_sum(m) / steps,
                        m.pair_current / steps,
                    )
                } else {
                    let (v_dc, w, i_m) = d.instantaneous();
                    (m.last_dc_current, v_dc, w, i_m)
                };
                MotorChannel {
                    dc_current_a: i_dc as f32,
                    dc_voltage_v: v_dc as f32,
                    speed_rpm: (w * RAD_S_TO_RPM) as f32,
                    motor_current_a: i_m as f32,
                    angle_rad: if steer {
                        wrap_angle(self.modules[module].angle) as f32
                    } else {
                        f32::NAN
                    },
                    flags: motor_flags::SIMULATED | d.kind_flags(),
                    role: if steer {
                        MotorRole::Steer
                    } else {
                        MotorRole::Drive
                    } as u8,
                    module: module as u8,
                    reserved: [0; 2],
                }
            })
            .collect();
        let per_tick = |x: f64| (x / ticks) as f32;
        let origin = self.origin_position();
        let platform = PlatformTruth {
            force_x_n: per_tick(s.force[0]),
            force_y_n: per_tick(s.force[1]),
            torque_z_nm: per_tick(s.force[2]),
            vel_x_m_s: per_tick(s.velocity[0]),
            vel_y_m_s: per_tick(s.velocity[1]),
            yaw_rate_rad_s: per_tick(s.velocity[2]),
            pose_x_m: origin[0] as f32,
            pose_y_m: origin[1] as f32,
            yaw_rad: self.body.yaw as f32,
            traction_used: s.traction as f32,
        };
        RobotSample {
            channels,
            command: PlatformVelocity {
                vel_x_m_s: s.command[0] / ticks,
                vel_y_m_s: s.command[1] / ticks,
                yaw_rate_rad_s: s.command[2] / ticks,
            },
            platform,
            load_nm: s.load.iter().map(|x| x / ticks).collect(),
            tyre_force_n: s
                .tyre
                .iter()
                .map(|f| [f[0] / ticks, f[1] / ticks])
                .collect(),
            impulse_n_s: s.impulse,
            angular_impulse_nm_s: s.angular_impulse,
            imu,
        }
    }

    /// The robot origin's world position.
    fn origin_position(&self) -> [f64; 2] {
        let c = self.body.body_to_world(self.com);
        [self.body.pos[0] - c[0], self.body.pos[1] - c[1]]
    }

    /// The velocity command now.
    fn current_command(&self, t: f64) -> PlatformVelocity {
        self.external
            .unwrap_or_else(|| command_at(&self.run, t.max(0.0)))
    }

    /// The followed command one tick closer to `wanted`: its velocity change limited to
    /// `max_accel_m_s2 · dt` (as a vector) and its yaw-rate change to `max_yaw_accel · dt`.
    fn ramp_toward(&self, wanted: PlatformVelocity) -> PlatformVelocity {
        let c = self.command;
        let dt = self.period_s;
        let (dx, dy) = (
            wanted.vel_x_m_s - c.vel_x_m_s,
            wanted.vel_y_m_s - c.vel_y_m_s,
        );
        let step = (dx * dx + dy * dy).sqrt();
        let max = self.params.max_accel_m_s2 * dt;
        let (vel_x_m_s, vel_y_m_s) = if step > max {
            (c.vel_x_m_s + max / step * dx, c.vel_y_m_s + max / step * dy)
        } else {
            (wanted.vel_x_m_s, wanted.vel_y_m_s)
        };
        let max_w = self.params.max_yaw_accel_rad_s2 * dt;
        let dw = wanted.yaw_rate_rad_s - c.yaw_rate_rad_s;
        PlatformVelocity {
            vel_x_m_s,
            vel_y_m_s,
            yaw_rate_rad_s: if dw.abs() > max_w {
                c.yaw_rate_rad_s + max_w.copysign(dw)
            } else {
                wanted.yaw_rate_rad_s
            },
        }
    }

    /// Steer-bearing friction at module rate `rate`, N·m: Coulomb plus a Stribeck stiction
    /// excess `(T_s − T_c) / (1 + (rate / v_s)²)`, times [`smooth_sign`] of the rate over
    /// the smoothing speed.
    fn bearing_friction(&self, rate: f64) -> f64 {
        let p = &self.params;
        let x = rate * self.inv.stribeck;
        let stiction = (p.steer_stiction_nm - p.steer_friction_nm) / (1.0 + x * x);
        (p.steer_friction_nm + stiction) * smooth_sign(rate * self.inv.smoothing)
    }

    /// One control period.
    fn control_tick(&mut self) {
        let t = self.tick as f64 * self.period_s;
        let cmd = self.ramp_toward(self.current_command(t));
        self.command = cmd;
        let (mut push, mut push_tau_origin, mut push_tau_com) = if t >= 0.0 {
            push_load(&self.pushes, t, self.com)
        } else {
            ([0.0; 2], 0.0, 0.0)
        };
        if t >= 0.0 {
            for hand in &mut self.hands {
                let at = hand.point();
                let arm = [at[0] - self.com[0], at[1] - self.com[1]];
                let handle = self.body.body_to_world(arm);
                let handle_velocity = self.body.body_to_world(cross_z(self.body.yaw_rate, arm));
                let f = hand.force(
                    t,
                    self.period_s,
                    self.body.yaw,
                    [self.body.pos[0] + handle[0], self.body.pos[1] + handle[1]],
                    [
                        self.body.vel[0] + handle_velocity[0],
                        self.body.vel[1] + handle_velocity[1],
                    ],
                );
                let f = self.body.world_to_body(f);
                push[0] += f[0];
                push[1] += f[1];
                push_tau_origin += moment(at, f);
                push_tau_com += moment(arm, f);
            }
        }
        if self.noise_b != 0.0 {
            for x in &mut self.noise_nm {
                *x = self.noise_a * *x + self.noise_b * self.rng.gaussian();
            }
        }
        let v_body = self.body.world_to_body(self.body.vel);
        let w = self.body.yaw_rate;
        let n = self.modules.len();
        let (drive_p, steer_p) = (self.params.drive, self.params.steer);
        let trail = self.params.trail_m;
        let mut force = push;
        let mut torque = push_tau_com;
        if self.ik_command != Some(cmd) {
            self.inverse_kinematics(cmd);
        }
        let mut ticks = [DriveTick::IDLE; 2 * crate::robot::MAX_MODULES];
        for k in 0..n {
            let m = self.modules[k];
            let wheel_rate = self.drives[2 * k].speed_rad_s() * self.inv.gear;
            let steer_rate = self.drives[2 * k + 1].speed_rad_s() * self.inv.steer_gear;
            let (f_wheel, contact, grip) = self.tyre_force(k, v_body, w, wheel_rate, steer_rate);
            if t >= 0.0 {
                self.sums.traction = self.sums.traction.max(grip);
            }
            let (e_w, e_l) = (m.e_w, m.e_l);
            let f_body = [
                f_wheel[0] * e_w[0] + f_wheel[1] * e_l[0],
                f_wheel[0] * e_w[1] + f_wheel[1] * e_l[1],
            ];
            force[0] += f_body[0];
            force[1] += f_body[1];
            torque += moment(contact, f_body);
            let r = drive_p.wheel_radius_m;
            let rolling = self.run.wheel_rolling_resistance
                * m.normal_n
                * r
                * smooth_sign(wheel_rate * r * (1.0 / ROLLING_SMOOTHING_M_S));
            let drive_load = (f_wheel[0] * r + rolling) * self.inv.gear + self.noise_nm[k];
            let steer_load =
                (trail * f_wheel[1] + self.bearing_friction(steer_rate)) * self.inv.steer_gear;

            // The angle loop, and the wheel speed scaled by the cosine of the steering error.
            let error = m.target - m.angle;
            let rate_ref = (self.params.steer_angle_gain_per_s * error).clamp(
                -self.params.steer_max_rate_rad_s,
                self.params.steer_max_rate_rad_s,
            );
            let wheel_ref = m.wheel_speed * dot(m.e_w, m.target_dir).max(0.0) * self.inv.radius;
            ticks[2 * k] = self.drives[2 * k]
                .control(wheel_ref * drive_p.gear_ratio * RAD_S_TO_RPM, drive_load);
            ticks[2 * k + 1] = self.drives[2 * k + 1]
                .control(rate_ref * steer_p.gear_ratio * RAD_S_TO_RPM, steer_load);
            self.last_load[2 * k] = drive_load;
            self.last_load[2 * k + 1] = steer_load;
            self.sums.tyre[k][0] += f_body[0];
            self.sums.tyre[k][1] += f_body[1];
        }
        for (p, normal) in &self.casters {
            let v = [v_body[0] - w * p[1], v_body[1] + w * p[0]];
            // −c_rr·N along v, smoothly through zero speed.
            let k = -self.run.caster_rolling_resistance * normal
                / (v[0] * v[0] + v[1] * v[1] + ROLLING_SMOOTHING_M_S * ROLLING_SMOOTHING_M_S)
                    .sqrt();
            {
                let f = [k * v[0], k * v[1]];
                force[0] += f[0];
                force[1] += f[1];
                torque += moment(*p, f);
            }
        }

        // The motors' steps, interleaved so the CPU overlaps their integrations.
        let mut step_sums = [StepSums::default(); 2 * crate::robot::MAX_MODULES];
        let per_tick = self.drives[0].steps_per_tick();
        let started = self.motor_step_time.map(|_| std::time::Instant::now());
        if self.switching {
            run_interleaved::<true>(&mut self.drives, &ticks, &mut step_sums, per_tick);
        } else {
            run_interleaved::<false>(&mut self.drives, &ticks, &mut step_sums, per_tick);
        }
        if let (Some(t0), Some(total)) = (started, &mut self.motor_step_time) {
            *total += t0.elapsed();
        }
        for (k, d) in self.drives.iter_mut().enumerate() {
            let s = &step_sums[k];
            d.end_tick(s);
            // The pair current signed per tick: the commutation may flip between ticks of a
            // sample.
            let signed = StepSums {
                pair_current: d.direction() * s.pair_current,
                ..*s
            };
            self.sums.motors[k].add(&signed);
            self.sums.load[k] += self.last_load[k];
        }

        // The platform, with the forces of the tick's start (world frame, symplectic Euler).
        let dt = self.period_s;
        let f_world = self.body.body_to_world(force);
        self.body.vel[0] += dt * f_world[0] * self.inv.mass;
        self.body.vel[1] += dt * f_world[1] * self.inv.mass;
        self.body.yaw_rate += dt * torque * self.inv.yaw_inertia;
        self.body.pos[0] += dt * self.body.vel[0];
        self.body.pos[1] += dt * self.body.vel[1];
        self.body.turn(dt * self.body.yaw_rate);
        self.sums.impulse[0] += dt * f_world[0];
        self.sums.impulse[1] += dt * f_world[1];
        self.sums.body_impulse[0] += dt * force[0];
        self.sums.body_impulse[1] += dt * force[1];
        self.sums.angular_impulse += dt * torque;

        // Module angles and tyre slip displacements with the tick's mean motor speeds.
        let v_body = self.body.world_to_body(self.body.vel);
        let w = self.body.yaw_rate;
        let inv_steps = 1.0 / per_tick as f64;
        for k in 0..n {
            let wheel_rate = step_sums[2 * k].speed * inv_steps * self.inv.gear;
            let steer_rate = step_sums[2 * k + 1].speed * inv_steps * self.inv.steer_gear;
            let m = &mut self.modules[k];
            m.angle += dt * steer_rate;
            let (s, c) = rotated((m.e_w[1], m.e_w[0]), dt * steer_rate, m.angle);
            (m.e_w, m.e_l) = ([c, s], [-s, c]);
            let slip = self.slip_velocity(k, v_body, w, wheel_rate, steer_rate);
            let m = &mut self.modules[k];
            // The deflection stays put on the ground while the wheel frame turns under it
            // (yaw and steering): rotate its wheel-frame components back by the turn.
            let turn = dt * (w + steer_rate);
            let z = m.slip_m;
            m.slip_m = [z[0] + turn * z[1], z[1] - turn * z[0]];
            m.slip_m[0] += dt * slip[0];
            m.slip_m[1] += dt * slip[1];
            // Sliding: the bristle deflection cannot exceed what friction holds.
            let limit =
                self.run.friction_coefficient * m.normal_n / self.params.tyre_stiffness_n_per_m;
            let z = (m.slip_m[0] * m.slip_m[0] + m.slip_m[1] * m.slip_m[1]).sqrt();
            if z > limit {
                m.slip_m[0] *= limit / z;
                m.slip_m[1] *= limit / z;
            }
        }

        if t >= 0.0 {
            let s = &mut self.sums;
            s.command[0] += cmd.vel_x_m_s;
            s.command[1] += cmd.vel_y_m_s;
            s.command[2] += cmd.yaw_rate_rad_s;
            s.force[0] += push[0];
            s.force[1] += push[1];
            s.force[2] += push_tau_origin;
            // The origin's velocity: the centre of mass's minus ω × com.
            let c = cross_z(w, self.com);
            s.velocity[0] += v_body[0] - c[0];
            s.velocity[1] += v_body[1] - c[1];
            s.velocity[2] += w;
        }
        self.tick += 1;
    }

    /// Each module's target angle and signed wheel speed for `cmd`: the direction of the
    /// module's velocity, turned by the shortest way from the last target (±90° at most: the
    /// wheel reverses rather than the module flipping); a module slower than 1 mm/s keeps
    /// its target and stops its wheel.
    fn inverse_kinematics(&mut self, cmd: PlatformVelocity) {
        let pi = core::f64::consts::PI;
        for m in &mut self.modules {
            let v = module_velocity(cmd, [m.axis[0] + self.com[0], m.axis[1] + self.com[1]]);
            let speed = (v[0] * v[0] + v[1] * v[1]).sqrt();
            if speed > STANDING_M_S {
                let a = v[1].atan2(v[0]);
                let turns = ((m.target - a) / pi).round();
                m.target = a + turns * pi;
                m.wheel_speed = if (turns as i64) % 2 == 0 {
                    speed
                } else {
                    -speed
                };
                m.target_dir = heading(m.target).0;
            } else {
                m.wheel_speed = 0.0;
            }
        }
        self.ik_command = Some(cmd);
    }

    /// Slip velocity of module `k`'s contact (longitudinal, lateral; wheel frame): the
    /// contact point's velocity minus the wheel's rolling speed.
    fn slip_velocity(
        &self,
        k: usize,
        v_body: [f64; 2],
        w: f64,
        wheel_rate: f64,
        steer_rate: f64,
    ) -> [f64; 2] {
        let m = &self.modules[k];
        let (e_w, e_l) = (m.e_w, m.e_l);
        let trail = self.params.trail_m;
        let rot = cross_z(w, self.contact(k));
        // The contact also swings about the steer axis: −trail · θ̇ along the wheel's left.
        let v = [
            v_body[0] + rot[0] - trail * steer_rate * e_l[0],
            v_body[1] + rot[1] - trail * steer_rate * e_l[1],
        ];
        [
            dot(v, e_w) - wheel_rate * self.params.drive.wheel_radius_m,
            dot(v, e_l),
        ]
    }

    /// The tyre force of module `k` on the platform (longitudinal, lateral; wheel frame),
    /// its contact point relative to the centre of mass, and the share of the grip it uses
    /// (≤ 1): a spring on the slip displacement plus a damper on the slip velocity, limited
    /// to μ·N.
    fn tyre_force(
        &self,
        k: usize,
        v_body: [f64; 2],
        w: f64,
        wheel_rate: f64,
        steer_rate: f64,
    ) -> ([f64; 2], [f64; 2], f64) {
        let m = &self.modules[k];
        let p = &self.params;
        let slip = self.slip_velocity(k, v_body, w, wheel_rate, steer_rate);
        let mut f = [
            -(p.tyre_stiffness_n_per_m * m.slip_m[0] + p.tyre_damping_n_s_per_m * slip[0]),
            -(p.tyre_stiffness_n_per_m * m.slip_m[1] + p.tyre_damping_n_s_per_m * slip[1]),
        ];
        let limit = self.run.friction_coefficient * m.normal_n;
        let magnitude = (f[0] * f[0] + f[1] * f[1]).sqrt();
        if magnitude > limit {
            f[0] *= limit / magnitude;
            f[1] *= limit / magnitude;
        }
        (f, self.contact(k), (magnitude / limit).min(1.0))
    }

    /// Module `k`'s tyre contact point relative to the centre of mass: `trail` behind the
    /// steer axis along the wheel's heading.
    fn contact(&self, k: usize) -> [f64; 2] {
        let m = &self.modules[k];
        let trail = self.params.trail_m;
        [m.axis[0] - trail * m.e_w[0], m.axis[1] - trail * m.e_w[1]]
    }
}

/// `per_tick` plant steps of every drive, interleaved step by step (two six-step modules:
/// four independent integrations the CPU overlaps).
#[inline(always)]
fn run_interleaved<const SWITCHING: bool>(
    drives: &mut [Drive],
    ticks: &[DriveTick],
    sums: &mut [StepSums],
    per_tick: usize,
) {
    use Drive::SixStep;
    match (drives, ticks, sums) {
        (
            [SixStep(a), SixStep(b), SixStep(c), SixStep(d)],
            [ta, tb, tc, td, ..],
            [sa, sb, sc, sd, ..],
        ) => {
            for _ in 0..per_tick {
                a.step::<SWITCHING>(ta, sa);
                b.step::<SWITCHING>(tb, sb);
                c.step::<SWITCHING>(tc, sc);
                d.step::<SWITCHING>(td, sd);
            }
        }
        (drives, ticks, sums) => {
            for _ in 0..per_tick {
                for (d, (t, s)) in drives.iter_mut().zip(ticks.iter().zip(sums.iter_mut())) {
                    d.step::<SWITCHING>(t, s);
                }
            }
        }
    }
}

/// Velocity of the robot-frame point `at` when the origin moves with `cmd`.
fn module_velocity(cmd: PlatformVelocity, at: [f64; 2]) -> [f64; 2] {
    let r = cross_z(cmd.yaw_rate_rad_s, at);
    [cmd.vel_x_m_s + r[0], cmd.vel_y_m_s + r[1]]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_loads_balance_force_and_moment() {
        let pts = [[0.3, 0.2], [-0.3, -0.2], [0.3, -0.2], [-0.3, 0.2]];
        let n = normal_loads(&pts, 400.0).unwrap();
        assert!(n.iter().all(|&x| (x - 100.0).abs() < 1e-9), "{n:?}");
        let shifted: Vec<[f64; 2]> = pts.iter().map(|p| [p[0] - 0.1, p[1] - 0.05]).collect();
        let n = normal_loads(&shifted, 400.0).unwrap();
        let sum: f64 = n.iter().sum();
        let mx: f64 = n.iter().zip(&shifted).map(|(f, p)| f * p[0]).sum();
        let my: f64 = n.iter().zip(&shifted).map(|(f, p)| f * p[1]).sum();
        assert!((sum - 400.0).abs() < 1e-9 && mx.abs() < 1e-9 && my.abs() < 1e-9);
        let outside: Vec<[f64; 2]> = pts.iter().map(|p| [p[0] - 0.5, p[1]]).collect();
        assert!(normal_loads(&outside, 400.0).is_none());
    }

    #[test]
    fn rotation_by_small_turns_stays_on_the_exact_angle() {
        let (mut sc, mut angle) = ((0.3f64).sin_cos(), 0.3);
        for k in 0..100_000 {
            let d = 4e-4 * ((k as f64) * 1e-3).sin();
            angle += d;
            sc = rotated(sc, d, angle);
        }
        let (s, c) = angle.sin_cos();
        assert!(
            (sc.0 - s).abs() < 1e-11 && (sc.1 - c).abs() < 1e-11,
            "{sc:?} vs {s}, {c}"
        );
        assert_eq!(rotated(sc, 0.5, 1.0), 1.0f64.sin_cos());
    }
}
