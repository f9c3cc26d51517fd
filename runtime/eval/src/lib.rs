//! pushsense-eval: the one evaluation path — an estimator (the fixed-point LSTM, the
//! disturbance observer, the platform observer, any [`SampleEstimator`]) run sample by sample through the runtime's
//! own [`EstimatorSession`] policy, and scored with the one set of [`metrics`].
//!
//! Used by `pushsense-runtime eval` (a dataset), `trainer export/eval/report/compare` (its
//! corpora and held-out sets) and `pushsense score` / the demo (a live run collected from the
//! force and truth streams), so every tool prints the same numbers for the same estimates,
//! under the same keys.
//!
//! Offline, a run is fed as the runtime would see it live: sequence number = row index,
//! timestamps one sample period apart, so the session never drops, resets or flags a row.
//!
//! The normalised window MSE divides by the label's standard deviation: the LSTM table's
//! training statistic for the LSTM ([`evaluate_model`]), the data's own label standard
//! deviation otherwise ([`label_std`]; the observer and a live run have no training
//! statistics).
#![deny(missing_docs)]

pub mod metrics;
pub mod vector;

use std::collections::BTreeMap;
use std::fmt;

use pushsense_core::{
    Dob, Estimator, EstimatorSession, Kernel, Model, OutputLayout, PlatformObserver,
    SampleEstimator, robot_models,
};
use pushsense_shared::dataset::{Dataset, RobotDataset};
use pushsense_shared::weight_table::Mode;
use pushsense_shared::{ForceEstimate, MotorSample, Truth, estimate_flags};

use crate::metrics::{Estimates, Metrics, MetricsAccumulator, MetricsError, RunSeries};
use crate::vector::{VectorAccumulator, VectorSeries};

/// Why an evaluation failed.
#[derive(Debug, Clone, PartialEq)]
pub enum EvalError {
    /// The model has no output (nothing to score).
    NoOutput,
    /// The labels are all equal, so the normalised MSE is undefined.
    ConstantLabel,
    /// A run could not be scored (e.g. a non-finite estimate; the message names run and index).
    Metrics(MetricsError),
    /// The model and the dataset are of different kinds.
    WrongData {
        /// What the model is.
        model: &'static str,
        /// What the data is.
        data: &'static str,
    },
}

impl fmt::Display for EvalError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EvalError::NoOutput => write!(f, "the model has no output"),
            EvalError::ConstantLabel => write!(f, "the labels are all equal"),
            EvalError::Metrics(e) => write!(f, "{e}"),
            EvalError::WrongData { model, data } => {
                write!(f, "{model} cannot be scored on {data}")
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

/// Which estimates of a run are scored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scoring {
    /// Every estimate (a streaming model, the observer).
    PerSample,
    /// The estimates flagged `WINDOW_END` (a window-mode model): one per window.
    PerWindow,
}

impl Scoring {
    /// How a model of `mode` is scored.
    pub fn of(mode: Mode) -> Self {
        match mode {
            Mode::Streaming => Scoring::PerSample,
            Mode::Window { .. } => Scoring::PerWindow,
        }
    }

    /// The series the metrics take.
    pub fn estimates(self, values: &[f32]) -> Estimates<'_> {
        match self {
            Scoring::PerSample => Estimates::PerSample(values),
            Scoring::PerWindow => Estimates::PerWindow(values),
        }
    }
}

/// Feeds one run's samples through a fresh [`EstimatorSession`] around `estimator`
/// (sequence = index, timestamps `period_ns` apart, whatever the samples carried) and appends
/// the estimates `scoring` keeps to `out` (NaN numbers for an `INVALID_INPUT` sample).
pub fn run_estimates<E: SampleEstimator>(
    estimator: E,
    samples: impl IntoIterator<Item = MotorSample>,
    period_ns: u64,
    scoring: Scoring,
    out: &mut Vec<ForceEstimate>,
) {
    let mut session = EstimatorSession::new(estimator, u64::MAX, 0);
    for (k, mut sample) in samples.into_iter().enumerate() {
        let t = (k as u64 + 1) * period_ns;
        (sample.seq, sample.timestamp_ns) = (k as u64, t);
        // Strictly increasing sequence numbers and timestamps: never ignored as a replay.
        let Some(e) = session.on_sample(&sample, t) else {
            continue;
        };
        if scoring == Scoring::PerSample || e.flags & estimate_flags::WINDOW_END != 0 {
            out.push(e);
        }
    }
}

/// How many of `estimates` are flagged `OUT_OF_RANGE`.
fn out_of_range<'a>(estimates: impl IntoIterator<Item = &'a ForceEstimate>) -> usize {
    estimates
        .into_iter()
        .filter(|e| e.flags & estimate_flags::OUT_OF_RANGE != 0)
        .count()
}

/// The estimates of every run of an evaluation, and their metrics.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// Per run, in order: the scored estimates (N).
    pub estimates: Vec<Vec<f32>>,
    /// The metrics over every run.
    pub metrics: Metrics,
}

/// Runs a fresh estimator from `make` over every run of `dataset` (see [`run_estimates`]) and
/// scores it against the dataset's force and label; `label_std` normalises the MSE.
pub fn evaluate_dataset<E: SampleEstimator>(
    dataset: &Dataset,
    label_std: f64,
    scoring: Scoring,
    mut make: impl FnMut() -> E,
) -> Result<Evaluation, EvalError> {
    let mut acc = MetricsAccumulator::new(dataset.manifest.sample_rate_hz, Some(label_std))?;
    let samples = dataset.samples_per_run();
    let (mut force, mut label) = (Vec::with_capacity(samples), Vec::with_capacity(samples));
    let mut all = Vec::with_capacity(dataset.runs());
    let mut answers = Vec::with_capacity(samples);
    for run in 0..dataset.runs() {
        answers.clear();
        run_estimates(
            make(),
            (0..samples).map(|k| MotorSample::single(0, 0, dataset.motor_channel(run, k))),
            dataset.period_ns(),
            scoring,
            &mut answers,
        );
        acc.add_out_of_range(out_of_range(&answers), answers.len());
        let estimates: Vec<f32> = answers.iter().map(|e| e.force_n).collect();
        force.clear();
        label.clear();
        for k in 0..samples {
            let t = dataset.truth(run, k);
            force.push(t.external_force_n);
            label.push(t.label_n);
        }
        acc.add_run(&RunSeries {
            force: &force,
            label: &label,
            estimates: scoring.estimates(&estimates),
        })?;
        all.push(estimates);
    }
    Ok(Evaluation {
        estimates: all,
        metrics: acc.finish(),
    })
}

/// Runs a fresh estimator from `make` (given the run's robot mass, kg) over every run of the robot
/// dataset `dataset` (its rows as [`MotorSample`]s, see [`run_estimates`]) and scores the
/// push vectors against the platform truth ([`vector`]); `label_std` normalises the
/// magnitude's MSE (`None`: not reported). The scored estimates are the magnitudes.
pub fn evaluate_robot_dataset<E: SampleEstimator>(
    dataset: &RobotDataset,
    label_std: Option<f64>,
    mut make: impl FnMut(f32) -> E,
) -> Result<Evaluation, EvalError> {
    let m = &dataset.manifest;
    let mut acc = VectorAccumulator::new(m.sample_rate_hz, label_std)?;
    let (runs, samples) = (m.runs, m.samples_per_run);
    let period_ns = (1e9 / m.sample_rate_hz).round() as u64;
    let mut all = Vec::with_capacity(runs);
    let mut answers = Vec::with_capacity(samples);
    for run in 0..runs {
        answers.clear();
        run_estimates(
            make(dataset.mass_kg(run) as f32),
            (0..samples).map(|k| dataset.sample(run, k)),
            period_ns,
            Scoring::PerSample,
            &mut answers,
        );
        acc.add_out_of_range(out_of_range(&answers), answers.len());
        let truth = |channel: usize| -> Vec<f32> {
            (0..samples)
                .map(|k| dataset.truth.get(run, k, channel))
                .collect()
        };
        let pick = |f: fn(&ForceEstimate) -> f32| -> Vec<f32> { answers.iter().map(f).collect() };
        acc.add_run(&VectorSeries {
            force_x: &truth(0),
            force_y: &truth(1),
            estimate_x: &pick(|e| e.force_x_n),
            estimate_y: &pick(|e| e.force_y_n),
        })?;
        all.push(pick(|e| e.force_n));
    }
    Ok(Evaluation {
        estimates: all,
        metrics: acc.finish(),
    })
}

/// The fixed-point LSTM `model` on every run of `dataset` (state reset at each run's start),
/// with the fastest kernel of this CPU; the MSE is normalised by the model's label std.
pub fn evaluate_model(model: Model<'_>, dataset: &Dataset) -> Result<Evaluation, EvalError> {
    if !matches!(model.output_layout(), OutputLayout::Along { .. }) {
        return Err(EvalError::WrongData {
            model: "a robot (push-vector) model",
            data: "a single-motor dataset",
        });
    }
    let label_std = model.output_std(0).ok_or(EvalError::NoOutput)? as f64;
    let kernel = Kernel::detect();
    evaluate_dataset(
        dataset,
        label_std,
        Scoring::of(model.architecture().mode),
        || Estimator::new(model, kernel),
    )
}

/// The fixed-point robot `model` on every run of the robot dataset `dataset`, configured with
/// `robot_mass_kg` or else each run's own robot mass (what a user sets for their robot); the
/// magnitude's MSE is normalised by the data's own magnitude std (none for push-free data).
pub fn evaluate_robot_model(
    model: Model<'_>,
    dataset: &RobotDataset,
    robot_mass_kg: Option<f32>,
) -> Result<Evaluation, EvalError> {
    let lstm = RobotLstm::new(model, robot_mass_kg)?;
    evaluate_robot_dataset(dataset, robot_magnitude_std(dataset).ok(), |mass| {
        lstm.on(mass)
    })
}

/// The runtime's choice among the robot models on `dataset` (its embedded default, in
/// [`ROBOT_MODELS`](pushsense_core::ROBOT_MODELS)' order): each run answered as
/// [`robot_models`] chooses by its first sample; each configured as [`evaluate_robot_model`]
/// configures its model.
pub fn evaluate_robot_models(
    models: [Model<'_>; 5],
    dataset: &RobotDataset,
    robot_mass_kg: Option<f32>,
) -> Result<Evaluation, EvalError> {
    let [a, b, c, d, e] = models.map(|m| RobotLstm::new(m, robot_mass_kg));
    let lstms = [a?, b?, c?, d?, e?];
    evaluate_robot_dataset(dataset, robot_magnitude_std(dataset).ok(), |mass| {
        robot_models(lstms.each_ref().map(|l| l.on(mass)))
    })
}

/// A robot model with the mass it is run with: the configured one, else each run's own.
struct RobotLstm<'a> {
    model: Model<'a>,
    kernel: Kernel,
    robot_mass_kg: Option<f32>,
}

impl<'a> RobotLstm<'a> {
    /// Refuses a single-motor model.
    fn new(model: Model<'a>, robot_mass_kg: Option<f32>) -> Result<Self, EvalError> {
        if matches!(model.output_layout(), OutputLayout::Along { .. }) {
            return Err(EvalError::WrongData {
                model: "a single-motor model",
                data: "a robot dataset",
            });
        }
        Ok(Self {
            model,
            kernel: Kernel::detect(),
            robot_mass_kg,
        })
    }

    /// A fresh estimator for a run of a robot of `run_mass_kg`.
    fn on(&self, run_mass_kg: f32) -> Estimator<'a> {
        Estimator::new(self.model, self.kernel)
            .with_robot_mass(self.robot_mass_kg.unwrap_or(run_mass_kg))
    }
}

/// The platform observer (a fresh copy per run, configured with `robot_mass_kg` or each run's
/// mass) on every run of the robot dataset `dataset`; the magnitude's MSE is normalised by the
/// data's own magnitude std.
pub fn evaluate_platform(
    observer: &PlatformObserver,
    dataset: &RobotDataset,
    robot_mass_kg: Option<f32>,
) -> Result<Evaluation, EvalError> {
    evaluate_robot_dataset(dataset, robot_magnitude_std(dataset).ok(), |mass| {
        let mut fresh = observer.clone();
        fresh.reset();
        fresh.with_robot_mass(robot_mass_kg.unwrap_or(mass))
    })
}

/// Standard deviation of the true push magnitude over a robot dataset.
pub fn robot_magnitude_std(dataset: &RobotDataset) -> Result<f64, EvalError> {
    let m = &dataset.manifest;
    label_std(
        (0..m.runs)
            .flat_map(|run| (0..m.samples_per_run).map(move |k| (run, k)))
            .map(|(run, k)| {
                pushsense_shared::hypot(dataset.truth.get(run, k, 0), dataset.truth.get(run, k, 1))
            }),
    )
}

/// The observer `dob` (a fresh copy per run) on every run of `dataset`; the MSE is
/// normalised by the dataset's own label std.
pub fn evaluate_dob(dob: &Dob, dataset: &Dataset) -> Result<Evaluation, EvalError> {
    let labels = (0..dataset.runs())
        .flat_map(|run| (0..dataset.samples_per_run()).map(move |k| (run, k)))
        .map(|(run, k)| dataset.truth(run, k).label_n);
    evaluate_dataset(dataset, label_std(labels)?, Scoring::PerSample, || {
        let mut fresh = dob.clone();
        fresh.reset();
        fresh
    })
}

/// Standard deviation of `labels` (f64); [`EvalError::ConstantLabel`] when it is 0 (or there
/// are none).
pub fn label_std(labels: impl IntoIterator<Item = f32>) -> Result<f64, EvalError> {
    let (mut n, mut sum, mut sq) = (0f64, 0f64, 0f64);
    for y in labels {
        let y = y as f64;
        n += 1.0;
        sum += y;
        sq += y * y;
    }
    let var = (sq / n.max(1.0) - (sum / n.max(1.0)).powi(2)).max(0.0);
    if var.sqrt() > 0.0 {
        Ok(var.sqrt())
    } else {
        Err(EvalError::ConstantLabel)
    }
}

/// What a consumer of a live run's force and truth streams can say about it (the demo and
/// `pushsense score`).
#[derive(Debug, Clone, PartialEq)]
pub struct LiveScore {
    /// Samples published, from the first truth's sequence number to the last.
    pub sent: u64,
    /// Distinct samples of that span answered with an estimate.
    pub answered: u64,
    /// How the estimates were scored: per window when the runtime flagged `WINDOW_END`.
    pub scoring: Scoring,
    /// The metrics, when every sample from the first truth to the last has its truth and its
    /// estimate (a run with losses is not scored); the MSE is normalised by the run's own
    /// label std (none when the label is constant: a run without a push).
    pub metrics: Option<Metrics>,
    /// Per push of the run (when scored).
    pub pushes: Vec<metrics::PushScore>,
}

/// Scores a live run from the truths (by sequence number) and the non-`STALE` estimates it
/// received, at `sample_rate_hz`. A window-mode runtime (any estimate flagged `WINDOW_END`)
/// is scored on its window ends.
pub fn score_live(
    truths: &BTreeMap<u64, Truth>,
    estimates: &[ForceEstimate],
    sample_rate_hz: f64,
) -> Result<LiveScore, EvalError> {
    let (first, last) = match (truths.keys().next(), truths.keys().next_back()) {
        (Some(&f), Some(&l)) => (f, l),
        _ => (0, 0),
    };
    let sent = if truths.is_empty() {
        0
    } else {
        last - first + 1
    };
    let mut answers: Vec<&ForceEstimate> = estimates
        .iter()
        .filter(|e| e.flags & estimate_flags::STALE == 0)
        .filter(|e| (first..=last).contains(&e.sample_seq))
        .collect();
    answers.sort_by_key(|e| e.sample_seq);
    answers.dedup_by_key(|e| e.sample_seq);
    let answered = answers.len() as u64;
    let scoring = if answers
        .iter()
        .any(|e| e.flags & estimate_flags::WINDOW_END != 0)
    {
        Scoring::PerWindow
    } else {
        Scoring::PerSample
    };
    let complete = sent > 0 && answered == sent && truths.len() as u64 == sent;
    if !complete {
        return Ok(LiveScore {
            sent,
            answered,
            scoring,
            metrics: None,
            pushes: Vec::new(),
        });
    }
    let force: Vec<f32> = truths.values().map(|t| t.external_force_n).collect();
    let label: Vec<f32> = truths.values().map(|t| t.label_n).collect();
    let est: Vec<f32> = answers
        .iter()
        .filter(|e| scoring == Scoring::PerSample || e.flags & estimate_flags::WINDOW_END != 0)
        .map(|e| e.force_n)
        .collect();
    let series = RunSeries {
        force: &force,
        label: &label,
        estimates: scoring.estimates(&est),
    };
    let mut acc = MetricsAccumulator::new(sample_rate_hz, label_std(label.iter().copied()).ok())?;
    acc.add_run(&series)?;
    acc.add_out_of_range(out_of_range(answers.iter().copied()), answers.len());
    Ok(LiveScore {
        sent,
        answered,
        scoring,
        metrics: Some(acc.finish()),
        pushes: metrics::push_scores(&series, sample_rate_hz)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 1 kHz run of `n` samples with one push of `peak` N on [300, 500), and its estimates:
    /// `offset` N off everywhere, flagged like a runtime in `scoring` mode.
    fn run(
        n: u64,
        peak: f32,
        offset: f32,
        scoring: Scoring,
    ) -> (BTreeMap<u64, Truth>, Vec<ForceEstimate>) {
        let force = |k: u64| if (300..500).contains(&k) { peak } else { 0.0 };
        let truths = (0..n).map(|k| (k, Truth::force(force(k)))).collect();
        let estimates = (0..n)
            .map(|k| ForceEstimate {
                sample_seq: k,
                force_n: force(k) + offset,
                flags: match scoring {
                    Scoring::PerWindow if k % 100 == 99 => estimate_flags::WINDOW_END,
                    _ => 0,
                },
                ..ForceEstimate::default()
            })
            .collect();
        (truths, estimates)
    }

    #[test]
    fn a_live_run_is_normalised_by_its_own_label_std() {
        let (truths, estimates) = run(1000, 100.0, 3.0, Scoring::PerSample);
        let s = score_live(&truths, &estimates, 1000.0).unwrap();
        let m = s.metrics.unwrap();
        // Label: 100 N for 20 % of the samples: std = 100·√(0.2·0.8) = 40 N.
        let nmse = m.normalised_window_mse.unwrap();
        assert!((nmse - 9.0 / 1600.0).abs() < 1e-9, "{nmse}");
        assert_eq!(
            (s.sent, s.answered, s.scoring),
            (1000, 1000, Scoring::PerSample)
        );
        assert_eq!(s.pushes.len(), 1);
        assert!(s.pushes[0].within_r1 && (s.pushes[0].worst_window_error_n - 3.0).abs() < 1e-6);
        // No push: nothing to normalise by, still scored.
        let (truths, estimates) = run(1000, 0.0, 3.0, Scoring::PerSample);
        let m = score_live(&truths, &estimates, 1000.0)
            .unwrap()
            .metrics
            .unwrap();
        assert_eq!(m.normalised_window_mse, None);
        assert_eq!(m.false_alarms, 0);
    }

    #[test]
    fn a_window_mode_runtime_is_scored_on_its_window_ends() {
        let (truths, mut estimates) = run(1000, 100.0, 0.0, Scoring::PerWindow);
        // Mid-window estimates of a window-mode model are partial: wildly off, not scored.
        for e in estimates.iter_mut().filter(|e| e.flags == 0) {
            e.force_n = 500.0;
        }
        let s = score_live(&truths, &estimates, 1000.0).unwrap();
        assert_eq!(s.scoring, Scoring::PerWindow);
        let m = s.metrics.unwrap();
        assert_eq!((m.windows, m.sample_rmse_n), (10, None));
        assert_eq!(m.window_max_abs_error_n, 0.0);
    }

    #[test]
    fn a_run_with_losses_is_counted_but_not_scored() {
        let (truths, mut estimates) = run(1000, 100.0, 0.0, Scoring::PerSample);
        estimates.remove(400);
        estimates.push(ForceEstimate {
            sample_seq: 10,
            flags: estimate_flags::STALE,
            ..ForceEstimate::default()
        });
        let s = score_live(&truths, &estimates, 1000.0).unwrap();
        assert_eq!((s.sent, s.answered), (1000, 999));
        assert!(s.metrics.is_none() && s.pushes.is_empty());
    }
}
