//! Replays: a [`TickSource`] (a CSV or `candump` log on the grid, or a drive-sim dataset)
//! published through an [`Output`] (the shared `SamplePublisher`), paced in real time by the
//! shared `Pacer` or as fast as possible, once or in a loop.
//!
//! Sequence numbers are the ticks' running indices: they keep rising across `--loop`
//! passes, as drive-sim's do across `--repeat` runs, so every (sample, truth) pair of a
//! looped replay has its own number and the runtime carries its state on (it resets only on
//! a publisher restart, a sequence number that does not increase). Realtime pacing puts tick
//! `i` at `start + i · period` on absolute CLOCK_MONOTONIC deadlines; a tick without a sample
//! (a silent stretch of the log) takes its time but publishes nothing. `--pace max` warns
//! when a live consumer is subscribed: it outruns a runtime, which then loses samples.

use std::time::Duration;

use pushsense_shared::Truth;
use pushsense_shared::clock::monotonic_ns;
use pushsense_shared::dataset::{Array3, Dataset};
use pushsense_shared::ipc::{self, DomainNode, SamplePublisher};
use pushsense_shared::pace::{Pace, Pacer};
use pushsense_shared::recording::{CutReport, RunCutter};

use crate::candump::{CandumpCounters, CandumpSource};
use crate::csv::CsvSource;
use crate::error::BridgeError;
use crate::report::Report;
use crate::timeline::{Grid, Tick};

/// Ticks to publish, pass by pass.
pub trait TickSource {
    /// The next tick of this pass, `None` when the pass is over.
    fn next_tick(&mut self) -> Result<Option<Tick>, BridgeError>;
    /// Starts another pass (indices continue).
    fn restart(&mut self) -> Result<(), BridgeError>;
    /// The `candump` counters, for a `candump` source.
    fn candump_counters(&self) -> Option<CandumpCounters> {
        None
    }
}

impl TickSource for Grid<CsvSource> {
    fn next_tick(&mut self) -> Result<Option<Tick>, BridgeError> {
        Ok(Grid::next_tick(self)?)
    }
    fn restart(&mut self) -> Result<(), BridgeError> {
        Ok(Grid::restart(self)?)
    }
}

impl TickSource for Grid<CandumpSource> {
    fn next_tick(&mut self) -> Result<Option<Tick>, BridgeError> {
        Ok(Grid::next_tick(self)?)
    }
    fn restart(&mut self) -> Result<(), BridgeError> {
        Ok(Grid::restart(self)?)
    }
    fn candump_counters(&self) -> Option<CandumpCounters> {
        Some(self.source().counters())
    }
}

/// A drive-sim dataset: its runs one after the other (or one run), sample by sample at the
/// dataset's rate, with their truth. Samples are flagged `REPLAYED | SIMULATED`, and
/// `FIELD_ORIENTED` when the dataset's drive is.
#[derive(Debug)]
pub struct DatasetSource {
    dataset: Dataset,
    runs: core::ops::Range<usize>,
    run: usize,
    sample: usize,
    index: u64,
}

impl DatasetSource {
    /// Replays `run` of `dataset`, or all its runs in order.
    pub fn new(dataset: Dataset, run: Option<usize>) -> Result<Self, BridgeError> {
        let n = dataset.runs();
        let runs = match run {
            Some(r) if r >= n => return Err(BridgeError::Run { run: r, runs: n }),
            Some(r) => r..r + 1,
            None => 0..n,
        };
        Ok(Self {
            run: runs.start,
            runs,
            sample: 0,
            index: 0,
            dataset,
        })
    }

    /// The sample period of the dataset, ns.
    pub fn period_ns(&self) -> u64 {
        self.dataset.period_ns()
    }
}

impl TickSource for DatasetSource {
    fn next_tick(&mut self) -> Result<Option<Tick>, BridgeError> {
        let samples = self.dataset.samples_per_run();
        if self.sample >= samples {
            self.sample = 0;
            self.run += 1;
        }
        if self.run >= self.runs.end || samples == 0 {
            return Ok(None);
        }
        let (r, k) = (self.run, self.sample);
        let tick = Tick {
            index: self.index,
            channel: Some(self.dataset.replayed_channel(r, k)),
            truth: Some(self.dataset.truth(r, k)),
        };
        self.sample += 1;
        self.index += 1;
        Ok(Some(tick))
    }

    fn restart(&mut self) -> Result<(), BridgeError> {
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

/// The bridge's output: its node (signals, lingering) and the one sample(+truth) publisher.
pub struct Output {
    /// The samples (and truth) publisher.
    pub publisher: SamplePublisher,
    /// The iceoryx2 node, dropped after the publisher made from it (fields drop in order).
    pub node: DomainNode,
}

impl Output {
    /// Opens the node in `domain` and the publisher of `drive` (with truth when `with_truth`).
    pub fn open(
        domain: &str,
        drive: &pushsense_shared::DriveId,
        with_truth: bool,
    ) -> Result<Self, BridgeError> {
        let node = ipc::node(domain, "pushsense-bridge")?;
        let publisher = SamplePublisher::create(&node, drive, with_truth)?;
        Ok(Self { publisher, node })
    }

    /// `false` once SIGINT/SIGTERM arrived.
    pub fn running(&self) -> bool {
        ipc::running(&self.node)
    }
}

/// Publishes `source` through `out` (see the module docs) until it ends (or forever with
/// `repeat`) or a termination signal arrives.
pub fn run(
    source: &mut dyn TickSource,
    out: &mut Output,
    options: &ReplayOptions,
) -> Result<Report, BridgeError> {
    let mut report = Report::default();
    if !out
        .publisher
        .wait_for_subscribers(&out.node, options.wait_subscribers)
    {
        report.stopped_by_signal = true;
        return Ok(report);
    }
    options
        .pace
        .warn_if_outrunning(out.publisher.subscriber_count());
    let stats_every = options.stats_every.as_nanos() as u64;
    let mut next_stats = monotonic_ns().saturating_add(stats_every);
    let mut pacer: Option<Pacer> = None;
    let mut checks = 0u32;
    'passes: loop {
        report.passes += 1;
        let mut ticks_in_pass = 0u64;
        while let Some(tick) = source.next_tick()? {
            ticks_in_pass += 1;
            if options.pace == Pace::Realtime {
                // Deadlines anchor at the first tick (a silent one included).
                pacer.get_or_insert_with(|| {
                    Pacer::start(options.period_ns, options.late_ns, tick.index)
                });
            } else {
                // A termination check costs a syscall: every 64th tick at full speed.
                checks = checks.wrapping_add(1);
                if checks.is_multiple_of(64) && !out.running() {
                    report.stopped_by_signal = true;
                    break 'passes;
                }
            }
            // A silent tick is counted and not waited for.
            let Some(channel) = tick.channel else {
                report.count(None, false);
                continue;
            };
            if let Some(p) = &pacer
                && !p.sleep_until_due(tick.index, || out.running())
            {
                report.stopped_by_signal = true;
                break 'passes;
            }
            let sent_ns = out.publisher.publish(tick.index, channel, tick.truth)?;
            report.count(
                Some(channel.flags),
                tick.truth.is_some() && out.publisher.has_truth(),
            );
            if let Some(p) = pacer.as_mut() {
                p.account(tick.index, sent_ns);
            }
            let now = monotonic_ns();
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
            return Err(BridgeError::Empty);
        }
        source.restart()?;
    }
    report.can = source.candump_counters();
    if let Some(p) = &pacer {
        report.pace = p.stats();
    }
    if !report.stopped_by_signal && !ipc::linger(&out.node, options.linger) {
        report.stopped_by_signal = true;
    }
    Ok(report)
}

/// Every tick of one pass of `source` cut into dataset runs of `per_run` samples
/// ([`RunCutter`]: the same decoding, grid and staleness as a replay, so a dataset imported
/// from a log and the live inputs of the same log cannot differ): a tick without a sample (a
/// silent stretch) ends the run in progress; a `STALE` one is kept, flagged (the trainer
/// masks it). A tick without a truth takes `assumed_truth` if given (a push-free log: no
/// force, for the observer's identification), else ends the run too. Returns the inputs,
/// truth and flags arrays.
pub fn cut_into_runs(
    source: &mut dyn TickSource,
    per_run: usize,
    assumed_truth: Option<Truth>,
) -> Result<(Array3, Array3, Array3, CutReport), BridgeError> {
    let mut cutter = RunCutter::new(per_run);
    while let Some(tick) = source.next_tick()? {
        if let Some(channel) = &tick.channel {
            cutter.push(tick.index, channel, tick.truth.or(assumed_truth).as_ref());
        }
    }
    Ok(cutter.finish())
}
