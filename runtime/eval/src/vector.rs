//! Metrics of a push-vector estimator (a robot model): the scalar [`Metrics`] on the
//! magnitudes, and the vector and direction figures in [`Metrics::extra`].
//!
//! A run is scored from the true push `(force_x, force_y)` and the per-sample estimate
//! `(estimate_x, estimate_y)`, robot frame, N (see [`VectorSeries`]). Definitions, windows as
//! in [`crate::metrics`] (`W` = [`WINDOW_LEN`] samples, non-overlapping, from the run's start):
//! * **the scalar keys** (`window_rmse_n`, `r1_pass_rate`, `false_alarm_rate`, …): the
//!   [`crate::metrics`] definitions on the magnitudes — force = label = |F|, estimate = |F̂|.
//!   So a false alarm is |F̂| ≥ 40 N at a quiet sample, whatever the direction.
//! * **vector window error**: |mean F̂ − mean F| over a window (the vector norm);
//!   `vector_window_rmse_n`, `vector_window_max_err_n` and `vector_r1_pass_rate` (≤ 20 N) over
//!   every window.
//! * **direction error** (R2): for every window whose mean true push is at least
//!   [`DIRECTION_MIN_N`], the angle between the window-mean estimate and the window-mean truth,
//!   in degrees (0–180); p50, p95 and p99 (nearest rank) over those windows.
//!   [`VectorAccumulator::direction_by_angle`] (`direction_by_angle` in the metrics) splits
//!   them by the true push's direction.

use serde::{Deserialize, Serialize};

use crate::metrics::{
    Estimates, ExtraFigures, Metrics, MetricsAccumulator, MetricsError, RunSeries, WINDOW_LEN,
    WITHIN_N,
};

/// R2 applies to pushes of at least this many newtons.
pub const DIRECTION_MIN_N: f64 = 80.0;
/// Sectors of [`VectorAccumulator::direction_by_angle`] (45° each, the first centred on +x).
pub const ANGLE_SECTORS: usize = 8;

/// One run of a vector estimator, one value per sample in every series.
#[derive(Debug, Clone, Copy)]
pub struct VectorSeries<'a> {
    /// True push, x (N).
    pub force_x: &'a [f32],
    /// True push, y (N).
    pub force_y: &'a [f32],
    /// Estimated push, x (N).
    pub estimate_x: &'a [f32],
    /// Estimated push, y (N).
    pub estimate_y: &'a [f32],
}

/// The direction errors of one sector of true push directions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AngleSector {
    /// Centre of the sector, degrees (0 = +x, counter-clockwise).
    pub centre_deg: f64,
    /// Windows ≥ [`DIRECTION_MIN_N`] in it.
    pub windows: usize,
    /// Median direction error, degrees (`None` without windows).
    pub p50_deg: Option<f64>,
    /// 95th percentile, degrees.
    pub p95_deg: Option<f64>,
    /// 99th percentile, degrees.
    pub p99_deg: Option<f64>,
}

/// Accumulates vector runs, then [`Self::finish`]es into [`Metrics`].
#[derive(Debug, Clone)]
pub struct VectorAccumulator {
    magnitude: MetricsAccumulator,
    runs: usize,
    windows: usize,
    window_sq: f64,
    window_max: f64,
    within: usize,
    /// (true direction rad, error deg) per window ≥ [`DIRECTION_MIN_N`].
    directions: Vec<(f64, f64)>,
}

/// Nearest-rank percentile `p` (0–100) of sorted values; `None` when there are none.
pub fn percentile(sorted: &[f64], p: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let rank = ((p / 100.0) * sorted.len() as f64).ceil() as usize;
    Some(sorted[rank.clamp(1, sorted.len()) - 1])
}

impl VectorAccumulator {
    /// An empty accumulator (arguments as [`MetricsAccumulator::new`]; `label_std` is the
    /// magnitude's).
    pub fn new(sample_rate_hz: f64, label_std: Option<f64>) -> Result<Self, MetricsError> {
        Ok(Self {
            magnitude: MetricsAccumulator::new(sample_rate_hz, label_std)?,
            runs: 0,
            windows: 0,
            window_sq: 0.0,
            window_max: 0.0,
            within: 0,
            directions: Vec::new(),
        })
    }

    /// Counts `OUT_OF_RANGE` samples ([`MetricsAccumulator::add_out_of_range`]).
    pub fn add_out_of_range(&mut self, flagged: usize, samples: usize) {
        self.magnitude.add_out_of_range(flagged, samples);
    }

    /// Scores one run. On error nothing is accumulated.
    pub fn add_run(&mut self, series: &VectorSeries<'_>) -> Result<(), MetricsError> {
        let run = self.runs;
        let n = series.force_x.len();
        for (name, s) in [
            ("force_y", series.force_y),
            ("estimate_x", series.estimate_x),
            ("estimate_y", series.estimate_y),
        ] {
            if s.len() != n {
                return Err(MetricsError::Length {
                    series: name,
                    run,
                    expected: n,
                    found: s.len(),
                });
            }
        }
        let norm = |x: &[f32], y: &[f32]| -> Vec<f32> {
            x.iter()
                .zip(y)
                .map(|(&a, &b)| pushsense_shared::hypot(a, b))
                .collect()
        };
        let truth = norm(series.force_x, series.force_y);
        let estimate = norm(series.estimate_x, series.estimate_y);
        // Validates finiteness and lengths of the magnitudes (so of every series).
        self.magnitude.add_run(&RunSeries {
            force: &truth,
            label: &truth,
            estimates: Estimates::PerSample(&estimate),
        })?;
        self.runs += 1;
        for w in 0..n / WINDOW_LEN {
            // Over the window's answered samples (a NaN estimate is no answer).
            let answered: Vec<usize> = (w * WINDOW_LEN..(w + 1) * WINDOW_LEN)
                .filter(|&k| !(series.estimate_x[k].is_nan() || series.estimate_y[k].is_nan()))
                .collect();
            if answered.is_empty() {
                continue;
            }
            let mean = |v: &[f32]| {
                answered.iter().map(|&k| f64::from(v[k])).sum::<f64>() / answered.len() as f64
            };
            let (tx, ty) = (mean(series.force_x), mean(series.force_y));
            let (ex, ey) = (mean(series.estimate_x), mean(series.estimate_y));
            let err = (ex - tx).hypot(ey - ty);
            self.windows += 1;
            self.window_sq += err * err;
            self.window_max = self.window_max.max(err);
            self.within += usize::from(err <= WITHIN_N);
            if tx.hypot(ty) >= DIRECTION_MIN_N {
                let true_dir = ty.atan2(tx);
                let mut d = (ey.atan2(ex) - true_dir).abs();
                if d > std::f64::consts::PI {
                    d = 2.0 * std::f64::consts::PI - d;
                }
                self.directions.push((true_dir, d.to_degrees()));
            }
        }
        Ok(())
    }

    /// Direction errors by the true push's direction, [`ANGLE_SECTORS`] sectors of 45°.
    pub fn direction_by_angle(&self) -> Vec<AngleSector> {
        let width = std::f64::consts::TAU / ANGLE_SECTORS as f64;
        (0..ANGLE_SECTORS)
            .map(|k| {
                let mut errs: Vec<f64> = self
                    .directions
                    .iter()
                    .filter(|(dir, _)| {
                        let s = ((dir + width / 2.0).rem_euclid(std::f64::consts::TAU) / width)
                            as usize;
                        s.min(ANGLE_SECTORS - 1) == k
                    })
                    .map(|&(_, e)| e)
                    .collect();
                errs.sort_by(f64::total_cmp);
                AngleSector {
                    centre_deg: (k as f64 * width).to_degrees(),
                    windows: errs.len(),
                    p50_deg: percentile(&errs, 50.0),
                    p95_deg: percentile(&errs, 95.0),
                    p99_deg: percentile(&errs, 99.0),
                }
            })
            .collect()
    }

    /// The metrics of every run added so far.
    pub fn finish(self) -> Metrics {
        let mut errs: Vec<f64> = self.directions.iter().map(|&(_, e)| e).collect();
        errs.sort_by(f64::total_cmp);
        let sectors = self.direction_by_angle();
        let mut m = self.magnitude.finish();
        let per = |sum: f64| {
            if self.windows == 0 {
                0.0
            } else {
                sum / self.windows as f64
            }
        };
        m.extra = ExtraFigures {
            vector_window_rmse_n: Some(per(self.window_sq).sqrt()),
            vector_window_max_err_n: Some(self.window_max),
            vector_r1_pass_rate: Some(per(self.within as f64)),
            direction_windows: Some(errs.len()),
            direction_err_deg_p50: percentile(&errs, 50.0),
            direction_err_deg_p95: percentile(&errs, 95.0),
            direction_err_deg_p99: percentile(&errs, 99.0),
            direction_by_angle: Some(sectors),
            ..m.extra
        };
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(truth: (f32, f32), estimate: (f32, f32), n: usize) -> [Vec<f32>; 4] {
        [
            vec![truth.0; n],
            vec![truth.1; n],
            vec![estimate.0; n],
            vec![estimate.1; n],
        ]
    }

    fn score(runs: &[[Vec<f32>; 4]]) -> Metrics {
        let mut acc = VectorAccumulator::new(1000.0, None).unwrap();
        for r in runs {
            acc.add_run(&VectorSeries {
                force_x: &r[0],
                force_y: &r[1],
                estimate_x: &r[2],
                estimate_y: &r[3],
            })
            .unwrap();
        }
        acc.finish()
    }

    #[test]
    fn a_rotated_estimate_has_that_direction_error_and_its_chord_as_vector_error() {
        // 100 N along +y estimated 100 N at 10° off: direction error 10°, vector error
        // 2·100·sin 5° = 17.43 N, magnitude error 0.
        let a = 10f32.to_radians();
        let m = score(&[run((0.0, 100.0), (-100.0 * a.sin(), 100.0 * a.cos()), 300)]);
        let sectors = m.extra.direction_by_angle.clone().unwrap();
        let x = &m.extra;
        assert_eq!(x.direction_windows, Some(3));
        assert!((x.direction_err_deg_p95.unwrap() - 10.0).abs() < 1e-3);
        assert!((x.vector_window_max_err_n.unwrap() - 17.431).abs() < 1e-2);
        assert_eq!(x.vector_r1_pass_rate, Some(1.0));
        assert!(m.window_max_abs_error_n < 1e-3, "magnitudes agree");
        // +y is sector 2 (centre 90°).
        assert_eq!(sectors[2].windows, 3);
        assert_eq!(sectors.iter().map(|s| s.windows).sum::<usize>(), 3);
        assert!((sectors[2].centre_deg - 90.0).abs() < 1e-9);
    }

    #[test]
    fn the_direction_error_wraps_and_small_pushes_are_not_scored_for_direction() {
        // Truth at 179°, estimate at −179°: 2° apart, not 358°.
        let (t, e) = (179f32.to_radians(), (-179f32).to_radians());
        let m = score(&[
            run(
                (100.0 * t.cos(), 100.0 * t.sin()),
                (100.0 * e.cos(), 100.0 * e.sin()),
                100,
            ),
            run((0.0, 50.0), (50.0, 0.0), 100),
        ]);
        assert_eq!(m.extra.direction_windows, Some(1));
        assert!((m.extra.direction_err_deg_p50.unwrap() - 2.0).abs() < 1e-3);
        // The 50 N push estimated at 90° off is a 70.7 N vector error.
        assert!((m.extra.vector_window_max_err_n.unwrap() - 70.71).abs() < 1e-2);
        assert_eq!(m.extra.vector_r1_pass_rate, Some(0.5));
    }

    #[test]
    fn false_alarms_count_the_estimate_magnitude_in_any_direction() {
        let m = score(&[run((0.0, 0.0), (-30.0, -30.0), 200)]);
        assert_eq!(m.quiet_samples, 200);
        assert_eq!(m.false_alarms, 200, "|(-30, -30)| = 42.4 N ≥ 40 N");
        assert_eq!(m.extra.direction_windows, Some(0));
        assert_eq!(m.extra.direction_err_deg_p95, None);
    }

    #[test]
    fn bad_series_are_refused_by_name_and_accumulate_nothing() {
        let mut acc = VectorAccumulator::new(1000.0, None).unwrap();
        let r = run((1.0, 1.0), (1.0, 1.0), 100);
        let short = vec![0.0; 99];
        let err = acc
            .add_run(&VectorSeries {
                force_x: &r[0],
                force_y: &r[1],
                estimate_x: &r[2],
                estimate_y: &short,
            })
            .unwrap_err();
        assert_eq!(
            err,
            MetricsError::Length {
                series: "estimate_y",
                run: 0,
                expected: 100,
                found: 99
            }
        );
        let mut inf = r[2].clone();
        inf[7] = f32::INFINITY;
        assert!(
            acc.add_run(&VectorSeries {
                force_x: &r[0],
                force_y: &r[1],
                estimate_x: &inf,
                estimate_y: &r[3],
            })
            .is_err()
        );
        assert_eq!(acc.finish().runs, 0);
    }

    #[test]
    fn unanswered_samples_are_left_out_of_the_windows() {
        // Exact where it answers (100 N at 53°), no answer (NaN) on 120..150.
        let r = run((60.0, 80.0), (60.0, 80.0), 200);
        let (mut ex, mut ey) = (r[2].clone(), r[3].clone());
        for k in 120..150 {
            (ex[k], ey[k]) = (f32::NAN, f32::NAN);
        }
        let m = score(&[[r[0].clone(), r[1].clone(), ex, ey]]);
        assert_eq!(m.windows, 2);
        assert_eq!(m.extra.direction_windows, Some(2));
        assert!(m.extra.vector_window_max_err_n.unwrap() < 1e-4, "{m:?}");
    }
}
