//! `drive-sim`: generate datasets, publish live samples, plot runs.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use drive_sim::dataset::{self, GenerateOptions};
use drive_sim::robot::AnyScenario;
use drive_sim::{Fidelity, Scenario};
use indicatif::{ProgressBar, ProgressStyle};
use pushsense_shared::cli::{Endpoint, named};
use pushsense_shared::dataset::{Dataset, RobotDataset};
use pushsense_shared::pace::Pace;

mod live;

/// Simulated BLDC hospital-robot wheel drive: generates training datasets, publishes live
/// samples over iceoryx2, and plots runs.
#[derive(Parser, Debug)]
#[command(
    version,
    after_help = "Examples:\n  \
    drive-sim generate --case 1 --out data/case1\n  \
    drive-sim generate --scenario my.toml --runs 500 --seed 3 --fidelity averaged --out data/mine\n  \
    drive-sim run --case 3 --domain lab --repeat\n  \
    drive-sim plot data/case1 --run 17 --out run17.png\n\n\
    Scenario schema, dataset format and model: drive-sim/README.md"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Simulate a scenario family into a dataset directory (inputs.npy, truth.npy,
    /// manifest.json). The same seed gives the same bytes whatever --jobs is.
    Generate(GenerateArgs),
    /// Publish a scenario live over iceoryx2: MotorSample on pushsense/<drive>/samples and
    /// GroundTruth on pushsense/<drive>/truth, at the sample rate on absolute
    /// CLOCK_MONOTONIC deadlines. Stops cleanly on SIGINT/SIGTERM.
    Run(RunArgs),
    /// Plot one run of a dataset (voltage, current, speed, load torque and push) as a PNG.
    Plot(PlotArgs),
}

#[derive(Args, Debug)]
struct PlotArgs {
    /// The dataset directory (written by `generate`).
    dir: PathBuf,
    /// Run index to plot.
    #[arg(long, default_value_t = 0)]
    run: usize,
    /// The PNG file to write.
    #[arg(long, value_name = "FILE.png")]
    out: PathBuf,
}

fn plot(args: PlotArgs) -> Result<()> {
    let robot = std::fs::read_to_string(args.dir.join(pushsense_shared::dataset::MANIFEST_FILE))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .is_some_and(|m| m.get("robot").is_some());
    if robot {
        let dataset = RobotDataset::open(&args.dir)?;
        drive_sim::robot::plot::plot_robot_run(&dataset, args.run, &args.out)?;
    } else {
        let dataset = Dataset::open(&args.dir)?;
        drive_sim::plot::plot_run(&dataset, args.run, &args.out)?;
    }
    tracing::info!(out = %args.out.display(), run = args.run, "plot written");
    Ok(())
}

#[derive(Args, Debug)]
struct RunArgs {
    #[command(flatten)]
    source: Source,
    #[command(flatten)]
    endpoint: Endpoint,
    /// realtime: one sample per period; max: as fast as possible.
    #[arg(long, value_parser = named::<Pace>(Pace::NAMES), default_value = "realtime")]
    pace: Pace,
    /// Keep going through the family's runs (wrapping around) until stopped.
    #[arg(long)]
    repeat: bool,
    /// First run index of the family to publish.
    #[arg(long, default_value_t = 0)]
    run: usize,
    /// Fidelity override: switching or averaged.
    #[arg(long, value_parser = parse_fidelity)]
    fidelity: Option<Fidelity>,
    /// Family seed override.
    #[arg(long)]
    seed: Option<u64>,
    /// A tick published later than this after its deadline counts as late, µs.
    #[arg(long, default_value_t = 200)]
    late_us: u64,
    /// Wait for this many subscribers on both the samples and the truth service before
    /// publishing the first sample.
    #[arg(long, default_value_t = 0)]
    wait_subscribers: usize,
    /// Stay alive this long after the last sample so subscribers can drain their queues, ms.
    #[arg(long, default_value_t = 200)]
    linger_ms: u64,
    /// Robot scenarios: obey the live velocity commands on pushsense/<drive>/cmd_vel instead
    /// of the scenario's timeline (held 200 ms, then ramped to a stop).
    #[arg(long)]
    cmd_vel: bool,
    /// Print the final report as JSON on stdout.
    #[arg(long)]
    json: bool,
}

fn run(args: RunArgs) -> Result<()> {
    let mut scenario = args.source.load()?;
    if let Some(seed) = args.seed {
        *scenario.seed_mut() = seed;
    }
    if let Some(f) = args.fidelity {
        scenario.set_fidelity(f);
    }
    let report = live::run(
        &scenario,
        &live::LiveOptions {
            domain: args.endpoint.domain,
            drive: args.endpoint.drive,
            pace: args.pace,
            repeat: args.repeat,
            first_run: args.run,
            late_ns: args.late_us * 1000,
            wait_subscribers: args.wait_subscribers,
            linger: std::time::Duration::from_millis(args.linger_ms),
            cmd_vel: args.cmd_vel,
        },
    )?;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    }
    Ok(())
}

/// Which scenario to use.
#[derive(Args, Debug)]
#[group(required = true, multiple = false)]
struct Source {
    /// One of the six reference cases (1..=6): scenarios/caseN.toml, built in.
    #[arg(long, value_name = "N")]
    case: Option<u32>,
    /// A scenario TOML file, of a single motor or (with a [robot] table) of a robot
    /// (schema in the README).
    #[arg(long, value_name = "FILE")]
    scenario: Option<PathBuf>,
}

impl Source {
    fn load(&self) -> Result<AnyScenario> {
        Ok(match (&self.case, &self.scenario) {
            (Some(n), _) => AnyScenario::Motor(Box::new(Scenario::case(*n)?)),
            (None, Some(path)) => AnyScenario::load(path)?,
            (None, None) => unreachable!("clap requires --case or --scenario"),
        })
    }
}

#[derive(Args, Debug)]
struct GenerateArgs {
    #[command(flatten)]
    source: Source,
    /// Number of runs (default: the scenario's `runs`).
    #[arg(long)]
    runs: Option<usize>,
    /// Family seed (default: the scenario's `seed`).
    #[arg(long)]
    seed: Option<u64>,
    /// Fidelity: switching (buck PWM resolved, 5 µs) or averaged (20 µs).
    #[arg(long, value_parser = parse_fidelity)]
    fidelity: Option<Fidelity>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// The dataset directory to create (must not exist).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Print the manifest summary as JSON on stdout when done.
    #[arg(long)]
    json: bool,
}

fn parse_fidelity(s: &str) -> Result<Fidelity, String> {
    match s {
        "switching" => Ok(Fidelity::Switching),
        "averaged" => Ok(Fidelity::Averaged),
        _ => Err(format!("'{s}': expected 'switching' or 'averaged'")),
    }
}

fn generate(args: GenerateArgs) -> Result<()> {
    let mut scenario = args.source.load()?;
    if let Some(seed) = args.seed {
        *scenario.seed_mut() = seed;
    }
    if let Some(f) = args.fidelity {
        scenario.set_fidelity(f);
    }
    let (source, default_runs, fidelity, seed) = match &scenario {
        AnyScenario::Motor(s) => (&s.source, s.file.runs, s.file.fidelity, s.file.seed),
        AnyScenario::Robot(s) => (&s.source, s.file.runs, s.file.fidelity, s.file.seed),
    };
    let runs = args.runs.unwrap_or(default_runs);
    anyhow::ensure!(runs >= 1, "--runs must be at least 1");
    let jobs = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    anyhow::ensure!(jobs >= 1, "--jobs must be at least 1");
    let stop = pushsense_shared::cli::stop_on_signals();
    let bar = ProgressBar::new(runs as u64).with_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} runs, {elapsed} elapsed, eta {eta}")
            .context("progress bar template")?,
    );
    tracing::info!(
        source = %source.display(),
        runs,
        jobs,
        fidelity = fidelity.as_str(),
        seed,
        "generating"
    );
    let started = std::time::Instant::now();
    let manifest = match &scenario {
        AnyScenario::Motor(s) => dataset::generate(
            &GenerateOptions {
                scenario: s,
                runs,
                jobs,
                out: &args.out,
            },
            stop,
            &|| bar.inc(1),
        )?,
        AnyScenario::Robot(s) => {
            dataset::generate_robot(s, runs, jobs, &args.out, stop, &|| bar.inc(1))?
        }
    };
    bar.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    tracing::info!(
        out = %args.out.display(),
        runs,
        wall_s = wall,
        "dataset written"
    );
    if args.json {
        let summary = serde_json::json!({
            "out": args.out,
            "runs": manifest.runs,
            "samples_per_run": manifest.samples_per_run,
            "fidelity": manifest.fidelity,
            "seed": manifest.seed,
            "jobs": jobs,
            "wall_s": wall,
        });
        println!("{summary}");
    }
    Ok(())
}

fn main() -> Result<()> {
    pushsense_shared::logging::init("info");
    let cli = Cli::parse();
    match cli.command {
        Command::Generate(args) => generate(args),
        Command::Run(args) => run(args),
        Command::Plot(args) => plot(args),
    }
}
