//! `pushsense-runtime run`: subscribes to `pushsense/<drive>/samples`, answers every sample
//! with one [`EstimatorSession::on_sample`] (LSTM or disturbance observer) and publishes the [`ForceEstimate`] on `…/force`.
//!
//! Waiting (`--wait`):
//! * `blocking` (default): a listener on the samples stream's event service
//!   ([`pushsense_shared::ipc::event`]). A publish-subscribe send alone wakes nobody in
//!   iceoryx2, so a publisher that notifies after each send (the latency harness does) wakes
//!   the runtime at once; for one that does not, the listener wait times out after
//!   `fallback_poll` (1 ms by default) and the queue is drained then, so such samples are
//!   answered up to one fallback period late but never lost (the queue holds 256).
//! * `busy-poll`: spins on `receive()` for a dedicated core.
//!
//! Every estimate is published with `StreamPublisher` (send, then notify the force stream),
//! so consumers can block too. SIGINT/SIGTERM: iceoryx2 records them (and they interrupt the listener wait); the loop
//! checks after every timeout or interrupted wait and every 64th notified wake-up (every 1024
//! polls when busy-polling) and returns, and
//! dropping the ports and the node removes the process's iceoryx2 resources.
//!
//! Nothing in [`Live::process_pending`] or the wait allocates (tested with a counting
//! allocator in `tests/no_alloc.rs`).

use std::fmt;
use std::time::Duration;

use iceoryx2::node::Node;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ipc;

use pushsense_shared::ipc::{IpcError, StreamPublisher, event, node, pubsub};
use pushsense_shared::{DriveId, ForceEstimate, MotorSample, Stream};

use crate::{EstimatorSession, SampleEstimator, SessionStats};
use pushsense_shared::clock::monotonic_ns;

/// How the loop waits for samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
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

/// Why the live loop failed.
#[derive(Debug)]
pub enum LiveError {
    /// Node or service set-up failed.
    Ipc(IpcError),
    /// A port could not be created.
    Port {
        /// Which port.
        port: &'static str,
        /// iceoryx2's reason.
        reason: String,
    },
    /// Receiving, sending, notifying or waiting failed.
    Io {
        /// Which operation.
        operation: &'static str,
        /// iceoryx2's reason.
        reason: String,
    },
}

impl fmt::Display for LiveError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LiveError::Ipc(e) => write!(f, "{e}"),
            LiveError::Port { port, reason } => write!(f, "cannot create the {port}: {reason}"),
            LiveError::Io { operation, reason } => write!(f, "{operation} failed: {reason}"),
        }
    }
}

impl core::error::Error for LiveError {}

impl From<IpcError> for LiveError {
    fn from(e: IpcError) -> Self {
        LiveError::Ipc(e)
    }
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
/// [`crate::Estimator`] or the disturbance observer [`crate::Dob`]).
pub struct Live<E> {
    node: Node<ipc::Service>,
    subscriber: Subscriber<ipc::Service, MotorSample, ()>,
    listener: Listener<ipc::Service>,
    publisher: StreamPublisher<ForceEstimate>,
    session: EstimatorSession<E>,
    options: LiveOptions,
    published: u64,
    wakeups: core::cell::Cell<u32>,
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

fn io(operation: &'static str) -> impl FnOnce(String) -> LiveError {
    move |reason| LiveError::Io { operation, reason }
}

impl<E: SampleEstimator> Live<E> {
    /// Opens the node, the samples subscriber and listener, the force publisher and notifier.
    /// The estimator's table must already be validated (the caller loads it before any IPC).
    pub fn open(estimator: E, options: LiveOptions) -> Result<Self, LiveError> {
        let node = node(&options.domain, "pushsense-runtime")?;
        let samples = pubsub::<MotorSample>(&node, &options.drive, Stream::Samples)?;
        let samples_event = event(&node, &options.drive, Stream::Samples)?;
        let port = |port: &'static str| move |e: String| LiveError::Port { port, reason: e };
        let subscriber = samples
            .subscriber_builder()
            .create()
            .map_err(|e| port("samples subscriber")(format!("{e:?}")))?;
        let listener = samples_event
            .listener_builder()
            .create()
            .map_err(|e| port("samples listener")(format!("{e:?}")))?;
        let publisher = StreamPublisher::create(&node, &options.drive, Stream::Force)?;
        let session = EstimatorSession::new(
            estimator,
            options.stale_after.as_nanos() as u64,
            monotonic_ns(),
        );
        Ok(Self {
            node,
            subscriber,
            listener,
            publisher,
            session,
            options,
            published: 0,
            wakeups: core::cell::Cell::new(0),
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

    fn publish(&mut self, estimate: ForceEstimate) -> Result<(), LiveError> {
        self.publisher.send(estimate)?;
        self.published += 1;
        Ok(())
    }

    /// Answers every queued sample (one estimate each, published and notified), then publishes
    /// a `STALE` heartbeat if one is due. Returns the number of samples taken from the queue.
    pub fn process_pending(&mut self) -> Result<usize, LiveError> {
        let mut taken = 0;
        while let Some(sample) = self
            .subscriber
            .receive()
            .map_err(|e| io("receiving a sample")(format!("{e:?}")))?
        {
            taken += 1;
            let sample = *sample;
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
    pub fn wait(&self) -> Result<bool, LiveError> {
        let until_stale = self
            .session
            .stale_deadline_ns()
            .saturating_sub(monotonic_ns());
        let timeout = self
            .options
            .fallback_poll
            .min(Duration::from_nanos(until_stale));
        let notified = match self.listener.timed_wait(|_| {}, timeout) {
            Ok(n) => n > 0,
            Err(ListenerWaitError::InterruptSignal) => false,
            Err(e) => return Err(io("waiting for samples")(format!("{e:?}"))),
        };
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
        self.node.wait(Duration::ZERO).is_ok()
    }

    /// Runs until SIGINT/SIGTERM.
    pub fn run(&mut self) -> Result<LiveReport, LiveError> {
        tracing::info!(
            domain = %self.options.domain,
            drive = %self.options.drive,
            wait = ?self.options.wait,
            model_id = format_args!("{:08x}", self.session.model_id()),
            "running"
        );
        let stats_every = self.options.stats_every.as_nanos() as u64;
        let mut next_stats = monotonic_ns().saturating_add(stats_every);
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
                tracing::info!(
                    received = s.received,
                    answered = s.answered,
                    lost = s.lost,
                    gaps = s.gaps,
                    restarts = s.restarts,
                    replayed = s.replayed,
                    invalid = s.invalid,
                    stale_heartbeats = s.stale_heartbeats,
                    "stats"
                );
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
