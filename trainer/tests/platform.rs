//! `trainer identify-platform`'s least squares on push-free drive-sim robot runs: it recovers
//! the simulator's yaw radius of gyration and a positive drive gain, the identified observer
//! reads a standing push in the right direction, and data with a push is refused by name.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use drive_sim::dataset::generate_robot;
use drive_sim::robot::RobotScenario;
use pushsense_core::PlatformObserver;
use pushsense_shared::dataset::RobotDataset;
use trainer::platform::{PlatformIdentifyError, identify_platform};

fn dataset(dir: &Path, name: &str, text: &str, runs: usize) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let file = dir.join(format!("{name}.toml"));
    std::fs::write(&file, text).unwrap();
    let scenario = RobotScenario::load(&file).unwrap();
    let out = dir.join(name);
    generate_robot(&scenario, runs, 2, &out, &AtomicBool::new(false), &|| {}).unwrap();
    out
}

const QUIET: &str = r#"
duration_s = 2.0
sample_rate_hz = 1000
fidelity = "averaged"
seed = 515
runs = 30

[robot]
mass_kg = { min = 60, max = 120 }

[motion]
speed_m_s = { min = 0.0, max = 2.0 }
heading_deg = { min = -180, max = 180 }
yaw_rate_rad_s = { min = -0.5, max = 0.5 }

[[motion.change]]
t_s = { min = 0.3, max = 1.5 }
speed_m_s = { min = 0.0, max = 2.0 }
heading_deg = { min = -30, max = 30 }
yaw_rate_rad_s = { min = -0.5, max = 0.5 }
ramp_s = { min = 0.2, max = 0.5 }
"#;

const PUSHED: &str = r#"
duration_s = 2.0
sample_rate_hz = 1000
fidelity = "averaged"
seed = 516
runs = 4

[robot]
mass_kg = 90

[motion]
speed_m_s = 0.0

[[push]]
start_s = 0.5
duration_s = 1.2
peak_n = 120
rise_s = 0.05
angle_deg = 30
point_x_m = 0.0
point_y_m = 0.0
"#;

#[test]
fn identification_recovers_the_robot_and_reads_a_push() {
    let dir = std::env::temp_dir().join(format!("trainer-platform-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let quiet = dataset(&dir, "quiet", QUIET, 30);
    let id = identify_platform(std::slice::from_ref(&quiet), 20.0, 20.0).unwrap();
    let p = id.params;
    eprintln!("{p:?} residual {:.2} N", id.residual_rms_n);
    // drive-sim's robot: radius of gyration 0.3 m.
    assert!((p.yaw_gyration_m2 - 0.09).abs() < 0.03, "{p:?}");
    assert!(p.drive_force_n_per_a > 0.0, "{p:?}");
    assert!(id.residual_rms_n.is_finite() && id.rows > 10_000);
    let table = id.table("quiet").unwrap();

    // A 120 N push at 30° on a standing robot, the flat top averaged.
    let pushed = dataset(&dir, "pushed", PUSHED, 4);
    let ds = RobotDataset::open(&pushed).unwrap();
    let observer = PlatformObserver::from_bytes(&table).unwrap();
    let eval = pushsense_eval::evaluate_platform(&observer, &ds, None).unwrap();
    let m = &eval.metrics;
    eprintln!("{:?}", m.extra);
    assert!(
        m.extra.direction_err_deg_p50.is_some_and(|d| d < 15.0),
        "{:?}",
        m.extra
    );

    let err = identify_platform(&[pushed], 20.0, 20.0).unwrap_err();
    assert!(
        matches!(err, PlatformIdentifyError::NotPushFree { run: 0, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("needs push-free runs"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
