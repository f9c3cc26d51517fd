//! Window mode equals a streaming model reset by hand every window, and a reset returns to
//! the initial state. (Streaming against an independent whole-sequence path is
//! `trainer/tests/streaming.rs`: the trainer's batched forward pass lives there.)

mod common;

use common::*;
use pushsense_core::{Estimator, Kernel, Model};
use pushsense_shared::estimate_flags::WINDOW_END;
use pushsense_shared::weight_table::Mode;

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
