//! `pushsense-controller run` over real iceoryx2, fed by this test as the estimator: no
//! motion without a push; a trusted 150 N push makes it command a motion along the push; when
//! the estimates stop (a dead estimator) the command falls to zero at no more than the
//! deceleration limit; SIGTERM ends it with a last zero command. The live robot chain: the
//! robot demo, and the runtime SIGKILLed while the robot cruises (the command brakes to zero
//! in time). A watchdog bounds each.

use std::time::{Duration, Instant};

use pushsense_shared::clock::monotonic_ns;
use pushsense_shared::ipc::{self, StreamPublisher, StreamSubscriber};
use pushsense_shared::{DriveId, ForceEstimate, GroundTruth, Stream, VelocityCommand, hypot};
use pushsense_tests::{private_domain, spawn, watchdog};
use pushsense_tools::proc::{Proc, binary};

const LIMIT: Duration = Duration::from_secs(60);

fn push(seq: u64, fx: f32, fy: f32) -> ForceEstimate {
    ForceEstimate {
        sample_seq: seq,
        sample_timestamp_ns: monotonic_ns(),
        estimate_timestamp_ns: monotonic_ns(),
        force_n: hypot(fx, fy),
        force_x_n: fx,
        force_y_n: fy,
        direction_rad: fy.atan2(fx),
        torque_z_nm: f32::NAN,
        ..ForceEstimate::default()
    }
}

fn speed(c: &VelocityCommand) -> f32 {
    hypot(c.vel_x_m_s, c.vel_y_m_s)
}

#[test]
fn the_controller_follows_a_push_and_stops_safely_when_the_estimates_stop() {
    follows_a_push_and_stops_safely(None);
}

/// The same at half the estimates' rate (the low-CPU setting, controller/README.md): the
/// newest of every two estimates, the same limits.
#[test]
fn at_500_hz_the_controller_follows_a_push_and_stops_safely_too() {
    follows_a_push_and_stops_safely(Some("500"));
}

/// Feeds the controller (at its default rate, or `--rate-hz rate_hz`) released estimates, a
/// push, then none; checks its commands and its SIGTERM.
fn follows_a_push_and_stops_safely(rate_hz: Option<&str>) {
    let _watchdog = watchdog("controller_live", LIMIT);
    let domain = private_domain(&format!("ctl{}", rate_hz.unwrap_or("")));
    let robot = DriveId::new("robot0").unwrap();
    let node = ipc::node(&domain, "controller-test").unwrap();
    let force = StreamPublisher::<ForceEstimate>::create(&node, &robot, Stream::Force).unwrap();
    let cmd_vel =
        StreamSubscriber::<VelocityCommand>::create(&node, &robot, Stream::CmdVel).unwrap();
    let mut args = vec!["run", "--domain", &domain, "--drive", "robot0"];
    args.extend(rate_hz.map(|hz| ["--rate-hz", hz]).into_iter().flatten());
    let mut child = spawn("pushsense-controller", "pushsense-controller", &args);
    let mut commands = Vec::new();
    let mut seq = 0u64;
    // Sends `f` every millisecond for `seconds` (None: sends nothing), collecting commands.
    let mut phase = |f: Option<(f32, f32)>, seconds: f64, commands: &mut Vec<VelocityCommand>| {
        let start = Instant::now();
        while start.elapsed().as_secs_f64() < seconds {
            if let Some((fx, fy)) = f {
                force.send(push(seq, fx, fy)).unwrap();
                seq += 1;
            }
            while let Some(c) = cmd_vel.receive().unwrap() {
                commands.push(c);
            }
            assert!(child.try_exit().is_none(), "the controller exited");
            std::thread::sleep(Duration::from_millis(1));
        }
    };
    // Until the controller is up and has seen released estimates: nobody pushes.
    phase(Some((0.0, 0.0)), 1.0, &mut commands);
    assert!(commands.len() > 100, "{} commands in 1 s", commands.len());
    assert!(
        commands.iter().all(|c| speed(c) == 0.0),
        "no motion without a push"
    );
    // A 150 N push to the left: a motion to the left.
    let before = commands.len();
    phase(Some((0.0, 150.0)), 2.0, &mut commands);
    let last = *commands.last().unwrap();
    assert!(
        last.vel_y_m_s > 0.8 && last.vel_x_m_s.abs() < 1e-3,
        "{last:?}"
    );
    assert!(commands[before..].iter().all(|c| speed(c) <= 2.9 + 1e-4));
    // The estimator dies: the command falls to zero, never braking harder than 1 m/s².
    let died_ns = monotonic_ns();
    let before = commands.len();
    phase(None, 2.5, &mut commands);
    let after = &commands[before..];
    let stopped = after
        .iter()
        .find(|c| speed(c) == 0.0)
        .expect("the command reaches zero");
    let stop_s = (stopped.timestamp_ns - died_ns) as f64 * 1e-9;
    let v0 = after.iter().map(speed).fold(0.0, f32::max);
    eprintln!("from {v0:.3} m/s to rest {stop_s:.3} s after the last estimate");
    // 50 ms until the stream is stale, then about v / 1 m/s²; the bound leaves room for a
    // loaded machine's scheduling (the exact 1.6 s bound is controller/tests/state_machine.rs's).
    assert!(stop_s < v0 as f64 + 0.5, "{stop_s} s");
    // Until the stream is stale (50 ms) the last push still holds; from then on it only
    // slows down.
    let (peak, top) = after
        .iter()
        .enumerate()
        .max_by(|a, b| speed(a.1).total_cmp(&speed(b.1)))
        .unwrap();
    assert!((top.timestamp_ns - died_ns) as f64 * 1e-9 < 0.15, "{top:?}");
    for w in after[peak..].windows(2) {
        assert!(speed(&w[1]) <= speed(&w[0]) + 1e-6, "it only slows down");
    }
    // The deceleration over spans of 50 commands (≥ 50 ms: the send times' jitter is small
    // against it).
    for (a, b) in after.iter().zip(after.iter().skip(50)) {
        let dt = (b.timestamp_ns - a.timestamp_ns) as f32 * 1e-9;
        let decel = (speed(a) - speed(b)) / dt;
        assert!(decel <= 1.0 + 0.05, "{decel} m/s² over {dt} s");
    }
    assert!(
        after
            .iter()
            .skip_while(|c| speed(c) > 0.0)
            .all(|c| speed(c) == 0.0)
    );
    // SIGTERM: exit 0 with a last zero command.
    child.signal(libc::SIGTERM);
    assert_eq!(child.wait_exit(Duration::from_secs(10)).unwrap(), 0);
    let mut tail = None;
    while let Some(c) = cmd_vel.receive().unwrap() {
        tail = Some(c);
    }
    assert_eq!(tail.map(|c| speed(&c)), Some(0.0));
}

/// The single-motor demo refuses the robot demo's flags, naming them, before starting anything.
#[test]
fn the_motor_demo_refuses_the_controller_rate_naming_it() {
    let _watchdog = watchdog("demo_flags", LIMIT);
    let log = std::env::temp_dir().join(format!("demo-flags-{}.log", std::process::id()));
    let bin = binary("pushsense-tools", "pushsense").unwrap();
    let mut demo = Proc::spawn_logged(
        "pushsense",
        &bin,
        &["demo", "--controller-rate-hz", "500"],
        &log,
    )
    .unwrap();
    assert_eq!(demo.wait_exit(Duration::from_secs(30)).unwrap(), 1);
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(
        text.contains("--controller-rate-hz are for `demo robot`"),
        "{text}"
    );
    let _ = std::fs::remove_file(&log);
}

/// `pushsense demo robot` (the README's robot command): drive-sim's robot with a scripted
/// person, the runtime's robot LSTM and the controller as three processes; the robot is
/// walked (and only when pushed), the live figures agree with the same run in one process,
/// and the trajectory plot is written whole.
#[test]
fn the_robot_demo_walks_the_robot_live_as_in_process_and_plots_it() {
    let _watchdog = watchdog("robot_demo", Duration::from_secs(240));
    let dir = std::env::temp_dir().join(format!("pushsense-robot-demo-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let plot = dir.join("demo.png");
    let plot_arg = plot.display().to_string();
    let demo = spawn(
        "pushsense-tools",
        "pushsense",
        &["demo", "robot", "--json", "--plot", &plot_arg],
    );
    let report = pushsense_tests::json_report(demo, Duration::from_secs(200));
    let (live, twin) = (&report["live"], &report["in_process"]);
    let f = |v: &serde_json::Value, key: &str| {
        v[key]
            .as_f64()
            .unwrap_or_else(|| panic!("{key} in {report}"))
    };
    assert_eq!(f(&report, "samples"), 16_000.0, "{report}");
    assert_eq!(f(&report, "samples_before_first_command"), 0.0, "{report}");
    assert!(f(&report, "samples_without_estimate") <= 160.0, "{report}");
    assert!(f(live, "engagements") >= 1.0, "{report}");
    assert_eq!(f(live, "engagements_without_push"), 0.0, "{report}");
    assert!(f(live, "drift_m") < 0.01, "{report}");
    assert!(live["safe_stops"].is_null(), "not observed live: {report}");
    assert!(twin["safe_stops"].is_u64(), "{report}");
    // Measured from /proc (a figure, not a bound: this machine is shared).
    for key in ["runtime_cpu_percent", "controller_cpu_percent"] {
        assert!(f(&report, key) > 0.0, "{key}: {report}");
    }
    // Walked at about the person's 1 m/s, live as in process.
    let (walked, walked_twin) = (f(live, "walking_speed_mps"), f(twin, "walking_speed_mps"));
    assert!(walked > 0.7 && walked < 1.3, "{report}");
    assert!((walked - walked_twin).abs() < 0.15, "{report}");
    assert!((f(live, "max_speed_mps") - f(twin, "max_speed_mps")).abs() < 0.2);
    let png = std::fs::read(&plot).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, ["demo.png"], "nothing but the plot");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The issue's safety case, live: drive-sim's robot pushed steadily (a scripted 155 N push
/// that does not yield, so the base is still pushed along after the stop: printed, not a
/// property of the controller), the runtime's platform observer and the controller; once the
/// robot cruises at about 1.5 m/s the runtime is SIGKILLed. The controller finds the stream
/// stale and brakes: the command reaches zero within v / max_accel + 0.1 s of the kill
/// (1.6 s from 1.5 m/s), never decelerating faster than the limit, and stays zero.
#[test]
fn the_estimator_killed_while_the_robot_cruises_stops_it_within_the_deceleration_limit() {
    let _watchdog = watchdog("estimator_killed", Duration::from_secs(120));
    let dir = std::env::temp_dir().join(format!("pushsense-kill-estimator-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scenario = dir.join("cruise.toml");
    std::fs::write(
        &scenario,
        r#"
duration_s = 14.0
sample_rate_hz = 1000
fidelity = "averaged"
seed = 41
runs = 1
[robot]
mass_kg = 80
[motion]
speed_m_s = 0.0
heading_deg = 0.0
yaw_rate_rad_s = 0.0
[[push]]
start_s = 0.5
duration_s = 13.0
peak_n = 155
rise_s = 0.3
angle_deg = 0
"#,
    )
    .unwrap();
    let domain = private_domain("kill-est");
    let robot = DriveId::new("robot0").unwrap();
    let node = ipc::node(&domain, "kill-test").unwrap();
    let cmd_vel =
        StreamSubscriber::<VelocityCommand>::create(&node, &robot, Stream::CmdVel).unwrap();
    // drive-sim starts once the truth has a subscriber too; the robot's true speed.
    let truth = StreamSubscriber::<GroundTruth>::create(&node, &robot, Stream::Truth).unwrap();
    let mut true_speed = 0.0f32;
    let mut receive = |commands: &mut Vec<VelocityCommand>| {
        while let Some(c) = cmd_vel.receive().unwrap() {
            commands.push(c);
        }
        while let Some(t) = truth.receive().unwrap() {
            true_speed = hypot(t.platform.vel_x_m_s, t.platform.vel_y_m_s);
        }
        true_speed
    };
    let d = domain.as_str();
    let runtime = spawn(
        "pushsense-runtime",
        "pushsense-runtime",
        &[
            "run",
            "--domain",
            d,
            "--drive",
            "robot0",
            "--estimator",
            "platform",
            "--robot-mass-kg",
            "80",
            "--stats-s",
            "0",
        ],
    );
    let mut controller = spawn(
        "pushsense-controller",
        "pushsense-controller",
        &["run", "--domain", d, "--drive", "robot0"],
    );
    let scenario_arg = scenario.display().to_string();
    let _sim = spawn(
        "drive-sim",
        "drive-sim",
        &[
            "run",
            "--scenario",
            &scenario_arg,
            "--cmd-vel",
            "--domain",
            d,
            "--drive",
            "robot0",
            "--wait-subscribers",
            "1",
        ],
    );
    // Cruising: at least 1.4 m/s, the last 500 commands within 1 cm/s of each other.
    let mut commands: Vec<VelocityCommand> = Vec::new();
    let start = Instant::now();
    let cruising = loop {
        receive(&mut commands);
        let recent = &commands[commands.len().saturating_sub(500)..];
        let (lo, hi) = recent
            .iter()
            .map(speed)
            .fold((f32::INFINITY, 0.0f32), |(lo, hi), v| {
                (lo.min(v), hi.max(v))
            });
        if recent.len() == 500 && lo >= 1.4 && hi - lo < 0.01 {
            break hi;
        }
        assert!(controller.try_exit().is_none(), "the controller exited");
        assert!(
            start.elapsed() < Duration::from_secs(12),
            "never cruised: the last commands {:?}",
            recent.last().map(speed)
        );
        std::thread::sleep(Duration::from_millis(1));
    };
    let true_at_kill = receive(&mut commands);
    runtime.signal(libc::SIGKILL);
    let killed_ns = monotonic_ns();
    let before = commands.len();
    let end = Instant::now() + Duration::from_secs(3);
    let mut true_at_end = true_at_kill;
    while Instant::now() < end {
        true_at_end = receive(&mut commands);
        std::thread::sleep(Duration::from_millis(1));
    }
    let after = &commands[before..];
    let stopped = after
        .iter()
        .find(|c| speed(c) == 0.0)
        .expect("the command reaches zero");
    let stop_s = stopped.timestamp_ns.saturating_sub(killed_ns) as f64 * 1e-9;
    let mut worst_decel: f32 = 0.0;
    for (a, b) in after.iter().zip(after.iter().skip(50)) {
        let dt = (b.timestamp_ns - a.timestamp_ns) as f32 * 1e-9;
        worst_decel = worst_decel.max((speed(a) - speed(b)) / dt);
    }
    eprintln!(
        "estimator SIGKILLed at {cruising:.3} m/s commanded ({true_at_kill:.3} m/s true): \
         command zero after {stop_s:.3} s, deceleration ≤ {worst_decel:.3} m/s² (over 50 \
         commands); true speed 3 s later {true_at_end:.4} m/s (the scripted push still acts)"
    );
    assert!(
        stop_s <= f64::from(cruising) + 0.1,
        "{stop_s} s from {cruising} m/s"
    );
    assert!(worst_decel <= 1.001, "{worst_decel} m/s²");
    assert!(
        after
            .iter()
            .skip_while(|c| speed(c) > 0.0)
            .all(|c| speed(c) == 0.0),
        "stays at rest"
    );
    controller.signal(libc::SIGTERM);
    assert_eq!(controller.wait_exit(Duration::from_secs(10)).unwrap(), 0);
    std::fs::remove_dir_all(&dir).unwrap();
}
