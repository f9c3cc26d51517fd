//! The shipped default model (`models/default.pstable`, trained by
//! `trainer/scripts/train_default.sh`) meets the R1 targets in fixed point, through the
//! runtime's session policy, on freshly simulated runs with seeds no training, report or
//! comparison used: every set of `trainer compare` (cases 1–6, and the families outside and
//! beyond the old models' range: pushes of 100–400 N of both signs, 100–3000 rpm) and the
//! README's demo. Per set: every 100 ms window within 20 N, window RMSE ≤ 2 N, no false
//! alarm, no missed push; and fixed point within 0.2 N of float. `OUT_OF_RANGE` on < 0.1 % of
//! those samples, and on ≥ 99 % of the same runs with a DC link 60 V above the trained range.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use drive_sim::Scenario;
use drive_sim::dataset::{GenerateOptions, generate};
use pushsense_shared::weight_table::InputSignal;
use trainer::compare::default_sets;
use trainer::data::Corpus;
use trainer::evaluate::fixed_estimates;
use trainer::export::compare;
use trainer::model::TrainedModel;

/// Runs per set (1 s each; the demo's are 6 s).
const RUNS: usize = 40;
/// Added to each set's comparison seed (90001–90012): fresh draws of the same families.
const FRESH: u64 = 1_000_000;

fn models() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models")
}

#[test]
fn default_model_meets_r1_on_every_compare_set_and_the_demo_with_fresh_seeds() {
    let table = std::fs::read(models().join("default.pstable")).expect("models/default.pstable");
    let model = TrainedModel::load(&models().join("default")).expect("models/default/model.json");
    assert_eq!(
        std::fs::read(models().join("default/model.pstable")).unwrap(),
        table,
        "models/default.pstable is not the export of models/default"
    );
    pushsense_core::Model::from_bytes(&table).expect("the runtime loads the table");

    let mut sets: Vec<(String, Scenario, usize)> = default_sets()
        .unwrap()
        .into_iter()
        .map(|s| {
            let mut scenario = s.scenario;
            scenario.file.seed += FRESH;
            (s.name, scenario, RUNS)
        })
        .collect();
    let demo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tools/scenarios/demo.toml");
    let mut scenario = Scenario::load(&demo).unwrap();
    scenario.file.seed = 31_337;
    sets.push(("the demo".into(), scenario, 10));

    let dir = std::env::temp_dir().join(format!("trainer-default-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut failures = Vec::new();
    for (k, (name, scenario, runs)) in sets.iter().enumerate() {
        let out = dir.join(format!("set-{k}"));
        generate(
            &GenerateOptions {
                scenario,
                runs: *runs,
                jobs: 2,
                out: &out,
            },
            &AtomicBool::new(false),
            &|| {},
        )
        .unwrap();
        let corpus = Corpus::load(
            &[out],
            &model.config.signals(),
            &model.config.output_kinds(),
        )
        .unwrap();
        let c = compare(&model, &table, &corpus, &corpus.all_runs(), name.clone(), 2).unwrap();
        let m = &c.fixed;
        eprintln!(
            "{name}: window RMSE {:.2} N, worst {:.1} N, {} false alarms, {}/{} missed \
             (float RMSE {:.2} N)",
            m.window_rmse_n,
            m.window_max_abs_error_n,
            m.false_alarms,
            m.missed_pushes,
            m.pushes,
            c.float.window_rmse_n
        );
        assert!(
            m.windows > 0 && m.quiet_samples > 0 && m.pushes > 0,
            "{name}"
        );
        let in_range = m.extra.out_of_range_rate.unwrap_or(1.0);
        let ok = m.window_max_abs_error_n <= 20.0
            && m.window_rmse_n <= 2.0
            && m.false_alarms == 0
            && m.missed_pushes == 0
            && m.window_rmse_n <= c.float.window_rmse_n + 0.2
            && in_range < 0.001;
        if !ok {
            failures.push(format!("{name}: {m:?}"));
        }
        // The same runs on a foreign drive — a 60 V higher DC link than anything trained on
        // (a 48 V-class battery on top of this drive's range): flagged OUT_OF_RANGE.
        let mut foreign = corpus.clone();
        let v = foreign
            .signals
            .iter()
            .position(|&s| s == InputSignal::DcVoltage)
            .expect("the default model reads the DC-link voltage");
        let n = foreign.signals.len();
        for source in &mut foreign.sources {
            for x in source.inputs.iter_mut().skip(v).step_by(n) {
                *x += 60.0;
            }
        }
        let (_, f, _) = fixed_estimates(
            &table,
            model.normalisation.scoring_std(),
            &foreign,
            &foreign.all_runs(),
            2,
        )
        .unwrap();
        let flagged = f.extra.out_of_range_rate.unwrap_or(0.0);
        eprintln!("{name}: out of range {in_range:.5} in range, {flagged:.5} at +60 V");
        if flagged < 0.99 {
            failures.push(format!(
                "{name} at +60 V: only {flagged} flagged OUT_OF_RANGE"
            ));
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
