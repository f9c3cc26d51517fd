//! The classical baseline: a 1-D disturbance observer (DOB) on the drive motor's shaft, f32,
//! constant work per sample, no allocation.
//!
//! ```no_run
//! # fn demo(table: &[u8], samples: &[pushsense_shared::MotorSample]) -> Result<(), pushsense_shared::observer_table::ObserverTableError> {
//! use pushsense_core::Dob;
//! let mut dob = Dob::from_table(table)?; // a `trainer identify` table, validated
//! for sample in samples {
//!     let (newtons, flags) = dob.push(sample); // NaN + INVALID_INPUT on bad input
//!     # let _ = (newtons, flags);
//! }
//! # Ok(()) }
//! ```
//!
//! # Model
//!
//! Shaft dynamics with the drive-sim sign convention (a positive push force is a load that
//! opposes positive rotation):
//!
//! ```text
//! J·ω̇ = K_t·i − T_friction(ω) − T_ext          T_ext = F · r / N
//! T_friction(ω) = T_c·sign(ω) + b·ω + c·ω·|ω|
//! ```
//!
//! with `ω` the motor shaft speed (rad/s, from `speed_rpm`), `i` the torque-producing current
//! (`motor_current_a`), `K_t` the torque constant, `J` the total inertia at the shaft (rotor +
//! robot mass reflected as `m·r²/N²`), `r` the wheel radius and `N` the gear ratio (motor
//! turns per wheel turn). The observer estimates `T̂_ext = Q(s)·(K_t·i − T_friction(ω) −
//! J·s·ω)` with the first-order low-pass `Q(s) = 1/(τs + 1)` and reports `F̂ = T̂_ext·N/r`.
//!
//! # Discretisation, and why "differentiate and filter" is the momentum observer here
//!
//! Backward Euler over the time `Δt` since the last accepted sample (`Δt` = sequence-number
//! difference × the nominal sample period, so timestamp jitter never enters the derivative),
//! with `α = Δt/(τ + Δt)` (plain arithmetic, no `exp`):
//!
//! ```text
//! T̂_k = (1 − α)·T̂_{k−1} + α·(K_t·i_k − T_friction(ω_k) − J·(ω_k − ω_{k−1})/Δt)
//! ```
//!
//! The momentum-observer form — `z_k = z_{k−1} + α·(u_k + J·ω_k/τ − z_{k−1})`,
//! `T̂_k = z_k − J·ω_k/τ`, which never differences the speed — is algebraically the same
//! recursion (substitute `z = T̂ + J·ω/τ`), so the speed "derivative" is filtered by exactly the
//! same `Q`: the difference form is used because it keeps the state at the size of the
//! disturbance instead of carrying the large offset `J·ω/τ` (better f32 resolution). Speed
//! noise of σ rpm reaches the force as about `J·(2π/60)·σ·N/(r·(τ+Δt))`.
//!
//! # Inputs and their conventions
//!
//! * The torque current `i` is `motor_current_a` with a sign chosen by the table's
//!   [`CurrentSign`]. `Signed`: the drive reports the signed torque-producing current, positive
//!   when the motor drives in the positive speed direction — Iq on a FOC drive (ODrive
//!   `Iq_measured`, `K_t ≈ 8.27/Kv`), VESC "motor current" (`avg_motor_current`).
//!   `FromDcCurrent`: the drive reports a magnitude — drive-sim's `motor_current_a` is half the
//!   sum of the phase-current magnitudes (the conducting pair's current of the six-step
//!   inverter), always ≥ 0 — and the sign is taken from the DC-link current `dc_current_a`,
//!   which reverses when the motor brakes and returns energy to the link. Without the sign,
//!   the zero-mean noise torque (0.2 N·m std in every case file, ten times the friction at
//!   150 rpm) is rectified: measured on drive-sim at 150 rpm, `K_t·|i|` averages 0.095 N·m
//!   against 0.021 N·m of friction; with the DC-link sign, 0.016 N·m. A drive that reports no
//!   motor current at all (NaN) gives only invalid samples: the DC-link power
//!   `V_dc·I_dc ≈ K_t·i·ω + losses` could stand in away from standstill, but it is not done.
//! * `K_t` for drive-sim is the sector-average torque constant `K_e · sector_shape_factor`
//!   (0.134 N·m/A by default), the mean torque per ampere of that current.
//!
//! # Bad input and restarts
//!
//! A sample whose speed or current (or, with `FromDcCurrent`, DC-link current) is NaN, ±∞ or
//! beyond the table's bounds, or whose channel is flagged `DRIVE_FAULT`, is invalid: the
//! estimate is NaN, flagged `INVALID_INPUT`, and the state is untouched (the next valid sample
//! integrates over the whole time since the last accepted one). A `STALE` channel carries its
//! stale signals as NaN (never held values), so it is invalid exactly when a signal the
//! observer reads is stale. The first sample after
//! [`Dob::reset`] — or after a gap longer than `max_gap_samples` — seeds the state with the
//! static estimate `K_t·i − T_friction(ω)` (no acceleration term), and the estimates are
//! flagged `WARMING_UP` until `⌈3τ/period⌉` samples have been accepted (95 % of a step).

use pushsense_shared::estimate_flags;
use pushsense_shared::observer_table::{
    self, CurrentSign, Friction, ObserverBody, ObserverTableError,
};
use pushsense_shared::table_frame::crc32;
use pushsense_shared::{MotorChannel, MotorSample};

/// rad/s per rpm.
const RAD_S_PER_RPM: f32 = core::f32::consts::TAU / 60.0;

/// Observer parameters in the units the step uses, from an [`ObserverBody`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DobParams {
    /// Torque constant, N·m/A.
    pub torque_constant_nm_per_a: f32,
    /// Where the current's sign comes from.
    pub current_sign: CurrentSign,
    /// Total shaft inertia, kg·m².
    pub inertia_kg_m2: f32,
    /// Newtons at the wheel per N·m at the motor shaft: gear ratio / wheel radius, 1/m.
    pub newtons_per_nm: f32,
    /// The friction model.
    pub friction: Friction,
    /// Low-pass time constant, s.
    pub time_constant_s: f32,
    /// Nominal sample period, s.
    pub sample_period_s: f32,
    /// Longest gap (in sample periods) integrated over; longer ones restart the observer.
    pub max_gap_samples: u32,
    /// Largest accepted |speed|, rad/s.
    pub max_speed_rad_s: f32,
    /// Largest accepted |motor current| (and, with [`CurrentSign::FromDcCurrent`],
    /// |DC-link current|), A.
    pub max_current_a: f32,
}

impl DobParams {
    /// The parameters of a table body ([`ObserverBody::validate`]d: [`observer_table::decode`]
    /// does it; other values give meaningless but never panicking estimates).
    pub fn from_body(body: &ObserverBody<'_>) -> Self {
        let m = &body.mechanics;
        let f = &body.filter;
        Self {
            torque_constant_nm_per_a: m.torque_constant_nm_per_a,
            current_sign: m.current_sign,
            inertia_kg_m2: m.inertia_kg_m2,
            newtons_per_nm: m.gear_ratio / m.wheel_radius_m,
            friction: body.friction,
            time_constant_s: f.time_constant_s,
            sample_period_s: f.sample_period_s,
            max_gap_samples: f.max_gap_samples,
            max_speed_rad_s: f.max_speed_rpm * RAD_S_PER_RPM,
            max_current_a: f.max_current_a,
        }
    }

    /// Friction torque at `w` rad/s, N·m ([`Friction::torque_nm`]; `sign(0)` = 0).
    pub fn friction_nm(&self, w: f32) -> f32 {
        self.friction.torque_nm(w)
    }
}

/// State carried between accepted samples.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Carried {
    seq: u64,
    speed_rad_s: f32,
    torque_nm: f32,
}

/// The disturbance observer (see the module docs).
#[derive(Debug, Clone)]
pub struct Dob {
    params: DobParams,
    id: u32,
    alpha_one: f32,
    warmup_samples: u32,
    accepted: u32,
    state: Option<Carried>,
}

impl Dob {
    /// An observer in the reset state; `id` is put on its estimates as `model_id`.
    pub fn new(params: DobParams, id: u32) -> Self {
        let tau = params.time_constant_s;
        let ts = params.sample_period_s;
        // ⌈3τ/Ts⌉ without libm: the float-to-int cast truncates, then round up.
        let ratio = 3.0 * tau / ts;
        let whole = ratio as u32;
        let warmup = if (whole as f32) < ratio {
            whole + 1
        } else {
            whole
        };
        Self {
            params,
            id,
            alpha_one: ts / (tau + ts),
            warmup_samples: warmup.max(1),
            accepted: 0,
            state: None,
        }
    }

    /// An observer from table bytes (validated; the id is the table's CRC-32).
    pub fn from_table(bytes: &[u8]) -> Result<Self, ObserverTableError> {
        let table = observer_table::decode(bytes)?;
        Ok(Self::new(DobParams::from_body(&table.body), table.checksum))
    }

    /// The same observer with another friction model (e.g. [`Friction::NONE`]), reset. Its
    /// estimates must not pass for the table's, so unless `friction` is the one it already has,
    /// its id is derived: the CRC-32 of this observer's id followed by the three coefficients
    /// (`coulomb_nm`, `linear_nm_per_rad_s`, `quadratic_nm_per_rad_s2`), all little-endian.
    pub fn with_friction(&self, friction: Friction) -> Self {
        let id = if friction == self.params.friction {
            self.id
        } else {
            let mut bytes = [0u8; 16];
            bytes[..4].copy_from_slice(&self.id.to_le_bytes());
            for (chunk, c) in bytes[4..].chunks_exact_mut(4).zip([
                friction.coulomb_nm,
                friction.linear_nm_per_rad_s,
                friction.quadratic_nm_per_rad_s2,
            ]) {
                chunk.copy_from_slice(&c.to_le_bytes());
            }
            crc32(&bytes)
        };
        Self::new(
            DobParams {
                friction,
                ..self.params
            },
            id,
        )
    }

    /// The parameters.
    pub fn params(&self) -> &DobParams {
        &self.params
    }

    /// The id put on estimates.
    pub fn id(&self) -> u32 {
        self.id
    }

    /// Samples accepted since the last reset before estimates stop being `WARMING_UP`.
    pub fn warmup_samples(&self) -> u32 {
        self.warmup_samples
    }

    /// Forgets the state: the next valid sample seeds it.
    pub fn reset(&mut self) {
        self.state = None;
        self.accepted = 0;
    }

    /// The estimated external force for the drive channel of sample number `seq`, N, and its
    /// [`estimate_flags`] (`INVALID_INPUT`, `WARMING_UP`). `seq` must increase between calls
    /// (a non-increasing one restarts the observer).
    pub fn step(&mut self, seq: u64, channel: &MotorChannel) -> (f32, u32) {
        let p = &self.params;
        let w = channel.speed_rpm * RAD_S_PER_RPM;
        let i = p
            .current_sign
            .apply(channel.motor_current_a, channel.dc_current_a);
        // The DC-link current is read (for the sign) only with `FromDcCurrent`.
        let dc_in_bounds =
            p.current_sign == CurrentSign::Signed || channel.dc_current_a.abs() <= p.max_current_a;
        // NaN fails every comparison.
        if channel.drive_fault()
            || !(w.abs() <= p.max_speed_rad_s && i.abs() <= p.max_current_a && dc_in_bounds)
        {
            return (f32::NAN, estimate_flags::INVALID_INPUT);
        }
        let static_torque = p.torque_constant_nm_per_a * i - p.friction_nm(w);
        let gap = self
            .state
            .and_then(|s| seq.checked_sub(s.seq))
            .filter(|&n| n >= 1 && n <= u64::from(p.max_gap_samples));
        let torque = match (self.state, gap) {
            (Some(s), Some(n)) => {
                let (alpha, dt) = if n == 1 {
                    (self.alpha_one, p.sample_period_s)
                } else {
                    let dt = n as f32 * p.sample_period_s;
                    (dt / (p.time_constant_s + dt), dt)
                };
                let accel = (w - s.speed_rad_s) / dt;
                let raw = static_torque - p.inertia_kg_m2 * accel;
                s.torque_nm + alpha * (raw - s.torque_nm)
            }
            _ => {
                self.accepted = 0;
                static_torque
            }
        };
        self.state = Some(Carried {
            seq,
            speed_rad_s: w,
            torque_nm: torque,
        });
        self.accepted = self.accepted.saturating_add(1);
        let flags = if self.accepted < self.warmup_samples {
            estimate_flags::WARMING_UP
        } else {
            0
        };
        (torque * p.newtons_per_nm, flags)
    }

    /// [`Self::step`] on a sample's drive channel.
    pub fn push(&mut self, sample: &MotorSample) -> (f32, u32) {
        self.step(sample.seq, sample.drive())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pushsense_shared::motor_flags;
    use pushsense_shared::observer_table::{Filter, Identification, Mechanics};

    fn params(friction: Friction) -> DobParams {
        DobParams::from_body(&ObserverBody {
            mechanics: Mechanics {
                torque_constant_nm_per_a: 0.1,
                current_sign: CurrentSign::Signed,
                inertia_kg_m2: 1e-3,
                wheel_radius_m: 0.05,
                gear_ratio: 2.0,
            },
            friction,
            filter: Filter {
                time_constant_s: 0.004,
                sample_period_s: 0.001,
                max_gap_samples: 10,
                max_speed_rpm: 5000.0,
                max_current_a: 100.0,
            },
            identification: Identification {
                source: "",
                tool: "",
                samples: 0,
                residual_rms_nm: 0.0,
                condition_number: 1.0,
            },
        })
    }

    fn channel(rpm: f32, amps: f32) -> MotorChannel {
        MotorChannel {
            speed_rpm: rpm,
            motor_current_a: amps,
            ..MotorChannel::default()
        }
    }

    #[test]
    fn static_load_is_force_through_gear_and_radius() {
        let mut dob = Dob::new(params(Friction::NONE), 7);
        // 10 A · 0.1 N·m/A = 1 N·m at the shaft; × 2 / 0.05 m = 40 N.
        let (f, flags) = dob.step(0, &channel(300.0, 10.0));
        assert!((f - 40.0).abs() < 1e-4, "{f}");
        assert_eq!(flags, estimate_flags::WARMING_UP);
        assert_eq!(dob.warmup_samples(), 12);
        for k in 1..12 {
            let (f, flags) = dob.step(k, &channel(300.0, 10.0));
            assert!((f - 40.0).abs() < 1e-4);
            assert_eq!(flags != 0, k < 11, "{k}");
        }
    }

    #[test]
    fn acceleration_torque_is_not_a_force() {
        // Speed ramp at a constant 100 rad/s² driven by exactly J·ω̇ = 0.1 N·m = 1 A.
        let mut dob = Dob::new(params(Friction::NONE), 0);
        let rpm_per_ms = 100.0 / RAD_S_PER_RPM * 1e-3;
        let mut last = 0.0;
        for k in 0..100u64 {
            last = dob.step(k, &channel(100.0 + k as f32 * rpm_per_ms, 1.0)).0;
        }
        assert!(last.abs() < 0.01, "{last}");
    }

    #[test]
    fn another_friction_model_has_its_own_id() {
        let fr = Friction {
            coulomb_nm: 0.01,
            linear_nm_per_rad_s: 1e-3,
            quadratic_nm_per_rad_s2: 1e-5,
        };
        let dob = Dob::new(params(fr), 0x1234_5678);
        let ignored = dob.with_friction(Friction::NONE);
        assert_ne!(ignored.id(), dob.id());
        assert_eq!(ignored.params().friction, Friction::NONE);
        let mut bytes = [0u8; 16];
        bytes[..4].copy_from_slice(&0x1234_5678u32.to_le_bytes());
        assert_eq!(ignored.id(), crc32(&bytes));
        assert_eq!(dob.with_friction(fr).id(), dob.id());
        // Deterministic, and the id follows the coefficients.
        assert_eq!(dob.with_friction(Friction::NONE).id(), ignored.id());
        let other = Friction {
            linear_nm_per_rad_s: 2e-3,
            ..fr
        };
        assert_ne!(dob.with_friction(other).id(), ignored.id());
    }

    #[test]
    fn a_dc_link_current_beyond_the_bound_is_invalid_when_it_gives_the_sign() {
        let p = DobParams {
            current_sign: CurrentSign::FromDcCurrent,
            ..params(Friction::NONE)
        };
        let with_dc = |dc: f32| MotorChannel {
            dc_current_a: dc,
            ..channel(300.0, 5.0)
        };
        let mut dob = Dob::new(p, 0);
        assert!(dob.step(0, &with_dc(100.0)).0.is_finite());
        assert!(dob.step(1, &with_dc(-100.0)).0.is_finite());
        for bad in [100.5, -101.0, f32::NAN, f32::INFINITY] {
            assert_eq!(
                dob.step(2, &with_dc(bad)).1,
                estimate_flags::INVALID_INPUT,
                "{bad}"
            );
        }
        // A signed drive does not read the DC-link current.
        let mut signed = Dob::new(params(Friction::NONE), 0);
        assert!(signed.step(0, &with_dc(500.0)).0.is_finite());
        assert!(signed.step(1, &with_dc(f32::NAN)).0.is_finite());
    }

    #[test]
    fn friction_is_subtracted() {
        let fr = Friction {
            coulomb_nm: 0.01,
            linear_nm_per_rad_s: 1e-3,
            quadratic_nm_per_rad_s2: 1e-5,
        };
        let p = params(fr);
        let w = 100.0;
        let expected = 0.01 + 0.1 + 0.1;
        assert!((p.friction_nm(w) - expected).abs() < 1e-6);
        assert!((p.friction_nm(-w) + expected).abs() < 1e-6);
        assert_eq!(p.friction_nm(0.0), 0.0);
        // Current that exactly overcomes friction: no external force.
        let mut dob = Dob::new(p, 0);
        let (f, _) = dob.step(0, &channel(w / RAD_S_PER_RPM, expected / 0.1));
        assert!(f.abs() < 1e-3, "{f}");
    }

    #[test]
    fn bad_input_and_untrusted_channels_leave_the_state_alone() {
        let mut dob = Dob::new(params(Friction::NONE), 0);
        let mut twin = dob.clone();
        for k in 0..20 {
            dob.step(k, &channel(300.0, 5.0));
            twin.step(k, &channel(300.0, 5.0));
        }
        for bad in [
            channel(f32::NAN, 5.0),
            channel(300.0, f32::INFINITY),
            channel(6000.0, 5.0),
            channel(300.0, -101.0),
        ] {
            assert_eq!(dob.step(20, &bad).1, estimate_flags::INVALID_INPUT);
            assert!(dob.step(20, &bad).0.is_nan());
        }
        let fault = MotorChannel {
            flags: motor_flags::DRIVE_FAULT,
            ..channel(300.0, 5.0)
        };
        let (f, flags) = dob.step(20, &fault);
        assert!(f.is_nan());
        assert_eq!(flags, estimate_flags::INVALID_INPUT);
        // STALE with the stale signal as NaN (the bridge's convention): invalid when it is one
        // the observer reads, accepted when it is not (here the DC-link voltage).
        let stale_speed = MotorChannel {
            flags: motor_flags::STALE,
            ..channel(f32::NAN, 5.0)
        };
        assert_eq!(dob.step(20, &stale_speed).1, estimate_flags::INVALID_INPUT);
        let stale_voltage = MotorChannel {
            flags: motor_flags::STALE,
            dc_voltage_v: f32::NAN,
            ..channel(300.0, 5.0)
        };
        let mut probe = dob.clone();
        assert!(probe.step(20, &stale_voltage).0.is_finite());
        // The twin saw sample 20 missing too: both integrate over 2 periods alike.
        assert_eq!(
            dob.step(21, &channel(310.0, 6.0)),
            twin.step(21, &channel(310.0, 6.0))
        );
    }
}
