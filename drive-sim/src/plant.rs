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
//! voltage with the *new* currents, then speed with the new torque, then the angle with the
//! new speed. For the lossless LC part `x'' = -ω₀² x` this map has eigenvalues on the unit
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
//! # DC link
//! The buck's switch node is `V_in` while the high-side switch is on and 0 otherwise
//! (synchronous: continuous conduction in both directions). The caller passes the switch-node
//! voltage *averaged over the step* (the PWM on-fraction inside the step times `V_in`), so the
//! inductor's volt-seconds are exact whatever the step — see [`crate::sim`]. The inverter
//! draws the current of the devices connected to the DC-link rail: the high phase's switch
//! current plus the off phase's upper-diode current (negative: freewheeling energy returned).

use crate::params::DriveParams;

/// Sector table: (high phase, low phase, off phase) for sectors starting at 30°, 90°, ….
const SECTORS: [(usize, usize, usize); 6] = [
    (0, 1, 2),
    (0, 2, 1),
    (1, 2, 0),
    (1, 0, 2),
    (2, 0, 1),
    (2, 1, 0),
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
    inv_j: f64,
    turns_per_rad: f64,
    r_f: f64,
    inv_l_f: f64,
    inv_c_f: f64,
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
#[derive(Debug, Clone)]
pub struct Plant {
    c: Coeffs,
    linear_friction: f64,
    quadratic_friction: f64,
    /// Phase currents a, b, c in amperes (into the motor).
    pub phase_current_a: [f64; 3],
    /// Mechanical speed in rad/s.
    pub speed_rad_s: f64,
    /// Electrical angle in turns, `[0, 1)`.
    pub angle_turns: f64,
    /// Buck inductor current in amperes.
    pub filter_current_a: f64,
    /// DC-link capacitor voltage in volts.
    pub dc_voltage_v: f64,
}

/// What one step produced besides the new state.
#[derive(Debug, Clone, Copy, Default)]
pub struct StepOutput {
    /// Inverter input (DC-link) current at the end of the step, A.
    pub dc_current_a: f64,
    /// Electrical torque at the end of the step, N·m.
    pub torque_nm: f64,
}

impl Plant {
    /// A plant at rest with step `step_s`, friction coefficients as given.
    pub fn new(
        params: &DriveParams,
        step_s: f64,
        linear_nm_per_rad_s: f64,
        quadratic_nm_per_rad_s2: f64,
    ) -> Self {
        let c = Coeffs {
            h: step_s,
            r: params.phase_resistance_ohm,
            inv_l: 1.0 / params.phase_inductance_h(),
            ke: params.back_emf_constant_v_s_per_rad(),
            shape_gain: params.shape_gain(),
            v_drop: params.device_drop_v,
            r_on: params.device_on_resistance_ohm,
            inv_smooth: 1.0 / params.device_drop_smoothing_a,
            inv_j: 1.0 / params.total_inertia_kg_m2(),
            turns_per_rad: f64::from(params.pole_pairs) / core::f64::consts::TAU,
            r_f: params.filter_resistance_ohm,
            inv_l_f: 1.0 / params.filter_inductance_h,
            inv_c_f: 1.0 / params.filter_capacitance_f,
        };
        Self {
            c,
            linear_friction: linear_nm_per_rad_s,
            quadratic_friction: quadratic_nm_per_rad_s2,
            phase_current_a: [0.0; 3],
            speed_rad_s: 0.0,
            angle_turns: 0.0,
            filter_current_a: 0.0,
            dc_voltage_v: 0.0,
        }
    }

    /// The Hall sector (0..6) of the current angle.
    pub fn sector(&self) -> usize {
        let mut w = self.angle_turns * 6.0 - 0.5;
        if w < 0.0 {
            w += 6.0;
        }
        (w as usize).min(5)
    }

    /// Friction torque at speed `w` in N·m.
    #[inline(always)]
    pub fn friction_nm(&self, w: f64) -> f64 {
        self.linear_friction * w + self.quadratic_friction * w * w.abs()
    }

    /// Sets the state to the steady state (approximately) of speed `speed_rad_s` under a load
    /// torque `load_nm`: phase current `load / K_t,mean` in the sector's conducting pair,
    /// DC-link voltage from the sector-mean back-EMF and drops, filter current = DC current.
    /// Returns the DC-link voltage it chose.
    pub fn preset_steady_state(
        &mut self,
        params: &DriveParams,
        speed_rad_s: f64,
        angle_turns: f64,
        load_nm: f64,
    ) -> f64 {
        let kt = params.mean_torque_constant_nm_per_a();
        let current = load_nm / kt;
        let drop = params.device_drop_v * (current * self.c.inv_smooth).clamp(-1.0, 1.0);
        let v_dc = kt * speed_rad_s
            + 2.0 * (params.phase_resistance_ohm + params.device_on_resistance_ohm) * current
            + 2.0 * drop;
        self.speed_rad_s = speed_rad_s;
        self.angle_turns = angle_turns.rem_euclid(1.0);
        let (hi, lo, _) = SECTORS[self.sector()];
        self.phase_current_a = [0.0; 3];
        self.phase_current_a[hi] = current;
        self.phase_current_a[lo] = -current;
        self.filter_current_a = current;
        self.dc_voltage_v = v_dc;
        v_dc
    }

    /// Advances one step with the step-averaged buck switch-node voltage `v_switch` and the
    /// external load torque `load_nm` (push + noise; friction is added here).
    #[inline(always)]
    pub fn step(&mut self, v_switch: f64, load_nm: f64) -> StepOutput {
        self.advance::<false>(v_switch, load_nm).0
    }

    /// [`Self::step`] that also returns the step's power flows (slower; for validation).
    pub fn step_with_power(&mut self, v_switch: f64, load_nm: f64) -> (StepOutput, PowerFlows) {
        self.advance::<true>(v_switch, load_nm)
    }

    #[inline(always)]
    fn advance<const POWER: bool>(
        &mut self,
        v_switch: f64,
        load_nm: f64,
    ) -> (StepOutput, PowerFlows) {
        let c = self.c;
        let u = self.angle_turns;
        let w = self.speed_rad_s;
        let v_dc = self.dc_voltage_v;

        // Back-EMF shapes at u + 0.25 (a), u - 1/3 + 0.25 (b), u + 1/3 + 0.25 (c), in [0, 1).
        let xa = u + 0.25;
        let xa = if xa >= 1.0 { xa - 1.0 } else { xa };
        let xb = u + (0.25 - 1.0 / 3.0);
        let xb = if xb < 0.0 { xb + 1.0 } else { xb };
        let xc = u + (0.25 + 1.0 / 3.0);
        let xc = if xc >= 1.0 { xc - 1.0 } else { xc };
        let k = c.shape_gain;
        let shape = [
            (k * (1.0 - 4.0 * (xa - 0.5).abs())).clamp(-1.0, 1.0),
            (k * (1.0 - 4.0 * (xb - 0.5).abs())).clamp(-1.0, 1.0),
            (k * (1.0 - 4.0 * (xc - 0.5).abs())).clamp(-1.0, 1.0),
        ];
        let kew = c.ke * w;
        let e = [kew * shape[0], kew * shape[1], kew * shape[2]];

        let (hi, lo, off) = SECTORS[self.sector()];
        let mut i = self.phase_current_a;
        let i_old = i;
        // Terminal voltages minus back-EMF of the switched phases.
        let switched =
            |i: f64, rail: f64| rail - c.v_drop * (i * c.inv_smooth).clamp(-1.0, 1.0) - c.r_on * i;
        let ah = switched(i[hi], v_dc) - e[hi];
        let al = switched(i[lo], 0.0) - e[lo];
        let io = i[off];

        // (terminal - emf) of the off phase when a diode conducts, for current sign `s`.
        let diode = |s: f64, i: f64| {
            let rail = if s > 0.0 { 0.0 } else { v_dc };
            rail - c.v_drop * s - c.r_on * i - e[off]
        };
        let three_phase = |ao: f64, i: &[f64; 3]| {
            let vn = (ah + al + ao) * (1.0 / 3.0);
            (
                (ah - vn - c.r * i[hi]) * c.inv_l,
                (ao - vn - c.r * i[off]) * c.inv_l,
            )
        };
        let two_phase = |i: &[f64; 3]| 0.5 * (ah - al) * c.inv_l - c.r * i[hi] * c.inv_l;

        let mut h_rest = c.h;
        let mut diode_sign = 0.0;
        if io != 0.0 {
            let s = if io > 0.0 { 1.0 } else { -1.0 };
            let (dh, d_o) = three_phase(diode(s, io), &i);
            let io_new = io + c.h * d_o;
            if io_new * s > 0.0 {
                i[hi] += c.h * dh;
                i[off] = io_new;
                i[lo] = -(i[hi] + i[off]);
                h_rest = 0.0;
                diode_sign = s;
            } else {
                // The diode current reaches zero at tau·h: split the step there.
                let tau = io / (io - io_new);
                i[hi] += tau * c.h * dh;
                i[off] = 0.0;
                i[lo] = -i[hi];
                h_rest = (1.0 - tau) * c.h;
            }
        } else {
            // Floating: does its terminal leave the rails by more than a diode drop?
            let vn = 0.5 * (ah + al);
            let v_float = e[off] + vn;
            let s = if v_float < -c.v_drop {
                1.0
            } else if v_float > v_dc + c.v_drop {
                -1.0
            } else {
                0.0
            };
            if s != 0.0 {
                let (dh, d_o) = three_phase(diode(s, 0.0), &i);
                if d_o * s > 0.0 {
                    i[hi] += c.h * dh;
                    i[off] = c.h * d_o;
                    i[lo] = -(i[hi] + i[off]);
                    h_rest = 0.0;
                    diode_sign = s;
                }
            }
        }
        if h_rest > 0.0 {
            i[hi] += h_rest * two_phase(&i);
            i[lo] = -i[hi];
        }
        self.phase_current_a = i;

        let torque = c.ke * (shape[0] * i[0] + shape[1] * i[1] + shape[2] * i[2]);
        let dc_current = i[hi] + if diode_sign < 0.0 { i[off] } else { 0.0 };

        // Buck filter: inductor with the old capacitor voltage, capacitor with new currents.
        let i_f_old = self.filter_current_a;
        let i_f = self.filter_current_a
            + c.h * (v_switch - c.r_f * self.filter_current_a - v_dc) * c.inv_l_f;
        let mut v_new = v_dc + c.h * (i_f - dc_current) * c.inv_c_f;
        // Below -2 drops the inverter legs' diodes conduct and clamp the link.
        if v_new < -2.0 * c.v_drop {
            v_new = -2.0 * c.v_drop;
        }
        self.filter_current_a = i_f;
        self.dc_voltage_v = v_new;

        let total_load = load_nm + self.friction_nm(w);
        let w_new = w + c.h * (torque - total_load) * c.inv_j;
        self.speed_rad_s = w_new;
        let mut u_new = u + c.h * w_new * c.turns_per_rad;
        if u_new >= 1.0 {
            u_new -= 1.0;
        } else if u_new < 0.0 {
            u_new += 1.0;
        }
        self.angle_turns = u_new;

        let mut power = PowerFlows::default();
        if POWER {
            // Step-midpoint currents: the quadrature under which the Euler update of an
            // inductor's energy, L(i₁² − i₀²)/2 = h·v·(i₀ + i₁)/2, is exact.
            let old = i_old;
            let i = [
                0.5 * (i[0] + old[0]),
                0.5 * (i[1] + old[1]),
                0.5 * (i[2] + old[2]),
            ];
            let i_f = 0.5 * (i_f + i_f_old);
            let dev = |i: f64, smooth: bool| {
                let s = if smooth {
                    (i * c.inv_smooth).clamp(-1.0, 1.0)
                } else {
                    i.signum()
                };
                c.v_drop * s * i + c.r_on * i * i
            };
            power.supply_w = v_switch * i_f;
            power.phase_copper_w = c.r * (i[0] * i[0] + i[1] * i[1] + i[2] * i[2]);
            power.device_w = dev(i[hi], true)
                + dev(i[lo], true)
                + if i[off] != 0.0 {
                    dev(i[off], false)
                } else {
                    0.0
                };
            power.filter_w = c.r_f * i_f * i_f;
            power.load_w = total_load * 0.5 * (w + w_new);
        }
        (
            StepOutput {
                dc_current_a: dc_current,
                torque_nm: torque,
            },
            power,
        )
    }

    /// Stored energy (inductors, capacitor, shaft) in joules, for energy-balance checks.
    pub fn stored_energy_j(&self, params: &DriveParams) -> f64 {
        let i = self.phase_current_a;
        0.5 * params.phase_inductance_h() * (i[0] * i[0] + i[1] * i[1] + i[2] * i[2])
            + 0.5 * params.filter_inductance_h * self.filter_current_a * self.filter_current_a
            + 0.5 * params.filter_capacitance_f * self.dc_voltage_v * self.dc_voltage_v
            + 0.5 * params.total_inertia_kg_m2() * self.speed_rad_s * self.speed_rad_s
    }
}
