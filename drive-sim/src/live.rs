//! `drive-sim run`: publishes a scenario's samples live over iceoryx2.
//!
//! Each sample is simulated ahead of its deadline, then published at it by the one
//! [`SamplePublisher`]: the [`pushsense_shared::MotorSample`] on `pushsense/<drive>/samples`
//! and the matching [`pushsense_shared::GroundTruth`] (same sequence number and timestamp) on
//! `…/truth`, timestamps CLOCK_MONOTONIC at publication and strictly rising. Pacing is the
//! shared [`Pacer`]: absolute deadlines `start + k·period`, late ticks counted, more than
//! [`pushsense_shared::pace::RESYNC_PERIODS`] periods behind it skips ahead (a resync).
//!
//! iceoryx2 keeps no history (see `ServiceSettings`): samples sent before a subscriber exists
//! are not seen by it, and a subscriber that has not yet connected when the publisher exits
//! loses the publisher's samples. `wait_subscribers` (wait for N subscribers on both services
//! before the first sample) and `linger` (stay alive after the last sample) make short,
//! as-fast-as-possible runs complete for their consumers.

use std::time::Duration;

use pushsense_shared::clock::monotonic_ns;
use pushsense_shared::ipc::{self, SamplePublisher, StreamSubscriber};
use pushsense_shared::pace::{Pace, PaceStats, Pacer};
use pushsense_shared::{DriveId, Stream, VelocityCommand};

use drive_sim::robot::AnyScenario;
use drive_sim::robot::command::CommandHold;

/// What `run` does.
#[derive(Debug, Clone)]
pub struct LiveOptions {
    /// iceoryx2 domain.
    pub domain: String,
    /// Drive id in the service names.
    pub drive: DriveId,
    /// Pacing.
    pub pace: Pace,
    /// Loop over the family's runs forever (until SIGINT/SIGTERM).
    pub repeat: bool,
    /// First run index of the family.
    pub first_run: usize,
    /// Lateness above which a tick counts as late, ns.
    pub late_ns: u64,
    /// Subscribers to wait for on both services before the first sample.
    pub wait_subscribers: usize,
    /// How long to stay alive after the last sample (subscribers drain their queues).
    pub linger: Duration,
    /// A robot scenario obeys `pushsense/<drive>/cmd_vel` instead of its command timeline.
    pub cmd_vel: bool,
}

/// What a `run` did.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct LiveReport {
    /// Samples published (and truths).
    pub published: u64,
    /// Runs started.
    pub runs: u64,
    /// Lateness and resyncs (real-time pace).
    #[serde(flatten)]
    pub pace: PaceStats,
    /// `true` if SIGINT/SIGTERM ended the run.
    pub stopped_by_signal: bool,
    /// Live velocity commands taken (robot with `cmd_vel`).
    pub commands: u64,
    /// Live velocity commands ignored as not finite.
    pub commands_rejected: u64,
}

/// One run being published: a motor's or a robot's (with its live command, if any).
enum Producer {
    Motor(Box<drive_sim::Simulation>),
    Robot(Box<drive_sim::robot::RobotSimulation>),
}

/// Publishes `scenario` until its runs end (or forever with `repeat`) or a termination
/// signal arrives. A robot's samples carry its four motor channels; with `cmd_vel` the
/// newest live command drives it ([`CommandHold`]: held 200 ms, then ramped to a stop).
pub fn run(scenario: &AnyScenario, options: &LiveOptions) -> anyhow::Result<LiveReport> {
    let node = ipc::node(&options.domain, "drive-sim")?;
    let mut publisher = SamplePublisher::create(&node, &options.drive, true)?;
    let mut report = LiveReport::default();
    if !publisher.wait_for_subscribers(&node, options.wait_subscribers) {
        report.stopped_by_signal = true;
        return Ok(report);
    }
    options
        .pace
        .warn_if_outrunning(publisher.subscriber_count());
    let (rate_hz, family) = match scenario {
        AnyScenario::Motor(s) => (s.file.sample_rate_hz, s.file.runs),
        AnyScenario::Robot(s) => (s.file.sample_rate_hz, s.file.runs),
    };
    let period_ns = (1e9 / rate_hz).round() as u64;
    let family = family.max(1);
    let commands = match scenario {
        AnyScenario::Robot(_) if options.cmd_vel => Some(
            StreamSubscriber::<VelocityCommand>::create(&node, &options.drive, Stream::CmdVel)?,
        ),
        _ => None,
    };
    anyhow::ensure!(
        commands.is_some() || !options.cmd_vel,
        "--cmd-vel needs a robot scenario (one with a [robot] table)"
    );
    let mut hold = CommandHold::default();
    let mut pacer = Pacer::start(period_ns, options.late_ns, 0);
    let mut seq = 0u64;
    let mut run_index = options.first_run % family;
    tracing::info!(
        domain = %options.domain,
        drive = %options.drive,
        pace = ?options.pace,
        period_us = period_ns as f64 / 1e3,
        "publishing"
    );
    'runs: loop {
        let mut producer = match scenario {
            AnyScenario::Motor(s) => Producer::Motor(Box::new(s.simulation(run_index)?)),
            AnyScenario::Robot(s) => Producer::Robot(Box::new(s.simulation(run_index)?)),
        };
        report.runs += 1;
        tracing::debug!(run = run_index, "run started");
        loop {
            // The command for the coming sample: the newest received, or its decay.
            if let (Some(sub), Producer::Robot(sim)) = (&commands, &mut producer) {
                while let Some(c) = sub.receive()? {
                    hold.receive(&c, monotonic_ns());
                    report.commands += u64::from(c.is_finite());
                }
                sim.set_external_command(Some(hold.at(monotonic_ns())));
            }
            let sample = match &mut producer {
                Producer::Motor(sim) => {
                    let flags = sim.channel_flags();
                    sim.next_sample()
                        .map(|x| (vec![x.channel(flags)], x.truth(), None))
                }
                Producer::Robot(sim) => sim
                    .next_sample()
                    .map(|x| (x.channels.clone(), x.truth(), Some((x.platform, x.imu)))),
            };
            let Some((channels, truth, robot)) = sample else {
                break;
            };
            // iceoryx2 records SIGINT/SIGTERM; it reports them here.
            let running = || ipc::running(&node);
            if !running()
                || (options.pace == Pace::Realtime && !pacer.sleep_until_due(seq, running))
            {
                report.stopped_by_signal = true;
                break 'runs;
            }
            let now = match robot {
                None => publisher.publish(seq, channels[0], Some(truth))?,
                Some((p, imu)) => publisher.publish_robot(seq, &channels, imu, Some((truth, p)))?,
            };
            if options.pace == Pace::Realtime {
                pacer.account(seq, now);
            }
            seq += 1;
            report.published += 1;
        }
        if !options.repeat {
            break;
        }
        run_index = (run_index + 1) % family;
    }
    report.pace = pacer.stats();
    report.commands_rejected = hold.rejected;
    if !report.stopped_by_signal && !ipc::linger(&node, options.linger) {
        report.stopped_by_signal = true;
    }
    tracing::info!(
        published = report.published,
        runs = report.runs,
        late_ticks = report.pace.late_ticks,
        max_late_us = report.pace.max_late_us,
        resyncs = report.pace.resyncs,
        stopped_by_signal = report.stopped_by_signal,
        "stopped"
    );
    Ok(report)
}
