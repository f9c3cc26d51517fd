//! iceoryx2 set-up shared by every process: a config per `--domain`, nodes, and services opened
//! with the settings from [`crate::ServiceSettings`].
//!
//! The config is always built from `Config::default()` (never from a config file found on the
//! machine), with the domain as file prefix, so that parallel instances — and parallel tests —
//! never see each other's services.

use core::fmt::Debug;
use std::fmt;
use std::time::{Duration, Instant};

use iceoryx2::config::Config;
use iceoryx2::node::{Node, NodeBuilder, node_name::NodeName};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::{FileName, SemanticString, SignalHandlingMode, ZeroCopySend, ipc};
use iceoryx2::service::port_factory::PortFactory as _;
use iceoryx2::service::port_factory::event::PortFactory as EventPortFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use iceoryx2::service::service_name::ServiceName;

use crate::service::{
    DriveId, ServiceError, ServiceSettings, Stream, service_name, validate_segment,
};

/// The domain used when no `--domain` is given.
pub const DEFAULT_DOMAIN: &str = "pushsense";

/// Why iceoryx2 set-up failed.
#[derive(Debug)]
pub enum IpcError {
    /// The domain is not a valid name.
    Domain(ServiceError),
    /// A node could not be created.
    Node(String),
    /// A service could not be opened or created (the message says which and why).
    Service {
        /// The service name.
        name: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// A port (publisher, subscriber) could not be created.
    Port {
        /// The service name.
        name: String,
        /// iceoryx2's reason.
        reason: String,
    },
}

impl fmt::Display for IpcError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            IpcError::Domain(e) => write!(f, "invalid --domain: {e}"),
            IpcError::Node(reason) => write!(f, "cannot create the iceoryx2 node: {reason}"),
            IpcError::Service { name, reason } => {
                write!(f, "cannot open or create service '{name}': {reason}")
            }
            IpcError::Port { name, reason } => {
                write!(f, "cannot create a port on service '{name}': {reason}")
            }
        }
    }
}

impl std::error::Error for IpcError {}

/// The iceoryx2 config of `domain`: `Config::default()` with the file prefix `ps_<domain>_`.
pub fn config_for_domain(domain: &str) -> Result<Config, IpcError> {
    validate_segment(domain).map_err(IpcError::Domain)?;
    let mut config = Config::default();
    let prefix = format!("ps_{domain}_");
    // Cannot fail for a validated segment: ASCII letters, digits, '-' and '_' only.
    config.global.prefix = FileName::new(prefix.as_bytes())
        .map_err(|e| IpcError::Node(format!("prefix '{prefix}': {e:?}")))?;
    Ok(config)
}

/// Creates a node named `name` in `domain`. SIGINT/SIGTERM are recorded by iceoryx2 and seen by
/// `node.wait()` / WaitSets, so the caller's loop can end cleanly.
pub fn node(domain: &str, name: &str) -> Result<Node<ipc::Service>, IpcError> {
    let config = config_for_domain(domain)?;
    let node_name =
        NodeName::new(name).map_err(|e| IpcError::Node(format!("node name '{name}': {e:?}")))?;
    NodeBuilder::new()
        .config(&config)
        .name(&node_name)
        .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
        .create::<ipc::Service>()
        .map_err(|e| IpcError::Node(format!("{e:?}")))
}

/// Polls `done` every millisecond until it holds; `false` if SIGINT/SIGTERM (recorded by
/// `node`) came first.
pub fn wait_until(node: &Node<ipc::Service>, mut done: impl FnMut() -> bool) -> bool {
    while !done() {
        if node.wait(Duration::from_millis(1)).is_err() {
            return false;
        }
    }
    true
}

/// Stays alive for `linger`, so subscribers can drain their queues before a publisher goes;
/// `false` if a termination signal ended it.
pub fn linger(node: &Node<ipc::Service>, linger: Duration) -> bool {
    let until = Instant::now() + linger;
    wait_until(node, || Instant::now() >= until)
}

/// Opens (or creates) the publish-subscribe service of `stream` for `drive`, with the
/// settings from [`ServiceSettings::of`].
pub fn pubsub<T: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    drive: &DriveId,
    stream: Stream,
) -> Result<PortFactory<ipc::Service, T, ()>, IpcError> {
    let name = service_name(drive, stream);
    let err = |reason: String| IpcError::Service {
        name: name.as_str().to_owned(),
        reason,
    };
    let service_name = ServiceName::new(name.as_str()).map_err(|e| err(format!("{e:?}")))?;
    let s = ServiceSettings::of(stream);
    node.service_builder(&service_name)
        .publish_subscribe::<T>()
        .subscriber_max_buffer_size(s.subscriber_max_buffer_size)
        .history_size(s.history_size)
        .enable_safe_overflow(s.enable_safe_overflow)
        .max_publishers(s.max_publishers)
        .max_subscribers(s.max_subscribers)
        .max_nodes(s.max_nodes)
        .open_or_create()
        .map_err(|e| err(format!("{e:?}")))
}

/// Opens (or creates) the event service of `stream` for `drive`: same name as the
/// publish-subscribe service. Publishers notify it after every sample so that subscribers can
/// block (WaitSet or listener) instead of spinning.
pub fn event(
    node: &Node<ipc::Service>,
    drive: &DriveId,
    stream: Stream,
) -> Result<EventPortFactory<ipc::Service>, IpcError> {
    let name = service_name(drive, stream);
    let err = |reason: String| IpcError::Service {
        name: name.as_str().to_owned(),
        reason,
    };
    let service_name = ServiceName::new(name.as_str()).map_err(|e| err(format!("{e:?}")))?;
    let s = ServiceSettings::of(stream);
    node.service_builder(&service_name)
        .event()
        .max_notifiers(s.max_publishers)
        .max_listeners(s.max_subscribers)
        .max_nodes(s.max_nodes)
        .open_or_create()
        .map_err(|e| err(format!("{e:?}")))
}

/// A publisher that wakes blocking subscribers: [`StreamPublisher::send`] publishes a copy of
/// the value on the stream's publish-subscribe service, then notifies its [`event`] service.
pub struct StreamPublisher<T: Debug + ZeroCopySend + 'static> {
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    service: PortFactory<ipc::Service, T, ()>,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> StreamPublisher<T> {
    /// Creates the publisher and notifier of `stream` for `drive`.
    pub fn create(
        node: &Node<ipc::Service>,
        drive: &DriveId,
        stream: Stream,
    ) -> Result<Self, IpcError> {
        let port_err = |reason: String| IpcError::Port {
            name: service_name(drive, stream).as_str().to_owned(),
            reason,
        };
        let service = pubsub::<T>(node, drive, stream)?;
        let publisher = service
            .publisher_builder()
            .create()
            .map_err(|e| port_err(format!("publisher: {e:?}")))?;
        let notifier = event(node, drive, stream)?
            .notifier_builder()
            .create()
            .map_err(|e| port_err(format!("notifier: {e:?}")))?;
        Ok(Self {
            publisher,
            notifier,
            service,
        })
    }

    /// Publishes `value` and wakes the stream's listeners. Allocates only on error.
    pub fn send(&self, value: T) -> Result<(), IpcError> {
        let fail = |what: &str, reason: String| IpcError::Port {
            name: format!("{what} of {}", core::any::type_name::<T>()),
            reason,
        };
        self.publisher
            .send_copy(value)
            .map_err(|e| fail("send", format!("{e:?}")))?;
        self.notifier
            .notify()
            .map_err(|e| fail("notify", format!("{e:?}")))?;
        Ok(())
    }

    /// Subscribers currently connected to the publish-subscribe service.
    pub fn subscriber_count(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::MotorSample;

    #[test]
    fn domains_become_distinct_prefixes() {
        let a = config_for_domain("test-a").unwrap();
        let b = config_for_domain("test-b").unwrap();
        assert_ne!(a.global.prefix, b.global.prefix);
        assert!(matches!(
            config_for_domain("no/slash"),
            Err(IpcError::Domain(ServiceError::BadCharacter { found: '/' }))
        ));
    }

    #[test]
    fn a_sample_crosses_a_private_domain() {
        let domain = format!("shared-test-{}", std::process::id());
        let node = node(&domain, "shared-test").unwrap();
        let drive = DriveId::new("d0").unwrap();
        let service = pubsub::<MotorSample>(&node, &drive, Stream::Samples).unwrap();
        let publisher = service.publisher_builder().create().unwrap();
        let subscriber = service.subscriber_builder().create().unwrap();
        let sent = MotorSample {
            seq: 42,
            ..MotorSample::default()
        };
        publisher.send_copy(sent).unwrap();
        let got = subscriber.receive().unwrap().expect("a sample");
        assert_eq!(*got, sent);
        // A second subscriber created later sees no history.
        let late = service.subscriber_builder().create().unwrap();
        assert!(late.receive().unwrap().is_none());
    }

    #[test]
    fn stream_publisher_wakes_a_listener() {
        let domain = format!("shared-test-ev-{}", std::process::id());
        let node = node(&domain, "shared-test").unwrap();
        let drive = DriveId::new("d0").unwrap();
        let listener = event(&node, &drive, Stream::Force)
            .unwrap()
            .listener_builder()
            .create()
            .unwrap();
        let subscriber = pubsub::<MotorSample>(&node, &drive, Stream::Force)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        let publisher =
            StreamPublisher::<MotorSample>::create(&node, &drive, Stream::Force).unwrap();
        assert_eq!(publisher.subscriber_count(), 1);
        let mut events = 0;
        listener.try_wait(|_| events += 1).unwrap();
        assert_eq!(events, 0);
        publisher
            .send(MotorSample {
                seq: 3,
                ..MotorSample::default()
            })
            .unwrap();
        listener
            .timed_wait(|_| events += 1, std::time::Duration::from_secs(5))
            .unwrap();
        assert_eq!(events, 1, "the listener was not notified once");
        assert_eq!(subscriber.receive().unwrap().expect("a sample").seq, 3);
    }
}
