//! Streaming equals whole-sequence evaluation, checked against an independent path: the
//! runtime's per-sample estimators (the fixed-point one through the session policy, and the
//! f32 reference) against the trainer's batched forward pass (`predict_streaming`: time-major
//! sgemm over chunks of 250 steps, batches of 32) over whole sequences.

use pushsense_core::float::FloatState;
use pushsense_core::quantise::quantise;
use pushsense_core::{Estimator, Kernel, Model};
use pushsense_eval::{Scoring, run_estimates};
use pushsense_shared::rng::SplitMix64;
use pushsense_shared::weight_table::{InputSignal, Mode, Provenance};
use pushsense_shared::{MotorChannel, MotorSample};
use trainer::engine::predict_streaming;
use trainer::layout::float_model;
use trainer::lstm::Shape;

/// A smooth drive-like input sequence in z units (within ±3), `[samples][inputs]` flat.
fn sequence(samples: usize, inputs: usize, seed: u64) -> Vec<f32> {
    let mut rng = SplitMix64::new(seed);
    let phase: Vec<f32> = (0..inputs).map(|_| rng.uniform_f32(3.0)).collect();
    (0..samples)
        .flat_map(|k| {
            let t = k as f32 * 0.013;
            let noise = rng.uniform_f32(0.2);
            phase
                .iter()
                .enumerate()
                .map(move |(j, p)| 2.5 * (t * (j as f32 + 1.0) + p).sin() + noise)
                .collect::<Vec<_>>()
        })
        .collect()
}

#[test]
fn per_sample_streaming_equals_the_batched_whole_sequence_forward() {
    let signals = [
        InputSignal::DcCurrent,
        InputSignal::DcVoltage,
        InputSignal::Speed,
    ];
    for (layers, hidden, seed) in [(1, 16, 3), (2, 24, 7)] {
        let shape = Shape {
            inputs: signals.len(),
            hidden,
            layers,
            outputs: 1,
        };
        let params: Vec<f32> = shape.init(seed);
        let float = float_model(&shape, &params, &signals, Mode::Streaming);
        // Longer than one 250-step chunk and one 32-sequence batch of the batched path.
        let (samples, runs) = (700, 34);
        let seqs: Vec<Vec<f32>> = (0..runs)
            .map(|r| sequence(samples, shape.inputs, seed * 100 + r))
            .collect();
        let refs: Vec<&[f32]> = seqs.iter().map(Vec::as_slice).collect();
        let batched = predict_streaming(&shape, &params, &refs, samples, 2);

        let table = quantise(
            &float,
            Provenance {
                dataset_id: "streaming-test",
                trainer_version: "test",
                seed,
            },
        )
        .unwrap();
        let model = Model::from_bytes(&table).unwrap();
        let (mut worst_float, mut worst_fixed) = (0f32, 0f32);
        for (seq, whole) in seqs.iter().zip(&batched) {
            // The f32 reference, one step at a time.
            let mut state = FloatState::new(&float);
            for (x, &y) in seq.chunks_exact(shape.inputs).zip(whole) {
                let mut out = [0.0];
                float.step(&mut state, x, &mut out);
                worst_float = worst_float.max((out[0] - y).abs());
            }
            // The fixed-point estimator through the runtime's session, one sample at a time.
            let samples_in = seq.chunks_exact(shape.inputs).map(|x| {
                let mut c = MotorChannel::default();
                for (s, &v) in signals.iter().zip(x) {
                    *s.channel_field(&mut c).expect("single-channel signals") = v;
                }
                MotorSample::single(0, 0, c)
            });
            let mut fixed = Vec::new();
            let estimator = Estimator::new(model, Kernel::detect());
            run_estimates(
                estimator,
                samples_in,
                1_000_000,
                Scoring::PerSample,
                &mut fixed,
            );
            assert_eq!(fixed.len(), samples);
            for (e, &y) in fixed.iter().zip(whole) {
                worst_fixed = worst_fixed.max((e.force_n - y).abs());
            }
        }
        eprintln!(
            "{layers} x {hidden}: f32 step vs batched {worst_float:.2e}, fixed vs batched \
             {worst_fixed:.2e} (normalised units)"
        );
        // The same f32 equations in another order: rounding only.
        assert!(worst_float < 1e-4, "{worst_float}");
        // Quantisation error of the fixed-point model (documented bound: 0.005 normalised).
        assert!(worst_fixed < 0.005, "{worst_fixed}");
        assert!(
            worst_fixed > 0.0,
            "the fixed-point path is not the float one"
        );
    }
}
