//! `trainer identify-platform`'s least squares on drive-sim robot runs: it recovers the
//! simulator's yaw radius of gyration and a positive drive gain from push-free runs, measured
//! pushes do not bias it, the identified observer reads a standing push in the right
//! direction, and a recording of the same robot (a force sensor's noisy push, no traction
//! truth, a stale motor now and then) identifies the same parameters.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use drive_sim::dataset::generate_robot;
use drive_sim::robot::RobotScenario;
use pushsense_core::PlatformObserver;
use pushsense_shared::dataset::{DatasetWriter, RobotDataset};
use pushsense_shared::motor_flags;
use pushsense_shared::platform_table::PlatformParams;
use pushsense_shared::recording::{Recording, recorded_robot_manifest};
use trainer::platform::{PlatformIdentified, identify_platform};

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

/// Pushes now and then, at any angle and point.
const PUSHES: &str = r#"
[[push]]
probability = 0.5
start_s = { min = 0.4, max = 1.2 }
duration_s = { min = 0.2, max = 0.6 }
peak_n = { min = 40, max = 150 }
rise_s = 0.05
angle_deg = { min = -180, max = 180 }
point_x_m = { min = -0.45, max = 0.45 }
point_y_m = { min = -0.3, max = 0.3 }
"#;

/// [`QUIET`]'s driving at one mass (a recording has one) with another seed, and [`PUSHES`].
fn driven_and_pushed() -> String {
    let one_mass = QUIET
        .replace("seed = 515", "seed = 517")
        .replace("mass_kg = { min = 60, max = 120 }", "mass_kg = 95");
    assert!(one_mass.contains("seed = 517") && one_mass.contains("mass_kg = 95"));
    one_mass + PUSHES
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("trainer-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// The tyre-force gains within `tol` (relative) of `b`'s, the yaw radius of gyration within
/// 0.03 m² of drive-sim's (0.3 m: 0.09 m²).
fn assert_close(a: &PlatformParams, b: &PlatformParams, tol: f32) {
    let pairs = [
        ("drive gain", a.drive_force_n_per_a, b.drive_force_n_per_a),
        ("steer gain", a.steer_force_n_per_a, b.steer_force_n_per_a),
    ];
    for (name, x, y) in pairs {
        assert!(
            (x - y).abs() <= tol * y.abs(),
            "{name}: {x} vs {y}\n{a:?}\n{b:?}"
        );
    }
    assert!((a.yaw_gyration_m2 - 0.09).abs() < 0.03, "{a:?}");
}

fn identify(dirs: &[PathBuf]) -> PlatformIdentified {
    let id = identify_platform(dirs, 20.0, 20.0).unwrap();
    eprintln!(
        "{:?} residual {:.2} N, {} rows, skipped {:?}, traction unknown {}",
        id.params, id.residual_rms_n, id.rows, id.skipped, id.traction_unknown
    );
    id
}

#[test]
fn identification_recovers_the_robot_and_reads_a_push() {
    let dir = temp_dir("platform");
    let quiet = dataset(&dir, "quiet", QUIET, 30);
    let id = identify(std::slice::from_ref(&quiet));
    let p = id.params;
    assert_close(&p, &p, 0.0);
    assert!(p.drive_force_n_per_a > 0.0, "{p:?}");
    assert!(id.residual_rms_n.is_finite() && id.rows > 10_000);
    assert_eq!(id.traction_unknown, 0, "drive-sim knows its traction");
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

    // Measured pushes are targets, not disturbances: with them the fit stays where it was.
    let with_pushes = identify(&[quiet, pushed]);
    assert_close(&with_pushes.params, &p, 0.1);
    let _ = std::fs::remove_dir_all(&dir);
}

/// `sim` as `pushsense record` would have written it off a real robot with a force sensor:
/// the push measured with noise (σ ≈ 2 N), no velocity, pose or traction truth, and in every
/// run a stale drive motor for 30 ms (its signals NaN, flagged `STALE`); the robot's
/// parameters (its geometry) in the manifest if `described` (`pushsense record --scenario`).
fn as_recorded(sim: &RobotDataset, out: &Path, described: bool) {
    let [runs, per_run, _] = sim.truth.shape;
    let mut truth = sim.truth.clone();
    let mut inputs = sim.inputs.clone();
    let motors = 2 * sim.robot().modules;
    let mut flags = pushsense_shared::dataset::Array3::zeros([runs, per_run, motors]);
    let mut noise = 0x2545_f491_4f6c_dd1du64;
    let mut gaussian = || {
        // The sum of 12 uniforms: close enough to a normal for a sensor's noise.
        (0..12)
            .map(|_| {
                noise ^= noise << 13;
                noise ^= noise >> 7;
                noise ^= noise << 17;
                (noise >> 11) as f32 / (1u64 << 53) as f32
            })
            .sum::<f32>()
            - 6.0
    };
    let truth_width = truth.shape[2];
    let input_width = inputs.shape[2];
    let channels_per_motor = pushsense_shared::robot::ROBOT_MOTOR_CHANNELS.len();
    for run in 0..runs {
        let stale_from = 500 + 37 * run % 900;
        for k in 0..per_run {
            let t = &mut truth.data[(run * per_run + k) * truth_width..][..truth_width];
            t[0] += 2.0 * gaussian();
            t[1] += 2.0 * gaussian();
            t[2] += 0.5 * gaussian();
            t[3..].fill(f32::NAN);
            if (stale_from..stale_from + 30).contains(&k) {
                // Drive motor 0: the first channels of module 0.
                let x = &mut inputs.data[(run * per_run + k) * input_width..][..input_width];
                x[..channels_per_motor].fill(f32::NAN);
                flags.data[(run * per_run + k) * motors] = motor_flags::STALE as f32;
            }
        }
    }
    let robot = sim.robot();
    let manifest = recorded_robot_manifest(
        Recording {
            generator: "as_recorded (trainer/tests/platform.rs)".into(),
            sample_rate_hz: sim.manifest.sample_rate_hz,
            runs,
            per_run,
            scenario_toml: String::new(),
        },
        robot.modules,
        sim.manifest.drive.clone(),
        if described {
            robot.parameters.clone()
        } else {
            Vec::new()
        },
        sim.mass_kg(0),
    );
    DatasetWriter::begin(out)
        .unwrap()
        .finish(&inputs, &truth, Some(&flags), &manifest)
        .unwrap();
}

#[test]
fn a_recording_with_a_force_sensor_identifies_the_robot_as_the_simulation_does() {
    let dir = temp_dir("platform-recorded");
    let sim = dataset(&dir, "driven", &driven_and_pushed(), 30);
    let clean = identify(std::slice::from_ref(&sim));
    let recorded = dir.join("recorded");
    let sim_ds = RobotDataset::open(&sim).unwrap();
    as_recorded(&sim_ds, &recorded, true);
    let id = identify(std::slice::from_ref(&recorded));
    // Without a traction truth its sliding samples (8 % here) are fitted too.
    assert_close(&id.params, &clean.params, 0.08);
    assert_eq!(
        id.skipped.invalid,
        30 * 30,
        "the stale samples: {:?}",
        id.skipped
    );
    assert!(
        id.skipped.settling >= clean.skipped.settling + 30 * 200,
        "the filters settle after a stale stretch: {:?}",
        id.skipped
    );
    assert_eq!(id.skipped.sliding, 0, "no traction truth: {:?}", id.skipped);
    assert_eq!(id.traction_unknown, id.rows / 2);

    // Recorded without its description: the error says what is missing and where from.
    let undescribed = dir.join("undescribed");
    as_recorded(&sim_ds, &undescribed, false);
    let err = identify_platform(&[undescribed], 20.0, 20.0).unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains("undescribed") && text.contains("module0.x_m") && text.contains("--scenario"),
        "{text}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
