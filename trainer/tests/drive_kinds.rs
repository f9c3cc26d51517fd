//! `OUT_OF_RANGE` separates the kinds of drive: each shipped model, through the runtime's
//! session path (`pushsense-eval`, as `pushsense-runtime eval` runs it), on fresh drive-sim
//! runs of its own kind of drive and of the other kind — six-step (the reference drive) and
//! field-oriented (the VESC hub motor; on a robot the steering motors too, as ODrives) — flags
//! fewer than 0.1 % of the samples of its own kinds and at least 99 % of the others'; the
//! runtime's robot default (the embedded robot models, chosen by kind) fewer than 0.1 % on
//! every kind; and the trainer records the kinds of its training data in the model and its
//! table.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use drive_sim::Scenario;
use drive_sim::dataset::{GenerateOptions, generate, generate_robot};
use drive_sim::robot::RobotScenario;
use pushsense_core::Model;
use pushsense_eval::{evaluate_model, evaluate_robot_model, evaluate_robot_models};
use pushsense_shared::DriveKinds;
use pushsense_shared::dataset::{Dataset, RobotDataset};
use pushsense_shared::weight_table::InputSignal;
use trainer::data::{Corpus, Normalisation};
use trainer::model::TrainedModel;

/// Runs per set, shortened to this many seconds.
const RUNS: usize = 6;
const DURATION_S: f64 = 1.0;
/// Added to each scenario's seed: runs no training or report used.
const FRESH: u64 = 2_000_000;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn table(model: &str) -> Vec<u8> {
    std::fs::read(repo().join("models").join(model).join("model.pstable")).unwrap()
}

fn robot_set(scenario: &str, out: &Path) -> RobotDataset {
    let mut s = RobotScenario::load(&repo().join(scenario)).unwrap();
    s.file.seed += FRESH;
    s.file.duration_s = DURATION_S;
    generate_robot(&s, RUNS, 2, out, &AtomicBool::new(false), &|| {}).unwrap();
    RobotDataset::open(out).unwrap()
}

fn motor_set(scenario: &str, out: &Path) -> Dataset {
    let mut s = Scenario::load(&repo().join(scenario)).unwrap();
    s.file.seed += FRESH;
    s.file.duration_s = DURATION_S;
    let options = GenerateOptions {
        scenario: &s,
        runs: RUNS,
        jobs: 2,
        out,
    };
    generate(&options, &AtomicBool::new(false), &|| {}).unwrap();
    Dataset::open(out).unwrap()
}

fn flagged_robot(model: &[u8], data: &RobotDataset) -> f64 {
    let m = Model::from_bytes(model).unwrap();
    let e = evaluate_robot_model(m, data, None).unwrap();
    e.metrics.extra.out_of_range_rate.unwrap()
}

#[test]
fn each_shipped_model_flags_the_other_kind_of_drive_and_not_its_own() {
    let dir = std::env::temp_dir().join(format!("trainer-drive-kinds-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let six_step = robot_set(
        "drive-sim/scenarios/robot-mixed.toml",
        &dir.join("robot-six-step"),
    );
    let foc = robot_set(
        "drive-sim/scenarios/robot-foc-mixed.toml",
        &dir.join("robot-foc"),
    );
    let foc_steer = robot_set(
        "trainer/scenarios/robot-foc-steer-mixed.toml",
        &dir.join("robot-foc-steer"),
    );
    let kinds = |set: u8, steer: u8| DriveKinds { drive: set, steer };
    assert_eq!(
        six_step.role_flags,
        [0, 0],
        "the reference robot's motors are six-step"
    );
    let foc_sample = foc.sample(0, 0);
    assert_eq!(
        DriveKinds::of_sample(&foc_sample),
        kinds(DriveKinds::FIELD_ORIENTED, DriveKinds::SIX_STEP),
        "FOC hub drive motors, six-step steering"
    );
    assert_eq!(
        DriveKinds::of_sample(&foc_steer.sample(0, 0)),
        kinds(DriveKinds::FIELD_ORIENTED, DriveKinds::FIELD_ORIENTED),
        "FOC steering too"
    );

    let (robot, robot_foc, robot_imu) = (table("robot"), table("robot-foc"), table("robot-imu"));
    let robot_foc_steer = table("robot-foc-steer-imu");
    for (name, bytes, trained) in [
        (
            "robot",
            &robot,
            kinds(DriveKinds::SIX_STEP, DriveKinds::SIX_STEP),
        ),
        (
            "robot-foc",
            &robot_foc,
            kinds(DriveKinds::FIELD_ORIENTED, DriveKinds::SIX_STEP),
        ),
        (
            "robot-imu",
            &robot_imu,
            kinds(DriveKinds::SIX_STEP, DriveKinds::SIX_STEP),
        ),
        (
            "robot-foc-imu",
            &table("robot-foc-imu"),
            kinds(DriveKinds::FIELD_ORIENTED, DriveKinds::SIX_STEP),
        ),
        (
            "robot-foc-steer-imu",
            &robot_foc_steer,
            kinds(DriveKinds::FIELD_ORIENTED, DriveKinds::FIELD_ORIENTED),
        ),
    ] {
        let model = Model::from_bytes(bytes).unwrap();
        assert_eq!(model.trained_drives(), trained, "models/{name}");
        let json = TrainedModel::load(&repo().join("models").join(name)).unwrap();
        assert_eq!(
            json.normalisation.drives, trained,
            "models/{name}/model.json"
        );
    }
    let rates = [
        ("robot on six-step", flagged_robot(&robot, &six_step)),
        ("robot on FOC", flagged_robot(&robot, &foc)),
        ("robot-foc on FOC", flagged_robot(&robot_foc, &foc)),
        (
            "robot-foc on six-step",
            flagged_robot(&robot_foc, &six_step),
        ),
        (
            "robot-imu on six-step",
            flagged_robot(&robot_imu, &six_step),
        ),
        ("robot-imu on FOC", flagged_robot(&robot_imu, &foc)),
        (
            "robot-foc-steer-imu on FOC steering",
            flagged_robot(&robot_foc_steer, &foc_steer),
        ),
        (
            "robot-foc-steer-imu on six-step steering",
            flagged_robot(&robot_foc_steer, &foc),
        ),
        (
            "robot-foc on FOC steering",
            flagged_robot(&robot_foc, &foc_steer),
        ),
    ];
    // The runtime's robot default chooses the model for the kinds: in range on all three.
    let flagged_default = |data: &RobotDataset| {
        let models = pushsense_core::ROBOT_MODELS.map(|(_, t)| Model::from_bytes(t).unwrap());
        let e = evaluate_robot_models(models, data, None).unwrap();
        e.metrics.extra.out_of_range_rate.unwrap()
    };
    let default_rates = [
        ("the robot default on six-step", flagged_default(&six_step)),
        ("the robot default on FOC", flagged_default(&foc)),
        (
            "the robot default on FOC steering",
            flagged_default(&foc_steer),
        ),
    ];

    let motor_six = motor_set("tools/scenarios/demo.toml", &dir.join("motor-six-step"));
    let motor_foc = motor_set(
        "drive-sim/scenarios/foc-vesc-hub.toml",
        &dir.join("motor-foc"),
    );
    assert_eq!(
        motor_foc.motor_channel(0, 0).flags,
        pushsense_shared::motor_flags::FIELD_ORIENTED
    );
    let default = Model::from_bytes(pushsense_core::DEFAULT_MODEL).unwrap();
    assert_eq!(default.trained_drives(), kinds(DriveKinds::SIX_STEP, 0));
    let flagged_motor = |data: &Dataset| {
        let e = evaluate_model(default, data).unwrap();
        e.metrics.extra.out_of_range_rate.unwrap()
    };
    let motor_rates = [
        ("default on six-step", flagged_motor(&motor_six)),
        ("default on FOC", flagged_motor(&motor_foc)),
    ];
    let _ = std::fs::remove_dir_all(&dir);
    for (what, rate) in rates.iter().chain(&motor_rates).chain(&default_rates) {
        eprintln!("{what}: {:.4} of the samples flagged OUT_OF_RANGE", rate);
    }
    let own = [rates[0], rates[2], rates[4], rates[6], motor_rates[0]]
        .into_iter()
        .chain(default_rates);
    let other = [
        rates[1],
        rates[3],
        rates[5],
        rates[7],
        rates[8],
        motor_rates[1],
    ];
    for (what, rate) in own {
        assert!(rate < 0.001, "{what}: {rate} flagged");
    }
    for (what, rate) in other {
        assert!(rate >= 0.99, "{what}: only {rate} flagged");
    }
}

#[test]
fn the_trainer_records_the_kinds_of_drive_of_its_training_runs_and_a_fine_tune_widens_its_starts_input_ranges()
 {
    let dir = std::env::temp_dir().join(format!("trainer-drive-record-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let six = dir.join("six-step");
    let foc = dir.join("foc");
    motor_set("tools/scenarios/demo.toml", &six);
    motor_set("drive-sim/scenarios/foc-vesc-hub.toml", &foc);
    let model = TrainedModel::load(&repo().join("models/default")).unwrap();
    let (signals, outputs) = (model.config.signals(), model.config.output_kinds());
    let corpus = |dirs: &[PathBuf]| Corpus::load(dirs, &signals, &outputs).unwrap();
    let drives = |dirs: &[PathBuf]| {
        let corpus = corpus(dirs);
        Normalisation::of(&corpus, &corpus.all_runs())
            .unwrap()
            .drives
    };
    let one = |set: u8| DriveKinds {
        drive: set,
        steer: 0,
    };
    assert_eq!(
        drives(std::slice::from_ref(&six)),
        one(DriveKinds::SIX_STEP)
    );
    assert_eq!(
        drives(std::slice::from_ref(&foc)),
        one(DriveKinds::FIELD_ORIENTED)
    );
    // The six-step default fine-tuned on the FOC runs alone: each input's range is the
    // union of the default's and the runs', the kinds of drive the runs' alone.
    let foc_corpus = corpus(std::slice::from_ref(&foc));
    let runs = foc_corpus.all_runs();
    let foc_only = Normalisation::of(&foc_corpus, &runs).unwrap();
    let tuned =
        Normalisation::for_fine_tuning(&foc_corpus, &runs, &model.normalisation, &signals).unwrap();
    assert_eq!(tuned.drives, one(DriveKinds::FIELD_ORIENTED));
    let start = &model.normalisation;
    for (j, signal) in signals.iter().enumerate() {
        let (min, max) = (tuned.input_min[j], tuned.input_max[j]);
        assert_eq!(
            (min, max),
            (
                start.input_min[j].min(foc_only.input_min[j]),
                start.input_max[j].max(foc_only.input_max[j])
            ),
            "{signal:?}"
        );
    }
    let dc = signals
        .iter()
        .position(|s| *s == InputSignal::DcVoltage)
        .unwrap();
    // The battery's DC link alone would narrow the default's range to it (flagging the
    // drives the default answered); the union keeps the default's.
    assert!(
        foc_only.input_min[dc] > start.input_min[dc] + 10.0,
        "the FOC runs' DC link from {} V, the default's from {} V",
        foc_only.input_min[dc],
        start.input_min[dc]
    );
    assert_eq!(
        (tuned.input_min[dc], tuned.input_max[dc]),
        (start.input_min[dc], start.input_max[dc])
    );
    assert_eq!(
        tuned.input_mean, foc_only.input_mean,
        "statistics: the new data's"
    );
    let both = drives(&[six, foc]);
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(both, one(DriveKinds::SIX_STEP | DriveKinds::FIELD_ORIENTED));
    // A model trained on both accepts either; one trained on one kind, only that one.
    assert!(both.accepts(one(DriveKinds::FIELD_ORIENTED)));
    assert!(!one(DriveKinds::SIX_STEP).accepts(one(DriveKinds::FIELD_ORIENTED)));
}
