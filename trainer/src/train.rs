//! The training loop: epochs of shuffled batches, validation, early stopping, checkpoints.

use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use pushsense_eval::metrics::WINDOW_LEN;
use serde::{Deserialize, Serialize};

use crate::config::{TargetMode, TrainConfig};
use crate::data::{Corpus, Normalisation, Prepared, Split, windows};
use crate::engine::{
    Adam, Shard, clip_gradient, loss_and_gradient, partition, predict_streaming, predict_windows,
    time_major,
};
use crate::lstm::{Readout, Shape, State};
use crate::model::{
    DataRef, EpochRecord, MODEL_FORMAT, MODEL_VERSION, TRAINER_VERSION, TrainedModel,
};
use pushsense_shared::rng::SplitMix64;

/// Why training stopped without a model.
#[derive(Debug)]
pub enum TrainError {
    /// Ctrl-C: the checkpoint was saved; `--resume` continues.
    Interrupted {
        /// The checkpoint file.
        checkpoint: PathBuf,
    },
    /// The checkpoint could not be read or written, or belongs to another training.
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The loss became NaN or infinite (diverged: lower the learning rate).
    Diverged {
        /// Epoch.
        epoch: usize,
    },
    /// The model to start from (`--init`) does not fit this training (what differs).
    Init(String),
}

impl fmt::Display for TrainError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TrainError::Interrupted { checkpoint } => write!(
                f,
                "interrupted; checkpoint saved to {} (continue with --resume)",
                checkpoint.display()
            ),
            TrainError::Checkpoint { path, reason } => {
                write!(f, "checkpoint {}: {reason}", path.display())
            }
            TrainError::Init(why) => write!(f, "--init model: {why}"),
            TrainError::Diverged { epoch } => write!(
                f,
                "the training loss is not finite in epoch {epoch}; lower learning_rate"
            ),
        }
    }
}

impl core::error::Error for TrainError {}

/// Everything needed to continue a training exactly where it stopped.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Checkpoint {
    /// The configuration (must match on resume).
    pub config: TrainConfig,
    /// The data's identity (must match on resume).
    pub data_id: String,
    /// Epoch in progress (0-based).
    pub epoch: usize,
    /// Next batch of that epoch.
    pub next_batch: usize,
    /// Sum of squared errors and element count so far in this epoch.
    pub epoch_sse: f64,
    /// Elements so far in this epoch.
    pub epoch_count: usize,
    /// Current parameters.
    pub params: Vec<f32>,
    /// Optimiser state.
    pub adam: Adam,
    /// Best validation loss, its epoch and parameters.
    pub best: Option<(f64, usize, Vec<f32>)>,
    /// Finished epochs.
    pub history: Vec<EpochRecord>,
    /// Training seconds so far.
    pub seconds: f64,
}

/// Writes `bytes` to `path` through a temporary sibling and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
    let result = std::fs::write(&tmp, bytes).and_then(|_| std::fs::rename(&tmp, path));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

impl Checkpoint {
    fn save(&self, path: &Path) -> Result<(), TrainError> {
        let err = |reason: String| TrainError::Checkpoint {
            path: path.to_owned(),
            reason,
        };
        let json = serde_json::to_vec(self).map_err(|e| err(e.to_string()))?;
        write_atomic(path, &json).map_err(|e| err(e.to_string()))
    }

    /// Reads a checkpoint and checks it belongs to `config` and `data_id`.
    pub fn load(path: &Path, config: &TrainConfig, data_id: &str) -> Result<Self, TrainError> {
        let err = |reason: String| TrainError::Checkpoint {
            path: path.to_owned(),
            reason,
        };
        let text = std::fs::read(path).map_err(|e| err(e.to_string()))?;
        let c: Checkpoint = serde_json::from_slice(&text).map_err(|e| err(e.to_string()))?;
        if &c.config != config {
            return Err(err("it was made with a different configuration".into()));
        }
        if c.data_id != data_id {
            return Err(err(format!(
                "it was made from other data ({}, now {data_id})",
                c.data_id
            )));
        }
        Ok(c)
    }
}

/// Called after every batch with (epoch, batch, batches in the epoch, running train loss) and
/// after every epoch with its record.
pub trait Progress {
    /// A new epoch of `batches` batches starts.
    fn epoch_start(&mut self, epoch: usize, batches: usize, done: usize);
    /// A batch finished.
    fn batch(&mut self, loss: f64);
    /// An epoch finished.
    fn epoch_end(&mut self, record: &EpochRecord);
}

/// A [`Progress`] that does nothing (tests, library use).
pub struct Quiet;

impl Progress for Quiet {
    fn epoch_start(&mut self, _: usize, _: usize, _: usize) {}
    fn batch(&mut self, _: f64) {}
    fn epoch_end(&mut self, _: &EpochRecord) {}
}

/// The prepared training problem.
pub struct Problem<'a> {
    /// The configuration.
    pub config: &'a TrainConfig,
    /// The data.
    pub corpus: &'a Corpus,
    /// The split.
    pub split: Split,
    /// Training-split statistics.
    pub norm: Normalisation,
    train: Prepared,
    validation: Prepared,
    shape: Shape,
}

impl<'a> Problem<'a> {
    /// Splits the corpus and z-scores it with training statistics.
    pub fn new(
        config: &'a TrainConfig,
        corpus: &'a Corpus,
    ) -> Result<Self, crate::data::DataError> {
        Self::with_init(config, corpus, None)
    }

    /// [`Self::new`] for fine-tuning `init` ([`Self::start_from`]): an input the data hold
    /// constant keeps `init`'s statistics instead of being refused — one robot's recording
    /// has one mass — and the accepted input ranges are `init`'s widened by the data's
    /// ([`Normalisation::for_fine_tuning`]).
    pub fn with_init(
        config: &'a TrainConfig,
        corpus: &'a Corpus,
        init: Option<&TrainedModel>,
    ) -> Result<Self, crate::data::DataError> {
        let split = Split::by_run(corpus, config.seed)?;
        if corpus.samples < WINDOW_LEN {
            return Err(crate::data::DataError::TooShort {
                samples: corpus.samples,
                needed: WINDOW_LEN,
            });
        }
        let norm = match init {
            Some(m) => Normalisation::for_fine_tuning(
                corpus,
                &split.train,
                &m.normalisation,
                &m.config.signals(),
            )?,
            None => Normalisation::of(corpus, &split.train)?,
        };
        let train = Prepared::new(corpus, &split.train, &norm);
        let validation = Prepared::new(corpus, &split.validation, &norm);
        let shape = Shape {
            inputs: corpus.signals.len(),
            hidden: config.hidden,
            layers: config.layers,
            outputs: corpus.outputs.len(),
        };
        Ok(Problem {
            config,
            corpus,
            split,
            norm,
            train,
            validation,
            shape,
        })
    }

    /// A training of this problem at epoch 0 from `params`.
    fn fresh_checkpoint(&self, params: Vec<f32>) -> Checkpoint {
        Checkpoint {
            config: self.config.clone(),
            data_id: self.corpus.id(),
            epoch: 0,
            next_batch: 0,
            epoch_sse: 0.0,
            epoch_count: 0,
            params,
            adam: Adam::new(self.shape.num_params(), self.config.learning_rate),
            best: None,
            history: Vec::new(),
            seconds: 0.0,
        }
    }

    /// A training at epoch 0 that starts from `init`'s parameters (`trainer train --init`,
    /// fine-tuning a shipped model on new data) instead of random ones: the same layers,
    /// hidden size, outputs and mode are required, and every input of `init` must be one of
    /// this training's. Inputs `init` does not read (a drive's signed `motor_current`, say)
    /// join with zero weights. This problem's normalisation comes from the new data; the
    /// parameters are re-expressed for it exactly (layer 0's input weights and biases absorb
    /// the new input statistics, the head the new output ones), so training starts from the
    /// very function `init` computes.
    pub fn start_from(&self, init: &TrainedModel) -> Result<Checkpoint, TrainError> {
        let differs = |what: &str, a: String, b: String| {
            TrainError::Init(format!("its {what} is {a}, this training's {b}"))
        };
        let same_inputs = Shape {
            inputs: self.shape.inputs,
            ..init.shape
        };
        if same_inputs != self.shape {
            return Err(differs(
                "shape",
                format!("{:?}", init.shape),
                format!("{:?}", self.shape),
            ));
        }
        let (a, b) = (init.config.signals(), self.config.signals());
        // For each of this training's inputs, the same input's index in `init`.
        let sources: Vec<Option<usize>> = b.iter().map(|s| a.iter().position(|x| x == s)).collect();
        if let Some(missing) = a.iter().find(|s| !b.contains(s)) {
            return Err(TrainError::Init(format!(
                "it reads {missing:?}, which this training's inputs {b:?} lack"
            )));
        }
        let (a, b) = (init.config.output_kinds(), self.config.output_kinds());
        if a != b {
            return Err(differs("outputs", format!("{a:?}"), format!("{b:?}")));
        }
        if init.config.mode != self.config.mode {
            return Err(differs(
                "mode",
                format!("{:?}", init.config.mode),
                format!("{:?}", self.config.mode),
            ));
        }
        let (params, norm) = widened(
            &init.shape,
            &init.params,
            &init.normalisation,
            &self.norm,
            &sources,
        );
        let params = renormalised(&self.shape, &params, &norm, &self.norm);
        Ok(self.fresh_checkpoint(params))
    }

    /// The model of a finished training of this problem.
    fn trained_model(
        &self,
        params: Vec<f32>,
        history: Vec<EpochRecord>,
        best_epoch: usize,
        best_val_loss: f64,
        train_seconds: f64,
    ) -> TrainedModel {
        TrainedModel {
            format: MODEL_FORMAT.into(),
            version: MODEL_VERSION,
            trainer: TRAINER_VERSION.into(),
            config: self.config.clone(),
            shape: self.shape(),
            params,
            normalisation: self.norm.clone(),
            history,
            best_epoch,
            best_val_loss,
            train_seconds,
            data: self
                .corpus
                .sources
                .iter()
                .map(|s| DataRef {
                    dir: s.dir.clone(),
                    id: s.id.clone(),
                    weight: s.weight,
                })
                .collect(),
            sample_rate_hz: self.corpus.sample_rate_hz,
            split: self.split.clone(),
        }
    }

    /// The network's sizes.
    pub fn shape(&self) -> Shape {
        self.shape
    }

    /// The mean of each of the `outputs` labels over samples `start..start + len`, masked
    /// (NaN) samples left out; NaN when all are masked.
    fn window_target(labels: &[f32], outputs: usize, start: usize, len: usize) -> Vec<f32> {
        let mut sum = vec![0f32; outputs];
        let mut count = 0;
        for row in labels[start * outputs..(start + len) * outputs].chunks_exact(outputs) {
            if row[0].is_nan() {
                continue;
            }
            count += 1;
            for (s, &y) in sum.iter_mut().zip(row) {
                *s += y;
            }
        }
        sum.iter().map(|s| s / count as f32).collect()
    }

    /// The normalised validation MSE of `params`.
    pub fn validation_loss(&self, params: &[f32]) -> f64 {
        let threads = self.config.worker_threads();
        let v = &self.validation;
        let n = v.signals;
        match self.config.mode {
            TargetMode::Window => {
                let len = WINDOW_LEN;
                let ws = windows(v.inputs.len(), self.corpus.samples, len, len);
                let slices: Vec<&[f32]> = ws
                    .iter()
                    .map(|&(r, s)| &v.inputs[r][s * n..(s + len) * n])
                    .collect();
                let o = v.outputs;
                let y = predict_windows(&self.shape, params, &slices, len, threads);
                let errors: Vec<f64> = ws
                    .iter()
                    .zip(y.chunks_exact(o))
                    .flat_map(|(&(r, s), e)| {
                        let target = Self::window_target(&v.labels[r], o, s, len);
                        e.iter()
                            .zip(target)
                            .filter(|(_, t)| !t.is_nan())
                            .map(|(&e, t)| ((e - t) as f64).powi(2))
                            .collect::<Vec<_>>()
                    })
                    .collect();
                errors.iter().sum::<f64>() / errors.len().max(1) as f64
            }
            TargetMode::Streaming => {
                let seqs: Vec<&[f32]> = v.inputs.iter().map(|x| x.as_slice()).collect();
                let y = predict_streaming(&self.shape, params, &seqs, self.corpus.samples, threads);
                let (mut sse, mut count) = (0.0, 0);
                for (est, lab) in y.iter().zip(&v.labels) {
                    for (&e, &l) in est.iter().zip(lab).filter(|(_, l)| !l.is_nan()) {
                        sse += ((e - l) as f64).powi(2);
                        count += 1;
                    }
                }
                sse / count.max(1) as f64
            }
        }
    }

    /// Trains from `resume` (or from scratch), saving `checkpoint` after every epoch and when
    /// `stop` becomes true (then returns [`TrainError::Interrupted`]).
    pub fn train(
        &self,
        resume: Option<Checkpoint>,
        checkpoint: &Path,
        stop: &AtomicBool,
        progress: &mut dyn Progress,
    ) -> Result<TrainedModel, TrainError> {
        let cfg = self.config;
        let shape = self.shape;
        let threads = cfg.worker_threads();
        let mut ck = resume.unwrap_or_else(|| self.fresh_checkpoint(shape.init(cfg.seed)));
        let mut grad = vec![0.0f32; shape.num_params()];
        let t = &self.train;
        let n = t.signals;
        let len = WINDOW_LEN;
        let all_windows = windows(t.inputs.len(), self.corpus.samples, len, cfg.window_stride);
        let mut started = Instant::now();
        let elapsed =
            |ck: &Checkpoint, started: Instant| ck.seconds + started.elapsed().as_secs_f64();
        while ck.epoch < cfg.max_epochs {
            let since_best = ck
                .best
                .as_ref()
                .map_or(0, |b| ck.epoch.saturating_sub(b.1 + 1));
            if ck.best.is_some() && since_best >= cfg.patience {
                break;
            }
            let mut rng =
                SplitMix64::new(cfg.seed ^ (ck.epoch as u64 + 1).wrapping_mul(0x9E37_79B9));
            let batches = match cfg.mode {
                TargetMode::Window => {
                    let mut order = all_windows.clone();
                    rng.shuffle(&mut order);
                    order
                        .chunks(cfg.batch_size)
                        .map(|c| c.to_vec())
                        .collect::<Vec<_>>()
                }
                TargetMode::Streaming => {
                    let mut order: Vec<(usize, usize)> =
                        (0..t.inputs.len()).map(|r| (r, 0)).collect();
                    rng.shuffle(&mut order);
                    order.chunks(cfg.batch_size).map(|c| c.to_vec()).collect()
                }
            };
            progress.epoch_start(ck.epoch, batches.len(), ck.next_batch);
            for batch in &batches[ck.next_batch..] {
                if stop.load(Ordering::Relaxed) {
                    ck.seconds = elapsed(&ck, started);
                    ck.save(checkpoint)?;
                    return Err(TrainError::Interrupted {
                        checkpoint: checkpoint.to_owned(),
                    });
                }
                let parts = partition(batch, threads);
                match cfg.mode {
                    TargetMode::Window => {
                        let mut shards: Vec<Shard> = parts
                            .iter()
                            .map(|p| Shard {
                                x: time_major(p.len(), len, n, |k| {
                                    let (r, s) = p[k];
                                    &t.inputs[r][s * n..]
                                }),
                                target: p
                                    .iter()
                                    .flat_map(|&(r, s)| {
                                        Self::window_target(&t.labels[r], t.outputs, s, len)
                                    })
                                    .collect(),
                                batch: p.len(),
                                state: State::zeros(&shape, p.len()),
                            })
                            .collect();
                        let (sse, count) = loss_and_gradient(
                            &shape,
                            &ck.params,
                            &mut shards,
                            len,
                            Readout::LastStep,
                            &mut grad,
                        );
                        clip_gradient(&mut grad, cfg.grad_clip);
                        ck.adam.step(&mut ck.params, &grad);
                        ck.epoch_sse += sse;
                        ck.epoch_count += count;
                    }
                    TargetMode::Streaming => {
                        let mut states: Vec<State<f32>> = parts
                            .iter()
                            .map(|p| State::zeros(&shape, p.len()))
                            .collect();
                        let mut start = 0;
                        while start < self.corpus.samples {
                            let steps = cfg.bptt.min(self.corpus.samples - start);
                            let mut shards: Vec<Shard> = parts
                                .iter()
                                .zip(states.drain(..))
                                .map(|(p, state)| Shard {
                                    x: time_major(p.len(), steps, n, |k| {
                                        &t.inputs[p[k].0][start * n..]
                                    }),
                                    target: time_major(p.len(), steps, t.outputs, |k| {
                                        &t.labels[p[k].0][start * t.outputs..]
                                    }),
                                    batch: p.len(),
                                    state,
                                })
                                .collect();
                            let (sse, count) = loss_and_gradient(
                                &shape,
                                &ck.params,
                                &mut shards,
                                steps,
                                Readout::AllSteps,
                                &mut grad,
                            );
                            clip_gradient(&mut grad, cfg.grad_clip);
                            ck.adam.step(&mut ck.params, &grad);
                            ck.epoch_sse += sse;
                            ck.epoch_count += count;
                            states = shards.into_iter().map(|s| s.state).collect();
                            start += steps;
                        }
                    }
                }
                let train_loss = ck.epoch_sse / ck.epoch_count.max(1) as f64;
                if !train_loss.is_finite() {
                    return Err(TrainError::Diverged { epoch: ck.epoch });
                }
                ck.next_batch += 1;
                progress.batch(train_loss);
            }
            let train_loss = ck.epoch_sse / ck.epoch_count.max(1) as f64;
            let val_loss = self.validation_loss(&ck.params);
            if !val_loss.is_finite() {
                return Err(TrainError::Diverged { epoch: ck.epoch });
            }
            let record = EpochRecord {
                epoch: ck.epoch,
                train_loss,
                val_loss,
                seconds: elapsed(&ck, started),
            };
            progress.epoch_end(&record);
            ck.history.push(record);
            if ck.best.as_ref().is_none_or(|b| val_loss < b.0) {
                ck.best = Some((val_loss, ck.epoch, ck.params.clone()));
            }
            ck.epoch += 1;
            ck.next_batch = 0;
            ck.epoch_sse = 0.0;
            ck.epoch_count = 0;
            ck.seconds = elapsed(&ck, started);
            started = Instant::now();
            ck.save(checkpoint)?;
        }
        let (best_val, best_epoch, params) = ck
            .best
            .clone()
            .expect("max_epochs ≥ 1, so at least one epoch finished");
        Ok(self.trained_model(params, ck.history.clone(), best_epoch, best_val, ck.seconds))
    }
}

/// `params` of a model of `shape` and its normalisation `old`, for a model whose layer 0 reads
/// input `j` from the old model's input `sources[j]`, or is new to it (`None`: zero weights,
/// and `new`'s statistics, so that renormalising leaves them zero). The function computed is
/// unchanged.
fn widened(
    shape: &Shape,
    params: &[f32],
    old: &Normalisation,
    new: &Normalisation,
    sources: &[Option<usize>],
) -> (Vec<f32>, Normalisation) {
    let (gates, w0) = (4 * shape.hidden, shape.layer_offset(0));
    // Everything before layer 0's input rows, the rows, everything after them.
    let (lead, rest) = params.split_at(w0);
    let (rows, tail) = rest.split_at(shape.inputs * gates);
    let mut p = Vec::with_capacity(params.len() + sources.len() * gates - rows.len());
    p.extend_from_slice(lead);
    for &source in sources {
        match source {
            Some(j) => p.extend_from_slice(&rows[j * gates..(j + 1) * gates]),
            None => p.extend(std::iter::repeat_n(0.0, gates)),
        }
    }
    p.extend_from_slice(tail);
    let pick = |old: &[f32], new: &[f32]| -> Vec<f32> {
        sources
            .iter()
            .enumerate()
            .map(|(j, s)| s.map_or(new[j], |i| old[i]))
            .collect()
    };
    let norm = Normalisation {
        input_mean: pick(&old.input_mean, &new.input_mean),
        input_std: pick(&old.input_std, &new.input_std),
        input_min: pick(&old.input_min, &new.input_min),
        input_max: pick(&old.input_max, &new.input_max),
        ..old.clone()
    };
    (p, norm)
}

/// `params` (computing with normalisation `old`) re-expressed for normalisation `new`, the
/// same function of the raw inputs: with z = (x − μ)/σ, layer 0's input weight w of input j
/// becomes w·σₙ/σₒ and its gate bias gains w·(μₙ − μₒ)/σₒ; with y = ŷ·σ + μ, the head's weights
/// scale by σₒ/σₙ and its bias becomes (b·σₒ + μₒ − μₙ)/σₙ. In f64, rounded once.
fn renormalised(
    shape: &Shape,
    params: &[f32],
    old: &Normalisation,
    new: &Normalisation,
) -> Vec<f32> {
    let mut p: Vec<f64> = params.iter().map(|&x| f64::from(x)).collect();
    let gates = 4 * shape.hidden;
    let w0 = shape.layer_offset(0);
    let b0 = w0 + (shape.layer_inputs(0) + shape.hidden) * gates;
    for j in 0..shape.inputs {
        let (mo, so) = (f64::from(old.input_mean[j]), f64::from(old.input_std[j]));
        let (mn, sn) = (f64::from(new.input_mean[j]), f64::from(new.input_std[j]));
        for c in 0..gates {
            let w = p[w0 + j * gates + c];
            p[b0 + c] += w * (mn - mo) / so;
            p[w0 + j * gates + c] = w * sn / so;
        }
    }
    let (wo, outputs) = (shape.head_offset(), shape.outputs);
    let bo = wo + shape.hidden * outputs;
    for k in 0..outputs {
        let (mo, so) = (f64::from(old.output_mean[k]), f64::from(old.output_std[k]));
        let (mn, sn) = (f64::from(new.output_mean[k]), f64::from(new.output_std[k]));
        for u in 0..shape.hidden {
            p[wo + u * outputs + k] *= so / sn;
        }
        p[bo + k] = (p[bo + k] * so + mo - mn) / sn;
    }
    p.into_iter().map(|x| x as f32).collect()
}
