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

use pushsense_shared::ipc::{self, SamplePublisher};
use pushsense_shared::pace::{Pace, PaceStats, Pacer};
use pushsense_shared::{DriveId, motor_flags};

use drive_sim::Scenario;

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
}

/// Publishes `scenario` until its runs end (or forever with `repeat`) or a termination
/// signal arrives.
pub fn run(scenario: &Scenario, options: &LiveOptions) -> anyhow::Result<LiveReport> {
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
    let period_ns = (1e9 / scenario.file.sample_rate_hz).round() as u64;
    let family = scenario.file.runs.max(1);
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
        let mut sim = scenario.simulation(run_index)?;
        report.runs += 1;
        tracing::debug!(run = run_index, "run started");
        while let Some(x) = sim.next_sample() {
            // iceoryx2 records SIGINT/SIGTERM; it reports them here.
            let running = || ipc::running(&node);
            if !running()
                || (options.pace == Pace::Realtime && !pacer.sleep_until_due(seq, running))
            {
                report.stopped_by_signal = true;
                break 'runs;
            }
            let now = publisher.publish(seq, x.channel(motor_flags::SIMULATED), Some(x.truth()))?;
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
