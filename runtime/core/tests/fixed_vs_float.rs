//! The fixed-point estimator against the f32 reference of the same model.

mod common;

use common::*;
use proptest::prelude::*;
use pushsense_core::float::FloatState;
use pushsense_core::{Estimator, Kernel, Model};
use pushsense_shared::weight_table::Mode;

/// One Q15.16 output LSB in normalised units.
const LSB: f32 = 1.0 / 65536.0;
/// Bound for the realistic model (2 layers, hidden 80, PyTorch-init weights × 1..3, output
/// std 50 N, 3000 drive-like samples): 300 LSB = 4.6e-3 normalised = 0.23 N.
/// Measured maximum: 153 LSB (0.117 N, gain 3); 11 LSB (0.009 N) at gain 1.
const REALISTIC_BOUND_LSB: f32 = 300.0;
/// Bound over random shapes, gains 0.5–2 and inputs up to ±6σ, 300 samples (normalised units;
/// 0.005 = 328 LSB = 0.25 N at 50 N std). Errors seen while developing stayed below 0.002.
///
/// Gains stop at 2: at higher gains deep random nets can be strongly recurrent, and then any
/// difference in rounding is amplified along the sequence and recedes again (seen at
/// 3 layers, hidden 18, gain 2.7, inputs ±5.7σ: the error grew to 0.047 over 40 samples and
/// fell back), so no fixed bound holds there. The realistic test above covers gain 3 for
/// the deployed shape.
const SHAPE_BOUND: f32 = 0.005;

/// Max |fixed − f32| over the sequence, normalised units, per output.
fn max_error(model: &pushsense_core::float::FloatModel, seq: &[Vec<f32>]) -> f32 {
    let bytes = table(model);
    let mut est = Estimator::new(Model::from_bytes(&bytes).unwrap(), Kernel::Portable);
    let mut state = FloatState::new(model);
    let mut y = vec![0f32; model.outputs];
    let mut worst = 0f32;
    for x in seq {
        let e = est.push(x);
        assert!(e.is_valid());
        model.step(&mut state, x, &mut y);
        for ((fixed, float), std) in e.outputs.iter().zip(&y).zip(&model.output_std) {
            worst = worst.max((fixed - float).abs() / std);
        }
    }
    worst
}

#[test]
fn realistic_model_stays_within_the_stated_bound() {
    let mut report = String::new();
    for gain in [1.0, 2.0, 3.0] {
        for seed in 0..3 {
            let model = random_model(2, 80, 1, Mode::Streaming, seed, gain);
            let bytes = table(&model);
            assert_eq!(Model::from_bytes(&bytes).unwrap().macs_per_step(), 77_520);
            let err = max_error(&model, &sequence(3000, seed + 100));
            let lsb = err / LSB;
            report += &format!(
                "gain {gain} seed {seed}: {lsb:.1} LSB = {:.4} N\n",
                err * model.output_std[0]
            );
            assert!(
                lsb <= REALISTIC_BOUND_LSB,
                "gain {gain} seed {seed}: {lsb} LSB"
            );
        }
    }
    eprintln!("fixed vs f32, 2 layers hidden 80, output std 50 N:\n{report}");
}

proptest! {
    // A fixed seed: the same 64 cases on every run, so CI is reproducible.
    #![proptest_config(ProptestConfig {
        cases: 64,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x7073_6e73),
        ..ProptestConfig::default()
    })]

    #[test]
    fn random_shapes_stay_within_the_bound(
        layers in 1usize..=3,
        hidden in 1usize..=48,
        inputs in 1usize..=8,
        outputs in 1usize..=3,
        gain in 0.5f32..2.0,
        amplitude in 0.5f32..6.0,
        seed in any::<u64>(),
    ) {
        let model = random_shape_model(layers, hidden, inputs, outputs, seed, gain);
        let err = max_error(&model, &z_sequence(300, inputs, amplitude, seed));
        prop_assert!(err <= SHAPE_BOUND, "max error {err} ({} LSB)", err / LSB);
    }
}
