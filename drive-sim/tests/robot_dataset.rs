//! Robot datasets: reproducible bytes whatever the number of jobs, the robot schema in the
//! manifest, readers that refuse the other kind by name, the plot, the CLI, and the inverse
//! kinematics' shortest rotation.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::AtomicBool;

use drive_sim::dataset;
use drive_sim::robot::{AnyScenario, RobotScenario};
use pushsense_shared::MotorRole;
use pushsense_shared::dataset::{Dataset, RobotDataset};
use pushsense_shared::robot::{ROBOT_TRUTH_CHANNELS, module_channels_of_row};
use pushsense_shared::robot::{robot_input_channels, robot_input_channels_without_imu};

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("drive-sim-robot-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn shipped(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios")
        .join(name)
}

/// The shipped mixed family, shortened to 0.3 s runs.
fn small_mixed() -> RobotScenario {
    let text = std::fs::read_to_string(shipped("robot-mixed.toml"))
        .unwrap()
        .replace("duration_s = 2.0", "duration_s = 0.3")
        .replace(
            "t_s = { min = 0.0, max = 2.0 }",
            "t_s = { min = 0.0, max = 0.3 }",
        )
        .replace("start_s = { min = 0.0, max = 1.0 }", "start_s = 0.0")
        .replace("start_s = { min = 0.5, max = 1.0 }", "start_s = 0.05")
        .replace("duration_s = { min = 0.1, max = 1.0 }", "duration_s = 0.2");
    RobotScenario::parse(&text, Path::new("small-mixed.toml")).unwrap()
}

#[test]
fn shipped_robot_scenarios_parse_as_robots() {
    for name in ["robot-mixed.toml", "robot-lean.toml", "robot-push45.toml"] {
        match AnyScenario::load(&shipped(name)).unwrap() {
            AnyScenario::Robot(s) => assert_eq!(s.robot.modules.len(), 2, "{name}"),
            AnyScenario::Motor(_) => panic!("{name} is not a robot scenario"),
        }
    }
    assert!(matches!(
        AnyScenario::load(&shipped("case1.toml")).unwrap(),
        AnyScenario::Motor(_)
    ));
}

/// Copies the robot dataset `from` to `to` as written before the IMU: without its channels.
fn without_imu(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    std::fs::copy(from.join("truth.npy"), to.join("truth.npy")).unwrap();
    let (shape, data) =
        pushsense_shared::npy::read_f32(&std::fs::read(from.join("inputs.npy")).unwrap()).unwrap();
    let keep = robot_input_channels_without_imu(2).len();
    let rows: Vec<f32> = data
        .chunks(shape[2])
        .flat_map(|row| row[..keep].iter().copied())
        .collect();
    let file = std::fs::File::create(to.join("inputs.npy")).unwrap();
    pushsense_shared::npy::write_f32(file, &[shape[0], shape[1], keep], &rows).unwrap();
    let mut manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(from.join("manifest.json")).unwrap()).unwrap();
    let inputs = &mut manifest["arrays"][0];
    inputs["shape"][2] = keep.into();
    inputs["channels"].as_array_mut().unwrap().truncate(keep);
    std::fs::write(to.join("manifest.json"), manifest.to_string()).unwrap();
}

#[test]
fn robot_datasets_are_the_same_whatever_the_jobs_and_carry_the_schema() {
    let s = small_mixed();
    let dir = scratch("jobs");
    let never = AtomicBool::new(false);
    let one = dir.join("one");
    let two = dir.join("two");
    dataset::generate_robot(&s, 5, 1, &one, &never, &|| {}).unwrap();
    dataset::generate_robot(&s, 5, 2, &two, &never, &|| {}).unwrap();
    for file in ["inputs.npy", "truth.npy", "manifest.json"] {
        assert_eq!(
            std::fs::read(one.join(file)).unwrap(),
            std::fs::read(two.join(file)).unwrap(),
            "{file}"
        );
    }
    let d = RobotDataset::open(&one).unwrap();
    let robot = d.robot();
    assert_eq!(robot.modules, 2);
    assert_eq!(robot.runs.len(), 5);
    assert_eq!(robot.runs[0].motors.len(), 4);
    assert!(robot.parameters.iter().any(|p| p.name == "trail_m"));
    assert!(
        robot
            .parameters
            .iter()
            .any(|p| p.name == "steer.flux_linkage_wb")
    );
    assert_eq!(d.inputs.shape, [5, 300, robot_input_channels(2).len()]);
    assert_eq!(d.truth.shape, [5, 300, ROBOT_TRUTH_CHANNELS.len()]);
    // Rows read back as channels with their roles; every value finite but drive angles.
    for run in 0..5 {
        for k in (0..300).step_by(37) {
            for module in 0..2 {
                let [drive, steer] = module_channels_of_row(d.inputs.row(run, k), module);
                assert_eq!(drive.role(), Some(MotorRole::Drive));
                assert_eq!(steer.role(), Some(MotorRole::Steer));
                assert!(drive.dc_voltage_v.is_finite() && steer.angle_rad.is_finite());
            }
            assert!(d.truth.row(run, k).iter().all(|x| x.is_finite()));
        }
    }
    // The IMU's channels read back as the sample's IMU, and a dataset written before the IMU
    // was modelled (its channels up to the command) as samples without one.
    let imu = d.sample(2, 100).imu;
    assert!(imu.is_reading(), "{imu:?}");
    let older = dir.join("older");
    without_imu(&one, &older);
    let o = RobotDataset::open(&older).unwrap();
    assert!(o.sample(2, 100).imu.same_bits(&pushsense_shared::Imu::NONE));
    for (a, b) in o
        .sample(2, 100)
        .channels
        .iter()
        .zip(&d.sample(2, 100).channels)
    {
        assert!(a.same_bits(b));
    }
    // Each reader refuses the other kind and says why.
    let e = Dataset::open(&one).unwrap_err().to_string();
    assert!(e.contains("a robot dataset"), "{e}");
    let motor = dir.join("motor");
    let case = drive_sim::Scenario::case(1).unwrap();
    dataset::generate(
        &dataset::GenerateOptions {
            scenario: &case,
            runs: 1,
            jobs: 1,
            out: &motor,
        },
        &never,
        &|| {},
    )
    .unwrap();
    let e = RobotDataset::open(&motor).unwrap_err().to_string();
    assert!(e.contains("single-motor dataset"), "{e}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn the_cli_generates_and_plots_a_robot_scenario() {
    let dir = scratch("cli");
    let out = dir.join("push45");
    let bin = env!("CARGO_BIN_EXE_drive-sim");
    let status = Command::new(bin)
        .args(["generate", "--scenario"])
        .arg(shipped("robot-push45.toml"))
        .arg("--out")
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let png = dir.join("push45.png");
    let status = Command::new(bin)
        .arg("plot")
        .arg(&out)
        .arg("--out")
        .arg(&png)
        .status()
        .unwrap();
    assert!(status.success());
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
    // The push is in the truth at 45°: equal x and y parts on the flat top.
    let d = RobotDataset::open(&out).unwrap();
    let (fx, fy) = (d.truth.get(0, 1300, 0), d.truth.get(0, 1300, 1));
    assert!((fx - 120.0 / 2f32.sqrt()).abs() < 0.01 && (fx - fy).abs() < 0.01);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_reversed_command_reverses_the_wheels_instead_of_flipping_the_modules() {
    // Forward at 1 m/s, then backwards (heading 180°; the 1.5 m/s² limit takes 1.33 s),
    // then to 100° (the module turns −80°, the short way, and the wheels keep running
    // backwards).
    let text = "duration_s = 3.5\nfidelity = \"averaged\"\n[robot]\nnoise_std_nm = 0.0\n\
        [motion]\nspeed_m_s = 1.0\n\
        [[motion.change]]\nt_s = 0.3\nspeed_m_s = 1.0\nheading_deg = 180\nramp_s = 0.0\n\
        [[motion.change]]\nt_s = 2.0\nspeed_m_s = 0.5\nheading_deg = 100\n";
    let s = RobotScenario::parse(text, Path::new("reverse.toml")).unwrap();
    let mut sim = s.simulation(0).unwrap();
    let mut xs = Vec::new();
    while let Some(x) = sim.next_sample() {
        xs.push(x);
    }
    let at = |k: usize| &xs[k];
    let angle = |k: usize, module: usize| f64::from(at(k).channels[2 * module + 1].angle_rad);
    for module in 0..2 {
        assert!(
            angle(1900, module).abs() < 0.01,
            "module {module} turned while reversing"
        );
        assert!(
            at(1900).channels[2 * module].speed_rpm < -600.0,
            "wheel reversed"
        );
        let turned = angle(3400, module);
        assert!(
            (turned - (-80f64).to_radians()).abs() < 0.02,
            "module {module} at {turned} rad, want −80°"
        );
        assert!(at(3400).channels[2 * module].speed_rpm < -300.0);
    }
    let v = at(1900).platform.vel_x_m_s;
    assert!((v + 1.0).abs() < 0.02, "backwards at {v} m/s");
}
