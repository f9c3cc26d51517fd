//! Identification of the platform observer ([`pushsense_core::platform`]) by least squares
//! (the reference work's eq. 2) from robot runs whose push is known: drive-sim's push-free
//! runs, or a robot's recordings with a force sensor (`pushsense record --robot-mass-kg`),
//! pushes included: the tyre-force gains k_d, k_s, the rolling and viscous resistance, then
//! the yaw radius of gyration.
//!
//! The observer is linear in these parameters, so every regressor is taken from the observer
//! itself (the same kinematics and the same filters as at run time): with all parameters 0 the
//! observer outputs the filtered m·a (the run's mass m); with one parameter at 1, that output
//! minus its regressor. The estimate must be the measured push F (the truth's, through the
//! observer's output filter, 0 without a push): `Σ θ_i · (y(e_i) − y(0)) = F − y(0)`, over
//! both axes of every usable sample. A sample is not used in its run's first `settle_s` or
//! within `settle_s` after one the observer refused (a signal missing or out of bounds: a
//! recording's stale motor), nor without a measured push (NaN), nor where the tyres slide
//! (`traction_used` ≥ 0.99, where the tyre force is capped and no longer follows the
//! currents); a recording has no traction truth (NaN): its samples are used and counted. The
//! geometry (module positions, wheel radius, drive gear) comes from the dataset's robot
//! manifest.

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
                "dataset {}: the robot manifest has no parameter {name} (the robot's \
                 geometry: a recording names it when `pushsense record --scenario` is given a \
                 robot scenario describing the robot)",
                dir.display()
            ),
            PlatformIdentifyError::Mismatch { dir, what } => write!(
                f,
                "dataset {}: its {what} differs from the first dataset's",
                dir.display()
            ),
            PlatformIdentifyError::Singular { fit } => write!(
                f,
                "the {fit} least-squares problem is singular: no usable sample, or the runs \
                 do not excite it (the robot must drive, accelerate and turn)"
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
    /// The samples left out, by reason.
    pub skipped: Skipped,
    /// Samples used without a traction truth (a recording's: NaN), taken as gripping.
    pub traction_unknown: usize,
}

/// Samples the fit leaves out, by reason (each counted once, the first reason that applies
/// in this order).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Skipped {
    /// The observer refused it (a signal missing, not finite or out of bounds; a drive fault).
    pub invalid: usize,
    /// Within `settle_s` of its run's start or of a refused sample (the filters settle).
    pub settling: usize,
    /// No measured push (the truth's force or torque NaN).
    pub without_truth: usize,
    /// The tyres slid (`traction_used` ≥ [`SLIDING`]).
    pub sliding: usize,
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

/// Identifies the observer on the robot datasets `dirs` (push-free, or with their pushes
/// measured), with the given filter cut-offs (Hz).
pub fn identify_platform(
    dirs: &[PathBuf],
    velocity_filter_hz: f32,
    output_filter_hz: f32,
) -> Result<PlatformIdentified, PlatformIdentifyError> {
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
    let mut skipped = Skipped::default();
    let mut traction_unknown = 0;
    let mut force_fit = LeastSquares::new(4);
    for ds in &opened {
        for run in 0..ds.manifest.runs {
            let mass = ds.mass_kg(run) as f32;
            let y0 = outputs(params, mass, ds, run);
            let rows = FitRows::of(ds, run, &y0, &params, &mut skipped, &mut traction_unknown);
            let cols: Vec<Vec<[f32; 3]>> =
                columns.iter().map(|&c| outputs(c, mass, ds, run)).collect();
            for k in rows.usable() {
                for axis in 0..2 {
                    let a: Vec<f64> = cols
                        .iter()
                        .map(|c| (c[k][axis] - y0[k][axis]) as f64)
                        .collect();
                    force_fit.add(&a, (rows.push[k][axis] - y0[k][axis]) as f64);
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
            let rows = FitRows::of(ds, run, &y0, &params, &mut Skipped::default(), &mut 0);
            for k in rows.usable() {
                yaw_fit.add(
                    &[(y1[k][2] - y0[k][2]) as f64],
                    (rows.push[k][2] - y0[k][2]) as f64,
                );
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
        skipped,
        traction_unknown,
    })
}

/// A run's targets and the samples the fit may use (see the module docs).
struct FitRows {
    /// The measured push `(fx, fy, τ)` through the observer's output filter.
    push: Vec<[f32; 3]>,
    use_sample: Vec<bool>,
}

impl FitRows {
    /// Run `run` of `ds`, whose observer outputs with all parameters 0 are `y0`; counts the
    /// samples left out into `skipped` and those used without a traction truth into
    /// `traction_unknown`.
    fn of(
        ds: &RobotDataset,
        run: usize,
        y0: &[[f32; 3]],
        params: &PlatformParams,
        skipped: &mut Skipped,
        traction_unknown: &mut usize,
    ) -> Self {
        let settle = (SETTLE_S * ds.manifest.sample_rate_hz).ceil() as usize;
        let alpha = params.output_alpha();
        let mut filtered = [0f32; 3];
        let mut settled = 0;
        let mut push = Vec::with_capacity(y0.len());
        let mut use_sample = Vec::with_capacity(y0.len());
        for (k, y) in y0.iter().enumerate() {
            let truth = [0, 1, 2].map(|c| ds.truth.get(run, k, c));
            let traction = ds.truth.get(run, k, 9);
            let valid = y.iter().all(|v| v.is_finite());
            // A measured push again after a stretch without: its filter starts afresh.
            if !filtered.iter().all(|f| f.is_finite()) && truth.iter().all(|t| t.is_finite()) {
                filtered = [0.0; 3];
                settled = 0;
            }
            // The observer's filter holds over a refused sample; so does this one.
            if valid {
                for (f, t) in filtered.iter_mut().zip(truth) {
                    *f += alpha * (t - *f);
                }
                settled += 1;
            } else {
                settled = 0;
            }
            let reason = if !valid {
                Some(&mut skipped.invalid)
            } else if settled <= settle {
                Some(&mut skipped.settling)
            } else if !filtered.iter().all(|f| f.is_finite()) {
                Some(&mut skipped.without_truth)
            } else if traction >= SLIDING {
                Some(&mut skipped.sliding)
            } else {
                None
            };
            use_sample.push(reason.is_none());
            match reason {
                Some(count) => *count += 1,
                None if traction.is_nan() => *traction_unknown += 1,
                None => {}
            }
            push.push(filtered);
        }
        Self { push, use_sample }
    }

    /// The usable samples' indices.
    fn usable(&self) -> impl Iterator<Item = usize> + '_ {
        (0..self.use_sample.len()).filter(|&k| self.use_sample[k])
    }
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
