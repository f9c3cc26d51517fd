//! Quantisation and float-vs-fixed scoring of a trained model.

use pushsense_runtime::quantise::{QuantiseError, quantise};
use pushsense_shared::metrics::Metrics;
use pushsense_shared::weight_table::Provenance;
use serde::{Deserialize, Serialize};

use crate::data::{Corpus, RunRef};
use crate::evaluate::{EvalError, fixed_estimates, float_estimates};
use crate::model::{TRAINER_VERSION, TrainedModel};

/// File name of the weight table in a model directory.
pub const TABLE_FILE: &str = "model.pstable";
/// File name of the export report in a model directory.
pub const EXPORT_REPORT_FILE: &str = "export.json";

/// The weight table of `model` (post-training quantisation by the runtime's quantiser; it
/// takes no calibration data: its scales come from the weights alone).
pub fn table(model: &TrainedModel) -> Result<Vec<u8>, QuantiseError> {
    let ids: Vec<&str> = model.data.iter().map(|d| d.id.as_str()).collect();
    let dataset_id = ids.join("+");
    quantise(
        &model.float_model(),
        Provenance {
            dataset_id: &dataset_id,
            trainer_version: TRAINER_VERSION,
            seed: model.config.seed,
        },
    )
}

/// Float and fixed-point metrics of a model on a set of runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Comparison {
    /// What was scored (e.g. `test split` or the dataset directories).
    pub data: String,
    /// Multiply-accumulates per step.
    pub macs_per_step: usize,
    /// Weight table size in bytes.
    pub table_bytes: usize,
    /// Mean fixed-point step time on this machine, µs.
    pub fixed_us_per_step: f64,
    /// The f32 model.
    pub float: Metrics,
    /// The fixed-point table in the runtime's estimator.
    pub fixed: Metrics,
}

/// Scores `model` (float) and `table` (fixed point) on `runs` of `corpus`.
pub fn compare(
    model: &TrainedModel,
    table: &[u8],
    corpus: &Corpus,
    runs: &[RunRef],
    data: String,
    threads: usize,
) -> Result<Comparison, EvalError> {
    let (_, float) = float_estimates(model, corpus, runs, threads)?;
    let (_, fixed, us) = fixed_estimates(
        table,
        model.normalisation.label_std as f64,
        corpus,
        runs,
        threads,
    )?;
    Ok(Comparison {
        data,
        macs_per_step: model.shape.macs_per_step(),
        table_bytes: table.len(),
        fixed_us_per_step: us,
        float,
        fixed,
    })
}

/// The comparison as a Markdown table.
pub fn markdown(c: &Comparison) -> String {
    let opt = |v: Option<f64>, d: usize| v.map_or("–".into(), |x| format!("{x:.d$}"));
    let rows: [(&str, String, String); 9] = [
        ("runs", c.float.runs.to_string(), c.fixed.runs.to_string()),
        (
            "sample RMSE (N)",
            opt(c.float.sample_rmse_n, 3),
            opt(c.fixed.sample_rmse_n, 3),
        ),
        (
            "window RMSE (N)",
            format!("{:.3}", c.float.window_rmse_n),
            format!("{:.3}", c.fixed.window_rmse_n),
        ),
        (
            "window max abs error (N)",
            format!("{:.3}", c.float.window_max_abs_error_n),
            format!("{:.3}", c.fixed.window_max_abs_error_n),
        ),
        (
            "windows within 20 N",
            format!("{:.4}", c.float.windows_within_20n),
            format!("{:.4}", c.fixed.windows_within_20n),
        ),
        (
            "normalised window MSE",
            format!("{:.3e}", c.float.normalised_window_mse),
            format!("{:.3e}", c.fixed.normalised_window_mse),
        ),
        (
            "false-alarm rate",
            format!("{:.2e}", c.float.false_alarm_rate),
            format!("{:.2e}", c.fixed.false_alarm_rate),
        ),
        (
            "latency p50 (ms)",
            opt(c.float.latency_p50_ms, 1),
            opt(c.fixed.latency_p50_ms, 1),
        ),
        (
            "missed pushes",
            format!("{}/{}", c.float.missed_pushes, c.float.pushes),
            format!("{}/{}", c.fixed.missed_pushes, c.fixed.pushes),
        ),
    ];
    let mut s = format!(
        "{}: {} MACs/step, table {} bytes, fixed point {:.2} µs/step\n\n| metric | float | fixed |\n|---|---:|---:|\n",
        c.data, c.macs_per_step, c.table_bytes, c.fixed_us_per_step
    );
    for (name, a, b) in rows {
        s.push_str(&format!("| {name} | {a} | {b} |\n"));
    }
    s
}
