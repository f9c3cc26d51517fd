//! `pushsense-runtime eval` from the command line: both estimators on a drive-sim dataset,
//! tables from files, and bad tables and mixed-up options refused with their reason.

use std::process::Command;
use std::sync::atomic::AtomicBool;

use drive_sim::Scenario;
use drive_sim::dataset::{GenerateOptions, generate};
use pushsense_core::DEFAULT_DOB;

fn runtime() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pushsense-runtime"))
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
    let json = |args: &[&str]| -> serde_json::Value {
        let out = runtime()
            .args(["eval", "--data"])
            .arg(&data)
            .args(args)
            .arg("--json")
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice(&out.stdout).unwrap()
    };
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
