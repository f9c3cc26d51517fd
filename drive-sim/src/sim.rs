//! One simulated run: plant + cascade PI controller + load, sampled at the sample rate.
//!
//! # Time base
//! The controller runs every `1/control_hz` (100 µs), the plant every step `h` (5 µs
//! switching, 20 µs averaged; a FOC drive's averaged step is [`foc_averaged_step_s`]); the
//! control period, the PWM period and the sample period must be whole multiples of `h`, and
//! the sample period a whole multiple of the control period.
//! The speed reference, the push force and the noise torque are evaluated at each control
//! tick and held for its steps.
//!
//! # Fidelities
//! * `switching`: the buck switch node is resolved. Trailing-edge PWM: the high-side switch is
//!   on during the first `d·T_pwm` of each PWM period. Instead of sampling the switch state at
//!   each step (which would quantise the duty to `h/T_pwm` = 5 %), each step receives the
//!   switch-node voltage averaged over the step, `V_in · clamp(d·n − j, 0, 1)` for step `j` of
//!   `n` in the PWM period: the inductor sees the exact volt-seconds of the PWM carrier.
//! * `averaged`: the switch node is `d · V_in` at every step (state-space average).
//!
//! # Samples
//! `sampling = "mean"` (default): every signal is averaged over the sample period (per step
//! for the electrical and speed signals, per control tick for the ground truth), like an
//! integrating ADC. `"instantaneous"`: the values at the end of the period.
//! The DC-link current is the inverter's input current (the current of the devices on the
//! positive rail); its mean over a sample is the buck inductor's mean current minus the
//! capacitor's charge change over the sample (small), but sampled instantaneously it is pulsed
//! at commutations.
//!
//! # Initial state
//! Each run starts at the steady state of its initial speed under its friction load:
//! [`crate::plant::Plant::preset_steady_state`] sets speed, currents and DC-link voltage, the PI integrators
//! are preset to the voltage and duty that hold it, the voltage filter to that voltage, the
//! noise filter to a draw from its stationary distribution. Then `settle_s` (default 50 ms)
//! is simulated at the initial reference and discarded, so sample 0 starts on the drive's
//! limit cycle rather than on the analytical approximation.

use pushsense_shared::dataset::{Push, RunParameters, SpeedStep};
use pushsense_shared::{MotorChannel, Truth};
use serde::{Deserialize, Serialize};

use crate::drive::{Drive, DriveStart, DriveTick, RAD_S_TO_RPM, StepSums};
use crate::foc::{DriveKind, FocDrive, MAX_PLANNED_STEPS, planned_steps};
use crate::params::DriveParams;
use crate::rng::DatasetRng;

/// Simulator fidelity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Fidelity {
    /// Buck PWM resolved (step ≤ 5 µs by default); reproduces the ripple.
    #[default]
    Switching,
    /// Duty as a continuous input (20 µs step; FOC: up to a PWM period); faster, no PWM
    /// ripple.
    Averaged,
}

impl Fidelity {
    /// The default integrator step in seconds (the six-step drive's and a robot's).
    pub fn default_step_s(self) -> f64 {
        match self {
            Fidelity::Switching => 5e-6,
            Fidelity::Averaged => 20e-6,
        }
    }

    /// The default integrator step for a motor on drive `p`, s: [`Self::default_step_s`],
    /// but a FOC drive's `averaged` step is [`foc_averaged_step_s`].
    pub fn default_step_s_for(self, p: &DriveParams) -> f64 {
        match (self, p.kind) {
            (Fidelity::Averaged, DriveKind::Foc) => foc_averaged_step_s(p),
            _ => self.default_step_s(),
        }
    }

    /// The lowercase name used in files.
    pub fn as_str(self) -> &'static str {
        match self {
            Fidelity::Switching => "switching",
            Fidelity::Averaged => "averaged",
        }
    }
}

/// The longest step of a FOC drive, s: the cap of its default `averaged` step and the longest
/// a scenario may fix (its integrator is A-stable).
pub const MAX_FOC_STEP_S: f64 = 100e-6;
/// The largest electrical angle a default FOC step turns at the motor's no-load speed, rad
/// (the trapezoid's frequency error for the rotating current mode is `(hω_e)²/12`: 0.19 %).
const FOC_MAX_TURN_PER_STEP_RAD: f64 = 0.15;

/// The default `averaged` step of FOC drive `p`, s: its PWM period (the mean-value
/// inverter's voltage is constant over one) in the fewest equal parts that make a step of at
/// most [`MAX_FOC_STEP_S`] and 0.15 electrical rad at the no-load speed of a full battery
/// (`ω_e = V_full / (√3 ψ)`). A control period that ends within a step cuts it short there
/// ([`check_timing`]).
pub fn foc_averaged_step_s(p: &DriveParams) -> f64 {
    let pwm_s = 1.0 / p.pwm_hz;
    let no_load_w_e = p.foc.battery_full_v / (3f64.sqrt() * p.flux_linkage_wb);
    let longest = MAX_FOC_STEP_S.min(FOC_MAX_TURN_PER_STEP_RAD / no_load_w_e);
    pwm_s / (pwm_s / longest * (1.0 - 1e-9)).ceil().max(1.0)
}

/// The most parts of a FOC drive's step a control period may end at (see [`Timing`]).
const MAX_FOC_CUT_PARTS: usize = 1000;

/// How a sample represents its period.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Sampling {
    /// Mean over the sample period.
    #[default]
    Mean,
    /// Value at the end of the sample period.
    Instantaneous,
}

impl Sampling {
    /// The lowercase name used in files.
    pub fn as_str(self) -> &'static str {
        match self {
            Sampling::Mean => "mean",
            Sampling::Instantaneous => "instantaneous",
        }
    }
}

/// One sample of a run (f64; datasets store f32).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Sample {
    /// Inverter input (DC-link) current, A.
    pub dc_current_a: f64,
    /// DC-link capacitor voltage, V.
    pub dc_voltage_v: f64,
    /// Rotor speed, rpm.
    pub speed_rpm: f64,
    /// Motor current: half the sum of the phase current magnitudes (the conducting pair's
    /// current), A.
    pub motor_current_a: f64,
    /// External (push) force, N.
    pub external_force_n: f64,
    /// Total load torque on the shaft (push + friction + noise), N·m.
    pub load_torque_nm: f64,
    /// Noise torque, N·m.
    pub noise_torque_nm: f64,
    /// Training label, N: external force (+ noise torque · gear / radius if labelled).
    pub label_n: f64,
}

impl Sample {
    /// The drive's measurement as a [`MotorChannel`] with `flags` (f32, like every message
    /// and dataset).
    pub fn channel(&self, flags: u32) -> MotorChannel {
        MotorChannel {
            dc_current_a: self.dc_current_a as f32,
            dc_voltage_v: self.dc_voltage_v as f32,
            speed_rpm: self.speed_rpm as f32,
            motor_current_a: self.motor_current_a as f32,
            flags,
            ..MotorChannel::default()
        }
    }

    /// What really happened, as a [`Truth`].
    pub fn truth(&self) -> Truth {
        Truth {
            external_force_n: self.external_force_n as f32,
            load_torque_nm: self.load_torque_nm as f32,
            noise_torque_nm: self.noise_torque_nm as f32,
            label_n: self.label_n as f32,
        }
    }
}

/// Why a run could not be set up.
#[derive(Debug, Clone, PartialEq)]
pub enum SimError {
    /// A drive parameter is invalid (name, reason).
    Param(&'static str, String),
    /// A period is not a whole multiple of the step or of the control period (which, why).
    Timing(String),
    /// A robot parameter or run draw is invalid (name under `robot.`, reason).
    Robot(String, String),
}

impl core::fmt::Display for SimError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            SimError::Param(name, why) => write!(f, "drive.{name}: {why}"),
            SimError::Timing(why) => write!(f, "timing: {why}"),
            SimError::Robot(name, why) => write!(f, "robot.{name}: {why}"),
        }
    }
}

impl core::error::Error for SimError {}

/// Everything one run needs.
#[derive(Debug, Clone, PartialEq)]
pub struct RunConfig {
    /// Plant and controller.
    pub drive: DriveParams,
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
    /// The run's drawn parameters (seed, speeds, pushes, friction, label).
    pub run: RunParameters,
}

/// `x / unit` if it is a whole number (within 1e-6 relative), else `None`.
fn whole_ratio(x: f64, unit: f64) -> Option<usize> {
    whole_ratio_within(x, unit, 1e-6)
}

/// `x / unit` if it is a whole number within `relative`, else `None`.
fn whole_ratio_within(x: f64, unit: f64, relative: f64) -> Option<usize> {
    let r = x / unit;
    let n = r.round();
    ((r - n).abs() <= relative * n.max(1.0) && n >= 1.0).then_some(n as usize)
}

/// A run's timing, in plant steps — a FOC drive's in units of a part of its step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Timing {
    /// Steps (units) per control period.
    pub steps_per_tick: usize,
    /// Steps (units) per PWM period.
    pub steps_per_pwm: usize,
    /// Control periods per sample.
    pub ticks_per_sample: usize,
    /// Units per whole step: 1, or for a FOC drive whose control period is no whole number
    /// of steps the parts of a step the control periods' edges fall on (its steps start at
    /// each PWM period's start and are cut short at those edges).
    pub units_per_step: usize,
}

/// Checks the run's periods: the sample period a whole multiple of the control period; the
/// control and PWM periods whole multiples of the step — but a FOC drive's control period
/// may end within a step (at a thousandth part of it or coarser, to 1e-9) and then cuts it
/// short.
pub fn check_timing(config: &RunConfig) -> Result<Timing, SimError> {
    let (p, h) = (&config.drive, config.step_s);
    let units_per_step = match p.kind {
        DriveKind::SixStep => 1,
        DriveKind::Foc => {
            let (pwm_s, control_s) = (1.0 / p.pwm_hz, 1.0 / p.control_hz);
            whole_ratio(pwm_s, h).ok_or_else(|| {
                SimError::Timing(format!(
                    "the PWM period ({pwm_s} s) is not a whole multiple of the step ({h} s)"
                ))
            })?;
            (1..=MAX_FOC_CUT_PARTS)
                .find(|&m| whole_ratio_within(control_s * m as f64, h, 1e-9).is_some())
                .ok_or_else(|| {
                    SimError::Timing(format!(
                        "the control period ({control_s} s) is not a whole multiple of the \
                         step ({h} s) nor of a part of it down to 1/{MAX_FOC_CUT_PARTS}"
                    ))
                })?
        }
    };
    let unit = h / units_per_step as f64;
    let (steps_per_tick, steps_per_pwm, ticks_per_sample) =
        check_periods(p, unit, 1.0 / config.sample_rate_hz)?;
    if p.kind == DriveKind::Foc {
        let (steps, _) = planned_steps(units_per_step, steps_per_pwm, steps_per_tick);
        if steps > MAX_PLANNED_STEPS {
            return Err(SimError::Timing(format!(
                "the PWM and control periods repeat only after {steps} steps (at most \
                 {MAX_PLANNED_STEPS}): choose periods with a shorter common multiple"
            )));
        }
    }
    Ok(Timing {
        steps_per_tick,
        steps_per_pwm,
        ticks_per_sample,
        units_per_step,
    })
}

/// Checks that the control and PWM periods are whole multiples of step `h` and the sample
/// period `sample_s` a whole multiple of the control period, for drive `p`; returns (steps
/// per control period, steps per PWM period, control periods per sample).
pub fn check_periods(
    p: &DriveParams,
    h: f64,
    sample_s: f64,
) -> Result<(usize, usize, usize), SimError> {
    let control_s = 1.0 / p.control_hz;
    let timing = |what: &str, period: f64, unit: &str, of: f64| {
        whole_ratio(period, of).ok_or_else(|| {
            SimError::Timing(format!(
                "the {what} ({period} s) is not a whole multiple of the {unit} ({of} s)"
            ))
        })
    };
    Ok((
        timing("control period", control_s, "step", h)?,
        timing("PWM period", 1.0 / p.pwm_hz, "step", h)?,
        timing("sample period", sample_s, "control period", control_s)?,
    ))
}

/// The speed reference at time `t`, rpm: `initial_rpm` until the first change, then each
/// change (sorted by `t_s`) steps to its `rpm`, or ramps linearly to it over `ramp_s` from
/// the reference in force when it starts.
pub fn speed_reference_rpm(initial_rpm: f64, steps: &[SpeedStep], t: f64) -> f64 {
    let at = |from: f64, s: &SpeedStep, t: f64| {
        if s.ramp_s > 0.0 {
            from + (s.rpm - from) * ((t - s.t_s) / s.ramp_s).clamp(0.0, 1.0)
        } else {
            s.rpm
        }
    };
    let mut current: Option<(f64, &SpeedStep)> = None;
    for s in steps.iter().take_while(|s| s.t_s <= t) {
        let from = current.map_or(initial_rpm, |(from, prev)| at(from, prev, s.t_s));
        current = Some((from, s));
    }
    current.map_or(initial_rpm, |(from, s)| at(from, s, t))
}

/// The trapezoidal push force at time `t`.
pub fn push_force_n(pushes: &[Push], t: f64) -> f64 {
    pushes
        .iter()
        .map(|p| {
            let end = p.start_s + p.duration_s;
            let ramp = if p.rise_s > 0.0 {
                ((t - p.start_s).min(end - t) / p.rise_s).clamp(0.0, 1.0)
            } else if t >= p.start_s && t < end {
                1.0
            } else {
                0.0
            };
            p.peak_n * ramp
        })
        .sum()
}

/// A run in progress: call [`Simulation::next_sample`] until it returns `None`.
#[derive(Debug, Clone)]
pub struct Simulation {
    drive: Drive,
    rng: DatasetRng,
    run: RunParameters,
    switching: bool,
    sampling: Sampling,
    ticks_per_sample: usize,
    samples: usize,
    produced: usize,
    tick: i64,
    period_s: f64,
    noise_a: f64,
    noise_b: f64,
    noise_nm: f64,
    torque_per_newton: f64,
}

/// `n` steps of two plants, alternated so that the CPU overlaps their (latency-bound)
/// integrations.
#[inline(always)]
fn interleaved(n: usize, mut a: impl FnMut(), mut b: impl FnMut()) {
    for _ in 0..n {
        a();
        b();
    }
}

impl Simulation {
    /// Sets up a run at its initial steady state and simulates (and discards) the settling
    /// time. `rng` continues the run's stream after its parameters were drawn.
    pub fn new(config: &RunConfig, rng: DatasetRng) -> Result<Self, SimError> {
        let p = config.drive;
        p.validate().map_err(|(n, why)| SimError::Param(n, why))?;
        let h = config.step_s;
        let control_s = 1.0 / p.control_hz;
        let timing = check_timing(config)?;
        let run = config.run.clone();
        let start = DriveStart {
            step_s: h / timing.units_per_step as f64,
            steps_per_tick: timing.steps_per_tick,
            steps_per_pwm: timing.steps_per_pwm,
            units_per_step: timing.units_per_step,
            friction: (run.linear_nm_per_rad_s, run.quadratic_nm_per_rad_s2),
            speed_rad_s: run.initial_rpm / RAD_S_TO_RPM,
            angle_turns: run.initial_angle_turns,
            load_nm: 0.0,
        };
        let drive = Drive::new(&p, &start, false);
        let noise_a = if run.noise_bandwidth_hz > 0.0 {
            (-core::f64::consts::TAU * run.noise_bandwidth_hz * control_s).exp()
        } else {
            0.0
        };
        let noise_b = run.noise_std_nm * (1.0 - noise_a * noise_a).sqrt();
        let mut rng = rng;
        let noise_nm = run.noise_std_nm * rng.gaussian();
        let settle_ticks = (config.settle_s / control_s).round() as i64;
        let mut sim = Self {
            drive,
            rng,
            run,
            switching: config.fidelity == Fidelity::Switching,
            sampling: config.sampling,
            ticks_per_sample: timing.ticks_per_sample,
            samples: config.samples,
            produced: 0,
            tick: -settle_ticks,
            period_s: control_s,
            noise_a,
            noise_b,
            noise_nm,
            torque_per_newton: p.wheel_radius_m / p.gear_ratio,
        };
        while sim.tick < 0 {
            sim.control_tick(&mut Accumulator::default());
        }
        Ok(sim)
    }

    /// The [`motor_flags`](pushsense_shared::motor_flags) of this simulation's samples:
    /// `SIMULATED`, and `FIELD_ORIENTED` for a FOC drive.
    pub fn channel_flags(&self) -> u32 {
        pushsense_shared::motor_flags::SIMULATED | self.drive.kind_flags()
    }

    /// Simulates one sample period and returns its sample, or `None` after the last.
    pub fn next_sample(&mut self) -> Option<Sample> {
        if self.produced == self.samples {
            return None;
        }
        let mut acc = Accumulator::default();
        for _ in 0..self.ticks_per_sample {
            self.control_tick(&mut acc);
        }
        Some(self.finish_sample(&acc))
    }

    /// Advances two runs by one sample each, interleaving their plant steps so that the CPU
    /// overlaps the two (latency-bound) integrations; the results are exactly those of
    /// [`Self::next_sample`] on each. Runs with different timing are advanced one after the
    /// other.
    pub fn next_sample_pair(a: &mut Self, b: &mut Self) -> (Option<Sample>, Option<Sample>) {
        let same_timing = a.drive.steps_per_tick() == b.drive.steps_per_tick()
            && a.ticks_per_sample == b.ticks_per_sample
            && a.produced < a.samples
            && b.produced < b.samples;
        if !same_timing {
            return (a.next_sample(), b.next_sample());
        }
        let (mut acc_a, mut acc_b) = (Accumulator::default(), Accumulator::default());
        let (switching_a, switching_b) = (a.switching, b.switching);
        for _ in 0..a.ticks_per_sample {
            let (tick_a, tick_b) = (a.begin_tick(), b.begin_tick());
            let (mut sa, mut sb) = (StepSums::default(), StepSums::default());
            let n = a.drive.steps_per_tick();
            let (ta, tb) = (&tick_a.drive, &tick_b.drive);
            let (la, lb) = (ta.external_nm, tb.external_nm);
            match (&mut a.drive, &mut b.drive) {
                (Drive::SixStep(da), Drive::SixStep(db)) if switching_a && switching_b => {
                    interleaved(
                        n,
                        || da.step::<true>(ta, &mut sa),
                        || db.step::<true>(tb, &mut sb),
                    );
                }
                (Drive::SixStep(da), Drive::SixStep(db)) if !switching_a && !switching_b => {
                    interleaved(
                        n,
                        || da.step::<false>(ta, &mut sa),
                        || db.step::<false>(tb, &mut sb),
                    );
                }
                (Drive::Foc(da), Drive::Foc(db))
                    if switching_a == switching_b && da.steps_like(db) =>
                {
                    let (a, b) = ((&mut *da, la, &mut sa), (&mut *db, lb, &mut sb));
                    if switching_a {
                        FocDrive::run_steps_pair::<true>(a, b);
                    } else {
                        FocDrive::run_steps_pair::<false>(a, b);
                    }
                }
                (da, db) => {
                    da.run_steps(switching_a, ta, &mut sa);
                    db.run_steps(switching_b, tb, &mut sb);
                }
            }
            a.end_tick(&tick_a, &sa, &mut acc_a);
            b.end_tick(&tick_b, &sb, &mut acc_b);
        }
        (Some(a.finish_sample(&acc_a)), Some(b.finish_sample(&acc_b)))
    }

    fn finish_sample(&mut self, acc: &Accumulator) -> Sample {
        self.produced += 1;
        let drive = &self.drive;
        match self.sampling {
            Sampling::Mean => {
                let steps = (self.ticks_per_sample * drive.steps_per_tick()) as f64;
                let ticks = self.ticks_per_sample as f64;
                Sample {
                    dc_current_a: acc.steps.dc_current / steps,
                    dc_voltage_v: acc.steps.dc_voltage / steps,
                    speed_rpm: drive.reported_speed_sum(&acc.steps) / steps * RAD_S_TO_RPM,
                    motor_current_a: acc.steps.motor_current / steps,
                    external_force_n: acc.force / ticks,
                    load_torque_nm: acc.load / ticks,
                    noise_torque_nm: acc.noise / ticks,
                    label_n: acc.label / ticks,
                }
            }
            Sampling::Instantaneous => {
                let (dc_voltage_v, speed, motor_current_a) = match drive {
                    Drive::SixStep(d) => (
                        d.plant.dc_voltage_v,
                        d.plant.speed_rad_s,
                        d.plant.motor_current_a(),
                    ),
                    Drive::Foc(_) => drive.instantaneous(),
                };
                Sample {
                    dc_current_a: acc.steps.last_dc_current,
                    dc_voltage_v,
                    speed_rpm: speed * RAD_S_TO_RPM,
                    motor_current_a,
                    external_force_n: acc.last_force,
                    load_torque_nm: acc.last_load,
                    noise_torque_nm: acc.last_noise,
                    label_n: acc.last_label,
                }
            }
        }
    }

    /// One control period: references, load, controller, then the plant steps.
    fn control_tick(&mut self, acc: &mut Accumulator) {
        let tick = self.begin_tick();
        let mut sums = StepSums::default();
        self.drive.run_steps(self.switching, &tick.drive, &mut sums);
        self.end_tick(&tick, &sums, acc);
    }

    /// The start of a control period: references, load and the controller's new duty.
    #[inline(always)]
    fn begin_tick(&mut self) -> Tick {
        let t = self.tick as f64 * self.period_s;
        let ref_rpm = speed_reference_rpm(self.run.initial_rpm, &self.run.speed_steps, t);
        let force = if t >= 0.0 {
            push_force_n(&self.run.pushes, t)
        } else {
            0.0
        };
        if self.noise_b != 0.0 {
            self.noise_nm = self.noise_a * self.noise_nm + self.noise_b * self.rng.gaussian();
        }
        let external_nm = force * self.torque_per_newton + self.noise_nm;
        Tick {
            force,
            drive: self.drive.control(ref_rpm, external_nm),
        }
    }

    /// The end of a control period: ground truth and accumulation.
    #[inline(always)]
    fn end_tick(&mut self, tick: &Tick, sums: &StepSums, acc: &mut Accumulator) {
        self.drive.end_tick(sums);
        self.tick += 1;
        let force = tick.force;
        let w = self.drive.speed_rad_s();
        let load = tick.drive.external_nm + self.drive.friction_nm(w);
        let label = if self.run.include_noise {
            force + self.noise_nm / self.torque_per_newton
        } else {
            force
        };
        acc.steps.add(sums);
        acc.force += force;
        acc.load += load;
        acc.noise += self.noise_nm;
        acc.label += label;
        acc.last_force = force;
        acc.last_load = load;
        acc.last_noise = self.noise_nm;
        acc.last_label = label;
    }
}

/// What a control period hands to its plant steps, with the push it applied.
#[derive(Debug, Clone, Copy)]
struct Tick {
    force: f64,
    drive: DriveTick,
}

#[derive(Debug, Default)]
struct Accumulator {
    /// The plant steps' sums over the sample.
    steps: StepSums,
    force: f64,
    load: f64,
    noise: f64,
    label: f64,
    last_force: f64,
    last_load: f64,
    last_noise: f64,
    last_label: f64,
}
