//! Helpers shared by the integration tests: random models and input sequences.
#![allow(dead_code)] // each test binary uses a subset

use pushsense_core::float::FloatModel;
use pushsense_core::quantise::quantise;
use pushsense_shared::weight_table::{InputSignal, Mode, Provenance};

pub const PROVENANCE: Provenance<'static> = Provenance {
    dataset_id: "random",
    trainer_version: "runtime tests",
    seed: 0,
};

/// xorshift64*: deterministic test inputs.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// Uniform in [-1, 1).
    pub fn unit(&mut self) -> f32 {
        ((self.next_u64() >> 40) as f32 / (1u64 << 23) as f32) - 1.0
    }
}

/// A PyTorch-initialised model with every weight multiplied by `gain` (trained LSTMs have
/// weights a few times larger than at initialisation) and realistic statistics: DC current
/// 4 ± 3 A, DC voltage 48 ± 0.8 V, force 40 ± 50 N.
pub fn random_model(
    layers: usize,
    hidden: usize,
    outputs: usize,
    mode: Mode,
    seed: u64,
    gain: f32,
) -> FloatModel {
    let inputs = InputSignal::DEFAULT_INPUTS;
    let mut m = FloatModel::pytorch_init(&inputs, layers, hidden, outputs, mode, seed);
    for l in &mut m.layers {
        for w in l
            .w_ih
            .iter_mut()
            .chain(&mut l.w_hh)
            .chain(&mut l.b_ih)
            .chain(&mut l.b_hh)
        {
            *w *= gain;
        }
    }
    m.output_weight.iter_mut().for_each(|w| *w *= gain);
    m.input_mean = vec![4.0, 48.0];
    m.input_std = vec![3.0, 0.8];
    m.output_mean = vec![40.0; outputs];
    m.output_std = vec![50.0; outputs];
    m
}

pub fn table(model: &FloatModel) -> Vec<u8> {
    quantise(model, PROVENANCE).expect("random models quantise")
}

/// A drive-like input sequence in physical units: slow sinusoids plus noise, z-scores mostly
/// within ±3.
pub fn sequence(len: usize, seed: u64) -> Vec<Vec<f32>> {
    let mut rng = Rng(seed | 1);
    let (f1, f2) = (
        0.003 + 0.01 * (rng.unit() + 1.0),
        0.02 + 0.05 * (rng.unit() + 1.0),
    );
    (0..len)
        .map(|t| {
            let t = t as f32;
            let z0 = 1.5 * (f1 * t).sin() + 0.8 * (f2 * t).sin() + 0.3 * rng.unit();
            let z1 = -1.2 * (f1 * t).sin() + 0.4 * rng.unit();
            vec![4.0 + 3.0 * z0, 48.0 + 0.8 * z1]
        })
        .collect()
}

const SIGNALS: [InputSignal; 4] = [
    InputSignal::DcCurrent,
    InputSignal::DcVoltage,
    InputSignal::Speed,
    InputSignal::MotorCurrent,
];

/// A PyTorch-initialised model over `inputs` signals (identity statistics), weights × `gain`.
pub fn random_shape_model(
    layers: usize,
    hidden: usize,
    inputs: usize,
    outputs: usize,
    seed: u64,
    gain: f32,
) -> FloatModel {
    let signals: Vec<InputSignal> = (0..inputs).map(|i| SIGNALS[i % 4]).collect();
    let mut m = FloatModel::pytorch_init(&signals, layers, hidden, outputs, Mode::Streaming, seed);
    for l in &mut m.layers {
        for w in l
            .w_ih
            .iter_mut()
            .chain(&mut l.w_hh)
            .chain(&mut l.b_ih)
            .chain(&mut l.b_hh)
        {
            *w *= gain;
        }
    }
    m.output_weight.iter_mut().for_each(|w| *w *= gain);
    m
}

/// Random z-score inputs (identity statistics) uniform in ±`amplitude`.
pub fn z_sequence(len: usize, inputs: usize, amplitude: f32, seed: u64) -> Vec<Vec<f32>> {
    let mut rng = Rng(seed | 1);
    (0..len)
        .map(|_| (0..inputs).map(|_| amplitude * rng.unit()).collect())
        .collect()
}

/// Builds a table straight from integers (no float model): random int16 weights scaled so
/// every row (padding included) sits at or just under the accumulator bound, random
/// multipliers in [2^30, 2^31) and shifts in 31..=62 (extremes often), random i32 biases
/// (extremes often). Every such table is valid, so the estimator must survive it.
pub fn crafted_table(
    layers: usize,
    hidden: usize,
    inputs: usize,
    outputs: usize,
    seed: u64,
) -> Vec<u8> {
    use pushsense_core::fixed::{FORMATS, MAX_ROW_ABS_SUM, ROW_BLOCK};
    use pushsense_core::model::{padded_cols, padded_rows};
    use pushsense_shared::weight_table::{Architecture, Normalisation, TableBody, Weights, encode};
    let mut rng = Rng(seed | 1);
    let mut pick = |extremes: &[i64], lo: i64, hi: i64| -> i64 {
        let r = rng.next_u64();
        if r.is_multiple_of(4) {
            extremes[(r >> 8) as usize % extremes.len()]
        } else {
            lo + ((r >> 16) % (hi - lo + 1) as u64) as i64
        }
    };
    let rows = padded_rows(hidden);
    let mut gate_w: Vec<u8> = vec![];
    let (mut mults, mut shifts, mut biases) = (vec![], vec![], vec![]);
    let row_values = |n: usize, pick: &mut dyn FnMut(&[i64], i64, i64) -> i64| -> Vec<i16> {
        let mut w: Vec<i64> = (0..n)
            .map(|_| pick(&[-32768, 32767, 0], -32768, 32767))
            .collect();
        let sum: i64 = w.iter().map(|v| v.abs()).sum();
        if sum > MAX_ROW_ABS_SUM as i64 {
            w.iter_mut()
                .for_each(|v| *v = *v * MAX_ROW_ABS_SUM as i64 / sum);
        }
        w.into_iter().map(|v| v as i16).collect()
    };
    for l in 0..layers {
        let cols = padded_cols(if l == 0 { inputs } else { hidden }, hidden);
        let w: Vec<Vec<i16>> = (0..rows).map(|_| row_values(cols, &mut pick)).collect();
        for block in 0..rows / ROW_BLOCK {
            for pair in 0..cols / 2 {
                for r in 0..ROW_BLOCK {
                    for k in 0..2 {
                        gate_w.extend(w[block * ROW_BLOCK + r][2 * pair + k].to_le_bytes());
                    }
                }
            }
        }
        for _ in 0..4 * hidden {
            mults.extend(
                (pick(&[1 << 30, i32::MAX as i64], 1 << 30, i32::MAX as i64) as i32).to_le_bytes(),
            );
            shifts.push(pick(&[31, 62], 31, 62) as u8);
            biases.extend(
                (pick(&[i32::MIN as i64, i32::MAX as i64], -1 << 20, 1 << 20) as i32).to_le_bytes(),
            );
        }
    }
    let out_w: Vec<u8> = (0..outputs)
        .flat_map(|_| row_values(hidden, &mut pick))
        .flat_map(i16::to_le_bytes)
        .collect();
    let out_m: Vec<u8> = (0..outputs)
        .flat_map(|_| (pick(&[i32::MAX as i64], 1 << 30, i32::MAX as i64) as i32).to_le_bytes())
        .collect();
    let out_s: Vec<u8> = (0..outputs)
        .map(|_| pick(&[31, 62], 31, 62) as u8)
        .collect();
    let out_b: Vec<u8> = (0..outputs)
        .flat_map(|_| {
            (pick(&[i32::MIN as i64, i32::MAX as i64], -1 << 24, 1 << 24) as i32).to_le_bytes()
        })
        .collect();
    let signals: Vec<u8> = (0..inputs).map(|i| (i % 4) as u8).collect();
    let f32s = |v: f32, n: usize| -> Vec<u8> { (0..n).flat_map(|_| v.to_le_bytes()).collect() };
    let (zeros_in, ones_in, zeros_out, ones_out) = (
        f32s(0.0, inputs),
        f32s(1.0, inputs),
        f32s(0.0, outputs),
        f32s(1.0, outputs),
    );
    let (no_min, no_max) = (f32s(f32::NEG_INFINITY, inputs), f32s(f32::INFINITY, inputs));
    let kinds: Vec<u8> = pushsense_core::float::default_output_kinds(outputs)
        .iter()
        .map(|k| k.code())
        .collect();
    let body = TableBody {
        architecture: Architecture {
            layers: layers as u8,
            hidden: hidden as u16,
            inputs: inputs as u8,
            outputs: outputs as u8,
            mode: Mode::Streaming,
        },
        formats: FORMATS,
        input_signals: &signals,
        output_kinds: &kinds,
        normalisation: Normalisation {
            input_mean: &zeros_in,
            input_std: &ones_in,
            output_mean: &zeros_out,
            output_std: &ones_out,
            input_min: &no_min,
            input_max: &no_max,
            drives: pushsense_shared::DriveKinds::NONE,
        },
        provenance: PROVENANCE,
        weights: Weights {
            gate_weights: &gate_w,
            gate_multipliers: &mults,
            gate_shifts: &shifts,
            gate_biases: &biases,
            output_weights: &out_w,
            output_multipliers: &out_m,
            output_shifts: &out_s,
            output_biases: &out_b,
        },
    };
    let mut out = vec![0u8; gate_w.len() + 4096 + 9 * mults.len()];
    let n = encode(&body, &mut out).unwrap();
    out.truncate(n);
    out
}
