//! One motor drive, advanced a control period at a time by a caller that owns the load (the
//! single-motor [`crate::Simulation`], or the robot's modules in [`crate::robot`]): a
//! [`Drive`] is a [`SixStepDrive`] (the [`Plant`], its cascade PI controller and the buck
//! PWM) or a [`FocDrive`] ([`crate::foc`]).
//!
//! # Six-step controller
//! Speed PI → DC-link voltage reference → voltage PI → buck duty, each with
//! conditional-integration anti-windup (an integrator is frozen while its output is clamped
//! and the error pushes further into the clamp). A forward-only drive clamps the voltage
//! reference to `[0, v_max]`; it brakes by lowering the link voltage (the synchronous buck
//! returns the energy).
//!
//! A *reversible* drive (the robot's motors, which turn both ways) clamps the speed PI's
//! output to `[−v_max, v_max]`: the sign is the commutation direction, the magnitude the
//! link-voltage reference. The direction changes only at zero link voltage: while the wanted
//! sign differs from the commutation's, the link is driven to 0 V and the speed integrator is
//! frozen; once the measured link voltage (mean of the last period) is below
//! [`REVERSAL_LINK_V`], the commutation flips ([`Plant::set_reverse`]).

use pushsense_shared::motor_flags;

use crate::foc::{DriveKind, FocDrive};
use crate::params::DriveParams;
use crate::plant::{Plant, limit};

/// Link voltage below which a reversible drive may flip its commutation, V.
pub const REVERSAL_LINK_V: f64 = 0.5;

/// rad/s → rpm.
pub const RAD_S_TO_RPM: f64 = 60.0 / core::f64::consts::TAU;

/// The cascade PI controller (see the module docs).
#[derive(Debug, Clone)]
pub(crate) struct Controller {
    pub(crate) period_s: f64,
    speed_kp: f64,
    speed_ki: f64,
    v_max: f64,
    volt_kp: f64,
    volt_ki: f64,
    lp_alpha: f64,
    speed_int: f64,
    volt_int: f64,
    v_filtered: f64,
}

pub(crate) fn pi_step(kp: f64, ki_t: f64, int: &mut f64, err: f64, lo: f64, hi: f64) -> f64 {
    let candidate = *int + ki_t * err;
    let out = kp * err + candidate;
    if (out > hi && err > 0.0) || (out < lo && err < 0.0) {
        (kp * err + *int).clamp(lo, hi)
    } else {
        *int = candidate;
        out.clamp(lo, hi)
    }
}

impl Controller {
    fn new(p: &DriveParams) -> Self {
        let period_s = 1.0 / p.control_hz;
        Self {
            period_s,
            speed_kp: p.speed_kp_v_per_rpm,
            speed_ki: p.speed_ki_v_per_rpm_s,
            v_max: p.voltage_ref_max_v,
            volt_kp: p.voltage_kp_per_v,
            volt_ki: p.voltage_ki_per_v_s,
            lp_alpha: 1.0 - (-period_s / p.voltage_filter_s).exp(),
            speed_int: 0.0,
            volt_int: 0.0,
            v_filtered: 0.0,
        }
    }

    fn voltage_loop(&mut self, v_ref: f64) -> f64 {
        pi_step(
            self.volt_kp,
            self.volt_ki * self.period_s,
            &mut self.volt_int,
            v_ref - self.v_filtered,
            0.0,
            1.0,
        )
    }

    /// One control period of a forward-only drive: `v_measured` is the DC-link voltage
    /// averaged over the last period.
    fn update(&mut self, ref_rpm: f64, speed_rpm: f64, v_measured: f64) -> f64 {
        self.v_filtered += self.lp_alpha * (v_measured - self.v_filtered);
        let v_ref = pi_step(
            self.speed_kp,
            self.speed_ki * self.period_s,
            &mut self.speed_int,
            ref_rpm - speed_rpm,
            0.0,
            self.v_max,
        );
        self.voltage_loop(v_ref)
    }

    /// One control period of a reversible drive (see the module docs); flips `plant`'s
    /// commutation when due.
    fn update_reversible(
        &mut self,
        ref_rpm: f64,
        speed_rpm: f64,
        v_measured: f64,
        plant: &mut Plant,
    ) -> f64 {
        self.v_filtered += self.lp_alpha * (v_measured - self.v_filtered);
        let err = ref_rpm - speed_rpm;
        let frozen = self.speed_int;
        let signed = pi_step(
            self.speed_kp,
            self.speed_ki * self.period_s,
            &mut self.speed_int,
            err,
            -self.v_max,
            self.v_max,
        );
        let want_reverse = signed < 0.0;
        if want_reverse == plant.is_reverse() {
            return self.voltage_loop(signed.abs());
        }
        self.speed_int = frozen;
        if v_measured.abs() < REVERSAL_LINK_V {
            plant.set_reverse(want_reverse);
            self.volt_int = 0.0;
            self.v_filtered = v_measured;
            return self.voltage_loop(signed.abs());
        }
        self.volt_int = 0.0;
        self.voltage_loop(0.0)
    }
}

/// How a drive starts: its timing, friction and the steady state it is preset to.
#[derive(Debug, Clone, Copy)]
pub(crate) struct DriveStart {
    /// Plant step, s (a FOC drive's: the unit its whole steps and cuts are counted in).
    pub step_s: f64,
    /// Plant steps (units) per control period.
    pub steps_per_tick: usize,
    /// Plant steps (units) per PWM period.
    pub steps_per_pwm: usize,
    /// Units per whole step of a FOC drive, which cuts a step short where a control period
    /// ends within it (six-step: 1).
    pub units_per_step: usize,
    /// Shaft friction `(linear N·m per rad/s, quadratic N·m per (rad/s)²)`.
    pub friction: (f64, f64),
    /// Shaft speed to hold, rad/s.
    pub speed_rad_s: f64,
    /// Rotor angle, turns (six-step: electrical; FOC: mechanical).
    pub angle_turns: f64,
    /// Load torque held besides the friction, N·m.
    pub load_nm: f64,
}

/// What one control period hands to its plant steps.
#[derive(Debug, Clone, Copy)]
pub(crate) struct DriveTick {
    /// External load torque on the shaft (friction is the plant's), N·m.
    pub external_nm: f64,
    duty_steps: f64,
    v_averaged: f64,
}

/// Per-step sums over a control period.
#[derive(Debug, Default, Clone, Copy)]
pub(crate) struct StepSums {
    pub dc_current: f64,
    pub dc_voltage: f64,
    /// The true shaft speed, rad/s.
    pub speed: f64,
    /// The speed the drive measures (a FOC drive's encoder PLL; the six-step drive reports
    /// the true speed and leaves this zero), rad/s.
    pub reported_speed: f64,
    /// The motor current the drive reports: six-step, half the sum of the phase current
    /// magnitudes; FOC, the measured `i_q`.
    pub motor_current: f64,
    /// Sum of the conducting pair's current ([`Plant::pair_current_a`]).
    pub pair_current: f64,
    pub last_dc_current: f64,
}

/// Plant + controller + PWM of one six-step motor (see the module docs).
#[derive(Debug, Clone)]
pub(crate) struct SixStepDrive {
    pub plant: Plant,
    pub controller: Controller,
    supply_v: f64,
    reversible: bool,
    pub steps_per_tick: usize,
    steps_per_pwm: usize,
    pwm_step: usize,
    duty: f64,
    v_sum_tick: f64,
}

impl StepSums {
    /// Adds a control period's sums (the last current is `other`'s).
    #[inline(always)]
    pub fn add(&mut self, other: &StepSums) {
        self.dc_current += other.dc_current;
        self.dc_voltage += other.dc_voltage;
        self.speed += other.speed;
        self.reported_speed += other.reported_speed;
        self.motor_current += other.motor_current;
        self.pair_current += other.pair_current;
        self.last_dc_current = other.last_dc_current;
    }
}

impl DriveTick {
    /// No load, zero duty (a placeholder before the first control).
    pub const IDLE: Self = Self {
        external_nm: 0.0,
        duty_steps: 0.0,
        v_averaged: 0.0,
    };
}

impl SixStepDrive {
    /// A drive of `p` started as `start` says: plant preset, integrators at the voltage and
    /// duty that hold it, voltage filter at that voltage.
    pub fn new(p: &DriveParams, start: &DriveStart, reversible: bool) -> Self {
        let &DriveStart {
            step_s,
            steps_per_tick,
            steps_per_pwm,
            units_per_step: _,
            friction,
            speed_rad_s,
            angle_turns,
            load_nm,
        } = start;
        let mut plant = Plant::new(p, step_s, friction.0, friction.1);
        if reversible && speed_rad_s < 0.0 {
            plant.set_reverse(true);
        }
        let load = plant.friction_nm(speed_rad_s) + load_nm;
        let v0 = plant.preset_steady_state(p, speed_rad_s, angle_turns, load);
        let mut controller = Controller::new(p);
        let lo = if reversible {
            -p.voltage_ref_max_v
        } else {
            0.0
        };
        let direction = if plant.is_reverse() { -1.0 } else { 1.0 };
        controller.speed_int = (direction * v0).clamp(lo, p.voltage_ref_max_v);
        controller.v_filtered = v0;
        let duty0 =
            ((v0 + p.filter_resistance_ohm * plant.filter_current_a) / p.supply_v).clamp(0.0, 1.0);
        controller.volt_int = duty0;
        Self {
            plant,
            controller,
            supply_v: p.supply_v,
            reversible,
            steps_per_tick,
            steps_per_pwm,
            pwm_step: 0,
            duty: duty0,
            v_sum_tick: v0 * steps_per_tick as f64,
        }
    }

    /// The start of a control period: the controller's new duty for speed reference
    /// `ref_rpm`, with `external_nm` of load for the period's steps.
    #[inline(always)]
    pub fn control(&mut self, ref_rpm: f64, external_nm: f64) -> DriveTick {
        let v_measured = self.v_sum_tick / self.steps_per_tick as f64;
        let speed_rpm = self.plant.speed_rad_s * RAD_S_TO_RPM;
        self.duty = if self.reversible {
            self.controller
                .update_reversible(ref_rpm, speed_rpm, v_measured, &mut self.plant)
        } else {
            self.controller.update(ref_rpm, speed_rpm, v_measured)
        };
        DriveTick {
            external_nm,
            duty_steps: self.duty * self.steps_per_pwm as f64,
            v_averaged: self.supply_v * self.duty,
        }
    }

    /// One plant step of the current control period.
    #[inline(always)]
    pub fn step<const SWITCHING: bool>(&mut self, tick: &DriveTick, sums: &mut StepSums) {
        let v_switch = if SWITCHING {
            let on = limit(tick.duty_steps - self.pwm_step as f64, 0.0, 1.0);
            self.pwm_step += 1;
            if self.pwm_step == self.steps_per_pwm {
                self.pwm_step = 0;
            }
            self.supply_v * on
        } else {
            tick.v_averaged
        };
        let dc_current = self.plant.step(v_switch, tick.external_nm);
        sums.dc_current += dc_current;
        sums.dc_voltage += self.plant.dc_voltage_v;
        sums.speed += self.plant.speed_rad_s;
        sums.motor_current += self.plant.motor_current_a();
        sums.pair_current += self.plant.pair_current_a();
        sums.last_dc_current = dc_current;
    }

    /// The plant steps of one control period.
    #[inline(always)]
    pub fn run_steps(&mut self, switching: bool, tick: &DriveTick, sums: &mut StepSums) {
        if switching {
            for _ in 0..self.steps_per_tick {
                self.step::<true>(tick, sums);
            }
        } else {
            for _ in 0..self.steps_per_tick {
                self.step::<false>(tick, sums);
            }
        }
    }

    /// The end of a control period: its link-voltage sum feeds the next one's controller.
    #[inline(always)]
    pub fn end_tick(&mut self, sums: &StepSums) {
        self.v_sum_tick = sums.dc_voltage;
    }

    /// The sign of the torque a positive pair current makes: −1 while commuting in reverse.
    pub fn direction(&self) -> f64 {
        if self.plant.is_reverse() { -1.0 } else { 1.0 }
    }
}

/// One motor's drive, of either kind (see the module docs).
#[derive(Debug, Clone)]
#[expect(
    clippy::large_enum_variant,
    reason = "a simulation holds one to four drives and steps them in its hot loop: a box \
              would add an indirection per step to save a few hundred bytes"
)]
pub(crate) enum Drive {
    /// Trapezoidal BLDC, six-step, buck DC link.
    SixStep(SixStepDrive),
    /// PMSM, field-oriented control, battery.
    Foc(FocDrive),
}

impl Drive {
    /// A drive of `p`'s kind started as `start` says (a FOC drive turns both ways whatever
    /// `reversible`).
    pub fn new(p: &DriveParams, start: &DriveStart, reversible: bool) -> Self {
        match p.kind {
            DriveKind::SixStep => Drive::SixStep(SixStepDrive::new(p, start, reversible)),
            DriveKind::Foc => Drive::Foc(FocDrive::new(p, start)),
        }
    }

    /// Its kind as [`motor_flags`] bits: `FIELD_ORIENTED` for a FOC drive, none for six-step.
    pub fn kind_flags(&self) -> u32 {
        match self {
            Drive::SixStep(_) => 0,
            Drive::Foc(_) => motor_flags::FIELD_ORIENTED,
        }
    }

    /// Plant steps per control period (a FOC drive's: units).
    pub fn steps_per_tick(&self) -> usize {
        match self {
            Drive::SixStep(d) => d.steps_per_tick,
            Drive::Foc(d) => d.steps_per_tick,
        }
    }

    /// The true shaft speed, rad/s.
    #[inline(always)]
    pub fn speed_rad_s(&self) -> f64 {
        match self {
            Drive::SixStep(d) => d.plant.speed_rad_s,
            Drive::Foc(d) => d.motor.speed_rad_s,
        }
    }

    /// Friction torque at speed `w`, N·m.
    pub fn friction_nm(&self, w: f64) -> f64 {
        match self {
            Drive::SixStep(d) => d.plant.friction_nm(w),
            Drive::Foc(d) => d.motor.friction_nm(w),
        }
    }

    /// The start of a control period (see [`SixStepDrive::control`]).
    #[inline(always)]
    pub fn control(&mut self, ref_rpm: f64, external_nm: f64) -> DriveTick {
        match self {
            Drive::SixStep(d) => d.control(ref_rpm, external_nm),
            Drive::Foc(d) => {
                d.control(ref_rpm);
                DriveTick {
                    external_nm,
                    ..DriveTick::IDLE
                }
            }
        }
    }

    /// One plant step of the current control period (of a drive whose steps are all whole:
    /// [`Self::steps_per_tick`] of them make the period).
    #[inline(always)]
    pub fn step<const SWITCHING: bool>(&mut self, tick: &DriveTick, sums: &mut StepSums) {
        match self {
            Drive::SixStep(d) => d.step::<SWITCHING>(tick, sums),
            Drive::Foc(d) => {
                d.step::<SWITCHING>(tick.external_nm, sums);
            }
        }
    }

    /// The plant steps of one control period.
    #[inline(always)]
    pub fn run_steps(&mut self, switching: bool, tick: &DriveTick, sums: &mut StepSums) {
        match self {
            Drive::SixStep(d) => d.run_steps(switching, tick, sums),
            Drive::Foc(d) if switching => d.run_steps::<true>(tick.external_nm, sums),
            Drive::Foc(d) => d.run_steps::<false>(tick.external_nm, sums),
        }
    }

    /// The end of a control period.
    #[inline(always)]
    pub fn end_tick(&mut self, sums: &StepSums) {
        if let Drive::SixStep(d) = self {
            d.end_tick(sums);
        }
    }

    /// The sign of the torque a positive pair current makes (FOC: always 1, `i_q` is signed).
    pub fn direction(&self) -> f64 {
        match self {
            Drive::SixStep(d) => d.direction(),
            Drive::Foc(_) => 1.0,
        }
    }

    /// The speed the drive reports, summed over steps: the true one for six-step.
    pub fn reported_speed_sum(&self, sums: &StepSums) -> f64 {
        match self {
            Drive::SixStep(_) => sums.speed,
            Drive::Foc(_) => sums.reported_speed,
        }
    }

    /// The instantaneous bus voltage, reported speed and signed torque current (six-step:
    /// the conducting pair's current in its direction).
    pub fn instantaneous(&self) -> (f64, f64, f64) {
        match self {
            Drive::SixStep(d) => (
                d.plant.dc_voltage_v,
                d.plant.speed_rad_s,
                d.direction() * d.plant.pair_current_a(),
            ),
            Drive::Foc(d) => (d.bus_v, d.measured_speed_rad_s(), d.iq_measured),
        }
    }
}
