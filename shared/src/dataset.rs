//! The dataset manifest schema (`manifest.json` of a `drive-sim generate` dataset).
//!
//! A dataset is a directory with this manifest and one `.npy` array per entry of
//! [`DatasetManifest::arrays`] (little-endian `float32`, C order, shape
//! `[runs, samples_per_run, channels]`). The manifest says what every channel is, in which
//! unit, at which sample rate, and how every run was drawn (its seed and scenario parameters),
//! so a dataset is self-describing and reproducible.

use serde::{Deserialize, Serialize};
use std::string::String;
use std::vec::Vec;

/// The value of [`DatasetManifest::format`].
pub const DATASET_FORMAT: &str = "pushsense-dataset";
/// The manifest format version this crate reads and writes; bumped on any incompatible change.
pub const DATASET_VERSION: u32 = 1;
/// The manifest's file name inside a dataset directory.
pub const MANIFEST_FILE: &str = "manifest.json";

/// The manifest of a dataset directory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetManifest {
    /// Always [`DATASET_FORMAT`].
    pub format: String,
    /// [`DATASET_VERSION`] of the writer.
    pub version: u32,
    /// The program and version that wrote the dataset (e.g. `drive-sim 0.1.0`).
    pub generator: String,
    /// Samples per second of every array.
    pub sample_rate_hz: f64,
    /// Samples in every run (the second dimension of every array).
    pub samples_per_run: usize,
    /// Number of runs (the first dimension of every array).
    pub runs: usize,
    /// `"mean"`: sample k is the mean over `[k/fs, (k+1)/fs)`; `"instantaneous"`: the value at
    /// `t = (k+1)/fs`.
    pub sampling: String,
    /// Simulator fidelity (`"switching"` or `"averaged"`).
    pub fidelity: String,
    /// Integrator step in seconds.
    pub step_s: f64,
    /// Settling time simulated (and discarded) before sample 0, in seconds.
    pub settle_s: f64,
    /// The family seed; run seeds are derived from it and the run index.
    pub seed: u64,
    /// The scenario file text the dataset was generated from.
    pub scenario_toml: String,
    /// The arrays (files) of the dataset.
    pub arrays: Vec<ArrayInfo>,
    /// Every drive (plant and controller) parameter, by name with its unit in the name.
    pub drive: Vec<NamedValue>,
    /// The parameters each run was simulated with, in run order.
    pub run_parameters: Vec<RunParameters>,
}

/// One `.npy` array of a dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArrayInfo {
    /// Short name (`"inputs"`, `"truth"`).
    pub name: String,
    /// File name relative to the dataset directory.
    pub file: String,
    /// numpy dtype string, `"<f4"`.
    pub dtype: String,
    /// `[runs, samples_per_run, channels]`.
    pub shape: Vec<usize>,
    /// The channels along the last axis, in order.
    pub channels: Vec<Channel>,
}

/// One channel (last-axis entry) of an array.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Channel {
    /// Channel name with its unit as suffix (`dc_current_a`).
    pub name: String,
    /// SI unit symbol (`A`, `V`, `rpm`, `N`, `N*m`).
    pub unit: String,
    /// What the channel is.
    pub description: String,
}

/// A named number (a drive parameter).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NamedValue {
    /// Parameter name with its unit as suffix.
    pub name: String,
    /// Its value.
    pub value: f64,
}

/// A speed reference change: a step, or a linear ramp when `ramp_s` > 0.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpeedStep {
    /// When the reference starts to change, seconds from sample 0.
    pub t_s: f64,
    /// The new reference in rpm.
    pub rpm: f64,
    /// How long the reference takes to get there, s (0: a step). Omitted from the manifest
    /// when 0, so step-only datasets keep their bytes.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub ramp_s: f64,
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

/// A push: a trapezoid of external force along the wheel's direction of travel.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Push {
    /// Start of the rising ramp, seconds from sample 0.
    pub start_s: f64,
    /// From the start of the rise to the end of the fall, seconds.
    pub duration_s: f64,
    /// Force of the flat top in newtons.
    pub peak_n: f64,
    /// Length of each ramp (up and down), seconds.
    pub rise_s: f64,
}

/// Everything drawn for one run of a scenario family.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunParameters {
    /// Run index in the family (row of every array).
    pub index: usize,
    /// The run's seed, derived from the family seed and `index`.
    pub seed: u64,
    /// Speed reference and initial speed in rpm.
    pub initial_rpm: f64,
    /// Initial electrical rotor angle in turns (`[0, 1)`).
    pub initial_angle_turns: f64,
    /// Speed reference steps, sorted by time.
    pub speed_steps: Vec<SpeedStep>,
    /// Pushes (their forces add up).
    pub pushes: Vec<Push>,
    /// Linear friction in N·m per rad/s.
    pub linear_nm_per_rad_s: f64,
    /// Quadratic friction in N·m per (rad/s)².
    pub quadratic_nm_per_rad_s2: f64,
    /// Standard deviation of the noise torque in N·m.
    pub noise_std_nm: f64,
    /// Bandwidth of the noise torque's first-order low-pass in Hz (0: white at the control
    /// rate).
    pub noise_bandwidth_hz: f64,
    /// `true`: the label is external force + noise torque / radius.
    pub include_noise: bool,
}
