//! `trainer train`.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use std::sync::atomic::Ordering;
use tracing::info;

use trainer::config::TrainConfig;
use trainer::data::Corpus;
use trainer::model::MODEL_FILE;
use trainer::train::{Checkpoint, Problem};

use crate::progress::Bars;
use crate::{STOP, sibling};

/// Train a model on one or more datasets (split by run: 80 % train, 20 % test; 10 % of
/// train for validation) into MODEL_DIR/model.json.
#[derive(Args, Debug)]
pub struct TrainArgs {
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
    /// Fine-tune: start from this trained model (a MODEL_DIR with model.json, e.g.
    /// models/default) instead of random weights; the same architecture, inputs, outputs and
    /// mode as --config's. Its weights are re-expressed for the new data's normalisation, so
    /// training starts from the function it computes (use a small learning rate and few
    /// epochs in --config for a small data set).
    #[arg(long, value_name = "MODEL_DIR", conflicts_with = "resume")]
    init: Option<PathBuf>,
    /// One weight per --data directory, in order (integers ≥ 1, default 1 each): a dataset of
    /// weight w contributes each of its training runs w times per epoch, e.g. a few minutes
    /// of your robot's log mixed with more simulated runs (`--weights 5,1`).
    #[arg(long, value_delimiter = ',', value_name = "W,...")]
    weights: Option<Vec<usize>>,
}

/// Runs the subcommand.
pub fn run(args: TrainArgs) -> Result<()> {
    let TrainArgs {
        data,
        config,
        out,
        resume,
        init,
        weights,
    } = args;
    train(data, config, out, resume, init, weights)
}

fn train(
    data: Vec<PathBuf>,
    config: Option<PathBuf>,
    out: PathBuf,
    resume: bool,
    init: Option<PathBuf>,
    weights: Option<Vec<usize>>,
) -> Result<()> {
    let cfg = match &config {
        Some(path) => TrainConfig::load(path)?,
        None => TrainConfig::default(),
    };
    if out.exists() {
        bail!("{} already exists; not overwriting it", out.display());
    }
    let mut corpus = Corpus::load(&data, &cfg.signals(), &cfg.output_kinds())?;
    if let Some(weights) = &weights {
        corpus.set_weights(weights)?;
    }
    let masked: usize = corpus.sources.iter().map(|s| s.masked).sum();
    if masked > 0 {
        info!(
            masked,
            "samples masked (a drive fault, a stale signal): the state is held across them, nothing scored there"
        );
    }
    let init = init
        .map(|dir| {
            trainer::model::TrainedModel::load(&dir)
                .with_context(|| format!("--init {}", dir.display()))
                .map(|model| (dir, model))
        })
        .transpose()?;
    let problem = Problem::with_init(&cfg, &corpus, init.as_ref().map(|(_, m)| m))?;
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
    } else if let Some((dir, model)) = &init {
        info!(init = %dir.display(), "fine-tuning from a trained model");
        Some(problem.start_from(model)?)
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
