//! `pushsense-bridge`: publishes samples from real drives (SocketCAN: ODrive, VESC) and from
//! recordings (CSV, `candump -l` logs, drive-sim datasets) on the same iceoryx2 services as
//! drive-sim.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::parser::ValueSource;
use clap::{ArgMatches, Args, CommandFactory, FromArgMatches, Parser, Subcommand, ValueEnum};
use pushsense_bridge::can::{self, Bus, CandumpClock, Drive, FrameReader};
use pushsense_bridge::candump::{CandumpFrames, CandumpSource};
use pushsense_bridge::csv::{
    ColumnSpec, CsvOptions, CsvSource, CurrentUnit, ForceUnit, SpeedUnit, TimeBase, TimeUnit,
    VoltageUnit,
};
use pushsense_bridge::decode::Protocol;
use pushsense_bridge::replay::{self, DatasetSource, Output, ReplayOptions, TickSource};
use pushsense_bridge::report::Report;
use pushsense_bridge::resample::{DEFAULT_FAULT_STALE_MS, DEFAULT_STALE_MS, Resampler};
use pushsense_bridge::robot::{Robot, RobotBus, RobotWithSensors};
use pushsense_bridge::signal::{Negate, Signal, SignalSet};
use pushsense_bridge::timeline::Grid;
use pushsense_shared::cli::{Endpoint, named};
use pushsense_shared::dataset::Dataset;
use pushsense_shared::motor_flags;
use pushsense_shared::pace::Pace;

/// pushsense bridge: real drives and recorded logs onto the runtime's sample service
/// (pushsense/<drive>/samples, and …/truth for logs with a force sensor).
#[derive(Debug, Parser)]
#[command(
    version,
    after_help = "Examples:\n  \
    pushsense-bridge replay run.csv --time-col t_s --time-unit s --force-col load_cell_n\n  \
    pushsense-bridge replay run.csv --rate 1000 --current-col ibus --current-unit mA\n  \
    pushsense-bridge replay data/case6 --run 3 --pace max\n  \
    pushsense-bridge can --iface can0 --protocol odrive --node 3\n  \
    pushsense-bridge can --candump drive.log --protocol vesc --node 26 --pole-pairs 7\n  \
    pushsense-bridge can --iface can0 --robot bridge/config/robot.toml\n\n\
    Signal mapping, units and what to check on a real drive: bridge/README.md"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Replay a CSV log or a drive-sim dataset directory.
    Replay(ReplayArgs),
    /// Read a drive over SocketCAN (--iface) or replay a `candump -l` log (--candump).
    Can(CanArgs),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Format {
    /// A CSV file with a header row.
    Csv,
    /// A drive-sim dataset directory (manifest.json, inputs.npy, truth.npy).
    Dataset,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum ProtocolArg {
    /// ODrive CANSimple (11-bit ids, node << 5 | cmd).
    Odrive,
    /// VESC status messages (29-bit ids, packet << 8 | controller id).
    Vesc,
}

/// Where and how to publish (every subcommand).
#[derive(Debug, Args)]
struct PublishArgs {
    #[command(flatten)]
    endpoint: Endpoint,
    /// Sample grid rate, Hz (the model's rate; datasets use their own).
    #[arg(long, default_value_t = 1000.0)]
    sample_rate: f64,
    /// A signal not refreshed within this many ms is stale: NaN and the STALE flag.
    #[arg(long, default_value_t = DEFAULT_STALE_MS)]
    stale_ms: u64,
    /// Negate these signals (repeat or comma-separate), to match the model's sign
    /// convention.
    #[arg(long, value_parser = named::<Signal>(Signal::NAMES), value_delimiter = ',')]
    negate: Vec<Signal>,
    /// Wait for this many subscribers on the samples (and truth) service before the first
    /// sample.
    #[arg(long, default_value_t = 0)]
    wait_subscribers: usize,
    /// Stay alive this long after the last sample so subscribers can drain their queues, ms.
    #[arg(long, default_value_t = 200)]
    linger_ms: u64,
    /// A tick published later than this after its deadline counts as late, µs.
    #[arg(long, default_value_t = 200)]
    late_us: u64,
    /// Log the counters at info level every this many seconds (0: never).
    #[arg(long, default_value_t = 10)]
    stats_s: u64,
    /// Print the final report as JSON on stdout.
    #[arg(long)]
    json: bool,
}

/// Pacing and looping of a recording.
#[derive(Debug, Args)]
struct PaceArgs {
    /// realtime: one sample per period; max: as fast as possible (a recording for an offline
    /// consumer: a live runtime cannot keep up and loses samples, and the bridge warns).
    #[arg(long, value_parser = named::<Pace>(Pace::NAMES), default_value = "realtime")]
    pace: Pace,
    /// Start over at the end until stopped (sequence numbers keep rising).
    #[arg(long = "loop")]
    repeat: bool,
}

/// Writing a log as a dataset instead of publishing it (CSV replays and candump logs).
#[derive(Debug, Args)]
struct DatasetArgs {
    /// Write the log as a dataset (inputs.npy, truth.npy, manifest.json) for the trainer
    /// instead of publishing it — the same decoding, grid and staleness rules, as fast as it
    /// reads; runs of --run-s clean consecutive samples (a stale or silent stretch ends a run,
    /// which is dropped and counted). Needs a --force-col, or --push-free.
    #[arg(long, value_name = "DIR")]
    to_dataset: Option<PathBuf>,
    /// With --to-dataset: the length of each run, s.
    #[arg(long, default_value_t = 10.0, requires = "to_dataset")]
    run_s: f64,
    /// With --to-dataset: nobody pushed during the log; every sample's truth is 0 N (for
    /// `trainer identify --data`, which needs push-free runs and no force sensor).
    #[arg(long, requires = "to_dataset")]
    push_free: bool,
    /// With --to-dataset: a drive-sim scenario file describing the drive (its `[drive]`),
    /// stored as the manifest's scenario_toml (`trainer identify --data` takes K_t and J
    /// from it).
    #[arg(long, value_name = "FILE", requires = "to_dataset")]
    drive_description: Option<PathBuf>,
}

#[derive(Debug, Args)]
struct ReplayArgs {
    /// The CSV file or the dataset directory.
    file: PathBuf,
    /// The format (default: dataset for a directory, csv for a file).
    #[arg(long, value_enum)]
    format: Option<Format>,
    /// CSV: DC-link current column.
    #[arg(long, value_name = "NAME")]
    current_col: Option<String>,
    /// CSV: DC-link voltage column.
    #[arg(long, value_name = "NAME")]
    voltage_col: Option<String>,
    /// CSV: rotor speed column.
    #[arg(long, value_name = "NAME")]
    speed_col: Option<String>,
    /// CSV: motor (torque-producing) current column.
    #[arg(long, value_name = "NAME")]
    motor_current_col: Option<String>,
    /// CSV: force sensor column, published on the truth service.
    #[arg(long, value_name = "NAME")]
    force_col: Option<String>,
    /// CSV: timestamp column (any origin, non-decreasing).
    #[arg(long, value_name = "NAME", conflicts_with = "rate")]
    time_col: Option<String>,
    /// CSV: unit of the timestamp column.
    #[arg(long, value_parser = named::<TimeUnit>(TimeUnit::NAMES), default_value = "s")]
    time_unit: TimeUnit,
    /// CSV: rows are at this fixed rate, Hz (instead of a time column).
    #[arg(long, value_name = "HZ")]
    rate: Option<f64>,
    /// CSV: unit of both current columns.
    #[arg(long, value_parser = named::<CurrentUnit>(CurrentUnit::NAMES), default_value = "A")]
    current_unit: CurrentUnit,
    /// CSV: unit of the voltage column.
    #[arg(long, value_parser = named::<VoltageUnit>(VoltageUnit::NAMES), default_value = "V")]
    voltage_unit: VoltageUnit,
    /// CSV: unit of the speed column (rotor, not wheel, speed); erpm (electrical rpm, VESC
    /// Tool logs) needs --pole-pairs.
    #[arg(long, value_parser = named::<SpeedUnit>(SpeedUnit::NAMES), default_value = "rpm")]
    speed_unit: SpeedUnit,
    /// CSV: the motor's pole pairs, for --speed-unit erpm (mechanical rpm = erpm / pole
    /// pairs).
    #[arg(long)]
    pole_pairs: Option<f64>,
    /// CSV: unit of the force column.
    #[arg(long, value_parser = named::<ForceUnit>(ForceUnit::NAMES), default_value = "N")]
    force_unit: ForceUnit,
    /// CSV: field separator.
    #[arg(long, default_value_t = ',')]
    delimiter: char,
    /// CSV: the log is of a field-oriented drive (ODrive, VESC: Iq, a battery bus), not a
    /// six-step one: its samples are flagged FIELD_ORIENTED, so a model trained on the
    /// other kind flags its estimates OUT_OF_RANGE.
    #[arg(long)]
    field_oriented: bool,
    /// Dataset: replay only this run (default: every run in order).
    #[arg(long)]
    run: Option<usize>,
    #[command(flatten)]
    dataset: DatasetArgs,
    #[command(flatten)]
    pace: PaceArgs,
    #[command(flatten)]
    publish: PublishArgs,
}

#[derive(Debug, Args)]
#[command(group(clap::ArgGroup::new("input").required(true).multiple(true).args(["iface", "candump"])))]
struct CanArgs {
    /// SocketCAN interface to read live (e.g. can0); with --candump: only replay the log's
    /// frames of this interface.
    #[arg(long)]
    iface: Option<String>,
    /// Replay a `candump -l` log instead of reading a live interface.
    #[arg(long, value_name = "FILE")]
    candump: Option<PathBuf>,
    /// A swerve robot's motors on the bus instead of one drive: a TOML file with each
    /// module's drive and steer motor (bridge/config/robot.toml). Publishes robot samples;
    /// a --candump log replays in real time.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["protocol", "node", "pole_pairs", "signals"])]
    robot: Option<PathBuf>,
    /// With --robot: put the robot's IMU into its samples, the latest reading on
    /// pushsense/<drive>/imu (pushsense-ros2 --imu-in forwards a ROS sensor_msgs/Imu topic
    /// there) no older than --imu-stale-ms, else none (a model that reads the IMU then
    /// answers INVALID_INPUT). The first sample waits for the first reading.
    #[arg(long)]
    imu: bool,
    /// With --imu: a reading older than this many ms is not put into a sample.
    #[arg(long, default_value_t = DEFAULT_STALE_MS)]
    imu_stale_ms: u64,
    /// With --robot: publish a force sensor's readings as the samples' truth (the push while
    /// one robot carries a load cell or F/T sensor, for `pushsense record`): the latest on
    /// pushsense/<drive>/force_sensor (pushsense-ros2 --force-sensor-in forwards a ROS
    /// WrenchStamped there) no older than --force-sensor-stale-ms, else no truth. The first
    /// sample waits for the first reading.
    #[arg(long)]
    force_sensor: bool,
    /// With --force-sensor: a reading older than this many ms is no sample's truth.
    #[arg(long, default_value_t = DEFAULT_STALE_MS)]
    force_sensor_stale_ms: u64,
    /// The drive's protocol.
    #[arg(long, value_enum, required_unless_present = "robot")]
    protocol: Option<ProtocolArg>,
    /// The drive's node: ODrive axis can_node_id (0-63) or VESC controller_id (0-255).
    #[arg(long, required_unless_present = "robot")]
    node: Option<u32>,
    /// VESC: motor pole pairs (mechanical rpm = ERPM / pole pairs).
    #[arg(long)]
    pole_pairs: Option<f32>,
    /// The signals the drive sends (others are published as NaN and never make a sample
    /// stale).
    #[arg(
        long,
        value_parser = named::<Signal>(Signal::NAMES),
        value_delimiter = ',',
        default_value = "dc-current,dc-voltage,speed,motor-current"
    )]
    signals: Vec<Signal>,
    /// A drive fault state (ODrive heartbeat) older than this many ms is unknown: the STALE
    /// flag, not DRIVE_FAULT.
    #[arg(long, default_value_t = DEFAULT_FAULT_STALE_MS)]
    fault_stale_ms: u64,
    #[command(flatten)]
    dataset: DatasetArgs,
    #[command(flatten)]
    pace: PaceArgs,
    #[command(flatten)]
    publish: PublishArgs,
}

impl PublishArgs {
    fn period_ns(&self) -> Result<u64> {
        if !(self.sample_rate.is_finite() && self.sample_rate > 0.0) {
            bail!(
                "--sample-rate {} must be a positive number",
                self.sample_rate
            );
        }
        Ok((1e9 / self.sample_rate).round() as u64)
    }

    fn negate(&self) -> Negate {
        Negate(SignalSet::of(&self.negate))
    }

    fn stale_ns(&self) -> u64 {
        self.stale_ms * 1_000_000
    }

    fn replay_options(&self, pace: &PaceArgs, period_ns: u64) -> ReplayOptions {
        ReplayOptions {
            pace: pace.pace,
            period_ns,
            repeat: pace.repeat,
            wait_subscribers: self.wait_subscribers,
            linger: Duration::from_millis(self.linger_ms),
            late_ns: self.late_us * 1000,
            stats_every: Duration::from_secs(self.stats_s),
        }
    }

    fn open(&self, with_truth: bool) -> Result<Output> {
        Ok(Output::open(
            &self.endpoint.domain,
            &self.endpoint.drive,
            with_truth,
        )?)
    }

    fn finish(&self, report: &Report) -> Result<()> {
        report.log(if report.stopped_by_signal {
            "stopped by signal"
        } else {
            "done"
        });
        if report.published == 0 && !report.stopped_by_signal {
            tracing::warn!("no sample was published: every signal was stale or absent");
        }
        if let Some(c) = &report.can {
            if c.frames.decoded == 0 && c.frames.unknown_id > 0 {
                tracing::warn!(
                    unknown_id = c.frames.unknown_id,
                    "no frame carried a signal of the configured node: check --protocol and --node"
                );
            }
            if c.frames.frames == 0 && c.other_interface > 0 {
                tracing::warn!(
                    other_interface = c.other_interface,
                    "every frame was on another interface than --iface"
                );
            }
        }
        if self.json {
            println!("{}", serde_json::to_string(report)?);
        }
        Ok(())
    }
}

fn column(
    signal: Signal,
    given: &Option<String>,
    default: Option<&str>,
    scale: f64,
) -> Option<ColumnSpec> {
    let (name, required) = match (given, default) {
        (Some(name), _) => (name.clone(), true),
        (None, Some(name)) => (name.to_owned(), false),
        (None, None) => return None,
    };
    Some(ColumnSpec {
        signal,
        name,
        scale,
        required,
    })
}

/// The `replay` flags a dataset replay has no use for: a dataset has its own rate, is on its
/// own grid (nothing to hold or go stale) and its own columns and units. (`--negate` has its
/// own message.)
const CSV_ONLY_FLAGS: [&str; 16] = [
    "sample_rate",
    "stale_ms",
    "current_col",
    "voltage_col",
    "speed_col",
    "motor_current_col",
    "force_col",
    "time_col",
    "time_unit",
    "rate",
    "current_unit",
    "voltage_unit",
    "speed_unit",
    "pole_pairs",
    "force_unit",
    "delimiter",
];

/// The [`CSV_ONLY_FLAGS`] given on the command line of `replay` (`matches`), as `--flag`s.
fn csv_only_flags_given(matches: &ArgMatches) -> Vec<String> {
    CSV_ONLY_FLAGS
        .iter()
        .filter(|id| matches.value_source(id) == Some(ValueSource::CommandLine))
        .map(|id| format!("--{}", id.replace('_', "-")))
        .collect()
}

fn replay(args: ReplayArgs, matches: &ArgMatches) -> Result<()> {
    let format = args.format.unwrap_or(if args.file.is_dir() {
        Format::Dataset
    } else {
        Format::Csv
    });
    let p = &args.publish;
    let (mut source, period_ns, with_truth): (Box<dyn TickSource>, u64, bool) = match format {
        Format::Dataset => {
            if !p.negate.is_empty() {
                bail!(
                    "--negate is for CSV and CAN sources: a dataset is in the model's convention"
                );
            }
            let refused = csv_only_flags_given(matches);
            if !refused.is_empty() {
                bail!(
                    "{}: not for a dataset replay, which has its own sample rate, grid, \
                     columns and units",
                    refused.join(", ")
                );
            }
            let dataset = Dataset::open(&args.file)?;
            tracing::info!(
                dir = %args.file.display(),
                runs = dataset.manifest.runs,
                samples_per_run = dataset.manifest.samples_per_run,
                rate_hz = dataset.manifest.sample_rate_hz,
                "dataset opened"
            );
            let source = DatasetSource::new(dataset, args.run)?;
            let period = source.period_ns();
            (Box::new(source), period, true)
        }
        Format::Csv => {
            let time = match (&args.time_col, args.rate) {
                (Some(name), None) => TimeBase::Column {
                    name: name.clone(),
                    unit: args.time_unit,
                },
                (None, Some(hz)) => TimeBase::Rate(hz),
                _ => bail!("a CSV replay needs --time-col NAME or --rate HZ"),
            };
            let current = args.current_unit.scale();
            let columns = [
                column(
                    Signal::DcCurrent,
                    &args.current_col,
                    Some(Signal::DcCurrent.field()),
                    current,
                ),
                column(
                    Signal::DcVoltage,
                    &args.voltage_col,
                    Some(Signal::DcVoltage.field()),
                    args.voltage_unit.scale(),
                ),
                column(
                    Signal::Speed,
                    &args.speed_col,
                    Some(Signal::Speed.field()),
                    args.speed_unit.scale(args.pole_pairs)?,
                ),
                column(
                    Signal::MotorCurrent,
                    &args.motor_current_col,
                    Some(Signal::MotorCurrent.field()),
                    current,
                ),
                column(
                    Signal::Force,
                    &args.force_col,
                    None,
                    args.force_unit.scale(),
                ),
            ]
            .into_iter()
            .flatten()
            .collect();
            let mut csv = CsvSource::open(
                &args.file,
                CsvOptions {
                    columns,
                    time,
                    delimiter: args.delimiter,
                    negate: p.negate(),
                },
            )?;
            let rows = csv.check_all()?;
            tracing::info!(file = %args.file.display(), rows, "CSV checked");
            let provided: Vec<Signal> = csv.provided().map(|(s, _)| s).collect();
            for (signal, name) in csv.provided() {
                tracing::info!(column = name, signal = %signal, "column mapped");
            }
            let with_truth = provided.contains(&Signal::Force);
            let period = p.period_ns()?;
            let kind = if args.field_oriented {
                motor_flags::FIELD_ORIENTED
            } else {
                0
            };
            let resampler = Resampler::new(
                SignalSet::of(&provided),
                p.stale_ns(),
                motor_flags::REPLAYED | kind,
            );
            (
                Box::new(Grid::new(csv, resampler, period)),
                period,
                with_truth,
            )
        }
    };
    if args.dataset.to_dataset.is_some() {
        if format != Format::Csv {
            bail!("--to-dataset is for CSV and candump logs; this is a dataset already");
        }
        return args
            .dataset
            .write(source.as_mut(), &args.file, period_ns, with_truth, p.json);
    }
    let mut out = p.open(with_truth)?;
    let report = replay::run(
        source.as_mut(),
        &mut out,
        &p.replay_options(&args.pace, period_ns),
    )?;
    p.finish(&report)
}

impl DatasetArgs {
    /// `--to-dataset`: the log's grid cut into runs and written as a dataset; `has_force`:
    /// the log has a force column.
    fn write(
        &self,
        source: &mut dyn TickSource,
        log: &std::path::Path,
        period_ns: u64,
        has_force: bool,
        json: bool,
    ) -> Result<()> {
        let dir = self.to_dataset.as_ref().context("--to-dataset given")?;
        if has_force == self.push_free {
            bail!(if has_force {
                "--push-free contradicts the log's force column"
            } else {
                "--to-dataset needs the labels: a CSV --force-col, or --push-free for a log \
                 nobody pushed during"
            });
        }
        let rate = 1e9 / period_ns as f64;
        let Some(per_run) = pushsense_shared::recording::samples_per_run(self.run_s, rate) else {
            bail!(
                "--run-s {} at {rate} Hz is not a run of at least one sample",
                self.run_s
            );
        };
        let drive = match &self.drive_description {
            Some(path) => std::fs::read_to_string(path)
                .with_context(|| format!("--drive-description {}", path.display()))?,
            None => String::new(),
        };
        // Taken before the log is read (an existing directory is refused at once), removed
        // if nothing is written.
        let writer = pushsense_shared::dataset::DatasetWriter::begin(dir)?;
        let assumed = self.push_free.then(|| pushsense_shared::Truth::force(0.0));
        let (inputs, truth, flags, cut) = replay::cut_into_runs(source, per_run, assumed)?;
        if cut.runs == 0 {
            bail!(
                "no run of {per_run} consecutive samples in {} ({cut:?}); nothing written",
                log.display()
            );
        }
        let generator = format!(
            "pushsense-bridge {} --to-dataset of {}{}",
            env!("CARGO_PKG_VERSION"),
            log.display(),
            if self.push_free { " (push-free)" } else { "" }
        );
        let recording = pushsense_shared::recording::Recording {
            generator,
            sample_rate_hz: rate,
            runs: cut.runs,
            per_run,
            scenario_toml: drive,
        };
        let manifest = pushsense_shared::recording::recorded_manifest(recording, Vec::new());
        writer.finish(&inputs, &truth, Some(&flags), &manifest)?;
        if json {
            println!("{}", serde_json::to_string(&cut)?);
        }
        tracing::info!(out = %dir.display(), runs = cut.runs, lost = cut.samples_lost,
            flagged = cut.samples_flagged, partial = cut.samples_in_partial_runs,
            "dataset written");
        Ok(())
    }
}

fn can_command(args: CanArgs) -> Result<()> {
    if let Some(file) = &args.robot {
        return robot_command(&args, file);
    }
    if args.imu || args.force_sensor {
        bail!(
            "--imu and --force-sensor are for a robot (--robot FILE); a single drive's force \
             sensor is replayed from a CSV log (--force-col)"
        );
    }
    let (Some(protocol), Some(node)) = (args.protocol, args.node) else {
        bail!("clap requires --protocol and --node without --robot");
    };
    let protocol = match protocol {
        ProtocolArg::Odrive => {
            if args.pole_pairs.is_some() {
                bail!("--pole-pairs is for VESC (ODrive reports mechanical turns/s)");
            }
            Protocol::ODrive { node }
        }
        ProtocolArg::Vesc => Protocol::Vesc {
            node,
            pole_pairs: args
                .pole_pairs
                .context("VESC reports electrical rpm: give the motor's --pole-pairs")?,
        },
    }
    .validate()?;
    let p = &args.publish;
    let period_ns = p.period_ns()?;
    if args.signals.contains(&Signal::Force) {
        bail!("--signals: a drive sends no force; a force sensor is replayed from a CSV log");
    }
    let provided = SignalSet::of(&args.signals);
    let fault_stale_ns = args.fault_stale_ms * 1_000_000;
    match &args.candump {
        Some(path) => {
            let source = CandumpSource::open(path, protocol, p.negate(), args.iface.clone())?;
            // ODrive and VESC are field-oriented drives.
            let flags = motor_flags::REPLAYED | motor_flags::FIELD_ORIENTED;
            let resampler = Resampler::new(provided, p.stale_ns(), flags)
                .with_fault_stale_after(fault_stale_ns);
            let mut grid = Grid::new(source, resampler, period_ns);
            if args.dataset.to_dataset.is_some() {
                return args
                    .dataset
                    .write(&mut grid, path, period_ns, false, p.json);
            }
            let mut out = p.open(false)?;
            let report = replay::run(
                &mut grid,
                &mut out,
                &p.replay_options(&args.pace, period_ns),
            )?;
            p.finish(&report)
        }
        None => {
            let iface = args
                .iface
                .clone()
                .context("clap requires --iface or --candump")?;
            if args.dataset.to_dataset.is_some() {
                bail!(
                    "--to-dataset is for a --candump log; record a live bus with pushsense record"
                );
            }
            if args.pace.pace != Pace::Realtime || args.pace.repeat {
                bail!("--pace and --loop are for --candump replays; a live bus is real time");
            }
            let mut socket = can::open(&iface)?;
            let mut drive = Drive {
                protocol,
                negate: p.negate(),
                resampler: Resampler::new(provided, p.stale_ns(), motor_flags::FIELD_ORIENTED)
                    .with_fault_stale_after(fault_stale_ns),
            };
            let Some(mut out) = open_and_wait(p, false)? else {
                return stopped(p);
            };
            live(&mut socket, &mut drive, &mut out, p, iface, period_ns)
        }
    }
}

/// `can --robot FILE`: a robot's motors, live or from a `candump` log in real time, with the
/// readings of its IMU (`--imu`) and a force sensor (`--force-sensor`) beside them.
fn robot_command(args: &CanArgs, file: &std::path::Path) -> Result<()> {
    let p = &args.publish;
    if !p.negate.is_empty() {
        bail!("--negate: with --robot, each motor's negate is in the robot file");
    }
    if args.dataset.to_dataset.is_some() {
        bail!(
            "--to-dataset is for one drive; record a robot with pushsense record --robot-mass-kg"
        );
    }
    if args.pace.pace != Pace::Realtime || args.pace.repeat {
        bail!(
            "--pace and --loop are for one drive's --candump log; a robot's replays in real time"
        );
    }
    let robot = Robot::load(file)?;
    let period_ns = p.period_ns()?;
    let fault_stale_ns = args.fault_stale_ms * 1_000_000;
    tracing::info!(file = %file.display(), modules = robot.modules(), "robot file read");
    // Each motor's kind (field-oriented or six-step) is the robot file's.
    let flags = match args.candump {
        Some(_) => motor_flags::REPLAYED,
        None => 0,
    };
    let bus = RobotBus::new(&robot, p.stale_ns(), fault_stale_ns, flags);
    let (mut reader, source): (Box<dyn FrameReader>, String) = match &args.candump {
        Some(path) => (
            Box::new(CandumpClock::new(CandumpFrames::open(
                path,
                args.iface.clone(),
            )?)),
            path.display().to_string(),
        ),
        None => {
            let iface = args
                .iface
                .clone()
                .context("clap requires --iface or --candump")?;
            (Box::new(can::open(&iface)?), iface)
        }
    };
    let Some(mut out) = open_and_wait(p, args.force_sensor)? else {
        return stopped(p);
    };
    let stale_ns = |on: bool, ms: u64| on.then_some(ms * 1_000_000);
    let mut bus = RobotWithSensors::new(
        bus,
        &out,
        &p.endpoint.drive,
        stale_ns(args.imu, args.imu_stale_ms),
        stale_ns(args.force_sensor, args.force_sensor_stale_ms),
    )?;
    if !bus.wait_for_first_readings(&out)? {
        return stopped(p);
    }
    live(reader.as_mut(), &mut bus, &mut out, p, source, period_ns)
}

/// The publisher (with truth when `with_truth`), once the subscribers asked for are there;
/// `None` when a signal came first.
fn open_and_wait(p: &PublishArgs, with_truth: bool) -> Result<Option<Output>> {
    let out = p.open(with_truth)?;
    Ok(out
        .publisher
        .wait_for_subscribers(&out.node, p.wait_subscribers)
        .then_some(out))
}

/// The report of a run a signal stopped before its first sample.
fn stopped(p: &PublishArgs) -> Result<()> {
    p.finish(&Report {
        stopped_by_signal: true,
        ..Report::default()
    })
}

/// The live loop over `reader` for `bus`, publishing through `out`.
fn live(
    reader: &mut dyn FrameReader,
    bus: &mut dyn Bus,
    out: &mut Output,
    p: &PublishArgs,
    source: String,
    period_ns: u64,
) -> Result<()> {
    let report = can::run(
        reader,
        bus,
        out,
        &can::LiveCanOptions {
            source,
            period_ns,
            late_ns: p.late_us * 1000,
            stats_every: Duration::from_secs(p.stats_s),
            linger: Duration::from_millis(p.linger_ms),
        },
    )?;
    p.finish(&report)
}

fn main() -> Result<()> {
    pushsense_shared::logging::init("info");
    let matches = Cli::command().get_matches();
    match Cli::from_arg_matches(&matches)?.command {
        Command::Replay(args) => replay(
            args,
            matches
                .subcommand_matches("replay")
                .context("clap parsed the replay subcommand")?,
        ),
        Command::Can(args) => can_command(args),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn given(args: &[&str]) -> Vec<String> {
        let matches = Cli::command()
            .try_get_matches_from(["pushsense-bridge", "replay", "data"].iter().chain(args))
            .unwrap();
        csv_only_flags_given(matches.subcommand_matches("replay").unwrap())
    }

    #[test]
    fn csv_only_flags_are_found_when_given_and_not_by_default() {
        assert!(given(&["--pace", "max", "--run", "1"]).is_empty());
        assert_eq!(
            given(&[
                "--sample-rate",
                "500",
                "--stale-ms",
                "25",
                "--current-unit",
                "A",
                "--force-col",
                "f"
            ]),
            [
                "--sample-rate",
                "--stale-ms",
                "--force-col",
                "--current-unit"
            ]
        );
    }
}
