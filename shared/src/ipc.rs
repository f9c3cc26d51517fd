//! iceoryx2 set-up shared by every process (feature `iceoryx2`): a config per `--domain`,
//! nodes, services opened with the settings from [`crate::ServiceSettings`], their ports, and
//! the two publishers every producer uses ([`StreamPublisher`], [`SamplePublisher`]).
//!
//! The config is always built from `Config::default()` (never from a config file found on the
//! machine), with the domain as file prefix, so that parallel instances — and parallel tests —
//! never see each other's services.
//!
//! Errors keep iceoryx2's own typed error and name the service they concern.

use core::fmt::Debug;
use std::fmt;
use std::time::{Duration, Instant};

use iceoryx2::config::Config;
use iceoryx2::node::{Node, NodeBuilder, NodeCreationFailure, NodeState, node_name::NodeName};
use iceoryx2::port::listener::{Listener, ListenerCreateError, ListenerWaitError};
use iceoryx2::port::notifier::{Notifier, NotifierCreateError, NotifierNotifyError};
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::{Subscriber, SubscriberCreateError};
use iceoryx2::port::{ReceiveError, SendError};
use iceoryx2::prelude::{
    CallbackProgression, FileName, SemanticString, SemanticStringError, SignalHandlingMode,
    ZeroCopySend, ipc,
};
use iceoryx2::service::builder::event::{EventCreateError, EventOpenError, EventOpenOrCreateError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeCreateError, PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::PortFactory as _;
use iceoryx2::service::port_factory::event::PortFactory as EventPortFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use iceoryx2::service::service_name::{ServiceName, ServiceNameError};

use crate::clock::monotonic_ns;
use crate::messages::{GroundTruth, Imu, MotorChannel, MotorSample, PlatformTruth, Truth};
use crate::service::{
    DriveId, ServiceError, ServiceNameBuf, ServiceSettings, Stream, service_name, validate_segment,
};

/// Why an iceoryx2 operation failed: what was attempted, on which service, and iceoryx2's
/// typed reason.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum IpcError {
    /// The domain is not a valid name.
    Domain(ServiceError),
    /// The config's file prefix was refused (cannot happen for a validated domain).
    Prefix(SemanticStringError),
    /// A node name was refused.
    NodeName {
        /// The name.
        name: ServiceNameBuf,
        /// iceoryx2's reason.
        source: SemanticStringError,
    },
    /// The node could not be created.
    Node(NodeCreationFailure),
    /// A service name was refused.
    ServiceName {
        /// The service.
        service: ServiceNameBuf,
        /// iceoryx2's reason.
        source: ServiceNameError,
    },
    /// A publish-subscribe service could not be opened or created (e.g. its settings differ
    /// from the creator's).
    PubSub {
        /// The service.
        service: ServiceNameBuf,
        /// iceoryx2's reason.
        source: PublishSubscribeOpenOrCreateError,
    },
    /// An event service could not be opened or created.
    Event {
        /// The service.
        service: ServiceNameBuf,
        /// iceoryx2's reason.
        source: EventOpenOrCreateError,
    },
    /// A publisher could not be created (e.g. too many publishers).
    Publisher {
        /// The service.
        service: ServiceNameBuf,
        /// iceoryx2's reason.
        source: PublisherCreateError,
    },
    /// A subscriber could not be created.
    Subscriber {
        /// The service.
        service: ServiceNameBuf,
        /// iceoryx2's reason.
        source: SubscriberCreateError,
    },
    /// A notifier could not be created.
    Notifier {
        /// The service.
        service: ServiceNameBuf,
        /// iceoryx2's reason.
        source: NotifierCreateError,
    },
    /// A listener could not be created.
    Listener {
        /// The service.
        service: ServiceNameBuf,
        /// iceoryx2's reason.
        source: ListenerCreateError,
    },
    /// A message could not be sent.
    Send {
        /// The service.
        service: ServiceNameBuf,
        /// iceoryx2's reason.
        source: SendError,
    },
    /// Listeners could not be notified.
    Notify {
        /// The service.
        service: ServiceNameBuf,
        /// iceoryx2's reason.
        source: NotifierNotifyError,
    },
    /// A message could not be received.
    Receive {
        /// The service.
        service: ServiceNameBuf,
        /// iceoryx2's reason.
        source: ReceiveError,
    },
    /// The domain's shared memory belongs to another user: pushsense refuses to join it.
    ForeignDomain {
        /// The file that showed it.
        path: String,
        /// Its owner.
        owner_uid: u32,
        /// This process's effective uid.
        euid: u32,
    },
    /// The permissions of a domain file could not be set.
    Permissions {
        /// The file.
        path: String,
        /// The OS error.
        reason: String,
    },
    /// Waiting on a listener failed.
    Wait {
        /// The service.
        service: ServiceNameBuf,
        /// iceoryx2's reason.
        source: ListenerWaitError,
    },
    /// A termination signal (SIGINT/SIGTERM) arrived while a service was being opened (iceoryx2
    /// waits for a service another process is creating or cleaning up): not a failure, the
    /// process was asked to stop during its start-up ([`IpcError::is_interrupted`]).
    Interrupted {
        /// The service.
        service: ServiceNameBuf,
    },
}

impl IpcError {
    /// Whether this is [`IpcError::Interrupted`]: a process stops cleanly on it.
    pub fn is_interrupted(&self) -> bool {
        matches!(self, IpcError::Interrupted { .. })
    }
}

/// What a process opened at start-up, or `None` where a termination signal interrupted the
/// opening ([`IpcError::Interrupted`]: the process should stop cleanly, exit status 0).
pub fn unless_interrupted<T>(opened: Result<T, IpcError>) -> Result<Option<T>, IpcError> {
    match opened {
        Err(e) if e.is_interrupted() => Ok(None),
        opened => opened.map(Some),
    }
}

impl fmt::Display for IpcError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            IpcError::Domain(e) => write!(f, "invalid --domain: {e}"),
            IpcError::Prefix(e) => write!(f, "the iceoryx2 file prefix was refused: {e}"),
            IpcError::NodeName { name, source } => {
                write!(f, "node name '{name}' refused: {source}")
            }
            IpcError::Node(e) => write!(f, "cannot create the iceoryx2 node: {e}"),
            IpcError::ServiceName { service, source } => {
                write!(f, "service name '{service}' refused: {source}")
            }
            IpcError::PubSub { service, source } => {
                write!(f, "cannot open or create service '{service}': {source}")
            }
            IpcError::Event { service, source } => {
                write!(
                    f,
                    "cannot open or create event service '{service}': {source}"
                )
            }
            IpcError::Publisher { service, source } => {
                write!(f, "cannot create a publisher on '{service}': {source}")
            }
            IpcError::Subscriber { service, source } => {
                write!(f, "cannot create a subscriber on '{service}': {source}")
            }
            IpcError::Notifier { service, source } => {
                write!(f, "cannot create a notifier on '{service}': {source}")
            }
            IpcError::Listener { service, source } => {
                write!(f, "cannot create a listener on '{service}': {source}")
            }
            IpcError::Send { service, source } => {
                write!(f, "sending on '{service}' failed: {source}")
            }
            IpcError::Notify { service, source } => {
                write!(f, "notifying the listeners of '{service}' failed: {source}")
            }
            IpcError::Receive { service, source } => {
                write!(f, "receiving from '{service}' failed: {source}")
            }
            IpcError::Interrupted { service } => {
                write!(f, "a termination signal arrived while opening '{service}'")
            }
            IpcError::ForeignDomain {
                path,
                owner_uid,
                euid,
            } => write!(
                f,
                "the domain's shared memory ({path}) belongs to uid {owner_uid}, not to this \
                 process (uid {euid}): run every process of a domain as the same user, or pick \
                 another --domain"
            ),
            IpcError::Permissions { path, reason } => {
                write!(f, "cannot make {path} owner-only: {reason}")
            }
            IpcError::Wait { service, source } => {
                write!(f, "waiting for '{service}' failed: {source}")
            }
        }
    }
}

impl std::error::Error for IpcError {}

/// The file prefix of `domain`'s iceoryx2 resources.
fn file_prefix(domain: &str) -> String {
    format!("ps_{domain}_")
}

/// The iceoryx2 config of `domain`: `Config::default()` with the file prefix `ps_<domain>_`.
pub fn config_for_domain(domain: &str) -> Result<Config, IpcError> {
    validate_segment(domain).map_err(IpcError::Domain)?;
    let mut config = Config::default();
    let prefix = file_prefix(domain);
    config.global.prefix = FileName::new(prefix.as_bytes()).map_err(IpcError::Prefix)?;
    Ok(config)
}

/// A node of a domain, owned the way pushsense owns its shared memory (README "Shared
/// memory"): created only if the domain's files belong to this user, with the domain's
/// `global_mgmt` file made owner-only (iceoryx2 creates it world-writable), and the resources
/// of nodes that died in this domain (SIGKILL) removed first. The last node of the domain to go
/// removes the `global_mgmt` file too, so a clean run leaves nothing in `/dev/shm`.
///
/// Dereferences to the iceoryx2 [`Node`]; drop it after the ports made from it.
pub struct DomainNode {
    node: Option<Node<ipc::Service>>,
    config: Config,
}

impl fmt::Debug for DomainNode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("DomainNode")
            .field("prefix", &self.config.global.prefix)
            .finish_non_exhaustive()
    }
}

impl core::ops::Deref for DomainNode {
    type Target = Node<ipc::Service>;
    fn deref(&self) -> &Self::Target {
        self.node.as_ref().expect("the node lives until drop")
    }
}

impl Drop for DomainNode {
    fn drop(&mut self) {
        drop(self.node.take());
        if alive_nodes(&self.config) == 0 {
            // Nobody alive is creating a service: every half-created one is an orphan.
            remove_orphaned_services(&self.config, Duration::ZERO);
            // SAFETY: no node of this domain is alive. A process creating one right now only
            // loses the node counter, which iceoryx2 combines with the pid and creation time.
            let _ = unsafe {
                iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&self.config)
            };
        }
    }
}

/// Nodes of the domain of `config` whose process is alive (or cannot be checked).
fn alive_nodes(config: &Config) -> usize {
    let mut alive = 0;
    let _ = Node::<ipc::Service>::list(config, |state| {
        if !matches!(state, NodeState::Dead(_)) {
            alive += 1;
        }
        CallbackProgression::Continue
    });
    alive
}

/// Removes the resources of the nodes of `config`'s domain whose process died; how many.
fn remove_dead_nodes(config: &Config) -> usize {
    let mut removed = 0;
    let _ = Node::<ipc::Service>::list(config, |state| {
        if let NodeState::Dead(view) = state
            && view.try_remove_stale_resources().is_ok()
        {
            removed += 1;
        }
        CallbackProgression::Continue
    });
    removed
}

/// How old a service without a dynamic config must be to count as orphaned while other nodes
/// are alive: iceoryx2's `creation_timeout` (a live creator finishes within microseconds).
const ORPHAN_AGE: Duration = Duration::from_secs(1);

/// Where iceoryx2 keeps the services' static configs.
const SERVICES_DIR: &str = "/tmp/iceoryx2/services";

/// Removes the static configs of the services of `config`'s domain that have no dynamic config
/// and whose file is at least `min_age` old; how many. A process killed while it was creating
/// a service leaves one (iceoryx2 writes the static config first, the dynamic one last), and
/// iceoryx2 then reports that service as hanging in creation to every later process, for
/// ever: the dead node's clean-up finds no service to leave and keeps the file.
fn remove_orphaned_services(config: &Config, min_age: Duration) -> usize {
    let mut orphans = Vec::new();
    let _ = <ipc::Service as iceoryx2::service::Service>::list(config, |details| {
        if details.dynamic_details.is_none() {
            orphans.push(details.static_details.service_hash().as_str().to_owned());
        }
        CallbackProgression::Continue
    });
    let prefix = config.global.prefix.to_string();
    orphans
        .iter()
        .map(|hash| std::path::Path::new(SERVICES_DIR).join(format!("{prefix}{hash}.service")))
        .filter(|path| {
            let age = std::fs::metadata(path)
                .and_then(|m| m.modified())
                .ok()
                .and_then(|t| t.elapsed().ok());
            age.is_some_and(|age| age >= min_age) && std::fs::remove_file(path).is_ok()
        })
        .inspect(|path| tracing::warn!(file = %path.display(), "removed an orphaned service"))
        .count()
}

/// Every file of `domain`'s iceoryx2 resources: its segments in `/dev/shm`, its node and
/// service records under `/tmp/iceoryx2` (for checks that a run left nothing behind).
pub fn domain_files(domain: &str) -> Vec<String> {
    let prefix = file_prefix(domain);
    let mut found = Vec::new();
    let mut walk = vec![
        std::path::PathBuf::from(SHM_DIR),
        std::path::PathBuf::from("/tmp/iceoryx2"),
    ];
    while let Some(dir) = walk.pop() {
        for e in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
            let path = e.path();
            if path.is_dir() {
                walk.push(path);
            } else if e.file_name().to_string_lossy().starts_with(&prefix) {
                found.push(path.display().to_string());
            }
        }
    }
    found.sort();
    found
}

/// Where POSIX shared memory lives.
const SHM_DIR: &str = "/dev/shm";

/// The `global_mgmt` file of the domain whose file prefix is `prefix`, if it exists:
/// `<prefix><40 hex digits>_node.<version>.global_mgmt`.
fn global_mgmt_file(prefix: &str) -> Option<std::path::PathBuf> {
    let entries = std::fs::read_dir(SHM_DIR).ok()?;
    entries.flatten().map(|e| e.path()).find(|path| {
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        name.strip_prefix(prefix)
            .and_then(|rest| rest.split_once('_'))
            .is_some_and(|(hash, rest)| {
                hash.len() == 40
                    && hash.bytes().all(|b| b.is_ascii_hexdigit())
                    && rest.starts_with("node.")
                    && rest.ends_with(".global_mgmt")
            })
    })
}

/// Refuses a domain whose `global_mgmt` file belongs to another user (mode is theirs to set).
fn check_owner(prefix: &str) -> Result<(), IpcError> {
    use std::os::unix::fs::MetadataExt;
    let Some(path) = global_mgmt_file(prefix) else {
        return Ok(());
    };
    let Ok(meta) = std::fs::metadata(&path) else {
        return Ok(());
    };
    // SAFETY: geteuid has no preconditions.
    let euid = unsafe { libc::geteuid() };
    if meta.uid() != euid {
        return Err(IpcError::ForeignDomain {
            path: path.display().to_string(),
            owner_uid: meta.uid(),
            euid,
        });
    }
    Ok(())
}

/// Makes the domain's `global_mgmt` file readable and writable by its owner only.
fn restrict_global_mgmt(prefix: &str) -> Result<(), IpcError> {
    use std::os::unix::fs::PermissionsExt;
    let Some(path) = global_mgmt_file(prefix) else {
        return Ok(());
    };
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).map_err(|e| {
        IpcError::Permissions {
            path: path.display().to_string(),
            reason: e.to_string(),
        }
    })
}

/// Creates a node named `name` in `domain` ([`DomainNode`]). SIGINT/SIGTERM are recorded by
/// iceoryx2 from here on (its handler is installed now, not at the first wait) and seen by
/// `node.wait()` / WaitSets, so the caller's loop can end cleanly.
pub fn node(domain: &str, name: &str) -> Result<DomainNode, IpcError> {
    let config = config_for_domain(domain)?;
    let prefix = file_prefix(domain);
    check_owner(&prefix)?;
    let node_name = NodeName::new(name).map_err(|source| IpcError::NodeName {
        name: truncated(name),
        source,
    })?;
    let removed = remove_dead_nodes(&config);
    if removed > 0 {
        tracing::info!(domain, removed, "removed the resources of dead nodes");
    }
    remove_orphaned_services(&config, ORPHAN_AGE);
    let node = NodeBuilder::new()
        .config(&config)
        .name(&node_name)
        .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
        .create::<ipc::Service>()
        .map_err(IpcError::Node)?;
    restrict_global_mgmt(&prefix)?;
    // The first wait installs iceoryx2's SIGINT/SIGTERM handler; until then either signal
    // would kill the process with its resources left behind.
    let node = DomainNode {
        node: Some(node),
        config,
    };
    running(&node);
    Ok(node)
}

fn truncated(s: &str) -> ServiceNameBuf {
    let mut out = ServiceNameBuf::new();
    for c in s.chars() {
        if out.push(c).is_err() {
            break;
        }
    }
    out
}

/// `false` once iceoryx2 has recorded SIGINT/SIGTERM for `node`'s process.
pub fn running(node: &Node<ipc::Service>) -> bool {
    node.wait(Duration::ZERO).is_ok()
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

fn checked_name(
    drive: &DriveId,
    stream: Stream,
) -> Result<(ServiceNameBuf, ServiceName), IpcError> {
    let name = service_name(drive, stream);
    let service = ServiceName::new(name.as_str()).map_err(|source| IpcError::ServiceName {
        service: name.clone(),
        source,
    })?;
    Ok((name, service))
}

/// What an iceoryx2 `open_or_create` failure means to [`open_or_create`].
enum Opening {
    /// A service record without its dynamic part: perhaps an orphan, removed and retried.
    HangsInCreation,
    /// A termination signal: [`IpcError::Interrupted`].
    Interrupted,
    /// Anything else: the caller's error.
    Failed,
}

/// Runs `open` (one service's `open_or_create`) under the policy both kinds of service
/// share: when it hangs in creation and an orphaned record was removed
/// ([`remove_orphaned_services`]), once more; a termination signal is
/// [`IpcError::Interrupted`]; any other failure is `failed(service, error)`.
fn open_or_create<R, E>(
    node: &Node<ipc::Service>,
    service: ServiceNameBuf,
    open: impl Fn() -> Result<R, E>,
    classify: impl Fn(&E) -> Opening,
    failed: impl FnOnce(ServiceNameBuf, E) -> IpcError,
) -> Result<R, IpcError> {
    let opened = match open() {
        Err(e)
            if matches!(classify(&e), Opening::HangsInCreation)
                && remove_orphaned_services(node.config(), ORPHAN_AGE) > 0 =>
        {
            open()
        }
        opened => opened,
    };
    opened.map_err(|e| match classify(&e) {
        Opening::Interrupted => IpcError::Interrupted { service },
        _ => failed(service, e),
    })
}

/// Opens (or creates) the publish-subscribe service of `stream` for `drive`, with the
/// settings from [`ServiceSettings::of`].
pub fn pubsub<T: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    drive: &DriveId,
    stream: Stream,
) -> Result<PortFactory<ipc::Service, T, ()>, IpcError> {
    let (name, service) = checked_name(drive, stream)?;
    let s = ServiceSettings::of(stream);
    let open = || {
        node.service_builder(&service)
            .publish_subscribe::<T>()
            .subscriber_max_buffer_size(s.subscriber_max_buffer_size)
            .history_size(s.history_size)
            .enable_safe_overflow(s.enable_safe_overflow)
            .max_publishers(s.max_publishers)
            .max_subscribers(s.max_subscribers)
            .max_nodes(s.max_nodes)
            .open_or_create()
    };
    open_or_create(
        node,
        name,
        open,
        |e| match e {
            PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                PublishSubscribeOpenError::HangsInCreation,
            ) => Opening::HangsInCreation,
            PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                PublishSubscribeOpenError::Interrupt,
            )
            | PublishSubscribeOpenOrCreateError::PublishSubscribeCreateError(
                PublishSubscribeCreateError::Interrupt,
            ) => Opening::Interrupted,
            _ => Opening::Failed,
        },
        |service, source| IpcError::PubSub { service, source },
    )
}

/// Opens (or creates) the event service of `stream` for `drive`: same name as the
/// publish-subscribe service. Publishers notify it after every sample so that subscribers can
/// block (WaitSet or listener) instead of spinning.
pub fn event(
    node: &Node<ipc::Service>,
    drive: &DriveId,
    stream: Stream,
) -> Result<EventPortFactory<ipc::Service>, IpcError> {
    let (name, service) = checked_name(drive, stream)?;
    let s = ServiceSettings::of(stream);
    let open = || {
        node.service_builder(&service)
            .event()
            .max_notifiers(s.max_publishers)
            .max_listeners(s.max_subscribers)
            .max_nodes(s.max_nodes)
            .open_or_create()
    };
    open_or_create(
        node,
        name,
        open,
        |e| match e {
            EventOpenOrCreateError::EventOpenError(EventOpenError::HangsInCreation) => {
                Opening::HangsInCreation
            }
            EventOpenOrCreateError::EventOpenError(EventOpenError::Interrupt)
            | EventOpenOrCreateError::EventCreateError(EventCreateError::Interrupt) => {
                Opening::Interrupted
            }
            _ => Opening::Failed,
        },
        |service, source| IpcError::Event { service, source },
    )
}

/// A subscriber to `stream` of `drive` that remembers its service name for errors.
pub struct StreamSubscriber<T: Debug + ZeroCopySend + 'static> {
    subscriber: Subscriber<ipc::Service, T, ()>,
    service: PortFactory<ipc::Service, T, ()>,
    name: ServiceNameBuf,
}

impl<T: StreamMessage> StreamSubscriber<T> {
    /// Creates the subscriber of `stream` for `drive`.
    pub fn create(
        node: &Node<ipc::Service>,
        drive: &DriveId,
        stream: Stream,
    ) -> Result<Self, IpcError> {
        let service = pubsub::<T>(node, drive, stream)?;
        let name = service_name(drive, stream);
        let subscriber =
            service
                .subscriber_builder()
                .create()
                .map_err(|source| IpcError::Subscriber {
                    service: name.clone(),
                    source,
                })?;
        Ok(Self {
            subscriber,
            service,
            name,
        })
    }

    /// The next queued message, if any. Allocates only on error.
    pub fn receive(&self) -> Result<Option<T>, IpcError> {
        match self.subscriber.receive() {
            Ok(sample) => Ok(sample.map(|s| *s)),
            Err(source) => Err(IpcError::Receive {
                service: self.name.clone(),
                source,
            }),
        }
    }

    /// Publishers currently connected to the service.
    pub fn publisher_count(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }
}

/// A listener on the event service of `stream` for `drive`, woken by [`StreamPublisher`]s.
pub struct StreamListener {
    listener: Listener<ipc::Service>,
    name: ServiceNameBuf,
}

impl StreamListener {
    /// Creates the listener of `stream` for `drive`.
    pub fn create(
        node: &Node<ipc::Service>,
        drive: &DriveId,
        stream: Stream,
    ) -> Result<Self, IpcError> {
        let name = service_name(drive, stream);
        let listener = event(node, drive, stream)?
            .listener_builder()
            .create()
            .map_err(|source| IpcError::Listener {
                service: name.clone(),
                source,
            })?;
        Ok(Self { listener, name })
    }

    /// Sleeps until a notification arrives or `timeout` passes (a zero timeout only looks);
    /// `Ok(true)` if notified, `Ok(false)` on timeout or when a signal interrupted the wait.
    pub fn wait(&self, timeout: Duration) -> Result<bool, IpcError> {
        let result = if timeout.is_zero() {
            self.listener.try_wait(|_| {})
        } else {
            self.listener.timed_wait(|_| {}, timeout)
        };
        match result {
            Ok(n) => Ok(n > 0),
            Err(ListenerWaitError::InterruptSignal) => Ok(false),
            Err(source) => Err(IpcError::Wait {
                service: self.name.clone(),
                source,
            }),
        }
    }
}

/// What a stream carries: a plain `Copy` message iceoryx2 can send without serialising (every
/// message of [`crate::messages`]).
pub trait StreamMessage: Debug + ZeroCopySend + Copy + 'static {}

impl<T: Debug + ZeroCopySend + Copy + 'static> StreamMessage for T {}

/// A publisher that wakes blocking subscribers: [`StreamPublisher::send`] publishes a copy of
/// the value on the stream's publish-subscribe service, then notifies its [`event`] service.
pub struct StreamPublisher<T: Debug + ZeroCopySend + 'static> {
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    service: PortFactory<ipc::Service, T, ()>,
    name: ServiceNameBuf,
}

impl<T: StreamMessage> StreamPublisher<T> {
    /// Creates the publisher and notifier of `stream` for `drive`.
    pub fn create(
        node: &Node<ipc::Service>,
        drive: &DriveId,
        stream: Stream,
    ) -> Result<Self, IpcError> {
        let name = service_name(drive, stream);
        let service = pubsub::<T>(node, drive, stream)?;
        let publisher =
            service
                .publisher_builder()
                .create()
                .map_err(|source| IpcError::Publisher {
                    service: name.clone(),
                    source,
                })?;
        let notifier = event(node, drive, stream)?
            .notifier_builder()
            .create()
            .map_err(|source| IpcError::Notifier {
                service: name.clone(),
                source,
            })?;
        Ok(Self {
            publisher,
            notifier,
            service,
            name,
        })
    }

    /// Publishes `value` and wakes the stream's listeners. Allocates only on error.
    pub fn send(&self, value: T) -> Result<(), IpcError> {
        self.publisher
            .send_copy(value)
            .map_err(|source| IpcError::Send {
                service: self.name.clone(),
                source,
            })?;
        self.notifier.notify().map_err(|source| IpcError::Notify {
            service: self.name.clone(),
            source,
        })?;
        Ok(())
    }

    /// Subscribers currently connected to the publish-subscribe service.
    pub fn subscriber_count(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }
}

/// The one way samples are produced, by drive-sim, the bridge and the latency harness alike:
/// [`MotorSample`]s on `…/samples` and, when opened with truth, the matching [`GroundTruth`]
/// (same sequence number and timestamp) on `…/truth`, each send notified. Timestamps are
/// CLOCK_MONOTONIC at publication and strictly increase (the runtime ignores a sample whose
/// timestamp is not newer than the last one as a replay).
pub struct SamplePublisher {
    samples: StreamPublisher<MotorSample>,
    truth: Option<StreamPublisher<GroundTruth>>,
    last_timestamp_ns: u64,
}

impl fmt::Debug for SamplePublisher {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("SamplePublisher")
            .field("truth", &self.truth.is_some())
            .field("last_timestamp_ns", &self.last_timestamp_ns)
            .finish_non_exhaustive()
    }
}

impl SamplePublisher {
    /// The samples publisher of `drive` (and its truth publisher when `with_truth`).
    pub fn create(
        node: &Node<ipc::Service>,
        drive: &DriveId,
        with_truth: bool,
    ) -> Result<Self, IpcError> {
        let samples = StreamPublisher::create(node, drive, Stream::Samples)?;
        let truth = with_truth
            .then(|| StreamPublisher::create(node, drive, Stream::Truth))
            .transpose()?;
        Ok(Self {
            samples,
            truth,
            last_timestamp_ns: 0,
        })
    }

    /// Waits until `count` subscribers are on the samples (and truth) service; `false` if a
    /// termination signal came first.
    pub fn wait_for_subscribers(&self, node: &Node<ipc::Service>, count: usize) -> bool {
        if count == 0 {
            return true;
        }
        tracing::info!(count, "waiting for subscribers");
        wait_until(node, || self.subscriber_count() >= count)
    }

    /// Whether truths are published.
    pub fn has_truth(&self) -> bool {
        self.truth.is_some()
    }

    /// The fewest subscribers on the samples and (if any) the truth service.
    pub fn subscriber_count(&self) -> usize {
        let samples = self.samples.subscriber_count();
        self.truth
            .as_ref()
            .map_or(samples, |t| samples.min(t.subscriber_count()))
    }

    /// Publishes sample `seq` of the drive motor (and its truth, when there is a truth
    /// publisher and a value), stamped now, strictly after the previous one. Returns the
    /// timestamp.
    pub fn publish(
        &mut self,
        seq: u64,
        channel: MotorChannel,
        truth: Option<Truth>,
    ) -> Result<u64, IpcError> {
        self.publish_sample(
            seq,
            |now| MotorSample::single(seq, now, channel),
            truth.map(|t| (t, PlatformTruth::NONE)),
        )
    }

    /// [`Self::publish`] for a robot: its `channels` in
    /// [`crate::messages::robot_channel_index`] order, and its truth with the platform's.
    pub fn publish_robot(
        &mut self,
        seq: u64,
        channels: &[MotorChannel],
        imu: Imu,
        truth: Option<(Truth, PlatformTruth)>,
    ) -> Result<u64, IpcError> {
        self.publish_sample(
            seq,
            |now| MotorSample::robot(seq, now, channels).with_imu(imu),
            truth,
        )
    }

    fn publish_sample(
        &mut self,
        seq: u64,
        sample: impl FnOnce(u64) -> MotorSample,
        truth: Option<(Truth, PlatformTruth)>,
    ) -> Result<u64, IpcError> {
        let now = monotonic_ns().max(self.last_timestamp_ns + 1);
        self.last_timestamp_ns = now;
        self.samples.send(sample(now))?;
        if let (Some(publisher), Some((t, platform))) = (&self.truth, truth) {
            publisher.send(GroundTruth::with_platform(seq, now, t, platform))?;
        }
        Ok(now)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
        let subscriber =
            StreamSubscriber::<MotorSample>::create(&node, &drive, Stream::Samples).unwrap();
        assert_eq!(subscriber.publisher_count(), 1);
        let sent = MotorSample {
            seq: 42,
            ..MotorSample::default()
        };
        publisher.send_copy(sent).unwrap();
        let got = subscriber.receive().unwrap().expect("the sample");
        assert_eq!(got.seq, 42);
        assert!(
            got.channels
                .iter()
                .zip(&sent.channels)
                .all(|(a, b)| a.same_bits(b))
        );
        // A second subscriber created later sees no history.
        let late = StreamSubscriber::<MotorSample>::create(&node, &drive, Stream::Samples).unwrap();
        assert_eq!(late.receive().unwrap(), None);
    }

    #[test]
    fn stream_publisher_wakes_a_listener() {
        let domain = format!("shared-test-ev-{}", std::process::id());
        let node = node(&domain, "shared-test").unwrap();
        let drive = DriveId::new("d0").unwrap();
        let listener = StreamListener::create(&node, &drive, Stream::Force).unwrap();
        let subscriber =
            StreamSubscriber::<MotorSample>::create(&node, &drive, Stream::Force).unwrap();
        let publisher =
            StreamPublisher::<MotorSample>::create(&node, &drive, Stream::Force).unwrap();
        assert_eq!(publisher.subscriber_count(), 1);
        assert!(!listener.wait(Duration::ZERO).unwrap(), "nothing sent yet");
        publisher
            .send(MotorSample {
                seq: 3,
                ..MotorSample::default()
            })
            .unwrap();
        assert!(
            listener.wait(Duration::from_secs(5)).unwrap(),
            "the listener was not notified"
        );
        assert_eq!(subscriber.receive().unwrap().map(|s| s.seq), Some(3));
    }

    #[test]
    fn errors_keep_iceoryx2_s_reason_and_name_the_service() {
        let domain = format!("shared-test-err-{}", std::process::id());
        let node = node(&domain, "shared-test").unwrap();
        let drive = DriveId::new("d0").unwrap();
        let max = ServiceSettings::of(Stream::Samples).max_publishers;
        let publishers: Vec<_> = (0..max)
            .map(|_| StreamPublisher::<MotorSample>::create(&node, &drive, Stream::Samples))
            .collect::<Result<_, _>>()
            .unwrap();
        let Err(e) = StreamPublisher::<MotorSample>::create(&node, &drive, Stream::Samples) else {
            panic!("a publisher beyond max_publishers ({max}) was created");
        };
        assert_eq!(
            e,
            IpcError::Publisher {
                service: service_name(&drive, Stream::Samples),
                source: PublisherCreateError::ExceedsMaxSupportedPublishers,
            }
        );
        assert!(e.to_string().contains("'pushsense/d0/samples'"), "{e}");
        // While it exists, the service opened with another payload type is refused, naming it.
        let Err(e) = pubsub::<GroundTruth>(&node, &drive, Stream::Samples) else {
            panic!("a GroundTruth port on the MotorSample service");
        };
        assert!(
            matches!(&e, IpcError::PubSub { service, .. } if service == "pushsense/d0/samples"),
            "{e:?}"
        );
        drop(publishers);
    }

    #[test]
    fn sample_timestamps_strictly_increase_and_truth_shares_them() {
        let domain = format!("shared-test-sp-{}", std::process::id());
        let node = node(&domain, "shared-test").unwrap();
        let drive = DriveId::new("d0").unwrap();
        let samples =
            StreamSubscriber::<MotorSample>::create(&node, &drive, Stream::Samples).unwrap();
        let truths = StreamSubscriber::<GroundTruth>::create(&node, &drive, Stream::Truth).unwrap();
        let mut publisher = SamplePublisher::create(&node, &drive, true).unwrap();
        assert_eq!(publisher.subscriber_count(), 1);
        let mut last = 0;
        for seq in 0..50 {
            let truth = (seq % 2 == 0).then(|| Truth::force(seq as f32));
            let ts = publisher
                .publish(seq, MotorChannel::default(), truth)
                .unwrap();
            assert!(ts > last, "sample {seq}: {ts} after {last}");
            last = ts;
            let s = samples.receive().unwrap().expect("a sample");
            assert_eq!((s.seq, s.timestamp_ns), (seq, ts));
            match (truth, truths.receive().unwrap()) {
                (Some(t), Some(g)) => {
                    assert_eq!((g.seq, g.timestamp_ns), (seq, ts));
                    assert_eq!(g.truth().external_force_n, t.external_force_n);
                }
                (None, None) => {}
                other => panic!("sample {seq}: {other:?}"),
            }
        }
    }
}
