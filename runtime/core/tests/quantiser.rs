//! The quantiser: the accumulator bound holds by construction, and `fake_quantise` (the QAT
//! hook) gives exactly the values the exported table represents.

mod common;

use common::*;
use pushsense_core::Model;
use pushsense_core::fixed::{MAX_ROW_ABS_SUM, ROW_BLOCK};
use pushsense_core::quantise::fake_quantise;
use pushsense_shared::weight_table::{Mode, decode};

/// Σ|w_q| of every gate row of layer `l` in a table.
fn row_sums(bytes: &[u8], layer_cols: &[usize], rows: usize) -> Vec<u32> {
    let w = decode(bytes).unwrap().body.weights.gate_weights;
    let mut sums = vec![];
    let mut offset = 0;
    for &cols in layer_cols {
        let mut s = vec![0u32; rows];
        for i in 0..rows * cols {
            let v = i16::from_le_bytes([w[offset + 2 * i], w[offset + 2 * i + 1]]);
            s[i / (ROW_BLOCK * cols) * ROW_BLOCK + i / 2 % ROW_BLOCK] += v.unsigned_abs() as u32;
        }
        offset += 2 * rows * cols;
        sums.extend(s);
    }
    sums
}

#[test]
fn rows_where_the_sum_bound_binds_still_fit_after_rounding() {
    // Equal weights: Σ|w| / budget is the binding scale and every weight rounds the same way.
    for value in [0.3f32, 0.7, 1.0, 2.5] {
        let mut m = random_model(2, 160, 1, Mode::Streaming, 1, 1.0);
        for l in &mut m.layers {
            l.w_ih.fill(value);
            l.w_hh.fill(-value);
        }
        let bytes = table(&m); // quantise() also loads the table back
        let sums = row_sums(&bytes, &[162, 320], 640);
        let max = *sums.iter().max().unwrap();
        assert!(max <= MAX_ROW_ABS_SUM, "value {value}: row sum {max}");
        assert!(
            max > MAX_ROW_ABS_SUM - 400,
            "value {value}: the bound should bind ({max})"
        );
    }
}

#[test]
fn fake_quantise_gives_exactly_the_values_the_table_represents() {
    for seed in 0..4 {
        let (hidden, n_in) = (24, 2);
        let m = random_model(2, hidden, 2, Mode::Streaming, seed, 2.0);
        let fq = fake_quantise(&m).unwrap();
        let bytes = table(&m);
        assert!(Model::from_bytes(&bytes).is_ok());
        let w = decode(&bytes).unwrap().body.weights;
        let rows = 4 * hidden;
        let rows_pad = rows.div_ceil(ROW_BLOCK) * ROW_BLOCK;
        let mut offset = 0;
        for (l, layer) in fq.layers.iter().enumerate() {
            let inputs = if l == 0 { n_in } else { hidden };
            let cols = (inputs + hidden).div_ceil(2) * 2;
            for r in 0..rows {
                let row = l * rows + r;
                let mult = i32::from_le_bytes(
                    w.gate_multipliers[4 * row..4 * row + 4].try_into().unwrap(),
                );
                let shift = w.gate_shifts[row] as i32;
                // One weight step of this row in float units (Q0.15 inputs, Q3.12 output).
                let step = mult as f64 * 2f64.powi(-shift) * 8.0;
                for j in 0..inputs + hidden {
                    let i = (r / ROW_BLOCK * (cols / 2) + j / 2) * ROW_BLOCK * 2
                        + r % ROW_BLOCK * 2
                        + j % 2;
                    let q = i16::from_le_bytes([
                        w.gate_weights[offset + 2 * i],
                        w.gate_weights[offset + 2 * i + 1],
                    ]);
                    let (fake, range) = if j < inputs {
                        (layer.w_ih[r * inputs + j], if l == 0 { 8.0 } else { 1.0 })
                    } else {
                        (layer.w_hh[r * hidden + j - inputs], 1.0)
                    };
                    assert_eq!(
                        fake,
                        (q as f64 * step / range) as f32,
                        "seed {seed} layer {l} row {r} col {j}"
                    );
                }
                let bias =
                    i32::from_le_bytes(w.gate_biases[4 * row..4 * row + 4].try_into().unwrap());
                assert_eq!(layer.b_ih[r], (bias as f64 / 4096.0) as f32);
                assert_eq!(layer.b_hh[r], 0.0);
            }
            offset += 2 * rows_pad * cols;
        }
        // The fake-quantised float model tracks the fixed model at least as closely as the
        // float model does (what QAT relies on).
        let seq = sequence(500, seed);
        let (float, fake) = (m.run(&seq), fq.run(&seq));
        let mut est = pushsense_core::Estimator::new(
            Model::from_bytes(&bytes).unwrap(),
            pushsense_core::Kernel::Portable,
        );
        let (mut err_float, mut err_fake) = (0f32, 0f32);
        for ((x, a), b) in seq.iter().zip(&float).zip(&fake) {
            let y = est.push(x).force_n();
            err_float = err_float.max((y - a[0]).abs());
            err_fake = err_fake.max((y - b[0]).abs());
        }
        assert!(
            err_fake <= err_float,
            "seed {seed}: {err_fake} vs {err_float}"
        );
    }
}
