//! The disturbance observer on drive-sim runs, through the same session policy as the LSTM.

use std::path::Path;

use drive_sim::Scenario;
use pushsense_core::DEFAULT_DOB;
use pushsense_core::tables::{LoadDobError, load_dob};
use pushsense_core::{Dob, DobSession};
use pushsense_shared::observer_table::{self, Friction};
use pushsense_shared::{ForceEstimate, MotorChannel, MotorSample, estimate_flags as f};

const MS: u64 = 1_000_000;

fn default_dob() -> Dob {
    Dob::from_table(DEFAULT_DOB).expect("the shipped observer table loads")
}

/// One run of `toml`, as motor channels and true forces.
fn simulate(toml: &str) -> Vec<(MotorChannel, f64)> {
    let scenario = Scenario::parse(toml, Path::new("dob-test.toml")).unwrap();
    let mut sim = scenario.simulation(0).unwrap();
    let mut out = Vec::new();
    while let Some(s) = sim.next_sample() {
        out.push((s.channel(0), s.external_force_n));
    }
    out
}

fn sample(seq: u64, ch: MotorChannel) -> MotorSample {
    MotorSample::single(seq, (seq + 1) * MS, ch)
}

fn feed(s: &mut DobSession, seq: u64, ch: MotorChannel) -> ForceEstimate {
    let t = (seq + 1) * MS;
    s.on_sample(&sample(seq, ch), t).expect("answered")
}

#[test]
fn a_constant_force_on_a_friction_free_run_is_recovered_within_1_n() {
    // No friction, no noise torque: the push (80 N from 0.3 s, 20 ms ramp) is the only load.
    for (rpm, peak) in [(350.0, 80.0), (900.0, 150.0)] {
        let run = simulate(&format!(
            "duration_s = 1.0\nseed = 3\n[speed]\ninitial_rpm = {rpm}\n\
             [[push]]\nstart_s = 0.3\nduration_s = 0.7\npeak_n = {peak}\nrise_s = 0.02\n\
             [friction]\nlinear_nm_per_rad_s = 0.0\nquadratic_nm_per_rad_s2 = 0.0\n\
             noise_std_nm = 0.0\n"
        ));
        let mut dob = default_dob().with_friction(Friction::NONE);
        let mut settled = Vec::new();
        let mut worst_quiet: f64 = 0.0;
        for (k, (ch, force)) in run.iter().enumerate() {
            let (est, flags) = dob.step(k as u64, ch);
            assert!(est.is_finite());
            // Settled: 5 time constants plus the speed loop's recovery after the ramp's end,
            // up to the start of the final ramp down at 0.98 s.
            if (400..900).contains(&k) {
                assert_eq!(*force, peak);
                assert_eq!(flags, 0);
                settled.push(est as f64 - peak);
            }
            if (50..300).contains(&k) {
                worst_quiet = worst_quiet.max((est as f64).abs());
            }
        }
        // Per 100-sample window (the project's scoring window, see shared::metrics) the mean
        // error is within 1 N; single samples carry the six-step torque ripple (the torque per
        // ampere varies from 11/6 to 2 × K_e over each 60° sector, ±4.3 % around the sector
        // mean K_t the observer uses), which τ = 2 ms barely filters: bound 6 % of the force.
        let worst_window = settled
            .chunks(100)
            .map(|w| (w.iter().sum::<f64>() / w.len() as f64).abs())
            .fold(0f64, f64::max);
        let worst_sample = settled.iter().fold(0f64, |m, e| m.max(e.abs()));
        eprintln!(
            "{rpm} rpm, {peak} N: worst settled window error {worst_window:.3} N, sample \
             {worst_sample:.3} N, quiet {worst_quiet:.3} N"
        );
        assert!(
            worst_window <= 1.0,
            "{rpm} rpm: window error {worst_window} N"
        );
        assert!(
            worst_sample <= 0.06 * peak,
            "{rpm} rpm: sample error {worst_sample} N"
        );
        assert!(
            worst_quiet <= 1.0,
            "{rpm} rpm: quiet estimate {worst_quiet} N"
        );
    }
}

#[test]
fn friction_compensation_matters_at_speed() {
    // Default friction, no noise, no push, 2000 rpm: friction is 1.1 N·m = 22 N at the wheel.
    let run = simulate(
        "duration_s = 0.5\nseed = 4\n[speed]\ninitial_rpm = 2000\n[friction]\nnoise_std_nm = 0.0\n",
    );
    let mean = |dob: &mut Dob| {
        let e: Vec<f64> = run
            .iter()
            .enumerate()
            .map(|(k, (ch, _))| dob.step(k as u64, ch).0 as f64)
            .collect();
        e[100..].iter().sum::<f64>() / (e.len() - 100) as f64
    };
    let with = mean(&mut default_dob());
    let without = mean(&mut default_dob().with_friction(Friction::NONE));
    eprintln!("2000 rpm, no push: {with:.2} N identified friction, {without:.2} N ignored");
    assert!(with.abs() < 1.0, "{with}");
    assert!((without - 21.7).abs() < 1.5, "{without}");
}

fn steady() -> MotorChannel {
    MotorChannel {
        dc_current_a: 2.0,
        dc_voltage_v: 12.0,
        speed_rpm: 400.0,
        motor_current_a: 3.0,
        flags: 0,
        ..MotorChannel::default()
    }
}

#[test]
fn session_policy_applies_to_the_observer() {
    let dob = default_dob();
    let warmup = dob.warmup_samples() as u64;
    assert_eq!(warmup, 6); // ⌈3 · 2 ms / 1 ms⌉
    let mut s = DobSession::new(dob.clone(), 50 * MS, 0);
    assert_eq!(s.model_id(), dob.id());
    // Static load 3 A · 0.134 N·m/A = 0.4 N·m, less 0.05 N·m friction at 400 rpm, / 0.05 m.
    let expected = (3.0 * 0.134_166_67 - dob.params().friction_nm(400.0 * 0.104_719_76)) / 0.05;
    for k in 0..20 {
        let e = feed(&mut s, k, steady());
        assert!(
            (e.force_n - expected).abs() < 1e-3,
            "{} vs {expected}",
            e.force_n
        );
        assert_eq!(
            e.flags,
            if k + 1 < warmup { f::WARMING_UP } else { 0 },
            "{k}"
        );
    }
    // NaN, ±∞ in any signal the observer reads: invalid, NaN, state untouched.
    let mut twin = s.clone();
    for (n, bad) in [
        MotorChannel {
            speed_rpm: f32::NAN,
            ..steady()
        },
        MotorChannel {
            motor_current_a: f32::INFINITY,
            ..steady()
        },
        MotorChannel {
            dc_current_a: f32::NEG_INFINITY,
            ..steady()
        },
        MotorChannel {
            speed_rpm: 1e6,
            ..steady()
        },
    ]
    .into_iter()
    .enumerate()
    {
        let e = feed(&mut s, 20 + n as u64, bad);
        assert!(e.force_n.is_nan());
        assert_eq!(e.flags, f::INVALID_INPUT);
    }
    assert_eq!(s.stats().invalid, 4);
    // The next valid sample gives what it would have given had the bad ones never come (the
    // twin never saw seq 20..=23; both integrate over the 5 ms since seq 19).
    let faster = MotorChannel {
        speed_rpm: 410.0,
        ..steady()
    };
    let a = feed(&mut s, 24, faster);
    let b = feed(&mut twin, 24, faster);
    assert_eq!(a.force_n, b.force_n);
    assert_eq!(a.flags, 0);
    assert_eq!(b.flags, f::SEQUENCE_GAP);
    // The 10 rpm step over 5 ms is an acceleration, not a force: the estimate drops.
    assert!(a.force_n < expected - 1.0, "{}", a.force_n);

    // A short gap is integrated over (flagged), a long one restarts the observer.
    let e = feed(&mut s, 30, steady());
    assert_eq!(e.flags, f::SEQUENCE_GAP);
    let e = feed(&mut s, 30 + 51, steady());
    assert_eq!(e.flags, f::SEQUENCE_GAP | f::WARMING_UP);
    assert!((e.force_n - expected).abs() < 1e-3);
    assert_eq!(s.stats().lost, 5 + 50);

    // A restarted publisher (seq back to 0, newer timestamp) resets the observer.
    let t = 1_000 * MS;
    let e = s
        .on_sample(&MotorSample::single(0, t, steady()), t)
        .unwrap();
    assert_eq!(e.flags, f::PUBLISHER_RESTART | f::WARMING_UP);
    assert!((e.force_n - expected).abs() < 1e-3);
    // A replayed (old) sample is ignored; silence gives STALE heartbeats.
    assert!(s.on_sample(&sample(5, steady()), t).is_none());
    assert!(s.poll_stale(t + 49 * MS).is_none());
    let hb = s.poll_stale(t + 50 * MS).unwrap();
    assert_eq!(hb.flags, f::STALE);
    assert!(hb.force_n.is_nan());
}

#[test]
fn the_shipped_table_is_the_identified_drive_sim_friction() {
    let t = observer_table::decode(DEFAULT_DOB).unwrap().body;
    let rel = |a: f32, b: f32| ((a - b) / b).abs();
    assert!(rel(t.friction.linear_nm_per_rad_s, 1e-3) < 0.05);
    assert!(rel(t.friction.quadratic_nm_per_rad_s2, 2e-5) < 0.05);
    assert_eq!(t.filter.time_constant_s, 0.002);
    assert_eq!(t.mechanics.wheel_radius_m, 0.05);
}

#[test]
fn load_dob_reads_the_file_or_the_embedded_table_and_names_the_file() {
    let embedded = load_dob(None).unwrap();
    assert_eq!(embedded.id(), default_dob().id());
    let missing = Path::new("/nonexistent/pushsense/missing.psdob");
    let e = load_dob(Some(missing)).unwrap_err();
    assert!(matches!(e, LoadDobError::Read { .. }), "{e}");
    assert!(
        e.to_string()
            .starts_with("cannot read the observer table /nonexistent/pushsense/missing.psdob: "),
        "{e}"
    );
    let dir = std::env::temp_dir().join(format!("pushsense-load-dob-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("short.psdob");
    std::fs::write(&bad, &DEFAULT_DOB[..10]).unwrap();
    let e = load_dob(Some(&bad)).unwrap_err();
    assert!(matches!(e, LoadDobError::Invalid { .. }), "{e}");
    assert!(e.to_string().contains("short.psdob"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_friction_ignored_observer_does_not_publish_the_identified_id() {
    let identified = default_dob();
    let ignored = identified.with_friction(Friction::NONE);
    assert_ne!(ignored.id(), identified.id());
    assert_eq!(
        identified.id(),
        observer_table::decode(DEFAULT_DOB).unwrap().checksum
    );
}
