//! A weight table checked against this runtime: [`Model::from_bytes`].

use core::fmt;

use pushsense_shared::DriveKinds;

use pushsense_shared::weight_table::{
    self, Architecture, DecodeError, Formats, InputSignal, Mode, OutputKind, Provenance, TableBody,
};

use crate::fixed::{FORMATS, MAX_ROW_ABS_SUM, MULTIPLIER_MIN, ROW_BLOCK, SHIFT_RANGE};
use crate::{MAX_HIDDEN, MAX_INPUTS, MAX_LAYERS, MAX_OUTPUTS};

/// Why a table was refused.
#[derive(Debug, Clone, PartialEq)]
pub enum ModelError {
    /// The bytes are not a well-formed table (truncated, magic, version, checksum, body).
    Table(DecodeError),
    /// A size is outside what this runtime supports.
    SizeOutOfRange {
        /// Which size.
        field: &'static str,
        /// Smallest supported value.
        min: u32,
        /// Largest supported value (the compile-time capacity).
        max: u32,
        /// Value in the table.
        found: u32,
    },
    /// A fixed-point format differs from this runtime's.
    FormatMismatch {
        /// Which [`Formats`] field.
        field: &'static str,
        /// This runtime's value.
        expected: u32,
        /// The table's value.
        found: u32,
    },
    /// A blob's length does not match the architecture.
    LengthMismatch {
        /// Which blob.
        field: &'static str,
        /// Bytes the architecture implies.
        expected: usize,
        /// Bytes in the table.
        found: usize,
    },
    /// A requantisation multiplier or shift is outside the valid range.
    AbsurdScale {
        /// `"gate"` or `"output"`.
        part: &'static str,
        /// Layer (0 for the output layer).
        layer: usize,
        /// Row within the layer.
        row: usize,
        /// The multiplier (valid: 2^30 ..= 2^31 − 1).
        multiplier: i32,
        /// The shift (valid: 31 ..= 62).
        shift: u8,
    },
    /// A weight row's Σ|w_q| exceeds the accumulator bound.
    AccumulatorBound {
        /// `"gate"` or `"output"`.
        part: &'static str,
        /// Layer (0 for the output layer).
        layer: usize,
        /// Row within the layer (including padding rows).
        row: usize,
        /// The row's Σ|w_q|.
        abs_sum: u32,
        /// The bound, [`MAX_ROW_ABS_SUM`].
        max: u32,
    },
    /// A normalisation statistic is not finite, or a standard deviation is not positive.
    BadNormalisation {
        /// Which statistic.
        field: &'static str,
        /// Index of the signal or output.
        index: usize,
        /// The value.
        value: f32,
    },
    /// An input signal code is unknown.
    UnknownInputSignal {
        /// Index of the input.
        index: usize,
        /// The code.
        code: u8,
    },
    /// An output kind code is unknown.
    UnknownOutputKind {
        /// Index of the output.
        index: usize,
        /// The code.
        code: u8,
    },
    /// The outputs are neither one force nor a force vector (x and y, optionally the torque),
    /// each at most once.
    BadOutputKinds,
    /// An input's accepted range is NaN or empty (min > max).
    BadInputRange {
        /// Index of the input.
        index: usize,
        /// Its lowest accepted value.
        min: f32,
        /// Its highest accepted value.
        max: f32,
    },
}

impl fmt::Display for ModelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ModelError::Table(e) => e.fmt(f),
            ModelError::SizeOutOfRange {
                field,
                min,
                max,
                found,
            } => write!(
                f,
                "weight table {field} is {found}, this runtime supports {min}..={max}"
            ),
            ModelError::FormatMismatch {
                field,
                expected,
                found,
            } => write!(
                f,
                "weight table format {field} is {found}, this runtime implements {expected}"
            ),
            ModelError::LengthMismatch {
                field,
                expected,
                found,
            } => write!(
                f,
                "weight table {field} has {found} bytes, the architecture needs {expected}"
            ),
            ModelError::AbsurdScale {
                part,
                layer,
                row,
                multiplier,
                shift,
            } => write!(
                f,
                "weight table {part} layer {layer} row {row}: scale multiplier {multiplier} / \
                 shift {shift} outside the valid {MULTIPLIER_MIN}..={} / {}..={}",
                i32::MAX,
                SHIFT_RANGE.start(),
                SHIFT_RANGE.end()
            ),
            ModelError::AccumulatorBound {
                part,
                layer,
                row,
                abs_sum,
                max,
            } => write!(
                f,
                "weight table {part} layer {layer} row {row}: sum of |weights| {abs_sum} exceeds \
                 the accumulator bound {max}"
            ),
            ModelError::BadNormalisation {
                field,
                index,
                value,
            } => write!(
                f,
                "weight table normalisation {field}[{index}] is {value}, expected finite{}",
                if field.ends_with("std") {
                    " and > 0"
                } else {
                    ""
                }
            ),
            ModelError::UnknownInputSignal { index, code } => {
                write!(
                    f,
                    "weight table input {index} has unknown signal code {code}"
                )
            }
            ModelError::UnknownOutputKind { index, code } => {
                write!(
                    f,
                    "weight table output {index} has unknown kind code {code}"
                )
            }
            ModelError::BadOutputKinds => write!(
                f,
                "weight table outputs are neither one force nor a force vector \
                 (force_x_n, force_y_n, optionally torque_z_nm, each once)"
            ),
            ModelError::BadInputRange { index, min, max } => write!(
                f,
                "weight table input {index} accepts {min}..={max}, expected min ≤ max"
            ),
        }
    }
}

impl core::error::Error for ModelError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            ModelError::Table(e) => Some(e),
            _ => None,
        }
    }
}

impl From<DecodeError> for ModelError {
    fn from(e: DecodeError) -> Self {
        ModelError::Table(e)
    }
}

/// Gate rows of a layer padded to the kernel's row block.
pub const fn padded_rows(hidden: usize) -> usize {
    (4 * hidden).div_ceil(ROW_BLOCK) * ROW_BLOCK
}

/// Kernel columns of a layer (layer input + own h), padded to even.
pub const fn padded_cols(layer_inputs: usize, hidden: usize) -> usize {
    (layer_inputs + hidden).div_ceil(2) * 2
}

/// One LSTM layer's borrowed parameters.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Layer<'a> {
    /// Inputs of the layer (signals for layer 0, hidden otherwise).
    pub inputs: usize,
    /// Padded columns.
    pub cols: usize,
    /// Padded rows.
    pub rows: usize,
    pub weights: &'a [u8],
    pub multipliers: &'a [u8],
    pub shifts: &'a [u8],
    pub biases: &'a [u8],
}

/// A validated model: the table's blobs borrowed, sizes and statistics decoded.
#[derive(Debug, Clone, Copy)]
pub struct Model<'a> {
    pub(crate) architecture: Architecture,
    pub(crate) layers: [Layer<'a>; MAX_LAYERS],
    pub(crate) output_weights: &'a [u8],
    pub(crate) output_multipliers: &'a [u8],
    pub(crate) output_shifts: &'a [u8],
    pub(crate) output_biases: &'a [u8],
    pub(crate) signals: [InputSignal; MAX_INPUTS],
    pub(crate) input_mean: [f32; MAX_INPUTS],
    pub(crate) input_inv_std: [f32; MAX_INPUTS],
    pub(crate) output_mean: [f32; MAX_OUTPUTS],
    pub(crate) output_std: [f32; MAX_OUTPUTS],
    pub(crate) input_min: [f32; MAX_INPUTS],
    pub(crate) input_max: [f32; MAX_INPUTS],
    pub(crate) drives: DriveKinds,
    pub(crate) outputs: OutputLayout,
    pub(crate) output_kinds: [OutputKind; MAX_OUTPUTS],
    provenance: Provenance<'a>,
    checksum: u32,
}

/// Which output is which: a single motor's force or a push vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutputLayout {
    /// One signed force along the motor ([`OutputKind::Force`]) at this output.
    Along {
        /// Its output index.
        force: usize,
    },
    /// A push vector in the robot frame.
    Vector {
        /// Output index of [`OutputKind::ForceX`].
        x: usize,
        /// Output index of [`OutputKind::ForceY`].
        y: usize,
        /// Output index of [`OutputKind::TorqueZ`], if the model has it.
        torque: Option<usize>,
    },
}

impl OutputLayout {
    /// The layout of `kinds`, `None` unless they are one force or a vector (each kind once).
    pub fn of(kinds: impl IntoIterator<Item = OutputKind>) -> Option<Self> {
        let mut at = [None; OutputKind::ALL.len()];
        for (index, kind) in kinds.into_iter().enumerate() {
            let slot = &mut at[kind.code() as usize];
            if slot.is_some() {
                return None;
            }
            *slot = Some(index);
        }
        let [force, x, y, torque] = at;
        match (force, x, y) {
            (Some(force), None, None) if torque.is_none() => Some(OutputLayout::Along { force }),
            (None, Some(x), Some(y)) => Some(OutputLayout::Vector { x, y, torque }),
            _ => None,
        }
    }
}

/// Reads little-endian value `i` of `N` bytes.
#[inline(always)]
pub(crate) fn le<const N: usize>(blob: &[u8], i: usize) -> [u8; N] {
    let mut b = [0u8; N];
    b.copy_from_slice(&blob[i * N..(i + 1) * N]);
    b
}

fn check_size(field: &'static str, found: u32, min: u32, max: u32) -> Result<usize, ModelError> {
    if (min..=max).contains(&found) {
        Ok(found as usize)
    } else {
        Err(ModelError::SizeOutOfRange {
            field,
            min,
            max,
            found,
        })
    }
}

fn check_len(field: &'static str, blob: &[u8], expected: usize) -> Result<(), ModelError> {
    if blob.len() == expected {
        Ok(())
    } else {
        Err(ModelError::LengthMismatch {
            field,
            expected,
            found: blob.len(),
        })
    }
}

fn check_formats(found: &Formats) -> Result<(), ModelError> {
    let e = &FORMATS;
    let fields: [(&'static str, u32, u32); 7] = [
        (
            "input_range_log2",
            e.input_range_log2.into(),
            found.input_range_log2.into(),
        ),
        (
            "activation_frac_bits",
            e.activation_frac_bits.into(),
            found.activation_frac_bits.into(),
        ),
        (
            "preactivation_frac_bits",
            e.preactivation_frac_bits.into(),
            found.preactivation_frac_bits.into(),
        ),
        (
            "cell_frac_bits",
            e.cell_frac_bits.into(),
            found.cell_frac_bits.into(),
        ),
        (
            "output_frac_bits",
            e.output_frac_bits.into(),
            found.output_frac_bits.into(),
        ),
        ("row_block", e.row_block.into(), found.row_block.into()),
        ("max_row_abs_sum", e.max_row_abs_sum, found.max_row_abs_sum),
    ];
    for (field, expected, found) in fields {
        if expected != found {
            return Err(ModelError::FormatMismatch {
                field,
                expected,
                found,
            });
        }
    }
    Ok(())
}

fn check_scales(
    part: &'static str,
    layer: usize,
    multipliers: &[u8],
    shifts: &[u8],
) -> Result<(), ModelError> {
    for (row, &shift) in shifts.iter().enumerate() {
        let multiplier = i32::from_le_bytes(le(multipliers, row));
        if multiplier < MULTIPLIER_MIN || !SHIFT_RANGE.contains(&shift) {
            return Err(ModelError::AbsurdScale {
                part,
                layer,
                row,
                multiplier,
                shift,
            });
        }
    }
    Ok(())
}

fn check_row_sums(
    part: &'static str,
    layer: usize,
    weights: &[u8],
    row_of: impl Fn(usize) -> usize,
    rows: usize,
) -> Result<(), ModelError> {
    let mut sums = [0u32; 4 * MAX_HIDDEN];
    for i in 0..weights.len() / 2 {
        let w = i16::from_le_bytes(le(weights, i));
        let s = &mut sums[row_of(i)];
        *s = s.saturating_add(w.unsigned_abs() as u32);
    }
    match sums[..rows].iter().position(|&s| s > MAX_ROW_ABS_SUM) {
        Some(row) => Err(ModelError::AccumulatorBound {
            part,
            layer,
            row,
            abs_sum: sums[row],
            max: MAX_ROW_ABS_SUM,
        }),
        None => Ok(()),
    }
}

fn read_stats<const N: usize>(
    field: &'static str,
    blob: &[u8],
    count: usize,
    positive: bool,
) -> Result<[f32; N], ModelError> {
    check_len(field, blob, 4 * count)?;
    let mut out = [0f32; N];
    for (index, slot) in out.iter_mut().enumerate().take(count) {
        let value = f32::from_le_bytes(le(blob, index));
        if !value.is_finite() || (positive && value <= 0.0) {
            return Err(ModelError::BadNormalisation {
                field,
                index,
                value,
            });
        }
        *slot = value;
    }
    Ok(out)
}

/// The accepted range of each input: any f32 but NaN (±∞: no bound on that side).
fn read_bounds(
    field: &'static str,
    blob: &[u8],
    count: usize,
) -> Result<[f32; MAX_INPUTS], ModelError> {
    check_len(field, blob, 4 * count)?;
    let mut out = [0f32; MAX_INPUTS];
    for (index, slot) in out.iter_mut().enumerate().take(count) {
        *slot = f32::from_le_bytes(le(blob, index));
    }
    Ok(out)
}

impl<'a> Model<'a> {
    /// Decodes and validates a table; the weights stay borrowed from `bytes`.
    pub fn from_bytes(bytes: &'a [u8]) -> Result<Self, ModelError> {
        let table = weight_table::decode(bytes)?;
        Self::from_body(&table.body, table.checksum)
    }

    fn from_body(body: &TableBody<'a>, checksum: u32) -> Result<Self, ModelError> {
        let arch = body.architecture;
        let n_layers = check_size("layers", arch.layers.into(), 1, MAX_LAYERS as u32)?;
        let hidden = check_size("hidden size", arch.hidden.into(), 1, MAX_HIDDEN as u32)?;
        let n_in = check_size("inputs", arch.inputs.into(), 1, MAX_INPUTS as u32)?;
        let n_out = check_size("outputs", arch.outputs.into(), 1, MAX_OUTPUTS as u32)?;
        if let Mode::Window { len } = arch.mode {
            check_size("window length", len.into(), 1, u16::MAX.into())?;
        }
        check_formats(&body.formats)?;

        check_len("input_signals", body.input_signals, n_in)?;
        let mut signals = [InputSignal::DcCurrent; MAX_INPUTS];
        for (index, (&code, slot)) in body.input_signals.iter().zip(&mut signals).enumerate() {
            *slot = InputSignal::from_code(code)
                .ok_or(ModelError::UnknownInputSignal { index, code })?;
        }
        check_len("output_kinds", body.output_kinds, n_out)?;
        let mut kinds = [OutputKind::Force; MAX_OUTPUTS];
        for (index, (&code, slot)) in body.output_kinds.iter().zip(&mut kinds).enumerate() {
            *slot =
                OutputKind::from_code(code).ok_or(ModelError::UnknownOutputKind { index, code })?;
        }
        let outputs =
            OutputLayout::of(kinds[..n_out].iter().copied()).ok_or(ModelError::BadOutputKinds)?;
        let norm = &body.normalisation;
        let input_min = read_bounds("input_min", norm.input_min, n_in)?;
        let input_max = read_bounds("input_max", norm.input_max, n_in)?;
        for index in 0..n_in {
            let (min, max) = (input_min[index], input_max[index]);
            if min.is_nan() || max.is_nan() || min > max {
                return Err(ModelError::BadInputRange { index, min, max });
            }
        }
        let input_mean = read_stats("input_mean", norm.input_mean, n_in, false)?;
        let input_std: [f32; MAX_INPUTS] = read_stats("input_std", norm.input_std, n_in, true)?;
        let output_mean = read_stats("output_mean", norm.output_mean, n_out, false)?;
        let output_std = read_stats("output_std", norm.output_std, n_out, true)?;
        let mut input_inv_std = [0f32; MAX_INPUTS];
        for (inv, std) in input_inv_std.iter_mut().zip(&input_std).take(n_in) {
            *inv = 1.0 / std;
        }

        let w = &body.weights;
        let rows = padded_rows(hidden);
        let real_rows = 4 * hidden;
        let mut layer_sizes = [(0usize, 0usize); MAX_LAYERS];
        for (l, size) in layer_sizes.iter_mut().enumerate().take(n_layers) {
            let inputs = if l == 0 { n_in } else { hidden };
            *size = (inputs, padded_cols(inputs, hidden));
        }
        let weight_bytes: usize = layer_sizes.iter().map(|&(_, cols)| 2 * rows * cols).sum();
        check_len("gate_weights", w.gate_weights, weight_bytes)?;
        check_len(
            "gate_multipliers",
            w.gate_multipliers,
            4 * real_rows * n_layers,
        )?;
        check_len("gate_shifts", w.gate_shifts, real_rows * n_layers)?;
        check_len("gate_biases", w.gate_biases, 4 * real_rows * n_layers)?;
        check_len("output_weights", w.output_weights, 2 * n_out * hidden)?;
        check_len("output_multipliers", w.output_multipliers, 4 * n_out)?;
        check_len("output_shifts", w.output_shifts, n_out)?;
        check_len("output_biases", w.output_biases, 4 * n_out)?;

        let mut layers = [Layer::default(); MAX_LAYERS];
        let mut offset = 0;
        for (l, (layer, &(inputs, cols))) in layers.iter_mut().zip(&layer_sizes).enumerate() {
            if l >= n_layers {
                break;
            }
            let bytes = 2 * rows * cols;
            let rr = l * real_rows..(l + 1) * real_rows;
            *layer = Layer {
                inputs,
                cols,
                rows,
                weights: &w.gate_weights[offset..offset + bytes],
                multipliers: &w.gate_multipliers[4 * rr.start..4 * rr.end],
                shifts: &w.gate_shifts[rr.clone()],
                biases: &w.gate_biases[4 * rr.start..4 * rr.end],
            };
            offset += bytes;
            check_scales("gate", l, layer.multipliers, layer.shifts)?;
            // Value i sits in block b = i / (64·cols), row r = i / 2 % 64.
            let per_block = ROW_BLOCK * cols;
            let row_of = |i: usize| i / per_block * ROW_BLOCK + i / 2 % ROW_BLOCK;
            check_row_sums("gate", l, layer.weights, row_of, rows)?;
        }
        check_scales("output", 0, w.output_multipliers, w.output_shifts)?;
        check_row_sums("output", 0, w.output_weights, |i| i / hidden, n_out)?;

        Ok(Model {
            architecture: arch,
            layers,
            output_weights: w.output_weights,
            output_multipliers: w.output_multipliers,
            output_shifts: w.output_shifts,
            output_biases: w.output_biases,
            signals,
            input_mean,
            input_inv_std,
            output_mean,
            output_std,
            input_min,
            input_max,
            drives: norm.drives,
            outputs,
            output_kinds: kinds,
            provenance: body.provenance,
            checksum,
        })
    }

    /// Sizes and mode.
    pub fn architecture(&self) -> Architecture {
        self.architecture
    }

    /// The input signals, in model order.
    pub fn input_signals(&self) -> &[InputSignal] {
        &self.signals[..self.architecture.inputs as usize]
    }

    /// What the outputs are.
    pub fn output_layout(&self) -> OutputLayout {
        self.outputs
    }

    /// The kind of each output, in output order.
    pub fn output_kinds(&self) -> impl Iterator<Item = OutputKind> + '_ {
        self.output_kinds[..self.architecture.outputs as usize]
            .iter()
            .copied()
    }

    /// The accepted range of input `index` (the trained range with the trainer's margin).
    pub fn input_range(&self, index: usize) -> Option<(f32, f32)> {
        (index < self.architecture.inputs as usize)
            .then(|| (self.input_min[index], self.input_max[index]))
    }

    /// The kinds of drive per motor role the model was trained on: a sample bringing
    /// another kind is flagged `OUT_OF_RANGE` ([`crate::Estimator::push_sample`]).
    pub fn trained_drives(&self) -> DriveKinds {
        self.drives
    }

    /// Where the model came from.
    pub fn provenance(&self) -> Provenance<'a> {
        self.provenance
    }

    /// The same model run in another mode (e.g. a streaming-trained model reset every window);
    /// a window length of 0 is refused like in a table.
    pub fn with_mode(mut self, mode: Mode) -> Result<Self, ModelError> {
        if let Mode::Window { len } = mode {
            check_size("window length", len.into(), 1, u16::MAX.into())?;
        }
        self.architecture.mode = mode;
        Ok(self)
    }

    /// The training standard deviation of output `index` (the label's, for a force model), in
    /// its physical unit; `None` past the model's outputs.
    pub fn output_std(&self, index: usize) -> Option<f32> {
        (index < self.architecture.outputs as usize).then(|| self.output_std[index])
    }

    /// The table's CRC-32: identifies the model (e.g. `ForceEstimate::model_id`).
    pub fn checksum(&self) -> u32 {
        self.checksum
    }

    /// Multiply-accumulates per step (gates of every layer plus the output layer, unpadded).
    pub fn macs_per_step(&self) -> usize {
        let a = self.architecture;
        let (h, n_in, n_out) = (a.hidden as usize, a.inputs as usize, a.outputs as usize);
        let first = 4 * h * (n_in + h);
        let rest = (a.layers as usize - 1) * 4 * h * 2 * h;
        first + rest + n_out * h
    }
}
