//! The trainer's gradients against PyTorch's for a small fixed model
//! (`tests/fixtures/pytorch_gradients.json`, written by
//! `scripts/pytorch_reference.py fixture`).

use serde::Deserialize;
use trainer::layout::{TorchLayer, TorchParams, pack, unpack};
use trainer::lstm::{Readout, Shape, State, backward, forward, squared_error};

#[derive(Deserialize)]
struct Layer {
    weight_ih: Vec<f64>,
    weight_hh: Vec<f64>,
    bias_ih: Vec<f64>,
    bias_hh: Vec<f64>,
    weight_ih_grad: Vec<f64>,
    weight_hh_grad: Vec<f64>,
    bias_ih_grad: Vec<f64>,
    bias_hh_grad: Vec<f64>,
}

#[derive(Deserialize)]
struct Case {
    readout: String,
    inputs: usize,
    hidden: usize,
    layers: usize,
    outputs: usize,
    batch: usize,
    steps: usize,
    x: Vec<f64>,
    target: Vec<f64>,
    loss: f64,
    lstm: Vec<Layer>,
    head_weight: Vec<f64>,
    head_weight_grad: Vec<f64>,
    head_bias: Vec<f64>,
    head_bias_grad: Vec<f64>,
}

#[derive(Deserialize)]
struct Fixture {
    cases: Vec<Case>,
}

fn close(what: &str, ours: &[f64], theirs: &[f64]) -> f64 {
    assert_eq!(ours.len(), theirs.len(), "{what}: length");
    let mut worst: f64 = 0.0;
    for (k, (a, b)) in ours.iter().zip(theirs).enumerate() {
        let err = (a - b).abs() / (a.abs() + b.abs()).max(1e-8);
        assert!(err < 1e-9, "{what}[{k}]: ours {a}, PyTorch {b}");
        worst = worst.max(err);
    }
    worst
}

#[test]
fn gradients_match_pytorch() {
    let text = include_str!("fixtures/pytorch_gradients.json");
    let fixture: Fixture = serde_json::from_str(text).expect("fixture parses");
    assert_eq!(fixture.cases.len(), 2);
    for case in &fixture.cases {
        let shape = Shape {
            inputs: case.inputs,
            hidden: case.hidden,
            layers: case.layers,
            outputs: case.outputs,
        };
        let readout = match case.readout.as_str() {
            "all_steps" => Readout::AllSteps,
            "last_step" => Readout::LastStep,
            other => panic!("unknown readout {other}"),
        };
        let params = pack(
            &shape,
            &TorchParams {
                layers: case
                    .lstm
                    .iter()
                    .map(|l| TorchLayer {
                        w_ih: l.weight_ih.clone(),
                        w_hh: l.weight_hh.clone(),
                        b_ih: l.bias_ih.clone(),
                        b_hh: l.bias_hh.clone(),
                    })
                    .collect(),
                head_weight: case.head_weight.clone(),
                head_bias: case.head_bias.clone(),
            },
        );
        let (b, t, n_in, n_out) = (case.batch, case.steps, case.inputs, case.outputs);
        // Batch-first → time-major.
        let mut x = vec![0.0; b * t * n_in];
        for bi in 0..b {
            for ti in 0..t {
                for j in 0..n_in {
                    x[(ti * b + bi) * n_in + j] = case.x[(bi * t + ti) * n_in + j];
                }
            }
        }
        let target: Vec<f64> = match readout {
            Readout::LastStep => case.target.clone(),
            Readout::AllSteps => {
                let mut v = vec![0.0; b * t * n_out];
                for bi in 0..b {
                    for ti in 0..t {
                        for o in 0..n_out {
                            v[(ti * b + bi) * n_out + o] = case.target[(bi * t + ti) * n_out + o];
                        }
                    }
                }
                v
            }
        };
        let tape = forward(&shape, &params, &x, t, b, &State::zeros(&shape, b), readout);
        let mut dy = Vec::new();
        let loss = squared_error(&tape.y, &target, target.len(), &mut dy) / target.len() as f64;
        assert!(
            (loss - case.loss).abs() < 1e-12 * case.loss.abs().max(1.0),
            "{}: loss {loss} vs {}",
            case.readout,
            case.loss
        );
        let mut grad = vec![0.0; params.len()];
        backward(&shape, &params, &x, &tape, &dy, &mut grad);
        let g = unpack(&shape, &grad);
        let mut worst: f64 = 0.0;
        for (l, (ours, theirs)) in g.layers.iter().zip(&case.lstm).enumerate() {
            let r = &case.readout;
            worst = worst.max(close(
                &format!("{r} w_ih{l}"),
                &ours.w_ih,
                &theirs.weight_ih_grad,
            ));
            worst = worst.max(close(
                &format!("{r} w_hh{l}"),
                &ours.w_hh,
                &theirs.weight_hh_grad,
            ));
            worst = worst.max(close(
                &format!("{r} b_ih{l}"),
                &ours.b_ih,
                &theirs.bias_ih_grad,
            ));
            worst = worst.max(close(
                &format!("{r} b_hh{l}"),
                &ours.b_ih,
                &theirs.bias_hh_grad,
            ));
        }
        worst = worst.max(close("head w", &g.head_weight, &case.head_weight_grad));
        worst = worst.max(close("head b", &g.head_bias, &case.head_bias_grad));
        eprintln!(
            "{}: worst relative gradient difference to PyTorch {worst:.2e}",
            case.readout
        );
    }
}
