//! Dataset generation: a scenario family simulated in parallel (byte-identical whatever the
//! number of jobs) into the dataset format of `pushsense_shared::dataset` (which also holds
//! the reader).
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
    Array3, ArrayInfo, ChannelSpec, DATASET_FORMAT, DATASET_VERSION, DatasetManifest,
    INPUT_CHANNELS, INPUTS_FILE, MANIFEST_FILE, NamedValue, TRUTH_CHANNELS, TRUTH_FILE, input_row,
    truth_row,
};
use pushsense_shared::npy;

use crate::scenario::Scenario;
use crate::sim::{SimError, Simulation};

/// Why generating a dataset failed.
#[derive(Debug)]
pub enum GenerateError {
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
    /// The manifest could not be serialised.
    Manifest {
        /// The file.
        path: PathBuf,
        /// The serialiser's message.
        reason: String,
    },
}

impl fmt::Display for GenerateError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            GenerateError::Exists(p) => {
                write!(f, "{} already exists; not overwriting it", p.display())
            }
            GenerateError::Io { path, source } => write!(f, "{}: {source}", path.display()),
            GenerateError::Sim { run, error } => write!(f, "run {run}: {error}"),
            GenerateError::Cancelled => write!(f, "cancelled; no dataset was written"),
            GenerateError::Manifest { path, reason } => {
                write!(f, "{}: {reason}", path.display())
            }
        }
    }
}

impl core::error::Error for GenerateError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            GenerateError::Io { source, .. } => Some(source),
            GenerateError::Sim { error, .. } => Some(error),
            _ => None,
        }
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> GenerateError + '_ {
    move |source| GenerateError::Io {
        path: path.to_owned(),
        source,
    }
}

fn channels(specs: &[ChannelSpec]) -> Vec<pushsense_shared::dataset::Channel> {
    specs.iter().map(|c| c.to_channel()).collect()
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
/// `progress` after each run and stops early (with [`GenerateError::Cancelled`]) when `cancel`
/// becomes true.
pub fn simulate_family(
    scenario: &Scenario,
    runs: usize,
    jobs: usize,
    cancel: &AtomicBool,
    progress: &(dyn Fn() + Sync),
) -> Result<(Array3, Array3), GenerateError> {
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
    let failure = Mutex::new(None::<GenerateError>);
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
                                    Some(GenerateError::Sim { run: *run, error });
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
                            row_in[k * INPUT_CHANNELS.len()..][..INPUT_CHANNELS.len()]
                                .copy_from_slice(&input_row(&x.channel(0)));
                            row_tr[k * TRUTH_CHANNELS.len()..][..TRUTH_CHANNELS.len()]
                                .copy_from_slice(&truth_row(&x.truth()));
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
        return Err(GenerateError::Cancelled);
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
        robot: None,
    }
}

/// Generates a dataset directory (see the module docs). Returns its manifest.
pub fn generate(
    options: &GenerateOptions<'_>,
    cancel: &AtomicBool,
    progress: &(dyn Fn() + Sync),
) -> Result<DatasetManifest, GenerateError> {
    let out = options.out;
    if out.exists() {
        return Err(GenerateError::Exists(out.to_owned()));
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
) -> Result<DatasetManifest, GenerateError> {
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
    let mut json = serde_json::to_vec_pretty(&manifest).map_err(|e| GenerateError::Manifest {
        path: path.clone(),
        reason: e.to_string(),
    })?;
    json.push(b'\n');
    fs::write(&path, json).map_err(io(&path))?;
    Ok(manifest)
}
