//! `pushsense demo robot`: the live closed loop as three OS processes over iceoryx2 in a
//! private domain — `drive-sim run --cmd-vel` (a robot scenario with a scripted person),
//! `pushsense-runtime run` (the robot estimator) and `pushsense-controller run`, whose
//! commands drive-sim's robot obeys — watched from the truth, force and cmd_vel streams,
//! scored with the in-process closed loop's figures ([`crate::closed_loop`]) and drawn as a
//! top-down trajectory (PNG).
//!
//! Live, the scorer is told a motion started when the commanded velocity left zero (the
//! controller's `Idle` command is exactly zero); safe stops are not counted (`null`: the
//! controller's log has them, including the one before the first sample, when only the
//! runtime's stale heartbeats come, and the one after the last). The same run is also evaluated in one process with the same estimator,
//! so the live figures can be read against the deterministic ones.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use pushsense_shared::ipc::{StreamListener, StreamSubscriber};
use pushsense_shared::{DriveId, Stream, VelocityCommand, hypot};
use serde::Serialize;

use drive_sim::robot::RobotScenario;
use drive_sim::robot::plot::{LoopTrace, plot_closed_loop};

use crate::closed_loop::{self, ClosedLoopFigures, LoopEvent, RobotEstimator, RunScorer};
use crate::collector::Collector;
use crate::proc::{Proc, binary};

/// The robot id in the demo's service names.
const ROBOT: &str = "robot0";
/// A progress line every this many seconds of the run.
const LINE_EVERY_S: f64 = 0.5;

/// What the demo runs.
#[derive(Debug, Clone)]
pub struct RobotDemoOptions {
    /// Robot scenario (runs from its first run).
    pub scenario: PathBuf,
    /// Family seed override (default: the scenario's).
    pub seed: Option<u64>,
    /// `pushsense-runtime run --estimator`: `lstm` or `platform`.
    pub estimator: &'static str,
    /// `--model` for the runtime (LSTM; default: its embedded robot model).
    pub model: Option<PathBuf>,
    /// Where the trajectory PNG goes.
    pub plot: PathBuf,
    /// `--rate-hz` for the controller (default: the scenario's sample rate).
    pub controller_rate_hz: Option<u32>,
    /// The children's logs.
    pub log_dir: PathBuf,
    /// Print a line every 0.5 s of the run.
    pub progress: bool,
}

/// What the demo measured.
#[derive(Debug, Clone, Serialize)]
pub struct RobotDemoReport {
    /// The live run's figures (the closed loop's keys).
    pub live: ClosedLoopFigures,
    /// The same run in one process with the same estimator and controller.
    pub in_process: ClosedLoopFigures,
    /// Samples drive-sim published (truths received here).
    pub samples: usize,
    /// Of them, without an estimate received here.
    pub samples_without_estimate: usize,
    /// Velocity commands received here.
    pub commands: usize,
    /// Of the samples, those before the first command arrived (the robot held still).
    pub samples_before_first_command: usize,
    /// CPU of the runtime process while drive-sim played, % of one core.
    pub runtime_cpu_percent: Option<f64>,
    /// CPU of the controller process then, % of one core (the "the live loop adds").
    pub controller_cpu_percent: Option<f64>,
    /// The trajectory PNG.
    pub plot: PathBuf,
}

/// Runs the demo (see the module docs); `estimator` is the in-process twin of
/// `options.estimator`.
pub fn run(options: &RobotDemoOptions, estimator: &RobotEstimator<'_>) -> Result<RobotDemoReport> {
    let mut scenario = RobotScenario::load(&options.scenario)?;
    if let Some(seed) = options.seed {
        scenario.file.seed = seed;
    }
    let sim = scenario.simulation(0)?;
    let people = sim.run_parameters().people.clone();
    let mass = format!("{}", sim.mass_kg());
    let rate = scenario.file.sample_rate_hz;
    drop(sim);
    let bins = [
        binary("pushsense-runtime", "pushsense-runtime")?,
        binary("pushsense-controller", "pushsense-controller")?,
        binary("drive-sim", "drive-sim")?,
    ];
    let domain = format!("demo-robot-{}", std::process::id());
    let robot = DriveId::new(ROBOT)?;
    std::fs::create_dir_all(&options.log_dir)
        .with_context(|| format!("cannot create {}", options.log_dir.display()))?;
    let log = |name: &str| options.log_dir.join(format!("{name}.log"));

    let mut collector = Collector::open(&domain, &robot, "demo")?;
    let listener = StreamListener::create(collector.node(), &robot, Stream::Force)?;
    let commands_in =
        StreamSubscriber::<VelocityCommand>::create(collector.node(), &robot, Stream::CmdVel)?;
    let mut rt_args = vec![
        "run",
        "--domain",
        &domain,
        "--drive",
        ROBOT,
        "--estimator",
        options.estimator,
        "--robot-mass-kg",
        &mass,
        "--stats-s",
        "0",
    ];
    let model = options.model.as_ref().map(|m| m.display().to_string());
    if let Some(m) = &model {
        rt_args.extend(["--model", m.as_str()]);
    }
    let mut runtime = Proc::spawn_logged("pushsense-runtime", &bins[0], &rt_args, &log("runtime"))?;
    if let Err(e) = collector.wait_for_runtime(Duration::from_secs(20)) {
        bail!(
            "the runtime did not start ({e}; exit {:?}). Its log:\n{}",
            runtime.try_exit(),
            Proc::log_tail(&log("runtime"), 20)
        );
    }
    let ctl_rate = options
        .controller_rate_hz
        .unwrap_or(rate.round() as u32)
        .to_string();
    let ctl_args = [
        "run",
        "--domain",
        &domain,
        "--drive",
        ROBOT,
        "--rate-hz",
        &ctl_rate,
    ];
    let mut controller = Proc::spawn_logged(
        "pushsense-controller",
        &bins[1],
        &ctl_args,
        &log("controller"),
    )?;
    let mut commands: Vec<VelocityCommand> = Vec::new();
    let up = Instant::now();
    while commands.is_empty() {
        while let Some(c) = commands_in.receive()? {
            commands.push(c);
        }
        if let Some(code) = controller.try_exit() {
            bail!(
                "the controller exited (code {code}). Its log:\n{}",
                Proc::log_tail(&log("controller"), 20)
            );
        }
        if up.elapsed() > Duration::from_secs(20) {
            bail!("no command from the controller within 20 s");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let seed = scenario.file.seed.to_string();
    let scenario_path = options.scenario.display().to_string();
    let sim_args = [
        "run",
        "--scenario",
        &scenario_path,
        "--seed",
        &seed,
        "--cmd-vel",
        "--domain",
        &domain,
        "--drive",
        ROBOT,
        "--wait-subscribers",
        "1",
    ];
    let cpu_before = (runtime.cpu_ns(), controller.cpu_ns(), Instant::now());
    let mut sim = Proc::spawn_logged("drive-sim", &bins[2], &sim_args, &log("drive-sim"))?;
    if options.progress {
        println!(
            "pushsense demo robot — domain '{domain}', {}, {} kg, estimator {}",
            options.scenario.display(),
            mass,
            options.estimator
        );
        println!("runtime, controller and drive-sim up; the person's scripted pushes follow");
        println!();
        println!("    time   true push       estimate        command   speed    position");
    }
    let deadline = Instant::now() + Duration::from_secs_f64(scenario.file.duration_s + 60.0);
    let mut progress = Progress::default();
    let every = ((LINE_EVERY_S * rate).round() as u64).max(1);
    let cpu_after = loop {
        listener.wait(Duration::from_millis(10))?;
        collector.drain()?;
        while let Some(c) = commands_in.receive()? {
            commands.push(c);
        }
        if options.progress {
            progress.print(&collector, &commands, every, rate);
        }
        if let Some(code) = sim.try_exit() {
            if code != 0 {
                bail!(
                    "drive-sim failed (exit {code}). Its log:\n{}",
                    Proc::log_tail(&log("drive-sim"), 20)
                );
            }
            break (runtime.cpu_ns(), controller.cpu_ns(), Instant::now());
        }
        for (name, p) in [("runtime", &mut runtime), ("controller", &mut controller)] {
            if let Some(code) = p.try_exit() {
                bail!(
                    "the {name} exited (code {code}). Its log:\n{}",
                    Proc::log_tail(&log(name), 20)
                );
            }
        }
        if Instant::now() > deadline {
            bail!("the run did not end within its duration + 60 s");
        }
    };
    // Whatever was still in flight, then the two consumers stop.
    std::thread::sleep(Duration::from_millis(100));
    collector.drain()?;
    while let Some(c) = commands_in.receive()? {
        commands.push(c);
    }
    for (name, p) in [("runtime", &mut runtime), ("controller", &mut controller)] {
        p.signal(libc::SIGTERM);
        let code = p.wait_exit(Duration::from_secs(10))?;
        if code != 0 {
            bail!("the {name} exited with {code} on SIGTERM");
        }
    }
    let wall_ns = cpu_after.2.duration_since(cpu_before.2).as_nanos() as f64;
    let percent = |before: Option<u64>, after: Option<u64>| {
        Some(100.0 * after?.checked_sub(before?)? as f64 / wall_ns).filter(|p| p.is_finite())
    };
    let (runtime_cpu_percent, controller_cpu_percent) = (
        percent(cpu_before.0, cpu_after.0),
        percent(cpu_before.1, cpu_after.1),
    );
    let (trace, live) = score(&collector, &commands, rate, &people)?;
    let samples_before_first_command = trace.command.iter().take_while(|c| c[0].is_nan()).count();
    plot_closed_loop(
        &LoopTrace {
            title: format!(
                "pushsense demo robot: {} kg, estimator {}, live",
                mass, options.estimator
            ),
            ..trace.clone()
        },
        &options.plot,
    )?;
    let in_process = closed_loop::evaluate(
        &scenario,
        1,
        estimator,
        pushsense_controller::Params::REFERENCE,
    )?;
    Ok(RobotDemoReport {
        live,
        in_process,
        samples: trace.truth.len(),
        samples_without_estimate: trace.estimate.iter().filter(|e| e[0].is_nan()).count(),
        commands: commands.len(),
        samples_before_first_command,
        runtime_cpu_percent,
        controller_cpu_percent,
        plot: options.plot.clone(),
    })
}

/// The run sample by sample (the command in force at each: the newest made before the
/// sample was published; NaN before the first), scored live.
fn score(
    collector: &Collector,
    commands: &[VelocityCommand],
    rate: f64,
    people: &[pushsense_shared::robot::Person],
) -> Result<(LoopTrace, ClosedLoopFigures)> {
    let estimates: std::collections::HashMap<u64, [f32; 2]> = collector
        .estimates
        .iter()
        .map(|e| (e.sample_seq, [e.force_x_n, e.force_y_n]))
        .collect();
    let mut commands = commands.to_vec();
    commands.sort_by_key(|c| c.timestamp_ns);
    let mut scorer = RunScorer::new(
        rate,
        pushsense_controller::Params::REFERENCE
            .limits
            .max_accel_m_s2
            .into(),
        people,
        false,
    );
    let mut trace = LoopTrace {
        rate_hz: rate,
        ..LoopTrace::default()
    };
    let mut next = 0;
    let mut moving = false;
    for (expected, (&seq, t)) in collector.truth_by_seq.iter().enumerate() {
        if seq != expected as u64 {
            bail!("truth of sample {expected} missing (next received: {seq})");
        }
        while commands
            .get(next)
            .is_some_and(|c| c.timestamp_ns <= t.timestamp_ns)
        {
            next += 1;
        }
        let command = next.checked_sub(1).map_or([f32::NAN; 2], |i| {
            [commands[i].vel_x_m_s, commands[i].vel_y_m_s]
        });
        let now_moving = hypot(command[0], command[1]) > 0.0;
        let event = (now_moving && !moving).then_some(LoopEvent::Engaged);
        moving = now_moving;
        scorer.sample(&t.platform, event);
        trace.truth.push(t.platform);
        trace.command.push(command);
        trace
            .estimate
            .push(estimates.get(&seq).copied().unwrap_or([f32::NAN; 2]));
    }
    Ok((trace, ClosedLoopFigures::of(&[scorer.finish()])))
}

/// The progress lines printed so far.
#[derive(Debug, Default)]
struct Progress {
    /// The next sample to show.
    next: u64,
    /// Estimates before this index are of samples already shown.
    estimate: usize,
}

impl Progress {
    /// Prints a line for every `every`-th sample whose truth, estimate (or a later one: it
    /// was lost) and command are in.
    fn print(&mut self, c: &Collector, commands: &[VelocityCommand], every: u64, rate: f64) {
        let newest_command = commands.last().map_or(0, |c| c.timestamp_ns);
        while let Some(t) = c.truth_by_seq.get(&self.next) {
            while c
                .estimates
                .get(self.estimate)
                .is_some_and(|e| e.sample_seq < self.next)
            {
                self.estimate += 1;
            }
            let Some(e) = c.estimates.get(self.estimate) else {
                break; // its estimate is not drained yet
            };
            if t.timestamp_ns > newest_command {
                break; // nor its command
            }
            let estimate = if e.sample_seq == self.next {
                vector(e.force_x_n, e.force_y_n)
            } else {
                format!("{:>14}", "(lost)")
            };
            let command = commands
                .iter()
                .rev()
                .find(|c| c.timestamp_ns <= t.timestamp_ns)
                .map_or(0.0, |c| hypot(c.vel_x_m_s, c.vel_y_m_s));
            let p = t.platform;
            println!(
                "{:>6.2} s  {}  {}  {:>5.2} m/s  {:>5.2} m/s  ({:>5.2}, {:>5.2}) m",
                self.next as f64 / rate,
                vector(p.force_x_n, p.force_y_n),
                estimate,
                command,
                hypot(p.vel_x_m_s, p.vel_y_m_s),
                p.pose_x_m,
                p.pose_y_m
            );
            self.next += every;
        }
    }
}

/// A push as `123 N @ -90°` (robot frame), blank below 5 N.
fn vector(fx: f32, fy: f32) -> String {
    let n = hypot(fx, fy);
    if n.is_finite() && n >= 5.0 {
        format!("{n:>5.0} N @ {:>4.0}°", fy.atan2(fx).to_degrees())
    } else {
        format!("{:>14}", "–")
    }
}
