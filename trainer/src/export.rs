//! Quantisation and float-vs-fixed scoring of a trained model.

use pushsense_core::quantise::{QuantiseError, quantise};
use pushsense_eval::metrics::Metrics;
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
        model.normalisation.scoring_std(),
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
    let mut s = format!(
        "{}: {} MACs/step, table {} bytes, fixed point {:.2} µs/step\n\n| metric | float | fixed |\n|---|---:|---:|\n",
        c.data, c.macs_per_step, c.table_bytes, c.fixed_us_per_step
    );
    for ((name, a), (_, b)) in c.float.rows().into_iter().zip(c.fixed.rows()) {
        s.push_str(&format!("| {name} | {a} | {b} |\n"));
    }
    s
}
