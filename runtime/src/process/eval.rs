//! `pushsense-runtime eval`: runs an estimator — the fixed-point LSTM or the disturbance
//! observer — offline over a drive-sim dataset, sample by sample through the same
//! [`EstimatorSession`] the live loop uses (one `MotorSample` per dataset row, sequence = row
//! index), and scores it with [`pushsense_shared::metrics`] — the definitions the trainer
//! reports, so both print the same numbers for the same table.
//!
//! The normalised window MSE divides by the label's standard deviation: the LSTM table's
//! training statistic for the LSTM, the dataset's own label standard deviation for the
//! observer (it has no training statistics).

use std::fmt;

use drive_sim::{Dataset, DatasetError};
use pushsense_shared::metrics::{Estimates, Metrics, MetricsAccumulator, MetricsError, RunSeries};
use pushsense_shared::weight_table::Mode;
use pushsense_shared::{MotorChannel, MotorSample, estimate_flags};

use crate::{Dob, Estimator, EstimatorSession, Kernel, Model, SampleEstimator};

/// Why an evaluation failed.
#[derive(Debug)]
pub enum EvalError {
    /// The dataset could not be opened (the message names the file).
    Dataset(DatasetError),
    /// The dataset lacks a channel the evaluation needs.
    MissingChannel {
        /// The channel's name.
        name: &'static str,
    },
    /// The model's output standard deviation (for the normalised MSE) is missing.
    NoOutput,
    /// The dataset's labels are constant, so the normalised MSE is undefined.
    ConstantLabel,
    /// A run could not be scored (e.g. a non-finite estimate; the message names run and index).
    Metrics(MetricsError),
}

impl fmt::Display for EvalError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EvalError::Dataset(e) => write!(f, "{e}"),
            EvalError::MissingChannel { name } => {
                write!(f, "the dataset has no channel '{name}'")
            }
            EvalError::NoOutput => write!(f, "the model has no output"),
            EvalError::ConstantLabel => write!(f, "the dataset's labels are all equal"),
            EvalError::Metrics(e) => write!(f, "{e}"),
        }
    }
}

impl core::error::Error for EvalError {}

impl From<MetricsError> for EvalError {
    fn from(e: MetricsError) -> Self {
        EvalError::Metrics(e)
    }
}

/// Opens `dir` and evaluates `model` on every run of it.
pub fn evaluate_dir(model: Model<'_>, dir: &std::path::Path) -> Result<Metrics, EvalError> {
    let dataset = Dataset::open(dir).map_err(EvalError::Dataset)?;
    evaluate(model, &dataset)
}

/// Evaluates `model` on every run of `dataset` (state reset at each run's start).
pub fn evaluate(model: Model<'_>, dataset: &Dataset) -> Result<Metrics, EvalError> {
    let label_std = model.output_std(0).ok_or(EvalError::NoOutput)? as f64;
    let streaming = model.architecture().mode == Mode::Streaming;
    evaluate_with(dataset, label_std, streaming, || {
        Estimator::new(model, Kernel::detect())
    })
}

/// Opens `dir` and evaluates the observer `dob` on every run of it.
pub fn evaluate_dob_dir(dob: &Dob, dir: &std::path::Path) -> Result<Metrics, EvalError> {
    let dataset = Dataset::open(dir).map_err(EvalError::Dataset)?;
    evaluate_dob(dob, &dataset)
}

/// Evaluates the observer `dob` (a fresh copy per run) on every run of `dataset`.
pub fn evaluate_dob(dob: &Dob, dataset: &Dataset) -> Result<Metrics, EvalError> {
    let label_std = label_std(dataset)?;
    evaluate_with(dataset, label_std, true, || {
        let mut fresh = dob.clone();
        fresh.reset();
        fresh
    })
}

/// Standard deviation of the dataset's `label_n` over every sample (f64).
pub fn label_std(dataset: &Dataset) -> Result<f64, EvalError> {
    let ch = dataset
        .truth_channel("label_n")
        .ok_or(EvalError::MissingChannel { name: "label_n" })?;
    let (runs, samples) = (dataset.manifest.runs, dataset.manifest.samples_per_run);
    let (mut n, mut sum, mut sq) = (0f64, 0f64, 0f64);
    for run in 0..runs {
        for k in 0..samples {
            let y = dataset.truth.get(run, k, ch) as f64;
            n += 1.0;
            sum += y;
            sq += y * y;
        }
    }
    let var = (sq / n.max(1.0) - (sum / n.max(1.0)).powi(2)).max(0.0);
    if var.sqrt() > 0.0 {
        Ok(var.sqrt())
    } else {
        Err(EvalError::ConstantLabel)
    }
}

/// Evaluates a fresh estimator from `make` on every run of `dataset` through an
/// [`EstimatorSession`]; `streaming`: one estimate per sample, else one per `WINDOW_END`.
pub fn evaluate_with<E: SampleEstimator>(
    dataset: &Dataset,
    label_std: f64,
    streaming: bool,
    mut make: impl FnMut() -> E,
) -> Result<Metrics, EvalError> {
    let truth = |name: &'static str| {
        dataset
            .truth_channel(name)
            .ok_or(EvalError::MissingChannel { name })
    };
    let columns = ChannelColumns::of(dataset)?;
    let force_ch = truth("external_force_n")?;
    let label_ch = truth("label_n")?;
    let rate = dataset.manifest.sample_rate_hz;
    let period_ns = (1e9 / rate).round() as u64;
    let (runs, samples) = (dataset.manifest.runs, dataset.manifest.samples_per_run);

    let mut acc = MetricsAccumulator::new(rate, label_std)?;
    let mut force = Vec::with_capacity(samples);
    let mut label = Vec::with_capacity(samples);
    let mut estimates = Vec::with_capacity(samples);
    for run in 0..runs {
        // A fresh session per run: the runs are independent recordings.
        let mut session = EstimatorSession::new(make(), u64::MAX, 0);
        force.clear();
        label.clear();
        estimates.clear();
        for k in 0..samples {
            let channel = columns.channel(dataset, run, k);
            let t = (k as u64 + 1) * period_ns;
            let sample = MotorSample::single(k as u64, t, channel);
            // Strictly increasing seq and timestamp: never ignored.
            let e = session.on_sample(&sample, t).expect("a fresh sample");
            if streaming || e.flags & estimate_flags::WINDOW_END != 0 {
                estimates.push(e.force_n);
            }
            force.push(dataset.truth.get(run, k, force_ch));
            label.push(dataset.truth.get(run, k, label_ch));
        }
        acc.add_run(&RunSeries {
            force: &force,
            label: &label,
            estimates: if streaming {
                Estimates::PerSample(&estimates)
            } else {
                Estimates::PerWindow(&estimates)
            },
        })?;
    }
    Ok(acc.finish())
}

/// The dataset columns of the four [`MotorChannel`] signals, looked up once.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChannelColumns {
    dc_current_a: usize,
    dc_voltage_v: usize,
    speed_rpm: usize,
    motor_current_a: usize,
}

impl ChannelColumns {
    /// Looks the four input channels up in `dataset` (an error names a missing one).
    pub fn of(dataset: &Dataset) -> Result<Self, EvalError> {
        let input = |name: &'static str| {
            dataset
                .input_channel(name)
                .ok_or(EvalError::MissingChannel { name })
        };
        Ok(Self {
            dc_current_a: input("dc_current_a")?,
            dc_voltage_v: input("dc_voltage_v")?,
            speed_rpm: input("speed_rpm")?,
            motor_current_a: input("motor_current_a")?,
        })
    }

    /// The drive channel of row `k` of run `run` (no flags: a dataset row is never stale).
    pub fn channel(&self, dataset: &Dataset, run: usize, k: usize) -> MotorChannel {
        let x = |c| dataset.inputs.get(run, k, c);
        MotorChannel {
            dc_current_a: x(self.dc_current_a),
            dc_voltage_v: x(self.dc_voltage_v),
            speed_rpm: x(self.speed_rpm),
            motor_current_a: x(self.motor_current_a),
            flags: 0,
        }
    }
}

/// The `--json` object of `eval` (keys fixed by the issue).
pub fn metrics_json(m: &Metrics) -> serde_json::Value {
    serde_json::json!({
        "rmse_n": m.sample_rmse_n,
        "window_rmse_n": m.window_rmse_n,
        "window_max_abs_err_n": m.window_max_abs_error_n,
        "r1_pass_rate": m.windows_within_20n,
        "nmse": m.normalised_window_mse,
        "false_alarm_rate": m.false_alarm_rate,
        "detect_latency_ms_p50": m.latency_p50_ms,
        "runs": m.runs,
        "samples": m.samples,
    })
}
