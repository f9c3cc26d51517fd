//! `trainer search`: a grid of architectures and learning rates, trials as independent units
//! of work (`--trial i/N` runs every trial k with k mod N = i, so a cluster can run them as an
//! array job), one result file per trial, merged by `--collect` with the Pareto front of
//! validation loss against compute.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::config::TrainConfig;

/// The reference work's grid: hidden 80–152 step 24, layers 1–3, learning rate 0.001–0.003.
pub const REFERENCE_HIDDEN: [usize; 4] = [80, 104, 128, 152];
/// Smaller models for the robot's shared CPU.
pub const SMALL_HIDDEN: [usize; 4] = [16, 24, 32, 48];
/// Layers of the grid.
pub const LAYERS: [usize; 3] = [1, 2, 3];
/// Learning rates of the grid.
pub const LEARNING_RATES: [f64; 3] = [0.001, 0.002, 0.003];

/// Which hidden sizes to search.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Grid {
    /// Hidden 16, 24, 32, 48.
    Small,
    /// Hidden 80, 104, 128, 152 (the reference grid).
    Reference,
    /// Both.
    All,
}

impl Grid {
    /// The names it parses from (`--grid`).
    pub const NAMES: &'static [&'static str] = &["small", "reference", "all"];
}

impl std::str::FromStr for Grid {
    type Err = pushsense_shared::UnknownName;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        pushsense_shared::by_name(s, Self::NAMES, &[Grid::Small, Grid::Reference, Grid::All])
    }
}

/// One grid point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Trial {
    /// Index in the grid.
    pub index: usize,
    /// Hidden units.
    pub hidden: usize,
    /// Layers.
    pub layers: usize,
    /// Learning rate.
    pub learning_rate: f64,
}

/// Every trial of `grid`, in a fixed order.
pub fn trials(grid: Grid) -> Vec<Trial> {
    let hidden: Vec<usize> = match grid {
        Grid::Small => SMALL_HIDDEN.to_vec(),
        Grid::Reference => REFERENCE_HIDDEN.to_vec(),
        Grid::All => SMALL_HIDDEN
            .iter()
            .chain(&REFERENCE_HIDDEN)
            .copied()
            .collect(),
    };
    let mut out = Vec::new();
    for &h in &hidden {
        for &layers in &LAYERS {
            for &learning_rate in &LEARNING_RATES {
                out.push(Trial {
                    index: out.len(),
                    hidden: h,
                    layers,
                    learning_rate,
                });
            }
        }
    }
    out
}

impl Trial {
    /// `base` with this trial's architecture and learning rate.
    pub fn config(&self, base: &TrainConfig) -> TrainConfig {
        TrainConfig {
            hidden: self.hidden,
            layers: self.layers,
            learning_rate: self.learning_rate,
            ..base.clone()
        }
    }

    /// The result file of this trial in `dir`.
    pub fn result_path(&self, dir: &Path) -> PathBuf {
        dir.join(format!("trial-{:03}.json", self.index))
    }
}

/// `i/N`: this worker's share of the trials.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Share {
    /// Worker index, 0-based.
    pub index: usize,
    /// Workers.
    pub count: usize,
}

impl std::str::FromStr for Share {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("'{s}': expected i/N with 0 ≤ i < N, e.g. 0/4");
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let index: usize = i.trim().parse().map_err(|_| bad())?;
        let count: usize = n.trim().parse().map_err(|_| bad())?;
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Share { index, count })
    }
}

impl Share {
    /// Whether trial `k` is this worker's.
    pub fn owns(&self, k: usize) -> bool {
        k % self.count == self.index
    }
}

/// What a trial found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialResult {
    /// The grid point.
    pub trial: Trial,
    /// Best validation loss (normalised MSE).
    pub val_loss: f64,
    /// Epochs trained.
    pub epochs: usize,
    /// Training wall time, s.
    pub train_seconds: f64,
    /// Multiply-accumulates per step.
    pub macs_per_step: usize,
    /// Fixed-point µs per step on the validation runs (one thread, this machine).
    pub fixed_us_per_step: f64,
    /// Fixed-point window RMSE on the validation runs, N.
    pub fixed_window_rmse_n: f64,
}

/// Why the collected results could not be read.
#[derive(Debug)]
pub enum CollectError {
    /// The directory or a file could not be read.
    Io {
        /// The path.
        path: PathBuf,
        /// The OS's reason.
        source: std::io::Error,
    },
    /// A result file is not a trial result.
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message.
        reason: String,
    },
}

impl fmt::Display for CollectError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CollectError::Io { path, source } => write!(f, "{}: {source}", path.display()),
            CollectError::Parse { path, reason } => write!(f, "{}: {reason}", path.display()),
        }
    }
}

impl core::error::Error for CollectError {}

/// Whether `name` is a trial's result file, `trial-NNN.json` (not a running trial's
/// `trial-NNN.checkpoint.json`).
fn is_result_file(name: &str) -> bool {
    name.strip_prefix("trial-")
        .and_then(|n| n.strip_suffix(".json"))
        .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
}

/// Every trial result (`trial-NNN.json`) in `dir`, by trial index; the checkpoints of
/// trials still running or interrupted are left out.
pub fn collect(dir: &Path) -> Result<Vec<TrialResult>, CollectError> {
    let io = |path: &Path| {
        let path = path.to_owned();
        move |source| CollectError::Io { path, source }
    };
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io(dir))? {
        let path = entry.map_err(io(dir))?.path();
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned());
        if !name.is_some_and(|n| is_result_file(&n)) {
            continue;
        }
        let bytes = std::fs::read(&path).map_err(io(&path))?;
        let r: TrialResult = serde_json::from_slice(&bytes).map_err(|e| CollectError::Parse {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        out.push(r);
    }
    out.sort_by_key(|r| r.trial.index);
    Ok(out)
}

/// Indices of the results no other result beats in both validation loss and `cost`
/// (lower is better for both), sorted by cost.
pub fn pareto(results: &[TrialResult], cost: impl Fn(&TrialResult) -> f64) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..results.len()).collect();
    idx.sort_by(|&a, &b| {
        cost(&results[a])
            .total_cmp(&cost(&results[b]))
            .then(results[a].val_loss.total_cmp(&results[b].val_loss))
    });
    let mut front = Vec::new();
    let mut best = f64::INFINITY;
    for i in idx {
        if results[i].val_loss < best {
            best = results[i].val_loss;
            front.push(i);
        }
    }
    front
}

/// The results table and both Pareto fronts as Markdown.
pub fn markdown(results: &[TrialResult]) -> String {
    let row = |r: &TrialResult| {
        format!(
            "| {} | {} | {} | {} | {:.4e} | {:.3} | {} | {:.2} | {} |\n",
            r.trial.index,
            r.trial.hidden,
            r.trial.layers,
            r.trial.learning_rate,
            r.val_loss,
            r.fixed_window_rmse_n,
            r.macs_per_step,
            r.fixed_us_per_step,
            r.epochs
        )
    };
    let head = "| trial | hidden | layers | lr | val loss | fixed window RMSE (N) | MACs/step | fixed µs/step | epochs |\n|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n";
    let mut s = format!("## All trials ({})\n\n{head}", results.len());
    for r in results {
        s.push_str(&row(r));
    }
    for (name, front) in [
        ("MACs per step", pareto(results, |r| r.macs_per_step as f64)),
        (
            "fixed-point µs per step",
            pareto(results, |r| r.fixed_us_per_step),
        ),
    ] {
        s.push_str(&format!(
            "\n## Pareto front: validation loss vs {name}\n\n{head}"
        ));
        for i in front {
            s.push_str(&row(&results[i]));
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn result(index: usize, val_loss: f64, macs: usize, us: f64) -> TrialResult {
        TrialResult {
            trial: Trial {
                index,
                hidden: 16,
                layers: 1,
                learning_rate: 0.001,
            },
            val_loss,
            epochs: 1,
            train_seconds: 1.0,
            macs_per_step: macs,
            fixed_us_per_step: us,
            fixed_window_rmse_n: 1.0,
        }
    }

    #[test]
    fn grid_has_every_point_once() {
        assert_eq!(trials(Grid::Reference).len(), 36);
        let all = trials(Grid::All);
        assert_eq!(all.len(), 72);
        assert!(all.iter().enumerate().all(|(k, t)| t.index == k));
        assert_eq!(all[0].hidden, 16);
        assert_eq!(all[71].hidden, 152);
    }

    #[test]
    fn only_result_files_are_collected() {
        assert!(is_result_file("trial-007.json") && is_result_file("trial-123.json"));
        for name in [
            "trial-007.checkpoint.json",
            "trial-.json",
            "trial-7.json.tmp",
            "summary.md",
        ] {
            assert!(!is_result_file(name), "{name}");
        }
    }

    #[test]
    fn shares_partition_the_trials() {
        let s: Share = "1/3".parse().unwrap();
        assert_eq!((0..9).filter(|&k| s.owns(k)).collect::<Vec<_>>(), [1, 4, 7]);
        assert!("3/3".parse::<Share>().is_err());
        assert!("x".parse::<Share>().is_err());
        assert!("0/0".parse::<Share>().is_err());
    }

    #[test]
    fn pareto_front_keeps_only_undominated() {
        let r = [
            result(0, 0.010, 1000, 1.0),
            result(1, 0.020, 500, 0.5),
            result(2, 0.015, 2000, 2.0), // dominated by 0
            result(3, 0.005, 8000, 5.0),
            result(4, 0.030, 600, 0.6), // dominated by 1
        ];
        assert_eq!(pareto(&r, |t| t.macs_per_step as f64), [1, 0, 3]);
        assert!(markdown(&r).contains("Pareto front"));
    }
}
