//! A field-oriented (FOC) PMSM drive on a battery — what ODrive and VESC run.
//!
//! # Plant
//! A sinusoidal PMSM in the rotor (dq) frame, amplitude-invariant transform (`i_d`, `i_q` are
//! phase-current amplitudes):
//!
//! ```text
//! L_d di_d/dt = u_d − R i_d + ω_e L_q i_q
//! L_q di_q/dt = u_q − R i_q − ω_e (L_d i_d + ψ)
//! T = 1.5 p (ψ i_q + (L_d − L_q) i_d i_q),   J dω/dt = T − T_load − friction(ω),   ω_e = p ω
//! ```
//!
//! The inverter's legs are switched between the battery's terminals; the battery is an
//! open-circuit voltage linear in its state of charge behind an internal resistance. The bus
//! voltage is held over each PWM period at the terminal voltage for the previous period's
//! mean current (a DC-link capacitor smooths the battery's sag at the carrier rate); the
//! charge drawn is exact. The
//! phase voltages (leg voltages minus their mean: the wye's neutral floats) are held in the
//! stator frame over each step and turned into the rotor frame at the step's midpoint angle.
//! The battery (bus) current is the legs' duty-weighted phase currents, `Σ d_x i_x`: the
//! motor's power `1.5 (u_d i_d + u_q i_q)` (step-mean currents) over the bus voltage (no
//! device losses modelled).
//!
//! # Integrator
//! Fixed step `h`, second order throughout (against gym-electric-motor: 6e-5 RMS at 20 µs,
//! against the same runs at 5 µs: ≤ 1.1e-4 at 100 µs):
//! * the currents take the trapezoidal rule at the step's electrical speed — A-stable (the
//!   electrical modes `−R/L ± jω_e` decay at any step, so `averaged` takes whole PWM
//!   periods) — solved by Cramer's rule, the determinant
//!   `(1 + hR/2L_d)(1 + hR/2L_q) + (hω_e/2)²` inverted by a series in `(hω_e/2)²` (relative
//!   error below `1e-6` while `hω_e < 0.2`: no division per step);
//! * the speed takes the step-mean torque, the encoder angle the step-mean speed;
//! * the electrical speed over the step, and the turn of the mid-step angle to the next
//!   step's middle, are extrapolated from the speeds at the starts of the two steps before:
//!   second order, and the currents' update does not wait for the last step's new speed, so
//!   the loop-carried chain from speed to currents to torque to speed spans two steps;
//! * steps are equal parts of a PWM period, but a control period that ends within one cuts
//!   it there (a VESC's 80 µs period against its 1 ms speed loop: every other millisecond
//!   one 80 µs step becomes two of 40 µs); the extrapolations use the actual lengths of the
//!   steps around each (`StepPlan`: the cycle of steps and their constants, built once).
//!
//! The angle is carried as `(cos, sin)` at the middle of the next step and turned by a
//! truncated series each step (renormalised once a PWM period).
//!
//! # Controller
//! What ODrive's and VESC's firmware do, reduced to their essentials:
//! * **Current loop**, once per PWM period (the period's first step): phase currents a and b
//!   sampled through two shunts (quantised to `current_lsb_a`), Clarke and Park with the
//!   encoder angle estimate; PI on `i_d` (reference 0) and `i_q` designed for
//!   `current_bandwidth_hz` by pole-zero cancellation (`K_p = L ω_c`, `K_i = R ω_c`), with
//!   the back-EMF and cross-coupling decoupled; the voltage vector limited to
//!   `max_modulation · V_bus / √3` (the linear range of space-vector PWM), integrators frozen
//!   while it is limited; min-max (space-vector) common-mode injection into three leg
//!   duties. As in the firmware, the duties computed from the currents sampled at a period's
//!   start are loaded for the next period (the compute delay), so the inverse Park turns
//!   them by the PLL angle advanced 1.5 periods — the middle of the period they act in
//!   (ODrive's `pwm_phase = phase + 1.5 · current_meas_period · phase_vel`). The delay also
//!   takes the current loop off the plant steps' critical path.
//! * **Encoder PLL**, at the current-loop rate: the encoder count (`encoder_cpr` per
//!   mechanical turn; a hub motor's Hall sensors give `6 · pole pairs`) tracked by a
//!   second-order PLL (ODrive's: `K_p = 2 ω_pll`, `K_i = K_p² / 4`); its position is the
//!   commutation angle, its velocity the measured speed.
//! * **Speed loop**, once per control period: PI from the speed error (rpm) to the `i_q`
//!   reference, limited to `±current_limit_a` (conditional integration).
//!
//! # PWM
//! * `switching`: centre-aligned PWM, each leg high during the middle `d · T_pwm` of the
//!   period; each step receives the leg voltages averaged over the step (the exact
//!   volt-seconds of the carrier, as the six-step drive's buck).
//! * `averaged`: each leg at `d · V_bus` throughout the period (the mean-value inverter).

use serde::{Deserialize, Serialize};

use std::sync::Arc;

use crate::drive::{DriveStart, StepSums};
use crate::params::DriveParams;
use crate::plant::{friction_torque, limit};

const SQRT_3: f64 = 1.732_050_807_568_877_2;
const TAU: f64 = core::f64::consts::TAU;

/// What a drive's motor and power stage are (`kind` in `[drive]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DriveKind {
    /// Trapezoidal BLDC, Hall-sensor six-step commutation, synchronous-buck DC link (the
    /// reference work's drive).
    #[default]
    SixStep,
    /// Sinusoidal PMSM under field-oriented current control, space-vector PWM from a
    /// battery (ODrive, VESC). Uses [`DriveParams`]' `pole_pairs`, `phase_resistance_ohm`,
    /// `flux_linkage_wb`, `rotor_inertia_kg_m2`, `pwm_hz` (also the current-loop rate),
    /// `control_hz` (the speed loop), the wheel and the gear, and its own [`FocParams`];
    /// the six-step fields (inductances, back-EMF shape, devices, buck, voltage loop, speed
    /// gains in V/rpm) are unused.
    Foc,
}

/// The FOC drive's own parameters (`[drive.foc]`). The defaults are the ODrive hub-motor
/// set of `drive-sim/docs/foc-parameter-sources.md`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FocParams {
    /// d-axis inductance, H.
    pub d_inductance_h: f64,
    /// q-axis inductance, H.
    pub q_inductance_h: f64,
    /// Battery open-circuit voltage at full charge, V.
    pub battery_full_v: f64,
    /// Battery open-circuit voltage at empty, V.
    pub battery_empty_v: f64,
    /// Battery internal resistance, Ω.
    pub battery_resistance_ohm: f64,
    /// Battery capacity, A·h.
    pub battery_capacity_ah: f64,
    /// State of charge at the start, `[0, 1]`.
    pub state_of_charge: f64,
    /// Current-loop bandwidth the PI gains are designed for, Hz.
    pub current_bandwidth_hz: f64,
    /// Limit of the `i_q` reference (the drive's current limit), A.
    pub current_limit_a: f64,
    /// Speed PI proportional gain, A of `i_q` per rpm of error.
    pub speed_kp_a_per_rpm: f64,
    /// Speed PI integral gain, A per (rpm·s).
    pub speed_ki_a_per_rpm_s: f64,
    /// Encoder PLL bandwidth, rad/s.
    pub pll_bandwidth_rad_s: f64,
    /// Encoder counts per mechanical turn.
    pub encoder_cpr: u32,
    /// Current measurement resolution, A per ADC count.
    pub current_lsb_a: f64,
    /// Voltage vector limit as a fraction of the linear SVPWM range `V_bus / √3`, `(0, 1]`.
    pub max_modulation: f64,
}

impl Default for FocParams {
    fn default() -> Self {
        Self {
            d_inductance_h: 0.336e-3,
            q_inductance_h: 0.336e-3,
            battery_full_v: 42.0,
            battery_empty_v: 30.0,
            battery_resistance_ohm: 0.25,
            battery_capacity_ah: 4.4,
            state_of_charge: 0.7,
            current_bandwidth_hz: 100.0 / TAU,
            current_limit_a: 10.0,
            speed_kp_a_per_rpm: 0.030,
            speed_ki_a_per_rpm_s: 0.15,
            pll_bandwidth_rad_s: 100.0,
            encoder_cpr: 90,
            current_lsb_a: 0.0201,
            max_modulation: 0.95,
        }
    }
}

impl FocParams {
    /// Every parameter by name (`foc.` prefixed), for the dataset manifest.
    pub fn named_values(&self) -> [(&'static str, f64); 15] {
        [
            ("foc.d_inductance_h", self.d_inductance_h),
            ("foc.q_inductance_h", self.q_inductance_h),
            ("foc.battery_full_v", self.battery_full_v),
            ("foc.battery_empty_v", self.battery_empty_v),
            ("foc.battery_resistance_ohm", self.battery_resistance_ohm),
            ("foc.battery_capacity_ah", self.battery_capacity_ah),
            ("foc.state_of_charge", self.state_of_charge),
            ("foc.current_bandwidth_hz", self.current_bandwidth_hz),
            ("foc.current_limit_a", self.current_limit_a),
            ("foc.speed_kp_a_per_rpm", self.speed_kp_a_per_rpm),
            ("foc.speed_ki_a_per_rpm_s", self.speed_ki_a_per_rpm_s),
            ("foc.pll_bandwidth_rad_s", self.pll_bandwidth_rad_s),
            ("foc.encoder_cpr", f64::from(self.encoder_cpr)),
            ("foc.current_lsb_a", self.current_lsb_a),
            ("foc.max_modulation", self.max_modulation),
        ]
    }

    /// Checks every parameter; the error names the offending one.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        for (name, value) in self.named_values() {
            if !value.is_finite() {
                return Err((name, format!("not a finite number ({value})")));
            }
            let may_be_zero = matches!(
                name,
                "foc.battery_resistance_ohm"
                    | "foc.state_of_charge"
                    | "foc.speed_kp_a_per_rpm"
                    | "foc.speed_ki_a_per_rpm_s"
                    | "foc.current_lsb_a"
            );
            if value < 0.0 || (!may_be_zero && value == 0.0) {
                return Err((name, format!("must be > 0, got {value}")));
            }
        }
        if self.state_of_charge > 1.0 {
            return Err((
                "foc.state_of_charge",
                format!("must be in [0, 1], got {}", self.state_of_charge),
            ));
        }
        if self.max_modulation > 1.0 {
            return Err((
                "foc.max_modulation",
                format!(
                    "must be in (0, 1] (the linear range of SVPWM), got {}",
                    self.max_modulation
                ),
            ));
        }
        if self.battery_empty_v >= self.battery_full_v {
            return Err(("foc.battery_empty_v", "must be below battery_full_v".into()));
        }
        Ok(())
    }

    /// Open-circuit battery voltage at state of charge `soc`, V.
    pub fn open_circuit_v(&self, soc: f64) -> f64 {
        self.battery_empty_v + limit(soc, 0.0, 1.0) * (self.battery_full_v - self.battery_empty_v)
    }
}

/// `(cos, sin)` of `(c, s)` turned by the small angle `d` (rad): fifth-order Taylor rotation
/// (the angle error is `d⁷/5040` per call), renormalised to first order.
#[inline(always)]
fn rotate(a: (f64, f64), d: f64) -> (f64, f64) {
    renormalised(rotate_unnormalised(a, d))
}

/// `x` rounded to the nearest integer (ties to even) for `|x| < 2⁵¹`: adding and taking away
/// `1.5 · 2⁵²` leaves no fraction bits (two adds: no conversion and no library call, the
/// x86-64 baseline has no rounding instruction).
#[inline(always)]
fn round(x: f64) -> f64 {
    const SHIFT: f64 = 6_755_399_441_055_744.0;
    (x + SHIFT) - SHIFT
}

/// `⌊x⌋` for `|x| < 2⁵¹` (see [`round`]).
#[inline(always)]
fn floor(x: f64) -> f64 {
    let r = round(x);
    if r > x { r - 1.0 } else { r }
}

/// [`rotate`] without the renormalisation: the length drifts by rounding only (the
/// truncated series' gain is `1 + O(d⁸)`), so a chain of them is renormalised now and then.
#[inline(always)]
fn rotate_unnormalised((c, s): (f64, f64), d: f64) -> (f64, f64) {
    let d2 = d * d;
    let cd = 1.0 - 0.5 * d2 * (1.0 - d2 * (1.0 / 12.0));
    let sd = d * (1.0 - d2 * (1.0 / 6.0) * (1.0 - d2 * (1.0 / 20.0)));
    (c * cd - s * sd, s * cd + c * sd)
}

/// `(c, s)` scaled to unit length, to first order (for lengths near 1).
#[inline(always)]
fn renormalised((c, s): (f64, f64)) -> (f64, f64) {
    let norm = 1.5 - 0.5 * (c * c + s * s);
    (c * norm, s * norm)
}

/// The legs' duties for the stator-frame voltages `(m_α, m_β)` per volt of the bus:
/// min-max (space-vector) common mode, clipped to `[0, 1]` (which the linear range, `|m| ≤
/// 1/√3`, never reaches).
#[inline(always)]
fn duties((m_alpha, m_beta): (f64, f64)) -> [f64; 3] {
    let m_a = m_alpha;
    let m_b = -0.5 * m_alpha + 0.5 * SQRT_3 * m_beta;
    let m_c = -0.5 * m_alpha - 0.5 * SQRT_3 * m_beta;
    let common = -0.5 * (m_a.max(m_b).max(m_c) + m_a.min(m_b).min(m_c));
    [m_a, m_b, m_c].map(|m| limit(0.5 + m + common, 0.0, 1.0))
}

/// The fraction of step `j` (of `n` in the PWM period) during which a centre-aligned leg of
/// duty `d` is high.
#[inline(always)]
fn centred_on_fraction(d: f64, j: f64, n: f64) -> f64 {
    let (on, off) = (0.5 * n * (1.0 - d), 0.5 * n * (1.0 + d));
    limit(off.min(j + 1.0) - on.max(j), 0.0, 1.0)
}

/// The PMSM's constants for one step: its length `h`, and for the angle's and the speed's
/// extrapolation the lengths of the two steps before it and of the one after.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct MotorCoeffs {
    p: f64,
    r: f64,
    l_d: f64,
    l_q: f64,
    psi: f64,
    /// `(1 + hR/2L_q)(1 − hR/2L_d)`, `(1 + hR/2L_d)(1 − hR/2L_q)`: the trapezoid's
    /// diagonal at standstill, times its determinant there.
    keep_d: f64,
    keep_q: f64,
    /// `(1 + hR/2L_q) h/L_d`, `(1 + hR/2L_d) h/L_q`: the voltage gains at standstill, times
    /// the determinant.
    gain_d: f64,
    gain_q: f64,
    /// `hL_q/L_d`, `hL_d/L_q`: twice the cross-coupling per unit `ω_e`.
    couple_d: f64,
    couple_q: f64,
    /// `h/2L_q`, `h/2L_d`: the crossed voltage gains per unit of `couple_*`.
    half_h_over_l_q: f64,
    half_h_over_l_d: f64,
    /// `(h/2)²`: the coupling's determinant term per unit `ω_e²`.
    quarter_h2: f64,
    /// `1 / ((1 + hR/2L_d)(1 + hR/2L_q))`.
    inv_det0: f64,
    torque_gain: f64,
    h_over_j: f64,
    h_over_2pi: f64,
    /// The electrical speed at the step's middle from the speeds at the starts of the two
    /// steps before (`ω₁`, `ω₂`): `mid.0 ω₁ + mid.1 ω₂` (the line through them, times `p`).
    mid: (f64, f64),
    /// The turn from the step's middle to the next one's, rad: `turn.0 ω₁ + turn.1 ω₂` (the
    /// same line at the midpoint of the two middles, times `p` and their distance).
    turn: (f64, f64),
    /// `p` times half the next step: the turn from the present to the next step's middle
    /// per rad/s.
    next_half_turn: f64,
    /// `(h − h_ref) / 4π`, `h_ref` the drive's whole step: what this step adds to the
    /// trapezoid's angle beyond [`Pmsm::turns`]' closed form, per rad/s of speed gained.
    turns_fix: f64,
}

impl MotorCoeffs {
    /// A step of `h` after steps of `before = (h₂, h₁)` (h₁ the last), followed by one of
    /// `next`, on a drive whose whole step is `h_ref`.
    fn new(p: &DriveParams, before: (f64, f64), h: f64, next: f64, h_ref: f64) -> Self {
        let pp = f64::from(p.pole_pairs);
        let f = &p.foc;
        let (r, l_d, l_q) = (p.phase_resistance_ohm, f.d_inductance_h, f.q_inductance_h);
        let (a_d, a_q) = (0.5 * h * r / l_d, 0.5 * h * r / l_q);
        let (h2, h1) = before;
        // ω(t) = ω₁ + (ω₁ − ω₂)(t − t₁)/h₂, t₁ the last step's start, this step at t₁ + h₁.
        let line = |from_t1: f64| (pp * (1.0 + from_t1 / h2), -pp * from_t1 / h2);
        let (mid_1, mid_2) = line(h1 + 0.5 * h);
        let (to_1, to_2) = line(h1 + 0.75 * h + 0.25 * next);
        let distance = 0.5 * (h + next);
        Self {
            p: pp,
            r,
            l_d,
            l_q,
            psi: p.flux_linkage_wb,
            keep_d: (1.0 + a_q) * (1.0 - a_d),
            keep_q: (1.0 + a_d) * (1.0 - a_q),
            gain_d: (1.0 + a_q) * h / l_d,
            gain_q: (1.0 + a_d) * h / l_q,
            couple_d: h * l_q / l_d,
            couple_q: h * l_d / l_q,
            half_h_over_l_q: 0.5 * h / l_q,
            half_h_over_l_d: 0.5 * h / l_d,
            quarter_h2: 0.25 * h * h,
            inv_det0: 1.0 / ((1.0 + a_d) * (1.0 + a_q)),
            torque_gain: 1.5 * pp,
            h_over_j: h / p.total_inertia_kg_m2(),
            h_over_2pi: h / TAU,
            mid: (mid_1, mid_2),
            turn: (to_1 * distance, to_2 * distance),
            next_half_turn: 0.5 * pp * next,
            turns_fix: 0.5 * (h - h_ref) / TAU,
        }
    }
}

/// Power flows of one [`Pmsm::step`], W (step means).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PmsmPower {
    /// Electrical power into the motor, `1.5 (u_d i_d + u_q i_q)`.
    pub electrical_w: f64,
    /// Copper loss, `1.5 R (i_d² + i_q²)`.
    pub copper_w: f64,
    /// Mechanical power to the load and friction, `T_load · ω`.
    pub load_w: f64,
}

/// The PMSM plant in the rotor frame (see the module docs), driven by stator-frame voltages.
#[derive(Debug, Clone)]
pub struct Pmsm {
    /// The constants of a whole step between whole steps.
    c: MotorCoeffs,
    linear_friction: f64,
    quadratic_friction: f64,
    /// d-axis current (amplitude-invariant), A.
    pub i_d_a: f64,
    /// q-axis current (amplitude-invariant), A.
    pub i_q_a: f64,
    /// Mechanical speed, rad/s.
    pub speed_rad_s: f64,
    /// The speeds one and two steps earlier, rad/s: they extrapolate the speed over the
    /// step (second order, and without waiting for the last step's new speed: the
    /// currents' update does not lengthen the loop-carried chain through the speed).
    previous_speeds: (f64, f64),
    /// Electrical angle at the middle of the next step (at the present speed; to within
    /// `p·h·(ω − ω₀)/2`, see [`Self::step`]) as `(cos, sin)`: the angle the step's voltages
    /// are turned into the rotor frame at.
    mid_angle: (f64, f64),
    /// `p` times half the next step's length, s (see [`MotorCoeffs`]).
    next_half_turn: f64,
    /// The mechanical angle by the steps' start speeds, turns (unwrapped: the encoder counts
    /// it; [`Self::turns`] makes it the trapezoid's).
    left_turns: f64,
    /// The speed `left_turns` started from, rad/s.
    start_speed_rad_s: f64,
}

impl Pmsm {
    /// A motor of `p` (its `foc` inductances) at rest at angle 0, integrated with step
    /// `step_s`, with friction `linear · ω + quadratic · ω|ω|`.
    pub fn new(p: &DriveParams, step_s: f64, linear: f64, quadratic: f64) -> Self {
        let h = step_s;
        let c = MotorCoeffs::new(p, (h, h), h, h, h);
        Self {
            c,
            linear_friction: linear,
            quadratic_friction: quadratic,
            i_d_a: 0.0,
            i_q_a: 0.0,
            speed_rad_s: 0.0,
            previous_speeds: (0.0, 0.0),
            mid_angle: (1.0, 0.0),
            next_half_turn: c.next_half_turn,
            left_turns: 0.0,
            start_speed_rad_s: 0.0,
        }
    }

    /// Sets the mechanical angle (and with it the electrical one), turns, and the speed,
    /// rad/s, before a first step of `first_step_s`.
    fn set_state(&mut self, turns: f64, speed_rad_s: f64, first_step_s: f64) {
        self.left_turns = turns;
        self.start_speed_rad_s = speed_rad_s;
        self.speed_rad_s = speed_rad_s;
        self.previous_speeds = (speed_rad_s, speed_rad_s);
        self.next_half_turn = 0.5 * self.c.p * first_step_s;
        let theta = TAU * self.c.p * turns + self.half_turn();
        self.mid_angle = (theta.cos(), theta.sin());
    }

    /// Renormalises the angle (the steps leave that to their caller, once in a while).
    #[inline(always)]
    pub fn renormalise(&mut self) {
        self.mid_angle = renormalised(self.mid_angle);
    }

    /// Half the next step's electrical turn at the present speed, rad.
    #[inline(always)]
    fn half_turn(&self) -> f64 {
        self.next_half_turn * self.speed_rad_s
    }

    /// The electrical angle now as `(cos, sin)`.
    #[inline(always)]
    fn angle(&self) -> (f64, f64) {
        // Unit to rounding: `mid_angle` is renormalised once a PWM period and turned by the
        // series only, whose gain is 1 + O(d⁸).
        rotate_unnormalised(self.mid_angle, -self.half_turn())
    }

    /// The mechanical angle, turns (unwrapped): the step-mean speeds' sum, which is the start
    /// speeds' plus half a whole step of the speed gained since the start (kept so that no
    /// step waits for its new speed; a step of another length adds its difference).
    pub fn turns(&self) -> f64 {
        self.left_turns + 0.5 * self.c.h_over_2pi * (self.speed_rad_s - self.start_speed_rad_s)
    }

    /// The electrical angle in `(−π, π]`, rad.
    pub fn electrical_angle_rad(&self) -> f64 {
        let (c, s) = self.angle();
        s.atan2(c)
    }

    /// Electromagnetic torque `1.5 p (ψ i_q + (L_d − L_q) i_d i_q)`, N·m.
    #[inline(always)]
    pub fn torque_nm(&self) -> f64 {
        let c = &self.c;
        c.torque_gain * (c.psi * self.i_q_a + (c.l_d - c.l_q) * self.i_d_a * self.i_q_a)
    }

    /// Friction torque at speed `w`, N·m.
    #[inline(always)]
    pub fn friction_nm(&self, w: f64) -> f64 {
        friction_torque(self.linear_friction, self.quadratic_friction, w)
    }

    /// Phase currents a and b (c = −a − b), A.
    #[inline(always)]
    pub fn phase_currents_a(&self) -> (f64, f64) {
        let (c, s) = self.angle();
        let i_alpha = c * self.i_d_a - s * self.i_q_a;
        let i_beta = s * self.i_d_a + c * self.i_q_a;
        (i_alpha, -0.5 * i_alpha + 0.5 * SQRT_3 * i_beta)
    }

    /// Magnetic and kinetic energy, J.
    pub fn stored_energy_j(&self, p: &DriveParams) -> f64 {
        let c = &self.c;
        0.75 * (c.l_d * self.i_d_a * self.i_d_a + c.l_q * self.i_q_a * self.i_q_a)
            + 0.5 * p.total_inertia_kg_m2() * self.speed_rad_s * self.speed_rad_s
    }

    /// Advances one whole step with the stator-frame voltages `(u_α, u_β)` (amplitude-
    /// invariant: `u_α = u_a`, `u_β = (u_b − u_c)/√3`) held over it and the external load
    /// `load_nm` (friction is added here). The angle is not renormalised: call
    /// [`Self::renormalise`] every few thousand steps or more often.
    #[inline(always)]
    pub fn step(&mut self, u_alpha: f64, u_beta: f64, load_nm: f64) -> PmsmPower {
        let c = self.c;
        self.step_by(&c, u_alpha, u_beta, load_nm)
    }

    /// [`Self::step`] by a step of `c` (a drive's plan cuts some steps short).
    #[inline(always)]
    fn step_by(&mut self, c: &MotorCoeffs, u_alpha: f64, u_beta: f64, load_nm: f64) -> PmsmPower {
        let w = self.speed_rad_s;
        let (w1, w2) = self.previous_speeds;
        // The electrical speed at the middle of this step and the turn of the mid-angle to
        // the next step's middle, extrapolated from the two earlier steps' starts.
        let w_e = c.mid.0 * w1 + c.mid.1 * w2;
        let turn = c.turn.0 * w1 + c.turn.1 * w2;
        let (cm, sm) = self.mid_angle;
        let u_d = cm * u_alpha + sm * u_beta;
        let u_q = -sm * u_alpha + cm * u_beta - w_e * c.psi;
        let (i_d0, i_q0) = (self.i_d_a, self.i_q_a);
        // The trapezoid (I − hA/2) i' = (I + hA/2) i + h/L u, A the currents' 2 × 2 system
        // at ω_e (u_q with the back-EMF), solved by Cramer's rule: i' = N / det, with
        // 1/det ≈ (1/det₀)(1 − ε + ε²), ε = (hω_e/2)²/det₀.
        let w_e2 = w_e * w_e;
        let (c2_d, c2_q) = (w_e * c.couple_d, w_e * c.couple_q);
        let cross = w_e2 * c.quarter_h2;
        let eps = cross * c.inv_det0;
        let inv_det = c.inv_det0 * (1.0 - eps * (1.0 - eps));
        let n_d =
            (c.keep_d - cross) * i_d0 + c2_d * (i_q0 + c.half_h_over_l_q * u_q) + c.gain_d * u_d;
        let n_q =
            (c.keep_q - cross) * i_q0 - c2_q * (i_d0 + c.half_h_over_l_d * u_d) + c.gain_q * u_q;
        let (i_d, i_q) = (n_d * inv_det, n_q * inv_det);
        self.i_d_a = i_d;
        self.i_q_a = i_q;
        let (m_d, m_q) = (0.5 * (i_d + i_d0), 0.5 * (i_q + i_q0));
        let torque = c.torque_gain * (c.psi * m_q + (c.l_d - c.l_q) * m_d * m_q);
        // `w + h/J (T − load − friction(w))`, grouped so that the chain from `w` to its
        // successor is one multiply and two adds.
        let (lin, quad) = (self.linear_friction, self.quadratic_friction);
        let w_new = w * (1.0 - c.h_over_j * lin) + c.h_over_j * (torque - load_nm)
            - c.h_over_j * quad * w * w.abs();
        let total_load = load_nm + self.friction_nm(w);
        self.speed_rad_s = w_new;
        self.previous_speeds = (w, w1);
        self.mid_angle = rotate_unnormalised(self.mid_angle, turn);
        self.next_half_turn = c.next_half_turn;
        self.left_turns += c.h_over_2pi * w + c.turns_fix * (w_new - w);
        PmsmPower {
            electrical_w: 1.5 * (u_d * m_d + (u_q + w_e * c.psi) * m_q),
            copper_w: 1.5 * c.r * (m_d * m_d + m_q * m_q),
            load_w: total_load * 0.5 * (w + w_new),
        }
    }
}

/// The controller's constants.
#[derive(Debug, Clone, Copy)]
struct ControlCoeffs {
    p: f64,
    l_d: f64,
    l_q: f64,
    psi: f64,
    h_per_charge: f64,
    pwm_period: f64,
    /// `1 / units per PWM period`: a period's mean from its sum.
    per_unit_of_period: f64,
    kp_d: f64,
    kp_q: f64,
    /// The current PIs' integral gain × the period (`R ω_c T`: the same on both axes).
    ki_t: f64,
    speed_kp: f64,
    speed_ki_t: f64,
    pll_kp: f64,
    pll_ki: f64,
    cpr: f64,
    counts_to_rad: f64,
    inv_lsb: f64,
}

/// One step of a FOC drive's [`StepPlan`].
#[derive(Debug, Clone, Copy, PartialEq)]
struct PlannedStep {
    /// Its constants: an index into [`StepPlan::coeffs`].
    coeffs: usize,
    /// Its length in units of the plan (its weight in the control period's sums).
    units: f64,
    /// Where it starts in its PWM period, and the period's length, in lengths of the step
    /// (the centred PWM's `j` and `n`).
    pwm_at: f64,
    pwm_steps: f64,
    /// A PWM period starts with it (the current loop runs first).
    starts_period: bool,
    /// A control period ends with it.
    ends_tick: bool,
}

/// The steps of a FOC drive over one cycle of its PWM and control periods: whole steps
/// from each PWM period's start, cut short where a control period ends within one (the
/// samples and the speed loop are at the control periods' edges), with the constants of
/// each length and neighbourhood.
#[derive(Debug)]
pub(crate) struct StepPlan {
    coeffs: Vec<MotorCoeffs>,
    steps: Vec<PlannedStep>,
    /// Units per whole step, per PWM period and per control period: what sets the steps'
    /// edges.
    layout: (usize, usize, usize),
    /// Whether any step is cut (else every step is whole, one unit, of one set of
    /// constants).
    cuts: bool,
}

/// The most steps a drive's plan may hold in its cycle (the timing check refuses longer ones).
pub const MAX_PLANNED_STEPS: usize = 1 << 16;

/// The steps in a cycle of whole steps of `per_step` units in PWM periods of `per_pwm`, cut
/// at control periods of `per_tick` (`per_step` divides `per_pwm`), and the cycle's units
/// (saturating: a cycle too long to count is too long to plan).
pub fn planned_steps(per_step: usize, per_pwm: usize, per_tick: usize) -> (usize, usize) {
    let gcd = |mut a: usize, mut b: usize| {
        while b != 0 {
            (a, b) = (b, a % b);
        }
        a
    };
    let lcm = |a: usize, b: usize| (a / gcd(a, b)).saturating_mul(b);
    let cycle = lcm(per_pwm, per_tick);
    // The edges of whole steps, plus those of control periods, less those that are both.
    let both = cycle / lcm(per_step, per_tick);
    let steps = (cycle / per_step - both).saturating_add(cycle / per_tick);
    (steps, cycle)
}

impl StepPlan {
    /// The plan of drive `p` for `start`'s timing.
    fn new(p: &DriveParams, start: &DriveStart) -> Self {
        let (unit, per_step) = (start.step_s, start.units_per_step);
        let (per_pwm, per_tick) = (start.steps_per_pwm, start.steps_per_tick);
        let (count, cycle) = planned_steps(per_step, per_pwm, per_tick);
        // The steps' edges in units: every whole step's and every control period's.
        let mut edges = Vec::with_capacity(count + 1);
        let mut t = 0;
        while t < cycle {
            edges.push(t);
            let (next_step, next_tick) =
                ((t / per_step + 1) * per_step, (t / per_tick + 1) * per_tick);
            t = next_step.min(next_tick);
        }
        edges.push(cycle);
        let n = edges.len() - 1;
        debug_assert_eq!(n, count);
        let length = |k: usize| (edges[k % n + 1] - edges[k % n]) as f64 * unit;
        let h_ref = per_step as f64 * unit;
        let mut coeffs: Vec<MotorCoeffs> = Vec::new();
        let steps = (0..n)
            .map(|k| {
                let c = MotorCoeffs::new(
                    p,
                    (length(k + 2 * n - 2), length(k + n - 1)),
                    length(k),
                    length(k + 1),
                    h_ref,
                );
                let index = coeffs.iter().position(|x| *x == c).unwrap_or_else(|| {
                    coeffs.push(c);
                    coeffs.len() - 1
                });
                let units = (edges[k + 1] - edges[k]) as f64;
                PlannedStep {
                    coeffs: index,
                    units,
                    pwm_at: (edges[k] % per_pwm) as f64 / units,
                    pwm_steps: per_pwm as f64 / units,
                    starts_period: edges[k] % per_pwm == 0,
                    ends_tick: edges[k + 1] % per_tick == 0,
                }
            })
            .collect();
        Self {
            cuts: coeffs.len() > 1 || per_step > 1,
            coeffs,
            steps,
            layout: (per_step, per_pwm, per_tick),
        }
    }
}

/// The FOC drive: PMSM, inverter, battery and controller (see the module docs).
#[derive(Debug, Clone)]
pub(crate) struct FocDrive {
    c: ControlCoeffs,
    foc: FocParams,
    pub motor: Pmsm,
    /// Units of the plan per control period.
    pub steps_per_tick: usize,
    plan: Arc<StepPlan>,
    /// The plan's next step.
    at: usize,
    soc: f64,
    /// Bus voltage over this PWM period, V, and its reciprocal.
    pub bus_v: f64,
    inv_bus_v: f64,
    /// Sum of the bus current over this PWM period's units, A.
    period_bus_a: f64,
    /// The legs' duties over this period (`switching` only), and those computed at its start
    /// for the next.
    duty: [f64; 3],
    next_duty: [f64; 3],
    /// This period's mean stator-frame voltages `(u_α, u_β)`, what `averaged` applies: the
    /// commanded vector — which the limit keeps in the linear range of space-vector PWM,
    /// where no duty clips and the legs' mean voltages are exactly it — on this period's bus.
    mean_voltage: (f64, f64),
    /// The vector computed for the next period per volt of the bus it was computed with (the
    /// inverter applies duties: the bus then may differ).
    next_modulation: (f64, f64),
    int_d: f64,
    int_q: f64,
    iq_ref: f64,
    speed_int: f64,
    /// PLL position (counts) and velocity (counts/s).
    pll_pos: f64,
    pll_vel: f64,
    /// `(cos, sin)` of the PLL's electrical angle.
    pll_angle: (f64, f64),
    /// The last measured `i_q`, A.
    pub iq_measured: f64,
}

impl FocDrive {
    /// A drive of `p` started as `start` says (its angle in mechanical turns).
    pub fn new(p: &DriveParams, start: &DriveStart) -> Self {
        let &DriveStart {
            step_s,
            steps_per_tick,
            steps_per_pwm,
            units_per_step,
            friction,
            speed_rad_s,
            angle_turns,
            load_nm,
        } = start;
        let plan = StepPlan::new(p, start);
        let f = p.foc;
        let pp = f64::from(p.pole_pairs);
        let pwm_period = steps_per_pwm as f64 * step_s;
        let w_c = TAU * f.current_bandwidth_hz;
        let pll_kp = 2.0 * f.pll_bandwidth_rad_s;
        let cpr = f64::from(f.encoder_cpr);
        let c = ControlCoeffs {
            p: pp,
            l_d: f.d_inductance_h,
            l_q: f.q_inductance_h,
            psi: p.flux_linkage_wb,
            h_per_charge: step_s / (3600.0 * f.battery_capacity_ah),
            pwm_period,
            per_unit_of_period: 1.0 / steps_per_pwm as f64,
            kp_d: f.d_inductance_h * w_c,
            kp_q: f.q_inductance_h * w_c,
            ki_t: p.phase_resistance_ohm * w_c * pwm_period,
            speed_kp: f.speed_kp_a_per_rpm,
            speed_ki_t: f.speed_ki_a_per_rpm_s / p.control_hz,
            pll_kp,
            pll_ki: 0.25 * pll_kp * pll_kp,
            cpr,
            counts_to_rad: TAU / cpr,
            inv_lsb: if f.current_lsb_a > 0.0 {
                1.0 / f.current_lsb_a
            } else {
                0.0
            },
        };
        let mut motor = Pmsm::new(p, units_per_step as f64 * step_s, friction.0, friction.1);
        motor.set_state(angle_turns, speed_rad_s, plan.steps[0].units * step_s);
        // The steady state: i_q carries the load, i_d = 0, the integrators hold them.
        let iq = (motor.friction_nm(speed_rad_s) + load_nm) / (1.5 * pp * c.psi);
        motor.i_q_a = iq;
        let open = f.open_circuit_v(f.state_of_charge);
        let bus_a = 1.5 * (p.phase_resistance_ohm * iq + pp * speed_rad_s * c.psi) * iq / open;
        // The first period's voltages: the steady state's, at that period's middle angle.
        let w_e = pp * speed_rad_s;
        let (u_d, u_q) = (-w_e * c.l_q * iq, p.phase_resistance_ohm * iq + w_e * c.psi);
        let angle = motor.angle();
        let (cm, sm) = rotate(angle, 0.5 * w_e * pwm_period);
        let steady = (cm * u_d - sm * u_q, sm * u_d + cm * u_q);
        let bus_v = open - f.battery_resistance_ohm * bus_a;
        let mut drive = Self {
            c,
            foc: f,
            pll_angle: angle,
            motor,
            steps_per_tick,
            plan: Arc::new(plan),
            at: 0,
            soc: f.state_of_charge,
            bus_v,
            inv_bus_v: 1.0 / bus_v,
            period_bus_a: bus_a * steps_per_pwm as f64,
            duty: [0.5; 3],
            next_duty: [0.5; 3],
            mean_voltage: steady,
            next_modulation: if bus_v > 0.0 {
                (steady.0 / bus_v, steady.1 / bus_v)
            } else {
                (0.0, 0.0)
            },
            int_d: 0.0,
            int_q: p.phase_resistance_ohm * iq,
            iq_ref: iq,
            speed_int: iq,
            pll_pos: angle_turns * cpr,
            pll_vel: speed_rad_s / c.counts_to_rad,
            iq_measured: iq,
        };
        drive.next_duty = duties(drive.next_modulation);
        drive
    }

    /// The speed loop, once per control period: the `i_q` reference for `ref_rpm`.
    #[inline(always)]
    pub fn control(&mut self, ref_rpm: f64) {
        let measured_rpm = self.measured_speed_rad_s() * crate::drive::RAD_S_TO_RPM;
        let lim = self.foc.current_limit_a;
        self.iq_ref = crate::drive::pi_step(
            self.c.speed_kp,
            self.c.speed_ki_t,
            &mut self.speed_int,
            ref_rpm - measured_rpm,
            -lim,
            lim,
        );
    }

    /// The PLL's speed, rad/s (mechanical): what the drive reports.
    #[inline(always)]
    pub fn measured_speed_rad_s(&self) -> f64 {
        self.pll_vel * self.c.counts_to_rad
    }

    /// The start of a PWM period: the battery after the last period's charge, then the
    /// current loop and the PLL (and with `SWITCHING` the legs' duties).
    #[inline(always)]
    fn period_start<const SWITCHING: bool>(&mut self) {
        self.soc -= self.c.h_per_charge * self.period_bus_a;
        let mean_a = self.period_bus_a * self.c.per_unit_of_period;
        self.period_bus_a = 0.0;
        self.bus_v = self.foc.open_circuit_v(self.soc) - self.foc.battery_resistance_ohm * mean_a;
        self.inv_bus_v = 1.0 / self.bus_v;
        self.motor.renormalise();
        let (m_alpha, m_beta) = self.next_modulation;
        self.mean_voltage = (m_alpha * self.bus_v, m_beta * self.bus_v);
        if SWITCHING {
            self.duty = self.next_duty;
        }
        self.current_loop::<SWITCHING>();
    }

    /// The current loop and the PLL (and with `SWITCHING` the legs' duties).
    #[inline(always)]
    fn current_loop<const SWITCHING: bool>(&mut self) {
        let c = self.c;
        let t = c.pwm_period;
        // Encoder and PLL.
        let count = floor(self.motor.turns() * c.cpr) + 0.5;
        let predicted = self.pll_pos + t * self.pll_vel;
        let err = count - predicted;
        let new_pos = predicted + t * c.pll_kp * err;
        self.pll_vel += t * c.pll_ki * err;
        let turn = c.p * (new_pos - self.pll_pos) * c.counts_to_rad;
        self.pll_angle = if turn.abs() < 0.1 {
            rotate(self.pll_angle, turn)
        } else {
            let theta = c.p * new_pos * c.counts_to_rad;
            (theta.cos(), theta.sin())
        };
        self.pll_pos = new_pos;
        // Two shunts, quantised; Clarke and Park with the PLL angle.
        let (i_a, i_b) = self.motor.phase_currents_a();
        let lsb = self.foc.current_lsb_a;
        let q = |x: f64| {
            if lsb > 0.0 {
                round(x * c.inv_lsb) * lsb
            } else {
                x
            }
        };
        let (i_a, i_b) = (q(i_a), q(i_b));
        let (i_alpha, i_beta) = (i_a, (i_a + 2.0 * i_b) * (1.0 / SQRT_3));
        let (ce, se) = self.pll_angle;
        let i_d = ce * i_alpha + se * i_beta;
        let i_q = -se * i_alpha + ce * i_beta;
        self.iq_measured = i_q;
        // PI with decoupling, the voltage vector limited to the linear SVPWM range.
        let w_e = c.p * self.measured_speed_rad_s();
        let (e_d, e_q) = (-i_d, self.iq_ref - i_q);
        let (int_d, int_q) = (self.int_d + c.ki_t * e_d, self.int_q + c.ki_t * e_q);
        let mut u_d = c.kp_d * e_d + int_d - w_e * c.l_q * i_q;
        let mut u_q = c.kp_q * e_q + int_q + w_e * (c.l_d * i_d + c.psi);
        let v_bus = self.bus_v;
        let u_max = self.foc.max_modulation * v_bus.max(0.0) * (1.0 / SQRT_3);
        let u2 = u_d * u_d + u_q * u_q;
        if u2 > u_max * u_max {
            let k = u_max / u2.sqrt();
            u_d *= k;
            u_q *= k;
        } else {
            self.int_d = int_d;
            self.int_q = int_q;
        }
        // Inverse Park at the next period's mid-angle (the firmware's 1.5-period phase
        // advance for its compute delay), for the legs' duties.
        let (cm, sm) = rotate_unnormalised(self.pll_angle, 1.5 * w_e * t);
        let inv_v = if v_bus > 0.0 { self.inv_bus_v } else { 0.0 };
        self.next_modulation = ((cm * u_d - sm * u_q) * inv_v, (sm * u_d + cm * u_q) * inv_v);
        if SWITCHING {
            self.next_duty = duties(self.next_modulation);
        }
    }

    /// The stator-frame phase voltages `(u_α, u_β)` of legs on for `legs` of the step: the
    /// legs' minus their mean (the neutral floats), Clarke.
    #[inline(always)]
    fn stator_voltage(&self, legs: [f64; 3]) -> (f64, f64) {
        let v_bus = self.bus_v;
        let mean = (legs[0] + legs[1] + legs[2]) * (1.0 / 3.0);
        (
            (legs[0] - mean) * v_bus,
            (legs[1] - legs[2]) * v_bus * (1.0 / SQRT_3),
        )
    }

    /// The next plant step of the plan with the external load `load_nm` (friction is added
    /// here), its sums weighted by its length in units; true when it ends a control period.
    #[inline(always)]
    pub fn step<const SWITCHING: bool>(&mut self, load_nm: f64, sums: &mut StepSums) -> bool {
        if self.plan.cuts {
            self.planned_step::<SWITCHING, true>(load_nm, sums)
        } else {
            self.planned_step::<SWITCHING, false>(load_nm, sums)
        }
    }

    /// [`Self::step`] of a plan with (`CUTS`) or without cut steps: without, every step is
    /// a whole one of one unit, by the motor's own constants.
    #[inline(always)]
    fn planned_step<const SWITCHING: bool, const CUTS: bool>(
        &mut self,
        load_nm: f64,
        sums: &mut StepSums,
    ) -> bool {
        let s = self.plan.steps[self.at];
        if s.starts_period {
            self.period_start::<SWITCHING>();
        }
        let (u_alpha, u_beta) = if SWITCHING {
            let (j, n) = (s.pwm_at, s.pwm_steps);
            self.stator_voltage(self.duty.map(|d| centred_on_fraction(d, j, n)))
        } else {
            self.mean_voltage
        };
        self.at += 1;
        if self.at == self.plan.steps.len() {
            self.at = 0;
        }
        let (power, units) = if CUTS {
            let c = &self.plan.coeffs[s.coeffs];
            (self.motor.step_by(c, u_alpha, u_beta, load_nm), s.units)
        } else {
            (self.motor.step(u_alpha, u_beta, load_nm), 1.0)
        };
        // The bus carries the motor's power (the legs' duty-weighted phase currents).
        let bus_a = power.electrical_w * self.inv_bus_v;
        self.period_bus_a += units * bus_a;
        sums.dc_current += units * bus_a;
        sums.last_dc_current = bus_a;
        sums.dc_voltage += units * self.bus_v;
        sums.speed += units * self.motor.speed_rad_s;
        sums.reported_speed += units * self.measured_speed_rad_s();
        sums.motor_current += units * self.iq_measured;
        sums.pair_current += units * self.iq_measured;
        s.ends_tick
    }

    /// The plant steps of one control period.
    #[inline(always)]
    pub fn run_steps<const SWITCHING: bool>(&mut self, load_nm: f64, sums: &mut StepSums) {
        if self.plan.cuts {
            while !self.planned_step::<SWITCHING, true>(load_nm, sums) {}
        } else {
            while !self.planned_step::<SWITCHING, false>(load_nm, sums) {}
        }
    }

    /// The plant steps of one control period of two drives of the same plan at the same
    /// step, alternated so that the CPU overlaps their (latency-bound) integrations.
    #[inline(always)]
    pub fn run_steps_pair<const SWITCHING: bool>(
        a: (&mut Self, f64, &mut StepSums),
        b: (&mut Self, f64, &mut StepSums),
    ) {
        #[inline(always)]
        fn pair<const S: bool, const C: bool>(
            (a, load_a, sums_a): (&mut FocDrive, f64, &mut StepSums),
            (b, load_b, sums_b): (&mut FocDrive, f64, &mut StepSums),
        ) {
            loop {
                let end = a.planned_step::<S, C>(load_a, sums_a);
                b.planned_step::<S, C>(load_b, sums_b);
                if end {
                    break;
                }
            }
        }
        if a.0.plan.cuts {
            pair::<SWITCHING, true>(a, b);
        } else {
            pair::<SWITCHING, false>(a, b);
        }
    }

    /// Whether `other`'s steps have the same edges as this drive's from here on.
    pub fn steps_like(&self, other: &Self) -> bool {
        self.at == other.at && self.plan.layout == other.plan.layout
    }

    /// The battery's open-circuit voltage now, V.
    #[cfg(test)]
    fn open_circuit_v(&self) -> f64 {
        self.foc.open_circuit_v(self.soc)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hub() -> DriveParams {
        DriveParams {
            kind: DriveKind::Foc,
            pole_pairs: 15,
            phase_resistance_ohm: 0.2,
            flux_linkage_wb: 0.023,
            rotor_inertia_kg_m2: 0.01,
            pwm_hz: 25_000.0,
            control_hz: 10_000.0,
            wheel_radius_m: 0.0826,
            ..DriveParams::default()
        }
    }

    #[test]
    fn floor_and_round_by_addition_match_the_library() {
        for x in [
            0.0,
            -0.0,
            0.1,
            -0.1,
            2.5,
            -2.5,
            3.0,
            -3.0,
            1e15 + 0.5,
            -1e15 - 0.25,
            12345.999,
        ] {
            assert_eq!(floor(x), x.floor(), "floor {x}");
            assert_eq!(round(x), x.round_ties_even(), "round {x}");
        }
    }

    #[test]
    fn small_rotations_stay_on_the_exact_angle() {
        let mut a = (1.0, 0.0);
        let d = 0.03;
        for _ in 0..100_000 {
            a = rotate(a, d);
        }
        let theta: f64 = 3000.0;
        assert!((a.0 - theta.cos()).abs() < 1e-8, "{a:?}");
        assert!((a.1 - theta.sin()).abs() < 1e-8, "{a:?}");
    }

    #[test]
    fn a_centred_pwm_leg_carries_its_duty_over_the_period() {
        for d in [0.0, 0.13, 0.5, 0.97, 1.0] {
            let n = 8.0;
            let on: f64 = (0..8).map(|j| centred_on_fraction(d, j as f64, n)).sum();
            assert!((on - d * n).abs() < 1e-12, "duty {d}: {on}");
            // Centred: the first and last steps are mirror images.
            let (first, last) = (
                centred_on_fraction(d, 0.0, n),
                centred_on_fraction(d, 7.0, n),
            );
            assert!((first - last).abs() < 1e-12);
        }
    }

    /// A frictionless start at `speed_rad_s` under `load_nm`.
    fn start(
        step_s: f64,
        steps_per_tick: usize,
        steps_per_pwm: usize,
        speed_rad_s: f64,
        angle_turns: f64,
        load_nm: f64,
    ) -> DriveStart {
        DriveStart {
            step_s,
            steps_per_tick,
            steps_per_pwm,
            units_per_step: 1,
            friction: (0.0, 0.0),
            speed_rad_s,
            angle_turns,
            load_nm,
        }
    }

    /// A drive with its rotor held (an inertia no torque moves) and a fine encoder (a hub
    /// motor's Hall sensors leave the commutation angle up to 30° electrical off at
    /// standstill), for current-loop checks.
    fn locked(p: &DriveParams, step_s: f64) -> FocDrive {
        let p = DriveParams {
            rotor_inertia_kg_m2: 1e9,
            foc: FocParams {
                encoder_cpr: 1 << 14,
                ..p.foc
            },
            ..*p
        };
        let per_pwm = (1.0 / (p.pwm_hz * step_s)).round() as usize;
        FocDrive::new(&p, &start(step_s, per_pwm, per_pwm, 0.0, 0.1, 0.0))
    }

    #[test]
    fn a_plan_cuts_the_steps_a_control_period_ends_within() {
        // A VESC's timing: 80 µs steps (two 40 µs units), 80 µs PWM, 1 ms control.
        let p = DriveParams {
            pwm_hz: 12_500.0,
            control_hz: 1000.0,
            ..hub()
        };
        let vesc = DriveStart {
            units_per_step: 2,
            ..start(40e-6, 25, 2, 1.0, 0.0, 0.0)
        };
        assert_eq!(planned_steps(2, 2, 25), (26, 50));
        let plan = FocDrive::new(&p, &vesc).plan;
        let steps = &plan.steps;
        assert_eq!(steps.len(), 26);
        // Two control periods of 13 steps and 25 units each; 25 PWM periods.
        let ends: Vec<usize> = (0..26).filter(|&k| steps[k].ends_tick).collect();
        assert_eq!(ends, [12, 25]);
        for range in [0..13, 13..26] {
            assert_eq!(steps[range].iter().map(|s| s.units).sum::<f64>(), 25.0);
        }
        assert_eq!(steps.iter().filter(|s| s.starts_period).count(), 25);
        // The cut period: its halves end the first control period and start the second.
        let cut: Vec<usize> = (0..26).filter(|&k| steps[k].units == 1.0).collect();
        assert_eq!(cut, [12, 13]);
        assert!(steps[12].starts_period && !steps[13].starts_period);
        assert_eq!((steps[12].pwm_at, steps[13].pwm_at), (0.0, 1.0));
        // Whole steps between whole steps share one set of constants; the cut and the two
        // steps on either side of it have their own.
        assert_eq!(plan.coeffs.len(), 6);
        let whole: Vec<usize> = (0..26)
            .filter(|&k| steps[k].coeffs == steps[0].coeffs)
            .collect();
        assert_eq!(whole.len(), 26 - 5);
        // Whole steps throughout: one set, the cycle of the two periods.
        let plan = FocDrive::new(&hub(), &start(20e-6, 5, 2, 1.0, 0.0, 0.0)).plan;
        assert_eq!((plan.steps.len(), plan.coeffs.len()), (10, 1));
        assert_eq!(plan.coeffs[0], Pmsm::new(&hub(), 20e-6, 0.0, 0.0).c);
    }

    #[test]
    fn the_current_loop_has_its_design_bandwidth_and_holds_i_d_at_zero() {
        for (bandwidth_hz, switching) in [(200.0, false), (500.0, true)] {
            let p = DriveParams {
                foc: FocParams {
                    current_bandwidth_hz: bandwidth_hz,
                    current_lsb_a: 0.0,
                    d_inductance_h: 0.3e-3,
                    q_inductance_h: 0.4e-3,
                    ..FocParams::default()
                },
                ..hub()
            };
            let h = if switching { 1e-6 } else { 20e-6 };
            let mut d = locked(&p, h);
            d.iq_ref = 5.0;
            let mut sums = StepSums::default();
            let tau = 1.0 / (TAU * bandwidth_hz);
            let mut t63 = None;
            // i_d over each PWM period (its ripple in a period is the PWM's).
            let (mut worst_d, mut period_d): (f64, f64) = (0.0, 0.0);
            for k in 0..(10.0 * tau / h) as usize {
                if switching {
                    d.step::<true>(0.0, &mut sums);
                } else {
                    d.step::<false>(0.0, &mut sums);
                }
                period_d += d.motor.i_d_a * h * p.pwm_hz;
                if d.at == 0 {
                    worst_d = worst_d.max(period_d.abs());
                    period_d = 0.0;
                }
                if t63.is_none() && d.motor.i_q_a >= 5.0 * (1.0 - (-1.0f64).exp()) {
                    t63 = Some(k as f64 * h);
                }
            }
            let t63 = t63.expect("reaches 63 %");
            // The first-order response of the design, delayed by the sampling (≤ 1 period).
            let period = 1.0 / p.pwm_hz;
            assert!(
                t63 >= 0.9 * tau && t63 <= 1.1 * tau + period,
                "{bandwidth_hz} Hz: 63 % after {t63} s, design τ {tau} s"
            );
            assert!((d.motor.i_q_a - 5.0).abs() < 0.05, "{}", d.motor.i_q_a);
            assert!(worst_d < 0.05, "i_d reached {worst_d} A over a PWM period");
        }
    }

    #[test]
    fn the_voltage_vector_is_limited_to_the_linear_svpwm_range() {
        // A current demand the locked motor cannot reach at this bus voltage.
        let p = DriveParams {
            phase_resistance_ohm: 2.0,
            foc: FocParams {
                current_lsb_a: 0.0,
                battery_resistance_ohm: 0.0,
                ..FocParams::default()
            },
            ..hub()
        };
        for switching in [false, true] {
            let mut d = locked(&p, 20e-6);
            d.iq_ref = 1000.0;
            let mut sums = StepSums::default();
            for _ in 0..5000 {
                if switching {
                    d.step::<true>(0.0, &mut sums);
                } else {
                    d.step::<false>(0.0, &mut sums);
                }
            }
            let v_bus = d.open_circuit_v();
            let u_max = p.foc.max_modulation * v_bus / SQRT_3;
            // At standstill the steady current is u / R (amplitude-invariant).
            let i = d.motor.i_q_a.hypot(d.motor.i_d_a);
            assert!((i - u_max / 2.0).abs() < 0.01 * u_max / 2.0, "{i} A");
            if switching {
                // In the linear range no duty clips, and the legs' mean voltages are the
                // commanded vector (what `averaged` applies).
                assert!(
                    d.duty.iter().all(|x| (0.0..1.0).contains(x)),
                    "{:?}",
                    d.duty
                );
                let (a, b) = (d.stator_voltage(d.duty), d.mean_voltage);
                assert!((a.0 - b.0).abs() + (a.1 - b.1).abs() < 1e-12 * v_bus);
            }
        }
    }

    #[test]
    fn the_battery_sags_by_its_resistance_and_drains_by_its_charge() {
        let p = DriveParams {
            foc: FocParams {
                battery_capacity_ah: 0.001,
                ..FocParams::default()
            },
            ..hub()
        };
        let (h, per_pwm) = (20e-6, 2);
        let mut d = FocDrive::new(&p, &start(h, 4, per_pwm, 10.0, 0.0, 2.0));
        let mut sums = StepSums::default();
        // The first step's period start draws the preset period (the drive was running).
        let mut soc0 = 0.0;
        let (mut charge, mut period_a) = (0.0, 0.0);
        for k in 0..200_000 {
            if k % 4 == 0 {
                d.control(10.0 * crate::drive::RAD_S_TO_RPM);
            }
            if k % per_pwm == 0 {
                period_a = 0.0;
            }
            let before = sums.dc_current;
            d.step::<false>(2.0, &mut sums);
            if k == 0 {
                soc0 = d.soc;
            }
            charge += (sums.dc_current - before) * h;
            period_a += (sums.dc_current - before) / per_pwm as f64;
        }
        // The last period's charge is drawn at the next period's start.
        d.period_start::<false>();
        let drained = (soc0 - d.soc) * 3600.0 * p.foc.battery_capacity_ah;
        assert!(
            charge > 0.0 && (drained - charge).abs() < 1e-9 * charge,
            "{drained} vs {charge}"
        );
        let sag = d.open_circuit_v() - d.bus_v;
        let r = p.foc.battery_resistance_ohm;
        assert!((sag - r * period_a).abs() < 1e-9, "{sag} V at {period_a} A");
        assert!(sag > 0.01, "{sag} V");
    }
}
