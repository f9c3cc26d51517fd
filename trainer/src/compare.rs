//! `trainer compare`: the disturbance observer side by side with the LSTM on the same held-out
//! data and the same metrics ([`pushsense_shared::metrics`]).
//!
//! For each data set (cases 1–6 and four out-of-range families, each simulated with a seed
//! no training or report used) it scores four estimators:
//! * **LSTM float**: the trained f32 model (the trainer's forward pass);
//! * **LSTM fixed**: the weight table in the runtime's fixed-point estimator;
//! * **DOB identified**: the observer with the table's identified friction, run through
//!   `pushsense-runtime eval`'s code path ([`pushsense_runtime::process::eval::evaluate_dob`]:
//!   the same session policy as live);
//! * **DOB no friction**: the same observer with friction set to zero.
//!
//! Compute per sample is the mean single-thread time of one streaming step over every sample
//! of the first data set (inputs already in memory), for each estimator.

use std::fmt;
use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use drive_sim::dataset::{GenerateOptions, generate};
use drive_sim::{Dataset, DatasetError, Scenario, ScenarioError};
use pushsense_runtime::float::FloatState;
use pushsense_runtime::process::eval::{self as runtime_eval, evaluate_dob};
use pushsense_runtime::{Dob, Estimator, Kernel, Model};
use pushsense_shared::MotorChannel;
use pushsense_shared::metrics::Metrics;
use pushsense_shared::observer_table::Friction;
use serde::{Deserialize, Serialize};

use crate::data::{Corpus, DataError};
use crate::evaluate::{EvalError, fixed_estimates, float_estimates};
use crate::model::TrainedModel;

/// Runs per data set by default.
pub const DEFAULT_RUNS: usize = 300;

/// The estimators compared, in table order.
pub const ESTIMATORS: [&str; 4] = [
    "LSTM float",
    "LSTM fixed",
    "DOB identified",
    "DOB no friction",
];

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
/// speeds 100–250 → 700–1000 rpm (90008), assisting pushes of −100…−60 N (90010) and speeds
/// 1500–2000 → 2000–2400 rpm (90009).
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
            5 => "speed step, push 0.125 s at a random time, label = push (LSTM trained here)",
            _ => "as case 5, label = push + noise torque (LSTM trained here)",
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
            "case 6 with pushes of 100–200 N (outside the trained 60–100 N)",
            include_str!("../scenarios/push-100-200.toml"),
            "trainer/scenarios/push-100-200.toml",
            90_007,
        ),
        (
            "speeds 100–1000 rpm",
            "case 6 at 100–250 → 700–1000 rpm (outside the trained 300–600 rpm)",
            include_str!("../scenarios/speed-outside.toml"),
            "trainer/scenarios/speed-outside.toml",
            90_008,
        ),
        (
            "assisting pushes −100…−60 N",
            "case 6 with pushes along the motion (the trained pushes all load the motor)",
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
    /// A data set could not be generated or opened (the message names the directory).
    Dataset(DatasetError),
    /// The trainer could not load a data set.
    Data(DataError),
    /// Scoring the LSTM failed.
    Lstm(EvalError),
    /// Scoring the observer failed.
    Dob(runtime_eval::EvalError),
    /// The weight table was refused.
    Table(pushsense_runtime::ModelError),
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

/// The four estimators' metrics on one data set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SetResult {
    /// The set's name.
    pub name: String,
    /// What it tests.
    pub description: String,
    /// The family seed.
    pub seed: u64,
    /// Metrics in [`ESTIMATORS`] order.
    pub metrics: Vec<Metrics>,
}

/// Mean single-thread time of one streaming step, ns, in [`ESTIMATORS`] order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Timing {
    /// ns per sample.
    pub ns_per_sample: Vec<f64>,
    /// Samples timed per estimator.
    pub samples: usize,
    /// The set they were timed on.
    pub set: String,
}

/// The whole comparison.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Comparison {
    /// Runs per set.
    pub runs_per_set: usize,
    /// The LSTM's multiply-accumulates per step.
    pub lstm_macs_per_step: usize,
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

/// What is compared.
#[derive(Debug, Clone, Copy)]
pub struct Contenders<'a> {
    /// The trained LSTM (float).
    pub model: &'a TrainedModel,
    /// Its weight table (fixed point).
    pub table: &'a [u8],
    /// The observer with its identified friction (the friction-free one is derived).
    pub dob: &'a Dob,
}

/// Generates every set (`runs` runs, `threads` jobs) into a fresh directory under `work`,
/// scores the four estimators on each, and removes the generated data again.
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
    let Contenders { model, table, dob } = contenders;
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
        .map_err(CompareError::Dataset)?;
        let corpus = Corpus::load(std::slice::from_ref(&out), &model.config.signals())
            .map_err(CompareError::Data)?;
        let all = corpus.all_runs();
        let (_, float) =
            float_estimates(model, &corpus, &all, threads).map_err(CompareError::Lstm)?;
        let label_std = model.normalisation.label_std as f64;
        let (_, fixed, _) = fixed_estimates(table, label_std, &corpus, &all, threads)
            .map_err(CompareError::Lstm)?;
        let dataset = Dataset::open(&out).map_err(CompareError::Dataset)?;
        let identified = evaluate_dob(dob, &dataset).map_err(CompareError::Dob)?;
        let ignored = evaluate_dob(&unfriendly, &dataset).map_err(CompareError::Dob)?;
        if timing.is_none() {
            timing = Some(time_steps(
                model,
                table,
                dob,
                &unfriendly,
                &corpus,
                &dataset,
                &set.name,
            )?);
        }
        results.push(SetResult {
            name: set.name.clone(),
            description: set.description.clone(),
            seed: set.scenario.file.seed,
            metrics: vec![float, fixed, identified, ignored],
        });
        std::fs::remove_dir_all(&out).map_err(io(&out))?;
    }
    Ok(Comparison {
        runs_per_set: runs,
        lstm_macs_per_step: model.shape.macs_per_step(),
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

/// Single-thread streaming step times over every sample of one set.
fn time_steps(
    model: &TrainedModel,
    table: &[u8],
    dob: &Dob,
    unfriendly: &Dob,
    corpus: &Corpus,
    dataset: &Dataset,
    name: &str,
) -> Result<Timing, CompareError> {
    let runs = corpus.all_runs();
    let n_in = corpus.signals.len();
    let samples = runs.len() * corpus.samples;
    let per_sample = |start: Instant| start.elapsed().as_secs_f64() * 1e9 / samples as f64;

    let float = model.float_model();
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

    let fixed_model = Model::from_bytes(table).map_err(CompareError::Table)?;
    let mut est = Estimator::new(fixed_model, Kernel::detect());
    let start = Instant::now();
    for &r in &runs {
        est.reset();
        for x in corpus.inputs(r).chunks_exact(n_in) {
            black_box(est.push(x));
        }
    }
    let fixed_ns = per_sample(start);

    let ch = |name: &'static str| {
        dataset.input_channel(name).ok_or(CompareError::Dob(
            runtime_eval::EvalError::MissingChannel { name },
        ))
    };
    let (dc, v, w, i) = (
        ch("dc_current_a")?,
        ch("dc_voltage_v")?,
        ch("speed_rpm")?,
        ch("motor_current_a")?,
    );
    let channels: Vec<MotorChannel> = (0..dataset.manifest.runs)
        .flat_map(|run| (0..dataset.manifest.samples_per_run).map(move |k| (run, k)))
        .map(|(run, k)| MotorChannel {
            dc_current_a: dataset.inputs.get(run, k, dc),
            dc_voltage_v: dataset.inputs.get(run, k, v),
            speed_rpm: dataset.inputs.get(run, k, w),
            motor_current_a: dataset.inputs.get(run, k, i),
            flags: 0,
        })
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
    let dob_ns = time_dob(dob);
    let unfriendly_ns = time_dob(unfriendly);
    Ok(Timing {
        ns_per_sample: vec![float_ns, fixed_ns, dob_ns, unfriendly_ns],
        samples,
        set: name.into(),
    })
}

/// The comparison as Markdown: one table over every set and estimator, the best value of each
/// set in bold, and the compute table.
pub fn markdown(c: &Comparison, command: &str) -> String {
    let mut s = format!(
        "Held-out runs: {} per set (seeds 90001–90010, never used for training or the reports). \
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
        for (k, (name, x)) in ESTIMATORS.iter().zip(m).enumerate() {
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
    let work = [
        format!("{} MACs (f32)", c.lstm_macs_per_step),
        format!("{} MACs (int16 × int16 → int32)", c.lstm_macs_per_step),
        "≈ 15 f32 operations".to_owned(),
        "≈ 10 f32 operations".to_owned(),
    ];
    for ((name, ns), work) in ESTIMATORS.iter().zip(&t.ns_per_sample).zip(work) {
        s.push_str(&format!("| {name} | {ns:.1} | {work} |\n"));
    }
    s.push_str(&format!(
        "\nObserver table {} (τ = {} ms). False alarms: quiet samples (> 50 ms from any \
         |force| ≥ 5 N) with |estimate| ≥ 40 N, of all quiet samples. Latency: true force \
         crossing half the push's peak → estimate crossing it (negative: the estimate leads). \
         Definitions: `shared/src/metrics.rs`.\n",
        c.dob_table_id,
        c.dob_time_constant_s * 1e3
    ));
    s
}
