//! Support for pushsense's tests that start real processes: the one watchdog, private
//! iceoryx2 domains and loopback-only network namespaces. The child processes and the force/truth collector are the tools' own
//! ([`pushsense_tools::proc`], [`pushsense_tools::collector`]), shared with the demo.
#![deny(missing_docs)]

use std::io::Read;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use pushsense_tools::proc::{Proc, binary, kill_all_children};

/// A running watchdog; dropping it (at the end of the test) cancels it.
#[derive(Debug)]
#[must_use = "the watchdog is cancelled when dropped"]
pub struct Watchdog {
    _cancel: std::sync::mpsc::Sender<()>,
}

/// The workspace's processes the tests start (package, binary).
const PROCESSES: [(&str, &str); 7] = [
    ("drive-sim", "drive-sim"),
    ("pushsense-runtime", "pushsense-runtime"),
    ("pushsense-bridge", "pushsense-bridge"),
    ("pushsense-tools", "pushsense"),
    ("pushsense-tools", "pushsense-latency"),
    ("pushsense-controller", "pushsense-controller"),
    ("pushsense-ros2", "pushsense-ros2"),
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

/// A network namespace with only loopback (up, multicast on, a multicast route), held by a
/// sleeping child; processes enter it with `nsenter` and get its DDS domain as
/// `ROS_DOMAIN_ID`. Whatever a DDS participant inside sends never leaves this machine.
pub struct NetNs {
    holder: Proc,
    ros_domain_id: String,
}

impl NetNs {
    /// Creates the namespace (root needed: fails the test saying so).
    pub fn new(ros_domain_id: &str) -> Self {
        assert_eq!(
            unsafe { libc::geteuid() },
            0,
            "this test creates a network namespace (for its DDS participants): run it as root"
        );
        let mut command = Command::new("unshare");
        command.args(["--net", "sleep", "3600"]);
        let holder = Proc::spawn_command("netns holder", command).unwrap();
        let ours = std::fs::read_link("/proc/self/ns/net").unwrap();
        let path = format!("/proc/{}/ns/net", holder.pid());
        let start = Instant::now();
        while std::fs::read_link(&path).ok().is_none_or(|ns| ns == ours) {
            assert!(
                start.elapsed() < Duration::from_secs(5),
                "unshare --net did not start"
            );
            std::thread::sleep(Duration::from_millis(5));
        }
        let ns = Self {
            holder,
            ros_domain_id: ros_domain_id.to_owned(),
        };
        for args in [
            &["link", "set", "lo", "up", "multicast", "on"][..],
            &["route", "add", "224.0.0.0/4", "dev", "lo"][..],
        ] {
            let status = ns.command(Path::new("ip"), args).status().unwrap();
            assert!(status.success(), "ip {args:?} in the namespace");
        }
        let links = ns
            .command(Path::new("ip"), &["-o", "link"])
            .output()
            .unwrap();
        let links = String::from_utf8_lossy(&links.stdout).into_owned();
        assert_eq!(links.lines().count(), 1, "only loopback: {links}");
        ns
    }

    /// `program args` inside the namespace.
    pub fn command(&self, program: &Path, args: &[&str]) -> Command {
        let mut c = Command::new("nsenter");
        c.arg(format!("--net=/proc/{}/ns/net", self.holder.pid()))
            .arg("--")
            .arg(program)
            .args(args)
            .env("ROS_DOMAIN_ID", &self.ros_domain_id);
        c
    }

    /// Workspace binary `name` of `package` inside the namespace: stdout captured, stderr
    /// into `log`.
    pub fn spawn(&self, package: &str, name: &str, args: &[&str], log: &Path) -> Proc {
        let bin = binary(package, name).unwrap_or_else(|e| panic!("{name}: {e:#}"));
        let mut c = self.command(&bin, args);
        c.stdout(Stdio::piped())
            .stderr(std::fs::File::create(log).unwrap());
        Proc::spawn_command(name, c).unwrap()
    }
}
