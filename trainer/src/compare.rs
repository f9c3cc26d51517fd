//! `trainer compare`: the disturbance observer side by side with the LSTM on the same held-out
//! data and the same metrics ([`pushsense_eval::metrics`]).
//!
//! For each data set (cases 1–6, four families outside the first default model's training
//! range and two beyond the wide model's, each simulated with a seed no training or report
//! used) it scores, for each LSTM model given (the default model, and e.g. the wide model of
//! `trainer/scripts/train_wide.sh`), two estimators, then the observer twice:
//! * **⟨name⟩ float**: the trained f32 model (the trainer's forward pass);
//! * **⟨name⟩ fixed**: the weight table in the runtime's fixed-point estimator;
//! * **DOB identified**: the observer with the table's identified friction, run through
//!   `pushsense-runtime eval`'s code path ([`pushsense_eval::evaluate_dob`]: the same session
//!   policy as live);
//! * **DOB no friction**: the same observer with friction set to zero.
//!
//! Compute per sample is the mean single-thread time of one streaming step over every sample
//! of the first data set (inputs already in memory), for each estimator. For each LSTM and set
//! it also counts the samples whose input z-score leaves the fixed-point input range (±8,
//! `2^INPUT_RANGE_LOG2`: beyond it the runtime saturates the input).

use std::fmt;
use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use drive_sim::dataset::{GenerateOptions, generate};
use drive_sim::{GenerateError, Scenario, ScenarioError};
use pushsense_core::fixed::INPUT_RANGE_LOG2;
use pushsense_core::float::FloatState;
use pushsense_core::{Dob, Estimator, Kernel, Model};
use pushsense_eval::metrics::Metrics;
use pushsense_eval::{EvalError as DobEvalError, evaluate_dob};
use pushsense_shared::MotorChannel;
use pushsense_shared::dataset::{Dataset, DatasetError};
use pushsense_shared::observer_table::Friction;
use serde::{Deserialize, Serialize};

use crate::data::{Corpus, DataError};
use crate::evaluate::{EvalError, fixed_estimates, float_estimates};
use crate::model::TrainedModel;

/// Runs per data set by default.
pub const DEFAULT_RUNS: usize = 300;

/// The observer's two estimators, after the LSTMs' in table order.
pub const DOB_ESTIMATORS: [&str; 2] = ["DOB identified", "DOB no friction"];

/// The estimators compared, in table order: `⟨name⟩ float` and `⟨name⟩ fixed` per LSTM, then
/// [`DOB_ESTIMATORS`].
pub fn estimator_names(lstms: &[Lstm<'_>]) -> Vec<String> {
    lstms
        .iter()
        .flat_map(|l| [format!("{} float", l.name), format!("{} fixed", l.name)])
        .chain(DOB_ESTIMATORS.map(String::from))
        .collect()
}

/// One family of held-out runs.
#[derive(Debug, Clone)]
pub struct DataSet {
    /// Short name (table row).
    pub name: String,
    /// What it tests.
    pub description: String,
    /// The scenario, with its held-out seed.
    pub scenario: Scenario,
}

/// The default data sets: cases 1–6 with seeds 90001–90006, pushes of 100–200 N (seed 90007),
/// speeds 100–250 → 700–1000 rpm (90008), assisting pushes of −100…−60 N (90010), speeds
/// 1500–2000 → 2000–2400 rpm (90009), and beyond the wide LSTM's training range pushes of
/// 250–400 N (90011) and speeds 2400–2800 → 2600–3000 rpm (90012). The current default model
/// is trained over all of these ranges (trainer/scripts/train_default.sh), with other seeds.
pub fn default_sets() -> Result<Vec<DataSet>, ScenarioError> {
    let mut sets = Vec::new();
    for case in 1..=6u32 {
        let mut scenario = Scenario::case(case)?;
        scenario.file.seed = 90_000 + u64::from(case);
        let description = match case {
            1 => "300–400 rpm, push 60–100 N at 0.5 s for 0.25 s, label = push",
            2 => "as case 1, label = push + noise torque",
            3 => "speed step to 500–600 rpm at 0.3 s, push at 0.5 s for 0.25 s, label = push",
            4 => "as case 3, label = push + noise torque",
            5 => "speed step, push 0.125 s at a random time, label = push",
            _ => "as case 5, label = push + noise torque",
        };
        sets.push(DataSet {
            name: format!("case {case}"),
            description: description.into(),
            scenario,
        });
    }
    let extra = [
        (
            "pushes 100–200 N",
            "case 6 with pushes of 100–200 N (outside the first default LSTM's 60–100 N)",
            include_str!("../scenarios/push-100-200.toml"),
            "trainer/scenarios/push-100-200.toml",
            90_007,
        ),
        (
            "speeds 100–1000 rpm",
            "case 6 at 100–250 → 700–1000 rpm (outside the first default LSTM's 300–600 rpm)",
            include_str!("../scenarios/speed-outside.toml"),
            "trainer/scenarios/speed-outside.toml",
            90_008,
        ),
        (
            "assisting pushes −100…−60 N",
            "case 6 with pushes along the motion (the first default LSTM's all loaded the motor)",
            include_str!("../../models/dob/push-assist.toml"),
            "models/dob/push-assist.toml",
            90_010,
        ),
        (
            "speeds 1500–2400 rpm",
            "case 6 at 1500–2000 → 2000–2400 rpm (friction 12–30 N at the wheel)",
            include_str!("../../models/dob/speed-high.toml"),
            "models/dob/speed-high.toml",
            90_009,
        ),
        (
            "pushes 250–400 N",
            "case 6 with pushes of 250–400 N (beyond the wide LSTM's 40–220 N)",
            include_str!("../scenarios/wide-beyond-push.toml"),
            "trainer/scenarios/wide-beyond-push.toml",
            90_011,
        ),
        (
            "speeds 2400–3000 rpm",
            "case 6 at 2400–2800 → 2600–3000 rpm (beyond the wide LSTM's 100–2400 rpm)",
            include_str!("../scenarios/wide-beyond-speed.toml"),
            "trainer/scenarios/wide-beyond-speed.toml",
            90_012,
        ),
    ];
    for (name, description, text, source, seed) in extra {
        let mut scenario = Scenario::parse(text, Path::new(source))?;
        scenario.file.seed = seed;
        sets.push(DataSet {
            name: name.into(),
            description: description.into(),
            scenario,
        });
    }
    Ok(sets)
}

/// Why a comparison failed.
#[derive(Debug)]
pub enum CompareError {
    /// A data set could not be generated (the message names the directory).
    Generate(GenerateError),
    /// A generated data set could not be opened (the message names the file).
    Dataset(DatasetError),
    /// The trainer could not load a data set.
    Data(DataError),
    /// Scoring the LSTM failed.
    Lstm(EvalError),
    /// Scoring the observer failed.
    Dob(DobEvalError),
    /// The weight table was refused.
    Table(pushsense_core::ModelError),
    /// The work directory could not be prepared.
    Io {
        /// The path.
        path: PathBuf,
        /// The reason.
        reason: String,
    },
}

impl fmt::Display for CompareError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CompareError::Generate(e) => write!(f, "{e}"),
            CompareError::Dataset(e) => write!(f, "{e}"),
            CompareError::Data(e) => write!(f, "{e}"),
            CompareError::Lstm(e) => write!(f, "LSTM: {e}"),
            CompareError::Dob(e) => write!(f, "observer: {e}"),
            CompareError::Table(e) => write!(f, "weight table refused: {e}"),
            CompareError::Io { path, reason } => write!(f, "{}: {reason}", path.display()),
        }
    }
}

impl core::error::Error for CompareError {}

/// The estimators' metrics on one data set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SetResult {
    /// The set's name.
    pub name: String,
    /// What it tests.
    pub description: String,
    /// The family seed.
    pub seed: u64,
    /// Metrics in [`Comparison::estimators`] order.
    pub metrics: Vec<Metrics>,
    /// Per LSTM (in [`Comparison::lstms`] order): the share of samples with an input z-score
    /// beyond the fixed-point input range ±8 (saturated by the runtime).
    pub saturated_share: Vec<f64>,
    /// Per LSTM: the largest |input z-score| of any sample.
    pub max_abs_z: Vec<f32>,
}

/// Mean single-thread time of one streaming step, ns, in [`Comparison::estimators`] order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Timing {
    /// ns per sample.
    pub ns_per_sample: Vec<f64>,
    /// Samples timed per estimator.
    pub samples: usize,
    /// The set they were timed on.
    pub set: String,
}

/// One compared LSTM model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LstmInfo {
    /// Its name (the prefix of its estimators' names).
    pub name: String,
    /// Multiply-accumulates per step.
    pub macs_per_step: usize,
    /// The datasets it was trained on (their identities).
    pub trained_on: Vec<String>,
    /// Per-input z-score mean (training split), in its input order.
    pub input_mean: Vec<f32>,
    /// Per-input z-score standard deviation (training split).
    pub input_std: Vec<f32>,
}

/// The whole comparison.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Comparison {
    /// Runs per set.
    pub runs_per_set: usize,
    /// The estimators, in the order of every metrics and timing list.
    pub estimators: Vec<String>,
    /// The LSTM models, in estimator order.
    pub lstms: Vec<LstmInfo>,
    /// The observer table's checksum.
    pub dob_table_id: String,
    /// The observer's low-pass time constant, s.
    pub dob_time_constant_s: f32,
    /// Per set.
    pub sets: Vec<SetResult>,
    /// Compute per sample.
    pub timing: Timing,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CompareError + '_ {
    move |e| CompareError::Io {
        path: path.to_owned(),
        reason: e.to_string(),
    }
}

/// One LSTM model to compare.
#[derive(Debug, Clone, Copy)]
pub struct Lstm<'a> {
    /// The name its estimators carry (`LSTM` gives "LSTM float" and "LSTM fixed").
    pub name: &'a str,
    /// The trained model (float).
    pub model: &'a TrainedModel,
    /// Its weight table (fixed point).
    pub table: &'a [u8],
}

/// What is compared.
#[derive(Debug, Clone, Copy)]
pub struct Contenders<'a> {
    /// The LSTM models (at least one), in table order.
    pub lstms: &'a [Lstm<'a>],
    /// The observer with its identified friction (the friction-free one is derived).
    pub dob: &'a Dob,
}

/// Generates every set (`runs` runs, `threads` jobs) into a fresh directory under `work`,
/// scores every estimator on each, and removes the generated data again.
pub fn compare(
    contenders: Contenders<'_>,
    sets: &[DataSet],
    runs: usize,
    work: &Path,
    threads: usize,
    progress: &dyn Fn(&str),
) -> Result<Comparison, CompareError> {
    let dir = work.join(format!("compare-{}", std::process::id()));
    if dir.exists() {
        std::fs::remove_dir_all(&dir).map_err(io(&dir))?;
    }
    std::fs::create_dir_all(&dir).map_err(io(&dir))?;
    let result = compare_in(contenders, sets, runs, &dir, threads, progress);
    let _ = std::fs::remove_dir_all(&dir);
    result
}

fn compare_in(
    contenders: Contenders<'_>,
    sets: &[DataSet],
    runs: usize,
    dir: &Path,
    threads: usize,
    progress: &dyn Fn(&str),
) -> Result<Comparison, CompareError> {
    let Contenders { lstms, dob } = contenders;
    let unfriendly = dob.with_friction(Friction::NONE);
    let mut results = Vec::with_capacity(sets.len());
    let mut timing = None;
    for (n, set) in sets.iter().enumerate() {
        progress(&format!("{} ({} runs)", set.name, runs));
        let out = dir.join(format!("set-{n}"));
        generate(
            &GenerateOptions {
                scenario: &set.scenario,
                runs,
                jobs: threads,
                out: &out,
            },
            &AtomicBool::new(false),
            &|| {},
        )
        .map_err(CompareError::Generate)?;
        let mut metrics = Vec::with_capacity(2 * lstms.len() + DOB_ESTIMATORS.len());
        let mut saturated_share = Vec::with_capacity(lstms.len());
        let mut max_abs_z = Vec::with_capacity(lstms.len());
        let mut ns_per_sample = Vec::with_capacity(metrics.capacity());
        for lstm in lstms {
            let corpus = Corpus::load(
                std::slice::from_ref(&out),
                &lstm.model.config.signals(),
                &lstm.model.config.output_kinds(),
            )
            .map_err(CompareError::Data)?;
            let all = corpus.all_runs();
            let (_, float) =
                float_estimates(lstm.model, &corpus, &all, threads).map_err(CompareError::Lstm)?;
            let label_std = lstm.model.normalisation.scoring_std();
            let (_, fixed, _) = fixed_estimates(lstm.table, label_std, &corpus, &all, threads)
                .map_err(CompareError::Lstm)?;
            metrics.extend([float, fixed]);
            let (share, max_z) = z_range(lstm.model, &corpus);
            saturated_share.push(share);
            max_abs_z.push(max_z);
            if timing.is_none() {
                let (float_ns, fixed_ns) = time_lstm(lstm, &corpus)?;
                ns_per_sample.extend([float_ns, fixed_ns]);
            }
        }
        let dataset = Dataset::open(&out).map_err(CompareError::Dataset)?;
        metrics.push(
            evaluate_dob(dob, &dataset)
                .map_err(CompareError::Dob)?
                .metrics,
        );
        metrics.push(
            evaluate_dob(&unfriendly, &dataset)
                .map_err(CompareError::Dob)?
                .metrics,
        );
        if timing.is_none() {
            let (dob_ns, unfriendly_ns, timed) = time_dobs(dob, &unfriendly, &dataset);
            ns_per_sample.extend([dob_ns, unfriendly_ns]);
            timing = Some(Timing {
                ns_per_sample,
                samples: timed,
                set: set.name.clone(),
            });
        }
        results.push(SetResult {
            name: set.name.clone(),
            description: set.description.clone(),
            seed: set.scenario.file.seed,
            metrics,
            saturated_share,
            max_abs_z,
        });
        std::fs::remove_dir_all(&out).map_err(io(&out))?;
    }
    Ok(Comparison {
        runs_per_set: runs,
        estimators: estimator_names(lstms),
        lstms: lstms
            .iter()
            .map(|l| LstmInfo {
                name: l.name.into(),
                macs_per_step: l.model.shape.macs_per_step(),
                trained_on: l.model.data.iter().map(|d| d.id.clone()).collect(),
                input_mean: l.model.normalisation.input_mean.clone(),
                input_std: l.model.normalisation.input_std.clone(),
            })
            .collect(),
        dob_table_id: format!("{:08x}", dob.id()),
        dob_time_constant_s: dob.params().time_constant_s,
        sets: results,
        timing: timing.unwrap_or(Timing {
            ns_per_sample: vec![],
            samples: 0,
            set: String::new(),
        }),
    })
}

/// Over the samples of `corpus` with the model's normalisation: the share with some input
/// z-score beyond the fixed-point input range ±2^[`INPUT_RANGE_LOG2`], and the largest
/// |z-score|.
fn z_range(model: &TrainedModel, corpus: &Corpus) -> (f64, f32) {
    let range = f32::from(1u8 << INPUT_RANGE_LOG2);
    let n_in = corpus.signals.len();
    let runs = corpus.all_runs();
    let (mut beyond, mut max_z) = (0usize, 0.0f32);
    for &r in &runs {
        for z in model
            .normalisation
            .inputs(corpus.inputs(r))
            .chunks_exact(n_in)
        {
            let largest = z.iter().fold(0.0f32, |a, v| a.max(v.abs()));
            beyond += usize::from(largest > range);
            max_z = max_z.max(largest);
        }
    }
    let total = runs.len() * corpus.samples;
    let share = if total == 0 {
        0.0
    } else {
        beyond as f64 / total as f64
    };
    (share, max_z)
}

/// Single-thread streaming step times (float, fixed; ns) of one LSTM over every sample of
/// `corpus`.
fn time_lstm(lstm: &Lstm<'_>, corpus: &Corpus) -> Result<(f64, f64), CompareError> {
    let runs = corpus.all_runs();
    let n_in = corpus.signals.len();
    let samples = runs.len() * corpus.samples;
    let per_sample = |start: Instant| start.elapsed().as_secs_f64() * 1e9 / samples as f64;

    let float = lstm.model.float_model();
    let mut state = FloatState::new(&float);
    let mut out = vec![0.0f32; float.outputs];
    let start = Instant::now();
    for &r in &runs {
        state.reset();
        for x in corpus.inputs(r).chunks_exact(n_in) {
            float.step(&mut state, x, &mut out);
            black_box(&out);
        }
    }
    let float_ns = per_sample(start);

    let fixed_model = Model::from_bytes(lstm.table).map_err(CompareError::Table)?;
    let mut est = Estimator::new(fixed_model, Kernel::detect());
    let start = Instant::now();
    for &r in &runs {
        est.reset();
        for x in corpus.inputs(r).chunks_exact(n_in) {
            black_box(est.push(x));
        }
    }
    Ok((float_ns, per_sample(start)))
}

/// Single-thread streaming step times (ns) of the two observers over every sample of
/// `dataset`, and the number of samples.
fn time_dobs(dob: &Dob, unfriendly: &Dob, dataset: &Dataset) -> (f64, f64, usize) {
    let channels: Vec<MotorChannel> = (0..dataset.runs())
        .flat_map(|run| (0..dataset.samples_per_run()).map(move |k| (run, k)))
        .map(|(run, k)| dataset.motor_channel(run, k))
        .collect();
    let per_run = dataset.manifest.samples_per_run;
    let time_dob = |template: &Dob| {
        let mut d = template.clone();
        let start = Instant::now();
        for run in channels.chunks(per_run) {
            d.reset();
            for (k, c) in run.iter().enumerate() {
                black_box(d.step(k as u64, black_box(c)));
            }
        }
        start.elapsed().as_secs_f64() * 1e9 / channels.len() as f64
    };
    (time_dob(dob), time_dob(unfriendly), channels.len())
}

/// The comparison as Markdown: one table over every set and estimator, the best value of each
/// set in bold, and the compute table.
pub fn markdown(c: &Comparison, command: &str) -> String {
    let mut s = format!(
        "Held-out runs: {} per set (seeds 90001–90012, never used for training or the reports). \
         Regenerate with `{command}`.\n\n\
         | set | estimator | sample RMSE (N) | window RMSE (N) | max window error (N) | \
         windows within 20 N | false alarms | latency p50 (ms) | missed pushes |\n\
         |---|---|---:|---:|---:|---:|---:|---:|---:|\n",
        c.runs_per_set
    );
    for set in &c.sets {
        let m = &set.metrics;
        // Smaller is better for all but "within 20 N"; latency compares |ms|.
        let best = |f: &dyn Fn(&Metrics) -> f64, larger: bool| -> f64 {
            m.iter()
                .map(f)
                .fold(if larger { f64::MIN } else { f64::MAX }, |a, b| {
                    if larger { a.max(b) } else { a.min(b) }
                })
        };
        let sample = |x: &Metrics| x.sample_rmse_n.unwrap_or(f64::MAX);
        let window = |x: &Metrics| x.window_rmse_n;
        let max = |x: &Metrics| x.window_max_abs_error_n;
        let within = |x: &Metrics| x.windows_within_20n;
        let alarms = |x: &Metrics| x.false_alarms as f64;
        let latency = |x: &Metrics| x.latency_p50_ms.map_or(f64::MAX, f64::abs);
        let missed = |x: &Metrics| x.missed_pushes as f64;
        let bests = [
            best(&sample, false),
            best(&window, false),
            best(&max, false),
            best(&within, true),
            best(&alarms, false),
            best(&latency, false),
            best(&missed, false),
        ];
        let cell = |value: f64, best: f64, text: String| {
            if value == best {
                format!("**{text}**")
            } else {
                text
            }
        };
        for (k, (name, x)) in c.estimators.iter().zip(m).enumerate() {
            let label = if k == 0 {
                format!("{} ({})", set.name, set.description)
            } else {
                String::new()
            };
            s.push_str(&format!(
                "| {label} | {name} | {} | {} | {} | {} | {} | {} | {} |\n",
                cell(
                    sample(x),
                    bests[0],
                    x.sample_rmse_n.map_or("–".into(), |v| format!("{v:.2}"))
                ),
                cell(window(x), bests[1], format!("{:.2}", x.window_rmse_n)),
                cell(max(x), bests[2], format!("{:.1}", x.window_max_abs_error_n)),
                cell(
                    within(x),
                    bests[3],
                    format!("{:.1} %", 100.0 * x.windows_within_20n)
                ),
                cell(
                    alarms(x),
                    bests[4],
                    format!("{} / {}", x.false_alarms, x.quiet_samples)
                ),
                cell(
                    latency(x),
                    bests[5],
                    x.latency_p50_ms.map_or("–".into(), |v| format!("{v:.0}"))
                ),
                cell(
                    missed(x),
                    bests[6],
                    format!("{} / {}", x.missed_pushes, x.pushes)
                ),
            ));
        }
    }
    let t = &c.timing;
    s.push_str(&format!(
        "\nCompute per sample (one thread, streaming, mean over the {} samples of {}; this \
         machine, other work running):\n\n| estimator | ns / sample | work per sample |\n\
         |---|---:|---|\n",
        t.samples, t.set
    ));
    let work = c
        .lstms
        .iter()
        .flat_map(|l| {
            [
                format!("{} MACs (f32)", l.macs_per_step),
                format!("{} MACs (int16 × int16 → int32)", l.macs_per_step),
            ]
        })
        .chain([
            "≈ 15 f32 operations".to_owned(),
            "≈ 10 f32 operations".to_owned(),
        ]);
    for ((name, ns), work) in c.estimators.iter().zip(&t.ns_per_sample).zip(work) {
        s.push_str(&format!("| {name} | {ns:.1} | {work} |\n"));
    }
    if !c.lstms.is_empty() {
        s.push_str(
            "\nFixed-point input range: share of samples with an input z-score beyond ±8 (the \
             runtime saturates it there; z uses each model's training-split mean and std), and \
             the largest |z|:\n\n| set |",
        );
        for l in &c.lstms {
            s.push_str(&format!(" {} |", l.name));
        }
        s.push_str(&format!("\n|---|{}\n", "---:|".repeat(c.lstms.len())));
        for set in &c.sets {
            s.push_str(&format!("| {} |", set.name));
            for (share, z) in set.saturated_share.iter().zip(&set.max_abs_z) {
                s.push_str(&format!(" {:.2} % (max {z:.1}) |", 100.0 * share));
            }
            s.push('\n');
        }
        s.push_str("\nTraining data of each LSTM (dataset identities):\n\n");
        for l in &c.lstms {
            s.push_str(&format!("* {}: {}\n", l.name, l.trained_on.join(", ")));
        }
    }
    s.push_str(&format!(
        "\nObserver table {} (τ = {} ms). False alarms: quiet samples (> 50 ms from any \
         |force| ≥ 5 N) with |estimate| ≥ 40 N, of all quiet samples. Latency: true force \
         crossing half the push's peak → estimate crossing it (negative: the estimate leads). \
         Definitions: `runtime/eval/src/metrics.rs`.\n",
        c.dob_table_id,
        c.dob_time_constant_s * 1e3
    ));
    s
}
