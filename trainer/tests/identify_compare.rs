//! `trainer compare` on a few runs with the default and the wide LSTM: the six estimators are
//! scored on the same runs with the same metrics, and the Markdown carries every set and
//! estimator.

use std::path::Path;

use pushsense_core::DEFAULT_DOB;
use pushsense_core::Dob;
use trainer::compare::{Contenders, Lstm, compare, default_sets, markdown};
use trainer::export::TABLE_FILE;
use trainer::model::TrainedModel;

#[test]
fn compare_scores_every_estimator_on_the_same_runs() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let load = |name: &str| {
        let dir = root.join("models").join(name);
        let model = TrainedModel::load(&dir).unwrap();
        let table = std::fs::read(dir.join(TABLE_FILE)).unwrap();
        (model, table)
    };
    let (model, table) = load("default");
    let (wide, wide_table) = load("wide");
    let lstms = [
        Lstm {
            name: "LSTM",
            model: &model,
            table: &table,
        },
        Lstm {
            name: "LSTM wide",
            model: &wide,
            table: &wide_table,
        },
    ];
    let dob = Dob::from_table(DEFAULT_DOB).unwrap();
    let all = default_sets().unwrap();
    assert_eq!(all.len(), 12);
    // Case 6 (the LSTM's training family) and the high-speed set.
    let sets = vec![all[5].clone(), all[9].clone()];
    let work = std::env::temp_dir().join(format!("pushsense-compare-{}", std::process::id()));
    let c = compare(
        Contenders {
            lstms: &lstms,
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
    let names = [
        "LSTM float",
        "LSTM fixed",
        "LSTM wide float",
        "LSTM wide fixed",
        "DOB identified",
        "DOB no friction",
    ];
    assert_eq!(c.estimators, names);
    assert_eq!(c.lstms.len(), 2);
    for set in &c.sets {
        assert_eq!(set.metrics.len(), names.len());
        assert_eq!((set.saturated_share.len(), set.max_abs_z.len()), (2, 2));
        for m in &set.metrics {
            assert_eq!((m.runs, m.samples, m.pushes), (6, 6000, 6));
        }
    }
    let [float, fixed, _, wide_fixed, identified, ignored] = &c.sets[0].metrics[..] else {
        panic!()
    };
    // In its training family the LSTM is accurate and fixed point tracks float.
    assert!(fixed.window_rmse_n < 2.0, "{fixed:?}");
    assert!((fixed.window_rmse_n - float.window_rmse_n).abs() < 0.2);
    assert!(identified.window_rmse_n < 5.0, "{identified:?}");
    assert!(ignored.window_rmse_n < 6.0, "{ignored:?}");
    assert!(wide_fixed.window_rmse_n < 2.0, "{wide_fixed:?}");
    // At 1500–2400 rpm friction is 12–30 N at the wheel: ignoring it is visible. Both LSTMs
    // (the default trained to 3000 rpm, the wide one to 2400 rpm) and the identified observer
    // track it, and both LSTMs' inputs stay inside the fixed-point range (|z| < 8).
    let high = &c.sets[1];
    for k in [1, 3, 4] {
        assert!(
            high.metrics[k].window_rmse_n < 5.0,
            "{k}: {:?}",
            high.metrics[k]
        );
    }
    assert!(
        high.metrics[5].window_rmse_n > 10.0,
        "{:?}",
        high.metrics[5]
    );
    assert_eq!(high.saturated_share, [0.0, 0.0]);
    assert!(
        high.max_abs_z.iter().all(|&z| z > 0.5 && z < 8.0),
        "{:?}",
        high.max_abs_z
    );
    assert_eq!(c.timing.ns_per_sample.len(), names.len());
    assert!(c.timing.ns_per_sample.iter().all(|&t| t > 0.0));
    let md = markdown(&c, "trainer compare");
    for name in names {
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
