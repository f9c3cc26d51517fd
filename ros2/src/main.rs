//! `pushsense-ros2`: pushsense's force estimates, the controller's commands and the
//! estimator's diagnostics on ROS 2 (pure-Rust DDS: ros2-client over RustDDS), and
//! optionally ROS `/cmd_vel`, a robot's `/imu` and a force sensor into pushsense. One thread; the iceoryx2 side only ever reads,
//! so nothing on ROS can slow the runtime (ros2/README.md "QoS").

use std::time::Duration;

use anyhow::{Context as _, Result, anyhow, bail};
use clap::{Parser, Subcommand};
use ros2_client::{
    Context, ContextOptions, Node, NodeName, NodeOptions, Publisher, QosProfile, Subscription,
    qos::{Durability, History, WhenFull},
};

use pushsense_ros2::convert::{self, Decimator, RosClock};
use pushsense_ros2::health::Health;
use pushsense_ros2::msgs::{self, DiagnosticArray, Header, Twist, WrenchStamped};
use pushsense_ros2::resolve_topic;
use pushsense_shared::cli::Endpoint;
use pushsense_shared::clock::monotonic_ns;
use pushsense_shared::ipc::{
    self, StreamListener, StreamMessage, StreamPublisher, StreamSubscriber,
};
use pushsense_shared::pace::Pacer;
use pushsense_shared::service::Stream;
use pushsense_shared::{ForceEstimate, VelocityCommand};

/// pushsense on ROS 2: force estimates, commands and diagnostics on ROS 2 topics.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Publish pushsense/<robot>/force as a WrenchStamped (and, when enabled, the
    /// controller's commands as a Twist) on ROS 2, with diagnostics at 1 Hz; stops on
    /// SIGINT/SIGTERM.
    Run(RunArgs),
}

#[derive(Debug, clap::Args)]
struct RunArgs {
    /// The iceoryx2 side: --domain and --drive (the robot id of the force stream).
    #[command(flatten)]
    endpoint: Endpoint,
    /// ROS node name.
    #[arg(long, default_value = "pushsense")]
    node_name: String,
    /// ROS namespace of the node.
    #[arg(long, default_value = "/")]
    namespace: String,
    /// DDS domain (the ROS_DOMAIN_ID environment variable when not given; else 0).
    #[arg(long, value_parser = clap::value_parser!(u16).range(0..=232))]
    ros_domain_id: Option<u16>,
    /// Topic of the force estimates (geometry_msgs/WrenchStamped); `~/` is the node's own.
    #[arg(long, default_value = "~/wrench")]
    wrench_topic: String,
    /// Frame of the wrench.
    #[arg(long, default_value = "base_link")]
    frame_id: String,
    /// Wrench messages per second (one per period slot of the samples' time); default:
    /// every trusted estimate (the sample rate).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=10_000))]
    rate: Option<u32>,
    /// Topic of the diagnostics (diagnostic_msgs/DiagnosticArray, 1 Hz).
    #[arg(long, default_value = "/diagnostics")]
    diagnostics_topic: String,
    /// The estimator's name reported in the diagnostics (as the runtime was started).
    #[arg(long, default_value = "lstm")]
    estimator: String,
    /// Publish the controller's pushsense/<robot>/cmd_vel as geometry_msgs/Twist on
    /// --cmd-vel-topic (so a ROS base driver takes the compliance controller's commands).
    #[arg(long, conflicts_with = "cmd_vel_in")]
    cmd_vel_out: bool,
    /// Take geometry_msgs/Twist from --cmd-vel-topic and publish it on
    /// pushsense/<robot>/cmd_vel (a ROS-only set-up driving drive-sim; not with a
    /// controller running).
    #[arg(long)]
    cmd_vel_in: bool,
    /// Topic of the velocity commands.
    #[arg(long, default_value = "/cmd_vel")]
    cmd_vel_topic: String,
    /// Forward on a clock of this period, ms, every estimate that came meanwhile, instead of
    /// waking on each (fewer wake-ups of this node and of RustDDS's event loop — less CPU —
    /// for up to this much more latency; every estimate is still published, in order).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=100))]
    batch_ms: Option<u32>,
    /// Take sensor_msgs/Imu from --imu-topic and publish it on pushsense/<robot>/imu, for the
    /// bridge to put into a real robot's samples (`pushsense-bridge can --robot … --imu`):
    /// the linear acceleration's x, y and the angular velocity's z, in the message's frame,
    /// which must be --frame-id's axes (a message in another frame is forwarded and warned of).
    #[arg(long)]
    imu_in: bool,
    /// Topic of the IMU.
    #[arg(long, default_value = "/imu")]
    imu_topic: String,
    /// Take a force sensor's geometry_msgs/WrenchStamped (the push on the robot while it
    /// carries a load cell or F/T sensor) from --force-sensor-topic and publish it on
    /// pushsense/<robot>/force_sensor, for the bridge to publish as the samples' truth
    /// (`pushsense-bridge can --robot … --force-sensor`, then `pushsense record`): force x, y
    /// and torque z, in the message's frame, which must be --frame-id's.
    #[arg(long)]
    force_sensor_in: bool,
    /// Topic of the force sensor.
    #[arg(long, default_value = "/force_sensor")]
    force_sensor_topic: String,
    /// Twist messages per second with --cmd-vel-out (a stop is always sent at once).
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u32).range(1..=10_000))]
    cmd_vel_rate: u32,
}

/// The wrench: best-effort, volatile, keep last 5 — ROS's sensor-data QoS. A best-effort
/// writer never waits for a reader, so no ROS subscriber can hold up the stream; readers
/// subscribe with sensor-data QoS (a reliable reader does not match).
const WRENCH_QOS: QosProfile = QosProfile::subscription_default()
    .reliability_best_effort()
    .durability(Durability::Volatile)
    .history(History::KeepLast { depth: 5 });

/// Diagnostics and outgoing commands: reliable keep-last 10 (rclpy's and rclcpp's default,
/// so every default subscriber matches), but failing at once instead of waiting when a
/// reader's window is full: the message is dropped and counted.
const RELIABLE_QOS: QosProfile = QosProfile::subscription_default()
    .reliability_reliable(WhenFull::Fail)
    .durability(Durability::Volatile)
    .history(History::KeepLast { depth: 10 });

/// Incoming commands: a best-effort reader matches reliable and best-effort writers alike
/// and never asks a writer to resend.
const CMD_VEL_IN_QOS: QosProfile = QosProfile::subscription_default()
    .reliability_best_effort()
    .durability(Durability::Volatile)
    .history(History::KeepLast { depth: 10 });

/// The sensors in (the IMU, a force sensor): a best-effort reader (ROS's sensor-data QoS; it
/// matches reliable and best-effort writers alike), keep last 10.
const SENSOR_IN_QOS: QosProfile = CMD_VEL_IN_QOS;

/// How long the loop sleeps at most without an estimate (bounds the latency of the other
/// streams it forwards).
const IDLE_WAIT: Duration = Duration::from_millis(1);

/// What wakes the loop: each estimate's notification (at most [`IDLE_WAIT`] apart), or a
/// clock (`--batch-ms`; the subscriber's 256-sample buffer holds what comes meanwhile).
enum Wake {
    Estimate(Box<StreamListener>),
    Clock { pacer: Pacer, tick: u64 },
}

impl Wake {
    /// Waits for the next wake-up; `false` when the node is to stop.
    fn next(&mut self, node: &ipc::DomainNode) -> Result<bool> {
        match self {
            Wake::Estimate(listener) => {
                listener.wait(IDLE_WAIT)?;
            }
            Wake::Clock { pacer, tick } => {
                if !pacer.sleep_until_due(*tick, || ipc::running(node)) {
                    return Ok(false);
                }
                pacer.account(*tick, monotonic_ns());
                *tick += 1;
            }
        }
        Ok(ipc::running(node))
    }
}

/// The DDS domain: `--ros-domain-id`, else `ROS_DOMAIN_ID`, else 0.
fn ros_domain_id(arg: Option<u16>) -> Result<u16> {
    if let Some(id) = arg {
        return Ok(id);
    }
    match std::env::var("ROS_DOMAIN_ID") {
        Err(std::env::VarError::NotPresent) => Ok(0),
        Ok(v) if v.trim().is_empty() => Ok(0),
        Ok(v) => v
            .trim()
            .parse::<u16>()
            .ok()
            .filter(|&id| id <= 232)
            .ok_or_else(|| anyhow!("ROS_DOMAIN_ID='{v}' is not a DDS domain id (0-232)")),
        Err(e) => bail!("ROS_DOMAIN_ID: {e}"),
    }
}

/// The ROS side: node, publishers, subscription.
struct Ros {
    wrench: Publisher<WrenchStamped>,
    diagnostics: Publisher<DiagnosticArray>,
    cmd_vel_out: Option<Publisher<Twist>>,
    cmd_vel_in: Option<Subscription<Twist>>,
    imu_in: Option<Subscription<msgs::Imu>>,
    force_sensor_in: Option<Subscription<WrenchStamped>>,
    node: Node,
}

impl Ros {
    fn create(args: &RunArgs) -> Result<Self> {
        // Every name is checked before the DDS participant exists: a bad flag never
        // announces a participant on the network.
        let domain_id = ros_domain_id(args.ros_domain_id)?;
        let name = NodeName::new(&args.namespace, &args.node_name).map_err(|e| {
            anyhow!(
                "node name '{}' in namespace '{}': {e}",
                args.node_name,
                args.namespace
            )
        })?;
        let resolve = |t: &str| resolve_topic(t, &args.namespace, &args.node_name);
        let wrench_name = resolve(&args.wrench_topic)?;
        let diagnostics_name = resolve(&args.diagnostics_topic)?;
        let cmd_vel_name = resolve(&args.cmd_vel_topic)?;
        let imu_name = resolve(&args.imu_topic)?;
        let force_sensor_name = resolve(&args.force_sensor_topic)?;
        let context = Context::with_options(ContextOptions::new().domain_id(domain_id))
            .map_err(|e| anyhow!("creating the DDS participant (domain {domain_id}): {e:?}"))?;
        let mut node = context
            .new_node(name, NodeOptions::new().enable_rosout(false))
            .map_err(|e| anyhow!("creating the ROS node: {e:?}"))?;
        let topic = |node: &Node, name: &ros2_client::Name, ty, qos| {
            node.create_topic(name, ty, qos)
                .map_err(|e| anyhow!("topic {name}: {e:?}"))
        };
        let wrench_topic = topic(
            &node,
            &wrench_name,
            msgs::wrench_stamped_type(),
            &WRENCH_QOS,
        )?;
        let diagnostics_topic = topic(
            &node,
            &diagnostics_name,
            msgs::diagnostic_array_type(),
            &RELIABLE_QOS,
        )?;
        let wrench = node
            .create_publisher(&wrench_topic, None)
            .map_err(|e| anyhow!("publisher {}: {e:?}", args.wrench_topic))?;
        let diagnostics = node
            .create_publisher(&diagnostics_topic, None)
            .map_err(|e| anyhow!("publisher {}: {e:?}", args.diagnostics_topic))?;
        let mut cmd_vel_out = None;
        if args.cmd_vel_out {
            let t = topic(&node, &cmd_vel_name, msgs::twist_type(), &RELIABLE_QOS)?;
            cmd_vel_out = Some(
                node.create_publisher(&t, None)
                    .map_err(|e| anyhow!("publisher {}: {e:?}", args.cmd_vel_topic))?,
            );
        }
        let cmd_vel_in = args
            .cmd_vel_in
            .then(|| {
                let ty = msgs::twist_type();
                subscription(
                    &mut node,
                    &cmd_vel_name,
                    ty,
                    &CMD_VEL_IN_QOS,
                    &args.cmd_vel_topic,
                )
            })
            .transpose()?;
        let imu_in = args
            .imu_in
            .then(|| {
                let ty = msgs::imu_type();
                subscription(&mut node, &imu_name, ty, &SENSOR_IN_QOS, &args.imu_topic)
            })
            .transpose()?;
        let force_sensor_in = args
            .force_sensor_in
            .then(|| {
                let (name, ty) = (&force_sensor_name, msgs::wrench_stamped_type());
                subscription(
                    &mut node,
                    name,
                    ty,
                    &SENSOR_IN_QOS,
                    &args.force_sensor_topic,
                )
            })
            .transpose()?;
        tracing::info!(
            domain_id,
            node = format_args!("{}", node.fully_qualified_name()),
            distro = ?ros2_client::COMPILED_ROS_DISTRO,
            "ROS 2 node up"
        );
        Ok(Self {
            wrench,
            diagnostics,
            cmd_vel_out,
            cmd_vel_in,
            imu_in,
            force_sensor_in,
            node,
        })
    }
}

/// A subscription of `node` to topic `name` (`given` on the command line) of type `ty`.
fn subscription<M: serde::de::DeserializeOwned + 'static>(
    node: &mut Node,
    name: &ros2_client::Name,
    ty: ros2_client::MessageTypeName,
    qos: &QosProfile,
    given: &str,
) -> Result<Subscription<M>> {
    let topic = node
        .create_topic(name, ty, qos)
        .map_err(|e| anyhow!("topic {name}: {e:?}"))?;
    node.create_subscription(&topic, None)
        .map_err(|e| anyhow!("subscription {given}: {e:?}"))
}

/// Forwards the controller's commands to ROS: decimated, but a stop at once.
struct CommandsOut {
    subscriber: StreamSubscriber<VelocityCommand>,
    decimator: Decimator,
    last_was_stop: bool,
}

impl CommandsOut {
    fn forward(&mut self, publisher: &Publisher<Twist>, health: &mut Health) -> Result<()> {
        while let Some(c) = self.subscriber.receive()? {
            let stop = convert::is_stop(&c);
            let kept = self.decimator.keep(c.timestamp_ns);
            if kept || (stop && !self.last_was_stop) {
                if publisher.publish(convert::twist(&c)).is_err() {
                    health.write_failed();
                }
                self.last_was_stop = stop;
            }
        }
        Ok(())
    }
}

/// ROS messages (`M`: `/cmd_vel`'s `Twist`, an IMU's `Imu`, a force sensor's `WrenchStamped`)
/// handed to pushsense (`R`), each through `convert`; one it refuses is counted and logged.
struct Incoming<M, R: StreamMessage> {
    /// What a message is, for the logs.
    what: &'static str,
    publisher: StreamPublisher<R>,
    convert: fn(&M, u64, u64) -> Result<R, convert::FieldError>,
    seq: u64,
    refused: u64,
    other_frame: u64,
}

impl<M, R: StreamMessage> Incoming<M, R>
where
    M: msgs::Framed + ros2_client::Message + 'static,
{
    fn new(
        what: &'static str,
        publisher: StreamPublisher<R>,
        convert: fn(&M, u64, u64) -> Result<R, convert::FieldError>,
    ) -> Self {
        Self {
            what,
            publisher,
            convert,
            seq: 0,
            refused: 0,
            other_frame: 0,
        }
    }

    /// Hands on every message queued; one that names a frame other than `frame_id` is
    /// forwarded and warned of.
    fn forward(
        &mut self,
        subscription: &Subscription<M>,
        topic: &str,
        frame_id: &str,
    ) -> Result<()> {
        let what = self.what;
        loop {
            let m = match subscription.take() {
                Ok(Some((m, _info))) => m,
                Ok(None) => return Ok(()),
                Err(e) => {
                    tracing::warn!(topic, error = ?e, "unreadable message dropped");
                    continue;
                }
            };
            if let Some(frame) = m.frame_id().filter(|f| *f != frame_id) {
                self.other_frame += 1;
                if self.other_frame.is_power_of_two() {
                    tracing::warn!(
                        topic,
                        frame,
                        expected = frame_id,
                        count = self.other_frame,
                        "{what} in another frame, forwarded as if in the robot's"
                    );
                }
            }
            match (self.convert)(&m, self.seq, monotonic_ns()) {
                Ok(r) => {
                    self.publisher.send(r)?;
                    self.seq += 1;
                }
                Err(e) => {
                    self.refused += 1;
                    tracing::warn!(topic, refused = self.refused, "{what} refused: {e}");
                }
            }
        }
    }
}

/// Sets the calling thread's signal mask (`SIG_SETMASK`, or `SIG_BLOCK` with `all` for every
/// signal); returns the previous one. Threads it starts inherit the mask.
fn signal_mask(how: libc::c_int, set: Option<&libc::sigset_t>) -> Result<libc::sigset_t> {
    // SAFETY: sigset_t is plain data; sigfillset initialises it before use, pthread_sigmask
    // only reads `set` and writes `old` and this thread's mask.
    let (rc, old) = unsafe {
        let mut all: libc::sigset_t = std::mem::zeroed();
        libc::sigfillset(&mut all);
        let mut old: libc::sigset_t = std::mem::zeroed();
        let rc = libc::pthread_sigmask(how, set.unwrap_or(&all), &mut old);
        (rc, old)
    };
    if rc != 0 {
        bail!("pthread_sigmask: {}", std::io::Error::from_raw_os_error(rc));
    }
    Ok(old)
}

/// The ROS side, created with every signal blocked, so RustDDS's threads (which inherit the
/// mask) never take one: a signal with a handler (SIGTERM, SIGINT, SIGCONT…) delivered to its
/// event loop interrupts its `epoll_wait`, which it treats as fatal — the participant stops
/// and this loop would run on, deaf to ROS, and to the SIGTERM iceoryx2's handler then never
/// reports. A signal arriving meanwhile waits and is delivered to this thread when its mask is
/// restored (SIGTERM's default action then ends the process, before any iceoryx2 resource
/// exists).
fn ros_with_signals_for_this_thread(args: &RunArgs) -> Result<Ros> {
    let old = signal_mask(libc::SIG_BLOCK, None)?;
    let ros = Ros::create(args);
    signal_mask(libc::SIG_SETMASK, Some(&old))?;
    ros
}

fn run(args: RunArgs) -> Result<()> {
    let ros = ros_with_signals_for_this_thread(&args)?;
    let robot = &args.endpoint.drive;
    let node = ipc::node(&args.endpoint.domain, "pushsense-ros2")?;
    let force = StreamSubscriber::<ForceEstimate>::create(&node, robot, Stream::Force)?;
    let mut wake = match args.batch_ms {
        None => Wake::Estimate(Box::new(StreamListener::create(
            &node,
            robot,
            Stream::Force,
        )?)),
        Some(ms) => {
            let period_ns = u64::from(ms) * 1_000_000;
            Wake::Clock {
                pacer: Pacer::start(period_ns, period_ns, 0),
                tick: 0,
            }
        }
    };
    let mut commands_out = match ros.cmd_vel_out {
        Some(_) => Some(CommandsOut {
            subscriber: StreamSubscriber::create(&node, robot, Stream::CmdVel)?,
            decimator: Decimator::new(Some(args.cmd_vel_rate)),
            last_was_stop: false,
        }),
        None => None,
    };
    let mut commands_in = match ros.cmd_vel_in {
        Some(_) => Some(Incoming::new(
            "command",
            StreamPublisher::create(&node, robot, Stream::CmdVel)?,
            convert::command,
        )),
        None => None,
    };
    let mut imu_in = match ros.imu_in {
        Some(_) => Some(Incoming::new(
            "IMU reading",
            StreamPublisher::create(&node, robot, Stream::Imu)?,
            convert::imu_reading,
        )),
        None => None,
    };
    let mut force_sensor_in = match ros.force_sensor_in {
        Some(_) => Some(Incoming::new(
            "force sensor reading",
            StreamPublisher::create(&node, robot, Stream::ForceSensor)?,
            convert::force_reading,
        )),
        None => None,
    };
    let clock = RosClock::anchor();
    let mut decimator = Decimator::new(args.rate);
    let mut health = Health::new(robot.as_str(), &args.estimator);
    let mut next_diagnostics_ns = monotonic_ns() + 1_000_000_000;
    tracing::info!(
        robot = robot.as_str(),
        wrench = args.wrench_topic,
        rate = ?args.rate,
        cmd_vel_out = args.cmd_vel_out,
        cmd_vel_in = args.cmd_vel_in,
        imu_in = args.imu_in,
        force_sensor_in = args.force_sensor_in,
        batch_ms = ?args.batch_ms,
        "forwarding"
    );
    while wake.next(&node)? {
        while let Some(e) = force.receive()? {
            health.estimate(&e, monotonic_ns());
            if !(convert::publishable(&e) && decimator.keep(e.sample_timestamp_ns)) {
                continue;
            }
            let Some(w) = convert::wrench(&e, &args.frame_id, &clock) else {
                continue;
            };
            match ros.wrench.publish(w) {
                Ok(()) => health.published(),
                Err(_) => health.write_failed(),
            }
        }
        if let (Some(c), Some(p)) = (commands_out.as_mut(), ros.cmd_vel_out.as_ref()) {
            c.forward(p, &mut health)?;
        }
        if let (Some(c), Some(s)) = (commands_in.as_mut(), ros.cmd_vel_in.as_ref()) {
            c.forward(s, &args.cmd_vel_topic, &args.frame_id)?;
        }
        if let (Some(i), Some(s)) = (imu_in.as_mut(), ros.imu_in.as_ref()) {
            i.forward(s, &args.imu_topic, &args.frame_id)?;
        }
        if let (Some(f), Some(s)) = (force_sensor_in.as_mut(), ros.force_sensor_in.as_ref()) {
            f.forward(s, &args.force_sensor_topic, &args.frame_id)?;
        }
        let now = monotonic_ns();
        if now >= next_diagnostics_ns {
            next_diagnostics_ns += 1_000_000_000;
            let status = health.status();
            if status.level != msgs::Level::Ok as u8 {
                tracing::warn!(level = status.level, "{}", status.message);
            }
            let array = DiagnosticArray {
                header: Header {
                    stamp: clock.stamp(now).unwrap_or_default(),
                    frame_id: String::new(),
                },
                status: vec![status],
            };
            if ros.diagnostics.publish(array).is_err() {
                health.write_failed();
            }
        }
    }
    tracing::info!(node = %ros.node.fully_qualified_name(), "stopped");
    Ok(())
}

fn main() -> Result<()> {
    // RustDDS logs discovery details at info: only its warnings.
    pushsense_shared::logging::init("info,rustdds=warn,ros2_client=warn");
    match Cli::parse().command {
        Command::Run(args) => run(args).context("pushsense-ros2 run"),
    }
}
