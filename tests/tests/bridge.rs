//! Real processes over real iceoryx2: `pushsense-bridge` replays (CSV, candump) →
//! `pushsense-runtime run` → this test. Each test has its own domain and a watchdog; no
//! timing assertions.

use std::path::{Path, PathBuf};
use std::time::Duration;

use pushsense_core::DEFAULT_MODEL;
use pushsense_core::{Estimator, Kernel, Model, inputs_from_sample};
use pushsense_shared::{DriveId, MotorChannel, MotorSample, estimate_flags as f};
use pushsense_tests::{json_report, private_domain, runtime, watchdog};
use pushsense_tools::collector::Collector;
use pushsense_tools::proc::{Proc, binary};

const LIMIT: Duration = Duration::from_secs(60);
const WAIT: Duration = Duration::from_secs(30);

fn drive() -> DriveId {
    DriveId::new(DriveId::DEFAULT).unwrap()
}

fn bridge(args: &[&str]) -> Proc {
    pushsense_tests::spawn("pushsense-bridge", "pushsense-bridge", args)
}

/// The bridge's `--json` report (its stdout) once it has exited with status 0.
fn report(p: Proc) -> serde_json::Value {
    json_report(p, WAIT)
}

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../bridge/tests/fixtures")
        .join(name)
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pushsense-bridge-e2e-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// Starts a runtime and a collector in a fresh domain and waits for the runtime.
fn runtime_and_collector(tag: &str) -> (String, Proc, Collector) {
    let domain = private_domain(tag);
    let c = Collector::open(&domain, &drive(), "test").unwrap();
    let rt = runtime(&domain);
    c.wait_for_runtime(WAIT).unwrap();
    (domain, rt, c)
}

fn stop(mut rt: Proc) {
    rt.signal(libc::SIGTERM);
    assert_eq!(rt.wait_exit(WAIT).unwrap(), 0, "runtime exits on SIGTERM");
}

/// The estimates sorted by sequence number; each of 0..n exactly once.
fn answers(c: &Collector, n: u64) -> Vec<pushsense_shared::ForceEstimate> {
    let mut e = c.estimates.clone();
    e.sort_by_key(|e| e.sample_seq);
    let seqs: Vec<u64> = e.iter().map(|e| e.sample_seq).collect();
    assert_eq!(
        seqs,
        (0..n).collect::<Vec<_>>(),
        "every sample answered once"
    );
    e
}

#[test]
fn csv_replay_drives_the_runtime_bit_exactly_and_publishes_the_force_as_truth() {
    let _watchdog = watchdog("csv_replay", LIMIT);
    // A 1 s recording: case 5 run 0 of the simulator, written as a robot log would be, with
    // the push force as a load-cell column and columns the bridge has to be told about.
    let scenario = drive_sim::Scenario::case(5).unwrap();
    let mut sim = scenario.simulation(0).unwrap();
    let path = scratch("robot.csv");
    let mut text = String::from("t_ms,vbus,ibus,wheel_rpm,load_cell_n,note\n");
    let mut channels = Vec::new();
    let mut forces = Vec::new();
    let mut k = 0u64;
    while let Some(x) = sim.next_sample() {
        let ch = MotorChannel {
            dc_current_a: x.dc_current_a as f32,
            dc_voltage_v: x.dc_voltage_v as f32,
            speed_rpm: x.speed_rpm as f32,
            motor_current_a: f32::NAN,
            flags: 0,
            ..MotorChannel::default()
        };
        // f32 → f64 text → f64 → f32 is exact.
        text += &format!(
            "{},{},{},{},{},\"ok, fine\"\n",
            100 + k,
            ch.dc_voltage_v as f64,
            ch.dc_current_a as f64,
            ch.speed_rpm as f64,
            x.external_force_n as f32 as f64
        );
        channels.push(ch);
        forces.push(x.external_force_n as f32);
        k += 1;
    }
    let n = channels.len() as u64;
    assert_eq!(n, 1000);
    std::fs::write(&path, text).unwrap();

    let (domain, rt, mut c) = runtime_and_collector("csv");
    let p = path.to_str().unwrap();
    #[rustfmt::skip]
    let b = bridge(&[
        "replay", p, "--time-col", "t_ms", "--time-unit", "ms",
        "--current-col", "ibus", "--voltage-col", "vbus", "--speed-col", "wheel_rpm",
        "--force-col", "load_cell_n", "--domain", &domain, "--wait-subscribers", "1", "--json",
    ]);
    c.until("1000 estimates and truths", WAIT, |c| {
        c.estimates.len() as u64 >= n && c.truth_by_seq.len() as u64 >= n
    })
    .unwrap();
    let r = report(b);
    assert_eq!(r["published"], 1000);
    assert_eq!(r["truths"], 1000);
    assert_eq!(r["stale_samples"], 0);
    c.drain().unwrap();
    let got = answers(&c, n);

    // The same inputs through the estimator in this process give the same bits.
    let model = Model::from_bytes(DEFAULT_MODEL).unwrap();
    let mut est = Estimator::new(model, Kernel::detect());
    let mut x = [0.0; pushsense_core::MAX_INPUTS];
    for (k, (e, ch)) in got.iter().zip(&channels).enumerate() {
        let sample = MotorSample::single(k as u64, 1, *ch);
        let want = est.push(inputs_from_sample(&sample, model.input_signals(), &mut x));
        assert_eq!(
            e.force_n.to_bits(),
            want.force_n().to_bits(),
            "seq {k}: {} vs {}",
            e.force_n,
            want.force_n()
        );
        assert_eq!(
            e.flags & (f::INVALID_INPUT | f::SEQUENCE_GAP | f::PUBLISHER_RESTART),
            0
        );
    }
    for (k, force) in forces.iter().enumerate() {
        let t = c.truth_by_seq[&(k as u64)];
        assert_eq!(t.external_force_n, *force, "truth {k}");
        assert_eq!(t.label_n, *force);
        assert!(t.load_torque_nm.is_nan(), "not recorded, not invented");
    }
    assert!(
        forces.iter().any(|&f| f > 50.0),
        "the run has a push to compare"
    );
    stop(rt);
}

#[test]
fn dataset_replay_drives_the_runtime_with_the_datasets_truth() {
    let _watchdog = watchdog("dataset_replay", LIMIT);
    let out = scratch("case5");
    let _ = std::fs::remove_dir_all(&out);
    let scenario = drive_sim::Scenario::case(5).unwrap();
    drive_sim::dataset::generate(
        &drive_sim::dataset::GenerateOptions {
            scenario: &scenario,
            runs: 1,
            jobs: 1,
            out: &out,
        },
        &std::sync::atomic::AtomicBool::new(false),
        &|| {},
    )
    .unwrap();
    let d = pushsense_shared::dataset::Dataset::open(&out).unwrap();
    let n = d.manifest.samples_per_run as u64;

    let (domain, rt, mut c) = runtime_and_collector("dataset");
    #[rustfmt::skip]
    let b = bridge(&[
        "replay", out.to_str().unwrap(), "--domain", &domain, "--wait-subscribers", "1", "--json",
    ]);
    c.until("every sample and truth", WAIT, |c| {
        c.estimates.len() as u64 >= n && c.truth_by_seq.len() as u64 >= n
    })
    .unwrap();
    let r = report(b);
    assert_eq!(
        (r["published"].as_u64(), r["truths"].as_u64()),
        (Some(n), Some(n))
    );
    c.drain().unwrap();
    let got = answers(&c, n);
    let model = Model::from_bytes(DEFAULT_MODEL).unwrap();
    let mut est = Estimator::new(model, Kernel::detect());
    let mut x = [0.0; pushsense_core::MAX_INPUTS];
    for (k, e) in got.iter().enumerate() {
        let ch = MotorChannel {
            dc_current_a: d.inputs.get(0, k, 0),
            dc_voltage_v: d.inputs.get(0, k, 1),
            speed_rpm: d.inputs.get(0, k, 2),
            motor_current_a: d.inputs.get(0, k, 3),
            flags: 0,
            ..MotorChannel::default()
        };
        let want = est.push(inputs_from_sample(
            &MotorSample::single(k as u64, 1, ch),
            model.input_signals(),
            &mut x,
        ));
        assert_eq!(e.force_n.to_bits(), want.force_n().to_bits(), "seq {k}");
        let t = c.truth_by_seq[&(k as u64)];
        assert_eq!(
            [
                t.external_force_n,
                t.load_torque_nm,
                t.noise_torque_nm,
                t.label_n
            ],
            [0, 1, 2, 3].map(|ch| d.truth.get(0, k, ch)),
            "truth {k}"
        );
    }
    stop(rt);
}

/// Replays a candump fixture into a runtime; returns the estimates by sequence number and the
/// bridge's report.
fn candump_replay(
    tag: &str,
    args: &[&str],
    n: u64,
) -> (Vec<pushsense_shared::ForceEstimate>, serde_json::Value) {
    let (domain, rt, mut c) = runtime_and_collector(tag);
    let mut all = vec!["can"];
    all.extend_from_slice(args);
    all.extend_from_slice(&["--domain", &domain, "--wait-subscribers", "1", "--json"]);
    let b = bridge(&all);
    c.until("every sample answered", WAIT, |c| {
        c.estimates.len() as u64 >= n
    })
    .unwrap();
    let r = report(b);
    c.drain().unwrap();
    assert!(
        c.truth_by_seq.is_empty(),
        "a CAN log has no truth: {:?}",
        c.truth_by_seq.len()
    );
    let got = answers(&c, n);
    stop(rt);
    (got, r)
}

/// Estimates of `stale` sequence numbers are refused as invalid input (NaN force), all others
/// are valid.
fn check_validity(got: &[pushsense_shared::ForceEstimate], stale: std::ops::RangeInclusive<u64>) {
    for e in got {
        let invalid = e.flags & f::INVALID_INPUT != 0;
        if stale.contains(&e.sample_seq) {
            assert!(invalid && e.force_n.is_nan(), "seq {}: {e:?}", e.sample_seq);
        } else {
            assert!(
                !invalid && e.force_n.is_finite(),
                "seq {}: {e:?}",
                e.sample_seq
            );
        }
        assert_eq!(e.flags & (f::SEQUENCE_GAP | f::PUBLISHER_RESTART), 0);
    }
}

#[test]
fn odrive_candump_replay_drives_the_runtime_and_a_stalled_bus_signal_is_refused() {
    let _watchdog = watchdog("odrive_candump", LIMIT);
    let log = fixture("odrive.log");
    #[rustfmt::skip]
    let (got, r) = candump_replay("odrive", &[
        "--candump", log.to_str().unwrap(), "--iface", "can0",
        "--protocol", "odrive", "--node", "3",
    ], 300);
    // Tick 0 has no speed yet (the default model reads it); the bus voltage/current frame
    // stalls at 150 ms: held to 174, stale from 175 to 199.
    assert!(got[0].force_n.is_nan() && got[0].flags & f::INVALID_INPUT != 0);
    check_validity(&got[1..], 175..=199);
    assert_eq!(r["published"], 300);
    // Tick 0 (speed and Iq not yet seen) and ticks 175..=199.
    assert_eq!(r["stale_samples"], 26);
    let can = &r["can"];
    assert_eq!(can["frames"]["decoded"], 853);
    assert_eq!(can["frames"]["unknown_id"], 2);
    assert_eq!(can["frames"]["malformed"], 2);
    assert_eq!(can["bad_lines"], 2);
    assert_eq!(can["other_interface"], 1);
}

#[test]
fn vesc_candump_replay_drives_the_runtime_and_a_stalled_voltage_is_refused() {
    let _watchdog = watchdog("vesc_candump", LIMIT);
    let log = fixture("vesc.log");
    #[rustfmt::skip]
    let (got, r) = candump_replay("vesc", &[
        "--candump", log.to_str().unwrap(),
        "--protocol", "vesc", "--node", "26", "--pole-pairs", "7",
    ], 200);
    // Tick 0 has no DC-link value yet; STATUS_5 (voltage) is stale from 125 to 160.
    assert!(got[0].force_n.is_nan() && got[0].flags & f::INVALID_INPUT != 0);
    check_validity(&got[1..], 125..=160);
    assert_eq!(r["published"], 200);
    assert_eq!(r["stale_samples"], 37);
    let can = &r["can"];
    assert_eq!(can["frames"]["decoded"], 540);
    assert_eq!(can["frames"]["unknown_id"], 2);
    assert_eq!(can["frames"]["malformed"], 1);
    assert_eq!(can["frames"]["error_frames"], 1);
    assert_eq!(can["frames"]["unsupported"], 1);
    assert_eq!(can["bad_lines"], 1);
}

#[test]
fn looped_candump_replay_keeps_counting_and_stops_cleanly_on_sigterm() {
    let _watchdog = watchdog("looped_candump", LIMIT);
    let (domain, rt, mut c) = runtime_and_collector("loop");
    let log = fixture("vesc.log");
    #[rustfmt::skip]
    let b = bridge(&[
        "can", "--candump", log.to_str().unwrap(), "--protocol", "vesc", "--node", "26",
        "--pole-pairs", "7", "--loop", "--domain", &domain, "--wait-subscribers", "1", "--json",
    ]);
    // Three passes of 200 ticks: sequence numbers 0..600 with no restart and no gap.
    c.until("three passes answered", WAIT, |c| {
        c.estimates.iter().any(|e| e.sample_seq >= 600)
    })
    .unwrap();
    b.signal(libc::SIGTERM);
    let r = report(b);
    assert_eq!(r["stopped_by_signal"], true);
    assert!(r["passes"].as_u64().unwrap() >= 4, "{r}");
    c.drain().unwrap();
    let seqs: Vec<u64> = c.estimates.iter().map(|e| e.sample_seq).collect();
    assert!(seqs.windows(2).all(|w| w[1] == w[0] + 1), "rising by one");
    assert_eq!(seqs[0], 0);
    for e in &c.estimates {
        assert_eq!(
            e.flags & (f::SEQUENCE_GAP | f::PUBLISHER_RESTART),
            0,
            "{e:?}"
        );
        // Each pass starts without DC-link values (they are forgotten at the wrap).
        let tick = e.sample_seq % 200;
        let stale = tick == 0 || (125..=160).contains(&tick);
        assert_eq!(e.flags & f::INVALID_INPUT != 0, stale, "{e:?}");
    }
    stop(rt);
}

#[test]
fn a_bad_csv_row_fails_the_replay_before_any_sample_is_published() {
    let _watchdog = watchdog("bad_csv", LIMIT);
    let domain = private_domain("badcsv");
    let node = pushsense_shared::ipc::node(&domain, "test").unwrap();
    let samples = pushsense_shared::ipc::pubsub::<MotorSample>(
        &node,
        &drive(),
        pushsense_shared::Stream::Samples,
    )
    .unwrap()
    .subscriber_builder()
    .create()
    .unwrap();
    let mut text = String::from("dc_current_a,dc_voltage_v\n");
    for k in 0..500 {
        text += &format!("{},24\n", k % 7);
    }
    text += "1.0,24,extra\n";
    let path = scratch("bad.csv");
    std::fs::write(&path, text).unwrap();
    let log = scratch("bad.log");
    let bin = binary("pushsense-bridge", "pushsense-bridge").unwrap();
    #[rustfmt::skip]
    let mut b = Proc::spawn_logged("pushsense-bridge", &bin, &[
        "replay", path.to_str().unwrap(), "--rate", "1000", "--domain", &domain,
    ], &log).unwrap();
    assert_eq!(
        b.wait_exit(WAIT).unwrap(),
        1,
        "{}",
        Proc::log_tail(&log, 30)
    );
    // The whole log: a backtrace follows the message when RUST_BACKTRACE is set.
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(
        text.contains("bad.csv, line 502: 3 fields, the header has 2"),
        "{text}"
    );
    assert!(
        samples.receive().unwrap().is_none(),
        "nothing was published"
    );
}

#[test]
fn a_dataset_replay_refuses_the_csv_and_grid_flags_it_would_ignore() {
    let _watchdog = watchdog("dataset_flags", LIMIT);
    let domain = private_domain("dsflags");
    let dir = scratch("not-read-dataset");
    std::fs::create_dir_all(&dir).unwrap();
    let log = scratch("dataset-flags.log");
    let bin = binary("pushsense-bridge", "pushsense-bridge").unwrap();
    #[rustfmt::skip]
    let mut b = Proc::spawn_logged("pushsense-bridge", &bin, &[
        "replay", dir.to_str().unwrap(), "--domain", &domain,
        "--sample-rate", "500", "--speed-unit", "rpm",
    ], &log).unwrap();
    assert_eq!(
        b.wait_exit(WAIT).unwrap(),
        1,
        "{}",
        Proc::log_tail(&log, 30)
    );
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(
        text.contains("--sample-rate, --speed-unit: not for a dataset replay"),
        "{text}"
    );
}

/// A VESC Tool style log: semicolon-separated, `ms_today` in ms, speed as electrical rpm.
fn vesc_tool_log(rows: usize) -> PathBuf {
    let mut text = String::from("ms_today;input_voltage;current_in;current_motor;erpm\n");
    for k in 0..rows {
        // 7 pole pairs: 3500 erpm is 500 mechanical rpm.
        text += &format!(
            "{};40.0;{};{};3500\n",
            36_000_000 + k,
            2.0 + (k % 5) as f32,
            6.0
        );
    }
    let path = scratch("vesc-tool.csv");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn a_vesc_tool_log_in_erpm_replays_as_mechanical_rpm_and_pace_max_warns_a_live_consumer() {
    let _watchdog = watchdog("vesc_tool_log", LIMIT);
    let domain = private_domain("vesctool");
    let node = pushsense_shared::ipc::node(&domain, "test").unwrap();
    let samples = pushsense_shared::ipc::StreamSubscriber::<MotorSample>::create(
        &node,
        &drive(),
        pushsense_shared::Stream::Samples,
    )
    .unwrap();
    let path = vesc_tool_log(200);
    let bin = binary("pushsense-bridge", "pushsense-bridge").unwrap();
    // Replays the log, receiving while the bridge runs (its samples go with it).
    let replay = |extra: &[&str], log: &Path| {
        #[rustfmt::skip]
        let mut args = vec![
            "replay", path.to_str().unwrap(), "--domain", &domain, "--delimiter", ";",
            "--time-col", "ms_today", "--time-unit", "ms", "--voltage-col", "input_voltage",
            "--current-col", "current_in", "--motor-current-col", "current_motor",
            "--speed-col", "erpm", "--speed-unit", "erpm", "--pace", "max",
            "--wait-subscribers", "1",
        ];
        args.extend_from_slice(extra);
        let mut b = Proc::spawn_logged("pushsense-bridge", &bin, &args, log).unwrap();
        let mut got = Vec::new();
        let code = loop {
            while let Some(s) = samples.receive().unwrap() {
                got.push(s);
            }
            if let Some(code) = b.try_exit() {
                break code;
            }
            std::thread::sleep(Duration::from_millis(1));
        };
        (code, std::fs::read_to_string(log).unwrap(), got)
    };
    // Without the pole pairs, erpm is refused before anything is published.
    let (code, text, got) = replay(&[], &scratch("vesc-no-pp.log"));
    assert_eq!(code, 1, "{text}");
    assert!(text.contains("give the motor's --pole-pairs"), "{text}");
    assert!(got.is_empty(), "nothing was published");

    let (code, text, got) = replay(&["--pole-pairs", "7"], &scratch("vesc.log"));
    assert_eq!(code, 0, "{text}");
    assert!(
        text.contains("--pace max publishes as fast as possible"),
        "a live consumer is warned: {text}"
    );
    assert_eq!(got.len(), 200, "every row on the 1 kHz grid");
    for s in &got {
        let c = s.drive();
        assert_eq!(
            (c.speed_rpm, c.dc_voltage_v),
            (500.0, 40.0),
            "sample {}",
            s.seq
        );
    }
}

/// `replay --to-dataset`: a force-sensor CSV log written as a dataset through the replay's own
/// grid — runs of clean consecutive samples, a hole in the log ending the run in progress —
/// whose values are the log's, and a dataset path that exists is refused.
#[test]
fn a_csv_log_with_a_force_column_becomes_a_dataset_of_its_clean_runs() {
    // 1 kHz rows: 0.35 s, a 0.1 s hole (the signals go stale after 25 ms), then 0.25 s.
    let mut text = String::from("t_ms,ibus,vbus,rpm,f\n");
    let mut rows = Vec::new();
    for k in (0..350).chain(450..700) {
        let (i, v, w, f) = (
            1.0 + k as f64 * 0.01,
            24.0,
            600.0 + k as f64,
            (k % 97) as f64,
        );
        text += &format!("{k},{i},{v},{w},{f}\n");
        rows.push((k, i as f32, w as f32, f as f32));
    }
    let path = scratch("to-dataset.csv");
    std::fs::write(&path, text).unwrap();
    let out = scratch("to-dataset");
    let _ = std::fs::remove_dir_all(&out);
    let (p, o) = (path.to_str().unwrap(), out.to_str().unwrap());
    #[rustfmt::skip]
    let args = [
        "replay", p, "--time-col", "t_ms", "--time-unit", "ms", "--current-col", "ibus",
        "--voltage-col", "vbus", "--speed-col", "rpm", "--force-col", "f", "--stale-ms", "25",
        "--to-dataset", o, "--run-s", "0.1", "--json",
    ];
    let r = report(bridge(&args));
    // 0.35 s → 3 runs of 0.1 s (50 samples dropped), the hole's stale ticks, 0.25 s → 2 runs.
    assert_eq!(r["runs"], 5, "{r}");
    assert!(
        r["samples_in_partial_runs"].as_u64().unwrap() >= 50 + 50,
        "{r}"
    );
    let d = pushsense_shared::dataset::Dataset::open(&out).unwrap();
    assert_eq!((d.manifest.runs, d.manifest.samples_per_run), (5, 100));
    assert_eq!(d.manifest.fidelity, "recorded");
    // Run 0 is rows 0..100, run 3 starts after the hole; each value the log's.
    let (ic, wc) = (
        d.input_channel("dc_current_a").unwrap(),
        d.input_channel("speed_rpm").unwrap(),
    );
    for (run, first) in [(0, 0usize), (1, 100), (2, 200)] {
        for k in 0..100 {
            let (_, i, w, f) = rows[first + k];
            assert_eq!(d.inputs.get(run, k, ic), i, "run {run}, sample {k}");
            assert_eq!(d.inputs.get(run, k, wc), w);
            assert_eq!(d.truth.get(run, k, 0), f);
        }
    }
    let after_hole = d.inputs.get(3, 0, wc);
    assert!(
        after_hole >= 600.0 + 450.0,
        "run 3 starts after the hole: {after_hole}"
    );
    // Never overwritten.
    let mut again = bridge(&args);
    assert_eq!(again.wait_exit(WAIT).unwrap(), 1);
    // A six-step drive unless the log is said to be of a FOC drive.
    let kind = |d: &pushsense_shared::dataset::Dataset, run: usize, k: usize| {
        d.motor_channel(run, k).flags & pushsense_shared::motor_flags::FIELD_ORIENTED
    };
    assert!((0..100).all(|k| kind(&d, 0, k) == 0));
    let foc_out = scratch("to-dataset-foc");
    let _ = std::fs::remove_dir_all(&foc_out);
    let mut foc_args = args.to_vec();
    let at = foc_args.len() - 4; // the --to-dataset directory
    foc_args[at] = foc_out.to_str().unwrap();
    foc_args.push("--field-oriented");
    report(bridge(&foc_args));
    let foc = pushsense_shared::dataset::Dataset::open(&foc_out).unwrap();
    let all = (0..5).flat_map(|run| (0..100).map(move |k| (run, k)));
    assert!(all.into_iter().all(|(run, k)| kind(&foc, run, k) != 0));
    std::fs::remove_dir_all(&out).unwrap();
    std::fs::remove_dir_all(&foc_out).unwrap();
}

/// `can --candump … --to-dataset --push-free`: a CAN log (no force sensor) written as a
/// push-free dataset for the observer's identification: runs of every tick, the fixture's
/// stale ones kept and flagged, every truth 0 N, the drive description stored; without
/// `--push-free` a log without labels is refused.
#[test]
fn a_candump_log_becomes_a_push_free_dataset_for_the_identification() {
    let log = fixture("odrive.log");
    let out = scratch("odrive-dataset");
    let _ = std::fs::remove_dir_all(&out);
    let description = scratch("odrive-drive.toml");
    std::fs::write(&description, "# my drive\nduration_s = 1.0\n").unwrap();
    let (l, o, d) = (
        log.to_str().unwrap(),
        out.to_str().unwrap(),
        description.to_str().unwrap(),
    );
    #[rustfmt::skip]
    let base = [
        "can", "--candump", l, "--iface", "can0", "--protocol", "odrive", "--node", "3",
        "--to-dataset", o, "--run-s", "0.05",
    ];
    let mut refused = bridge(&base);
    assert_eq!(
        refused.wait_exit(WAIT).unwrap(),
        1,
        "no labels without --push-free"
    );
    assert!(!out.exists());
    let mut args = base.to_vec();
    args.extend(["--push-free", "--drive-description", d, "--json"]);
    let r = report(bridge(&args));
    // Tick 0 and 175..=199 are stale: kept, flagged, in runs 0..=5 of 50 ticks each.
    assert_eq!(r["runs"], 6, "{r}");
    assert_eq!(r["samples_flagged"], 26, "{r}");
    assert_eq!(r["samples_in_partial_runs"], 0, "{r}");
    let ds = pushsense_shared::dataset::Dataset::open(&out).unwrap();
    assert_eq!(ds.manifest.scenario_toml, "# my drive\nduration_s = 1.0\n");
    assert!(ds.manifest.generator.contains("push-free"));
    assert!(ds.truth.data.chunks(4).all(|t| t[0] == 0.0));
    let stale = |run: usize, k: usize| {
        ds.motor_channel(run, k).flags & pushsense_shared::motor_flags::STALE != 0
    };
    let flagged: Vec<usize> = (0..300).filter(|&t| stale(t / 50, t % 50)).collect();
    let expected: Vec<usize> = std::iter::once(0).chain(175..=199).collect();
    assert_eq!(flagged, expected);
    let speed = ds.input_channel("speed_rpm").unwrap();
    assert!(
        (1..300).all(|t| stale(t / 50, t % 50) || ds.inputs.get(t / 50, t % 50, speed).is_finite())
    );
    // An ODrive is a field-oriented drive: every sample says so.
    let foc = pushsense_shared::motor_flags::FIELD_ORIENTED;
    assert!((0..300).all(|t| ds.motor_channel(t / 50, t % 50).flags & foc != 0));
    std::fs::remove_dir_all(&out).unwrap();
}

/// One sample's frames from ODrive axes `0..4` (module 0 drive, steer, module 1 drive,
/// steer), as `candump -l` lines at `t_us`: bus voltage/current, Iq and encoder estimates.
/// The steer axes' positions turn their module through a 12:1 gear from 0.25 rev; module
/// 1's drive is mounted mirrored (its speed and current logged negated).
fn robot_frames(t_us: u64, channels: &[MotorChannel], skip_node: Option<u32>) -> String {
    let mut text = String::new();
    let mut line = |node: u32, cmd: u32, a: f32, b: f32| {
        let mut bytes = a.to_le_bytes().to_vec();
        bytes.extend(b.to_le_bytes());
        let hex: String = bytes.iter().map(|x| format!("{x:02X}")).collect();
        text += &format!(
            "({}.{:06}) can0 {:03X}#{hex}\n",
            t_us / 1_000_000,
            t_us % 1_000_000,
            node << 5 | cmd
        );
    };
    for (node, c) in (0u32..).zip(channels) {
        if skip_node == Some(node) {
            continue;
        }
        let sign = if node == 2 { -1.0 } else { 1.0 };
        let position = if node % 2 == 1 {
            0.25 + 12.0 * c.angle_rad / core::f32::consts::TAU
        } else {
            0.0
        };
        line(node, 0x17, c.dc_voltage_v, c.dc_current_a);
        line(node, 0x14, 0.0, sign * c.motor_current_a);
        line(node, 0x09, position, sign * c.speed_rpm / 60.0);
    }
    text
}

/// A runtime answering with the robot model `model` (a path from the repository root) at
/// `mass_kg`, and a collector, in a fresh domain.
fn robot_runtime(tag: &str, model: &str, mass_kg: f64) -> (String, Proc, Collector) {
    let domain = private_domain(tag);
    let c = Collector::open(&domain, &drive(), "test").unwrap();
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(model);
    let mass = format!("{mass_kg}");
    #[rustfmt::skip]
    let rt = pushsense_tests::spawn("pushsense-runtime", "pushsense-runtime", &[
        "run", "--domain", &domain, "--stats-s", "0", "--model", model.to_str().unwrap(),
        "--robot-mass-kg", &mass,
    ]);
    c.wait_for_runtime(WAIT).unwrap();
    (domain, rt, c)
}

/// The samples `b` publishes until it exits, calling `each` with those received so far every
/// millisecond meanwhile.
fn receive_while_running(
    b: &mut Proc,
    samples: &pushsense_shared::ipc::StreamSubscriber<MotorSample>,
    mut each: impl FnMut(&[MotorSample]),
) -> Vec<MotorSample> {
    let mut got = Vec::new();
    while b.try_exit().is_none() {
        each(&got);
        while let Some(s) = samples.receive().unwrap() {
            got.push(s);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    while let Some(s) = samples.receive().unwrap() {
        got.push(s);
    }
    got
}

/// `pushsense-bridge can --robot ROBOT --candump LOG --domain DOMAIN --json` and `extra`.
fn robot_bridge(domain: &str, robot: &Path, log: &Path, extra: &[&str]) -> Proc {
    let (robot, log) = (robot.to_str().unwrap(), log.to_str().unwrap());
    let mut args = vec![
        "can",
        "--robot",
        robot,
        "--candump",
        log,
        "--domain",
        domain,
        "--json",
    ];
    args.extend_from_slice(extra);
    bridge(&args)
}

/// In `domain`: a node, a subscriber of the robot's samples and a publisher of its IMU
/// readings (the node must outlive both).
fn samples_and_imu(
    domain: &str,
) -> (
    pushsense_shared::ipc::DomainNode,
    pushsense_shared::ipc::StreamSubscriber<MotorSample>,
    pushsense_shared::ipc::StreamPublisher<pushsense_shared::ImuReading>,
) {
    use pushsense_shared::Stream;
    let node = pushsense_shared::ipc::node(domain, "test-samples").unwrap();
    let samples =
        pushsense_shared::ipc::StreamSubscriber::create(&node, &drive(), Stream::Samples).unwrap();
    let imu = pushsense_shared::ipc::StreamPublisher::create(&node, &drive(), Stream::Imu).unwrap();
    (node, samples, imu)
}

/// Asserts the runtime answered `samples` (`estimates`, in order) exactly as the robot model
/// `model` at `mass_kg` does in this process: the same force bits, and the same
/// `INVALID_INPUT` and `OUT_OF_RANGE` flags.
fn answered_as_in_process(
    estimates: &[pushsense_shared::ForceEstimate],
    samples: &[MotorSample],
    model: &str,
    mass_kg: f64,
) {
    let table =
        std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(model)).unwrap();
    let model = Model::from_bytes(&table).unwrap();
    let mut est = Estimator::new(model, Kernel::detect()).with_robot_mass(mass_kg as f32);
    let judged = f::INVALID_INPUT | f::OUT_OF_RANGE;
    for (e, s) in estimates.iter().zip(samples) {
        let want = est.push_sample(s).push(model.output_layout());
        assert_eq!(
            (
                e.force_x_n.to_bits(),
                e.force_y_n.to_bits(),
                e.flags & judged
            ),
            (
                want.force_x_n.to_bits(),
                want.force_y_n.to_bits(),
                want.flags & judged
            ),
            "seq {}",
            e.sample_seq
        );
    }
}

const ROBOT_FILE: &str = r#"
[[module]]
drive = { protocol = "odrive", node = 0 }
steer = { protocol = "odrive", node = 1, gear_ratio = 12.0, zero_rev = 0.25 }
[[module]]
drive = { protocol = "odrive", node = 2, negate = ["speed", "motor-current"] }
steer = { protocol = "odrive", node = 3, gear_ratio = 12.0, zero_rev = 0.25 }
"#;

/// One run of the robot `scenario` (a path from the repository root) logged as four ODrive
/// axes ([`robot_frames`]), the axis of node `silent` sending nothing for samples
/// 1000..1100, and the robot file that names them.
fn robot_bus_log(
    tag: &str,
    scenario: &str,
    silent: Option<u32>,
) -> (pushsense_shared::dataset::RobotDataset, PathBuf, PathBuf) {
    let data_dir = scratch(&format!("{tag}-data"));
    let _ = std::fs::remove_dir_all(&data_dir);
    let scenario = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(scenario);
    #[rustfmt::skip]
    let mut sim = pushsense_tests::spawn("drive-sim", "drive-sim", &[
        "generate", "--scenario", scenario.to_str().unwrap(), "--runs", "1", "--seed", "7",
        "--jobs", "1", "--out", data_dir.to_str().unwrap(),
    ]);
    assert_eq!(sim.wait_exit(WAIT).unwrap(), 0, "drive-sim generate");
    let data = pushsense_shared::dataset::RobotDataset::open(&data_dir).unwrap();
    let mut log = String::new();
    for k in 0..data.manifest.samples_per_run {
        let s = data.sample(0, k);
        let skip = silent.filter(|_| (1000..1100).contains(&k));
        log += &robot_frames(100_000_000 + 1000 * k as u64, &s.channels[..4], skip);
    }
    let log_path = scratch(&format!("{tag}.log"));
    std::fs::write(&log_path, log).unwrap();
    let robot_path = scratch(&format!("{tag}.toml"));
    std::fs::write(&robot_path, ROBOT_FILE).unwrap();
    (data, log_path, robot_path)
}

/// `can --robot`: drive-sim's FOC robot logged as four ODrive axes on one bus replays as
/// robot samples — each channel the simulator's (steer angles through the gear, a mirrored
/// drive negated back), in module order — and the runtime answers each one as the same
/// samples answered in this process do (flagged `OUT_OF_RANGE`: the model never saw
/// field-oriented steering motors); a steer axis silent for 100 ms makes the samples from
/// 25 ms on stale and refused, and nothing else.
#[test]
fn a_robots_candump_log_replays_as_robot_samples_the_runtime_answers() {
    let _watchdog = watchdog("robot_candump", LIMIT);
    let (data, log_path, robot_path) = robot_bus_log(
        "robot-foc",
        "drive-sim/scenarios/robot-foc-mixed.toml",
        Some(3),
    );
    let n = data.manifest.samples_per_run as u64;
    let silent = 1000..1100u64;
    let model = "models/robot-foc/model.pstable";
    let (domain, rt, mut c) = robot_runtime("robotcan", model, data.mass_kg(0));
    let node = pushsense_shared::ipc::node(&domain, "test-samples").unwrap();
    let samples = pushsense_shared::ipc::StreamSubscriber::<MotorSample>::create(
        &node,
        &drive(),
        pushsense_shared::Stream::Samples,
    )
    .unwrap();
    let mut b = robot_bridge(
        &domain,
        &robot_path,
        &log_path,
        &["--wait-subscribers", "2"],
    );
    let got = receive_while_running(&mut b, &samples, |_| {
        c.drain().unwrap();
    });
    let r = report(b);
    assert_eq!(r["published"], n);
    assert_eq!(r["stale_samples"], 75, "ticks 1025..=1099");
    assert_eq!(r["can"]["frames"]["decoded"], 12 * n - 3 * 100);
    assert_eq!(r["can"]["frames"]["unknown_id"], 0);

    assert_eq!(got.len() as u64, n, "every tick a sample");
    let stale = 1025..1100u64;
    for (k, s) in (0u64..).zip(&got) {
        assert_eq!((s.seq, s.channel_count), (k, 4));
        assert!(!s.imu.is_reading(), "no IMU on the bus");
        let want = data.sample(0, k as usize);
        // Module 1's steer holds its last values while silent, until they are stale.
        let held = data.sample(0, silent.start as usize - 1);
        for (m, (c, w)) in s.channels[..4].iter().zip(&want.channels).enumerate() {
            let w = if m == 3 && silent.contains(&k) {
                &held.channels[3]
            } else {
                w
            };
            assert_eq!(
                (c.module, c.role),
                (w.module, w.role),
                "sample {k} motor {m}"
            );
            if m == 3 && stale.contains(&k) {
                assert!(c.dc_voltage_v.is_nan() && c.angle_rad.is_nan());
                assert_ne!(c.flags & pushsense_shared::motor_flags::STALE, 0);
                continue;
            }
            assert_eq!(
                c.flags,
                pushsense_shared::motor_flags::REPLAYED
                    | pushsense_shared::motor_flags::FIELD_ORIENTED,
                "sample {k} motor {m}"
            );
            let close = |a: f32, b: f32, what: &str| {
                assert!(
                    (a - b).abs() <= 1e-5 * b.abs().max(1.0),
                    "sample {k} motor {m} {what}: {a} vs {b}"
                );
            };
            assert_eq!(
                (c.dc_voltage_v, c.dc_current_a, c.motor_current_a),
                (w.dc_voltage_v, w.dc_current_a, w.motor_current_a),
                "sample {k} motor {m}"
            );
            close(c.speed_rpm, w.speed_rpm, "speed");
            if m % 2 == 1 {
                close(c.angle_rad, w.angle_rad, "steer angle");
            } else {
                assert!(c.angle_rad.is_nan());
            }
        }
    }

    // The runtime answered each sample as this process does.
    c.until("every sample answered", WAIT, |c| {
        c.estimates.len() as u64 >= n
    })
    .unwrap();
    let estimates = answers(&c, n);
    answered_as_in_process(&estimates, &got, model, data.mass_kg(0));
    for e in &estimates {
        let invalid = e.flags & f::INVALID_INPUT != 0;
        assert_eq!(
            invalid,
            stale.contains(&e.sample_seq),
            "seq {}",
            e.sample_seq
        );
        // The model was trained with six-step steering motors; ODrive steers are beyond it.
        assert!(
            invalid || e.flags & f::OUT_OF_RANGE != 0,
            "seq {}: {:#x}",
            e.sample_seq,
            e.flags
        );
    }
    stop(rt);
}

/// `can --robot … --imu`: readings published on `pushsense/<robot>/imu` beside the bus go into
/// the robot's samples — the first sample waits for the first reading, each carries the
/// latest one (or none when it is older than the bound), in the order they were sent.
#[test]
fn a_robots_samples_carry_the_imu_readings_published_beside_its_bus() {
    use pushsense_shared::{Imu, ImuReading};
    let _watchdog = watchdog("robot_imu", LIMIT);
    let (data, log_path, robot_path) = robot_bus_log(
        "robot-imu",
        "drive-sim/scenarios/robot-foc-mixed.toml",
        None,
    );
    let n = data.manifest.samples_per_run;
    let domain = private_domain("robotimu");
    let (_node, samples, imu) = samples_and_imu(&domain);
    let mut b = robot_bridge(
        &domain,
        &robot_path,
        &log_path,
        &["--imu", "--wait-subscribers", "1"],
    );
    let mut sent = 0u64;
    let got = receive_while_running(&mut b, &samples, |_| {
        let k = sent as f32;
        imu.send(ImuReading {
            seq: sent,
            timestamp_ns: pushsense_shared::clock::monotonic_ns(),
            imu: Imu {
                accel_x_m_s2: k,
                accel_y_m_s2: -k,
                yaw_rate_rad_s: 0.5,
                reserved: 0,
            },
        })
        .unwrap();
        sent += 1;
    });
    let r = report(b);
    assert_eq!(got.len(), n, "every tick a sample");
    assert!(
        got[0].imu.is_reading(),
        "the first sample waited for a reading"
    );
    let carried: Vec<f32> = got
        .iter()
        .filter(|s| s.imu.is_reading())
        .map(|s| s.imu.accel_x_m_s2)
        .collect();
    for s in got.iter().filter(|s| s.imu.is_reading()) {
        let i = s.imu;
        assert!(
            i.accel_y_m_s2 == -i.accel_x_m_s2
                && i.yaw_rate_rad_s == 0.5
                && i.accel_x_m_s2 < sent as f32,
            "sample {}: a reading as sent: {i:?}",
            s.seq
        );
    }
    assert!(carried.windows(2).all(|w| w[1] >= w[0]), "in order");
    assert_eq!(
        r["samples_without_imu"],
        (n - carried.len()) as u64,
        "every sample without a reading counted"
    );
}

/// A robot steered by ODrives, end to end on the model trained for such drives: drive-sim's
/// `foc-steer` robot (held-out seed) logged as four ODrive axes, its IMU published beside the
/// bus (each sample's reading as the bridge reaches it) and put into the samples (`--imu`),
/// answered by `models/robot-foc-steer-imu` in range — it knows field-oriented steering
/// motors — and exactly as the same samples are answered in this process.
#[test]
fn an_odrive_steered_robot_with_its_imu_is_answered_in_range_by_its_model() {
    use pushsense_shared::ImuReading;
    let _watchdog = watchdog("robot_foc_steer", LIMIT);
    let (data, log_path, robot_path) = robot_bus_log(
        "robot-foc-steer",
        "trainer/scenarios/robot-foc-steer-mixed.toml",
        None,
    );
    let n = data.manifest.samples_per_run as u64;
    let model = "models/robot-foc-steer-imu/model.pstable";
    let (domain, rt, mut c) = robot_runtime("robotfs", model, data.mass_kg(0));
    let (_node, samples, imu) = samples_and_imu(&domain);
    let mut b = robot_bridge(
        &domain,
        &robot_path,
        &log_path,
        &["--imu", "--wait-subscribers", "2"],
    );
    let mut sent = 0u64;
    let got = receive_while_running(&mut b, &samples, |got| {
        let next = got.last().map_or(0, |s| s.seq + 1).min(n - 1);
        imu.send(ImuReading {
            seq: sent,
            timestamp_ns: pushsense_shared::clock::monotonic_ns(),
            imu: data.sample(0, next as usize).imu,
        })
        .unwrap();
        sent += 1;
        c.drain().unwrap();
    });
    let r = report(b);
    assert_eq!(got.len() as u64, n);
    c.until("every sample answered", WAIT, |c| {
        c.estimates.len() as u64 >= n
    })
    .unwrap();
    let estimates = answers(&c, n);
    answered_as_in_process(&estimates, &got, model, data.mass_kg(0));
    let mut out_of_range = 0;
    let mut without_imu = 0;
    for (e, s) in estimates.iter().zip(&got) {
        without_imu += u64::from(!s.imu.is_reading());
        out_of_range += u64::from(e.flags & f::OUT_OF_RANGE != 0);
        assert_eq!(
            e.flags & f::INVALID_INPUT != 0,
            !s.imu.is_reading(),
            "seq {}: refused exactly when the IMU reading is missing",
            e.sample_seq
        );
    }
    assert_eq!(r["samples_without_imu"], without_imu);
    assert_eq!(
        out_of_range, 0,
        "an ODrive-steered robot is within the foc-steer model's ranges"
    );
    stop(rt);
}

/// `can --robot`: what a robot's bus cannot use is refused before anything is opened, naming
/// the flag or the file: one drive's flags, `--pace max`, `--to-dataset`, `--negate` (each
/// motor's is in the robot file), `--imu` or `--force-sensor` without a robot, a robot file that
/// is wrong.
#[test]
fn a_robot_bridge_refuses_what_it_cannot_use_naming_it() {
    let _watchdog = watchdog("robot_flags", LIMIT);
    let bin = binary("pushsense-bridge", "pushsense-bridge").unwrap();
    let robot = scratch("flags-robot.toml");
    std::fs::write(&robot, ROBOT_FILE).unwrap();
    let bad = scratch("flags-bad-robot.toml");
    std::fs::write(&bad, ROBOT_FILE.replace("gear_ratio = 12.0, ", "")).unwrap();
    let (robot, bad) = (robot.to_str().unwrap(), bad.to_str().unwrap());
    let log = scratch("robot-flags.log");
    let refused = |args: &[&str], why: &str| {
        let mut all = vec!["can", "--candump", "none.log", "--domain", "robotflags"];
        all.extend_from_slice(args);
        let mut b = Proc::spawn_logged("pushsense-bridge", &bin, &all, &log).unwrap();
        let code = b.wait_exit(WAIT).unwrap();
        let text = std::fs::read_to_string(&log).unwrap();
        assert!(
            code != 0 && text.contains(why),
            "{args:?}: exit {code}: {text}"
        );
    };
    refused(
        &["--robot", robot, "--node", "3"],
        "the argument '--robot <FILE>' cannot be used with '--node <NODE>'",
    );
    refused(
        &["--robot", robot, "--pace", "max"],
        "--pace and --loop are for one drive's --candump log",
    );
    refused(
        &["--robot", robot, "--to-dataset", "out"],
        "record a robot with pushsense record --robot-mass-kg",
    );
    refused(
        &["--robot", robot, "--negate", "speed"],
        "each motor's negate is in the robot file",
    );
    for sensor in ["--imu", "--force-sensor"] {
        refused(
            &["--protocol", "odrive", "--node", "3", sensor],
            "--imu and --force-sensor are for a robot (--robot FILE)",
        );
    }
    refused(
        &["--robot", bad],
        "flags-bad-robot.toml: module[0].steer: a steer motor needs gear_ratio",
    );
}

/// A real robot recorded with its force sensor, as the issue's premise has it (one robot of
/// the fleet carries one for a while): the robot's bus (a candump log of drive-sim's
/// ODrive-steered robot), its IMU and a force sensor's readings published beside it
/// (`--imu --force-sensor`), recorded by `pushsense record --robot-mass-kg`: the dataset's runs
/// hold the bridge's samples with the sensor's push as their truth (velocity, pose and traction
/// unknown: NaN) and the robot's mass.
#[test]
fn a_robot_with_a_force_sensor_beside_its_bus_records_as_a_robot_dataset() {
    use pushsense_shared::ipc::StreamPublisher;
    use pushsense_shared::{ForceReading, ImuReading, Stream};
    let _watchdog = watchdog("robot_record", LIMIT);
    let (data, log_path, robot_path) = robot_bus_log(
        "robot-rec",
        "trainer/scenarios/robot-foc-steer-mixed.toml",
        None,
    );
    let n = data.manifest.samples_per_run as u64;
    let domain = private_domain("robotrec");
    let (node, samples, imu) = samples_and_imu(&domain);
    let force =
        StreamPublisher::<ForceReading>::create(&node, &drive(), Stream::ForceSensor).unwrap();
    let out = scratch("robot-recorded");
    let _ = std::fs::remove_dir_all(&out);
    #[rustfmt::skip]
    let recorder = pushsense_tests::spawn("pushsense-tools", "pushsense", &[
        "record", "--domain", &domain, "--out", out.to_str().unwrap(), "--run-s", "0.5",
        "--idle", "1s", "--robot-mass-kg", "95", "--json",
    ]);
    let mut b = robot_bridge(
        &domain,
        &robot_path,
        &log_path,
        &["--imu", "--force-sensor", "--wait-subscribers", "1"],
    );
    let platform = |set: &pushsense_shared::dataset::RobotDataset, run: usize, k: usize| {
        pushsense_shared::robot::platform_truth_of_row(set.truth.row(run, k))
    };
    let mut sent = Vec::new();
    let got = receive_while_running(&mut b, &samples, |got| {
        let next = got.last().map_or(0, |s| s.seq + 1).min(n - 1) as usize;
        let now = pushsense_shared::clock::monotonic_ns();
        let seq = sent.len() as u64;
        imu.send(ImuReading {
            seq,
            timestamp_ns: now,
            imu: data.sample(0, next).imu,
        })
        .unwrap();
        let push = platform(&data, 0, next);
        let reading = ForceReading {
            seq,
            timestamp_ns: now,
            force_x_n: push.force_x_n,
            force_y_n: push.force_y_n,
            torque_z_nm: push.torque_z_nm,
            reserved: 0,
        };
        force.send(reading).unwrap();
        sent.push(reading);
    });
    let r = report(b);
    assert_eq!(got.len() as u64, n);
    assert_eq!(
        r["truths"],
        n - r["samples_without_truth"].as_u64().unwrap()
    );
    let rec = json_report(recorder, WAIT);
    assert!(rec["runs"].as_u64().unwrap() >= 1, "{rec}");
    let recorded = pushsense_shared::dataset::RobotDataset::open(&out).unwrap();
    assert_eq!(recorded.mass_kg(0), 95.0);
    for run in 0..recorded.manifest.runs {
        for k in 0..recorded.manifest.samples_per_run {
            let t = platform(&recorded, run, k);
            let (x, y, z) = (t.force_x_n, t.force_y_n, t.torque_z_nm);
            assert!(
                sent.iter()
                    .any(|r| (r.force_x_n, r.force_y_n, r.torque_z_nm) == (x, y, z)),
                "run {run} sample {k}: a truth the sensor sent ({x}, {y}, {z})"
            );
            assert!(
                t.vel_x_m_s.is_nan() && t.pose_x_m.is_nan() && t.traction_used.is_nan(),
                "not measured, not invented: {t:?}"
            );
            assert!(recorded.sample(run, k).imu.is_reading(), "with its IMU");
        }
    }
}
