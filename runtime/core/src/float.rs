//! The f32 reference of the same model (feature `std`): standard PyTorch `nn.LSTM` equations,
//! gate order (i, f, g, o), then `nn.Linear`, with the same z-score normalisation.
//!
//! ```text
//! i = σ(W_ii x + b_ii + W_hi h + b_hi)      g = tanh(W_ig x + b_ig + W_hg h + b_hg)
//! f = σ(W_if x + b_if + W_hf h + b_hf)      o = σ(W_io x + b_io + W_ho h + b_ho)
//! c' = f ⊙ c + i ⊙ g                         h' = o ⊙ tanh(c')
//! ```
//!
//! This is also the exchange format for the trainer: it fills a [`FloatModel`] and hands it to
//! [`crate::quantise::quantise`].

use pushsense_shared::DriveKinds;
use pushsense_shared::rng::SplitMix64;
use pushsense_shared::weight_table::{InputSignal, Mode, OutputKind};

/// One LSTM layer, PyTorch layout: rows `g·hidden + u` for gates g = i, f, g, o.
#[derive(Debug, Clone, PartialEq)]
pub struct FloatLayer {
    /// `4·hidden × inputs`, row-major.
    pub w_ih: Vec<f32>,
    /// `4·hidden × hidden`, row-major.
    pub w_hh: Vec<f32>,
    /// `4·hidden`.
    pub b_ih: Vec<f32>,
    /// `4·hidden`.
    pub b_hh: Vec<f32>,
}

/// A float model: stacked LSTM + linear output + normalisation statistics.
#[derive(Debug, Clone, PartialEq)]
pub struct FloatModel {
    /// Input signals, in model order.
    pub inputs: Vec<InputSignal>,
    /// Hidden units per layer.
    pub hidden: usize,
    /// Outputs of the linear layer.
    pub outputs: usize,
    /// Streaming or window mode.
    pub mode: Mode,
    /// The LSTM layers, bottom first.
    pub layers: Vec<FloatLayer>,
    /// `outputs × hidden`, row-major.
    pub output_weight: Vec<f32>,
    /// `outputs`.
    pub output_bias: Vec<f32>,
    /// Per input signal.
    pub input_mean: Vec<f32>,
    /// Per input signal, > 0.
    pub input_std: Vec<f32>,
    /// Per output.
    pub output_mean: Vec<f32>,
    /// Per output, > 0.
    pub output_std: Vec<f32>,
    /// What each output is (one force, or a push vector: see [`crate::OutputLayout`]).
    pub output_kinds: Vec<OutputKind>,
    /// Lowest accepted value per input signal (±∞: unbounded).
    pub input_min: Vec<f32>,
    /// Highest accepted value per input signal.
    pub input_max: Vec<f32>,
    /// The kinds of drive per motor role the model was trained on (none: not checked).
    pub drives: DriveKinds,
}

impl FloatModel {
    /// PyTorch's default initialisation, every weight and bias uniform in ±1/√hidden, from
    /// `seed`; identity normalisation (mean 0, std 1), unbounded inputs, and the outputs of
    /// [`default_output_kinds`].
    pub fn pytorch_init(
        inputs: &[InputSignal],
        layers: usize,
        hidden: usize,
        outputs: usize,
        mode: Mode,
        seed: u64,
    ) -> Self {
        let mut rng = SplitMix64::new(seed);
        let bound = 1.0 / (hidden as f32).sqrt();
        let mut vec = |n: usize| (0..n).map(|_| rng.uniform_f32(bound)).collect::<Vec<f32>>();
        let layers = (0..layers)
            .map(|l| {
                let n_in = if l == 0 { inputs.len() } else { hidden };
                FloatLayer {
                    w_ih: vec(4 * hidden * n_in),
                    w_hh: vec(4 * hidden * hidden),
                    b_ih: vec(4 * hidden),
                    b_hh: vec(4 * hidden),
                }
            })
            .collect();
        FloatModel {
            inputs: inputs.to_vec(),
            hidden,
            outputs,
            mode,
            layers,
            output_weight: vec(outputs * hidden),
            output_bias: vec(outputs),
            input_mean: vec![0.0; inputs.len()],
            input_std: vec![1.0; inputs.len()],
            output_mean: vec![0.0; outputs],
            output_std: vec![1.0; outputs],
            output_kinds: default_output_kinds(outputs),
            input_min: vec![f32::NEG_INFINITY; inputs.len()],
            input_max: vec![f32::INFINITY; inputs.len()],
            drives: DriveKinds::NONE,
        }
    }

    /// Inputs of layer `l`.
    pub fn layer_inputs(&self, l: usize) -> usize {
        if l == 0 {
            self.inputs.len()
        } else {
            self.hidden
        }
    }
}

/// What `outputs` outputs are by default: 1 is one force, 2 a push vector (x, y), 3 the vector
/// and the yaw torque. Beyond 3 there is no valid layout: the list repeats a kind, which the
/// loader refuses.
pub fn default_output_kinds(outputs: usize) -> Vec<OutputKind> {
    match outputs {
        1 => vec![OutputKind::Force],
        n => [
            OutputKind::ForceX,
            OutputKind::ForceY,
            OutputKind::TorqueZ,
            OutputKind::Force,
        ]
        .into_iter()
        .take(n)
        .collect(),
    }
}

/// The float model's recurrent state and scratch space.
#[derive(Debug, Clone)]
pub struct FloatState {
    h: Vec<Vec<f32>>,
    c: Vec<Vec<f32>>,
    gates: Vec<f32>,
    x: Vec<f32>,
}

impl FloatState {
    /// The zero state for `model`.
    pub fn new(model: &FloatModel) -> Self {
        let n = model.layers.len();
        FloatState {
            h: vec![vec![0.0; model.hidden]; n],
            c: vec![vec![0.0; model.hidden]; n],
            gates: vec![0.0; 4 * model.hidden],
            x: vec![0.0; model.inputs.len()],
        }
    }

    /// Zeroes h and c.
    pub fn reset(&mut self) {
        self.h
            .iter_mut()
            .chain(self.c.iter_mut())
            .for_each(|v| v.fill(0.0));
    }

    /// Hidden state of `layer`.
    pub fn hidden_state(&self, layer: usize) -> &[f32] {
        &self.h[layer]
    }

    /// Cell state of `layer`.
    pub fn cell_state(&self, layer: usize) -> &[f32] {
        &self.c[layer]
    }
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

fn dot(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

impl FloatModel {
    /// One step on raw inputs; writes the de-normalised outputs to `out` (`outputs` values).
    /// No mode handling: the caller resets the state (e.g. per window).
    pub fn step(&self, state: &mut FloatState, inputs: &[f32], out: &mut [f32]) {
        let hd = self.hidden;
        for (j, x) in state.x.iter_mut().enumerate() {
            *x = (inputs[j] - self.input_mean[j]) / self.input_std[j];
        }
        for (l, layer) in self.layers.iter().enumerate() {
            let n_in = self.layer_inputs(l);
            let (below, own) = state.h.split_at_mut(l);
            let input: &[f32] = if l == 0 { &state.x } else { &below[l - 1] };
            let h = &mut own[0];
            for (r, gate) in state.gates.iter_mut().enumerate() {
                *gate = dot(&layer.w_ih[r * n_in..(r + 1) * n_in], input)
                    + layer.b_ih[r]
                    + dot(&layer.w_hh[r * hd..(r + 1) * hd], h)
                    + layer.b_hh[r];
            }
            let c = &mut state.c[l];
            for u in 0..hd {
                let i = sigmoid(state.gates[u]);
                let f = sigmoid(state.gates[hd + u]);
                let g = state.gates[2 * hd + u].tanh();
                let o = sigmoid(state.gates[3 * hd + u]);
                c[u] = f * c[u] + i * g;
                h[u] = o * c[u].tanh();
            }
        }
        let h = &state.h[self.layers.len() - 1];
        for (o, y) in out.iter_mut().enumerate().take(self.outputs) {
            let norm = dot(&self.output_weight[o * hd..(o + 1) * hd], h) + self.output_bias[o];
            *y = norm * self.output_std[o] + self.output_mean[o];
        }
    }

    /// Runs a whole sequence from the zero state, honouring the mode (window mode resets
    /// every `len` samples); returns `outputs` values per sample.
    pub fn run(&self, sequence: &[Vec<f32>]) -> Vec<Vec<f32>> {
        let mut state = FloatState::new(self);
        let window = match self.mode {
            Mode::Streaming => usize::MAX,
            Mode::Window { len } => len as usize,
        };
        sequence
            .iter()
            .enumerate()
            .map(|(t, x)| {
                if t % window == 0 {
                    state.reset();
                }
                let mut out = vec![0.0; self.outputs];
                self.step(&mut state, x, &mut out);
                out
            })
            .collect()
    }
}
