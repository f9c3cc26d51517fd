//! `drive-sim run` publishes samples and ground truth that a subscriber in the same private
//! domain receives, and stops cleanly on SIGTERM; an interrupted `drive-sim generate` or
//! `pushsense closed-loop --out` leaves nothing behind. A watchdog bounds every test; nothing asserts on timing.

use std::time::Duration;

use pushsense_shared::ipc::{self, StreamPublisher, StreamSubscriber};
use pushsense_shared::{
    DriveId, GroundTruth, MotorRole, MotorSample, Stream, VelocityCommand, motor_flags,
};
use pushsense_tests::{json_report, private_domain, watchdog};
use pushsense_tools::proc::{Proc, binary};

const LIMIT: Duration = Duration::from_secs(60);
const WAIT: Duration = Duration::from_secs(30);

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

fn spawn(args: &[&str]) -> Proc {
    pushsense_tests::spawn("drive-sim", "drive-sim", args)
}

fn report(p: Proc) -> serde_json::Value {
    json_report(p, WAIT)
}

#[test]
fn samples_and_truth_arrive_in_order_with_matching_sequence_numbers() {
    let _watchdog = watchdog("drive_sim_order", LIMIT);
    let domain = private_domain("dslive");
    let drive = DriveId::new("sim0").unwrap();
    let node = ipc::node(&domain, "live-test").unwrap();
    let sample_sub =
        StreamSubscriber::<MotorSample>::create(&node, &drive, Stream::Samples).unwrap();
    let truth_sub = StreamSubscriber::<GroundTruth>::create(&node, &drive, Stream::Truth).unwrap();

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
    while got_s.len() < n || got_t.len() < n {
        if let Some(code) = child.try_exit() {
            assert_eq!(code, 0, "drive-sim failed");
        }
        while let Some(s) = sample_sub.receive().unwrap() {
            got_s.push(s);
        }
        while let Some(t) = truth_sub.receive().unwrap() {
            got_t.push(t);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let report = report(child);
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
            assert!(
                s.timestamp_ns > got_s[k - 1].timestamp_ns,
                "strictly rising"
            );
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
fn a_live_robot_publishes_four_channels_and_follows_cmd_vel() {
    let _watchdog = watchdog("drive_sim_robot_cmd_vel", LIMIT);
    let domain = private_domain("dsrobot");
    let robot = DriveId::new("robot0").unwrap();
    let node = ipc::node(&domain, "live-robot-test").unwrap();
    let sample_sub =
        StreamSubscriber::<MotorSample>::create(&node, &robot, Stream::Samples).unwrap();
    let truth_sub = StreamSubscriber::<GroundTruth>::create(&node, &robot, Stream::Truth).unwrap();
    let cmd_pub =
        StreamPublisher::<VelocityCommand>::create(&node, &robot, Stream::CmdVel).unwrap();
    // Standing in the file; the live command asks for 0.5 m/s forward.
    let file =
        std::env::temp_dir().join(format!("drive-sim-live-{}-robot.toml", std::process::id()));
    std::fs::write(
        &file,
        "duration_s = 1.5\nfidelity = \"averaged\"\n[robot]\n",
    )
    .unwrap();
    let mut child = spawn(&[
        "run",
        "--scenario",
        file.to_str().unwrap(),
        "--cmd-vel",
        "--domain",
        &domain,
        "--drive",
        "robot0",
        "--wait-subscribers",
        "1",
        "--linger-ms",
        "500",
        "--json",
    ]);
    let (mut samples, mut truths) = (Vec::new(), Vec::new());
    let mut seq = 0;
    while truths.len() < 1500 {
        if let Some(code) = child.try_exit() {
            assert_eq!(code, 0, "drive-sim failed");
            break;
        }
        cmd_pub
            .send(VelocityCommand {
                seq,
                timestamp_ns: pushsense_shared::clock::monotonic_ns(),
                vel_x_m_s: 0.5,
                ..VelocityCommand::default()
            })
            .unwrap();
        seq += 1;
        while let Some(s) = sample_sub.receive().unwrap() {
            samples.push(s);
        }
        while let Some(t) = truth_sub.receive().unwrap() {
            truths.push(t);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let report = report(child);
    assert!(report["commands"].as_u64().unwrap() > 0, "{report}");
    assert!(samples.len() > 1000, "{} samples", samples.len());
    for s in &samples {
        assert_eq!(s.channel_count, 4);
        for module in 0..2 {
            let d = s
                .robot_channel(module, MotorRole::Drive)
                .expect("drive channel");
            let st = s
                .robot_channel(module, MotorRole::Steer)
                .expect("steer channel");
            assert!(d.angle_rad.is_nan() && st.angle_rad.is_finite());
        }
    }
    let tail = &truths[truths.len() - 200..];
    let v = tail.iter().map(|t| t.platform.vel_x_m_s).sum::<f32>() / tail.len() as f32;
    assert!((v - 0.5).abs() < 0.05, "platform at {v} m/s, commanded 0.5");
    // The robot's IMU comes along: its yaw rate near the platform's (the gyro's noise is
    // 0.005 rad/s per sample), its acceleration near 0 at the steady 0.5 m/s.
    let tail = &samples[samples.len() - 200..];
    for s in tail {
        assert!(s.imu.is_reading(), "{:?}", s.imu);
    }
    let mean = |f: fn(&MotorSample) -> f32| tail.iter().map(f).sum::<f32>() / tail.len() as f32;
    assert!(mean(|s| s.imu.yaw_rate_rad_s).abs() < 0.01);
    assert!(
        mean(|s| s.imu.accel_x_m_s2).abs() < 0.3,
        "steady: no acceleration"
    );
    let _ = std::fs::remove_file(file);
}

#[test]
fn sigterm_stops_a_repeating_publisher_cleanly() {
    let _watchdog = watchdog("drive_sim_sigterm", LIMIT);
    let domain = private_domain("dsterm");
    let drive = DriveId::new("sim1").unwrap();
    let node = ipc::node(&domain, "live-term-test").unwrap();
    let sample_sub =
        StreamSubscriber::<MotorSample>::create(&node, &drive, Stream::Samples).unwrap();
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
    let mut received = 0;
    while received < 20 {
        assert_eq!(child.try_exit(), None, "drive-sim exited early");
        while sample_sub.receive().unwrap().is_some() {
            received += 1;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    child.signal(libc::SIGTERM);
    let report = report(child);
    assert_eq!(report["stopped_by_signal"], true);
    assert!(report["published"].as_u64().unwrap() >= 20);
    let _ = std::fs::remove_file(file);
}

#[test]
fn an_interrupted_generation_leaves_nothing() {
    interrupted_generation_leaves_nothing(
        "drive-sim",
        "drive-sim",
        &["generate", "--case", "5", "--jobs", "1"],
    );
}

/// `pushsense closed-loop --out` stops on SIGINT as `drive-sim generate` does.
#[test]
fn an_interrupted_closed_loop_dataset_leaves_nothing() {
    let scenario = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../trainer/scenarios/robot-yielding.toml"
    );
    #[rustfmt::skip]
    interrupted_generation_leaves_nothing("pushsense-tools", "pushsense", &[
        "closed-loop", "--scenario", scenario, "--estimator", "truth", "--jobs", "1",
    ]);
}

/// Runs `bin` of `package` with `args` and `--out`, interrupts it with SIGINT once its
/// temporary directory exists: it fails, says it was cancelled, and leaves neither the
/// dataset nor the temporary directory.
fn interrupted_generation_leaves_nothing(package: &str, bin: &str, args: &[&str]) {
    let _watchdog = watchdog("generate_interrupted", LIMIT);
    let dir = std::env::temp_dir().join(format!("{bin}-interrupt-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("dataset");
    let path = binary(package, bin).unwrap();
    let log = dir.join("generate.log");
    let args: Vec<&str> = args
        .iter()
        .copied()
        .chain(["--out", out.to_str().unwrap()])
        .collect();
    let mut child = Proc::spawn_logged(bin, &path, &args, &log).unwrap();
    // Wait until the temporary directory exists, then interrupt.
    let tmp_exists = || {
        std::fs::read_dir(&dir)
            .unwrap()
            .any(|e| e.unwrap().file_name().to_string_lossy().contains(".tmp-"))
    };
    while !tmp_exists() {
        assert_eq!(
            child.try_exit(),
            None,
            "generate ended before being interrupted"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    child.signal(libc::SIGINT);
    assert_ne!(child.wait_exit(WAIT).unwrap(), 0);
    let err = std::fs::read_to_string(&log).unwrap();
    assert!(err.contains("cancelled"), "{err}");
    assert!(!out.exists(), "a dataset was left behind");
    assert!(!tmp_exists(), "the temporary directory was left behind");
    std::fs::remove_dir_all(&dir).unwrap();
}
