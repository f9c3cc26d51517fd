//! Validation of the FOC PMSM drive: the plant against gym-electric-motor (a committed
//! fixture, `drive-sim/validation/gem_pmsm.py`), its energy balance, and the closed loop's
//! torque balance, speed tracking and fidelities.

use std::path::Path;

use drive_sim::foc::{DriveKind, FocParams, Pmsm};
use drive_sim::{DriveParams, Sample, Scenario};
use pushsense_shared::motor_flags;

mod support;
use support::{Channel, assert_fidelities_agree, window};

/// A hub motor behind a FOC drive (single-motor scenarios' `[drive]` tables).
const HUB: &str = "[drive]\nkind = \"foc\"\npole_pairs = 15\nphase_resistance_ohm = 0.2\n\
    flux_linkage_wb = 0.023\nrotor_inertia_kg_m2 = 0.01\npwm_hz = 25000\ncontrol_hz = 10000\n\
    wheel_radius_m = 0.0826\ngear_ratio = 1.0\nreflected_mass_kg = 20\n\
    [drive.foc]\ncurrent_limit_a = 20\ncurrent_bandwidth_hz = 200\nspeed_kp_a_per_rpm = 1.0\nspeed_ki_a_per_rpm_s = 5.0\n\
    [friction]\nnoise_std_nm = 0.0\n";

fn run(text: &str) -> Vec<Sample> {
    let s = Scenario::parse(&format!("{text}\n{HUB}"), Path::new("foc.toml")).expect("valid");
    let mut sim = s.simulation(0).unwrap();
    std::iter::from_fn(|| sim.next_sample()).collect()
}

#[test]
fn the_speed_loop_tracks_the_reference_and_a_push_raises_i_q_by_the_torque_balance() {
    let psi = 0.023;
    let kt = 1.5 * 15.0 * psi;
    for fidelity in ["averaged", "switching"] {
        let s = run(&format!(
            "duration_s = 2.5\nfidelity = \"{fidelity}\"\n[speed]\ninitial_rpm = 100\n\
             [[push]]\nstart_s = 0.5\nduration_s = 2.0\npeak_n = 60\nrise_s = 0.05\n"
        ));
        let before = window(&s, 200, 500, |x| x.speed_rpm);
        let held = window(&s, 1900, 2450, |x| x.speed_rpm);
        let i0 = window(&s, 200, 500, |x| x.motor_current_a);
        let i1 = window(&s, 1900, 2450, |x| x.motor_current_a);
        let torque = window(&s, 1900, 2450, |x| x.load_torque_nm)
            - window(&s, 200, 500, |x| x.load_torque_nm);
        let predicted = torque / kt;
        println!(
            "{fidelity}: speed {before:.2} / {held:.2} rpm, Δi_q {:.3} A vs T/K_t {predicted:.3} A",
            i1 - i0
        );
        // The hub motor's Hall sensors (90 counts a turn) leave a ±1 rpm ripple on the PLL.
        for v in [before, held] {
            assert!((v / 100.0 - 1.0).abs() < 0.01, "{fidelity}: {v} rpm");
        }
        assert!(
            ((i1 - i0) / predicted - 1.0).abs() < 0.02,
            "{fidelity}: i_q rose by {} A, the torque balance says {predicted} A",
            i1 - i0
        );
        // The bus: a battery near its open-circuit voltage, carrying the shaft power.
        let v_bus = window(&s, 1900, 2450, |x| x.dc_voltage_v);
        let i_bus = window(&s, 1900, 2450, |x| x.dc_current_a);
        let shaft_w = (torque + window(&s, 200, 500, |x| x.load_torque_nm))
            * held
            * (core::f64::consts::TAU / 60.0);
        let copper_w = 1.5 * 0.2 * i1 * i1;
        assert!((30.0..42.0).contains(&v_bus), "{v_bus} V");
        let bus_w = v_bus * i_bus;
        assert!(
            (bus_w / (shaft_w + copper_w) - 1.0).abs() < 0.02,
            "{fidelity}: bus {bus_w} W, shaft + copper {} W",
            shaft_w + copper_w
        );
    }
}

#[test]
fn averaged_and_switching_agree_on_100_ms_means() {
    let text = "duration_s = 1.0\n[speed]\ninitial_rpm = 80\nsteps = [{ t_s = 0.2, rpm = 140, ramp_s = 0.3 }]\n\
        [[push]]\nstart_s = 0.6\nduration_s = 0.3\npeak_n = 80\nrise_s = 0.05\n";
    let sw = run(&format!("fidelity = \"switching\"\n{text}"));
    let av = run(&format!("fidelity = \"averaged\"\n{text}"));
    let channels: [(&str, Channel); 4] = [
        ("dc_current_a", |x| x.dc_current_a),
        ("dc_voltage_v", |x| x.dc_voltage_v),
        ("speed_rpm", |x| x.speed_rpm),
        ("motor_current_a", |x| x.motor_current_a),
    ];
    assert_fidelities_agree(&sw, &av, &channels, 0.02);
}

/// The fixture's motor: salient (L_d 0.30, L_q 0.45 mH), 5 pole pairs, J 5e-4 kg·m².
fn gem_motor() -> DriveParams {
    DriveParams {
        kind: DriveKind::Foc,
        pole_pairs: 5,
        phase_resistance_ohm: 0.12,
        flux_linkage_wb: 0.025,
        rotor_inertia_kg_m2: 5e-4,
        foc: FocParams {
            d_inductance_h: 0.30e-3,
            q_inductance_h: 0.45e-3,
            ..FocParams::default()
        },
        ..DriveParams::default()
    }
}

/// One row of the gym-electric-motor fixture.
struct GemRow {
    u_abc: [f64; 3],
    i_d: f64,
    i_q: f64,
    omega: f64,
    torque: f64,
    epsilon: f64,
}

fn gem_fixture() -> Vec<GemRow> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/gem_pmsm.csv");
    let text = std::fs::read_to_string(&path).expect("the committed fixture");
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("t_s,u_a_v,u_b_v,u_c_v,i_d_a,i_q_a,omega_rad_s,torque_nm,epsilon_rad")
    );
    lines
        .enumerate()
        .map(|(n, line)| {
            let x: Vec<f64> = line
                .split(',')
                .map(|v| {
                    v.parse()
                        .unwrap_or_else(|e| panic!("line {}: {v}: {e}", n + 2))
                })
                .collect();
            assert_eq!(x.len(), 9, "line {}", n + 2);
            GemRow {
                u_abc: [x[1], x[2], x[3]],
                i_d: x[4],
                i_q: x[5],
                omega: x[6],
                torque: x[7],
                epsilon: x[8],
            }
        })
        .collect()
}

/// drive-sim's PMSM against gym-electric-motor 3.0.3 (`drive-sim/validation/gem_pmsm.py`):
/// the same salient motor and viscous load, the same voltages — GEM holds each 20 µs step's
/// voltage in the rotor frame (the abc voltages turned into dq at the step's starting angle),
/// so the test does too, over 20 steps of 1 µs — and i_d, i_q, speed and torque compared at
/// every 20 µs row after the first millisecond.
#[test]
fn the_pmsm_matches_gym_electric_motor() {
    let rows = gem_fixture();
    assert_eq!(rows.len(), 7500);
    let p = gem_motor();
    // The switching fidelity's step (5 µs), the averaged one's (20 µs), and 1 µs.
    for substeps in [20, 4, 1] {
        compare_with_gem(&rows, &p, substeps);
    }
}

fn compare_with_gem(rows: &[GemRow], p: &DriveParams, substeps: usize) {
    let h = 2e-5 / substeps as f64;
    let mut m = Pmsm::new(p, h, 2e-4, 0.0);
    let sqrt3 = 3f64.sqrt();
    // Per column: sum of squared errors, sum of squares of the reference.
    let mut sums = [[0.0f64; 2]; 4];
    let mut worst_angle: f64 = 0.0;
    for k in 0..rows.len() - 1 {
        let row = &rows[k];
        let [a, b, c] = row.u_abc;
        let (u_alpha, u_beta) = ((2.0 * a - b - c) / 3.0, (b - c) / sqrt3);
        let (s, co) = row.epsilon.sin_cos();
        let (u_d, u_q) = (co * u_alpha + s * u_beta, -s * u_alpha + co * u_beta);
        for _ in 0..substeps {
            let theta = m.electrical_angle_rad() + 0.5 * 5.0 * m.speed_rad_s * h;
            let (s, c) = theta.sin_cos();
            m.step(c * u_d - s * u_q, s * u_d + c * u_q, 0.0);
        }
        let next = &rows[k + 1];
        if (k + 1) as f64 * 2e-5 < 1e-3 {
            continue;
        }
        let pairs = [
            (m.i_d_a, next.i_d),
            (m.i_q_a, next.i_q),
            (m.speed_rad_s, next.omega),
            (m.torque_nm(), next.torque),
        ];
        for (sum, (ours, gem)) in sums.iter_mut().zip(pairs) {
            sum[0] += (ours - gem) * (ours - gem);
            sum[1] += gem * gem;
        }
        let d = m.electrical_angle_rad() - next.epsilon;
        worst_angle = worst_angle.max(d.sin().atan2(d.cos()).abs());
    }
    for (name, [err, reference]) in ["i_d", "i_q", "speed", "torque"].iter().zip(sums) {
        let relative = (err / reference).sqrt();
        println!("step {h:.0e} s: {name}: RMS error / RMS value = {relative:.2e}");
        // The bound is 1 %; the second-order integrator is at 6e-5 at 20 µs.
        assert!(relative < 1e-3, "step {h} s: {name}: {relative}");
    }
    println!("step {h:.0e} s: electrical angle: worst error {worst_angle:.2e} rad");
    assert!(worst_angle < 1e-3, "step {h} s: {worst_angle} rad");
}

/// The plant alone, driven by rotating stator voltages: the electrical energy in is the
/// copper loss plus the mechanical energy out plus the change of stored energy.
#[test]
fn the_pmsm_conserves_energy() {
    let p = gem_motor();
    let h = 2e-6;
    let mut m = Pmsm::new(&p, h, 2e-4, 1e-6);
    let e0 = m.stored_energy_j(&p);
    let (mut e_in, mut copper, mut out) = (0.0, 0.0, 0.0);
    for k in 0..100_000 {
        let t = k as f64 * h;
        // A voltage vector at 0.2 rad ahead of the rotor's d axis + 90°, 8 V.
        let theta = m.electrical_angle_rad() + core::f64::consts::FRAC_PI_2 + 0.2;
        let (s, c) = theta.sin_cos();
        let amp = 8.0 * (1.0 - (-t / 0.01).exp());
        let w = m.step(amp * c, amp * s, 0.05);
        e_in += w.electrical_w * h;
        copper += w.copper_w * h;
        out += w.load_w * h;
    }
    let stored = m.stored_energy_j(&p) - e0;
    let err = (e_in - copper - out - stored) / e_in;
    println!(
        "energy: in {e_in:.4} J, copper {copper:.4}, load {out:.4}, stored {stored:.4}: {err:.2e}"
    );
    assert!(m.speed_rad_s > 50.0, "{}", m.speed_rad_s);
    assert!(out > 0.1 * e_in && copper > 0.01 * e_in);
    assert!(err.abs() < 2e-3, "relative error {err}");
}

/// The shipped FOC parameter sets (drive-sim/scenarios/foc-*.toml, robot-foc-mixed.toml)
/// load and run: every channel finite, the bus at the battery's voltage, a push in the run;
/// the FOC drives' samples flagged `FIELD_ORIENTED`, the six-step steer motors' not.
#[test]
fn the_shipped_foc_scenarios_run_on_their_batteries() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios");
    for (name, empty_v) in [("foc-odrive-hub", 30.0), ("foc-vesc-hub", 31.0)] {
        let s = Scenario::load(&dir.join(format!("{name}.toml"))).expect(name);
        for run in 0..3 {
            let mut sim = s.simulation(run).unwrap();
            let flags = motor_flags::SIMULATED | motor_flags::FIELD_ORIENTED;
            assert_eq!(sim.channel_flags(), flags, "{name}");
            let samples: Vec<Sample> = std::iter::from_fn(|| sim.next_sample()).collect();
            assert_eq!(samples.len(), 2000);
            for (k, x) in samples.iter().enumerate() {
                let v = [
                    x.dc_current_a,
                    x.dc_voltage_v,
                    x.speed_rpm,
                    x.motor_current_a,
                ];
                assert!(
                    v.iter().all(|v| v.is_finite()),
                    "{name} run {run} sample {k}"
                );
                assert!(
                    (empty_v - 2.0..=42.0).contains(&x.dc_voltage_v),
                    "{name} run {run} sample {k}: {} V",
                    x.dc_voltage_v
                );
            }
            assert!(samples.iter().any(|x| x.external_force_n > 10.0));
        }
    }
    let robot = drive_sim::robot::scenario::RobotScenario::load(&dir.join("robot-foc-mixed.toml"))
        .expect("robot-foc-mixed");
    let mut sim = robot.simulation(0).unwrap();
    let mut n = 0;
    while let Some(x) = sim.next_sample() {
        for (k, c) in x.channels.iter().enumerate() {
            assert!(c.dc_voltage_v.is_finite() && c.motor_current_a.is_finite());
            let foc = c.flags & motor_flags::FIELD_ORIENTED != 0;
            assert_eq!(
                foc,
                k % 2 == 0,
                "channel {k}: only the drive motors are FOC"
            );
        }
        // Drive motors (even channels) on the 31-42 V battery; the six-step steer motors'
        // buck links below their 48 V supply.
        for c in x.channels.iter().step_by(2) {
            assert!(
                (29.0..=42.0).contains(&c.dc_voltage_v),
                "{} V",
                c.dc_voltage_v
            );
        }
        n += 1;
    }
    assert_eq!(n, 2000);
}

/// Run `run` of `s`, every sample.
fn samples_of(s: &Scenario, run: usize) -> Vec<Sample> {
    let mut sim = s.simulation(run).unwrap();
    std::iter::from_fn(move || sim.next_sample()).collect()
}

/// Asserts that runs `a` and `b` (`what` they are) differ by at most 0.1 % RMS / RMS in each
/// channel a FOC drive reports, and prints each difference.
fn assert_runs_agree(a: &[Sample], b: &[Sample], what: &str) {
    let channels: [(&str, Channel); 4] = [
        ("motor_current_a", |x| x.motor_current_a),
        ("dc_current_a", |x| x.dc_current_a),
        ("dc_voltage_v", |x| x.dc_voltage_v),
        ("speed_rpm", |x| x.speed_rpm),
    ];
    for (channel, f) in channels {
        let err = a
            .iter()
            .zip(b)
            .map(|(x, y)| (f(x) - f(y)).powi(2))
            .sum::<f64>();
        let rms = b.iter().map(|y| f(y).powi(2)).sum::<f64>();
        let relative = (err / rms).sqrt();
        println!("{what} {channel}: RMS difference / RMS {relative:.2e}");
        assert!(relative < 1e-3, "{what} {channel}: {relative}");
    }
}

/// `averaged` takes whole PWM periods (cut at the control periods' edges) by default; its
/// samples match the same runs at a 5 µs step — with the current and
/// encoder quantisation off, which otherwise lets the two closed loops part by an LSB now
/// and then (at 10 µs as much as at 40 µs: a flip, not the integrator's error).
#[test]
fn the_default_averaged_step_matches_a_fine_step() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios");
    for (name, step) in [("foc-odrive-hub", 100e-6), ("foc-vesc-hub", 80e-6)] {
        let mut coarse = Scenario::load(&dir.join(format!("{name}.toml"))).expect(name);
        assert_eq!(coarse.step_s(), step, "{name}");
        coarse.file.drive.foc.current_lsb_a = 0.0;
        coarse.file.drive.foc.encoder_cpr = 1 << 20;
        let mut fine = coarse.clone();
        fine.file.step_s = Some(5e-6);
        for run in 0..4 {
            let (a, b) = (samples_of(&coarse, run), samples_of(&fine, run));
            assert_runs_agree(&a, &b, &format!("{name} run {run}"));
        }
    }
}

#[test]
fn the_default_averaged_step_is_the_pwm_period_in_the_fewest_parts_that_bound_the_turn() {
    use drive_sim::sim::foc_averaged_step_s;
    let mut p = DriveParams {
        kind: DriveKind::Foc,
        pwm_hz: 12_500.0,
        control_hz: 1000.0,
        flux_linkage_wb: 0.023,
        ..DriveParams::default()
    };
    p.foc.battery_full_v = 42.0;
    // VESC: the 80 µs PWM period (the 1 ms control period ends mid-period every other time,
    // and cuts that step in two).
    assert_eq!(foc_averaged_step_s(&p), 80e-6);
    (p.pwm_hz, p.control_hz) = (10_000.0, 10_000.0);
    assert_eq!(foc_averaged_step_s(&p), 100e-6);
    p.pwm_hz = 25_000.0;
    assert_eq!(foc_averaged_step_s(&p), 40e-6);
    // Longer than the longest step: 8 kHz (125 µs) in two.
    p.pwm_hz = 8_000.0;
    assert_eq!(foc_averaged_step_s(&p), 62.5e-6);
    // A fast motor (no-load ω_e = 48 V / (√3 · 5 mWb) = 5543 rad/s): 0.15 rad is 27 µs, so
    // the 100 µs period is cut in four, and 24 kHz (41.7 µs) in two.
    (p.pwm_hz, p.flux_linkage_wb, p.foc.battery_full_v) = (10_000.0, 0.005, 48.0);
    assert_eq!(foc_averaged_step_s(&p), 25e-6);
    p.pwm_hz = 24_000.0;
    assert!((foc_averaged_step_s(&p) - 1.0 / 48_000.0).abs() < 1e-15);
}

/// A FOC drive's control period may end within a step: the step is cut there, the run's
/// samples match the same run at a step that divides every period, and periods that never
/// meet (or meet only after too many steps) are refused by name.
#[test]
fn a_control_period_that_ends_within_a_step_cuts_it() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios");
    let mut cut = Scenario::load(&dir.join("foc-vesc-hub.toml")).expect("vesc");
    cut.file.drive.foc.current_lsb_a = 0.0;
    cut.file.drive.foc.encoder_cpr = 1 << 20;
    let mut whole = cut.clone();
    whole.file.step_s = Some(40e-6);
    let timing = |s: &Scenario| drive_sim::sim::check_timing(&s.run_config(0)).unwrap();
    let t = timing(&cut);
    assert_eq!(
        (t.units_per_step, t.steps_per_pwm, t.steps_per_tick),
        (2, 2, 25),
        "80 µs steps counted in 40 µs units"
    );
    assert_eq!(timing(&whole).units_per_step, 1);
    for run in 0..3 {
        let (a, b) = (samples_of(&cut, run), samples_of(&whole, run));
        assert_runs_agree(&a, &b, &format!("run {run}, 80 µs cut vs 40 µs whole,"));
        // Interleaved pairs (as `generate` runs them) give the same samples.
        let (mut x, mut y) = (
            cut.simulation(run).unwrap(),
            cut.simulation(run + 1).unwrap(),
        );
        let mut k = 0;
        while let (Some(s), Some(_)) = drive_sim::Simulation::next_sample_pair(&mut x, &mut y) {
            assert_eq!(s, a[k], "run {run} sample {k}");
            k += 1;
        }
        assert_eq!(k, a.len());
    }
    // 1.00003 ms against 40 µs steps: 25.00075 steps, no part down to 1/1000 of a step.
    let mut odd = cut.clone();
    odd.file.step_s = Some(40e-6);
    odd.file.drive.control_hz = 1e3 / 1.00003;
    odd.file.sample_rate_hz = odd.file.drive.control_hz;
    let err = drive_sim::sim::check_timing(&odd.run_config(0)).unwrap_err();
    assert!(err.to_string().contains("nor of a part of it"), "{err}");
    // 10 µs steps and 1.00001 ms: in 10 ns units 8000 a PWM period and 100001 a control
    // period, which repeat after 800008000 units, some 808000 steps.
    odd.file.step_s = Some(10e-6);
    odd.file.drive.control_hz = 1e3 / 1.00001;
    odd.file.sample_rate_hz = odd.file.drive.control_hz;
    let err = drive_sim::sim::check_timing(&odd.run_config(0)).unwrap_err();
    assert!(err.to_string().contains("repeat only after"), "{err}");
}
