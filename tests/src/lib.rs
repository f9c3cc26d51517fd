//! Support for pushsense's tests that start real processes: the one watchdog and private
//! iceoryx2 domains. The child processes and the force/truth collector are the tools' own
//! ([`pushsense_tools::proc`], [`pushsense_tools::collector`]), shared with the demo.
#![deny(missing_docs)]

use std::time::Duration;

use pushsense_tools::proc::kill_all_children;

/// A running watchdog; dropping it (at the end of the test) cancels it.
#[derive(Debug)]
#[must_use = "the watchdog is cancelled when dropped"]
pub struct Watchdog {
    _cancel: std::sync::mpsc::Sender<()>,
}

/// Starts a watchdog thread: if the returned guard still lives after `limit`, SIGKILLs every
/// child still alive and exits this process with status 101 (a failed test), so nothing can
/// hang CI.
pub fn watchdog(what: &str, limit: Duration) -> Watchdog {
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
