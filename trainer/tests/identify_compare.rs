//! `trainer compare` on a few runs: the four estimators are scored on the same runs with the
//! same metrics, and the Markdown carries every set and estimator.

use std::path::Path;

use pushsense_runtime::Dob;
use pushsense_runtime::process::DEFAULT_DOB;
use trainer::compare::{Contenders, ESTIMATORS, compare, default_sets, markdown};
use trainer::export::TABLE_FILE;
use trainer::model::TrainedModel;

#[test]
fn compare_scores_four_estimators_on_the_same_runs() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = root.join("models/default");
    let model = TrainedModel::load(&dir).unwrap();
    let table = std::fs::read(dir.join(TABLE_FILE)).unwrap();
    let dob = Dob::from_table(DEFAULT_DOB).unwrap();
    let all = default_sets().unwrap();
    assert_eq!(all.len(), 10);
    // Case 6 (the LSTM's training family) and the high-speed set.
    let sets = vec![all[5].clone(), all[9].clone()];
    let work = std::env::temp_dir().join(format!("pushsense-compare-{}", std::process::id()));
    let c = compare(
        Contenders {
            model: &model,
            table: &table,
            dob: &dob,
        },
        &sets,
        6,
        &work,
        2,
        &|_| {},
    )
    .unwrap();
    assert_eq!(c.sets.len(), 2);
    for set in &c.sets {
        assert_eq!(set.metrics.len(), ESTIMATORS.len());
        for m in &set.metrics {
            assert_eq!((m.runs, m.samples, m.pushes), (6, 6000, 6));
        }
    }
    let [float, fixed, identified, ignored] = &c.sets[0].metrics[..] else {
        panic!()
    };
    // In its training family the LSTM is accurate and fixed point tracks float.
    assert!(fixed.window_rmse_n < 2.0, "{fixed:?}");
    assert!((fixed.window_rmse_n - float.window_rmse_n).abs() < 0.2);
    assert!(identified.window_rmse_n < 5.0, "{identified:?}");
    assert!(ignored.window_rmse_n < 6.0, "{ignored:?}");
    // At 1500–2400 rpm friction is 12–30 N at the wheel: ignoring it is visible.
    let high = &c.sets[1].metrics;
    assert!(high[2].window_rmse_n < 5.0, "{:?}", high[2]);
    assert!(high[3].window_rmse_n > 10.0, "{:?}", high[3]);
    assert_eq!(c.timing.ns_per_sample.len(), 4);
    assert!(c.timing.ns_per_sample.iter().all(|&t| t > 0.0));
    let md = markdown(&c, "trainer compare");
    for name in ESTIMATORS {
        assert_eq!(
            md.matches(&format!("| {name} |")).count(),
            2 + 1,
            "{name}\n{md}"
        );
    }
    assert!(md.contains("case 6") && md.contains("speeds 1500–2400 rpm"));
    assert!(
        !work
            .join(format!("compare-{}", std::process::id()))
            .exists()
    );
}
