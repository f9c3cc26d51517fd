//! `pushsense-latency` against a live runtime that is SIGKILLed and restarted mid-run: the
//! harness carries on, reports the restart and counts the samples lost in the gap.

use std::time::Duration;

use pushsense_shared::DriveId;
use pushsense_tests::{json_report, private_domain, runtime, spawn, watchdog};
use pushsense_tools::collector::Collector;

const WAIT: Duration = Duration::from_secs(30);

#[test]
fn the_latency_harness_survives_a_runtime_restart_and_counts_the_gap() {
    let _watchdog = watchdog("latency_restart", Duration::from_secs(90));
    let domain = private_domain("latrestart");
    let rt = runtime(&domain);
    Collector::open(&domain, &DriveId::new(DriveId::DEFAULT).unwrap(), "probe")
        .unwrap()
        .wait_for_runtime(WAIT)
        .unwrap();
    let harness = spawn(
        "pushsense-tools",
        "pushsense-latency",
        &["--domain", &domain, "--duration", "6s", "--json"],
    );
    std::thread::sleep(Duration::from_secs(2));
    rt.signal(libc::SIGKILL);
    drop(rt);
    std::thread::sleep(Duration::from_millis(300));
    let new_rt = runtime(&domain);
    let new_pid = new_rt.pid();
    let report = json_report(harness, WAIT);
    let restarts = report["restarts"].as_array().expect("restarts listed");
    assert_eq!(restarts.len(), 1, "one restart: {report}");
    let r = &restarts[0];
    assert_eq!(
        r["new_pid"], new_pid,
        "the new runtime is followed: {report}"
    );
    let in_gap = r["lost"].as_u64().unwrap();
    // The 300 ms between the kill and the restart went unanswered (how many samples the
    // harness sent in them depends on how much CPU it got meanwhile).
    assert!(in_gap > 0, "samples lost in the gap: {report}");
    assert!(r["gap_ms"].as_f64().unwrap() >= 300.0, "{report}");
    assert_eq!(report["lost_in_restarts"], in_gap);
    assert!(
        report["lost"].as_u64().unwrap() >= in_gap,
        "the gap is part of the losses: {report}"
    );
    let received = report["received"].as_u64().unwrap();
    let sent = report["sent"].as_u64().unwrap();
    assert_eq!(sent, 6000, "{report}");
    assert!(
        received + report["lost"].as_u64().unwrap() == sent,
        "every sample answered or lost: {report}"
    );
    assert!(received > 4000, "both runtimes answered: {report}");
    assert_eq!(report["runtime_exited"], false);
}
