//! `trainer`: train, export and evaluate the pushsense LSTM force estimator, identify the
//! disturbance observer and compare the two. One module per subcommand.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use anyhow::Result;
use clap::{Parser, Subcommand};

mod compare;
mod export;
mod identify;
mod identify_platform;
mod progress;
mod report;
mod search;
mod train;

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
    Train(train::TrainArgs),
    /// Quantise MODEL_DIR's model into MODEL_DIR/model.pstable and score float vs fixed point
    /// on its test split (MODEL_DIR/export.json).
    Export(export::ExportArgs),
    /// Score an exported model (float and fixed point) on every run of other datasets.
    Eval(export::EvalArgs),
    /// Grid search (architecture × learning rate): each trial trains, quantises and times the
    /// fixed-point model; results go to SEARCH_DIR/trial-NNN.json (finished trials are
    /// skipped). `--collect` merges them and prints the Pareto fronts.
    Search(search::SearchArgs),
    /// Plots (loss curves, estimates over test runs, error histogram) and a Markdown summary
    /// of an exported model into a new directory.
    Report(report::ReportArgs),
    /// Identify the disturbance observer's friction by least squares over simulated push-free
    /// runs and write its parameter table (.psdob) and, at the same path with the extension
    /// .json, the fit's details.
    Identify(identify::IdentifyArgs),
    /// Identify the platform observer by least squares over robot datasets whose push is known
    /// (push-free, or measured by a force sensor) and write its parameter table (.psplat)
    /// and, at the same path with the extension .json, the fit.
    IdentifyPlatform(identify_platform::IdentifyPlatformArgs),
    /// Compare the disturbance observer (identified friction, and friction ignored) with the
    /// LSTM (float and fixed point) on freshly simulated held-out sets — cases 1–6 and
    /// out-of-range pushes and speeds — with the shared metrics; writes Markdown and JSON.
    Compare(compare::CompareArgs),
}

/// Set by Ctrl-C (training and search save a checkpoint and stop).
static STOP: AtomicBool = AtomicBool::new(false);

/// `DIR` with `suffix` appended to its name (a sibling path).
fn sibling(dir: &Path, suffix: &str) -> PathBuf {
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "model".into());
    dir.with_file_name(format!("{name}{suffix}"))
}

/// Refuses an `--out` whose directory does not exist, before a fit that would be lost.
fn check_out_dir(out: &Path) -> Result<()> {
    match out.parent().filter(|p| !p.as_os_str().is_empty()) {
        Some(dir) if !dir.is_dir() => anyhow::bail!(
            "--out {}: the directory {} does not exist",
            out.display(),
            dir.display()
        ),
        _ => Ok(()),
    }
}

/// Writes a parameter table to `out` and its details as pretty JSON beside it (the same path
/// with the extension `.json`), each atomically; returns the JSON's path.
fn write_table_and_details(
    out: &Path,
    table: &[u8],
    details: &impl serde::Serialize,
) -> Result<PathBuf> {
    use anyhow::Context;
    trainer::train::write_atomic(out, table)
        .with_context(|| format!("writing {}", out.display()))?;
    let json = out.with_extension("json");
    let mut text = serde_json::to_vec_pretty(details)?;
    text.push(b'\n');
    trainer::train::write_atomic(&json, &text)
        .with_context(|| format!("writing {}", json.display()))?;
    Ok(json)
}

/// `--threads`, default all cores.
fn threads(t: Option<usize>) -> usize {
    t.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}

fn main() -> Result<()> {
    pushsense_shared::logging::init("info");
    match Cli::parse().command {
        Command::Train(args) => train::run(args),
        Command::Export(args) => export::run_export(args),
        Command::Eval(args) => export::run_eval(args),
        Command::Search(args) => search::run(args),
        Command::Report(args) => report::run(args),
        Command::Identify(args) => identify::run(args),
        Command::IdentifyPlatform(args) => identify_platform::run(args),
        Command::Compare(args) => compare::run(args),
    }
}
