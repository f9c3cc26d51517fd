//! `pushsense-latency`: plays a drive against a running `pushsense-runtime` and measures the
//! sample-publish → estimate-receive latency (HDR histogram), lost and late estimates, and the
//! runtime's CPU use.
//!
//! Each sample is stamped with CLOCK_MONOTONIC right before it is published (and notified, so
//! a blocking runtime wakes at once); the harness then waits for the estimate carrying that
//! sequence number — in a listener (`--wait blocking`) or spinning on `receive()`
//! (`--wait busy-poll`) — and records `receive time − sample timestamp`. An estimate that
//! arrives after the next sample's deadline is *late*; a sample never answered is *lost*.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::Parser;
use hdrhistogram::Histogram;

use pushsense_shared::cli::Endpoint;
use pushsense_shared::clock::monotonic_ns;
use pushsense_shared::dataset::Dataset;
use pushsense_shared::ipc::{self, SamplePublisher, StreamListener, StreamSubscriber};
use pushsense_shared::pace::Pacer;
use pushsense_shared::{ForceEstimate, MotorChannel, Stream, estimate_flags, motor_flags};

/// `--wait`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum WaitArg {
    /// Sleep in a listener until the estimate is notified.
    Blocking,
    /// Spin on the queue.
    BusyPoll,
}

/// Plays samples at a fixed rate against a running pushsense-runtime and reports the
/// publish → estimate latency distribution, losses and the runtime's CPU use.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    #[command(flatten)]
    endpoint: Endpoint,
    /// Samples per second.
    #[arg(long, default_value_t = 1000.0)]
    rate: f64,
    /// How long to play, e.g. 60s, 500ms, 2m.
    #[arg(long, default_value = "60s", value_parser = pushsense_tools::parse_duration)]
    duration: Duration,
    /// How this harness waits for estimates (run the runtime with the same --wait).
    #[arg(long, value_enum, default_value = "blocking")]
    wait: WaitArg,
    /// Play the inputs of this drive-sim dataset (runs back to back) instead of a simulated
    /// case-5 run computed before the measurement.
    #[arg(long, value_name = "DIR")]
    data: Option<PathBuf>,
    /// PID of the runtime (default: the one process whose command line runs
    /// pushsense-runtime with this --domain).
    #[arg(long)]
    runtime_pid: Option<u32>,
    /// Pin this harness to CPU N (sched_setaffinity).
    #[arg(long, value_name = "N")]
    pin: Option<usize>,
    /// Run this harness with SCHED_FIFO at this priority (needs CAP_SYS_NICE).
    #[arg(long, value_name = "PRIO")]
    fifo: Option<i32>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// The samples to play (drive channel only).
fn inputs(args: &Args) -> Result<Vec<MotorChannel>> {
    if let Some(dir) = &args.data {
        let d = Dataset::open(dir)?;
        let rows = (0..d.runs()).flat_map(|r| (0..d.samples_per_run()).map(move |k| (r, k)));
        let out: Vec<MotorChannel> = rows.map(|(r, k)| d.replayed_channel(r, k)).collect();
        if out.is_empty() {
            bail!("{}: the dataset has no samples", dir.display());
        }
        return Ok(out);
    }
    let scenario = drive_sim::Scenario::case(5)?;
    let mut sim = scenario.simulation(0)?;
    let flags = sim.channel_flags() | motor_flags::REPLAYED;
    Ok(std::iter::from_fn(|| sim.next_sample())
        .map(|x| x.channel(flags))
        .collect())
}

/// What came back for the samples sent, counted by sequence number.
#[derive(Debug)]
struct Tally {
    /// Samples published.
    sent: u64,
    /// Whether each sequence number sent has been answered.
    answered: Vec<bool>,
    /// Distinct samples answered.
    received: u64,
    /// Answers that arrived after the next sample's deadline.
    late: u64,
    /// The latest answer: the first sequence number after it, and when it arrived.
    after_last: (u64, u64),
}

impl Tally {
    fn new(capacity: u64) -> Self {
        Self {
            sent: 0,
            answered: vec![false; capacity as usize],
            received: 0,
            late: 0,
            after_last: (0, monotonic_ns()),
        }
    }

    /// Sample `seq` was published.
    fn sent(&mut self, seq: u64) {
        self.sent = self.sent.max(seq + 1);
    }

    /// The answer to `seq` arrived at `now`; `late` if after the next deadline. `false` for
    /// a duplicate or a sequence number never sent.
    fn answer(&mut self, seq: u64, now: u64, late: bool) -> bool {
        match self.answered.get_mut(seq as usize) {
            Some(a) if !*a && seq < self.sent => {
                *a = true;
                self.received += 1;
                self.late += u64::from(late);
                if seq >= self.after_last.0 {
                    self.after_last = (seq + 1, now);
                }
                true
            }
            _ => false,
        }
    }

    /// Samples of `seqs` (clipped to those sent) that were never answered.
    fn unanswered(&self, seqs: core::ops::Range<u64>) -> u64 {
        let end = seqs.end.min(self.sent);
        let range = (seqs.start.min(end) as usize)..(end as usize);
        self.answered[range].iter().filter(|a| !**a).count() as u64
    }

    /// Samples sent and never answered, whatever ended the run.
    fn lost(&self) -> u64 {
        self.sent - self.received
    }
}

/// The runtime's pid: `--runtime-pid`, or the one process running pushsense-runtime with
/// `--domain <domain>` (read from /proc/*/cmdline).
fn find_runtime(domain: &str) -> Result<u32> {
    let mut found = Vec::new();
    for e in std::fs::read_dir("/proc")?.flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
            continue;
        };
        let Ok(cmd) = std::fs::read(e.path().join("cmdline")) else {
            continue;
        };
        let argv: Vec<&[u8]> = cmd.split(|&b| b == 0).collect();
        let is_runtime = argv
            .first()
            .is_some_and(|a| a.ends_with(b"pushsense-runtime"));
        let in_domain = argv
            .windows(2)
            .any(|w| w[0] == b"--domain" && w[1] == domain.as_bytes());
        if is_runtime && in_domain {
            found.push(pid);
        }
    }
    match found.as_slice() {
        [pid] => Ok(*pid),
        [] => bail!("no pushsense-runtime process with --domain {domain} (give --runtime-pid)"),
        many => bail!("several runtimes with --domain {domain}: {many:?} (give --runtime-pid)"),
    }
}

/// utime + stime of `pid` in clock ticks; `None` once the process is gone (or a zombie).
fn cpu_ticks(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the parenthesised command name: state is field 3, utime and stime 14, 15.
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    if matches!(f.first(), Some(&("Z" | "X")) | None) {
        return None;
    }
    Some(f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?)
}

/// A death and restart of the runtime seen during the run.
#[derive(Debug, serde::Serialize)]
struct Restart {
    /// The runtime that died.
    old_pid: u32,
    /// The one that answered next (`None`: none did before the run ended).
    new_pid: Option<u32>,
    /// Seconds into the run when the death was noticed.
    at_s: f64,
    /// From the last answer of the old runtime to the first of the new one, ms.
    gap_ms: f64,
    /// Samples sent in that gap (from the first after the old runtime's last answer to the
    /// first the new one answered) and never answered by the end of the run.
    lost: u64,
    /// That gap's sequence numbers, `first..end`.
    #[serde(skip)]
    seqs: core::ops::Range<u64>,
}

/// The runtime under measurement, followed across deaths and restarts (unless it was given
/// by `--runtime-pid`): its CPU time summed over every process that served the run.
#[derive(Debug)]
struct Target {
    /// The domain (to find a restarted runtime); `None` with `--runtime-pid`.
    follow: Option<String>,
    /// The runtime serving now; `None` while it is gone.
    pid: Option<u32>,
    /// CPU ticks of the current runtime when the run (or its service) began, and last read.
    ticks_start: u64,
    ticks_last: u64,
    /// CPU ticks of the runtimes that died.
    ticks_done: u64,
    /// A death not yet followed by an answer: (first unanswered seq, time of the last answer,
    /// old pid, time noticed).
    gone: Option<(u64, u64, u32, u64)>,
    restarts: Vec<Restart>,
}

impl Target {
    fn new(pid: u32, follow: Option<String>) -> Result<Self> {
        let ticks = cpu_ticks(pid).with_context(|| format!("runtime pid {pid} is not running"))?;
        Ok(Self {
            follow,
            pid: Some(pid),
            ticks_start: ticks,
            ticks_last: ticks,
            ticks_done: 0,
            gone: None,
            restarts: Vec::new(),
        })
    }

    /// Reads the current runtime's CPU time; notices its death (the gap begins after the last
    /// answer: `first_unanswered`, and the time that answer arrived).
    fn check(&mut self, (first_unanswered, last_answer_ns): (u64, u64), now: u64) {
        let Some(pid) = self.pid else { return };
        match cpu_ticks(pid) {
            Some(t) => self.ticks_last = t,
            None => {
                self.ticks_done += self.ticks_last - self.ticks_start;
                self.pid = None;
                self.gone = Some((first_unanswered, last_answer_ns, pid, now));
            }
        }
    }

    /// Whether the runtime is gone and no new one has answered yet.
    fn is_gone(&self) -> bool {
        self.gone.is_some()
    }

    /// Looks for the restarted runtime (only when following the domain).
    fn find_new(&mut self) {
        if self.pid.is_some() {
            return;
        }
        let Some(domain) = &self.follow else { return };
        if let Ok(pid) = find_runtime(domain)
            && let Some(t) = cpu_ticks(pid)
        {
            self.pid = Some(pid);
            self.ticks_start = t;
            self.ticks_last = t;
        }
    }

    /// The answer to `seq` arrived at `now`: closes an open gap.
    fn answered(&mut self, seq: u64, now: u64, t0: u64) {
        let Some((first, last_ns, old_pid, noticed)) = self.gone.take() else {
            return;
        };
        self.find_new();
        self.restarts.push(Restart {
            old_pid,
            new_pid: self.pid,
            at_s: (noticed - t0) as f64 / 1e9,
            gap_ms: (now - last_ns) as f64 / 1e6,
            lost: 0,
            seqs: first..seq,
        });
    }

    /// Ends the run (`sent` samples): a gap still open becomes a restart without a new
    /// runtime; each gap's losses are counted by `unanswered(first..end)`.
    fn finish(
        &mut self,
        t0: u64,
        end_ns: u64,
        sent: u64,
        unanswered: impl Fn(core::ops::Range<u64>) -> u64,
    ) {
        if let Some(t) = self.pid.and_then(cpu_ticks) {
            self.ticks_last = t;
        }
        if let Some((first, last_ns, old_pid, noticed)) = self.gone.take() {
            self.restarts.push(Restart {
                old_pid,
                new_pid: None,
                at_s: (noticed - t0) as f64 / 1e9,
                gap_ms: (end_ns - last_ns) as f64 / 1e6,
                lost: 0,
                seqs: first..sent,
            });
        }
        for r in &mut self.restarts {
            r.lost = unanswered(r.seqs.clone());
        }
    }

    /// CPU ticks of every runtime that served the run.
    fn ticks(&self) -> u64 {
        let current = if self.pid.is_some() {
            self.ticks_last - self.ticks_start
        } else {
            0
        };
        self.ticks_done + current
    }
}

fn realtime_setup(args: &Args) -> Vec<String> {
    use pushsense_shared::realtime;
    let mut notes = Vec::new();
    if let Some(cpu) = args.pin {
        notes.push(match realtime::pin(cpu) {
            Ok(()) => format!("pinned to CPU {cpu}"),
            Err(e) => format!("pinning to CPU {cpu} not permitted: {e}"),
        });
    }
    if let Some(prio) = args.fifo {
        notes.push(match realtime::fifo(prio) {
            Ok(()) => format!("SCHED_FIFO priority {prio}"),
            Err(e) => format!("SCHED_FIFO not permitted: {e}"),
        });
    }
    notes
}

fn main() -> Result<()> {
    pushsense_shared::logging::init("warn");
    let args = Args::parse();
    if !(args.rate.is_finite() && args.rate > 0.0 && args.rate <= 100_000.0) {
        bail!("--rate must be in (0, 100000] Hz");
    }
    let pid = match args.runtime_pid {
        Some(p) => p,
        None => find_runtime(&args.endpoint.domain)?,
    };
    let inputs = inputs(&args)?;
    let notes = realtime_setup(&args);

    let node = ipc::node(&args.endpoint.domain, "pushsense-latency")?;
    let mut publisher = SamplePublisher::create(&node, &args.endpoint.drive, false)?;
    let force =
        StreamSubscriber::<ForceEstimate>::create(&node, &args.endpoint.drive, Stream::Force)?;
    let listener = StreamListener::create(&node, &args.endpoint.drive, Stream::Force)?;
    let wait_until = monotonic_ns() + 10_000_000_000;
    while publisher.subscriber_count() == 0 {
        if monotonic_ns() > wait_until {
            bail!(
                "no runtime subscribed to the samples of domain {}",
                args.endpoint.domain
            );
        }
        std::thread::sleep(Duration::from_millis(1));
    }

    let period_ns = (1e9 / args.rate).round() as u64;
    let total = (args.duration.as_secs_f64() * args.rate).round() as u64;
    let mut hist = Histogram::<u64>::new_with_bounds(1, 10_000_000_000, 3)?;
    // The two legs, split at the runtime's receive time (the estimate's timestamp): the
    // sample's way in (notify, wake-up, receive) and the estimate's way back (estimate, send,
    // notify, this harness's wake-up and receive), in ns.
    let mut leg_in = Histogram::<u64>::new_with_bounds(1, 10_000_000_000_000, 3)?;
    let mut leg_back = leg_in.clone();
    let mut tally = Tally::new(total);
    let follow = args
        .runtime_pid
        .is_none()
        .then(|| args.endpoint.domain.clone());
    let mut target = Target::new(pid, follow)?;
    // What the two sides run with (scheduling policy, CPUs, locked memory).
    let runtime_settings = pushsense_shared::realtime::describe(pid).unwrap_or_default();
    let harness_settings =
        pushsense_shared::realtime::describe(std::process::id()).unwrap_or_default();
    let t0 = monotonic_ns();
    // Sequence numbers start at 0: a runtime that served an earlier run sees a restart.
    let mut pacer = Pacer::new(period_ns, period_ns, 0, t0);
    let running = || ipc::running(&node);
    let mut record = |e: &ForceEstimate, now: u64, next_deadline: u64, tally: &mut Tally| {
        if e.flags & estimate_flags::STALE != 0 || e.sample_timestamp_ns < t0 {
            return false;
        }
        let fresh = tally.answer(e.sample_seq, now, now > next_deadline);
        if fresh {
            hist.saturating_record(now.saturating_sub(e.sample_timestamp_ns) / 1000);
            leg_in.saturating_record(
                e.estimate_timestamp_ns
                    .saturating_sub(e.sample_timestamp_ns),
            );
            leg_back.saturating_record(now.saturating_sub(e.estimate_timestamp_ns));
        }
        fresh
    };
    let mut interrupted = false;
    let mut runtime_exited = false;
    for seq in 0..total {
        if !pacer.sleep_until_due(seq, running) || !running() {
            interrupted = true;
            break;
        }
        let next_deadline = pacer.deadline(seq + 1);
        let channel = inputs[seq as usize % inputs.len()];
        let sent_ns = publisher.publish(seq, channel, None)?;
        tally.sent(seq);
        // Wait for this sample's estimate until ten periods after the next deadline (then it
        // counts as lost, unless it still arrives later: then it is late) — only until the
        // next deadline while the runtime is gone.
        let mut give_up = next_deadline + 10 * period_ns;
        let mut checked = false;
        'answer: loop {
            while let Some(e) = force.receive()? {
                let now = monotonic_ns();
                if record(&e, now, next_deadline, &mut tally) {
                    target.answered(e.sample_seq, now, t0);
                    if e.sample_seq == seq {
                        break 'answer;
                    }
                }
            }
            let now = monotonic_ns();
            if now >= next_deadline && !checked {
                // Late: is the runtime still there?
                checked = true;
                target.check(tally.after_last, now);
            }
            if target.is_gone() {
                give_up = give_up.min(next_deadline);
            }
            if now >= give_up {
                break;
            }
            match args.wait {
                WaitArg::Blocking => {
                    listener.wait(Duration::from_nanos(give_up - now))?;
                }
                WaitArg::BusyPoll => core::hint::spin_loop(),
            }
        }
        if seq % 1000 == 0 {
            target.check(tally.after_last, monotonic_ns());
        }
        if target.is_gone() {
            if target.follow.is_none() {
                runtime_exited = true;
                break;
            }
            if seq % 50 == 0 {
                target.find_new();
            }
        }
        pacer.account(seq, sent_ns);
    }
    // Stragglers.
    let end = monotonic_ns() + 100_000_000;
    while monotonic_ns() < end && tally.received < tally.sent {
        while let Some(e) = force.receive()? {
            let now = monotonic_ns();
            if record(&e, now, 0, &mut tally) {
                target.answered(e.sample_seq, now, t0);
            }
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    target.finish(t0, monotonic_ns(), tally.sent, |seqs| {
        tally.unanswered(seqs)
    });
    let wall_s = (monotonic_ns() - t0) as f64 / 1e9;
    // SAFETY: sysconf has no preconditions.
    let tick = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    let cpu_percent = target.ticks() as f64 / tick / wall_s * 100.0;
    let lost_in_restarts: u64 = target.restarts.iter().map(|r| r.lost).sum();
    let q = |p: f64| hist.value_at_quantile(p);
    let leg = |h: &Histogram<u64>| {
        let us = |v: u64| v as f64 / 1e3;
        serde_json::json!({
            "p50_us": us(h.value_at_quantile(0.5)),
            "p99_us": us(h.value_at_quantile(0.99)),
            "p999_us": us(h.value_at_quantile(0.999)),
            "max_us": us(h.max()),
        })
    };
    let (legs_in, legs_back) = (leg(&leg_in), leg(&leg_back));
    let report = serde_json::json!({
        "min_us": hist.min(),
        "p50_us": q(0.5),
        "p90_us": q(0.9),
        "p99_us": q(0.99),
        "p999_us": q(0.999),
        "max_us": hist.max(),
        "sent": tally.sent,
        "received": tally.received,
        "lost": tally.lost(),
        "late": tally.late,
        "interrupted": interrupted,
        "runtime_exited": runtime_exited,
        "restarts": target.restarts,
        "lost_in_restarts": lost_in_restarts,
        "runtime_cpu_percent": cpu_percent,
        "to_runtime": legs_in,
        "back": legs_back,
        "runtime_settings": runtime_settings,
        "harness_settings": harness_settings,
        "harness_notes": notes,
    });
    if args.json {
        println!("{report}");
    } else {
        println!(
            "{} samples at {} Hz over {:.1} s{}, harness wait {:?}, runtime pid {pid}",
            tally.sent,
            args.rate,
            wall_s,
            if interrupted {
                " (interrupted)"
            } else if runtime_exited {
                " (the runtime given by --runtime-pid exited)"
            } else {
                ""
            },
            args.wait
        );
        println!("  runtime: {runtime_settings}; harness: {harness_settings}");
        for n in &notes {
            println!("  {n}");
        }
        println!(
            "latency µs: min {} p50 {} p90 {} p99 {} p99.9 {} max {}",
            hist.min(),
            q(0.5),
            q(0.9),
            q(0.99),
            q(0.999),
            hist.max()
        );
        for (name, h) in [("to the runtime", &legs_in), ("back", &legs_back)] {
            println!(
                "  {name}: p50 {} p99 {} p99.9 {} max {} µs",
                h["p50_us"], h["p99_us"], h["p999_us"], h["max_us"]
            );
        }
        println!(
            "received {}, lost {}, late {}, runtime CPU {cpu_percent:.2} % of one core",
            tally.received,
            tally.lost(),
            tally.late
        );
        for r in &target.restarts {
            let new = r.new_pid.map_or("none".to_owned(), |p| format!("pid {p}"));
            println!(
                "runtime pid {} died at {:.2} s; next answer from {new} after {:.1} ms, {} samples lost",
                r.old_pid, r.at_s, r.gap_ms, r.lost
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn losses_come_from_sequence_numbers_whatever_ends_the_run() {
        let mut t = Tally::new(10);
        for seq in 0..6 {
            t.sent(seq);
        }
        // Answers for 0, 1 and 3 (3 late), a duplicate of 1, one for a sample never sent.
        assert!(t.answer(0, 10, false) && t.answer(1, 11, false) && t.answer(3, 13, true));
        assert!(
            !t.answer(1, 14, false),
            "a duplicate is not a second answer"
        );
        assert!(!t.answer(8, 15, false), "never sent");
        assert_eq!((t.sent, t.received, t.late, t.lost()), (6, 3, 1, 3));
        // A gap after the latest answer (3, at 13): 4 and 5 unanswered; 2 is before it.
        assert_eq!(t.after_last, (4, 13));
        assert_eq!(t.unanswered(t.after_last.0..99), 2);
        assert_eq!(t.unanswered(0..4), 1);
        assert_eq!(t.unanswered(0..99), 3);
        assert_eq!(t.unanswered(99..120), 0, "past the last sample sent");
    }

    #[test]
    fn a_process_that_is_gone_has_no_cpu_time() {
        let me = std::process::id();
        assert!(cpu_ticks(me).is_some());
        // pid_max is at most 2^22 on Linux.
        assert_eq!(cpu_ticks(u32::MAX), None);
    }
}
