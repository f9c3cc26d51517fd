//! The shipped default model (`models/default.pstable`, trained by
//! `trainer/scripts/train_default.sh`) meets its accuracy bounds, in fixed point, on a freshly
//! generated held-out case-6 dataset (a seed never used in training): window RMSE ≤ 2 N,
//! every window within 20 N, no false alarm, and fixed point at most 0.2 N worse than float.

use std::path::Path;
use std::sync::atomic::AtomicBool;

use drive_sim::Scenario;
use drive_sim::dataset::{GenerateOptions, generate};
use trainer::data::Corpus;
use trainer::export::compare;
use trainer::model::TrainedModel;

#[test]
fn default_model_meets_the_bounds_on_held_out_case_6() {
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models");
    let table = std::fs::read(models.join("default.pstable")).expect("models/default.pstable");
    let model = TrainedModel::load(&models.join("default")).expect("models/default/model.json");
    assert_eq!(
        std::fs::read(models.join("default/model.pstable")).unwrap(),
        table,
        "models/default.pstable is not the export of models/default"
    );
    pushsense_core::Model::from_bytes(&table).expect("the runtime loads the table");

    let dir = std::env::temp_dir().join(format!("trainer-default-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut scenario = Scenario::case(6).unwrap();
    // Training used the case's seed 6; the report's held-out set uses 60606.
    scenario.file.seed = 4_242_424;
    let out = dir.join("heldout");
    generate(
        &GenerateOptions {
            scenario: &scenario,
            runs: 40,
            jobs: 2,
            out: &out,
        },
        &AtomicBool::new(false),
        &|| {},
    )
    .unwrap();
    let corpus = Corpus::load(&[out], &model.config.signals()).unwrap();
    let c = compare(
        &model,
        &table,
        &corpus,
        &corpus.all_runs(),
        "held-out".into(),
        2,
    )
    .unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    eprintln!("{}", trainer::export::markdown(&c));
    assert_eq!(c.fixed.windows, 400);
    assert!(c.fixed.window_rmse_n <= 2.0, "{}", c.fixed.window_rmse_n);
    assert_eq!(c.fixed.windows_within_20n, 1.0);
    assert_eq!(c.fixed.false_alarms, 0);
    assert!(c.fixed.quiet_samples > 0);
    assert!(
        c.fixed.window_rmse_n <= c.float.window_rmse_n + 0.2,
        "fixed {} vs float {}",
        c.fixed.window_rmse_n,
        c.float.window_rmse_n
    );
}
