//! pushsense runtime core: a `no_std`, allocation-free, fixed-point LSTM force estimator.
//!
//! A stacked LSTM (1–[`MAX_LAYERS`] layers of up to [`MAX_HIDDEN`] units over up to
//! [`MAX_INPUTS`] signals, PyTorch gate order i, f, g, o) plus one linear layer to up to
//! [`MAX_OUTPUTS`] outputs, with the z-score normalisation inside. The sizes come from the
//! weight table ([`pushsense_shared::weight_table`]), so every model up to the capacities loads
//! without recompiling.
//!
//! ```no_run
//! # fn demo(table_bytes: &[u8], samples: &[pushsense_shared::MotorSample]) -> Result<(), pushsense_core::ModelError> {
//! use pushsense_core::{Estimator, Kernel, Model, inputs_from_sample};
//! let model = Model::from_bytes(table_bytes)?; // validated; weights stay borrowed
//! let mut estimator = Estimator::new(model, Kernel::detect()); // AVX2 / NEON when present
//! let mut x = [0.0; pushsense_core::MAX_INPUTS];
//! for sample in samples {
//!     let estimate = estimator.push(inputs_from_sample(sample, model.input_signals(), &mut x));
//!     if estimate.is_valid() {
//!         let _newtons = estimate.force_n();
//!     }
//! }
//! # Ok(()) }
//! ```
//!
//! # One step
//!
//! 1. Normalise: `z = (x − mean) / std` per input ([`MAX_INPUT_Z`] bounds what is accepted).
//! 2. Quantise: `x_q = sat16(round(z / 8 · 2^15))` — Q0.15 over z ∈ [−8, 8).
//! 3. Per layer: `v = [layer input, own h]` (int16, Q0.15), `acc = W_q · v` in int32
//!    ([`Kernel::matvec`]), `pre = sat16(round(acc · M / 2^shift) + bias)` in Q3.12
//!    ([`Kernel::requantise`]), then the cell update with table sigmoid/tanh
//!    ([`Kernel::cell_update`]): c in Q11.20 (int32, saturating), h in Q0.15.
//! 4. Output: `y = sat32(round(W_out·h · M / 2^shift) + bias)` in Q15.16, then
//!    `y · std + mean` in f32 (the only float after the input).
//!
//! # Number formats
//!
//! `Qm.n`: signed, `n` fractional bits; the integer `q` means `q / 2^n`.
//!
//! | quantity | storage | format | range |
//! |---|---|---|---|
//! | input z/8, hidden h, gates i f g o | i16 | Q0.15 | [−1, 1) |
//! | gate pre-activation | i16 | Q3.12 | [−8, 8) |
//! | cell state c | i32 | Q11.20 | ±2048 |
//! | normalised output | i32 | Q15.16 | ±32768 |
//! | weights | i16 | per-row scale `s_r` | |
//!
//! Roundings: every right shift rounds to nearest, ties away from zero
//! ([`fixed::round_shift`]); the table interpolation rounds ties toward +∞
//! ([`activation`]); the quantiser rounds ties away from zero. Saturation: int16 values clamp to
//! [−32768, 32767], the cell state to ±(2^31 − 1). Nothing wraps: the int32 accumulator is exact
//! because the loader refuses any weight row with Σ|w_q| > 65,000
//! ([`fixed::MAX_ROW_ABS_SUM`], proof there), and the requantisation product fits i64
//! ([`fixed::requantise`]).
//!
//! Why c is int32 Q11.20 rather than int16 Q3.12: c integrates `i·g` (|·| ≤ 1 per step). On
//! random 2 × 80 models driven by 50,000 drive-like samples, max |c| was 0.55 with
//! PyTorch-initialised weights, 3.8 with weights × 3 and 40 with weights × 5 — a Q3.12 cell
//! would saturate at ±8 on such a model. Q11.20 gives ±2048 of headroom (|c| grows by at most 1
//! per step, so saturating takes > 2,000 steps with input and forget gates pinned open; the
//! saturation itself is tested) at 2^-20 resolution, so rounding in the recurrence does not
//! accumulate visibly.
//!
//! # Worked example: one gate pre-activation and its sigmoid
//!
//! Layer 0, a toy row over one input and one hidden unit: float weights `w_ih = 0.6`,
//! `w_hh = −0.9`, bias `b_ih + b_hh = 0.1`; inputs `z = 1.25`, `h = 0.5`. Exact:
//! `0.6·1.25 − 0.9·0.5 + 0.1 = 0.4`, σ(0.4) = 0.598688.
//!
//! * Quantiser ([`quantise`]): effective weights `[8·0.6, −0.9] = [4.8, −0.9]` (the ×8 undoes
//!   the input's /8). Row scale `s = max(4.8/32767, 5.7/(65000 − 1)) = 1.464888e-4`;
//!   `w_q = [round(4.8/s), round(−0.9/s)] = [32767, −6144]` (Σ|w_q| = 38,911 ≤ 65,000).
//!   Requantisation factor to Q3.12: `s · 2^12 / 2^15 = 1.831111e-5 = M · 2^-shift` with
//!   `M = 1,288,529,512` (in [2^30, 2^31)) and `shift = 46`. Bias `round(0.1 · 4096) = 410`.
//! * Inputs: `x_q = round(1.25/8 · 32768) = 5120`, `h_q = round(0.5 · 32768) = 16384`.
//! * Accumulate (int32): `32767·5120 + (−6144)·16384 = 167,767,040 − 100,663,296 =
//!   67,103,744` (check: `s · acc / 2^15 = 0.29999`).
//! * Requantise: `round(67,103,744 · 1,288,529,512 / 2^46) = 1229`, plus bias: `1639` in
//!   Q3.12 = 0.400146.
//! * Sigmoid table (512 segments over [−8, 8), knots every 1/32 = 128 Q3.12 LSB):
//!   `u = 1639 + 32768 = 34407`, segment `k = u >> 7 = 268`, fraction `u & 127 = 103`;
//!   knots `T[268] = 19420` (σ(0.375)), `T[269] = 19667` (σ(0.40625));
//!   `19420 + ((247·103 + 64) >> 7) = 19619` in Q0.15 = 0.598724 — 0.04 LSB from the exact
//!   σ(0.400146)·2^15 = 19618.95, and 1.2 LSB from σ(0.4) (the rest is the Q3.12 rounding of the
//!   pre-activation).
//!
//! # Accuracy (measured; see the tests)
//!
//! * Tables over all 65,536 Q3.12 inputs: sigmoid ≤ 1.27 LSB, tanh ≤ 1.55 LSB (Q0.15).
//! * Fixed vs f32 reference, 2 layers × hidden 80, output std 50 N, 3,000 drive-like samples:
//!   ≤ 11 LSB of Q15.16 (0.009 N) with PyTorch-initialised weights, ≤ 153 LSB (0.117 N) with
//!   weights × 3; asserted ≤ 300 LSB (0.23 N). Over 50,000 samples the error does not drift
//!   (per-10,000-block maxima flat; ≤ 0.17 N at weights × 3). Random shapes (1–3 layers, hidden 1–48, 1–8
//!   inputs, 1–3 outputs, inputs to ±6σ): asserted ≤ 0.005 normalised (0.25 N at 50 N).
//!
//! # Kernels and dispatch
//!
//! [`Kernel`] selects the implementation once: [`Kernel::Portable`] (the reference, any target)
//! or the SIMD kernels — AVX2 on x86-64, NEON on aarch64 — which compute the same integers bit
//! for bit (property-tested, and checked against committed golden vectors on both targets).
//! [`Kernel::detect`] (feature `std`) checks the CPU at run time; without `std`, use
//! [`Kernel::from_target_features`] or the `unsafe` `new_unchecked` of `kernel::Avx2`
//! (x86-64) / `kernel::Neon` (aarch64).
//!
//! # The disturbance-observer baseline
//!
//! [`dob`] is the classical alternative to the LSTM: a 1-D disturbance observer on the drive
//! motor (f32, no allocation) whose friction model is identified by `trainer identify`. It goes
//! through the same [`session`] policy ([`DobSession`]) and the same process code.
//!
//! # The platform observer
//!
//! [`platform`] is the classical baseline on the whole robot: the push vector from the
//! platform's equations of motion with the robot's mass and the tyre-force gains and rolling
//! resistance identified by `trainer identify-platform` (f32, no allocation), through the same
//! [`session`] policy ([`PlatformSession`]).
//!
//! # The shipped tables
//!
//! [`DEFAULT_MODEL`] (one motor), the robot models ([`DEFAULT_ROBOT_MODEL`],
//! [`ROBOT_MODEL_WITHOUT_IMU`], [`ROBOT_FOC_MODEL`], [`ROBOT_FOC_MODEL_WITHOUT_IMU`],
//! [`ROBOT_FOC_STEER_MODEL`]), [`DEFAULT_DOB`] and [`DEFAULT_PLATFORM`] are the repository's
//! `models/default.pstable`, `models/robot*/model.pstable`, `models/dob/default.psdob` and
//! `models/platform/default.psplat`, embedded with `include_bytes!` (so a bare-metal build
//! can use them too; they cost nothing when unused). The runtime answers a robot with the
//! robot models behind [`Fallback`]s ([`robot_models`], [`default_robot`]): the model trained
//! on the kinds of drive of the robot's motors, with its IMU where the samples carry an IMU
//! reading.
//!
//! # Features
//!
//! * default `std`: run-time CPU detection, the f32 reference ([`float`]), the quantiser
//!   ([`quantise`]) and the table-file loaders ([`tables`]). Without it the crate is `no_std`
//!   with no allocator
//!   (`cargo build --release -p pushsense-core --no-default-features --target thumbv7em-none-eabihf`).
//!
//! The runtime process (iceoryx2, CLI) is the `pushsense-runtime` crate, the evaluation over
//! datasets `pushsense-eval`; neither is needed here.
#![cfg_attr(not(feature = "std"), no_std)]
#![deny(missing_docs)]
// The hot path must not panic on data: no unwrap/expect/panic outside tests. The remaining
// `assert!`s are soundness checks of shapes the loader guarantees (documented where they are).
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

pub mod activation;
pub mod dob;
pub mod estimator;
pub mod fixed;
#[cfg(feature = "std")]
pub mod float;
pub mod kernel;
pub mod model;
pub mod platform;
#[cfg(feature = "std")]
pub mod quantise;
pub mod session;
#[cfg(feature = "std")]
pub mod tables;

pub use dob::{Dob, DobParams};
pub use estimator::{Estimate, Estimator, MAX_INPUT_Z, inputs_from_sample};
pub use kernel::Kernel;
pub use model::{Model, ModelError, OutputLayout};
pub use platform::PlatformObserver;
pub use session::{
    DobSession, EstimatorSession, Fallback, PlatformSession, SampleEstimator, Session, SessionStats,
};

/// The shipped default model (`models/default.pstable`).
pub const DEFAULT_MODEL: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../models/default.pstable"
));

/// The shipped robot model (`models/robot-imu/model.pstable`): the push vector from both
/// swerve modules, the robot's IMU and its configured mass (samples without an IMU reading are
/// `INVALID_INPUT` to it; [`ROBOT_MODEL_WITHOUT_IMU`] reads no IMU).
pub const DEFAULT_ROBOT_MODEL: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../models/robot-imu/model.pstable"
));

/// The shipped robot model for a robot without an IMU (`models/robot/model.pstable`): both
/// swerve modules and the configured mass, less accurate than [`DEFAULT_ROBOT_MODEL`]
/// (BENCHMARKS.md "Robot").
pub const ROBOT_MODEL_WITHOUT_IMU: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../models/robot/model.pstable"
));

/// The shipped robot model for field-oriented (FOC) drive motors — ODrive or VESC hub
/// motors — with six-step steering motors and an IMU (`models/robot-foc-imu/model.pstable`).
pub const ROBOT_FOC_MODEL: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../models/robot-foc-imu/model.pstable"
));

/// [`ROBOT_FOC_MODEL`]'s robot without an IMU (`models/robot-foc/model.pstable`).
pub const ROBOT_FOC_MODEL_WITHOUT_IMU: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../models/robot-foc/model.pstable"
));

/// The shipped robot model for field-oriented drive and steering motors, with an IMU
/// (`models/robot-foc-steer-imu/model.pstable`; there is none without an IMU: samples without
/// one are `INVALID_INPUT` to it).
pub const ROBOT_FOC_STEER_MODEL: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../models/robot-foc-steer-imu/model.pstable"
));

/// The runtime's default robot estimator ([`robot_models`], [`default_robot`]).
pub type DefaultRobot<'a> = Fallback<
    Fallback<Estimator<'a>, Estimator<'a>>,
    Fallback<Fallback<Estimator<'a>, Estimator<'a>>, Estimator<'a>>,
>;

/// The shipped robot tables with their `models/` names, in [`robot_models`]' order.
pub const ROBOT_MODELS: [(&str, &[u8]); 5] = [
    ("robot-imu", DEFAULT_ROBOT_MODEL),
    ("robot", ROBOT_MODEL_WITHOUT_IMU),
    ("robot-foc-imu", ROBOT_FOC_MODEL),
    ("robot-foc", ROBOT_FOC_MODEL_WITHOUT_IMU),
    ("robot-foc-steer-imu", ROBOT_FOC_STEER_MODEL),
];

/// The robot models (in [`ROBOT_MODELS`]' order) behind [`Fallback`]s: each publisher
/// session is answered, by the kinds of drive of its first sample's channels, by the
/// six-step robot's models (the first, or the second when the sample has no IMU reading), the
/// FOC-driven robot's (the third, the fourth without an IMU) or the FOC-driven and
/// FOC-steered robot's (the fifth). Kinds none of them was trained on go to the fifth, which
/// flags them `OUT_OF_RANGE`.
pub fn robot_models<'a>(models: [Estimator<'a>; 5]) -> DefaultRobot<'a> {
    let [imu, without, foc, foc_without, foc_steer] = models;
    Fallback::by_drive_kinds(
        Fallback::by_imu(imu, without),
        Fallback::by_drive_kinds(Fallback::by_imu(foc, foc_without), foc_steer),
    )
}

/// The shipped robot models ([`robot_models`] of [`ROBOT_MODELS`]) on `kernel` for a robot
/// of `mass_kg`: the runtime's default for a robot.
pub fn default_robot(kernel: Kernel, mass_kg: f32) -> Result<DefaultRobot<'static>, ModelError> {
    let lstm = |(_, bytes): (&str, &'static [u8])| {
        Model::from_bytes(bytes).map(|m| Estimator::new(m, kernel).with_robot_mass(mass_kg))
    };
    let [a, b, c, d, e] = ROBOT_MODELS.map(lstm);
    Ok(robot_models([a?, b?, c?, d?, e?]))
}

/// The shipped platform-observer table (`models/platform/default.psplat`, written by
/// `trainer identify-platform` on push-free runs of the robot's training family).
pub const DEFAULT_PLATFORM: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../models/platform/default.psplat"
));

/// The shipped default disturbance-observer table (`models/dob/default.psdob`, written by
/// `trainer identify`).
pub const DEFAULT_DOB: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../models/dob/default.psdob"
));

/// Most stacked LSTM layers a table may have.
pub const MAX_LAYERS: usize = 3;
/// Most hidden units per layer.
pub const MAX_HIDDEN: usize = 160;
/// Most input signals (a robot model reads up to 7 per swerve module, the DC link, its mass
/// and its IMU).
pub const MAX_INPUTS: usize = 20;
/// Most outputs of the linear layer (a push vector: x, y and the yaw torque, or one force).
pub const MAX_OUTPUTS: usize = 4;

const _: () = {
    assert!(MAX_LAYERS >= 1 && MAX_HIDDEN >= 1 && MAX_INPUTS >= 1 && MAX_OUTPUTS >= 1);
    // Sizes are stored as u8 (layers, inputs, outputs) and u16 (hidden) in the table.
    assert!(MAX_LAYERS <= u8::MAX as usize);
    assert!(MAX_INPUTS <= u8::MAX as usize);
    assert!(MAX_OUTPUTS <= u8::MAX as usize);
    assert!(MAX_HIDDEN <= u16::MAX as usize);
    // The accumulator buffer holds the padded rows of the widest layer.
    assert!(model::padded_rows(MAX_HIDDEN) >= 4 * MAX_HIDDEN);
};
