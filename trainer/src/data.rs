//! Training data: drive-sim datasets loaded and checked, split by run, z-scored with
//! training-split statistics, cut into windows or whole-run sequences.

use std::fmt;
use std::path::{Path, PathBuf};

use pushsense_shared::MotorChannel;
use pushsense_shared::dataset::{Dataset, DatasetError};
use pushsense_shared::rng::SplitMix64;
use pushsense_shared::weight_table::InputSignal;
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
    /// Selected inputs, raw units: `[runs][samples][signals]`.
    pub inputs: Vec<f32>,
    /// Label per sample, N: `[runs][samples]`.
    pub label: Vec<f32>,
    /// True external force per sample, N.
    pub force: Vec<f32>,
    /// Runs.
    pub runs: usize,
}

/// Every dataset of a training or evaluation, with common sample rate and run length.
#[derive(Debug, Clone)]
pub struct Corpus {
    /// The datasets, in command-line order.
    pub sources: Vec<Source>,
    /// The model's input signals.
    pub signals: Vec<InputSignal>,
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

impl Corpus {
    /// Opens every dataset and keeps the channels the model needs; checks that they agree in
    /// sample rate, run length, sampling and generator, and that every value is finite.
    pub fn load(dirs: &[PathBuf], signals: &[InputSignal]) -> Result<Self, DataError> {
        if dirs.is_empty() {
            return Err(DataError::NoData);
        }
        let mut sources = Vec::with_capacity(dirs.len());
        let mut first: Option<(f64, usize, String, String)> = None;
        for dir in dirs {
            let ds = Dataset::open(dir).map_err(|error| DataError::Dataset {
                dir: dir.clone(),
                error,
            })?;
            let m = &ds.manifest;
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
                for (what, expected, found) in checks {
                    if expected != found {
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
            sources.push(Self::select(dir, &ds, signals)?);
        }
        let (sample_rate_hz, samples, ..) = first.expect("at least one dataset");
        Ok(Corpus {
            sources,
            signals: signals.to_vec(),
            sample_rate_hz,
            samples,
        })
    }

    fn select(dir: &Path, ds: &Dataset, signals: &[InputSignal]) -> Result<Source, DataError> {
        let (runs, samples) = (ds.runs(), ds.samples_per_run());
        let mut inputs = Vec::with_capacity(runs * samples * signals.len());
        let mut label = Vec::with_capacity(runs * samples);
        let mut force = Vec::with_capacity(runs * samples);
        for run in 0..runs {
            for sample in 0..samples {
                let bad = |channel| DataError::NonFinite {
                    dir: dir.to_owned(),
                    run,
                    sample,
                    channel,
                };
                let channel = ds.motor_channel(run, sample);
                for &signal in signals {
                    let v = signal.of(&channel);
                    if !v.is_finite() {
                        return Err(bad(signal.name()));
                    }
                    inputs.push(v);
                }
                let truth = ds.truth(run, sample);
                if !truth.label_n.is_finite() {
                    return Err(bad("label_n"));
                }
                label.push(truth.label_n);
                if !truth.external_force_n.is_finite() {
                    return Err(bad("external_force_n"));
                }
                force.push(truth.external_force_n);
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
                ds.manifest.seed,
                fnv1a(&manifest_bytes)
            ),
            inputs,
            label,
            force,
            runs,
        })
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

    /// The drive channels of a run, rebuilt from its inputs (the model's signals set, the
    /// other fields NaN: the model reads only its own signals).
    pub fn channels(&self, r: RunRef) -> impl Iterator<Item = MotorChannel> + '_ {
        self.inputs(r)
            .chunks_exact(self.signals.len())
            .map(move |x| {
                let mut c = MotorChannel {
                    dc_current_a: f32::NAN,
                    dc_voltage_v: f32::NAN,
                    speed_rpm: f32::NAN,
                    motor_current_a: f32::NAN,
                    flags: 0,
                    ..MotorChannel::default()
                };
                for (&signal, &v) in self.signals.iter().zip(x) {
                    *signal.field(&mut c) = v;
                }
                c
            })
    }

    /// Labels of a run.
    pub fn label(&self, r: RunRef) -> &[f32] {
        &self.sources[r.source].label[r.run * self.samples..(r.run + 1) * self.samples]
    }

    /// True force of a run.
    pub fn force(&self, r: RunRef) -> &[f32] {
        &self.sources[r.source].force[r.run * self.samples..(r.run + 1) * self.samples]
    }

    /// The dataset ids joined (provenance).
    pub fn id(&self) -> String {
        self.sources
            .iter()
            .map(|s| s.id.as_str())
            .collect::<Vec<_>>()
            .join("+")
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
        let split = Split {
            train: runs,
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

/// z-score statistics (from the training split).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalisation {
    /// Per input signal.
    pub input_mean: Vec<f32>,
    /// Per input signal.
    pub input_std: Vec<f32>,
    /// Label mean, N.
    pub label_mean: f32,
    /// Label standard deviation, N.
    pub label_std: f32,
}

impl Normalisation {
    /// Mean and standard deviation of every input and the label over `runs`.
    pub fn of(corpus: &Corpus, runs: &[RunRef]) -> Result<Self, DataError> {
        let n_sig = corpus.signals.len();
        let mut sum = vec![0f64; n_sig + 1];
        let mut sq = vec![0f64; n_sig + 1];
        for &r in runs {
            for (x, &y) in corpus.inputs(r).chunks_exact(n_sig).zip(corpus.label(r)) {
                for (j, &v) in x.iter().chain([&y]).enumerate() {
                    sum[j] += v as f64;
                    sq[j] += v as f64 * v as f64;
                }
            }
        }
        let n = (runs.len() * corpus.samples) as f64;
        let mut mean = Vec::with_capacity(n_sig + 1);
        let mut std = Vec::with_capacity(n_sig + 1);
        for j in 0..=n_sig {
            let m = sum[j] / n;
            let s = (sq[j] / n - m * m).max(0.0).sqrt();
            if s.is_nan() || s <= 1e-9 * m.abs().max(1.0) {
                return Err(DataError::ConstantChannel {
                    channel: if j < n_sig {
                        corpus.signals[j].name()
                    } else {
                        "label_n"
                    },
                });
            }
            mean.push(m as f32);
            std.push(s as f32);
        }
        Ok(Normalisation {
            label_mean: mean[n_sig],
            label_std: std[n_sig],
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

    /// A z-scored label.
    pub fn label(&self, y: f32) -> f32 {
        (y - self.label_mean) / self.label_std
    }

    /// A label in newtons from its z-score.
    pub fn newtons(&self, z: f32) -> f32 {
        z * self.label_std + self.label_mean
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

/// Z-scored inputs and labels of the runs, kept in memory for fast batching.
#[derive(Debug, Clone)]
pub struct Prepared {
    /// `[run][samples][signals]` z-scored, indexed like the `runs` given to [`Prepared::new`].
    pub inputs: Vec<Vec<f32>>,
    /// `[run][samples]` z-scored labels.
    pub labels: Vec<Vec<f32>>,
    /// Signals per sample.
    pub signals: usize,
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
                .map(|&r| corpus.label(r).iter().map(|&y| norm.label(y)).collect())
                .collect(),
            signals: corpus.signals.len(),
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
            }],
            signals: InputSignal::DEFAULT_INPUTS.to_vec(),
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
        assert_eq!(n.label_mean, 2.0);
        assert_eq!(n.label_std, 1.0);
        assert_eq!(n.label(3.0), 1.0);
        assert_eq!(n.newtons(1.0), 3.0);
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
