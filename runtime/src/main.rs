//! `pushsense-runtime`: live push-force estimates over iceoryx2 (`run`) and offline scoring of
//! a weight table on a drive-sim dataset (`eval`).

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};

use pushsense_runtime::process::live::{Live, LiveOptions, WaitMode};
use pushsense_runtime::process::{DEFAULT_MODEL, eval};
use pushsense_runtime::{Estimator, Kernel, Model};
use pushsense_shared::DriveId;
use pushsense_shared::weight_table::Mode;

/// pushsense runtime: estimates the external push force on a wheel from its drive's samples
/// with the fixed-point LSTM.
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
    /// Run the fixed-point core over a drive-sim dataset and print the accuracy metrics.
    Eval(EvalArgs),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum ModeArg {
    /// State carried over; an estimate per sample.
    Streaming,
    /// State reset every 100 samples; the window's last estimate is its force.
    Window,
}

#[derive(Debug, clap::Args)]
struct ModelArgs {
    /// Weight table (.pstable); default: the shipped model embedded in this binary.
    #[arg(long, value_name = "FILE")]
    model: Option<PathBuf>,
    /// Override the table's mode (window = reset every 100 samples).
    #[arg(long, value_enum)]
    mode: Option<ModeArg>,
}

#[derive(Debug, clap::Args)]
struct RunArgs {
    #[command(flatten)]
    model: ModelArgs,
    /// iceoryx2 domain (separates parallel instances and tests).
    #[arg(long, default_value = pushsense_shared::ipc::DEFAULT_DOMAIN)]
    domain: String,
    /// Drive id used in the service names.
    #[arg(long, default_value = DriveId::DEFAULT)]
    drive: DriveId,
    /// blocking: sleep until a sample is notified (1 ms fallback poll); busy-poll: spin.
    #[arg(long, value_enum, default_value = "blocking")]
    wait: WaitMode,
    /// Publish a STALE heartbeat after this much silence, ms (and again every such period).
    #[arg(long, default_value_t = 50)]
    stale_ms: u64,
    /// Blocking mode: poll the queue after this long without a notification, µs.
    #[arg(long, default_value_t = 1000)]
    fallback_poll_us: u64,
    /// Log the counters at info level every this many seconds (0: never).
    #[arg(long, default_value_t = 10)]
    stats_s: u64,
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

/// Reads and validates the table (before any IPC); `bytes` keeps the file alive.
fn load<'b>(args: &ModelArgs, bytes: &'b mut Vec<u8>) -> Result<Model<'b>> {
    let (source, table): (&Path, &'b [u8]) = match &args.model {
        Some(path) => {
            *bytes = std::fs::read(path)
                .with_context(|| format!("cannot read the weight table {}", path.display()))?;
            (path, bytes.as_slice())
        }
        None => (Path::new("<embedded default model>"), DEFAULT_MODEL),
    };
    let model = Model::from_bytes(table)
        .with_context(|| format!("invalid weight table {}", source.display()))?;
    let model = match args.mode {
        None => model,
        Some(ModeArg::Streaming) => model.with_mode(Mode::Streaming)?,
        Some(ModeArg::Window) => model.with_mode(Mode::Window {
            len: pushsense_shared::metrics::WINDOW_LEN as u16,
        })?,
    };
    if model.architecture().outputs == 0 {
        bail!("the weight table {} has no output", source.display());
    }
    tracing::info!(
        table = %source.display(),
        checksum = format_args!("{:08x}", model.checksum()),
        mode = ?model.architecture().mode,
        dataset = model.provenance().dataset_id,
        "model loaded"
    );
    Ok(model)
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let mut bytes = Vec::new();
    match cli.command {
        Command::Run(args) => {
            let model = load(&args.model, &mut bytes)?;
            let options = LiveOptions {
                domain: args.domain,
                drive: args.drive,
                wait: args.wait,
                stale_after: Duration::from_millis(args.stale_ms.max(1)),
                fallback_poll: Duration::from_micros(args.fallback_poll_us.max(1)),
                stats_every: Duration::from_secs(args.stats_s),
            };
            let mut live = Live::open(Estimator::new(model, Kernel::detect()), options)?;
            live.run()?;
        }
        Command::Eval(args) => {
            let model = load(&args.model, &mut bytes)?;
            let m = eval::evaluate_dir(model, &args.data)
                .with_context(|| format!("evaluating on {}", args.data.display()))?;
            if args.json {
                println!("{}", eval::metrics_json(&m));
            } else {
                let opt = |v: Option<f64>| v.map_or("n/a".to_owned(), |v| format!("{v:.3}"));
                println!("runs {}, samples {}", m.runs, m.samples);
                println!("per-sample RMSE       {} N", opt(m.sample_rmse_n));
                println!("window RMSE           {:.3} N", m.window_rmse_n);
                println!("window max |error|    {:.3} N", m.window_max_abs_error_n);
                println!("windows within 20 N   {:.4}", m.windows_within_20n);
                println!("normalised window MSE {:.5}", m.normalised_window_mse);
                println!(
                    "false-alarm rate      {:.5} ({} of {} quiet samples)",
                    m.false_alarm_rate, m.false_alarms, m.quiet_samples
                );
                println!(
                    "detection latency p50 {} ms ({} pushes, {} missed)",
                    opt(m.latency_p50_ms),
                    m.pushes,
                    m.missed_pushes
                );
            }
        }
    }
    Ok(())
}
