//! `trainer identify`.

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use clap::Args;
use pushsense_shared::cli::named;
use tracing::info;
use trainer::identify::Term;

use crate::threads;

/// Identify the disturbance observer's friction by least squares over push-free runs —
/// simulated from a scenario, or the runs of existing datasets (`--data`) — and write its
/// parameter table (.psdob) and, at the same path with the extension .json, the fit's details.
#[derive(Args, Debug)]
pub struct IdentifyArgs {
    /// The table to write (e.g. models/dob/default.psdob).
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// Push-free drive-sim scenario (default: models/dob/identify.toml, embedded).
    #[arg(long, value_name = "FILE", conflicts_with = "data")]
    scenario: Option<PathBuf>,
    /// Runs to simulate (default: the scenario's `runs`).
    #[arg(long, conflicts_with = "data")]
    runs: Option<usize>,
    /// Fit on every run of these push-free single-motor datasets instead of simulating (one
    /// drive and sample rate; each manifest's scenario text gives the drive's K_t and J).
    #[arg(long, value_name = "DIR", num_args = 1..)]
    data: Vec<PathBuf>,
    /// Terms to fit; the inertia is taken from the drive parameters unless fitted.
    #[arg(
        long,
        value_parser = named::<Term>(Term::NAMES),
        value_delimiter = ',',
        default_values_t = trainer::identify::DEFAULT_TERMS
    )]
    terms: Vec<trainer::identify::Term>,
    /// Observer low-pass time constant, ms.
    #[arg(long, default_value_t = trainer::identify::DEFAULT_TIME_CONSTANT_S * 1e3)]
    time_constant_ms: f64,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
}

/// Runs the subcommand.
pub fn run(args: IdentifyArgs) -> Result<()> {
    let IdentifyArgs {
        out,
        scenario,
        runs,
        data,
        terms,
        time_constant_ms,
        threads,
    } = args;
    if !(time_constant_ms.is_finite() && time_constant_ms > 0.0) {
        bail!("--time-constant-ms must be a positive number, got {time_constant_ms}");
    }
    crate::check_out_dir(&out)?;
    let id = if data.is_empty() {
        use trainer::identify::{DEFAULT_SCENARIO, identify_scenario};
        let scenario = match &scenario {
            Some(path) => drive_sim::Scenario::load(path)?,
            None => {
                drive_sim::Scenario::parse(DEFAULT_SCENARIO, Path::new("models/dob/identify.toml"))?
            }
        };
        let runs = runs.unwrap_or(scenario.file.runs);
        identify_scenario(&scenario, runs, self::threads(threads), &terms)?
    } else {
        trainer::identify::identify_datasets(&data, &terms)?
    };
    write(out, &id, time_constant_ms)
}

fn write(out: PathBuf, id: &trainer::identify::Identified, time_constant_ms: f64) -> Result<()> {
    let tool = concat!("trainer identify ", env!("CARGO_PKG_VERSION"));
    let bytes = id.table(time_constant_ms * 1e-3, tool)?;
    let json = crate::write_table_and_details(&out, &bytes, id)?;
    for term in &id.pinned_at_zero {
        tracing::warn!(
            %term,
            "held at 0 by the non-negative fit (its unconstrained optimum was negative: these \
             runs cannot tell it from zero, or another term absorbs it)"
        );
    }
    info!(
        linear_nm_per_rad_s = id.linear_nm_per_rad_s,
        quadratic_nm_per_rad_s2 = id.quadratic_nm_per_rad_s2,
        coulomb_nm = id.coulomb_nm,
        inertia_kg_m2 = id.inertia_kg_m2,
        residual_rms_nm = id.residual_rms_nm,
        condition_number = id.condition_number,
        samples = id.samples,
        "identified; wrote {} and {}",
        out.display(),
        json.display()
    );
    Ok(())
}
