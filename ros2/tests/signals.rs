//! SIGINT/SIGTERM reach the node's own thread, never RustDDS's: a signal with a handler
//! delivered to RustDDS's event loop interrupts its `epoll_wait`, which it treats as fatal (the
//! participant stopped, the node ran on deaf and ignored the SIGTERM; seen under `timeout`,
//! which sends SIGTERM then SIGCONT). Runs in a network namespace of its own (root).

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The signal mask of each of `pid`'s threads, by thread name.
fn blocked_masks(pid: u32) -> Vec<(String, u64)> {
    let mut masks = Vec::new();
    for task in std::fs::read_dir(format!("/proc/{pid}/task")).unwrap() {
        let dir = task.unwrap().path();
        let name = std::fs::read_to_string(dir.join("comm")).unwrap_or_default();
        let status = std::fs::read_to_string(dir.join("status")).unwrap_or_default();
        if let Some(hex) = status.lines().find_map(|l| l.strip_prefix("SigBlk:")) {
            masks.push((
                name.trim().to_owned(),
                u64::from_str_radix(hex.trim(), 16).unwrap(),
            ));
        }
    }
    masks
}

#[test]
fn termination_signals_go_to_the_node_and_stop_it_cleanly() {
    assert_eq!(
        unsafe { libc::geteuid() },
        0,
        "this test runs pushsense-ros2 in a network namespace of its own: run it as root"
    );
    let log = std::env::temp_dir().join(format!("ros2-signals-{}.log", std::process::id()));
    let mut node = Command::new("unshare")
        .arg("--net")
        .arg(env!("CARGO_BIN_EXE_pushsense-ros2"))
        .args(["run", "--domain", &format!("ros2sig{}", std::process::id())])
        .env_remove("ROS_DOMAIN_ID")
        .stderr(std::fs::File::create(&log).unwrap())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let pid = node.id();
    let start = Instant::now();
    let masks = loop {
        let masks = blocked_masks(pid);
        if masks
            .iter()
            .filter(|(n, _)| n.starts_with("RustDDS"))
            .count()
            >= 2
            && std::fs::read_to_string(&log)
                .unwrap()
                .contains("forwarding")
        {
            break masks;
        }
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "node not up: {masks:?}"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let bit = |sig: libc::c_int| 1u64 << (sig - 1);
    for (name, mask) in &masks {
        let blocked = mask & bit(libc::SIGTERM) != 0 && mask & bit(libc::SIGINT) != 0;
        assert_eq!(
            blocked,
            name.starts_with("RustDDS"),
            "thread {name}: SigBlk {mask:#x}"
        );
    }
    // What `timeout` does: SIGTERM, then SIGCONT.
    unsafe {
        libc::kill(pid as libc::pid_t, libc::SIGTERM);
        libc::kill(pid as libc::pid_t, libc::SIGCONT);
    }
    let exited = loop {
        if let Some(status) = node.try_wait().unwrap() {
            break status;
        }
        if start.elapsed() > Duration::from_secs(30) {
            node.kill().unwrap();
            panic!("SIGTERM did not stop the node");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(exited.success(), "exit {exited}");
    assert!(text.contains("stopped"), "{text}");
    assert!(
        !text.contains("poll failed"),
        "RustDDS's event loop was interrupted"
    );
}
