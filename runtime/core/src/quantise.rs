//! Post-training quantisation of a [`FloatModel`] into a weight table (feature `std`).
//!
//! Per gate row `r` of layer `l` the effective float weights are `[8·W_ih[r], W_hh[r]]`
//! (layer 0's input columns carry the input range factor 8 = 2^[`INPUT_RANGE_LOG2`], because
//! the runtime feeds z/8; upper layers take h directly). The row scale is
//!
//! `s_r = max(max_j |w_j| / 32767, Σ_j |w_j| / (MAX_ROW_ABS_SUM − K/2))`
//!
//! and `w_q = round(w / s_r)` (ties away from zero). The second term keeps
//! Σ|w_q| ≤ Σ|w|/s_r + K/2 ≤ [`MAX_ROW_ABS_SUM`] (rounding adds at most ½ per column), so
//! the accumulator bound holds by construction. The requantisation factor to Q3.12 is
//! `s_r · 2^12 / 2^15`, stored as a multiplier and shift ([`factor_to_multiplier`]); biases
//! `b_ih + b_hh` are stored as `round(b · 2^12)`. The output layer is quantised alike with
//! factor `s_r · 2^16 / 2^15` and bias `round(b · 2^16)`.
//!
//! [`fake_quantise`] gives the float model whose weights are exactly the quantised grid values:
//! quantisation-aware training runs its float forward pass on those (straight-through
//! estimator), and the difference to the float model isolates the weight-rounding error.

use std::fmt;

use pushsense_shared::weight_table::{
    self, Architecture, Normalisation, Provenance, TableBody, Weights,
};

use crate::fixed::{
    ACTIVATION_FRAC_BITS, FORMATS, INPUT_RANGE_LOG2, MAX_ROW_ABS_SUM, OUTPUT_FRAC_BITS,
    PREACTIVATION_FRAC_BITS, ROW_BLOCK, factor_to_multiplier,
};
use crate::float::{FloatLayer, FloatModel};
use crate::model::{Model, ModelError, padded_cols, padded_rows};

/// Why a float model could not be quantised.
#[derive(Debug, Clone, PartialEq)]
pub enum QuantiseError {
    /// A parameter vector has the wrong length for the model's sizes.
    Shape {
        /// Which vector (e.g. `layers[1].w_hh`).
        field: String,
        /// Length the sizes imply.
        expected: usize,
        /// Its length.
        found: usize,
    },
    /// A parameter is NaN or infinite.
    NonFinite {
        /// Which vector.
        field: String,
        /// Index within it.
        index: usize,
    },
    /// A weight row or bias is too large for the fixed-point formats.
    OutOfRange {
        /// Which vector.
        field: String,
        /// Row (or index).
        index: usize,
        /// The offending magnitude (max |w| of the row, or the bias).
        value: f32,
    },
    /// The model has more inputs than [`crate::MAX_INPUTS`] etc., or the written table was
    /// refused by the loader (a bug if it ever happens with valid sizes).
    Model(ModelError),
    /// The table did not fit the buffer sized for it (a bug if it ever happens).
    Encode(weight_table::EncodeError),
}

impl fmt::Display for QuantiseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            QuantiseError::Shape {
                field,
                expected,
                found,
            } => {
                write!(
                    f,
                    "{field} has {found} values, the model sizes need {expected}"
                )
            }
            QuantiseError::NonFinite { field, index } => {
                write!(f, "{field}[{index}] is not finite")
            }
            QuantiseError::OutOfRange {
                field,
                index,
                value,
            } => write!(
                f,
                "{field}[{index}] magnitude {value} is too large for the fixed-point format"
            ),
            QuantiseError::Model(e) => write!(f, "quantised table refused: {e}"),
            QuantiseError::Encode(e) => write!(f, "encoding the table failed: {e}"),
        }
    }
}

impl std::error::Error for QuantiseError {}

fn check(field: &str, v: &[f32], expected: usize) -> Result<(), QuantiseError> {
    if v.len() != expected {
        return Err(QuantiseError::Shape {
            field: field.into(),
            expected,
            found: v.len(),
        });
    }
    match v.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(QuantiseError::NonFinite {
            field: field.into(),
            index,
        }),
        None => Ok(()),
    }
}

fn check_shapes(m: &FloatModel) -> Result<(), QuantiseError> {
    let h = m.hidden;
    for (l, layer) in m.layers.iter().enumerate() {
        let n_in = m.layer_inputs(l);
        check(&format!("layers[{l}].w_ih"), &layer.w_ih, 4 * h * n_in)?;
        check(&format!("layers[{l}].w_hh"), &layer.w_hh, 4 * h * h)?;
        check(&format!("layers[{l}].b_ih"), &layer.b_ih, 4 * h)?;
        check(&format!("layers[{l}].b_hh"), &layer.b_hh, 4 * h)?;
    }
    check("output_weight", &m.output_weight, m.outputs * h)?;
    check("output_bias", &m.output_bias, m.outputs)?;
    check("input_mean", &m.input_mean, m.inputs.len())?;
    check("input_std", &m.input_std, m.inputs.len())?;
    check("output_mean", &m.output_mean, m.outputs)?;
    check("output_std", &m.output_std, m.outputs)?;
    // Kinds and bounds are checked by the loader on the written table (a NaN bound or a
    // kind twice is `QuantiseError::Model`); here only their lengths.
    for (field, found, expected) in [
        ("output_kinds", m.output_kinds.len(), m.outputs),
        ("input_min", m.input_min.len(), m.inputs.len()),
        ("input_max", m.input_max.len(), m.inputs.len()),
    ] {
        if found != expected {
            return Err(QuantiseError::Shape {
                field: field.into(),
                expected,
                found,
            });
        }
    }
    Ok(())
}

/// One quantised row: int16 weights, multiplier, shift; `scale` is the exact dequantisation
/// step of `w_q` in the row's float units (before the input range factor).
struct QuantRow {
    weights: Vec<i16>,
    multiplier: i32,
    shift: u8,
    scale: f64,
}

/// Quantises one row of effective weights; `frac_bits` is the target format's (12 or 16).
fn quantise_row(
    field: &str,
    row: usize,
    w: &[f64],
    frac_bits: u8,
) -> Result<QuantRow, QuantiseError> {
    let max_abs = w.iter().fold(0f64, |a, x| a.max(x.abs()));
    let sum_abs: f64 = w.iter().map(|x| x.abs()).sum();
    let budget = MAX_ROW_ABS_SUM as f64 - w.len() as f64 / 2.0;
    let mut scale = (max_abs / 32767.0).max(sum_abs / budget);
    if scale == 0.0 {
        // An all-zero row: any valid scale.
        scale = 2f64.powi(-20);
    }
    let factor = scale * 2f64.powi(frac_bits as i32 - ACTIVATION_FRAC_BITS as i32);
    let out_of_range = || QuantiseError::OutOfRange {
        field: field.into(),
        index: row,
        value: max_abs as f32,
    };
    let (multiplier, shift) = factor_to_multiplier(factor).ok_or_else(out_of_range)?;
    // The exact step the runtime applies.
    let exact = multiplier as f64
        * 2f64.powi(-(shift as i32))
        * 2f64.powi(ACTIVATION_FRAC_BITS as i32 - frac_bits as i32);
    let weights = w.iter().map(|x| (x / scale).round() as i16).collect();
    Ok(QuantRow {
        weights,
        multiplier,
        shift,
        scale: exact,
    })
}

fn quantise_bias(field: &str, index: usize, b: f64, frac_bits: u8) -> Result<i32, QuantiseError> {
    let q = (b * 2f64.powi(frac_bits as i32)).round();
    if q.abs() > i32::MAX as f64 {
        return Err(QuantiseError::OutOfRange {
            field: field.into(),
            index,
            value: b as f32,
        });
    }
    Ok(q as i32)
}

const INPUT_RANGE: f64 = (1u32 << INPUT_RANGE_LOG2) as f64;

/// The effective float weights of gate row `r` of layer `l`: `[range·W_ih[r], W_hh[r]]`.
fn effective_row(m: &FloatModel, l: usize, r: usize) -> Vec<f64> {
    let (layer, h, n_in) = (&m.layers[l], m.hidden, m.layer_inputs(l));
    let range = if l == 0 { INPUT_RANGE } else { 1.0 };
    let ih = layer.w_ih[r * n_in..(r + 1) * n_in]
        .iter()
        .map(|&w| w as f64 * range);
    let hh = layer.w_hh[r * h..(r + 1) * h].iter().map(|&w| w as f64);
    ih.chain(hh).collect()
}

fn le_bytes<T, const N: usize>(values: &[T], to: fn(&T) -> [u8; N]) -> Vec<u8> {
    values.iter().flat_map(to).collect()
}

/// Quantises `model` and writes a complete weight table (header, body, CRC-32). The table is
/// loaded back with [`Model::from_bytes`] before it is returned.
pub fn quantise(model: &FloatModel, provenance: Provenance<'_>) -> Result<Vec<u8>, QuantiseError> {
    check_shapes(model)?;
    let too_big = |field: &'static str, found: usize| {
        QuantiseError::Model(ModelError::SizeOutOfRange {
            field,
            min: 1,
            max: 255,
            found: found.try_into().unwrap_or(u32::MAX),
        })
    };
    let arch = Architecture {
        layers: model
            .layers
            .len()
            .try_into()
            .map_err(|_| too_big("layers", model.layers.len()))?,
        hidden: model
            .hidden
            .try_into()
            .map_err(|_| too_big("hidden size", model.hidden))?,
        inputs: model
            .inputs
            .len()
            .try_into()
            .map_err(|_| too_big("inputs", model.inputs.len()))?,
        outputs: model
            .outputs
            .try_into()
            .map_err(|_| too_big("outputs", model.outputs))?,
        mode: model.mode,
    };
    let h = model.hidden;
    let rows = padded_rows(h);
    let (mut gate_w, mut mults, mut shifts, mut biases) = (vec![], vec![], vec![], vec![]);
    for (l, layer) in model.layers.iter().enumerate() {
        let n_in = model.layer_inputs(l);
        let cols = padded_cols(n_in, h);
        let field = format!("layers[{l}]");
        let q: Vec<QuantRow> = (0..4 * h)
            .map(|r| {
                quantise_row(
                    &field,
                    r,
                    &effective_row(model, l, r),
                    PREACTIVATION_FRAC_BITS,
                )
            })
            .collect::<Result<_, _>>()?;
        for row in &q {
            mults.push(row.multiplier);
            shifts.push(row.shift);
        }
        for r in 0..4 * h {
            let b = layer.b_ih[r] as f64 + layer.b_hh[r] as f64;
            biases.push(quantise_bias(&field, r, b, PREACTIVATION_FRAC_BITS)?);
        }
        // [block][pair][row in block][2].
        for block in 0..rows / ROW_BLOCK {
            for pair in 0..cols / 2 {
                for r in 0..ROW_BLOCK {
                    for k in 0..2 {
                        let (row, col) = (block * ROW_BLOCK + r, 2 * pair + k);
                        let w = q.get(row).and_then(|q| q.weights.get(col)).copied();
                        gate_w.push(w.unwrap_or(0));
                    }
                }
            }
        }
    }
    let out_q: Vec<QuantRow> = (0..model.outputs)
        .map(|o| {
            let w: Vec<f64> = model.output_weight[o * h..(o + 1) * h]
                .iter()
                .map(|&w| w as f64)
                .collect();
            quantise_row("output_weight", o, &w, OUTPUT_FRAC_BITS)
        })
        .collect::<Result<_, _>>()?;
    let out_b: Vec<i32> = (0..model.outputs)
        .map(|o| {
            quantise_bias(
                "output_bias",
                o,
                model.output_bias[o] as f64,
                OUTPUT_FRAC_BITS,
            )
        })
        .collect::<Result<_, _>>()?;
    let out_w: Vec<i16> = out_q
        .iter()
        .flat_map(|r| r.weights.iter().copied())
        .collect();

    let blobs = [
        le_bytes(&gate_w, |v| v.to_le_bytes()),
        le_bytes(&mults, |v| v.to_le_bytes()),
        shifts,
        le_bytes(&biases, |v| v.to_le_bytes()),
        le_bytes(&out_w, |v| v.to_le_bytes()),
        le_bytes(
            &out_q.iter().map(|r| r.multiplier).collect::<Vec<_>>(),
            |v| v.to_le_bytes(),
        ),
        out_q.iter().map(|r| r.shift).collect(),
        le_bytes(&out_b, |v| v.to_le_bytes()),
        model.inputs.iter().map(|s| s.code()).collect(),
        le_bytes(&model.input_mean, |v| v.to_le_bytes()),
        le_bytes(&model.input_std, |v| v.to_le_bytes()),
        le_bytes(&model.output_mean, |v| v.to_le_bytes()),
        le_bytes(&model.output_std, |v| v.to_le_bytes()),
        model.output_kinds.iter().map(|k| k.code()).collect(),
        le_bytes(&model.input_min, |v| v.to_le_bytes()),
        le_bytes(&model.input_max, |v| v.to_le_bytes()),
    ];
    let body = TableBody {
        architecture: arch,
        formats: FORMATS,
        input_signals: &blobs[8],
        output_kinds: &blobs[13],
        normalisation: Normalisation {
            input_mean: &blobs[9],
            input_std: &blobs[10],
            output_mean: &blobs[11],
            output_std: &blobs[12],
            input_min: &blobs[14],
            input_max: &blobs[15],
            drives: model.drives,
        },
        provenance,
        weights: Weights {
            gate_weights: &blobs[0],
            gate_multipliers: &blobs[1],
            gate_shifts: &blobs[2],
            gate_biases: &blobs[3],
            output_weights: &blobs[4],
            output_multipliers: &blobs[5],
            output_shifts: &blobs[6],
            output_biases: &blobs[7],
        },
    };
    // Every blob is length-prefixed by at most 5 bytes; the rest of the body is small.
    let size = blobs.iter().map(|b| b.len() + 5).sum::<usize>()
        + provenance.dataset_id.len()
        + provenance.trainer_version.len()
        + 256;
    let mut out = vec![0u8; size];
    let len = weight_table::encode(&body, &mut out).map_err(QuantiseError::Encode)?;
    out.truncate(len);
    Model::from_bytes(&out).map_err(QuantiseError::Model)?;
    Ok(out)
}

/// The float model whose weights are the exact values the quantised table represents
/// (`w_q · step`, input range factor removed) and whose biases are the quantised biases.
pub fn fake_quantise(model: &FloatModel) -> Result<FloatModel, QuantiseError> {
    check_shapes(model)?;
    let mut out = model.clone();
    let h = model.hidden;
    for (l, layer) in out.layers.iter_mut().enumerate() {
        let n_in = model.layer_inputs(l);
        let range = if l == 0 { INPUT_RANGE } else { 1.0 };
        let field = format!("layers[{l}]");
        let FloatLayer {
            w_ih,
            w_hh,
            b_ih,
            b_hh,
        } = layer;
        for r in 0..4 * h {
            let q = quantise_row(
                &field,
                r,
                &effective_row(model, l, r),
                PREACTIVATION_FRAC_BITS,
            )?;
            for j in 0..n_in {
                w_ih[r * n_in + j] = (q.weights[j] as f64 * q.scale / range) as f32;
            }
            for j in 0..h {
                w_hh[r * h + j] = (q.weights[n_in + j] as f64 * q.scale) as f32;
            }
            let b = b_ih[r] as f64 + b_hh[r] as f64;
            let bq = quantise_bias(&field, r, b, PREACTIVATION_FRAC_BITS)?;
            b_ih[r] = (bq as f64 / 2f64.powi(PREACTIVATION_FRAC_BITS as i32)) as f32;
            b_hh[r] = 0.0;
        }
    }
    for o in 0..model.outputs {
        let w: Vec<f64> = model.output_weight[o * h..(o + 1) * h]
            .iter()
            .map(|&w| w as f64)
            .collect();
        let q = quantise_row("output_weight", o, &w, OUTPUT_FRAC_BITS)?;
        for j in 0..h {
            out.output_weight[o * h + j] = (q.weights[j] as f64 * q.scale) as f32;
        }
        let bq = quantise_bias(
            "output_bias",
            o,
            model.output_bias[o] as f64,
            OUTPUT_FRAC_BITS,
        )?;
        out.output_bias[o] = (bq as f64 / 2f64.powi(OUTPUT_FRAC_BITS as i32)) as f32;
    }
    Ok(out)
}
