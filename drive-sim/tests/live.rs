//! `drive-sim run` publishes samples and ground truth that a subscriber in the same private
//! domain receives, and stops cleanly on SIGTERM. Watchdogs bound every wait; nothing asserts
//! on timing.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use pushsense_shared::{DriveId, GroundTruth, MotorSample, Stream, ipc, motor_flags};

const WATCHDOG: Duration = Duration::from_secs(60);

fn scenario_file(name: &str, samples: usize) -> std::path::PathBuf {
    let path =
        std::env::temp_dir().join(format!("drive-sim-live-{}-{name}.toml", std::process::id()));
    let text = format!(
        "duration_s = {}\nfidelity = \"averaged\"\nruns = 3\n[speed]\ninitial_rpm = 350\n\
         [[push]]\nstart_s = 0.01\nduration_s = 0.03\npeak_n = 80\nrise_s = 0.01\n",
        samples as f64 / 1000.0
    );
    std::fs::write(&path, text).unwrap();
    path
}

fn spawn(args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_drive-sim"))
        .args(args)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Waits for the child to exit, killing it if the watchdog expires.
fn wait_with_watchdog(child: &mut Child) -> std::process::ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        if start.elapsed() > WATCHDOG {
            let _ = child.kill();
            panic!("drive-sim did not exit within {WATCHDOG:?}");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn samples_and_truth_arrive_in_order_with_matching_sequence_numbers() {
    let domain = format!("dslive{}", std::process::id());
    let drive = DriveId::new("sim0").unwrap();
    let node = ipc::node(&domain, "live-test").unwrap();
    let samples = ipc::pubsub::<MotorSample>(&node, &drive, Stream::Samples).unwrap();
    let truth = ipc::pubsub::<GroundTruth>(&node, &drive, Stream::Truth).unwrap();
    let sample_sub = samples.subscriber_builder().create().unwrap();
    let truth_sub = truth.subscriber_builder().create().unwrap();

    let n = 100; // fits the subscriber queue (256), so nothing can be overwritten
    let file = scenario_file("order", n);
    let mut child = spawn(&[
        "run",
        "--scenario",
        file.to_str().unwrap(),
        "--pace",
        "max",
        "--domain",
        &domain,
        "--drive",
        "sim0",
        "--wait-subscribers",
        "1",
        "--linger-ms",
        "2000",
        "--json",
    ]);
    let (mut got_s, mut got_t) = (Vec::new(), Vec::new());
    let start = Instant::now();
    while (got_s.len() < n || got_t.len() < n) && start.elapsed() < WATCHDOG {
        if let Ok(Some(status)) = child.try_wait() {
            assert!(status.success(), "drive-sim failed: {status}");
        }
        while let Some(s) = sample_sub.receive().unwrap() {
            got_s.push(*s);
        }
        while let Some(t) = truth_sub.receive().unwrap() {
            got_t.push(*t);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let status = wait_with_watchdog(&mut child);
    let mut out = String::new();
    std::io::Read::read_to_string(child.stdout.as_mut().unwrap(), &mut out).unwrap();
    assert!(status.success(), "exit {status}");
    let report: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(report["published"], n as u64);
    assert_eq!(got_s.len(), n, "samples received");
    assert_eq!(got_t.len(), n, "truths received");
    for (k, (s, t)) in got_s.iter().zip(&got_t).enumerate() {
        assert_eq!(s.seq, k as u64);
        assert_eq!(t.seq, s.seq);
        assert_eq!(t.timestamp_ns, s.timestamp_ns);
        assert_eq!(s.channel_count, 1);
        let d = s.drive();
        assert_eq!(d.flags, motor_flags::SIMULATED);
        assert!(d.dc_voltage_v.is_finite() && d.dc_current_a.is_finite());
        assert!((d.speed_rpm - 350.0).abs() < 50.0, "sample {k}: {d:?}");
        if k > 0 {
            assert!(s.timestamp_ns >= got_s[k - 1].timestamp_ns);
        }
    }
    // The push (80 N from 10 ms on, 10 ms ramps) is in the truth.
    let peak = got_t
        .iter()
        .map(|t| t.external_force_n)
        .fold(0.0f32, f32::max);
    assert!((peak - 80.0).abs() < 1e-3, "peak {peak}");
    assert_eq!(got_t[0].external_force_n, 0.0);
    let _ = std::fs::remove_file(file);
}

#[test]
fn sigterm_stops_a_repeating_publisher_cleanly() {
    let domain = format!("dsterm{}", std::process::id());
    let drive = DriveId::new("sim1").unwrap();
    let node = ipc::node(&domain, "live-term-test").unwrap();
    let samples = ipc::pubsub::<MotorSample>(&node, &drive, Stream::Samples).unwrap();
    let sample_sub = samples.subscriber_builder().create().unwrap();
    let file = scenario_file("term", 50);
    let mut child = spawn(&[
        "run",
        "--scenario",
        file.to_str().unwrap(),
        "--repeat",
        "--domain",
        &domain,
        "--drive",
        "sim1",
        "--json",
    ]);
    // Wait until it publishes (real time, repeating forever), then ask it to stop.
    let start = Instant::now();
    let mut received = 0;
    while received < 20 && start.elapsed() < WATCHDOG {
        if let Some(status) = child.try_wait().unwrap() {
            let mut err = String::new();
            std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
            panic!("drive-sim exited early ({status}): {err}");
        }
        while sample_sub.receive().unwrap().is_some() {
            received += 1;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    assert!(
        received >= 20,
        "only {received} samples before the watchdog"
    );
    // SAFETY: signalling our own child process by its pid.
    assert_eq!(
        unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) },
        0
    );
    let status = wait_with_watchdog(&mut child);
    let mut out = String::new();
    std::io::Read::read_to_string(child.stdout.as_mut().unwrap(), &mut out).unwrap();
    assert!(status.success(), "exit {status}");
    let report: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(report["stopped_by_signal"], true);
    assert!(report["published"].as_u64().unwrap() >= 20);
    let _ = std::fs::remove_file(file);
}
