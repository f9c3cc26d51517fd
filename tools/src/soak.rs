//! `pushsense soak`: the live robot chain — drive-sim (a robot scenario, following the
//! controller's `cmd_vel`) → pushsense-runtime (the robot LSTM) → pushsense-controller, and
//! with `--with-ros2` pushsense-ros2 (wrench at 100 Hz, the commands out) — at 1 kHz, with a
//! random one of them SIGKILLed at random times and restarted, and every counter reconciled
//! from what this process sees on the three streams (so a dying ROS node that disturbed the
//! iceoryx2 side would show here):
//!
//! * **samples**: each drive-sim run's sequence numbers arrive here without a gap (else this
//!   harness itself lost some and the check is void: `soak_lost`);
//! * **estimates**: every sample is answered, except those inside a *runtime kill window* (from
//!   the oldest sample the killed runtime had not answered — its queue dies with it — to the new
//!   runtime's first answer) or a *drive-sim kill window* (the last samples of a killed
//!   drive-sim the runtime never answered: a publisher SIGKILLed in the middle of a send
//!   reaches some subscribers and not others; the runtime's next answer, to the restarted
//!   drive-sim's first sample, is flagged `PUBLISHER_RESTART`) — an unanswered sample outside
//!   both is `lost_unexplained`;
//! * **identity**: every estimate is bit-identical (forces, torque, flags) to the one a fresh
//!   session on this machine computes from the same samples, starting where that runtime
//!   started (`identity_mismatches`); against an uninterrupted session over every sample, the
//!   time each restarted runtime takes to become bit-identical is reported (`converged_after_s`);
//! * **commands**: the controller's commands arrive with consecutive sequence numbers, except
//!   across a *controller kill window* (`command_gaps_unexplained`);
//! * **memory**: each process's RSS (VmRSS), sampled once a second from 2 s after its start,
//!   stays within 1 MiB of its first value (`rss_growth_kib`, over incarnations living ≥ 5 s);
//! * **shared memory**: after everything stops (SIGTERM), nothing of the domain is left in
//!   `/dev/shm` or `/tmp/iceoryx2` (`shm_leftovers`).
//!
//! Any failed check is listed in `violations`; the command exits non-zero then.

use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use pushsense_core::{DefaultRobot, EstimatorSession, Kernel, default_robot};
use pushsense_shared::clock::monotonic_ns;
use pushsense_shared::ipc::{self, StreamSubscriber};
use pushsense_shared::rng::SplitMix64;
use pushsense_shared::{
    DriveId, ForceEstimate, GroundTruth, MotorSample, Stream, VelocityCommand, estimate_flags,
};

use crate::proc::{Proc, binary};

/// What to run and how hard to hit it.
#[derive(Debug, Clone)]
pub struct SoakOptions {
    /// How long the chain runs (kills included).
    pub duration: Duration,
    /// Seed of the kill schedule.
    pub seed: u64,
    /// Time between kills, drawn uniformly from this range, s.
    pub kill_every_s: (f64, f64),
    /// Longest delay before a killed process is restarted (uniform from 0), s.
    pub restart_delay_s: f64,
    /// The robot scenario drive-sim plays (`--repeat`).
    pub scenario: PathBuf,
    /// The robot's mass for the runtime (the scenario's, fixed), kg.
    pub mass_kg: f32,
    /// Where the children's logs go.
    pub log_dir: PathBuf,
    /// Also run (and kill) pushsense-ros2; only where loopback is the only network interface.
    pub with_ros2: bool,
}

/// The processes of the chain.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Role {
    /// drive-sim, the robot.
    DriveSim,
    /// pushsense-runtime, the estimator.
    Runtime,
    /// pushsense-controller.
    Controller,
    /// pushsense-ros2 (with `--with-ros2`).
    Ros2,
}

impl Role {
    fn name(self) -> &'static str {
        match self {
            Role::DriveSim => "drive-sim",
            Role::Runtime => "pushsense-runtime",
            Role::Controller => "pushsense-controller",
            Role::Ros2 => "pushsense-ros2",
        }
    }
}

/// The soak's figures; `violations` empty when every check held.
#[derive(Debug, Default, serde::Serialize)]
pub struct SoakReport {
    /// Wall time of the run, s.
    pub duration_s: f64,
    /// SIGKILLs per process.
    pub kills: BTreeMap<Role, u32>,
    /// Samples seen on the samples stream.
    pub samples: u64,
    /// Samples this harness missed itself (gaps in a drive-sim run's sequence numbers).
    pub soak_lost: u64,
    /// Estimates (not heartbeats) received.
    pub estimates: u64,
    /// Unanswered samples inside a runtime or a drive-sim kill window.
    pub lost_in_kill_windows: u64,
    /// Unanswered samples outside one that the runtime never received: its next estimate is
    /// flagged `SEQUENCE_GAP` (its subscriber queue overflowed: it fell behind the stream).
    pub lost_runtime_fell_behind: u64,
    /// Unanswered samples outside a kill window the runtime did not report as a gap.
    pub lost_unexplained: u64,
    /// Estimates compared bit for bit with a fresh session started where their runtime
    /// started.
    pub estimates_checked: u64,
    /// Of them, different.
    pub identity_mismatches: u64,
    /// Per runtime restart: seconds until its estimates equal an uninterrupted session's bit
    /// for bit (`null`: not before it was killed or the run ended).
    pub converged_after_s: Vec<Option<f64>>,
    /// Commands received.
    pub commands: u64,
    /// Commands missing across a controller kill window.
    pub commands_lost_in_kill_windows: u64,
    /// Commands missing elsewhere.
    pub command_gaps_unexplained: u64,
    /// Largest RSS growth of an incarnation after warm-up, per process, KiB.
    pub rss_growth_kib: BTreeMap<Role, u64>,
    /// Files of the domain left after the run.
    pub shm_leftovers: Vec<String>,
    /// Failed checks.
    pub violations: Vec<String>,
}

/// A running incarnation of one role.
struct Child {
    proc: Proc,
    started_ns: u64,
    /// (first, largest) RSS after warm-up, KiB.
    rss: Option<(u64, u64)>,
    rss_span_ns: (u64, u64),
}

/// One of the processes, running or waiting to be restarted.
struct Slot {
    role: Role,
    child: Option<Child>,
    restart_at_ns: u64,
    /// Kill time of a window not yet closed by the restarted process's first output.
    window_since: Option<u64>,
    incarnations: u32,
}

/// How long after a start the RSS counts, and the span an incarnation needs for the figure.
const RSS_WARMUP_NS: u64 = 2_000_000_000;
const RSS_MIN_SPAN_NS: u64 = 5_000_000_000;

/// The runtime's stale bound (its default), for the replica sessions.
const STALE_AFTER_NS: u64 = 50_000_000;

/// A session like the runtime's: its robot default, with the soak's mass.
type Replica = EstimatorSession<DefaultRobot<'static>>;

/// The numbers of an estimate that must match bit for bit.
fn bits(e: &ForceEstimate) -> [u32; 6] {
    [
        e.force_n.to_bits(),
        e.force_x_n.to_bits(),
        e.force_y_n.to_bits(),
        e.torque_z_nm.to_bits(),
        e.direction_rad.to_bits(),
        e.flags,
    ]
}

/// VmRSS of `pid`, KiB.
fn rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// The estimate checks: a replica of the serving runtime, an uninterrupted reference, and
/// the samples not yet answered.
struct Checker {
    /// A replica that has seen nothing (cloned for each runtime incarnation).
    fresh: Replica,
    pending: VecDeque<MotorSample>,
    replica: Option<Replica>,
    reference: Replica,
    /// Reference estimates by sample timestamp, until the live one arrives.
    expected: BTreeMap<u64, ForceEstimate>,
    /// The current runtime incarnation: (started, last mismatch vs the reference).
    incarnation: Option<(u64, Option<u64>)>,
    /// Whether the current incarnation is a restart (the first one is not).
    restarted: bool,
    /// The latest sample's (seq, timestamp).
    last_drive: Option<(u64, u64)>,
    /// Estimates whose sample has not arrived here yet (the two streams are read one after
    /// the other).
    waiting: VecDeque<ForceEstimate>,
}

impl Checker {
    fn new(mass_kg: f32) -> Result<Self> {
        let estimator =
            default_robot(Kernel::detect(), mass_kg).context("the embedded robot models")?;
        let fresh = EstimatorSession::new(estimator, STALE_AFTER_NS, 0);
        Ok(Self {
            pending: VecDeque::new(),
            replica: None,
            reference: fresh.clone(),
            fresh,
            expected: BTreeMap::new(),
            incarnation: None,
            restarted: false,
            last_drive: None,
            waiting: VecDeque::new(),
        })
    }

    fn sample(&mut self, s: MotorSample, report: &mut SoakReport) {
        report.samples += 1;
        match self.last_drive {
            Some((seq, _)) if s.seq > seq + 1 => report.soak_lost += s.seq - seq - 1,
            // A restarted drive-sim starts over at 0.
            _ => {}
        }
        self.last_drive = Some((s.seq, s.timestamp_ns));
        if let Some(e) = self.reference.on_sample(&s, 0) {
            self.expected.insert(s.timestamp_ns, e);
        }
        self.pending.push_back(s);
    }

    /// Checks the waiting estimates whose samples have arrived; the first one closes the
    /// runtime's open kill `window`.
    fn estimates(&mut self, window: &mut Option<u64>, report: &mut SoakReport) {
        let newest = self.last_drive.map_or(0, |(_, t)| t);
        while let Some(e) = self.waiting.front().copied() {
            if e.sample_timestamp_ns > newest {
                return;
            }
            self.waiting.pop_front();
            self.estimate(&e, window.take(), report);
        }
    }

    /// An estimate from the runtime whose sample has arrived; `window` is the runtime's open
    /// kill window.
    fn estimate(&mut self, e: &ForceEstimate, window: Option<u64>, report: &mut SoakReport) {
        report.estimates += 1;
        let Some(at) = self
            .pending
            .iter()
            .position(|s| s.timestamp_ns == e.sample_timestamp_ns)
        else {
            // Not a sample seen here (or answered twice): the identity check says so.
            report.identity_mismatches += 1;
            return;
        };
        let runtime_saw_gap = e.flags & estimate_flags::SEQUENCE_GAP != 0;
        // Skipped on the way to a restarted drive-sim's first sample: the killed one's last.
        let drive_sim_killed = e.flags & estimate_flags::PUBLISHER_RESTART != 0;
        for s in self.pending.drain(..at) {
            let in_window = drive_sim_killed || window.is_some_and(|k| s.timestamp_ns >= k);
            if in_window {
                report.lost_in_kill_windows += 1;
            } else if runtime_saw_gap {
                report.lost_runtime_fell_behind += 1;
            } else {
                report.lost_unexplained += 1;
            }
        }
        let Some(s) = self.pending.pop_front() else {
            return;
        };
        let now = monotonic_ns();
        if self.replica.is_none() {
            self.replica = Some(self.fresh.clone());
            self.incarnation = Some((now, None));
        }
        let Some(replica) = self.replica.as_mut() else {
            return;
        };
        report.estimates_checked += 1;
        if replica
            .on_sample(&s, 0)
            .is_none_or(|mine| bits(&mine) != bits(e))
        {
            report.identity_mismatches += 1;
        }
        let reference = self.expected.remove(&s.timestamp_ns);
        self.expected.retain(|&t, _| t > s.timestamp_ns);
        if reference.is_none_or(|r| bits(&r) != bits(e))
            && let Some((_, last)) = self.incarnation.as_mut()
        {
            *last = Some(now);
        }
    }

    /// The runtime was killed (and reaped, its estimates drained): the next estimate starts
    /// a new replica. Closes the current incarnation's convergence figure.
    fn runtime_killed(&mut self, report: &mut SoakReport) {
        self.close_incarnation(report);
        self.replica = None;
        self.restarted = true;
    }

    fn close_incarnation(&mut self, report: &mut SoakReport) {
        if let Some((start, last_mismatch)) = self.incarnation.take()
            && std::mem::replace(&mut self.restarted, false)
        {
            let converged = match last_mismatch {
                None => Some(0.0),
                // Still different at its last estimates: not converged.
                Some(t) if monotonic_ns().saturating_sub(t) < 500_000_000 => None,
                Some(t) => Some((t - start) as f64 / 1e9),
            };
            report.converged_after_s.push(converged);
        }
    }

    /// Samples never answered at the end (after drive-sim stopped): allowed inside the
    /// runtime's kill `window` if one is still open (killed, not answering again yet), and in
    /// the last 20 ms of samples.
    fn finish(&mut self, mut window: Option<u64>, report: &mut SoakReport) {
        self.estimates(&mut window, report);
        self.close_incarnation(report);
        let last = self.pending.back().map_or(0, |s| s.timestamp_ns);
        for s in self.pending.drain(..) {
            let in_window = window.is_some_and(|k| s.timestamp_ns >= k);
            if in_window || s.timestamp_ns + 20_000_000 >= last {
                report.lost_in_kill_windows += 1;
            } else {
                report.lost_unexplained += 1;
            }
        }
    }
}

/// The chain's processes and how to start them.
struct Chain<'a> {
    options: &'a SoakOptions,
    domain: String,
    mass: String,
    scenario: String,
}

impl Chain<'_> {
    fn start(&self, slot: &mut Slot) -> Result<()> {
        let d = self.domain.as_str();
        let args: Vec<&str> = match slot.role {
            Role::DriveSim => vec![
                "run",
                "--scenario",
                &self.scenario,
                "--repeat",
                "--cmd-vel",
                "--domain",
                d,
                "--drive",
                "robot0",
                "--wait-subscribers",
                "1",
            ],
            Role::Runtime => vec![
                "run",
                "--domain",
                d,
                "--drive",
                "robot0",
                "--robot-mass-kg",
                &self.mass,
                "--stats-s",
                "0",
            ],
            Role::Controller => vec!["run", "--domain", d, "--drive", "robot0"],
            Role::Ros2 => vec![
                "run",
                "--domain",
                d,
                "--drive",
                "robot0",
                "--rate",
                "100",
                "--cmd-vel-out",
            ],
        };
        let package = match slot.role {
            Role::Runtime => "pushsense-runtime",
            other => other.name(),
        };
        let bin = binary(package, slot.role.name())?;
        slot.incarnations += 1;
        let log =
            self.options
                .log_dir
                .join(format!("{}-{}.log", slot.role.name(), slot.incarnations));
        let proc = Proc::spawn_logged(slot.role.name(), &bin, &args, &log)?;
        slot.child = Some(Child {
            proc,
            started_ns: monotonic_ns(),
            rss: None,
            rss_span_ns: (0, 0),
        });
        Ok(())
    }
}

/// Folds a finished incarnation's RSS figure into the report.
fn account_rss(role: Role, child: &Child, report: &mut SoakReport) {
    if let Some((first, max)) = child.rss
        && child.rss_span_ns.1 - child.rss_span_ns.0 >= RSS_MIN_SPAN_NS
    {
        let growth = report.rss_growth_kib.entry(role).or_default();
        *growth = (*growth).max(max - first);
    }
}

/// What the receiver thread saw, in the order it read it.
enum Event {
    Sample(MotorSample),
    Estimate(ForceEstimate),
    Command(VelocityCommand),
    /// The runtime's force and the controller's commands have publishers.
    Ready,
    /// A pass over every queue ended at this time: everything sent before it has been read.
    Pass(u64),
    /// SIGINT/SIGTERM reached the soak.
    Interrupted,
}

/// The soak's subscriptions, read by their own thread so a slow check never lets a queue
/// overflow: every 200 µs each queue is drained into `tx` (estimates before samples, so an
/// answered sample is always read by the time its estimate is handled), until `stop`.
fn receive(
    domain: &str,
    robot: &DriveId,
    stop: &AtomicBool,
    tx: &mpsc::Sender<Event>,
) -> Result<()> {
    let node = ipc::node(domain, "pushsense-soak")?;
    let samples = StreamSubscriber::<MotorSample>::create(&node, robot, Stream::Samples)?;
    let force = StreamSubscriber::<ForceEstimate>::create(&node, robot, Stream::Force)?;
    let cmd_vel = StreamSubscriber::<VelocityCommand>::create(&node, robot, Stream::CmdVel)?;
    // drive-sim waits for a subscriber on its truth stream too; its contents are not used.
    let truth = StreamSubscriber::<GroundTruth>::create(&node, robot, Stream::Truth)?;
    let mut ready = false;
    let send = |e| {
        tx.send(e)
            .map_err(|_| anyhow::anyhow!("the soak's checker is gone"))
    };
    while !stop.load(Ordering::Relaxed) {
        if !ipc::running(&node) {
            send(Event::Interrupted)?;
            break;
        }
        while truth.receive()?.is_some() {}
        while let Some(e) = force.receive()? {
            if e.flags & estimate_flags::STALE == 0 {
                send(Event::Estimate(e))?;
            }
        }
        while let Some(s) = samples.receive()? {
            send(Event::Sample(s))?;
        }
        while let Some(c) = cmd_vel.receive()? {
            send(Event::Command(c))?;
        }
        if !ready && force.publisher_count() > 0 && cmd_vel.publisher_count() > 0 {
            ready = true;
            send(Event::Ready)?;
        }
        send(Event::Pass(monotonic_ns()))?;
        std::thread::sleep(Duration::from_micros(200));
    }
    Ok(())
}

/// The checking side: the events, the slots (drive-sim, runtime, controller, then
/// pushsense-ros2 if it runs) and the report.
struct Soak<'a> {
    chain: Chain<'a>,
    rx: mpsc::Receiver<Event>,
    checker: Checker,
    slots: Vec<Slot>,
    report: SoakReport,
    last_command: Option<u64>,
    ready: bool,
    /// Time of the latest completed receiver pass.
    pass_ns: u64,
}

impl Soak<'_> {
    fn handle(&mut self, event: Event) -> Result<()> {
        match event {
            Event::Sample(s) => self.checker.sample(s, &mut self.report),
            Event::Estimate(e) => self.checker.waiting.push_back(e),
            Event::Command(c) => {
                self.report.commands += 1;
                let window = self.slots[2].window_since.take();
                if let Some(last) = self.last_command
                    && c.seq > last + 1
                {
                    let missing = c.seq - last - 1;
                    if window.is_some() {
                        self.report.commands_lost_in_kill_windows += missing;
                    } else {
                        self.report.command_gaps_unexplained += missing;
                    }
                }
                self.last_command = Some(c.seq);
            }
            Event::Ready => self.ready = true,
            Event::Pass(t) => {
                self.pass_ns = t;
                self.checker
                    .estimates(&mut self.slots[1].window_since, &mut self.report);
            }
            Event::Interrupted => bail!("interrupted"),
        }
        Ok(())
    }

    /// Handles the events received so far, for at most 5 ms (a checker slower than the
    /// stream falls behind, never the kill schedule).
    fn pump(&mut self) -> Result<()> {
        let until = monotonic_ns() + 5_000_000;
        while monotonic_ns() < until
            && let Ok(e) = self.rx.try_recv()
        {
            self.handle(e)?;
        }
        Ok(())
    }

    /// Handles events until the receiver has completed a pass that began after `t` (so
    /// everything sent before `t` is handled), or `what` fails after 30 s.
    fn pump_past(&mut self, t: u64, what: &str) -> Result<()> {
        while self.pass_ns <= t {
            match self.rx.recv_timeout(Duration::from_secs(30)) {
                Ok(e) => self.handle(e)?,
                Err(_) => bail!("the soak's receiver stopped ({what})"),
            }
        }
        Ok(())
    }

    /// Starts, checks and restarts the children; SIGKILLs one when due.
    fn tend(&mut self, now: u64) -> Result<()> {
        for slot in self.slots.iter_mut() {
            if let Some(child) = slot.child.as_mut()
                && let Some(code) = child.proc.try_exit()
            {
                bail!(
                    "{} exited by itself ({code}); its log: {}",
                    slot.role.name(),
                    self.chain.options.log_dir.display()
                );
            }
            if slot.child.is_none() && now >= slot.restart_at_ns {
                self.chain.start(slot)?;
            }
        }
        Ok(())
    }

    /// SIGKILLs the child in slot `victim` (if running), to be restarted after `delay_s`.
    fn kill(&mut self, victim: usize, delay_s: f64) -> Result<()> {
        let Some(mut child) = self.slots[victim].child.take() else {
            return Ok(());
        };
        let role = self.slots[victim].role;
        let killed_ns = monotonic_ns();
        child.proc.signal(libc::SIGKILL);
        child.proc.wait_exit(Duration::from_secs(5))?;
        account_rss(role, &child, &mut self.report);
        *self.report.kills.entry(role).or_default() += 1;
        // Everything the dead process sent is read after this pass: checked as its.
        self.pump_past(monotonic_ns(), "after a kill")?;
        // A killed runtime's window opens at the oldest sample it had not answered: those in
        // its queue die with it.
        let window_start = match role {
            Role::Runtime => self
                .checker
                .pending
                .front()
                .map_or(killed_ns, |s| s.timestamp_ns.min(killed_ns)),
            _ => killed_ns,
        };
        let slot = &mut self.slots[victim];
        slot.restart_at_ns = monotonic_ns() + (delay_s * 1e9) as u64;
        slot.window_since = Some(window_start);
        if role == Role::Runtime {
            self.checker.runtime_killed(&mut self.report);
        }
        Ok(())
    }

    /// Samples every child's RSS (from 2 s after its start).
    fn sample_rss(&mut self, now: u64) {
        for slot in self.slots.iter_mut() {
            if let Some(child) = slot.child.as_mut()
                && now >= child.started_ns + RSS_WARMUP_NS
                && let Some(kib) = rss_kib(child.proc.pid())
            {
                let (_, max) = child.rss.get_or_insert((kib, kib));
                *max = (*max).max(kib);
                if child.rss_span_ns.0 == 0 {
                    child.rss_span_ns.0 = now;
                }
                child.rss_span_ns.1 = now;
            }
        }
    }

    /// SIGTERMs the children, drive-sim first (its last samples answered), then the others.
    fn stop(&mut self) -> Result<()> {
        for k in 0..self.slots.len() {
            if let Some(mut child) = self.slots[k].child.take() {
                child.proc.signal(libc::SIGTERM);
                let code = child.proc.wait_exit(Duration::from_secs(10))?;
                let role = self.slots[k].role;
                if code != 0 {
                    self.report
                        .violations
                        .push(format!("{} exited {code} on SIGTERM", role.name()));
                }
                account_rss(role, &child, &mut self.report);
            }
            std::thread::sleep(Duration::from_millis(50));
            self.pump_past(monotonic_ns(), "at the end")?;
        }
        let window = self.slots[1].window_since;
        self.checker.finish(window, &mut self.report);
        Ok(())
    }
}

/// Runs the soak (see the module docs).
pub fn run(options: &SoakOptions) -> Result<SoakReport> {
    let (lo, hi) = options.kill_every_s;
    if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && hi >= lo) {
        bail!("the kill interval must be 0 < min ≤ max, not {lo}..{hi} s");
    }
    if !(options.mass_kg.is_finite() && options.mass_kg > 0.0) {
        bail!("the robot mass must be a positive number of kg");
    }
    if options.with_ros2 {
        only_loopback()?;
    }
    std::fs::create_dir_all(&options.log_dir)
        .with_context(|| format!("creating {}", options.log_dir.display()))?;
    let domain = format!("soak-{}", std::process::id());
    let mut rng = SplitMix64::new(options.seed);
    // Uniform in [lo, hi).
    let mut uniform = |lo: f64, hi: f64| lo + (hi - lo) * 0.5 * (1.0 + rng.uniform_f64(1.0));
    let robot = DriveId::new("robot0")?;
    let start_ns = monotonic_ns();
    let stop = AtomicBool::new(false);
    let (tx, rx) = mpsc::channel();
    let mut report = std::thread::scope(|scope| -> Result<SoakReport> {
        let receiver = scope.spawn(|| {
            let result = receive(&domain, &robot, &stop, &tx);
            drop(tx);
            result
        });
        let mut soak = Soak {
            chain: Chain {
                options,
                domain: domain.clone(),
                mass: options.mass_kg.to_string(),
                scenario: options.scenario.display().to_string(),
            },
            rx,
            checker: Checker::new(options.mass_kg)?,
            slots: [Role::DriveSim, Role::Runtime, Role::Controller, Role::Ros2]
                .into_iter()
                .filter(|&role| role != Role::Ros2 || options.with_ros2)
                .map(|role| Slot {
                    role,
                    child: None,
                    restart_at_ns: 0,
                    window_since: None,
                    incarnations: 0,
                })
                .collect(),
            report: SoakReport::default(),
            last_command: None,
            ready: false,
            pass_ns: 0,
        };
        let outcome = (|| -> Result<()> {
            // Runtime and controller (and the ROS node) first, so the first sample is answered.
            for k in 1..soak.slots.len() {
                soak.chain.start(&mut soak.slots[k])?;
            }
            let up_by = monotonic_ns() + 30_000_000_000;
            while !soak.ready {
                if monotonic_ns() > up_by {
                    bail!("the runtime and the controller did not come up within 30 s");
                }
                soak.pump_past(monotonic_ns(), "waiting for the runtime")?;
            }
            soak.chain.start(&mut soak.slots[0])?;
            let end_ns = start_ns + options.duration.as_nanos() as u64;
            let mut next_kill = monotonic_ns() + (uniform(lo, hi) * 1e9) as u64;
            let mut next_rss = 0;
            while monotonic_ns() < end_ns {
                soak.pump()?;
                let now = monotonic_ns();
                soak.tend(now)?;
                if now >= next_kill {
                    let n = soak.slots.len();
                    let victim = (uniform(0.0, n as f64) as usize).min(n - 1);
                    let delay = uniform(0.0, options.restart_delay_s);
                    soak.kill(victim, delay)?;
                    next_kill = monotonic_ns() + (uniform(lo, hi) * 1e9) as u64;
                }
                if now >= next_rss {
                    next_rss = now + 1_000_000_000;
                    soak.sample_rss(now);
                }
                std::thread::sleep(Duration::from_micros(500));
            }
            soak.stop()
        })();
        stop.store(true, Ordering::Relaxed);
        // The receiver's node goes with its thread, before the shared memory is checked.
        let received = receiver
            .join()
            .map_err(|_| anyhow::anyhow!("the soak's receiver panicked"))?;
        outcome?;
        received?;
        Ok(soak.report)
    })?;
    report.duration_s = (monotonic_ns() - start_ns) as f64 / 1e9;
    report.shm_leftovers = ipc::domain_files(&domain);
    check(&mut report);
    Ok(report)
}

/// pushsense-ros2's DDS participant announces itself on every network interface: the soak
/// starts it only inside a network namespace where loopback is the only one (`unshare --net`),
/// read from `/proc/self/net/dev` (per namespace, unlike `/sys/class/net`).
fn only_loopback() -> Result<()> {
    let dev =
        std::fs::read_to_string("/proc/self/net/dev").context("reading /proc/self/net/dev")?;
    let others = interfaces_but_loopback(&dev);
    if !others.is_empty() {
        bail!(
            "--with-ros2 runs a DDS participant, which talks on every network interface; this \
             namespace has {}: run the soak inside `unshare --net` (loopback only)",
            others.join(", ")
        );
    }
    Ok(())
}

/// The interfaces of a `/proc/net/dev` listing other than `lo`.
fn interfaces_but_loopback(dev: &str) -> Vec<&str> {
    dev.lines()
        .skip(2)
        .filter_map(|l| l.split_once(':'))
        .map(|(name, _)| name.trim())
        .filter(|name| *name != "lo")
        .collect()
}

/// Fills `violations` from the figures.
fn check(report: &mut SoakReport) {
    let mut v = Vec::new();
    let must_be_zero = [
        (
            report.soak_lost,
            "samples missed by the soak itself: its checks are void",
        ),
        (
            report.lost_runtime_fell_behind,
            "samples the runtime never received outside a kill window (it fell behind)",
        ),
        (
            report.lost_unexplained,
            "samples unanswered outside a runtime kill window, not reported as a gap",
        ),
        (
            report.identity_mismatches,
            "estimates differ from a fresh session's",
        ),
        (
            report.command_gaps_unexplained,
            "commands missing outside a controller kill window",
        ),
    ];
    for (count, what) in must_be_zero {
        if count > 0 {
            v.push(format!("{count} {what}"));
        }
    }
    for (role, kib) in &report.rss_growth_kib {
        if *kib > 1024 {
            v.push(format!("{} grew by {kib} KiB after warm-up", role.name()));
        }
    }
    if !report.shm_leftovers.is_empty() {
        v.push(format!(
            "{} files of the domain left behind",
            report.shm_leftovers.len()
        ));
    }
    if report.estimates == 0 || report.commands == 0 {
        v.push("no estimates or no commands at all".into());
    }
    report.violations.extend(v);
}

/// The default soak scenario (`tools/scenarios/soak.toml`).
pub fn default_scenario() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/soak.toml")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unanswered_samples_are_told_apart_by_what_explains_them() {
        let mut checker = Checker::new(80.0).unwrap();
        let mut report = SoakReport::default();
        let sample = |seq: u64| MotorSample {
            seq,
            timestamp_ns: 1_000_000 * (seq + 1),
            ..MotorSample::default()
        };
        for seq in 0..8 {
            checker.sample(sample(seq), &mut report);
        }
        let answer = |seq: u64, flags: u32| ForceEstimate {
            sample_seq: seq,
            sample_timestamp_ns: sample(seq).timestamp_ns,
            flags,
            ..ForceEstimate::default()
        };
        // Samples 0 and 1 unanswered, then 2 answered flagged as a gap: the runtime never
        // got them. Sample 3 unanswered, then 4 answered without a flag: unexplained.
        checker.estimate(&answer(2, estimate_flags::SEQUENCE_GAP), None, &mut report);
        checker.estimate(&answer(4, 0), None, &mut report);
        assert_eq!(report.lost_runtime_fell_behind, 2);
        assert_eq!(report.lost_unexplained, 1);
        // Samples 5 and 6 unanswered inside an open kill window: neither.
        checker.estimate(
            &answer(7, estimate_flags::SEQUENCE_GAP),
            Some(0),
            &mut report,
        );
        assert_eq!(report.lost_in_kill_windows, 2);
        assert_eq!(
            (report.lost_runtime_fell_behind, report.lost_unexplained),
            (2, 1)
        );
        // drive-sim killed and restarted (seq back to 0): its last sample, 8, unanswered, the
        // answer to the new drive-sim's first flagged PUBLISHER_RESTART — its kill window.
        checker.sample(sample(8), &mut report);
        let first = MotorSample {
            seq: 0,
            timestamp_ns: sample(9).timestamp_ns,
            ..MotorSample::default()
        };
        checker.sample(first, &mut report);
        let restart = ForceEstimate {
            sample_seq: 0,
            sample_timestamp_ns: first.timestamp_ns,
            flags: estimate_flags::PUBLISHER_RESTART,
            ..ForceEstimate::default()
        };
        checker.estimate(&restart, None, &mut report);
        assert_eq!(report.lost_in_kill_windows, 3);
        assert_eq!(report.lost_unexplained, 1);
    }

    #[test]
    fn only_loopback_counts_as_no_network() {
        let header = "Inter-|   Receive\n face |bytes    packets\n";
        let lo = "    lo: 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0\n";
        assert!(interfaces_but_loopback(&format!("{header}{lo}")).is_empty());
        let eth = "  eth0: 9 1 0 0 0 0 0 0 9 1 0 0 0 0 0 0\n";
        assert_eq!(
            interfaces_but_loopback(&format!("{header}{lo}{eth}")),
            ["eth0"]
        );
    }
}
