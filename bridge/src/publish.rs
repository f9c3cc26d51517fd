//! Publishing exactly like drive-sim: [`MotorSample`] on `pushsense/<drive>/samples` and
//! [`GroundTruth`] (same sequence number and timestamp) on `…/truth`, each send followed by a
//! notification of the stream's event service ([`StreamPublisher`]), timestamps
//! CLOCK_MONOTONIC at publication. SIGINT/SIGTERM are recorded by the iceoryx2 node and
//! seen by [`Publisher::running`].

use std::time::Duration;

use iceoryx2::node::Node;
use iceoryx2::prelude::ipc;
use pushsense_shared::clock::monotonic_ns;
use pushsense_shared::ipc::{IpcError, StreamPublisher, node};
use pushsense_shared::{DriveId, GroundTruth, MotorChannel, MotorSample, Stream};

use crate::timeline::Truth;

/// The bridge's iceoryx2 ports.
pub struct Publisher {
    node: Node<ipc::Service>,
    samples: StreamPublisher<MotorSample>,
    truth: Option<StreamPublisher<GroundTruth>>,
    last_timestamp_ns: u64,
}

impl core::fmt::Debug for Publisher {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Publisher")
            .field("truth", &self.truth.is_some())
            .finish_non_exhaustive()
    }
}

impl Publisher {
    /// Opens the node in `domain` and the samples publisher of `drive` (and the truth
    /// publisher when `with_truth`).
    pub fn open(domain: &str, drive: &DriveId, with_truth: bool) -> Result<Self, IpcError> {
        let node = node(domain, "pushsense-bridge")?;
        let samples = StreamPublisher::create(&node, drive, Stream::Samples)?;
        let truth = with_truth
            .then(|| StreamPublisher::create(&node, drive, Stream::Truth))
            .transpose()?;
        Ok(Self {
            node,
            samples,
            truth,
            last_timestamp_ns: 0,
        })
    }

    /// `false` once SIGINT/SIGTERM arrived.
    pub fn running(&self) -> bool {
        self.node.wait(Duration::ZERO).is_ok()
    }

    /// Waits until `count` subscribers are on the samples (and truth) service; `false` if a
    /// termination signal came first.
    pub fn wait_for_subscribers(&self, count: usize) -> bool {
        if count == 0 {
            return true;
        }
        tracing::info!(count, "waiting for subscribers");
        pushsense_shared::ipc::wait_until(&self.node, || {
            self.samples.subscriber_count() >= count
                && self
                    .truth
                    .as_ref()
                    .is_none_or(|t| t.subscriber_count() >= count)
        })
    }

    /// Publishes sample `seq` (and its truth, if there is a truth publisher and a value),
    /// stamped now; timestamps strictly increase (the runtime ignores a sample whose
    /// timestamp is not newer than the last). Returns whether a truth was sent.
    pub fn publish(
        &mut self,
        seq: u64,
        channel: MotorChannel,
        truth: Option<Truth>,
    ) -> Result<bool, IpcError> {
        let now = monotonic_ns().max(self.last_timestamp_ns + 1);
        self.last_timestamp_ns = now;
        self.samples.send(MotorSample::single(seq, now, channel))?;
        match (&self.truth, truth) {
            (Some(publisher), Some(t)) => {
                publisher.send(GroundTruth {
                    seq,
                    timestamp_ns: now,
                    external_force_n: t.external_force_n,
                    load_torque_nm: t.load_torque_nm,
                    noise_torque_nm: t.noise_torque_nm,
                    label_n: t.label_n,
                })?;
                Ok(true)
            }
            _ => Ok(false),
        }
    }

    /// Stays alive for `linger` so subscribers can drain their queues; `false` if a
    /// termination signal ended it.
    pub fn linger(&self, linger: Duration) -> bool {
        pushsense_shared::ipc::linger(&self.node, linger)
    }
}
