//! The weight-table file: a self-describing, checksummed fixed-point LSTM model.
//!
//! # File layout (format version 3)
//!
//! Version 2 added what each output is ([`TableBody::output_kinds`]), the accepted range of
//! each input ([`Normalisation::input_min`], [`Normalisation::input_max`]) and the robot's
//! module signals ([`InputSignal::Module`]); version 3 the kinds of drive the model was
//! trained on ([`Normalisation::drives`]). An older table is refused by name.
//!
//! The [`crate::table_frame`] framing with magic [`MAGIC`] (`b"PSWTBL\r\n"`): a 14-byte header
//! (magic, version, body length), the body — the postcard encoding of [`TableBody`] — and a
//! CRC-32 over both.
//!
//! # Borrowed blobs
//!
//! Every variable-length array is a `&[u8]` blob borrowed from the file buffer: decoding copies
//! nothing, so a table can live in flash (`include_bytes!`) or in a buffer read once at start-up.
//! Multi-byte values inside blobs are little-endian and may be unaligned; readers use
//! `from_le_bytes`. The layout and meaning of each blob (the order the kernels consume) is
//! documented on [`Weights`] and checked by the runtime when it loads a table.

use core::fmt;

use serde::{Deserialize, Serialize};

pub use crate::table_frame::{CHECKSUM_LEN, HEADER_LEN, crc32};
use crate::table_frame::{Frame, FrameError};

/// First eight bytes of every weight table.
pub const MAGIC: [u8; 8] = *b"PSWTBL\r\n";
/// The table format version this crate reads and writes.
pub const FORMAT_VERSION: u16 = 3;

const FRAME: Frame = Frame {
    magic: MAGIC,
    version: FORMAT_VERSION,
};

/// When the estimator resets its state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Mode {
    /// State carried from sample to sample; an estimate every sample.
    Streaming,
    /// State reset every `len` samples; the estimate at a window's last sample is the window's
    /// force (the reference work's method).
    Window {
        /// Samples per window (≥ 1).
        len: u16,
    },
}

/// A model input signal, stored in the table as a one-byte code (see [`InputSignal::code`]).
///
/// The first four are fields of the sample's first channel (the drive motor of a single-motor
/// drive, module 0's drive motor on a robot); the `Imu…` signals are the sample's
/// [`crate::Imu`] (NaN without one). [`InputSignal::Module`] signals are computed
/// from one swerve module's two channels (see [`ModuleFeature`]); a sample without that
/// module's channels gives NaN, which the estimator refuses as invalid input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputSignal {
    /// DC-link current in amperes ([`crate::MotorChannel::dc_current_a`]), code 0.
    DcCurrent,
    /// DC-link voltage in volts ([`crate::MotorChannel::dc_voltage_v`]), code 1.
    DcVoltage,
    /// Rotor speed in rpm ([`crate::MotorChannel::speed_rpm`]), code 2.
    Speed,
    /// Torque-producing motor current in amperes ([`crate::MotorChannel::motor_current_a`]),
    /// code 3.
    MotorCurrent,
    /// The rotor speed's change since the previous sample in rpm, code 4: the shaft's
    /// acceleration, which the motor's torque also drives (J·dω/dt) — on a wheel carrying the
    /// robot's mass the term a push hides in. Not a field of one sample: the estimator keeps
    /// the previous answered sample's speed (`Estimator::push_sample` in `pushsense-core`; 0
    /// at the first sample after a reset), [`Self::value`] is NaN.
    SpeedChange,
    /// The robot's acceleration along its x axis from its IMU in m/s²
    /// ([`crate::Imu::accel_x_m_s2`]), code 5.
    ImuAccelX,
    /// The robot's acceleration along its y axis from its IMU in m/s², code 6.
    ImuAccelY,
    /// The robot's yaw rate from its IMU's gyroscope in rad/s, code 7.
    ImuYawRate,
    /// The robot's mass in kg (platform and payload), code 8: a parameter of the robot, not
    /// a measurement — the estimator takes it from its configuration
    /// (`Estimator::with_robot_mass` in `pushsense-core`), [`Self::value`] is NaN. A robot
    /// model needs it to tell the robot's own acceleration (mass × acceleration in the motor
    /// currents) from a push.
    RobotMass,
    /// A feature of swerve module `module` (< [`MAX_MODULES`]), code
    /// `16 + 8·module + feature` (feature codes 0–6).
    Module {
        /// The module (0 or 1).
        module: u8,
        /// What is computed from its channels.
        feature: ModuleFeature,
    },
}

/// Most swerve modules an [`InputSignal::Module`] can name.
pub const MAX_MODULES: u8 = 2;

/// A signal of one swerve module, in the robot frame where it has a direction.
///
/// The drive motor's torque current and rotor speed point along the wheel, at the steer
/// encoder's angle θ: their `…X`/`…Y` features are `value · cos θ` and `value · sin θ`. The
/// steer motor's current answers the tyre's aligning torque (trail × lateral force), which
/// points across the wheel, at θ + 90°: `−value · sin θ` and `value · cos θ`. So every
/// directed feature is in the robot frame, where the push vector is nearly linear in them.
/// cos and sin are micromath's (pure f32 arithmetic, so the same bits on every target).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModuleFeature {
    /// Drive motor current · cos θ (A), feature code 0.
    DriveCurrentX,
    /// Drive motor current · sin θ (A), feature code 1.
    DriveCurrentY,
    /// Drive rotor speed · cos θ (rpm), feature code 2.
    DriveSpeedX,
    /// Drive rotor speed · sin θ (rpm), feature code 3.
    DriveSpeedY,
    /// Steer motor current · −sin θ (A), feature code 4.
    SteerCurrentX,
    /// Steer motor current · cos θ (A), feature code 5.
    SteerCurrentY,
    /// Steer rotor speed (rpm), feature code 6.
    SteerSpeed,
}

impl ModuleFeature {
    /// Every feature, in code order.
    pub const ALL: [ModuleFeature; 7] = [
        ModuleFeature::DriveCurrentX,
        ModuleFeature::DriveCurrentY,
        ModuleFeature::DriveSpeedX,
        ModuleFeature::DriveSpeedY,
        ModuleFeature::SteerCurrentX,
        ModuleFeature::SteerCurrentY,
        ModuleFeature::SteerSpeed,
    ];

    const fn code(self) -> u8 {
        self as u8
    }
}

/// Names of the module features, `[module][feature]` (the configuration's and the tables'
/// names).
const MODULE_FEATURE_NAMES: [[&str; 7]; MAX_MODULES as usize] = [
    [
        "module0_drive_current_x",
        "module0_drive_current_y",
        "module0_drive_speed_x",
        "module0_drive_speed_y",
        "module0_steer_current_x",
        "module0_steer_current_y",
        "module0_steer_speed",
    ],
    [
        "module1_drive_current_x",
        "module1_drive_current_y",
        "module1_drive_speed_x",
        "module1_drive_speed_y",
        "module1_steer_current_x",
        "module1_steer_current_y",
        "module1_steer_speed",
    ],
];

const MODULE_CODE_BASE: u8 = 16;

impl InputSignal {
    /// DC-link current and voltage: the reference work's inputs (the first default model's and
    /// the wide model's; the shipped default also reads the rotor speed).
    pub const DEFAULT_INPUTS: [InputSignal; 2] = [InputSignal::DcCurrent, InputSignal::DcVoltage];

    /// The byte stored in [`TableBody::input_signals`].
    pub const fn code(self) -> u8 {
        match self {
            InputSignal::DcCurrent => 0,
            InputSignal::DcVoltage => 1,
            InputSignal::Speed => 2,
            InputSignal::MotorCurrent => 3,
            InputSignal::SpeedChange => 4,
            InputSignal::ImuAccelX => 5,
            InputSignal::ImuAccelY => 6,
            InputSignal::ImuYawRate => 7,
            InputSignal::RobotMass => 8,
            InputSignal::Module { module, feature } => {
                MODULE_CODE_BASE + 8 * module + feature.code()
            }
        }
    }

    /// The signal a code stands for, `None` for an unknown code.
    pub const fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(InputSignal::DcCurrent),
            1 => Some(InputSignal::DcVoltage),
            2 => Some(InputSignal::Speed),
            3 => Some(InputSignal::MotorCurrent),
            4 => Some(InputSignal::SpeedChange),
            5 => Some(InputSignal::ImuAccelX),
            6 => Some(InputSignal::ImuAccelY),
            7 => Some(InputSignal::ImuYawRate),
            8 => Some(InputSignal::RobotMass),
            c if c >= MODULE_CODE_BASE && c < MODULE_CODE_BASE + 8 * MAX_MODULES => {
                let rel = c - MODULE_CODE_BASE;
                let f = (rel % 8) as usize;
                if f < ModuleFeature::ALL.len() {
                    Some(InputSignal::Module {
                        module: rel / 8,
                        feature: ModuleFeature::ALL[f],
                    })
                } else {
                    None
                }
            }
            _ => None,
        }
    }

    /// Every signal with a name, single-channel ones first.
    pub fn all() -> impl Iterator<Item = InputSignal> {
        [
            InputSignal::DcCurrent,
            InputSignal::DcVoltage,
            InputSignal::Speed,
            InputSignal::MotorCurrent,
            InputSignal::SpeedChange,
            InputSignal::ImuAccelX,
            InputSignal::ImuAccelY,
            InputSignal::ImuYawRate,
            InputSignal::RobotMass,
        ]
        .into_iter()
        .chain((0..MAX_MODULES).flat_map(|module| {
            ModuleFeature::ALL
                .into_iter()
                .map(move |feature| InputSignal::Module { module, feature })
        }))
    }

    /// [`Self::SpeedChange`]'s value: `speed_rpm − previous_rpm`, 0 when there is no previous
    /// speed (NaN: the first sample after a reset), NaN when the speed is not finite.
    pub fn speed_change(speed_rpm: f32, previous_rpm: f32) -> f32 {
        if !speed_rpm.is_finite() {
            f32::NAN
        } else if previous_rpm.is_nan() {
            0.0
        } else {
            speed_rpm - previous_rpm
        }
    }

    /// The signal of this name ([`Self::name`]), `None` if there is none.
    pub fn by_name(name: &str) -> Option<Self> {
        Self::all().find(|s| s.name() == name)
    }

    /// This signal's value in `sample` (NaN when the sample lacks the channels it needs, for
    /// [`Self::RobotMass`], which no sample carries, and for [`Self::SpeedChange`], which
    /// needs the sample before).
    pub fn value(self, sample: &crate::MotorSample) -> f32 {
        use crate::MotorRole;
        match self {
            InputSignal::Module { module, feature } => {
                let module = module as usize;
                let (Some(drive), Some(steer)) = (
                    sample.robot_channel(module, MotorRole::Drive),
                    sample.robot_channel(module, MotorRole::Steer),
                ) else {
                    return f32::NAN;
                };
                let angle = steer.angle_rad;
                let (cos, sin) = (micromath::F32Ext::cos(angle), micromath::F32Ext::sin(angle));
                match feature {
                    ModuleFeature::DriveCurrentX => drive.motor_current_a * cos,
                    ModuleFeature::DriveCurrentY => drive.motor_current_a * sin,
                    ModuleFeature::DriveSpeedX => drive.speed_rpm * cos,
                    ModuleFeature::DriveSpeedY => drive.speed_rpm * sin,
                    ModuleFeature::SteerCurrentX => -steer.motor_current_a * sin,
                    ModuleFeature::SteerCurrentY => steer.motor_current_a * cos,
                    ModuleFeature::SteerSpeed => steer.speed_rpm,
                }
            }
            InputSignal::ImuAccelX => sample.imu.accel_x_m_s2,
            InputSignal::ImuAccelY => sample.imu.accel_y_m_s2,
            InputSignal::ImuYawRate => sample.imu.yaw_rate_rad_s,
            _ => self
                .channel_field(&mut { *sample.drive() })
                .map_or(f32::NAN, |v| *v),
        }
    }

    /// The [`crate::MotorChannel`] field a single-channel signal is, to read or fill it;
    /// `None` for a module signal (computed from two channels), the speed's change, the IMU's
    /// signals and the robot's mass.
    pub fn channel_field(self, channel: &mut crate::MotorChannel) -> Option<&mut f32> {
        match self {
            InputSignal::DcCurrent => Some(&mut channel.dc_current_a),
            InputSignal::DcVoltage => Some(&mut channel.dc_voltage_v),
            InputSignal::Speed => Some(&mut channel.speed_rpm),
            InputSignal::MotorCurrent => Some(&mut channel.motor_current_a),
            InputSignal::RobotMass
            | InputSignal::SpeedChange
            | InputSignal::ImuAccelX
            | InputSignal::ImuAccelY
            | InputSignal::ImuYawRate
            | InputSignal::Module { .. } => None,
        }
    }

    /// Its name: the [`crate::MotorChannel`] field (and dataset channel) of a single-channel
    /// signal, `module{m}_{feature}` for a module signal.
    pub const fn name(self) -> &'static str {
        match self {
            InputSignal::DcCurrent => "dc_current_a",
            InputSignal::DcVoltage => "dc_voltage_v",
            InputSignal::Speed => "speed_rpm",
            InputSignal::MotorCurrent => "motor_current_a",
            InputSignal::SpeedChange => "speed_change_rpm",
            InputSignal::ImuAccelX => "imu_accel_x_m_s2",
            InputSignal::ImuAccelY => "imu_accel_y_m_s2",
            InputSignal::ImuYawRate => "imu_yaw_rate_rad_s",
            InputSignal::RobotMass => "robot_mass_kg",
            InputSignal::Module { module, feature } => {
                MODULE_FEATURE_NAMES[module as usize][feature.code() as usize]
            }
        }
    }
}

/// What one model output estimates, stored in the table as a one-byte code per output.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutputKind {
    /// The single motor's force along its travel, N (the dataset's `label_n`), code 0.
    Force,
    /// The push's x component in the robot frame, N, code 1.
    ForceX,
    /// The push's y component in the robot frame, N, code 2.
    ForceY,
    /// The push's torque about the robot origin, N·m, code 3.
    TorqueZ,
}

impl OutputKind {
    /// Every kind, in code order.
    pub const ALL: [OutputKind; 4] = [
        OutputKind::Force,
        OutputKind::ForceX,
        OutputKind::ForceY,
        OutputKind::TorqueZ,
    ];

    /// The byte stored in [`TableBody::output_kinds`].
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// The kind a code stands for, `None` for an unknown code.
    pub const fn from_code(code: u8) -> Option<Self> {
        if (code as usize) < Self::ALL.len() {
            Some(Self::ALL[code as usize])
        } else {
            None
        }
    }

    /// Its name (the configuration's `outputs` and the truth channel it is trained on).
    pub const fn name(self) -> &'static str {
        match self {
            OutputKind::Force => "label_n",
            OutputKind::ForceX => "force_x_n",
            OutputKind::ForceY => "force_y_n",
            OutputKind::TorqueZ => "torque_z_nm",
        }
    }

    /// The kind of this name ([`Self::name`]).
    pub fn by_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }
}

/// Sizes of the model: `layers` stacked LSTMs of `hidden` units over `inputs` signals, then one
/// linear layer to `outputs` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Architecture {
    /// Stacked LSTM layers.
    pub layers: u8,
    /// Hidden units per layer (all layers alike).
    pub hidden: u16,
    /// Input signals (length of [`TableBody::input_signals`]).
    pub inputs: u8,
    /// Outputs of the linear layer ([`TableBody::output_kinds`] says what each is).
    pub outputs: u8,
    /// Streaming or window mode.
    pub mode: Mode,
}

/// The fixed-point formats the weights were quantised for. Version 1 has one set of values
/// (the runtime's constants); a table whose formats differ is refused, never reinterpreted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Formats {
    /// log2 of the z-score range mapped onto the Q0.15 input (3: |z| ≤ 8).
    pub input_range_log2: u8,
    /// Fractional bits of inputs and hidden state (15: Q0.15).
    pub activation_frac_bits: u8,
    /// Fractional bits of gate pre-activations (12: Q3.12).
    pub preactivation_frac_bits: u8,
    /// Fractional bits of the int32 cell state (20: Q11.20).
    pub cell_frac_bits: u8,
    /// Fractional bits of the int32 normalised output (16: Q15.16).
    pub output_frac_bits: u8,
    /// Gate rows per kernel block (64).
    pub row_block: u8,
    /// Largest allowed Σ|w_q| of one weight row (65,000: keeps the int32 accumulator exact).
    pub max_row_abs_sum: u32,
}

/// z-score statistics (f32 little-endian blobs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Normalisation<'a> {
    /// Mean of each input signal, `inputs` f32.
    #[serde(serialize_with = "as_bytes")]
    pub input_mean: &'a [u8],
    /// Standard deviation of each input signal (> 0), `inputs` f32.
    #[serde(serialize_with = "as_bytes")]
    pub input_std: &'a [u8],
    /// Mean of each output label, `outputs` f32.
    #[serde(serialize_with = "as_bytes")]
    pub output_mean: &'a [u8],
    /// Standard deviation of each output label (> 0), `outputs` f32.
    #[serde(serialize_with = "as_bytes")]
    pub output_std: &'a [u8],
    /// Lowest accepted value of each input signal, `inputs` f32: the training data's minimum
    /// less the trainer's margin. Below it the estimate is flagged `OUT_OF_RANGE`.
    #[serde(serialize_with = "as_bytes")]
    pub input_min: &'a [u8],
    /// Highest accepted value of each input signal, `inputs` f32 (the maximum plus the margin).
    #[serde(serialize_with = "as_bytes")]
    pub input_max: &'a [u8],
    /// The kinds of drive per motor role in the training data: a sample with a channel of
    /// another kind is flagged `OUT_OF_RANGE` ([`crate::DriveKinds::accepts`]).
    pub drives: crate::DriveKinds,
}

/// Where the model came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Provenance<'a> {
    /// Identifies the training data (e.g. dataset directory names and manifest hashes).
    pub dataset_id: &'a str,
    /// The trainer that produced the table (name and version).
    pub trainer_version: &'a str,
    /// Seed of the training run.
    pub seed: u64,
}

/// The quantised parameters, in the exact order the runtime's kernels read them.
///
/// Layer `l` has `R = 4·hidden` gate rows in PyTorch order (i, f, g, o; row `g·hidden + u`),
/// padded to `R_pad` = R rounded up to [`Formats::row_block`], over `K` columns: the layer input
/// (the `inputs` normalised signals for layer 0, the previous layer's h otherwise) followed by
/// the layer's own previous h, padded with one zero column when odd (`K_pad` even).
/// Blobs hold all layers one after the other.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Weights<'a> {
    /// int16 LE, per layer `R_pad · K_pad` values ordered
    /// `[row block b][column pair p][row r in block][2]`: value `(b, p, r, k)` is the weight of
    /// row `b·row_block + r`, column `2p + k`. Padding rows and columns hold zeros.
    #[serde(serialize_with = "as_bytes")]
    pub gate_weights: &'a [u8],
    /// int32 LE per real gate row (R per layer): the requantisation multiplier, in
    /// [2^30, 2^31).
    #[serde(serialize_with = "as_bytes")]
    pub gate_multipliers: &'a [u8],
    /// u8 per real gate row: the requantisation right shift, in 31..=62.
    #[serde(serialize_with = "as_bytes")]
    pub gate_shifts: &'a [u8],
    /// int32 LE per real gate row: b_ih + b_hh in the pre-activation format (Q3.12 scale).
    #[serde(serialize_with = "as_bytes")]
    pub gate_biases: &'a [u8],
    /// int16 LE, `outputs · hidden` values, row-major (output row, hidden unit).
    #[serde(serialize_with = "as_bytes")]
    pub output_weights: &'a [u8],
    /// int32 LE per output row: requantisation multiplier, in [2^30, 2^31).
    #[serde(serialize_with = "as_bytes")]
    pub output_multipliers: &'a [u8],
    /// u8 per output row: requantisation right shift, in 31..=62.
    #[serde(serialize_with = "as_bytes")]
    pub output_shifts: &'a [u8],
    /// int32 LE per output row: the bias in the output format (Q15.16 scale).
    #[serde(serialize_with = "as_bytes")]
    pub output_biases: &'a [u8],
}

/// Everything after the header (postcard-encoded).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TableBody<'a> {
    /// Model sizes and mode.
    pub architecture: Architecture,
    /// Fixed-point formats.
    pub formats: Formats,
    /// One [`InputSignal::code`] per input.
    #[serde(serialize_with = "as_bytes")]
    pub input_signals: &'a [u8],
    /// One [`OutputKind::code`] per output.
    #[serde(serialize_with = "as_bytes")]
    pub output_kinds: &'a [u8],
    /// z-score statistics.
    #[serde(borrow)]
    pub normalisation: Normalisation<'a>,
    /// Where the model came from.
    #[serde(borrow)]
    pub provenance: Provenance<'a>,
    /// Quantised parameters.
    #[serde(borrow)]
    pub weights: Weights<'a>,
}

/// A decoded table: its header fields, body and checksum, all borrowed from the file bytes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WeightTable<'a> {
    /// The header's format version (equal to [`FORMAT_VERSION`] once decoded).
    pub format_version: u16,
    /// The body.
    pub body: TableBody<'a>,
    /// The CRC-32 stored in (and verified against) the file; it identifies the model.
    pub checksum: u32,
}

fn as_bytes<S: serde::Serializer>(bytes: &&[u8], serializer: S) -> Result<S::Ok, S::Error> {
    serializer.serialize_bytes(bytes)
}

/// Why bytes are not a weight table (structure only; the runtime checks the contents).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DecodeError {
    /// The header, length or checksum is wrong (truncated, magic, version, trailing bytes,
    /// checksum).
    Frame(FrameError),
    /// The body is not a valid postcard [`TableBody`].
    Malformed {
        /// postcard's reason.
        error: postcard::Error,
    },
    /// The body decoded from fewer bytes than the header's body length.
    BodyLengthMismatch {
        /// Body length in the header.
        declared: usize,
        /// Bytes the decoded body used.
        decoded: usize,
    },
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DecodeError::Frame(e @ FrameError::BadMagic { .. }) => {
                write!(f, "not a weight table: {e}")
            }
            DecodeError::Frame(e) => write!(f, "weight table {e}"),
            DecodeError::Malformed { error } => {
                write!(f, "weight table body is malformed: {error}")
            }
            DecodeError::BodyLengthMismatch { declared, decoded } => write!(
                f,
                "weight table body is {declared} bytes per the header but decodes from {decoded}"
            ),
        }
    }
}

impl core::error::Error for DecodeError {}

impl From<FrameError> for DecodeError {
    fn from(e: FrameError) -> Self {
        DecodeError::Frame(e)
    }
}

/// Decodes a table, borrowing every blob from `bytes`. Checks the framing first
/// ([`Frame::decode`]: header, total length, checksum), then the body.
pub fn decode(bytes: &[u8]) -> Result<WeightTable<'_>, DecodeError> {
    let framed = FRAME.decode(bytes)?;
    let (body, rest) = postcard::take_from_bytes::<TableBody<'_>>(framed.body)
        .map_err(|error| DecodeError::Malformed { error })?;
    if !rest.is_empty() {
        return Err(DecodeError::BodyLengthMismatch {
            declared: framed.body.len(),
            decoded: framed.body.len() - rest.len(),
        });
    }
    Ok(WeightTable {
        format_version: FRAME.version,
        body,
        checksum: framed.checksum,
    })
}

/// Why a table could not be encoded.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum EncodeError {
    /// The output buffer is too small.
    BufferTooSmall {
        /// Size of the buffer given.
        capacity: usize,
    },
}

impl fmt::Display for EncodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EncodeError::BufferTooSmall { capacity } => {
                write!(
                    f,
                    "a {capacity}-byte buffer is too small for the weight table"
                )
            }
        }
    }
}

impl core::error::Error for EncodeError {}

/// Writes the table (header, body, checksum) at the start of `out`; returns its length.
/// Needs `out.len()` ≥ [`HEADER_LEN`] + the body's postcard size + [`CHECKSUM_LEN`]; the sum of
/// the blob lengths plus 512 bytes always suffices for strings under 100 bytes.
pub fn encode(body: &TableBody<'_>, out: &mut [u8]) -> Result<usize, EncodeError> {
    let capacity = out.len();
    FRAME
        .encode(out, |space| {
            postcard::to_slice(body, space).ok().map(|b| b.len())
        })
        .ok_or(EncodeError::BufferTooSmall { capacity })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn body() -> TableBody<'static> {
        TableBody {
            architecture: Architecture {
                layers: 1,
                hidden: 2,
                inputs: 1,
                outputs: 1,
                mode: Mode::Window { len: 100 },
            },
            formats: Formats {
                input_range_log2: 3,
                activation_frac_bits: 15,
                preactivation_frac_bits: 12,
                cell_frac_bits: 20,
                output_frac_bits: 16,
                row_block: 64,
                max_row_abs_sum: 65_000,
            },
            input_signals: &[0],
            output_kinds: &[0],
            normalisation: Normalisation {
                input_mean: &[0, 0, 0, 0],
                input_std: &[0, 0, 128, 63],
                output_mean: &[0, 0, 0, 0],
                output_std: &[0, 0, 128, 63],
                input_min: &[0, 0, 128, 191],
                input_max: &[0, 0, 128, 63],
                drives: crate::DriveKinds {
                    drive: crate::DriveKinds::SIX_STEP,
                    steer: 0,
                },
            },
            provenance: Provenance {
                dataset_id: "ds",
                trainer_version: "t 0.1",
                seed: 7,
            },
            weights: Weights {
                gate_weights: &[1, 2, 3],
                gate_multipliers: &[4],
                gate_shifts: &[5],
                gate_biases: &[6],
                output_weights: &[7],
                output_multipliers: &[8],
                output_shifts: &[9],
                output_biases: &[10],
            },
        }
    }

    #[test]
    fn encode_then_decode_round_trips_and_borrows() {
        let mut buf = [0u8; 256];
        let n = encode(&body(), &mut buf).unwrap();
        let bytes = &buf[..n];
        let table = decode(bytes).unwrap();
        assert_eq!(table.body, body());
        assert_eq!(table.format_version, FORMAT_VERSION);
        let blob = table.body.weights.gate_weights;
        let range = bytes.as_ptr_range();
        assert!(
            range.contains(&blob.as_ptr()),
            "blob is not borrowed from the input"
        );
    }

    #[test]
    fn the_committed_models_re_encode_byte_for_byte() {
        let models: [&[u8]; 2] = [
            include_bytes!("../../models/default.pstable"),
            include_bytes!("../../models/wide/model.pstable"),
        ];
        for bytes in models {
            let table = decode(bytes).unwrap();
            let mut out = std::vec![0u8; bytes.len()];
            assert_eq!(encode(&table.body, &mut out), Ok(bytes.len()));
            assert_eq!(out, bytes);
        }
    }

    #[test]
    fn framing_errors_name_the_weight_table() {
        let mut buf = [0u8; 256];
        let n = encode(&body(), &mut buf).unwrap();
        assert_eq!(
            decode(&buf[..5]).unwrap_err().to_string(),
            "weight table truncated: 5 bytes, expected 14"
        );
        buf[..6].copy_from_slice(b"GIF89a");
        assert_eq!(
            decode(&buf[..n]).unwrap_err().to_string(),
            "not a weight table: magic is b\"GIF89a\\r\\n\", expected b\"PSWTBL\\r\\n\""
        );
    }

    #[test]
    fn signal_and_output_codes_round_trip_and_names_are_unique() {
        let all: std::vec::Vec<InputSignal> = InputSignal::all().collect();
        assert_eq!(all.len(), 9 + 2 * 7);
        for (k, s) in all.iter().enumerate() {
            assert_eq!(InputSignal::from_code(s.code()), Some(*s));
            assert_eq!(InputSignal::by_name(s.name()), Some(*s));
            assert!(
                all[..k]
                    .iter()
                    .all(|o| o.name() != s.name() && o.code() != s.code())
            );
        }
        for code in [9, 15, 23, 31, 32, 255] {
            assert_eq!(InputSignal::from_code(code), None, "code {code}");
        }
        for k in OutputKind::ALL {
            assert_eq!(OutputKind::from_code(k.code()), Some(k));
            assert_eq!(OutputKind::by_name(k.name()), Some(k));
        }
        assert_eq!(OutputKind::from_code(4), None);
    }

    #[test]
    fn module_signals_rotate_the_drive_into_the_robot_frame() {
        use crate::{MotorChannel, MotorRole, MotorSample};
        let channel = |module, role: MotorRole, current, speed, angle| MotorChannel {
            motor_current_a: current,
            speed_rpm: speed,
            angle_rad: angle,
            role: role as u8,
            module,
            ..MotorChannel::default()
        };
        let half_pi = core::f32::consts::FRAC_PI_2;
        let chans = [
            channel(0, MotorRole::Drive, 2.0, 100.0, f32::NAN),
            channel(0, MotorRole::Steer, 0.5, 3.0, 0.0),
            channel(1, MotorRole::Drive, -4.0, 50.0, f32::NAN),
            channel(1, MotorRole::Steer, -0.25, 0.0, half_pi),
        ];
        let s = MotorSample::robot(1, 2, &chans);
        let v = |module, feature| InputSignal::Module { module, feature }.value(&s);
        assert!((v(0, ModuleFeature::DriveCurrentX) - 2.0).abs() < 1e-3);
        assert!(v(0, ModuleFeature::DriveCurrentY).abs() < 1e-3);
        assert!(v(1, ModuleFeature::DriveCurrentX).abs() < 1e-2);
        assert!((v(1, ModuleFeature::DriveCurrentY) + 4.0).abs() < 1e-2);
        assert!((v(1, ModuleFeature::DriveSpeedY) - 50.0).abs() < 0.1);
        // Module 0 steers at 0: its aligning-torque current points along +y.
        assert!(v(0, ModuleFeature::SteerCurrentX).abs() < 1e-6);
        assert!((v(0, ModuleFeature::SteerCurrentY) - 0.5).abs() < 1e-3);
        // Module 1 at 90°: along −x.
        assert!((v(1, ModuleFeature::SteerCurrentX) - 0.25).abs() < 1e-3);
        assert_eq!(v(0, ModuleFeature::SteerSpeed), 3.0);
        assert_eq!(InputSignal::Speed.value(&s), 100.0);
        assert!(
            InputSignal::RobotMass.value(&s).is_nan(),
            "a parameter, not a measurement"
        );
        // A single-motor sample has no modules: NaN, refused by the estimator.
        let single = MotorSample::single(1, 2, chans[0]);
        assert!(v(0, ModuleFeature::SteerSpeed).is_finite());
        assert!(
            InputSignal::Module {
                module: 0,
                feature: ModuleFeature::SteerSpeed
            }
            .value(&single)
            .is_nan()
        );
    }

    #[test]
    fn encode_refuses_a_small_buffer() {
        let mut buf = [0u8; 20];
        assert_eq!(
            encode(&body(), &mut buf),
            Err(EncodeError::BufferTooSmall { capacity: 20 })
        );
    }
}
