//! The closed loop in one process: drive-sim's robot, the fixed-point robot estimator through
//! the runtime's session policy, and the compliance controller commanding the robot's
//! velocity every sample — deterministic, for many runs — scored from the simulator's truth.
//!
//! Per run of a robot scenario (its `[[push]]`es act on the robot; its `[motion]` is ignored:
//! the controller commands the robot from the start):
//!
//! * `max_accel_mps2`: the largest |Δv| / 20 ms of the true platform velocity (world frame),
//!   over every sample (20 ms: what a person feels, above the tyres' millisecond ringing).
//! * `max_accel_unpushed_mps2`: the same over the spans in which nobody pushed (the true push
//!   below [`NO_PUSH_N`] throughout): what the controller and the base do on their own, with
//!   no hand adding its force to the wheels'.
//! * `max_speed_mps`: the largest true platform speed.
//! * direction error (P2): 0.5 s after every engagement with a true push (not one without a
//!   push), the angle between the true velocity and the true push then (robot frame), where
//!   that push is at least 80 N; p50 and p95. (Scored at the push when the controller
//!   engaged instead, an estimator that engages early in a push's rise would have those
//!   engagements left out.)
//! * `drift_m`, `drift_yaw_deg`: the largest displacement and heading change from the first
//!   moment the robot is at rest (below [`REST_M_S`] and [`REST_RAD_S`]; a scenario may
//!   start in motion, which then ends) while nobody has pushed yet (the whole run for a push-free scenario).
//! * `engagements`, `engagements_without_push` (the true push below [`NO_PUSH_N`] when the
//!   controller engaged), `safe_stops` (entries into the controller's fault state).
//! * `stops`, `stops_late`, `stops_overshooting`, `stops_reversing` (no runaway, no
//!   oscillation): every time a true push of at least 80 N ends (falls below [`NO_PUSH_N`])
//!   with the robot moving at v₀ ≥ [`REST_M_S`], until it is at rest (a push of
//!   [`NO_PUSH_N`] or more before that makes it no stop): late if
//!   rest takes longer than v₀ / `max_accel` + 1 s (or the run ends first, past that), and
//!   whether its speed rose above 1.05 · v₀ or its velocity turned against v₀'s meanwhile.
//! * `walking_force_n`, `walking_speed_mps` (the robot's "feel"): for a scenario with people
//!   walking the robot (`[[person]]`), the mean true hand force and the mean true speed over
//!   the second half of every walk's steady part (between the speed ramps), over every run;
//!   `None` without a walk that has one.

use pushsense_controller::{Controller, Params, State};
use pushsense_core::{EstimatorSession, Kernel, Model, PlatformObserver, SampleEstimator};
use pushsense_eval::vector::DIRECTION_MIN_N;
use pushsense_shared::robot::{Person, PlatformVelocity};
use pushsense_shared::{ForceEstimate, MotorSample, PlatformTruth, Push};
use serde::Serialize;

use drive_sim::dataset::RobotDriver;
use drive_sim::robot::{RobotSample, RobotScenario, RobotSimulation};

/// A true push below this much is nobody pushing, N (the false-alarm bound of the metrics).
pub const NO_PUSH_N: f32 = 40.0;
/// P2 looks at the motion this long after an engagement, s.
pub const DIRECTION_AFTER_S: f64 = 0.5;
/// The acceleration is the velocity change over this span, s.
pub const ACCEL_SPAN_S: f64 = 0.02;
/// Below this true speed and [`REST_RAD_S`] yaw rate the robot is at rest (where P4's drift
/// is measured from), m/s.
pub const REST_M_S: f64 = 0.01;
/// The yaw rate of rest, rad/s.
pub const REST_RAD_S: f64 = 0.01;
/// The session's stale bound (as the runtime's default), ns.
const STALE_NS: u64 = 50_000_000;

/// The figures over every run (JSON keys as the field names).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClosedLoopFigures {
    /// Runs simulated.
    pub runs: usize,
    /// Largest true acceleration, m/s² (P3: ≤ 1).
    pub max_accel_mps2: f64,
    /// The largest over spans in which nobody pushed, m/s².
    pub max_accel_unpushed_mps2: f64,
    /// Largest true speed, m/s (P3: ≤ 3).
    pub max_speed_mps: f64,
    /// Engagements whose true push 0.5 s later was ≥ 80 N: those whose direction was scored.
    pub direction_samples: usize,
    /// Median direction error 0.5 s after engagement, degrees.
    pub direction_err_deg_p50: Option<f64>,
    /// 95th percentile, degrees (P2: ≤ 10).
    pub direction_err_deg_p95: Option<f64>,
    /// Largest displacement from rest before any push, m (P4: ≤ 0.01).
    pub drift_m: f64,
    /// Largest heading change from rest before any push, degrees (P4: ≤ 0.5).
    pub drift_yaw_deg: f64,
    /// Motions started.
    pub engagements: u64,
    /// Motions started while the true push was below [`NO_PUSH_N`] (P4: 0).
    pub engagements_without_push: u64,
    /// Entries into the controller's fault state (untrusted or missing estimates); `None`
    /// where the scorer was not told of them (the live loop: the controller's log has them).
    pub safe_stops: Option<u64>,
    /// Pushes of at least 80 N that ended with the robot moving and no push until it was at
    /// rest (each a stop scored).
    pub stops: u64,
    /// Of them, not at rest within v₀ / max_accel + 1 s.
    pub stops_late: u64,
    /// Of them, faster than 1.05 · v₀ at some point.
    pub stops_overshooting: u64,
    /// Of them, moving against v₀ at some point.
    pub stops_reversing: u64,
    /// Mean hand force while people walk the robot steadily, N.
    pub walking_force_n: Option<f64>,
    /// Mean speed of the robot then, m/s.
    pub walking_speed_mps: Option<f64>,
}

/// Why a closed loop could not run.
#[derive(Debug)]
pub enum ClosedLoopError {
    /// The robot simulation refused the run.
    Sim(drive_sim::sim::SimError),
    /// The controller's parameters were refused.
    Params(pushsense_controller::ParamError),
    /// Writing the runs as a dataset failed.
    Generate(drive_sim::dataset::GenerateError),
}

impl std::fmt::Display for ClosedLoopError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ClosedLoopError::Sim(e) => write!(f, "robot simulation: {e}"),
            ClosedLoopError::Params(e) => write!(f, "controller parameters: {e}"),
            ClosedLoopError::Generate(e) => write!(f, "closed-loop dataset: {e}"),
        }
    }
}

impl std::error::Error for ClosedLoopError {}

/// What one run contributes ([`RunScorer::finish`]; [`ClosedLoopFigures::of`] sums them up).
#[derive(Debug, Default)]
pub struct RunFigures {
    max_accel: f64,
    max_accel_unpushed: f64,
    max_speed: f64,
    directions: Vec<f64>,
    drift_m: f64,
    drift_yaw_deg: f64,
    engagements: u64,
    without_push: u64,
    safe_stops: Option<u64>,
    /// (hand force, speed) at the samples of the walks' steady parts.
    walking: Vec<(f64, f64)>,
    stops: u64,
    stops_late: u64,
    stops_overshooting: u64,
    stops_reversing: u64,
}

/// A stop being scored: the push ended at `t0_s` with the robot at `v0` (world frame).
#[derive(Debug, Clone, Copy)]
struct Stop {
    t0_s: f64,
    v0: [f64; 2],
    overshot: bool,
    reversed: bool,
}

/// What the controller did at a sample, as far as the scorer is told.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoopEvent {
    /// A motion started (in process: the controller entered `Engaged`; live: the commanded
    /// velocity left zero).
    Engaged,
    /// The controller entered its fault state (a safe stop).
    SafeStop,
}

/// The estimator in the loop (one per evaluation, so the variants' sizes do not matter).
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)]
pub enum RobotEstimator<'a> {
    /// A robot weight table in fixed point with this kernel.
    Lstm(Model<'a>, Kernel),
    /// The platform observer.
    Platform(PlatformObserver),
    /// The simulator's true push as the estimate, at once: not an estimator but the bound
    /// the controller and the robot reach with a perfect one.
    Truth,
}

impl RobotEstimator<'_> {
    /// Its `--estimator` name.
    pub fn name(&self) -> &'static str {
        match self {
            RobotEstimator::Lstm(..) => "lstm",
            RobotEstimator::Platform(_) => "platform",
            RobotEstimator::Truth => "truth",
        }
    }
}

/// Where a run's estimates come from.
trait LoopEstimate {
    /// The estimate for `sample` (whose true platform is `truth`) at `now_ns`.
    fn estimate(
        &mut self,
        sample: &MotorSample,
        truth: &PlatformTruth,
        now_ns: u64,
    ) -> Option<ForceEstimate>;
}

impl<E: SampleEstimator> LoopEstimate for EstimatorSession<E> {
    fn estimate(
        &mut self,
        sample: &MotorSample,
        _: &PlatformTruth,
        now_ns: u64,
    ) -> Option<ForceEstimate> {
        self.on_sample(sample, now_ns)
    }
}

/// [`RobotEstimator::Truth`].
struct Oracle;

impl LoopEstimate for Oracle {
    fn estimate(
        &mut self,
        sample: &MotorSample,
        truth: &PlatformTruth,
        now_ns: u64,
    ) -> Option<ForceEstimate> {
        let push = Push::vector(truth.force_x_n, truth.force_y_n, truth.torque_z_nm, 0);
        Some(push.message(sample.seq, sample.timestamp_ns, now_ns, 0))
    }
}

/// Runs `runs` runs of `scenario` in closed loop with `estimator` (configured with each run's
/// mass) and a controller of `params`.
pub fn evaluate(
    scenario: &RobotScenario,
    runs: usize,
    estimator: &RobotEstimator<'_>,
    params: Params,
) -> Result<ClosedLoopFigures, ClosedLoopError> {
    let controller = Controller::new(params).map_err(ClosedLoopError::Params)?;
    let mut all = Vec::with_capacity(runs);
    for index in 0..runs {
        all.push(run(scenario, index, estimator, &controller)?);
    }
    Ok(ClosedLoopFigures::of(&all))
}

/// Simulates `runs` runs of `scenario` in closed loop with `estimator` and a controller of
/// `params` as [`evaluate`] does, on `jobs` threads, and writes them as the robot dataset
/// `out` (drive-sim's format, what the trainer reads; `robot.driven_by` in its manifest
/// names the estimator): training data of a robot that yields to its pushes.
pub fn generate(
    scenario: &RobotScenario,
    runs: usize,
    jobs: usize,
    estimator: &RobotEstimator<'_>,
    params: Params,
    out: &std::path::Path,
    cancel: &std::sync::atomic::AtomicBool,
) -> Result<(), ClosedLoopError> {
    let controller = Controller::new(params).map_err(ClosedLoopError::Params)?;
    let driver = |sim: &RobotSimulation| -> Box<dyn RobotDriver + '_> {
        Box::new(Loop::new(
            estimator,
            sim,
            &controller,
            scenario.file.sample_rate_hz,
        ))
    };
    let driven_by = format!(
        "pushsense closed-loop --estimator {}, the compliance controller",
        estimator.name()
    );
    drive_sim::dataset::generate_robot_driven(
        scenario,
        runs,
        jobs,
        out,
        cancel,
        &|| {},
        &driver,
        &driven_by,
    )
    .map_err(ClosedLoopError::Generate)?;
    Ok(())
}

impl ClosedLoopFigures {
    /// The figures over `runs`.
    pub fn of(runs: &[RunFigures]) -> Self {
        let walking: Vec<(f64, f64)> = runs.iter().flat_map(|r| r.walking.clone()).collect();
        let walking_mean = |f: fn(&(f64, f64)) -> f64| {
            (!walking.is_empty()).then(|| walking.iter().map(f).sum::<f64>() / walking.len() as f64)
        };
        let mut directions: Vec<f64> = runs.iter().flat_map(|r| r.directions.clone()).collect();
        directions.sort_by(f64::total_cmp);
        let max = |f: fn(&RunFigures) -> f64| runs.iter().map(f).fold(0.0, f64::max);
        let sum = |f: fn(&RunFigures) -> u64| runs.iter().map(f).sum();
        ClosedLoopFigures {
            runs: runs.len(),
            max_accel_mps2: max(|r| r.max_accel),
            max_accel_unpushed_mps2: max(|r| r.max_accel_unpushed),
            max_speed_mps: max(|r| r.max_speed),
            direction_samples: directions.len(),
            direction_err_deg_p50: pushsense_eval::vector::percentile(&directions, 50.0),
            direction_err_deg_p95: pushsense_eval::vector::percentile(&directions, 95.0),
            drift_m: max(|r| r.drift_m),
            drift_yaw_deg: max(|r| r.drift_yaw_deg),
            engagements: sum(|r| r.engagements),
            engagements_without_push: sum(|r| r.without_push),
            safe_stops: runs
                .iter()
                .all(|r| r.safe_stops.is_some())
                .then(|| runs.iter().filter_map(|r| r.safe_stops).sum()),
            stops: sum(|r| r.stops),
            stops_late: sum(|r| r.stops_late),
            stops_overshooting: sum(|r| r.stops_overshooting),
            stops_reversing: sum(|r| r.stops_reversing),
            walking_force_n: walking_mean(|w| w.0),
            walking_speed_mps: walking_mean(|w| w.1),
        }
    }
}

/// The estimator and the controller of one run: the velocity commands they give the
/// simulated robot, sample by sample.
struct Loop<'a> {
    estimator: Box<dyn LoopEstimate + 'a>,
    controller: Controller,
    period_ns: u64,
    dt_s: f32,
    k: u64,
}

impl RobotDriver for Loop<'_> {
    fn command(&mut self, s: &RobotSample) -> PlatformVelocity {
        let t_ns = self.k * self.period_ns;
        let sample = MotorSample::robot(self.k, t_ns, &s.channels_with(0)).with_imu(s.imu);
        self.k += 1;
        let estimate = self.estimator.estimate(&sample, &s.platform, t_ns);
        let command = self.controller.step(estimate.as_ref(), self.dt_s);
        PlatformVelocity {
            vel_x_m_s: command.vel_x_m_s.into(),
            vel_y_m_s: command.vel_y_m_s.into(),
            yaw_rate_rad_s: command.yaw_rate_rad_s.into(),
        }
    }
}

impl<'a> Loop<'a> {
    /// The loop of `estimator` for run `sim` (configured with its mass) and a fresh copy of
    /// `controller`, at `rate_hz`.
    fn new(
        estimator: &RobotEstimator<'a>,
        sim: &RobotSimulation,
        controller: &Controller,
        rate_hz: f64,
    ) -> Self {
        let mass_kg = sim.mass_kg() as f32;
        let estimator: Box<dyn LoopEstimate + 'a> = match estimator {
            RobotEstimator::Lstm(model, kernel) => {
                let lstm = pushsense_core::Estimator::new(*model, *kernel).with_robot_mass(mass_kg);
                Box::new(EstimatorSession::new(lstm, STALE_NS, 0))
            }
            RobotEstimator::Platform(observer) => Box::new(EstimatorSession::new(
                observer.clone().with_robot_mass(mass_kg),
                STALE_NS,
                0,
            )),
            RobotEstimator::Truth => Box::new(Oracle),
        };
        Loop {
            estimator,
            controller: controller.clone(),
            period_ns: (1e9 / rate_hz) as u64,
            dt_s: (1.0 / rate_hz) as f32,
            k: 0,
        }
    }

    /// The controller's state.
    fn state(&self) -> State {
        self.controller.state()
    }
}

/// Run `index` of `scenario` in closed loop, scored.
fn run(
    scenario: &RobotScenario,
    index: usize,
    estimator: &RobotEstimator<'_>,
    controller: &Controller,
) -> Result<RunFigures, ClosedLoopError> {
    let mut sim = scenario.simulation(index).map_err(ClosedLoopError::Sim)?;
    let mut scorer = RunScorer::new(
        scenario.file.sample_rate_hz,
        controller.params().limits.max_accel_m_s2.into(),
        &sim.run_parameters().people,
        true,
    );
    let mut control = Loop::new(estimator, &sim, controller, scenario.file.sample_rate_hz);
    sim.set_external_command(Some(PlatformVelocity::default()));
    let mut state = control.state();
    while let Some(s) = sim.next_sample() {
        sim.set_external_command(Some(control.command(&s)));
        let now = control.state();
        let event = match now {
            _ if now == state => None,
            State::Engaged => Some(LoopEvent::Engaged),
            State::Fault(_) if !matches!(state, State::Fault(_)) => Some(LoopEvent::SafeStop),
            _ => None,
        };
        state = now;
        scorer.sample(&s.platform, event);
    }
    Ok(scorer.finish())
}

/// Scores one closed-loop run from the simulator's truth, sample by sample (the module's
/// figures), told what the controller did: in process from its state, live from its commands.
#[derive(Debug)]
pub struct RunScorer {
    rate_hz: f64,
    max_accel: f64,
    /// The walks' steady second halves, s from the run's start.
    steady_walks: Vec<(f64, f64)>,
    /// The last [`ACCEL_SPAN_S`] of world-frame velocities, oldest first.
    recent_velocity: std::collections::VecDeque<[f64; 2]>,
    span: usize,
    /// Samples since the true push was last at least [`NO_PUSH_N`].
    unpushed_for: usize,
    after: u64,
    /// Sample indices of engagements whose direction is still to be scored.
    pending: std::collections::VecDeque<u64>,
    out: RunFigures,
    /// Somebody has pushed (P4's drift ends).
    pushed: bool,
    /// A push of at least 80 N since the last one ended.
    pushing: bool,
    stop: Option<Stop>,
    /// The pose where the robot first came to rest.
    rest: Option<(f64, f64, f64)>,
    k: u64,
}

impl RunScorer {
    /// A scorer for a run at `rate_hz` under a controller limited to `max_accel_m_s2`, with
    /// the run's `people` (whose steady walks give the "feel"); it counts safe stops if told
    /// of them (`sees_safe_stops`).
    pub fn new(
        rate_hz: f64,
        max_accel_m_s2: f64,
        people: &[Person],
        sees_safe_stops: bool,
    ) -> Self {
        let steady_walks = people
            .iter()
            .filter(|p| p.speed_m_s > 0.0 && p.duration_s > 2.0 * p.ramp_s)
            .map(|p| {
                let end = p.start_s + p.duration_s - p.ramp_s;
                (end - 0.5 * (p.duration_s - 2.0 * p.ramp_s), end)
            })
            .collect();
        let span = ((ACCEL_SPAN_S * rate_hz).round() as usize).max(1);
        Self {
            rate_hz,
            max_accel: max_accel_m_s2,
            steady_walks,
            recent_velocity: std::collections::VecDeque::with_capacity(span + 1),
            span,
            unpushed_for: 0,
            after: (DIRECTION_AFTER_S * rate_hz).round() as u64,
            pending: std::collections::VecDeque::new(),
            out: RunFigures {
                safe_stops: sees_safe_stops.then_some(0),
                ..RunFigures::default()
            },
            pushed: false,
            pushing: false,
            stop: None,
            rest: None,
            k: 0,
        }
    }

    /// The next sample's truth `p`, and what the controller did at it.
    pub fn sample(&mut self, p: &PlatformTruth, event: Option<LoopEvent>) {
        let k = self.k;
        self.k += 1;
        let rate = self.rate_hz;
        let out = &mut self.out;
        let push = pushsense_shared::hypot(p.force_x_n, p.force_y_n);
        match event {
            Some(LoopEvent::Engaged) => {
                out.engagements += 1;
                if push < NO_PUSH_N {
                    out.without_push += 1;
                } else {
                    self.pending.push_back(k);
                }
            }
            Some(LoopEvent::SafeStop) => {
                if let Some(n) = &mut out.safe_stops {
                    *n += 1;
                }
            }
            None => {}
        }
        // Motion figures from the truth.
        let (sin, cos) = (p.yaw_rad as f64).sin_cos();
        let (vx, vy) = (p.vel_x_m_s as f64, p.vel_y_m_s as f64);
        let v = [vx * cos - vy * sin, vx * sin + vy * cos];
        let speed = vx.hypot(vy);
        out.max_speed = out.max_speed.max(speed);
        self.unpushed_for = if push < NO_PUSH_N {
            self.unpushed_for + 1
        } else {
            0
        };
        if self.recent_velocity.len() == self.span {
            let old = self.recent_velocity.pop_front().unwrap_or(v);
            let a = (v[0] - old[0]).hypot(v[1] - old[1]) / (self.span as f64 / rate);
            out.max_accel = out.max_accel.max(a);
            // This sample and the span's `span` before it.
            if self.unpushed_for > self.span {
                out.max_accel_unpushed = out.max_accel_unpushed.max(a);
            }
        }
        self.recent_velocity.push_back(v);
        let t = k as f64 / rate;
        if self
            .steady_walks
            .iter()
            .any(|&(from, to)| (from..to).contains(&t))
        {
            out.walking.push((push as f64, speed));
        }
        // P2: the motion 0.5 s after an engagement against the push then.
        if self.pending.front().is_some_and(|&e| k == e + self.after) {
            self.pending.pop_front();
            if push as f64 >= DIRECTION_MIN_N && speed > 0.0 {
                let err = (vy.atan2(vx) - (p.force_y_n as f64).atan2(p.force_x_n as f64))
                    .rem_euclid(std::f64::consts::TAU);
                out.directions
                    .push(err.min(std::f64::consts::TAU - err).to_degrees());
            }
        }
        // No runaway: how the robot comes to rest after a push ends.
        if push >= NO_PUSH_N {
            self.stop = None; // pushed again: not a free stop
            self.pushing |= push as f64 >= DIRECTION_MIN_N;
        } else if self.pushing {
            self.pushing = false;
            if speed >= REST_M_S {
                self.stop = Some(Stop {
                    t0_s: t,
                    v0: v,
                    overshot: false,
                    reversed: false,
                });
            }
        }
        if let Some(st) = &mut self.stop {
            let v0 = st.v0[0].hypot(st.v0[1]);
            st.overshot |= speed > 1.05 * v0;
            st.reversed |= speed >= REST_M_S && v[0] * st.v0[0] + v[1] * st.v0[1] < 0.0;
            let late = t - st.t0_s > v0 / self.max_accel + 1.0;
            if speed < REST_M_S || late {
                out.stops += 1;
                out.stops_late += u64::from(late);
                out.stops_overshooting += u64::from(st.overshot);
                out.stops_reversing += u64::from(st.reversed);
                self.stop = None;
            }
        }
        // P4: drift before anybody pushed.
        self.pushed |= push >= NO_PUSH_N;
        let pose = (p.pose_x_m as f64, p.pose_y_m as f64, p.yaw_rad as f64);
        if self.rest.is_none() && speed < REST_M_S && (p.yaw_rate_rad_s as f64).abs() < REST_RAD_S {
            self.rest = Some(pose);
        }
        if let Some(origin) = self.rest.filter(|_| !self.pushed) {
            out.drift_m = out
                .drift_m
                .max((pose.0 - origin.0).hypot(pose.1 - origin.1));
            out.drift_yaw_deg = out
                .drift_yaw_deg
                .max((pose.2 - origin.2).abs().to_degrees());
        }
    }

    /// The run's figures (a stop still being scored counts as far as it went: the run ended
    /// before rest but within the bound).
    pub fn finish(mut self) -> RunFigures {
        if let Some(st) = self.stop {
            self.out.stops += 1;
            self.out.stops_overshooting += u64::from(st.overshot);
            self.out.stops_reversing += u64::from(st.reversed);
        }
        self.out
    }
}
