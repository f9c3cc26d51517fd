//! The estimator: one fixed-point LSTM step per sample, constant work, no allocation.

use pushsense_shared::estimate_flags::{self, OUT_OF_RANGE_HOLD_SAMPLES};
use pushsense_shared::weight_table::InputSignal;
use pushsense_shared::weight_table::Mode;
use pushsense_shared::{DriveKinds, MotorSample, Push};

use crate::fixed::{output_to_f32, quantise_z, requantise, saturate_i32};
use crate::kernel::{Kernel, RowScales};
use crate::model::{Model, OutputLayout, le, padded_cols, padded_rows};
use crate::{MAX_HIDDEN, MAX_INPUTS, MAX_LAYERS, MAX_OUTPUTS};

/// z-scores beyond ±this are refused as invalid input (|z| in (8, 1000] saturates to ±8).
pub const MAX_INPUT_Z: f32 = 1000.0;

/// Longest kernel input vector: a layer's input plus its own h, padded.
const MAX_COLS: usize = {
    let first = padded_cols(MAX_INPUTS, MAX_HIDDEN);
    let other = padded_cols(MAX_HIDDEN, MAX_HIDDEN);
    if first > other { first } else { other }
};
/// Most gate rows of one layer, padded.
const MAX_ROWS: usize = padded_rows(MAX_HIDDEN);

/// Fills `out` with the model's inputs computed from `sample`
/// ([`pushsense_shared::weight_table::InputSignal::value`]: NaN where the sample lacks a
/// channel), in the order of `signals` (see [`Model::input_signals`]); returns the filled
/// prefix.
pub fn inputs_from_sample<'o>(
    sample: &MotorSample,
    signals: &[pushsense_shared::weight_table::InputSignal],
    out: &'o mut [f32; MAX_INPUTS],
) -> &'o [f32] {
    for (slot, signal) in out.iter_mut().zip(signals) {
        *slot = signal.value(sample);
    }
    &out[..signals.len().min(MAX_INPUTS)]
}

/// The result of one [`Estimator::push`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// De-normalised outputs (newtons for a force); NaN when `INVALID_INPUT` is set; entries
    /// from `len` on are 0.
    pub outputs: [f32; MAX_OUTPUTS],
    /// The raw Q15.16 normalised outputs (bit-exact across targets; 0 when invalid).
    pub raw: [i32; MAX_OUTPUTS],
    /// How many entries of `outputs` are used.
    pub len: u8,
    /// [`estimate_flags`] bits: `INVALID_INPUT`, `OUT_OF_RANGE`, `WINDOW_END`.
    pub flags: u32,
}

impl Estimate {
    /// The estimate as a force along the motor or a push vector, per the model's `layout`.
    pub fn push(&self, layout: OutputLayout) -> Push {
        match layout {
            OutputLayout::Along { force } => Push::along(self.outputs[force], self.flags),
            OutputLayout::Vector { x, y, torque } => Push::vector(
                self.outputs[x],
                self.outputs[y],
                torque.map_or(f32::NAN, |t| self.outputs[t]),
                self.flags,
            ),
        }
    }

    /// The first output: the estimated force in newtons (NaN when invalid).
    pub fn force_n(&self) -> f32 {
        self.outputs[0]
    }

    /// Whether the input was accepted.
    pub fn is_valid(&self) -> bool {
        self.flags & estimate_flags::INVALID_INPUT == 0
    }
}

/// A stateful fixed-point estimator over a borrowed [`Model`].
///
/// Invalid-input policy: a sample with fewer values than the model has inputs, or any value
/// NaN, ±∞ or with |z-score| > [`MAX_INPUT_Z`], yields an estimate flagged `INVALID_INPUT`
/// with NaN outputs, and leaves the state (h, c and the window position) exactly as it was:
/// the next valid sample gives the result it would have given had the bad one never come.
///
/// Out-of-range policy: a valid sample with an input outside the model's accepted range
/// ([`Model::input_range`]: the training data's range with the trainer's margin), or from a
/// kind of drive the model was not trained on ([`Model::trained_drives`]), is estimated as
/// usual and flagged `OUT_OF_RANGE`, and so are the
/// [`OUT_OF_RANGE_HOLD_SAMPLES`] samples after the last such input (the state still remembers
/// it); [`Self::reset`] ends the hold.
#[derive(Debug, Clone)]
pub struct Estimator<'a> {
    model: Model<'a>,
    kernel: Kernel,
    /// Hidden state per layer, Q0.15.
    h: [[i16; MAX_HIDDEN]; MAX_LAYERS],
    /// Cell state per layer, Q11.20.
    c: [[i32; MAX_HIDDEN]; MAX_LAYERS],
    /// Kernel input vector [layer input, own h, zero pad].
    v: [i16; MAX_COLS],
    /// Gate accumulators.
    acc: [i32; MAX_ROWS],
    /// Gate pre-activations, Q3.12.
    pre: [i16; MAX_ROWS],
    /// Samples into the current window (window mode).
    position: u16,
    /// Samples still flagged `OUT_OF_RANGE` after the last out-of-range input.
    out_of_range_hold: u16,
    /// The configured robot mass for a model with the `RobotMass` input (NaN: not set).
    robot_mass_kg: f32,
    /// The drive motor's speed at the last answered sample, for the `SpeedChange` input (NaN:
    /// none since the last reset).
    previous_speed_rpm: f32,
}

impl<'a> Estimator<'a> {
    /// An estimator in the zero state, computing with `kernel`.
    pub fn new(model: Model<'a>, kernel: Kernel) -> Self {
        Estimator {
            model,
            kernel,
            h: [[0; MAX_HIDDEN]; MAX_LAYERS],
            c: [[0; MAX_HIDDEN]; MAX_LAYERS],
            v: [0; MAX_COLS],
            acc: [0; MAX_ROWS],
            pre: [0; MAX_ROWS],
            position: 0,
            out_of_range_hold: 0,
            robot_mass_kg: f32::NAN,
            previous_speed_rpm: f32::NAN,
        }
    }

    /// This estimator configured with the robot's mass (platform and payload, kg), for a
    /// model with the [`InputSignal::RobotMass`] input: [`Self::push_sample`] fills that
    /// input with it. Unset (NaN), every sample of such a model is `INVALID_INPUT`; a mass
    /// outside the trained range is `OUT_OF_RANGE`.
    pub fn with_robot_mass(mut self, kg: f32) -> Self {
        self.robot_mass_kg = kg;
        self
    }

    /// Whether the model reads the robot's mass (and so needs [`Self::with_robot_mass`]).
    pub fn needs_robot_mass(&self) -> bool {
        self.model.input_signals().contains(&InputSignal::RobotMass)
    }

    /// One step on `sample`: the model's inputs computed from it ([`inputs_from_sample`]),
    /// the robot's mass from the configuration, the speed's change since the last answered
    /// sample ([`InputSignal::speed_change`]), then [`Self::push_from`] with the kinds of its
    /// channels' drives ([`DriveKinds::of_sample`]). A sample with a channel flagged
    /// `DRIVE_FAULT` ([`MotorSample::drive_fault`]) is `INVALID_INPUT`.
    pub fn push_sample(&mut self, sample: &MotorSample) -> Estimate {
        let mut x = [0.0; MAX_INPUTS];
        inputs_from_sample(sample, self.model.input_signals(), &mut x);
        let speed = sample.drive().speed_rpm;
        for (slot, signal) in x.iter_mut().zip(self.model.input_signals()) {
            match signal {
                InputSignal::RobotMass => *slot = self.robot_mass_kg,
                InputSignal::SpeedChange => {
                    *slot = InputSignal::speed_change(speed, self.previous_speed_rpm);
                }
                _ => {}
            }
        }
        if sample.drive_fault() {
            // A faulted drive's signals are not the motor's: invalid, the state untouched.
            x.fill(f32::NAN);
        }
        let n = self.model.architecture.inputs as usize;
        let estimate = self.push_from(&x[..n], DriveKinds::of_sample(sample));
        if estimate.is_valid() {
            self.previous_speed_rpm = speed;
        }
        estimate
    }

    /// The model.
    pub fn model(&self) -> &Model<'a> {
        &self.model
    }

    /// The kernel in use.
    pub fn kernel(&self) -> Kernel {
        self.kernel
    }

    /// Zeroes h and c, starts a new window and forgets the previous sample's speed (a
    /// publisher restart): O(layers · hidden).
    pub fn reset(&mut self) {
        self.reset_state();
        self.previous_speed_rpm = f32::NAN;
    }

    /// Zeroes h and c and starts a new window (a window's start: the inputs go on).
    fn reset_state(&mut self) {
        let (layers, hidden) = self.sizes();
        for l in 0..layers {
            self.h[l][..hidden].fill(0);
            self.c[l][..hidden].fill(0);
        }
        self.position = 0;
        self.out_of_range_hold = 0;
    }

    /// The hidden state of `layer` (Q0.15).
    pub fn hidden_state(&self, layer: usize) -> &[i16] {
        &self.h[layer][..self.sizes().1]
    }

    /// The cell state of `layer` (Q11.20).
    pub fn cell_state(&self, layer: usize) -> &[i32] {
        &self.c[layer][..self.sizes().1]
    }

    fn sizes(&self) -> (usize, usize) {
        let a = self.model.architecture;
        (a.layers as usize, a.hidden as usize)
    }

    /// One step on the model's input vector (raw physical units, model order; values beyond
    /// the model's inputs are ignored), the kinds of drive not checked. See the type's
    /// invalid-input and out-of-range policies.
    pub fn push(&mut self, inputs: &[f32]) -> Estimate {
        self.push_from(inputs, DriveKinds::NONE)
    }

    /// [`Self::push`] on inputs measured by drives of the kinds `drives`: a kind the model was
    /// not trained on for its role makes the estimate `OUT_OF_RANGE` like an input outside
    /// its range.
    pub fn push_from(&mut self, inputs: &[f32], drives: DriveKinds) -> Estimate {
        let n_in = self.model.architecture.inputs as usize;
        let n_out = self.model.architecture.outputs as usize;
        let mut xq = [0i16; MAX_INPUTS];
        let mut valid = inputs.len() >= n_in;
        let mut in_range = self.model.drives.accepts(drives);
        for (i, (q, &x)) in xq.iter_mut().zip(inputs).enumerate().take(n_in) {
            in_range &= x >= self.model.input_min[i] && x <= self.model.input_max[i];
            let z = (x - self.model.input_mean[i]) * self.model.input_inv_std[i];
            // NaN fails the comparison too.
            if z.abs() <= MAX_INPUT_Z {
                *q = quantise_z(z);
            } else {
                valid = false;
            }
        }
        if !valid {
            let mut outputs = [0.0; MAX_OUTPUTS];
            outputs[..n_out].fill(f32::NAN);
            return Estimate {
                outputs,
                raw: [0; MAX_OUTPUTS],
                len: n_out as u8,
                flags: estimate_flags::INVALID_INPUT,
            };
        }
        if let Mode::Window { .. } = self.model.architecture.mode
            && self.position == 0
        {
            self.reset_state();
        }
        let raw = self.step_quantised(&xq[..n_in]);
        let mut flags = 0;
        if !in_range {
            self.out_of_range_hold = OUT_OF_RANGE_HOLD_SAMPLES;
            flags |= estimate_flags::OUT_OF_RANGE;
        } else if self.out_of_range_hold > 0 {
            self.out_of_range_hold -= 1;
            flags |= estimate_flags::OUT_OF_RANGE;
        }
        if let Mode::Window { len } = self.model.architecture.mode {
            self.position += 1;
            if self.position >= len {
                self.position = 0;
                flags |= estimate_flags::WINDOW_END;
            }
        }
        let mut outputs = [0.0; MAX_OUTPUTS];
        for (o, out) in outputs.iter_mut().enumerate().take(n_out) {
            *out = output_to_f32(raw[o]) * self.model.output_std[o] + self.model.output_mean[o];
        }
        Estimate {
            outputs,
            raw,
            len: n_out as u8,
            flags,
        }
    }

    /// One step on already quantised inputs (Q0.15 z/8, one per model input; extra values are
    /// ignored); returns the raw Q15.16 outputs. Ignores the mode (no window bookkeeping):
    /// [`Self::push`] does that.
    ///
    /// # Panics
    /// If `xq` has fewer values than the model has inputs.
    pub fn step_quantised(&mut self, xq: &[i16]) -> [i32; MAX_OUTPUTS] {
        let (layers, hidden) = self.sizes();
        let n_in = self.model.layers[0].inputs;
        assert!(
            xq.len() >= n_in,
            "{} quantised inputs for a {n_in}-input model",
            xq.len()
        );
        for l in 0..layers {
            let layer = self.model.layers[l];
            // v = [layer input, own previous h, zero pad].
            let (below, own) = self.h.split_at_mut(l);
            let input: &[i16] = if l == 0 { xq } else { &below[l - 1][..hidden] };
            let v = &mut self.v[..layer.cols];
            v[..layer.inputs].copy_from_slice(&input[..layer.inputs]);
            v[layer.inputs..layer.inputs + hidden].copy_from_slice(&own[0][..hidden]);
            v[layer.inputs + hidden..].fill(0);
            let acc = &mut self.acc[..layer.rows];
            self.kernel.matvec(layer.weights, v, acc);

            // Requantise every real row: pre = sat16(round(acc·M / 2^shift) + bias).
            let real = 4 * hidden;
            let scales = RowScales {
                multipliers: layer.multipliers,
                shifts: layer.shifts,
                biases: layer.biases,
            };
            self.kernel.requantise(acc, scales, &mut self.pre[..real]);
            self.kernel.cell_update(
                &self.pre[..real],
                &mut own[0][..hidden],
                &mut self.c[l][..hidden],
            );
        }
        self.output(&self.h[layers - 1][..hidden])
    }

    fn output(&self, h: &[i16]) -> [i32; MAX_OUTPUTS] {
        let m = &self.model;
        let mut raw = [0i32; MAX_OUTPUTS];
        for (o, r) in raw
            .iter_mut()
            .enumerate()
            .take(m.architecture.outputs as usize)
        {
            let row = &m.output_weights[2 * o * h.len()..2 * (o + 1) * h.len()];
            // Bounded like the gate rows: Σ|w| ≤ MAX_ROW_ABS_SUM.
            let acc: i32 = h
                .iter()
                .enumerate()
                .map(|(j, &x)| i16::from_le_bytes(le(row, j)) as i32 * x as i32)
                .sum();
            let mult = i32::from_le_bytes(le(m.output_multipliers, o));
            let bias = i32::from_le_bytes(le(m.output_biases, o));
            *r = saturate_i32(requantise(acc, mult, m.output_shifts[o], bias));
        }
        raw
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pushsense_shared::MotorChannel;

    #[test]
    fn inputs_follow_the_table_signal_order() {
        let channel = MotorChannel {
            dc_current_a: 3.5,
            dc_voltage_v: 47.0,
            speed_rpm: 420.0,
            motor_current_a: 9.0,
            flags: 0,
            ..MotorChannel::default()
        };
        let sample = MotorSample::single(1, 2, channel);
        let mut buf = [f32::NAN; MAX_INPUTS];
        let x = inputs_from_sample(&sample, &InputSignal::DEFAULT_INPUTS, &mut buf);
        assert_eq!(x, &[3.5, 47.0]);
        let order = [
            InputSignal::Speed,
            InputSignal::MotorCurrent,
            InputSignal::DcCurrent,
        ];
        assert_eq!(
            inputs_from_sample(&sample, &order, &mut buf),
            &[420.0, 9.0, 3.5]
        );
    }

    #[test]
    fn the_whole_estimator_state_fits_in_8_kib() {
        // h, c, the kernel vector, accumulators and pre-activations at full capacity, plus the
        // model view: the RAM budget on a microcontroller.
        let size = core::mem::size_of::<Estimator<'static>>();
        std::eprintln!("size_of::<Estimator>() = {size} bytes");
        assert!(size <= 8 * 1024, "{size} bytes");
    }
}
