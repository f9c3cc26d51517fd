//! A consumer of one drive's force and truth streams (the demo, `pushsense score`, the tests):
//! keeps what arrives, keyed by sequence number.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use iceoryx2::node::Node;
use iceoryx2::prelude::ipc;

use iceoryx2::service::port_factory::PortFactory as _;
use pushsense_shared::clock::monotonic_ns;
use pushsense_shared::ipc::{DomainNode, StreamSubscriber, node, pubsub};
use pushsense_shared::{DriveId, ForceEstimate, GroundTruth, MotorSample, Stream, Truth};

/// Subscribes to the force and truth streams of one drive in one domain.
pub struct Collector {
    force: StreamSubscriber<ForceEstimate>,
    truth: StreamSubscriber<GroundTruth>,
    domain: String,
    drive: DriveId,
    /// Every non-STALE estimate received, in arrival order.
    pub estimates: Vec<ForceEstimate>,
    /// CLOCK_MONOTONIC time each of `estimates` was taken from the queue, ns.
    pub received_ns: Vec<u64>,
    /// `STALE` heartbeats received.
    pub heartbeats: Vec<ForceEstimate>,
    /// Truth per sequence number (of the current publisher run).
    pub truth_by_seq: BTreeMap<u64, GroundTruth>,
    /// Dropped after the subscribers made from it (fields drop in order).
    node: DomainNode,
}

impl std::fmt::Debug for Collector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Collector")
            .field("domain", &self.domain)
            .field("estimates", &self.estimates.len())
            .field("heartbeats", &self.heartbeats.len())
            .finish_non_exhaustive()
    }
}

impl Collector {
    /// Opens the subscribers in `domain` for `drive`.
    pub fn open(domain: &str, drive: &DriveId, node_name: &str) -> Result<Self> {
        let node = node(domain, node_name)?;
        let force = StreamSubscriber::create(&node, drive, Stream::Force)?;
        let truth = StreamSubscriber::create(&node, drive, Stream::Truth)?;
        Ok(Self {
            force,
            truth,
            domain: domain.to_owned(),
            drive: drive.clone(),
            estimates: Vec::new(),
            received_ns: Vec::new(),
            heartbeats: Vec::new(),
            truth_by_seq: BTreeMap::new(),
            node,
        })
    }

    /// The node (for a listener or a signal check in the same domain).
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// Publishers currently on the force stream (1 once a runtime is up).
    pub fn force_publishers(&self) -> usize {
        self.force.publisher_count()
    }

    /// Subscribers currently on the samples stream (1 once a runtime is up).
    pub fn sample_subscribers(&self) -> Result<usize> {
        Ok(
            pubsub::<MotorSample>(&self.node, &self.drive, Stream::Samples)?
                .dynamic_config()
                .number_of_subscribers(),
        )
    }

    /// Drains both queues; the number of new estimates (heartbeats excluded).
    pub fn drain(&mut self) -> Result<usize> {
        let before = self.estimates.len();
        while let Some(t) = self.truth.receive()? {
            self.truth_by_seq.insert(t.seq, t);
        }
        while let Some(e) = self.force.receive()? {
            if e.flags & pushsense_shared::estimate_flags::STALE != 0 {
                self.heartbeats.push(e);
            } else {
                self.estimates.push(e);
                self.received_ns.push(monotonic_ns());
            }
        }
        Ok(self.estimates.len() - before)
    }

    /// The truths received, by sequence number, without their timestamps.
    pub fn truths(&self) -> BTreeMap<u64, Truth> {
        self.truth_by_seq
            .iter()
            .map(|(&seq, t)| (seq, t.truth()))
            .collect()
    }

    /// Drains every millisecond until `done(self)` holds; fails after `timeout`.
    pub fn until(
        &mut self,
        what: &str,
        timeout: Duration,
        mut done: impl FnMut(&Self) -> bool,
    ) -> Result<()> {
        let end = Instant::now() + timeout;
        loop {
            self.drain()?;
            if done(self) {
                return Ok(());
            }
            if Instant::now() > end {
                bail!("timed out after {timeout:?} waiting for {what}: {self:?}");
            }
            if self.node.wait(Duration::from_millis(1)).is_err() {
                bail!("interrupted while waiting for {what}");
            }
        }
    }

    /// Waits until a runtime in this domain is up (it subscribes to the samples stream after
    /// creating its force publisher).
    pub fn wait_for_runtime(&self, timeout: Duration) -> Result<()> {
        let end = Instant::now() + timeout;
        while self.sample_subscribers()? == 0 || self.force_publishers() == 0 {
            if Instant::now() > end {
                bail!("no runtime came up within {timeout:?}");
            }
            if self.node.wait(Duration::from_millis(5)).is_err() {
                bail!("interrupted while waiting for the runtime");
            }
        }
        Ok(())
    }

    /// Sample → estimate latencies (sample timestamp to receipt here) of the distinct answered
    /// samples from the first truth to the last (all of them without truth), ns, sorted.
    pub fn latencies_ns(&self) -> Vec<u64> {
        let span = match (
            self.truth_by_seq.keys().next(),
            self.truth_by_seq.keys().next_back(),
        ) {
            (Some(&a), Some(&b)) => a..=b,
            _ => 0..=u64::MAX,
        };
        let mut answers: Vec<(u64, u64)> = self
            .estimates
            .iter()
            .zip(&self.received_ns)
            .filter(|(e, _)| span.contains(&e.sample_seq))
            .map(|(e, &r)| (e.sample_seq, r.saturating_sub(e.sample_timestamp_ns)))
            .collect();
        answers.sort_by_key(|a| a.0);
        answers.dedup_by_key(|a| a.0);
        let mut latencies: Vec<u64> = answers.into_iter().map(|a| a.1).collect();
        latencies.sort_unstable();
        latencies
    }
}
