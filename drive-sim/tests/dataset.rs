//! Dataset generation: reproducible bytes whatever the number of jobs, a reader that checks
//! what it opens, and a CLI that writes nothing when the scenario is bad.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::AtomicBool;

use drive_sim::Scenario;
use drive_sim::dataset::{self, GenerateOptions};
use pushsense_shared::dataset::MANIFEST_FILE;
use pushsense_shared::dataset::{Dataset, DatasetError, INPUTS_FILE, TRUTH_FILE};

/// A fresh, empty scratch directory for one test.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("drive-sim-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn small_case() -> Scenario {
    // Case 5 (random push times), shortened so the test stays quick.
    let text = Scenario::case(5)
        .unwrap()
        .text
        .replace("duration_s = 1.0", "duration_s = 0.3")
        .replace("{ min = 0.125, max = 0.875 }", "{ min = 0.0, max = 0.175 }")
        .replace("t_s = 0.3", "t_s = 0.1");
    Scenario::parse(&text, Path::new("small-case5.toml")).unwrap()
}

fn generate(scenario: &Scenario, runs: usize, jobs: usize, out: &Path) {
    dataset::generate(
        &GenerateOptions {
            scenario,
            runs,
            jobs,
            out,
        },
        &AtomicBool::new(false),
        &|| {},
    )
    .unwrap();
}

#[test]
fn one_and_two_jobs_write_identical_bytes() {
    let dir = scratch("determinism");
    let s = small_case();
    generate(&s, 7, 1, &dir.join("one"));
    generate(&s, 7, 2, &dir.join("two"));
    for file in [MANIFEST_FILE, INPUTS_FILE, TRUTH_FILE] {
        let a = std::fs::read(dir.join("one").join(file)).unwrap();
        let b = std::fs::read(dir.join("two").join(file)).unwrap();
        assert!(a.len() > 1000, "{file} is suspiciously small");
        assert!(a == b, "{file} differs between 1 and 2 jobs");
    }
    // A different seed gives different data (the comparison above can fail).
    let mut other = s.clone();
    other.file.seed += 1;
    generate(&other, 7, 2, &dir.join("three"));
    let a = std::fs::read(dir.join("one").join(INPUTS_FILE)).unwrap();
    let c = std::fs::read(dir.join("three").join(INPUTS_FILE)).unwrap();
    assert_ne!(a, c);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_reader_returns_what_the_simulator_produced() {
    let dir = scratch("reader");
    let s = small_case();
    let out = dir.join("ds");
    generate(&s, 3, 2, &out);
    let d = Dataset::open(&out).unwrap();
    assert_eq!(d.inputs.shape, [3, 300, 4]);
    assert_eq!(d.truth.shape, [3, 300, 4]);
    assert_eq!(d.manifest.run_parameters.len(), 3);
    assert_eq!(d.manifest.sample_rate_hz, 1000.0);
    // Each row equals a fresh, single simulation of its run (rows 0 and 1 were simulated as
    // an interleaved pair, row 2 alone).
    let i = d.input_channel("dc_current_a").unwrap();
    let f = d.truth_channel("external_force_n").unwrap();
    for run in 0..3 {
        let mut sim = s.simulation(run).unwrap();
        for k in 0..300 {
            let x = sim.next_sample().unwrap();
            assert_eq!(
                d.inputs.get(run, k, i),
                x.dc_current_a as f32,
                "run {run} sample {k}"
            );
            assert_eq!(
                d.truth.get(run, k, f),
                x.external_force_n as f32,
                "run {run} sample {k}"
            );
        }
        assert!(sim.next_sample().is_none());
    }
    // The pushes of the manifest are the ones in the truth.
    let push = d.manifest.run_parameters[2].pushes[0];
    let peak = (0..300)
        .map(|k| d.truth.get(2, k, f))
        .fold(0.0f32, f32::max);
    assert!(
        (f64::from(peak) - push.peak_n).abs() < 1e-3,
        "{peak} vs {push:?}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_reader_names_the_bad_file() {
    let dir = scratch("bad-reader");
    let s = small_case();
    let out = dir.join("ds");
    generate(&s, 2, 1, &out);

    // A truncated array.
    let inputs = out.join(INPUTS_FILE);
    let bytes = std::fs::read(&inputs).unwrap();
    std::fs::write(&inputs, &bytes[..bytes.len() - 8]).unwrap();
    let err = Dataset::open(&out).unwrap_err();
    assert!(matches!(err, DatasetError::Array { .. }), "{err}");
    assert!(err.to_string().contains(INPUTS_FILE), "{err}");
    std::fs::write(&inputs, &bytes).unwrap();
    Dataset::open(&out).unwrap();

    // An unknown manifest version.
    let manifest = out.join(MANIFEST_FILE);
    let text = std::fs::read_to_string(&manifest).unwrap();
    std::fs::write(&manifest, text.replace("\"version\": 1", "\"version\": 99")).unwrap();
    let err = Dataset::open(&out).unwrap_err();
    assert!(matches!(err, DatasetError::Version { .. }), "{err}");
    assert!(err.to_string().contains(MANIFEST_FILE), "{err}");

    // A manifest whose shape disagrees with the array.
    std::fs::write(&manifest, text.replace("\"runs\": 2", "\"runs\": 3")).unwrap();
    let err = Dataset::open(&out).unwrap_err();
    assert!(err.to_string().contains(MANIFEST_FILE), "{err}");

    // A channel that is not the schema's (a row would be read into the wrong field).
    std::fs::write(
        &manifest,
        text.replace("\"name\": \"dc_voltage_v\"", "\"name\": \"battery_v\""),
    )
    .unwrap();
    let err = Dataset::open(&out).unwrap_err().to_string();
    assert!(err.contains("channel 1 is 'battery_v'"), "{err}");
    assert!(err.contains("'dc_voltage_v'"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

fn drive_sim(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_drive-sim"))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .unwrap()
}

#[test]
fn a_bad_scenario_file_writes_nothing_and_names_key_and_file() {
    let dir = scratch("bad-cli");
    let good = Scenario::case(1).unwrap().text;
    let cases = [
        (
            "unknown-key.toml",
            good.replace("seed = 1", "seed = 1\nsped = 2"),
            "sped",
        ),
        (
            "negative.toml",
            good.replace("duration_s = 1.0", "duration_s = -1.0"),
            "duration_s",
        ),
        (
            "nan.toml",
            good.replace("rise_s = 0.02", "rise_s = nan"),
            "push[0].rise_s",
        ),
        (
            "late-push.toml",
            good.replace("start_s = 0.5", "start_s = 0.9"),
            "push[0].duration_s",
        ),
        (
            "empty-range.toml",
            good.replace("{ min = 300, max = 400 }", "{ min = 400, max = 300 }"),
            "speed.initial_rpm",
        ),
    ];
    for (name, text, key) in cases {
        let file = dir.join(name);
        std::fs::write(&file, text).unwrap();
        let out = dir.join(format!("{name}.out"));
        let o = drive_sim(&[
            "generate",
            "--scenario",
            file.to_str().unwrap(),
            "--runs",
            "2",
            "--out",
            out.to_str().unwrap(),
        ]);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{name} was accepted");
        assert!(
            stderr.contains(name) && stderr.contains(key),
            "{name}: {stderr}"
        );
        assert!(!out.exists(), "{name}: an output was written");
    }
    // Nothing else appeared in the directory (no temporary leftovers).
    let left: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| !n.ends_with(".toml"))
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_cli_generates_a_case_and_refuses_to_overwrite() {
    let dir = scratch("cli");
    let out = dir.join("case2");
    let args = [
        "generate", "--case", "2", "--runs", "3", "--jobs", "2", "--json", "--out",
    ];
    let o = drive_sim(&[&args[..], &[out.to_str().unwrap()]].concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(summary["runs"], 3);
    let d = Dataset::open(&out).unwrap();
    assert_eq!(d.inputs.shape, [3, 1000, 4]);
    assert!(d.manifest.run_parameters.iter().all(|r| r.include_noise));
    let before = std::fs::read(out.join(INPUTS_FILE)).unwrap();
    let o = drive_sim(&[&args[..], &[out.to_str().unwrap()]].concat());
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("already exists"));
    assert_eq!(std::fs::read(out.join(INPUTS_FILE)).unwrap(), before);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn logs_to_a_pipe_carry_no_colour_codes() {
    let dir = scratch("no-colour");
    let out = dir.join("d");
    let _ = std::fs::remove_dir_all(&out);
    // stderr is a pipe here (as under journald, a log file or CI): plain text.
    let run = Command::new(env!("CARGO_BIN_EXE_drive-sim"))
        .args([
            "generate", "--case", "1", "--runs", "1", "--jobs", "1", "--out",
        ])
        .arg(&out)
        .env("RUST_LOG", "info")
        .env_remove("NO_COLOR")
        .output()
        .unwrap();
    assert!(run.status.success());
    let log = String::from_utf8_lossy(&run.stderr);
    assert!(log.contains("dataset written"), "{log}");
    assert!(
        !log.contains('\x1b'),
        "ANSI escapes in a piped log: {log:?}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
