//! ns per disturbance-observer step (identified friction and friction ignored) next to the
//! shipped LSTM table's fixed-point step, on the same drive-like samples.
//!
//! `cargo bench -p pushsense-core --bench dob`

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use pushsense_core::{DEFAULT_DOB, DEFAULT_MODEL};
use pushsense_core::{Dob, Estimator, Kernel, MAX_INPUTS, Model, inputs_from_sample};
use pushsense_shared::observer_table::Friction;
use pushsense_shared::{MotorChannel, MotorSample};

/// 64 drive-like samples (≈ 350 rpm, current and speed wobbling), cycled.
fn samples() -> Vec<MotorSample> {
    (0..64u64)
        .map(|k| {
            let t = k as f32;
            MotorSample::single(
                k,
                k * 1_000_000,
                MotorChannel {
                    dc_current_a: 4.0 + 3.0 * (0.1 * t).sin(),
                    dc_voltage_v: 48.0 + 0.5 * (0.37 * t).cos(),
                    speed_rpm: 350.0 + 5.0 * (0.2 * t).sin(),
                    motor_current_a: 10.0 + 4.0 * (0.1 * t).sin(),
                    flags: 0,
                    ..MotorChannel::default()
                },
            )
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let xs = samples();
    let mut group = c.benchmark_group("per-sample");
    let identified = Dob::from_table(DEFAULT_DOB).unwrap();
    for (name, template) in [
        ("dob-identified", identified.clone()),
        ("dob-no-friction", identified.with_friction(Friction::NONE)),
    ] {
        let mut dob = template;
        let mut seq = 0u64;
        group.bench_function(name, |b| {
            b.iter(|| {
                seq += 1;
                let s = &xs[(seq % 64) as usize];
                black_box(dob.step(seq, black_box(s.drive())))
            })
        });
    }
    let model = Model::from_bytes(DEFAULT_MODEL).unwrap();
    let mut est = Estimator::new(model, Kernel::detect());
    let mut buf = [0f32; MAX_INPUTS];
    let mut k = 0usize;
    group.bench_function(format!("lstm-fixed-{}", Kernel::detect().name()), |b| {
        b.iter(|| {
            k = (k + 1) % xs.len();
            let x = inputs_from_sample(black_box(&xs[k]), model.input_signals(), &mut buf);
            black_box(est.push(x))
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
