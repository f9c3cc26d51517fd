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
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

use pushsense_shared::dataset::{
    Array3, ArrayInfo, Channel, ChannelSpec, DATASET_FORMAT, DATASET_VERSION, DatasetError,
    DatasetManifest, DatasetWriter, INPUT_CHANNELS, INPUTS_FILE, NamedValue, TRUTH_CHANNELS,
    TRUTH_FILE, input_row, truth_row,
};
use pushsense_shared::robot::{
    PlatformVelocity, ROBOT_TRUTH_CHANNELS, RobotChannel, RobotManifest, robot_input_channels,
    robot_input_row, robot_truth_row,
};

use crate::robot::{RobotSample, RobotScenario, RobotSimulation};
use crate::scenario::{FamilyKeys, Scenario};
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

fn channels(specs: &[ChannelSpec]) -> Vec<Channel> {
    specs.iter().map(|c| c.to_channel()).collect()
}

/// What to generate.
#[derive(Debug, Clone, Copy)]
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

/// One work item of [`fill_parallel`]: run indices with their inputs and truth rows.
type Batch<'a> = Vec<(usize, (&'a mut [f32], &'a mut [f32]))>;

/// Fills `[runs, samples, inputs]` and `[runs, samples, truths]` arrays with `jobs` threads:
/// workers take the next `batch` runs (dynamic balancing) and `fill` simulates them into
/// their rows. A run's values depend only on its index, so the arrays do not depend on
/// `jobs`. Calls `progress` after each run and stops early (with
/// [`GenerateError::Cancelled`]) when `cancel` becomes true.
fn fill_parallel(
    shape: [usize; 4],
    batch: usize,
    jobs: usize,
    cancel: &AtomicBool,
    progress: &(dyn Fn() + Sync),
    fill: &(dyn Fn(&mut Batch<'_>) -> Result<(), GenerateError> + Sync),
) -> Result<(Array3, Array3), GenerateError> {
    let [runs, samples, n_in, n_tr] = shape;
    let mut inputs = Array3::zeros([runs, samples, n_in]);
    let mut truth = Array3::zeros([runs, samples, n_tr]);
    let work = Mutex::new(
        inputs
            .data
            .chunks_mut((samples * n_in).max(1))
            .zip(truth.data.chunks_mut((samples * n_tr).max(1)))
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
                    let mut items: Batch<'_> = {
                        let mut w = work.lock().unwrap_or_else(|p| p.into_inner());
                        w.by_ref().take(batch).collect()
                    };
                    if items.is_empty() {
                        return;
                    }
                    if let Err(e) = fill(&mut items) {
                        *failure.lock().unwrap_or_else(|p| p.into_inner()) = Some(e);
                        cancel.store(true, Ordering::Relaxed);
                        return;
                    }
                    for _ in 0..items.len() {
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
    let (n_in, n_tr) = (INPUT_CHANNELS.len(), TRUTH_CHANNELS.len());
    // Two runs at a time: their steps are interleaved (see `Simulation::next_sample_pair`).
    let fill = |items: &mut Batch<'_>| -> Result<(), GenerateError> {
        let mut sims = Vec::with_capacity(2);
        for (run, _) in items.iter() {
            sims.push(
                scenario
                    .simulation(*run)
                    .map_err(|error| GenerateError::Sim { run: *run, error })?,
            );
        }
        for k in 0..samples {
            let (x, y) = match sims.as_mut_slice() {
                [a, b] => Simulation::next_sample_pair(a, b),
                [a] => (a.next_sample(), None),
                _ => unreachable!("one or two runs per item"),
            };
            for (sample, (_, (row_in, row_tr))) in [x, y].into_iter().zip(items.iter_mut()) {
                let x = sample.unwrap_or_else(|| unreachable!("runs have {samples} samples, {k}"));
                row_in[k * n_in..][..n_in].copy_from_slice(&input_row(&x.channel(0)));
                row_tr[k * n_tr..][..n_tr].copy_from_slice(&truth_row(&x.truth()));
            }
        }
        Ok(())
    };
    fill_parallel(
        [runs, samples, n_in, n_tr],
        2,
        jobs,
        cancel,
        progress,
        &fill,
    )
}

/// [`simulate_family`] for a robot scenario: inputs in
/// [`pushsense_shared::robot::robot_input_channels`] order, truth in [`ROBOT_TRUTH_CHANNELS`].
pub fn simulate_robot_family(
    scenario: &RobotScenario,
    runs: usize,
    jobs: usize,
    cancel: &AtomicBool,
    progress: &(dyn Fn() + Sync),
) -> Result<(Array3, Array3), GenerateError> {
    simulate_robot_runs(scenario, runs, jobs, cancel, progress, None)
}

/// Commands a simulated robot sample by sample in place of its scenario's command timeline
/// (a compliance controller in the loop: `pushsense closed-loop --out`).
pub trait RobotDriver {
    /// The velocity command from the next sample on, given the sample just simulated (the
    /// robot starts at rest command).
    fn command(&mut self, sample: &RobotSample) -> PlatformVelocity;
}

/// Makes each run's [`RobotDriver`] for its simulation (its mass, its people).
pub type DriverFactory<'a> = dyn Fn(&RobotSimulation) -> Box<dyn RobotDriver + 'a> + Sync + 'a;

/// [`simulate_robot_family`], each run driven by `driver`'s driver when given.
fn simulate_robot_runs(
    scenario: &RobotScenario,
    runs: usize,
    jobs: usize,
    cancel: &AtomicBool,
    progress: &(dyn Fn() + Sync),
    driver: Option<&DriverFactory<'_>>,
) -> Result<(Array3, Array3), GenerateError> {
    let samples = scenario.samples_per_run();
    let n_in = robot_input_channels(scenario.robot.modules.len()).len();
    let n_tr = ROBOT_TRUTH_CHANNELS.len();
    let fill = |items: &mut Batch<'_>| -> Result<(), GenerateError> {
        let mut row = Vec::with_capacity(n_in);
        for (run, (row_in, row_tr)) in items.iter_mut() {
            let mut sim = scenario
                .simulation(*run)
                .map_err(|error| GenerateError::Sim { run: *run, error })?;
            let mut driver = driver.map(|make| make(&sim));
            if driver.is_some() {
                sim.set_external_command(Some(PlatformVelocity::default()));
            }
            for k in 0..samples {
                let x = sim
                    .next_sample()
                    .unwrap_or_else(|| unreachable!("runs have {samples} samples, {k}"));
                let c = x.command;
                let command = [c.vel_x_m_s, c.vel_y_m_s, c.yaw_rate_rad_s].map(|v| v as f32);
                robot_input_row(&x.channels, command, &x.imu, &mut row);
                row_in[k * n_in..][..n_in].copy_from_slice(&row);
                row_tr[k * n_tr..][..n_tr].copy_from_slice(&robot_truth_row(&x.platform));
                if let Some(d) = driver.as_mut() {
                    sim.set_external_command(Some(d.command(&x)));
                }
            }
        }
        Ok(())
    };
    fill_parallel(
        [runs, samples, n_in, n_tr],
        1,
        jobs,
        cancel,
        progress,
        &fill,
    )
}

/// A manifest of `runs` runs with these channels and drive parameters; no run parameters
/// and no robot section yet.
fn base_manifest(
    f: FamilyKeys,
    settle_s: f64,
    text: &str,
    runs: usize,
    inputs: Vec<Channel>,
    truth: Vec<Channel>,
    drive: &crate::DriveParams,
) -> DatasetManifest {
    let samples = f.samples_per_run();
    let array = |name: &str, file: &str, channels: Vec<Channel>| ArrayInfo {
        name: name.into(),
        file: file.into(),
        dtype: "<f4".into(),
        shape: vec![runs, samples, channels.len()],
        channels,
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
        step_s: f.step_s(),
        settle_s,
        seed: f.seed,
        scenario_toml: text.to_owned(),
        arrays: vec![
            array("inputs", INPUTS_FILE, inputs),
            array("truth", TRUTH_FILE, truth),
        ],
        drive: NamedValue::list(drive.named_values()),
        run_parameters: Vec::new(),
        robot: None,
    }
}

/// The manifest of a generated family.
pub fn manifest(scenario: &Scenario, runs: usize) -> DatasetManifest {
    let f = &scenario.file;
    let (inputs, truth) = (channels(&INPUT_CHANNELS), channels(&TRUTH_CHANNELS));
    DatasetManifest {
        run_parameters: (0..runs).map(|k| scenario.draw_run(k).0).collect(),
        ..base_manifest(
            f.family(),
            scenario.settle_s(),
            &scenario.text,
            runs,
            inputs,
            truth,
            &f.drive,
        )
    }
}

/// The manifest of a generated robot family: the drive motors' parameters under `drive`,
/// the whole robot and every run's draws under `robot`.
pub fn robot_manifest(scenario: &RobotScenario, runs: usize) -> DatasetManifest {
    let f = &scenario.file;
    let modules = scenario.robot.modules.len();
    let inputs = robot_input_channels(modules)
        .into_iter()
        .map(RobotChannel::to_channel)
        .collect();
    let truth = channels(&ROBOT_TRUTH_CHANNELS);
    DatasetManifest {
        robot: Some(RobotManifest {
            modules,
            parameters: NamedValue::list(scenario.robot.named_values()),
            runs: (0..runs).map(|k| scenario.draw_run(k).0).collect(),
            mass_kg: None,
            driven_by: None,
        }),
        ..base_manifest(
            f.family(),
            scenario.settle_s(),
            &scenario.text,
            runs,
            inputs,
            truth,
            &scenario.robot.drive,
        )
    }
}

/// Generates a dataset directory (see the module docs). Returns its manifest.
pub fn generate(
    options: &GenerateOptions<'_>,
    cancel: &AtomicBool,
    progress: &(dyn Fn() + Sync),
) -> Result<DatasetManifest, GenerateError> {
    let GenerateOptions {
        scenario,
        runs,
        jobs,
        out,
    } = *options;
    write_dataset(out, || {
        let (inputs, truth) = simulate_family(scenario, runs, jobs, cancel, progress)?;
        Ok((inputs, truth, manifest(scenario, runs)))
    })
}

/// [`generate`] for a robot scenario.
pub fn generate_robot(
    scenario: &RobotScenario,
    runs: usize,
    jobs: usize,
    out: &Path,
    cancel: &AtomicBool,
    progress: &(dyn Fn() + Sync),
) -> Result<DatasetManifest, GenerateError> {
    write_dataset(out, || {
        let (inputs, truth) = simulate_robot_family(scenario, runs, jobs, cancel, progress)?;
        Ok((inputs, truth, robot_manifest(scenario, runs)))
    })
}

/// [`generate_robot`] with every run commanded by its [`RobotDriver`] from the first sample
/// on (the scenario's `[motion]` then only sets how the robot arrives); `driven_by` describes
/// the driver in the manifest (`robot.driven_by`).
#[allow(clippy::too_many_arguments)]
pub fn generate_robot_driven(
    scenario: &RobotScenario,
    runs: usize,
    jobs: usize,
    out: &Path,
    cancel: &AtomicBool,
    progress: &(dyn Fn() + Sync),
    driver: &DriverFactory<'_>,
    driven_by: &str,
) -> Result<DatasetManifest, GenerateError> {
    write_dataset(out, || {
        let (inputs, truth) =
            simulate_robot_runs(scenario, runs, jobs, cancel, progress, Some(driver))?;
        let mut manifest = robot_manifest(scenario, runs);
        if let Some(robot) = manifest.robot.as_mut() {
            robot.driven_by = Some(driven_by.into());
        }
        Ok((inputs, truth, manifest))
    })
}

/// Writes what `make` simulates as the dataset `out` ([`DatasetWriter`]: the temporary
/// directory beside it exists while `make` runs and is removed if it fails or is cancelled;
/// never overwritten).
fn write_dataset(
    out: &Path,
    make: impl FnOnce() -> Result<(Array3, Array3, DatasetManifest), GenerateError>,
) -> Result<DatasetManifest, GenerateError> {
    let generate_error = |e| match e {
        DatasetError::Exists(path) => GenerateError::Exists(path),
        DatasetError::Io { path, source } => GenerateError::Io { path, source },
        DatasetError::Manifest { path, reason }
        | DatasetError::Array { path, reason }
        | DatasetError::Version {
            path,
            found: reason,
        } => GenerateError::Manifest { path, reason },
    };
    let writer = DatasetWriter::begin(out).map_err(generate_error)?;
    let (inputs, truth, manifest) = make()?;
    writer
        .finish(&inputs, &truth, None, &manifest)
        .map_err(generate_error)?;
    Ok(manifest)
}
