//! `trainer identify-platform`.

use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::Args;
use tracing::info;
use trainer::platform::identify_platform;

/// Identify the platform observer (tyre-force gains, rolling and viscous resistance, yaw
/// radius of gyration) by least squares over robot datasets whose push is known (push-free,
/// or measured by a force sensor) and write its parameter table (.psplat) and, at the same
/// path with the extension .json, the fit's details.
#[derive(Args, Debug)]
pub struct IdentifyPlatformArgs {
    /// Robot datasets: push-free (drive-sim generate of a robot scenario without pushes) or
    /// with their pushes measured (pushsense record of a robot with a force sensor).
    #[arg(long, required = true, num_args = 1.., value_name = "DIR")]
    data: Vec<PathBuf>,
    /// The table to write (e.g. models/platform/default.psplat).
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// Cut-off of the velocity filter the accelerations come from, Hz.
    #[arg(long, default_value_t = 20.0)]
    velocity_filter_hz: f32,
    /// Cut-off of the filter on the estimate, Hz.
    #[arg(long, default_value_t = 20.0)]
    output_filter_hz: f32,
}

/// Runs the subcommand.
pub fn run(args: IdentifyPlatformArgs) -> Result<()> {
    for (name, hz) in [
        ("--velocity-filter-hz", args.velocity_filter_hz),
        ("--output-filter-hz", args.output_filter_hz),
    ] {
        if !(hz.is_finite() && hz > 0.0) {
            bail!("{name} must be a positive number of Hz, got {hz}");
        }
    }
    crate::check_out_dir(&args.out)?;
    let id = identify_platform(&args.data, args.velocity_filter_hz, args.output_filter_hz)?;
    let names: Vec<String> = args
        .data
        .iter()
        .map(|d| {
            d.file_name()
                .map_or_else(String::new, |n| n.to_string_lossy().into_owned())
        })
        .collect();
    let bytes = id.table(&names.join("+"))?;
    let out = &args.out;
    let p = &id.params;
    let details = serde_json::json!({
        "fit": id,
        "drive_force_n_per_a": p.drive_force_n_per_a,
        "steer_force_n_per_a": p.steer_force_n_per_a,
        "rolling_coefficient": p.rolling_coefficient,
        "viscous_n_s_per_m": p.viscous_n_s_per_m,
        "yaw_gyration_m2": p.yaw_gyration_m2,
        "data": names,
    });
    let json = crate::write_table_and_details(out, &bytes, &details)?;
    info!(
        drive_force_n_per_a = p.drive_force_n_per_a,
        steer_force_n_per_a = p.steer_force_n_per_a,
        rolling_coefficient = p.rolling_coefficient,
        viscous_n_s_per_m = p.viscous_n_s_per_m,
        yaw_gyration_m2 = p.yaw_gyration_m2,
        residual_rms_n = id.residual_rms_n,
        rows = id.rows,
        skipped = ?id.skipped,
        traction_unknown = id.traction_unknown,
        "identified; wrote {} and {}",
        out.display(),
        json.display()
    );
    Ok(())
}
