//! The closed loop in one process (`pushsense_tools::closed_loop`): nobody pushing leaves the
//! robot where it is with either estimator (P4 at standstill); a 150 N shove with the
//! platform observer moves it about the way it is pushed, within the speed limit, and with a
//! perfect estimate comes to rest without running on past its speed when the push ended; a
//! person walking the robot (drive-sim's person model) with a perfect estimate walks it at
//! their pace; the scorer keeps the accelerations nobody pushed apart and scores the direction
//! after every engagement with a push.

use drive_sim::robot::RobotScenario;
use pushsense_controller::Params;
use pushsense_core::{DEFAULT_PLATFORM, DEFAULT_ROBOT_MODEL, Kernel, Model, PlatformObserver};
use pushsense_shared::PlatformTruth;
use pushsense_tools::closed_loop::{
    ClosedLoopFigures, LoopEvent, RobotEstimator, RunScorer, evaluate,
};

const QUIET: &str = r#"
duration_s = 5.0
sample_rate_hz = 1000
fidelity = "averaged"
seed = 31
runs = 3
[robot]
mass_kg = { min = 40, max = 150 }
[motion]
speed_m_s = 0.0
heading_deg = 0.0
yaw_rate_rad_s = 0.0
"#;

const SHOVE: &str = r#"
duration_s = 4.0
sample_rate_hz = 1000
fidelity = "averaged"
seed = 32
runs = 4
[robot]
mass_kg = 80
[motion]
speed_m_s = 0.0
heading_deg = 0.0
yaw_rate_rad_s = 0.0
[[push]]
start_s = 0.5
duration_s = 1.0
peak_n = 150
rise_s = 0.05
angle_deg = { min = -180, max = 180 }
"#;

fn scenario(text: &str) -> RobotScenario {
    RobotScenario::parse(text, std::path::Path::new("inline.toml")).unwrap()
}

#[test]
fn nobody_pushing_leaves_the_robot_where_it_is() {
    let quiet = scenario(QUIET);
    let estimators = [
        RobotEstimator::Lstm(
            Model::from_bytes(DEFAULT_ROBOT_MODEL).unwrap(),
            Kernel::detect(),
        ),
        RobotEstimator::Platform(PlatformObserver::from_bytes(DEFAULT_PLATFORM).unwrap()),
    ];
    for estimator in &estimators {
        let f = evaluate(&quiet, 3, estimator, Params::REFERENCE).unwrap();
        assert_eq!(
            (f.runs, f.engagements, f.engagements_without_push),
            (3, 0, 0),
            "{f:?}"
        );
        assert!(f.drift_m <= 0.01 && f.drift_yaw_deg <= 0.5, "{f:?}");
        assert!(f.max_speed_mps < 0.01, "{f:?}");
        assert_eq!(f.direction_samples, 0);
    }
}

#[test]
fn a_shove_moves_the_robot_about_the_way_it_is_pushed() {
    let observer =
        RobotEstimator::Platform(PlatformObserver::from_bytes(DEFAULT_PLATFORM).unwrap());
    let f = evaluate(&scenario(SHOVE), 4, &observer, Params::REFERENCE).unwrap();
    eprintln!("{f:?}");
    assert!(f.engagements >= 4 && f.direction_samples >= 3, "{f:?}");
    assert!(f.direction_err_deg_p50.unwrap() < 20.0, "{f:?}");
    assert!(f.max_speed_mps > 0.3 && f.max_speed_mps < 3.0, "{f:?}");
    assert_eq!(f.engagements_without_push, 0);
}

#[test]
fn after_a_shove_with_a_perfect_estimate_the_robot_stops_without_overshoot_or_reversal() {
    let f = evaluate(
        &scenario(SHOVE),
        4,
        &RobotEstimator::Truth,
        Params::REFERENCE,
    )
    .unwrap();
    assert_eq!(f.stops, 4, "{f:?}");
    assert_eq!(
        (f.stops_late, f.stops_overshooting, f.stops_reversing),
        (0, 0, 0),
        "{f:?}"
    );
    assert_eq!(f.safe_stops, Some(0), "{f:?}");
    // With the jerk bound alone (the acceleration unwinding at 3 m/s³) it ran on.
    let mut slow = Params::REFERENCE;
    slow.limits.unwind_jerk_m_s3 = slow.limits.max_jerk_m_s3;
    let f = evaluate(&scenario(SHOVE), 4, &RobotEstimator::Truth, slow).unwrap();
    assert!(f.stops_overshooting > 0, "{f:?}");
}

const WALK: &str = r#"
duration_s = 8.0
sample_rate_hz = 1000
fidelity = "averaged"
seed = 33
runs = 2
[robot]
mass_kg = { min = 60, max = 120 }
[[person]]
start_s = 0.5
duration_s = 7.0
speed_m_s = 1.0
ramp_s = 1.5
angle_deg = { min = -20, max = 20 }
"#;

#[test]
fn a_person_walking_the_robot_with_a_perfect_estimate_walks_it_at_their_pace() {
    let f = evaluate(
        &scenario(WALK),
        2,
        &RobotEstimator::Truth,
        Params::REFERENCE,
    )
    .unwrap();
    eprintln!("{f:?}");
    let speed = f.walking_speed_mps.unwrap();
    let force = f.walking_force_n.unwrap();
    assert!((0.8..1.2).contains(&speed), "{f:?}");
    // The reference admittance: 1 m/s needs (80 N deadband) + 40 N·s/m · 1 m/s.
    assert!((100.0..200.0).contains(&force), "{f:?}");
    assert!(f.max_speed_mps < 2.0, "{f:?}");
    assert_eq!(f.engagements_without_push, 0, "{f:?}");
    assert!(f.direction_err_deg_p50.unwrap() < 10.0, "{f:?}");
    // The walk ends: the robot comes to rest within v / a_max + 1 s (no runaway).
    assert!(f.stops >= 2, "{f:?}");
    assert_eq!(f.stops_late, 0, "{f:?}");
}

/// A hand pushes the platform up at 3 m/s² for 0.5 s, lets go, and the wheels brake it at
/// 2 m/s²: the largest acceleration is the push's, the largest unpushed one the braking's —
/// no 20 ms span that held the hand counts as unpushed.
#[test]
fn the_scorer_keeps_the_accelerations_nobody_pushed_apart() {
    let mut scorer = RunScorer::new(1000.0, 1.0, &[], false);
    let (mut v, mut k) = (0.0f64, 0);
    let mut sample = |v: f64, push_n: f32| {
        let truth = PlatformTruth {
            force_x_n: push_n,
            vel_x_m_s: v as f32,
            ..PlatformTruth::default()
        };
        scorer.sample(&truth, None);
    };
    for _ in 0..500 {
        v += 3e-3;
        sample(v, 150.0);
        k += 1;
    }
    while v > 0.0 {
        v = (v - 2e-3).max(0.0);
        sample(v, 0.0);
        k += 1;
    }
    assert!(k > 1000);
    let f = ClosedLoopFigures::of(&[scorer.finish()]);
    assert!((f.max_accel_mps2 - 3.0).abs() < 1e-3, "{f:?}");
    assert!((f.max_accel_unpushed_mps2 - 2.0).abs() < 1e-3, "{f:?}");
}

/// P2's direction is scored 0.5 s after every engagement with a push, wherever the push then
/// is ≥ 80 N: an engagement early in a push's rise (60 N) counts, one without a push (20 N)
/// and one whose push has fallen below 80 N half a second on do not.
#[test]
fn the_direction_is_scored_half_a_second_after_every_engagement_with_a_push() {
    let mut scorer = RunScorer::new(1000.0, 1.0, &[], false);
    // The push along +y, the robot moving 10° off it.
    let (sin, cos) = 100f64.to_radians().sin_cos();
    let mut sample = |push_n: f32, speed: f64, event: Option<LoopEvent>| {
        let truth = PlatformTruth {
            force_y_n: push_n,
            vel_x_m_s: (speed * cos) as f32,
            vel_y_m_s: (speed * sin) as f32,
            ..PlatformTruth::default()
        };
        scorer.sample(&truth, event);
    };
    for k in 0..3000 {
        let (push, event_at) = match k {
            0..300 => (0.5 * k as f32, 120), // rising: 60 N at the engagement
            300..1000 => (150.0, 120),
            1000..1500 => (20.0, 1100), // nobody pushing
            1500..2000 => (100.0, 1600),
            _ => (50.0, 1600), // below 80 N 0.5 s after the engagement at 1600
        };
        let event = (k == event_at).then_some(LoopEvent::Engaged);
        sample(push, 0.5, event);
    }
    let f = ClosedLoopFigures::of(&[scorer.finish()]);
    assert_eq!((f.engagements, f.engagements_without_push), (3, 1), "{f:?}");
    assert_eq!(f.direction_samples, 1, "{f:?}");
    assert!(
        (f.direction_err_deg_p95.unwrap() - 10.0).abs() < 1e-3,
        "{f:?}"
    );
}

/// `pushsense closed-loop --out`: the runs as a dataset of a robot that yields to its pushes
/// — the same bytes on one thread or two, the driver named in the manifest, and every shoved
/// robot displaced along its push, where the same scenario's open-loop runs (`drive-sim
/// generate`: the robot holding its commanded standstill against the push) barely move.
#[test]
fn closed_loop_runs_are_written_as_the_dataset_of_a_robot_that_yields() {
    use pushsense_shared::dataset::RobotDataset;
    use pushsense_shared::robot::platform_truth_of_row;
    use std::sync::atomic::AtomicBool;

    let dir = std::env::temp_dir().join(format!("closed-loop-data-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let shove = scenario(SHOVE);
    let never = AtomicBool::new(false);
    for jobs in [1, 2] {
        let out = dir.join(format!("jobs{jobs}"));
        pushsense_tools::closed_loop::generate(
            &shove,
            4,
            jobs,
            &RobotEstimator::Truth,
            Params::REFERENCE,
            &out,
            &never,
        )
        .unwrap();
    }
    for file in ["inputs.npy", "truth.npy", "manifest.json"] {
        let read = |jobs: u32| std::fs::read(dir.join(format!("jobs{jobs}")).join(file)).unwrap();
        assert!(read(1) == read(2), "{file} differs with two jobs");
    }
    let err = pushsense_tools::closed_loop::generate(
        &shove,
        4,
        1,
        &RobotEstimator::Truth,
        Params::REFERENCE,
        &dir.join("jobs1"),
        &never,
    )
    .unwrap_err();
    assert!(err.to_string().contains("exists"), "{err}");
    drive_sim::dataset::generate_robot(&shove, 4, 2, &dir.join("open"), &never, &|| {}).unwrap();
    let closed = RobotDataset::open(&dir.join("jobs1")).unwrap();
    let open = RobotDataset::open(&dir.join("open")).unwrap();
    assert_eq!(
        closed.robot().driven_by.as_deref(),
        Some("pushsense closed-loop --estimator truth, the compliance controller")
    );
    assert_eq!(open.robot().driven_by, None);
    let last = closed.manifest.samples_per_run - 1;
    for run in 0..4 {
        let truth = |ds: &RobotDataset, k: usize| platform_truth_of_row(ds.truth.row(run, k));
        // The push at its plateau (1 s), in the robot frame of the still unturned robot.
        let push = truth(&closed, 1000);
        let push_deg = push.force_y_n.atan2(push.force_x_n).to_degrees();
        let moved = |ds: &RobotDataset| {
            let p = truth(ds, last);
            (
                p.pose_x_m.hypot(p.pose_y_m),
                p.pose_y_m.atan2(p.pose_x_m).to_degrees(),
            )
        };
        let ((closed_m, closed_deg), (open_m, _)) = (moved(&closed), moved(&open));
        let off = (closed_deg - push_deg + 540.0).rem_euclid(360.0) - 180.0;
        assert!(
            closed_m > 0.1 && off.abs() < 30.0,
            "run {run}: yielded {closed_m:.3} m at {closed_deg:.0}° to a push at {push_deg:.0}°"
        );
        assert!(
            open_m < 0.02,
            "run {run}: the open-loop robot moved {open_m:.3} m"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
