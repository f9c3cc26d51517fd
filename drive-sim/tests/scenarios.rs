//! Scenario files: the shipped cases parse, bad files are refused naming the key and file,
//! and random scenarios in the documented ranges never produce NaN or infinity.

use std::path::Path;

use drive_sim::{Fidelity, Scenario, ScenarioError};
use proptest::prelude::*;

const GOOD: &str = r#"
duration_s = 1.0
sample_rate_hz = 1000
fidelity = "switching"
seed = 7
[speed]
initial_rpm = 350
steps = [ { t_s = 0.3, rpm = 550 } ]
[[push]]
start_s = 0.5
duration_s = 0.25
peak_n = 80.0
rise_s = 0.02
[friction]
linear_nm_per_rad_s = 0.001
quadratic_nm_per_rad_s2 = 0.0
noise_std_nm = 0.0
[label]
include_noise = false
"#;

fn refused(text: &str) -> String {
    match Scenario::parse(text, Path::new("bad/scenario.toml")) {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e) => {
            let msg = e.to_string();
            assert!(msg.contains("bad/scenario.toml"), "no file name in: {msg}");
            msg
        }
    }
}

#[test]
fn the_issue_example_and_the_six_cases_parse() {
    let s = Scenario::parse(GOOD, Path::new("good.toml")).unwrap();
    assert_eq!(s.samples_per_run(), 1000);
    let runs: Vec<usize> = (1..=6)
        .map(|n| Scenario::case(n).unwrap().file.runs)
        .collect();
    assert_eq!(runs, [2074, 2079, 2541, 1573, 4961, 4904]);
    assert_eq!(runs.iter().sum::<usize>(), 18_132);
    for n in 1..=6 {
        let c = Scenario::case(n).unwrap();
        assert_eq!(c.file.label.include_noise, n % 2 == 0, "case {n}");
        assert_eq!(c.file.fidelity, Fidelity::Switching);
    }
    assert!(matches!(
        Scenario::case(7),
        Err(ScenarioError::UnknownCase(7))
    ));
}

#[test]
fn an_unknown_key_is_named() {
    let msg = refused(&GOOD.replace("seed = 7", "seed = 7\nsped = 3"));
    assert!(msg.contains("sped"), "{msg}");
    let msg = refused(&GOOD.replace("rise_s = 0.02", "rise_s = 0.02\npeak_nn = 3"));
    assert!(msg.contains("peak_nn"), "{msg}");
    let msg = refused(&GOOD.replace("initial_rpm = 350", "initial_rpm = { min = 1, mx = 2 }"));
    assert!(msg.contains("mx"), "{msg}");
}

#[test]
fn a_negative_duration_is_named() {
    let msg = refused(&GOOD.replace("duration_s = 1.0", "duration_s = -1.0"));
    assert!(msg.contains("`duration_s`"), "{msg}");
    let msg = refused(&GOOD.replace("duration_s = 0.25", "duration_s = -0.25"));
    assert!(msg.contains("`push[0].duration_s`"), "{msg}");
}

#[test]
fn nan_is_named() {
    let msg = refused(&GOOD.replace("peak_n = 80.0", "peak_n = nan"));
    assert!(
        msg.contains("`push[0].peak_n`") && msg.contains("finite"),
        "{msg}"
    );
    let msg = refused(&GOOD.replace(
        "initial_rpm = 350",
        "initial_rpm = { min = 300, max = inf }",
    ));
    assert!(msg.contains("`speed.initial_rpm.max`"), "{msg}");
}

#[test]
fn a_push_beyond_the_run_is_named() {
    let msg = refused(&GOOD.replace("start_s = 0.5", "start_s = 0.9"));
    assert!(
        msg.contains("`push[0].duration_s`") && msg.contains("after"),
        "{msg}"
    );
    let msg = refused(&GOOD.replace("start_s = 0.5", "start_s = { min = 0.5, max = 0.8 }"));
    assert!(msg.contains("push[0]"), "{msg}");
}

#[test]
fn an_empty_range_is_named() {
    let msg = refused(&GOOD.replace(
        "initial_rpm = 350",
        "initial_rpm = { min = 400, max = 300 }",
    ));
    assert!(
        msg.contains("`speed.initial_rpm`") && msg.contains("empty range"),
        "{msg}"
    );
}

#[test]
fn other_inconsistencies_are_named() {
    let msg = refused(&GOOD.replace("rise_s = 0.02", "rise_s = 0.2"));
    assert!(msg.contains("`push[0].rise_s`"), "{msg}");
    let msg = refused(&GOOD.replace("seed = 7", "seed = 7\nstep_s = 3e-6"));
    assert!(
        msg.contains("`step_s`") && msg.contains("whole multiple"),
        "{msg}"
    );
    let msg = refused(&format!("{GOOD}\n[drive]\nphase_resistance_ohm = -1.0\n"));
    assert!(msg.contains("`drive.phase_resistance_ohm`"), "{msg}");
    let msg = refused(&GOOD.replace("[label]", "[label]\nnoise = 1"));
    assert!(msg.contains("noise"), "{msg}");
    let msg = refused("duration_s = 1.0\n");
    assert!(msg.contains("speed"), "{msg}");
}

#[test]
fn ranges_are_drawn_within_bounds_and_reproducibly() {
    let c = Scenario::case(5).unwrap();
    for k in 0..200 {
        let (a, _) = c.draw_run(k);
        let (b, _) = c.draw_run(k);
        assert_eq!(a, b);
        assert!((300.0..=400.0).contains(&a.initial_rpm));
        assert!((500.0..=600.0).contains(&a.speed_steps[0].rpm));
        assert!((0.125..=0.875).contains(&a.pushes[0].start_s));
        assert!((60.0..=100.0).contains(&a.pushes[0].peak_n));
        assert!(a.pushes[0].start_s + a.pushes[0].duration_s <= 1.0);
    }
    assert_ne!(c.draw_run(0).0.initial_rpm, c.draw_run(1).0.initial_rpm);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    /// Anywhere in the documented ranges, every sample of every channel is finite.
    #[test]
    fn random_scenarios_stay_finite(
        averaged in any::<bool>(),
        rpm0 in 0.0..3000.0f64,
        rpm1 in 0.0..3000.0f64,
        t_step in 0.0..0.2f64,
        start in 0.0..0.1f64,
        peak in -400.0..400.0f64,
        rise in 0.0..0.05f64,
        linear in 0.0..0.1f64,
        quadratic in 0.0..1e-3f64,
        noise in 0.0..2.0f64,
        bandwidth in 0.0..5000.0f64,
        mass in 0.0..100.0f64,
        seed in any::<u64>(),
    ) {
        let fidelity = if averaged { "averaged" } else { "switching" };
        let text = format!(
            "duration_s = 0.2\nfidelity = \"{fidelity}\"\nseed = {seed}\n\
             [speed]\ninitial_rpm = {rpm0}\nsteps = [{{ t_s = {t_step}, rpm = {rpm1} }}]\n\
             [[push]]\nstart_s = {start}\nduration_s = 0.1\npeak_n = {peak}\nrise_s = {rise}\n\
             [friction]\nlinear_nm_per_rad_s = {linear}\nquadratic_nm_per_rad_s2 = {quadratic}\n\
             noise_std_nm = {noise}\nnoise_bandwidth_hz = {bandwidth}\n\
             [label]\ninclude_noise = true\n[drive]\nreflected_mass_kg = {mass}\n"
        );
        let s = Scenario::parse(&text, Path::new("prop.toml")).unwrap();
        let mut sim = s.simulation(0).unwrap();
        let mut n = 0;
        while let Some(x) = sim.next_sample() {
            use pushsense_shared::dataset::{input_row, truth_row};
            for v in input_row(&x.channel(0)).iter().chain(&truth_row(&x.truth())) {
                prop_assert!(v.is_finite(), "sample {n}: {x:?}\n{text}");
            }
            n += 1;
        }
        prop_assert_eq!(n, 200);
    }
}

#[test]
fn a_ramp_moves_the_reference_linearly_and_a_step_still_jumps() {
    use drive_sim::sim::speed_reference_rpm;
    use pushsense_shared::dataset::SpeedStep;
    let steps = [
        SpeedStep {
            t_s: 0.2,
            rpm: 1000.0,
            ramp_s: 0.4,
        },
        // Starts mid-ramp (at 800 rpm) and steps.
        SpeedStep {
            t_s: 0.5,
            rpm: 300.0,
            ramp_s: 0.0,
        },
        SpeedStep {
            t_s: 0.7,
            rpm: 0.0,
            ramp_s: 0.1,
        },
    ];
    let at = |t: f64| speed_reference_rpm(200.0, &steps, t);
    assert_eq!(at(0.0), 200.0);
    assert_eq!(at(0.2), 200.0);
    assert!((at(0.3) - 400.0).abs() < 1e-9);
    assert!((at(0.45) - 700.0).abs() < 1e-9);
    assert_eq!(at(0.5), 300.0);
    assert!((at(0.75) - 150.0).abs() < 1e-9);
    assert_eq!(at(0.8), 0.0);
    assert_eq!(at(5.0), 0.0);
}

#[test]
fn the_simulated_speed_follows_a_ramp() {
    let text = r#"
duration_s = 1.0
fidelity = "averaged"
[speed]
initial_rpm = 500
steps = [ { t_s = 0.2, rpm = 1500, ramp_s = 0.5 } ]
[friction]
noise_std_nm = 0.0
"#;
    let s = Scenario::parse(text, Path::new("ramp.toml")).unwrap();
    assert_eq!(s.draw_run(0).0.speed_steps[0].ramp_s, 0.5);
    let speeds: Vec<f64> = std::iter::from_fn({
        let mut sim = s.simulation(0).unwrap();
        move || sim.next_sample().map(|x| x.speed_rpm)
    })
    .collect();
    // Halfway up the ramp (t = 0.45 s) the speed is near 1000 rpm, not at either end.
    assert!((speeds[450] - 1000.0).abs() < 60.0, "{}", speeds[450]);
    assert!((speeds[990] - 1500.0).abs() < 30.0, "{}", speeds[990]);
    let refused = refused(&text.replace("ramp_s = 0.5", "ramp_s = -1"));
    assert!(refused.contains("speed.steps[0].ramp_s"), "{refused}");
}
