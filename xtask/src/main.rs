//! `cargo xtask`: the maintenance tasks that write into the repository or build release
//! artefacts, in one discoverable place (`cargo xtask --help`):
//!
//! * `golden`: regenerate the golden vectors of `runtime/core/tests/golden/` (for an intended
//!   change of the arithmetic or of the shipped default model);
//! * `fixtures`: regenerate the bridge's hand-made `candump` fixtures;
//! * `dist`: the Jetson (aarch64, glibc ≤ 2.31) dist build, `scripts/jetson-dist.sh`;
//! * `bench`: run the benchmark programs whose figures BENCHMARKS.md quotes, printing them.
//!
//! Every file is written to a temporary path and renamed, so an interrupted run leaves the
//! committed fixtures whole.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use pushsense_core::{DEFAULT_MODEL, Estimator, Kernel, MAX_INPUTS, Model, inputs_from_sample};
use pushsense_shared::dataset::input_row;
use pushsense_shared::{MotorChannel, MotorSample};

/// pushsense maintenance tasks.
#[derive(Debug, Parser)]
#[command(name = "xtask", bin_name = "cargo xtask")]
struct Cli {
    #[command(subcommand)]
    task: Task,
}

#[derive(Debug, Subcommand)]
enum Task {
    /// Regenerate runtime/core/tests/golden/default-{inputs,outputs}.csv: drive-sim case 5,
    /// runs 0 and 1, plus three edge samples, through the shipped default model (portable
    /// kernel). Only for an intended change of the arithmetic or of models/default.pstable.
    Golden,
    /// Regenerate bridge/tests/fixtures/*.log (python3 make_fixtures.py).
    Fixtures,
    /// The Jetson dist build into dist/aarch64 (scripts/jetson-dist.sh).
    Dist,
    /// Run the benchmark programs quoted in BENCHMARKS.md and print their figures.
    Bench {
        /// Only the estimator step and the simulator throughput (a few minutes).
        #[arg(long)]
        quick: bool,
    },
}

/// The repository root (this crate lives in `xtask/`).
fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map_or_else(|| PathBuf::from("."), Path::to_owned)
}

/// Writes `text` to `path` through a temporary sibling.
fn write_atomic(path: &Path, text: &str) -> Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming to {}", path.display()))?;
    println!("wrote {}", path.display());
    Ok(())
}

/// The header lines `runtime/core/tests/golden.rs` expects.
const INPUTS_HEADER: &str = "seq,dc_current_a,dc_voltage_v,speed_rpm,motor_current_a";
const OUTPUTS_HEADER: &str = "seq,flags,raw_q15_16,force_n";

fn golden() -> Result<()> {
    let scenario = drive_sim::Scenario::case(5)?;
    let mut channels: Vec<MotorChannel> = Vec::new();
    for run in 0..2 {
        let mut sim = scenario.simulation(run)?;
        channels.extend(std::iter::from_fn(|| sim.next_sample()).map(|s| s.channel(0)));
    }
    let last = *channels.last().context("case 5 has samples")?;
    // Beyond ±8σ (saturating quantisation), NaN (refused, state kept), a normal one.
    channels.push(MotorChannel {
        dc_current_a: last.dc_current_a + 1000.0,
        ..last
    });
    channels.push(MotorChannel {
        dc_current_a: f32::NAN,
        ..last
    });
    channels.push(last);

    let mut inputs = format!(
        "# drive-sim case 5, runs 0 and 1, then three edge samples (regenerate: cargo xtask \
         golden)\n{INPUTS_HEADER}\n"
    );
    for (seq, c) in channels.iter().enumerate() {
        let [a, b, s, m] = input_row(c);
        writeln!(inputs, "{seq},{a},{b},{s},{m}")?;
    }

    let model = Model::from_bytes(DEFAULT_MODEL)?;
    let mut outputs = format!(
        "# models/default.pstable (checksum {:08x}) on default-inputs.csv, portable kernel\n\
         {OUTPUTS_HEADER}\n",
        model.checksum()
    );
    let mut estimator = Estimator::new(model, Kernel::Portable);
    let mut x = [0.0; MAX_INPUTS];
    for (seq, c) in channels.iter().enumerate() {
        let sample = MotorSample::single(seq as u64, (seq as u64 + 1) * 1_000_000, *c);
        let e = estimator.push(inputs_from_sample(&sample, model.input_signals(), &mut x));
        writeln!(outputs, "{seq},{},{},{}", e.flags, e.raw[0], e.force_n())?;
    }
    let dir = root().join("runtime/core/tests/golden");
    write_atomic(&dir.join("default-inputs.csv"), &inputs)?;
    write_atomic(&dir.join("default-outputs.csv"), &outputs)?;
    println!(
        "default model {:08x}; check with: cargo test -p pushsense-core --test golden",
        model.checksum()
    );
    Ok(())
}

/// Runs `program args` in `dir`, failing with the command line when it fails.
fn run(dir: &Path, program: &str, args: &[&str]) -> Result<()> {
    let line = format!("{program} {}", args.join(" "));
    println!("\n$ {line}");
    let status = Command::new(program)
        .args(args)
        .current_dir(dir)
        .status()
        .with_context(|| format!("cannot start {program}"))?;
    if !status.success() {
        bail!("`{line}` failed ({status})");
    }
    Ok(())
}

fn bench(quick: bool) -> Result<()> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let root = root();
    let mut benches: Vec<(&str, &str)> =
        vec![("pushsense-core", "step"), ("drive-sim", "throughput")];
    if !quick {
        benches.extend([
            ("pushsense-core", "dob"),
            ("pushsense-bridge", "replay"),
            ("trainer", "train_throughput"),
        ]);
    }
    for (package, name) in benches {
        run(
            &root,
            &cargo,
            &["bench", "-p", package, "--bench", name, "--locked"],
        )?;
    }
    println!(
        "\nBENCHMARKS.md quotes these figures (each crate's BENCHMARKS.md says which). The \
         live latency and the demo are measured separately: tools/BENCHMARKS.md."
    );
    Ok(())
}

fn main() -> Result<()> {
    match Cli::parse().task {
        Task::Golden => golden(),
        Task::Fixtures => run(
            &root().join("bridge/tests/fixtures"),
            "python3",
            &["make_fixtures.py"],
        ),
        Task::Dist => run(&root(), "scripts/jetson-dist.sh", &[]),
        Task::Bench { quick } => bench(quick),
    }
}
