//! The weight-table file: a self-describing, checksummed fixed-point LSTM model.
//!
//! # File layout (format version 1)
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
pub const FORMAT_VERSION: u16 = 1;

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
}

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
        }
    }

    /// The signal a code stands for, `None` for an unknown code.
    pub const fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(InputSignal::DcCurrent),
            1 => Some(InputSignal::DcVoltage),
            2 => Some(InputSignal::Speed),
            3 => Some(InputSignal::MotorCurrent),
            _ => None,
        }
    }

    /// This signal's value in a drive channel.
    pub fn of(self, channel: &crate::MotorChannel) -> f32 {
        *self.field(&mut { *channel })
    }

    /// This signal's field of a drive channel, to fill it.
    pub fn field(self, channel: &mut crate::MotorChannel) -> &mut f32 {
        match self {
            InputSignal::DcCurrent => &mut channel.dc_current_a,
            InputSignal::DcVoltage => &mut channel.dc_voltage_v,
            InputSignal::Speed => &mut channel.speed_rpm,
            InputSignal::MotorCurrent => &mut channel.motor_current_a,
        }
    }

    /// The name of its [`crate::MotorChannel`] field (and dataset channel).
    pub const fn name(self) -> &'static str {
        match self {
            InputSignal::DcCurrent => "dc_current_a",
            InputSignal::DcVoltage => "dc_voltage_v",
            InputSignal::Speed => "speed_rpm",
            InputSignal::MotorCurrent => "motor_current_a",
        }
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
    /// Outputs of the linear layer (the first is the force).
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
            normalisation: Normalisation {
                input_mean: &[0, 0, 0, 0],
                input_std: &[0, 0, 128, 63],
                output_mean: &[0, 0, 0, 0],
                output_std: &[0, 0, 128, 63],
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
    fn encode_refuses_a_small_buffer() {
        let mut buf = [0u8; 20];
        assert_eq!(
            encode(&body(), &mut buf),
            Err(EncodeError::BufferTooSmall { capacity: 20 })
        );
    }
}
