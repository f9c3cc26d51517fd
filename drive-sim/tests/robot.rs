//! The robot model against analytic and conservation checks, each with its tolerance (the
//! issue's), on the default robot at averaged fidelity.

use std::path::Path;

use drive_sim::robot::{RobotSample, RobotScenario, RobotSimulation};

/// A robot scenario of `duration_s` with `body` appended (motion and pushes); noise off
/// unless `body` sets it, so the checks see the mechanics alone.
fn scenario(duration_s: f64, robot: &str, body: &str) -> RobotScenario {
    let quiet = if robot.contains("noise_std_nm") {
        ""
    } else {
        "noise_std_nm = 0.0"
    };
    let text = format!(
        "duration_s = {duration_s}\nfidelity = \"averaged\"\n\n[robot]\n{quiet}\n{robot}\n{body}"
    );
    RobotScenario::parse(&text, Path::new("test.toml")).unwrap()
}

fn run(s: &RobotScenario) -> (RobotSimulation, Vec<RobotSample>) {
    let mut sim = s.simulation(0).unwrap();
    let mut out = Vec::new();
    while let Some(x) = sim.next_sample() {
        out.push(x);
    }
    (sim, out)
}

fn mean(xs: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = xs.fold((0.0, 0), |(s, n), x| (s + x, n + 1));
    sum / n as f64
}

const GEAR: f64 = 5.0;
const RADIUS_M: f64 = 0.075;
const STEER_GEAR: f64 = 20.0;
const TRAIL_M: f64 = 0.03;
/// Sector-mean torque constants (`K_e` · 23/12 for the 90° flat top) of the default drive and
/// steer motors, N·m/A.
const DRIVE_KT: f64 = 0.07 * 23.0 / 12.0;
const STEER_KT: f64 = 0.05 * 23.0 / 12.0;

/// Mean over samples `range` of motor `motor`'s (signed) motor current.
fn current(xs: &[RobotSample], range: std::ops::Range<usize>, motor: usize) -> f64 {
    mean(
        xs[range]
            .iter()
            .map(|x| f64::from(x.channels[motor].motor_current_a)),
    )
}

#[test]
fn momentum_changes_by_the_applied_impulse() {
    let s = pushed_and_turning("");
    let mut sim = s.simulation(0).unwrap();
    let (v0, w0) = sim.com_velocity();
    let (mut impulse, mut angular) = ([0.0; 2], 0.0);
    while let Some(x) = sim.next_sample() {
        impulse[0] += x.impulse_n_s[0];
        impulse[1] += x.impulse_n_s[1];
        angular += x.angular_impulse_nm_s;
    }
    let (v1, w1) = sim.com_velocity();
    let m = sim.mass_kg();
    for k in 0..2 {
        let dp = m * (v1[k] - v0[k]);
        eprintln!(
            "momentum axis {k}: m·Δv {dp:.6} N·s, ∫F dt {:.6} N·s",
            impulse[k]
        );
        assert!(
            (dp - impulse[k]).abs() <= 0.005 * impulse[k].abs().max(1.0),
            "axis {k}: m·Δv {dp} N·s, ∫F dt {} N·s",
            impulse[k]
        );
    }
    let dl = sim.yaw_inertia_kg_m2() * (w1 - w0);
    eprintln!("angular momentum: I·Δω {dl:.6} N·m·s, ∫τ dt {angular:.6} N·m·s");
    assert!(
        (dl - angular).abs() <= 0.005 * angular.abs().max(1.0),
        "I·Δω {dl}, ∫τ dt {angular}"
    );
    assert!(
        impulse[0].abs() + impulse[1].abs() > 10.0,
        "the pushes moved it"
    );
}

#[test]
fn straight_driving_tracks_the_command_without_turning() {
    let v = 1.5;
    let (_, xs) = run(&scenario(10.0, "", &format!("[motion]\nspeed_m_s = {v}")));
    let tail = &xs[5000..];
    let want_rpm = v / RADIUS_M * GEAR * 60.0 / std::f64::consts::TAU;
    for motor in [0, 2] {
        let rpm = mean(tail.iter().map(|x| f64::from(x.channels[motor].speed_rpm)));
        eprintln!("straight: drive {motor} {rpm:.3} rpm, v·gear/r {want_rpm:.3} rpm");
        assert!(
            (rpm - want_rpm).abs() <= 0.005 * want_rpm,
            "drive {motor}: {rpm} rpm, want {want_rpm}"
        );
    }
    let speed = mean(tail.iter().map(|x| f64::from(x.platform.vel_x_m_s)));
    assert!((speed - v).abs() <= 0.005 * v, "platform {speed} m/s");
    let yaw_deg = f64::from(xs.last().unwrap().platform.yaw_rad).to_degrees();
    eprintln!("straight: platform {speed:.5} m/s, heading after 10 s {yaw_deg:.5}°");
    assert!(yaw_deg.abs() < 0.1, "heading drifted {yaw_deg}° in 10 s");
}

#[test]
fn a_commanded_turn_rate_is_tracked() {
    for (speed, rate) in [(0.0, 0.5), (1.0, -0.3)] {
        let (_, xs) = run(&scenario(
            4.0,
            "",
            &format!("[motion]\nspeed_m_s = {speed}\nyaw_rate_rad_s = {rate}"),
        ));
        let got = mean(
            xs[2000..]
                .iter()
                .map(|x| f64::from(x.platform.yaw_rate_rad_s)),
        );
        eprintln!("turn at {speed} m/s: {got:.5} rad/s, commanded {rate}");
        assert!(
            (got - rate).abs() <= 0.02 * rate.abs(),
            "at {speed} m/s: {got} rad/s, commanded {rate}"
        );
    }
}

/// Mean over samples `from..` of the summed load torque of the motors `motors`.
fn summed_load(xs: &[RobotSample], from: usize, motors: &[usize]) -> f64 {
    mean(
        xs[from..]
            .iter()
            .map(|x| motors.iter().map(|&k| x.load_nm[k]).sum()),
    )
}

#[test]
fn a_longitudinal_push_loads_the_drive_motors_by_f_r_over_gear() {
    let force = 100.0;
    let body = |peak: f64| {
        format!(
            "[motion]\nspeed_m_s = 1.0\n[[push]]\nstart_s = 0.5\nduration_s = 3.0\npeak_n = {peak}\nrise_s = 0.1\nangle_deg = 180\npoint_x_m = 0.0\n"
        )
    };
    let (_, pushed) = run(&scenario(4.0, "", &body(force)));
    let (_, free) = run(&scenario(4.0, "", &body(0.0)));
    let extra =
        summed_load(&pushed[..3400], 2000, &[0, 2]) - summed_load(&free[..3400], 2000, &[0, 2]);
    let want = force * RADIUS_M / GEAR;
    let amps: f64 = [0, 2]
        .iter()
        .map(|&m| current(&pushed, 2000..3400, m) - current(&free, 2000..3400, m))
        .sum();
    eprintln!(
        "longitudinal push {force} N: drive torque +{extra:.5} N·m, F·r/gear {want:.5}; \
         drive currents +{amps:.3} A"
    );
    // The motors make that torque: their (signed) currents rise by it over K_t.
    assert!(
        (amps * DRIVE_KT - want).abs() <= 0.1 * want,
        "currents rose {amps} A, torque/K_t = {} A",
        want / DRIVE_KT
    );
    assert!(
        (extra - want).abs() <= 0.03 * want,
        "drive torque rose {extra} N·m, F·r/gear = {want}"
    );
    // The speed is held through the push.
    let v = mean(
        pushed[2000..3400]
            .iter()
            .map(|x| f64::from(x.platform.vel_x_m_s)),
    );
    assert!((v - 1.0).abs() < 0.005, "{v} m/s under the push");
}

#[test]
fn a_lateral_push_loads_the_steer_motors_through_the_trail() {
    let force = 80.0;
    let body = |peak: f64| {
        format!(
            "[motion]\nspeed_m_s = 1.0\n[[push]]\nstart_s = 0.5\nduration_s = 3.0\npeak_n = {peak}\nrise_s = 0.1\nangle_deg = 90\npoint_x_m = 0.0\n"
        )
    };
    let (_, pushed) = run(&scenario(4.0, "", &body(force)));
    let (_, free) = run(&scenario(4.0, "", &body(0.0)));
    let range = 2000..3400;
    // Each module's share of the lateral force from the moment balance about the origin:
    // the contacts sit `trail` behind the steer axes at x = ±0.3 m.
    let (x0, x1) = (0.3 - TRAIL_M, -0.3 - TRAIL_M);
    let shares = [force * -x1 / (x0 - x1), force * x0 / (x0 - x1)];
    for (module, share) in shares.into_iter().enumerate() {
        let steer = 2 * module + 1;
        let extra = summed_load(&pushed[range.clone()], 0, &[steer])
            - summed_load(&free[range.clone()], 0, &[steer]);
        // The tyre pushes back against the push: −share along y, the wheel's left.
        let want = -share * TRAIL_M / STEER_GEAR;
        let amps = current(&pushed, range.clone(), steer) - current(&free, range.clone(), steer);
        eprintln!(
            "lateral push {force} N, module {module}: steer load {extra:.5} N·m (want {want:.5}), \
             steer motor current {amps:.3} A"
        );
        // The steer motor holds it: its current changes by load / K_t (the rotor stands in
        // one Hall sector, whose torque constant is within ±5 % of the sector mean).
        assert!(
            (amps * STEER_KT - want).abs() <= 0.1 * want.abs(),
            "module {module}: steer current changed {amps} A, load/K_t = {} A",
            want / STEER_KT
        );
        assert!(
            (extra - want).abs() <= 0.05 * want.abs(),
            "module {module}: steer torque changed {extra} N·m, want {want}"
        );
    }
}

#[test]
fn standing_still_without_a_push_does_not_move() {
    let (_, xs) = run(&scenario(10.0, "noise_std_nm = 0.03", ""));
    let last = xs.last().unwrap().platform;
    let moved = f64::from(last.pose_x_m).hypot(f64::from(last.pose_y_m));
    eprintln!(
        "standing 10 s: moved {:.3e} m, yaw {:.3e} rad",
        moved, last.yaw_rad
    );
    assert!(moved < 1e-3, "moved {moved} m in 10 s");
    assert!(f64::from(last.yaw_rad).abs() < 1e-3);
}

/// A person walking forward at 1 m/s from the rear handle (ramps 0.5 s) from 0.5 s to 4.5 s.
const WALKER: &str =
    "[[person]]\nstart_s = 0.5\nduration_s = 4.0\nspeed_m_s = 1.0\nmax_force_n = 150\n";

/// Largest and mean over samples `range` of the true push along x.
fn push_x(xs: &[RobotSample], range: std::ops::Range<usize>) -> (f64, f64) {
    let fx = || {
        xs[range.clone()]
            .iter()
            .map(|x| f64::from(x.platform.force_x_n))
    };
    (fx().fold(f64::MIN, f64::max), mean(fx()))
}

#[test]
fn a_person_pushing_a_robot_that_holds_its_place_pushes_with_their_maximum() {
    let (_, xs) = run(&scenario(5.0, "", WALKER));
    let (_, before) = push_x(&xs, 0..500);
    let (most, held) = push_x(&xs, 3000..4400);
    let moved = f64::from(xs[4400].platform.pose_x_m);
    eprintln!("held robot: push {held:.2} N (largest {most:.2}), moved {moved:.4} m");
    assert_eq!(before, 0.0, "nobody pushes before start_s");
    assert!(
        (held - 150.0).abs() < 0.5 && most <= 150.0 + 1e-3,
        "{held} N, at most {most}"
    );
    assert!(moved.abs() < 0.01, "the wheels hold it: moved {moved} m");
}

#[test]
fn a_person_walking_a_robot_that_follows_needs_little_force() {
    // The robot's command is the person's walk (ramps of 1 m/s², inside the motion
    // controller's 1.5 m/s² limit): the arm stays nearly relaxed (5 N here).
    let follow = "[motion]\n[[motion.change]]\nt_s = 0.5\nspeed_m_s = 1.0\nramp_s = 1.0\n\
                  [[motion.change]]\nt_s = 3.5\nspeed_m_s = 0.0\nramp_s = 1.0\n";
    let (_, xs) = run(&scenario(
        5.0,
        "",
        &format!("{follow}{WALKER}ramp_s = 1.0\n"),
    ));
    let largest = xs
        .iter()
        .map(|x| f64::from(x.platform.force_x_n).abs())
        .fold(0.0, f64::max);
    let speed = mean(
        xs[2000..3500]
            .iter()
            .map(|x| f64::from(x.platform.vel_x_m_s)),
    );
    eprintln!("followed walk: largest push {largest:.2} N at {speed:.3} m/s");
    assert!((speed - 1.0).abs() < 0.02, "{speed} m/s");
    assert!(
        largest < 15.0,
        "the robot follows, yet the hand pushed {largest} N"
    );
}

#[test]
fn a_robot_scenario_names_its_bad_key() {
    let bad = "duration_s = 1.0\n[robot]\nmass_kg = -3\n";
    let e = RobotScenario::parse(bad, Path::new("bad.toml")).unwrap_err();
    assert!(e.to_string().contains("robot.mass_kg"), "{e}");
    let outside = "duration_s = 1.0\n[robot]\ncom_x_m = 0.9\n";
    let e = RobotScenario::parse(outside, Path::new("bad.toml")).unwrap_err();
    assert!(e.to_string().contains("outside the support"), "{e}");
    let late = "duration_s = 1.0\n[robot]\n[[push]]\nstart_s = 0.8\nduration_s = 0.5\npeak_n = 50\nrise_s = 0.01\n";
    let e = RobotScenario::parse(late, Path::new("bad.toml")).unwrap_err();
    assert!(e.to_string().contains("push[0].duration_s"), "{e}");
    let ramps = "duration_s = 2.0\n[robot]\n[[person]]\nstart_s = 0.1\nduration_s = 1.0\nspeed_m_s = 1\nramp_s = 0.6\n";
    let e = RobotScenario::parse(ramps, Path::new("bad.toml")).unwrap_err();
    assert!(e.to_string().contains("person[0].ramp_s"), "{e}");
    let release = "duration_s = 1.0\n[robot]\n[[person]]\nstart_s = 0.1\nduration_s = 0.8\nspeed_m_s = 1\nramp_s = 0.1\n";
    let e = RobotScenario::parse(release, Path::new("bad.toml")).unwrap_err();
    assert!(
        e.to_string().contains("person[0].duration_s"),
        "let go after the run: {e}"
    );
    let drive = "duration_s = 1.0\n[robot.drive]\nno_such_key = 1\n";
    let e = RobotScenario::parse(drive, Path::new("bad.toml")).unwrap_err();
    assert!(e.to_string().contains("robot.drive"), "{e}");
}

#[test]
fn the_truth_says_when_a_tyre_slides() {
    let push = |peak: f64| {
        format!(
            "[[push]]\nstart_s = 0.2\nduration_s = 0.6\npeak_n = {peak}\nrise_s = 0.05\nangle_deg = 90\npoint_x_m = 0.0\n"
        )
    };
    // 80 N across a standing 80 kg robot on a grippy floor: well inside the grip.
    let (_, held) = run(&scenario(1.0, "friction_coefficient = 0.8", &push(80.0)));
    let held_most = held
        .iter()
        .map(|x| x.platform.traction_used)
        .fold(0.0f32, f32::max);
    assert!(
        held_most > 0.05 && held_most < 0.7,
        "80 N used {held_most} of the grip"
    );
    // 220 N across a 40 kg robot on a slippery floor: the tyres slide and it moves away.
    let (_, slid) = run(&scenario(
        1.0,
        "mass_kg = 40\nfriction_coefficient = 0.3",
        &push(220.0),
    ));
    let most = slid
        .iter()
        .map(|x| x.platform.traction_used)
        .fold(0.0f32, f32::max);
    assert_eq!(most, 1.0, "220 N on 40 kg at μ 0.3 slides");
    assert!(slid.last().unwrap().platform.pose_y_m > 0.1);
    eprintln!("traction used: 80 N on 80 kg {held_most:.3}; 220 N on 40 kg at μ 0.3 {most:.3}");
}

/// Driving, turning, two pushes at angles off the centre of mass and a person walking; the
/// robot's IMU keys `imu`.
fn pushed_and_turning(imu: &str) -> RobotScenario {
    scenario(
        2.0,
        &format!("mass_kg = 90\ncom_x_m = 0.04\n{imu}"),
        r#"
[motion]
speed_m_s = 1.0
heading_deg = 30
yaw_rate_rad_s = 0.3
[[push]]
start_s = 0.2
duration_s = 1.0
peak_n = 150
rise_s = 0.05
angle_deg = 120
point_y_m = 0.2
[[push]]
start_s = 0.5
duration_s = 1.0
peak_n = 90
rise_s = 0.05
angle_deg = -45
[[person]]
start_s = 0.3
duration_s = 1.2
speed_m_s = 1.5
ramp_s = 0.3
angle_deg = 60
turn_rate_rad_s = 0.5
point_y_m = -0.2
"#,
    )
}

#[test]
fn the_imu_reads_the_platforms_acceleration_and_yaw_rate() {
    // A noise-free IMU: its acceleration, turned into the world frame by the heading and
    // integrated, is the centre of mass's change of velocity; its yaw rate the heading's.
    let s = pushed_and_turning("imu_noise_m_s2 = 0\nimu_gyro_noise_rad_s = 0\nimu_bias_m_s2 = 0");
    let mut sim = s.simulation(0).unwrap();
    let (v0, _) = sim.com_velocity();
    let dt = 1e-3;
    let (mut dv, mut yaw, mut heading) = ([0.0; 2], 0.0, 0.0);
    while let Some(x) = sim.next_sample() {
        // The sample's mean heading: the end of the previous sample and of this one.
        let end = f64::from(x.platform.yaw_rad);
        let (sin, cos) = (0.5 * (heading + end)).sin_cos();
        heading = end;
        let a = [f64::from(x.imu.accel_x_m_s2), f64::from(x.imu.accel_y_m_s2)];
        dv[0] += dt * (cos * a[0] - sin * a[1]);
        dv[1] += dt * (sin * a[0] + cos * a[1]);
        yaw += dt * f64::from(x.imu.yaw_rate_rad_s);
    }
    let (v1, _) = sim.com_velocity();
    for k in 0..2 {
        let want = v1[k] - v0[k];
        eprintln!("axis {k}: Δv {want:.5} m/s, ∫a dt {:.5} m/s", dv[k]);
        assert!(
            (dv[k] - want).abs() <= 0.01 * want.abs().max(0.1),
            "axis {k}: Δv {want}, ∫a dt {}",
            dv[k]
        );
    }
    assert!(
        (yaw - heading).abs() <= 1e-3 * heading.abs().max(0.1),
        "∫ω dt {yaw}, yaw {heading}"
    );
}

#[test]
fn the_imus_noise_and_bias_are_as_drawn_and_change_nothing_else() {
    let clean = run(&pushed_and_turning(
        "imu_noise_m_s2 = 0\nimu_gyro_noise_rad_s = 0\nimu_bias_m_s2 = 0",
    ))
    .1;
    let (sim, noisy) = run(&pushed_and_turning(
        "imu_noise_m_s2 = 0.5\nimu_gyro_noise_rad_s = 0.02\nimu_bias_m_s2 = 0.2",
    ));
    let drawn = sim.run_parameters().imu;
    assert!(drawn.accel_bias_x_m_s2.abs() <= 0.2 && drawn.accel_bias_y_m_s2.abs() <= 0.2);
    assert_ne!(drawn.accel_bias_x_m_s2, drawn.accel_bias_y_m_s2);
    let error = |f: fn(&RobotSample) -> f32| -> (f64, f64) {
        let e: Vec<f64> = noisy
            .iter()
            .zip(&clean)
            .map(|(n, c)| f64::from(f(n)) - f64::from(f(c)))
            .collect();
        let m = mean(e.iter().copied());
        (m, mean(e.iter().map(|x| (x - m) * (x - m))).sqrt())
    };
    let (bias_x, noise_x) = error(|x| x.imu.accel_x_m_s2);
    let (bias_y, noise_y) = error(|x| x.imu.accel_y_m_s2);
    let (bias_w, noise_w) = error(|x| x.imu.yaw_rate_rad_s);
    eprintln!(
        "bias {bias_x:.4} {bias_y:.4} m/s², noise {noise_x:.4} {noise_y:.4} m/s², gyro {bias_w:.5} / {noise_w:.5} rad/s"
    );
    // 2000 samples: the noise's σ within 5 %, the bias within 4 σ/√n.
    for (bias, want, noise, sigma) in [
        (bias_x, drawn.accel_bias_x_m_s2, noise_x, 0.5),
        (bias_y, drawn.accel_bias_y_m_s2, noise_y, 0.5),
        (bias_w, 0.0, noise_w, 0.02),
    ] {
        assert!(
            (noise - sigma).abs() <= 0.05 * sigma,
            "noise {noise}, σ {sigma}"
        );
        assert!((bias - want).abs() <= 4.0 * sigma / (noisy.len() as f64).sqrt());
    }
    // The IMU has random streams of its own: the motors and the truth are the same bits.
    for (k, (n, c)) in noisy.iter().zip(&clean).enumerate() {
        assert!(
            n.channels
                .iter()
                .zip(&c.channels)
                .all(|(a, b)| a.same_bits(b)),
            "sample {k}"
        );
        assert_eq!(n.platform, c.platform, "sample {k}");
    }
}
