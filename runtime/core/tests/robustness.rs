//! Invalid inputs, extreme tables and saturating states: flagged or saturated, never a panic
//! (the test profile keeps overflow checks on, so any arithmetic overflow would panic here).

mod common;

use common::*;
use proptest::prelude::*;
use pushsense_core::activation::{sigmoid, tanh};
use pushsense_core::{Estimator, Kernel, MAX_INPUT_Z, Model};
use pushsense_shared::estimate_flags::{INVALID_INPUT, WINDOW_END};
use pushsense_shared::weight_table::Mode;

const BAD: [f32; 6] = [
    f32::NAN,
    f32::INFINITY,
    f32::NEG_INFINITY,
    1e30,
    -1e30,
    -f32::NAN,
];

#[test]
fn invalid_samples_are_flagged_and_leave_the_state_alone() {
    for mode in [Mode::Streaming, Mode::Window { len: 10 }] {
        let model = random_model(2, 16, 1, mode, 1, 2.0);
        let bytes = table(&model);
        let m = Model::from_bytes(&bytes).unwrap();
        let (mut clean, mut dirty) = (
            Estimator::new(m, Kernel::Portable),
            Estimator::new(m, Kernel::Portable),
        );
        let seq = sequence(60, 2);
        let mut rng = Rng(77);
        let mut bad_count = 0;
        for (t, x) in seq.iter().enumerate() {
            // Before some samples, the dirty estimator gets one or more bad samples.
            while rng.next_u64().is_multiple_of(3) {
                let mut bad = x.clone();
                let which = (rng.next_u64() % 2) as usize;
                bad[which] = BAD[(rng.next_u64() % BAD.len() as u64) as usize];
                let e = dirty.push(&bad);
                assert_eq!(e.flags, INVALID_INPUT, "sample {t}: {bad:?}");
                assert!(e.force_n().is_nan() && !e.is_valid());
                bad_count += 1;
            }
            let too_short = dirty.push(&x[..1]);
            assert_eq!(too_short.flags, INVALID_INPUT);
            let (a, b) = (clean.push(x), dirty.push(x));
            assert_eq!(a, b, "sample {t} ({mode:?})");
            assert_eq!(
                a.flags & WINDOW_END != 0,
                matches!(mode, Mode::Window { .. }) && t % 10 == 9
            );
        }
        assert!(bad_count > 10);
    }
}

#[test]
fn the_z_score_bound_is_the_documented_one() {
    let model = random_model(1, 4, 1, Mode::Streaming, 1, 1.0);
    let bytes = table(&model);
    let mut e = Estimator::new(Model::from_bytes(&bytes).unwrap(), Kernel::Portable);
    // input 0 has mean 4, std 3.
    let edge = 4.0 + 3.0 * MAX_INPUT_Z * 0.999;
    assert!(e.push(&[edge, 48.0]).is_valid(), "saturated but valid");
    assert!(!e.push(&[4.0 + 3.0 * MAX_INPUT_Z * 1.001, 48.0]).is_valid());
}

#[test]
fn cell_state_saturates_instead_of_wrapping() {
    // One unit; i, f, g pre-activations pinned at +8 by huge biases: c grows by ~1 per step
    // toward 1/(1 − σ(8)) ≈ 2980, beyond the Q11.20 range of ±2048.
    let mut model = random_model(1, 1, 1, Mode::Streaming, 1, 1.0);
    let layer = &mut model.layers[0];
    layer.w_ih.fill(0.0);
    layer.w_hh.fill(0.0);
    layer.b_ih.copy_from_slice(&[100.0, 100.0, 100.0, 100.0]);
    layer.b_hh.fill(0.0);
    let bytes = table(&model);
    let mut e = Estimator::new(Model::from_bytes(&bytes).unwrap(), Kernel::Portable);
    let mut last = 0;
    for _ in 0..6000 {
        assert!(e.push(&[4.0, 48.0]).is_valid());
        let c = e.cell_state(0)[0];
        assert!(
            c >= last,
            "c must grow monotonically, wrapped from {last} to {c}"
        );
        last = c;
    }
    assert_eq!(last, i32::MAX, "c saturates at +2^31 − 1 (Q11.20 ≈ 2048)");
    let (o, t) = (sigmoid(i16::MAX) as i64, tanh(i16::MAX) as i64);
    assert_eq!(
        e.hidden_state(0)[0] as i64,
        (o * t + (1 << 14)) >> 15,
        "h = σ(8)·tanh(8)"
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn no_table_or_input_makes_it_panic(
        layers in 1usize..=3,
        hidden in 1usize..=40,
        inputs in 1usize..=8,
        outputs in 1usize..=3,
        seed in any::<u64>(),
        q_inputs in proptest::collection::vec(
            prop_oneof![Just(i16::MIN), Just(i16::MAX), any::<i16>()], 8 * 64),
        f_inputs in proptest::collection::vec(
            prop_oneof![Just(f32::NAN), Just(f32::INFINITY), Just(-1e30f32), Just(1e30f32),
                        Just(f32::MAX), Just(-999.0f32), any::<f32>(), -10f32..10.0], 8 * 32),
    ) {
        let bytes = crafted_table(layers, hidden, inputs, outputs, seed);
        let m = Model::from_bytes(&bytes).expect("crafted tables are valid");
        let mut e = Estimator::new(m, Kernel::Portable);
        for x in q_inputs.chunks_exact(8) {
            let raw = e.step_quantised(&x[..inputs]);
            prop_assert!(raw[..outputs].iter().all(|&r| r != i32::MIN));
        }
        for x in f_inputs.chunks_exact(8) {
            let est = e.push(&x[..inputs]);
            if est.is_valid() {
                prop_assert!(est.outputs[..outputs].iter().all(|y| y.is_finite()));
            }
        }
    }
}

#[test]
fn overflow_checks_are_on_so_the_no_panic_tests_mean_something() {
    let overflowed =
        std::panic::catch_unwind(|| std::hint::black_box(i32::MAX) + std::hint::black_box(1));
    assert!(
        overflowed.is_err(),
        "the test profile must keep overflow-checks on"
    );
}
