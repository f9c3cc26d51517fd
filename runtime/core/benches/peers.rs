//! The same LSTM + linear model, stateful, batch 1, one step per sample: this crate's
//! fixed-point estimator (AVX2 and portable) next to candle (f32, CPU) on the same weights —
//! 2-layer single-motor models of hidden 32, 80 and 152, and models of the robot models'
//! shapes: 1 × 32 over 16 inputs (`trainer/configs/robot.toml`) and over 19 (the embedded
//! robot model, `trainer/configs/robot-imu.toml`), 2 outputs.
//!
//! `cargo bench -p pushsense-core --features peers --bench peers`
//!
//! Before timing, the candle model is checked against the crate's f32 reference on 200
//! samples, so both run the same network.

use std::collections::HashMap;
use std::hint::black_box;

use candle_core::{DType, Device, Tensor};
use candle_nn::rnn::{LSTM, LSTMConfig, LSTMState, RNN};
use candle_nn::{Linear, Module, VarBuilder};
use criterion::{Criterion, criterion_group, criterion_main};
use pushsense_core::float::{FloatModel, FloatState};
use pushsense_core::quantise::quantise;
use pushsense_core::{Estimator, Kernel, Model};
use pushsense_shared::weight_table::{InputSignal, Mode, Provenance};

const PROVENANCE: Provenance<'static> = Provenance {
    dataset_id: "random",
    trainer_version: "peers bench",
    seed: 0,
};

/// The float model's weights as a candle network.
struct CandleModel {
    layers: Vec<LSTM>,
    output: Linear,
    float: FloatModel,
}

impl CandleModel {
    fn new(float: &FloatModel) -> candle_core::Result<Self> {
        let dev = Device::Cpu;
        let h = float.hidden;
        let mut layers = Vec::new();
        for (l, layer) in float.layers.iter().enumerate() {
            let n_in = float.layer_inputs(l);
            let mut ts = HashMap::new();
            ts.insert(
                format!("weight_ih_l{l}"),
                Tensor::from_slice(&layer.w_ih, (4 * h, n_in), &dev)?,
            );
            ts.insert(
                format!("weight_hh_l{l}"),
                Tensor::from_slice(&layer.w_hh, (4 * h, h), &dev)?,
            );
            ts.insert(
                format!("bias_ih_l{l}"),
                Tensor::from_slice(&layer.b_ih, 4 * h, &dev)?,
            );
            ts.insert(
                format!("bias_hh_l{l}"),
                Tensor::from_slice(&layer.b_hh, 4 * h, &dev)?,
            );
            let vb = VarBuilder::from_tensors(ts, DType::F32, &dev);
            let config = LSTMConfig {
                layer_idx: l,
                ..LSTMConfig::default()
            };
            layers.push(candle_nn::rnn::lstm(n_in, h, config, vb)?);
        }
        let w = Tensor::from_slice(&float.output_weight, (float.outputs, h), &dev)?;
        let b = Tensor::from_slice(&float.output_bias, float.outputs, &dev)?;
        Ok(CandleModel {
            layers,
            output: Linear::new(w, Some(b)),
            float: float.clone(),
        })
    }

    fn zero_state(&self) -> candle_core::Result<Vec<LSTMState>> {
        self.layers.iter().map(|l| l.zero_state(1)).collect()
    }

    /// One step on raw inputs: normalise, every layer, output, de-normalise; the first output.
    fn step(&self, state: &mut [LSTMState], x: &[f32]) -> candle_core::Result<f32> {
        let f = &self.float;
        let z: Vec<f32> = x
            .iter()
            .enumerate()
            .map(|(j, v)| (v - f.input_mean[j]) / f.input_std[j])
            .collect();
        let mut input = Tensor::from_slice(&z, (1, z.len()), &Device::Cpu)?;
        for (layer, s) in self.layers.iter().zip(state.iter_mut()) {
            *s = layer.step(&input, s)?;
            input = s.h.clone();
        }
        let y = self
            .output
            .forward(&input)?
            .flatten_all()?
            .to_vec1::<f32>()?[0];
        Ok(y * f.output_std[0] + f.output_mean[0])
    }
}

/// A drive-like input stream of `n` signals.
fn inputs(n: usize) -> Vec<Vec<f32>> {
    (0..64)
        .map(|t| {
            let t = t as f32;
            (0..n)
                .map(|j| 4.0 + 3.0 * (0.1 * t + j as f32).sin())
                .collect()
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let robot_inputs = [InputSignal::Speed; 16];
    let robot_imu_inputs = [InputSignal::Speed; 19];
    let shapes: [(&str, &[InputSignal], usize, usize, usize); 5] = [
        ("h32", &InputSignal::DEFAULT_INPUTS, 2, 32, 1),
        ("h80", &InputSignal::DEFAULT_INPUTS, 2, 80, 1),
        ("h152", &InputSignal::DEFAULT_INPUTS, 2, 152, 1),
        ("robot-1x32-16in-2out", &robot_inputs, 1, 32, 2),
        ("robot-imu-1x32-19in-2out", &robot_imu_inputs, 1, 32, 2),
    ];
    for (name, signals, layers, hidden, outputs) in shapes {
        let xs = inputs(signals.len());
        let float = FloatModel::pytorch_init(signals, layers, hidden, outputs, Mode::Streaming, 1);
        let candle = CandleModel::new(&float).unwrap();
        // Same network: candle vs the f32 reference.
        let (mut cs, mut fs) = (candle.zero_state().unwrap(), FloatState::new(&float));
        for t in 0..200 {
            let x = &xs[t % xs.len()];
            let a = candle.step(&mut cs, x).unwrap();
            let mut b = vec![0f32; outputs];
            float.step(&mut fs, x, &mut b);
            assert!(
                (a - b[0]).abs() < 1e-4,
                "candle {a} vs f32 reference {}",
                b[0]
            );
        }
        let bytes = quantise(&float, PROVENANCE).unwrap();
        let model = Model::from_bytes(&bytes).unwrap();
        let mut group = c.benchmark_group(format!("peers/{name}"));
        for kernel in [Kernel::detect(), Kernel::Portable] {
            let mut est = Estimator::new(model, kernel);
            let mut t = 0;
            group.bench_function(format!("pushsense-{}", kernel.name()), |b| {
                b.iter(|| {
                    t = (t + 1) % xs.len();
                    black_box(est.push(black_box(&xs[t])))
                })
            });
        }
        let mut t = 0;
        group.bench_function("candle-f32", |b| {
            b.iter(|| {
                t = (t + 1) % xs.len();
                black_box(candle.step(&mut cs, black_box(&xs[t])).unwrap())
            })
        });
        group.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
