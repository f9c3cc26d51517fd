//! Conversion between the trainer's flat parameters ([`crate::lstm`]) and PyTorch's layout
//! (`nn.LSTM` `weight_ih_l*`, `weight_hh_l*`, `bias_ih_l*`, `bias_hh_l*`, `nn.Linear`), which
//! is also the layout of the runtime's [`FloatModel`].

use pushsense_core::float::{FloatLayer, FloatModel};

use crate::lstm::{Scalar, Shape};

/// One LSTM layer in PyTorch's layout: rows `g·H + u`, gates (i, f, g, o).
#[derive(Debug, Clone, PartialEq)]
pub struct TorchLayer<T> {
    /// `4H × in`, row-major.
    pub w_ih: Vec<T>,
    /// `4H × H`, row-major.
    pub w_hh: Vec<T>,
    /// `4H`.
    pub b_ih: Vec<T>,
    /// `4H`.
    pub b_hh: Vec<T>,
}

/// A whole network in PyTorch's layout.
#[derive(Debug, Clone, PartialEq)]
pub struct TorchParams<T> {
    /// LSTM layers, bottom first.
    pub layers: Vec<TorchLayer<T>>,
    /// `O × H`, row-major.
    pub head_weight: Vec<T>,
    /// `O`.
    pub head_bias: Vec<T>,
}

/// Flat parameters from PyTorch's layout (the two biases are summed).
pub fn pack<T: Scalar>(shape: &Shape, p: &TorchParams<T>) -> Vec<T> {
    let (hd, h4) = (shape.hidden, 4 * shape.hidden);
    let mut flat = vec![T::ZERO; shape.num_params()];
    for (l, layer) in p.layers.iter().enumerate() {
        let n_in = shape.layer_inputs(l);
        let off = shape.layer_offset(l);
        for r in 0..h4 {
            for j in 0..n_in {
                flat[off + j * h4 + r] = layer.w_ih[r * n_in + j];
            }
            for j in 0..hd {
                flat[off + (n_in + j) * h4 + r] = layer.w_hh[r * hd + j];
            }
            flat[off + (n_in + hd) * h4 + r] = layer.b_ih[r] + layer.b_hh[r];
        }
    }
    let ho = shape.head_offset();
    for o in 0..shape.outputs {
        for j in 0..hd {
            flat[ho + j * shape.outputs + o] = p.head_weight[o * hd + j];
        }
        flat[ho + hd * shape.outputs + o] = p.head_bias[o];
    }
    flat
}

/// PyTorch's layout from flat parameters: the combined bias goes to `b_ih`, `b_hh` is zero.
/// Applied to a gradient, `b_ih` is the gradient of either PyTorch bias.
pub fn unpack<T: Scalar>(shape: &Shape, flat: &[T]) -> TorchParams<T> {
    let (hd, h4) = (shape.hidden, 4 * shape.hidden);
    let layers = (0..shape.layers)
        .map(|l| {
            let n_in = shape.layer_inputs(l);
            let off = shape.layer_offset(l);
            let mut w_ih = vec![T::ZERO; h4 * n_in];
            let mut w_hh = vec![T::ZERO; h4 * hd];
            for r in 0..h4 {
                for j in 0..n_in {
                    w_ih[r * n_in + j] = flat[off + j * h4 + r];
                }
                for j in 0..hd {
                    w_hh[r * hd + j] = flat[off + (n_in + j) * h4 + r];
                }
            }
            let b = off + (n_in + hd) * h4;
            TorchLayer {
                w_ih,
                w_hh,
                b_ih: flat[b..b + h4].to_vec(),
                b_hh: vec![T::ZERO; h4],
            }
        })
        .collect();
    let ho = shape.head_offset();
    let mut head_weight = vec![T::ZERO; shape.outputs * hd];
    for o in 0..shape.outputs {
        for j in 0..hd {
            head_weight[o * hd + j] = flat[ho + j * shape.outputs + o];
        }
    }
    TorchParams {
        layers,
        head_weight,
        head_bias: flat[ho + hd * shape.outputs..].to_vec(),
    }
}

/// The runtime's float model of flat f32 parameters; normalisation, input ranges and output
/// kinds are filled in by the caller (identity statistics, no bounds, default kinds here).
pub fn float_model(
    shape: &Shape,
    flat: &[f32],
    inputs: &[pushsense_shared::weight_table::InputSignal],
    mode: pushsense_shared::weight_table::Mode,
) -> FloatModel {
    let p = unpack(shape, flat);
    FloatModel {
        inputs: inputs.to_vec(),
        hidden: shape.hidden,
        outputs: shape.outputs,
        mode,
        layers: p
            .layers
            .into_iter()
            .map(|l| FloatLayer {
                w_ih: l.w_ih,
                w_hh: l.w_hh,
                b_ih: l.b_ih,
                b_hh: l.b_hh,
            })
            .collect(),
        output_weight: p.head_weight,
        output_bias: p.head_bias,
        input_mean: vec![0.0; shape.inputs],
        input_std: vec![1.0; shape.inputs],
        output_mean: vec![0.0; shape.outputs],
        output_std: vec![1.0; shape.outputs],
        output_kinds: pushsense_core::float::default_output_kinds(shape.outputs),
        input_min: vec![f32::NEG_INFINITY; shape.inputs],
        input_max: vec![f32::INFINITY; shape.inputs],
        drives: pushsense_shared::DriveKinds::NONE,
    }
}

/// Flat parameters of a runtime float model (e.g. after [`pushsense_core::quantise::fake_quantise`]).
pub fn from_float_model(m: &FloatModel) -> (Shape, Vec<f32>) {
    let shape = Shape {
        inputs: m.inputs.len(),
        hidden: m.hidden,
        layers: m.layers.len(),
        outputs: m.outputs,
    };
    let p = TorchParams {
        layers: m
            .layers
            .iter()
            .map(|l| TorchLayer {
                w_ih: l.w_ih.clone(),
                w_hh: l.w_hh.clone(),
                b_ih: l.b_ih.clone(),
                b_hh: l.b_hh.clone(),
            })
            .collect(),
        head_weight: m.output_weight.clone(),
        head_bias: m.output_bias.clone(),
    };
    (shape, pack(&shape, &p))
}

#[cfg(test)]
mod tests {
    use super::*;
    use pushsense_core::float::FloatState;
    use pushsense_shared::weight_table::{InputSignal, Mode};

    #[test]
    fn pack_inverts_unpack_and_float_model_matches_forward() {
        let shape = Shape {
            inputs: 2,
            hidden: 5,
            layers: 2,
            outputs: 1,
        };
        let flat: Vec<f32> = shape.init(9);
        let round = pack(&shape, &unpack(&shape, &flat));
        assert_eq!(round, flat);
        let m = float_model(&shape, &flat, &InputSignal::DEFAULT_INPUTS, Mode::Streaming);
        assert_eq!(from_float_model(&m), (shape, flat.clone()));
        // The runtime's f32 reference and the trainer's forward pass agree.
        let xs: Vec<[f32; 2]> = (0..20)
            .map(|k| [(k as f32 * 0.3).sin(), (k as f32 * 0.7).cos()])
            .collect();
        let flat_x: Vec<f32> = xs.iter().flatten().copied().collect();
        let tape = crate::lstm::forward(
            &shape,
            &flat,
            &flat_x,
            20,
            1,
            &crate::lstm::State::zeros(&shape, 1),
            crate::lstm::Readout::AllSteps,
        );
        let mut st = FloatState::new(&m);
        for (k, x) in xs.iter().enumerate() {
            let mut out = [0.0];
            m.step(&mut st, x, &mut out);
            assert!((out[0] - tape.y[k]).abs() < 1e-5, "step {k}");
        }
    }
}
