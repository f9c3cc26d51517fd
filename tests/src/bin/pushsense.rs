//! `pushsense demo`: the simulated drive and the runtime as two OS processes over iceoryx2,
//! the true and estimated force printed live around each push, then a summary.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};

use pushsense_shared::ipc::event;
use pushsense_shared::metrics::{ACTIVE_N, Estimates, MetricsAccumulator, RunSeries};
use pushsense_shared::{DriveId, Stream};
use pushsense_tests::{Collector, Proc, fresh_binary, wait_for_runtime};

/// pushsense: push-force estimation for a hospital-robot wheel drive.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Start drive-sim and pushsense-runtime as two processes in a private iceoryx2 domain,
    /// play a drive with several pushes at random times, print true vs estimated force live,
    /// then a summary.
    Demo(DemoArgs),
}

#[derive(Debug, clap::Args)]
struct DemoArgs {
    /// Scenario file (default: tests/scenarios/demo.toml, four pushes of 40–120 N).
    #[arg(long, value_name = "FILE")]
    scenario: Option<PathBuf>,
    /// Scenario seed (default: from the clock, so pushes land elsewhere each time).
    #[arg(long)]
    seed: Option<u64>,
    /// Weight table for the runtime (default: its embedded model).
    #[arg(long, value_name = "FILE")]
    model: Option<PathBuf>,
}

fn bar(force: f32) -> String {
    let n = (force.abs() / 5.0).round().clamp(0.0, 24.0) as usize;
    format!("{:<24}", "#".repeat(n))
}

fn percentile(sorted: &[u64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i] as f64 / 1e3
}

fn demo(args: DemoArgs) -> Result<()> {
    let runtime_bin = fresh_binary("pushsense-runtime", "pushsense-runtime")?;
    let sim_bin = fresh_binary("drive-sim", "drive-sim")?;
    let scenario = args.scenario.unwrap_or_else(|| {
        PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/demo.toml"))
    });
    let seed = args.seed.unwrap_or_else(|| {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(1, |d| d.as_secs())
    });
    let domain = format!("demo-{}", std::process::id());
    let drive = DriveId::new(DriveId::DEFAULT)?;
    let logs = std::env::temp_dir().join(format!("pushsense-demo-{}", std::process::id()));
    std::fs::create_dir_all(&logs)?;
    let (rt_log, sim_log) = (logs.join("runtime.log"), logs.join("drive-sim.log"));

    println!(
        "pushsense demo — domain '{domain}', scenario {}, seed {seed}",
        scenario.display()
    );
    let mut collector = Collector::open(&domain, &drive, "demo")?;
    let listener_node = pushsense_shared::ipc::node(&domain, "demo-listener")?;
    let listener = event(&listener_node, &drive, Stream::Force)?
        .listener_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("force listener: {e:?}"))?;

    let mut rt_args = vec!["run", "--domain", domain.as_str(), "--stats-s", "0"];
    let model = args.model.as_ref().map(|m| m.display().to_string());
    if let Some(m) = &model {
        rt_args.extend(["--model", m.as_str()]);
    }
    let mut runtime = Proc::spawn_logged("pushsense-runtime", &runtime_bin, &rt_args, &rt_log)?;
    if let Err(e) = wait_for_runtime(&collector, Duration::from_secs(20)) {
        let code = runtime.try_exit();
        bail!(
            "the runtime did not start ({e}; exit {code:?}). Its log ({}):\n{}",
            rt_log.display(),
            Proc::log_tail(&rt_log, 20)
        );
    }
    println!("runtime up (pid {}); starting drive-sim", runtime.pid());
    let seed_s = seed.to_string();
    let scenario_s = scenario.display().to_string();
    let sim_args = [
        "run",
        "--scenario",
        scenario_s.as_str(),
        "--seed",
        seed_s.as_str(),
        "--domain",
        domain.as_str(),
        "--wait-subscribers",
        "1",
    ];
    let mut sim = Proc::spawn_logged("drive-sim", &sim_bin, &sim_args, &sim_log)?;
    println!();
    println!("    time   true force  estimate   true                      estimate");

    let start = Instant::now();
    let mut shown = 0usize;
    let mut last_active_ms: Option<u64> = None;
    loop {
        let _ = listener.timed_wait(|_| {}, Duration::from_millis(10));
        collector.drain()?;
        // Print every 25th sample near a push (true or estimated force above the threshold).
        while shown < collector.estimates.len() {
            let e = collector.estimates[shown];
            let Some(t) = collector.truth_by_seq.get(&e.sample_seq) else {
                break; // its truth is not drained yet
            };
            shown += 1;
            let ms = e.sample_seq;
            let active = t.external_force_n.abs() as f64 >= ACTIVE_N || e.force_n.abs() >= 20.0;
            if active {
                last_active_ms = Some(ms);
            }
            let near = last_active_ms.is_some_and(|a| ms <= a + 50);
            if near && ms % 25 == 0 {
                println!(
                    "{:>6.3} s  {:>7.1} N  {:>7.1} N   {} {}",
                    ms as f64 / 1000.0,
                    t.external_force_n,
                    e.force_n,
                    bar(t.external_force_n),
                    bar(e.force_n)
                );
            } else if !active && last_active_ms == Some(ms.saturating_sub(51)) {
                println!("{:>6.3} s  (quiet)", ms as f64 / 1000.0);
            }
        }
        if let Some(code) = sim.try_exit() {
            if code != 0 {
                bail!(
                    "drive-sim failed (exit {code}). Its log ({}):\n{}",
                    sim_log.display(),
                    Proc::log_tail(&sim_log, 20)
                );
            }
            collector.drain()?;
            break;
        }
        if let Some(code) = runtime.try_exit() {
            bail!(
                "the runtime exited (code {code}). Its log ({}):\n{}",
                rt_log.display(),
                Proc::log_tail(&rt_log, 20)
            );
        }
        if start.elapsed() > Duration::from_secs(120) {
            bail!("the demo did not finish within 120 s");
        }
    }
    runtime.signal(libc::SIGTERM);
    let rt_code = runtime.wait_exit(Duration::from_secs(10))?;

    // Summary.
    let sent = collector
        .truth_by_seq
        .keys()
        .next_back()
        .map_or(0, |s| s + 1);
    let mut by_seq: Vec<_> = collector
        .estimates
        .iter()
        .zip(&collector.received_ns)
        .map(|(e, &r)| {
            (
                e.sample_seq,
                e.force_n,
                r.saturating_sub(e.sample_timestamp_ns),
            )
        })
        .collect();
    by_seq.sort_by_key(|x| x.0);
    by_seq.dedup_by_key(|x| x.0);
    let answered = by_seq.len() as u64;
    let complete = answered == sent && (0..sent).all(|s| collector.truth_by_seq.contains_key(&s));
    let mut lat: Vec<u64> = by_seq.iter().map(|x| x.2).collect();
    lat.sort_unstable();
    println!();
    println!("summary");
    println!(
        "  samples sent {sent}, answered {answered}, lost {}",
        sent.saturating_sub(answered)
    );
    println!(
        "  sample→estimate latency (drive-sim publish → demo receive): p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs",
        percentile(&lat, 0.5),
        percentile(&lat, 0.99),
        percentile(&lat, 1.0)
    );
    if complete {
        let force: Vec<f32> = (0..sent)
            .map(|s| collector.truth_by_seq[&s].external_force_n)
            .collect();
        let label: Vec<f32> = (0..sent)
            .map(|s| collector.truth_by_seq[&s].label_n)
            .collect();
        let est: Vec<f32> = by_seq.iter().map(|x| x.1).collect();
        let mut acc = MetricsAccumulator::new(1000.0, 1.0)?;
        acc.add_run(&RunSeries {
            force: &force,
            label: &label,
            estimates: Estimates::PerSample(&est),
        })
        .context("scoring the run")?;
        let m = acc.finish();
        println!(
            "  estimate error: per-sample RMSE {:.2} N, 100 ms window RMSE {:.2} N, worst window {:.2} N",
            m.sample_rmse_n.unwrap_or(f64::NAN),
            m.window_rmse_n,
            m.window_max_abs_error_n
        );
        println!(
            "  pushes {}, detected {}, detection latency p50 {} (estimate reaching half the peak, vs the true force)",
            m.pushes,
            m.pushes - m.missed_pushes,
            m.latency_p50_ms
                .map_or("n/a".to_owned(), |v| format!("{v:.1} ms"))
        );
        println!(
            "  false alarms {} of {} quiet samples",
            m.false_alarms, m.quiet_samples
        );
    } else {
        println!("  (samples were lost: accuracy over the full run is not scored)");
    }
    println!(
        "  runtime exit code {rt_code} (SIGTERM); logs in {}",
        logs.display()
    );
    if rt_code != 0 {
        bail!("the runtime did not exit cleanly");
    }
    Ok(())
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Cmd::Demo(args) => demo(args),
    }
}
