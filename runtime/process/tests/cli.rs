//! `pushsense-runtime eval` from the command line: both single-motor estimators on a drive-sim
//! dataset, both robot estimators on a robot dataset, tables from files, and bad tables and
//! mixed-up options refused with their reason.

use std::path::Path;
use std::process::Command;
use std::sync::atomic::AtomicBool;

use drive_sim::Scenario;
use drive_sim::dataset::{GenerateOptions, generate};
use pushsense_core::DEFAULT_DOB;

fn runtime() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pushsense-runtime"))
}

/// `pushsense-runtime eval --json --data DATA ARGS`, which must succeed, as JSON.
fn eval_json(data: &Path, args: &[&str]) -> serde_json::Value {
    let out = runtime()
        .args(["eval", "--json", "--data"])
        .arg(data)
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// Copies the robot dataset `from` to `to` with its IMU (the last three input channels)
/// reading NaN, as a robot without one records it.
fn with_a_silent_imu(from: &Path, to: &Path) {
    use pushsense_shared::npy;
    std::fs::create_dir_all(to).unwrap();
    for file in ["truth.npy", "manifest.json"] {
        std::fs::copy(from.join(file), to.join(file)).unwrap();
    }
    let (shape, mut data) =
        npy::read_f32(&std::fs::read(from.join("inputs.npy")).unwrap()).unwrap();
    let imu_columns = shape[2] - 3..shape[2];
    for row in data.chunks_mut(shape[2]) {
        row[imu_columns.clone()].fill(f32::NAN);
    }
    let file = std::fs::File::create(to.join("inputs.npy")).unwrap();
    npy::write_f32(file, &shape, &data).unwrap();
}

#[test]
fn eval_estimator_dob_from_the_command_line() {
    let dir = std::env::temp_dir().join(format!("pushsense-dob-eval-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let data = dir.join("case3");
    let scenario = Scenario::case(3).unwrap();
    generate(
        &GenerateOptions {
            scenario: &scenario,
            runs: 6,
            jobs: 2,
            out: &data,
        },
        &AtomicBool::new(false),
        &|| {},
    )
    .unwrap();
    let json = |args: &[&str]| eval_json(&data, args);
    let dob = json(&["--estimator", "dob"]);
    let ignored = json(&["--estimator", "dob", "--dob-friction", "ignored"]);
    let lstm = json(&["--estimator", "lstm"]);
    eprintln!("dob {dob}\nignored {ignored}\nlstm {lstm}");
    assert_eq!(dob["runs"], 6);
    assert_eq!(dob["samples"], 6000);
    let w = |v: &serde_json::Value| v["window_rmse_n"].as_f64().unwrap();
    // Case 3 (speeds to 600 rpm, push 60–100 N, label without noise): a few newtons.
    assert!(w(&dob) < 5.0, "{dob}");
    assert!(
        w(&dob) < w(&ignored),
        "friction compensation helps: {dob} vs {ignored}"
    );
    assert_eq!(dob["false_alarm_rate"], 0.0);
    // The same table given as a file gives the same numbers.
    let table = dir.join("default.psdob");
    std::fs::write(&table, DEFAULT_DOB).unwrap();
    let from_file = json(&[
        "--estimator",
        "dob",
        "--dob-params",
        table.to_str().unwrap(),
    ]);
    assert_eq!(from_file, dob);

    // A corrupt table is refused with its path and the reason.
    let mut bad = DEFAULT_DOB.to_vec();
    bad[20] ^= 0xFF;
    let bad_path = dir.join("bad.psdob");
    std::fs::write(&bad_path, &bad).unwrap();
    let out = runtime()
        .args(["eval", "--estimator", "dob", "--dob-params"])
        .arg(&bad_path)
        .arg("--data")
        .arg(&data)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.psdob"), "{err}");
    assert!(err.contains("checksum mismatch"), "{err}");
    // Options of the other estimator are refused, not ignored.
    let out = runtime()
        .args(["eval", "--estimator", "dob", "--mode", "window", "--data"])
        .arg(&data)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--estimator lstm"));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// 1 s standing runs of drive-sim's robot with a 100 N push at 45°.
const ROBOT: &str = r#"
duration_s = 1.0
sample_rate_hz = 1000
fidelity = "averaged"
seed = 9090
runs = 4

[robot]
mass_kg = { min = 70, max = 110 }

[motion]
speed_m_s = 0.0

[[push]]
start_s = 0.2
duration_s = 0.7
peak_n = 100
rise_s = 0.03
angle_deg = 45
point_x_m = 0.0
point_y_m = 0.0
"#;

#[test]
fn eval_of_a_robot_dataset_with_both_robot_estimators() {
    let dir = std::env::temp_dir().join(format!("pushsense-robot-eval-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("robot.toml");
    std::fs::write(&file, ROBOT).unwrap();
    let scenario = drive_sim::robot::RobotScenario::load(&file).unwrap();
    let data = dir.join("robot");
    drive_sim::dataset::generate_robot(&scenario, 4, 2, &data, &AtomicBool::new(false), &|| {})
        .unwrap();
    let run = |args: &[&str]| {
        runtime()
            .args(["eval", "--data"])
            .arg(&data)
            .args(args)
            .output()
            .unwrap()
    };
    let json = |args: &[&str]| eval_json(&data, args);
    let robot_model = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../models/robot-imu/model.pstable"
    );
    // Without --model a robot dataset is answered by the embedded robot model.
    let lstm = json(&[]);
    assert_eq!(lstm, json(&["--model", robot_model]));
    let platform = json(&["--estimator", "platform"]);
    eprintln!("lstm {lstm}\nplatform {platform}");
    for m in [&lstm, &platform] {
        assert_eq!(m["runs"], 4);
        // The standing 100 N push at 45° is seen in about its direction.
        assert!(m["direction_windows"].as_u64().unwrap() > 0, "{m}");
        assert!(m["direction_err_deg_p50"].as_f64().unwrap() < 20.0, "{m}");
    }
    // A configured mass outside the robot model's training range: every sample flagged.
    let heavy = json(&["--model", robot_model, "--robot-mass-kg", "400"]);
    assert_eq!(heavy["out_of_range_rate"], 1.0);
    // A robot whose IMU reads nothing: the embedded default answers with the model without
    // one, where the IMU model would answer no sample.
    let silent = dir.join("silent-imu");
    with_a_silent_imu(&data, &silent);
    let on_silent = |args: &[&str]| eval_json(&silent, args);
    let without_imu = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../models/robot/model.pstable"
    );
    let fallback = on_silent(&[]);
    assert_eq!(fallback, on_silent(&["--model", without_imu]));
    assert!(
        fallback["direction_windows"].as_u64().unwrap() > 0,
        "{fallback}"
    );
    let refused = on_silent(&["--model", robot_model]);
    assert_eq!(refused["direction_windows"], 0, "{refused}");
    // The wrong estimator or option for the data is refused with the reason.
    let out = run(&["--estimator", "dob"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("is a robot dataset"));
    let motor_model = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/default.pstable");
    let out = run(&["--model", motor_model, "--robot-mass-kg", "80"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("does not read the mass"));
    let out = run(&["--estimator", "platform", "--robot-mass-kg=0"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("positive number of kg"));
    std::fs::remove_dir_all(&dir).unwrap();
}
