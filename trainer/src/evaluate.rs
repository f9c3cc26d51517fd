//! Scoring a model on runs: the float model (the trainer's batched forward pass, the same
//! equations as the runtime's f32 reference) and the fixed-point table (the runtime's
//! estimator, [`fixed_estimates`]), both with the shared metrics ([`pushsense_eval::metrics`],
//! [`pushsense_eval::vector`] for a push-vector model).

use std::fmt;
use std::time::Instant;

use pushsense_core::{Estimator, Kernel, Model, ModelError};
use pushsense_eval::Scoring;
use pushsense_eval::metrics::{Metrics, MetricsAccumulator, MetricsError, RunSeries, WINDOW_LEN};
use pushsense_eval::vector::{VectorAccumulator, VectorSeries};
use pushsense_shared::estimate_flags;
use pushsense_shared::weight_table::{Mode, OutputKind};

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

/// Estimates in physical units per run, `[samples][outputs]` (streaming) or
/// `[windows][outputs]` (window mode).
pub type RunEstimates = Vec<Vec<f32>>;

/// Scores `estimates` of `runs`: the scalar metrics for a force model, the vector ones
/// ([`pushsense_eval::vector`]) for a push-vector model; `out_of_range` is the count of
/// `OUT_OF_RANGE` estimates when flags exist (fixed point).
fn score(
    corpus: &Corpus,
    runs: &[RunRef],
    estimates: &RunEstimates,
    scoring: Scoring,
    label_std: f64,
    out_of_range: Option<usize>,
) -> Result<Metrics, MetricsError> {
    let o = corpus.outputs.len();
    let scored: usize = estimates.iter().map(|e| e.len() / o).sum();
    if corpus.is_vector() {
        let at = |kind| corpus.outputs.iter().position(|&k| k == kind).unwrap_or(0);
        let (ix, iy) = (at(OutputKind::ForceX), at(OutputKind::ForceY));
        let column =
            |v: &[f32], i: usize| -> Vec<f32> { v.iter().skip(i).step_by(o).copied().collect() };
        let mut acc = VectorAccumulator::new(corpus.sample_rate_hz, Some(label_std))?;
        if let Some(n) = out_of_range {
            acc.add_out_of_range(n, scored);
        }
        for (&r, est) in runs.iter().zip(estimates) {
            let truth = corpus.force(r);
            acc.add_run(&VectorSeries {
                force_x: &column(truth, ix),
                force_y: &column(truth, iy),
                estimate_x: &column(est, ix),
                estimate_y: &column(est, iy),
            })?;
        }
        return Ok(acc.finish());
    }
    let mut acc = MetricsAccumulator::new(corpus.sample_rate_hz, Some(label_std))?;
    if let Some(n) = out_of_range {
        acc.add_out_of_range(n, scored);
    }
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
    if signals != corpus.signals || model.config.output_kinds() != corpus.outputs {
        return Err(EvalError::Inputs {
            model: format!("{signals:?} → {:?}", model.config.output_kinds()),
            data: format!("{:?} → {:?}", corpus.signals, corpus.outputs),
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
        let per_run = corpus.samples / WINDOW_LEN * corpus.outputs.len();
        let slices: Vec<&[f32]> = ws
            .iter()
            .map(|&(r, s)| &inputs[r][s * n..(s + WINDOW_LEN) * n])
            .collect();
        let flat = predict_windows(&model.shape, &model.params, &slices, WINDOW_LEN, threads);
        flat.chunks(per_run.max(1)).map(|c| c.to_vec()).collect()
    };
    let est: RunEstimates = z.iter().map(|v| norm.physical(v)).collect();
    let m = score(
        corpus,
        runs,
        &est,
        Scoring::of(model.mode()),
        norm.scoring_std(),
        None,
    )?;
    Ok((est, m))
}

/// The fixed-point estimates and metrics of a weight table on `runs`, and the mean wall time
/// of one estimator step in µs (all workers' steps over their busy time). `label_std` is the
/// label's training standard deviation (for the normalised MSE).
///
/// The corpus holds the model's input vectors, not the samples, so they go to
/// [`Estimator::push`] directly: the runtime's session adds nothing to the numbers or the
/// `OUT_OF_RANGE` flags of an offline run (sequence = index, never a gap;
/// `pushsense-runtime eval` takes the session path from the samples).
pub fn fixed_estimates(
    table: &[u8],
    label_std: f64,
    corpus: &Corpus,
    runs: &[RunRef],
    threads: usize,
) -> Result<(RunEstimates, Metrics, f64), EvalError> {
    let model = Model::from_bytes(table).map_err(EvalError::Table)?;
    let kinds: Vec<OutputKind> = model.output_kinds().collect();
    if model.input_signals() != corpus.signals.as_slice() || kinds != corpus.outputs {
        return Err(EvalError::Inputs {
            model: format!("{:?} → {kinds:?}", model.input_signals()),
            data: format!("{:?} → {:?}", corpus.signals, corpus.outputs),
        });
    }
    let scoring = Scoring::of(model.architecture().mode);
    let kernel = Kernel::detect();
    let (n, o) = (corpus.signals.len(), corpus.outputs.len());
    let results: Vec<(RunEstimates, usize, f64, usize)> = map_parts(runs, threads, |part| {
        let mut out = Vec::with_capacity(part.len());
        let mut flagged = 0;
        let start = Instant::now();
        for &r in part {
            let mut y = Vec::with_capacity(corpus.samples * o);
            let mut estimator = Estimator::new(model, kernel);
            let drives = corpus.sources[r.source].drives;
            for x in corpus.inputs(r).chunks_exact(n) {
                let e = estimator.push_from(x, drives);
                if scoring == Scoring::PerSample || e.flags & estimate_flags::WINDOW_END != 0 {
                    y.extend_from_slice(&e.outputs[..o]);
                    flagged += usize::from(e.flags & estimate_flags::OUT_OF_RANGE != 0);
                }
            }
            out.push(y);
        }
        (
            out,
            flagged,
            start.elapsed().as_secs_f64(),
            part.len() * corpus.samples,
        )
    });
    let steps: usize = results.iter().map(|r| r.3).sum();
    let busy: f64 = results.iter().map(|r| r.2).sum();
    let flagged: usize = results.iter().map(|r| r.1).sum();
    let est: RunEstimates = results.into_iter().flat_map(|r| r.0).collect();
    let m = score(corpus, runs, &est, scoring, label_std, Some(flagged))?;
    Ok((est, m, busy / steps.max(1) as f64 * 1e6))
}
