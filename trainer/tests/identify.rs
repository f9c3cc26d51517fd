//! Friction identification against drive-sim: the least squares recovers the friction
//! coefficients the simulator was run with, and its table loads in the runtime; on a heavy
//! drive a term the data pull negative is held at zero (the fit is non-negative).

use std::path::Path;

use drive_sim::Scenario;
use pushsense_shared::observer_table;
use trainer::identify::{DEFAULT_SCENARIO, DEFAULT_TERMS, Term, identify_scenario};

mod common;

fn relative_error(got: f64, want: f64) -> f64 {
    (got - want).abs() / want
}

/// The default experiment with the friction coefficients replaced.
fn experiment(linear: f64, quadratic: f64, seed: u64) -> Scenario {
    let text = DEFAULT_SCENARIO
        .replace(
            "linear_nm_per_rad_s = 0.001",
            &format!("linear_nm_per_rad_s = {linear}"),
        )
        .replace(
            "quadratic_nm_per_rad_s2 = 2e-5",
            &format!("quadratic_nm_per_rad_s2 = {quadratic}"),
        )
        .replace("seed = 8008", &format!("seed = {seed}"));
    let s = Scenario::parse(&text, Path::new("identify-test.toml")).unwrap();
    assert_eq!(s.file.friction.linear_nm_per_rad_s.lo(), linear);
    assert_eq!(s.file.friction.quadratic_nm_per_rad_s2.lo(), quadratic);
    s
}

#[test]
fn recovers_drive_sim_friction_within_5_percent() {
    // The case files' friction and a different one (3× viscous, half the drag), each with the
    // cases' noise torque (0.2 N·m std), on seeds the shipped table was not identified on.
    for (linear, quadratic, seed) in [(1e-3, 2e-5, 11), (3e-3, 1e-5, 12)] {
        let id = identify_scenario(&experiment(linear, quadratic, seed), 256, 2, &DEFAULT_TERMS)
            .unwrap();
        let e_lin = relative_error(id.linear_nm_per_rad_s, linear);
        let e_quad = relative_error(id.quadratic_nm_per_rad_s2, quadratic);
        eprintln!(
            "linear {:.4e} (true {linear:.1e}, {:.1} %), quadratic {:.4e} (true {quadratic:.1e}, \
             {:.1} %), residual {:.3} N·m, condition {:.1}",
            id.linear_nm_per_rad_s,
            e_lin * 100.0,
            id.quadratic_nm_per_rad_s2,
            e_quad * 100.0,
            id.residual_rms_nm,
            id.condition_number
        );
        assert!(
            e_lin <= 0.05,
            "linear friction off by {:.1} %",
            e_lin * 100.0
        );
        assert!(
            e_quad <= 0.05,
            "quadratic friction off by {:.1} %",
            e_quad * 100.0
        );
        // The residual is the noise torque (0.2 N·m), not a misfit.
        assert!(id.residual_rms_nm < 0.25, "{}", id.residual_rms_nm);
        assert!(id.condition_number > 1.0 && id.condition_number < 100.0);
    }
}

#[test]
fn fitting_the_inertia_too_stays_close() {
    let id = identify_scenario(
        &experiment(1e-3, 2e-5, 13),
        128,
        2,
        &[Term::Inertia, Term::Linear, Term::Quadratic],
    )
    .unwrap();
    // The inertia absorbs the torque ripple of the speed steps (a few percent high).
    assert!(
        relative_error(id.inertia_kg_m2, 5e-4) < 0.15,
        "{}",
        id.inertia_kg_m2
    );
    assert!(relative_error(id.linear_nm_per_rad_s, 1e-3) < 0.1);
    assert!(relative_error(id.quadratic_nm_per_rad_s2, 2e-5) < 0.05);
}

#[test]
fn a_constant_speed_experiment_is_ill_conditioned() {
    // One speed cannot tell Coulomb from viscous friction: only the speed ripple separates
    // the columns, and the condition number says so (the default experiment's is about 8).
    let text = DEFAULT_SCENARIO
        .replace(
            "initial_rpm = { min = 150, max = 2400 }",
            "initial_rpm = 500",
        )
        .replace("rpm = { min = 150, max = 2400 }", "rpm = 500");
    let s = Scenario::parse(&text, Path::new("constant.toml")).unwrap();
    let id = identify_scenario(&s, 2, 1, &[Term::Coulomb, Term::Linear]).unwrap();
    assert!(id.condition_number > 100.0, "{}", id.condition_number);
    let varied = identify_scenario(&experiment(1e-3, 2e-5, 15), 2, 1, &DEFAULT_TERMS).unwrap();
    assert!(
        varied.condition_number < 20.0,
        "{}",
        varied.condition_number
    );
}

#[test]
fn an_experiment_with_pushes_is_refused() {
    let s = Scenario::case(1).unwrap();
    let err = identify_scenario(&s, 1, 1, &DEFAULT_TERMS).unwrap_err();
    assert!(err.to_string().contains("push-free"), "{err}");
}

#[test]
fn the_table_round_trips_and_the_shipped_one_is_current() {
    let id = identify_scenario(&experiment(1e-3, 2e-5, 14), 4, 1, &DEFAULT_TERMS).unwrap();
    let bytes = id.table(0.005, "test").unwrap();
    let t = observer_table::decode(&bytes).unwrap();
    assert_eq!(
        t.body.friction.linear_nm_per_rad_s,
        id.linear_nm_per_rad_s as f32
    );
    assert_eq!(t.body.filter.time_constant_s, 0.005);
    // The shipped default is what `trainer identify` writes from the embedded experiment.
    let shipped = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../models/dob/default.psdob"
    ))
    .unwrap();
    let shipped = observer_table::decode(&shipped).unwrap();
    let scenario =
        Scenario::parse(DEFAULT_SCENARIO, Path::new("models/dob/identify.toml")).unwrap();
    let again = identify_scenario(&scenario, scenario.file.runs, 2, &DEFAULT_TERMS).unwrap();
    assert_eq!(
        shipped.body.friction.linear_nm_per_rad_s,
        again.linear_nm_per_rad_s as f32
    );
    assert_eq!(
        shipped.body.friction.quadratic_nm_per_rad_s2,
        again.quadratic_nm_per_rad_s2 as f32
    );
}

#[test]
fn a_heavy_drive_fitted_for_inertia_and_friction_holds_the_viscous_term_at_zero() {
    // 30 kg of robot reflected onto the wheel: J = 0.0005 + 30 · 0.05² = 0.0755 kg·m².
    // Fitting the inertia with viscous and quadratic friction, the unconstrained optimum
    // makes the viscous term negative (the inertia's torque steps pull it below zero), which
    // no observer table accepts; the non-negative fit holds it at zero and says so.
    let text = format!("{DEFAULT_SCENARIO}\n[drive]\nreflected_mass_kg = 30.0\n");
    let s = Scenario::parse(&text, Path::new("heavy.toml")).unwrap();
    let terms = [Term::Inertia, Term::Linear, Term::Quadratic];
    let id = identify_scenario(&s, 32, 2, &terms).unwrap();
    assert_eq!(id.pinned_at_zero, [Term::Linear], "{id:?}");
    assert_eq!(id.linear_nm_per_rad_s, 0.0);
    assert!(relative_error(id.inertia_kg_m2, 0.0755) < 0.05, "{id:?}");
    assert!(
        relative_error(id.quadratic_nm_per_rad_s2, 2e-5) < 0.1,
        "{id:?}"
    );
    // Its table is accepted (a negative term was refused).
    let bytes = id.table(0.002, "test").unwrap();
    assert!(observer_table::decode(&bytes).is_ok());
}

#[test]
fn a_push_free_dataset_identifies_as_its_simulation_does_and_a_pushed_one_is_named() {
    use std::sync::atomic::AtomicBool;
    use trainer::identify::identify_datasets;
    let dir = std::env::temp_dir().join(format!("pushsense-identify-data-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let never = AtomicBool::new(false);
    let generate = |scenario: &Scenario, name: &str| {
        let out = dir.join(name);
        let options = drive_sim::dataset::GenerateOptions {
            scenario,
            runs: 4,
            jobs: 2,
            out: &out,
        };
        drive_sim::dataset::generate(&options, &never, &|| {}).unwrap();
        out
    };
    let quiet = experiment(1e-3, 2e-5, 17);
    let data = generate(&quiet, "quiet");
    let from_data = identify_datasets(std::slice::from_ref(&data), &DEFAULT_TERMS).unwrap();
    let simulated = identify_scenario(&quiet, 4, 1, &DEFAULT_TERMS).unwrap();
    // The same runs, the same fit: the same bits (only the source differs).
    assert_eq!(from_data.linear_nm_per_rad_s, simulated.linear_nm_per_rad_s);
    assert_eq!(
        from_data.quadratic_nm_per_rad_s2,
        simulated.quadratic_nm_per_rad_s2
    );
    assert_eq!((from_data.samples, from_data.runs), (simulated.samples, 4));
    assert!(from_data.source.contains("quiet"), "{}", from_data.source);
    // A faulted stretch is left out, whatever it holds: the fit takes the stretches around it
    // (22 rows fewer: 20 samples and the difference quotient's neighbour on each side).
    use pushsense_shared::motor_flags::DRIVE_FAULT;
    let faulted: Vec<_> = [1.0e6, -4.0]
        .into_iter()
        .enumerate()
        .map(|(k, value)| {
            let out = dir.join(format!("faulted-{k}"));
            common::with_flags(&data, &out, &[(1, 300..320, DRIVE_FAULT, value)]);
            identify_datasets(&[out], &DEFAULT_TERMS).unwrap()
        })
        .collect();
    assert_eq!(
        faulted[0].linear_nm_per_rad_s,
        faulted[1].linear_nm_per_rad_s
    );
    assert_eq!(faulted[0].inertia_kg_m2, faulted[1].inertia_kg_m2);
    assert_eq!(
        (faulted[0].samples, faulted[0].runs),
        (from_data.samples - 22, 4)
    );
    // Two datasets of one drive: every run of both.
    let more = generate(&experiment(1e-3, 2e-5, 18), "more");
    let both = identify_datasets(&[data.clone(), more], &DEFAULT_TERMS).unwrap();
    assert_eq!(both.runs, 8);
    // A dataset with a push is refused by run and sample; one of another drive too.
    let pushed = generate(&Scenario::case(1).unwrap(), "pushed");
    let err = identify_datasets(&[pushed], &DEFAULT_TERMS).unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains("pushed") && text.contains("push-free"),
        "{text}"
    );
    assert!(text.contains(", sample ") && text.contains(" N;"), "{text}");
    let heavy = Scenario::parse(
        &format!("{DEFAULT_SCENARIO}\n[drive]\nreflected_mass_kg = 30.0\n"),
        Path::new("heavy.toml"),
    )
    .unwrap();
    let heavy = generate(&heavy, "heavy");
    let err = identify_datasets(&[data, heavy], &DEFAULT_TERMS).unwrap_err();
    assert!(err.to_string().contains("drive differs"), "{err}");
    let err = identify_datasets(&[dir.join("missing")], &DEFAULT_TERMS).unwrap_err();
    assert!(err.to_string().contains("missing"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
