//! `drive-sim run`: publishes a scenario's samples live over iceoryx2.
//!
//! Each sample is simulated ahead of its deadline, then the publisher sleeps until the
//! deadline with `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)` — absolute deadlines
//! `start + k·period`, so the rate does not drift whatever the per-tick work — and publishes
//! the [`MotorSample`] on `pushsense/<drive>/samples` and the matching [`GroundTruth`] (same
//! sequence number and timestamp) on `…/truth`. Timestamps are CLOCK_MONOTONIC at publication.
//! A tick published more than `late_us` after its deadline counts as late; a publisher more
//! than 100 periods behind skips ahead (counted as a resync) instead of bursting.
//!
//! iceoryx2 keeps no history (see `ServiceSettings`): samples sent before a subscriber exists
//! are not seen by it, and a subscriber that has not yet connected when the publisher exits
//! loses the publisher's samples. `wait_subscribers` (wait for N subscribers on both services
//! before the first sample) and `linger` (stay alive after the last sample) make short,
//! as-fast-as-possible runs complete for their consumers.

use std::time::Duration;

use pushsense_shared::clock::{monotonic_ns, sleep_until};
use pushsense_shared::ipc::{self, StreamPublisher};
use pushsense_shared::{DriveId, GroundTruth, MotorChannel, MotorSample, Stream, motor_flags};

use drive_sim::Scenario;

/// How fast to publish.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Pace {
    /// At the scenario's sample rate, on absolute CLOCK_MONOTONIC deadlines.
    Realtime,
    /// As fast as possible (no sleeping).
    Max,
}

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
    /// Ticks published more than the lateness bound after their deadline.
    pub late_ticks: u64,
    /// Largest lateness seen, µs.
    pub max_late_us: f64,
    /// Times the publisher fell more than 100 periods behind and skipped ahead.
    pub resyncs: u64,
    /// `true` if SIGINT/SIGTERM ended the run.
    pub stopped_by_signal: bool,
}

/// Publishes `scenario` until its runs end (or forever with `repeat`) or a termination
/// signal arrives.
pub fn run(scenario: &Scenario, options: &LiveOptions) -> anyhow::Result<LiveReport> {
    let node = ipc::node(&options.domain, "drive-sim")?;
    // Each send also notifies the stream's event service, so subscribers can block.
    let sample_pub =
        StreamPublisher::<MotorSample>::create(&node, &options.drive, Stream::Samples)?;
    let truth_pub = StreamPublisher::<GroundTruth>::create(&node, &options.drive, Stream::Truth)?;

    if options.wait_subscribers > 0 {
        tracing::info!(count = options.wait_subscribers, "waiting for subscribers");
        let count = options.wait_subscribers;
        if !ipc::wait_until(&node, || {
            sample_pub.subscriber_count() >= count && truth_pub.subscriber_count() >= count
        }) {
            return Ok(LiveReport {
                stopped_by_signal: true,
                ..LiveReport::default()
            });
        }
    }

    let period_ns = (1e9 / scenario.file.sample_rate_hz).round() as u64;
    let family = scenario.file.runs.max(1);
    let mut report = LiveReport::default();
    let mut seq = 0u64;
    let mut deadline = monotonic_ns() + period_ns;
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
            if node.wait(Duration::ZERO).is_err() {
                report.stopped_by_signal = true;
                break 'runs;
            }
            if options.pace == Pace::Realtime {
                while monotonic_ns() < deadline {
                    sleep_until(deadline);
                    if node.wait(Duration::ZERO).is_err() {
                        report.stopped_by_signal = true;
                        break 'runs;
                    }
                }
            }
            let now = monotonic_ns();
            let channel = MotorChannel {
                dc_current_a: x.dc_current_a as f32,
                dc_voltage_v: x.dc_voltage_v as f32,
                speed_rpm: x.speed_rpm as f32,
                motor_current_a: x.motor_current_a as f32,
                flags: motor_flags::SIMULATED,
            };
            sample_pub.send(MotorSample::single(seq, now, channel))?;
            truth_pub.send(GroundTruth {
                seq,
                timestamp_ns: now,
                external_force_n: x.external_force_n as f32,
                load_torque_nm: x.load_torque_nm as f32,
                noise_torque_nm: x.noise_torque_nm as f32,
                label_n: x.label_n as f32,
            })?;
            seq += 1;
            report.published += 1;
            if options.pace == Pace::Realtime {
                let late = now.saturating_sub(deadline);
                if late > options.late_ns {
                    report.late_ticks += 1;
                    if report.late_ticks.is_power_of_two() {
                        tracing::warn!(
                            seq,
                            late_us = late as f64 / 1e3,
                            late_ticks = report.late_ticks,
                            "late tick"
                        );
                    }
                }
                report.max_late_us = report.max_late_us.max(late as f64 / 1e3);
                deadline += period_ns;
                if now > deadline + 100 * period_ns {
                    report.resyncs += 1;
                    deadline = now + period_ns;
                }
            }
        }
        if !options.repeat {
            break;
        }
        run_index = (run_index + 1) % family;
    }
    if !report.stopped_by_signal && !ipc::linger(&node, options.linger) {
        report.stopped_by_signal = true;
    }
    tracing::info!(
        published = report.published,
        runs = report.runs,
        late_ticks = report.late_ticks,
        max_late_us = report.max_late_us,
        resyncs = report.resyncs,
        stopped_by_signal = report.stopped_by_signal,
        "stopped"
    );
    Ok(report)
}
