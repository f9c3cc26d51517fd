//! Bad flags and environment fail before the DDS participant exists, naming what is wrong.
//! Each run is inside a fresh network namespace (`unshare --net`, root), so even a regression
//! that created the participant first could not announce it beyond this machine.

use std::process::{Command, Output};

fn run(args: &[&str], env: &[(&str, &str)]) -> Output {
    assert_eq!(
        unsafe { libc::geteuid() },
        0,
        "these tests run pushsense-ros2 in a network namespace of their own: run them as root"
    );
    let mut c = Command::new("unshare");
    c.arg("--net")
        .arg(env!("CARGO_BIN_EXE_pushsense-ros2"))
        .args(["run", "--domain", "ros2-cli-test"])
        .args(args)
        .env_remove("ROS_DOMAIN_ID");
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().expect("running unshare --net pushsense-ros2")
}

fn refused(args: &[&str], env: &[(&str, &str)], expected: &str) {
    let out = run(args, env);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{args:?} {env:?} was accepted");
    assert!(
        stderr.contains(expected),
        "{args:?} {env:?}: expected {expected:?} in\n{stderr}"
    );
    // A DDS participant in a namespace without a network logs RustDDS warnings (no multicast
    // join): none may appear, the error comes first.
    assert!(
        !stderr.contains("rustdds") && !stderr.contains("ROS 2 node up"),
        "{args:?}: a DDS participant was created before the error\n{stderr}"
    );
}

#[test]
fn bad_names_and_ids_are_refused_before_the_node_exists() {
    refused(&["--wrench-topic", "/bad name"], &[], "topic '/bad name'");
    refused(
        &["--cmd-vel-in", "--cmd-vel-topic", "cmd vel"],
        &[],
        "topic 'cmd vel'",
    );
    refused(&["--node-name", "bad-name"], &[], "node name 'bad-name'");
    refused(
        &[],
        &[("ROS_DOMAIN_ID", "abc")],
        "ROS_DOMAIN_ID='abc' is not a DDS domain id (0-232)",
    );
    refused(&[], &[("ROS_DOMAIN_ID", "233")], "ROS_DOMAIN_ID='233'");
    refused(&["--ros-domain-id", "233"], &[], "--ros-domain-id");
    refused(&["--rate", "0"], &[], "--rate");
    refused(&["--cmd-vel-in", "--cmd-vel-out"], &[], "--cmd-vel-out");
}
