//! `trainer search`.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use pushsense_shared::cli::named;
use std::sync::atomic::Ordering;
use tracing::info;
use trainer::search::Grid;

use trainer::config::TrainConfig;
use trainer::data::Corpus;
use trainer::export::table;
use trainer::train::{Checkpoint, Problem, write_atomic};

use crate::STOP;
use crate::progress::Bars;

/// Grid search (architecture × learning rate): each trial trains, quantises and times the
/// fixed-point model; results go to SEARCH_DIR/trial-NNN.json (finished trials are
/// skipped). `--collect` merges them and prints the Pareto fronts.
#[derive(Args, Debug)]
pub struct SearchArgs {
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
    #[arg(long, value_parser = named::<Grid>(Grid::NAMES), default_value = "all")]
    grid: trainer::search::Grid,
    /// Train each trial for at most this many epochs (default: the base configuration's).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
    max_epochs: Option<u32>,
    /// Run only trials k with k mod N = i (i/N, 0-based).
    #[arg(long, value_name = "i/N")]
    trial: Option<trainer::search::Share>,
    /// Merge SEARCH_DIR's results into SEARCH_DIR/summary.md and print it.
    #[arg(long)]
    collect: bool,
}

/// Runs the subcommand.
pub fn run(args: SearchArgs) -> Result<()> {
    let SearchArgs {
        data,
        config,
        out,
        grid,
        max_epochs,
        trial,
        collect,
    } = args;
    search(data, config, out, grid, max_epochs, trial, collect)
}

fn search(
    data: Vec<PathBuf>,
    config: Option<PathBuf>,
    out: PathBuf,
    grid: trainer::search::Grid,
    max_epochs: Option<u32>,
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
    let mut base = match &config {
        Some(path) => TrainConfig::load(path)?,
        None => TrainConfig::default(),
    };
    if let Some(n) = max_epochs {
        base.max_epochs = n as usize;
    }
    let corpus = Corpus::load(&data, &base.signals(), &base.output_kinds())?;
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
            model.normalisation.scoring_std(),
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
