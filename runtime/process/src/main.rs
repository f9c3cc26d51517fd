//! `pushsense-runtime`: live push-force estimates over iceoryx2 (`run`) and offline scoring on
//! a drive-sim dataset (`eval`), with the fixed-point LSTM or the disturbance observer.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};

use pushsense_core::tables::{EMBEDDED_DOB_NAME, load_dob};
use pushsense_core::{
    DEFAULT_MODEL, DEFAULT_PLATFORM, Dob, Estimator, Kernel, Model, PlatformObserver, ROBOT_MODELS,
    SampleEstimator, robot_models,
};
use pushsense_eval::{
    evaluate_dob, evaluate_model, evaluate_platform, evaluate_robot_model, evaluate_robot_models,
};
use pushsense_runtime::live::{Live, LiveOptions, WaitMode};
use pushsense_shared::DriveKinds;
use pushsense_shared::cli::Endpoint;
use pushsense_shared::dataset::{Dataset, RobotDataset};
use pushsense_shared::observer_table::Friction;
use pushsense_shared::weight_table::Mode;

/// pushsense runtime: estimates the external push force on a wheel from its drive's samples
/// with the fixed-point LSTM or the classical disturbance observer.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Subscribe to pushsense/<drive>/samples and publish one ForceEstimate per sample on
    /// pushsense/<drive>/force (STALE heartbeats when samples stop). Stops cleanly on
    /// SIGINT/SIGTERM.
    Run(RunArgs),
    /// Run the estimator over a drive-sim dataset and print the accuracy metrics.
    Eval(EvalArgs),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum ModeArg {
    /// State carried over; an estimate per sample.
    Streaming,
    /// State reset every 100 samples; the window's last estimate is its force.
    Window,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum EstimatorArg {
    /// The fixed-point LSTM (weight table).
    Lstm,
    /// The disturbance observer (observer parameter table).
    Dob,
    /// The platform observer on a robot (platform parameter table; needs the robot's mass).
    Platform,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum WaitArg {
    /// Sleep until a sample is notified (1 ms fallback poll).
    Blocking,
    /// Spin on the queue (a core at 100 %, lowest latency).
    BusyPoll,
}

impl From<WaitArg> for WaitMode {
    fn from(w: WaitArg) -> Self {
        match w {
            WaitArg::Blocking => WaitMode::Blocking,
            WaitArg::BusyPoll => WaitMode::BusyPoll,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum FrictionArg {
    /// The table's identified friction model.
    Identified,
    /// No friction compensation (the textbook observer without a friction model).
    Ignored,
}

#[derive(Debug, clap::Args)]
struct ModelArgs {
    /// Which estimator answers the samples.
    #[arg(long, value_enum, default_value = "lstm")]
    estimator: EstimatorArg,
    /// LSTM: weight table (.pstable); default: shipped models embedded in this binary — on a
    /// robot (`run` with --robot-mass-kg, `eval` of a robot dataset) the robot model with the
    /// IMU where the samples carry an IMU reading and the one without elsewhere, the
    /// single-motor model otherwise.
    #[arg(long, value_name = "FILE")]
    model: Option<PathBuf>,
    /// LSTM: override the table's mode (window = reset every 100 samples).
    #[arg(long, value_enum)]
    mode: Option<ModeArg>,
    /// LSTM, robot model: the robot's mass with its payload, kg (the model needs it to tell
    /// the robot's own acceleration from a push). `eval` takes each run's mass from the
    /// dataset unless this is given.
    #[arg(long, value_name = "KG")]
    robot_mass_kg: Option<f32>,
    /// Observer: parameter table (.psdob, `trainer identify`); default: the shipped table
    /// identified on drive-sim's default drive, embedded in this binary.
    #[arg(long, value_name = "FILE")]
    dob_params: Option<PathBuf>,
    /// Observer: use the table's friction model or ignore friction.
    #[arg(long, value_enum, default_value = "identified")]
    dob_friction: FrictionArg,
    /// Platform observer: parameter table (.psplat, `trainer identify-platform`); default:
    /// the shipped table identified on drive-sim's robot, embedded in this binary.
    #[arg(long, value_name = "FILE")]
    platform_params: Option<PathBuf>,
}

/// The estimator chosen on the command line, validated before any IPC (one lives per process,
/// so the size difference of the variants does not matter).
#[allow(clippy::large_enum_variant)]
enum Chosen<'b> {
    Lstm(Model<'b>),
    /// The embedded robot models ([`ROBOT_MODELS`], chosen among by [`robot_models`]).
    RobotLstm([Model<'static>; 5]),
    Dob(Dob),
    Platform(PlatformObserver),
}

/// `robot`: the samples come from a robot (picks the embedded robot model when no `--model`).
fn choose<'b>(args: &ModelArgs, robot: bool, bytes: &'b mut Vec<u8>) -> Result<Chosen<'b>> {
    let dob_options = args.dob_params.is_some() || args.dob_friction != FrictionArg::Identified;
    let lstm_options = args.model.is_some() || args.mode.is_some();
    if dob_options && args.estimator != EstimatorArg::Dob {
        bail!("--dob-params and --dob-friction need --estimator dob");
    }
    if lstm_options && args.estimator != EstimatorArg::Lstm {
        bail!("--model and --mode are for --estimator lstm");
    }
    if args.platform_params.is_some() && args.estimator != EstimatorArg::Platform {
        bail!("--platform-params needs --estimator platform");
    }
    if let Some(kg) = args.robot_mass_kg
        && !(kg.is_finite() && kg > 0.0)
    {
        bail!("--robot-mass-kg must be a positive number of kg, not {kg}");
    }
    match args.estimator {
        EstimatorArg::Lstm if robot && args.model.is_none() => {
            let [a, b, c, d, e] = ROBOT_MODELS.map(|(name, table)| {
                validate(
                    args,
                    Path::new(&format!("<embedded robot model {name}>")),
                    table,
                )
            });
            let models = [a?, b?, c?, d?, e?];
            tracing::info!(
                "each publisher session is answered by the embedded robot model trained on the \
                 kinds of drive of its first sample, with the IMU when that sample carries an \
                 IMU reading"
            );
            Ok(Chosen::RobotLstm(models))
        }
        EstimatorArg::Lstm => Ok(Chosen::Lstm(load(args, bytes)?)),
        EstimatorArg::Dob => {
            if args.robot_mass_kg.is_some() {
                bail!("--robot-mass-kg is for a robot estimator (lstm or platform)");
            }
            Ok(Chosen::Dob(dob_from_args(args)?))
        }
        EstimatorArg::Platform => {
            let (source, observer) = match &args.platform_params {
                Some(path) => {
                    let bytes = std::fs::read(path).with_context(|| {
                        format!("cannot read the platform table {}", path.display())
                    })?;
                    (
                        path.display().to_string(),
                        PlatformObserver::from_bytes(&bytes),
                    )
                }
                None => (
                    "<embedded platform table>".to_owned(),
                    PlatformObserver::from_bytes(DEFAULT_PLATFORM),
                ),
            };
            let observer = observer.with_context(|| format!("invalid platform table {source}"))?;
            tracing::info!(table = %source, checksum = format_args!("{:08x}", observer.id()), "platform observer loaded");
            Ok(Chosen::Platform(observer))
        }
    }
}

/// Reads and validates the observer table.
fn dob_from_args(args: &ModelArgs) -> Result<Dob> {
    let source = args
        .dob_params
        .as_deref()
        .map_or(EMBEDDED_DOB_NAME.into(), |p| p.display().to_string());
    let dob = load_dob(args.dob_params.as_deref())?;
    let dob = match args.dob_friction {
        FrictionArg::Identified => dob,
        FrictionArg::Ignored => dob.with_friction(Friction::NONE),
    };
    let p = dob.params();
    tracing::info!(
        table = %source,
        model_id = format_args!("{:08x}", dob.id()),
        time_constant_s = p.time_constant_s,
        linear_nm_per_rad_s = p.friction.linear_nm_per_rad_s,
        quadratic_nm_per_rad_s2 = p.friction.quadratic_nm_per_rad_s2,
        "observer loaded"
    );
    Ok(dob)
}

#[derive(Debug, clap::Args)]
struct RunArgs {
    #[command(flatten)]
    model: ModelArgs,
    #[command(flatten)]
    endpoint: Endpoint,
    /// blocking: sleep until a sample is notified (1 ms fallback poll); busy-poll: spin.
    #[arg(long, value_enum, default_value = "blocking")]
    wait: WaitArg,
    /// Publish a STALE heartbeat after this much silence, ms (and again every such period).
    #[arg(long, default_value_t = 50)]
    stale_ms: u64,
    /// Blocking mode: poll the queue after this long without a notification, µs.
    #[arg(long, default_value_t = 1000)]
    fallback_poll_us: u64,
    /// Log the counters at info level every this many seconds (0: never); a period in which
    /// samples were lost adds a warning.
    #[arg(long, default_value_t = 10)]
    stats_s: u64,
    #[command(flatten)]
    realtime: RealtimeArgs,
}

/// Real-time settings of the live loop, applied after start-up (everything allocated);
/// one that is not permitted fails the start, naming the missing privilege.
#[derive(Debug, clap::Args)]
struct RealtimeArgs {
    /// Lock all memory in RAM (mlockall, after touching 256 KiB of stack): no page fault in
    /// the loop. Needs CAP_IPC_LOCK or `ulimit -l unlimited`.
    #[arg(long)]
    lock_memory: bool,
    /// Pin the process to CPU N (e.g. an isolated core).
    #[arg(long, value_name = "N")]
    pin: Option<usize>,
    /// Run with SCHED_FIFO at this priority (1-99; needs CAP_SYS_NICE or an rtprio limit).
    #[arg(long, value_name = "PRIO", value_parser = clap::value_parser!(i32).range(1..=99))]
    fifo: Option<i32>,
}

impl RealtimeArgs {
    fn apply(&self) -> Result<()> {
        use pushsense_shared::realtime;
        if let Some(cpu) = self.pin {
            realtime::pin(cpu).with_context(|| format!("--pin {cpu}"))?;
        }
        if let Some(prio) = self.fifo {
            realtime::fifo(prio).with_context(|| {
                format!("--fifo {prio} (needs CAP_SYS_NICE or an rtprio limit)")
            })?;
        }
        if self.lock_memory {
            realtime::lock_memory()
                .context("--lock-memory (needs CAP_IPC_LOCK or a large enough `ulimit -l`)")?;
        }
        if let Some(active) = realtime::describe(std::process::id()) {
            tracing::info!(%active, "real-time settings");
        }
        Ok(())
    }
}

/// Opens the live loop over `estimator`, applies the real-time settings, runs until a
/// termination signal.
fn serve<E: SampleEstimator>(
    estimator: E,
    options: LiveOptions,
    realtime: &RealtimeArgs,
) -> Result<()> {
    let Some(mut live) = pushsense_shared::ipc::unless_interrupted(Live::open(estimator, options))?
    else {
        tracing::info!("stopped by signal during start-up");
        return Ok(());
    };
    realtime.apply()?;
    live.run()?;
    Ok(())
}

#[derive(Debug, clap::Args)]
struct EvalArgs {
    /// The dataset directory (written by `drive-sim generate`).
    #[arg(long, value_name = "DIR")]
    data: PathBuf,
    #[command(flatten)]
    model: ModelArgs,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// Reads and validates `--model` or the embedded single-motor model (before any IPC); `bytes`
/// keeps the file alive.
fn load<'b>(args: &ModelArgs, bytes: &'b mut Vec<u8>) -> Result<Model<'b>> {
    let Some(path) = &args.model else {
        return validate(args, Path::new("<embedded default model>"), DEFAULT_MODEL);
    };
    *bytes = std::fs::read(path)
        .with_context(|| format!("cannot read the weight table {}", path.display()))?;
    let model = validate(args, path, bytes.as_slice())?;
    use pushsense_shared::weight_table::InputSignal;
    if model.input_signals().iter().any(|s| {
        matches!(
            s,
            InputSignal::ImuAccelX | InputSignal::ImuAccelY | InputSignal::ImuYawRate
        )
    }) {
        tracing::info!(
            table = %path.display(),
            "the model reads the robot's IMU: samples without an IMU reading are answered \
             INVALID_INPUT (for a robot without one: --model models/robot/model.pstable, or \
             no --model)"
        );
    }
    Ok(model)
}

/// Parses `table` (named `source` in errors and logs) and applies `--mode` and the checks of
/// `--robot-mass-kg`.
fn validate<'b>(args: &ModelArgs, source: &Path, table: &'b [u8]) -> Result<Model<'b>> {
    let model = Model::from_bytes(table)
        .with_context(|| format!("invalid weight table {}", source.display()))?;
    let model = match args.mode {
        None => model,
        Some(ModeArg::Streaming) => model.with_mode(Mode::Streaming)?,
        Some(ModeArg::Window) => model.with_mode(Mode::Window {
            len: pushsense_eval::metrics::WINDOW_LEN as u16,
        })?,
    };
    if model.architecture().outputs == 0 {
        bail!("the weight table {} has no output", source.display());
    }
    use pushsense_shared::weight_table::InputSignal;
    let needs_mass = model.input_signals().contains(&InputSignal::RobotMass);
    if !needs_mass && args.robot_mass_kg.is_some() {
        bail!(
            "--robot-mass-kg is for a robot model; {} does not read the mass",
            source.display()
        );
    }
    tracing::info!(
        table = %source.display(),
        checksum = format_args!("{:08x}", model.checksum()),
        mode = ?model.architecture().mode,
        dataset = model.provenance().dataset_id,
        drive_motors = DriveKinds::names(model.trained_drives().drive),
        steer_motors = DriveKinds::names(model.trained_drives().steer),
        "model loaded"
    );
    Ok(model)
}

/// The fixed-point kernel for this CPU, logged.
fn kernel() -> Kernel {
    let kernel = Kernel::detect();
    tracing::info!(kernel = kernel.name(), "fixed-point kernel selected");
    kernel
}

/// The LSTM estimator over `model`, given the robot's mass if it reads one.
fn lstm<'b>(model: Model<'b>, kernel: Kernel, mass_kg: Option<f32>) -> Result<Estimator<'b>> {
    let estimator = Estimator::new(model, kernel);
    match mass_kg {
        Some(kg) => Ok(estimator.with_robot_mass(kg)),
        None if estimator.needs_robot_mass() => {
            bail!("this robot model needs the robot's mass: --robot-mass-kg KG")
        }
        None => Ok(estimator),
    }
}

fn main() -> Result<()> {
    pushsense_shared::logging::init("info");
    let cli = Cli::parse();
    let mut bytes = Vec::new();
    match cli.command {
        Command::Run(args) => {
            let robot = args.model.robot_mass_kg.is_some();
            let chosen = choose(&args.model, robot, &mut bytes)?;
            let options = LiveOptions {
                domain: args.endpoint.domain,
                drive: args.endpoint.drive,
                wait: args.wait.into(),
                stale_after: Duration::from_millis(args.stale_ms.max(1)),
                fallback_poll: Duration::from_micros(args.fallback_poll_us.max(1)),
                stats_every: Duration::from_secs(args.stats_s),
            };
            let mass = args.model.robot_mass_kg;
            match chosen {
                Chosen::Lstm(model) => {
                    serve(lstm(model, kernel(), mass)?, options, &args.realtime)?;
                }
                Chosen::RobotLstm(models) => {
                    let kernel = kernel();
                    let [a, b, c, d, e] = models.map(|m| lstm(m, kernel, mass));
                    serve(robot_models([a?, b?, c?, d?, e?]), options, &args.realtime)?;
                }
                Chosen::Dob(dob) => serve(dob, options, &args.realtime)?,
                Chosen::Platform(observer) => {
                    let Some(kg) = args.model.robot_mass_kg else {
                        bail!("the platform observer needs the robot's mass: --robot-mass-kg KG");
                    };
                    serve(observer.with_robot_mass(kg), options, &args.realtime)?;
                }
            }
        }
        Command::Eval(args) => {
            let robot = pushsense_shared::dataset::manifest(&args.data)?
                .robot
                .is_some();
            let chosen = choose(&args.model, robot, &mut bytes)?;
            let evaluation = match (chosen, robot) {
                (Chosen::Lstm(model), false) => evaluate_model(model, &Dataset::open(&args.data)?),
                (Chosen::Lstm(model), true) => evaluate_robot_model(
                    model,
                    &RobotDataset::open(&args.data)?,
                    args.model.robot_mass_kg,
                ),
                // Only chosen for a robot dataset.
                (Chosen::RobotLstm(models), _) => evaluate_robot_models(
                    models,
                    &RobotDataset::open(&args.data)?,
                    args.model.robot_mass_kg,
                ),
                (Chosen::Dob(dob), false) => evaluate_dob(&dob, &Dataset::open(&args.data)?),
                (Chosen::Dob(_), true) => bail!(
                    "the disturbance observer estimates one motor's force; {} is a robot dataset",
                    args.data.display()
                ),
                (Chosen::Platform(observer), true) => evaluate_platform(
                    &observer,
                    &RobotDataset::open(&args.data)?,
                    args.model.robot_mass_kg,
                ),
                (Chosen::Platform(_), false) => bail!(
                    "the platform observer estimates a robot's push; {} is a single-motor dataset",
                    args.data.display()
                ),
            };
            let m = evaluation
                .with_context(|| format!("evaluating on {}", args.data.display()))?
                .metrics;
            if args.json {
                println!("{}", serde_json::to_string(&m)?);
            } else {
                for (name, value) in m.rows() {
                    println!("{name:<28} {value}");
                }
            }
        }
    }
    Ok(())
}
