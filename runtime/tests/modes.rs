//! Streaming equals recomputing from scratch; window mode equals resetting by hand.

mod common;

use common::*;
use pushsense_runtime::float::FloatState;
use pushsense_runtime::{Estimator, Kernel, Model};
use pushsense_shared::estimate_flags::WINDOW_END;
use pushsense_shared::weight_table::Mode;

#[test]
fn streaming_step_by_step_equals_the_whole_sequence_from_scratch() {
    let model = random_model(2, 24, 1, Mode::Streaming, 5, 2.0);
    let bytes = table(&model);
    let m = Model::from_bytes(&bytes).unwrap();
    let seq = sequence(120, 9);
    let mut streaming = Estimator::new(m, Kernel::Portable);
    let raw: Vec<i32> = seq.iter().map(|x| streaming.push(x).raw[0]).collect();
    for t in [0, 1, 17, 63, 119] {
        let mut fresh = Estimator::new(m, Kernel::Portable);
        let last = seq[..=t]
            .iter()
            .map(|x| fresh.push(x).raw[0])
            .last()
            .unwrap();
        assert_eq!(last, raw[t], "sample {t}");
        assert_eq!(
            fresh.hidden_state(1),
            streaming_prefix_state(m, &seq[..=t]).as_slice()
        );
    }
    // The float reference: `run` over the whole sequence equals stepping it.
    let whole = model.run(&seq);
    let mut state = FloatState::new(&model);
    for (x, expected) in seq.iter().zip(&whole) {
        let mut y = [0f32];
        model.step(&mut state, x, &mut y);
        assert_eq!(y[0], expected[0]);
    }
}

fn streaming_prefix_state(m: Model<'_>, prefix: &[Vec<f32>]) -> Vec<i16> {
    let mut e = Estimator::new(m, Kernel::Portable);
    prefix.iter().for_each(|x| {
        e.push(x);
    });
    e.hidden_state(1).to_vec()
}

#[test]
fn window_mode_equals_resetting_by_hand() {
    const LEN: usize = 25;
    let window = random_model(2, 16, 1, Mode::Window { len: LEN as u16 }, 8, 2.0);
    let mut streaming = window.clone();
    streaming.mode = Mode::Streaming;
    let (wb, sb) = (table(&window), table(&streaming));
    let mut w = Estimator::new(Model::from_bytes(&wb).unwrap(), Kernel::Portable);
    let mut s = Estimator::new(Model::from_bytes(&sb).unwrap(), Kernel::Portable);
    let seq = sequence(4 * LEN + 7, 3);
    for (t, x) in seq.iter().enumerate() {
        if t % LEN == 0 {
            s.reset();
        }
        let (ew, es) = (w.push(x), s.push(x));
        assert_eq!(ew.raw, es.raw, "sample {t}");
        assert_eq!(ew.flags & WINDOW_END != 0, t % LEN == LEN - 1, "sample {t}");
        assert_eq!(es.flags & WINDOW_END, 0);
    }
    // And the fixed window run tracks the float window run.
    let float = window.run(&seq);
    let mut w = Estimator::new(Model::from_bytes(&wb).unwrap(), Kernel::Portable);
    for (t, (x, y)) in seq.iter().zip(&float).enumerate() {
        let e = w.push(x);
        assert!(
            (e.force_n() - y[0]).abs() < 0.05,
            "sample {t}: {} vs {}",
            e.force_n(),
            y[0]
        );
    }
}

#[test]
fn reset_returns_to_the_initial_state() {
    let model = random_model(3, 12, 2, Mode::Streaming, 2, 1.0);
    let bytes = table(&model);
    let m = Model::from_bytes(&bytes).unwrap();
    let seq = sequence(50, 4);
    let mut e = Estimator::new(m, Kernel::Portable);
    let first: Vec<_> = seq.iter().map(|x| e.push(x).raw).collect();
    e.reset();
    let again: Vec<_> = seq.iter().map(|x| e.push(x).raw).collect();
    assert_eq!(first, again);
    assert!(e.cell_state(2).iter().any(|&c| c != 0));
}
