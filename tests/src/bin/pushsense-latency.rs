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

use pushsense_runtime::process::live::WaitMode;
use pushsense_shared::clock::{monotonic_ns, sleep_until};
use pushsense_shared::ipc::{StreamPublisher, event, node, pubsub};
use pushsense_shared::{
    DriveId, ForceEstimate, MotorChannel, MotorSample, Stream, estimate_flags, motor_flags,
};

/// Plays samples at a fixed rate against a running pushsense-runtime and reports the
/// publish → estimate latency distribution, losses and the runtime's CPU use.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    /// iceoryx2 domain of the runtime.
    #[arg(long)]
    domain: String,
    /// Drive id used in the service names.
    #[arg(long, default_value = DriveId::DEFAULT)]
    drive: DriveId,
    /// Samples per second.
    #[arg(long, default_value_t = 1000.0)]
    rate: f64,
    /// How long to play, e.g. 60s, 500ms, 2m.
    #[arg(long, default_value = "60s", value_parser = parse_duration)]
    duration: Duration,
    /// How this harness waits for estimates (run the runtime with the same --wait).
    #[arg(long, value_enum, default_value = "blocking")]
    wait: WaitMode,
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
    let channel = |c: [f32; 4]| MotorChannel {
        dc_current_a: c[0],
        dc_voltage_v: c[1],
        speed_rpm: c[2],
        motor_current_a: c[3],
        flags: motor_flags::SIMULATED | motor_flags::REPLAYED,
    };
    if let Some(dir) = &args.data {
        let d = drive_sim::Dataset::open(dir)?;
        let idx = [
            "dc_current_a",
            "dc_voltage_v",
            "speed_rpm",
            "motor_current_a",
        ]
        .map(|n| {
            d.input_channel(n)
                .with_context(|| format!("no channel {n}"))
        });
        let idx = [
            *idx[0].as_ref().map_err(|e| anyhow::anyhow!("{e}"))?,
            *idx[1].as_ref().map_err(|e| anyhow::anyhow!("{e}"))?,
            *idx[2].as_ref().map_err(|e| anyhow::anyhow!("{e}"))?,
            *idx[3].as_ref().map_err(|e| anyhow::anyhow!("{e}"))?,
        ];
        let mut out = Vec::new();
        for r in 0..d.manifest.runs {
            for k in 0..d.manifest.samples_per_run {
                out.push(channel(idx.map(|c| d.inputs.get(r, k, c))));
            }
        }
        return Ok(out);
    }
    let scenario = drive_sim::Scenario::case(5)?;
    let mut sim = scenario.simulation(0)?;
    let mut out = Vec::new();
    while let Some(x) = sim.next_sample() {
        out.push(channel([
            x.dc_current_a as f32,
            x.dc_voltage_v as f32,
            x.speed_rpm as f32,
            x.motor_current_a as f32,
        ]));
    }
    Ok(out)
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
        None => find_runtime(&args.domain)?,
    };
    let inputs = inputs(&args)?;
    let notes = realtime_setup(&args);

    let node = node(&args.domain, "pushsense-latency")?;
    let publisher = StreamPublisher::<MotorSample>::create(&node, &args.drive, Stream::Samples)?;
    let force = pubsub::<ForceEstimate>(&node, &args.drive, Stream::Force)?
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("force subscriber: {e:?}"))?;
    let listener = event(&node, &args.drive, Stream::Force)?
        .listener_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("force listener: {e:?}"))?;
    let wait_until = monotonic_ns() + 10_000_000_000;
    while publisher.subscriber_count() == 0 {
        if monotonic_ns() > wait_until {
            bail!(
                "no runtime subscribed to the samples of domain {}",
                args.domain
            );
        }
        std::thread::sleep(Duration::from_millis(1));
    }

    let period_ns = (1e9 / args.rate).round() as u64;
    let total = (args.duration.as_secs_f64() * args.rate).round() as u64;
    let mut hist = Histogram::<u64>::new_with_bounds(1, 10_000_000_000, 3)?;
    let (mut received, mut late) = (0u64, 0u64);
    let cpu0 = cpu_ticks(pid)?;
    let t0 = monotonic_ns();
    // Sequence numbers start at 0: a runtime that served an earlier run sees a restart.
    let mut deadline = t0 + period_ns;
    let mut interrupted = false;
    for seq in 0..total {
        sleep_until(deadline);
        let next_deadline = deadline + period_ns;
        let channel = inputs[seq as usize % inputs.len()];
        let ts = monotonic_ns();
        publisher.send(MotorSample::single(seq, ts, channel))?;
        // Wait for this sample's estimate until the next deadline (then it is late).
        let mut answered = false;
        while !answered {
            while let Some(e) = force
                .receive()
                .map_err(|e| anyhow::anyhow!("receive: {e:?}"))?
            {
                let now = monotonic_ns();
                if e.flags & estimate_flags::STALE != 0 || e.sample_timestamp_ns < t0 {
                    continue;
                }
                received += 1;
                if now > next_deadline {
                    late += 1;
                }
                hist.saturating_record(now.saturating_sub(e.sample_timestamp_ns) / 1000);
                if e.sample_seq == seq {
                    answered = true;
                }
            }
            if answered {
                break;
            }
            let now = monotonic_ns();
            if now >= next_deadline + 10 * period_ns {
                break; // lost (or very late: counted when it arrives)
            }
            match args.wait {
                WaitMode::Blocking => {
                    let left = Duration::from_nanos(next_deadline + 10 * period_ns - now);
                    let _ = listener.timed_wait(|_| {}, left);
                }
                WaitMode::BusyPoll => core::hint::spin_loop(),
            }
        }
        deadline = next_deadline;
        if seq % 1024 == 0 && node.wait(Duration::ZERO).is_err() {
            interrupted = true;
            break;
        }
    }
    // Stragglers.
    let end = monotonic_ns() + 100_000_000;
    while monotonic_ns() < end && received < total {
        while let Some(e) = force
            .receive()
            .map_err(|e| anyhow::anyhow!("receive: {e:?}"))?
        {
            if e.flags & estimate_flags::STALE == 0 && e.sample_timestamp_ns >= t0 {
                received += 1;
                late += 1;
                hist.saturating_record(monotonic_ns().saturating_sub(e.sample_timestamp_ns) / 1000);
            }
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let wall_s = (monotonic_ns() - t0) as f64 / 1e9;
    let cpu1 = cpu_ticks(pid)?;
    // SAFETY: sysconf has no preconditions.
    let tick = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    let cpu_percent = (cpu1 - cpu0) as f64 / tick / wall_s * 100.0;
    let sent = if interrupted { received.max(1) } else { total };
    let q = |p: f64| hist.value_at_quantile(p);
    let report = serde_json::json!({
        "min_us": hist.min(),
        "p50_us": q(0.5),
        "p90_us": q(0.9),
        "p99_us": q(0.99),
        "p999_us": q(0.999),
        "max_us": hist.max(),
        "sent": sent,
        "received": received,
        "lost": sent.saturating_sub(received),
        "late": late,
        "runtime_cpu_percent": cpu_percent,
    });
    if args.json {
        println!("{report}");
    } else {
        println!(
            "{} samples at {} Hz over {:.1} s, harness wait {:?}, runtime pid {pid}",
            sent, args.rate, wall_s, args.wait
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
            "received {received}, lost {}, late {late}, runtime CPU {cpu_percent:.2} % of one core",
            sent.saturating_sub(received)
        );
    }
    Ok(())
}
