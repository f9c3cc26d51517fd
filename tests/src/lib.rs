//! Support for pushsense's tests that start real processes: the one watchdog and private
//! iceoryx2 domains. The child processes and the force/truth collector are the tools' own
//! ([`pushsense_tools::proc`], [`pushsense_tools::collector`]), shared with the demo.
#![deny(missing_docs)]

use std::io::Read;
use std::time::Duration;

use pushsense_tools::proc::{Proc, binary, kill_all_children};

/// A running watchdog; dropping it (at the end of the test) cancels it.
#[derive(Debug)]
#[must_use = "the watchdog is cancelled when dropped"]
pub struct Watchdog {
    _cancel: std::sync::mpsc::Sender<()>,
}

/// The workspace's processes the tests start (package, binary).
const PROCESSES: [(&str, &str); 6] = [
    ("drive-sim", "drive-sim"),
    ("pushsense-runtime", "pushsense-runtime"),
    ("pushsense-bridge", "pushsense-bridge"),
    ("pushsense-tools", "pushsense"),
    ("pushsense-tools", "pushsense-latency"),
    ("pushsense-controller", "pushsense-controller"),
];

/// Starts a watchdog thread: if the returned guard still lives after `limit`, SIGKILLs every
/// child still alive and exits this process with status 101 (a failed test), so nothing can
/// hang CI. The first call of a test process first builds the workspace's processes (a no-op
/// when up to date), so a cold build never counts against a test's limit.
pub fn watchdog(what: &str, limit: Duration) -> Watchdog {
    static BUILT: std::sync::Once = std::sync::Once::new();
    BUILT.call_once(|| {
        for (package, name) in PROCESSES {
            binary(package, name).unwrap_or_else(|e| panic!("{name}: {e:#}"));
        }
    });
    let what = what.to_owned();
    let (tx, rx) = std::sync::mpsc::channel::<()>();
    std::thread::spawn(move || {
        if rx.recv_timeout(limit) != Err(std::sync::mpsc::RecvTimeoutError::Timeout) {
            return;
        }
        eprintln!("watchdog: {what} did not finish within {limit:?}; killing its children");
        kill_all_children();
        std::process::exit(101);
    });
    Watchdog { _cancel: tx }
}

/// A domain private to `tag` and this process (≤ 32 characters).
pub fn private_domain(tag: &str) -> String {
    let mut d = format!("t{}-{tag}", std::process::id());
    d.truncate(32);
    d
}

/// Starts workspace binary `name` of `package` with `args` (stdout captured, stderr
/// discarded).
pub fn spawn(package: &str, name: &str, args: &[&str]) -> Proc {
    let bin = binary(package, name).unwrap_or_else(|e| panic!("{name}: {e:#}"));
    Proc::spawn(name, &bin, args, true).unwrap_or_else(|e| panic!("{name}: {e:#}"))
}

/// A `pushsense-runtime run` (the embedded default model) in `domain`, stats logging off.
pub fn runtime(domain: &str) -> Proc {
    spawn(
        "pushsense-runtime",
        "pushsense-runtime",
        &["run", "--domain", domain, "--stats-s", "0"],
    )
}

/// The `--json` report a child printed on stdout, once it has exited (within `wait`) with
/// status 0.
pub fn json_report(mut p: Proc, wait: Duration) -> serde_json::Value {
    assert_eq!(p.wait_exit(wait).unwrap(), 0, "{} exits cleanly", p.name);
    let mut out = String::new();
    p.child
        .stdout
        .take()
        .unwrap_or_else(|| panic!("{}: stdout not captured", p.name))
        .read_to_string(&mut out)
        .unwrap_or_else(|e| panic!("{}: reading stdout: {e}", p.name));
    serde_json::from_str(out.trim()).unwrap_or_else(|e| panic!("{}: {e}: {out:?}", p.name))
}
