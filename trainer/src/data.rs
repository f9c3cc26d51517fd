//! Training data: drive-sim datasets loaded and checked, split by run, z-scored with
//! training-split statistics, cut into windows or whole-run sequences.

use std::fmt;
use std::path::{Path, PathBuf};

use pushsense_shared::dataset::{Dataset, DatasetError, DatasetManifest, RECORDED, RobotDataset};
use pushsense_shared::rng::SplitMix64;
use pushsense_shared::weight_table::{InputSignal, OutputKind};
use pushsense_shared::{DriveKinds, MotorSample, motor_flags};
use serde::{Deserialize, Serialize};

/// Why the training data could not be prepared.
#[derive(Debug)]
pub enum DataError {
    /// No dataset directory was given.
    NoData,
    /// A dataset is missing, corrupt or of an unknown version.
    Dataset {
        /// The directory.
        dir: PathBuf,
        /// The reader's error.
        error: DatasetError,
    },
    /// A dataset's property differs from the first dataset's.
    Mismatch {
        /// The directory.
        dir: PathBuf,
        /// Which property (`sample_rate_hz`, `samples_per_run`, `generator`, ...).
        what: &'static str,
        /// The first dataset's value.
        expected: String,
        /// This dataset's value.
        found: String,
    },
    /// A value is NaN or infinite.
    NonFinite {
        /// The directory.
        dir: PathBuf,
        /// Run index.
        run: usize,
        /// Sample index.
        sample: usize,
        /// Channel name.
        channel: &'static str,
    },
    /// A split has no runs (too few runs for the split fractions).
    EmptySplit {
        /// `train`, `validation` or `test`.
        split: &'static str,
        /// Runs available in total.
        runs: usize,
    },
    /// A channel is constant over the training split (its z-score is undefined).
    ConstantChannel {
        /// The channel.
        channel: &'static str,
    },
    /// An output cannot be trained on this kind of dataset (a vector on a single motor, the
    /// single motor's force on a robot).
    WrongOutput {
        /// The directory.
        dir: PathBuf,
        /// The output.
        output: &'static str,
        /// `a single-motor` or `a robot`.
        kind: &'static str,
    },
    /// `--weights` does not give one weight ≥ 1 per dataset.
    Weights {
        /// The weights given.
        weights: Vec<usize>,
        /// Datasets given.
        datasets: usize,
    },
    /// Runs are shorter than one window.
    TooShort {
        /// Samples per run.
        samples: usize,
        /// Samples needed.
        needed: usize,
    },
}

impl fmt::Display for DataError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DataError::NoData => write!(f, "no dataset given (--data DIR)"),
            DataError::Weights { weights, datasets } => write!(
                f,
                "--weights {weights:?}: give one weight ≥ 1 per dataset ({datasets} datasets)"
            ),
            DataError::Dataset { dir, error } => write!(f, "dataset {}: {error}", dir.display()),
            DataError::Mismatch {
                dir,
                what,
                expected,
                found,
            } => write!(
                f,
                "dataset {}: {what} is {found}, but the first dataset's is {expected}",
                dir.display()
            ),
            DataError::NonFinite {
                dir,
                run,
                sample,
                channel,
            } => write!(
                f,
                "dataset {}: run {run}, sample {sample}, channel {channel} is not finite",
                dir.display()
            ),
            DataError::EmptySplit { split, runs } => write!(
                f,
                "the {split} split is empty ({runs} runs in total; need at least 10)"
            ),
            DataError::ConstantChannel { channel } => write!(
                f,
                "channel {channel} is constant over the training split; it cannot be z-scored"
            ),
            DataError::WrongOutput { dir, output, kind } => write!(
                f,
                "dataset {}: {kind} dataset has no {output} to train on",
                dir.display()
            ),
            DataError::TooShort { samples, needed } => {
                write!(
                    f,
                    "runs have {samples} samples, at least {needed} are needed"
                )
            }
        }
    }
}

impl core::error::Error for DataError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            DataError::Dataset { error, .. } => Some(error),
            _ => None,
        }
    }
}

/// One dataset's channels the trainer uses.
#[derive(Debug, Clone)]
pub struct Source {
    /// The directory.
    pub dir: PathBuf,
    /// Identifies the contents: directory name, seed, runs and an FNV-1a hash of the manifest.
    pub id: String,
    /// Selected inputs, raw units: `[runs][samples][signals]`; every signal NaN in a masked
    /// sample ([`masked`]).
    pub inputs: Vec<f32>,
    /// Labels, `[runs][samples][outputs]` (N, N·m).
    pub label: Vec<f32>,
    /// The truth of each output, shaped like `label`: the external force for a single motor's
    /// force (its label may add the noise torque), the label itself for a robot's push.
    pub force: Vec<f32>,
    /// Runs.
    pub runs: usize,
    /// Samples masked ([`masked`]).
    pub masked: usize,
    /// The kinds of drive per motor role of its samples.
    pub drives: DriveKinds,
    /// How many times each of its training runs counts per epoch ([`Corpus::set_weights`];
    /// 1 unless given).
    pub weight: usize,
}

/// Every dataset of a training or evaluation, with common sample rate and run length.
#[derive(Debug, Clone)]
pub struct Corpus {
    /// The datasets, in command-line order.
    pub sources: Vec<Source>,
    /// The model's input signals.
    pub signals: Vec<InputSignal>,
    /// The model's outputs.
    pub outputs: Vec<OutputKind>,
    /// Samples per second.
    pub sample_rate_hz: f64,
    /// Samples per run.
    pub samples: usize,
}

/// A run: dataset index and run index.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct RunRef {
    /// Index into [`Corpus::sources`].
    pub source: usize,
    /// Run in that dataset.
    pub run: usize,
}

fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Whether a sample (`values`: what the model reads of it) is *masked*: one the runtime
/// answers `INVALID_INPUT` to, its state untouched — its drive reports a fault, or a signal
/// the model reads is flagged stale and not finite, or is infinite. Training holds the
/// network's state across it and scores nothing there (see [`crate::lstm`]); a NaN the sample
/// is not flagged for is a signal the data lack, refused by [`Corpus::load`].
pub fn masked(motor: &MotorSample, values: &[f32]) -> bool {
    let stale = motor
        .valid_channels()
        .iter()
        .any(|c| c.flags & motor_flags::STALE != 0);
    motor.drive_fault()
        || values
            .iter()
            .any(|v| v.is_infinite() || (stale && v.is_nan()))
}

impl Corpus {
    /// Opens every dataset (single-motor or robot) and keeps the signals and outputs the model
    /// needs; checks that they agree in sample rate, run length, sampling and generator (a
    /// recorded dataset — a real drive's log — mixes with simulated ones of the same rate and
    /// run length), that every output exists in the data, and that every value is finite.
    pub fn load(
        dirs: &[PathBuf],
        signals: &[InputSignal],
        outputs: &[OutputKind],
    ) -> Result<Self, DataError> {
        if dirs.is_empty() {
            return Err(DataError::NoData);
        }
        let mut sources = Vec::with_capacity(dirs.len());
        let mut first: Option<(f64, usize, String, String)> = None;
        for dir in dirs {
            let ds = Opened::open(dir)?;
            let m = ds.manifest();
            let props = (
                m.sample_rate_hz,
                m.samples_per_run,
                m.sampling.clone(),
                m.generator.clone(),
            );
            if let Some(f) = &first {
                let checks: [(&'static str, String, String); 4] = [
                    ("sample_rate_hz", f.0.to_string(), props.0.to_string()),
                    ("samples_per_run", f.1.to_string(), props.1.to_string()),
                    ("sampling", f.2.clone(), props.2.clone()),
                    ("generator", f.3.clone(), props.3.clone()),
                ];
                // A recorded dataset (a real drive's log) mixes with simulated ones: its
                // sampling is the drive's own and its generator the recorder.
                let recorded = f.2 == RECORDED || props.2 == RECORDED;
                for (what, expected, found) in checks {
                    let free = recorded && matches!(what, "sampling" | "generator");
                    if expected != found && !free {
                        return Err(DataError::Mismatch {
                            dir: dir.clone(),
                            what,
                            expected,
                            found,
                        });
                    }
                }
            } else {
                first = Some(props);
            }
            sources.push(Self::select(dir, &ds, signals, outputs)?);
        }
        let (sample_rate_hz, samples, ..) = first.expect("at least one dataset");
        Ok(Corpus {
            sources,
            signals: signals.to_vec(),
            outputs: outputs.to_vec(),
            sample_rate_hz,
            samples,
        })
    }

    fn select(
        dir: &Path,
        ds: &Opened,
        signals: &[InputSignal],
        outputs: &[OutputKind],
    ) -> Result<Source, DataError> {
        let m = ds.manifest();
        let (runs, samples) = (m.runs, m.samples_per_run);
        for &output in outputs {
            ds.truth(0, 0, output).ok_or(DataError::WrongOutput {
                dir: dir.to_owned(),
                output: output.name(),
                kind: ds.kind(),
            })?;
        }
        let mut inputs = Vec::with_capacity(runs * samples * signals.len());
        let mut label = Vec::with_capacity(runs * samples * outputs.len());
        let mut force = Vec::with_capacity(runs * samples * outputs.len());
        let mut masked_samples = 0;
        let mut drives = DriveKinds::NONE;
        let mut values = Vec::with_capacity(signals.len());
        for run in 0..runs {
            // The speed of the last unmasked sample, as the estimator keeps it.
            let mut previous_speed = f32::NAN;
            for sample in 0..samples {
                let bad = |channel| DataError::NonFinite {
                    dir: dir.to_owned(),
                    run,
                    sample,
                    channel,
                };
                let motor = ds.sample(run, sample);
                drives = drives.union(DriveKinds::of_sample(&motor));
                values.clear();
                let speed = motor.drive().speed_rpm;
                values.extend(signals.iter().map(|&signal| match signal {
                    InputSignal::RobotMass => ds.robot_mass_kg(run),
                    InputSignal::SpeedChange => InputSignal::speed_change(speed, previous_speed),
                    _ => signal.value(&motor),
                }));
                if masked(&motor, &values) {
                    masked_samples += 1;
                    inputs.extend(values.iter().map(|_| f32::NAN));
                } else if let Some(j) = values.iter().position(|v| !v.is_finite()) {
                    return Err(bad(signals[j].name()));
                } else {
                    inputs.extend_from_slice(&values);
                    previous_speed = speed;
                }
                for &output in outputs {
                    let (y, f) = ds
                        .truth(run, sample, output)
                        .unwrap_or((f32::NAN, f32::NAN));
                    if !(y.is_finite() && f.is_finite()) {
                        return Err(bad(output.name()));
                    }
                    label.push(y);
                    force.push(f);
                }
            }
        }
        let manifest_bytes = std::fs::read(dir.join(pushsense_shared::dataset::MANIFEST_FILE))
            .map_err(|source| DataError::Dataset {
                dir: dir.to_owned(),
                error: DatasetError::Io {
                    path: dir.join(pushsense_shared::dataset::MANIFEST_FILE),
                    source,
                },
            })?;
        let name = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        Ok(Source {
            dir: dir.to_owned(),
            id: format!(
                "{name}:seed{}:runs{runs}:{:016x}",
                m.seed,
                fnv1a(&manifest_bytes)
            ),
            inputs,
            label,
            force,
            runs,
            masked: masked_samples,
            drives,
            weight: 1,
        })
    }

    /// Per-dataset weights, one per dataset in order, each ≥ 1: a dataset of weight `w`
    /// contributes each of its training runs `w` times per epoch (and to the normalisation);
    /// its validation and test runs count once. Mixes a few minutes of a robot's log with
    /// more simulated runs without drowning it.
    pub fn set_weights(&mut self, weights: &[usize]) -> Result<(), DataError> {
        if weights.len() != self.sources.len() || weights.contains(&0) {
            return Err(DataError::Weights {
                weights: weights.to_vec(),
                datasets: self.sources.len(),
            });
        }
        for (s, &w) in self.sources.iter_mut().zip(weights) {
            s.weight = w;
        }
        Ok(())
    }

    /// Every run of every dataset.
    pub fn all_runs(&self) -> Vec<RunRef> {
        self.sources
            .iter()
            .enumerate()
            .flat_map(|(source, s)| (0..s.runs).map(move |run| RunRef { source, run }))
            .collect()
    }

    /// Raw inputs of a run, `[samples][signals]`.
    pub fn inputs(&self, r: RunRef) -> &[f32] {
        let n = self.samples * self.signals.len();
        &self.sources[r.source].inputs[r.run * n..(r.run + 1) * n]
    }

    /// Labels of a run, `[samples][outputs]`.
    pub fn label(&self, r: RunRef) -> &[f32] {
        let n = self.samples * self.outputs.len();
        &self.sources[r.source].label[r.run * n..(r.run + 1) * n]
    }

    /// Truth of a run, `[samples][outputs]` (see [`Source::force`]).
    pub fn force(&self, r: RunRef) -> &[f32] {
        let n = self.samples * self.outputs.len();
        &self.sources[r.source].force[r.run * n..(r.run + 1) * n]
    }

    /// Whether the model estimates a push vector (a robot corpus).
    pub fn is_vector(&self) -> bool {
        self.outputs.contains(&OutputKind::ForceX)
    }

    /// The push magnitudes `|(x, y)|` of `[samples][outputs]` values of this corpus's
    /// outputs (a vector corpus; for a force corpus the values themselves).
    pub fn magnitudes(&self, values: &[f32]) -> Vec<f32> {
        let o = self.outputs.len();
        if !self.is_vector() {
            return values.to_vec();
        }
        let at = |kind| self.outputs.iter().position(|&k| k == kind).unwrap_or(0);
        let (ix, iy) = (at(OutputKind::ForceX), at(OutputKind::ForceY));
        values
            .chunks_exact(o)
            .map(|v| pushsense_shared::hypot(v[ix], v[iy]))
            .collect()
    }

    /// This corpus with its labels and truth as push magnitudes (one force output) and no
    /// inputs: what the plots and window-error histograms of a vector model show.
    pub fn magnitude_truth(&self) -> Corpus {
        Corpus {
            sources: self
                .sources
                .iter()
                .map(|s| Source {
                    dir: s.dir.clone(),
                    id: s.id.clone(),
                    inputs: Vec::new(),
                    label: self.magnitudes(&s.label),
                    force: self.magnitudes(&s.force),
                    runs: s.runs,
                    masked: s.masked,
                    drives: s.drives,
                    weight: s.weight,
                })
                .collect(),
            signals: self.signals.clone(),
            outputs: vec![OutputKind::Force],
            sample_rate_hz: self.sample_rate_hz,
            samples: self.samples,
        }
    }

    /// The dataset ids joined, each with its weight when not 1 (`id*3`): what a checkpoint
    /// is checked against, so a resume with other data or other weights is refused.
    pub fn id(&self) -> String {
        self.sources
            .iter()
            .map(|s| match s.weight {
                1 => s.id.clone(),
                w => format!("{}*{w}", s.id),
            })
            .collect::<Vec<_>>()
            .join("+")
    }
}

/// An opened dataset of either kind.
enum Opened {
    Single(Dataset),
    Robot(RobotDataset),
}

impl Opened {
    fn open(dir: &Path) -> Result<Self, DataError> {
        let err = |error| DataError::Dataset {
            dir: dir.to_owned(),
            error,
        };
        let robot = pushsense_shared::dataset::manifest(dir)
            .map_err(err)?
            .robot
            .is_some();
        Ok(if robot {
            Opened::Robot(RobotDataset::open(dir).map_err(err)?)
        } else {
            Opened::Single(Dataset::open(dir).map_err(err)?)
        })
    }

    fn manifest(&self) -> &DatasetManifest {
        match self {
            Opened::Single(d) => &d.manifest,
            Opened::Robot(d) => &d.manifest,
        }
    }

    fn kind(&self) -> &'static str {
        match self {
            Opened::Single(_) => "a single-motor",
            Opened::Robot(_) => "a robot",
        }
    }

    /// The sample the runtime would receive.
    fn sample(&self, run: usize, k: usize) -> MotorSample {
        match self {
            Opened::Single(d) => MotorSample::single(0, 0, d.motor_channel(run, k)),
            Opened::Robot(d) => d.sample(run, k),
        }
    }

    /// The mass of run `run`'s robot (what its runtime is configured with), NaN for a single
    /// motor.
    fn robot_mass_kg(&self, run: usize) -> f32 {
        match self {
            Opened::Single(_) => f32::NAN,
            Opened::Robot(d) => d.mass_kg(run) as f32,
        }
    }

    /// (label, truth) of `output`, `None` if this kind of dataset does not have it.
    fn truth(&self, run: usize, k: usize, output: OutputKind) -> Option<(f32, f32)> {
        match (self, output) {
            (Opened::Single(d), OutputKind::Force) => {
                let t = d.truth(run, k);
                Some((t.label_n, t.external_force_n))
            }
            (Opened::Robot(d), OutputKind::ForceX | OutputKind::ForceY | OutputKind::TorqueZ) => {
                // ROBOT_TRUTH_CHANNELS starts force_x_n, force_y_n, torque_z_nm.
                let v = d.truth.get(run, k, output.code() as usize - 1);
                Some((v, v))
            }
            _ => None,
        }
    }
}

/// Runs of each split.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Split {
    /// Training runs.
    pub train: Vec<RunRef>,
    /// Validation runs (for early stopping).
    pub validation: Vec<RunRef>,
    /// Held-out test runs.
    pub test: Vec<RunRef>,
}

impl Split {
    /// Shuffles all runs with `seed`, keeps 20 % for test and 10 % of the rest for
    /// validation (rounded to the nearest run).
    pub fn by_run(corpus: &Corpus, seed: u64) -> Result<Self, DataError> {
        let mut runs = corpus.all_runs();
        let total = runs.len();
        SplitMix64::new(seed).shuffle(&mut runs);
        let n_test = (total as f64 * 0.2).round() as usize;
        let n_val = ((total - n_test) as f64 * 0.1).round() as usize;
        let test = runs.split_off(total - n_test);
        let validation = runs.split_off(runs.len() - n_val);
        let train = runs
            .into_iter()
            .flat_map(|r| std::iter::repeat_n(r, corpus.sources[r.source].weight))
            .collect();
        let split = Split {
            train,
            validation,
            test,
        };
        for (name, part) in [
            ("train", &split.train),
            ("validation", &split.validation),
            ("test", &split.test),
        ] {
            if part.is_empty() {
                return Err(DataError::EmptySplit {
                    split: name,
                    runs: total,
                });
            }
        }
        Ok(split)
    }
}

/// Margin of the accepted input range on each side, as a fraction of the training range:
/// `[min − m·(max − min), max + m·(max − min)]` over the training split. 10 %: fresh draws of
/// the training families stay inside (their extremes are the scenario bounds), a drive from
/// outside the trained envelope (a 40 V DC link on a 5–18 V model) is far outside.
pub const INPUT_RANGE_MARGIN: f32 = 0.1;

/// z-score statistics and accepted input ranges (from the training split).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalisation {
    /// Per input signal.
    pub input_mean: Vec<f32>,
    /// Per input signal.
    pub input_std: Vec<f32>,
    /// Lowest accepted value per input (training minimum less [`INPUT_RANGE_MARGIN`]).
    pub input_min: Vec<f32>,
    /// Highest accepted value per input (training maximum plus the margin).
    pub input_max: Vec<f32>,
    /// Per output (N, N·m).
    pub output_mean: Vec<f32>,
    /// Per output.
    pub output_std: Vec<f32>,
    /// The kinds of drive per motor role of the training data: the model flags samples of
    /// other kinds `OUT_OF_RANGE`.
    pub drives: DriveKinds,
}

impl Normalisation {
    /// Mean and standard deviation of every input and output, and the inputs' ranges, over
    /// the samples of `runs` that are not masked.
    pub fn of(corpus: &Corpus, runs: &[RunRef]) -> Result<Self, DataError> {
        Self::with_fallback(corpus, runs, |_| None)
    }

    /// [`Self::of`] for fine-tuning a model that reads `init_signals` with the statistics
    /// `init`: an input the new data hold constant (a recorded robot's one mass) keeps
    /// `init`'s mean and standard deviation — the new data say nothing of its spread; other
    /// constant channels are refused as by [`Self::of`]. Each input's accepted range is
    /// `init`'s widened by the new data's (an input `init` does not read: the new data's
    /// alone): tuned from `init`'s function, the model keeps most of it within the kinds of
    /// drive it is tuned on (BENCHMARKS.md "Fine-tuning the robot model on the user's
    /// robot"). The kinds of drive are the new data's alone: tuned on one kind, it forgets
    /// another's (a six-step model tuned on FOC runs only is 4× off on six-step robots) and
    /// says so.
    pub fn for_fine_tuning(
        corpus: &Corpus,
        runs: &[RunRef],
        init: &Normalisation,
        init_signals: &[InputSignal],
    ) -> Result<Self, DataError> {
        let in_init = |j: usize| init_signals.iter().position(|s| *s == corpus.signals[j]);
        let mut norm = Self::with_fallback(corpus, runs, |j| {
            in_init(j).map(|k| (init.input_mean[k], init.input_std[k]))
        })?;
        for j in 0..corpus.signals.len() {
            if let Some(k) = in_init(j) {
                norm.input_min[j] = norm.input_min[j].min(init.input_min[k]);
                norm.input_max[j] = norm.input_max[j].max(init.input_max[k]);
            }
        }
        Ok(norm)
    }

    /// [`Self::of`], with `fallback(j)`'s (mean, std) for input `j` where the data hold it
    /// constant.
    fn with_fallback(
        corpus: &Corpus,
        runs: &[RunRef],
        fallback: impl Fn(usize) -> Option<(f32, f32)>,
    ) -> Result<Self, DataError> {
        let (n_sig, n_out) = (corpus.signals.len(), corpus.outputs.len());
        let mut sum = vec![0f64; n_sig + n_out];
        let mut sq = vec![0f64; n_sig + n_out];
        let mut lo = vec![f32::INFINITY; n_sig];
        let mut hi = vec![f32::NEG_INFINITY; n_sig];
        let mut count = 0usize;
        for &r in runs {
            let rows = corpus
                .inputs(r)
                .chunks_exact(n_sig)
                .zip(corpus.label(r).chunks_exact(n_out))
                .filter(|(x, _)| !x[0].is_nan());
            for (x, y) in rows {
                count += 1;
                for (j, &v) in x.iter().chain(y).enumerate() {
                    sum[j] += v as f64;
                    sq[j] += v as f64 * v as f64;
                }
                for (j, &v) in x.iter().enumerate() {
                    lo[j] = lo[j].min(v);
                    hi[j] = hi[j].max(v);
                }
            }
        }
        let n = count as f64;
        let mut mean = Vec::with_capacity(n_sig + n_out);
        let mut std = Vec::with_capacity(n_sig + n_out);
        let margin = |j: usize| INPUT_RANGE_MARGIN * (hi[j] - lo[j]);
        let input_min: Vec<f32> = (0..n_sig).map(|j| lo[j] - margin(j)).collect();
        let input_max: Vec<f32> = (0..n_sig).map(|j| hi[j] + margin(j)).collect();
        for j in 0..n_sig + n_out {
            let m = sum[j] / n;
            let s = (sq[j] / n - m * m).max(0.0).sqrt();
            let constant = s.is_nan() || s <= 1e-9 * m.abs().max(1.0);
            if let Some((m, s)) = (constant && j < n_sig && count > 0)
                .then(|| fallback(j))
                .flatten()
            {
                mean.push(m);
                std.push(s);
                continue;
            }
            if constant {
                return Err(DataError::ConstantChannel {
                    channel: if j < n_sig {
                        corpus.signals[j].name()
                    } else {
                        corpus.outputs[j - n_sig].name()
                    },
                });
            }
            mean.push(m as f32);
            std.push(s as f32);
        }
        let drives = runs.iter().fold(DriveKinds::NONE, |d, r| {
            d.union(corpus.sources[r.source].drives)
        });
        Ok(Normalisation {
            drives,
            input_min,
            input_max,
            output_mean: mean[n_sig..].to_vec(),
            output_std: std[n_sig..].to_vec(),
            input_mean: mean[..n_sig].to_vec(),
            input_std: std[..n_sig].to_vec(),
        })
    }

    /// The z-scored inputs of a run, `[samples][signals]`.
    pub fn inputs(&self, raw: &[f32]) -> Vec<f32> {
        let n = self.input_mean.len();
        raw.chunks_exact(n)
            .flat_map(|x| {
                x.iter()
                    .zip(&self.input_mean)
                    .zip(&self.input_std)
                    .map(|((&v, &m), &s)| (v - m) / s)
            })
            .collect()
    }

    /// z-scored labels, `[samples][outputs]` in and out.
    pub fn labels(&self, y: &[f32]) -> Vec<f32> {
        let n = self.output_mean.len();
        y.iter()
            .enumerate()
            .map(|(k, &v)| (v - self.output_mean[k % n]) / self.output_std[k % n])
            .collect()
    }

    /// Outputs in physical units from their z-scores, `[samples][outputs]` in and out.
    pub fn physical(&self, z: &[f32]) -> Vec<f32> {
        let n = self.output_mean.len();
        z.iter()
            .enumerate()
            .map(|(k, &v)| v * self.output_std[k % n] + self.output_mean[k % n])
            .collect()
    }

    /// The standard deviation the scored error is normalised by: the force's for one output,
    /// the root mean square of the outputs' otherwise (the push magnitude's scale).
    pub fn scoring_std(&self) -> f64 {
        let n = self.output_std.len() as f64;
        (self
            .output_std
            .iter()
            .map(|&s| s as f64 * s as f64)
            .sum::<f64>()
            / n)
            .sqrt()
    }
}

/// Windows of `len` samples every `stride` samples of `runs` runs of `samples` samples each:
/// `(run position, first sample)`.
pub fn windows(runs: usize, samples: usize, len: usize, stride: usize) -> Vec<(usize, usize)> {
    (0..runs)
        .flat_map(|run| {
            (0..)
                .map(move |k| k * stride)
                .take_while(move |&s| s + len <= samples)
                .map(move |start| (run, start))
        })
        .collect()
}

/// Z-scored inputs and labels of the runs, kept in memory for fast batching; a masked
/// sample's inputs and labels are NaN.
#[derive(Debug, Clone)]
pub struct Prepared {
    /// `[run][samples][signals]` z-scored, indexed like the `runs` given to [`Prepared::new`].
    pub inputs: Vec<Vec<f32>>,
    /// `[run][samples][outputs]` z-scored labels.
    pub labels: Vec<Vec<f32>>,
    /// Signals per sample.
    pub signals: usize,
    /// Outputs per sample.
    pub outputs: usize,
}

impl Prepared {
    /// Z-scores `runs` with `norm`.
    pub fn new(corpus: &Corpus, runs: &[RunRef], norm: &Normalisation) -> Self {
        Prepared {
            inputs: runs
                .iter()
                .map(|&r| norm.inputs(corpus.inputs(r)))
                .collect(),
            labels: runs
                .iter()
                .map(|&r| {
                    let mut y = norm.labels(corpus.label(r));
                    // A masked sample has no target.
                    let (n, o) = (corpus.signals.len(), corpus.outputs.len());
                    for (x, y) in corpus.inputs(r).chunks_exact(n).zip(y.chunks_exact_mut(o)) {
                        if x[0].is_nan() {
                            y.fill(f32::NAN);
                        }
                    }
                    y
                })
                .collect(),
            signals: corpus.signals.len(),
            outputs: corpus.outputs.len(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn corpus(runs: usize, samples: usize) -> Corpus {
        let n = runs * samples;
        Corpus {
            sources: vec![Source {
                dir: "mem".into(),
                id: "mem".into(),
                inputs: (0..2 * n).map(|k| (k % 7) as f32).collect(),
                label: (0..n).map(|k| (k % 5) as f32).collect(),
                force: vec![0.0; n],
                runs,
                masked: 0,
                drives: DriveKinds::NONE,
                weight: 1,
            }],
            signals: InputSignal::DEFAULT_INPUTS.to_vec(),
            outputs: vec![OutputKind::Force],
            sample_rate_hz: 1000.0,
            samples,
        }
    }

    #[test]
    fn split_is_by_run_disjoint_and_deterministic() {
        let c = corpus(50, 10);
        let s = Split::by_run(&c, 1).unwrap();
        assert_eq!(
            (s.train.len(), s.validation.len(), s.test.len()),
            (36, 4, 10)
        );
        let mut all: Vec<_> = s
            .train
            .iter()
            .chain(&s.validation)
            .chain(&s.test)
            .map(|r| r.run)
            .collect();
        all.sort();
        assert_eq!(all, (0..50).collect::<Vec<_>>());
        assert_eq!(Split::by_run(&c, 1).unwrap(), s);
        assert_ne!(Split::by_run(&c, 2).unwrap(), s);
    }

    #[test]
    fn a_weight_repeats_a_datasets_training_runs_only() {
        let mut c = corpus(50, 10);
        let mut second = c.sources[0].clone();
        second.dir = "mem2".into();
        c.sources.push(second);
        let plain = Split::by_run(&c, 1).unwrap();
        c.set_weights(&[3, 1]).unwrap();
        let weighted = Split::by_run(&c, 1).unwrap();
        assert_eq!(weighted.validation, plain.validation);
        assert_eq!(weighted.test, plain.test);
        let count = |s: &Split, source| s.train.iter().filter(|r| r.source == source).count();
        assert_eq!(count(&weighted, 0), 3 * count(&plain, 0));
        assert_eq!(count(&weighted, 1), count(&plain, 1));
        // A checkpoint of the weighted training is not one of the plain training.
        assert_eq!(c.id(), "mem*3+mem");
        for bad in [&[1][..], &[1, 0], &[1, 1, 1]] {
            let err = c.set_weights(bad).unwrap_err();
            assert!(
                matches!(err, DataError::Weights { datasets: 2, .. }),
                "{err}"
            );
        }
    }

    #[test]
    fn too_few_runs_is_an_empty_split() {
        let err = Split::by_run(&corpus(3, 10), 1).unwrap_err();
        assert!(
            matches!(err, DataError::EmptySplit { runs: 3, .. }),
            "{err}"
        );
    }

    #[test]
    fn statistics_come_from_the_given_runs() {
        let mut c = corpus(2, 4);
        c.sources[0].label = vec![1.0, 1.0, 3.0, 3.0, 100.0, 100.0, 100.0, 100.0];
        let n = Normalisation::of(&c, &[RunRef { source: 0, run: 0 }]).unwrap();
        assert_eq!((n.output_mean[0], n.output_std[0]), (2.0, 1.0));
        assert_eq!(n.labels(&[3.0]), [1.0]);
        assert_eq!(n.physical(&[1.0]), [3.0]);
        // Signal 0 of run 0 takes 0, 2, 4, 6: the range 0..=6 widened by 10 % of 6.
        assert_eq!((n.input_min[0], n.input_max[0]), (0.0 - 0.6, 6.0 + 0.6));
        c.sources[0].label = vec![5.0; 8];
        let err = Normalisation::of(&c, &c.all_runs()).unwrap_err();
        assert!(matches!(
            err,
            DataError::ConstantChannel { channel: "label_n" }
        ));
    }

    #[test]
    fn windows_tile_each_run() {
        let w = windows(2, 250, 100, 100);
        assert_eq!(w, [(0, 0), (0, 100), (1, 0), (1, 100)]);
        assert_eq!(windows(2, 250, 100, 50).len(), 2 * 4);
    }
}
