//! `trainer compare`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use tracing::info;

use trainer::model::TrainedModel;
use trainer::train::write_atomic;

use crate::export::read_table;
use crate::threads;

/// Compare the disturbance observer (identified friction, and friction ignored) with the
/// LSTM (float and fixed point) on freshly simulated held-out sets — cases 1–6 and
/// out-of-range pushes and speeds — with the shared metrics; writes Markdown and JSON.
#[derive(Args, Debug)]
pub struct CompareArgs {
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
}

/// Runs the subcommand.
pub fn run(args: CompareArgs) -> Result<()> {
    let CompareArgs {
        model,
        extra_model,
        dob_params,
        runs,
        work,
        out,
        threads,
    } = args;
    compare_estimators(model, extra_model, dob_params, runs, work, out, threads)
}

/// A model directory's trained model and weight table.
fn load_lstm(dir: &Path) -> Result<(TrainedModel, Vec<u8>)> {
    Ok((TrainedModel::load(dir)?, read_table(dir)?))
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
    let dob = pushsense_core::tables::load_dob(dob_params.as_deref())?;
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
