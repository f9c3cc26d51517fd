//! `pushsense record` over real iceoryx2: drive-sim plays a single-motor run (and a robot's)
//! live at 1 kHz and the recorder writes it as a dataset whose runs are, bit for bit, the
//! samples and truth `drive-sim generate` makes of the same run (a robot's command inputs
//! excepted: nobody published one, so they are NaN); SIGINT mid-run closes the recording
//! cleanly (the complete runs written, the one in progress dropped, nothing half-written).

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use pushsense_shared::dataset::{Dataset, RobotDataset};
use pushsense_tests::{json_report, private_domain, spawn, watchdog};

const SCENARIO: &str = r#"
duration_s = 3.5
sample_rate_hz = 1000
fidelity = "averaged"
seed = 61
runs = 1
[speed]
initial_rpm = 600
steps = [{ t_s = 1.5, rpm = 900 }]
[[push]]
start_s = 2.0
duration_s = 0.6
peak_n = 80.0
rise_s = 0.05
"#;

fn scratch(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pushsense-record-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn play(domain: &str, scenario: &Path) -> pushsense_tools::proc::Proc {
    let s = scenario.display().to_string();
    spawn(
        "drive-sim",
        "drive-sim",
        &[
            "run",
            "--scenario",
            &s,
            "--domain",
            domain,
            "--wait-subscribers",
            "1",
        ],
    )
}

/// The report of `pushsense record` (1 s runs, `--scenario`, `extra`) of the whole of
/// `scenario` played live into `out`.
fn record_whole_run(
    domain: &str,
    scenario: &Path,
    out: &Path,
    extra: &[&str],
) -> serde_json::Value {
    let (out, scenario_s) = (out.display().to_string(), scenario.display().to_string());
    let mut args = vec![
        "record",
        "--domain",
        domain,
        "--out",
        &out,
        "--run-s",
        "1",
        "--idle",
        "1s",
        "--scenario",
        &scenario_s,
        "--json",
    ];
    args.extend(extra);
    let recorder = spawn("pushsense-tools", "pushsense", &args);
    let mut sim = play(domain, scenario);
    let report = json_report(recorder, Duration::from_secs(60));
    assert_eq!(sim.wait_exit(Duration::from_secs(10)).unwrap(), 0);
    report
}

#[test]
fn a_recording_is_the_dataset_the_simulator_generates_of_the_same_run() {
    let _watchdog = watchdog("record", Duration::from_secs(120));
    let dir = scratch("same");
    let scenario = dir.join("s.toml");
    std::fs::write(&scenario, SCENARIO).unwrap();
    let domain = private_domain("rec");
    let out = dir.join("recorded");
    let report = record_whole_run(&domain, &scenario, &out, &[]);
    // 3.5 s: three runs of 1 s, the last half second dropped; nothing lost.
    assert_eq!(report["runs"], 3, "{report}");
    assert_eq!(report["samples_received"], 3500, "{report}");
    assert_eq!(report["samples_lost"], 0, "{report}");
    assert_eq!(report["samples_in_partial_runs"], 500, "{report}");
    assert_eq!(report["samples_flagged"], 0, "{report}");
    let recorded = Dataset::open(&out).unwrap();
    assert_eq!(recorded.manifest.scenario_toml, SCENARIO);
    assert!(recorded.manifest.generator.starts_with("pushsense record"));
    // The same run generated offline: run j of the recording is its second j.
    let s = drive_sim::Scenario::load(&scenario).unwrap();
    let generated = dir.join("generated");
    let options = drive_sim::dataset::GenerateOptions {
        scenario: &s,
        runs: 1,
        jobs: 1,
        out: &generated,
    };
    drive_sim::dataset::generate(&options, &AtomicBool::new(false), &|| {}).unwrap();
    let generated = Dataset::open(&generated).unwrap();
    for j in 0..3 {
        for k in 0..1000 {
            assert_eq!(
                recorded.inputs.row(j, k),
                generated.inputs.row(0, 1000 * j + k),
                "run {j}, sample {k}"
            );
            assert_eq!(
                recorded.truth.row(j, k),
                generated.truth.row(0, 1000 * j + k),
                "run {j}, sample {k}"
            );
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn sigint_closes_the_recording_with_its_complete_runs() {
    let _watchdog = watchdog("record_sigint", Duration::from_secs(120));
    let dir = scratch("sigint");
    let scenario = dir.join("s.toml");
    std::fs::write(
        &scenario,
        SCENARIO.replace("duration_s = 3.5", "duration_s = 20.0"),
    )
    .unwrap();
    let domain = private_domain("rec-int");
    let out = dir.join("recorded");
    let out_s = out.display().to_string();
    let recorder = spawn(
        "pushsense-tools",
        "pushsense",
        &[
            "record", "--domain", &domain, "--out", &out_s, "--run-s", "1", "--json",
        ],
    );
    let mut sim = play(&domain, &scenario);
    std::thread::sleep(Duration::from_millis(3500));
    recorder.signal(libc::SIGINT);
    let report = json_report(recorder, Duration::from_secs(30));
    sim.signal(libc::SIGTERM);
    sim.wait_exit(Duration::from_secs(10)).unwrap();
    assert_eq!(report["stopped_by_signal"], true, "{report}");
    let runs = report["runs"].as_u64().unwrap();
    assert!(runs >= 1, "{report}");
    assert_eq!(report["samples_lost"], 0, "{report}");
    let recorded = Dataset::open(&out).unwrap();
    assert_eq!(recorded.manifest.runs as u64, runs);
    let names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    let mut names = names;
    names.sort();
    assert_eq!(
        names,
        ["recorded", "s.toml"],
        "nothing half-written beside it"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

const ROBOT_SCENARIO: &str = r#"
duration_s = 2.5
sample_rate_hz = 1000
fidelity = "averaged"
seed = 62
runs = 1
[robot]
noise_std_nm = 0.02
[motion]
speed_m_s = 0.8
[[push]]
start_s = 0.6
duration_s = 1.0
peak_n = 120
rise_s = 0.05
angle_deg = 45
point_x_m = -0.45
"#;

#[test]
fn a_robot_recording_is_the_robot_dataset_the_simulator_generates_and_evaluates() {
    let _watchdog = watchdog("record_robot", Duration::from_secs(180));
    let dir = scratch("robot");
    let scenario = dir.join("robot.toml");
    std::fs::write(&scenario, ROBOT_SCENARIO).unwrap();
    let s = drive_sim::robot::RobotScenario::load(&scenario).unwrap();
    let mass = s.simulation(0).unwrap().mass_kg().to_string();
    let domain = private_domain("rec-robot");
    let out = dir.join("recorded");
    let out_s = out.display().to_string();
    let report = record_whole_run(&domain, &scenario, &out, &["--robot-mass-kg", &mass]);
    assert_eq!(report["runs"], 2, "{report}");
    assert_eq!(report["modules"], 2, "{report}");
    assert_eq!(report["commands"], 0, "{report}");
    assert_eq!(report["samples_received"], 2500, "{report}");
    assert_eq!(report["samples_lost"], 0, "{report}");
    let recorded = RobotDataset::open(&out).unwrap();
    assert_eq!(recorded.mass_kg(1).to_string(), mass);
    assert_eq!(recorded.manifest.scenario_toml, ROBOT_SCENARIO);
    assert_eq!(
        recorded.robot().parameters.len(),
        s.robot.named_values().len()
    );
    let generated = dir.join("generated");
    drive_sim::dataset::generate_robot(&s, 1, 1, &generated, &AtomicBool::new(false), &|| {})
        .unwrap();
    let generated = RobotDataset::open(&generated).unwrap();
    let command = 2 * pushsense_shared::robot::INPUTS_PER_MODULE;
    for j in 0..2 {
        for k in 0..1000 {
            let (a, b) = (
                recorded.inputs.row(j, k),
                generated.inputs.row(0, 1000 * j + k),
            );
            assert_eq!(a[..command], b[..command], "run {j}, sample {k}");
            assert!(
                a[command..command + 3].iter().all(|v| v.is_nan()),
                "no command came"
            );
            assert_eq!(
                a[command + 3..],
                b[command + 3..],
                "IMU, run {j}, sample {k}"
            );
            assert_eq!(
                recorded.truth.row(j, k),
                generated.truth.row(0, 1000 * j + k),
                "run {j}, sample {k}"
            );
        }
    }
    // The runtime's robot default scores it, run with the recorded mass.
    let runtime = pushsense_tools::proc::binary("pushsense-runtime", "pushsense-runtime").unwrap();
    let eval = std::process::Command::new(runtime)
        .args(["eval", "--json", "--data", &out_s])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&eval.stderr);
    assert!(eval.status.success(), "{stderr}");
    let v: serde_json::Value = serde_json::from_slice(&eval.stdout).unwrap();
    assert_eq!(
        (v["runs"].as_u64(), v["samples"].as_u64()),
        (Some(2), Some(2000)),
        "{v}"
    );
    assert!(
        v["window_rmse_n"].as_f64().is_some_and(f64::is_finite),
        "{v}"
    );
    // A robot without its mass is refused at its first sample by name; nothing is written.
    std::fs::remove_dir_all(&out).unwrap();
    let pushsense = pushsense_tools::proc::binary("pushsense-tools", "pushsense").unwrap();
    let recorder = std::process::Command::new(pushsense)
        .args([
            "record", "--domain", &domain, "--out", &out_s, "--idle", "1s",
        ])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut sim = play(&domain, &scenario);
    let refused = recorder.wait_with_output().unwrap();
    sim.signal(libc::SIGTERM);
    sim.wait_exit(Duration::from_secs(10)).unwrap();
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert_eq!(refused.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("is a robot's (4 motor channels)"),
        "{stderr}"
    );
    assert!(!out.exists(), "nothing written");
    std::fs::remove_dir_all(&dir).unwrap();
}
