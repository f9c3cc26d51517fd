//! Datasets: generation of a scenario family (in parallel, byte-identical whatever the number
//! of jobs) and the reader the trainer uses.
//!
//! A dataset is a directory:
//! * `manifest.json` — [`DatasetManifest`]: format and version, sample rate, sampling,
//!   channel names and units, the scenario text, every drive parameter, and each run's seed
//!   and drawn parameters;
//! * `inputs.npy` — `float32 [runs, samples, 4]`: [`INPUT_CHANNELS`];
//! * `truth.npy` — `float32 [runs, samples, 4]`: [`TRUTH_CHANNELS`].
//!
//! Generation writes into a sibling temporary directory and renames it at the end; a failed
//! or cancelled generation removes it, so `DIR` either holds a whole dataset or does not
//! exist. The bytes depend only on the scenario, the seed and the run count (each run owns
//! its row and its RNG stream; no timestamps or host data are written).

use std::fmt;
use std::fs;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

use pushsense_shared::dataset::{
    ArrayInfo, Channel, DATASET_FORMAT, DATASET_VERSION, DatasetManifest, MANIFEST_FILE, NamedValue,
};

use crate::npy;
use crate::scenario::Scenario;
use crate::sim::{ChannelSpec, INPUT_CHANNELS, SimError, Simulation, TRUTH_CHANNELS};

/// File name of the inputs array.
pub const INPUTS_FILE: &str = "inputs.npy";
/// File name of the ground-truth array.
pub const TRUTH_FILE: &str = "truth.npy";

/// Why generating or opening a dataset failed.
#[derive(Debug)]
pub enum DatasetError {
    /// The output directory already exists (it is never overwritten).
    Exists(PathBuf),
    /// A file could not be created, written, read or renamed.
    Io {
        /// The file.
        path: PathBuf,
        /// The OS's reason.
        source: std::io::Error,
    },
    /// A run could not be set up.
    Sim {
        /// Run index.
        run: usize,
        /// Why.
        error: SimError,
    },
    /// Generation was cancelled (e.g. by SIGINT); nothing was left behind.
    Cancelled,
    /// `manifest.json` is not valid JSON of the manifest schema.
    Manifest {
        /// The file.
        path: PathBuf,
        /// The parser's message.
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
            DatasetError::Exists(p) => {
                write!(f, "{} already exists; not overwriting it", p.display())
            }
            DatasetError::Io { path, source } => write!(f, "{}: {source}", path.display()),
            DatasetError::Sim { run, error } => write!(f, "run {run}: {error}"),
            DatasetError::Cancelled => write!(f, "cancelled; no dataset was written"),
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
            DatasetError::Sim { error, .. } => Some(error),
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
}

fn channels(specs: &[ChannelSpec]) -> Vec<Channel> {
    specs
        .iter()
        .map(|(name, unit, description)| Channel {
            name: (*name).into(),
            unit: (*unit).into(),
            description: (*description).into(),
        })
        .collect()
}

/// What to generate.
#[derive(Debug, Clone)]
pub struct GenerateOptions<'a> {
    /// The scenario (its seed and fidelity already overridden as wanted).
    pub scenario: &'a Scenario,
    /// Runs in the family.
    pub runs: usize,
    /// Worker threads (≥ 1).
    pub jobs: usize,
    /// The dataset directory to create.
    pub out: &'a Path,
}

/// Simulates the runs `[0, runs)` of `scenario` into two arrays, with `jobs` threads; calls
/// `progress` after each run and stops early (with [`DatasetError::Cancelled`]) when `cancel`
/// becomes true.
pub fn simulate_family(
    scenario: &Scenario,
    runs: usize,
    jobs: usize,
    cancel: &AtomicBool,
    progress: &(dyn Fn() + Sync),
) -> Result<(Array3, Array3), DatasetError> {
    let samples = scenario.samples_per_run();
    let mut inputs = Array3::zeros([runs, samples, INPUT_CHANNELS.len()]);
    let mut truth = Array3::zeros([runs, samples, TRUTH_CHANNELS.len()]);
    let rows_in = samples * INPUT_CHANNELS.len();
    let rows_tr = samples * TRUTH_CHANNELS.len();
    // Each work item is one run's rows; workers take the next one (dynamic balancing), and
    // a run's values depend only on its index, so the arrays do not depend on `jobs`.
    let work = Mutex::new(
        inputs
            .data
            .chunks_mut(rows_in.max(1))
            .zip(truth.data.chunks_mut(rows_tr.max(1)))
            .enumerate(),
    );
    let failure = Mutex::new(None::<DatasetError>);
    std::thread::scope(|s| {
        for _ in 0..jobs.max(1) {
            s.spawn(|| {
                loop {
                    if cancel.load(Ordering::Relaxed) {
                        return;
                    }
                    // Two runs at a time: their steps are interleaved (see
                    // `Simulation::next_sample_pair`).
                    let (first, second) = {
                        let mut w = work.lock().unwrap_or_else(|p| p.into_inner());
                        (w.next(), w.next())
                    };
                    let Some(first) = first else {
                        return;
                    };
                    let jobs: Vec<_> = std::iter::once(first).chain(second).collect();
                    let mut sims = Vec::with_capacity(2);
                    for (run, _) in &jobs {
                        match scenario.simulation(*run) {
                            Ok(sim) => sims.push(sim),
                            Err(error) => {
                                *failure.lock().unwrap_or_else(|p| p.into_inner()) =
                                    Some(DatasetError::Sim { run: *run, error });
                                cancel.store(true, Ordering::Relaxed);
                                return;
                            }
                        }
                    }
                    let mut rows: Vec<_> = jobs.into_iter().map(|(_, rows)| rows).collect();
                    for k in 0..samples {
                        let (x, y) = match sims.as_mut_slice() {
                            [a, b] => Simulation::next_sample_pair(a, b),
                            [a] => (a.next_sample(), None),
                            _ => unreachable!("one or two runs per item"),
                        };
                        for (sample, (row_in, row_tr)) in [x, y].into_iter().zip(rows.iter_mut()) {
                            let x = sample.unwrap_or_else(|| {
                                unreachable!("runs have {samples} samples, {k}")
                            });
                            let a = &mut row_in[k * INPUT_CHANNELS.len()..][..INPUT_CHANNELS.len()];
                            for (dst, v) in a.iter_mut().zip(x.inputs()) {
                                *dst = v as f32;
                            }
                            let b = &mut row_tr[k * TRUTH_CHANNELS.len()..][..TRUTH_CHANNELS.len()];
                            for (dst, v) in b.iter_mut().zip(x.truth()) {
                                *dst = v as f32;
                            }
                        }
                    }
                    for _ in 0..sims.len() {
                        progress();
                    }
                }
            });
        }
    });
    if let Some(e) = failure.into_inner().unwrap_or_else(|p| p.into_inner()) {
        return Err(e);
    }
    if cancel.load(Ordering::Relaxed) {
        return Err(DatasetError::Cancelled);
    }
    Ok((inputs, truth))
}

/// The manifest of a generated family.
pub fn manifest(scenario: &Scenario, runs: usize) -> DatasetManifest {
    let f = &scenario.file;
    let samples = scenario.samples_per_run();
    let array = |name: &str, file: &str, specs: &[ChannelSpec]| ArrayInfo {
        name: name.into(),
        file: file.into(),
        dtype: "<f4".into(),
        shape: vec![runs, samples, specs.len()],
        channels: channels(specs),
    };
    DatasetManifest {
        format: DATASET_FORMAT.into(),
        version: DATASET_VERSION,
        generator: concat!("drive-sim ", env!("CARGO_PKG_VERSION")).into(),
        sample_rate_hz: f.sample_rate_hz,
        samples_per_run: samples,
        runs,
        sampling: f.sampling.as_str().into(),
        fidelity: f.fidelity.as_str().into(),
        step_s: scenario.step_s(),
        settle_s: scenario.settle_s(),
        seed: f.seed,
        scenario_toml: scenario.text.clone(),
        arrays: vec![
            array("inputs", INPUTS_FILE, &INPUT_CHANNELS),
            array("truth", TRUTH_FILE, &TRUTH_CHANNELS),
        ],
        drive: f
            .drive
            .named_values()
            .into_iter()
            .map(|(name, value)| NamedValue {
                name: name.into(),
                value,
            })
            .collect(),
        run_parameters: (0..runs).map(|k| scenario.draw_run(k).0).collect(),
    }
}

/// Generates a dataset directory (see the module docs). Returns its manifest.
pub fn generate(
    options: &GenerateOptions<'_>,
    cancel: &AtomicBool,
    progress: &(dyn Fn() + Sync),
) -> Result<DatasetManifest, DatasetError> {
    let out = options.out;
    if out.exists() {
        return Err(DatasetError::Exists(out.to_owned()));
    }
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "dataset".into());
    let tmp = out.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
    let result = write_into(options, &tmp, cancel, progress)
        .and_then(|m| fs::rename(&tmp, out).map(|_| m).map_err(io(out)));
    if result.is_err() {
        let _ = fs::remove_dir_all(&tmp);
    }
    result
}

fn write_into(
    options: &GenerateOptions<'_>,
    tmp: &Path,
    cancel: &AtomicBool,
    progress: &(dyn Fn() + Sync),
) -> Result<DatasetManifest, DatasetError> {
    if let Some(parent) = tmp.parent().filter(|p| !p.as_os_str().is_empty()) {
        fs::create_dir_all(parent).map_err(io(parent))?;
    }
    fs::create_dir(tmp).map_err(io(tmp))?;
    let (inputs, truth) = simulate_family(
        options.scenario,
        options.runs,
        options.jobs,
        cancel,
        progress,
    )?;
    for (file, array) in [(INPUTS_FILE, &inputs), (TRUTH_FILE, &truth)] {
        let path = tmp.join(file);
        let f = fs::File::create(&path).map_err(io(&path))?;
        npy::write_f32(BufWriter::new(f), &array.shape, &array.data).map_err(io(&path))?;
    }
    let manifest = manifest(options.scenario, options.runs);
    let path = tmp.join(MANIFEST_FILE);
    let mut json = serde_json::to_vec_pretty(&manifest).map_err(|e| DatasetError::Manifest {
        path: path.clone(),
        reason: e.to_string(),
    })?;
    json.push(b'\n');
    fs::write(&path, json).map_err(io(&path))?;
    Ok(manifest)
}

/// An opened dataset: manifest and arrays, checked against each other.
#[derive(Debug, Clone)]
pub struct Dataset {
    /// The directory.
    pub dir: PathBuf,
    /// The manifest.
    pub manifest: DatasetManifest,
    /// `inputs.npy`.
    pub inputs: Array3,
    /// `truth.npy`.
    pub truth: Array3,
}

impl Dataset {
    /// Opens `dir`: checks the manifest's format and version, and that every array's file is
    /// a `<f4` C-order `.npy` of the shape the manifest states; errors name the file.
    pub fn open(dir: &Path) -> Result<Self, DatasetError> {
        let path = dir.join(MANIFEST_FILE);
        let text = fs::read_to_string(&path).map_err(io(&path))?;
        let manifest: DatasetManifest =
            serde_json::from_str(&text).map_err(|e| DatasetError::Manifest {
                path: path.clone(),
                reason: e.to_string(),
            })?;
        if manifest.format != DATASET_FORMAT || manifest.version != DATASET_VERSION {
            return Err(DatasetError::Version {
                path,
                found: format!("format '{}' version {}", manifest.format, manifest.version),
            });
        }
        if manifest.run_parameters.len() != manifest.runs {
            return Err(DatasetError::Manifest {
                path,
                reason: format!(
                    "{} run_parameters for {} runs",
                    manifest.run_parameters.len(),
                    manifest.runs
                ),
            });
        }
        let load = |name: &str, specs: &[ChannelSpec]| -> Result<Array3, DatasetError> {
            let info = manifest
                .arrays
                .iter()
                .find(|a| a.name == name)
                .ok_or_else(|| DatasetError::Manifest {
                    path: path.clone(),
                    reason: format!("no array named '{name}'"),
                })?;
            let file = dir.join(&info.file);
            let bad = |reason: String| DatasetError::Array {
                path: file.clone(),
                reason,
            };
            let want = [manifest.runs, manifest.samples_per_run, specs.len()];
            if info.shape != want || info.channels.len() != specs.len() {
                return Err(DatasetError::Manifest {
                    path: path.clone(),
                    reason: format!(
                        "array '{name}' has shape {:?} and {} channels, expected {want:?}",
                        info.shape,
                        info.channels.len()
                    ),
                });
            }
            let bytes = fs::read(&file).map_err(io(&file))?;
            let (shape, data) = npy::read_f32(&bytes).map_err(|e| bad(e.to_string()))?;
            if shape != want {
                return Err(bad(format!("shape {shape:?}, the manifest says {want:?}")));
            }
            Ok(Array3 { shape: want, data })
        };
        let inputs = load("inputs", &INPUT_CHANNELS)?;
        let truth = load("truth", &TRUTH_CHANNELS)?;
        Ok(Self {
            dir: dir.to_owned(),
            manifest,
            inputs,
            truth,
        })
    }

    /// Index of the input channel named `name`.
    pub fn input_channel(&self, name: &str) -> Option<usize> {
        INPUT_CHANNELS.iter().position(|c| c.0 == name)
    }

    /// Index of the truth channel named `name`.
    pub fn truth_channel(&self, name: &str) -> Option<usize> {
        TRUTH_CHANNELS.iter().position(|c| c.0 == name)
    }
}
