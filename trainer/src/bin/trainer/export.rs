//! `trainer export` and `trainer eval`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;

use trainer::data::Corpus;
use trainer::export::{EXPORT_REPORT_FILE, TABLE_FILE, compare, markdown, table};
use trainer::model::TrainedModel;
use trainer::train::write_atomic;

use crate::threads;

/// Quantise MODEL_DIR's model into MODEL_DIR/model.pstable and score float vs fixed point
/// on its test split (MODEL_DIR/export.json).
#[derive(Args, Debug)]
pub struct ExportArgs {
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
}

/// Runs the subcommand.
pub fn run_export(args: ExportArgs) -> Result<()> {
    let ExportArgs {
        model,
        data,
        threads,
        json,
    } = args;
    export(model, data, threads, json)
}

/// Score an exported model (float and fixed point) on every run of other datasets.
#[derive(Args, Debug)]
pub struct EvalArgs {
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
}

/// Runs the subcommand.
pub fn run_eval(args: EvalArgs) -> Result<()> {
    let EvalArgs {
        model,
        data,
        threads,
        json,
    } = args;
    eval(model, data, threads, json)
}

fn export(dir: PathBuf, data: Vec<PathBuf>, threads_opt: Option<usize>, json: bool) -> Result<()> {
    let model = TrainedModel::load(&dir)?;
    let corpus = training_corpus(&model, data)?;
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
    let bytes = read_table(&dir)?;
    let corpus = Corpus::load(&data, &model.config.signals(), &model.config.output_kinds())?;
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
pub(crate) fn exported(dir: &Path, data: Vec<PathBuf>) -> Result<(TrainedModel, Vec<u8>, Corpus)> {
    let model = TrainedModel::load(dir)?;
    let bytes = read_table(dir)?;
    let corpus = training_corpus(&model, data)?;
    Ok((model, bytes, corpus))
}

/// A model directory's weight table.
pub(crate) fn read_table(dir: &Path) -> Result<Vec<u8>> {
    let path = dir.join(TABLE_FILE);
    std::fs::read(&path)
        .with_context(|| format!("reading {} (run `trainer export` first)", path.display()))
}

/// The datasets `model` was trained on (`data`, or the recorded directories when empty),
/// checked to be the same.
fn training_corpus(model: &TrainedModel, data: Vec<PathBuf>) -> Result<Corpus> {
    let dirs: Vec<PathBuf> = if data.is_empty() {
        model.data.iter().map(|d| d.dir.clone()).collect()
    } else {
        data
    };
    let corpus = Corpus::load(&dirs, &model.config.signals(), &model.config.output_kinds())?;
    check_same_data(model, &corpus)?;
    Ok(corpus)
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
