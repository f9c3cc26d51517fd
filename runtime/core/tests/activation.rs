//! The activation tables over every representable Q3.12 input.

use pushsense_core::activation::{SIGMOID_MAX_ERROR_LSB, TANH_MAX_ERROR_LSB, sigmoid, tanh};

fn all_inputs() -> impl Iterator<Item = i16> {
    i16::MIN..=i16::MAX
}

fn x_of(q: i16) -> f64 {
    q as f64 / 4096.0
}

fn max_error_lsb(f: fn(i16) -> i16, exact: fn(f64) -> f64) -> (f64, i16) {
    all_inputs()
        .map(|q| ((f(q) as f64 - exact(x_of(q)) * 32768.0).abs(), q))
        .fold((0.0, 0), |a, b| if b.0 > a.0 { b } else { a })
}

#[test]
fn sigmoid_error_is_within_the_documented_bound() {
    let (err, at) = max_error_lsb(sigmoid, |x| 1.0 / (1.0 + (-x).exp()));
    eprintln!("sigmoid max error {err:.3} LSB at x = {}", x_of(at));
    assert!(err <= SIGMOID_MAX_ERROR_LSB, "{err} LSB at {}", x_of(at));
}

#[test]
fn tanh_error_is_within_the_documented_bound() {
    let (err, at) = max_error_lsb(tanh, f64::tanh);
    eprintln!("tanh max error {err:.3} LSB at x = {}", x_of(at));
    assert!(err <= TANH_MAX_ERROR_LSB, "{err} LSB at {}", x_of(at));
}

#[test]
fn both_are_monotonic_and_in_range() {
    let mut prev = (i16::MIN, i16::MIN);
    for q in all_inputs() {
        let (s, t) = (sigmoid(q), tanh(q));
        assert!(s >= prev.0 && t >= prev.1, "not monotonic at {q}");
        assert!((0..=32767).contains(&s), "sigmoid({q}) = {s}");
        assert!((-32767..=32767).contains(&t), "tanh({q}) = {t}");
        prev = (s, t);
    }
    assert_eq!(sigmoid(0), 16384);
    assert_eq!(tanh(0), 0);
}

#[test]
fn sigmoid_is_point_symmetric_and_tanh_is_odd() {
    // σ(−x) = 1 − σ(x) and tanh(−x) = −tanh(x), up to one LSB of interpolation rounding.
    for q in -32767..=32767i16 {
        let s = sigmoid(q) as i32 + sigmoid(-q) as i32;
        assert!((s - 32768).abs() <= 1, "σ({q}) + σ(−{q}) = {s}");
        let t = tanh(q) as i32 + tanh(-q) as i32;
        assert!(t.abs() <= 1, "tanh({q}) + tanh(−{q}) = {t}");
    }
}
