//! `pushsense-ros2` against real ROS 2 and DDS peers: rclpy with Fast DDS and a bare Cyclone
//! DDS reader (tests/ros2/peer.py, wheels pinned in tests/ros2/requirements.txt, installed by
//! scripts/ros2-peers.sh). Every DDS participant runs inside a network namespace this test
//! creates with only loopback up (root needed): nothing is sent to any other address.
//!
//! - live drive-sim → runtime → pushsense-ros2 at 100 Hz: both peers receive exactly the
//!   estimates the documented rule selects from the iceoryx2 stream, in order, none dropped,
//!   framed `base_link`, stamped with the samples' times; `/diagnostics` parses in rclpy —
//!   with the node woken by each estimate, and forwarding in batches (`--batch-ms`);
//! - rclpy publishes `/cmd_vel`: pushsense-ros2 hands it to iceoryx2 and drive-sim's robot
//!   moves;
//! - rclpy publishes a robot's `/imu` and a force sensor's `/force_sensor`: pushsense-ros2
//!   hands each reading to iceoryx2, for the bridge to put into the robot's samples and
//!   their truth.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use pushsense_eval::vector::percentile;
use pushsense_ros2::convert::{Decimator, publishable};
use pushsense_shared::ipc::{self, StreamSubscriber};
use pushsense_shared::{
    DriveId, ForceEstimate, ForceReading, GroundTruth, ImuReading, MotorSample, Stream,
    VelocityCommand,
};
use pushsense_tests::{NetNs, private_domain, spawn, watchdog};
use pushsense_tools::proc::Proc;
use serde_json::Value;

const LIMIT: Duration = Duration::from_secs(240);
/// The DDS domain of every participant here (honoured through `ROS_DOMAIN_ID`).
const ROS_DOMAIN_ID: &str = "7";

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The peers' python (scripts/ros2-peers.sh installs the venv on first use).
fn peer_python() -> PathBuf {
    let out = Command::new(workspace().join("scripts/ros2-peers.sh"))
        .stderr(Stdio::inherit())
        .output()
        .expect("running scripts/ros2-peers.sh");
    assert!(
        out.status.success(),
        "scripts/ros2-peers.sh failed: the ROS 2 peers are not installed"
    );
    PathBuf::from(String::from_utf8(out.stdout).unwrap().trim())
}

/// A running peer.py mode and the JSON lines it printed.
struct Peer {
    proc: Proc,
    lines: Arc<Mutex<Vec<Value>>>,
}

impl Peer {
    fn start(ns: &NetNs, python: &Path, mode: &str, args: &[&str]) -> Self {
        let script = workspace().join("tests/ros2/peer.py");
        let mut all = vec![script.to_str().unwrap(), mode];
        all.extend_from_slice(args);
        let mut c = ns.command(python, &all);
        c.stdout(Stdio::piped()).stderr(Stdio::null());
        let mut proc = Proc::spawn_command(mode, c).unwrap();
        let stdout = proc.child.stdout.take().unwrap();
        let lines = Arc::new(Mutex::new(Vec::new()));
        let sink = Arc::clone(&lines);
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                let v: Value = serde_json::from_str(&line)
                    .unwrap_or_else(|e| panic!("peer printed {line:?}: {e}"));
                sink.lock().unwrap().push(v);
            }
        });
        Self { proc, lines }
    }

    /// Waits until the peer has discovered its counterpart.
    fn ready(&mut self, timeout: Duration) {
        let start = Instant::now();
        while !self
            .lines
            .lock()
            .unwrap()
            .iter()
            .any(|v| v["ready"] == true)
        {
            assert!(
                self.proc.try_exit().is_none(),
                "{} exited before discovery",
                self.proc.name
            );
            assert!(
                start.elapsed() < timeout,
                "{}: no match in {timeout:?}",
                self.proc.name
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// The messages printed so far (every line but "ready").
    fn messages(&self) -> Vec<Value> {
        self.lines
            .lock()
            .unwrap()
            .iter()
            .filter(|v| v.get("ready").is_none())
            .cloned()
            .collect()
    }

    /// Waits for the peer to exit 0 and returns its messages.
    fn finish(mut self, timeout: Duration) -> Vec<Value> {
        assert_eq!(
            self.proc.wait_exit(timeout).unwrap(),
            0,
            "{} exit",
            self.proc.name
        );
        std::thread::sleep(Duration::from_millis(100)); // the reader thread drains the pipe
        self.messages()
    }
}

/// drive-sim playing the robot scenario `robot-push45` into `domain` once a subscriber is up.
fn robot_sim(domain: &str, extra: &[&str]) -> Proc {
    let scenario = workspace().join("drive-sim/scenarios/robot-push45.toml");
    let mut args = vec![
        "run",
        "--scenario",
        scenario.to_str().unwrap(),
        "--domain",
        domain,
        "--drive",
        "robot0",
        "--wait-subscribers",
        "1",
    ];
    args.extend_from_slice(extra);
    spawn("drive-sim", "drive-sim", &args)
}

fn log_path(domain: &str, what: &str) -> PathBuf {
    std::env::temp_dir().join(format!("{domain}-{what}.log"))
}

fn stamp_ns(m: &Value) -> i128 {
    i128::from(m["sec"].as_i64().unwrap()) * 1_000_000_000
        + i128::from(m["nanosec"].as_i64().unwrap())
}

/// Checks a peer's wrenches against the estimates the rule selects; returns the latency of
/// each, iceoryx2 estimate → peer callback, µs.
fn check_wrenches(peer: &str, got: &[Value], expected: &[ForceEstimate]) -> Vec<f64> {
    assert_eq!(
        got.len(),
        expected.len(),
        "{peer}: every selected estimate, none dropped"
    );
    let mut latency_us = Vec::new();
    // The f32 estimate travels as a float64 and through JSON (whose parser may be off by one
    // f64 ulp): back to f32, it must be the very same value.
    let f32_of = |v: &Value| v.as_f64().unwrap() as f32;
    for (i, (m, e)) in got.iter().zip(expected).enumerate() {
        assert_eq!(m["frame_id"], "base_link", "{peer} #{i}");
        assert_eq!(f32_of(&m["fx"]), e.force_x_n, "{peer} #{i} fx");
        assert_eq!(f32_of(&m["fy"]), e.force_y_n, "{peer} #{i} fy");
        assert_eq!(m["fz"].as_f64().unwrap(), 0.0);
        // Stamps advance exactly as the answered samples' monotonic timestamps.
        let since_first = stamp_ns(m) - stamp_ns(&got[0]);
        let expected_since =
            i128::from(e.sample_timestamp_ns) - i128::from(expected[0].sample_timestamp_ns);
        assert_eq!(since_first, expected_since, "{peer} #{i} stamp");
        let recv_ns = m["recv_ns"].as_u64().unwrap();
        latency_us.push(recv_ns.saturating_sub(e.estimate_timestamp_ns) as f64 * 1e-3);
    }
    latency_us.sort_by(f64::total_cmp);
    latency_us
}

#[test]
fn rclpy_and_cyclone_dds_receive_the_live_estimates_and_diagnostics() {
    live_estimates_reach_the_peers("ros2w", &[]);
}

/// The same with `--batch-ms 20`: the node forwards on a clock some 20 estimates at a time,
/// of which the 100 Hz rule selects two — every selected one still arrives, in order.
#[test]
fn forwarded_in_batches_every_selected_estimate_still_arrives_in_order() {
    live_estimates_reach_the_peers("ros2b", &["--batch-ms", "20"]);
}

/// drive-sim → runtime → `pushsense-ros2 --rate 100` (with `node_extra`) → rclpy, Cyclone DDS
/// and an rclpy diagnostics reader, checked against the iceoryx2 stream (`tag`: the test's
/// domain and watchdog).
fn live_estimates_reach_the_peers(tag: &str, node_extra: &[&str]) {
    let _watchdog = watchdog(tag, LIMIT);
    let python = peer_python();
    let ns = NetNs::new(ROS_DOMAIN_ID);
    let domain = private_domain(tag);
    let robot = DriveId::new("robot0").unwrap();
    let node = ipc::node(&domain, "ros2-test").unwrap();
    let force = StreamSubscriber::<ForceEstimate>::create(&node, &robot, Stream::Force).unwrap();
    let _truth = StreamSubscriber::<GroundTruth>::create(&node, &robot, Stream::Truth).unwrap();
    let _runtime = spawn(
        "pushsense-runtime",
        "pushsense-runtime",
        &[
            "run",
            "--domain",
            &domain,
            "--drive",
            "robot0",
            "--robot-mass-kg",
            "80",
            "--stats-s",
            "0",
        ],
    );
    let ros2_log = log_path(&domain, "pushsense-ros2");
    let mut bridge = ns.spawn(
        "pushsense-ros2",
        "pushsense-ros2",
        &[
            &[
                "run", "--domain", &domain, "--drive", "robot0", "--rate", "100",
            ][..],
            node_extra,
        ]
        .concat(),
        &ros2_log,
    );
    let wait = ["--idle", "3", "--count", "1000000", "--timeout", "120"];
    let mut rclpy = Peer::start(
        &ns,
        &python,
        "rclpy-wrench",
        &[&["--topic", "/pushsense/wrench"][..], &wait].concat(),
    );
    let mut cyclone = Peer::start(
        &ns,
        &python,
        "cyclone-wrench",
        &[&["--topic", "/pushsense/wrench"][..], &wait].concat(),
    );
    let mut diagnostics = Peer::start(
        &ns,
        &python,
        "rclpy-diagnostics",
        &[
            "--topic",
            "/diagnostics",
            "--count",
            "1000",
            "--timeout",
            "120",
        ],
    );
    for p in [&mut rclpy, &mut cyclone, &mut diagnostics] {
        p.ready(Duration::from_secs(60));
    }
    assert!(
        bridge.try_exit().is_none(),
        "{}",
        Proc::log_tail(&ros2_log, 20)
    );
    let mut sim = robot_sim(&domain, &[]);
    let mut estimates = Vec::new();
    // Collects estimates for `duration` (the runtime keeps answering, stale, after the drive).
    let collect = |estimates: &mut Vec<ForceEstimate>, duration: Duration| {
        let start = Instant::now();
        loop {
            while let Some(e) = force.receive().unwrap() {
                estimates.push(e);
            }
            if start.elapsed() >= duration {
                return;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    };
    let start = Instant::now();
    while sim.try_exit().is_none() {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "drive-sim did not finish"
        );
        collect(&mut estimates, Duration::from_millis(1));
    }
    let sim_end_ns = pushsense_shared::clock::monotonic_ns();
    collect(&mut estimates, Duration::from_millis(500));
    // The documented rule: trusted estimates with a number, one per 10 ms slot of the
    // samples' time.
    let mut decimator = Decimator::new(Some(100));
    let expected: Vec<ForceEstimate> = estimates
        .iter()
        .filter(|e| publishable(e) && decimator.keep(e.sample_timestamp_ns))
        .copied()
        .collect();
    assert!(
        expected.len() > 200,
        "{} estimates selected of {}",
        expected.len(),
        estimates.len()
    );
    let rclpy_latency = check_wrenches("rclpy", &rclpy.finish(Duration::from_secs(30)), &expected);
    let cyclone_latency = check_wrenches(
        "cyclone",
        &cyclone.finish(Duration::from_secs(30)),
        &expected,
    );
    for (peer, l) in [
        ("rclpy (Fast DDS)", &rclpy_latency),
        ("Cyclone DDS", &cyclone_latency),
    ] {
        eprintln!(
            "iceoryx2 estimate -> {peer} at 100 Hz: p50 {:.0} us, p99 {:.0} us, max {:.0} us ({} messages)",
            percentile(l, 50.0).unwrap(),
            percentile(l, 99.0).unwrap(),
            percentile(l, 100.0).unwrap(),
            l.len()
        );
    }
    // Diagnostics: parsed by rclpy, counting what the stream carried; after the drive stops,
    // the runtime's estimates are stale and the status says so.
    let start = Instant::now();
    while !diagnostics
        .messages()
        .iter()
        .any(|m| m["recv_ns"].as_u64().unwrap() > sim_end_ns + 2_500_000_000)
    {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "no diagnostics after the run"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let arrays = diagnostics.messages();
    let model_id = format!("{:08x}", expected[0].model_id);
    for a in &arrays {
        let s = &a["status"][0];
        assert_eq!(s["name"], "pushsense: force estimator (robot0)");
        assert_eq!(s["hardware_id"], "robot0");
        assert!((0..=2).contains(&s["level"].as_u64().unwrap()), "{s}");
    }
    let during = arrays
        .iter()
        .map(|a| &a["status"][0])
        .filter(|s| s["values"]["published_last_window"] != "0")
        .collect::<Vec<_>>();
    assert!(
        during.len() >= 2,
        "windows with published estimates: {arrays:?}"
    );
    for s in &during {
        assert_eq!(s["values"]["model_id"], model_id.as_str());
        assert_eq!(s["values"]["estimator"], "lstm");
        assert_eq!(s["values"]["lost_last_window"], "0");
        assert_ne!(s["values"]["runtime_latency_p99_us"], "n/a");
    }
    let last = &arrays.last().unwrap()["status"][0];
    assert_eq!(last["level"], 2, "{last}");
    assert_eq!(
        last["values"]["published_total"],
        expected.len().to_string().as_str(),
        "{last}"
    );
    assert!(
        bridge.try_exit().is_none(),
        "{}",
        Proc::log_tail(&ros2_log, 20)
    );
    bridge.signal(libc::SIGTERM);
    assert_eq!(
        bridge.wait_exit(Duration::from_secs(10)).unwrap(),
        0,
        "SIGTERM: clean exit"
    );
}

#[test]
fn a_cmd_vel_from_rclpy_moves_the_simulated_robot() {
    let _watchdog = watchdog("ros2_cmd_vel", LIMIT);
    let python = peer_python();
    let ns = NetNs::new(ROS_DOMAIN_ID);
    let domain = private_domain("ros2c");
    let robot = DriveId::new("robot0").unwrap();
    let node = ipc::node(&domain, "ros2-test").unwrap();
    let commands =
        StreamSubscriber::<VelocityCommand>::create(&node, &robot, Stream::CmdVel).unwrap();
    let truth = StreamSubscriber::<GroundTruth>::create(&node, &robot, Stream::Truth).unwrap();
    let _samples = StreamSubscriber::<MotorSample>::create(&node, &robot, Stream::Samples).unwrap();
    let ros2_log = log_path(&domain, "pushsense-ros2");
    let mut bridge = ns.spawn(
        "pushsense-ros2",
        "pushsense-ros2",
        &[
            "run",
            "--domain",
            &domain,
            "--drive",
            "robot0",
            "--cmd-vel-in",
        ],
        &ros2_log,
    );
    // 0.5 m/s forward and 0.2 rad/s, at 50 Hz for 6 s.
    let mut peer = Peer::start(
        &ns,
        &python,
        "rclpy-cmd-vel",
        &[
            "--topic",
            "/cmd_vel",
            "--count",
            "300",
            "--vx",
            "0.5",
            "--wz",
            "0.2",
            "--timeout",
            "120",
        ],
    );
    peer.ready(Duration::from_secs(60));
    let mut sim = robot_sim(&domain, &["--cmd-vel"]);
    let (mut received, mut last_truth) = (Vec::new(), None);
    let start = Instant::now();
    while sim.try_exit().is_none() {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "drive-sim did not finish"
        );
        while let Some(c) = commands.receive().unwrap() {
            received.push(c);
        }
        while let Some(t) = truth.receive().unwrap() {
            last_truth = Some(t.platform);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(
        received.len() > 50,
        "{} commands reached iceoryx2",
        received.len()
    );
    assert!(
        received
            .iter()
            .all(|c| (c.vel_x_m_s, c.vel_y_m_s, c.yaw_rate_rad_s) == (0.5, 0.0, 0.2)),
        "the commands as sent"
    );
    assert!(
        received.windows(2).all(|w| w[1].seq == w[0].seq + 1),
        "numbered in order"
    );
    // The scenario starts at 1 m/s straight ahead; at its end the robot follows the command.
    let end = last_truth.expect("truth of the run");
    assert!(
        (end.vel_x_m_s - 0.5).abs() < 0.05 && end.vel_y_m_s.abs() < 0.05,
        "the robot drives at the commanded 0.5 m/s: {end:?}"
    );
    assert!(
        (end.yaw_rate_rad_s - 0.2).abs() < 0.03,
        "and turns at 0.2 rad/s: {end:?}"
    );
    assert!(
        bridge.try_exit().is_none(),
        "{}",
        Proc::log_tail(&ros2_log, 20)
    );
}

/// What a peer publishing `count` messages of one sensor at 100 Hz hands to iceoryx2 on
/// `readings` (those that came within 10 s of its end).
fn forwarded<T: pushsense_shared::ipc::StreamMessage>(
    ns: &NetNs,
    python: &Path,
    readings: &StreamSubscriber<T>,
    mode: &str,
    args: &[&str],
) -> (usize, Vec<T>) {
    let mut peer = Peer::start(ns, python, mode, args);
    peer.ready(Duration::from_secs(60));
    let sent = peer.finish(Duration::from_secs(60)).len();
    let mut got = Vec::new();
    let start = Instant::now();
    while got.len() < sent && start.elapsed() < Duration::from_secs(10) {
        while let Some(r) = readings.receive().unwrap() {
            got.push(r);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    (sent, got)
}

#[test]
fn imu_and_force_sensor_readings_from_rclpy_reach_iceoryx2_as_the_robots() {
    let _watchdog = watchdog("ros2_sensors", LIMIT);
    let python = peer_python();
    let ns = NetNs::new(ROS_DOMAIN_ID);
    let domain = private_domain("ros2i");
    let robot = DriveId::new("robot0").unwrap();
    let node = ipc::node(&domain, "ros2-test").unwrap();
    let imu = StreamSubscriber::<ImuReading>::create(&node, &robot, Stream::Imu).unwrap();
    let force =
        StreamSubscriber::<ForceReading>::create(&node, &robot, Stream::ForceSensor).unwrap();
    let ros2_log = log_path(&domain, "pushsense-ros2");
    #[rustfmt::skip]
    let mut ros2 = ns.spawn("pushsense-ros2", "pushsense-ros2", &[
        "run", "--domain", &domain, "--drive", "robot0", "--imu-in", "--force-sensor-in",
    ], &ros2_log);
    // 0.75 m/s² forward, 0.5 m/s² right, 0.25 rad/s, at 100 Hz for 2 s.
    #[rustfmt::skip]
    let (sent, got) = forwarded(&ns, &python, &imu, "rclpy-imu", &[
        "--topic", "/imu", "--count", "200", "--vx", "0.75", "--vy", "-0.5", "--wz", "0.25",
        "--timeout", "120",
    ]);
    assert!(
        got.len() > 100,
        "{} of {sent} IMU readings reached iceoryx2",
        got.len()
    );
    for r in &got {
        assert_eq!(
            (r.imu.accel_x_m_s2, r.imu.accel_y_m_s2, r.imu.yaw_rate_rad_s),
            (0.75, -0.5, 0.25),
            "the planar reading as sent (gravity and roll rate left out)"
        );
    }
    assert!(
        got.windows(2)
            .all(|w| w[1].seq == w[0].seq + 1 && w[1].timestamp_ns > w[0].timestamp_ns),
        "numbered and stamped in order"
    );
    // A push of (-60, 80) N and 1.5 N·m.
    #[rustfmt::skip]
    let (sent, got) = forwarded(&ns, &python, &force, "rclpy-force-sensor", &[
        "--topic", "/force_sensor", "--count", "200", "--vx", "-60", "--vy", "80", "--wz", "1.5",
        "--timeout", "120",
    ]);
    assert!(
        got.len() > 100,
        "{} of {sent} force readings reached iceoryx2",
        got.len()
    );
    for r in &got {
        assert_eq!(
            (r.force_x_n, r.force_y_n, r.torque_z_nm),
            (-60.0, 80.0, 1.5),
            "the planar push as sent (force z and torque x left out)"
        );
    }
    assert!(got.windows(2).all(|w| w[1].seq == w[0].seq + 1), "in order");
    assert!(
        ros2.try_exit().is_none(),
        "{}",
        Proc::log_tail(&ros2_log, 20)
    );
    assert!(
        !std::fs::read_to_string(&ros2_log)
            .unwrap()
            .contains("another frame"),
        "base_link is the robot's frame"
    );
}
