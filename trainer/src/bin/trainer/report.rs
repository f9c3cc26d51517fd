//! `trainer report`.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::ProgressBar;

use trainer::data::Corpus;
use trainer::export::compare;

use crate::export::exported;
use crate::{sibling, threads};

/// Plots (loss curves, estimates over test runs, error histogram) and a Markdown summary
/// of an exported model into a new directory.
#[derive(Args, Debug)]
pub struct ReportArgs {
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
}

/// Runs the subcommand.
pub fn run(args: ReportArgs) -> Result<()> {
    let ReportArgs {
        model,
        out,
        data,
        extra,
        runs,
        threads,
    } = args;
    report(model, out, data, extra, runs, threads)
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
        RunTraces, direction_plot, directions, error_histogram, estimates_plot, loss_plot, summary,
        window_errors,
    };
    if out.exists() {
        bail!("{} already exists; not overwriting it", out.display());
    }
    let (model, bytes, corpus) = exported(&dir, data)?;
    let threads = threads(threads_opt);
    let test = &model.split.test;
    let label_std = model.normalisation.scoring_std();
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
        let c = Corpus::load(
            std::slice::from_ref(d),
            &model.config.signals(),
            &model.config.output_kinds(),
        )?;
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
        // A vector model is plotted as magnitudes (the summary has the vector figures).
        let shown = corpus.magnitude_truth();
        let float_est: Vec<Vec<f32>> = float_est.iter().map(|e| corpus.magnitudes(e)).collect();
        let fixed_est: Vec<Vec<f32>> = fixed_est.iter().map(|e| corpus.magnitudes(e)).collect();
        let corpus = shown;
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
        let directions = directions(std::iter::once(&comparison).chain(&extras));
        if !directions.is_empty() {
            direction_plot(&directions, &tmp.join("direction.png"))?;
        }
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
