//! What a domain leaves in shared memory and who may use it (README "Shared memory"): a clean
//! exit leaves nothing, a killed process's resources are removed by the next one, and a second
//! local user can neither publish samples into a domain nor read its estimates.

use std::os::unix::process::CommandExt;
use std::process::{Command, Stdio};
use std::time::Duration;

use pushsense_shared::DriveId;
use pushsense_shared::ipc::domain_files;
use pushsense_tests::{private_domain, runtime, watchdog};
use pushsense_tools::collector::Collector;
use pushsense_tools::proc::{Proc, binary};

const LIMIT: Duration = Duration::from_secs(60);
const WAIT: Duration = Duration::from_secs(30);

fn drive() -> DriveId {
    DriveId::new(DriveId::DEFAULT).unwrap()
}

/// Waits until the runtime's force service exists (its publisher is up).
fn runtime_up(domain: &str) {
    let c = Collector::open(domain, &drive(), "probe").unwrap();
    c.wait_for_runtime(WAIT).unwrap();
}

/// Waits until the runtime's loop runs (its first heartbeat arrived): its start-up, every port
/// of it, is complete.
fn runtime_running(domain: &str) {
    let mut c = Collector::open(domain, &drive(), "probe").unwrap();
    c.wait_for_runtime(WAIT).unwrap();
    c.until("the runtime's first heartbeat", WAIT, |c| {
        !c.heartbeats.is_empty()
    })
    .unwrap();
}

#[test]
fn a_clean_exit_leaves_nothing_in_shared_memory_even_before_the_first_sample() {
    let _watchdog = watchdog("shm_clean_exit", LIMIT);
    let domain = private_domain("shmclean");
    let mut rt = runtime(&domain);
    runtime_up(&domain);
    assert!(
        domain_files(&domain)
            .iter()
            .any(|f| f.ends_with(".global_mgmt")),
        "the running domain has its files"
    );
    // SIGTERM while the runtime has not yet seen a sample (nor waited on its node).
    rt.signal(libc::SIGTERM);
    assert_eq!(rt.wait_exit(WAIT).unwrap(), 0, "SIGTERM is a clean exit");
    assert_eq!(domain_files(&domain), Vec::<String>::new());
}

#[test]
fn the_next_process_removes_what_a_killed_one_left() {
    let _watchdog = watchdog("shm_killed", LIMIT);
    let domain = private_domain("shmkill");
    let rt = runtime(&domain);
    // Killed while running (a kill in the middle of its start-up can leave a half-created
    // port that iceoryx2's clean-up of the dead node does not remove: README "Shared memory").
    runtime_running(&domain);
    rt.signal(libc::SIGKILL);
    drop(rt);
    assert!(
        domain_files(&domain)
            .iter()
            .any(|f| f.ends_with(".node_monitor")),
        "SIGKILL leaves the node's files behind"
    );
    // The next runtime's log, to say why if it does not exit cleanly.
    let log = std::env::temp_dir().join(format!("pushsense-{domain}.log"));
    let bin = binary("pushsense-runtime", "pushsense-runtime").unwrap();
    let args = ["run", "--domain", &domain, "--stats-s", "0"];
    let mut next = Proc::spawn_logged("pushsense-runtime", &bin, &args, &log).unwrap();
    // SIGTERM as soon as its force publisher exists, maybe during its start-up: still a
    // clean exit.
    runtime_up(&domain);
    next.signal(libc::SIGTERM);
    let code = next.wait_exit(WAIT).unwrap();
    assert_eq!(
        code,
        0,
        "the next runtime's log:\n{}",
        Proc::log_tail(&log, 30)
    );
    assert_eq!(domain_files(&domain), Vec::<String>::new());
    let _ = std::fs::remove_file(&log);
}

/// Runs workspace binary `name` of `package` as uid/gid 65534 (nobody) with `args`; its exit
/// code and stderr.
fn as_nobody(package: &str, name: &str, args: &[&str]) -> (i32, String) {
    let mut command = Command::new(binary(package, name).unwrap());
    command
        .args(args)
        .uid(65534)
        .gid(65534)
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let mut p = Proc::spawn_command(name, command).unwrap();
    let code = p.wait_exit(WAIT).unwrap();
    let mut err = String::new();
    std::io::Read::read_to_string(&mut p.child.stderr.take().unwrap(), &mut err).unwrap();
    (code, err)
}

#[test]
fn a_second_user_can_neither_publish_into_a_domain_nor_read_its_estimates() {
    // SAFETY: geteuid has no preconditions.
    assert_eq!(
        unsafe { libc::geteuid() },
        0,
        "this test switches to a second uid and needs root (CI runs as root); run it as root or \
         skip it by name (--skip a_second_user)"
    );
    let _watchdog = watchdog("shm_second_user", LIMIT);
    let domain = private_domain("shmuser");
    let rt = runtime(&domain);
    runtime_up(&domain);
    let mut c = Collector::open(&domain, &drive(), "owner").unwrap();
    for (package, name, args) in [
        (
            "drive-sim",
            "drive-sim",
            vec!["run", "--case", "5", "--domain", domain.as_str()],
        ),
        (
            "pushsense-tools",
            "pushsense",
            vec!["score", "--domain", domain.as_str(), "--wait-s", "1"],
        ),
    ] {
        let (code, err) = as_nobody(package, name, &args);
        assert_ne!(code, 0, "{name} as nobody must fail: {err}");
        assert!(
            err.contains("belongs to uid 0") && err.contains("uid 65534"),
            "{name} says why: {err}"
        );
    }
    c.drain().unwrap();
    assert!(
        c.estimates.is_empty(),
        "no sample from the second user was answered"
    );
    drop(rt);
}
