//! ns per estimator step: portable and SIMD fixed-point kernels, and the f32 reference, for
//! 2-layer models of hidden 16/32/80/152 over DC-link current and voltage; and the matrix-vector
//! kernel alone.
//!
//! `cargo bench -p pushsense-core --bench step`

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use pushsense_core::float::{FloatModel, FloatState};
use pushsense_core::quantise::quantise;
use pushsense_core::{Estimator, Kernel, Model};
use pushsense_shared::weight_table::{InputSignal, Mode, Provenance};

const PROVENANCE: Provenance<'static> = Provenance {
    dataset_id: "random",
    trainer_version: "bench",
    seed: 0,
};

/// 64 drive-like input vectors, cycled.
fn inputs() -> Vec<[f32; 2]> {
    (0..64)
        .map(|t| {
            let t = t as f32;
            [4.0 + 3.0 * (0.1 * t).sin(), 48.0 + 0.5 * (0.37 * t).cos()]
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let xs = inputs();
    for hidden in [16, 32, 80, 152] {
        let float = FloatModel::pytorch_init(
            &InputSignal::DEFAULT_INPUTS,
            2,
            hidden,
            1,
            Mode::Streaming,
            1,
        );
        let bytes = quantise(&float, PROVENANCE).unwrap();
        let model = Model::from_bytes(&bytes).unwrap();
        let mut group = c.benchmark_group(format!("step/h{hidden}"));
        let mut kernels = vec![Kernel::Portable];
        if Kernel::detect() != Kernel::Portable {
            kernels.push(Kernel::detect());
        }
        for kernel in kernels {
            let mut est = Estimator::new(model, kernel);
            let mut t = 0;
            group.bench_function(kernel.name(), |b| {
                b.iter(|| {
                    t = (t + 1) % xs.len();
                    black_box(est.push(black_box(&xs[t])))
                })
            });
        }
        let mut state = FloatState::new(&float);
        let mut y = [0f32];
        let mut t = 0;
        group.bench_function("f32", |b| {
            b.iter(|| {
                t = (t + 1) % xs.len();
                float.step(&mut state, black_box(&xs[t]), &mut y);
                black_box(y[0])
            })
        });
        group.finish();
    }
}

/// The kernel alone on the reference model's second layer: 320 gate rows × 160 columns
/// (51,200 MAC, 100 KiB of weights — larger than L1, so it streams from L2).
fn matvec(c: &mut Criterion) {
    let (rows, cols) = (320, 160);
    let weights: Vec<u8> = (0..rows * cols)
        .flat_map(|i| ((i * 7919 % 401) as i16 - 200).to_le_bytes())
        .collect();
    let v: Vec<i16> = (0..cols).map(|j| (j as i16 * 613) % 30000).collect();
    let mut acc = vec![0i32; rows];
    let mut group = c.benchmark_group("matvec/320x160");
    for kernel in [Kernel::Portable, Kernel::detect()] {
        group.bench_function(kernel.name(), |b| {
            b.iter(|| kernel.matvec(black_box(&weights), black_box(&v), &mut acc))
        });
    }
    group.finish();
}

criterion_group!(benches, bench, matvec);
criterion_main!(benches);
