//! `pushsense-runtime run`: subscribes to `pushsense/<drive>/samples`, answers every sample
//! with one [`EstimatorSession::on_sample`] (LSTM or disturbance observer) and publishes the
//! [`ForceEstimate`] on `…/force`.
//!
//! Waiting (`--wait`):
//! * `blocking` (default): a listener on the samples stream's event service
//!   ([`pushsense_shared::ipc::StreamListener`]). A publish-subscribe send alone wakes nobody in
//!   iceoryx2, so a publisher that notifies after each send (the latency harness does) wakes
//!   the runtime at once; for one that does not, the listener wait times out after
//!   `fallback_poll` (1 ms by default) and the queue is drained then, so such samples are
//!   answered up to one fallback period late but never lost (the queue holds 256).
//! * `busy-poll`: spins on `receive()` for a dedicated core.
//!
//! Every estimate is published with `StreamPublisher` (send, then notify the force stream),
//! so consumers can block too. SIGINT/SIGTERM: iceoryx2 records them (and they interrupt the
//! listener wait); the loop checks after every timeout or interrupted wait and every 64th
//! notified wake-up (every 1024 polls when busy-polling) and returns, and dropping the ports
//! and the node removes the process's iceoryx2 resources.
//!
//! The periodic statistics line (`--stats-s`) warns when samples were lost in the period.
//!
//! Nothing in [`Live::process_pending`] or the wait allocates (tested with a counting
//! allocator in `tests/no_alloc.rs`).

use std::fmt;
use std::time::Duration;

use pushsense_core::{EstimatorSession, SampleEstimator, SessionStats};
use pushsense_shared::clock::monotonic_ns;
use pushsense_shared::ipc::{
    self, DomainNode, IpcError, StreamListener, StreamPublisher, StreamSubscriber,
};
use pushsense_shared::{DriveId, ForceEstimate, MotorSample, Stream};

/// How the loop waits for samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WaitMode {
    /// Sleep in an iceoryx2 listener until a sample is notified (or the fallback period ends).
    Blocking,
    /// Spin on `receive()` (one core at 100 %, lowest latency).
    BusyPoll,
}

/// What `run` does.
#[derive(Debug, Clone)]
pub struct LiveOptions {
    /// iceoryx2 domain.
    pub domain: String,
    /// Drive id in the service names.
    pub drive: DriveId,
    /// How to wait.
    pub wait: WaitMode,
    /// Silence after which a `STALE` heartbeat is published (and again every such period).
    pub stale_after: Duration,
    /// Blocking mode: longest sleep without a notification before the queue is polled anyway.
    pub fallback_poll: Duration,
    /// Period of the info-level statistics log line (zero: never).
    pub stats_every: Duration,
}

/// How a [`Live::run`] ended, with the session's counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LiveReport {
    /// The session's counters.
    pub stats: SessionStats,
    /// Estimates (and heartbeats) published.
    pub published: u64,
}

/// The runtime's iceoryx2 ports around a session of any estimator (the LSTM's
/// [`pushsense_core::Estimator`] or the disturbance observer [`pushsense_core::Dob`]).
pub struct Live<E> {
    subscriber: StreamSubscriber<MotorSample>,
    listener: StreamListener,
    publisher: StreamPublisher<ForceEstimate>,
    session: EstimatorSession<E>,
    options: LiveOptions,
    published: u64,
    wakeups: core::cell::Cell<u32>,
    /// Dropped after the ports made from it (fields drop in order).
    node: DomainNode,
}

impl<E: SampleEstimator> fmt::Debug for Live<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Live")
            .field("options", &self.options)
            .field("stats", &self.session.stats())
            .field("published", &self.published)
            .finish_non_exhaustive()
    }
}

impl<E: SampleEstimator> Live<E> {
    /// Opens the node, the samples subscriber and listener, the force publisher and notifier.
    /// The estimator's table must already be validated (the caller loads it before any IPC).
    pub fn open(estimator: E, options: LiveOptions) -> Result<Self, IpcError> {
        let node = ipc::node(&options.domain, "pushsense-runtime")?;
        let subscriber = StreamSubscriber::create(&node, &options.drive, Stream::Samples)?;
        let listener = StreamListener::create(&node, &options.drive, Stream::Samples)?;
        let publisher = StreamPublisher::create(&node, &options.drive, Stream::Force)?;
        let session = EstimatorSession::new(
            estimator,
            options.stale_after.as_nanos() as u64,
            monotonic_ns(),
        );
        Ok(Self {
            subscriber,
            listener,
            publisher,
            session,
            options,
            published: 0,
            wakeups: core::cell::Cell::new(0),
            node,
        })
    }

    /// The session (counters, model id).
    pub fn session(&self) -> &EstimatorSession<E> {
        &self.session
    }

    /// Estimates and heartbeats published so far.
    pub fn published(&self) -> u64 {
        self.published
    }

    fn publish(&mut self, estimate: ForceEstimate) -> Result<(), IpcError> {
        self.publisher.send(estimate)?;
        self.published += 1;
        Ok(())
    }

    /// Answers every queued sample (one estimate each, published and notified), then publishes
    /// a `STALE` heartbeat if one is due. Returns the number of samples taken from the queue.
    pub fn process_pending(&mut self) -> Result<usize, IpcError> {
        let mut taken = 0;
        while let Some(sample) = self.subscriber.receive()? {
            taken += 1;
            if let Some(estimate) = self.session.on_sample(&sample, monotonic_ns()) {
                self.publish(estimate)?;
            }
        }
        if let Some(heartbeat) = self.session.poll_stale(monotonic_ns()) {
            self.publish(heartbeat)?;
        }
        Ok(taken)
    }

    /// Blocks until a sample is notified, the heartbeat is due or the fallback period ends.
    /// `Ok(false)` when a termination request (SIGINT/SIGTERM) arrived.
    pub fn wait(&self) -> Result<bool, IpcError> {
        let until_stale = self
            .session
            .stale_deadline_ns()
            .saturating_sub(monotonic_ns());
        let timeout = self
            .options
            .fallback_poll
            .min(Duration::from_nanos(until_stale));
        let notified = self.listener.wait(timeout)?;
        // The termination check costs a syscall (`node.wait(0)` sleeps 0 ns): do it after a
        // timeout or a signal, and every 64th notified wake-up (≤ 64 ms at 1 kHz).
        let wakeups = self.wakeups.get().wrapping_add(1);
        self.wakeups.set(wakeups);
        if notified && !wakeups.is_multiple_of(64) {
            return Ok(true);
        }
        Ok(self.running())
    }

    /// `false` once iceoryx2 has recorded SIGINT/SIGTERM.
    pub fn running(&self) -> bool {
        ipc::running(&self.node)
    }

    /// Runs until SIGINT/SIGTERM.
    pub fn run(&mut self) -> Result<LiveReport, IpcError> {
        tracing::info!(
            domain = %self.options.domain,
            drive = %self.options.drive,
            wait = ?self.options.wait,
            model_id = format_args!("{:08x}", self.session.model_id()),
            "running"
        );
        let stats_every = self.options.stats_every.as_nanos() as u64;
        let mut next_stats = monotonic_ns().saturating_add(stats_every);
        let mut logged = SessionStats::default();
        let mut polls = 0u32;
        loop {
            let taken = self.process_pending()?;
            match self.options.wait {
                WaitMode::Blocking => {
                    if !self.wait()? {
                        break;
                    }
                }
                WaitMode::BusyPoll => {
                    polls += 1;
                    if polls >= 1024 {
                        polls = 0;
                        if !self.running() {
                            break;
                        }
                    }
                    if taken == 0 {
                        core::hint::spin_loop();
                    }
                }
            }
            if stats_every > 0 && monotonic_ns() >= next_stats {
                next_stats = next_stats.saturating_add(stats_every);
                let s = self.session.stats();
                log_stats(
                    &logged,
                    &s,
                    self.session.model_id(),
                    self.options.stats_every,
                );
                logged = s;
            }
        }
        let report = LiveReport {
            stats: self.session.stats(),
            published: self.published,
        };
        tracing::info!(?report, "stopped by signal");
        Ok(report)
    }
}

/// Samples lost between two snapshots of the counters (sequence gaps: the publisher outran
/// this runtime, or samples were dropped before they reached it).
pub fn lost_since(before: &SessionStats, now: &SessionStats) -> u64 {
    now.lost.saturating_sub(before.lost)
}

/// The periodic statistics line (with the answering table's id): info, plus a warning when
/// samples were lost in the period.
fn log_stats(before: &SessionStats, s: &SessionStats, model_id: u32, period: Duration) {
    tracing::info!(
        model_id = format_args!("{model_id:08x}"),
        received = s.received,
        answered = s.answered,
        lost = s.lost,
        gaps = s.gaps,
        restarts = s.restarts,
        replayed = s.replayed,
        invalid = s.invalid,
        out_of_range = s.out_of_range,
        stale_heartbeats = s.stale_heartbeats,
        "stats"
    );
    let lost = lost_since(before, s);
    if lost > 0 {
        tracing::warn!(
            lost,
            period_s = period.as_secs_f64(),
            total_lost = s.lost,
            "losing samples: sequence gaps in the last period (the publisher outruns this \
             runtime, e.g. a replay at --pace max, or the queue overflowed)"
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn losses_are_counted_per_period() {
        let before = SessionStats {
            lost: 5,
            ..SessionStats::default()
        };
        let now = SessionStats {
            lost: 12,
            ..SessionStats::default()
        };
        assert_eq!(lost_since(&before, &now), 7);
        assert_eq!(lost_since(&now, &now), 0);
    }
}
