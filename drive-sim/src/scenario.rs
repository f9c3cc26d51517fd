//! Scenario files (TOML): one schema for one run or a family of runs.
//!
//! Every number under `[speed]`, `[[push]]` and `[friction]` may be a fixed number or a range
//! `{ min = a, max = b }` drawn uniformly per run. The top-level numbers are fixed. Unknown
//! keys are errors. See the crate README for the full schema.
//!
//! # Drawing a run
//! Run `k` of a family seeded with `seed` uses the RNG stream [`rng::run_seed`]`(seed, k)`
//! ([`crate::rng`]). Its first draws are the run's parameters, one uniform per number *whether
//! fixed or a range* (so turning one number into a range does not change the others), in this
//! order: initial angle, `speed.initial_rpm`, each step's `t_s`, `rpm` and (only when given)
//! `ramp_s`, each push's
//! `start_s`, `duration_s`, `peak_n`, `rise_s`, then `friction.linear_nm_per_rad_s`,
//! `quadratic_nm_per_rad_s2`, `noise_std_nm`, `noise_bandwidth_hz`. The simulation's noise
//! continues on the same stream.

use std::fmt;
use std::path::{Path, PathBuf};

use pushsense_shared::dataset::{Push, RunParameters, SpeedStep};
use serde::de::{self, Deserializer, MapAccess, Visitor};
use serde::{Deserialize, Serialize};

use crate::foc::DriveKind;
use crate::params::DriveParams;
use crate::rng::{self, DatasetRng};
use crate::sim::{Fidelity, MAX_FOC_STEP_S, RunConfig, Sampling};

/// Default linear friction, N·m per rad/s.
pub const DEFAULT_LINEAR_FRICTION: f64 = 0.001;
/// Default quadratic friction, N·m per (rad/s)²: 0.08 N·m at 600 rpm, comparable to the
/// linear term, so the load depends visibly on speed.
pub const DEFAULT_QUADRATIC_FRICTION: f64 = 2e-5;
/// Default noise torque standard deviation, N·m (4 N equivalent at the 0.05 m wheel).
pub const DEFAULT_NOISE_STD_NM: f64 = 0.2;
/// Default noise torque bandwidth, Hz (first-order low-pass of white noise).
pub const DEFAULT_NOISE_BANDWIDTH_HZ: f64 = 100.0;
/// Default discarded settling time, s.
pub const DEFAULT_SETTLE_S: f64 = 0.05;
/// Largest accepted speed, rpm (the no-load speed at 48 V is about 3400 rpm).
pub const MAX_RPM: f64 = 3000.0;
/// Largest accepted push magnitude, N.
pub const MAX_PUSH_N: f64 = 400.0;
/// Largest accepted run duration, s.
pub const MAX_DURATION_S: f64 = 3600.0;
/// Largest accepted integrator step of a six-step drive, s (the stability bound in
/// [`crate::plant`]; a FOC drive's is [`MAX_FOC_STEP_S`]: its integrator is
/// A-stable).
pub const MAX_STEP_S: f64 = 20e-6;

/// A number or a uniform range.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Value {
    /// A fixed number.
    Fixed(f64),
    /// Drawn uniformly in `[min, max]` per run.
    Range {
        /// Lower bound.
        min: f64,
        /// Upper bound.
        max: f64,
    },
}

impl Value {
    /// Smallest possible value.
    pub fn lo(&self) -> f64 {
        match *self {
            Value::Fixed(x) => x,
            Value::Range { min, .. } => min,
        }
    }

    /// Largest possible value.
    pub fn hi(&self) -> f64 {
        match *self {
            Value::Fixed(x) => x,
            Value::Range { max, .. } => max,
        }
    }

    /// Draws the value; consumes exactly one uniform either way.
    pub fn draw(&self, rng: &mut DatasetRng) -> f64 {
        let u = rng.uniform();
        match *self {
            Value::Fixed(x) => x,
            Value::Range { min, max } => min + (max - min) * u,
        }
    }
}

impl<'de> Deserialize<'de> for Value {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Value;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a number or a range { min = a, max = b }")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Value, E> {
                Ok(Value::Fixed(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Value, E> {
                Ok(Value::Fixed(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Value, E> {
                Ok(Value::Fixed(v as f64))
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Value, A::Error> {
                let (mut min, mut max) = (None, None);
                while let Some(key) = map.next_key::<String>()? {
                    match key.as_str() {
                        "min" => min = Some(map.next_value::<Number>()?.0),
                        "max" => max = Some(map.next_value::<Number>()?.0),
                        other => return Err(de::Error::unknown_field(other, &["min", "max"])),
                    }
                }
                Ok(Value::Range {
                    min: min.ok_or_else(|| de::Error::missing_field("min"))?,
                    max: max.ok_or_else(|| de::Error::missing_field("max"))?,
                })
            }
        }
        d.deserialize_any(V)
    }
}

/// A TOML integer or float as f64.
struct Number(f64);

impl<'de> Deserialize<'de> for Number {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        match Value::deserialize(d)? {
            Value::Fixed(x) => Ok(Number(x)),
            Value::Range { .. } => Err(de::Error::custom("expected a number, found a range")),
        }
    }
}

/// `[speed]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpeedSection {
    /// Initial speed and reference, rpm.
    pub initial_rpm: Value,
    /// Reference steps.
    #[serde(default)]
    pub steps: Vec<StepSection>,
}

/// One `[speed] steps` entry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepSection {
    /// When, s.
    pub t_s: Value,
    /// New reference, rpm.
    pub rpm: Value,
    /// Ramp length, s: the reference moves linearly to `rpm` over it (absent: a step).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ramp_s: Option<Value>,
}

/// One `[[push]]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PushSection {
    /// Start of the rise, s.
    pub start_s: Value,
    /// Rise + flat top + fall, s.
    pub duration_s: Value,
    /// Flat-top force, N (negative: a pull).
    pub peak_n: Value,
    /// Each ramp's length, s.
    pub rise_s: Value,
}

/// `[friction]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FrictionSection {
    /// Linear friction, N·m per rad/s.
    pub linear_nm_per_rad_s: Value,
    /// Quadratic friction, N·m per (rad/s)².
    pub quadratic_nm_per_rad_s2: Value,
    /// Noise torque standard deviation, N·m.
    pub noise_std_nm: Value,
    /// Noise torque bandwidth (first-order low-pass), Hz; 0 = white at the control rate.
    pub noise_bandwidth_hz: Value,
}

impl Default for FrictionSection {
    fn default() -> Self {
        Self {
            linear_nm_per_rad_s: Value::Fixed(DEFAULT_LINEAR_FRICTION),
            quadratic_nm_per_rad_s2: Value::Fixed(DEFAULT_QUADRATIC_FRICTION),
            noise_std_nm: Value::Fixed(DEFAULT_NOISE_STD_NM),
            noise_bandwidth_hz: Value::Fixed(DEFAULT_NOISE_BANDWIDTH_HZ),
        }
    }
}

/// `[label]`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LabelSection {
    /// `true`: the label is external force + noise torque / radius.
    pub include_noise: bool,
}

fn default_sample_rate() -> f64 {
    1000.0
}

fn default_runs() -> usize {
    1
}

/// A parsed (not yet validated) scenario file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    /// Run length, s.
    pub duration_s: f64,
    /// Samples per second.
    #[serde(default = "default_sample_rate")]
    pub sample_rate_hz: f64,
    /// Fidelity.
    #[serde(default)]
    pub fidelity: Fidelity,
    /// Family seed.
    #[serde(default)]
    pub seed: u64,
    /// Runs in the family (default 1; `--runs` overrides).
    #[serde(default = "default_runs")]
    pub runs: usize,
    /// Integrator step, s (default per fidelity).
    #[serde(default)]
    pub step_s: Option<f64>,
    /// Discarded settling time, s.
    #[serde(default)]
    pub settle_s: Option<f64>,
    /// Sample representation.
    #[serde(default)]
    pub sampling: Sampling,
    /// Speed reference.
    pub speed: SpeedSection,
    /// Pushes.
    #[serde(default)]
    pub push: Vec<PushSection>,
    /// Friction and noise.
    #[serde(default)]
    pub friction: FrictionSection,
    /// Label.
    #[serde(default)]
    pub label: LabelSection,
    /// Drive parameter overrides.
    #[serde(default)]
    pub drive: DriveParams,
}

impl ScenarioFile {
    /// The top-level keys.
    pub fn family(&self) -> FamilyKeys {
        FamilyKeys {
            duration_s: self.duration_s,
            sample_rate_hz: self.sample_rate_hz,
            fidelity: self.fidelity,
            seed: self.seed,
            runs: self.runs,
            step_s: self.step_s,
            default_step_s: self.fidelity.default_step_s_for(&self.drive),
            max_step_s: match self.drive.kind {
                DriveKind::SixStep => MAX_STEP_S,
                DriveKind::Foc => MAX_FOC_STEP_S,
            },
            settle_s: self.settle_s,
            sampling: self.sampling,
        }
    }
}

/// The top-level keys every scenario file has (a motor's and a robot's), as read.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FamilyKeys {
    /// Run length, s.
    pub duration_s: f64,
    /// Samples per second.
    pub sample_rate_hz: f64,
    /// Fidelity.
    pub fidelity: Fidelity,
    /// Family seed.
    pub seed: u64,
    /// Runs in the family.
    pub runs: usize,
    /// Integrator step, s, if the file fixes it.
    pub step_s: Option<f64>,
    /// The step when the file does not fix it, s ([`Fidelity::default_step_s_for`]).
    pub default_step_s: f64,
    /// The longest step the file may fix, s.
    pub max_step_s: f64,
    /// Discarded settling time, s, if the file fixes it.
    pub settle_s: Option<f64>,
    /// Sample representation.
    pub sampling: Sampling,
}

impl FamilyKeys {
    /// The integrator step in use (the fidelity's default unless fixed).
    pub fn step_s(&self) -> f64 {
        self.step_s.unwrap_or(self.default_step_s)
    }

    /// Samples per run.
    pub fn samples_per_run(&self) -> usize {
        (self.duration_s * self.sample_rate_hz).round() as usize
    }

    /// Checks the keys; errors name the key and the file of `check`.
    pub(crate) fn validate(&self, check: &Check<'_>) -> Result<(), ScenarioError> {
        check.fixed("duration_s", self.duration_s, 0.0, MAX_DURATION_S)?;
        if self.duration_s <= 0.0 {
            return Err(check.invalid("duration_s", "must be > 0"));
        }
        check.fixed("sample_rate_hz", self.sample_rate_hz, 1.0, 100_000.0)?;
        if self.samples_per_run() == 0 {
            return Err(check.invalid("duration_s", "shorter than one sample period"));
        }
        if self.runs == 0 {
            return Err(check.invalid("runs", "must be at least 1"));
        }
        if let Some(step) = self.step_s {
            check.fixed("step_s", step, 1e-7, self.max_step_s)?;
        }
        if let Some(settle) = self.settle_s {
            check.fixed("settle_s", settle, 0.0, 10.0)?;
        }
        Ok(())
    }
}

/// Why a scenario was refused.
#[derive(Debug, Clone, PartialEq)]
pub enum ScenarioError {
    /// The file could not be read.
    Read {
        /// The file.
        file: PathBuf,
        /// The OS's reason.
        reason: String,
    },
    /// The TOML is malformed or has an unknown / missing / mistyped key (the message, from
    /// the TOML parser, names the key and its line).
    Parse {
        /// The file.
        file: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// A value is out of range or inconsistent.
    Invalid {
        /// The file.
        file: PathBuf,
        /// The key, e.g. `push[0].duration_s`.
        key: String,
        /// What is wrong.
        reason: String,
    },
    /// `--case` is not 1..=6.
    UnknownCase(u32),
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ScenarioError::Read { file, reason } => {
                write!(f, "{}: cannot read: {reason}", file.display())
            }
            ScenarioError::Parse { file, message } => {
                write!(f, "{}: {}", file.display(), message.trim_end())
            }
            ScenarioError::Invalid { file, key, reason } => {
                write!(f, "{}: `{key}`: {reason}", file.display())
            }
            ScenarioError::UnknownCase(n) => write!(f, "there is no case {n}; cases are 1 to 6"),
        }
    }
}

impl core::error::Error for ScenarioError {}

/// A validated scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Where it came from (a path, or `case<N>.toml` for built-in cases).
    pub source: PathBuf,
    /// The file text.
    pub text: String,
    /// The parsed contents.
    pub file: ScenarioFile,
}

/// The six reference cases, `scenarios/case1.toml` … `case6.toml`.
pub const CASES: [&str; 6] = [
    include_str!("../scenarios/case1.toml"),
    include_str!("../scenarios/case2.toml"),
    include_str!("../scenarios/case3.toml"),
    include_str!("../scenarios/case4.toml"),
    include_str!("../scenarios/case5.toml"),
    include_str!("../scenarios/case6.toml"),
];

/// Value checks of one scenario file; every error names the file and the key.
pub(crate) struct Check<'a>(pub &'a Path);

impl Check<'_> {
    /// An [`ScenarioError::Invalid`] of `key`.
    pub fn invalid(&self, key: impl Into<String>, reason: impl Into<String>) -> ScenarioError {
        ScenarioError::Invalid {
            file: self.0.to_owned(),
            key: key.into(),
            reason: reason.into(),
        }
    }

    /// `x` is finite and in `[lo, hi]`.
    pub fn fixed(&self, key: &str, x: f64, lo: f64, hi: f64) -> Result<(), ScenarioError> {
        if !x.is_finite() {
            return Err(self.invalid(key, format!("not a finite number ({x})")));
        }
        if x < lo || x > hi {
            return Err(self.invalid(key, format!("{x} is outside [{lo}, {hi}]")));
        }
        Ok(())
    }

    /// Every value `v` can take is finite and in `[lo, hi]`, and a range is not empty.
    pub fn value(&self, key: &str, v: &Value, lo: f64, hi: f64) -> Result<(), ScenarioError> {
        match *v {
            Value::Fixed(x) => self.fixed(key, x, lo, hi),
            Value::Range { min, max } => {
                self.fixed(&format!("{key}.min"), min, lo, hi)?;
                self.fixed(&format!("{key}.max"), max, lo, hi)?;
                if min > max {
                    return Err(self.invalid(key, format!("empty range: min {min} > max {max}")));
                }
                Ok(())
            }
        }
    }
}

impl Scenario {
    /// Reads and validates a scenario file.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError::Read {
            file: path.to_owned(),
            reason: e.to_string(),
        })?;
        Self::parse(&text, path)
    }

    /// Built-in case `n` (1..=6).
    pub fn case(n: u32) -> Result<Self, ScenarioError> {
        let text = CASES
            .get((n as usize).wrapping_sub(1))
            .ok_or(ScenarioError::UnknownCase(n))?;
        Self::parse(text, Path::new(&format!("scenarios/case{n}.toml")))
    }

    /// Parses and validates `text`; `source` names it in errors.
    pub fn parse(text: &str, source: &Path) -> Result<Self, ScenarioError> {
        let file: ScenarioFile = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            file: source.to_owned(),
            message: e.to_string(),
        })?;
        let scenario = Self {
            source: source.to_owned(),
            text: text.to_owned(),
            file,
        };
        scenario.validate()?;
        Ok(scenario)
    }

    fn check(&self) -> Check<'_> {
        Check(&self.source)
    }

    /// The integrator step in use.
    pub fn step_s(&self) -> f64 {
        self.file.family().step_s()
    }

    /// Samples per run.
    pub fn samples_per_run(&self) -> usize {
        self.file.family().samples_per_run()
    }

    /// The settling time in use.
    pub fn settle_s(&self) -> f64 {
        self.file.settle_s.unwrap_or(DEFAULT_SETTLE_S)
    }

    /// Replaces the fidelity (and, unless the file fixes `step_s`, the step with it).
    pub fn set_fidelity(&mut self, fidelity: Fidelity) {
        self.file.fidelity = fidelity;
    }

    /// Checks every value; the error names the key and the file.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        let f = &self.file;
        f.family().validate(&self.check())?;
        f.drive
            .validate()
            .map_err(|(name, why)| self.check().invalid(format!("drive.{name}"), why))?;
        self.check()
            .value("speed.initial_rpm", &f.speed.initial_rpm, 0.0, MAX_RPM)?;
        for (n, s) in f.speed.steps.iter().enumerate() {
            self.check()
                .value(&format!("speed.steps[{n}].t_s"), &s.t_s, 0.0, f.duration_s)?;
            self.check()
                .value(&format!("speed.steps[{n}].rpm"), &s.rpm, 0.0, MAX_RPM)?;
            if let Some(ramp) = &s.ramp_s {
                self.check()
                    .value(&format!("speed.steps[{n}].ramp_s"), ramp, 0.0, f.duration_s)?;
            }
        }
        for (n, p) in f.push.iter().enumerate() {
            let key = |k: &str| format!("push[{n}].{k}");
            self.check()
                .value(&key("start_s"), &p.start_s, 0.0, f.duration_s)?;
            self.check()
                .value(&key("duration_s"), &p.duration_s, 0.0, f.duration_s)?;
            if p.duration_s.lo() <= 0.0 {
                return Err(self.check().invalid(key("duration_s"), "must be > 0"));
            }
            self.check()
                .value(&key("peak_n"), &p.peak_n, -MAX_PUSH_N, MAX_PUSH_N)?;
            self.check()
                .value(&key("rise_s"), &p.rise_s, 0.0, f.duration_s)?;
            let end = p.start_s.hi() + p.duration_s.hi();
            if end > f.duration_s + 1e-9 {
                return Err(self.check().invalid(
                    key("duration_s"),
                    format!(
                        "the push can end at {end} s, after the run's duration_s = {} s",
                        f.duration_s
                    ),
                ));
            }
            if 2.0 * p.rise_s.hi() > p.duration_s.lo() + 1e-12 {
                return Err(self.check().invalid(
                    key("rise_s"),
                    "the up and down ramps (2 · rise_s) must fit in duration_s",
                ));
            }
        }
        let fr = &f.friction;
        self.check().value(
            "friction.linear_nm_per_rad_s",
            &fr.linear_nm_per_rad_s,
            0.0,
            0.1,
        )?;
        self.check().value(
            "friction.quadratic_nm_per_rad_s2",
            &fr.quadratic_nm_per_rad_s2,
            0.0,
            1e-3,
        )?;
        self.check()
            .value("friction.noise_std_nm", &fr.noise_std_nm, 0.0, 2.0)?;
        self.check().value(
            "friction.noise_bandwidth_hz",
            &fr.noise_bandwidth_hz,
            0.0,
            f.drive.control_hz,
        )?;
        // Timing: build a run config and let the simulator check the divisibility.
        let probe = self.run_config(0);
        crate::sim::check_timing(&probe)
            .map(|_| ())
            .map_err(|e| self.check().invalid("step_s", e.to_string()))
    }

    /// Draws run `index` of the family: its parameters, and the RNG that continues its stream.
    pub fn draw_run(&self, index: usize) -> (RunParameters, DatasetRng) {
        let f = &self.file;
        let seed = rng::run_seed(f.seed, index as u64);
        let mut r = DatasetRng::new(seed);
        let initial_angle_turns = r.uniform();
        let initial_rpm = f.speed.initial_rpm.draw(&mut r);
        let mut speed_steps: Vec<SpeedStep> = f
            .speed
            .steps
            .iter()
            .map(|s| SpeedStep {
                t_s: s.t_s.draw(&mut r),
                rpm: s.rpm.draw(&mut r),
                ramp_s: s.ramp_s.map_or(0.0, |v| v.draw(&mut r)),
            })
            .collect();
        speed_steps.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
        let pushes = f
            .push
            .iter()
            .map(|p| Push {
                start_s: p.start_s.draw(&mut r),
                duration_s: p.duration_s.draw(&mut r),
                peak_n: p.peak_n.draw(&mut r),
                rise_s: p.rise_s.draw(&mut r),
            })
            .collect();
        let fr = &f.friction;
        let params = RunParameters {
            index,
            seed,
            initial_rpm,
            initial_angle_turns,
            speed_steps,
            pushes,
            linear_nm_per_rad_s: fr.linear_nm_per_rad_s.draw(&mut r),
            quadratic_nm_per_rad_s2: fr.quadratic_nm_per_rad_s2.draw(&mut r),
            noise_std_nm: fr.noise_std_nm.draw(&mut r),
            noise_bandwidth_hz: fr.noise_bandwidth_hz.draw(&mut r),
            include_noise: f.label.include_noise,
        };
        (params, r)
    }

    /// The run configuration of run `index` (drawn parameters included).
    pub fn run_config(&self, index: usize) -> RunConfig {
        let (run, _) = self.draw_run(index);
        self.config_for(run)
    }

    /// A run configuration with explicit run parameters.
    pub fn config_for(&self, run: RunParameters) -> RunConfig {
        RunConfig {
            drive: self.file.drive,
            fidelity: self.file.fidelity,
            step_s: self.step_s(),
            sample_rate_hz: self.file.sample_rate_hz,
            samples: self.samples_per_run(),
            settle_s: self.settle_s(),
            sampling: self.file.sampling,
            run,
        }
    }

    /// Sets up run `index` ready to produce samples.
    pub fn simulation(&self, index: usize) -> Result<crate::sim::Simulation, crate::sim::SimError> {
        let (run, rng) = self.draw_run(index);
        crate::sim::Simulation::new(&self.config_for(run), rng)
    }
}
