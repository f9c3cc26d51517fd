//! One motor drive: the [`Plant`], its cascade PI controller and the buck PWM, advanced a
//! control period at a time by a caller that owns the load (the single-motor
//! [`crate::Simulation`], or the robot's modules in [`crate::robot`]).
//!
//! # Controller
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

fn pi_step(kp: f64, ki_t: f64, int: &mut f64, err: f64, lo: f64, hi: f64) -> f64 {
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
    pub speed: f64,
    /// Sum of the phase current magnitudes (twice the motor current).
    pub motor_current: f64,
    /// Sum of the conducting pair's current ([`Plant::pair_current_a`]).
    pub pair_current: f64,
    pub last_dc_current: f64,
}

/// Plant + controller + PWM of one motor (see the module docs).
#[derive(Debug, Clone)]
pub(crate) struct Drive {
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

impl DriveTick {
    /// No load, zero duty (a placeholder before the first control).
    pub const IDLE: Self = Self {
        external_nm: 0.0,
        duty_steps: 0.0,
        v_averaged: 0.0,
    };
}

impl Drive {
    /// A drive of `p` with plant step `step_s`, at the steady state of `speed_rad_s` under
    /// its friction (and the extra `load_nm`): plant preset, integrators at the voltage and
    /// duty that hold it, voltage filter at that voltage.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        p: &DriveParams,
        step_s: f64,
        steps_per_tick: usize,
        steps_per_pwm: usize,
        friction: (f64, f64),
        speed_rad_s: f64,
        angle_turns: f64,
        load_nm: f64,
        reversible: bool,
    ) -> Self {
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
        sums.motor_current += self.plant.phase_current_magnitudes_a();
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
