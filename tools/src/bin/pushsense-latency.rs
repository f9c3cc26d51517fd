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
    #[arg(long, default_value = "60s", value_parser = parse_duration)]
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

fn parse_duration(s: &str) -> Result<Duration, String> {
    let (num, unit) = s
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .map_or((s, "s"), |i| (&s[..i], &s[i..]));
    let v: f64 = num.parse().map_err(|_| format!("'{s}': not a duration"))?;
    let secs = match unit {
        "s" => v,
        "ms" => v / 1e3,
        "m" | "min" => v * 60.0,
        _ => return Err(format!("'{s}': unit must be ms, s or m")),
    };
    Ok(Duration::from_secs_f64(secs))
}

/// The samples to play (drive channel only).
fn inputs(args: &Args) -> Result<Vec<MotorChannel>> {
    let flags = motor_flags::SIMULATED | motor_flags::REPLAYED;
    if let Some(dir) = &args.data {
        let d = Dataset::open(dir)?;
        let rows = (0..d.runs()).flat_map(|r| (0..d.samples_per_run()).map(move |k| (r, k)));
        let out: Vec<MotorChannel> = rows
            .map(|(r, k)| MotorChannel {
                flags,
                ..d.motor_channel(r, k)
            })
            .collect();
        if out.is_empty() {
            bail!("{}: the dataset has no samples", dir.display());
        }
        return Ok(out);
    }
    let scenario = drive_sim::Scenario::case(5)?;
    let mut sim = scenario.simulation(0)?;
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
}

impl Tally {
    fn new(capacity: u64) -> Self {
        Self {
            sent: 0,
            answered: vec![false; capacity as usize],
            received: 0,
            late: 0,
        }
    }

    /// Sample `seq` was published.
    fn sent(&mut self, seq: u64) {
        self.sent = self.sent.max(seq + 1);
    }

    /// The answer to `seq` arrived; `late` if after the next deadline. `false` for a
    /// duplicate or a sequence number never sent.
    fn answer(&mut self, seq: u64, late: bool) -> bool {
        match self.answered.get_mut(seq as usize) {
            Some(a) if !*a && seq < self.sent => {
                *a = true;
                self.received += 1;
                self.late += u64::from(late);
                true
            }
            _ => false,
        }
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

/// utime + stime of `pid` in clock ticks.
fn cpu_ticks(pid: u32) -> Result<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .with_context(|| format!("reading /proc/{pid}/stat"))?;
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = &stat[stat.rfind(')').context("malformed stat")? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    Ok(f[11].parse::<u64>()? + f[12].parse::<u64>()?)
}

fn realtime_setup(args: &Args) -> Vec<String> {
    let mut notes = Vec::new();
    if let Some(cpu) = args.pin {
        // SAFETY: a zeroed cpu_set_t with one bit set, for this thread.
        let ok = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
        };
        notes.push(if ok {
            format!("pinned to CPU {cpu}")
        } else {
            format!(
                "pinning to CPU {cpu} not permitted: {}",
                std::io::Error::last_os_error()
            )
        });
    }
    if let Some(prio) = args.fifo {
        let param = libc::sched_param {
            sched_priority: prio,
        };
        // SAFETY: a valid sched_param for this process.
        let ok = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0 };
        notes.push(if ok {
            format!("SCHED_FIFO priority {prio}")
        } else {
            format!(
                "SCHED_FIFO not permitted: {}",
                std::io::Error::last_os_error()
            )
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
    let mut tally = Tally::new(total);
    let cpu0 = cpu_ticks(pid)?;
    let t0 = monotonic_ns();
    // Sequence numbers start at 0: a runtime that served an earlier run sees a restart.
    let mut pacer = Pacer::new(period_ns, period_ns, 0, t0);
    let running = || ipc::running(&node);
    let mut record = |e: &ForceEstimate, now: u64, next_deadline: u64, tally: &mut Tally| {
        if e.flags & estimate_flags::STALE != 0 || e.sample_timestamp_ns < t0 {
            return false;
        }
        let fresh = tally.answer(e.sample_seq, now > next_deadline);
        if fresh {
            hist.saturating_record(now.saturating_sub(e.sample_timestamp_ns) / 1000);
        }
        fresh
    };
    let mut interrupted = false;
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
        // counts as lost, unless it still arrives later: then it is late).
        let give_up = next_deadline + 10 * period_ns;
        'answer: loop {
            while let Some(e) = force.receive()? {
                let now = monotonic_ns();
                if record(&e, now, next_deadline, &mut tally) && e.sample_seq == seq {
                    break 'answer;
                }
            }
            let now = monotonic_ns();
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
        pacer.account(seq, sent_ns);
    }
    // Stragglers.
    let end = monotonic_ns() + 100_000_000;
    while monotonic_ns() < end && tally.received < tally.sent {
        while let Some(e) = force.receive()? {
            record(&e, monotonic_ns(), 0, &mut tally);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let wall_s = (monotonic_ns() - t0) as f64 / 1e9;
    let cpu1 = cpu_ticks(pid)?;
    // SAFETY: sysconf has no preconditions.
    let tick = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    let cpu_percent = (cpu1 - cpu0) as f64 / tick / wall_s * 100.0;
    let q = |p: f64| hist.value_at_quantile(p);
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
        "runtime_cpu_percent": cpu_percent,
    });
    if args.json {
        println!("{report}");
    } else {
        println!(
            "{} samples at {} Hz over {:.1} s{}, harness wait {:?}, runtime pid {pid}",
            tally.sent,
            args.rate,
            wall_s,
            if interrupted { " (interrupted)" } else { "" },
            args.wait
        );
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
        println!(
            "received {}, lost {}, late {}, runtime CPU {cpu_percent:.2} % of one core",
            tally.received,
            tally.lost(),
            tally.late
        );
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
        assert!(t.answer(0, false) && t.answer(1, false) && t.answer(3, true));
        assert!(!t.answer(1, false), "a duplicate is not a second answer");
        assert!(!t.answer(8, false), "never sent");
        assert_eq!((t.sent, t.received, t.late, t.lost()), (6, 3, 1, 3));
    }
}
