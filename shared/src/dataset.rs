//! Datasets (feature `std`): the manifest schema, the channel schema and the reader.
//!
//! A dataset is a directory with a [`MANIFEST_FILE`] and one `.npy` array per entry of
//! [`DatasetManifest::arrays`] (little-endian `float32`, C order, shape
//! `[runs, samples_per_run, channels]`): [`INPUTS_FILE`] with the [`INPUT_CHANNELS`] and
//! [`TRUTH_FILE`] with the [`TRUTH_CHANNELS`], and in a recorded dataset [`FLAGS_FILE`] with
//! [`FLAGS_CHANNELS`] (each sample's drive flags: a `STALE` or `DRIVE_FAULT` sample is kept,
//! flagged, not dropped — the trainer masks it). The manifest says what every channel is, in
//! which unit, at which sample rate, and how every run was drawn (its seed and scenario
//! parameters), so a dataset is self-describing and reproducible. `drive-sim generate` writes
//! datasets; [`Dataset::open`] reads and checks them, and [`Dataset::motor_channel`] /
//! [`Dataset::truth`] are the one mapping of a row onto the messages.

use std::fmt;
use std::fs;
use std::path::{Path, PathBuf};

use crate::messages::{MAX_MOTOR_CHANNELS, MotorChannel, MotorSample, Truth, motor_flags};
use crate::npy;
use crate::robot::{
    ROBOT_TRUTH_CHANNELS, RobotManifest, imu_of_row, module_channels_of_row, robot_flags_channels,
    robot_input_channels, robot_input_channels_without_imu,
};

use serde::{Deserialize, Serialize};

/// The value of [`DatasetManifest::format`].
pub const DATASET_FORMAT: &str = "pushsense-dataset";
/// The manifest format version this crate reads and writes; bumped on any incompatible change.
pub const DATASET_VERSION: u32 = 1;
/// The manifest's file name inside a dataset directory.
pub const MANIFEST_FILE: &str = "manifest.json";
/// File name of the inputs array.
pub const INPUTS_FILE: &str = "inputs.npy";
/// File name of the ground-truth array.
pub const TRUTH_FILE: &str = "truth.npy";
/// File name of the per-sample drive flags array (optional; absent: every sample's flags 0).
pub const FLAGS_FILE: &str = "flags.npy";
/// The `fidelity` (and `sampling`) of a dataset recorded from a live drive rather than
/// simulated (`pushsense record`): it has no `run_parameters` (nothing was drawn).
pub const RECORDED: &str = "recorded";

/// One channel of the schema: name (unit as suffix), SI unit symbol, what it is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChannelSpec {
    /// Channel name with its unit as suffix (`dc_current_a`).
    pub name: &'static str,
    /// SI unit symbol.
    pub unit: &'static str,
    /// What the channel is.
    pub description: &'static str,
}

impl ChannelSpec {
    /// The manifest entry of this channel.
    pub fn to_channel(self) -> Channel {
        Channel {
            name: self.name.into(),
            unit: self.unit.into(),
            description: self.description.into(),
        }
    }
}

/// The input channels (`inputs.npy`), in order: the fields of a [`MotorChannel`].
pub const INPUT_CHANNELS: [ChannelSpec; 4] = [
    ChannelSpec {
        name: "dc_current_a",
        unit: "A",
        description: "DC-link current: inverter input current (positive-rail devices)",
    },
    ChannelSpec {
        name: "dc_voltage_v",
        unit: "V",
        description: "DC-link capacitor voltage",
    },
    ChannelSpec {
        name: "speed_rpm",
        unit: "rpm",
        description: "rotor speed",
    },
    ChannelSpec {
        name: "motor_current_a",
        unit: "A",
        description: "motor current: half the sum of the phase current magnitudes",
    },
];

/// The channel of [`FLAGS_FILE`]: [`MotorChannel::flags`] (stored as a float, exact for the
/// flag bits).
pub const FLAGS_CHANNELS: [ChannelSpec; 1] = [ChannelSpec {
    name: "motor_flags",
    unit: "",
    description: "the drive's motor_flags bits of the sample (DRIVE_FAULT 1, STALE 2, REPLAYED 4, SIMULATED 8, FIELD_ORIENTED 16)",
}];

/// The ground-truth channels (`truth.npy`), in order: the fields of a [`Truth`].
pub const TRUTH_CHANNELS: [ChannelSpec; 4] = [
    ChannelSpec {
        name: "external_force_n",
        unit: "N",
        description: "external push force",
    },
    ChannelSpec {
        name: "load_torque_nm",
        unit: "N*m",
        description: "total shaft load torque: push + friction + noise",
    },
    ChannelSpec {
        name: "noise_torque_nm",
        unit: "N*m",
        description: "random noise torque",
    },
    ChannelSpec {
        name: "label_n",
        unit: "N",
        description: "training label: external force, plus noise torque / radius when labelled",
    },
];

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
    /// The parameters each run was simulated with, in run order (empty for a robot
    /// dataset, whose runs are in `robot`).
    pub run_parameters: Vec<RunParameters>,
    /// A robot dataset's robot and runs ([`crate::robot`]); absent for a single motor.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<RobotManifest>,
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

impl NamedValue {
    /// The named values of (name, value) pairs, in order (a drive's or a robot's
    /// `named_values()`).
    pub fn list<N: Into<String>>(pairs: impl IntoIterator<Item = (N, f64)>) -> Vec<Self> {
        pairs
            .into_iter()
            .map(|(name, value)| Self {
                name: name.into(),
                value,
            })
            .collect()
    }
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

/// Why a dataset could not be opened or written; every variant names the file.
#[derive(Debug)]
pub enum DatasetError {
    /// The directory to write exists already (a dataset is never overwritten).
    Exists(PathBuf),
    /// A file could not be read or written.
    Io {
        /// The file.
        path: PathBuf,
        /// The OS's reason.
        source: std::io::Error,
    },
    /// `manifest.json` is not valid JSON of the manifest schema, or is inconsistent.
    Manifest {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The manifest's format or version is not the one this reader knows.
    Version {
        /// The file.
        path: PathBuf,
        /// What it says.
        found: String,
    },
    /// An array file does not match the manifest (wrong shape, dtype, length, not `.npy`).
    Array {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

impl fmt::Display for DatasetError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DatasetError::Exists(path) => {
                write!(
                    f,
                    "{} exists; a dataset is never overwritten",
                    path.display()
                )
            }
            DatasetError::Io { path, source } => write!(f, "{}: {source}", path.display()),
            DatasetError::Manifest { path, reason } => write!(f, "{}: {reason}", path.display()),
            DatasetError::Version { path, found } => write!(
                f,
                "{}: {found}; this reader knows format '{DATASET_FORMAT}' version {DATASET_VERSION}",
                path.display()
            ),
            DatasetError::Array { path, reason } => write!(f, "{}: {reason}", path.display()),
        }
    }
}

impl core::error::Error for DatasetError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            DatasetError::Io { source, .. } => Some(source),
            _ => None,
        }
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> DatasetError + '_ {
    move |source| DatasetError::Io {
        path: path.to_owned(),
        source,
    }
}

/// A dataset being written: [`DatasetWriter::begin`] creates the temporary directory beside
/// `out` at once (an existing `out` is [`DatasetError::Exists`]), [`DatasetWriter::finish`]
/// fills it and renames it to `out`; dropped unfinished (an error, a cancelled simulation) it
/// removes the temporary directory, so nothing is ever left half-written.
#[derive(Debug)]
pub struct DatasetWriter {
    tmp: PathBuf,
    out: PathBuf,
    done: bool,
}

impl DatasetWriter {
    /// Creates the temporary directory for `out`.
    pub fn begin(out: &Path) -> Result<Self, DatasetError> {
        if out.exists() {
            return Err(DatasetError::Exists(out.to_owned()));
        }
        let name = out
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "dataset".into());
        let tmp = out.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
        if let Some(parent) = tmp.parent().filter(|p| !p.as_os_str().is_empty()) {
            fs::create_dir_all(parent).map_err(io(parent))?;
        }
        fs::create_dir(&tmp).map_err(io(&tmp))?;
        Ok(Self {
            tmp,
            out: out.to_owned(),
            done: false,
        })
    }

    /// Writes the arrays (`flags` as [`FLAGS_FILE`] when given) and the manifest and renames
    /// the directory to `out`.
    pub fn finish(
        mut self,
        inputs: &Array3,
        truth: &Array3,
        flags: Option<&Array3>,
        manifest: &DatasetManifest,
    ) -> Result<(), DatasetError> {
        let arrays = [
            (INPUTS_FILE, Some(inputs)),
            (TRUTH_FILE, Some(truth)),
            (FLAGS_FILE, flags),
        ];
        for (file, array) in arrays.into_iter().filter_map(|(f, a)| Some((f, a?))) {
            let path = self.tmp.join(file);
            let f = fs::File::create(&path).map_err(io(&path))?;
            npy::write_f32(std::io::BufWriter::new(f), &array.shape, &array.data)
                .map_err(io(&path))?;
        }
        let path = self.tmp.join(MANIFEST_FILE);
        let mut json = serde_json::to_vec_pretty(manifest).map_err(|e| DatasetError::Manifest {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        json.push(b'\n');
        fs::write(&path, json).map_err(io(&path))?;
        fs::rename(&self.tmp, &self.out).map_err(io(&self.out))?;
        self.done = true;
        Ok(())
    }
}

impl Drop for DatasetWriter {
    fn drop(&mut self) {
        if !self.done {
            let _ = fs::remove_dir_all(&self.tmp);
        }
    }
}

/// A `[runs, samples, channels]` float32 array in memory.
#[derive(Debug, Clone, PartialEq)]
pub struct Array3 {
    /// `[runs, samples, channels]`.
    pub shape: [usize; 3],
    /// Values in C order.
    pub data: Vec<f32>,
}

impl Array3 {
    /// Zeros of `shape`.
    pub fn zeros(shape: [usize; 3]) -> Self {
        Self {
            shape,
            data: vec![0.0; shape.iter().product()],
        }
    }

    /// The value at (run, sample, channel).
    pub fn get(&self, run: usize, sample: usize, channel: usize) -> f32 {
        self.data[(run * self.shape[1] + sample) * self.shape[2] + channel]
    }

    /// The channels of one (run, sample).
    pub fn row(&self, run: usize, sample: usize) -> &[f32] {
        let c = self.shape[2];
        let at = (run * self.shape[1] + sample) * c;
        &self.data[at..at + c]
    }
}

/// An opened dataset: manifest and arrays, checked against each other and the schema.
#[derive(Debug, Clone)]
pub struct Dataset {
    /// The directory.
    pub dir: PathBuf,
    /// The manifest.
    pub manifest: DatasetManifest,
    /// `inputs.npy`: [`INPUT_CHANNELS`].
    pub inputs: Array3,
    /// `truth.npy`: [`TRUTH_CHANNELS`].
    pub truth: Array3,
    /// [`FLAGS_FILE`], when the dataset has one: [`FLAGS_CHANNELS`].
    pub flags: Option<Array3>,
    /// The drive's kind as [`motor_flags`] bits, given to every sample: `FIELD_ORIENTED`
    /// when the manifest describes a field-oriented drive ([`drive_kind_flags`]).
    pub drive_flags: u32,
}

/// The [`motor_flags::FIELD_ORIENTED`] bit when the manifest parameters `parameters` describe
/// a field-oriented drive — drive-sim lists a `foc` drive's own parameters as `foc.…`
/// (`{prefix}foc.…` in a robot's, `prefix` being `drive.` or `steer.`) — and 0 otherwise (a
/// six-step drive, or a recording, whose samples carry their own flags).
pub fn drive_kind_flags(parameters: &[NamedValue], prefix: &str) -> u32 {
    let foc = parameters.iter().any(|p| {
        p.name
            .strip_prefix(prefix)
            .is_some_and(|name| name.starts_with("foc."))
    });
    if foc { motor_flags::FIELD_ORIENTED } else { 0 }
}

impl Dataset {
    /// Opens the single-motor dataset `dir`: checks the manifest's format and version, that
    /// its arrays carry exactly the schema's channels, and that every array's file is a
    /// `<f4` C-order `.npy` of the shape the manifest states; errors name the file (and the
    /// channel). A robot dataset is refused ([`RobotDataset::open`] reads it).
    pub fn open(dir: &Path) -> Result<Self, DatasetError> {
        let (path, manifest) = read_manifest(dir)?;
        if let Some(robot) = &manifest.robot {
            return Err(DatasetError::Manifest {
                path,
                reason: format!(
                    "a robot dataset ({} swerve modules); this reads single-motor datasets",
                    robot.modules
                ),
            });
        }
        let recorded = manifest.fidelity == RECORDED && manifest.run_parameters.is_empty();
        if manifest.run_parameters.len() != manifest.runs && !recorded {
            return Err(DatasetError::Manifest {
                path,
                reason: format!(
                    "{} run_parameters for {} runs",
                    manifest.run_parameters.len(),
                    manifest.runs
                ),
            });
        }
        let names = |specs: &[ChannelSpec]| -> Vec<String> {
            specs.iter().map(|c| c.name.to_owned()).collect()
        };
        let inputs = load_array(dir, &path, &manifest, "inputs", &names(&INPUT_CHANNELS))?;
        let truth = load_array(dir, &path, &manifest, "truth", &names(&TRUTH_CHANNELS))?;
        let flags = load_flags(dir, &path, &manifest, &names(&FLAGS_CHANNELS))?;
        Ok(Self {
            dir: dir.to_owned(),
            drive_flags: drive_kind_flags(&manifest.drive, ""),
            manifest,
            inputs,
            truth,
            flags,
        })
    }

    /// Column of the input channel named `name` ([`INPUT_CHANNELS`]).
    pub fn input_channel(&self, name: &str) -> Option<usize> {
        INPUT_CHANNELS.iter().position(|c| c.name == name)
    }

    /// Column of the truth channel named `name` ([`TRUTH_CHANNELS`]).
    pub fn truth_channel(&self, name: &str) -> Option<usize> {
        TRUTH_CHANNELS.iter().position(|c| c.name == name)
    }

    /// Runs in the dataset.
    pub fn runs(&self) -> usize {
        self.manifest.runs
    }

    /// Samples per run.
    pub fn samples_per_run(&self) -> usize {
        self.manifest.samples_per_run
    }

    /// The sample period, ns (rounded).
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.manifest.sample_rate_hz).round() as u64
    }

    /// Row `sample` of run `run` as the drive's [`MotorChannel`], with its flags from
    /// [`FLAGS_FILE`] (0 without one) and the drive's kind ([`Self::drive_flags`]).
    pub fn motor_channel(&self, run: usize, sample: usize) -> MotorChannel {
        MotorChannel {
            flags: self.drive_flags
                | self
                    .flags
                    .as_ref()
                    .map_or(0, |f| f.get(run, sample, 0) as u32),
            ..channel_of_row(self.inputs.row(run, sample))
        }
    }

    /// Row `sample` of run `run` as a replay publishes it: flagged `REPLAYED | SIMULATED` and
    /// with its drive's kind (`FIELD_ORIENTED`), the recorded `STALE`/`DRIVE_FAULT` bits not
    /// carried over.
    pub fn replayed_channel(&self, run: usize, sample: usize) -> MotorChannel {
        let c = self.motor_channel(run, sample);
        MotorChannel {
            flags: motor_flags::REPLAYED
                | motor_flags::SIMULATED
                | c.flags & motor_flags::FIELD_ORIENTED,
            ..c
        }
    }

    /// Row `sample` of run `run` of the truth array.
    pub fn truth(&self, run: usize, sample: usize) -> Truth {
        truth_of_row(self.truth.row(run, sample))
    }
}

/// Reads and checks the manifest of `dir` (format, version, sample rate); returns its path
/// and contents.
/// The manifest of the dataset `dir` (checked as by [`Dataset::open`], arrays not read): to
/// tell a robot dataset (`robot` section) from a single-motor one before opening it.
pub fn manifest(dir: &Path) -> Result<DatasetManifest, DatasetError> {
    read_manifest(dir).map(|(_, m)| m)
}

fn read_manifest(dir: &Path) -> Result<(PathBuf, DatasetManifest), DatasetError> {
    let path = dir.join(MANIFEST_FILE);
    let text = fs::read_to_string(&path).map_err(io(&path))?;
    let manifest = parse_manifest(&text, &path)?;
    Ok((path, manifest))
}

/// Parses and checks (format, version, sample rate) the manifest `text` read from `path`
/// (which errors name).
pub fn parse_manifest(text: &str, path: &Path) -> Result<DatasetManifest, DatasetError> {
    let path = path.to_owned();
    let manifest: DatasetManifest =
        serde_json::from_str(text).map_err(|e| DatasetError::Manifest {
            path: path.clone(),
            reason: e.to_string(),
        })?;
    if manifest.format != DATASET_FORMAT || manifest.version != DATASET_VERSION {
        return Err(DatasetError::Version {
            path,
            found: format!("format '{}' version {}", manifest.format, manifest.version),
        });
    }
    if !(manifest.sample_rate_hz.is_finite() && manifest.sample_rate_hz > 0.0) {
        return Err(DatasetError::Manifest {
            path,
            reason: format!(
                "sample_rate_hz {} is not a positive number",
                manifest.sample_rate_hz
            ),
        });
    }
    Ok(manifest)
}

/// Loads the manifest's optional `flags` array (channels `expected`) and checks that every
/// value is a bit set.
fn load_flags(
    dir: &Path,
    path: &Path,
    manifest: &DatasetManifest,
    expected: &[String],
) -> Result<Option<Array3>, DatasetError> {
    if !manifest.arrays.iter().any(|a| a.name == "flags") {
        return Ok(None);
    }
    let flags = load_array(dir, path, manifest, "flags", expected)?;
    let bit_set = |v: f32| (0.0..=u32::MAX as f32).contains(&v) && v.fract() == 0.0;
    let per_sample = expected.len().max(1);
    if let Some((k, v)) = flags.data.iter().enumerate().find(|&(_, &v)| !bit_set(v)) {
        let (sample, channel) = (k / per_sample, k % per_sample);
        let (run, sample) = (
            sample / manifest.samples_per_run,
            sample % manifest.samples_per_run,
        );
        return Err(DatasetError::Array {
            path: dir.join(FLAGS_FILE),
            reason: format!(
                "run {run} sample {sample} channel '{}': flags {v} are not a bit set",
                expected[channel]
            ),
        });
    }
    Ok(Some(flags))
}

/// Loads the array `name` of the manifest at `path`, checking that it carries exactly the
/// channels `expected` and the manifest's shape.
fn load_array(
    dir: &Path,
    path: &Path,
    manifest: &DatasetManifest,
    name: &str,
    expected: &[String],
) -> Result<Array3, DatasetError> {
    let bad_manifest = |reason: String| DatasetError::Manifest {
        path: path.to_owned(),
        reason,
    };
    let info = manifest
        .arrays
        .iter()
        .find(|a| a.name == name)
        .ok_or_else(|| bad_manifest(format!("no array named '{name}'")))?;
    let want = [manifest.runs, manifest.samples_per_run, expected.len()];
    if info.shape != want || info.channels.len() != expected.len() {
        return Err(bad_manifest(format!(
            "array '{name}' has shape {:?} and {} channels, expected {want:?}",
            info.shape,
            info.channels.len()
        )));
    }
    for (k, (found, spec)) in info.channels.iter().zip(expected).enumerate() {
        if &found.name != spec {
            return Err(bad_manifest(format!(
                "array '{name}' channel {k} is '{}', the schema's is '{spec}'",
                found.name
            )));
        }
    }
    let file = dir.join(&info.file);
    let bad = |reason: String| DatasetError::Array {
        path: file.clone(),
        reason,
    };
    let bytes = fs::read(&file).map_err(io(&file))?;
    let (shape, data) = npy::read_f32(&bytes).map_err(|e| bad(e.to_string()))?;
    if shape != want {
        return Err(bad(format!("shape {shape:?}, the manifest says {want:?}")));
    }
    Ok(Array3 { shape: want, data })
}

/// An opened robot dataset ([`crate::robot`]): manifest (with its `robot` section) and
/// arrays, checked against each other and the robot schema.
#[derive(Debug, Clone)]
pub struct RobotDataset {
    /// The directory.
    pub dir: PathBuf,
    /// The manifest.
    pub manifest: DatasetManifest,
    /// `inputs.npy`: [`robot_input_channels`] of the manifest's module count (without the IMU's
    /// for a dataset written before it was modelled).
    pub inputs: Array3,
    /// `truth.npy`: [`ROBOT_TRUTH_CHANNELS`].
    pub truth: Array3,
    /// [`FLAGS_FILE`], when the dataset has one (a recording): [`robot_flags_channels`].
    pub flags: Option<Array3>,
    /// The kind of the drive and of the steer motors' drives as [`motor_flags`] bits
    /// ([`drive_kind_flags`] of the robot's `drive.` and `steer.` parameters), in
    /// [`crate::MotorRole`] order.
    pub role_flags: [u32; 2],
}

impl RobotDataset {
    /// Opens the robot dataset `dir` (checks as [`Dataset::open`]); a single-motor dataset
    /// is refused.
    pub fn open(dir: &Path) -> Result<Self, DatasetError> {
        let (path, manifest) = read_manifest(dir)?;
        let bad = |reason: String| DatasetError::Manifest {
            path: path.clone(),
            reason,
        };
        let robot = manifest.robot.as_ref().ok_or_else(|| {
            bad("a single-motor dataset (no robot section); this reads robot datasets".into())
        })?;
        let recorded = manifest.fidelity == RECORDED && robot.runs.is_empty();
        if recorded {
            if !robot.mass_kg.is_some_and(|kg| kg.is_finite() && kg > 0.0) {
                return Err(bad(format!(
                    "robot.mass_kg is {:?}: a recording needs its robot's mass (a positive \
                     number of kg)",
                    robot.mass_kg
                )));
            }
        } else if robot.runs.len() != manifest.runs {
            return Err(bad(format!(
                "robot.runs has {} entries for {} runs",
                robot.runs.len(),
                manifest.runs
            )));
        }
        // A dataset written before the IMU was modelled has its channels up to the command.
        let written = manifest.arrays.iter().find(|a| a.name == "inputs");
        let without_imu = robot_input_channels_without_imu(robot.modules);
        let layout = match written {
            Some(a) if a.channels.len() == without_imu.len() => without_imu,
            _ => robot_input_channels(robot.modules),
        };
        let inputs: Vec<String> = layout.into_iter().map(|c| c.name).collect();
        let truth: Vec<String> = ROBOT_TRUTH_CHANNELS
            .iter()
            .map(|c| c.name.to_owned())
            .collect();
        let flag_names: Vec<String> = robot_flags_channels(robot.modules)
            .into_iter()
            .map(|c| c.name)
            .collect();
        let inputs = load_array(dir, &path, &manifest, "inputs", &inputs)?;
        let truth = load_array(dir, &path, &manifest, "truth", &truth)?;
        let flags = load_flags(dir, &path, &manifest, &flag_names)?;
        let role_flags = ["drive.", "steer."].map(|p| drive_kind_flags(&robot.parameters, p));
        Ok(Self {
            dir: dir.to_owned(),
            manifest,
            inputs,
            truth,
            flags,
            role_flags,
        })
    }

    /// Row `sample` of run `run` as the [`MotorSample`] the runtime would receive (sequence
    /// and time 0), each channel flagged with its drive's kind ([`Self::role_flags`]) and
    /// its recorded flags ([`Self::flags`]).
    pub fn sample(&self, run: usize, sample: usize) -> MotorSample {
        let row = self.inputs.row(run, sample);
        let modules = self.robot().modules.min(MAX_MOTOR_CHANNELS / 2);
        let mut channels = [MotorChannel::default(); MAX_MOTOR_CHANNELS];
        for module in 0..modules {
            // module_channels_of_row gives the drive, then the steer: MotorRole order.
            for (role, channel) in module_channels_of_row(row, module).into_iter().enumerate() {
                let index = 2 * module + role;
                let recorded = self
                    .flags
                    .as_ref()
                    .map_or(0, |f| f.get(run, sample, index) as u32);
                channels[index] = MotorChannel {
                    flags: self.role_flags[role] | recorded,
                    ..channel
                };
            }
        }
        MotorSample::robot(0, 0, &channels[..2 * modules]).with_imu(imu_of_row(row, modules))
    }

    /// The mass of run `run`'s robot, kg: drawn for a simulated run, the recorded robot's
    /// ([`RobotManifest::mass_kg`]) for a recording.
    pub fn mass_kg(&self, run: usize) -> f64 {
        let robot = self.robot();
        robot
            .runs
            .get(run)
            .map_or_else(|| robot.mass_kg.unwrap_or(f64::NAN), |r| r.mass_kg)
    }

    /// The robot section.
    pub fn robot(&self) -> &RobotManifest {
        self.manifest
            .robot
            .as_ref()
            .unwrap_or_else(|| unreachable!("checked by open"))
    }
}

/// An inputs row ([`INPUT_CHANNELS`] order, at least 4 values) as a [`MotorChannel`] with no
/// flags; the inverse of [`input_row`].
pub fn channel_of_row(x: &[f32]) -> MotorChannel {
    MotorChannel {
        dc_current_a: x[0],
        dc_voltage_v: x[1],
        speed_rpm: x[2],
        motor_current_a: x[3],
        flags: 0,
        ..MotorChannel::default()
    }
}

/// A truth row ([`TRUTH_CHANNELS`] order, at least 4 values) as a [`Truth`]; the inverse of
/// [`truth_row`].
pub fn truth_of_row(y: &[f32]) -> Truth {
    Truth {
        external_force_n: y[0],
        load_torque_nm: y[1],
        noise_torque_nm: y[2],
        label_n: y[3],
    }
}

/// The inputs row of `channel` ([`INPUT_CHANNELS`] order): what a writer stores and
/// [`Dataset::motor_channel`] reads back.
pub fn input_row(channel: &MotorChannel) -> [f32; INPUT_CHANNELS.len()] {
    [
        channel.dc_current_a,
        channel.dc_voltage_v,
        channel.speed_rpm,
        channel.motor_current_a,
    ]
}

/// The truth row of `truth` ([`TRUTH_CHANNELS`] order): what a writer stores and
/// [`Dataset::truth`] reads back.
pub fn truth_row(truth: &Truth) -> [f32; TRUTH_CHANNELS.len()] {
    [
        truth.external_force_n,
        truth.load_torque_nm,
        truth.noise_torque_nm,
        truth.label_n,
    ]
}
