//! The soak in CI: `pushsense soak --duration 60s --with-ros2` — the live robot chain and the
//! ROS 2 node with random SIGKILLs of each of its four processes, every counter reconciled,
//! estimates bit-identical to a fresh session's, RSS flat, nothing left in shared memory
//! (`tools/src/soak.rs`); inside a loopback-only network namespace (the node's DDS
//! participant), so root. Longer runs: BENCHMARKS.md "Soak".

use std::time::Duration;

use std::io::Read;

use pushsense_tests::{NetNs, private_domain, watchdog};
use pushsense_tools::proc::Proc;

/// The exit code and the JSON report (printed even when the soak fails).
fn exit_and_json(mut p: Proc, wait: Duration) -> (i32, serde_json::Value) {
    let code = p.wait_exit(wait).unwrap();
    let mut out = String::new();
    p.child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut out)
        .unwrap();
    let report = serde_json::from_str(out.trim()).unwrap_or_else(|e| panic!("{e}: {out:?}"));
    (code, report)
}

#[test]
fn the_chain_survives_random_kills_with_every_counter_reconciled() {
    let _watchdog = watchdog("soak", Duration::from_secs(240));
    // Seed 1 kills each of the four processes within the minute.
    let ns = NetNs::new("9");
    let log = std::env::temp_dir().join(format!("{}.log", private_domain("soak")));
    let soak = ns.spawn(
        "pushsense-tools",
        "pushsense",
        &[
            "soak",
            "--duration",
            "60s",
            "--seed",
            "1",
            "--with-ros2",
            "--json",
        ],
        &log,
    );
    let (code, report) = exit_and_json(soak, Duration::from_secs(200));
    assert_eq!(report["violations"], serde_json::json!([]), "{report}");
    assert_eq!(code, 0, "{report}");
    for role in ["drive-sim", "runtime", "controller", "ros2"] {
        assert!(
            report["kills"][role].as_u64().unwrap_or(0) >= 1,
            "{role} killed at least once: {report}"
        );
    }
    let kills: u64 = report["kills"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert!(kills >= 15, "{kills} kills in a minute: {report}");
    assert!(
        report["estimates_checked"].as_u64().unwrap() > 30_000,
        "{report}"
    );
    assert!(
        report["lost_in_kill_windows"].as_u64().unwrap() > 0,
        "{report}"
    );
    let restarts = report["converged_after_s"].as_array().unwrap();
    assert!(!restarts.is_empty(), "{report}");
}
