//! Real processes over real iceoryx2: `drive-sim run` → `pushsense-runtime run` → this test.
//! Each test has its own domain and a watchdog; no timing assertions.

use std::collections::BTreeSet;
use std::path::PathBuf;
use std::time::Duration;

use pushsense_eval::metrics::{Estimates, MetricsAccumulator, RunSeries};
use pushsense_shared::{DriveId, estimate_flags as f};
use pushsense_tests::{json_report, private_domain, runtime, watchdog};
use pushsense_tools::collector::Collector;
use pushsense_tools::proc::{Proc, binary};

const LIMIT: Duration = Duration::from_secs(60);
const WAIT: Duration = Duration::from_secs(30);

fn runtime_bin() -> PathBuf {
    binary("pushsense-runtime", "pushsense-runtime").unwrap()
}

fn drive_sim_bin() -> PathBuf {
    binary("drive-sim", "drive-sim").unwrap()
}

fn drive() -> DriveId {
    DriveId::new(DriveId::DEFAULT).unwrap()
}

/// One real-time run of case `case` (1 s, 1000 samples), waiting for one subscriber on the
/// samples and truth streams first; `--repeat` when `repeat`.
fn drive_sim(domain: &str, case: &str, run: &str, repeat: bool) -> Proc {
    let mut args = vec![
        "run",
        "--case",
        case,
        "--run",
        run,
        "--domain",
        domain,
        "--wait-subscribers",
        "1",
    ];
    if repeat {
        args.push("--repeat");
    }
    Proc::spawn("drive-sim", &drive_sim_bin(), &args, true).unwrap()
}

/// Every sample 0..n answered exactly once, and the window errors against the truth within
/// the shipped model's bounds (offline: window RMSE ≈ 0.8 N, max ≈ 4 N on case 5).
fn check_answers(c: &Collector, n: u64) {
    let seqs: Vec<u64> = c.estimates.iter().map(|e| e.sample_seq).collect();
    let unique: BTreeSet<u64> = seqs.iter().copied().collect();
    assert_eq!(
        seqs.len(),
        unique.len(),
        "an estimate per sample, no duplicates"
    );
    assert_eq!(unique, (0..n).collect(), "every sample answered");
    let mut by_seq = c.estimates.clone();
    by_seq.sort_by_key(|e| e.sample_seq);
    let force: Vec<f32> = (0..n)
        .map(|s| c.truth_by_seq[&s].external_force_n)
        .collect();
    let label: Vec<f32> = (0..n).map(|s| c.truth_by_seq[&s].label_n).collect();
    let est: Vec<f32> = by_seq.iter().map(|e| e.force_n).collect();
    let mut acc = MetricsAccumulator::new(1000.0, None).unwrap();
    acc.add_run(&RunSeries {
        force: &force,
        label: &label,
        estimates: Estimates::PerSample(&est),
    })
    .unwrap();
    let m = acc.finish();
    eprintln!(
        "window RMSE {:.2} N, max {:.2} N, detect p50 {:?} ms",
        m.window_rmse_n, m.window_max_abs_error_n, m.latency_p50_ms
    );
    assert!(m.window_rmse_n < 5.0, "{m:?}");
    assert!(m.window_max_abs_error_n < 15.0, "{m:?}");
    assert_eq!(m.missed_pushes, 0, "{m:?}");
}

#[test]
fn runtime_first_then_drive_sim_every_sample_answered() {
    let _watchdog = watchdog("runtime_first", LIMIT);
    let domain = private_domain("order1");
    let mut c = Collector::open(&domain, &drive(), "test").unwrap();
    let mut rt = runtime(&domain);
    c.wait_for_runtime(WAIT).unwrap();
    let mut sim = drive_sim(&domain, "5", "0", false);
    c.until("1000 estimates", WAIT, |c| c.estimates.len() >= 1000)
        .unwrap();
    assert_eq!(sim.wait_exit(WAIT).unwrap(), 0);
    c.drain().unwrap();
    check_answers(&c, 1000);
    assert!(
        c.estimates
            .iter()
            .all(|e| e.flags & (f::SEQUENCE_GAP | f::PUBLISHER_RESTART | f::INVALID_INPUT) == 0)
    );
    // Silence after the run: STALE heartbeats with NaN force, so "no data" ≠ "no push".
    c.until("a STALE heartbeat after the run", WAIT, |c| {
        c.heartbeats
            .iter()
            .any(|h| h.sample_seq == 999 && h.force_n.is_nan())
    })
    .unwrap();
    rt.signal(libc::SIGTERM);
    assert_eq!(rt.wait_exit(WAIT).unwrap(), 0, "clean exit on SIGTERM");
}

#[test]
fn drive_sim_first_then_runtime_every_sample_answered() {
    let _watchdog = watchdog("drive_sim_first", LIMIT);
    let domain = private_domain("order2");
    let mut c = Collector::open(&domain, &drive(), "test").unwrap();
    // drive-sim waits for a subscriber on both streams: the collector holds truth, the
    // runtime will hold samples.
    let mut sim = drive_sim(&domain, "5", "1", false);
    std::thread::sleep(Duration::from_millis(300));
    assert!(sim.try_exit().is_none(), "drive-sim waits for the runtime");
    let mut rt = runtime(&domain);
    c.until("1000 estimates", WAIT, |c| c.estimates.len() >= 1000)
        .unwrap();
    assert_eq!(sim.wait_exit(WAIT).unwrap(), 0);
    c.drain().unwrap();
    check_answers(&c, 1000);
    rt.signal(libc::SIGINT);
    assert_eq!(rt.wait_exit(WAIT).unwrap(), 0, "clean exit on SIGINT");
}

#[test]
fn drive_sim_killed_and_restarted_the_runtime_recovers() {
    let _watchdog = watchdog("drive_sim_restart", LIMIT);
    let domain = private_domain("simkill");
    let mut c = Collector::open(&domain, &drive(), "test").unwrap();
    let mut rt = runtime(&domain);
    c.wait_for_runtime(WAIT).unwrap();
    let sim = drive_sim(&domain, "5", "0", true);
    c.until("200 estimates", WAIT, |c| c.estimates.len() >= 200)
        .unwrap();
    sim.signal(libc::SIGKILL);
    drop(sim);
    // Silence: heartbeats.
    let beats = c.heartbeats.len();
    c.until("a heartbeat while drive-sim is dead", WAIT, |c| {
        c.heartbeats.len() > beats
    })
    .unwrap();
    let before = c.estimates.len();
    let _sim = drive_sim(&domain, "5", "0", true);
    c.until("estimates from the restarted drive-sim", WAIT, |c| {
        c.estimates.len() >= before + 200
    })
    .unwrap();
    let after = &c.estimates[before..];
    assert_ne!(
        after[0].flags & f::PUBLISHER_RESTART,
        0,
        "the first estimate after the restart is flagged: {:?}",
        after[0]
    );
    assert!(
        after[1..]
            .iter()
            .all(|e| e.flags & f::PUBLISHER_RESTART == 0)
    );
    assert!(after.iter().all(|e| e.force_n.is_finite()));
    assert!(rt.try_exit().is_none(), "the runtime kept running");
}

#[test]
fn runtime_killed_and_restarted_resumes() {
    let _watchdog = watchdog("runtime_restart", LIMIT);
    let domain = private_domain("rtkill");
    let mut c = Collector::open(&domain, &drive(), "test").unwrap();
    let rt = runtime(&domain);
    c.wait_for_runtime(WAIT).unwrap();
    let mut sim = drive_sim(&domain, "5", "0", true);
    c.until("200 estimates", WAIT, |c| c.estimates.len() >= 200)
        .unwrap();
    rt.signal(libc::SIGKILL);
    drop(rt);
    c.drain().unwrap();
    let last_seq = c.estimates.last().unwrap().sample_seq;
    let before = c.estimates.len();
    let _rt = runtime(&domain);
    c.until("estimates from the restarted runtime", WAIT, |c| {
        c.estimates.len() >= before + 200
    })
    .unwrap();
    let resumed = &c.estimates[before..];
    assert!(resumed[0].sample_seq > last_seq, "new samples answered");
    let seqs: Vec<u64> = resumed.iter().map(|e| e.sample_seq).collect();
    assert!(
        seqs.windows(2).all(|w| w[1] == w[0] + 1),
        "consecutive again"
    );
    assert!(sim.try_exit().is_none(), "drive-sim kept running");
}

#[test]
fn two_pairs_in_two_domains_do_not_see_each_other() {
    let _watchdog = watchdog("two_domains", LIMIT);
    let domains = [private_domain("pairA"), private_domain("pairB")];
    let mut collectors: Vec<Collector> = domains
        .iter()
        .map(|d| Collector::open(d, &drive(), "test").unwrap())
        .collect();
    let _runtimes: Vec<Proc> = domains.iter().map(|d| runtime(d)).collect();
    for c in &collectors {
        c.wait_for_runtime(WAIT).unwrap();
    }
    // Different runs, so the truths differ.
    let _sims = [
        drive_sim(&domains[0], "5", "2", false),
        drive_sim(&domains[1], "6", "3", false),
    ];
    // Drain both domains together (a queue holds 256 samples).
    let end = std::time::Instant::now() + WAIT;
    while collectors.iter().any(|c| c.estimates.len() < 1000) {
        assert!(std::time::Instant::now() < end, "timed out: {collectors:?}");
        for c in &mut collectors {
            c.drain().unwrap();
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    std::thread::sleep(Duration::from_millis(300));
    for c in &mut collectors {
        c.drain().unwrap();
        // Cross-talk would show as duplicate sequence numbers or a second model's truths.
        check_answers(c, 1000);
    }
    let t0 = &collectors[0].truth_by_seq[&500];
    let t1 = &collectors[1].truth_by_seq[&500];
    assert_ne!(t0.external_force_n, t1.external_force_n);
}

#[test]
fn bad_weight_tables_fail_before_any_ipc() {
    let _watchdog = watchdog("bad_tables", LIMIT);
    let good = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../models/default.pstable"
    ))
    .unwrap();
    let dir = std::env::temp_dir().join(format!("pushsense-bad-tables-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut crc = good.clone();
    crc[40] ^= 0xff;
    let mut magic = good.clone();
    magic[0] = b'X';
    let mut version = good.clone();
    version[8] = 9;
    let mut trailing = good.clone();
    trailing.push(0);
    let cases: [(&str, Vec<u8>, &str); 6] = [
        ("truncated", good[..10].to_vec(), "truncated"),
        ("short-body", good[..good.len() - 7].to_vec(), "truncated"),
        ("checksum", crc, "checksum mismatch"),
        ("magic", magic, "not a weight table"),
        ("version", version, "format version 9"),
        ("trailing", trailing, "trailing bytes"),
    ];
    for (name, bytes, expected) in &cases {
        let path = dir.join(format!("{name}.pstable"));
        std::fs::write(&path, bytes).unwrap();
        let domain = private_domain(&format!("bad-{name}"));
        let out = std::process::Command::new(runtime_bin())
            .args(["run", "--domain", &domain, "--model"])
            .arg(&path)
            .env("RUST_BACKTRACE", "0")
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{name}: must fail");
        assert!(
            stderr.contains(path.to_str().unwrap()) && stderr.contains(expected),
            "{name}: the message names the file and the problem '{expected}': {stderr}"
        );
        assert!(
            !stderr.contains("running"),
            "{name}: no IPC was opened: {stderr}"
        );
        // No iceoryx2 resource of the domain exists.
        let prefix = format!("ps_{domain}_");
        let leaked = walk(std::path::Path::new("/tmp/iceoryx2"))
            .into_iter()
            .filter(|p| p.contains(&prefix))
            .collect::<Vec<_>>();
        assert!(leaked.is_empty(), "{name}: {leaked:?}");
    }
    let missing = std::process::Command::new(runtime_bin())
        .args(["run", "--model", "/nonexistent/table.pstable"])
        .output()
        .unwrap();
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("/nonexistent/table.pstable"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// Every file and directory name under `dir` (empty if it does not exist).
fn walk(dir: &std::path::Path) -> Vec<String> {
    let mut out = Vec::new();
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.flatten() {
            let p = e.path();
            out.push(p.display().to_string());
            if p.is_dir() {
                out.extend(walk(&p));
            }
        }
    }
    out
}

#[test]
fn eval_scores_a_dataset_with_the_shared_metrics() {
    let _watchdog = watchdog("eval", LIMIT);
    let dir = std::env::temp_dir().join(format!("pushsense-eval-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let status = std::process::Command::new(drive_sim_bin())
        .args([
            "generate",
            "--case",
            "5",
            "--runs",
            "8",
            "--fidelity",
            "averaged",
        ])
        .args(["--jobs", "1", "--out"])
        .arg(&dir)
        .stderr(std::process::Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    let out = std::process::Command::new(runtime_bin())
        .args(["eval", "--json", "--data"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let keys: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
    assert_eq!(keys, EVAL_KEYS, "{v}");
    assert_eq!(v["runs"], 8);
    assert_eq!(v["samples"], 8000);
    assert!(v["window_rmse_n"].as_f64().unwrap() < 5.0, "{v}");
    assert!(v["r1_pass_rate"].as_f64().unwrap() >= 0.95, "{v}");
    // Window mode over the same data also scores (one estimate per 100 samples).
    let win = std::process::Command::new(runtime_bin())
        .args(["eval", "--json", "--mode", "window", "--data"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        win.status.success(),
        "{}",
        String::from_utf8_lossy(&win.stderr)
    );
    let w: serde_json::Value = serde_json::from_slice(&win.stdout).unwrap();
    assert!(
        w["rmse_n"].is_null(),
        "no per-sample RMSE in window mode: {w}"
    );
    // A missing dataset is named.
    let bad = std::process::Command::new(runtime_bin())
        .args(["eval", "--data", "/nonexistent/dataset"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("/nonexistent/dataset"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn runtime_with_the_disturbance_observer_answers_every_sample_live() {
    let _watchdog = watchdog("runtime_dob", LIMIT);
    let domain = private_domain("dob");
    let mut c = Collector::open(&domain, &drive(), "test").unwrap();
    let mut rt = Proc::spawn(
        "pushsense-runtime",
        &runtime_bin(),
        &[
            "run",
            "--estimator",
            "dob",
            "--domain",
            &domain,
            "--stats-s",
            "0",
        ],
        true,
    )
    .unwrap();
    c.wait_for_runtime(WAIT).unwrap();
    // Case 3: speed step and a 0.25 s push, outside the LSTM's training family; the observer
    // scores about 2 N window RMSE there offline (models/dob/comparison.md).
    let mut sim = drive_sim(&domain, "3", "0", false);
    c.until("1000 estimates", WAIT, |c| c.estimates.len() >= 1000)
        .unwrap();
    assert_eq!(sim.wait_exit(WAIT).unwrap(), 0);
    c.drain().unwrap();
    check_answers(&c, 1000);
    // One table id on every estimate; the samples before the 6th (3 τ = 6 ms) are flagged
    // warming up.
    let ids: BTreeSet<u32> = c.estimates.iter().map(|e| e.model_id).collect();
    assert_eq!(ids.len(), 1);
    let warming = c
        .estimates
        .iter()
        .filter(|e| e.flags & f::WARMING_UP != 0)
        .count();
    assert_eq!(warming, 5);
    assert!(
        c.estimates
            .iter()
            .all(|e| e.flags & (f::SEQUENCE_GAP | f::PUBLISHER_RESTART | f::INVALID_INPUT) == 0)
    );
    rt.signal(libc::SIGTERM);
    assert_eq!(rt.wait_exit(WAIT).unwrap(), 0, "clean exit on SIGTERM");
}

/// The metrics' JSON keys, the same for `pushsense-runtime eval --json` and `pushsense score
/// --json` (serde_json sorts object keys); the vector and out-of-range keys are null where they
/// do not apply.
const EVAL_KEYS: [&str; 24] = [
    "detect_latency_ms_p50",
    "direction_by_angle",
    "direction_err_deg_p50",
    "direction_err_deg_p95",
    "direction_err_deg_p99",
    "direction_windows",
    "false_alarm_rate",
    "false_alarms",
    "missed_pushes",
    "nmse",
    "out_of_range_rate",
    "pushes",
    "quiet_samples",
    "r1_pass_rate",
    "rmse_n",
    "runs",
    "samples",
    "unanswered_samples",
    "vector_r1_pass_rate",
    "vector_window_max_err_n",
    "vector_window_rmse_n",
    "window_max_abs_err_n",
    "window_rmse_n",
    "windows",
];

#[test]
fn score_prints_the_shared_metrics_of_a_live_run() {
    let _watchdog = watchdog("score", LIMIT);
    let domain = private_domain("score");
    let c = Collector::open(&domain, &drive(), "test").unwrap();
    let mut rt = runtime(&domain);
    c.wait_for_runtime(WAIT).unwrap();
    // drive-sim waits for one truth subscriber: `pushsense score`, once this one is gone.
    drop(c);
    let score_bin = binary("pushsense-tools", "pushsense").unwrap();
    let args = [
        "score", "--domain", &domain, "--idle-s", "1", "--wait-s", "30", "--json",
    ];
    let score = Proc::spawn("pushsense score", &score_bin, &args, false).unwrap();
    let mut sim = drive_sim(&domain, "5", "0", false);
    assert_eq!(sim.wait_exit(WAIT).unwrap(), 0);
    let v = json_report(score, WAIT);
    assert_eq!(v["sent"], 1000, "{v}");
    assert_eq!(v["answered"], 1000, "{v}");
    let m = &v["metrics"];
    // The same bounds as the live LSTM test above (offline ≈ 0.8 N window RMSE on case 5).
    assert!(m["window_rmse_n"].as_f64().unwrap() < 5.0, "{v}");
    assert!(m["window_max_abs_err_n"].as_f64().unwrap() < 15.0, "{v}");
    assert!(m["pushes"].as_u64().unwrap() >= 1, "{v}");
    // One serializer: exactly the keys of `pushsense-runtime eval --json`, the MSE normalised
    // by the run's label std (not by 1 N), and R1 per push.
    let keys: Vec<&str> = m.as_object().unwrap().keys().map(String::as_str).collect();
    assert_eq!(keys, EVAL_KEYS, "{v}");
    assert!(m["nmse"].as_f64().unwrap() < 0.01, "{v}");
    assert!(
        v["pushes"]
            .as_array()
            .unwrap()
            .iter()
            .all(|p| p["within_r1"] == true),
        "{v}"
    );
    assert_eq!(v["r1_passed"], true, "{v}");
    assert_eq!(m["missed_pushes"], 0, "{v}");
    assert_eq!(m["false_alarms"], 0, "{v}");
    rt.signal(libc::SIGTERM);
    assert_eq!(rt.wait_exit(WAIT).unwrap(), 0);
}

#[test]
fn the_runtime_log_says_when_it_is_losing_samples() {
    let _watchdog = watchdog("losing_samples", LIMIT);
    let domain = private_domain("losing");
    let mut c = Collector::open(&domain, &drive(), "test").unwrap();
    let log = std::env::temp_dir().join(format!("pushsense-losing-{}.log", std::process::id()));
    let mut rt = Proc::spawn_logged(
        "pushsense-runtime",
        &runtime_bin(),
        &["run", "--domain", &domain, "--stats-s", "1"],
        &log,
    )
    .unwrap();
    c.wait_for_runtime(WAIT).unwrap();
    let node = pushsense_shared::ipc::node(&domain, "publisher").unwrap();
    let mut publisher =
        pushsense_shared::ipc::SamplePublisher::create(&node, &drive(), false).unwrap();
    let channel = pushsense_shared::MotorChannel {
        dc_current_a: 2.0,
        dc_voltage_v: 9.0,
        speed_rpm: 350.0,
        motor_current_a: 2.0,
        flags: 0,
        ..pushsense_shared::MotorChannel::default()
    };
    // Samples 0..50, then 60..100: ten lost in between.
    for seq in (0..50).chain(60..100) {
        publisher.publish(seq, channel, None).unwrap();
    }
    c.until("the 90 answers", WAIT, |c| c.estimates.len() >= 90)
        .unwrap();
    let lost = c
        .estimates
        .iter()
        .filter(|e| e.flags & f::SEQUENCE_GAP != 0);
    assert_eq!(lost.count(), 1, "one estimate flags the gap");
    // The next periodic stats line (every 1 s) warns.
    let deadline = std::time::Instant::now() + WAIT;
    let text = loop {
        let text = std::fs::read_to_string(&log).unwrap();
        if text.contains("losing samples") || std::time::Instant::now() > deadline {
            break text;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(
        text.contains("losing samples") && text.contains("lost=10"),
        "{text}"
    );
    rt.signal(libc::SIGTERM);
    assert_eq!(rt.wait_exit(WAIT).unwrap(), 0);
}
