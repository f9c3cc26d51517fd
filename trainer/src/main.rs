//! `trainer`: train, export and evaluate the pushsense LSTM force estimator.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use tracing::info;

use trainer::config::TrainConfig;
use trainer::data::Corpus;
use trainer::export::{EXPORT_REPORT_FILE, TABLE_FILE, compare, markdown, table};
use trainer::model::{EpochRecord, MODEL_FILE, TrainedModel};
use trainer::train::{Checkpoint, Problem, Progress, write_atomic};

/// Trains, quantises and evaluates the pushsense LSTM force estimator on drive-sim datasets.
#[derive(Parser, Debug)]
#[command(version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Train a model on one or more datasets (split by run: 80 % train, 20 % test; 10 % of
    /// train for validation) into MODEL_DIR/model.json.
    Train {
        /// Dataset directories (drive-sim generate).
        #[arg(long, num_args = 1.., required = true, value_name = "DIR")]
        data: Vec<PathBuf>,
        /// Training configuration (TOML); defaults for every missing key.
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// The model directory to create (must not exist).
        #[arg(long, value_name = "MODEL_DIR")]
        out: PathBuf,
        /// Continue from MODEL_DIR.checkpoint.json (saved every epoch and on Ctrl-C).
        #[arg(long)]
        resume: bool,
    },
    /// Quantise MODEL_DIR's model into MODEL_DIR/model.pstable and score float vs fixed point
    /// on its test split (MODEL_DIR/export.json).
    Export {
        /// The model directory.
        model: PathBuf,
        /// The training datasets, if they moved (default: the directories recorded at
        /// training; their contents must be the same).
        #[arg(long, num_args = 1.., value_name = "DIR")]
        data: Vec<PathBuf>,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Print the comparison as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Score an exported model (float and fixed point) on every run of other datasets.
    Eval {
        /// The model directory (with model.pstable).
        model: PathBuf,
        /// Dataset directories.
        #[arg(long, num_args = 1.., required = true, value_name = "DIR")]
        data: Vec<PathBuf>,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Print the comparison as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Grid search (architecture × learning rate): each trial trains, quantises and times the
    /// fixed-point model; results go to SEARCH_DIR/trial-NNN.json (finished trials are
    /// skipped). `--collect` merges them and prints the Pareto fronts.
    Search {
        /// Dataset directories.
        #[arg(long, num_args = 1.., value_name = "DIR", required_unless_present = "collect")]
        data: Vec<PathBuf>,
        /// Base configuration (architecture and learning rate are the grid's).
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Result directory (created if missing).
        #[arg(long, value_name = "SEARCH_DIR")]
        out: PathBuf,
        /// Hidden sizes to search.
        #[arg(long, value_enum, default_value = "all")]
        grid: trainer::search::Grid,
        /// Run only trials k with k mod N = i (i/N, 0-based).
        #[arg(long, value_name = "i/N")]
        trial: Option<trainer::search::Share>,
        /// Merge SEARCH_DIR's results into SEARCH_DIR/summary.md and print it.
        #[arg(long)]
        collect: bool,
    },
    /// Plots (loss curves, estimates over test runs, error histogram) and a Markdown summary
    /// of an exported model into a new directory.
    Report {
        /// The model directory (with model.pstable).
        model: PathBuf,
        /// The report directory to create (must not exist).
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// The training datasets, if they moved.
        #[arg(long, num_args = 1.., value_name = "DIR")]
        data: Vec<PathBuf>,
        /// Further datasets to score in the summary (each on its own), e.g. held-out seeds.
        #[arg(long, num_args = 1.., value_name = "DIR")]
        extra: Vec<PathBuf>,
        /// Test runs to plot.
        #[arg(long, default_value_t = 4)]
        runs: usize,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Identify the disturbance observer's friction by least squares over simulated push-free
    /// runs and write its parameter table (.psdob) and, at the same path with the extension
    /// .json, the fit's details.
    Identify {
        /// The table to write (e.g. models/dob/default.psdob).
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
        /// Push-free drive-sim scenario (default: models/dob/identify.toml, embedded).
        #[arg(long, value_name = "FILE")]
        scenario: Option<PathBuf>,
        /// Runs to simulate (default: the scenario's `runs`).
        #[arg(long)]
        runs: Option<usize>,
        /// Terms to fit; the inertia is taken from the drive parameters unless fitted.
        #[arg(long, value_enum, value_delimiter = ',', default_values_t = trainer::identify::DEFAULT_TERMS)]
        terms: Vec<trainer::identify::Term>,
        /// Observer low-pass time constant, ms.
        #[arg(long, default_value_t = trainer::identify::DEFAULT_TIME_CONSTANT_S * 1e3)]
        time_constant_ms: f64,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Compare the disturbance observer (identified friction, and friction ignored) with the
    /// LSTM (float and fixed point) on freshly simulated held-out sets — cases 1–6 and
    /// out-of-range pushes and speeds — with the shared metrics; writes Markdown and JSON.
    Compare {
        /// The LSTM model directory (model.json + model.pstable); its rows are "LSTM float"
        /// and "LSTM fixed".
        #[arg(long, default_value = "models/default")]
        model: PathBuf,
        /// A further LSTM model directory, scored as its own rows "LSTM <directory name>
        /// float" and "… fixed" (repeatable), e.g. `--extra-model models/wide`.
        #[arg(long, value_name = "DIR")]
        extra_model: Vec<PathBuf>,
        /// The observer table (default: the runtime's embedded models/dob/default.psdob).
        #[arg(long, value_name = "FILE")]
        dob_params: Option<PathBuf>,
        /// Runs per set.
        #[arg(long, default_value_t = trainer::compare::DEFAULT_RUNS)]
        runs: usize,
        /// Directory for the temporary datasets (removed afterwards).
        #[arg(long, default_value = "target/compare-data")]
        work: PathBuf,
        /// The Markdown file to write (and the same path with .json).
        #[arg(long, default_value = "models/dob/comparison.md")]
        out: PathBuf,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
    },
}

static STOP: AtomicBool = AtomicBool::new(false);

/// indicatif progress: one bar per epoch with the running loss and the ETA.
struct Bars {
    bar: Option<ProgressBar>,
    max_epochs: usize,
}

impl Progress for Bars {
    fn epoch_start(&mut self, epoch: usize, batches: usize, done: usize) {
        let bar = ProgressBar::new(batches as u64);
        bar.set_style(
            ProgressStyle::with_template(
                "{prefix} [{bar:30}] {pos}/{len} batches  loss {msg}  {elapsed} ETA {eta}",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        bar.set_prefix(format!("epoch {}/{}", epoch + 1, self.max_epochs));
        bar.set_position(done as u64);
        self.bar = Some(bar);
    }

    fn batch(&mut self, loss: f64) {
        if let Some(b) = &self.bar {
            b.set_message(format!("{loss:.4e}"));
            b.inc(1);
        }
    }

    fn epoch_end(&mut self, r: &EpochRecord) {
        if let Some(b) = self.bar.take() {
            b.finish_and_clear();
        }
        info!(
            epoch = r.epoch + 1,
            train_loss = r.train_loss,
            val_loss = r.val_loss,
            seconds = r.seconds,
            "epoch done"
        );
    }
}

fn sibling(dir: &Path, suffix: &str) -> PathBuf {
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "model".into());
    dir.with_file_name(format!("{name}{suffix}"))
}

fn train(data: Vec<PathBuf>, config: Option<PathBuf>, out: PathBuf, resume: bool) -> Result<()> {
    let cfg = match &config {
        Some(path) => TrainConfig::load(path)?,
        None => TrainConfig::default(),
    };
    if out.exists() {
        bail!("{} already exists; not overwriting it", out.display());
    }
    let corpus = Corpus::load(&data, &cfg.signals())?;
    let problem = Problem::new(&cfg, &corpus)?;
    info!(
        train = problem.split.train.len(),
        validation = problem.split.validation.len(),
        test = problem.split.test.len(),
        params = problem.shape().num_params(),
        "data split by run"
    );
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("creating {}", parent.display()))?;
    }
    let checkpoint = sibling(&out, ".checkpoint.json");
    let start = if resume {
        Some(Checkpoint::load(&checkpoint, &cfg, &corpus.id())?)
    } else {
        None
    };
    ctrlc::set_handler(|| STOP.store(true, Ordering::Relaxed))
        .context("installing the Ctrl-C handler")?;
    let mut bars = Bars {
        bar: None,
        max_epochs: cfg.max_epochs,
    };
    let model = problem.train(start, &checkpoint, &STOP, &mut bars)?;
    // Write the model directory through a temporary sibling.
    let tmp = sibling(&out, &format!(".tmp-{}", std::process::id()));
    let result = (|| -> Result<()> {
        std::fs::create_dir(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
        std::fs::write(tmp.join(MODEL_FILE), model.to_json())
            .with_context(|| format!("writing {}", tmp.join(MODEL_FILE).display()))?;
        std::fs::rename(&tmp, &out).with_context(|| format!("renaming to {}", out.display()))?;
        Ok(())
    })();
    if result.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    result?;
    let _ = std::fs::remove_file(&checkpoint);
    println!(
        "trained {} layer(s) × {} hidden ({} mode) in {:.1} s: best validation loss {:.4e} at epoch {}; wrote {}",
        model.shape.layers,
        model.shape.hidden,
        match model.mode() {
            pushsense_shared::weight_table::Mode::Streaming => "streaming",
            pushsense_shared::weight_table::Mode::Window { .. } => "window",
        },
        model.train_seconds,
        model.best_val_loss,
        model.best_epoch + 1,
        out.join(MODEL_FILE).display()
    );
    Ok(())
}

fn threads(t: Option<usize>) -> usize {
    t.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}

fn export(dir: PathBuf, data: Vec<PathBuf>, threads_opt: Option<usize>, json: bool) -> Result<()> {
    let model = TrainedModel::load(&dir)?;
    let dirs: Vec<PathBuf> = if data.is_empty() {
        model.data.iter().map(|d| d.dir.clone()).collect()
    } else {
        data
    };
    let corpus = Corpus::load(&dirs, &model.config.signals())?;
    check_same_data(&model, &corpus)?;
    let bytes = table(&model)?;
    let comparison = compare(
        &model,
        &bytes,
        &corpus,
        &model.split.test,
        "test split".into(),
        threads(threads_opt),
    )?;
    write_atomic(&dir.join(TABLE_FILE), &bytes)
        .with_context(|| format!("writing {}", dir.join(TABLE_FILE).display()))?;
    let mut report = serde_json::to_vec_pretty(&comparison)?;
    report.push(b'\n');
    write_atomic(&dir.join(EXPORT_REPORT_FILE), &report)
        .with_context(|| format!("writing {}", dir.join(EXPORT_REPORT_FILE).display()))?;
    if json {
        println!("{}", String::from_utf8_lossy(&report).trim_end());
    } else {
        print!("{}", markdown(&comparison));
        println!("wrote {}", dir.join(TABLE_FILE).display());
    }
    Ok(())
}

fn eval(dir: PathBuf, data: Vec<PathBuf>, threads_opt: Option<usize>, json: bool) -> Result<()> {
    let model = TrainedModel::load(&dir)?;
    let path = dir.join(TABLE_FILE);
    let bytes = std::fs::read(&path)
        .with_context(|| format!("reading {} (run `trainer export` first)", path.display()))?;
    let corpus = Corpus::load(&data, &model.config.signals())?;
    let names: Vec<String> = data.iter().map(|d| d.display().to_string()).collect();
    let comparison = compare(
        &model,
        &bytes,
        &corpus,
        &corpus.all_runs(),
        names.join(" + "),
        threads(threads_opt),
    )?;
    if json {
        println!("{}", serde_json::to_string_pretty(&comparison)?);
    } else {
        print!("{}", markdown(&comparison));
    }
    Ok(())
}

/// The model, its table and the training corpus (checked to be the one it was trained on).
fn exported(dir: &Path, data: Vec<PathBuf>) -> Result<(TrainedModel, Vec<u8>, Corpus)> {
    let model = TrainedModel::load(dir)?;
    let path = dir.join(TABLE_FILE);
    let bytes = std::fs::read(&path)
        .with_context(|| format!("reading {} (run `trainer export` first)", path.display()))?;
    let dirs: Vec<PathBuf> = if data.is_empty() {
        model.data.iter().map(|d| d.dir.clone()).collect()
    } else {
        data
    };
    let corpus = Corpus::load(&dirs, &model.config.signals())?;
    check_same_data(&model, &corpus)?;
    Ok((model, bytes, corpus))
}

fn check_same_data(model: &TrainedModel, corpus: &Corpus) -> Result<()> {
    let ids: Vec<&str> = corpus.sources.iter().map(|s| s.id.as_str()).collect();
    let trained: Vec<&str> = model.data.iter().map(|d| d.id.as_str()).collect();
    if ids != trained {
        bail!(
            "the datasets are not the ones the model was trained on (now {ids:?}, trained on {trained:?})"
        );
    }
    Ok(())
}

fn report(
    dir: PathBuf,
    out: PathBuf,
    data: Vec<PathBuf>,
    extra: Vec<PathBuf>,
    runs: usize,
    threads_opt: Option<usize>,
) -> Result<()> {
    use trainer::evaluate::{fixed_estimates, float_estimates};
    use trainer::report::{
        RunTraces, error_histogram, estimates_plot, loss_plot, summary, window_errors,
    };
    if out.exists() {
        bail!("{} already exists; not overwriting it", out.display());
    }
    let (model, bytes, corpus) = exported(&dir, data)?;
    let threads = threads(threads_opt);
    let test = &model.split.test;
    let label_std = model.normalisation.label_std as f64;
    let streaming = model.mode() == pushsense_shared::weight_table::Mode::Streaming;
    let bar = ProgressBar::new_spinner();
    bar.set_message("scoring the test split");
    bar.enable_steady_tick(std::time::Duration::from_millis(200));
    let (float_est, _) = float_estimates(&model, &corpus, test, threads)?;
    let (fixed_est, _, _) = fixed_estimates(&bytes, label_std, &corpus, test, threads)?;
    let comparison = compare(&model, &bytes, &corpus, test, "test split".into(), threads)?;
    let mut extras = Vec::new();
    for d in &extra {
        bar.set_message(format!("scoring {}", d.display()));
        let c = Corpus::load(std::slice::from_ref(d), &model.config.signals())?;
        extras.push(compare(
            &model,
            &bytes,
            &c,
            &c.all_runs(),
            format!("held-out data `{}`", d.display()),
            threads,
        )?);
    }
    bar.finish_and_clear();
    let tmp = sibling(&out, &format!(".tmp-{}", std::process::id()));
    let result = (|| -> Result<()> {
        std::fs::create_dir_all(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
        loss_plot(&model, &tmp.join("loss.png"))?;
        let traces: Vec<RunTraces<'_>> = test
            .iter()
            .zip(float_est.iter().zip(&fixed_est))
            .take(runs)
            .map(|(&run, (float, fixed))| RunTraces { run, float, fixed })
            .collect();
        estimates_plot(&corpus, &traces, streaming, &tmp.join("estimates.png"))?;
        error_histogram(
            &window_errors(&corpus, test, &fixed_est, streaming),
            &tmp.join("error_histogram.png"),
        )?;
        std::fs::write(
            tmp.join("summary.md"),
            summary(&model, &comparison, &extras),
        )?;
        std::fs::rename(&tmp, &out).with_context(|| format!("renaming to {}", out.display()))?;
        Ok(())
    })();
    if result.is_err() {
        let _ = std::fs::remove_dir_all(&tmp);
    }
    result?;
    println!("wrote {}", out.display());
    Ok(())
}

fn search(
    data: Vec<PathBuf>,
    config: Option<PathBuf>,
    out: PathBuf,
    grid: trainer::search::Grid,
    share: Option<trainer::search::Share>,
    collect: bool,
) -> Result<()> {
    use trainer::evaluate::fixed_estimates;
    use trainer::search::{TrialResult, markdown, trials};
    if collect {
        let results = trainer::search::collect(&out)?;
        if results.is_empty() {
            bail!("{} holds no trial results", out.display());
        }
        let md = markdown(&results);
        write_atomic(&out.join("summary.md"), md.as_bytes())
            .with_context(|| format!("writing {}", out.join("summary.md").display()))?;
        print!("{md}");
        return Ok(());
    }
    let base = match &config {
        Some(path) => TrainConfig::load(path)?,
        None => TrainConfig::default(),
    };
    let corpus = Corpus::load(&data, &base.signals())?;
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    ctrlc::set_handler(|| STOP.store(true, Ordering::Relaxed))
        .context("installing the Ctrl-C handler")?;
    let share = share.unwrap_or(trainer::search::Share { index: 0, count: 1 });
    let mine: Vec<_> = trials(grid)
        .into_iter()
        .filter(|t| share.owns(t.index))
        .collect();
    for (n, t) in mine.iter().enumerate() {
        let path = t.result_path(&out);
        if path.exists() {
            info!(trial = t.index, "already done");
            continue;
        }
        info!(
            trial = t.index,
            hidden = t.hidden,
            layers = t.layers,
            lr = t.learning_rate,
            "trial {}/{} of this worker",
            n + 1,
            mine.len()
        );
        let cfg = t.config(&base);
        let problem = Problem::new(&cfg, &corpus)?;
        let checkpoint = out.join(format!("trial-{:03}.checkpoint.json", t.index));
        let resume = checkpoint
            .exists()
            .then(|| Checkpoint::load(&checkpoint, &cfg, &corpus.id()))
            .transpose()?;
        let mut bars = Bars {
            bar: None,
            max_epochs: cfg.max_epochs,
        };
        let model = problem.train(resume, &checkpoint, &STOP, &mut bars)?;
        let bytes = table(&model)?;
        let (_, fixed, us) = fixed_estimates(
            &bytes,
            model.normalisation.label_std as f64,
            &corpus,
            &problem.split.validation,
            1,
        )?;
        let result = TrialResult {
            trial: *t,
            val_loss: model.best_val_loss,
            epochs: model.history.len(),
            train_seconds: model.train_seconds,
            macs_per_step: model.shape.macs_per_step(),
            fixed_us_per_step: us,
            fixed_window_rmse_n: fixed.window_rmse_n,
        };
        write_atomic(&path, &serde_json::to_vec_pretty(&result)?)
            .with_context(|| format!("writing {}", path.display()))?;
        let _ = std::fs::remove_file(&checkpoint);
    }
    Ok(())
}

fn identify(
    out: PathBuf,
    scenario: Option<PathBuf>,
    runs: Option<usize>,
    terms: Vec<trainer::identify::Term>,
    time_constant_ms: f64,
    threads: Option<usize>,
) -> Result<()> {
    use trainer::identify::{DEFAULT_SCENARIO, identify_scenario};
    let scenario = match &scenario {
        Some(path) => drive_sim::Scenario::load(path)?,
        None => {
            drive_sim::Scenario::parse(DEFAULT_SCENARIO, Path::new("models/dob/identify.toml"))?
        }
    };
    if !(time_constant_ms.is_finite() && time_constant_ms > 0.0) {
        bail!("--time-constant-ms must be a positive number, got {time_constant_ms}");
    }
    let runs = runs.unwrap_or(scenario.file.runs);
    let id = identify_scenario(&scenario, runs, self::threads(threads), &terms)?;
    let tool = concat!("trainer identify ", env!("CARGO_PKG_VERSION"));
    let bytes = id.table(time_constant_ms * 1e-3, tool)?;
    write_atomic(&out, &bytes).with_context(|| format!("writing {}", out.display()))?;
    let json = out.with_extension("json");
    let mut text = serde_json::to_vec_pretty(&id)?;
    text.push(b'\n');
    write_atomic(&json, &text).with_context(|| format!("writing {}", json.display()))?;
    info!(
        linear_nm_per_rad_s = id.linear_nm_per_rad_s,
        quadratic_nm_per_rad_s2 = id.quadratic_nm_per_rad_s2,
        coulomb_nm = id.coulomb_nm,
        inertia_kg_m2 = id.inertia_kg_m2,
        residual_rms_nm = id.residual_rms_nm,
        condition_number = id.condition_number,
        samples = id.samples,
        "identified; wrote {} and {}",
        out.display(),
        json.display()
    );
    Ok(())
}

/// A model directory's trained model and weight table.
fn load_lstm(dir: &Path) -> Result<(TrainedModel, Vec<u8>)> {
    let model = TrainedModel::load(dir)?;
    let path = dir.join(TABLE_FILE);
    let table = std::fs::read(&path)
        .with_context(|| format!("reading {} (run `trainer export` first)", path.display()))?;
    Ok((model, table))
}

fn compare_estimators(
    model_dir: PathBuf,
    extra_models: Vec<PathBuf>,
    dob_params: Option<PathBuf>,
    runs: usize,
    work: PathBuf,
    out: PathBuf,
    threads_opt: Option<usize>,
) -> Result<()> {
    use trainer::compare::{Contenders, Lstm, compare, default_sets, markdown};
    if runs == 0 {
        bail!("--runs must be at least 1");
    }
    let mut loaded = vec![("LSTM".to_owned(), load_lstm(&model_dir)?)];
    for dir in &extra_models {
        let base = dir
            .file_name()
            .with_context(|| format!("--extra-model {}: no directory name", dir.display()))?;
        let name = format!("LSTM {}", base.to_string_lossy());
        if loaded.iter().any(|(n, _)| *n == name) {
            bail!(
                "--extra-model {}: a second model named {name}",
                dir.display()
            );
        }
        loaded.push((name, load_lstm(dir)?));
    }
    let lstms: Vec<Lstm<'_>> = loaded
        .iter()
        .map(|(name, (model, table))| Lstm { name, model, table })
        .collect();
    let dob = pushsense_runtime::process::load_dob(dob_params.as_deref())?;
    let sets = default_sets()?;
    let started = std::time::Instant::now();
    let contenders = Contenders {
        lstms: &lstms,
        dob: &dob,
    };
    let comparison = compare(
        contenders,
        &sets,
        runs,
        &work,
        threads(threads_opt),
        &|what| info!("scoring {what}"),
    )?;
    let mut command = format!("cargo run --release -p trainer -- compare --runs {runs}");
    if let Some(p) = &dob_params {
        command.push_str(&format!(" --dob-params {}", p.display()));
    }
    if model_dir != Path::new("models/default") {
        command.push_str(&format!(" --model {}", model_dir.display()));
    }
    for dir in &extra_models {
        command.push_str(&format!(" --extra-model {}", dir.display()));
    }
    let text = markdown(&comparison, &command);
    write_atomic(&out, text.as_bytes()).with_context(|| format!("writing {}", out.display()))?;
    let json = out.with_extension("json");
    let mut bytes = serde_json::to_vec_pretty(&comparison)?;
    bytes.push(b'\n');
    write_atomic(&json, &bytes).with_context(|| format!("writing {}", json.display()))?;
    print!("{text}");
    info!(
        wall_s = started.elapsed().as_secs_f64(),
        "wrote {} and {}",
        out.display(),
        json.display()
    );
    Ok(())
}

fn main() -> Result<()> {
    pushsense_shared::logging::init("info");
    match Cli::parse().command {
        Command::Train {
            data,
            config,
            out,
            resume,
        } => train(data, config, out, resume),
        Command::Export {
            model,
            data,
            threads,
            json,
        } => export(model, data, threads, json),
        Command::Eval {
            model,
            data,
            threads,
            json,
        } => eval(model, data, threads, json),
        Command::Search {
            data,
            config,
            out,
            grid,
            trial,
            collect,
        } => search(data, config, out, grid, trial, collect),
        Command::Report {
            model,
            out,
            data,
            extra,
            runs,
            threads,
        } => report(model, out, data, extra, runs, threads),
        Command::Identify {
            out,
            scenario,
            runs,
            terms,
            time_constant_ms,
            threads,
        } => identify(out, scenario, runs, terms, time_constant_ms, threads),
        Command::Compare {
            model,
            extra_model,
            dob_params,
            runs,
            work,
            out,
            threads,
        } => compare_estimators(model, extra_model, dob_params, runs, work, out, threads),
    }
}
