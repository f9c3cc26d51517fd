//! Scoring a model on runs: the float model (the trainer's batched forward pass, the same
//! equations as the runtime's f32 reference) and the fixed-point table (the runtime's
//! estimator through the runtime's session policy, [`pushsense_eval::run_estimates`]), both
//! with the shared metrics ([`pushsense_eval::metrics`]).

use std::fmt;
use std::time::Instant;

use pushsense_core::{Estimator, Kernel, Model, ModelError};
use pushsense_eval::metrics::{Metrics, MetricsAccumulator, MetricsError, RunSeries, WINDOW_LEN};
use pushsense_eval::{Scoring, run_estimates};
use pushsense_shared::weight_table::Mode;

use crate::data::{Corpus, RunRef, windows};
use crate::engine::{map_parts, predict_streaming, predict_windows};
use crate::model::TrainedModel;

/// Why an evaluation failed.
#[derive(Debug, Clone, PartialEq)]
pub enum EvalError {
    /// The weight table was refused by the runtime.
    Table(ModelError),
    /// A run could not be scored (e.g. a NaN estimate).
    Metrics(MetricsError),
    /// The data's inputs are not the model's.
    Inputs {
        /// What the model needs.
        model: String,
        /// What the data was loaded with.
        data: String,
    },
}

impl fmt::Display for EvalError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EvalError::Table(e) => write!(f, "weight table refused: {e}"),
            EvalError::Metrics(e) => write!(f, "{e}"),
            EvalError::Inputs { model, data } => {
                write!(
                    f,
                    "the model reads {model}, the data was loaded with {data}"
                )
            }
        }
    }
}

impl core::error::Error for EvalError {}

impl From<MetricsError> for EvalError {
    fn from(e: MetricsError) -> Self {
        EvalError::Metrics(e)
    }
}

/// Estimates in newtons, per run: one per sample (streaming) or per window (window mode).
pub type RunEstimates = Vec<Vec<f32>>;

fn score(
    corpus: &Corpus,
    runs: &[RunRef],
    estimates: &RunEstimates,
    scoring: Scoring,
    label_std: f64,
) -> Result<Metrics, MetricsError> {
    let mut acc = MetricsAccumulator::new(corpus.sample_rate_hz, Some(label_std))?;
    for (&r, est) in runs.iter().zip(estimates) {
        acc.add_run(&RunSeries {
            force: corpus.force(r),
            label: corpus.label(r),
            estimates: scoring.estimates(est),
        })?;
    }
    Ok(acc.finish())
}

fn check_inputs(model: &TrainedModel, corpus: &Corpus) -> Result<(), EvalError> {
    let signals = model.config.signals();
    if signals != corpus.signals {
        return Err(EvalError::Inputs {
            model: format!("{signals:?}"),
            data: format!("{:?}", corpus.signals),
        });
    }
    Ok(())
}

/// The float model's estimates and metrics on `runs`.
pub fn float_estimates(
    model: &TrainedModel,
    corpus: &Corpus,
    runs: &[RunRef],
    threads: usize,
) -> Result<(RunEstimates, Metrics), EvalError> {
    check_inputs(model, corpus)?;
    let norm = &model.normalisation;
    let inputs: Vec<Vec<f32>> = runs
        .iter()
        .map(|&r| norm.inputs(corpus.inputs(r)))
        .collect();
    let n = corpus.signals.len();
    let streaming = model.mode() == Mode::Streaming;
    let z: RunEstimates = if streaming {
        let seqs: Vec<&[f32]> = inputs.iter().map(|x| x.as_slice()).collect();
        predict_streaming(&model.shape, &model.params, &seqs, corpus.samples, threads)
    } else {
        let ws = windows(runs.len(), corpus.samples, WINDOW_LEN, WINDOW_LEN);
        let per_run = corpus.samples / WINDOW_LEN;
        let slices: Vec<&[f32]> = ws
            .iter()
            .map(|&(r, s)| &inputs[r][s * n..(s + WINDOW_LEN) * n])
            .collect();
        let flat = predict_windows(&model.shape, &model.params, &slices, WINDOW_LEN, threads);
        flat.chunks(per_run.max(1)).map(|c| c.to_vec()).collect()
    };
    let est: RunEstimates = z
        .into_iter()
        .map(|v| v.into_iter().map(|e| norm.newtons(e)).collect())
        .collect();
    let m = score(
        corpus,
        runs,
        &est,
        Scoring::of(model.mode()),
        norm.label_std as f64,
    )?;
    Ok((est, m))
}

/// The fixed-point estimates and metrics of a weight table on `runs`, and the mean wall time
/// of one estimator step in µs (all workers' steps over their busy time). `label_std` is the
/// label's training standard deviation (for the normalised MSE).
pub fn fixed_estimates(
    table: &[u8],
    label_std: f64,
    corpus: &Corpus,
    runs: &[RunRef],
    threads: usize,
) -> Result<(RunEstimates, Metrics, f64), EvalError> {
    let model = Model::from_bytes(table).map_err(EvalError::Table)?;
    if model.input_signals() != corpus.signals.as_slice() {
        return Err(EvalError::Inputs {
            model: format!("{:?}", model.input_signals()),
            data: format!("{:?}", corpus.signals),
        });
    }
    let scoring = Scoring::of(model.architecture().mode);
    let kernel = Kernel::detect();
    let period_ns = (1e9 / corpus.sample_rate_hz).round() as u64;
    let results: Vec<(RunEstimates, f64, usize)> = map_parts(runs, threads, |part| {
        let mut out = Vec::with_capacity(part.len());
        let start = Instant::now();
        for &r in part {
            let mut y = Vec::with_capacity(corpus.samples);
            let estimator = Estimator::new(model, kernel);
            run_estimates(estimator, corpus.channels(r), period_ns, scoring, &mut y);
            out.push(y);
        }
        (
            out,
            start.elapsed().as_secs_f64(),
            part.len() * corpus.samples,
        )
    });
    let steps: usize = results.iter().map(|r| r.2).sum();
    let busy: f64 = results.iter().map(|r| r.1).sum();
    let est: RunEstimates = results.into_iter().flat_map(|r| r.0).collect();
    let m = score(corpus, runs, &est, scoring, label_std)?;
    Ok((est, m, busy / steps.max(1) as f64 * 1e6))
}
