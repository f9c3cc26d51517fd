//! Friction identification for the disturbance observer: linear least squares `A·m = b` over
//! push-free drive-sim runs (the reference work's "dynamic parameter identification").
//!
//! Per sample `k` (away from a run's ends) the shaft balance with no external force is
//!
//! ```text
//! K_t·i_k − [J·ω̇_k] = T_c·sign(ω_k) + b·ω_k + c·ω_k·|ω_k| + noise
//! ```
//!
//! with `ω̇_k = (ω_{k+1} − ω_{k−1}) / 2T_s` (central difference of the sampled speed) and `i`
//! signed as the observer signs it ([`CurrentSign::FromDcCurrent`] for drive-sim). The
//! unknowns `m` are the chosen [`Term`]s; a term that is not fitted is taken as known (the
//! inertia from the drive parameters) or zero (Coulomb friction). The normal equations are
//! accumulated in f64 and solved after scaling every column to unit norm (Cholesky); the
//! condition number reported is that of the scaled `A` (√ of the eigenvalue ratio of the scaled
//! `AᵀA`, by Jacobi rotations), the residual is the RMS of `b − A·m` in N·m. The fit is
//! constrained to non-negative terms (inertia and friction cannot be negative,
//! [`LeastSquares::solve_non_negative`]): a term the data cannot tell from zero, or that
//! another absorbs, is held at zero and reported (`pinned_at_zero`) instead of coming out
//! negative and being refused by the table.

use std::fmt;
use std::sync::atomic::AtomicBool;

use drive_sim::dataset::simulate_family;
use drive_sim::{DriveParams, GenerateError, Scenario};
use pushsense_shared::dataset::channel_of_row;
use pushsense_shared::observer_table::{
    self, CurrentSign, Filter, Friction, Identification, Mechanics, ObserverBody,
};
use pushsense_shared::{MotorChannel, motor_flags};
use serde::{Deserialize, Serialize};

/// The default identification experiment (`models/dob/identify.toml`).
pub const DEFAULT_SCENARIO: &str = include_str!("../../models/dob/identify.toml");
/// Default observer low-pass time constant, s.
pub const DEFAULT_TIME_CONSTANT_S: f64 = 0.002;
/// Samples of a gap the observer integrates over before it restarts.
pub const DEFAULT_MAX_GAP_SAMPLES: u32 = 50;
/// Input bounds written into the table (well beyond what the drive can do).
pub const MAX_SPEED_RPM: f32 = 10_000.0;
/// See [`MAX_SPEED_RPM`].
pub const MAX_CURRENT_A: f32 = 1_000.0;
/// How drive-sim's current is signed (its `motor_current_a` is a magnitude).
pub const SIGN: CurrentSign = CurrentSign::FromDcCurrent;
/// rad/s per rpm.
const RAD_S_PER_RPM: f64 = std::f64::consts::TAU / 60.0;

/// A column of the regression.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Term {
    /// Shaft inertia J (regressor ω̇), kg·m².
    Inertia,
    /// Coulomb friction T_c (regressor sign ω), N·m.
    Coulomb,
    /// Viscous friction b (regressor ω), N·m per rad/s.
    Linear,
    /// Quadratic friction c (regressor ω·|ω|), N·m per (rad/s)².
    Quadratic,
}

impl Term {
    /// The names it parses from (`--terms`), in declaration order.
    pub const NAMES: &'static [&'static str] = &["inertia", "coulomb", "linear", "quadratic"];
}

impl core::str::FromStr for Term {
    type Err = pushsense_shared::UnknownName;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        use Term::*;
        pushsense_shared::by_name(s, Self::NAMES, &[Inertia, Coulomb, Linear, Quadratic])
    }
}

impl core::fmt::Display for Term {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let i = *self as usize;
        f.write_str(Self::NAMES[i])
    }
}

/// The default terms: viscous and quadratic friction, the drive-sim model.
pub const DEFAULT_TERMS: [Term; 2] = [Term::Linear, Term::Quadratic];

/// Why an identification failed.
#[derive(Debug)]
pub enum IdentifyError {
    /// The scenario is not a valid push-free experiment (the reason names the key).
    Scenario(String),
    /// Simulating it failed.
    Simulation(GenerateError),
    /// The least-squares problem is singular or has fewer rows than unknowns.
    Singular {
        /// Rows.
        rows: usize,
        /// Unknowns.
        unknowns: usize,
    },
    /// A sample gives a non-finite row (NaN or infinite speed, current or DC-link current).
    InvalidSample {
        /// The run (0-based, in the order given).
        run: usize,
        /// The sample within the run (0-based).
        sample: usize,
    },
    /// No term was chosen, or one twice.
    Terms(String),
    /// A fitted value is outside the table's bounds (e.g. a negative friction coefficient).
    Table(observer_table::ObserverTableError),
    /// A dataset could not be read.
    Dataset {
        /// Its directory.
        dir: std::path::PathBuf,
        /// Why.
        error: pushsense_shared::dataset::DatasetError,
    },
    /// A dataset's run has a push (identification needs push-free runs).
    NotPushFree {
        /// Its directory.
        dir: std::path::PathBuf,
        /// The run (0-based).
        run: usize,
        /// The first sample with a push, and the push, N.
        sample: usize,
        /// The push there, N.
        force_n: f32,
    },
    /// Datasets disagree on what one fit needs the same (`"drive"`, `"sample rate"`), or a
    /// manifest's scenario text does not give the drive.
    Mismatch {
        /// The dataset directory.
        dir: std::path::PathBuf,
        /// What differs or is missing.
        what: String,
    },
}

impl fmt::Display for IdentifyError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            IdentifyError::Scenario(why) => write!(f, "identification scenario: {why}"),
            IdentifyError::Simulation(e) => write!(f, "simulating the experiment: {e}"),
            IdentifyError::Singular { rows, unknowns } => write!(
                f,
                "the least-squares problem ({rows} rows, {unknowns} unknowns) is singular: \
                 the runs do not excite every term (vary the speed)"
            ),
            IdentifyError::InvalidSample { run, sample } => write!(
                f,
                "run {run}, sample {sample}: speed, motor current or DC-link current is not \
                 finite (the row would poison the fit)"
            ),
            IdentifyError::Terms(why) => write!(f, "terms: {why}"),
            IdentifyError::Table(e) => write!(f, "identified parameters refused: {e}"),
            IdentifyError::Dataset { dir, error } => {
                write!(f, "dataset {}: {error}", dir.display())
            }
            IdentifyError::NotPushFree {
                dir,
                run,
                sample,
                force_n,
            } => write!(
                f,
                "dataset {}: run {run}, sample {sample} has a push of {force_n} N; \
                 identification needs push-free runs",
                dir.display()
            ),
            IdentifyError::Mismatch { dir, what } => write!(f, "dataset {}: {what}", dir.display()),
        }
    }
}

impl core::error::Error for IdentifyError {}

/// Normal equations of a least-squares problem with up to four unknowns, accumulated row by row.
#[derive(Debug, Clone)]
pub struct LeastSquares {
    n: usize,
    ata: [[f64; 4]; 4],
    atb: [f64; 4],
    btb: f64,
    rows: usize,
}

/// The solution of a [`LeastSquares`].
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    /// The unknowns, in column order.
    pub x: Vec<f64>,
    /// RMS of `b − A·x`.
    pub residual_rms: f64,
    /// 2-norm condition number of `A` with unit-norm columns.
    pub condition_number: f64,
    /// Rows.
    pub rows: usize,
    /// Per unknown, whether [`LeastSquares::solve_non_negative`] held it at zero (the
    /// unconstrained optimum wanted it negative); all `false` from [`LeastSquares::solve`].
    pub pinned: Vec<bool>,
}

impl LeastSquares {
    /// An empty problem with `n` (1..=4) unknowns.
    pub fn new(n: usize) -> Self {
        assert!((1..=4).contains(&n), "1 to 4 unknowns, not {n}");
        Self {
            n,
            ata: [[0.0; 4]; 4],
            atb: [0.0; 4],
            btb: 0.0,
            rows: 0,
        }
    }

    /// Adds the row `a · x = b` (`a` has `n` entries).
    pub fn add(&mut self, a: &[f64], b: f64) {
        for i in 0..self.n {
            for j in 0..self.n {
                self.ata[i][j] += a[i] * a[j];
            }
            self.atb[i] += a[i] * b;
        }
        self.btb += b * b;
        self.rows += 1;
    }

    /// Solves the problem; `None` when it is singular (or has fewer rows than unknowns).
    pub fn solve(&self) -> Option<Solution> {
        let condition_number = self.condition_number()?;
        let x = self.solve_free(&[true; 4][..self.n])?;
        Some(self.solution(x, condition_number, vec![false; self.n]))
    }

    /// Solves the problem with every unknown ≥ 0 (friction coefficients and inertia cannot be
    /// negative): the least-squares optimum over the non-negative orthant, exact — every face
    /// (each subset of unknowns held at zero, at most 16) is solved and the best feasible one
    /// kept. The unconstrained solution when it is feasible; `None` when the unconstrained
    /// problem is singular. The condition number is the unconstrained problem's (how well
    /// the data excite every term).
    pub fn solve_non_negative(&self) -> Option<Solution> {
        let condition_number = self.condition_number()?;
        let n = self.n;
        let mut best: Option<(f64, Vec<f64>, Vec<bool>)> = None;
        for held in 0..(1u32 << n) {
            let free: Vec<bool> = (0..n).map(|i| held & (1 << i) == 0).collect();
            let x = if free.iter().any(|&f| f) {
                match self.solve_free(&free) {
                    Some(x) => x,
                    None => continue,
                }
            } else {
                vec![0.0; n]
            };
            if x.iter().any(|&v| v < 0.0) {
                continue;
            }
            let sse = self.sse(&x);
            if best.as_ref().is_none_or(|(b, _, _)| sse < *b) {
                let pinned = free.iter().map(|f| !f).collect();
                best = Some((sse, x, pinned));
            }
        }
        let (_, x, pinned) = best?;
        Some(self.solution(x, condition_number, pinned))
    }

    /// √ of the eigenvalue ratio of the column-scaled `AᵀA`; `None` when singular.
    fn condition_number(&self) -> Option<f64> {
        let n = self.n;
        if self.rows < n {
            return None;
        }
        let (s, _, _) = self.scaled(&[true; 4][..n])?;
        let eig = jacobi_eigenvalues(s, n);
        let (lo, hi) = eig
            .iter()
            .fold((f64::INFINITY, 0f64), |(lo, hi), &e| (lo.min(e), hi.max(e)));
        if lo.is_nan() || lo <= 1e-14 * hi {
            return None;
        }
        Some((hi / lo).sqrt())
    }

    /// The normal equations of the `free` unknowns, scaled to a unit diagonal: `(S, D⁻¹Aᵀb,
    /// the free unknowns' indices)`; `None` when a free column is zero or not finite.
    #[allow(clippy::type_complexity)]
    fn scaled(&self, free: &[bool]) -> Option<([[f64; 4]; 4], [f64; 4], Vec<usize>)> {
        let index: Vec<usize> = (0..self.n).filter(|&i| free[i]).collect();
        let scale: Vec<f64> = index.iter().map(|&i| self.ata[i][i].sqrt()).collect();
        if scale.iter().any(|&s| !(s > 0.0 && s.is_finite())) {
            return None;
        }
        let mut s = [[0.0; 4]; 4];
        let mut r = [0.0; 4];
        for (a, &i) in index.iter().enumerate() {
            for (b, &j) in index.iter().enumerate() {
                s[a][b] = self.ata[i][j] / (scale[a] * scale[b]);
            }
            r[a] = self.atb[i] / scale[a];
        }
        Some((s, r, index))
    }

    /// The least-squares solution with the unknowns not `free` held at zero.
    fn solve_free(&self, free: &[bool]) -> Option<Vec<f64>> {
        let (s, r, index) = self.scaled(free)?;
        let y = cholesky_solve(s, r, index.len())?;
        let mut x = vec![0.0; self.n];
        for (a, &i) in index.iter().enumerate() {
            x[i] = y[a] / self.ata[i][i].sqrt();
        }
        Some(x)
    }

    /// ‖b − Ax‖² = bᵀb − 2xᵀAᵀb + xᵀAᵀAx.
    fn sse(&self, x: &[f64]) -> f64 {
        let mut quad = 0.0;
        let mut lin = 0.0;
        for i in 0..self.n {
            lin += x[i] * self.atb[i];
            for j in 0..self.n {
                quad += x[i] * self.ata[i][j] * x[j];
            }
        }
        (self.btb - 2.0 * lin + quad).max(0.0)
    }

    fn solution(&self, x: Vec<f64>, condition_number: f64, pinned: Vec<bool>) -> Solution {
        Solution {
            residual_rms: (self.sse(&x) / self.rows as f64).sqrt(),
            x,
            condition_number,
            rows: self.rows,
            pinned,
        }
    }
}

/// Eigenvalues of the symmetric `n × n` leading block of `a` (cyclic Jacobi rotations).
fn jacobi_eigenvalues(mut a: [[f64; 4]; 4], n: usize) -> Vec<f64> {
    for _sweep in 0..50 {
        let off: f64 = (0..n)
            .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i][j] * a[i][j])
            .sum();
        if off < 1e-30 {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                if a[p][q] == 0.0 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for row in a.iter_mut().take(n) {
                    let (akp, akq) = (row[p], row[q]);
                    row[p] = c * akp - s * akq;
                    row[q] = s * akp + c * akq;
                }
                let (row_p, row_q) = (a[p], a[q]);
                for k in 0..n {
                    a[p][k] = c * row_p[k] - s * row_q[k];
                    a[q][k] = s * row_p[k] + c * row_q[k];
                }
            }
        }
    }
    (0..n).map(|i| a[i][i]).collect()
}

/// Solves `s·y = r` for symmetric positive definite `s` (leading `n × n` block).
fn cholesky_solve(s: [[f64; 4]; 4], r: [f64; 4], n: usize) -> Option<[f64; 4]> {
    let mut l = [[0.0; 4]; 4];
    for i in 0..n {
        for j in 0..=i {
            let sum: f64 = (0..j).map(|k| l[i][k] * l[j][k]).sum();
            if i == j {
                let d = s[i][i] - sum;
                if d.is_nan() || d <= 0.0 {
                    return None;
                }
                l[i][i] = d.sqrt();
            } else {
                l[i][j] = (s[i][j] - sum) / l[j][j];
            }
        }
    }
    let mut y = [0.0; 4];
    for i in 0..n {
        y[i] = (r[i] - (0..i).map(|k| l[i][k] * y[k]).sum::<f64>()) / l[i][i];
    }
    let mut x = [0.0; 4];
    for i in (0..n).rev() {
        x[i] = (y[i] - (i + 1..n).map(|k| l[k][i] * x[k]).sum::<f64>()) / l[i][i];
    }
    Some(x)
}

/// What one identification found (also written next to the table as JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Identified {
    /// The terms fitted.
    pub terms: Vec<Term>,
    /// Torque constant used (sector-average K_t of the drive parameters), N·m/A.
    pub torque_constant_nm_per_a: f64,
    /// Shaft inertia: fitted, or the drive parameters' total inertia, kg·m².
    pub inertia_kg_m2: f64,
    /// Coulomb friction (0 unless fitted), N·m.
    pub coulomb_nm: f64,
    /// Viscous friction, N·m per rad/s.
    pub linear_nm_per_rad_s: f64,
    /// Quadratic friction, N·m per (rad/s)².
    pub quadratic_nm_per_rad_s2: f64,
    /// Wheel radius, m.
    pub wheel_radius_m: f64,
    /// Gear ratio.
    pub gear_ratio: f64,
    /// Sample period, s.
    pub sample_period_s: f64,
    /// Least-squares rows.
    pub samples: usize,
    /// RMS torque residual, N·m.
    pub residual_rms_nm: f64,
    /// Condition number of the column-scaled regressor matrix.
    pub condition_number: f64,
    /// Terms the non-negative fit held at zero (their unconstrained optimum was negative:
    /// the data cannot tell them from zero, or another term absorbs them).
    #[serde(default)]
    pub pinned_at_zero: Vec<Term>,
    /// Runs simulated.
    pub runs: usize,
    /// What the experiment was (scenario source and seed).
    pub source: String,
}

impl Identified {
    /// The observer table body with low-pass time constant `time_constant_s`.
    pub fn body<'a>(&'a self, time_constant_s: f64, tool: &'a str) -> ObserverBody<'a> {
        ObserverBody {
            mechanics: Mechanics {
                torque_constant_nm_per_a: self.torque_constant_nm_per_a as f32,
                current_sign: SIGN,
                inertia_kg_m2: self.inertia_kg_m2 as f32,
                wheel_radius_m: self.wheel_radius_m as f32,
                gear_ratio: self.gear_ratio as f32,
            },
            friction: Friction {
                coulomb_nm: self.coulomb_nm as f32,
                linear_nm_per_rad_s: self.linear_nm_per_rad_s as f32,
                quadratic_nm_per_rad_s2: self.quadratic_nm_per_rad_s2 as f32,
            },
            filter: Filter {
                time_constant_s: time_constant_s as f32,
                sample_period_s: self.sample_period_s as f32,
                max_gap_samples: DEFAULT_MAX_GAP_SAMPLES,
                max_speed_rpm: MAX_SPEED_RPM,
                max_current_a: MAX_CURRENT_A,
            },
            identification: Identification {
                source: &self.source,
                tool,
                samples: self.samples.min(u32::MAX as usize) as u32,
                residual_rms_nm: self.residual_rms_nm as f32,
                condition_number: self.condition_number as f32,
            },
        }
    }

    /// The encoded observer table (validated).
    pub fn table(&self, time_constant_s: f64, tool: &str) -> Result<Vec<u8>, IdentifyError> {
        let mut out = vec![0u8; 1024];
        let n = observer_table::encode(&self.body(time_constant_s, tool), &mut out)
            .map_err(IdentifyError::Table)?;
        out.truncate(n);
        Ok(out)
    }
}

/// One push-free run's sampled signals.
#[derive(Debug, Clone, Copy)]
pub struct RunSignals<'a> {
    /// Rotor speed, rpm.
    pub speed_rpm: &'a [f32],
    /// Motor current, A (signed or magnitude, see [`CurrentSign`]).
    pub motor_current_a: &'a [f32],
    /// DC-link current, A.
    pub dc_current_a: &'a [f32],
}

/// Fits `terms` on push-free runs. `drive` gives K_t, and J when the inertia is not fitted. The
/// current is signed by [`CurrentSign::apply`] and the friction regressors are
/// [`Friction::regressors`], the observer's own rules; a sample whose row is not finite is
/// refused ([`IdentifyError::InvalidSample`]).
pub fn fit<'a>(
    runs: impl IntoIterator<Item = RunSignals<'a>>,
    drive: &DriveParams,
    sample_rate_hz: f64,
    sign: CurrentSign,
    terms: &[Term],
) -> Result<Solution, IdentifyError> {
    check_terms(terms)?;
    let kt = drive.mean_torque_constant_nm_per_a();
    let known_j = drive.total_inertia_kg_m2();
    let fit_j = terms.contains(&Term::Inertia);
    let mut ls = LeastSquares::new(terms.len());
    let mut row = [0.0; 4];
    for (run_index, run) in runs.into_iter().enumerate() {
        let speed = run.speed_rpm;
        let w = |k: usize| speed[k] as f64 * RAD_S_PER_RPM;
        for k in 1..speed.len().saturating_sub(1) {
            let wk = w(k);
            let accel = (w(k + 1) - w(k - 1)) * sample_rate_hz / 2.0;
            let [coulomb, linear, quadratic] = Friction::regressors(wk);
            for (slot, term) in row.iter_mut().zip(terms) {
                *slot = match term {
                    Term::Inertia => accel,
                    Term::Coulomb => coulomb,
                    Term::Linear => linear,
                    Term::Quadratic => quadratic,
                };
            }
            let current = sign.apply(run.motor_current_a[k], run.dc_current_a[k]);
            let mut b = kt * f64::from(current);
            if !fit_j {
                b -= known_j * accel;
            }
            if !(b.is_finite() && row[..terms.len()].iter().all(|r| r.is_finite())) {
                return Err(IdentifyError::InvalidSample {
                    run: run_index,
                    sample: k,
                });
            }
            ls.add(&row[..terms.len()], b);
        }
    }
    ls.solve_non_negative().ok_or(IdentifyError::Singular {
        rows: ls.rows,
        unknowns: terms.len(),
    })
}

fn check_terms(terms: &[Term]) -> Result<(), IdentifyError> {
    if terms.is_empty() {
        return Err(IdentifyError::Terms("choose at least one".into()));
    }
    for (i, t) in terms.iter().enumerate() {
        if terms[..i].contains(t) {
            return Err(IdentifyError::Terms(format!("{t:?} given twice")));
        }
    }
    Ok(())
}

/// Simulates the push-free `scenario` (`runs` runs, `jobs` threads) and identifies `terms`.
pub fn identify_scenario(
    scenario: &Scenario,
    runs: usize,
    jobs: usize,
    terms: &[Term],
) -> Result<Identified, IdentifyError> {
    check_terms(terms)?;
    if !scenario.file.push.is_empty() {
        return Err(IdentifyError::Scenario(format!(
            "{}: push: an identification experiment must be push-free ({} pushes)",
            scenario.source.display(),
            scenario.file.push.len()
        )));
    }
    let never = AtomicBool::new(false);
    let (inputs, _truth) =
        simulate_family(scenario, runs, jobs, &never, &|| {}).map_err(IdentifyError::Simulation)?;
    let series = (0..runs)
        .map(|r| run_series(&inputs, r, 0..scenario.samples_per_run()))
        .collect::<Vec<_>>();
    from_runs(
        &series,
        &scenario.file.drive,
        scenario.file.sample_rate_hz,
        terms,
        format!(
            "{} (seed {}, {runs} runs)",
            scenario.source.display(),
            scenario.file.seed
        ),
    )
}

/// Identifies `terms` on the push-free runs of the single-motor datasets `dirs` (drive-sim's
/// `generate`, or any writer of the format), instead of simulating: every run of every
/// dataset, which must share the drive (from each manifest's scenario text) and sample rate;
/// a run with a push (its truth's external force above 1 mN) is refused by name.
pub fn identify_datasets(
    dirs: &[std::path::PathBuf],
    terms: &[Term],
) -> Result<Identified, IdentifyError> {
    check_terms(terms)?;
    let mut series = Vec::new();
    // Of each series: the run (counted over every dataset) and its first sample.
    let mut origins = Vec::new();
    let mut runs = 0;
    let mut common: Option<(DriveParams, f64)> = None;
    for dir in dirs {
        let ds = pushsense_shared::dataset::Dataset::open(dir).map_err(|error| {
            IdentifyError::Dataset {
                dir: dir.clone(),
                error,
            }
        })?;
        let m = &ds.manifest;
        let mismatch = |what: String| IdentifyError::Mismatch {
            dir: dir.clone(),
            what,
        };
        let scenario = Scenario::parse(&m.scenario_toml, &dir.join("manifest.json"))
            .map_err(|e| mismatch(format!("the manifest's scenario_toml gives no drive: {e}")))?;
        let here = (scenario.file.drive, m.sample_rate_hz);
        match &common {
            Some((drive, _)) if *drive != here.0 => {
                return Err(mismatch(
                    "its drive differs from the first dataset's".into(),
                ));
            }
            Some((_, rate)) if *rate != here.1 => {
                return Err(mismatch(
                    "its sample rate differs from the first dataset's".into(),
                ));
            }
            Some(_) => {}
            None => common = Some(here),
        }
        let force = ds
            .truth_channel("external_force_n")
            .ok_or_else(|| mismatch("no external_force_n truth channel".into()))?;
        for run in 0..m.runs {
            let pushed = (0..m.samples_per_run)
                .map(|k| (k, ds.truth.get(run, k, force)))
                .find(|(_, f)| f.is_nan() || f.abs() > 1e-3);
            if let Some((sample, force_n)) = pushed {
                return Err(IdentifyError::NotPushFree {
                    dir: dir.clone(),
                    run,
                    sample,
                    force_n,
                });
            }
            // A flagged sample (stale, a drive fault) is no measurement of the motor: the
            // fit takes the stretches between them.
            let flagged = |k: usize| ds.motor_channel(run, k).flags & motor_flags::UNTRUSTED != 0;
            let mut start = 0;
            for k in 0..=m.samples_per_run {
                if k == m.samples_per_run || flagged(k) {
                    if k > start {
                        series.push(run_series(&ds.inputs, run, start..k));
                        origins.push((runs, start));
                    }
                    start = k + 1;
                }
            }
            runs += 1;
        }
    }
    let Some((drive, rate)) = common else {
        return Err(IdentifyError::Terms("no dataset given".into()));
    };
    let names: Vec<String> = dirs.iter().map(|d| d.display().to_string()).collect();
    let source = format!("{} ({runs} runs)", names.join(", "));
    let identified = from_runs(&series, &drive, rate, terms, source).map_err(|e| match e {
        IdentifyError::InvalidSample { run, sample } => IdentifyError::InvalidSample {
            run: origins[run].0,
            sample: origins[run].1 + sample,
        },
        e => e,
    })?;
    Ok(Identified { runs, ..identified })
}

/// The speed, motor current and DC-link current of samples `span` of a run.
fn run_series(
    inputs: &pushsense_shared::dataset::Array3,
    run: usize,
    span: std::ops::Range<usize>,
) -> [Vec<f32>; 3] {
    let column = |field: fn(&MotorChannel) -> f32| -> Vec<f32> {
        span.clone()
            .map(|k| field(&channel_of_row(inputs.row(run, k))))
            .collect()
    };
    [
        column(|c| c.speed_rpm),
        column(|c| c.motor_current_a),
        column(|c| c.dc_current_a),
    ]
}

/// The fit over `series` of a drive at `rate` Hz, as an [`Identified`] from `source`.
fn from_runs(
    series: &[[Vec<f32>; 3]],
    drive: &DriveParams,
    rate: f64,
    terms: &[Term],
    source: String,
) -> Result<Identified, IdentifyError> {
    let sol = fit(
        series.iter().map(|[s, i, dc]| RunSignals {
            speed_rpm: s,
            motor_current_a: i,
            dc_current_a: dc,
        }),
        drive,
        rate,
        SIGN,
        terms,
    )?;
    let value = |t: Term| terms.iter().position(|&x| x == t).map(|i| sol.x[i]);
    Ok(Identified {
        terms: terms.to_vec(),
        torque_constant_nm_per_a: drive.mean_torque_constant_nm_per_a(),
        inertia_kg_m2: value(Term::Inertia).unwrap_or(drive.total_inertia_kg_m2()),
        coulomb_nm: value(Term::Coulomb).unwrap_or(0.0),
        linear_nm_per_rad_s: value(Term::Linear).unwrap_or(0.0),
        quadratic_nm_per_rad_s2: value(Term::Quadratic).unwrap_or(0.0),
        wheel_radius_m: drive.wheel_radius_m,
        gear_ratio: drive.gear_ratio,
        sample_period_s: 1.0 / rate,
        samples: sol.rows,
        residual_rms_nm: sol.residual_rms,
        condition_number: sol.condition_number,
        pinned_at_zero: terms
            .iter()
            .zip(&sol.pinned)
            .filter(|(_, p)| **p)
            .map(|(t, _)| *t)
            .collect(),
        runs: series.len(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn least_squares_recovers_an_exact_linear_model() {
        let mut ls = LeastSquares::new(3);
        for k in 0..50 {
            let x = k as f64 * 0.1;
            let a = [1.0, x, x * x];
            ls.add(&a, 2.0 - 0.5 * x + 0.25 * x * x);
        }
        let s = ls.solve().unwrap();
        for (got, want) in s.x.iter().zip([2.0, -0.5, 0.25]) {
            assert!((got - want).abs() < 1e-9, "{got} vs {want}");
        }
        assert!(s.residual_rms < 1e-6);
        assert!(s.condition_number > 1.0);
    }

    #[test]
    fn the_non_negative_fit_is_the_unconstrained_one_when_that_is_feasible() {
        let mut ls = LeastSquares::new(2);
        for k in 0..40 {
            let x = k as f64 * 0.1;
            ls.add(&[1.0, x], 0.5 + 2.0 * x);
        }
        assert_eq!(ls.solve_non_negative(), ls.solve());
        assert_eq!(ls.solve().unwrap().pinned, [false, false]);
    }

    #[test]
    fn a_term_whose_optimum_is_negative_is_held_at_zero_at_the_constrained_optimum() {
        // b = 3·a₀ − 0.2·a₁ + noise-free: unconstrained x₁ < 0.
        let mut ls = LeastSquares::new(2);
        let rows: Vec<([f64; 2], f64)> = (0..60)
            .map(|k| {
                let t = k as f64 * 0.05;
                let a = [1.0 + t, t.sin() + 2.0];
                (a, 3.0 * a[0] - 0.2 * a[1])
            })
            .collect();
        for (a, b) in &rows {
            ls.add(a, *b);
        }
        let free = ls.solve().unwrap();
        assert!(free.x[1] < -0.19, "{free:?}");
        let nn = ls.solve_non_negative().unwrap();
        assert_eq!(nn.pinned, [false, true]);
        assert_eq!(nn.x[1], 0.0);
        assert!(nn.x[0] > 0.0);
        // The constrained optimum: x₀ = Σa₀b / Σa₀², and no feasible point does better.
        let (ab, aa) = rows.iter().fold((0.0, 0.0), |(ab, aa), (a, b)| {
            (ab + a[0] * b, aa + a[0] * a[0])
        });
        assert!((nn.x[0] - ab / aa).abs() < 1e-9, "{nn:?}");
        let sse = |x: [f64; 2]| -> f64 {
            rows.iter()
                .map(|(a, b)| (b - a[0] * x[0] - a[1] * x[1]).powi(2))
                .sum()
        };
        let best = sse([nn.x[0], 0.0]);
        for x0 in [0.0, 1.0, 2.5, 2.9, 3.1, 4.0] {
            for x1 in [0.0, 0.01, 0.1, 1.0] {
                assert!(sse([x0, x1]) >= best - 1e-9, "({x0}, {x1}) beats the fit");
            }
        }
        assert!(nn.residual_rms > free.residual_rms);
        assert_eq!(nn.condition_number, free.condition_number);
    }

    #[test]
    fn a_collinear_problem_is_singular() {
        let mut ls = LeastSquares::new(2);
        for k in 0..10 {
            let x = k as f64;
            ls.add(&[x, 2.0 * x], x);
        }
        assert!(ls.solve().is_none());
        assert!(ls.solve_non_negative().is_none());
        assert!(LeastSquares::new(2).solve().is_none());
    }

    #[test]
    fn a_non_finite_sample_is_named_not_called_singular() {
        let speed: Vec<f32> = (0..200).map(|k| 100.0 + k as f32).collect();
        let current = vec![2.0f32; 200];
        let mut dc = vec![1.0f32; 200];
        dc[57] = f32::NAN;
        let run = |dc: &[f32]| {
            let (s, i) = (speed.clone(), current.clone());
            fit(
                [RunSignals {
                    speed_rpm: &s,
                    motor_current_a: &i,
                    dc_current_a: dc,
                }],
                &DriveParams::default(),
                1000.0,
                CurrentSign::FromDcCurrent,
                &DEFAULT_TERMS,
            )
            .map(|_| ())
        };
        let e = run(&dc).unwrap_err();
        assert!(
            matches!(e, IdentifyError::InvalidSample { run: 0, sample: 57 }),
            "{e}"
        );
        assert!(e.to_string().starts_with("run 0, sample 57:"), "{e}");
        dc[57] = 1.0;
        assert!(run(&dc).is_ok());
    }

    #[test]
    fn eigenvalues_of_a_known_matrix() {
        let mut a = [[0.0; 4]; 4];
        a[0] = [2.0, 1.0, 0.0, 0.0];
        a[1] = [1.0, 2.0, 0.0, 0.0];
        a[2][2] = 5.0;
        let mut e = jacobi_eigenvalues(a, 3);
        e.sort_by(f64::total_cmp);
        for (got, want) in e.iter().zip([1.0, 3.0, 5.0]) {
            assert!((got - want).abs() < 1e-12);
        }
    }
}
