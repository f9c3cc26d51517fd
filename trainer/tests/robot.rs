//! The robot's push vector end to end: a drive-sim robot dataset → train a two-output model
//! on the module signals and the robot's mass → export (output kinds, the trained input
//! ranges) → the same vector metrics from the trainer's fixed-point scoring and from
//! `pushsense-runtime eval`'s session path; a single-motor dataset cannot train a vector and
//! a robot dataset cannot train the single motor's force.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use drive_sim::dataset::generate_robot;
use drive_sim::robot::RobotScenario;
use pushsense_core::OutputLayout;
use pushsense_shared::dataset::RobotDataset;
use pushsense_shared::weight_table::{InputSignal, OutputKind};
use trainer::config::TrainConfig;
use trainer::data::{Corpus, DataError, INPUT_RANGE_MARGIN};
use trainer::evaluate::fixed_estimates;
use trainer::export::table;
use trainer::train::{Problem, Quiet};

/// 1 s runs of the training family's robot: driving and turning, a 60–200 N push at any
/// angle at 0.3–0.8 s.
const SCENARIO: &str = r#"
duration_s = 1.0
sample_rate_hz = 1000
fidelity = "averaged"
seed = 4242
runs = 20

[robot]
mass_kg = { min = 40, max = 150 }
friction_coefficient = { min = 0.5, max = 1.0 }
motor_tolerance = 0.1

[motion]
speed_m_s = { min = 0.0, max = 2.0 }
heading_deg = { min = -180, max = 180 }
yaw_rate_rad_s = { min = -0.5, max = 0.5 }

[[push]]
start_s = 0.3
duration_s = 0.5
peak_n = { min = 60, max = 200 }
rise_s = 0.03
angle_deg = { min = -180, max = 180 }
"#;

fn robot_dataset(dir: &Path, runs: usize) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let file = dir.join("robot.toml");
    std::fs::write(&file, SCENARIO).unwrap();
    let scenario = RobotScenario::load(&file).unwrap();
    let out = dir.join("robot");
    generate_robot(&scenario, runs, 2, &out, &AtomicBool::new(false), &|| {}).unwrap();
    out
}

fn config() -> TrainConfig {
    let mut inputs: Vec<String> = InputSignal::all()
        .filter(|s| matches!(s, InputSignal::Module { .. }))
        .map(|s| s.name().to_owned())
        .collect();
    inputs.push("robot_mass_kg".into());
    TrainConfig {
        hidden: 8,
        layers: 1,
        max_epochs: 2,
        batch_size: 4,
        learning_rate: 0.01,
        inputs,
        outputs: vec!["force_x_n".into(), "force_y_n".into()],
        threads: 2,
        ..TrainConfig::default()
    }
}

#[test]
fn a_push_vector_model_trains_exports_and_scores_the_same_on_both_paths() {
    let dir = std::env::temp_dir().join(format!("trainer-robot-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let data = robot_dataset(&dir, 20);
    let cfg = config();
    cfg.validate().unwrap();
    let corpus = Corpus::load(
        std::slice::from_ref(&data),
        &cfg.signals(),
        &cfg.output_kinds(),
    )
    .unwrap();
    assert!(corpus.is_vector());
    assert_eq!(corpus.signals.len(), 15);
    let problem = Problem::new(&cfg, &corpus).unwrap();
    let model = problem
        .train(
            None,
            &dir.join("ck.json"),
            &AtomicBool::new(false),
            &mut Quiet,
        )
        .unwrap();
    let bytes = table(&model).unwrap();
    let rt = pushsense_core::Model::from_bytes(&bytes).unwrap();
    assert_eq!(
        rt.output_kinds().collect::<Vec<_>>(),
        [OutputKind::ForceX, OutputKind::ForceY]
    );
    assert!(matches!(rt.output_layout(), OutputLayout::Vector { .. }));
    // The table accepts the training split's range widened by the margin.
    let norm = &model.normalisation;
    let mass = corpus.signals.len() - 1;
    let (lo, hi) = rt.input_range(mass).unwrap();
    assert_eq!((lo, hi), (norm.input_min[mass], norm.input_max[mass]));
    // The mass is constant over a run: its first sample's.
    let masses: Vec<f32> = model
        .split
        .train
        .iter()
        .map(|&r| corpus.inputs(r)[mass])
        .collect();
    let (min, max) = masses
        .iter()
        .fold((f32::MAX, f32::MIN), |(a, b), &m| (a.min(m), b.max(m)));
    let margin = INPUT_RANGE_MARGIN * (max - min);
    assert_eq!((lo, hi), (min - margin, max + margin));

    // Every run, through the trainer's scoring and through the runtime's session path.
    let runs = corpus.all_runs();
    let (_, trainer_metrics, _) =
        fixed_estimates(&bytes, norm.scoring_std(), &corpus, &runs, 2).unwrap();
    let ds = RobotDataset::open(&data).unwrap();
    let runtime = pushsense_eval::evaluate_robot_model(rt, &ds, None).unwrap();
    let (a, b) = (&trainer_metrics.extra, &runtime.metrics.extra);
    assert_eq!(a.vector_window_rmse_n, b.vector_window_rmse_n);
    assert_eq!(a.direction_err_deg_p95, b.direction_err_deg_p95);
    assert_eq!(a.out_of_range_rate, b.out_of_range_rate);
    assert_eq!(trainer_metrics.false_alarms, runtime.metrics.false_alarms);
    assert!(
        b.direction_windows.is_some_and(|n| n > 0),
        "pushes ≥ 80 N are scored"
    );
    assert!(b.vector_window_rmse_n.is_some_and(f64::is_finite));
    assert_eq!(a.direction_by_angle, b.direction_by_angle);
    // The report's R2 per push angle: a table of the eight sectors and the polar plot.
    let scored = trainer::export::compare(&model, &bytes, &corpus, &runs, "all".into(), 2).unwrap();
    let md = trainer::report::summary(&model, &scored, &[]);
    assert!(md.contains("## Direction error by push angle"), "{md}");
    assert!(md.contains("| 0° |") && md.contains("| 315° |"), "{md}");
    let sets = trainer::report::directions([&scored]);
    assert_eq!(sets.len(), 1);
    let png = dir.join("direction.png");
    trainer::report::direction_plot(&sets, &png).unwrap();
    assert!(std::fs::metadata(&png).unwrap().len() > 1000);
    // Configured 300 kg, outside the trained 40–150 kg: every sample is out of range.
    let heavy = pushsense_eval::evaluate_robot_model(rt, &ds, Some(300.0)).unwrap();
    assert_eq!(heavy.metrics.extra.out_of_range_rate, Some(1.0));

    // The wrong kind of output for the data is refused by name.
    let err = Corpus::load(
        std::slice::from_ref(&data),
        &InputSignal::DEFAULT_INPUTS,
        &[OutputKind::Force],
    )
    .unwrap_err();
    assert!(matches!(err, DataError::WrongOutput { .. }), "{err}");
    assert!(
        err.to_string().contains("a robot dataset has no label_n"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_vector_model_must_stream_and_name_each_output_once() {
    let mut cfg = config();
    cfg.mode = trainer::config::TargetMode::Window;
    assert!(
        cfg.validate()
            .unwrap_err()
            .to_string()
            .contains("streaming")
    );
    let mut cfg = config();
    cfg.outputs = vec!["force_x_n".into()];
    assert!(
        cfg.validate()
            .unwrap_err()
            .to_string()
            .contains("each once")
    );
    cfg.outputs = vec!["force_z_n".into()];
    assert!(
        cfg.validate()
            .unwrap_err()
            .to_string()
            .contains("unknown output")
    );
}
