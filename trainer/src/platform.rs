//! Identification of the platform observer ([`pushsense_core::platform`]) by least squares
//! (the reference work's eq. 2) from push-free robot runs: the tyre-force gains k_d, k_s, the
//! rolling and viscous resistance, then the yaw radius of gyration.
//!
//! The observer is linear in these parameters, so every regressor is taken from the observer
//! itself (the same kinematics and the same filters as at run time): with all parameters 0 the
//! observer outputs the filtered m·a (the run's mass m); with one parameter at 1, that output
//! minus its regressor. Without a push the estimate must be 0:
//! `Σ θ_i · (y(e_i) − y(0)) = −y(0)`, over both axes of every usable sample. A sample is not
//! used in its run's first `settle_s`, nor where the tyres slide (`traction_used` ≥ 0.99,
//! where the tyre force is capped and no longer follows the currents). The geometry (module
//! positions, wheel radius, drive gear) comes from the dataset's robot manifest.

use std::fmt;
use std::path::{Path, PathBuf};

use pushsense_core::PlatformObserver;
use pushsense_shared::dataset::{DatasetError, RobotDataset};
use pushsense_shared::platform_table::PlatformParams;
use serde::Serialize;

use crate::identify::LeastSquares;

/// Samples skipped at the start of each run (the filters settle), s.
pub const SETTLE_S: f64 = 0.2;
/// `traction_used` at or above this is sliding: not used.
pub const SLIDING: f32 = 0.99;

/// Why the identification failed.
#[derive(Debug)]
pub enum PlatformIdentifyError {
    /// A dataset is missing or corrupt.
    Dataset {
        /// The directory.
        dir: PathBuf,
        /// The reader's error.
        error: DatasetError,
    },
    /// A geometry parameter is missing from a dataset's robot manifest.
    MissingParameter {
        /// The directory.
        dir: PathBuf,
        /// The parameter.
        name: &'static str,
    },
    /// A dataset has a push (identification needs push-free runs).
    NotPushFree {
        /// The directory.
        dir: PathBuf,
        /// The first run with a push.
        run: usize,
    },
    /// The datasets disagree on the geometry or the sample rate.
    Mismatch {
        /// The directory.
        dir: PathBuf,
        /// What differs.
        what: &'static str,
    },
    /// The least-squares problem is singular (e.g. the robot never moves).
    Singular {
        /// Which fit.
        fit: &'static str,
    },
}

impl fmt::Display for PlatformIdentifyError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PlatformIdentifyError::Dataset { dir, error } => {
                write!(f, "dataset {}: {error}", dir.display())
            }
            PlatformIdentifyError::MissingParameter { dir, name } => write!(
                f,
                "dataset {}: the robot manifest has no parameter {name}",
                dir.display()
            ),
            PlatformIdentifyError::NotPushFree { dir, run } => write!(
                f,
                "dataset {}: run {run} has a push; identification needs push-free runs",
                dir.display()
            ),
            PlatformIdentifyError::Mismatch { dir, what } => write!(
                f,
                "dataset {}: its {what} differs from the first dataset's",
                dir.display()
            ),
            PlatformIdentifyError::Singular { fit } => write!(
                f,
                "the {fit} least-squares problem is singular: the runs do not excite it \
                 (the robot must drive, accelerate and turn)"
            ),
        }
    }
}

impl core::error::Error for PlatformIdentifyError {}

/// The identified parameters and how well they fit.
#[derive(Debug, Clone, Serialize)]
pub struct PlatformIdentified {
    /// The observer's parameters.
    #[serde(skip)]
    pub params: PlatformParams,
    /// Rows of the force fit (two per sample).
    pub rows: usize,
    /// RMS residual of the force fit: the push the observer reads where there is none, N.
    pub residual_rms_n: f64,
    /// Condition number of the force fit.
    pub condition_number: f64,
    /// RMS residual of the yaw fit, N·m.
    pub yaw_residual_rms_nm: f64,
}

/// The fixed part of the parameters from a dataset's manifest.
fn geometry(ds: &RobotDataset, dir: &Path) -> Result<PlatformParams, PlatformIdentifyError> {
    let get = |name: &'static str| -> Result<f32, PlatformIdentifyError> {
        ds.robot()
            .parameters
            .iter()
            .find(|p| p.name == name)
            .map(|p| p.value as f32)
            .ok_or(PlatformIdentifyError::MissingParameter {
                dir: dir.to_owned(),
                name,
            })
    };
    Ok(PlatformParams {
        modules_m: [
            [get("module0.x_m")?, get("module0.y_m")?],
            [get("module1.x_m")?, get("module1.y_m")?],
        ],
        wheel_radius_m: get("drive_wheel_radius_m")?,
        drive_gear_ratio: get("drive.gear_ratio")?,
        drive_force_n_per_a: 0.0,
        steer_force_n_per_a: 0.0,
        rolling_coefficient: 0.0,
        viscous_n_s_per_m: 0.0,
        yaw_gyration_m2: 0.0,
        velocity_filter_hz: 0.0,
        output_filter_hz: 0.0,
        sample_rate_hz: ds.manifest.sample_rate_hz as f32,
    })
}

/// The observer's output `(fx, fy, τ)` over a run with `params` and mass `mass_kg`.
fn outputs(params: PlatformParams, mass_kg: f32, ds: &RobotDataset, run: usize) -> Vec<[f32; 3]> {
    let mut o = PlatformObserver::new(params, 0).with_robot_mass(mass_kg);
    (0..ds.manifest.samples_per_run)
        .map(|k| {
            let p = o.push(&ds.sample(run, k));
            [p.force_x_n, p.force_y_n, p.torque_z_nm]
        })
        .collect()
}

/// Identifies the observer on the push-free robot datasets `dirs`, with the given filter
/// cut-offs (Hz).
pub fn identify_platform(
    dirs: &[PathBuf],
    velocity_filter_hz: f32,
    output_filter_hz: f32,
) -> Result<PlatformIdentified, PlatformIdentifyError> {
    let mut force_fit = LeastSquares::new(4);
    let mut base: Option<PlatformParams> = None;
    let mut opened = Vec::with_capacity(dirs.len());
    for dir in dirs {
        let ds = RobotDataset::open(dir).map_err(|error| PlatformIdentifyError::Dataset {
            dir: dir.clone(),
            error,
        })?;
        let mut g = geometry(&ds, dir)?;
        g.velocity_filter_hz = velocity_filter_hz;
        g.output_filter_hz = output_filter_hz;
        match &base {
            Some(b) if b.modules_m != g.modules_m || b.wheel_radius_m != g.wheel_radius_m => {
                return Err(PlatformIdentifyError::Mismatch {
                    dir: dir.clone(),
                    what: "geometry",
                });
            }
            Some(b) if b.sample_rate_hz != g.sample_rate_hz => {
                return Err(PlatformIdentifyError::Mismatch {
                    dir: dir.clone(),
                    what: "sample rate",
                });
            }
            Some(_) => {}
            None => base = Some(g),
        }
        let samples = ds.manifest.samples_per_run;
        for run in 0..ds.manifest.runs {
            let pushed = (0..samples).any(|k| {
                ds.truth.get(run, k, 0).abs() > 1e-3 || ds.truth.get(run, k, 1).abs() > 1e-3
            });
            if pushed {
                return Err(PlatformIdentifyError::NotPushFree {
                    dir: dir.clone(),
                    run,
                });
            }
        }
        opened.push(ds);
    }
    let Some(mut params) = base else {
        return Err(PlatformIdentifyError::Singular { fit: "force" });
    };
    let unit = |set: fn(&mut PlatformParams)| {
        let mut p = params;
        set(&mut p);
        p
    };
    let columns = [
        unit(|p| p.drive_force_n_per_a = 1.0),
        unit(|p| p.steer_force_n_per_a = 1.0),
        unit(|p| p.rolling_coefficient = 1.0),
        unit(|p| p.viscous_n_s_per_m = 1.0),
    ];
    let usable = |ds: &RobotDataset, run: usize, k: usize| {
        k as f64 >= SETTLE_S * ds.manifest.sample_rate_hz && ds.truth.get(run, k, 9) < SLIDING
    };
    for ds in &opened {
        for run in 0..ds.manifest.runs {
            let mass = ds.mass_kg(run) as f32;
            let y0 = outputs(params, mass, ds, run);
            let cols: Vec<Vec<[f32; 3]>> =
                columns.iter().map(|&c| outputs(c, mass, ds, run)).collect();
            for (k, y) in y0.iter().enumerate() {
                if !usable(ds, run, k) {
                    continue;
                }
                for axis in 0..2 {
                    let a: Vec<f64> = cols.iter().map(|c| (c[k][axis] - y[axis]) as f64).collect();
                    force_fit.add(&a, -y[axis] as f64);
                }
            }
        }
    }
    let force = force_fit
        .solve()
        .ok_or(PlatformIdentifyError::Singular { fit: "force" })?;
    params.drive_force_n_per_a = force.x[0] as f32;
    params.steer_force_n_per_a = force.x[1] as f32;
    params.rolling_coefficient = force.x[2] as f32;
    params.viscous_n_s_per_m = force.x[3] as f32;

    let mut yaw_fit = LeastSquares::new(1);
    let with_gyration = {
        let mut p = params;
        p.yaw_gyration_m2 = 1.0;
        p
    };
    for ds in &opened {
        for run in 0..ds.manifest.runs {
            let mass = ds.mass_kg(run) as f32;
            let y0 = outputs(params, mass, ds, run);
            let y1 = outputs(with_gyration, mass, ds, run);
            for (k, (a, b)) in y0.iter().zip(&y1).enumerate() {
                if usable(ds, run, k) {
                    yaw_fit.add(&[(b[2] - a[2]) as f64], -a[2] as f64);
                }
            }
        }
    }
    let yaw = yaw_fit
        .solve()
        .ok_or(PlatformIdentifyError::Singular { fit: "yaw" })?;
    params.yaw_gyration_m2 = yaw.x[0] as f32;
    Ok(PlatformIdentified {
        params,
        rows: force.rows,
        residual_rms_n: force.residual_rms,
        condition_number: force.condition_number,
        yaw_residual_rms_nm: yaw.residual_rms,
    })
}

impl PlatformIdentified {
    /// The parameter table (`.psplat`) of the identification, naming `dataset_id`.
    pub fn table(
        &self,
        dataset_id: &str,
    ) -> Result<Vec<u8>, pushsense_shared::platform_table::PlatformTableError> {
        use pushsense_shared::platform_table::{PlatformBody, PlatformIdentification, encode};
        let body = PlatformBody {
            params: self.params,
            identification: PlatformIdentification {
                dataset_id,
                rows: self.rows as u64,
                residual_rms_n: self.residual_rms_n as f32,
            },
        };
        let mut out = vec![0u8; 512 + dataset_id.len()];
        let n = encode(&body, &mut out)?;
        out.truncate(n);
        Ok(out)
    }
}
