//! The electrical and mechanical plant: BLDC motor, six-step inverter with freewheeling
//! diodes, synchronous buck DC link, shaft.
//!
//! # States
//! Phase currents `i_a, i_b, i_c` (two independent: the wye's neutral floats, so they sum to
//! zero — enforced exactly, not only numerically), mechanical speed `ω`, electrical angle
//! (in turns), buck inductor current `i_f` and DC-link capacitor voltage `v_dc`.
//!
//! # Integrator
//! Semi-implicit (symplectic) Euler with a fixed step `h`: phase currents and the inductor
//! current are advanced with the voltages at the start of the step, then the capacitor
//! voltage with the *new* currents; speed and angle are advanced explicitly from the
//! start-of-step torque and speed (this keeps the loop-carried dependency chain short; the
//! electromechanical mode, K_t/√(2L·J) ≈ 400 rad/s, has ω·h ≤ 0.008, so its explicit-Euler
//! growth (ω·h)²/2 ≤ 3e-5 per step is far below its resistive damping R·h/(2L) ≥ 2e-3 per
//! step). For the lossless LC part `x'' = -ω₀² x` this map has eigenvalues on the unit
//! circle while `ω₀·h < 2` (it preserves a modified energy), so the lightly damped filter
//! (ω₀ = 1/√(L_f C_f) = 21.3 krad/s, 3.4 kHz) neither gains nor loses energy numerically:
//! ω₀h = 0.11 at 5 µs, 0.43 at 20 µs. The stiffest coupled mode (filter + DC link + two
//! phase inductances) is below 1/√(C_f · L_f ∥ 2L) ≈ 30 krad/s, i.e. ω·h ≤ 0.6 at 20 µs. The
//! resistive parts are decays with time constants `L/R` = 1.1 ms (phases), `2L_f/R_f` =
//! 1.8 ms (filter) and, in the smoothed forward-drop region of a switched device, `2L/(2R +
//! 2·V_drop/I_smooth)` ≈ 27 µs; explicit Euler on a decay of time constant τ is stable for
//! `h < 2τ` and monotone for `h < τ`, so every step up to 20 µs is monotone.
//!
//! # Inverter
//! Hall-sensor six-step, 120° conduction: in each 60° sector one phase is switched to the
//! DC link (`high`), one to ground (`low`), one is off. A conducting device (switch or diode)
//! drops `V_drop·sign(i) + R_on·i`; for switched phases `sign` is smoothed linearly within
//! ±`device_drop_smoothing_a` so that a switched phase at near-zero current does not chatter.
//! The off phase keeps conducting through the opposite freewheeling diode (`i > 0`: lower
//! diode, terminal at `-V_drop`; `i < 0`: upper diode, terminal at `v_dc + V_drop`) until its
//! current reaches zero; the crossing is located inside the step (linear in the step, as the
//! Euler derivative is constant over it), the step is split there and the current is set to
//! exactly zero, after which the phase floats: its terminal sits at its back-EMF plus the
//! neutral voltage, and if that leaves the rails by more than a diode drop the corresponding
//! diode starts conducting again.
//!
//! # Direction
//! A drive is forward-only unless its controller reverses it ([`Plant::set_reverse`]): the
//! reverse sector table swaps the high and low phase of every sector, so the same unipolar DC
//! link drives the motor the other way. The off phase, its diodes and the DC-link current
//! (the current of the devices on the positive rail, now the low phase's) follow from the
//! roles unchanged.
//!
//! # DC link
//! The buck's switch node is `V_in` while the high-side switch is on and 0 otherwise
//! (synchronous: continuous conduction in both directions). The caller passes the switch-node
//! voltage *averaged over the step* (the PWM on-fraction inside the step times `V_in`), so the
//! inductor's volt-seconds are exact whatever the step — see [`crate::sim`]. The inverter
//! draws the current of the devices connected to the DC-link rail: the high phase's switch
//! current plus the off phase's upper-diode current (negative: freewheeling energy returned).

use crate::params::DriveParams;

/// A sector table: (high phase, low phase, off phase) for sectors starting at 30°, 90°, ….
type SectorTable = [(usize, usize, usize); 6];

/// Forward commutation: the phase switched to the DC link is the one whose back-EMF is on
/// its positive flat top, so a positive link voltage drives positive torque.
const SECTORS: SectorTable = [
    (0, 1, 2),
    (0, 2, 1),
    (1, 2, 0),
    (1, 0, 2),
    (2, 0, 1),
    (2, 1, 0),
];

/// Reverse commutation: high and low phases swapped, so the pair sees `−v_dc` and a
/// positive link voltage drives negative torque (a reversible drive's other direction).
const REVERSE_SECTORS: SectorTable = [
    (1, 0, 2),
    (2, 0, 1),
    (2, 1, 0),
    (0, 1, 2),
    (0, 2, 1),
    (1, 2, 0),
];

/// Constants derived once from [`DriveParams`] and the step.
#[derive(Debug, Clone, Copy)]
struct Coeffs {
    h: f64,
    r: f64,
    inv_l: f64,
    ke: f64,
    shape_gain: f64,
    v_drop: f64,
    r_on: f64,
    inv_smooth: f64,
    r_f: f64,
    // Products folded once (floating-point products are not reassociated by the compiler,
    // and the step is latency-bound): two-phase decay (R + R_on) and gains, drop slope,
    // filter decay and gain,
    // h/C_f, h/J, h·K_e/J, h·p/2π.
    two_phase_decay_on: f64,
    two_phase_gain: f64,
    two_phase_gain_2: f64,
    drop_per_smooth: f64,
    filter_decay: f64,
    filter_gain: f64,
    h_over_c_f: f64,
    h_over_j: f64,
    h_ke_over_j: f64,
    h_turns_per_rad: f64,
}

/// Power flows of one step, for energy-balance checks (see [`Plant::step_with_power`]).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PowerFlows {
    /// Power drawn from the supply, `v_switch · i_f`, W.
    pub supply_w: f64,
    /// Copper loss in the phase windings, W.
    pub phase_copper_w: f64,
    /// Conduction loss in the inverter devices, W.
    pub device_w: f64,
    /// Loss in the filter resistance, W.
    pub filter_w: f64,
    /// Mechanical power delivered to the load, `T_load · ω`, W.
    pub load_w: f64,
}

/// The plant state and its integrator.
///
/// Phase currents are kept by *role* in the current Hall sector (high, low, off phase) so
/// that the hot loop indexes nothing; they are permuted when the sector changes.
#[derive(Debug, Clone)]
pub struct Plant {
    c: Coeffs,
    linear_friction: f64,
    quadratic_friction: f64,
    sectors: &'static SectorTable,
    /// Whether `sectors` is [`REVERSE_SECTORS`] (kept apart: a `const` has no address of its
    /// own, so comparing `sectors` with `&REVERSE_SECTORS` depended on how the code was split
    /// into codegen units).
    reverse: bool,
    sector: usize,
    sector_lo: f64,
    sector_hi: f64,
    i_hi: f64,
    i_lo: f64,
    i_off: f64,
    /// Mechanical speed in rad/s.
    pub speed_rad_s: f64,
    /// Electrical angle in turns, `[0, 1)`.
    pub angle_turns: f64,
    /// Buck inductor current in amperes.
    pub filter_current_a: f64,
    /// DC-link capacitor voltage in volts.
    pub dc_voltage_v: f64,
}

/// The Hall sector (0..6) of electrical angle `turns` in `[0, 1)`.
#[inline(always)]
fn sector_of(turns: f64) -> usize {
    let w = turns * 6.0 - 0.5;
    let w = if w < 0.0 { w + 6.0 } else { w };
    (w as usize).min(5)
}

/// `x` limited to `[lo, hi]`, as two compare-selects (`maxsd`/`minsd`): unlike `f64::clamp`
/// it does not keep NaN (a NaN input gives `lo`), which the hot loop does not need — a NaN
/// state still propagates through the other terms of the step.
#[inline(always)]
pub(crate) fn limit(x: f64, lo: f64, hi: f64) -> f64 {
    let x = if x > lo { x } else { lo };
    if x < hi { x } else { hi }
}

/// Friction torque `linear·w + quadratic·w·|w|` at speed `w`, N·m.
#[inline(always)]
pub(crate) fn friction_torque(linear: f64, quadratic: f64, w: f64) -> f64 {
    linear * w + quadratic * w * w.abs()
}

/// The `[lo, hi)` bounds in turns of Hall sector `k` (sector 5 wraps: `lo > hi`).
fn sector_bounds(k: usize) -> (f64, f64) {
    let lo = (0.5 + k as f64) / 6.0;
    let hi = (1.5 + k as f64) / 6.0;
    (lo, if hi > 1.0 { hi - 1.0 } else { hi })
}

/// Normalised back-EMF of the phase whose angle offset is `offset` turns (`0`, `-1/3`,
/// `-2/3` for a, b, c) at electrical angle `u` in `[0, 1)`.
#[inline(always)]
fn shape_at(u: f64, offset: f64, k: f64) -> f64 {
    let x = u + 0.25 + offset; // in [-0.42, 1.25)
    let x = if x < 0.0 { x + 1.0 } else { x };
    let x = if x >= 1.0 { x - 1.0 } else { x };
    limit(k * (1.0 - 4.0 * (x - 0.5).abs()), -1.0, 1.0)
}

/// Angle offsets of phases a, b, c in turns.
const PHASE_OFFSET: [f64; 3] = [0.0, -1.0 / 3.0, -2.0 / 3.0];

impl Plant {
    /// A plant at rest with step `step_s`, friction coefficients as given.
    pub fn new(
        params: &DriveParams,
        step_s: f64,
        linear_nm_per_rad_s: f64,
        quadratic_nm_per_rad_s2: f64,
    ) -> Self {
        let h = step_s;
        let inv_l = 1.0 / params.phase_inductance_h();
        let inv_l_f = 1.0 / params.filter_inductance_h;
        let inv_j = 1.0 / params.total_inertia_kg_m2();
        let ke = params.back_emf_constant_v_s_per_rad();
        let turns_per_rad = f64::from(params.pole_pairs) / core::f64::consts::TAU;
        let c = Coeffs {
            two_phase_decay_on: 1.0
                - h * (params.phase_resistance_ohm + params.device_on_resistance_ohm) * inv_l,
            two_phase_gain: 0.5 * h * inv_l,
            two_phase_gain_2: h * inv_l,
            drop_per_smooth: params.device_drop_v / params.device_drop_smoothing_a,
            filter_decay: 1.0 - h * params.filter_resistance_ohm * inv_l_f,
            filter_gain: h * inv_l_f,
            h_over_c_f: h / params.filter_capacitance_f,
            h_over_j: h * inv_j,
            h_ke_over_j: h * ke * inv_j,
            h_turns_per_rad: h * turns_per_rad,
            h: step_s,
            r: params.phase_resistance_ohm,
            inv_l,
            ke,
            shape_gain: params.shape_gain(),
            v_drop: params.device_drop_v,
            r_on: params.device_on_resistance_ohm,
            inv_smooth: 1.0 / params.device_drop_smoothing_a,
            r_f: params.filter_resistance_ohm,
        };
        Self {
            c,
            linear_friction: linear_nm_per_rad_s,
            quadratic_friction: quadratic_nm_per_rad_s2,
            sectors: &SECTORS,
            reverse: false,
            sector: 0,
            sector_lo: sector_bounds(0).0,
            sector_hi: sector_bounds(0).1,
            i_hi: 0.0,
            i_lo: 0.0,
            i_off: 0.0,
            speed_rad_s: 0.0,
            angle_turns: 0.0,
            filter_current_a: 0.0,
            dc_voltage_v: 0.0,
        }
    }

    fn set_sector(&mut self, k: usize) {
        self.sector = k;
        (self.sector_lo, self.sector_hi) = sector_bounds(k);
    }

    /// Whether the drive commutes in reverse.
    pub fn is_reverse(&self) -> bool {
        self.reverse
    }

    /// Switches the commutation direction (the phase currents carry over). The controller
    /// does so only with the DC link near zero volts.
    pub fn set_reverse(&mut self, reverse: bool) {
        if reverse != self.is_reverse() {
            let i = self.phase_current_a();
            self.sectors = if reverse { &REVERSE_SECTORS } else { &SECTORS };
            self.reverse = reverse;
            self.assign_roles(i);
        }
    }

    fn assign_roles(&mut self, i: [f64; 3]) {
        let (hi, lo, off) = self.sectors[self.sector];
        self.i_hi = i[hi];
        self.i_lo = i[lo];
        self.i_off = i[off];
    }

    /// Phase currents a, b, c in amperes (into the motor); they sum to zero.
    pub fn phase_current_a(&self) -> [f64; 3] {
        let (hi, lo, off) = self.sectors[self.sector];
        let mut i = [0.0; 3];
        i[hi] = self.i_hi;
        i[lo] = self.i_lo;
        i[off] = self.i_off;
        i
    }

    /// Motor current: half the sum of the phase current magnitudes, A.
    #[inline(always)]
    pub fn motor_current_a(&self) -> f64 {
        0.5 * self.phase_current_magnitudes_a()
    }

    /// The conducting pair's current, `(i_hi − i_lo) / 2`, in the direction the DC link
    /// drives it: positive when the drive motors in its commutation direction, negative
    /// when it brakes (regenerates), A.
    #[inline(always)]
    pub fn pair_current_a(&self) -> f64 {
        0.5 * (self.i_hi - self.i_lo)
    }

    /// The sum of the phase current magnitudes, A.
    #[inline(always)]
    pub fn phase_current_magnitudes_a(&self) -> f64 {
        self.i_hi.abs() + self.i_lo.abs() + self.i_off.abs()
    }

    /// Friction torque at speed `w` in N·m.
    #[inline(always)]
    pub fn friction_nm(&self, w: f64) -> f64 {
        friction_torque(self.linear_friction, self.quadratic_friction, w)
    }

    /// Sets the state to the steady state (approximately) of speed `speed_rad_s` under a load
    /// torque `load_nm`: phase current `load / K_t,mean` in the sector's conducting pair,
    /// DC-link voltage from the sector-mean back-EMF and drops, filter current = DC current.
    /// Returns the DC-link voltage it chose. A reversed drive ([`Self::set_reverse`] first)
    /// carries the current the other way round its pair.
    pub fn preset_steady_state(
        &mut self,
        params: &DriveParams,
        speed_rad_s: f64,
        angle_turns: f64,
        load_nm: f64,
    ) -> f64 {
        let kt = params.mean_torque_constant_nm_per_a();
        let direction = if self.is_reverse() { -1.0 } else { 1.0 };
        let current = direction * load_nm / kt;
        let drop = params.device_drop_v * (current * self.c.inv_smooth).clamp(-1.0, 1.0);
        let v_dc = direction * kt * speed_rad_s
            + 2.0 * (params.phase_resistance_ohm + params.device_on_resistance_ohm) * current
            + 2.0 * drop;
        self.speed_rad_s = speed_rad_s;
        self.angle_turns = angle_turns.rem_euclid(1.0);
        self.set_sector(sector_of(self.angle_turns));
        self.i_hi = current;
        self.i_lo = -current;
        self.i_off = 0.0;
        self.filter_current_a = current;
        self.dc_voltage_v = v_dc;
        v_dc
    }

    /// Advances one step with the step-averaged buck switch-node voltage `v_switch` and the
    /// external load torque `load_nm` (push + noise; friction is added here). Returns the
    /// inverter input (DC-link) current at the end of the step, A.
    #[inline(always)]
    pub fn step(&mut self, v_switch: f64, load_nm: f64) -> f64 {
        self.advance::<false>(v_switch, load_nm).0
    }

    /// [`Self::step`] that also returns the step's power flows (slower; for validation).
    pub fn step_with_power(&mut self, v_switch: f64, load_nm: f64) -> (f64, PowerFlows) {
        self.advance::<true>(v_switch, load_nm)
    }

    #[inline(always)]
    fn advance<const POWER: bool>(&mut self, v_switch: f64, load_nm: f64) -> (f64, PowerFlows) {
        let c = self.c;
        let u = self.angle_turns;
        let w = self.speed_rad_s;
        let v_dc = self.dc_voltage_v;
        let (hi, lo, off) = self.sectors[self.sector];
        let k = c.shape_gain;
        let s_hi = shape_at(u, PHASE_OFFSET[hi], k);
        let s_lo = shape_at(u, PHASE_OFFSET[lo], k);
        let s_off = shape_at(u, PHASE_OFFSET[off], k);
        let kew = c.ke * w;
        let (e_hi, e_lo, e_off) = (kew * s_hi, kew * s_lo, kew * s_off);
        let (i_hi0, i_lo0, i_off0) = (self.i_hi, self.i_lo, self.i_off);
        let mut i_hi = i_hi0;
        let mut i_off = i_off0;

        // (terminal voltage − back-EMF) of the switched phases.
        let sat = |i: f64| limit(i * c.inv_smooth, -1.0, 1.0);
        let ah = v_dc - c.v_drop * sat(i_hi) - c.r_on * i_hi - e_hi;
        let al = -c.v_drop * sat(i_lo0) - c.r_on * i_lo0 - e_lo;
        // (terminal − emf) of the off phase through a diode, for current sign `s`.
        let diode = |s: f64, i: f64| {
            let rail = if s > 0.0 { 0.0 } else { v_dc };
            rail - c.v_drop * s - c.r_on * i - e_off
        };
        // Three conducting phases: derivatives of i_hi and i_off.
        let three_phase = |ao: f64, i_hi: f64, i_off: f64| {
            let vn = (ah + al + ao) * (1.0 / 3.0);
            (
                (ah - vn - c.r * i_hi) * c.inv_l,
                (ao - vn - c.r * i_off) * c.inv_l,
            )
        };

        let mut diode_sign = 0.0;
        // The off phase floats unless a diode conducts (or starts to: its floating terminal,
        // back-EMF + neutral, leaves the rails by more than a drop).
        // With i_off = 0, i_lo = −i_hi and the drops cancel in a_hi + a_lo.
        let v_float = e_off + 0.5 * (v_dc - e_hi - e_lo);
        let floating = i_off == 0.0 && v_float >= -c.v_drop && v_float <= v_dc + c.v_drop;
        if floating {
            // Two conducting phases (i_lo = −i_hi): 2L di/dt = a_hi − a_lo − 2R·i with
            // a_hi − a_lo = v_dc − 2·V_drop·sat(i) − 2·R_on·i − (e_hi − e_lo), written so that
            // the loop-carried chain through i is short.
            let drop = limit(i_hi * c.drop_per_smooth, -c.v_drop, c.v_drop);
            i_hi = i_hi * c.two_phase_decay_on - c.two_phase_gain_2 * drop
                + c.two_phase_gain * (v_dc - (e_hi - e_lo));
        } else {
            let mut h_rest = c.h;
            if i_off != 0.0 {
                let s = if i_off > 0.0 { 1.0 } else { -1.0 };
                let (dh, d_o) = three_phase(diode(s, i_off), i_hi, i_off);
                let i_off_new = i_off + c.h * d_o;
                if i_off_new * s > 0.0 {
                    i_hi += c.h * dh;
                    i_off = i_off_new;
                    h_rest = 0.0;
                    diode_sign = s;
                } else {
                    // The diode current reaches zero at tau·h: split the step there.
                    let tau = i_off / (i_off - i_off_new);
                    i_hi += tau * c.h * dh;
                    i_off = 0.0;
                    h_rest = (1.0 - tau) * c.h;
                }
            } else {
                let s = if v_float < -c.v_drop { 1.0 } else { -1.0 };
                let (dh, d_o) = three_phase(diode(s, 0.0), i_hi, 0.0);
                if d_o * s > 0.0 {
                    i_hi += c.h * dh;
                    i_off = c.h * d_o;
                    h_rest = 0.0;
                    diode_sign = s;
                }
            }
            if h_rest > 0.0 {
                i_hi += h_rest * (0.5 * (ah - al) - c.r * i_hi) * c.inv_l;
            }
        }
        let i_lo = -(i_hi + i_off);
        self.i_hi = i_hi;
        self.i_lo = i_lo;
        self.i_off = i_off;

        // Torque of the start-of-step state (currents and angle): the speed update is explicit,
        // which keeps the loop-carried chain speed → back-EMF → current → torque → speed out
        // of a single step (the electromechanical mode, ~400 rad/s, is far below 1/h and is
        // damped by the winding resistance).
        let shape_current = s_hi * i_hi0 + s_lo * i_lo0 + s_off * i_off0;
        let dc_current = i_hi + if diode_sign < 0.0 { i_off } else { 0.0 };

        // Buck filter: inductor with the old capacitor voltage, capacitor with new currents.
        let i_f_old = self.filter_current_a;
        let i_f = i_f_old * c.filter_decay + c.filter_gain * (v_switch - v_dc);
        let v_new = v_dc + c.h_over_c_f * (i_f - dc_current);
        // Below −2 drops the inverter legs' diodes conduct and clamp the link.
        let v_floor = -2.0 * c.v_drop;
        self.dc_voltage_v = if v_new < v_floor { v_floor } else { v_new };
        self.filter_current_a = i_f;

        let total_load = load_nm + self.friction_nm(w);
        let w_new = w + (c.h_ke_over_j * shape_current - c.h_over_j * total_load);
        self.speed_rad_s = w_new;
        let u_new = u + c.h_turns_per_rad * w;
        let u_new = if u_new >= 1.0 {
            u_new - 1.0
        } else if u_new < 0.0 {
            u_new + 1.0
        } else {
            u_new
        };
        self.angle_turns = u_new;
        let (lo, hi) = (self.sector_lo, self.sector_hi);
        let inside = if lo < hi {
            u_new >= lo && u_new < hi
        } else {
            u_new >= lo || u_new < hi
        };
        if !inside {
            let i = self.phase_current_a();
            self.set_sector(sector_of(u_new));
            self.assign_roles(i);
        }

        let mut power = PowerFlows::default();
        if POWER {
            // Step-midpoint currents: the quadrature under which the Euler update of an
            // inductor's energy, L(i₁² − i₀²)/2 = h·v·(i₀ + i₁)/2, is exact.
            let m_hi = 0.5 * (i_hi + i_hi0);
            let m_lo = 0.5 * (i_lo + i_lo0);
            let m_off = 0.5 * (i_off + i_off0);
            let m_f = 0.5 * (i_f + i_f_old);
            let dev = |i: f64, s: f64| c.v_drop * s * i + c.r_on * i * i;
            power.supply_w = v_switch * m_f;
            power.phase_copper_w = c.r * (m_hi * m_hi + m_lo * m_lo + m_off * m_off);
            power.device_w =
                dev(m_hi, sat(m_hi)) + dev(m_lo, sat(m_lo)) + dev(m_off, m_off.signum());
            power.filter_w = c.r_f * m_f * m_f;
            power.load_w = total_load * 0.5 * (w + w_new);
        }
        (dc_current, power)
    }

    /// Stored energy (inductors, capacitor, shaft) in joules, for energy-balance checks.
    pub fn stored_energy_j(&self, params: &DriveParams) -> f64 {
        let i = self.phase_current_a();
        0.5 * params.phase_inductance_h() * (i[0] * i[0] + i[1] * i[1] + i[2] * i[2])
            + 0.5 * params.filter_inductance_h * self.filter_current_a * self.filter_current_a
            + 0.5 * params.filter_capacitance_f * self.dc_voltage_v * self.dc_voltage_v
            + 0.5 * params.total_inertia_kg_m2() * self.speed_rad_s * self.speed_rad_s
    }
}
