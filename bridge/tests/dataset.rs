//! Dataset replay: every sample and its truth exactly as stored, run after run, flagged as
//! replayed simulator data; indices continue across passes.

use std::sync::atomic::AtomicBool;

use drive_sim::dataset::{GenerateOptions, generate};
use pushsense_bridge::error::BridgeError;
use pushsense_bridge::replay::{DatasetSource, TickSource};
use pushsense_shared::dataset::Dataset;
use pushsense_shared::motor_flags;

fn dataset(runs: usize) -> Dataset {
    let dir = std::env::temp_dir().join(format!("bridge-dataset-{}", std::process::id()));
    let out = dir.join(format!("case5-{runs}"));
    let _ = std::fs::remove_dir_all(&out);
    std::fs::create_dir_all(&dir).unwrap();
    let scenario = drive_sim::Scenario::case(5).unwrap();
    generate(
        &GenerateOptions {
            scenario: &scenario,
            runs,
            jobs: 2,
            out: &out,
        },
        &AtomicBool::new(false),
        &|| {},
    )
    .unwrap();
    Dataset::open(&out).unwrap()
}

#[test]
fn every_run_is_replayed_with_its_truth() {
    let d = dataset(2);
    let samples = d.manifest.samples_per_run;
    let (x, y) = (d.inputs.clone(), d.truth.clone());
    let mut source = DatasetSource::new(d, None).unwrap();
    assert_eq!(source.period_ns(), 1_000_000);
    let mut n = 0;
    while let Some(t) = source.next_tick().unwrap() {
        let (run, k) = (n / samples, n % samples);
        assert_eq!(t.index, n as u64);
        let c = t.channel.unwrap();
        assert_eq!(
            [
                c.dc_current_a,
                c.dc_voltage_v,
                c.speed_rpm,
                c.motor_current_a
            ],
            [0, 1, 2, 3].map(|ch| x.get(run, k, ch)),
            "run {run} sample {k}"
        );
        assert_eq!(c.flags, motor_flags::REPLAYED | motor_flags::SIMULATED);
        let truth = t.truth.unwrap();
        assert_eq!(
            [
                truth.external_force_n,
                truth.load_torque_nm,
                truth.noise_torque_nm,
                truth.label_n
            ],
            [0, 1, 2, 3].map(|ch| y.get(run, k, ch))
        );
        n += 1;
    }
    assert_eq!(n, 2 * samples);
    source.restart().unwrap();
    let again = source.next_tick().unwrap().unwrap();
    assert_eq!(again.index, n as u64, "indices continue");
    assert_eq!(again.channel.unwrap().dc_current_a, x.get(0, 0, 0));
}

#[test]
fn one_run_or_an_error_naming_the_range() {
    let d = dataset(1);
    let samples = d.manifest.samples_per_run;
    let mut one = DatasetSource::new(d.clone(), Some(0)).unwrap();
    let mut n = 0;
    while one.next_tick().unwrap().is_some() {
        n += 1;
    }
    assert_eq!(n, samples);
    let e = DatasetSource::new(d, Some(1)).unwrap_err();
    assert!(matches!(e, BridgeError::Run { run: 1, runs: 1 }));
    assert_eq!(e.to_string(), "--run 1: the dataset has 1 runs");
}
