//! Support for pushsense's cross-process tests, the demo and the latency harness: locating
//! (and if needed building) the `drive-sim` and `pushsense-runtime` binaries, child processes
//! that die with their owner, a watchdog, private domains, and an estimate/truth collector.
#![deny(missing_docs)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use iceoryx2::node::Node;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ipc;
use iceoryx2::service::port_factory::PortFactory as _;

use pushsense_shared::clock::monotonic_ns;
use pushsense_shared::ipc::{node, pubsub};
use pushsense_shared::metrics::{Estimates, Metrics, MetricsAccumulator, RunSeries};
use pushsense_shared::{DriveId, ForceEstimate, GroundTruth, Stream};

/// PIDs of every child started by [`Proc::spawn`] and still alive (for the watchdog).
static CHILDREN: Mutex<Vec<u32>> = Mutex::new(Vec::new());
/// Serialises the fallback `cargo build` of [`binary`].
static BUILD: Mutex<()> = Mutex::new(());

/// The directory holding this executable's profile outputs (`target/<profile>`).
fn profile_dir() -> Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the current executable")?;
    let mut dir = exe.parent().context("executable without a directory")?;
    if dir.file_name().is_some_and(|n| n == "deps") {
        dir = dir.parent().context("deps without a parent")?;
    }
    Ok(dir.to_owned())
}

/// The path of workspace binary `name` (`drive-sim`, `pushsense-runtime`) next to this
/// executable. When it is missing, builds it with `cargo build -p <package> --bins` in the same
/// target directory and profile (`release` for `target/release`, else `dev`), printing that
/// it does so. `cargo test --workspace` builds both binaries anyway.
pub fn binary(package: &str, name: &str) -> Result<PathBuf> {
    let path = profile_dir()?.join(name);
    if path.exists() {
        return Ok(path);
    }
    let _guard = BUILD.lock().unwrap_or_else(|e| e.into_inner());
    if path.exists() {
        return Ok(path);
    }
    build(package, name)
}

/// Like [`binary`], but always runs `cargo build` (a quick no-op when the binary is up to
/// date), so a stale binary from an older build is never used. For the demo, which runs
/// outside `cargo test` and so never contends for cargo's build lock.
pub fn fresh_binary(package: &str, name: &str) -> Result<PathBuf> {
    build(package, name)
}

fn build(package: &str, name: &str) -> Result<PathBuf> {
    let dir = profile_dir()?;
    let path = dir.join(name);
    let target = dir.parent().context("profile directory without a parent")?;
    let profile = match dir.file_name().and_then(|n| n.to_str()) {
        Some("release") => "release",
        Some("debug") => "dev",
        Some(other) => other,
        None => "dev",
    };
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    eprintln!(
        "building {} (cargo build --profile {profile} -p {package} --bins)",
        path.display()
    );
    let status = Command::new(cargo)
        .args(["build", "--profile", profile, "-p", package, "--bins"])
        .env("CARGO_TARGET_DIR", target)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .status()
        .context("running cargo build")?;
    if !status.success() || !path.exists() {
        bail!("could not build {} ({status})", path.display());
    }
    Ok(path)
}

/// A child process that is SIGKILLed and reaped when dropped.
#[derive(Debug)]
pub struct Proc {
    /// The child.
    pub child: Child,
    /// A name for messages.
    pub name: String,
}

impl Proc {
    /// Records `child` for the watchdog and wraps it.
    fn register(child: Child, name: &str) -> Self {
        CHILDREN
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push(child.id());
        Self {
            child,
            name: name.to_owned(),
        }
    }

    /// Spawns `program` with `args`; stdout is captured, stderr inherited unless `quiet`.
    pub fn spawn(name: &str, program: &Path, args: &[&str], quiet: bool) -> Result<Self> {
        let child = Command::new(program)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(if quiet {
                Stdio::null()
            } else {
                Stdio::inherit()
            })
            .spawn()
            .with_context(|| format!("cannot start {name} ({})", program.display()))?;
        Ok(Self::register(child, name))
    }

    /// Spawns `program` with `args`, stderr appended to `log` (see [`Self::log_tail`]).
    pub fn spawn_logged(name: &str, program: &Path, args: &[&str], log: &Path) -> Result<Self> {
        let file = std::fs::File::create(log)
            .with_context(|| format!("cannot create {}", log.display()))?;
        let child = Command::new(program)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(file)
            .spawn()
            .with_context(|| format!("cannot start {name} ({})", program.display()))?;
        Ok(Self::register(child, name))
    }

    /// The last `lines` lines of a log file written by a [`Self::spawn_logged`] child.
    pub fn log_tail(log: &Path, lines: usize) -> String {
        let text = std::fs::read_to_string(log).unwrap_or_default();
        let all: Vec<&str> = text.lines().collect();
        all[all.len().saturating_sub(lines)..].join("\n")
    }

    /// The child's process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Sends `signal` (e.g. `libc::SIGTERM`).
    pub fn signal(&self, signal: libc::c_int) {
        // SAFETY: kill(2) on our own child's pid.
        unsafe { libc::kill(self.child.id() as libc::pid_t, signal) };
    }

    /// `Some(exit code)` once the child has exited (−signal if killed by one).
    pub fn try_exit(&mut self) -> Option<i32> {
        use std::os::unix::process::ExitStatusExt;
        self.child
            .try_wait()
            .ok()
            .flatten()
            .map(|s| s.code().unwrap_or_else(|| -s.signal().unwrap_or(0)))
    }

    /// Waits up to `timeout` for the child to exit; its exit code (see [`Self::try_exit`]).
    pub fn wait_exit(&mut self, timeout: Duration) -> Result<i32> {
        let end = Instant::now() + timeout;
        loop {
            if let Some(code) = self.try_exit() {
                return Ok(code);
            }
            if Instant::now() > end {
                bail!("{} did not exit within {timeout:?}", self.name);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.try_exit().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
        let id = self.child.id();
        CHILDREN
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .retain(|&p| p != id);
    }
}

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
        for &pid in CHILDREN.lock().unwrap_or_else(|e| e.into_inner()).iter() {
            // SAFETY: kill(2) on pids we spawned.
            unsafe { libc::kill(pid as libc::pid_t, libc::SIGKILL) };
        }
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

/// Subscribes to the force and truth streams of one drive in one domain and keeps what
/// arrives, keyed by sequence number.
pub struct Collector {
    node: Node<ipc::Service>,
    force: Subscriber<ipc::Service, ForceEstimate, ()>,
    truth: Subscriber<ipc::Service, GroundTruth, ()>,
    domain: String,
    drive: DriveId,
    /// Every non-STALE estimate received, in arrival order.
    pub estimates: Vec<ForceEstimate>,
    /// CLOCK_MONOTONIC time each of `estimates` was taken from the queue, ns.
    pub received_ns: Vec<u64>,
    /// `STALE` heartbeats received.
    pub heartbeats: Vec<ForceEstimate>,
    /// Truth per sequence number (of the current publisher run).
    pub truth_by_seq: BTreeMap<u64, GroundTruth>,
}

impl std::fmt::Debug for Collector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Collector")
            .field("domain", &self.domain)
            .field("estimates", &self.estimates.len())
            .field("heartbeats", &self.heartbeats.len())
            .finish_non_exhaustive()
    }
}

impl Collector {
    /// Opens the subscribers in `domain` for `drive`.
    pub fn open(domain: &str, drive: &DriveId, node_name: &str) -> Result<Self> {
        let node = node(domain, node_name)?;
        let force = pubsub::<ForceEstimate>(&node, drive, Stream::Force)?
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("force subscriber: {e:?}"))?;
        let truth = pubsub::<GroundTruth>(&node, drive, Stream::Truth)?
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("truth subscriber: {e:?}"))?;
        Ok(Self {
            node,
            force,
            truth,
            domain: domain.to_owned(),
            drive: drive.clone(),
            estimates: Vec::new(),
            received_ns: Vec::new(),
            heartbeats: Vec::new(),
            truth_by_seq: BTreeMap::new(),
        })
    }

    /// Publishers currently on the force stream (1 once a runtime is up).
    pub fn force_publishers(&self) -> Result<usize> {
        Ok(
            pubsub::<ForceEstimate>(&self.node, &self.drive, Stream::Force)?
                .dynamic_config()
                .number_of_publishers(),
        )
    }

    /// Subscribers currently on the samples stream (1 once a runtime is up).
    pub fn sample_subscribers(&self) -> Result<usize> {
        Ok(
            pubsub::<pushsense_shared::MotorSample>(&self.node, &self.drive, Stream::Samples)?
                .dynamic_config()
                .number_of_subscribers(),
        )
    }

    /// Drains both queues; the number of new estimates (heartbeats excluded).
    pub fn drain(&mut self) -> Result<usize> {
        let before = self.estimates.len();
        while let Some(t) = self
            .truth
            .receive()
            .map_err(|e| anyhow::anyhow!("receive truth: {e:?}"))?
        {
            self.truth_by_seq.insert(t.seq, *t);
        }
        while let Some(e) = self
            .force
            .receive()
            .map_err(|e| anyhow::anyhow!("receive force: {e:?}"))?
        {
            if e.flags & pushsense_shared::estimate_flags::STALE != 0 {
                self.heartbeats.push(*e);
            } else {
                self.estimates.push(*e);
                self.received_ns.push(monotonic_ns());
            }
        }
        Ok(self.estimates.len() - before)
    }

    /// Drains every millisecond until `done(self)` holds; fails after `timeout`.
    pub fn until(
        &mut self,
        what: &str,
        timeout: Duration,
        mut done: impl FnMut(&Self) -> bool,
    ) -> Result<()> {
        let end = Instant::now() + timeout;
        loop {
            self.drain()?;
            if done(self) {
                return Ok(());
            }
            if Instant::now() > end {
                bail!("timed out after {timeout:?} waiting for {what}: {self:?}");
            }
            if self.node.wait(Duration::from_millis(1)).is_err() {
                bail!("interrupted while waiting for {what}");
            }
        }
    }
}

/// Waits until a runtime in `collector`'s domain is up (it subscribes to the samples stream
/// after creating its force publisher).
pub fn wait_for_runtime(collector: &Collector, timeout: Duration) -> Result<()> {
    let end = Instant::now() + timeout;
    while collector.sample_subscribers()? == 0 || collector.force_publishers()? == 0 {
        if Instant::now() > end {
            bail!("no runtime came up within {timeout:?}");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    Ok(())
}

/// What a consumer of one drive's force and truth streams can say about a run.
#[derive(Debug, Clone)]
pub struct RunSummary {
    /// Samples published, from the first truth's sequence number to the last.
    pub sent: u64,
    /// Distinct samples answered with an estimate.
    pub answered: u64,
    /// Sample → estimate latency (sample timestamp to receipt here) of each answer, ns, sorted.
    pub latencies_ns: Vec<u64>,
    /// The shared accuracy metrics, when every sample from the first truth to the last has its
    /// truth and its estimate (a run with losses is not scored).
    pub metrics: Option<Metrics>,
}

impl RunSummary {
    /// The latency at quantile `p` (0..=1), µs; NaN without answers.
    pub fn latency_us(&self, p: f64) -> f64 {
        if self.latencies_ns.is_empty() {
            return f64::NAN;
        }
        let i = ((self.latencies_ns.len() - 1) as f64 * p).round() as usize;
        self.latencies_ns[i] as f64 / 1e3
    }
}

/// Summarises what `c` collected: counts, latencies and, for a complete run, the shared
/// metrics at `sample_rate_hz`.
pub fn summarise(c: &Collector, sample_rate_hz: f64) -> Result<RunSummary> {
    let (first, last) = match (
        c.truth_by_seq.keys().next(),
        c.truth_by_seq.keys().next_back(),
    ) {
        (Some(&f), Some(&l)) => (f, l),
        _ => (0, 0),
    };
    let sent = if c.truth_by_seq.is_empty() {
        0
    } else {
        last - first + 1
    };
    let mut answers: Vec<(u64, f32, u64)> = c
        .estimates
        .iter()
        .zip(&c.received_ns)
        .filter(|(e, _)| (first..=last).contains(&e.sample_seq))
        .map(|(e, &r)| {
            (
                e.sample_seq,
                e.force_n,
                r.saturating_sub(e.sample_timestamp_ns),
            )
        })
        .collect();
    answers.sort_by_key(|a| a.0);
    answers.dedup_by_key(|a| a.0);
    let answered = answers.len() as u64;
    let mut latencies_ns: Vec<u64> = answers.iter().map(|a| a.2).collect();
    latencies_ns.sort_unstable();
    let complete = sent > 0 && answered == sent && c.truth_by_seq.len() as u64 == sent;
    let metrics = if complete {
        let truths: Vec<&GroundTruth> = c.truth_by_seq.values().collect();
        let force: Vec<f32> = truths.iter().map(|t| t.external_force_n).collect();
        let label: Vec<f32> = truths.iter().map(|t| t.label_n).collect();
        let est: Vec<f32> = answers.iter().map(|a| a.1).collect();
        let mut acc = MetricsAccumulator::new(sample_rate_hz, 1.0)?;
        acc.add_run(&RunSeries {
            force: &force,
            label: &label,
            estimates: Estimates::PerSample(&est),
        })
        .context("scoring the run")?;
        Some(acc.finish())
    } else {
        None
    };
    Ok(RunSummary {
        sent,
        answered,
        latencies_ns,
        metrics,
    })
}
