//! `pushsense demo`: the simulated drive and the runtime as two OS processes over iceoryx2,
//! the true and estimated force printed live around each push, then a summary.
//! `pushsense score`: the same summary for any run on a domain — e.g. a bridge replay of a
//! robot log with a force sensor — from the force and truth streams.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};

use drive_sim::Scenario;
use pushsense_eval::metrics::ACTIVE_N;
use pushsense_shared::cli::Endpoint;
use pushsense_shared::ipc::StreamListener;
use pushsense_shared::{DriveId, Stream};
use pushsense_tools::collector::Collector;
use pushsense_tools::proc::{Proc, binary};
use pushsense_tools::summary::RunSummary;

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
    /// then a summary. `demo robot`: the live closed loop — drive-sim's robot, the runtime
    /// and pushsense-controller as three processes — with a scripted person walking and
    /// shoving the robot; the closed-loop figures and a top-down trajectory plot (PNG).
    Demo(DemoArgs),
    /// Listen to a drive's force and truth streams (e.g. while `pushsense-bridge replay
    /// --force-col …` feeds a running runtime), and when the estimates stop, print the
    /// counts, latencies and the shared accuracy metrics of the run.
    Score(ScoreArgs),
    /// The closed loop in one process: a robot scenario's runs with the fixed-point robot
    /// estimator and the compliance controller commanding the simulated robot, scored from
    /// the simulator's truth (P2–P4 figures).
    ClosedLoop(ClosedLoopArgs),
    /// Record a live drive's or robot's samples and truth (drive-sim, or a bridge with a load
    /// cell) as a dataset (inputs.npy, truth.npy, flags.npy, manifest.json) the trainer
    /// reads: runs of --run-s clean consecutive samples; stops on SIGINT/SIGTERM, after
    /// --duration or when the samples stop.
    Record(RecordArgs),
    /// Write a single-motor dataset as the CSV log a robot's logger would make of the same
    /// drive: one row per sample, its four signals, a load cell reading the push with its own
    /// noise and delay, runs separated by 1 s gaps (import it with `pushsense-bridge replay
    /// LOG --to-dataset DIR --force-col load_cell_n …`).
    LogCsv(LogCsvArgs),
    /// The live robot chain (drive-sim → pushsense-runtime → pushsense-controller) at 1 kHz
    /// with random SIGKILLs and restarts; every counter reconciled, estimates checked bit for
    /// bit, RSS and shared memory watched (exit 1 on any violation).
    Soak(SoakArgs),
}

#[derive(Debug, clap::Args)]
struct RecordArgs {
    #[command(flatten)]
    endpoint: Endpoint,
    /// The dataset directory to create (never overwritten).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Samples per second of the drive.
    #[arg(long, default_value_t = 1000.0)]
    sample_rate: f64,
    /// Length of each run, s.
    #[arg(long, default_value_t = 10.0)]
    run_s: f64,
    /// Stop after this long, e.g. 10m (default: on SIGINT/SIGTERM or when the samples stop).
    #[arg(long, value_parser = pushsense_tools::parse_duration)]
    duration: Option<Duration>,
    /// Stop when no sample came for this long, once some had.
    #[arg(long, default_value = "2s", value_parser = pushsense_tools::parse_duration)]
    idle: Duration,
    /// Provenance: the drive-sim scenario (or a scenario file describing your drive in its
    /// `[drive]`) of what is recorded; into the manifest (`trainer identify --data` takes the
    /// drive from it).
    #[arg(long, value_name = "FILE")]
    scenario: Option<PathBuf>,
    /// The recorded robot's mass (platform and payload), kg: required when the samples are a
    /// robot's (the trainer and the evaluation run its estimators with it).
    #[arg(long, value_name = "KG")]
    robot_mass_kg: Option<f64>,
    /// Print the report as one JSON object.
    #[arg(long)]
    json: bool,
}

fn record(args: RecordArgs) -> Result<()> {
    if !(args.sample_rate.is_finite() && args.sample_rate > 0.0) {
        bail!(
            "--sample-rate must be a positive number, got {}",
            args.sample_rate
        );
    }
    let options = pushsense_tools::record::RecordOptions {
        domain: args.endpoint.domain,
        drive: args.endpoint.drive,
        out: args.out,
        sample_rate_hz: args.sample_rate,
        run_s: args.run_s,
        duration: args.duration,
        idle: args.idle,
        scenario: args.scenario,
        robot_mass_kg: args.robot_mass_kg,
    };
    let report = pushsense_tools::record::record(&options)?;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!("{}", serde_json::to_string_pretty(&report)?);
    }
    Ok(())
}

#[derive(Debug, clap::Args)]
struct LogCsvArgs {
    /// The single-motor dataset to log.
    #[arg(long, value_name = "DIR")]
    data: PathBuf,
    /// The CSV file to create (never overwritten).
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// Log only the first N runs.
    #[arg(long)]
    runs: Option<usize>,
    /// The load cell's noise, N (standard deviation).
    #[arg(long, default_value_t = 2.0)]
    load_cell_noise_n: f64,
    /// The load cell's delay, samples.
    #[arg(long, default_value_t = 5)]
    load_cell_delay: usize,
    /// Seed of the load cell's noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

fn log_csv(args: LogCsvArgs) -> Result<()> {
    let cell = pushsense_tools::log_csv::LoadCell {
        noise_n: args.load_cell_noise_n,
        delay_samples: args.load_cell_delay,
        seed: args.seed,
    };
    let rows = pushsense_tools::log_csv::write_log(&args.data, &args.out, args.runs, cell)?;
    println!("wrote {rows} rows to {}", args.out.display());
    Ok(())
}

#[derive(Debug, clap::Args)]
struct SoakArgs {
    /// How long, e.g. 60s, 10m, 1h.
    #[arg(long, default_value = "60s", value_parser = pushsense_tools::parse_duration)]
    duration: Duration,
    /// Seed of the kill schedule.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Shortest time between two kills, s.
    #[arg(long, default_value_t = 1.0)]
    kill_min_s: f64,
    /// Longest time between two kills, s.
    #[arg(long, default_value_t = 4.0)]
    kill_max_s: f64,
    /// Longest delay before a killed process is restarted, s.
    #[arg(long, default_value_t = 0.3)]
    restart_delay_s: f64,
    /// Robot scenario (fixed mass) drive-sim plays with --repeat.
    #[arg(long, value_name = "FILE")]
    scenario: Option<PathBuf>,
    /// The scenario robot's mass, kg (given to the runtime).
    #[arg(long, default_value_t = 80.0)]
    mass_kg: f32,
    /// Directory for the children's logs (default: a new one under the temp dir).
    #[arg(long, value_name = "DIR")]
    logs: Option<PathBuf>,
    /// Print the report as one JSON object on stdout.
    #[arg(long)]
    json: bool,
    /// Also run and kill pushsense-ros2 (inside a network namespace with only loopback:
    /// `unshare --net`).
    #[arg(long)]
    with_ros2: bool,
}

fn soak(args: SoakArgs) -> Result<()> {
    let log_dir = args.logs.unwrap_or_else(|| {
        std::env::temp_dir().join(format!("pushsense-soak-{}", std::process::id()))
    });
    let options = pushsense_tools::soak::SoakOptions {
        duration: args.duration,
        seed: args.seed,
        kill_every_s: (args.kill_min_s, args.kill_max_s),
        restart_delay_s: args.restart_delay_s,
        scenario: args
            .scenario
            .unwrap_or_else(pushsense_tools::soak::default_scenario),
        mass_kg: args.mass_kg,
        log_dir: log_dir.clone(),
        with_ros2: args.with_ros2,
    };
    let report = pushsense_tools::soak::run(&options)?;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!("{}", serde_json::to_string_pretty(&report)?);
        println!("children's logs in {}", log_dir.display());
    }
    if !report.violations.is_empty() {
        bail!("soak failed: {}", report.violations.join("; "));
    }
    Ok(())
}

#[derive(Debug, clap::Args)]
struct ClosedLoopArgs {
    /// Robot scenario file (its pushes act; its `[motion]` only sets how the robot arrives: the
    /// controller drives from the first sample).
    #[arg(long, value_name = "FILE")]
    scenario: PathBuf,
    /// Runs (default: the scenario's).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    runs: Option<u32>,
    /// The estimator in the loop.
    #[arg(long, value_enum, default_value = "lstm")]
    estimator: LoopEstimator,
    /// LSTM: robot weight table (default: the embedded robot model).
    #[arg(long, value_name = "FILE")]
    model: Option<PathBuf>,
    /// Controller parameter file (default: the reference parameters).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
    /// Write the runs as a robot dataset in DIR (drive-sim's format, for the trainer: the
    /// robot yielding to its pushes under the controller) instead of scoring them; never
    /// overwritten, removed if interrupted.
    #[arg(long, value_name = "DIR", conflicts_with = "json")]
    out: Option<PathBuf>,
    /// With --out: simulation threads (the bytes are the same whatever the number).
    #[arg(long, default_value_t = 2, requires = "out", value_parser = clap::value_parser!(u32).range(1..))]
    jobs: u32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum LoopEstimator {
    /// The fixed-point robot LSTM.
    Lstm,
    /// The platform observer (the embedded table).
    Platform,
    /// The simulator's true push, at once (the bound a perfect estimator reaches).
    Truth,
}

/// The in-process estimator of `kind` (the LSTM from `model` or the embedded robot model);
/// `table` keeps a model file's bytes alive.
fn loop_estimator<'a>(
    kind: LoopEstimator,
    model: Option<&PathBuf>,
    table: &'a mut Vec<u8>,
) -> Result<pushsense_tools::closed_loop::RobotEstimator<'a>> {
    use pushsense_core::{DEFAULT_PLATFORM, DEFAULT_ROBOT_MODEL, Kernel, Model, PlatformObserver};
    use pushsense_tools::closed_loop::RobotEstimator;
    if model.is_some() && kind != LoopEstimator::Lstm {
        bail!("--model is for --estimator lstm");
    }
    if let Some(path) = model {
        *table = std::fs::read(path)
            .with_context(|| format!("cannot read the weight table {}", path.display()))?;
    }
    let bytes: &'a [u8] = if model.is_some() {
        table
    } else {
        DEFAULT_ROBOT_MODEL
    };
    Ok(match kind {
        LoopEstimator::Platform => {
            RobotEstimator::Platform(PlatformObserver::from_bytes(DEFAULT_PLATFORM)?)
        }
        LoopEstimator::Truth => RobotEstimator::Truth,
        LoopEstimator::Lstm => RobotEstimator::Lstm(
            Model::from_bytes(bytes).context("invalid weight table")?,
            Kernel::detect(),
        ),
    })
}

fn closed_loop(args: ClosedLoopArgs) -> Result<()> {
    let scenario = drive_sim::robot::RobotScenario::load(&args.scenario)?;
    let mut table = Vec::new();
    let estimator = loop_estimator(args.estimator, args.model.as_ref(), &mut table)?;
    let params = match &args.config {
        Some(path) => pushsense_controller::Params::load(path)
            .with_context(|| format!("parameter file {}", path.display()))?,
        None => pushsense_controller::Params::REFERENCE,
    };
    let runs = args.runs.map_or(scenario.file.runs, |n| n as usize);
    if let Some(out) = &args.out {
        let stop = pushsense_shared::cli::stop_on_signals();
        let jobs = args.jobs as usize;
        pushsense_tools::closed_loop::generate(
            &scenario, runs, jobs, &estimator, params, out, stop,
        )?;
        eprintln!("{runs} closed-loop runs written to {}", out.display());
        return Ok(());
    }
    let figures = pushsense_tools::closed_loop::evaluate(&scenario, runs, &estimator, params)?;
    if args.json {
        println!("{}", serde_json::to_string(&figures)?);
    } else {
        let v = serde_json::to_value(&figures)?;
        for (key, value) in v.as_object().into_iter().flatten() {
            println!("{key:<28} {value}");
        }
    }
    Ok(())
}

#[derive(Debug, clap::Args)]
struct ScoreArgs {
    #[command(flatten)]
    endpoint: Endpoint,
    /// Sample rate of the run, Hz (for the detection latency and the windows).
    #[arg(long, default_value_t = 1000.0)]
    sample_rate: f64,
    /// How long to wait for the first estimate, s.
    #[arg(long, default_value_t = 60.0)]
    wait_s: f64,
    /// The run has ended when no estimate arrived for this long, s.
    #[arg(long, default_value_t = 2.0)]
    idle_s: f64,
    /// Give up after this long in all, s.
    #[arg(long, default_value_t = 3600.0)]
    max_s: f64,
    /// Print the summary as one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, clap::Args)]
struct DemoArgs {
    /// What to demonstrate: one motor's estimate, or the robot's live closed loop.
    #[arg(value_enum, default_value = "motor")]
    what: DemoKind,
    /// Scenario file (default: tools/scenarios/demo.toml, four pushes of 40–120 N; robot:
    /// tools/scenarios/demo-robot.toml, a walk and a shove).
    #[arg(long, value_name = "FILE")]
    scenario: Option<PathBuf>,
    /// Scenario seed (default: from the clock, so pushes land elsewhere each time; robot: the
    /// scenario's own).
    #[arg(long)]
    seed: Option<u64>,
    /// Weight table for the runtime (default: its embedded model, the robot model for
    /// `robot`).
    #[arg(long, value_name = "FILE")]
    model: Option<PathBuf>,
    /// Robot: the estimator in the loop (the runtime's `--estimator`).
    #[arg(long, value_enum, default_value = "lstm")]
    estimator: DemoEstimator,
    /// Robot: where the top-down trajectory plot goes (PNG; default: robot-demo.png in the
    /// logs' directory).
    #[arg(long, value_name = "FILE")]
    plot: Option<PathBuf>,
    /// Robot: the controller's command rate (`pushsense-controller run --rate-hz`; default:
    /// the sample rate, one command per estimate).
    #[arg(long, value_name = "HZ", value_parser = clap::value_parser!(u32).range(1..=10_000))]
    controller_rate_hz: Option<u32>,
    /// After the summary, print it once more as one JSON line on stdout (the keys of
    /// `pushsense score --json`), e.g. for `scripts/demo-seeds.sh`.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum DemoKind {
    /// drive-sim's single motor and the runtime (two processes).
    Motor,
    /// drive-sim's robot, the runtime and the controller in closed loop (three processes).
    Robot,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum DemoEstimator {
    /// The robot LSTM.
    Lstm,
    /// The platform observer.
    Platform,
}

fn robot_demo(args: DemoArgs) -> Result<()> {
    let logs = std::env::temp_dir().join(format!("pushsense-demo-robot-{}", std::process::id()));
    let (runtime_estimator, twin) = match args.estimator {
        DemoEstimator::Lstm => ("lstm", LoopEstimator::Lstm),
        DemoEstimator::Platform => ("platform", LoopEstimator::Platform),
    };
    let mut table = Vec::new();
    let estimator = loop_estimator(twin, args.model.as_ref(), &mut table)?;
    let options = pushsense_tools::robot_demo::RobotDemoOptions {
        scenario: args.scenario.unwrap_or_else(|| {
            PathBuf::from(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/scenarios/demo-robot.toml"
            ))
        }),
        seed: args.seed,
        estimator: runtime_estimator,
        model: args.model,
        plot: args.plot.unwrap_or_else(|| logs.join("robot-demo.png")),
        controller_rate_hz: args.controller_rate_hz,
        log_dir: logs.clone(),
        progress: !args.json,
    };
    let report = pushsense_tools::robot_demo::run(&options, &estimator)?;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(());
    }
    let (live, twin) = (
        serde_json::to_value(&report.live)?,
        serde_json::to_value(&report.in_process)?,
    );
    println!();
    println!("{:<28} {:>14} {:>14}", "closed loop", "live", "in process");
    for (key, value) in live.as_object().into_iter().flatten() {
        let number = |v: &serde_json::Value| match v.as_f64() {
            Some(x) if x.fract() != 0.0 => format!("{x:.3}"),
            _ => v.to_string(),
        };
        println!("{key:<28} {:>14} {:>14}", number(value), number(&twin[key]));
    }
    let l = &report.live;
    let verdict = |ok: bool| if ok { "met" } else { "NOT met" };
    println!();
    println!(
        "P2 direction p95 ≤ 10°: {}; P3 |a| ≤ 1 m/s², |v| ≤ 3 m/s: {}; P4 drift ≤ 1 cm, ≤ 0.5°, \
         no engagement without a push: {}",
        verdict(l.direction_err_deg_p95.is_some_and(|p| p <= 10.0)),
        verdict(l.max_accel_mps2 <= 1.0 && l.max_speed_mps <= 3.0),
        verdict(l.drift_m <= 0.01 && l.drift_yaw_deg <= 0.5 && l.engagements_without_push == 0)
    );
    let cpu = |p: Option<f64>| p.map_or_else(|| "?".to_owned(), |p| format!("{p:.2} %"));
    println!(
        "{} samples ({} without an estimate), {} commands; CPU of one core while it played: \
         runtime {}, controller {}",
        report.samples,
        report.samples_without_estimate,
        report.commands,
        cpu(report.runtime_cpu_percent),
        cpu(report.controller_cpu_percent)
    );
    println!("plot {}; logs in {}", report.plot.display(), logs.display());
    Ok(())
}

fn bar(force: f32) -> String {
    let n = (force.abs() / 5.0).round().clamp(0.0, 24.0) as usize;
    format!("{:<24}", "#".repeat(n))
}

fn demo(args: DemoArgs) -> Result<()> {
    if args.what == DemoKind::Robot {
        return robot_demo(args);
    }
    if args.estimator != DemoEstimator::Lstm
        || args.plot.is_some()
        || args.controller_rate_hz.is_some()
    {
        bail!("--estimator, --plot and --controller-rate-hz are for `demo robot`");
    }
    let runtime_bin = binary("pushsense-runtime", "pushsense-runtime")?;
    let sim_bin = binary("drive-sim", "drive-sim")?;
    let scenario = args.scenario.unwrap_or_else(|| {
        PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/demo.toml"))
    });
    // The drive-sim process plays it; read here for its sample rate (and to fail early).
    let clock = DemoClock::new(Scenario::load(&scenario)?.file.sample_rate_hz);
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
    let listener = StreamListener::create(collector.node(), &drive, Stream::Force)?;

    let mut rt_args = vec!["run", "--domain", domain.as_str(), "--stats-s", "0"];
    let model = args.model.as_ref().map(|m| m.display().to_string());
    if let Some(m) = &model {
        rt_args.extend(["--model", m.as_str()]);
    }
    let mut runtime = Proc::spawn_logged("pushsense-runtime", &runtime_bin, &rt_args, &rt_log)?;
    if let Err(e) = collector.wait_for_runtime(Duration::from_secs(20)) {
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
    let mut last_active: Option<u64> = None;
    let (every, near) = (clock.samples(0.025), clock.samples(0.05));
    loop {
        listener.wait(Duration::from_millis(10))?;
        collector.drain()?;
        // Print a line every 25 ms near a push (true or estimated force above the threshold).
        while shown < collector.estimates.len() {
            let e = collector.estimates[shown];
            let Some(t) = collector.truth_by_seq.get(&e.sample_seq) else {
                break; // its truth is not drained yet
            };
            shown += 1;
            let k = e.sample_seq;
            let active = t.external_force_n.abs() as f64 >= ACTIVE_N || e.force_n.abs() >= 20.0;
            if active {
                last_active = Some(k);
            }
            if last_active.is_some_and(|a| k <= a + near) && k % every == 0 {
                println!(
                    "{:>6.3} s  {:>7.1} N  {:>7.1} N   {} {}",
                    clock.seconds(k),
                    t.external_force_n,
                    e.force_n,
                    bar(t.external_force_n),
                    bar(e.force_n)
                );
            } else if !active && last_active == Some(k.saturating_sub(near + 1)) {
                println!("{:>6.3} s  (quiet)", clock.seconds(k));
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

    let summary = RunSummary::of(&collector, clock.rate_hz)?;
    summary.print("drive-sim publish → demo receive");
    println!(
        "  runtime exit code {rt_code} (SIGTERM); logs in {}",
        logs.display()
    );
    if args.json {
        println!("{}", summary.json());
    }
    if rt_code != 0 {
        bail!("the runtime did not exit cleanly");
    }
    Ok(())
}

/// The demo's time axis: sample `k` of a run at `rate_hz` (not an assumed 1 kHz).
#[derive(Debug, Clone, Copy, PartialEq)]
struct DemoClock {
    rate_hz: f64,
}

impl DemoClock {
    fn new(rate_hz: f64) -> Self {
        Self { rate_hz }
    }

    /// Seconds from the run's start to sample `k`.
    fn seconds(self, k: u64) -> f64 {
        k as f64 / self.rate_hz
    }

    /// Samples in `s` seconds (at least 1).
    fn samples(self, s: f64) -> u64 {
        ((s * self.rate_hz).round() as u64).max(1)
    }
}

fn score(args: ScoreArgs) -> Result<()> {
    let secs = |name: &str, v: f64| {
        if v.is_finite() && v > 0.0 {
            Ok(Duration::from_secs_f64(v))
        } else {
            Err(anyhow::anyhow!(
                "--{name} must be a positive number of seconds, got {v}"
            ))
        }
    };
    let (wait, idle, max) = (
        secs("wait-s", args.wait_s)?,
        secs("idle-s", args.idle_s)?,
        secs("max-s", args.max_s)?,
    );
    let mut collector = Collector::open(&args.endpoint.domain, &args.endpoint.drive, "score")?;
    collector.until("the first estimate", wait, |c| !c.estimates.is_empty())?;
    let mut seen = (0, Instant::now());
    collector.until("the estimates to stop", max, |c| {
        if c.estimates.len() != seen.0 {
            seen = (c.estimates.len(), Instant::now());
        }
        seen.1.elapsed() >= idle
    })?;
    let summary = RunSummary::of(&collector, args.sample_rate)?;
    if args.json {
        println!("{}", summary.json());
    } else {
        summary.print("sample timestamp → receipt here");
    }
    Ok(())
}

fn main() -> Result<()> {
    pushsense_shared::logging::init("warn");
    match Cli::parse().command {
        Cmd::Demo(args) => demo(args),
        Cmd::Score(args) => score(args),
        Cmd::ClosedLoop(args) => closed_loop(args),
        Cmd::Soak(args) => soak(args),
        Cmd::Record(args) => record(args),
        Cmd::LogCsv(args) => log_csv(args),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_time_axis_follows_the_sample_rate() {
        let at_500 = DemoClock::new(500.0);
        assert_eq!(at_500.seconds(250), 0.5);
        assert_eq!(at_500.samples(0.025), 13);
        assert_eq!(at_500.samples(0.05), 25);
        let at_1k = DemoClock::new(1000.0);
        assert_eq!((at_1k.seconds(1500), at_1k.samples(0.025)), (1.5, 25));
        assert_eq!(DemoClock::new(10.0).samples(0.025), 1);
    }
}
