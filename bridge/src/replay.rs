//! Replays: a [`TickSource`] (a CSV or `candump` log on the grid, or a drive-sim dataset)
//! published by a [`Publisher`], paced in real time or as fast as possible, once or in a
//! loop.
//!
//! Sequence numbers are the ticks' running indices: they keep rising across `--loop`
//! passes, as drive-sim's do across `--repeat` runs, so every (sample, truth) pair of a
//! looped replay has its own number and the runtime carries its state on (it resets only on
//! a publisher restart, a sequence number that does not increase). Realtime pacing puts tick
//! `i` at `start + i · period` on absolute CLOCK_MONOTONIC deadlines; a tick without a sample
//! (a silent stretch of the log) takes its time but publishes nothing.

use std::fmt;
use std::time::Duration;

use drive_sim::Dataset;
use pushsense_shared::clock::{monotonic_ns, sleep_until};
use pushsense_shared::ipc::IpcError;
use pushsense_shared::{MotorChannel, motor_flags};

use crate::candump::{CandumpCounters, CandumpError, CandumpSource};
use crate::csv::{CsvError, CsvSource};
use crate::publish::Publisher;
use crate::timeline::{Grid, Tick, Truth};

/// How fast to publish.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Pace {
    /// One sample per period, on absolute CLOCK_MONOTONIC deadlines.
    Realtime,
    /// As fast as possible (no sleeping).
    Max,
}

/// Why a replay failed.
#[derive(Debug)]
pub enum ReplayError {
    /// The CSV log.
    Csv(CsvError),
    /// The `candump` log.
    Candump(CandumpError),
    /// The dataset.
    Dataset(drive_sim::DatasetError),
    /// A dataset run index beyond its runs.
    Run {
        /// Asked for.
        run: usize,
        /// Runs in the dataset.
        runs: usize,
    },
    /// Publishing failed.
    Ipc(IpcError),
    /// The live CAN interface.
    Can(crate::can::CanError),
    /// A `--loop` pass produced no tick (nothing to replay).
    Empty,
    /// The dataset's sample rate is not a positive number.
    Rate(f64),
}

impl fmt::Display for ReplayError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ReplayError::Csv(e) => write!(f, "{e}"),
            ReplayError::Candump(e) => write!(f, "{e}"),
            ReplayError::Dataset(e) => write!(f, "{e}"),
            ReplayError::Run { run, runs } => {
                write!(f, "--run {run}: the dataset has {runs} runs")
            }
            ReplayError::Ipc(e) => write!(f, "{e}"),
            ReplayError::Can(e) => write!(f, "{e}"),
            ReplayError::Empty => f.write_str("the log has no sample to replay"),
            ReplayError::Rate(r) => {
                write!(
                    f,
                    "the dataset's sample_rate_hz {r} is not a positive number"
                )
            }
        }
    }
}

impl core::error::Error for ReplayError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            ReplayError::Csv(e) => Some(e),
            ReplayError::Candump(e) => Some(e),
            ReplayError::Dataset(e) => Some(e),
            ReplayError::Ipc(e) => Some(e),
            ReplayError::Can(e) => Some(e),
            ReplayError::Run { .. } | ReplayError::Empty | ReplayError::Rate(_) => None,
        }
    }
}

impl From<CsvError> for ReplayError {
    fn from(e: CsvError) -> Self {
        ReplayError::Csv(e)
    }
}

impl From<CandumpError> for ReplayError {
    fn from(e: CandumpError) -> Self {
        ReplayError::Candump(e)
    }
}

impl From<IpcError> for ReplayError {
    fn from(e: IpcError) -> Self {
        ReplayError::Ipc(e)
    }
}

/// Ticks to publish, pass by pass.
pub trait TickSource {
    /// The next tick of this pass, `None` when the pass is over.
    fn next_tick(&mut self) -> Result<Option<Tick>, ReplayError>;
    /// Starts another pass (indices continue).
    fn restart(&mut self) -> Result<(), ReplayError>;
    /// The `candump` counters, for a `candump` source.
    fn candump_counters(&self) -> Option<CandumpCounters> {
        None
    }
}

impl TickSource for Grid<CsvSource> {
    fn next_tick(&mut self) -> Result<Option<Tick>, ReplayError> {
        Ok(Grid::next_tick(self)?)
    }
    fn restart(&mut self) -> Result<(), ReplayError> {
        Ok(Grid::restart(self)?)
    }
}

impl TickSource for Grid<CandumpSource> {
    fn next_tick(&mut self) -> Result<Option<Tick>, ReplayError> {
        Ok(Grid::next_tick(self)?)
    }
    fn restart(&mut self) -> Result<(), ReplayError> {
        Ok(Grid::restart(self)?)
    }
    fn candump_counters(&self) -> Option<CandumpCounters> {
        Some(self.source().counters())
    }
}

/// A drive-sim dataset: its runs one after the other (or one run), sample by sample at the
/// dataset's rate, with their truth. Samples are flagged `REPLAYED | SIMULATED`.
#[derive(Debug)]
pub struct DatasetSource {
    dataset: Dataset,
    runs: core::ops::Range<usize>,
    run: usize,
    sample: usize,
    index: u64,
    channels: [usize; 8],
}

impl DatasetSource {
    /// Replays `run` of `dataset`, or all its runs in order.
    pub fn new(dataset: Dataset, run: Option<usize>) -> Result<Self, ReplayError> {
        let rate = dataset.manifest.sample_rate_hz;
        if !(rate.is_finite() && rate > 0.0) {
            return Err(ReplayError::Rate(rate));
        }
        let n = dataset.manifest.runs;
        let runs = match run {
            Some(r) if r >= n => return Err(ReplayError::Run { run: r, runs: n }),
            Some(r) => r..r + 1,
            None => 0..n,
        };
        // Positions in drive-sim's channel schema (which `Dataset::open` checked the arrays
        // against); the names are that schema's, so the look-ups cannot fail.
        let input = |name: &str| {
            dataset
                .input_channel(name)
                .expect("drive-sim input channel")
        };
        let truth = |name: &str| {
            dataset
                .truth_channel(name)
                .expect("drive-sim truth channel")
        };
        let channels = [
            input("dc_current_a"),
            input("dc_voltage_v"),
            input("speed_rpm"),
            input("motor_current_a"),
            truth("external_force_n"),
            truth("load_torque_nm"),
            truth("noise_torque_nm"),
            truth("label_n"),
        ];
        Ok(Self {
            run: runs.start,
            runs,
            sample: 0,
            index: 0,
            dataset,
            channels,
        })
    }

    /// The sample period of the dataset, ns.
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.dataset.manifest.sample_rate_hz).round() as u64
    }
}

impl TickSource for DatasetSource {
    fn next_tick(&mut self) -> Result<Option<Tick>, ReplayError> {
        let samples = self.dataset.manifest.samples_per_run;
        if self.sample >= samples {
            self.sample = 0;
            self.run += 1;
        }
        if self.run >= self.runs.end || samples == 0 {
            return Ok(None);
        }
        let (r, k, c) = (self.run, self.sample, &self.channels);
        let x = |i: usize| self.dataset.inputs.get(r, k, c[i]);
        let y = |i: usize| self.dataset.truth.get(r, k, c[i]);
        let tick = Tick {
            index: self.index,
            channel: Some(MotorChannel {
                dc_current_a: x(0),
                dc_voltage_v: x(1),
                speed_rpm: x(2),
                motor_current_a: x(3),
                flags: motor_flags::REPLAYED | motor_flags::SIMULATED,
            }),
            truth: Some(Truth {
                external_force_n: y(4),
                load_torque_nm: y(5),
                noise_torque_nm: y(6),
                label_n: y(7),
            }),
        };
        self.sample += 1;
        self.index += 1;
        Ok(Some(tick))
    }

    fn restart(&mut self) -> Result<(), ReplayError> {
        self.run = self.runs.start;
        self.sample = 0;
        Ok(())
    }
}

/// How to replay.
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    /// Pacing.
    pub pace: Pace,
    /// The grid period, ns.
    pub period_ns: u64,
    /// Start over at the end, until SIGINT/SIGTERM.
    pub repeat: bool,
    /// Subscribers to wait for before the first sample.
    pub wait_subscribers: usize,
    /// How long to stay alive after the last sample.
    pub linger: Duration,
    /// Lateness above which a realtime tick counts as late, ns.
    pub late_ns: u64,
    /// Period of the info-level counters log line (zero: never).
    pub stats_every: Duration,
}

/// What a bridge run did (printed as the final summary, and as JSON with `--json`).
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Report {
    /// Samples published.
    pub published: u64,
    /// Truths published.
    pub truths: u64,
    /// Published samples flagged `STALE` (a signal older than the bound: NaN).
    pub stale_samples: u64,
    /// Grid ticks without a sample (every signal stale): nothing published.
    pub silent_ticks: u64,
    /// Passes over the source started.
    pub passes: u64,
    /// Realtime ticks published later than the lateness bound.
    pub late_ticks: u64,
    /// Largest lateness, µs.
    pub max_late_us: f64,
    /// Times the publisher fell 100 periods behind and skipped ahead.
    pub resyncs: u64,
    /// Frame and line counters of a CAN source.
    pub can: Option<CandumpCounters>,
    /// `true` if SIGINT/SIGTERM ended the run.
    pub stopped_by_signal: bool,
}

impl Report {
    /// Logs the counters at info level.
    pub fn log(&self, what: &str) {
        match &self.can {
            Some(c) => tracing::info!(
                published = self.published,
                truths = self.truths,
                stale_samples = self.stale_samples,
                silent_ticks = self.silent_ticks,
                frames = c.frames.frames,
                decoded = c.frames.decoded,
                ignored = c.frames.ignored,
                unknown_id = c.frames.unknown_id,
                malformed = c.frames.malformed,
                error_frames = c.frames.error_frames,
                fd_frames = c.frames.unsupported,
                bad_lines = c.bad_lines,
                other_interface = c.other_interface,
                late_ticks = self.late_ticks,
                "{what}"
            ),
            None => tracing::info!(
                published = self.published,
                truths = self.truths,
                stale_samples = self.stale_samples,
                silent_ticks = self.silent_ticks,
                passes = self.passes,
                late_ticks = self.late_ticks,
                "{what}"
            ),
        }
    }

    /// Counts one tick's outcome.
    pub fn count(&mut self, channel: Option<&MotorChannel>, truth_sent: bool) {
        match channel {
            Some(c) => {
                self.published += 1;
                self.truths += u64::from(truth_sent);
                self.stale_samples += u64::from(c.flags & motor_flags::STALE != 0);
            }
            None => self.silent_ticks += 1,
        }
    }
}

/// Realtime deadlines with lateness accounting and resync (like drive-sim's).
#[derive(Debug, Clone)]
pub struct Deadlines {
    period_ns: u64,
    late_ns: u64,
    anchor_ns: u64,
    anchor_index: u64,
}

impl Deadlines {
    /// Deadlines of `period_ns` whose tick `first_index` is one period after `now_ns`.
    pub fn new(period_ns: u64, late_ns: u64, first_index: u64, now_ns: u64) -> Self {
        Self {
            period_ns,
            late_ns,
            anchor_ns: now_ns + period_ns,
            anchor_index: first_index,
        }
    }

    /// The deadline of tick `index`.
    pub fn of(&self, index: u64) -> u64 {
        self.anchor_ns + index.saturating_sub(self.anchor_index) * self.period_ns
    }

    /// Accounts tick `index` published at `now` into `report`; re-anchors when more than
    /// 100 periods behind.
    pub fn account(&mut self, index: u64, now: u64, report: &mut Report) {
        let late = now.saturating_sub(self.of(index));
        if late > self.late_ns {
            report.late_ticks += 1;
            if report.late_ticks.is_power_of_two() {
                tracing::warn!(
                    seq = index,
                    late_us = late as f64 / 1e3,
                    late_ticks = report.late_ticks,
                    "late tick"
                );
            }
        }
        report.max_late_us = report.max_late_us.max(late as f64 / 1e3);
        if late > 100 * self.period_ns {
            report.resyncs += 1;
            self.anchor_ns = now + self.period_ns;
            self.anchor_index = index + 1;
        }
    }
}

/// Publishes `source` through `publisher` (see the module docs) until it ends (or forever
/// with `repeat`) or a termination signal arrives.
pub fn run(
    source: &mut dyn TickSource,
    publisher: &mut Publisher,
    options: &ReplayOptions,
) -> Result<Report, ReplayError> {
    let mut report = Report::default();
    if !publisher.wait_for_subscribers(options.wait_subscribers) {
        report.stopped_by_signal = true;
        return Ok(report);
    }
    let stats_every = options.stats_every.as_nanos() as u64;
    let mut next_stats = monotonic_ns().saturating_add(stats_every);
    let mut deadlines: Option<Deadlines> = None;
    let mut checks = 0u32;
    'passes: loop {
        report.passes += 1;
        let mut ticks_in_pass = 0u64;
        while let Some(tick) = source.next_tick()? {
            ticks_in_pass += 1;
            if options.pace == Pace::Realtime {
                deadlines.get_or_insert_with(|| {
                    Deadlines::new(
                        options.period_ns,
                        options.late_ns,
                        tick.index,
                        monotonic_ns(),
                    )
                });
            } else {
                // A termination check costs a syscall: every 64th tick at full speed.
                checks = checks.wrapping_add(1);
                if checks.is_multiple_of(64) && !publisher.running() {
                    report.stopped_by_signal = true;
                    break 'passes;
                }
            }
            // A silent tick is counted and not waited for.
            let Some(channel) = tick.channel else {
                report.count(None, false);
                continue;
            };
            // Deadlines exist only at real-time pace.
            if let Some(d) = &deadlines {
                let deadline = d.of(tick.index);
                while monotonic_ns() < deadline {
                    sleep_until(deadline);
                    if !publisher.running() {
                        report.stopped_by_signal = true;
                        break 'passes;
                    }
                }
            }
            let truth_sent = publisher.publish(tick.index, channel, tick.truth)?;
            report.count(Some(&channel), truth_sent);
            let now = monotonic_ns();
            if let Some(d) = deadlines.as_mut() {
                d.account(tick.index, now, &mut report);
            }
            if stats_every > 0 && now >= next_stats {
                next_stats = now.saturating_add(stats_every);
                report.can = source.candump_counters();
                report.log("counters");
            }
        }
        if !options.repeat {
            break;
        }
        if ticks_in_pass == 0 {
            return Err(ReplayError::Empty);
        }
        source.restart()?;
    }
    report.can = source.candump_counters();
    if !report.stopped_by_signal && !publisher.linger(options.linger) {
        report.stopped_by_signal = true;
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deadlines_count_late_ticks_and_resync_far_behind() {
        const MS: u64 = 1_000_000;
        let mut d = Deadlines::new(MS, MS / 5, 10, 0);
        assert_eq!((d.of(10), d.of(12)), (MS, 3 * MS));
        let mut r = Report::default();
        d.account(10, MS + MS / 10, &mut r);
        assert_eq!(r.late_ticks, 0, "100 µs late is within 200 µs");
        d.account(11, 2 * MS + MS / 2, &mut r);
        assert_eq!((r.late_ticks, r.resyncs), (1, 0));
        assert_eq!(r.max_late_us, 500.0);
        // 150 periods behind: re-anchored one period after now.
        d.account(12, 153 * MS, &mut r);
        assert_eq!((r.late_ticks, r.resyncs), (2, 1));
        assert_eq!(d.of(13), 154 * MS);
    }

    #[test]
    fn report_counts_published_stale_and_silent_ticks() {
        let mut r = Report::default();
        let fresh = MotorChannel::default();
        let stale = MotorChannel {
            flags: motor_flags::STALE,
            ..MotorChannel::default()
        };
        r.count(Some(&fresh), true);
        r.count(Some(&stale), false);
        r.count(None, false);
        assert_eq!(
            (r.published, r.truths, r.stale_samples, r.silent_ticks),
            (2, 1, 1, 1)
        );
    }
}
