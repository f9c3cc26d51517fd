//! Accuracy metrics of a force estimator: the one definition every tool reports (the trainer,
//! `pushsense-runtime eval`, `trainer compare`, the demo and `pushsense score`), serialised
//! with the same keys everywhere (see [`Metrics`]).
//!
//! A run is scored from three series of one value per sample (see [`RunSeries`]):
//! * `force`: the true external force (N). It decides where pushes are, for the false-alarm
//!   guard and the detection latency.
//! * `label`: what the estimate is scored against (N): the training label, which for some
//!   scenario families adds the noise torque to the force.
//! * the estimate: one per sample (streaming mode) or one per window (window mode).
//!
//! Definitions, with `W` = [`WINDOW_LEN`] samples:
//! * **sample RMSE**: √mean((estimate − label)²) over every sample (streaming mode only).
//! * **windows**: non-overlapping, `W` samples each, from the first sample of a run; a partial
//!   window at the end of a run is dropped. A window's truth is the mean label over it; its
//!   estimate is the mean of its per-sample estimates (streaming) or the model's window output
//!   (window mode).
//! * **window RMSE**, **window max |error|**, **within 20 N** (R1): over every window of every
//!   run; "within" is |error| ≤ [`WITHIN_N`].
//! * **normalised window MSE**: the window MSE divided by the label's training standard
//!   deviation squared, i.e. the MSE on z-scored labels as the reference work reports it.
//! * **false-alarm rate**: among the *quiet* samples — those more than [`GUARD_S`] away from
//!   every sample whose |force| ≥ [`ACTIVE_N`] — the fraction at which |estimate| ≥
//!   [`ALARM_N`]. In window mode the estimate of a sample is that of the last window that
//!   ended at or before it (what a consumer holds); samples before the first window end have
//!   no estimate and are not quiet samples.
//! * **detection latency**: a push is a maximal run of samples with |force| ≥ [`ACTIVE_N`];
//!   its peak is the largest |force| in it. The latency is the time from the first sample at
//!   which |force| ≥ peak/2 to the first sample, from the push's start up to [`GUARD_S`] after
//!   its end, at which |estimate| ≥ peak/2 (negative if the estimate leads). A push whose
//!   estimate never crosses is *missed*. The median (p50) is reported.
//! * **unanswered samples** (streaming mode): a NaN estimate is the estimator's "no answer"
//!   (`INVALID_INPUT`: a drive fault, a stale signal — a masked sample of a recorded dataset).
//!   It is scored nowhere: the sample RMSE, a window's means (its estimate and its truth both
//!   over its answered samples; a window with none is not a window), quiet samples and
//!   detection skip it. Window mode's estimates must all be finite.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::vec::Vec;

/// Samples per scoring window.
pub const WINDOW_LEN: usize = 100;
/// R1: a window is good when its |error| is at most this many newtons.
pub const WITHIN_N: f64 = 20.0;
/// A sample is part of a push when |true force| is at least this (N).
pub const ACTIVE_N: f64 = 5.0;
/// An estimate of at least this magnitude (N) at a quiet sample is a false alarm.
pub const ALARM_N: f64 = 40.0;
/// Quiet samples are more than this far (s) from any push sample.
pub const GUARD_S: f64 = 0.05;

/// The estimates of one run.
#[derive(Debug, Clone, Copy)]
pub enum Estimates<'a> {
    /// One estimate per sample (streaming mode).
    PerSample(&'a [f32]),
    /// One estimate per full window (window mode).
    PerWindow(&'a [f32]),
}

/// One run to score.
#[derive(Debug, Clone, Copy)]
pub struct RunSeries<'a> {
    /// True external force per sample, N.
    pub force: &'a [f32],
    /// Label per sample, N (same length as `force`).
    pub label: &'a [f32],
    /// The estimator's output.
    pub estimates: Estimates<'a>,
}

/// Why a run could not be scored.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MetricsError {
    /// A series has the wrong length.
    Length {
        /// Which series (`label`, `estimates`).
        series: &'static str,
        /// Run index (order of [`MetricsAccumulator::add_run`] calls).
        run: usize,
        /// Length required.
        expected: usize,
        /// Length given.
        found: usize,
    },
    /// A value is NaN or infinite.
    NonFinite {
        /// Which series (`force`, `label`, `estimates`).
        series: &'static str,
        /// Run index.
        run: usize,
        /// Index within the series.
        index: usize,
    },
    /// A streaming run mixed with a window run (or the other way round).
    MixedModes {
        /// Run index.
        run: usize,
    },
    /// The sample rate or the label standard deviation is not a positive finite number.
    BadParameter {
        /// Which parameter.
        name: &'static str,
    },
}

impl fmt::Display for MetricsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MetricsError::Length {
                series,
                run,
                expected,
                found,
            } => write!(
                f,
                "run {run}: {series} has {found} values, {expected} expected"
            ),
            MetricsError::NonFinite { series, run, index } => {
                write!(f, "run {run}: {series}[{index}] is not finite")
            }
            MetricsError::MixedModes { run } => write!(
                f,
                "run {run}: per-sample and per-window estimates cannot be mixed"
            ),
            MetricsError::BadParameter { name } => {
                write!(f, "{name} must be a positive finite number")
            }
        }
    }
}

impl core::error::Error for MetricsError {}

/// The metrics of a set of runs (see the module docs for the definitions).
///
/// Serialised (JSON: `eval --json`, `score --json`, the trainer's and the comparison's files)
/// with these keys: `runs`, `samples`, `rmse_n` (null in window mode), `windows`,
/// `window_rmse_n`, `window_max_abs_err_n`, `r1_pass_rate`, `nmse`, `quiet_samples`,
/// `false_alarms`, `false_alarm_rate`, `pushes`, `missed_pushes`, `detect_latency_ms_p50`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Runs scored.
    pub runs: usize,
    /// Samples scored.
    pub samples: usize,
    /// Per-sample RMSE in N (streaming mode only).
    #[serde(rename = "rmse_n")]
    pub sample_rmse_n: Option<f64>,
    /// Full windows scored.
    pub windows: usize,
    /// Window RMSE in N.
    pub window_rmse_n: f64,
    /// Largest window |error| in N.
    #[serde(rename = "window_max_abs_err_n")]
    pub window_max_abs_error_n: f64,
    /// Fraction of windows with |error| ≤ [`WITHIN_N`] (R1).
    #[serde(rename = "r1_pass_rate")]
    pub windows_within_20n: f64,
    /// Window MSE on z-scored labels (`None` when no label standard deviation is known, e.g.
    /// a live run without a push).
    #[serde(rename = "nmse")]
    pub normalised_window_mse: Option<f64>,
    /// Quiet samples (the false-alarm denominator).
    pub quiet_samples: usize,
    /// Quiet samples at which |estimate| ≥ [`ALARM_N`].
    pub false_alarms: usize,
    /// `false_alarms / quiet_samples` (0 when there are no quiet samples).
    pub false_alarm_rate: f64,
    /// Pushes found in the true force.
    pub pushes: usize,
    /// Pushes whose estimate never crossed half the peak.
    pub missed_pushes: usize,
    /// Median detection latency in ms over the detected pushes.
    #[serde(rename = "detect_latency_ms_p50")]
    pub latency_p50_ms: Option<f64>,
    /// What only some estimators have: the out-of-range rate (flags recorded) and the push
    /// vector's figures (a robot model). Serialised inline, `null` where not measured.
    #[serde(flatten, default)]
    pub extra: ExtraFigures,
}

/// The [`Metrics`] beyond one force (see [`crate::vector`] for the vector definitions).
///
/// Keys: `out_of_range_rate`, `unanswered_samples`, `vector_window_rmse_n`,
/// `vector_window_max_err_n`, `vector_r1_pass_rate`, `direction_windows`, `direction_err_deg_p50`,
/// `direction_err_deg_p95`, `direction_err_deg_p99`, `direction_by_angle` (a list of
/// [`crate::vector::AngleSector`]).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ExtraFigures {
    /// Fraction of the scored samples flagged `OUT_OF_RANGE` (`None`: no flags, e.g. the
    /// trainer's float model).
    pub out_of_range_rate: Option<f64>,
    /// Samples without an estimate (NaN: `INVALID_INPUT`, e.g. a recorded dataset's masked
    /// samples), scored nowhere (streaming mode; `None` in window mode).
    pub unanswered_samples: Option<usize>,
    /// RMSE of the window-mean push vector's error, N.
    pub vector_window_rmse_n: Option<f64>,
    /// Largest window vector error |F̂ − F|, N.
    pub vector_window_max_err_n: Option<f64>,
    /// Fraction of windows with |F̂ − F| ≤ [`WITHIN_N`] (R1 on the vector).
    pub vector_r1_pass_rate: Option<f64>,
    /// Windows whose true push is at least [`crate::vector::DIRECTION_MIN_N`] (R2's set).
    pub direction_windows: Option<usize>,
    /// Median direction error over those windows, degrees.
    pub direction_err_deg_p50: Option<f64>,
    /// 95th percentile direction error, degrees (R2: ≤ 10°).
    pub direction_err_deg_p95: Option<f64>,
    /// 99th percentile direction error, degrees.
    pub direction_err_deg_p99: Option<f64>,
    /// The direction errors per sector of true push directions (R2 per push angle).
    pub direction_by_angle: Option<Vec<crate::vector::AngleSector>>,
}

impl Metrics {
    /// The metrics as (label, value) rows: the text of `pushsense-runtime eval` and the
    /// Markdown tables of `trainer export/eval/report` (a metric added here shows in all of
    /// them; `trainer compare` and the demo's summary pick their own columns).
    pub fn rows(&self) -> Vec<(&'static str, String)> {
        let opt = |v: Option<f64>, f: &dyn Fn(f64) -> String| v.map_or("–".into(), f);
        let mut rows = vec![
            ("runs", self.runs.to_string()),
            ("samples", self.samples.to_string()),
            (
                "sample RMSE (N)",
                opt(self.sample_rmse_n, &|v| format!("{v:.3}")),
            ),
            ("window RMSE (N)", format!("{:.3}", self.window_rmse_n)),
            (
                "window max abs error (N)",
                format!("{:.3}", self.window_max_abs_error_n),
            ),
            (
                "windows within 20 N",
                format!("{:.4}", self.windows_within_20n),
            ),
            (
                "normalised window MSE",
                opt(self.normalised_window_mse, &|v| format!("{v:.3e}")),
            ),
            (
                "false alarms",
                format!(
                    "{} of {} quiet samples ({:.2e})",
                    self.false_alarms, self.quiet_samples, self.false_alarm_rate
                ),
            ),
            (
                "detection latency p50 (ms)",
                opt(self.latency_p50_ms, &|v| format!("{v:.1}")),
            ),
            (
                "missed pushes",
                format!("{}/{}", self.missed_pushes, self.pushes),
            ),
        ];
        let x = &self.extra;
        rows.push((
            "out of range",
            opt(x.out_of_range_rate, &|v| format!("{v:.4}")),
        ));
        if let (Some(rmse), Some(max), Some(within)) = (
            x.vector_window_rmse_n,
            x.vector_window_max_err_n,
            x.vector_r1_pass_rate,
        ) {
            rows.push(("vector window RMSE (N)", format!("{rmse:.3}")));
            rows.push(("vector window max error (N)", format!("{max:.3}")));
            rows.push(("vector windows within 20 N", format!("{within:.4}")));
            rows.push((
                "direction error p50/p95/p99 (°)",
                match (
                    x.direction_err_deg_p50,
                    x.direction_err_deg_p95,
                    x.direction_err_deg_p99,
                ) {
                    (Some(a), Some(b), Some(c)) => format!(
                        "{a:.2} / {b:.2} / {c:.2} ({} windows ≥ 80 N)",
                        x.direction_windows.unwrap_or(0)
                    ),
                    _ => "– (no window ≥ 80 N)".into(),
                },
            ));
        }
        if let Some(sectors) = &x.direction_by_angle {
            let cells: Vec<String> = sectors
                .iter()
                .map(|s| {
                    let p95 = s.p95_deg.map_or("–".into(), |v| format!("{v:.1}"));
                    format!("{:.0}°: {p95}", s.centre_deg)
                })
                .collect();
            rows.push(("direction error p95 by push angle (°)", cells.join(" · ")));
        }
        rows
    }
}

/// Accumulates runs, then [`Self::finish`]es into [`Metrics`].
#[derive(Debug, Clone)]
pub struct MetricsAccumulator {
    sample_rate_hz: f64,
    label_std: Option<f64>,
    streaming: Option<bool>,
    runs: usize,
    samples: usize,
    sample_sq: f64,
    answered: usize,
    windows: usize,
    window_sq: f64,
    window_max: f64,
    within: usize,
    quiet: usize,
    alarms: usize,
    pushes: usize,
    missed: usize,
    latencies_ms: Vec<f64>,
    flagged: Option<(usize, usize)>,
}

fn finite(series: &'static str, run: usize, v: &[f32]) -> Result<(), MetricsError> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(MetricsError::NonFinite { series, run, index }),
        None => Ok(()),
    }
}

fn mean(v: &[f32]) -> f64 {
    v.iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64
}

impl MetricsAccumulator {
    /// An empty accumulator for data sampled at `sample_rate_hz`, whose labels were z-scored
    /// with standard deviation `label_std` (N) for the normalised MSE (`None`: not reported).
    pub fn new(sample_rate_hz: f64, label_std: Option<f64>) -> Result<Self, MetricsError> {
        if !(sample_rate_hz.is_finite() && sample_rate_hz > 0.0) {
            return Err(MetricsError::BadParameter {
                name: "sample_rate_hz",
            });
        }
        if label_std.is_some_and(|s| !(s.is_finite() && s > 0.0)) {
            return Err(MetricsError::BadParameter { name: "label_std" });
        }
        Ok(Self {
            sample_rate_hz,
            label_std,
            streaming: None,
            runs: 0,
            samples: 0,
            sample_sq: 0.0,
            answered: 0,
            windows: 0,
            window_sq: 0.0,
            window_max: 0.0,
            within: 0,
            quiet: 0,
            alarms: 0,
            pushes: 0,
            missed: 0,
            latencies_ms: Vec::new(),
            flagged: None,
        })
    }

    /// Counts `flagged` samples flagged `OUT_OF_RANGE` among `samples` estimates (for
    /// [`ExtraFigures::out_of_range_rate`]).
    pub fn add_out_of_range(&mut self, flagged: usize, samples: usize) {
        let (f, n) = self.flagged.unwrap_or((0, 0));
        self.flagged = Some((f + flagged, n + samples));
    }

    /// Scores one run. On error nothing is accumulated.
    pub fn add_run(&mut self, series: &RunSeries<'_>) -> Result<(), MetricsError> {
        let run = self.runs;
        let scored = RunScore::of(series, self.sample_rate_hz, self.streaming, run)?;
        self.streaming = Some(scored.streaming);
        self.runs += 1;
        self.samples += series.force.len();
        self.sample_sq += scored.sample_sq;
        self.answered += scored.answered;
        for &err in scored.window_errors.iter().filter(|e| !e.is_nan()) {
            self.windows += 1;
            self.window_sq += err * err;
            self.window_max = self.window_max.max(err);
            self.within += usize::from(err <= WITHIN_N);
        }
        self.quiet += scored.quiet;
        self.alarms += scored.alarms;
        for p in &scored.pushes {
            self.pushes += 1;
            match p.latency_ms {
                Some(ms) => self.latencies_ms.push(ms),
                None => self.missed += 1,
            }
        }
        Ok(())
    }

    /// The metrics of every run added so far.
    pub fn finish(mut self) -> Metrics {
        let per = |sum: f64, n: usize| if n == 0 { 0.0 } else { sum / n as f64 };
        let window_mse = per(self.window_sq, self.windows);
        self.latencies_ms.sort_by(f64::total_cmp);
        let l = &self.latencies_ms;
        let latency_p50_ms = match l.len() {
            0 => None,
            m if m % 2 == 1 => Some(l[m / 2]),
            m => Some((l[m / 2 - 1] + l[m / 2]) / 2.0),
        };
        Metrics {
            runs: self.runs,
            samples: self.samples,
            sample_rmse_n: (self.streaming == Some(true))
                .then(|| per(self.sample_sq, self.answered).sqrt()),
            windows: self.windows,
            window_rmse_n: window_mse.sqrt(),
            window_max_abs_error_n: self.window_max,
            windows_within_20n: per(self.within as f64, self.windows),
            normalised_window_mse: self.label_std.map(|s| window_mse / (s * s)),
            quiet_samples: self.quiet,
            false_alarms: self.alarms,
            false_alarm_rate: per(self.alarms as f64, self.quiet),
            pushes: self.pushes,
            missed_pushes: self.missed,
            latency_p50_ms,
            extra: ExtraFigures {
                out_of_range_rate: self.flagged.map(|(f, n)| per(f as f64, n)),
                unanswered_samples: (self.streaming == Some(true))
                    .then(|| self.samples - self.answered),
                ..ExtraFigures::default()
            },
        }
    }
}

/// One push of a run — a maximal run of samples with |force| ≥ [`ACTIVE_N`] — and how it was
/// estimated: R1 per push.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PushScore {
    /// Its first sample, s from the run's start.
    pub start_s: f64,
    /// Its length, s.
    pub duration_s: f64,
    /// Its largest |force|, N.
    pub peak_n: f64,
    /// The largest |error| of the windows that overlap it, N (0 when it lies in the partial
    /// window at the end of the run).
    pub worst_window_error_n: f64,
    /// R1 for this push: every window that overlaps it is within [`WITHIN_N`].
    pub within_r1: bool,
    /// Detection latency in ms (`None`: missed), as in [`Metrics::latency_p50_ms`].
    pub latency_ms: Option<f64>,
}

/// The pushes of one run with their R1 result (the same definitions as
/// [`MetricsAccumulator::add_run`]).
pub fn push_scores(
    series: &RunSeries<'_>,
    sample_rate_hz: f64,
) -> Result<Vec<PushScore>, MetricsError> {
    if !(sample_rate_hz.is_finite() && sample_rate_hz > 0.0) {
        return Err(MetricsError::BadParameter {
            name: "sample_rate_hz",
        });
    }
    let scored = RunScore::of(series, sample_rate_hz, None, 0)?;
    Ok(scored
        .pushes
        .iter()
        .map(|p| {
            let windows = &scored.window_errors;
            let first = p.start / WINDOW_LEN;
            let last = (p.end - 1) / WINDOW_LEN;
            let worst = windows
                .get(first..=last.min(windows.len().saturating_sub(1)))
                .unwrap_or(&[])
                .iter()
                .fold(0f64, |m, &e| m.max(e));
            PushScore {
                start_s: p.start as f64 / sample_rate_hz,
                duration_s: (p.end - p.start) as f64 / sample_rate_hz,
                peak_n: p.peak,
                worst_window_error_n: worst,
                within_r1: worst <= WITHIN_N,
                latency_ms: p.latency_ms,
            }
        })
        .collect())
}

/// A push found in the true force: samples `start..end`.
struct Push {
    start: usize,
    end: usize,
    peak: f64,
    latency_ms: Option<f64>,
}

/// Everything scored about one validated run.
struct RunScore {
    streaming: bool,
    sample_sq: f64,
    /// Samples with an estimate (streaming; not NaN).
    answered: usize,
    /// Per window; NaN for one without an answered sample.
    window_errors: Vec<f64>,
    quiet: usize,
    alarms: usize,
    pushes: Vec<Push>,
}

impl RunScore {
    /// Validates `series` (run index `run` for errors; `mode`: the mode of the runs so far)
    /// and scores it.
    fn of(
        series: &RunSeries<'_>,
        sample_rate_hz: f64,
        mode: Option<bool>,
        run: usize,
    ) -> Result<Self, MetricsError> {
        let n = series.force.len();
        let windows = n / WINDOW_LEN;
        if series.label.len() != n {
            return Err(MetricsError::Length {
                series: "label",
                run,
                expected: n,
                found: series.label.len(),
            });
        }
        let (streaming, est) = match series.estimates {
            Estimates::PerSample(e) => (true, e),
            Estimates::PerWindow(e) => (false, e),
        };
        let expected = if streaming { n } else { windows };
        if est.len() != expected {
            return Err(MetricsError::Length {
                series: "estimates",
                run,
                expected,
                found: est.len(),
            });
        }
        if mode.is_some_and(|s| s != streaming) {
            return Err(MetricsError::MixedModes { run });
        }
        finite("force", run, series.force)?;
        finite("label", run, series.label)?;
        // Streaming, NaN is an unanswered sample; an infinity is an error.
        if let Some(index) = est
            .iter()
            .position(|e| e.is_infinite() || (!streaming && e.is_nan()))
        {
            return Err(MetricsError::NonFinite {
                series: "estimates",
                run,
                index,
            });
        }

        // Per-sample estimate as a consumer sees it (None before the first window end, or
        // unanswered).
        let held = |k: usize| -> Option<f64> {
            if streaming {
                Some(est[k] as f64).filter(|e| !e.is_nan())
            } else {
                ((k + 1) / WINDOW_LEN)
                    .checked_sub(1)
                    .map(|w| est[w.min(windows - 1)] as f64)
            }
        };

        let (sample_sq, answered) = if streaming {
            let answered = series.label.iter().zip(est).filter(|(_, e)| !e.is_nan());
            (
                answered
                    .clone()
                    .map(|(&y, &e)| (e as f64 - y as f64).powi(2))
                    .sum::<f64>(),
                answered.count(),
            )
        } else {
            (0.0, 0)
        };
        let window_errors = (0..windows)
            .map(|w| {
                let span = w * WINDOW_LEN..(w + 1) * WINDOW_LEN;
                if !streaming {
                    return (est[w] as f64 - mean(&series.label[span])).abs();
                }
                let (mut e, mut y, mut k) = (0.0, 0.0, 0);
                for (&ek, &yk) in est[span.clone()].iter().zip(&series.label[span]) {
                    if !ek.is_nan() {
                        (e, y, k) = (e + ek as f64, y + yk as f64, k + 1);
                    }
                }
                if k == 0 {
                    f64::NAN
                } else {
                    ((e - y) / k as f64).abs()
                }
            })
            .collect();

        // Distance (in samples) to the nearest active sample, two passes.
        let guard = (GUARD_S * sample_rate_hz).round() as usize;
        let active: Vec<bool> = series
            .force
            .iter()
            .map(|&f| (f as f64).abs() >= ACTIVE_N)
            .collect();
        let mut dist = vec![usize::MAX; n];
        let mut last = None;
        for k in 0..n {
            if active[k] {
                last = Some(k);
            }
            if let Some(a) = last {
                dist[k] = k - a;
            }
        }
        let mut next = None;
        for k in (0..n).rev() {
            if active[k] {
                next = Some(k);
            }
            if let Some(a) = next {
                dist[k] = dist[k].min(a - k);
            }
        }
        let (mut quiet, mut alarms) = (0, 0);
        for (k, &d) in dist.iter().enumerate() {
            if d > guard
                && let Some(e) = held(k)
            {
                quiet += 1;
                alarms += usize::from(e.abs() >= ALARM_N);
            }
        }

        // Pushes: maximal runs of active samples.
        let mut pushes = Vec::new();
        let mut k = 0;
        while k < n {
            if !active[k] {
                k += 1;
                continue;
            }
            let start = k;
            while k < n && active[k] {
                k += 1;
            }
            let end = k; // exclusive
            let peak = series.force[start..end]
                .iter()
                .fold(0f64, |m, &f| m.max((f as f64).abs()));
            let half = peak / 2.0;
            let t_true = (start..end)
                .find(|&j| (series.force[j] as f64).abs() >= half)
                .unwrap_or(start);
            let t_est =
                (start..(end + guard).min(n)).find(|&j| held(j).is_some_and(|e| e.abs() >= half));
            pushes.push(Push {
                start,
                end,
                peak,
                latency_ms: t_est.map(|j| (j as f64 - t_true as f64) / sample_rate_hz * 1000.0),
            });
        }
        Ok(Self {
            streaming,
            sample_sq,
            answered,
            window_errors,
            quiet,
            alarms,
            pushes,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FS: f64 = 1000.0;

    fn score(runs: &[RunSeries<'_>], label_std: f64) -> Metrics {
        let mut acc = MetricsAccumulator::new(FS, Some(label_std)).unwrap();
        for r in runs {
            acc.add_run(r).unwrap();
        }
        acc.finish()
    }

    /// A trapezoid-free rectangular push of `peak` N on samples `[a, b)` of `n`.
    fn rect(n: usize, a: usize, b: usize, peak: f32) -> Vec<f32> {
        (0..n)
            .map(|k| if (a..b).contains(&k) { peak } else { 0.0 })
            .collect()
    }

    #[test]
    fn unanswered_samples_are_scored_nowhere() {
        // 3 N off everywhere it answers; no answer on 150..300 (window 2 whole, 1 in part)
        // and at the push's first samples, where a 300 N error would be.
        let force = rect(1000, 300, 425, 80.0);
        let mut est: Vec<f32> = force.iter().map(|f| f + 3.0).collect();
        est[150..300].fill(f32::NAN);
        est[300..305].iter_mut().for_each(|e| *e = f32::NAN);
        let label: Vec<f32> = force
            .iter()
            .enumerate()
            .map(|(k, &f)| if (300..305).contains(&k) { 300.0 } else { f })
            .collect();
        let m = score(
            &[RunSeries {
                force: &force,
                label: &label,
                estimates: Estimates::PerSample(&est),
            }],
            10.0,
        );
        assert_eq!((m.samples, m.windows), (1000, 9));
        assert_eq!(m.extra.unanswered_samples, Some(155));
        assert!((m.sample_rmse_n.unwrap() - 3.0).abs() < 1e-4, "{m:?}");
        assert!((m.window_max_abs_error_n - 3.0).abs() < 1e-4, "{m:?}");
        assert_eq!((m.pushes, m.missed_pushes, m.false_alarms), (1, 0, 0));
        // Window mode takes no NaN.
        let windows = [f32::NAN; 10];
        let mut acc = MetricsAccumulator::new(FS, None).unwrap();
        let err = acc.add_run(&RunSeries {
            force: &force,
            label: &force,
            estimates: Estimates::PerWindow(&windows),
        });
        assert_eq!(
            err.unwrap_err().to_string(),
            "run 0: estimates[0] is not finite"
        );
    }

    #[test]
    fn perfect_estimate_scores_zero_error() {
        let force = rect(1000, 300, 425, 80.0);
        let m = score(
            &[RunSeries {
                force: &force,
                label: &force,
                estimates: Estimates::PerSample(&force),
            }],
            10.0,
        );
        assert_eq!(m.samples, 1000);
        assert_eq!(m.windows, 10);
        assert_eq!(m.sample_rmse_n, Some(0.0));
        assert_eq!(m.window_rmse_n, 0.0);
        assert_eq!(m.windows_within_20n, 1.0);
        assert_eq!(m.false_alarms, 0);
        // Quiet: samples < 250 and ≥ 475 (distance > 50 from [300, 425)).
        assert_eq!(m.quiet_samples, 250 + 525);
        assert_eq!(m.pushes, 1);
        assert_eq!(m.missed_pushes, 0);
        assert_eq!(m.latency_p50_ms, Some(0.0));
    }

    #[test]
    fn constant_offset_gives_known_errors() {
        let n = 250; // two full windows, 50 samples dropped
        let force = vec![0.0; n];
        let est = vec![3.0; n];
        let m = score(
            &[RunSeries {
                force: &force,
                label: &force,
                estimates: Estimates::PerSample(&est),
            }],
            2.0,
        );
        assert_eq!(m.windows, 2);
        assert!((m.sample_rmse_n.unwrap() - 3.0).abs() < 1e-12);
        assert!((m.window_rmse_n - 3.0).abs() < 1e-12);
        assert!((m.window_max_abs_error_n - 3.0).abs() < 1e-12);
        // 9 N² over std² = 4.
        assert!((m.normalised_window_mse.unwrap() - 2.25).abs() < 1e-12);
        assert_eq!(m.quiet_samples, n);
        assert_eq!(m.pushes, 0);
        assert_eq!(m.latency_p50_ms, None);
    }

    #[test]
    fn window_mean_averages_per_sample_estimates() {
        // Estimate alternates +30/−30 around a zero label: per-sample RMSE 30, window mean 0.
        let force = vec![0.0; 200];
        let est: Vec<f32> = (0..200)
            .map(|k| if k % 2 == 0 { 30.0 } else { -30.0 })
            .collect();
        let m = score(
            &[RunSeries {
                force: &force,
                label: &force,
                estimates: Estimates::PerSample(&est),
            }],
            1.0,
        );
        assert!((m.sample_rmse_n.unwrap() - 30.0).abs() < 1e-9);
        assert!(m.window_rmse_n.abs() < 1e-9);
        assert_eq!(m.windows_within_20n, 1.0);
    }

    #[test]
    fn window_errors_and_r1_fraction() {
        // Window mode, 4 windows with errors 0, 10, −25, 20 against a zero label.
        let force = vec![0.0; 400];
        let est = [0.0, 10.0, -25.0, 20.0];
        let m = score(
            &[RunSeries {
                force: &force,
                label: &force,
                estimates: Estimates::PerWindow(&est),
            }],
            5.0,
        );
        assert_eq!(m.sample_rmse_n, None);
        let mse = (0.0 + 100.0 + 625.0 + 400.0) / 4.0;
        assert!((m.window_rmse_n - f64::sqrt(mse)).abs() < 1e-9);
        assert_eq!(m.window_max_abs_error_n, 25.0);
        assert_eq!(m.windows_within_20n, 0.75); // 20 N itself is within
        assert!((m.normalised_window_mse.unwrap() - mse / 25.0).abs() < 1e-9);
        // Held estimates from sample 99 on; none reaches 40 N.
        assert_eq!(m.quiet_samples, 400 - 99);
        assert_eq!(m.false_alarms, 0);
    }

    #[test]
    fn false_alarm_guard_excludes_samples_near_pushes() {
        let n = 1000;
        let force = rect(n, 400, 500, 100.0);
        // The estimate lags: high until sample 549 (inside the guard) and a spike of 45 N at
        // samples 800..810 (quiet), and −50 N at 10..12 (quiet, magnitude counts).
        let mut est = force.clone();
        est[500..550].fill(100.0);
        est[800..810].fill(45.0);
        est[10..12].fill(-50.0);
        let m = score(
            &[RunSeries {
                force: &force,
                label: &force,
                estimates: Estimates::PerSample(&est),
            }],
            1.0,
        );
        // Quiet: k < 350 (350 samples) and k ≥ 550 (450 samples).
        assert_eq!(m.quiet_samples, 800);
        assert_eq!(m.false_alarms, 12);
        assert!((m.false_alarm_rate - 12.0 / 800.0).abs() < 1e-12);
    }

    #[test]
    fn latency_is_the_median_of_half_peak_crossings() {
        // Three runs, ramps 0 → peak over 20 samples; the estimate is the force delayed by
        // 5, 10 and 30 samples; the p50 is 10 ms. A fourth push is never detected.
        let n = 600;
        let ramp = |delay: usize| -> (Vec<f32>, Vec<f32>) {
            let f: Vec<f32> = (0..n)
                .map(|k| match k {
                    0..200 => 0.0,
                    200..220 => (k - 199) as f32 * 4.0,
                    220..300 => 80.0,
                    _ => 0.0,
                })
                .collect();
            let mut e = vec![0.0; n];
            e[delay..].copy_from_slice(&f[..n - delay]);
            (f, e)
        };
        let (f1, e1) = ramp(5);
        let (f2, e2) = ramp(10);
        let (f3, e3) = ramp(30);
        let (f4, e4) = (f1.clone(), vec![0.0; n]);
        let m = score(
            &[
                RunSeries {
                    force: &f1,
                    label: &f1,
                    estimates: Estimates::PerSample(&e1),
                },
                RunSeries {
                    force: &f2,
                    label: &f2,
                    estimates: Estimates::PerSample(&e2),
                },
                RunSeries {
                    force: &f3,
                    label: &f3,
                    estimates: Estimates::PerSample(&e3),
                },
                RunSeries {
                    force: &f4,
                    label: &f4,
                    estimates: Estimates::PerSample(&e4),
                },
            ],
            1.0,
        );
        assert_eq!(m.runs, 4);
        assert_eq!(m.pushes, 4);
        assert_eq!(m.missed_pushes, 1);
        assert_eq!(m.latency_p50_ms, Some(10.0));
    }

    #[test]
    fn label_differs_from_force() {
        // The label carries +2 N of noise everywhere; the estimate equals the force.
        let force = rect(300, 0, 0, 0.0);
        let label = vec![2.0; 300];
        let m = score(
            &[RunSeries {
                force: &force,
                label: &label,
                estimates: Estimates::PerSample(&force),
            }],
            1.0,
        );
        assert!((m.window_rmse_n - 2.0).abs() < 1e-12);
        assert_eq!(m.pushes, 0);
    }

    #[test]
    fn bad_input_is_refused_by_name() {
        let mut acc = MetricsAccumulator::new(FS, Some(1.0)).unwrap();
        let force = vec![0.0; 200];
        let short = vec![0.0; 199];
        let err = acc
            .add_run(&RunSeries {
                force: &force,
                label: &short,
                estimates: Estimates::PerSample(&force),
            })
            .unwrap_err();
        assert_eq!(
            err,
            MetricsError::Length {
                series: "label",
                run: 0,
                expected: 200,
                found: 199
            }
        );
        let mut inf = force.clone();
        inf[17] = f32::INFINITY;
        let err = acc
            .add_run(&RunSeries {
                force: &force,
                label: &force,
                estimates: Estimates::PerSample(&inf),
            })
            .unwrap_err();
        assert_eq!(err.to_string(), "run 0: estimates[17] is not finite");
        let err = acc
            .add_run(&RunSeries {
                force: &force,
                label: &force,
                estimates: Estimates::PerWindow(&[0.0]),
            })
            .unwrap_err();
        assert!(matches!(err, MetricsError::Length { expected: 2, .. }));
        acc.add_run(&RunSeries {
            force: &force,
            label: &force,
            estimates: Estimates::PerSample(&force),
        })
        .unwrap();
        let err = acc
            .add_run(&RunSeries {
                force: &force,
                label: &force,
                estimates: Estimates::PerWindow(&[0.0, 0.0]),
            })
            .unwrap_err();
        assert_eq!(err, MetricsError::MixedModes { run: 1 });
        assert!(MetricsAccumulator::new(0.0, Some(1.0)).is_err());
        assert!(MetricsAccumulator::new(FS, Some(f64::NAN)).is_err());
        assert_eq!(
            MetricsAccumulator::new(FS, None)
                .unwrap()
                .finish()
                .normalised_window_mse,
            None
        );
    }
}
